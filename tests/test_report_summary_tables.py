"""`report --summary` holds every number of the HTML report's tables, with its 1σ (finding
T12-6; docs/conventions.md §3.9): both files are parsed, each table cell is found in the
summary, and the summary's values are `drift --json`'s / `calibrate --json`'s to the digit."""

from __future__ import annotations

import csv
import html
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

ROOT = Path(__file__).resolve().parents[1]
G0 = 9.80665
DEG = 180 / math.pi


def html_tables(path: Path) -> dict[str, list[list[list[str]]]]:
    """Section id → its tables, each a list of rows (the header first) of cell texts."""
    text = path.read_text(encoding="utf-8")
    out: dict[str, list[list[list[str]]]] = {}
    for sid, body in re.findall(r'<section id="([^"]*)">(.*?)</section>', text, re.S):
        tables = []
        for t in re.findall(r"<table>(.*?)</table>", body, re.S):
            rows = [[html.unescape(c) for c in re.findall(r"<t[hd]>(.*?)</t[hd]>", r, re.S)]
                    for r in re.findall(r"<tr>(.*?)</tr>", t, re.S)]
            tables.append(rows)
        out[sid] = tables
    return out


def summary(path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    rows = list(csv.DictReader(path.open(newline="", encoding="utf-8")))
    assert list(rows[0]) == ["source", "table", "name", "axis", "value", "unit", "note"]
    return {(r["table"], r["name"], r["axis"]): r for r in rows}


def value(s: dict, table: str, name: str, axis: str = "") -> float:
    return float(s[(table, name, axis)]["value"])


def _report(tmp_path: Path, session: Path) -> tuple[dict, dict]:
    out, summ = tmp_path / "r.html", tmp_path / "r.summary.csv"
    run_here("report", session, "-o", out, "--summary", summ)
    return html_tables(out), summary(summ)


ULOG = ROOT.parent / "shared" / "data" / "flight_logs" / "sample_log_small.ulg"


@pytest.fixture(scope="module", params=["static.mcap", "ulog"])
def still(tmp_path_factory, request):
    """A still recording's report and `drift --json`: the repository's still session, and a PX4
    log whose accelerometer noise model is quantisation + white (the quantisation rows the
    summary lacked, finding T12-6)."""
    d = tmp_path_factory.mktemp("still")
    session = ROOT / "sample_logs" / "static.mcap" if request.param != "ulog" else ULOG
    if not session.exists():
        pytest.skip(f"{session} is not here (the shared data)")
    tables, s = _report(d, session)
    drift = json.loads(run_here("drift", session, "--json").stdout)
    return tables, s, drift


NOISE_LABELS = {"noise density": ("white", "noise_density"),
                "bias instability": ("bias_instability", "bias_instability"),
                "random walk": ("random_walk", "random_walk"),
                "quantisation": ("quantization", "quantization")}


def test_noise_table_every_term_with_its_sigma(still):
    """Every cell of the HTML noise table (noise density, bias instability, random walk,
    quantisation) is the summary's value in the table's format; each fitted term has its 1σ
    row, half the width of drift's 68 % interval; the values are drift --json's exactly."""
    tables, s, drift = still
    (noise,) = tables["allan"]
    assert noise[0][:4] == ["parameter (SI units)", "x", "y", "z"]
    seen = 0
    for row in noise[1:]:
        sensor, label = row[0].split(" ", 1)
        if label not in NOISE_LABELS:
            continue
        term, key = NOISE_LABELS[label]
        for i, (ax, cell) in enumerate(zip("xyz", row[1:4], strict=True)):
            r = s[("noise", f"{sensor}_{term}", ax)]
            js = drift[sensor][key][i]
            if cell == "—" or cell.startswith("≤"):
                assert r["value"] == "" and js is None
                if cell.startswith("≤"):  # the bound in the note, as drift gives it
                    ub = float(cell[2:])
                    m = re.search(r"at most ([0-9.e+-]+)", r["note"])
                    assert m and float(m.group(1)) == pytest.approx(ub, rel=5e-3)
                assert ("noise", f"{sensor}_{term}_sigma", ax) not in s
                continue
            v = float(r["value"])
            assert v == js  # to the digit
            assert f"{v:.3e}" == cell
            ci = drift[sensor]["noise_terms"][i]["terms"][term]["ci68"]
            sig = value(s, "noise", f"{sensor}_{term}_sigma", ax)
            assert sig == (ci[1] - ci[0]) / 2 and sig > 0
            assert s[("noise", f"{sensor}_{term}_sigma", ax)]["unit"] == r["unit"]
            seen += 1
    assert seen >= 9  # this recording: the white noise of every axis and most random walks
    assert {("noise", f"{n}_quantization", a) for n in ("accel", "gyro") for a in "xyz"} <= set(s)
    if drift["accel"]["quantization"][0] is not None:  # the log's: in the HTML and the summary
        assert value(s, "noise", "accel_quantization", "x") == drift["accel"]["quantization"][0]


def test_drift_table_clipped_means_and_trends_with_sigma(still):
    """The HTML's "Drift over time and against temperature" table: each clipped mean and each
    trend ± σ is in the summary (table `drift`), equal to drift --json's."""
    tables, s, drift = still
    (table,) = tables["drift"]
    units = {"gyro": (DEG, "deg/s"), "accel": (1e3 / G0, "mg")}
    rows = {r[0]: r[1:] for r in table[1:]}
    for sensor in ("gyro", "accel"):
        scale, unit = units[sensor]
        js = drift[sensor]
        for i, ax in enumerate("xyz"):
            m = value(s, "drift", f"{sensor}_clipped_mean", ax)
            assert m == js["clipped_mean"][i]
            assert value(s, "drift", f"{sensor}_clipped_mean_sigma", ax) == \
                js["clipped_mean_sigma"][i]
            assert rows[f"{sensor} clipped mean"][i] == f"{m * scale:.4f} {unit}"
            t = value(s, "drift", f"{sensor}_trend_per_hour", ax)
            assert t == js["drift_trend_per_hour"][i]
            e = s[("drift", f"{sensor}_trend_per_hour_sigma", ax)]["value"]
            want = js["drift_trend_sigma_per_hour"]
            if want is None or want[i] is None:
                assert e == ""
                assert rows[f"{sensor} trend per hour"][i] == f"{t * scale:.4f} {unit}"
            else:
                assert float(e) == want[i]
                assert rows[f"{sensor} trend per hour"][i] == \
                    f"{t * scale:.4f} ± {float(e) * scale:.4f} {unit}"


def test_calibration_tables_with_every_sigma_and_the_gyro_scale(tmp_path):
    """The calibration section's accelerometer and gyro tables (bias ± σ, scale error ± σ, the
    angles ± σ, the gyro's bias ± σ and scale error) are all in the summary, each equal to
    calibrate --json's."""
    session = ROOT / "sample_logs" / "multi_position.mcap"
    tables, s = _report(tmp_path, session)
    cal = json.loads(run_here("calibrate", session, "--json").stdout)
    accel, gyro = tables["calibration"]
    a = cal["accel"]
    for i, ax in enumerate("xyz"):
        b, bs = value(s, "calibration", "accel_bias", ax), \
            value(s, "calibration", "accel_bias_sigma", ax)
        assert (b, bs) == (a["bias"][i], a["bias_sigma"][i])
        assert accel[1][1 + i] == f"{b / G0 * 1e3:.2f} ± {bs / G0 * 1e3:.2f}"
        k, ks = value(s, "calibration", "accel_scale", ax), \
            value(s, "calibration", "accel_scale_sigma", ax)
        assert (k, ks) == (a["scale"][i], a["scale_sigma"][i])
        assert accel[2][1 + i] == f"{(k - 1) * 100:.3f} ± {ks * 100:.3f}"
        g, gs = value(s, "calibration", "gyro_bias", ax), \
            value(s, "calibration", "gyro_bias_sigma", ax)
        assert (g, gs) == (cal["gyro"]["bias"][i], cal["gyro"]["bias_sigma"][i])
        assert gyro[1][1 + i] == f"{g * DEG:.4f} ± {gs * DEG:.4f}"
        gk = value(s, "calibration", "gyro_scale", ax)
        assert gk == cal["gyro"]["scale"][i]
        assert gyro[2][1 + i] == f"{(gk - 1) * 100:.3f}"
    for i, name in enumerate(("alpha_yz", "alpha_zy", "alpha_zx")):
        v, vs = value(s, "calibration", name), value(s, "calibration", f"{name}_sigma")
        assert v == pytest.approx(a["angles_deg"][i], rel=1e-15)
        assert vs == pytest.approx(a["angles_sigma_deg"][i], rel=1e-15)
        assert accel[3][1 + i] == f"{v:.3f} ± {vs:.3f}"
    assert value(s, "calibration", "residual_rms_before") == a["residual_rms_before"]
    assert value(s, "calibration", "residual_rms_after") == a["residual_rms"]
    # the gyro's scale is a measured number (a multi-position capture fits the matrix)
    assert np.ptp([value(s, "calibration", "gyro_scale", ax) for ax in "xyz"]) > 1e-3


def test_sweep_table_with_its_time_constants(tmp_path):
    """The gain sweep's table (gain, score, T = K·dt/(1−K)) row by row in the summary."""
    tables, s = _report(tmp_path, ROOT / "sample_logs" / "flight.mcap")
    (table,) = tables["sweep"]
    assert table[0][2].startswith("T = K")
    for gain, score, tc in table[1:]:
        r = s[("sweep", f"complementary_gain={gain}", "")]
        assert f"{float(r['value']):.3f}" == score
        t = float(s[("sweep", f"complementary_gain={gain}_time_constant", "")]["value"])
        assert (tc == "∞" and math.isinf(t)) or f"{t:.3g}" == tc
    assert ("sweep", "complementary_best_score", "") in s
    assert ("sweep", "complementary_best_time_constant", "") in s
