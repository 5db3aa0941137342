"""A fleet of simulated still boards through `batch drift` and `batch report` (docs/batch.md):
boards of one model are not flagged on estimation scatter (the spread's floor is each noise
term's own 1σ, finding T12-4), a board truly noisier is, and a batch run again over the folder
that holds its own outputs takes the same recordings and gives the same result (T12-5)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

pytest.importorskip("distributed")

IDENTICAL = (11, 12, 13)
NOISY = 14
"""The board simulated with 1.5× the noise density of the others (accelerometer and gyro)."""


def _drift_row(board: str, nd_y: float, ci: tuple[float, float]) -> dict:
    terms = [{"terms": {"white": {"ci68": list(ci) if a == 1 else None}}} for a in range(3)]
    return {"file": f"{board}.mcap", "ok": True, "error": None,
            "batch": {"board": {"id": board, "source": "simulator seed"}, "warnings": []},
            "accel": {"noise_density": [None, nd_y, None], "noise_terms": terms}}


def test_the_findings_four_boards_scored_in_their_own_sigma():
    """T12-4's four identical simulated boards (the estimates and 68 % intervals of its table):
    their MAD, 6.8e-6, is 5× below each estimate's 1σ (3.7e-5), so board 2 — 0.75σ from its
    truth — scored −7.2 in MADs. In the boards' median 1σ it scores −2.0: no outlier."""
    from imucal.batch.summary import robust_score, summarise

    table = [("b1", 0.0041077, (0.0040703, 0.0041448)), ("b2", 0.0040256, (0.0039888, 0.0040621)),
             ("b3", 0.0040941, (0.0040570, 0.0041309)), ("b4", 0.0041029, (0.0040659, 0.0041396))]
    x = np.array([v for _, v, _ in table])
    _, _, _, z_mad, source = robust_score(x)
    assert source == "mad" and z_mad[1] == pytest.approx(-7.2, abs=0.05)  # the finding's score
    doc = summarise("drift", [_drift_row(b, v, ci) for b, v, ci in table])
    st = doc["statistics"]["accel_noise_density_y"]
    sigma = float(np.median([(hi - lo) / 2 for _, _, (lo, hi) in table]))
    assert st["z_from"] == "sigma" and st["z_scale"] == pytest.approx(sigma, rel=1e-12)
    assert (x[1] - st["median"]) / sigma == pytest.approx(-1.98, abs=0.01)
    assert doc["outliers"] == []


def test_a_board_is_not_an_outlier_within_its_own_wide_sigma():
    """Ten simulated boards of 300 s (seeds 11–20; one truth, 2e-5 rad/s²/√Hz): seed 14's gyro
    random walk on x is 3.6e-6 with a 68 % interval of 0 … 1.6e-5, its own 1σ 8.0e-6 — it
    scored −4.5 in the boards' MAD (3.1e-6, above their median 1σ); in its own 1σ it is −1.7:
    no outlier. A board as far off with a tight interval is still flagged."""
    from imucal.batch.summary import summarise

    est = [(1.960885998271389e-05, (1.630126560763808e-05, 2.2433981350455657e-05)),
           (1.9795090915209225e-05, (1.6471066739380144e-05, 2.2636148284319104e-05)),
           (1.68930309738852e-05, (1.3816314562310694e-05, 1.9489957488013432e-05)),
           (3.5979871174229454e-06, (0.0, 1.6071710973844602e-05)),
           (2.0190901948207946e-05, (1.6765968028221495e-05, 2.311379153321561e-05)),
           (1.83151373816498e-05, (1.5296291232076585e-05, 2.0902439789673094e-05)),
           (1.5705344275477866e-05, (1.2579888002422484e-05, 1.830470145807021e-05)),
           (1.529351564999451e-05, (1.231570774104084e-05, 1.7779386511084142e-05)),
           (1.4513781544887365e-05, (1.1405112187701786e-05, 1.706526077888534e-05)),
           (1.897230595125306e-05, (1.577031947847353e-05, 2.1706999096208182e-05))]

    def rows(values):
        out = []
        for k, (v, ci) in enumerate(values):
            r = _drift_row(f"sim:seed {11 + k}", 0.004, (0.00396, 0.00404))
            r["gyro"] = {"random_walk": [v, None, None],
                         "noise_terms": [{"terms": {"random_walk": {"ci68": list(ci)}}},
                                         {"terms": {}}, {"terms": {}}]}
            out.append(r)
        return out

    doc = summarise("drift", rows(est))
    st = doc["statistics"]["gyro_random_walk_x"]
    assert st["z_from"] == "mad" and (est[3][0] - st["median"]) / st["z_scale"] < -4.4
    assert doc["outliers"] == []
    tight = [*est[:3], (est[3][0], (est[3][0] - 3e-6, est[3][0] + 3e-6)), *est[4:]]
    (o,) = summarise("drift", rows(tight))["outliers"]
    assert o["board"] == "sim:seed 14" and o["robust_z"] < -4.4 and o["z_from"] == "mad"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    """Four still boards of 300 s: three of the datasheet's noise (seeds 11–13: the finding's
    `batch report` fleet, which flagged seed 11's gyro noise density at z +13.9 and seed 13's
    random walk at −9.8) and one with 1.5× the noise density, and in the folder an attitude
    CSV `fuse -o` wrote (T12-5: it failed as a row)."""
    from imucal.sim.sensor_model import DEFAULT_NOISE
    from imucal.sim.simulator import SimSettings, simulate

    d = tmp_path_factory.mktemp("fleet")
    for seed in IDENTICAL:
        simulate(SimSettings(scenario="static", seed=seed, duration_s=300.0)).write(
            d / f"s{seed}.mcap")
    noisy = dataclasses.replace(DEFAULT_NOISE,
                                accel_noise_density=1.5 * DEFAULT_NOISE.accel_noise_density,
                                gyro_noise_density=1.5 * DEFAULT_NOISE.gyro_noise_density)
    simulate(SimSettings(scenario="static", seed=NOISY, duration_s=300.0, noise=noisy)).write(
        d / f"s{NOISY}.mcap")
    flight = d / "flight.mcap"
    simulate(SimSettings(scenario="flight", seed=3, duration_s=10.0)).write(flight)
    run_here("fuse", flight, "-o", d / "att.csv")
    flight.unlink()  # the attitude CSV stays: an output of imucal's, not a recording
    return d


def _truth(path: Path) -> dict:
    import imucal

    return imucal.load(path).metadata["truth_params"]["noise_effective"]


NOISE_PARAMS = {"drift": [f"{s}_{t}_{a}" for s in ("accel", "gyro")
                          for t in ("noise_density", "random_walk") for a in "xyz"],
                "report": [f"noise.{s}_{t}.{a}" for s in ("accel", "gyro")
                           for t in ("white", "random_walk") for a in "xyz"]}


def _check_noise_outliers(command: str, doc: dict, fleet: Path) -> None:
    """Only the noisy board is flagged on a noise term, on every noise-density axis, and its
    estimates are ≈ 1.5× the others' as its truth is; no random walk is flagged (the same
    truth on every board)."""
    noisy = f"sim:seed {NOISY}"
    flagged = {(o["board"], o["parameter"]) for o in doc["outliers"]
               if o["parameter"] in NOISE_PARAMS[command]}
    density = [p for p in NOISE_PARAMS[command] if "random_walk" not in p]
    assert flagged == {(noisy, p) for p in density}, sorted(flagged)
    for o in doc["outliers"]:
        if o["parameter"] in density:
            assert o["robust_z"] > 10  # (x − median)/1σ, or /MAD where they spread wider
    truths = {seed: _truth(fleet / f"s{seed}.mcap") for seed in (*IDENTICAL, NOISY)}
    boards = {b["board"]: b["values"] for b in doc["boards"]}
    for p in density:
        sensor = "accel" if "accel" in p else "gyro"
        want = truths[NOISY][f"{sensor}_noise_density"] / np.median(
            [truths[s][f"{sensor}_noise_density"] for s in IDENTICAL])
        got = boards[noisy][p] / np.median([boards[f"sim:seed {s}"][p] for s in IDENTICAL])
        assert want == pytest.approx(1.5, rel=0.02) and got == pytest.approx(want, rel=0.05)
        for s in IDENTICAL:  # each identical board's estimate near its own truth
            truth = truths[s][f"{sensor}_noise_density"]
            assert boards[f"sim:seed {s}"][p] == pytest.approx(truth, rel=0.05)
    assert all(doc["statistics"][p]["z_from"] in ("sigma", "mad") for p in NOISE_PARAMS[command]
               if p in doc["statistics"])


def _batch(fleet: Path, *args: str) -> dict:
    r = run_here("batch", *args, "--workers", "0", "--json", check=False)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    return json.loads(r.stdout)


def _same(a: dict, b: dict) -> None:
    assert [r["file"] for r in a["results"]] == [r["file"] for r in b["results"]]
    assert a["values"] == b["values"] and a["outliers"] == b["outliers"]


def test_batch_drift_twice_over_its_folder(fleet):
    """`batch drift fleet -o fleet/summary.csv`, twice: the noise outliers are the noisy
    board's alone; the second run leaves out its first summary (and the attitude CSV), names
    them in `skipped`, and gives the same rows."""
    first = _batch(fleet, "drift", str(fleet), "-o", str(fleet / "summary.csv"))
    assert [Path(r["file"]).name for r in first["results"]] == [
        f"s{s}.mcap" for s in (*IDENTICAL, NOISY)]
    assert [Path(s["file"]).name for s in first["skipped"]] == ["att.csv"]
    _check_noise_outliers("drift", first, fleet)
    second = _batch(fleet, "drift", str(fleet), "-o", str(fleet / "summary.csv"))
    _same(first, second)
    assert {Path(s["file"]).name: s["kind"] for s in second["skipped"]} == {
        "att.csv": "an attitude CSV imucal wrote", "summary.csv": "a batch summary CSV"}
    assert "summary.csv" in second["notes"][0]
    # named explicitly, a summary is taken as given: a failed row (it holds no samples)
    r = run_here("batch", "drift", str(fleet / "summary.csv"), "--workers", "0", check=False)
    assert r.returncode == 1 and "lacks column" in r.stdout


def test_batch_report_twice_with_its_report_dir_inside_the_folder(fleet, tmp_path):
    """docs/batch.md's layout `--report-dir fleet/reports -o fleet/reports/index.html` inside
    the fleet folder, run twice: the second run failed every NAME.summary.csv the first wrote
    (exit 1); now both exit 0 with the same rows, and the noise outliers from the reports'
    summaries are floored by their `_sigma` rows (the finding's +13.9 and −9.8 are gone)."""
    d = tmp_path / "fleet"
    shutil.copytree(fleet, d)
    (d / "summary.csv").unlink(missing_ok=True)
    args = ("report", str(d), "--report-dir", str(d / "reports"), "-o",
            str(d / "reports" / "index.html"))
    first = _batch(d, *args)
    assert first["failed"] == 0 and len(first["results"]) == 4
    _check_noise_outliers("report", first, d)
    second = _batch(d, *args)
    assert second["failed"] == 0
    _same(first, second)
    kinds = {Path(s["file"]).name: s["kind"] for s in second["skipped"]}
    assert kinds == {"att.csv": "an attitude CSV imucal wrote",
                     **{f"s{s}.summary.csv": "a report's --summary CSV"
                        for s in (*IDENTICAL, NOISY)}}
