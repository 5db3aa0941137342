"""Temperature calibration (issue 15): the fit against the simulator's bias(T), a held-out warm-up
of the same unit, the calibration file's temperature model applied per sample, the ArduPilot
and PX4 exports evaluated with each firmware's own correction formula, refusals, the warm-up
scenario and the guided warm-up capture."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import SHARED_DATA, assert_one_line_error, make_session, run_here

from imucal.algo.temperature_model import (
    TemperatureFitSettings,
    bin_by_temperature,
    fit_temperature_model,
    shift_polynomial,
)
from imucal.analysis.tempcal import tempcal
from imucal.io.calibration_file import apply_calibration, read_calibration
from imucal.io.imu_csv import read_imu_csv, write_imu_csv
from imucal.io.load import load_imu
from imucal.sim.sensor_model import NoiseSettings
from imucal.sim.simulator import SimSettings, WarmupSettings, simulate

G0 = 9.80665
DATASHEET = NoiseSettings(accel_random_walk=0.0, gyro_random_walk=0.0)
"""The datasheet's noise (white noise at its densities); no bias random walk."""
FRD = np.array([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def warm(sim_dir):
    """12 → 48 °C in 15 minutes at 100 Hz."""
    return make_session(sim_dir, "warm", scenario="warm-up", seed=21, duration_s=900.0,
                        noise=DATASHEET)


@pytest.fixture(scope="module")
def held_out(sim_dir):
    """The same unit warming again, from 14 to 46 °C along another curve, with fresh noise."""
    return make_session(sim_dir, "warm2", scenario="warm-up", seed=21, duration_s=600.0,
                        noise=DATASHEET, warmup=WarmupSettings(start_c=14.0, end_c=46.0,
                                                               tau_s=120.0, run=1))


@pytest.fixture(scope="module")
def static_cal(tmp_path_factory):
    """A multi-position calibration (format /1) made at 25 °C, with bias and a full matrix."""
    p = tmp_path_factory.mktemp("cal") / "static.json"
    m_a = [[1.01, 0.0, 0.0], [0.004, 0.99, 0.0], [-0.003, 0.002, 1.02]]
    m_g = [[0.98, 0.01, -0.02], [0.005, 1.01, 0.0], [0.0, -0.01, 1.0]]
    p.write_text(json.dumps({
        "format": "imucal-calibration/1", "model": "corrected = matrix @ (measured - bias)",
        "gravity": 9.81, "accel": {"bias": [0.2, -0.3, 0.5], "matrix": m_a},
        "gyro": {"bias": [0.01, -0.02, 0.03], "matrix": m_g},
        "temperature_c": {"mean": 25.0, "min": 24.8, "max": 25.2}, "poses": 26}))
    return p


@pytest.fixture(scope="module")
def exported(warm, static_cal, tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    paths = {"cal": out / "cal.json", "ap": out / "tcal.parm", "px4": out / "thermal.params"}
    proc = run_here("tempcal", warm, "--calibration", static_cal, "-o", paths["cal"],
                   "--ardupilot", paths["ap"], "--px4", paths["px4"], "--px4-accel-id", "2490378",
                   "--px4-gyro-id", "2490379")
    return paths, proc


def spread_1c(temp, values):
    """Bias spread of a still recording: largest minus smallest mean in 1 °C bins."""
    b = bin_by_temperature(temp, values, width_c=1.0, min_samples=50)
    return np.ptp(b.value, axis=0)


# ------------------------------------------------------------------ accuracy on simulated truth
def test_fit_matches_truth_across_the_range(warm):
    data = load_imu(warm)
    r = tempcal(data)
    lo, hi = r.valid_range_c
    assert lo < 12.3 and hi > 47.7
    gyro_err = np.degrees(max(r.truth["gyro"]))
    accel_err = max(r.truth["accel"]) / G0 * 1e3
    assert gyro_err < 0.01, gyro_err  # deg/s
    assert accel_err < 1.0, accel_err  # mg
    # the truth is cubic: the data choose order 3 where the cubic term is visible
    assert all(2 <= o <= 4 for o in r.gyro.orders + r.accel.orders), (r.gyro.orders,
                                                                      r.accel.orders)


def test_held_out_warm_up_spread_falls_by_90_percent(warm, held_out):
    cal = tempcal(load_imu(warm)).calibration()
    data = load_imu(held_out)
    corrected = apply_calibration(data, cal)
    for raw, cor in ((data.gyro, corrected.gyro), (data.accel, corrected.accel)):
        before = spread_1c(data.temp, raw)
        after = spread_1c(data.temp, cor)
        assert np.all(after <= 0.1 * before), (before, after)


def test_combined_with_a_static_calibration_keeps_it(exported, static_cal):
    paths, _ = exported
    d = json.loads(paths["cal"].read_text())
    s = json.loads(static_cal.read_text())
    assert d["format"] == "imucal-calibration/2" and d["poses"] == 26
    assert d["accel"]["bias"] == s["accel"]["bias"] and d["gyro"]["matrix"] == s["gyro"]["matrix"]
    assert d["reference_temperature_c"] == 25.0
    tm = d["temperature_model"]
    assert len(tm["accel"]["coefficients"]) == 3 and tm["valid_range_c"][0] < 13
    cal = read_calibration(paths["cal"])
    # at the reference temperature the file corrects exactly as the static calibration did
    a = np.array([[0.1, 0.2, 9.7]])
    static = read_calibration(static_cal)
    assert np.allclose(cal.apply_accel(a, np.array([25.0])), static.apply_accel(a), atol=1e-12)
    assert not np.allclose(cal.apply_accel(a, np.array([45.0])), static.apply_accel(a),
                           atol=1e-4)


# ------------------------------------------------------------------ exports, firmware formulas
def _parm(path):
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            k, v = line.split()
            out[k] = float(np.float32(v))  # the autopilot stores float32
    return out


def _qgc(path):
    out = {}
    for line in path.read_text().splitlines():
        if line and not line.startswith("#"):
            veh, comp, name, value, kind = line.split("\t")
            out[name] = int(value) if kind == "6" else float(np.float32(value))
    return out


def ardupilot_correct(v_frd, temp, p, tag, imu=1, early=False, caltemp=None):
    """ArduPilot's documented INS_TCAL correction: v −= P(T − 35) − P(CALTEMP − 35) with
    P(x) = (c1·x + c2·x² + c3·x³)·1e−6, T and CALTEMP constrained to TMIN … TMAX. ``early``:
    the first firmware with temperature learning, which corrected about (TMIN + TMAX)/2
    (AP_InertialSensor_tempcal.cpp, correct_sensor, ArduPilot commit 095c606d)."""
    pre = f"INS_TCAL{imu}_"
    c = np.array([[p[f"{pre}{tag}{k}_{ax}"] for ax in "XYZ"] for k in (1, 2, 3)])  # 3 × 3 axes

    def poly(x):
        x = np.asarray(x, float)[..., None]
        return (c[0] + (c[1] + c[2] * x) * x) * x * 1e-6

    tmin, tmax = p[f"{pre}TMIN"], p[f"{pre}TMAX"]
    caltemp = p[f"INS_{tag}{imu}_CALTEMP"] if caltemp is None else caltemp
    ref = 0.5 * (tmin + tmax) if early else 35.0
    t = np.clip(temp, tmin, tmax)
    return v_frd - (poly(t - ref) - poly(np.clip(caltemp, tmin, tmax) - ref))


def px4_correct(v_frd, temp, p, tag, inst=0):
    """PX4's documented thermal compensation: offset = X0 + X1·dT + X2·dT² + X3·dT³,
    dT = T − TREF with T limited to TMIN … TMAX; the offset is subtracted."""
    pre = f"TC_{tag}{inst}_"
    x = np.array([[p[f"{pre}X{k}_{i}"] for i in range(3)] for k in range(4)])
    t = np.asarray(temp, float)
    dt = np.where(t > p[f"{pre}TMAX"], p[f"{pre}TMAX"] - p[f"{pre}TREF"],
                  np.where(t < p[f"{pre}TMIN"], p[f"{pre}TMIN"] - p[f"{pre}TREF"],
                           t - p[f"{pre}TREF"]))[..., None]
    return v_frd - (x[0] + x[1] * dt + x[2] * dt ** 2 + x[3] * dt ** 3)


def _cases(warm):
    """The warm-up's own samples, and a synthetic sweep 0 … 60 °C (beyond the valid range)."""
    d = load_imu(warm)
    yield d.accel, d.gyro, d.temp
    t = np.linspace(0.0, 60.0, 601)
    yield np.tile([0.3, -0.2, 9.81], (t.size, 1)), np.tile([0.05, -0.04, 0.02], (t.size, 1)), t


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_export_reproduces_imucal_correction(exported, warm, firmware):
    paths, _ = exported
    cal = read_calibration(paths["cal"])
    if firmware == "ardupilot":
        p = _parm(paths["ap"])
        assert p["INS_TCAL1_ENABLE"] == 1 and p["INS_ACC1_CALTEMP"] == 25.0
        correct = {"accel": lambda v, t: ardupilot_correct(v, t, p, "ACC"),
                   "gyro": lambda v, t: ardupilot_correct(v, t, p, "GYR")}
    else:
        p = _qgc(paths["px4"])
        assert p["TC_A_ENABLE"] == 1 and p["TC_G_ENABLE"] == 1
        assert p["TC_A0_ID"] == 2490378 and p["TC_G0_ID"] == 2490379
        correct = {"accel": lambda v, t: px4_correct(v, t, p, "A"),
                   "gyro": lambda v, t: px4_correct(v, t, p, "G")}
    for accel, gyro, temp in _cases(warm):
        # the firmware works in FRD (docs/conventions.md §2); then the static part as imucal's
        a_fw = correct["accel"](accel * FRD, temp) * FRD
        g_fw = correct["gyro"](gyro * FRD, temp) * FRD
        a_fw = (a_fw - cal.accel_bias) @ cal.accel_matrix.T
        g_fw = (g_fw - cal.gyro_bias) @ cal.gyro_matrix.T
        assert np.max(np.abs(a_fw - cal.apply_accel(accel, temp))) < 1e-6
        assert np.max(np.abs(g_fw - cal.apply_gyro(gyro, temp))) < 1e-6


def test_export_needs_a_cubic_at_most(warm, tmp_path):
    proc = run_here("tempcal", warm, "--order", "4", "--ardupilot", tmp_path / "a.parm",
                   check=False)
    assert_one_line_error(proc, "cubic", "--order 3")
    assert not (tmp_path / "a.parm").exists()


def test_tempcal_alone_json_and_files(warm, tmp_path):
    proc = run_here("tempcal", warm, "-o", tmp_path / "t.json", "--json",
                   "--ardupilot", tmp_path / "t.parm")
    obj = json.loads(proc.stdout)
    assert obj["format"] == "imucal-calibration/2"
    assert np.degrees(max(obj["truth_max_error"]["gyro"])) < 0.01
    lo, hi = obj["temperature_model"]["valid_range_c"]
    assert obj["reference_temperature_c"] == pytest.approx((lo + hi) / 2)
    text = (tmp_path / "t.parm").read_text()
    values = [ln for ln in text.splitlines() if not ln.startswith("#")]
    assert not any("CALTEMP" in ln for ln in values) and "CALTEMP" in text  # a comment only
    assert len(values) == 21
    # tempcal alone: the gyro's absolute bias at T_ref is the file's gyro bias
    d = load_imu(warm)
    cal = read_calibration(tmp_path / "t.json")
    g = cal.apply_gyro(d.gyro, d.temp)
    earth = np.linalg.norm(d.truth_params["earth_rate_enu"])
    assert np.all(np.abs(g.mean(axis=0)) < earth + np.radians(0.005))


def test_json_warnings_name_a_damaged_input_then_the_fit(warm, tmp_path):
    cut = tmp_path / "cut.mcap"
    raw = warm.read_bytes()
    cut.write_bytes(raw[: len(raw) * 3 // 4])
    proc = run_here("tempcal", cut, "-o", tmp_path / "t.json", "--json")
    obj = json.loads(proc.stdout)
    assert "cut short" in obj["warnings"][0] and "imucal repair" in obj["warnings"][0]
    assert obj["warnings"][0] in proc.stderr
    assert obj["warnings"][1:] == obj["temperature_model"].get("warnings", [])
    # the calibration file keeps the fit's warnings only: the damage is the input's, not the fit's
    written = json.loads((tmp_path / "t.json").read_text())
    assert "warnings" not in written
    assert written["temperature_model"].get("warnings", []) == obj["warnings"][1:]


# ------------------------------------------------------------------ --calibration everywhere
def test_export_calibration_writes_corrected_samples(exported, held_out, tmp_path):
    paths, _ = exported
    out = tmp_path / "corrected.csv"
    proc = run_here("export", held_out, "--calibration", paths["cal"], "-o", out)
    assert "valid range" not in proc.stderr
    got = read_imu_csv(out)
    want = apply_calibration(load_imu(held_out), read_calibration(paths["cal"]))
    assert np.allclose(got.accel, want.accel, rtol=0, atol=1e-7)
    assert np.allclose(got.gyro, want.gyro, rtol=0, atol=1e-9)
    raw = load_imu(held_out)
    assert np.all(spread_1c(got.temp, got.gyro) <= 0.1 * spread_1c(raw.temp, raw.gyro))


def test_outside_the_valid_range_is_clamped_with_a_warning(exported, sim_dir):
    paths, _ = exported
    hot = make_session(sim_dir, "hot", scenario="warm-up", seed=21, duration_s=120.0,
                       noise=DATASHEET, warmup=WarmupSettings(start_c=40.0, end_c=60.0, run=2))
    proc = run_here("drift", hot, "--calibration", paths["cal"], "--json")
    json.loads(proc.stdout)  # stdout stays one JSON object
    assert "outside the temperature model's valid range" in proc.stderr
    cal = read_calibration(paths["cal"])
    hi = cal.temperature.valid_range_c[1]
    a = np.array([[0.0, 0.0, 9.8]])
    assert np.array_equal(cal.apply_accel(a, np.array([58.0])), cal.apply_accel(a, np.array([hi])))


def test_format_1_files_still_apply_static_only(static_cal, warm):
    cal = read_calibration(static_cal)
    assert cal.temperature is None and cal.reference_temperature_c == 25.0
    d = load_imu(warm)
    c = apply_calibration(d, cal)
    assert np.allclose(c.accel, (d.accel - cal.accel_bias) @ cal.accel_matrix.T)


def test_bad_temperature_model_is_one_line(exported, warm, tmp_path):
    paths, _ = exported
    d = json.loads(paths["cal"].read_text())
    d["temperature_model"]["gyro"]["coefficients"] = [[1, 2], [3]]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    assert_one_line_error(run_here("drift", warm, "--calibration", bad, check=False),
                          "coefficients")
    d = json.loads(paths["cal"].read_text())
    del d["reference_temperature_c"], d["temperature_c"]
    bad.write_text(json.dumps(d))
    assert_one_line_error(run_here("export", warm, "--calibration", bad, "-o",
                                  tmp_path / "x.csv", check=False), "reference_temperature_c")


# ------------------------------------------------------------------ refusals
def test_refuses_a_small_span(sim_dir):
    still = make_session(sim_dir, "tc_still", scenario="static", seed=4, duration_s=60.0)
    assert_one_line_error(run_here("tempcal", still, check=False), "10 °C", "warm")


def test_refuses_no_temperature_channel(warm, tmp_path):
    d = load_imu(warm)
    d.temp = None
    p = tmp_path / "notemp.csv"
    write_imu_csv(p, d)
    assert_one_line_error(run_here("tempcal", p, check=False), "no temperature channel",
                          "temp column")


@pytest.mark.skipif(not (SHARED_DATA / "flight_logs").exists(), reason="needs ../shared/data")
def test_flight_logs_are_inputs():
    """A PX4 log's sensor_accel temperature is read; this one barely warms: refused."""
    logs = SHARED_DATA / "flight_logs"
    proc = run_here("tempcal", logs / "sample_log_small.ulg", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]  # after the log's own damage warning
    assert last.startswith("imucal: error:") and "only 0.3 °C" in last and "10 °C" in last
    assert_one_line_error(run_here("tempcal", logs / "sample_appended_multiple.ulg",
                                  check=False), "sensor_combined: it logs no temperature",
                          "--topic", "imucal info")
    # a source whose temperature field reads 0.0 throughout is worded as not logged, and the
    # advice is not the very source read (tester's F17)
    tagged = logs / "sample_logging_tagged_and_default_params.ulg"
    proc = run_here("tempcal", tagged, "--topic", "sensor_accel", "--imu", "0", check=False)
    last = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 2 and "PX4: --topic sensor_accel" not in last, last
    assert "sensor_accel" in last and ("not logged" in last or "no temperature" in last), last


def test_refuses_motion(warm, tmp_path):
    d = load_imu(warm)
    i = np.arange(d.n // 2, d.n // 2 + int(30 * d.rate_hz))  # 30 s turned over on its side
    d.accel[i] = d.accel[i][:, [2, 1, 0]]
    p = tmp_path / "moved.csv"
    write_imu_csv(p, d)
    assert_one_line_error(run_here("tempcal", p, check=False), "moved", "still")


def test_a_knock_is_left_out(warm):
    d = load_imu(warm)
    i = np.arange(d.n // 3, d.n // 3 + 20)
    d.gyro[i] += np.radians(30.0)
    d.accel[i] += 3.0
    r = tempcal(d)
    assert r.motion_s > 0 and any("motion left out" in w for w in r.warnings)
    assert np.degrees(max(r.truth["gyro"])) < 0.01


# ------------------------------------------------------------------ the numerics
def test_polynomial_shift_is_exact():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(3, 4))
    d = shift_polynomial(c, 7.5)
    x = rng.uniform(-20, 20, 50)
    for i in range(3):
        assert np.allclose(np.polynomial.polynomial.polyval(x, c[i]),
                           np.polynomial.polynomial.polyval(x - 7.5, d[i]), rtol=1e-12)


@pytest.mark.parametrize("truth_order", [1, 2, 3, 5])
def test_order_is_chosen_by_the_data(truth_order):
    rng = np.random.default_rng(truth_order)
    t = np.sort(rng.uniform(10, 50, 60_000))
    x = (t - 30) / 20
    coef = {1: [0, 1], 2: [0, 1, 0.6], 3: [0, 1, 0.5, 0.8], 5: [0, 1, 0.5, 0.8, 0.6, -0.9]}
    y = np.polynomial.polynomial.polyval(x, coef[truth_order])[:, None] * [1, 0.5, -2]
    y = y + rng.normal(0, 0.05, y.shape)
    fit = fit_temperature_model(t, y)
    assert fit.orders == [truth_order] * 3
    grid = np.linspace(10.5, 49.5, 100)
    truth = np.polynomial.polynomial.polyval((grid - 30) / 20, coef[truth_order])[:, None] * \
        [1, 0.5, -2]
    assert np.max(np.abs(fit.model.evaluate(grid) - truth)) < 0.01


def test_outlier_bins_are_rejected():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(10, 50, 60_000))
    truth = 0.02 * (t - 30) + 1e-4 * (t - 30) ** 3
    y = truth + rng.normal(0, 0.01, t.size)
    bad = (t > 20) & (t < 21.5)  # a transient: every sample of three bins off by 0.5
    y[bad] += 0.5
    fit = fit_temperature_model(t, np.stack([y, y, y], axis=1))
    assert np.count_nonzero(fit.axes[0].weights == 0) >= 3
    grid = np.linspace(11, 49, 50)
    assert np.max(np.abs(fit.model.evaluate(grid)[:, 0] - (0.02 * (grid - 30) + 1e-4 *
                                                            (grid - 30) ** 3))) < 0.005


def test_a_lingering_warm_up_is_not_weighted_by_time():
    """Bins, not samples: ten times as many samples near the final temperature (a slow
    approach) do not change the fit."""
    rng = np.random.default_rng(4)
    t = rng.uniform(10, 50, 40_000)
    extra = rng.uniform(45, 50, 400_000)
    f = np.sin  # not a polynomial: a misfit would move towards the heavy end if weighted by time
    s = TemperatureFitSettings(order=3)
    a = fit_temperature_model(t, np.stack([f(t / 10)] * 3, axis=1), s)
    tb = np.concatenate([t, extra])
    b = fit_temperature_model(tb, np.stack([f(tb / 10)] * 3, axis=1), s)
    grid = np.linspace(11, 49, 50)
    assert np.max(np.abs(a.model.evaluate(grid) - b.model.evaluate(grid))) < 2e-3
    # a per-sample least-squares fit of the same data is pulled towards the heavy end
    per_sample = np.polynomial.polynomial.polyfit(tb - 30, f(tb / 10), 3)
    ps = np.polynomial.polynomial.polyval(grid - 30, per_sample)
    assert np.max(np.abs(ps - a.model.evaluate(grid)[:, 0])) > 5 * np.max(
        np.abs(a.model.evaluate(grid) - b.model.evaluate(grid)))


# ------------------------------------------------------------------ the simulator's warm-up
def test_warm_up_scenario_profile_and_same_unit():
    s = SimSettings(scenario="warm-up", seed=5, duration_s=60.0, noise=DATASHEET)
    a, b = simulate(s), simulate(replace(s, warmup=WarmupSettings(run=1)))
    ta, tb = a.truth_params(), b.truth_params()
    assert ta["temperature_model"]["gyro"] == tb["temperature_model"]["gyro"]
    assert ta["accel_bias"] == tb["accel_bias"]
    # same unit as the static scenario with this seed (errors drawn first, from the seed)
    st = simulate(SimSettings(scenario="static", seed=5, duration_s=60.0)).truth_params()
    assert st["gyro_bias"] == ta["gyro_bias"] and st["accel_T"] == ta["accel_T"]
    ra = np.concatenate([blk.raw for blk in a.blocks()])
    rb = np.concatenate([blk.raw for blk in b.blocks()])
    assert not np.array_equal(ra, rb)
    temp = ra[:, 3] / 340.0 + 36.53
    assert abs(temp[:3].mean() - 12.0) < 0.05 and abs(temp[-3:].mean() - 48.0) < 0.05
    c = np.asarray(ta["temperature_model"]["gyro"])
    assert np.all(np.abs(c[:, 2:]) > 0) and c.shape == (3, 4)


def test_scale_tempco_is_in_the_truth():
    s = SimSettings(scenario="warm-up", seed=5, duration_s=10.0,
                    warmup=WarmupSettings(scale_tempco_ppm_per_c=100.0))
    tm = simulate(s).truth_params()["temperature_model"]
    assert 0 < max(map(abs, tm["accel_scale_tempco_per_c"])) <= 1e-4


# ------------------------------------------------------------------ guided warm-up capture
def test_guided_warm_up_stops_at_the_span(tmp_path):
    from imucal.device import capture as cap
    from imucal.device.sources import SimSource

    src = SimSource(SimSettings(scenario="warm-up", seed=2, duration_s=60.0), speed=100.0)
    stats, tracker = cap.warm_up(src, tmp_path / "w.mcap",
                                 cap.WarmupCaptureSettings(target_span_c=15.0))
    assert "span" in stats.ended_by and tracker.span_c >= 15.0
    assert tracker.rate_c_per_min > 10.0  # 36 °C in a minute, at the start
    d = load_imu(tmp_path / "w.mcap")
    assert 14.0 < np.ptp(d.temp) < 30.0


def test_guided_warm_up_stops_when_the_temperature_stalls(tmp_path):
    from imucal.device import capture as cap
    from imucal.device.sources import SimSource

    src = SimSource(SimSettings(scenario="static", seed=2, duration_s=30.0), speed=100.0)
    stats, tracker = cap.warm_up(src, tmp_path / "s.mcap",
                                 cap.WarmupCaptureSettings(stall_s=10.0))
    assert "stalled" in stats.ended_by and tracker.span_c < 1.0
    assert 9.0 < stats.device_s < 20.0


def test_capture_cli_guided_warm_up(tmp_path):
    out = tmp_path / "cap.mcap"
    proc = run_here("capture", "--source", "sim", "--scenario", "warm-up", "--guided",
                   "warm-up", "--duration", "40", "--speed", "50", "--target-span", "12",
                   "-o", out)
    assert "span" in proc.stdout and out.exists()
    assert math.isfinite(load_imu(out).temp.mean())


def test_preflight_keeps_the_temperature_model(exported, held_out, tmp_path):
    paths, _ = exported
    out = tmp_path / "pre.json"
    run_here("calibrate", held_out, "--method", "preflight", "--calibration", paths["cal"],
            "-o", out)
    before, after = json.loads(paths["cal"].read_text()), json.loads(out.read_text())
    assert after["temperature_model"]["gyro"] == {
        "coefficients": before["temperature_model"]["gyro"]["coefficients"],
        "units": {"coefficients": "rad/s per °C^k (k: the column)"}}
    assert after["reference_temperature_c"] == before["reference_temperature_c"]
    assert after["gyro"]["bias"] != before["gyro"]["bias"]


def test_report_of_a_warm_up_shows_the_temperature_model(held_out, tmp_path):
    out = tmp_path / "r.html"
    run_here("report", held_out, "-o", out, "--summary", tmp_path / "s.csv")
    html = out.read_text()
    assert "<h2>Temperature calibration</h2>" in html and "after correction" in html
    rows = (tmp_path / "s.csv").read_text()
    assert "tempcal,gyro_spread_after,x" in rows
    # every cell of the HTML's table is the summary's number (finding T12-6), the reduction too
    from test_report_summary_tables import html_tables, summary

    s = summary(tmp_path / "s.csv")
    (table,) = html_tables(out)["tempcal"]
    assert table[0] == ["axis", "order", "residual RMS", "spread before", "spread after",
                        "reduction"]
    for cells in table[1:]:
        sensor, ax = cells[0].split()
        scale = 180 / np.pi if sensor == "gyro" else 1e3 / 9.80665

        def v(name: str, sensor: str = sensor, ax: str = ax) -> float:
            return float(s[("tempcal", f"{sensor}_{name}", ax)]["value"])

        assert cells[1] == str(int(v("order")))
        assert cells[2:5] == [f"{v(n) * scale:.4f}" for n in
                              ("residual_rms", "spread_before", "spread_after")]
        assert v("spread_reduction") == 1 - v("spread_after") / v("spread_before")
        assert cells[5] == f"{v('spread_reduction') * 100:.1f} %"


def test_python_api(warm, held_out, static_cal):
    import imucal

    tc = imucal.tempcal(warm, calibration=static_cal, order=3)
    assert tc.reference_temperature_c == 25.0 and tc.gyro.orders == [3, 3, 3]
    fixed, raw = imucal.load(held_out, calibration=tc), load_imu(held_out)
    assert np.all(spread_1c(raw.temp, fixed.gyro) <= 0.1 * spread_1c(raw.temp, raw.gyro))
    with pytest.raises(imucal.ImucalError, match="order"):
        imucal.tempcal(warm, order=7)


def test_ardupilot_tclr_learning_records(tmp_path):
    """ArduPilot's TCLR records (0.5 °C bins, FRD, the accelerometer relative to its first
    record) are fitted as bins: the change matches the curve they were made from."""
    from test_logs import _df_file

    rng = np.random.default_rng(9)
    t = np.arange(15.0, 45.01, 0.5)
    c_g = np.array([[0.0, 2e-3, -3e-5, 1e-6], [0.0, -1e-3, 2e-5, 0.0], [0.0, 5e-4, 0.0, -8e-7]])
    c_a = np.array([[0.0, 4e-3, 1e-4, -2e-6], [0.0, -2e-3, 0.0, 3e-6], [0.0, 1e-3, -5e-5, 0.0]])

    def curve(c, x):
        return (np.asarray(x)[..., None] - 30.0) ** np.arange(4) @ c.T

    gyro = curve(c_g, t) + np.array([0.01, -0.02, 0.005]) + rng.normal(0, 2e-5, (t.size, 3))
    accel = curve(c_a, t) + rng.normal(0, 2e-4, (t.size, 3))
    accel -= accel[0]
    recs = []
    for i in range(t.size):  # logged in FRD
        recs.append(("TCLR", [i * 10**6, 0, 0, t[i], *(accel[i] * FRD), 400]))
        recs.append(("TCLR", [i * 10**6, 0, 1, t[i], *(gyro[i] * FRD), 400]))
    log = tmp_path / "tcal.bin"
    _df_file(log, {"TCLR": (0x81, "QBBffffI", "TimeUS,I,SType,Temp,X,Y,Z,NSamp")}, recs)
    out = tmp_path / "c.json"
    proc = run_here("tempcal", log, "--tclr", "-o", out, "--ardupilot", tmp_path / "a.parm")
    assert "TCLR" in proc.stdout + proc.stderr
    # the source named as every command that reads a log names it (docs/flight-logs.md)
    assert "source: ArduPilot DataFlash:TCLR[0]" in proc.stdout
    js = json.loads(run_here("tempcal", log, "--tclr", "--json").stdout)
    assert js["log_source"] == "ArduPilot DataFlash:TCLR[0]"
    cal = read_calibration(out)
    lo, hi = cal.temperature.valid_range_c
    assert lo == pytest.approx(15.0) and hi == pytest.approx(45.0)
    grid = np.linspace(15, 45, 61)
    ref = cal.reference_temperature_c
    for model, c, tol in ((cal.temperature.gyro, c_g, 1e-4), (cal.temperature.accel, c_a, 1e-3)):
        err = model.change(grid, ref) - (curve(c, grid) - curve(c, ref))
        assert np.abs(err).max() < tol
    assert (tmp_path / "a.parm").read_text().count("INS_TCAL1_") == 21
    # a log without learning records: one line saying what to do
    plain = tmp_path / "plain.bin"
    _df_file(plain, {"ATT": (0x82, "QfffHH", "TimeUS,Roll,Pitch,Yaw,ErrRP,ErrYaw")},
             [("ATT", [1000, 0.0, 0.0, 0.0, 0, 0])])
    assert_one_line_error(run_here("tempcal", plain, "--tclr", check=False), "no TCLR records",
                          "drop --tclr")


def test_ardupilot_tclr_early_layout(tmp_path):
    """The first firmware's TCLR layout (TimeUS,I,Si,Temp,TDiff,X,Y,Z: Si the sensor, no
    count) is read as the current one: the same fit, and --ardupilot written about
    (TMIN + TMAX)/2, as that firmware corrects, reproduces imucal's change; a layout imucal
    does not know is refused in one line."""
    from test_logs import _df_file

    t = np.arange(15.0, 45.01, 0.5)
    c_g = np.array([[0.0, 2e-3, -3e-5, 1e-6], [0.0, -1e-3, 2e-5, 0.0], [0.0, 5e-4, 0.0, -8e-7]])
    c_a = np.array([[0.0, 4e-3, 1e-4, -2e-6], [0.0, -2e-3, 0.0, 3e-6], [0.0, 1e-3, -5e-5, 0.0]])

    def curve(c, x):
        return (np.asarray(x)[..., None] - 30.0) ** np.arange(4) @ c.T

    gyro = curve(c_g, t) + np.array([0.01, -0.02, 0.005])
    accel = curve(c_a, t) - curve(c_a, t[:1])
    early, current = [], []
    for i in range(t.size):  # logged in FRD
        for s, v in ((0, accel[i]), (1, gyro[i])):
            early.append(("TCLR", [i * 10**6, 0, s, t[i], t[i] - 30.0, *(v * FRD)]))
            current.append(("TCLR", [i * 10**6, 0, s, t[i], *(v * FRD), 400]))
    old, new = tmp_path / "old.bin", tmp_path / "new.bin"
    _df_file(old, {"TCLR": (0x81, "QBBfffff", "TimeUS,I,Si,Temp,TDiff,X,Y,Z")}, early)
    _df_file(new, {"TCLR": (0x81, "QBBffffI", "TimeUS,I,SType,Temp,X,Y,Z,NSamp")}, current)
    proc = run_here("tempcal", old, "--tclr", "-o", tmp_path / "old.json",
                    "--ardupilot", tmp_path / "old.parm")
    assert "early layout (TimeUS,I,Si,Temp,TDiff,X,Y,Z)" in proc.stderr
    assert "about (TMIN + TMAX)/2" in proc.stderr
    run_here("tempcal", new, "--tclr", "-o", tmp_path / "new.json")
    a, b = read_calibration(tmp_path / "old.json"), read_calibration(tmp_path / "new.json")
    grid = np.linspace(15, 45, 61)
    ref = a.reference_temperature_c
    assert ref == b.reference_temperature_c == pytest.approx(30.0)
    for ma, mb, c, tol in ((a.temperature.gyro, b.temperature.gyro, c_g, 1e-5),
                           (a.temperature.accel, b.temperature.accel, c_a, 1e-4)):
        np.testing.assert_allclose(ma.change(grid, ref), mb.change(grid, ref), atol=1e-9)
        assert np.abs(ma.change(grid, ref) - (curve(c, grid) - curve(c, ref))).max() < tol
    p = _parm(tmp_path / "old.parm")
    assert p["INS_TCAL1_TMIN"] == 15.0 and p["INS_TCAL1_TMAX"] == 45.0
    zero = np.zeros((grid.size, 3))
    for tag, model in (("ACC", a.temperature.accel), ("GYR", a.temperature.gyro)):
        fw = -ardupilot_correct(zero, grid, p, tag, early=True, caltemp=20.0) * FRD
        assert np.abs(fw - model.change(grid, 20.0)).max() < 1e-6
        # the same file read by current firmware (about 35 °C) would be off: the test can fail
        off = -ardupilot_correct(zero, grid, p, tag, caltemp=20.0) * FRD
        assert np.abs(off - model.change(grid, 20.0)).max() > 1e-5
    # the current layout's file is still written about 35 °C
    run_here("tempcal", new, "--tclr", "--ardupilot", tmp_path / "new.parm")
    q = _parm(tmp_path / "new.parm")
    fw = -ardupilot_correct(zero, grid, q, "GYR", caltemp=20.0) * FRD
    assert np.abs(fw - b.temperature.gyro.change(grid, 20.0)).max() < 1e-6
    js = json.loads(run_here("tempcal", old, "--tclr", "--json").stdout)
    assert js["temperature_model"]["samples"] == 100 * t.size  # each early record counted as its 100 at least
    # a layout neither: one line naming it
    odd = tmp_path / "odd.bin"
    _df_file(odd, {"TCLR": (0x81, "QBfff", "TimeUS,I,Temp,A,B")},
             [("TCLR", [10**6, 0, 20.0, 0.0, 0.0])])
    assert_one_line_error(run_here("tempcal", odd, "--tclr", check=False),
                          "TCLR records in a layout imucal does not read (TimeUS,I,Temp,A,B)",
                          "drop --tclr")


def test_errors_name_the_input_as_given(sim_dir, tmp_path, monkeypatch):
    """docs/conventions.md §3: an error names the input as the user gave it, a relative path
    relative (session 6 T6-12: tempcal named it by its base name)."""
    import shutil

    from test_logs import _df_file

    still = make_session(sim_dir, "tc_still", scenario="static", seed=4, duration_s=60.0)
    (tmp_path / "drawer").mkdir()
    shutil.copy(still, tmp_path / "drawer" / "warm.mcap")
    t = np.arange(20.0, 23.0, 0.5)  # TCLR bins over 2.5 °C: too small a span
    recs = [("TCLR", [i * 10**6, 0, s, t[i], 0.0, 0.0, 0.0, 400])
            for i in range(t.size) for s in (0, 1)]
    _df_file(tmp_path / "drawer" / "t.bin",
             {"TCLR": (0x81, "QBBffffI", "TimeUS,I,SType,Temp,X,Y,Z,NSamp")}, recs)
    monkeypatch.chdir(tmp_path)
    proc = run_here("tempcal", "drawer/warm.mcap", check=False)
    assert_one_line_error(proc, "imucal: error: drawer/warm.mcap: the temperature changes")
    proc = run_here("tempcal", "drawer/t.bin", "--tclr", "--order", "1", check=False)
    assert_one_line_error(proc, "imucal: error: drawer/t.bin TCLR I=0: the accelerometer")


def test_the_recording_a_model_was_fitted_on_is_within_its_range(exported, warm):
    """Session 7 T7-4: the valid range is the 1 s-smoothed temperature's, so the warm-up's own
    first and last raw samples lie ~0.03 °C beyond it, and every command applying the model to
    its own warm-up warned "0% of the samples (12.0 … 48.0 °C) are outside … 12.0 … 48.0 °C"."""
    paths, _ = exported
    lo, hi = read_calibration(paths["cal"]).temperature.valid_range_c
    temp = load_imu(warm).temp
    assert temp.min() < lo and temp.max() > hi  # raw samples outside: the old check warned
    proc = run_here("drift", warm, "--calibration", paths["cal"], "--json")
    assert "valid range" not in proc.stderr
    assert not [w for w in json.loads(proc.stdout)["warnings"] if "valid range" in w]


def test_the_share_outside_the_range_is_counted_on_smoothed_temperatures(exported, sim_dir):
    """A recording warming beyond the model's range: the share outside is that of the samples
    whose temperature — and its 1 s average — is more than one count (1/340 °C) past the range
    (counted here by hand), with the digits it needs, and the range to two decimals."""
    from imucal.analysis.tempcal import smooth
    from imucal.io.calibration_file import share_text, temperature_warning

    paths, _ = exported
    cal = read_calibration(paths["cal"])
    lo, hi = cal.temperature.valid_range_c
    hot = make_session(sim_dir, "hot2", scenario="warm-up", seed=21, duration_s=120.0,
                       noise=DATASHEET, warmup=WarmupSettings(start_c=30.0, end_c=48.4, run=3))
    data = load_imu(hot)
    ts = smooth(data.temp, int(round(data.rate_hz)))
    beyond = (data.temp > hi + 1 / 340) | (data.temp < lo - 1 / 340)  # clamped when applied
    out = int(np.count_nonzero(beyond & ((ts > hi + 1 / 340) | (ts < lo - 1 / 340))))
    assert 0 < out < data.n
    w = temperature_warning(data, cal)
    assert w is not None and w.startswith(f"{share_text(out, data.n)} of the samples ({out:,} "
                                          f"above it, up to {ts.max():.2f} °C, 1 s averages)")
    assert f"valid range {lo:.2f} … {hi:.2f} °C" in w
    proc = run_here("drift", hot, "--calibration", paths["cal"], "--json")
    assert w in proc.stderr


@pytest.mark.parametrize("part, whole, text", [
    (55, 90029, "0.061 %"), (1, 90029, "0.0011 %"), (5, 100, "5.0 %"), (37, 100, "37 %"),
    (995, 1000, "99.5 %"), (9999, 10000, "99.99 %"), (100, 100, "100 %")])
def test_a_share_has_the_digits_it_needs(part, whole, text):
    from imucal.io.calibration_file import share_text

    assert share_text(part, whole) == text
