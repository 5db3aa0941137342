"""Attitude methods against truth (simulator, BROAD benchmark), the compensation scheme's
astatism, fast kernels against their plain versions, and the fuse/sweep CLI contracts."""

import glob
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import SHARED_DATA, run_here

from imucal.algo import quaternion as quat
from imucal.algo.attitude.compensation import compensate
from imucal.algo.attitude.complementary import (
    complementary_angles,
    complementary_angles_reference,
    complementary_masked,
)
from imucal.algo.attitude.gyro_integration import strapdown, strapdown_reference
from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth

BOUNDS_DEG = {"accel": 10.0, "gyro": 5.0, "complementary": 8.0, "compensation": 3.5,
              "quaternion": 4.0, "smoother": 3.0}


def test_strapdown_fast_equals_reference():
    rng = np.random.default_rng(0)
    w = rng.normal(0, 2, (2000, 3))
    t = np.cumsum(rng.uniform(0.004, 0.006, 2000))
    q0 = quat.normalize(rng.normal(size=4))
    assert np.allclose(strapdown(w, t, q0), strapdown_reference(w, t, q0), atol=1e-12)
    b = rng.normal(0, 0.1, 3)  # with a bias: strapdown_blocks' loop (the hot path)
    assert np.allclose(strapdown(w, t, q0, bias=b), strapdown_reference(w - b, t, q0), atol=1e-12)


def test_complementary_masked_equals_lfilter():
    rng = np.random.default_rng(1)
    g = rng.normal(0, 0.5, (3000, 3))
    a = np.array([0, 0, 9.81]) + rng.normal(0, 0.3, (3000, 3))
    t = np.arange(3000) * 0.01
    r1, p1, y1 = complementary_angles_reference(g, a, t, 0.93)
    r2, p2 = complementary_masked(g, a, t, np.full(3000, 0.93))
    assert np.allclose(r1, r2, atol=1e-12) and np.allclose(p1, p2, atol=1e-12)
    r3, p3, y3 = complementary_angles(g, a, t, 0.93)
    assert np.allclose(r1, r3, atol=1e-12) and np.allclose(p1, p3, atol=1e-12)
    assert np.array_equal(y1, y3)


@pytest.mark.parametrize("order", [1, 3])
def test_compensation_astatism(order):
    """Gyro-channel errors: constant, ramp, parabola. Third order: the first two are rejected
    (→ 0) and the parabola leaves the bounded offset 6aT²; first order: a constant is rejected,
    a ramp leaves r·T, a parabola grows."""
    dt, T = 0.01, 1.0
    t = np.arange(0, 60, dt)
    truth = 0.3 * np.sin(0.5 * t)
    out = {}
    for name, err in (("constant", 0.2 + 0 * t), ("ramp", 0.01 * t), ("parabola", 1e-3 * t * t)):
        est = compensate(truth + err, truth, dt, order, T)
        out[name] = est - truth
    late = t > 40
    if order == 3:
        assert np.abs(out["constant"][late]).max() < 1e-6
        assert np.abs(out["ramp"][late]).max() < 1e-6
        assert np.allclose(out["parabola"][late], 6e-3 * T**2, rtol=0.02)
    else:
        assert np.abs(out["constant"][late]).max() < 1e-6
        assert np.allclose(out["ramp"][late], 0.01 * T, rtol=0.02)
        slope = np.polyfit(t[late], out["parabola"][late], 1)[0]
        assert slope == pytest.approx(2 * 1e-3 * T, rel=0.05)  # grows without bound


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    p = tmp_path_factory.mktemp("att") / "flight.mcap"
    simulate(SimSettings(scenario="flight", seed=11, duration_s=40.0)).write(p)
    return load_imu(p)


def test_every_method_within_its_bound(flight):
    rmse = {}
    for m, bound in BOUNDS_DEG.items():
        rmse[m] = inclination_rmse_deg(fuse(flight, fuse_settings(m)).q, flight.truth_q)
        assert rmse[m] < bound, (m, rmse[m])
    # the offline smoother beats every causal accelerometer-aided method on the same data (over
    # 40 s the gyro alone, with its pre-flight bias removed, has not drifted much yet)
    aided = ("accel", "complementary", "compensation", "quaternion")
    assert rmse["smoother"] < min(rmse[k] for k in aided)
    # without the pre-flight bias the gyro alone is lost within seconds (±20 deg/s offsets)
    raw = inclination_rmse_deg(fuse(flight, fuse_settings("gyro", initial_bias=False)).q,
                               flight.truth_q)
    assert raw > 20


def test_vqf_on_a_calibrated_sensor(tmp_path):
    p = tmp_path / "ideal.mcap"
    simulate(SimSettings(scenario="flight", seed=12, duration_s=30.0, errors=False)).write(p)
    d = load_imu(p)
    for m in ("vqf", "vqf-offline"):
        assert inclination_rmse_deg(fuse(d, fuse_settings(m)).q, d.truth_q) < 3.0


def test_quaternion_filter_any_attitude(multi_session):
    """Poses with x, y or z pointing up or down (pitch ±90°): the quaternion filter and the
    smoother stay right where Euler-angle filters break."""
    from imucal.io.calibration_file import Calibration, apply_calibration

    d = load_imu(multi_session)
    tp = d.truth_params  # calibrated with the true errors: the accelerometer's tilt is right
    d = apply_calibration(d, Calibration(
        np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
        np.array(tp["gyro_bias"]), np.array(tp["gyro_calibration"]["matrix"]), 9.81))
    pose = np.zeros(d.n, bool)
    for p in d.poses:
        pose[p.start:p.stop] = True
    for m in ("quaternion", "smoother"):
        r = inclination_rmse_deg(fuse(d, fuse_settings(m)).q, d.truth_q, pose)
        assert r < 1.5, (m, r)


def test_fuse_cli_contract(tmp_path, flight_session):
    out = tmp_path / "att.csv"
    obj = json.loads(run_here("fuse", flight_session, "--method", "quaternion", "-o", out,
                             "--json").stdout)
    assert out.read_text().splitlines()[0] == "t,roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz"
    assert obj["method"] == "quaternion" and obj["inclination_rmse_deg"] < 5
    assert "yaw" in obj["yaw_note"]
    # the same truth through a reference CSV and a contract CSV gives the same score
    csv, ref = tmp_path / "f.csv", tmp_path / "ref.csv"
    run_here("export", flight_session, "-o", csv, "--reference", ref)
    obj2 = json.loads(run_here("fuse", csv, "--method", "quaternion", "--reference", ref,
                              "--json").stdout)
    assert obj2["inclination_rmse_deg"] == pytest.approx(obj["inclination_rmse_deg"], rel=1e-3)
    human = run_here("fuse", flight_session, "--gain", "0.95")
    assert "inclination RMSE" in human.stdout and "note: yaw comes from the gyro alone" in human.stdout \
        and "drifts" not in human.stderr  # a note, not a warning (session 4, T17)


def test_sweep_cli_contract(flight_session):
    obj = json.loads(run_here("sweep", flight_session, "--gains", "0.8:1:0.05", "--json").stdout)
    assert obj["method"] == "complementary" and obj["gains"] == [0.8, 0.85, 0.9, 0.95, 1.0]
    assert len(obj["inclination_rmse_deg"]) == 5 and obj["best_gain"] in obj["gains"]
    best = obj["gains"][int(np.argmin(obj["inclination_rmse_deg"]))]
    assert obj["best_gain"] == best
    assert obj["equivalent_time_constant_s"][-1] is None  # K = 1: T = ∞
    tc = json.loads(run_here("sweep", flight_session, "--method", "compensation",
                            "--time-constants", "1,5", "--json").stdout)
    assert tc["inclination_rmse_deg"][1] < tc["inclination_rmse_deg"][0]


BROAD = sorted(glob.glob(str(SHARED_DATA / "broad" / "*.mat")))


@pytest.mark.skipif(not BROAD, reason="../shared/data/broad not present")
def test_broad_benchmark_targets():
    from conftest import broad_trial

    res = {k: [] for k in ("quaternion", "smoother", "vqf", "vqf-offline", "compensation")}
    compl = {k: [] for k in (0.9, 0.98, 0.995)}
    for f in BROAD:
        d, m = broad_trial(f)
        q_true = m["opt_quat"]
        mask = m["movement"].ravel().astype(bool)
        for k in res:
            res[k].append(inclination_rmse_deg(fuse(d, fuse_settings(k)).q, q_true, mask))
        for k in compl:
            compl[k].append(inclination_rmse_deg(
                fuse(d, fuse_settings("complementary", gain=k)).q, q_true, mask))
    mean = {k: float(np.mean(v)) for k, v in res.items()}
    assert mean["quaternion"] <= 1.10 * mean["vqf"], mean
    # per trial: the quaternion filter within 1.1 × VQF, the smoother within 0.5 % of offline
    # VQF (9 of the 10 at or below it; trial 32 0.374° against 0.373°)
    for q, v, s, vo in zip(res["quaternion"], res["vqf"], res["smoother"], res["vqf-offline"],
                           strict=True):
        assert q <= 1.1 * v and s <= 1.005 * vo, (q, v, s, vo)
    assert mean["smoother"] < mean["vqf-offline"], mean
    assert mean["compensation"] < min(np.mean(v) for v in compl.values()), mean


def test_compiled_kernels_equal_numpy():
    from imucal.algo.attitude import kernels
    from imucal.algo.attitude.offline_bias import rest_mask, rest_mask_reference

    rng = np.random.default_rng(3)
    q = quat.normalize(rng.normal(size=(500, 4)))
    v = rng.normal(size=(500, 3))
    assert np.allclose(kernels.rotate(q, v), quat.rotate(q, v), atol=1e-12)
    up = np.array([0.0, 0.0, 1.0])
    assert np.allclose(kernels.up_in_sensor(q), quat.rotate_inverse(q, up), atol=1e-12)
    # tilt error + world correction: the corrected attitude sees the vector as vertical
    fixed = kernels.world_correct(kernels.tilt_error(q, v), q)
    w = quat.rotate(fixed, v)
    assert np.allclose(w / np.linalg.norm(w, axis=1, keepdims=True), up, atol=1e-9)
    # turn_vertical makes the vertical equal the target; align_vertical makes v vertical
    target = quat.normalize(rng.normal(size=(500, 3)) * [1, 1, 1])
    target = target[:, :3] / np.linalg.norm(target[:, :3], axis=1, keepdims=True)
    assert np.allclose(kernels.up_in_sensor(kernels.turn_vertical(q, target)), target, atol=1e-9)
    al = kernels.align_vertical(q, v)
    assert np.allclose(quat.rotate(al, quat.rotate_inverse(q, v))[:, :2], 0, atol=1e-9)
    g = rng.normal(0, 0.01, (20000, 3))
    a = np.array([0, 0, 9.8]) + rng.normal(0, 0.05, (20000, 3))
    g[5000:6000] += 1.0
    a[12000:12100] += 2.0
    assert np.array_equal(rest_mask(g, a, 100.0), rest_mask_reference(g, a, 100.0))


def test_still_detection_numpy_equals_the_compiled_kernels():
    """quasi_static's numpy path (report -o x.csv without numba or scipy, issue 19 item 1): the
    running mean equals scipy's uniform_filter1d to the bit, the steady and rest booleans equal
    the compiled kernels', across block boundaries (BLOCK_ROWS) and windows longer than the
    recording; quasi_static gives the same samples with numba loaded and without."""
    from scipy.ndimage import uniform_filter1d

    from imucal.algo.attitude import offline_bias as ob
    from imucal.analysis import fuse as fz

    rng = np.random.default_rng(5)
    n = 2 * ob.BLOCK_ROWS + 777
    g = rng.normal(0, 0.02, (n, 3))
    a = np.array([0.3, -0.2, 9.8]) + rng.normal(0, 0.08, (n, 3))
    for s0 in (3000, 70000, 100000):  # moves, one across a block boundary
        g[s0:s0 + 3000] += rng.normal(0, 0.3, (3000, 3))
        a[s0 + 3500:s0 + 3600] += rng.normal(0, 2.0, 3)
    for x, thr in ((g, math.radians(5.0)), (a, 0.5), (a, 0.1)):
        for rows, w in ((n, 5), (n, 1), (40, 100), (1, 3), (2, 2)):
            xs = x[:rows]
            f = uniform_filter1d(xs, w, axis=0, mode="nearest")
            assert np.array_equal(ob.running_mean_nearest(xs, w), f)
            steady = ob.steady_samples(f, 100.0, 0.5, thr)
            assert np.array_equal(ob.steady_samples_numpy(xs, 100.0, 0.5, thr, w), steady)
            assert np.array_equal(ob.steady_samples_numpy(f, 100.0, 0.5, thr), steady)
            assert np.array_equal(ob.rest_from_steady_numpy(steady, 100.0, 0.5),
                                  ob.rest_from_steady(steady, 100.0, 0.5))
    import sys

    import numba

    from imucal.io.imu_data import ImuData

    data = ImuData(t=np.arange(n) / 100.0, accel=a, gyro=g, temp=None, rate_hz=100.0,
                   source="test", name="test")
    compiled = fz.quasi_static(data, 1.0)  # numba loaded: the kernels
    assert 0.5 < compiled.mean() < 0.95, compiled.mean()
    sys.modules.pop("numba")
    try:
        plain = fz.quasi_static(data, 1.0)  # the numpy path
    finally:
        sys.modules["numba"] = numba
    assert np.array_equal(plain, compiled)


def test_reference_free_sweep_without_truth(tmp_path, sim_dir):
    """A recording without ground truth (a CSV): the complementary gain gets the held-out
    score, and the gain it picks is close to the one truth would pick."""
    from conftest import make_session

    from imucal.analysis.fuse import parse_range, sweep

    session = make_session(sim_dir, "hover", scenario="flight", seed=2, duration_s=120.0)
    csv = tmp_path / "flight.csv"
    run_here("export", session, "-o", csv)
    obj = json.loads(run_here("sweep", csv, "--gains", "0.8:0.995:0.015", "--json").stdout)
    assert obj["score"] == "reference_free_deg" and np.all(np.isfinite(obj["inclination_rmse_deg"]))
    d = load_imu(session)
    truth = sweep(d, "complementary", parse_range("0.8:0.995:0.015"), d.truth_q)
    i = obj["gains"].index(obj["best_gain"])
    assert truth.scores[i] < np.nanmin(truth.scores) + 0.5  # within 0.5° of the best possible


def test_fuse_settings_are_validated_by_the_library():
    from dataclasses import FrozenInstanceError

    from imucal.analysis.fuse_settings import DEFAULT_FUSE, CompensationFuse, ComplementaryFuse
    from imucal.errors import ImucalError

    with pytest.raises(ImucalError, match="--form must be vector or euler"):
        CompensationFuse(form="eular")  # a typo no longer selects euler silently
    with pytest.raises(ImucalError, match="--form"):
        fuse_settings("compensation", form="Vector")
    with pytest.raises(ImucalError, match="--gain"):
        ComplementaryFuse(gain=1.5)
    with pytest.raises(ImucalError, match="--method must be one of"):
        fuse_settings("kalman")
    with pytest.raises(FrozenInstanceError):
        DEFAULT_FUSE.gain = 0.5  # type: ignore[misc]
    # options of other methods are ignored, those of the method taken
    s = fuse_settings("compensation", gain=0.2, order=1, time_constant_s=2.0)
    assert s == CompensationFuse(order=1, time_constant_s=2.0)


def test_quaternion_filter_kernel_equals_reference():
    """The compiled loop and its plain Python twin, through rest, motion, a rejected rest
    (a slow steady turn) and the settling after that turn, from an alignment and without one,
    and with a fixed bias."""
    from imucal.algo.attitude.quaternion_filter import (
        DEFAULT_QUATERNION,
        QuaternionCoefficients,
        filter_reference,
        initial_variance,
        run_quaternion_filter,
        temperature_offset,
        uses_temperature,
    )

    rng = np.random.default_rng(5)
    n = 2000
    t = np.cumsum(rng.uniform(0.009, 0.011, n))
    g = rng.normal(0, 0.01, (n, 3)) + [0.01, -0.02, 0.005]
    g[500:1000] += np.sin(t[500:1000])[:, None] * [0.5, -0.3, 0.2]
    g[1100:1500] += [0.0, 0.0, 0.15]  # steady, but turning: must fail the gate
    g[1500:] += np.sin(t[1500:])[:, None] * [0.2, -0.1, 0.0]  # motion after the turn
    a = np.array([0.3, -0.2, 9.8]) + rng.normal(0, 0.05, (n, 3))
    a[500:1000] += rng.normal(0, 1.0, (500, 3))
    a[1100:1500] *= 1.05  # a banked turn: |a| above g while turning about the vertical
    q0 = quat.normalize(np.array([1.0, 0.02, -0.01, 0.3]))
    temp = 25.0 + 3.0 * (1 - np.exp(-t / 5.0)) + rng.normal(0, 0.003, n)  # warming
    s = replace(DEFAULT_QUATERNION, turn_settle_s=1.0)  # settles within the test
    c = QuaternionCoefficients.from_settings(s, t, uses_temperature(temp, s))
    assert uses_temperature(temp, s) and not uses_temperature(None, s)
    for b0, s0, fixed in ((None, None, None), (np.array([0.01, -0.02, 0.005]), np.full(3, 1e-3),
                                               None),
                          (None, None, rng.normal(0, 0.01, (n, 3)))):
        fast = run_quaternion_filter(g, a, t, q0, s, b0, s0, fixed, temp=temp)
        ref = filter_reference(g, a, t, c, q0, np.zeros(3) if b0 is None else b0,
                               initial_variance(s, s0), fixed, temperature_offset(temp, t, s),
                               aligned=s0 is not None)
        assert np.allclose(fast.q, ref.q, atol=1e-10)
        assert np.allclose(fast.bias, ref.bias, atol=1e-12)
        assert np.allclose(fast.bias_sigma, ref.bias_sigma, atol=1e-12)
        assert np.array_equal(fast.rest, ref.rest)
        assert np.array_equal(fast.turning, ref.turning)
        if fixed is None:  # rest at the start is used; the steady turn is not
            assert fast.rest[:400].any() and not fast.rest[1100 + 200:1500].any()
            assert fast.turning[1200:1500].all() and not fast.turning[:500].any()
            # the turn's bias updates before it was confirmed are taken back, and those of the
            # one to two lookbacks (2·disturbance_tau_s) before the condition held, whose
            # average lags (seen without the temperature, whose coefficient moves the bias)
            const = run_quaternion_filter(g, a, t, q0, s, b0, s0, fixed)
            k0 = 1100 + int(np.argmax(const.turning[1100:]))
            lb = 2.0 * s.disturbance_tau_s / 0.01
            back = [j for j in range(k0 - int(2 * lb) - 25, k0 - int(lb) + 25)
                    if np.array_equal(const.bias[1490], const.bias[j])]
            assert back and not np.array_equal(const.bias[1490], const.bias[k0 - 1])


def _anchored_motion(seed: int = 3):
    """Still 3 s, then three tilting manoeuvres (up to 35° of roll, 25° of pitch) with level
    pauses of 3 s between them, yawing throughout; in the last pause a climb's vertical
    acceleration (0.4 m/s²) while yawing — no turn. The gyro's bias drifts with the warming
    sensor by (2, −2, 1) mrad/s over the 30 s after the start. 100 Hz. Times, gyro, accel,
    temperature, true attitude and true bias."""
    rng = np.random.default_rng(seed)
    fs = 100.0
    t = np.arange(int(33 * fs)) / fs
    roll = np.zeros_like(t)
    pitch = np.zeros_like(t)
    for k, (a, b) in enumerate([(3.0, 9.0), (12.0, 18.0), (21.0, 27.0)]):
        m = (t >= a) & (t < b)
        ph = (t[m] - a) / (b - a)
        env = np.sin(np.pi * ph) ** 2
        roll[m] = np.radians(35.0) * env * np.sin(2 * np.pi * (1 + k) * ph)
        pitch[m] = np.radians(25.0) * env * np.sin(2 * np.pi * (2 - 0.5 * k) * ph + 0.3)
    yaw = np.where(t > 3.0, 0.08 * (t - 3.0) - 0.6 * np.sin(0.4 * np.clip(t - 3.0, 0, None)),
                   0.0)
    q_true = quat.from_euler(roll, pitch, yaw)
    w = np.zeros((len(t), 3))
    w[1:] = quat.to_rotvec(quat.multiply(quat.conjugate(q_true[:-1]), q_true[1:])) * fs
    warm = np.clip(t - 3.0, 0, None) / 30.0
    bias = np.array([0.004, -0.006, 0.003]) + np.array([2e-3, -2e-3, 1e-3]) * warm[:, None]
    g = w + bias + rng.normal(0, 0.002, w.shape)
    f = np.zeros((len(t), 3))
    f[:, 2] = 9.81
    climb = (t >= 27.5) & (t < 32.5)
    f[climb, 2] += 0.4 * np.sin(np.pi * (t[climb] - 27.5) / 5.0)
    a = quat.rotate_inverse(q_true, f) + rng.normal(0, 0.02, f.shape)
    return t, g, a, 25.0 + 0.5 * warm, q_true, bias


def test_tilt_anchors_and_horizontal_turns_kernel_equals_reference():
    """The quaternion method's tilt anchors (level_acc_mps2) and the turn's horizontal test
    (turn_horizontal): the compiled loop equals its plain twin, and against the truth — the
    level pauses between the manoeuvres anchor the tilt, so the bias's horizontal drift with
    the warming is learnt (the final error less than half the one without anchors, within
    2σ, the σ smaller); the body's vertical axis, tilted little, stays as unknown as it was
    (its σ as without); and the climb while yawing is not taken for a coordinated turn
    (without the horizontal test it is, for 2.8 s)."""
    from imucal.algo.attitude.quaternion_filter import (
        DEFAULT_QUATERNION,
        METHOD_QUATERNION,
        QuaternionCoefficients,
        calibrated_anchors,
        filter_reference,
        initial_variance,
        run_quaternion_filter,
        temperature_offset,
        uses_temperature,
    )

    t, g, a, temp, q_true, bias = _anchored_motion()
    b0, s0 = g[:200].mean(axis=0), np.full(3, 2e-4)
    runs = {}
    # an ideal sensor: as calibrated (the anchors' sensor-error terms at a calibration's)
    for name, s in (("off", DEFAULT_QUATERNION), ("on", calibrated_anchors(METHOD_QUATERNION)),
                    ("raw", METHOD_QUATERNION)):
        fast = run_quaternion_filter(g, a, t, q_true[0], s, b0, s0, None, temp=temp)
        c = QuaternionCoefficients.from_settings(s, t, uses_temperature(temp, s))
        ref = filter_reference(g, a, t, c, q_true[0], b0, initial_variance(s, s0), None,
                               temperature_offset(temp, t, s), aligned=True)
        assert np.allclose(fast.q, ref.q, atol=1e-10)
        assert np.allclose(fast.bias, ref.bias, atol=1e-12)
        assert np.allclose(fast.bias_sigma, ref.bias_sigma, atol=1e-12)
        assert np.array_equal(fast.rest, ref.rest)
        assert np.array_equal(fast.turning, ref.turning)
        runs[name] = fast
    off, on = runs["off"], runs["on"]
    e_off, e_on = np.abs(off.bias[-1] - bias[-1]), np.abs(on.bias[-1] - bias[-1])
    assert np.all(e_on[:2] < 0.5 * e_off[:2]), (e_on, e_off)
    assert np.all(e_on < 2.0 * on.bias_sigma[-1]), (e_on, on.bias_sigma[-1])
    assert np.all(on.bias_sigma[-1, :2] < 0.7 * off.bias_sigma[-1, :2])
    assert on.bias_sigma[-1, 2] == pytest.approx(off.bias_sigma[-1, 2], rel=0.02)
    assert off.turning[t > 27.5].sum() > 250 and not on.turning.any()
    # uncalibrated (the datasheet's sensor errors, which the yaw between the pauses turns):
    # the anchors say less (between the two), and the σ says so
    raw = runs["raw"]
    e_raw = np.abs(raw.bias[-1] - bias[-1])
    assert np.all(e_on[:2] < e_raw[:2]) and np.all(e_raw[:2] < e_off[:2]), (e_raw, e_on, e_off)
    assert np.all(raw.bias_sigma[-1, :2] > 1.2 * on.bias_sigma[-1, :2])


def test_quaternion_filter_correction_leaves_heading():
    """The accelerometer has no heading: with an exact gyro, from a level start, the filter's
    heading error (the twist about the vertical of q ⊗ q_true*, whose tilt part is then a
    swing alone) stays the gyro integration's, 0 to rounding, however its inclination
    corrections wander (a coning, turning motion with a circling horizontal acceleration that
    the low-pass partly follows). Each correction turns
    about a horizontal axis, but their product turns about the vertical as well unless the
    filter takes that back (before: 68° here, where the corrections circle with the
    acceleration; up to 1.8° of a simulated drone flight's yaw with its whole bias known)."""
    from imucal.algo.attitude.quaternion_filter import DEFAULT_QUATERNION, run_quaternion_filter

    fs, n = 200.0, 24000
    t = np.arange(n) / fs
    tilt = np.radians(30.0) * (1.0 - np.exp(-t / 5.0))  # from level: q_true[0] = 1
    cone = tilt[:, None] * np.stack([np.cos(0.7 * t), np.sin(0.7 * t), 0 * t], axis=1)
    q_true = quat.multiply(quat.from_rotvec(np.stack([0 * t, 0 * t, 0.4 * t], axis=1)),
                           quat.from_rotvec(cone))
    g = np.zeros((n, 3))  # the rate of each step over the step, as the filter integrates it
    g[1:] = quat.to_rotvec(quat.multiply(quat.conjugate(q_true[:-1]), q_true[1:])) * fs
    lin = 3.0 * np.stack([np.cos(0.25 * t), np.sin(0.25 * t), 0 * t], axis=1)  # m/s², world
    a = quat.rotate_inverse(q_true, lin + [0.0, 0.0, 9.81])
    s = replace(DEFAULT_QUATERNION, bias_estimation=False, disturbance_mps2=0.0)
    r = run_quaternion_filter(g, a, t, q_true[0], s, bias=np.zeros((n, 3)))
    e = quat.multiply(r.q, quat.conjugate(q_true))
    twist = 2.0 * np.arctan2(e[:, 3], e[:, 0])
    assert np.degrees(quat.inclination_error(r.q, q_true)).max() > 2.0  # it did correct
    assert np.abs(twist).max() < 1e-9


def test_bias_estimate_within_truth_on_a_flight(flight):
    """The flight hovers with the motors running and keeps turning in yaw: the bias must
    neither learn the turn rate nor run away (within 0.005 rad/s of the truth at every
    sample after the first seconds), and its σ covers the error."""
    from imucal.io.calibration_file import Calibration, apply_calibration

    tp = flight.truth_params
    d = apply_calibration(flight, Calibration(  # a calibration 0.3 deg/s off in every axis
        np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
        np.array(tp["gyro_bias"]) + np.radians(0.3), np.eye(3), 9.81))
    m = np.array(tp["gyro_T"])
    ok = np.all(np.isfinite(d.truth_omega), axis=1)
    truth = np.mean(d.gyro[ok] - d.truth_omega[ok] @ m.T, axis=0)
    for method in ("quaternion", "smoother"):
        r = fuse(d, fuse_settings(method))
        err = np.abs(r.bias[d.t > 10] - truth)
        assert err.max() < 0.005, (method, err.max(axis=0))
        assert np.all(err[-1] < 4 * r.bias_sigma[-1] + 5e-4), (method, err[-1], r.bias_sigma[-1])


def test_sweep_refines_to_within_one_percent_of_the_optimum(flight):
    """The default sweep (log grid of T, then Brent in log T) ends within 1 % of the best RMSE
    a dense grid finds, and its K and T agree (T = K·dt/(1 − K))."""
    from imucal.analysis.fuse import sweep
    from imucal.analysis.fuse_settings import ComplementaryFuse

    res = sweep(flight, "complementary", None, flight.truth_q)
    assert res.refined.any()
    dt = 1.0 / flight.rate_hz
    assert res.best_time_constant_s == pytest.approx(res.best * dt / (1 - res.best), rel=1e-9)
    dense_t = np.geomspace(res.best_time_constant_s / 3, res.best_time_constant_s * 3, 61)
    dense = [inclination_rmse_deg(fuse(flight, ComplementaryFuse(time_constant_s=tc)).q,
                                  flight.truth_q) for tc in dense_t]
    assert res.best_score <= 1.01 * min(dense)
    assert res.best_score == pytest.approx(np.nanmin(res.scores))


def test_complementary_time_constant_is_the_gain_at_the_rate(flight):
    from imucal.analysis.fuse_settings import ComplementaryFuse

    tc = 0.38
    k = tc / (tc + 1.0 / flight.rate_hz)
    a = fuse(flight, ComplementaryFuse(time_constant_s=tc)).q
    b = fuse(flight, ComplementaryFuse(gain=k)).q
    assert np.allclose(a, b, atol=1e-12)


def test_fuse_json_bias_over_time_and_sweep_time_constants(flight_session):
    obj = json.loads(run_here("fuse", flight_session, "--method", "quaternion", "--json").stdout)
    gb = obj["gyro_bias"]
    assert gb["units"] == "rad/s" and len(gb["t_s"]) == len(gb["estimate"]) == len(gb["sigma"])
    assert gb["final"] == obj["gyro_bias_estimate"] and all(s > 0 for s in gb["final_sigma"])
    comp = json.loads(run_here("fuse", flight_session, "--time-constant", "0.38",
                              "--json").stdout)
    rate = comp["rate_hz"]
    assert comp["parameters"]["effective_gain"] == pytest.approx(0.38 / (0.38 + 1 / rate))
    sw = json.loads(run_here("sweep", flight_session, "--method", "quaternion", "--json").stdout)
    assert {"method", "gains", "inclination_rmse_deg", "best_gain"} <= set(sw)
    assert sw["best_gain"] in sw["gains"] and any(sw["refined"])
    assert sw["best_time_constant_s"] == sw["best_gain"]  # τ is its own time constant
    human = run_here("sweep", flight_session, "--gains", "0.9,0.95,0.98", "--refine")
    assert "best: K = " in human.stdout and "T = " in human.stdout


def test_scalar_quaternion_kernels_equal_the_array_api():
    from imucal.algo.quaternion_kernels import q_exp, q_mul, q_normalize, q_rotate

    rng = np.random.default_rng(5)
    a = quat.normalize(rng.normal(size=(50, 4)))
    b = quat.normalize(rng.normal(size=(50, 4)))
    v = rng.normal(size=(50, 3))
    r = np.vstack([rng.normal(size=(45, 3)), 1e-14 * rng.normal(size=(5, 3))])
    assert np.allclose([q_mul(*x, *y) for x, y in zip(a, b, strict=True)], quat.multiply(a, b),
                       rtol=0, atol=1e-15)
    assert np.allclose([q_rotate(*x, *y) for x, y in zip(a, v, strict=True)], quat.rotate(a, v),
                       rtol=0, atol=1e-14)
    assert np.allclose([q_exp(*x) for x in r], quat.from_rotvec(r), rtol=0, atol=1e-15)
    raw = 3.0 * rng.normal(size=(50, 4))
    assert np.allclose([q_normalize(*x) for x in raw], quat.normalize(raw), rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def drone(tmp_path_factory):
    p = tmp_path_factory.mktemp("drone") / "drone.mcap"
    simulate(SimSettings(scenario="drone", seed=3, duration_s=70.0, vibration_g=2.0)).write(p)
    return load_imu(p)


def test_drone_coordinated_turns_and_vibration(drone):
    """2 g rotor vibration, hovers that keep turning, long coordinated turns (the accelerometer
    reads g/cos φ along the body z axis, i.e. "level"): the accelerometer-only tilt is off by
    the bank in the turns; the quaternion filter and the smoother leave the turns out and stay
    well below VQF, which follows the accelerometer there."""
    from imucal.io.calibration_file import Calibration, apply_calibration

    tp = drone.truth_params
    d = apply_calibration(drone, Calibration(
        np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
        np.array(tp["gyro_bias"]), np.array(tp["gyro_calibration"]["matrix"]), 9.81))
    rm = {m: inclination_rmse_deg(fuse(d, fuse_settings(m)).q, d.truth_q)
          for m in ("accel", "vqf", "vqf-offline", "quaternion", "smoother")}
    assert rm["accel"] > 5, rm  # the turns are there, and hard
    assert rm["quaternion"] < 0.5 * rm["vqf"], rm
    assert rm["smoother"] < 0.5 * rm["vqf-offline"], rm
    for m in ("quaternion", "smoother"):
        r = fuse(d, fuse_settings(m))
        assert np.all(np.isfinite(r.bias_sigma)) and np.abs(r.bias).max() < 0.02, m


def test_multirotor_turn_is_coordinated():
    """The drone scenario's turn: specific force along the body z axis at g/cos φ, and the body
    rate equal to the attitude's derivative."""
    from imucal.sim import trajectory as tj

    zero = tj.Sines(np.zeros(3), np.ones(3), np.zeros(3))
    v, rate = 12.0, np.radians(20.0)
    m = tj.Multirotor(yaw0=0.3, turns=[tj.RateProfile(5.0, 3.0, 10.0, rate)], turn_speed=[v],
                      pirouettes=[tj.RateProfile(25.0, 2.0, 5.0, -0.2)], wobble_roll=zero,
                      wobble_pitch=zero, wobble_accel=[zero, zero, zero],
                      motor_hz=np.full(4, 150.0), vib_accel_amp=np.zeros((4, 2, 3)),
                      vib_gyro_amp=np.zeros((4, 2, 3)), vib_phase=np.zeros((4, 2, 3)),
                      t_arm=1.0, t_takeoff=3.0, duration=40.0, gravity=9.81)
    t = np.arange(0, 40, 0.001)
    mo = m.evaluate(t)
    f = quat.rotate_inverse(mo.q, mo.accel + [0, 0, 9.81])
    assert np.abs(f[:, :2]).max() < 1e-9
    steady = (t > 9) & (t < 17)
    bank = np.arctan(v * rate / 9.81)
    assert np.allclose(f[steady, 2], 9.81 / np.cos(bank), rtol=1e-9)
    dq = quat.multiply(quat.conjugate(mo.q[:-1]), mo.q[1:])
    implied = quat.to_rotvec(dq) / 0.001
    mid = 0.5 * (mo.omega[:-1] + mo.omega[1:])
    assert np.abs(implied - mid).max() < 1e-5
    # the yaw turned by the integral of the rate profiles
    _, _, yaw = quat.to_euler(mo.q[-1:])
    expect = 0.3 + rate * (3.0 + 10.0) - 0.2 * (2.0 + 5.0)
    assert np.angle(np.exp(1j * (yaw[0] - expect))) == pytest.approx(0.0, abs=1e-9)


def test_preflight_loop_equals_reference():
    from imucal.algo.attitude.preflight import preflight_loop, preflight_loop_reference

    rng = np.random.default_rng(8)
    n = 2000
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    g = np.radians([1.0, -3.0, 5.0]) + rng.normal(0, 0.01, (n, 3))
    a = np.array([0.5, -1.0, 9.7]) + rng.normal(0, 0.3, (n, 3))
    q0 = quat.normalize(np.array([1.0, 0.05, -0.02, 0.4]))
    q1, d1 = preflight_loop(g, a, t, q0)
    q2, d2 = preflight_loop_reference(g, a, t, q0)
    assert np.allclose(q1, q2, atol=1e-12) and np.allclose(d1, d2, atol=1e-12)


def test_preflight_calibration_on_an_idling_drone(tmp_path):
    """Standing on the ground with the motors idling (1.5 g rotor vibration), tilted, warming:
    the pre-flight loop finds the horizontal gyro axes' drift within 0.005 rad/s of the truth
    at the end in 30 s, and the calibration file it writes removes it."""
    from imucal.io.calibration_file import read_calibration

    p = tmp_path / "ground.mcap"
    simulate(SimSettings(scenario="preflight", seed=4, duration_s=30.0, vibration_g=1.5)).write(p)
    d = load_imu(p)
    tp = d.truth_params
    truth = np.array(tp["gyro_bias"]) + np.array(tp["gyro_tempco"]) * (
        d.temp[-200:].mean() - tp["temp_ref_c"])
    out = tmp_path / "pf.json"
    obj = json.loads(run_here("calibrate", p, "--method", "preflight", "--latitude", "50.45",
                             "-o", out, "--json").stdout)
    b = np.array(obj["preflight"]["residual_bias"])
    assert np.abs(b - truth).max() < 0.005, (b, truth)
    assert obj["preflight"]["units"]["residual_bias"] == "rad/s"  # a map (finding T11-9)
    assert obj["preflight"]["seconds"] == pytest.approx(30, abs=0.1)
    cal = read_calibration(out)
    assert np.allclose(cal.gyro_bias, b) and np.allclose(cal.gyro_matrix, np.eye(3))


def _gyro_error_truth(d):
    """The simulator's actual gyro error at every sample (bias, its random walk and its
    temperature drift; the vertical Earth rate taken out as --latitude does), rad/s."""
    tp = d.truth_params
    ev = np.array([0.0, 0.0, tp["earth_rate_enu"][2]])
    w = d.truth_omega + quat.rotate_inverse(d.truth_q, ev)
    return d.gyro - w @ np.array(tp["gyro_T"]).T


def test_preflight_bias_holds_at_take_off_and_its_sigma_covers_it(tmp_path):
    """Session 4 T4: on a board warming ≈ 1.9 °C over 120 s on the ground (motors idling), the
    pre-flight bias is the one at the end of the recording (take-off: truth = the actual gyro
    error over the last 5 s) and its 1σ covers it (|error| ≤ 3σ on every axis of 3 seeds; the
    old loop reading was 5–20σ off), not by an absurd σ (≤ 0.5 mrad/s; the bias moved 1–5 mrad/s
    over the recording); the temperature change is warned and stated."""
    from imucal.analysis.preflight import preflight_calibration

    for seed in (1, 2, 3):
        p = tmp_path / f"g{seed}.mcap"
        simulate(SimSettings(scenario="preflight", seed=seed, duration_s=120.0)).write(p)
        d = load_imu(p)
        r = preflight_calibration(d, latitude_deg=50.45)
        n5 = int(5 * d.rate_hz)
        end = _gyro_error_truth(d)[-n5:].mean(axis=0)
        z = (r.residual_bias - end) / r.sigma
        assert np.abs(z).max() <= 3.0, (seed, z, r.sigma)
        assert r.sigma.max() < 0.5e-3, (seed, r.sigma)
        assert r.temperature_change_c == pytest.approx(1.9, abs=0.3)
        assert any("temperature changed by +1.9 °C" in w for w in r.warnings), r.warnings


def test_preflight_refuses_a_flight(flight_session):
    from conftest import assert_one_line_error

    r = run_here("calibrate", flight_session, "--method", "preflight", check=False)
    assert r.returncode == 2
    assert_one_line_error(r, "standing still")


def _yaw_drift_deg(q, q_true):
    e = quat.multiply(q, quat.conjugate(q_true))
    y = np.degrees(np.unwrap(quat.to_euler(e)[2]))
    return float(np.abs(y - y[0]).max())


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_drone_bias_right_or_abstains_and_targets(tmp_path, seed):
    """A whole drone flight (3 min, 1.5 g rotor vibration, 6 °C warming, coordinated turns,
    hovers turning in yaw), calibrated but 0.3 deg/s off: against the simulator's truth the
    bias estimate is right (within 0.005 rad/s) or its σ says it is not known that well
    (|error| < 2σ); the smoother's and the quaternion filter's within 0.005 rad/s on every
    axis (the vertical one, which level flight does not observe, is carried through the
    warm-up by the temperature coefficient learnt while idling on the ground: 2.0 mrad/s at
    worst on seed 1, where it was 5.0 before the rest update counted the noise it measures);
    inclination quaternion ≤ 1.1 × VQF, smoother ≤
    offline VQF, yaw drift of the quaternion filter ≤ VQF's and of the smoother ≤ offline
    VQF's (its drift smoother holds the vertical axis where the rests put it: 2-17° against
    21-91°; the two-pass Kalman bias before it drifted 22° on seed 0)."""
    p = tmp_path / "drone.mcap"
    simulate(SimSettings(scenario="drone", seed=seed, vibration_g=1.5)).write(p)
    d, truth = calibrated_with_truth(p)
    r = {m: fuse(d, fuse_settings(m)) for m in ("vqf", "vqf-offline", "quaternion", "smoother")}
    late = d.t > 10.0
    for m in ("quaternion", "smoother"):
        err = np.abs(r[m].bias[late] - truth[late])
        assert np.all(err < np.maximum(0.005, 2 * r[m].bias_sigma[late])), (m, err.max(axis=0))
    assert np.abs(r["smoother"].bias[late] - truth[late]).max() < 0.005
    assert np.abs(r["quaternion"].bias[late] - truth[late]).max() < 0.005
    rm = {m: inclination_rmse_deg(x.q, d.truth_q) for m, x in r.items()}
    assert rm["quaternion"] <= 1.1 * rm["vqf"], rm
    assert rm["smoother"] <= rm["vqf-offline"], rm
    assert _yaw_drift_deg(r["quaternion"].q, d.truth_q) <= _yaw_drift_deg(r["vqf"].q, d.truth_q)
    assert _yaw_drift_deg(r["smoother"].q, d.truth_q) \
        <= _yaw_drift_deg(r["vqf-offline"].q, d.truth_q)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_temperature_coefficient_carries_the_bias_through_motion(seed):
    """A level sensor warming at 0.03 °C/s, its bias b + c·(T − 25 °C) with c drawn within the
    datasheet's ±0.16 deg/s/°C: still for 20 s, turning about the vertical (nothing observes
    the bias: the rest gate refuses the turn rate, the accelerometer sees no tilt) for 40 s,
    still again for 20 s at a 1.8 °C warmer temperature, then turning for 70 s more. The two
    rests pin down c, which carries the bias through the last 70 s (2.1 °C): against the
    truth, the error at the end is within 0.3 mrad/s + 20 % of the bias's change since the
    second rest on every axis (a bias held since then errs by all of it, up to 5 mrad/s) and
    within 3σ."""
    from imucal.algo.attitude.quaternion_filter import run_quaternion_filter

    rng = np.random.default_rng(seed)
    fs, n = 100.0, 15000
    t = np.arange(n) / fs
    temp = 25.0 + 0.03 * t + rng.normal(0, 0.01, n)
    c = rng.uniform(-1, 1, 3) * np.radians(0.16)
    bias = rng.uniform(-0.02, 0.02, 3) + np.outer(temp - 25.0, c)
    w = np.zeros((n, 3))
    w[((t >= 20) & (t < 60)) | (t >= 80), 2] = 0.2
    g = w + bias + rng.normal(0, 1e-3, (n, 3))
    a = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 0.02, (n, 3))
    r = run_quaternion_filter(g, a, t, np.array([1.0, 0, 0, 0]), b0=g[:100].mean(axis=0),
                              b0_sigma=np.full(3, 2e-4), temp=temp)
    assert r.rest[(t > 70) & (t < 80)].all() and not r.rest[t > 82].any()
    err = r.bias[-1] - bias[-1]
    change = np.abs(bias[-1] - bias[int(80 * fs)])
    assert np.all(np.abs(err) < 3e-4 + 0.2 * change), (err, change)
    assert np.all(np.abs(err) < 3 * r.bias_sigma[-1]), (err, r.bias_sigma[-1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rest_update_is_worth_the_noise_it_measures(seed):
    """Still at a constant temperature for 20 s, the gyro's white noise 0.8 mrad/s per sample
    at 200 Hz, with and without a rotor's tone aliased to 12–18 Hz (3 mrad/s) on top: the
    rest update's variance is the noise density measured there (the rest detector's short
    less long average), so the bias σ at the end is the Kalman steady state of the drift
    allowed against that density, P = √(V·S) (σ within 30 %; the per-sample variance taken white
    over 0.1 s made it 2.1× that), the tone costs at most 2× (it averages out; its part that
    the short average lets through is counted as noise) and the error is within 3σ."""
    from imucal.algo.attitude.offline_bias import still_start
    from imucal.algo.attitude.quaternion_filter import DEFAULT_QUATERNION, run_quaternion_filter

    rng = np.random.default_rng(seed)
    fs, n = 200.0, 4000
    t = np.arange(n) / fs
    bias = rng.uniform(-0.01, 0.01, 3)
    white = rng.normal(0, 8e-4, (n, 3))
    tone = 3e-3 * np.sin(2 * np.pi * rng.uniform(12, 18, 3) * t[:, None] + rng.uniform(0, 6, 3))
    a = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 0.02, (n, 3)) \
        + 0.2 * np.sin(2 * np.pi * 15 * t[:, None] + rng.uniform(0, 6, 3))
    v = math.radians(DEFAULT_QUATERNION.bias_random_walk_dps_per_sqrt_s) ** 2
    expected = (v * 8e-4 ** 2 / fs) ** 0.25  # σ of P = √(V·S), S = σ²·dt for white noise
    sig = []
    for g in (bias + white, bias + white + tone):
        st = still_start(g, a, fs, 1.0)
        assert st is not None
        b0, s0 = st.bias_rad_s, st.sigma_rad_s
        r = run_quaternion_filter(g, a, t, np.array([1.0, 0, 0, 0]), b0=b0, b0_sigma=s0,
                                  temp=np.full(n, 30.0))
        assert r.rest[t > 2.0].all()
        assert np.all(np.abs(r.bias[-1] - bias) < 3 * r.bias_sigma[-1]), (r.bias[-1] - bias)
        sig.append(r.bias_sigma[-1])
    assert np.all(np.abs(sig[0] / expected - 1) < 0.3), (sig[0], expected)
    assert np.all(sig[1] < 2 * expected), (sig[1], expected)


def test_still_start_before_take_off_teaches_the_bias(tmp_path):
    """The flight stands still for 5 s before take-off. The filter starts from the first
    second's mean (the alignment); the rest after it must improve the estimate the way a
    longer average does: against the simulator's truth, over six seeds, the error just
    before take-off is below 0.8 × the alignment's (RMS over seeds and axes; it was 0.85 ×
    when the rest update had a fixed variance that settles at 0.03 deg/s, and its σ grew
    above the alignment's), its σ below the alignment's on every axis, the error within 3σ."""
    from imucal.algo.attitude.offline_bias import still_start

    err, err_align = [], []
    for seed in range(6):
        p = tmp_path / f"f{seed}.mcap"
        simulate(SimSettings(scenario="flight", seed=seed, duration_s=25.0)).write(p)
        d, truth = calibrated_with_truth(p)
        k = int(np.searchsorted(d.t, 4.9))
        assert np.abs(d.truth_omega[:k + 1]).max() < 1e-6  # still until then
        st = still_start(d.gyro, d.accel, d.rate_hz, 1.0)
        assert st is not None
        b0, s0 = st.bias_rad_s, st.sigma_rad_s
        r = fuse(d, fuse_settings("quaternion"))
        e = r.bias[k] - truth[k]
        assert np.all(r.bias_sigma[k] < s0), (seed, r.bias_sigma[k], s0)
        assert np.all(np.abs(e) < 3 * r.bias_sigma[k]), (seed, e, r.bias_sigma[k])
        err.append(e)
        err_align.append(b0 - truth[k])
    rms, rms_align = np.sqrt(np.mean(np.square(err))), np.sqrt(np.mean(np.square(err_align)))
    assert rms < 0.8 * rms_align, (rms, rms_align)


@pytest.mark.parametrize("seed", [0, 1, 4])
def test_flight_bias_and_smoother_against_offline_vqf(tmp_path, seed):
    """The demo's flight scenario (2 min, manoeuvres to ±60°, hovers that keep turning),
    calibrated but 0.3 deg/s off: both bias estimates within 0.005 rad/s of the truth after
    10 s, the quaternion filter ≤ 1.1 × VQF and the smoother ≤ offline VQF in inclination.
    (Yaw drift against VQF's is not asserted here: on seeds 2 and 3 VQF's 0.23 and 0.32° are
    below what the same quaternion filter reaches given the simulator's true bias, 1.21 and
    1.07°: the rest of the yaw error, not the bias estimate, decides them — bench_attitude.py
    prints both.)"""
    p = tmp_path / "flight.mcap"
    simulate(SimSettings(scenario="flight", seed=seed)).write(p)
    d, truth = calibrated_with_truth(p)
    r = {m: fuse(d, fuse_settings(m)) for m in ("vqf", "vqf-offline", "quaternion", "smoother")}
    late = d.t > 10.0
    for m in ("quaternion", "smoother"):
        assert np.abs(r[m].bias[late] - truth[late]).max() < 0.005, m
    rm = {m: inclination_rmse_deg(x.q, d.truth_q) for m, x in r.items()}
    assert rm["quaternion"] <= 1.1 * rm["vqf"], rm
    assert rm["smoother"] <= rm["vqf-offline"], rm


def test_smoother_pass_weights():
    """Forward and backward passes: equal where both ends are still; a pass that starts in
    motion gets no weight at its start and half of it once its low-pass has forgotten it."""
    from imucal.algo.attitude.smoother import pass_weights

    t = np.arange(0.0, 60.0, 0.01)
    assert np.allclose(pass_weights(t, True, True, 3.0), 0.5)
    w = pass_weights(t, True, False, 3.0)  # the backward pass starts at the end, moving
    assert w[-1] < 1e-3 and abs(w[len(t) // 2] - 0.5) < 1e-4 and np.all(np.diff(w) <= 0)
    w = pass_weights(t, False, True, 3.0)
    assert w[0] > 1 - 1e-3 and abs(w[len(t) // 2] - 0.5) < 1e-4


def test_blend_weight_spectra_after_decimation():
    """blend_weight takes its spectra after _decimate (4 moving means of r samples, every r-th
    kept): a 0.05 Hz tilt keeps its power to 1 %, and a strong vibration at 99.6 Hz (sampled
    at 200 Hz; every r-th sample alone would fold it to 0.4 Hz) adds less than 10⁻⁴ of its
    power to any bin below 1 Hz; the length (so Welch's segments) is kept."""
    from scipy import signal

    from imucal.algo.attitude.smoother import _decimate

    fs, r = 200.0, 26
    t = np.arange(int(600 * fs)) / fs
    slow = 0.02 * np.sin(2 * np.pi * 0.05 * t)
    vib = 0.3 * np.sin(2 * np.pi * 99.6 * t + 0.3)
    y = _decimate(np.stack([slow, vib], axis=1), r)
    assert len(y) == -(-len(t) // r)
    f_full, p_full = signal.welch(slow, fs=fs, nperseg=int(60 * fs))
    f_d, p_d = signal.welch(y, fs=fs / r, nperseg=int(60 * fs / r), axis=0)
    k_full, k_d = np.argmax(p_full), np.argmax(p_d[:, 0])
    assert abs(f_full[k_full] - f_d[k_d]) < 0.01
    assert abs(p_d[:, 0].sum() / p_full.sum() - 1.0) < 0.01
    vib_power = 0.3 ** 2 / 2
    low = f_d < 1.0
    assert np.all(p_d[low, 1] * (f_d[1] - f_d[0]) < 1e-4 * vib_power)


def test_smoother_bias_where_the_backward_pass_starts_in_motion(tmp_path):
    """Flight seed 2 ends mid-manoeuvre, so the smoother's backward pass starts without an
    alignment: it must not learn its low-pass's start as bias (it did: 18 mrad/s near the end).
    Against the simulator's truth (a calibration 0.3 deg/s off, the bias drifting with the
    warming sensor): the combined bias within 1.5 mrad/s after the first 10 s (it was 2.3 with
    the backward pass's start learnt as bias), and the heading within 2.5° (it was 7.0; offline
    VQF's is 1.4)."""

    from imucal.algo.attitude.offline_bias import still_start
    from imucal.algo.attitude.smoother import _reverse

    p = tmp_path / "f2.mcap"
    simulate(SimSettings(scenario="flight", seed=2)).write(p)
    d, truth = calibrated_with_truth(p)
    gr, _ = _reverse(d.gyro, d.t)
    assert still_start(gr, d.accel[::-1], d.rate_hz) is None  # the end is in motion
    r = fuse(d, fuse_settings("smoother"))
    err = np.abs(r.bias - truth)[d.t > d.t[0] + 10.0]
    assert err.max() < 0.0015, err.max(axis=0)
    e = quat.multiply(r.q, quat.conjugate(d.truth_q))
    yaw = np.degrees(np.unwrap(quat.to_euler(e)[2]))
    assert np.abs(yaw - yaw[0]).max() < 2.5
