"""The analysis commands' warnings and plausibility checks, against the simulator's truth:
a result that cannot be trusted says so (stderr and --json "warnings")."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, run_here

from imucal.analysis.drift import STILL_FACTOR, drift, motion_warning
from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import VQF_BIAS_CLIP_DPS, fuse_settings
from imucal.io.imu_data import ImuData
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate


def test_vqf_removes_the_preflight_bias_and_warns_at_its_limit(flight_session):
    """An uncalibrated MPU-6050 (gyro bias up to ±20 deg/s, VQF follows ±2): with the pre-flight
    bias removed first, as the other methods do, VQF's inclination is within 4° of the truth
    and its total bias estimate within 0.1 deg/s of the simulator's; without it the estimate
    sits at VQF's limit, the attitude is lost (> 15°) and a warning says so."""
    d = load_imu(flight_session)
    true_bias = np.asarray(d.truth_params["gyro_bias"])
    assert np.abs(np.degrees(true_bias)).max() > 5 * VQF_BIAS_CLIP_DPS  # the case at hand
    for m in ("vqf", "vqf-offline"):
        r = fuse(d, fuse_settings(m))
        assert inclination_rmse_deg(r.q, d.truth_q) < 4.0, m
        assert np.abs(np.degrees(r.bias[-1] - true_bias)).max() < 0.1, m
        assert any("pre-flight gyro bias removed" in n for n in r.notes), r.notes
        assert r.warnings == [], r.warnings
        raw = fuse(d, fuse_settings(m, initial_bias=False))
        assert inclination_rmse_deg(raw.q, d.truth_q) > 15.0, m
        assert len(raw.warnings) == 1 and "limit" in raw.warnings[0], raw.warnings
        assert "--calibration" in raw.warnings[0]


def test_fuse_json_carries_the_methods_warnings(flight_session):
    proc = run_here("fuse", flight_session, "--method", "vqf", "--json")
    obj = json.loads(proc.stdout)
    assert obj["warnings"] == [] and obj["inclination_rmse_deg"] < 4.0
    assert math.degrees(max(abs(x) for x in obj["gyro_bias_estimate"])) > VQF_BIAS_CLIP_DPS


def _arrays(name: str, acc, gyr, fs: float) -> ImuData:
    n = len(acc)
    return ImuData(np.arange(n) / fs, np.asarray(acc, float), np.asarray(gyr, float), None, fs,
                   "csv", name)


def test_drift_warns_a_session_moving_throughout(flight_session):
    """±60° manoeuvres from start to end: the largest 1 s variance is only ≈ 20× the median one
    (the old check, 100× the median, let it pass); against the sensor's noise floor it moved."""
    d = load_imu(flight_session)
    w = drift(d).warnings
    assert any("sensor moved" in x for x in w), w
    proc = run_here("drift", ROOT_SAMPLES / "flight.mcap", "--json")
    assert any("sensor moved" in x for x in json.loads(proc.stdout)["warnings"])


ROOT_SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.mark.parametrize("seed,dlpf,rate", [(1, 3, 100.0), (2, 0, 200.0), (3, 6, 50.0),
                                            (4, 1, 400.0)])
def test_drift_no_false_alarm_on_simulated_still_sessions(tmp_path, seed, dlpf, rate):
    p = tmp_path / "still.mcap"
    simulate(SimSettings(scenario="static", seed=seed, duration_s=40.0, dlpf_cfg=dlpf,
                         rate_hz=rate)).write(p)
    assert motion_warning(load_imu(p)) is None
    assert motion_warning(load_imu(ROOT_SAMPLES / "static.mcap")) is None


def _broad(name: str):
    from scipy.io import loadmat

    path = SHARED_DATA / "broad" / f"{name}.mat"
    if not path.exists():
        pytest.skip("shared BROAD data not present")
    m = loadmat(path)
    return m, float(np.squeeze(m["sampling_rate"]))


def test_drift_no_false_alarm_on_real_still_recordings():
    """Real sensors at rest (not MPU-6050s, so against its datasheet floor these are a test of
    the factor's margin): imu_tk's Xsens first 48 s, the six poses of the Ferraris session, the
    rests of BROAD trials; a BROAD trial as a whole (moving) is warned."""
    xs = SHARED_DATA / "imu_tk_xsens"
    if not xs.exists():
        pytest.skip("shared data not present")
    a = np.loadtxt(xs / "xsens_acc.mat")
    g = np.loadtxt(xs / "xsens_gyro.mat")
    m = a[:, 0] < 48.0
    assert motion_warning(_arrays("xsens", (a[m, 1:] - 32768) / 414.5,
                                  (g[m, 1:] - 32768) / 4775.0, 100.0)) is None
    fer = SHARED_DATA / "madlab_ferraris"
    rows = np.genfromtxt(fer / "example_ferraris_session.csv", delimiter=",", names=True)
    for k, v in json.loads((fer / "example_ferraris_session_list.json").read_text()).items():
        if k.endswith("rot"):
            continue
        r = rows[v["start"]:v["end"]]
        acc = np.c_[r["acc_x"], r["acc_y"], r["acc_z"]]
        gyr = np.radians(np.c_[r["gyr_x"], r["gyr_y"], r["gyr_z"]])
        assert motion_warning(_arrays(k, acc, gyr, 102.4)) is None, k
    for name in ("01_undisturbed_slow_rotation_A", "10_undisturbed_slow_translation_A",
                 "21_undisturbed_fast_combined"):
        mat, fs = _broad(name)
        rest = slice(int(fs), int(28 * fs))  # the trials start with ≥ 30 s at rest
        assert not np.squeeze(mat["movement"])[rest].any()
        assert motion_warning(_arrays(name, mat["imu_acc"][rest], mat["imu_gyr"][rest],
                                      fs)) is None, name
        whole = motion_warning(_arrays(name, mat["imu_acc"], mat["imu_gyr"], fs))
        assert whole is not None and f"{STILL_FACTOR:g}×" in whole, name


def test_preflight_json_has_the_warnings_stderr_gives(tmp_path):
    """docs/conventions.md §3: calibrate's --json always has "warnings", what stderr said."""
    ground = tmp_path / "ground.mcap"
    simulate(SimSettings(scenario="preflight", seed=2, duration_s=20.0)).write(ground)
    proc = run_here("calibrate", ground, "--method", "preflight", "--latitude", "50.45",
                   "--json")
    obj = json.loads(proc.stdout)
    assert "no --calibration given" in proc.stderr
    assert len(obj["warnings"]) == 1 and obj["warnings"][0].startswith("no --calibration given")
    assert "horizontal Earth rate" in obj["preflight"]["notes"][0]  # a note, not a warning
    # this board's calibration (multi_position.mcap is seed 2's board): its residual bias is
    # small, nothing to warn
    cal = tmp_path / "cal.json"
    run_here("calibrate", ROOT_SAMPLES / "multi_position.mcap", "--latitude", "50.45", "-o", cal)
    proc = run_here("calibrate", ground, "--method", "preflight", "--calibration", cal, "--json")
    obj = json.loads(proc.stdout)
    assert np.degrees(np.abs(obj["preflight"]["residual_bias"])).max() < 1.0
    assert obj["warnings"] == [] and "warning" not in proc.stderr


def test_preflight_with_another_boards_calibration_warns(tmp_path):
    """Session 4 T14: six_position.mcap is another board than seed 2's; its calibration
    leaves a residual gyro bias of tens of deg/s (beyond the MPU-6050's ±20 deg/s zero-rate
    tolerance), which fuse warns of: so does the pre-flight calibration, on stderr and in
    --json, since the file it writes keeps that board's matrices."""
    ground = tmp_path / "ground.mcap"
    simulate(SimSettings(scenario="preflight", seed=2, duration_s=20.0)).write(ground)
    cal = tmp_path / "cal.json"
    run_here("calibrate", ROOT_SAMPLES / "six_position.mcap", "-o", cal)
    proc = run_here("calibrate", ground, "--method", "preflight", "--calibration", cal, "--json")
    obj = json.loads(proc.stdout)
    worst = np.degrees(np.abs(obj["preflight"]["residual_bias"])).max()
    assert worst > 20.0  # the truth of this pairing: the other board's bias left in
    assert len(obj["warnings"]) == 1 and "another board's" in obj["warnings"][0]
    assert f"still {worst:.1f} deg/s" in obj["warnings"][0]
    assert "keeps its accelerometer part and gyro matrix" in proc.stderr


@pytest.mark.parametrize("seed", [-1, True, 1.5])
def test_simulator_refuses_a_bad_seed(seed):
    from imucal.errors import ImucalError

    with pytest.raises(ImucalError, match="non-negative integer"):
        SimSettings(seed=seed)


def test_simulate_and_demo_refuse_a_negative_seed(tmp_path):
    from conftest import assert_one_line_error

    out = tmp_path / "neg.mcap"
    assert_one_line_error(run_here("simulate", "static", "--duration", "5", "--seed", "-1",
                                  "-o", out, check=False), "seed", "non-negative")
    assert not out.exists()
    demo = tmp_path / "demo"
    proc = run_here("demo", "--seed", "-1", "-o", demo, check=False)
    assert_one_line_error(proc, "seed", "non-negative")
    assert not demo.exists()


def test_a_reference_covering_part_of_the_session_is_warned(tmp_path, flight_session):
    """The truth's first 10 %: fuse (and sweep, report) score it with a warning that names the
    fraction; the whole truth gives none; one that covers nothing is refused."""
    from conftest import assert_one_line_error

    csv, ref = tmp_path / "f.csv", tmp_path / "ref.csv"
    run_here("export", flight_session, "-o", csv, "--reference", ref)
    lines = ref.read_text().splitlines()
    n = len(lines) - 1
    part = tmp_path / "ref10.csv"
    part.write_text("\n".join(lines[: 1 + n // 10]) + "\n")
    # the quaternion filter: the complementary filter's own warning (the flight's attitudes
    # are beyond its small-angle form's) is not this test's
    proc = run_here("fuse", csv, "--method", "quaternion", "--reference", part, "--json")
    w = json.loads(proc.stdout)["warnings"]
    assert len(w) == 1 and "covers 10.0 % of the session" in w[0], w
    assert "covers 10.0 %" in proc.stderr
    assert json.loads(run_here("fuse", csv, "--method", "quaternion", "--reference", ref,
                              "--json").stdout)["warnings"] == []
    proc = run_here("report", csv, "--reference", part, "-o", tmp_path / "r.html")
    assert "covers 10.0 %" in proc.stderr
    late = tmp_path / "late.csv"  # the times in ms: past the session's end
    rows = [lines[0]] + [",".join([str(float(r.split(",")[0]) * 1000 + 1e5), *r.split(",")[1:]])
                         for r in lines[1:]]
    late.write_text("\n".join(rows) + "\n")
    assert_one_line_error(run_here("fuse", csv, "--reference", late, check=False),
                          "t must be in seconds", "milliseconds")
    past = tmp_path / "past.csv"  # in seconds, but after the session's end
    rows = [lines[0]] + [",".join([str(float(r.split(",")[0]) + 1e5), *r.split(",")[1:]])
                         for r in lines[1:]]
    past.write_text("\n".join(rows) + "\n")
    assert_one_line_error(run_here("fuse", csv, "--reference", past, check=False),
                          "no sample of the session", "seconds")


def _gyro_bias_z(tmp_path, seed: int):
    """The multi-position gyro bias against the simulator's truth at the calibration's
    reference temperature (the drawn bias + tempco × (T_ref − temp_ref_c), the bias at the
    capture's start, before its random walk), in units of the reported 1σ."""
    from imucal.analysis.calibrate import CalibrationSettings, calibrate

    p = tmp_path / f"mp{seed}.mcap"
    simulate(SimSettings(scenario="multi-position", seed=seed, poses=26,
                         samples_per_pose=400)).write(p)
    d = load_imu(p)
    r = calibrate(d, CalibrationSettings(latitude_deg=50.45, height_m=180.0))
    tp = d.truth_params
    truth = np.array(tp["gyro_bias"]) + np.array(tp["gyro_tempco"]) * (
        r.reference_temperature_c - tp["temp_ref_c"])
    return (r.gyro_bias - truth) / r.gyro_bias_sigma, r.gyro_bias_sigma


def test_gyro_bias_sigma_covers_its_error_over_seeds(tmp_path):
    """The tester's seeds 11–13 and three more (26 poses × 400 samples, random walk and
    warm-up as simulated by default): the 1σ was white noise only (≈ 0.009 mrad/s) against
    errors of 0.08–0.38 mrad/s (|z| up to 48, the bias' random walk over the 3.5 min capture);
    now it includes the wander seen between the poses and the horizontal Earth rate left in
    without --heading, and covers like a 1σ: none beyond 4σ, most within 1σ, and it is not
    inflated past use (below 0.5 mrad/s = 0.03 deg/s)."""
    zs, sig = zip(*[_gyro_bias_z(tmp_path, s) for s in (11, 12, 13, 20, 21, 22)], strict=True)
    z = np.concatenate(zs)
    inside = float(np.mean(np.abs(z) < 1.0))
    assert np.abs(z).max() < 4.0 and 0.45 < inside < 0.95, (inside, np.round(z, 1))
    assert np.max(sig) < 5e-4 and np.min(sig) > 2e-5, sig


def test_a_csv_with_time_in_milliseconds_is_refused(tmp_path, flight_session):
    """t in ms reads as 0.2 Hz over 10,000 s: slower than an MPU-6050 can run (≈ 3.9 Hz)."""
    from conftest import assert_one_line_error

    csv = tmp_path / "f.csv"
    run_here("export", flight_session, "-o", csv)
    lines = csv.read_text().splitlines()
    ms = tmp_path / "ms.csv"
    ms.write_text("\n".join([lines[0]] + [",".join([repr(float(r.split(",")[0]) * 1000),
                                                    *r.split(",")[1:]]) for r in lines[1:]]))
    for cmd in ("info", "drift", "fuse"):
        assert_one_line_error(run_here(cmd, ms, check=False), "seconds", "milliseconds",
                              "divide it by 1000")
    assert json.loads(run_here("info", csv, "--json").stdout)["rate_hz"] > 100


@pytest.fixture(scope="module")
def board_calibrations(tmp_path_factory) -> tuple[Path, Path]:
    """(own, other): the calibration of sample_logs/flight.mcap's board (seed 4, the same unit
    the flight simulates) and of another board's (sample_logs/multi_position.mcap, seed 2)."""
    d = tmp_path_factory.mktemp("boards")
    own, other = d / "own.json", d / "other.json"
    mp = d / "mp4.mcap"
    simulate(SimSettings(scenario="multi-position", seed=4, poses=26,
                         samples_per_pose=400)).write(mp)
    run_here("calibrate", mp, "-o", own)
    run_here("calibrate", ROOT_SAMPLES / "multi_position.mcap", "-o", other)
    return own, other


def test_another_boards_calibration_is_warned(board_calibrations):
    """sample_logs/flight.mcap (seed 4) with its own board calibrated (the same seed simulates
    the same unit): its still bias after --calibration is a fraction of a deg/s, no warning;
    with another board's calibration (sample_logs/multi_position.mcap, seed 2) ≈ 10 deg/s is
    left and warned, for the methods that remove the pre-flight bias and for those that do
    not. (A board whose bias happens to lie within 5 deg/s of this one's is not caught.)"""
    flight = ROOT_SAMPLES / "flight.mcap"
    own, other = board_calibrations
    for method in ("complementary", "vqf", "smoother"):
        ok = json.loads(run_here("fuse", flight, "--method", method, "--calibration", own,
                                "--json").stdout)
        # (the complementary filter's small-angle warning on a flight is not this test's)
        assert [x for x in ok["warnings"] if "outside what" not in x] == [], (method, ok)
        proc = run_here("fuse", flight, "--method", method, "--calibration", other, "--json")
        w = [x for x in json.loads(proc.stdout)["warnings"] if "outside what" not in x]
        assert len(w) == 1 and "another board's" in w[0] and "10.3 deg/s" in w[0], (method, w)
        assert "another board's" in proc.stderr
    from imucal.io.calibration_file import apply_calibration, read_calibration

    d = load_imu(flight)
    r = fuse(apply_calibration(d, read_calibration(own)), fuse_settings("complementary"))
    left = [n for n in r.notes if "pre-flight gyro bias removed" in n][0]
    assert max(abs(float(x)) for x in left.split("[")[1].split("]")[0].split(",")) < 1.0, left


def test_another_boards_calibration_is_warned_by_export_report_and_tempcal(tmp_path,
                                                                      board_calibrations):
    """Session 8 T8-16: fuse, drift and preflight warned another board's --calibration, but
    export wrote its corrected CSV, report its HTML and table, and tempcal merged this board's
    temperature model into that board's file without a word. The same check (the still gyro
    bias left after the file: the first rest's for export/report, the warm-up's fitted bias at
    the file's temperature for tempcal): sample_logs/flight.mcap (seed 4) with seed 2's
    calibration keeps 10.3 deg/s (as fuse says), with its own a fraction of a deg/s — warned
    only with the other, on stderr and in the HTML."""
    flight = ROOT_SAMPLES / "flight.mcap"
    own, other = board_calibrations
    warm = tmp_path / "warm4.mcap"
    simulate(SimSettings(scenario="warm-up", seed=4, duration_s=600.0)).write(warm)
    for cal, warned in ((own, False), (other, True)):
        runs = [("export", flight, "--calibration", cal, "-o", tmp_path / "x.csv"),
                ("report", flight, "--calibration", cal, "-o", tmp_path / "r.csv"),
                ("report", flight, "--calibration", cal, "-o", tmp_path / "r.html")]
        for args in runs:
            proc = run_here(*args, "--force")
            said = [x for x in proc.stderr.splitlines() if "another board's" in x]
            assert len(said) == int(warned), (args, proc.stderr)
            if warned:
                assert "still gyro bias is still 10.3 deg/s" in said[0], said
        html = (tmp_path / "r.html").read_text()
        assert ("probably another board" in html) is warned
        assert "applied (--calibration)" in html
        obj = json.loads(run_here("tempcal", warm, "--calibration", cal, "--json").stdout)
        said = [x for x in obj["warnings"] if "another board's" in x]
        assert len(said) == int(warned), obj["warnings"]
        if warned:
            m = re.search(r"gyro bias at [\d.]+ °C \(the file's temperature\) is still "
                          r"([\d.]+) deg/s", said[0])
            assert m and abs(float(m.group(1)) - 10.3) < 1.0, said
