"""fuse and sweep take an option of another method as an error, not silently (tester's F12):
``fuse --method vqf --gain 0.9`` would report VQF's attitude as if K = 0.9 had been used; the
sweep's advice is an option value fuse takes, and a best value at the grid's edge is warned;
``parameters.gain`` in fuse --json is null when --time-constant set the gain (F17)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, run_here

from imucal.analysis.fuse_settings import METHODS, inapplicable_parameters

FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.mark.parametrize(("method", "args", "flag"), [
    ("vqf", ["--gain", "0.9"], "--gain"),
    ("gyro", ["--tau", "5"], "--tau"),
    ("quaternion", ["--order", "1"], "--order"),
    ("smoother", ["--kinematics", "euler"], "--kinematics"),
    ("accel", ["--time-constant", "0.4"], "--time-constant"),
])
def test_fuse_refuses_another_methods_option(method, args, flag):
    proc = run_here("fuse", FLIGHT, "--method", method, *args, check=False)
    assert proc.returncode == 2
    assert f"{flag} does not apply to --method {method}" in proc.stderr, proc.stderr


@pytest.mark.parametrize(("method", "args"), [
    ("quaternion", ["--tau", "2"]), ("complementary", ["--gain", "0.97"]),
    ("compensation", ["--order", "1", "--time-constant", "4"]),
    ("gyro", ["--kinematics", "euler"]),
])
def test_fuse_takes_its_own_options(method, args):
    out = json.loads(run_here("fuse", FLIGHT, "--method", method, *args, "--json").stdout)
    assert out["method"] == method


def test_every_method_knows_its_parameters():
    for m in METHODS:
        assert inapplicable_parameters(m, set()) == []
    assert inapplicable_parameters("complementary", {"gain", "time_constant_s", "tau_s"}) == \
        ["tau_s"]


def test_gain_is_null_when_the_time_constant_set_it():
    p = json.loads(run_here("fuse", FLIGHT, "--time-constant", "0.2", "--json").stdout)
    assert p["parameters"]["gain"] is None and 0.9 < p["parameters"]["effective_gain"] < 1
    p = json.loads(run_here("fuse", FLIGHT, "--json").stdout)
    assert p["parameters"]["gain"] == 0.95


def test_sweep_refuses_another_methods_grid():
    proc = run_here("sweep", FLIGHT, "--method", "quaternion", "--gains", "0.9", check=False)
    assert proc.returncode == 2 and "--method quaternion sweeps --taus" in proc.stderr


def test_sweep_advice_is_an_option_fuse_takes_and_edges_are_warned():
    proc = run_here("sweep", FLIGHT, "--gains", "1")  # the gyro alone: T = ∞
    assert "fuse with --gain 1" in proc.stdout and "--time-constant inf" not in proc.stdout
    proc = run_here("sweep", FLIGHT, "--gains", "0.5,1")
    assert "grid's first (0.5)" in proc.stderr
    proc = run_here("sweep", FLIGHT, "--gains", "0.9,0.95,0.99")
    assert "use --time-constant" in proc.stdout


def test_sweep_json_repeats_the_warnings_fuse_gives():
    """Session 4, T1: ``sweep --json`` dropped the grid-edge warning (docs/conventions.md §3:
    the JSON repeats the warnings) and the sweep lacked fuse's small-angle warning for the same
    filter on the same data (14.2 % of the shipped flight beyond 30°), which makes its K = 0.667
    an artefact of the small-angle form."""
    proc = run_here("sweep", FLIGHT, "--gains", "0.5,0.9,0.98", "--json")
    out = json.loads(proc.stdout)
    assert out["best_gain"] == 0.5
    edge = "the best value is the grid's first (0.5): the optimum may lie beyond it; widen the " \
        "grid (--gains)"
    small = "14.2 % of the samples have roll or pitch beyond 30°"
    assert edge in out["warnings"] and any(small in w for w in out["warnings"]), out["warnings"]
    assert edge in proc.stderr and small in proc.stderr  # said on stderr in --json mode too
    fused = json.loads(run_here("fuse", FLIGHT, "--method", "complementary", "--json").stdout)
    assert [w for w in fused["warnings"] if small in w] == [w for w in out["warnings"]
                                                            if small in w]
    human = run_here("sweep", FLIGHT, "--gains", "0.5,0.9,0.98")
    assert small in human.stderr and edge in human.stderr


def test_sweep_carries_the_fits_no_rest_warning(tmp_path):
    """T1 re-test: the quaternion filter's "no rest to learn the gyro bias from" (fuse says it
    on the shipped flight's 5.5 … 17 s) is in the sweep too: it is why every τ scores 18–50°."""
    import dataclasses

    from imucal.io.imu_csv import write_imu_csv, write_reference_csv
    from imucal.io.load import load_imu

    data = load_imu(FLIGHT)
    a, b = 1098, 3399  # the tester's rows 1100 … 3400 of the exported CSV
    path, ref = tmp_path / "norest.csv", tmp_path / "norest.ref.csv"
    write_imu_csv(path, dataclasses.replace(data, t=data.t[a:b] - data.t[a], accel=data.accel[a:b],
                                            gyro=data.gyro[a:b], temp=data.temp[a:b]))
    write_reference_csv(ref, data.t[a:b] - data.t[a], data.truth_q[a:b])
    proc = run_here("sweep", path, "--method", "quaternion", "--taus", "0.5,2", "--reference",
                    ref, "--json")
    out = json.loads(proc.stdout)
    assert any("no rest in the recording to learn the gyro bias from" in w
               for w in out["warnings"]), out["warnings"]
    assert "no rest in the recording" in proc.stderr
    # the table names the reference it scores against, not "ground truth"
    human = run_here("sweep", path, "--method", "quaternion", "--taus", "0.5,2", "--reference",
                     ref)
    assert "quaternion sweep (against norest.ref.csv)" in human.stdout, human.stdout


@pytest.mark.parametrize("n", [1, 2, 199, 200, 201, 5999, 6000, 100_001])
def test_fuse_json_bias_has_at_most_200_points(n):
    """Session 4, T3: docs/conventions.md §3.5 says at most 200 points; the shipped flight's
    6000 samples gave 201 (a ceil(n/200) step and the last sample appended)."""
    import numpy as np

    from imucal.commands.fuse import _bias_json

    t = np.arange(n) / 200.0
    bias = np.column_stack([t, 2 * t, 3 * t])
    out = _bias_json(t, bias, bias + 1.0)
    assert out is not None and len(out["t_s"]) == len(out["estimate"]) == len(out["sigma"])
    assert len(out["t_s"]) == min(n, 200)
    assert out["t_s"][0] == 0.0 and out["t_s"][-1] == t[-1]  # the first and the last kept
    assert np.all(np.diff(out["t_s"]) > 0)
    assert np.allclose(np.array(out["estimate"])[:, 1], 2 * np.array(out["t_s"]))


def test_the_permanent_yaw_note_is_a_note_not_a_warning():
    """Session 4, T17: every fuse run printed "warning: yaw comes from the gyro alone …", a
    permanent property of 6-axis fusion, on the channel of the warnings that matter; it is a
    note in the summary (the JSON keeps it in yaw_note, out of warnings)."""
    proc = run_here("fuse", FLIGHT, "--method", "complementary")
    assert "yaw comes from the gyro alone" not in proc.stderr, proc.stderr
    assert "note: yaw comes from the gyro alone" in proc.stdout
    out = json.loads(run_here("fuse", FLIGHT, "--method", "complementary", "--json").stdout)
    assert "yaw comes from the gyro alone" in out["yaw_note"]
    assert not any("yaw comes from" in w for w in out["warnings"])


def test_accel_says_yaw_is_not_estimated_and_has_no_drift_figure(tmp_path):
    """Session 6 T6-10: the accelerometer method reads no gyro: its yaw is 0 on every row (not
    integrated, not drifting), and "gyro minus the rates its attitude implies" is the whole
    turn about the vertical, not a drift: no line, null in --json (the key is kept)."""
    att = tmp_path / "att.csv"
    proc = run_here("fuse", FLIGHT, "--method", "accel", "-o", str(att))
    assert "note: yaw is not estimated (0): the accelerometer gives roll and pitch only" \
        in proc.stdout, proc.stdout
    assert "yaw comes from the gyro" not in proc.stdout and "drift" not in proc.stdout
    yaw = np.loadtxt(att, delimiter=",", skiprows=1, usecols=3)
    assert np.abs(yaw).max() < 1e-9  # what the note says, on every row
    out = json.loads(run_here("fuse", FLIGHT, "--method", "accel", "--json").stdout)
    assert "inflight_drift" in out and out["inflight_drift"] is None
    assert out["yaw_note"].startswith("yaw is not estimated (0)")


def test_gyro_drift_figure_is_the_removed_bias_and_says_so():
    """Session 6 T6-10: the gyro method integrates the gyro less its pre-flight bias, so its
    in-flight drift is that bias by construction: the figure equals gyro_bias_estimate and the
    human line says so."""
    out = json.loads(run_here("fuse", FLIGHT, "--method", "gyro", "--json").stdout)
    assert np.allclose(out["inflight_drift"]["mean"], out["gyro_bias_estimate"], atol=1e-6)
    proc = run_here("fuse", FLIGHT, "--method", "gyro")
    assert "by construction the pre-flight bias it removed" in proc.stdout, proc.stdout


PRE_FLIGHT = ("gyro", "complementary", "compensation")


def no_rest_csv(tmp_path):
    """The shipped flight from 5.5 s on (its still start cut off): no rest to take a pre-flight
    bias from."""
    import dataclasses

    from imucal.io.imu_csv import write_imu_csv
    from imucal.io.load import load_imu

    data = load_imu(FLIGHT)
    a, b = 1098, 3399
    path = tmp_path / "norest.csv"
    write_imu_csv(path, dataclasses.replace(data, t=data.t[a:b] - data.t[a], accel=data.accel[a:b],
                                            gyro=data.gyro[a:b], temp=data.temp[a:b]))
    return path


@pytest.mark.parametrize("method", PRE_FLIGHT)
def test_no_pre_flight_rest_is_no_bias_estimate(tmp_path, method):
    """The methods that learn no bias of their own: without a pre-flight rest their summary
    says none (the gyro method's said "gyro bias estimate at the end: [0.0, 0.0, 0.0]") and
    --json's gyro_bias_estimate and gyro_bias are null (not zeros: docs/conventions.md §3.5,
    the keys kept); a filter that estimates one still prints it."""
    path = no_rest_csv(tmp_path)
    proc = run_here("fuse", path, "--method", method)
    assert "gyro bias estimate at the end" not in proc.stdout, proc.stdout
    assert "gyro bias estimate: none (no pre-flight rest" in proc.stdout, proc.stdout
    out = json.loads(run_here("fuse", path, "--method", method, "--json").stdout)
    assert {"gyro_bias_estimate", "gyro_bias"} <= out.keys()
    assert out["gyro_bias_estimate"] is None and out["gyro_bias"] is None
    assert "no pre-flight gyro bias removed" in " ".join(out["notes"])
    proc = run_here("fuse", FLIGHT, "--method", "quaternion")
    assert "gyro bias estimate at the end: [" in proc.stdout, proc.stdout


def test_a_flight_log_without_a_rest_has_no_gyro_bias_estimate():
    """The same on a real flight log that does not start still (ArduPilot's test.BIN)."""
    log = ROOT.parent / "shared" / "data" / "flight_logs" / "test.BIN"
    if not log.exists():
        pytest.skip("shared flight logs not present")
    for method in PRE_FLIGHT:
        out = json.loads(run_here("fuse", log, "--method", method, "--json").stdout)
        assert out["gyro_bias_estimate"] is None and out["gyro_bias"] is None, method


@pytest.mark.parametrize("method", PRE_FLIGHT)
def test_the_estimate_is_the_pre_flight_bias_removed(method):
    """A bias subtracted is an estimate: on the sample flight (still for its first 5 s) the
    gyro, complementary and compensation methods' gyro_bias_estimate is the pre-flight bias
    they subtracted (the one in their notes), constant over gyro_bias, and it is the
    simulator's drawn bias (the raw session: −5.21/18.76/17.16 deg/s) to 0.02 deg/s (the
    Earth's rate, 0.004 deg/s, and the noise of a 5 s mean are all that is left). The three
    subtract the same bias, so they report the same estimate."""
    import numpy as np

    from imucal.io.load import load_imu

    out = json.loads(run_here("fuse", FLIGHT, "--method", method, "--json").stdout)
    est = np.array(out["gyro_bias_estimate"])
    truth = np.array(load_imu(FLIGHT).truth_params["gyro_bias"])
    assert np.all(np.abs(est - truth) < np.radians(0.02)), np.degrees(est - truth)
    assert f"pre-flight gyro bias removed: {np.round(np.degrees(est), 4).tolist()} deg/s" in \
        out["notes"], out["notes"]
    gb = out["gyro_bias"]
    assert gb["units"] == "rad/s" and gb["sigma"] is None
    assert np.array_equal(np.array(gb["estimate"]), np.tile(est, (len(gb["t_s"]), 1)))
    assert gb["final"] == out["gyro_bias_estimate"]
    gyro = json.loads(run_here("fuse", FLIGHT, "--method", "gyro", "--json").stdout)
    assert out["gyro_bias_estimate"] == gyro["gyro_bias_estimate"]
    proc = run_here("fuse", FLIGHT, "--method", method)
    shown = np.round(np.degrees(est), 4).tolist()
    assert f"gyro bias estimate: the pre-flight one it removed, constant: {shown}" in \
        proc.stdout, proc.stdout


def test_sweeps_refusal_names_the_input(tmp_path):
    """Session 7 T7-10: `sweep two.csv` (no truth, no rest) refused without naming the input,
    which contract §3 asks of every error."""
    from conftest import assert_one_line_error

    full = tmp_path / "full.csv"
    run_here("export", FLIGHT, "-o", full)
    two = tmp_path / "two.csv"
    two.write_text("".join(full.read_text().splitlines(keepends=True)[:3]))
    proc = run_here("sweep", str(two), check=False)
    assert_one_line_error(proc, f"{two}: too few quasi-static intervals after motion for the "
                          "reference-free score; give --reference")
