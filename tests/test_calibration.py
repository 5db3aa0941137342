"""Calibration against truth: the simulator's known errors, imu_tk's and the Ferraris method's
published reference results, the Cramér–Rao bound, and the refusals."""

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, SHARED_DATA, assert_one_line_error, run_here

from imucal.algo import multi_position as mp
from imucal.algo import six_position as sp
from imucal.algo import static_intervals as si
from imucal.algo.gyro_calibration import earth_rate_sensor
from imucal.algo.integration import integrate_segments, integrate_segments_reference
from imucal.analysis.calibrate import CalibrationSettings, calibrate, i2cdevlib_offsets
from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits
from imucal.io.imu_data import ImuData, PoseSpan
from imucal.io.load import load_imu
from imucal.sim.sensor_model import NoiseSettings
from imucal.sim.simulator import SimSettings, simulate

XSENS = SHARED_DATA / "imu_tk_xsens"
FERRARIS = SHARED_DATA / "madlab_ferraris"
needs_shared = pytest.mark.skipif(not SHARED_DATA.exists(), reason="../shared/data not present")

QUIET = NoiseSettings(accel_random_walk=0.0, gyro_random_walk=0.0)


def quiet_multi(tmp_path, seed=21, poses=26, spp=600, **kw):
    path = tmp_path / f"multi_{seed}.mcap"
    simulate(SimSettings(scenario="multi-position", seed=seed, poses=poses, samples_per_pose=spp,
                         noise=QUIET, warmup_c=0.0, **kw)).write(path)
    return load_imu(path)


def true_triangular(tp):
    return mp.triangular_from_matrix(np.array(tp["accel_calibration"]["matrix"]))


def test_multi_position_recovers_truth_within_3_sigma(tmp_path):
    d = quiet_multi(tmp_path)
    r = calibrate(d, CalibrationSettings(latitude_deg=50.45, height_m=180.0))
    assert math.isclose(r.gravity, d.truth_params["gravity"], rel_tol=1e-9)
    tp = d.truth_params
    s_true, a_true = true_triangular(tp)
    truth = np.concatenate([tp["accel_bias"], s_true, a_true])
    est = np.concatenate([r.accel_bias, r.accel_scale, r.accel_angles])
    z = (est - truth) / r.accel_sigma
    assert np.all(np.abs(z) < 3.0), z
    assert r.method == "multi" and len(r.intervals) == 26
    assert r.residual_after < 0.2 * r.residual_before
    # calibrated still norms equal local gravity
    assert abs(r.norms_after.mean() - tp["gravity"]) < 1e-3
    assert np.allclose(r.norms_after, tp["gravity"], atol=6e-3)  # pose means: σ ≈ 1.5 mm/s²
    # gyro bias, with the vertical Earth rate removed
    zg = (r.gyro_bias - np.array(tp["gyro_bias"])) / r.gyro_bias_sigma
    assert np.all(np.abs(zg) < 4.0), zg
    # gyro matrix, expressed in the accelerometer-defined frame: M = Q·T_g⁻¹ with Q = C·T_a
    q = r.accel_matrix @ np.array(tp["accel_T"])
    m_true = q @ np.linalg.inv(np.array(tp["gyro_T"]))
    assert np.abs(r.gyro_matrix - m_true).max() < 2e-3, r.gyro_matrix - m_true
    assert "rotations" in r.gyro_method


def test_earth_rate_removal_matters(tmp_path):
    """A still, level sensor at 50°N: its gyro reads bias + Ω·sin B along up (plus Ω·cos B north);
    removing the vertical part (and with the heading, all of it) recovers the bias."""
    from imucal.algo.gyro_calibration import gyro_bias
    from imucal.algo.quaternion import rotate_inverse, to_euler

    path = tmp_path / "still.mcap"
    simulate(SimSettings(scenario="static", seed=3, duration_s=600.0, noise=QUIET)).write(path)
    d = load_imu(path)
    true_b = np.array(d.truth_params["gyro_bias"])
    up = rotate_inverse(d.truth_q[0], [0, 0, 1.0])
    none = gyro_bias([d.gyro], None, None)
    vertical = gyro_bias([d.gyro], [up], 50.45)
    # heading of the sensor x axis, clockwise from north, from the true attitude (ENU world)
    x_world = np.array(d.truth_q[0])
    yaw = to_euler(x_world)[2]
    heading = 90.0 - math.degrees(yaw)
    full = gyro_bias([d.gyro], [up], 50.45, heading_deg=heading)
    e_none, e_vert, e_full = (np.linalg.norm(r.bias - true_b) for r in (none, vertical, full))
    assert e_none > 4e-5 and e_full < 1e-5, (e_none, e_vert, e_full)
    assert e_full < e_vert < e_none
    assert full.earth_rate_removed == "full" and vertical.earth_rate_removed == "vertical"


def test_earth_rate_sensor_frame():
    up = np.array([0.0, 0.0, 1.0])
    w = earth_rate_sensor(up, 90.0)
    assert np.allclose(w, [0, 0, 7.292115e-5])
    # level, x pointing north at the equator: all of it along x
    w = earth_rate_sensor(up, 0.0, heading_deg=0.0)
    assert np.allclose(w, [7.292115e-5, 0, 0], atol=1e-12)
    # x pointing east: Earth's rate is along −y (north is to the sensor's left... y points north)
    w = earth_rate_sensor(up, 0.0, heading_deg=90.0)
    assert np.allclose(w, [0, 7.292115e-5, 0], atol=1e-12)


def test_six_position_from_simulation(tmp_path):
    path = tmp_path / "six.mcap"
    simulate(SimSettings(scenario="six-position", seed=4, samples_per_pose=2000, noise=QUIET,
                         warmup_c=0.0)).write(path)
    d = load_imu(path)
    r = calibrate(d)
    tp = d.truth_params
    assert r.method == "six"
    assert np.abs(r.accel_bias - np.array(tp["accel_bias"])).max() < 0.002 * 9.81
    # the six-position matrix includes the ~1.5° placement tilts; the norms are still right
    assert np.allclose(r.norms_after, r.gravity, atol=2e-3)


def test_six_position_refuses_missing_orientation(tmp_path):
    path = tmp_path / "six.mcap"
    simulate(SimSettings(scenario="six-position", seed=4, samples_per_pose=300)).write(path)
    d = load_imu(path)
    d.poses = [p for p in d.poses if p.label != "y down"]
    with pytest.raises(ImucalError, match="missing: y down"):
        calibrate(d, CalibrationSettings(method="six"))


def test_too_few_poses_says_how_many_more(tmp_path):
    d = quiet_multi(tmp_path, seed=23, poses=8, spp=200)
    with pytest.raises(ImucalError, match=r"at least 12 \(4 more"):
        calibrate(d, CalibrationSettings(method="multi", model="9"))
    # the automatic model takes what 8 poses support, and says why not the full one
    r = calibrate(d, CalibrationSettings(method="multi"))
    assert r.accel_model == 6 and "9: not tried (8 poses" in r.model_reason
    d.poses = d.poses[:3]
    with pytest.raises(ImucalError, match="found 3 still pose.*at least 4.*each axis once up"):
        calibrate(d)


def _synthetic(ups, n=400, noise=0.03, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    blocks, poses, k = [], [], 0
    for i, u in enumerate(ups):
        u = np.asarray(u, float) / np.linalg.norm(u)
        blocks.append(np.tile(u * 9.81 * scale, (n, 1)) + rng.normal(0, noise, (n, 3)))
        poses.append(PoseSpan(i, k, k + n))
        k += n
    acc = np.concatenate(blocks)
    return ImuData(t=np.arange(k) * 0.01, accel=acc, gyro=rng.normal(0, 1e-3, (k, 3)), temp=None,
                   rate_hz=100.0, source="test", name="synthetic", poses=poses)


def test_refuses_poses_that_are_not_diverse():
    rng = np.random.default_rng(3)
    ups = [np.array([0, 0, 1.0]) + rng.normal(0, 0.25, 3) for _ in range(16)]
    with pytest.raises(ImucalError, match="not diverse enough"):
        calibrate(_synthetic(ups), CalibrationSettings(method="multi"))


def test_refuses_wrong_units():
    ups = mp.np.random.default_rng(1).normal(size=(16, 3))
    d = _synthetic(ups, scale=1 / 9.81)  # data in g, read as m/s²
    with pytest.raises(ImucalError, match="--accel-unit"):
        calibrate(d, CalibrationSettings(method="multi"))


def test_refuses_saturated_poses():
    ups = np.random.default_rng(2).normal(size=(16, 3))
    d = _synthetic(ups)
    d.saturated = np.zeros((d.n, 6), bool)
    d.saturated[450, 2] = True
    with pytest.raises(ImucalError, match="pose 2 .* saturated .* on z"):
        calibrate(d, CalibrationSettings(method="multi"))


def test_warns_when_temperature_changes(tmp_path):
    path = tmp_path / "warm.mcap"
    simulate(SimSettings(scenario="multi-position", seed=5, poses=14, samples_per_pose=300,
                         warmup_c=6.0, warmup_tau_s=60.0)).write(path)
    r = calibrate(load_imu(path))
    assert any("temperature changed" in w for w in r.warnings)


def test_detector_finds_poses_without_annotations(tmp_path):
    d = quiet_multi(tmp_path, seed=24, poses=16, spp=500)
    annotated = calibrate(d)
    d.poses = []
    detected = calibrate(d)
    assert detected.interval_source == "detector" and len(detected.intervals) == 16
    assert np.allclose(detected.accel_bias, annotated.accel_bias, atol=2e-3)


def test_variance_detector_fast_equals_reference():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(0, 1, (5000, 3)), axis=0) * 0.01 + 30000.0
    x[1000:2000] += rng.normal(0, 5, (1000, 3))
    for w in (11, 51, 101):
        a, b = si.variance_norm(x, w), si.variance_norm_reference(x, w)
        ok = ~np.isnan(b)
        assert np.array_equal(np.isnan(a), np.isnan(b))
        assert np.allclose(a[ok], b[ok], rtol=1e-6, atol=1e-9)


def test_detector_interval_convention():
    x = np.zeros((400, 3))
    x[150:200] = np.random.default_rng(0).normal(0, 1, (50, 3))  # a move
    x += np.random.default_rng(1).normal(0, 1e-3, x.shape)
    iv = si.detect(si.variance_norm(x, 11), 1e-3, 11)
    assert [(i.start, i.end) for i in iv] == [(5, 145), (205, 394)]


def test_gyro_integration_fast_equals_reference():
    rng = np.random.default_rng(0)
    rates = rng.normal(0, 2, (3000, 3))
    t = np.cumsum(rng.uniform(0.004, 0.006, 3000))
    starts, ends = np.array([0, 10, 1000, 2999]), np.array([3, 900, 2999, 2999])
    assert np.allclose(integrate_segments(rates, t, starts, ends),
                       integrate_segments_reference(rates, t, starts, ends), atol=1e-13)


def test_gyro_integration_twin_equals_the_kernel():
    """The vectorised twin a short recording runs (plain_below) against the compiled kernel:
    overlapping, empty, one-step and odd-length segments, fast turns."""
    from imucal._numba import plain_below

    rng = np.random.default_rng(5)
    rates = rng.normal(0, 3, (5000, 3))
    t = np.cumsum(rng.uniform(0.004, 0.006, 5000))
    starts = np.array([0, 10, 1000, 4999, 7, 7, 2500, 3])
    ends = np.array([3, 900, 4999, 4999, 8, 7, 3777, 1029])
    compiled = integrate_segments(rates, t, starts, ends)
    with plain_below(len(rates)):
        plain = integrate_segments(rates, t, starts, ends)
    assert np.allclose(plain, compiled, atol=1e-13) and not np.array_equal(plain, compiled)
    assert np.array_equal(plain[3], [1.0, 0.0, 0.0, 0.0]) and np.array_equal(plain[5], plain[3])
    with plain_below(len(rates) - 1):  # one row more than the limit: the kernel
        assert np.array_equal(integrate_segments(rates, t, starts, ends), compiled)


def _finite_difference_rotation(rates, t, starts, ends, m):
    """The central difference of each segment's rotation R(M) with respect to M's entries,
    as the small rotation δθ with dR = [δθ]×R (what integrate_segments_jacobian gives)."""
    from imucal.algo import quaternion as quat

    def rot(p):
        return quat.to_matrix(integrate_segments(rates @ p.reshape(3, 3).T, t, starts, ends))

    r0 = rot(m.ravel())
    out = np.empty((len(starts), 3, 9))
    for k in range(9):
        e = np.zeros(9)
        e[k] = 1e-6
        skew = (rot(m.ravel() + e) - rot(m.ravel() - e)) / 2e-6 @ np.swapaxes(r0, 1, 2)
        out[:, :, k] = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], -1)
    return out


def test_gyro_integration_jacobian_equals_finite_differences():
    """The analytic derivative of the segments' rotations with respect to M (the gyro fit's
    Jacobian) against central differences of integrate_segments — the compiled kernel and the
    vectorised twin a short recording runs, on fast turns (up to 0.05 rad a step), empty,
    one-step and overlapping segments — and the rotations it returns against
    integrate_segments."""
    from imucal._numba import plain_below
    from imucal.algo.integration import integrate_segments_jacobian

    rng = np.random.default_rng(5)
    rates = rng.normal(0, 3, (5000, 3))
    t = np.cumsum(rng.uniform(0.004, 0.006, 5000))
    starts = np.array([0, 10, 1000, 4999, 7, 7, 2500, 3])
    ends = np.array([3, 900, 4999, 4999, 8, 7, 3777, 1029])
    m = np.eye(3) + rng.normal(0, 0.02, (3, 3))
    fd = _finite_difference_rotation(rates, t, starts, ends, m)
    q, d = integrate_segments_jacobian(rates, t, starts, ends, m)
    with plain_below(len(rates)):
        q_plain, d_plain = integrate_segments_jacobian(rates, t, starts, ends, m)
    assert np.abs(fd).max() > 0.5  # the long segments turn M's error into large rotations
    assert np.allclose(d, fd, rtol=0, atol=3e-8) and np.allclose(d_plain, fd, rtol=0, atol=3e-8)
    assert np.allclose(d_plain, d, rtol=0, atol=1e-13)
    assert np.array_equal(d[3], np.zeros((3, 9))) and np.array_equal(d_plain[5], np.zeros((3, 9)))
    ref = integrate_segments(rates @ m.T, t, starts, ends)
    assert np.allclose(q, ref, atol=1e-13) and np.allclose(q_plain, ref, atol=1e-13)


def test_gyro_fit_jacobian_equals_finite_differences():
    """The rotation fit's analytic Jacobians — of the predicted up vectors and of the closed
    turns' closures — against the central differences the fit took before, at an M off the
    identity, on a Ferraris-like session with three full turns; and the Gauss–Newton fit with
    each gives the same M, far within its 1σ."""
    from imucal.algo import gyro_calibration as gc
    from imucal.algo.integration import integrate_segments_jacobian

    g, t, b, trans, u0, u1, _, turned = _ferraris_like(1)
    ub, tt, s, e = gc.move_samples(g, t, b, trans)
    u0, u1 = np.asarray(u0), np.asarray(u1)
    p = (np.eye(3) + np.random.default_rng(2).normal(0, 0.01, (3, 3))).ravel()

    def up(x):
        return (gc._predict(x.reshape(3, 3), ub, tt, s, e, u0) - u1).ravel()

    def clos(x):
        return gc._closure(gc._integrate(x.reshape(3, 3), ub, tt, s[turned], e[turned]),
                           u0[turned])

    q, d = integrate_segments_jacobian(ub, tt, s, e, p.reshape(3, 3))
    j_up, j_clos = gc._up_jacobian(q, d, u0), gc._closure_jacobian(q[turned], d[turned],
                                                                  u0[turned])
    fd_up, fd_clos = gc._jacobian(up, p, 3 * len(s)), gc._jacobian(clos, p, len(turned))
    assert np.abs(fd_up).max() > 0.5 and np.abs(fd_clos).max() > 1.0
    assert np.allclose(j_up, fd_up, rtol=0, atol=3e-8)
    assert np.allclose(j_clos, fd_clos, rtol=0, atol=3e-8)
    p_fd, r_fd, h_fd, _ = gc._gauss_newton(up, np.eye(3).ravel(), 30)
    p_an, r_an, h_an, _ = gc._gauss_newton(
        up, np.eye(3).ravel(), 30,
        lambda x: gc._up_jacobian(*integrate_segments_jacobian(ub, tt, s, e, x.reshape(3, 3)),
                                  u0))
    def sigma(r, h):
        return np.sqrt(np.diag((r @ r) / (2 * len(s) - 9) * np.linalg.inv(h)))

    assert np.all(np.abs(p_an - p_fd) < 1e-6 * sigma(r_an, h_an))
    assert np.allclose(sigma(r_an, h_an), sigma(r_fd, h_fd), rtol=1e-6, atol=0)


def test_cramer_rao_bound_is_reached():
    rng = np.random.default_rng(7)
    b, s, a = np.array([0.3, -0.2, 0.5]), np.array([1.02, 0.98, 1.01]), np.array([0.01, -0.005, 0.008])
    forward = mp.forward_matrix(s, a)
    ups = mp.np.array(rng.normal(size=(26, 3)))
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    f_true = np.repeat(ups * 9.81, 500, axis=0)
    crb = np.sqrt(np.diag(mp.cramer_rao(b, s, a, f_true, 0.03)))
    errs, errs_samples = [], []
    truth = np.concatenate([b, s, a])
    for _ in range(60):
        x = f_true @ forward.T + b + rng.normal(0, 0.03, f_true.shape)
        fit = mp.fit_poses(list(x.reshape(26, 500, 3)), 9.81)
        errs.append(np.concatenate([fit.bias, fit.scale, fit.angles]) - truth)
        if len(errs_samples) < 20:
            f2 = mp.fit(x, 9.81)
            errs_samples.append(np.concatenate([f2.bias, f2.scale, f2.angles]) - truth)
    rmse = np.sqrt(np.mean(np.square(errs), axis=0))
    ratio = rmse / crb
    assert 0.85 < ratio.mean() < 1.15 and np.all((ratio > 0.6) & (ratio < 1.45)), ratio
    # the reported 1σ matches the bound too
    assert np.allclose(fit.sigma / crb, 1.0, atol=0.2)
    # the per-sample form is biased: its scale errors have a non-zero mean of ≈ σ²/g²
    mean_scale_err = np.mean(errs_samples, axis=0)[3:6]
    assert np.all(mean_scale_err > 0) and np.mean(mean_scale_err) > 0.5 * (0.03 / 9.81) ** 2


@needs_shared
def test_reproduces_imu_tk_reference():
    from imucal.algo.imu_tk import imu_tk

    acc = np.loadtxt(XSENS / "xsens_acc.mat")
    gyr = np.loadtxt(XSENS / "xsens_gyro.mat")
    r = imu_tk(acc[:, 0], acc[:, 1:], gyr[:, 1:])
    assert r.multiplier == 6 and len(r.intervals) == 38
    assert f"{r.fit.cost:.7f}" == "0.1201312"
    assert np.allclose(r.fit.bias, [33124.18, 33275.18, 32364.42], atol=0.005)
    assert np.allclose(1 / np.diag(r.upper), [414.5, 412.0, 414.6], atol=0.06)
    assert np.allclose(r.gyro_bias, [32777.14, 32459.81, 32511.84], atol=0.005)
    assert np.allclose(1 / np.diag(r.gyro.matrix), [4778, 4764, 4774], atol=1.0)


@needs_shared
def test_reproduces_ferraris_reference(tmp_path):
    df = pd.read_csv(FERRARIS / "example_ferraris_session.csv")
    regions = json.loads((FERRARIS / "example_ferraris_session_list.json").read_text())
    acc = df[["acc_x", "acc_y", "acc_z"]].to_numpy()
    gyr = df[["gyr_x", "gyr_y", "gyr_z"]].to_numpy()
    names = {"x_p": "x up", "x_a": "x down", "y_p": "y up", "y_a": "y down", "z_p": "z up",
             "z_a": "z down"}
    means = {names[k]: acc[v["start"]:v["end"]].mean(0) for k, v in regions.items() if k in names}
    for label, m in means.items():  # the automatic axis identification agrees with the labels
        assert sp.orientation_of(m) == label
    r = sp.six_position(means, 9.81)
    assert np.allclose(r.bias, [0.537, -0.616, 0.399], atol=5e-4)
    assert np.allclose(r.scale, [0.9968, 1.0024, 1.0234], atol=5e-5)
    static = np.concatenate([gyr[regions[k]["start"]:regions[k]["end"]] for k in names])
    assert np.allclose(static.mean(0), [-0.600, -0.370, 0.059], atol=5e-4)
    norms = [np.linalg.norm(((acc[v["start"]:v["end"]] - r.bias) @ r.matrix.T).mean(0))
             for k, v in regions.items() if k in names]
    assert 9.8094 < min(norms) and max(norms) < 9.8107
    # the full pipeline on the same recording as a contract CSV: detection + identification
    csv = tmp_path / "ferraris.csv"
    pd.DataFrame({"t": df.n_samples / 102.4, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
                  "gx": gyr[:, 0], "gy": gyr[:, 1], "gz": gyr[:, 2]}).to_csv(csv, index=False)
    out = json.loads(run_here("calibrate", csv, "--method", "six", "--gyro-unit", "dps",
                             "--gravity", "9.81", "--init", "3", "--json").stdout)
    assert np.allclose(out["accel"]["bias"], [0.537, -0.616, 0.399], atol=0.01)
    assert np.allclose(out["accel"]["scale"], [0.9968, 1.0024, 1.0234], atol=0.002)


def test_i2cdevlib_offsets():
    class R:
        accel_bias = np.array([0.1, -0.2, 9.80665 * 0.05])
        gyro_bias = np.radians([1.0, -2.0, 0.5])

    out = i2cdevlib_offsets(R)
    assert all(v % 2 == 0 for v in out["accel_offset_delta"])  # bit 0 untouched
    assert out["accel_offset_delta"][2] == -102  # 0.05 g × 2048 LSB/g, even
    assert out["gyro_offset_delta"] == [-33, 66, -16]  # 32.8 LSB per deg/s, opposite sign
    assert out["gyro_offset"] == out["gyro_offset_delta"]  # the earlier name, kept
    assert out["arduino"][3] == "mpu.setXGyroOffset(mpu.getXGyroOffset() + (-33));"


class _Mpu6050Offsets:
    """The offset registers an i2cdevlib sketch reads and writes, for running the printed lines
    (they are valid Python: a call, a trailing semicolon)."""

    def __init__(self, accel: list[int], gyro: list[int]):
        self.reg = {f"{ax}{kind}": v for kind, vals in (("Accel", accel), ("Gyro", gyro))
                    for ax, v in zip("XYZ", vals, strict=True)}

    def __getattr__(self, name: str):
        if name.startswith("get") and name.endswith("Offset"):
            return lambda: self.reg[name[3:-6]]
        if name.startswith("set") and name.endswith("Offset"):
            return lambda v: self.reg.__setitem__(name[3:-6], v)
        raise AttributeError(name)


@pytest.mark.parametrize("before", [[0, 0, 0], [220, 76, -85]])  # reset; i2cdevlib MPU6050_DMP6
def test_i2cdevlib_lines_null_the_gyro_bias_whatever_the_offsets_recorded_with(before):
    """Finding T9-4: the bias is measured after the offsets the recording was made with, so the
    lines must add to them. True bias (1.0, −2.0, 0.5) deg/s; with offsets O set the recording
    reads bias + O/32.8 deg/s; after the lines the chip's bias is within half an LSB (0.015
    deg/s) of 0. The absolute lines left −O/32.8: 6.7 deg/s on x with the DMP6 example's 220."""
    true_dps = np.array([1.0, -2.0, 0.5])
    accel_true_g = np.array([0.01, -0.02, 0.05])
    accel_before = [1000, -2000, 1500]

    class R:
        gyro_bias = np.radians(true_dps + np.array(before) / 32.8)
        accel_bias = accel_true_g * 9.80665  # the accelerometer's registers: deltas already

    mpu = _Mpu6050Offsets(accel_before, before)
    for line in i2cdevlib_offsets(R)["arduino"]:
        exec(line, {"mpu": mpu})  # noqa: S102 - the printed lines, run against the model
    after_dps = true_dps + np.array([mpu.reg[f"{ax}Gyro"] for ax in "XYZ"]) / 32.8
    assert np.abs(after_dps).max() <= 0.5 / 32.8 + 1e-12
    # the accelerometer's, as before: 2048 LSB/g on top of the registers it was recorded with
    after_g = accel_true_g + (np.array([mpu.reg[f"{ax}Accel"] for ax in "XYZ"]) -
                              accel_before) / 2048
    assert np.abs(after_g).max() <= 1 / 2048 + 1e-12


def test_calibrate_cli_contract_and_apply(tmp_path, multi_session):
    cal = tmp_path / "cal.json"
    proc = run_here("calibrate", multi_session, "-o", cal, "--json", "--latitude", "50.45")
    printed = json.loads(proc.stdout)
    on_disk = json.loads(cal.read_text())
    assert printed["accel"] == on_disk["accel"] and printed["gyro"] == on_disk["gyro"]
    assert on_disk["format"] == "imucal-calibration/2"  # /2: may hold a temperature model
    assert on_disk["model"] == "corrected = matrix @ (measured - bias)"
    assert math.isclose(on_disk["gravity"], 9.8111, abs_tol=1e-3)
    for k in ("bias", "matrix", "residual_rms"):
        assert k in on_disk["accel"]
    assert np.array(on_disk["gyro"]["matrix"]).shape == (3, 3)
    assert len(on_disk["static_intervals"]["intervals"]) == on_disk["poses"] == 14
    human = run_here("calibrate", multi_session).stdout
    assert "bias, mg" in human and "±" in human and "residual" in human
    raw_csv, cal_csv = tmp_path / "raw.csv", tmp_path / "cal.csv"
    run_here("export", multi_session, "-o", raw_csv)
    run_here("export", multi_session, "-o", cal_csv, "--calibration", cal)
    raw, fixed = load_imu(raw_csv), load_imu(cal_csv)
    c = np.array(on_disk["accel"]["matrix"])
    assert np.allclose(fixed.accel, (raw.accel - on_disk["accel"]["bias"]) @ c.T, atol=1e-7)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "something else"}')
    assert_one_line_error(run_here("export", multi_session, "-o", raw_csv, "--calibration", bad,
                                  check=False), "not an imucal calibration file")


def test_calibrate_cli_refusal_is_one_line(tmp_path, flight_session):
    assert_one_line_error(run_here("calibrate", flight_session, check=False), "pose")


def test_simulated_defaults_are_accurate(tmp_path):
    """With the default simulator (random walk, self-heating) the result is still close."""
    path = tmp_path / "m.mcap"
    simulate(replace(SimSettings(scenario="multi-position", seed=9, poses=26,
                                 samples_per_pose=1000))).write(path)
    d = load_imu(path)
    r = calibrate(d, CalibrationSettings(latitude_deg=50.45))
    s_true, a_true = true_triangular(d.truth_params)
    assert np.abs(r.accel_bias - d.truth_params["accel_bias"]).max() < 0.015  # 1.5 mg
    assert np.abs(r.accel_scale - s_true).max() < 5e-4
    assert np.degrees(np.abs(r.accel_angles - a_true)).max() < 0.03


def test_calibration_file_round_trip(tmp_path, multi_session):
    """The calibration file module writes what calibrate found and reads back the same model;
    a file without imucal's extra keys reads the same way."""
    import json

    from imucal.io import calibration_file as cf

    r = calibrate(load_imu(multi_session))
    cal = r.calibration()
    path = tmp_path / "cal.json"
    cf.write_calibration(path, cal)
    back = cf.read_calibration(path)
    for name in ("accel_bias", "accel_matrix", "gyro_bias", "gyro_matrix"):
        assert np.array_equal(getattr(back, name), getattr(r, name)), name
    assert back.gravity == r.gravity
    obj = json.loads(path.read_text())
    assert obj == {**r.to_json(), "created": obj["created"]}
    assert obj["poses"] == len(r.intervals) and obj["accel"]["residual_rms"] == r.residual_after
    core = cf.Calibration(back.accel_bias, back.accel_matrix, back.gyro_bias, back.gyro_matrix,
                          back.gravity)
    cf.write_calibration(tmp_path / "core.json", core)
    again = cf.read_calibration(tmp_path / "core.json")
    assert np.array_equal(again.accel_matrix, r.accel_matrix) and again.gravity == r.gravity


def _hand_held_csv(tmp_path, seed: int, **kw):
    """Issue 12's real recording, simulated: an MPU-6050 in raw counts (±2 g, ±250 deg/s),
    100 Hz, a 36 s still start, then 10 poses held by hand for 2–4 s with tremor; written as
    the contract CSV in counts, as a user would have it."""
    from imucal import mpu6050

    path = tmp_path / f"hand_{seed}.mcap"
    simulate(SimSettings(scenario="hand-held", seed=seed, **kw)).write(path)
    d = load_imu(path)
    csv = tmp_path / f"hand_{seed}.csv"
    acc = np.rint(d.accel / (mpu6050.G0 / 16384)).astype(int)
    gyr = np.rint(np.degrees(d.gyro) * 131).astype(int)
    pd.DataFrame({"t": d.t, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2], "gx": gyr[:, 0],
                  "gy": gyr[:, 1], "gz": gyr[:, 2], "temp": d.temp}).to_csv(csv, index=False)
    return csv, d


def _truth_bias_at(tp, temp_c):
    return np.array(tp["accel_bias"]) + np.array(tp["accel_tempco"]) * (temp_c - tp["temp_ref_c"])


def test_hand_held_counts_csv_gets_a_supported_model(tmp_path):
    """10 hand-held poses do not determine the non-orthogonality between x and y: the automatic
    model is bias + scale, says why and what to add, and its biases are within 3σ of truth."""
    csv, d = _hand_held_csv(tmp_path, seed=3)
    out = json.loads(run_here("calibrate", csv, "--accel-unit", "counts", "--gyro-unit", "counts",
                             "--latitude", "50.45", "--height", "180", "--json").stdout)
    acc = out["accel"]
    assert acc["model"] == 6 and acc["model_name"] == "bias + scale"
    assert "not identifiable" in acc["model_reason"] or "not tried" in acc["model_reason"]
    assert any("tilted about 45°" in a for a in acc["model_advice"]), acc["model_advice"]
    assert out["poses"] >= 10
    t_ref = out["reference_temperature_c"]
    assert t_ref is not None and 25.0 < t_ref < 27.0
    z = (np.array(acc["bias"]) - _truth_bias_at(d.truth_params, t_ref)) / np.array(
        acc["bias_sigma"])
    assert np.all(np.abs(z) < 3.0), z
    assert out["static_intervals"]["initial_still_s"] == pytest.approx(10.0, abs=0.1)
    # the full model, asked for, is refused with the real cause — never "not still"
    proc = run_here("calibrate", csv, "--accel-unit", "counts", "--gyro-unit", "counts",
                   "--model", "9", check=False)
    assert_one_line_error(proc, "9-parameter")
    assert "not still" not in proc.stderr


def test_auto_model_picks_9_when_the_poses_determine_it(tmp_path):
    d = quiet_multi(tmp_path, seed=21)
    r = calibrate(d, CalibrationSettings(latitude_deg=50.45, height_m=180.0))
    assert r.accel_model == 9 and "chosen by the data" in r.model_reason
    assert r.model_advice == []
    r6 = calibrate(d, CalibrationSettings(model="6"))
    assert r6.accel_model == 6 and np.all(r6.accel_angles == 0)
    # the 6-parameter fit cannot express the unit's non-orthogonality: its residual is larger
    assert r6.residual_after > r.residual_after


def test_short_still_start_is_used_and_said(tmp_path):
    csv, _ = _hand_held_csv(tmp_path, seed=4, still_start_s=5.0)
    out = json.loads(run_here("calibrate", csv, "--accel-unit", "counts", "--gyro-unit", "counts",
                             "--json").stdout)
    used = out["static_intervals"]["initial_still_s"]
    # the table start, then the first pose held by hand (still, by the variance): < 10 s
    assert 4.0 < used < 9.5 and any("initial still period" in w for w in out["warnings"])


def test_gyro_fit_on_the_moves_only_equals_the_whole_session():
    from imucal.algo.gyro_calibration import move_samples

    rng = np.random.default_rng(0)
    gyro = rng.normal(0, 1, (5000, 3))
    t = np.cumsum(rng.uniform(0.009, 0.011, 5000))
    trans = [(100, 400), (1000, 1003), (4000, 4999)]
    g2, t2, a, b = move_samples(gyro, t, np.array([0.1, 0.2, 0.3]), trans)
    starts, ends = np.array([x for x, _ in trans]), np.array([y for _, y in trans])
    assert len(g2) == 301 + 4 + 1000
    m = np.array([[1.01, 0.02, 0.0], [0.0, 0.99, 0.01], [0.0, 0.0, 1.0]])
    whole = integrate_segments((gyro - [0.1, 0.2, 0.3]) @ m.T, t, starts, ends)
    compact = integrate_segments(g2 @ m.T, t2, a, b)
    assert np.allclose(whole, compact, atol=1e-14)


def _bias_z(tmp_path, seed, **kw):
    path = tmp_path / f"cov_{seed}.mcap"
    simulate(SimSettings(scenario="multi-position", seed=seed, poses=14, samples_per_pose=200,
                         **kw)).write(path)
    d = load_imu(path)
    r = calibrate(d)
    truth = _truth_bias_at(d.truth_params, r.reference_temperature_c)
    return (r.accel_bias - truth) / r.accel_sigma[:3], r


def test_bias_sigma_covers_like_a_sigma(tmp_path):
    """Across simulated captures (default noise with random walk; 14 poses × 2 s) the reported
    1σ of each bias covers the error like a 1σ: about 68 % within 1σ, none beyond 4σ; with
    the temperature drifting 4 °C during the capture, still none beyond 4σ (the biases hold at
    reference_temperature_c, and 1σ widens by the drift it cannot model)."""
    z = np.concatenate([_bias_z(tmp_path, seed, warmup_c=0.0)[0] for seed in range(10)])
    inside = np.mean(np.abs(z) < 1.0)
    assert 0.45 < inside < 0.9 and np.abs(z).max() < 4.0, (inside, z)
    warm = [_bias_z(tmp_path, 100 + seed, warmup_c=4.0, warmup_tau_s=60.0) for seed in range(4)]
    zw = np.concatenate([w[0] for w in warm])
    assert np.abs(zw).max() < 4.0, zw
    assert all(w[1].reference_temperature_c is not None for w in warm)
    assert any("temperature changed" in " ".join(w[1].warnings) for w in warm)


def test_block_variance_equals_the_sliding_variance_at_block_centres():
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, (5000, 3)) + 9.8
    x[2000:2100] += rng.normal(0, 5, (100, 3))
    v, c = si.block_variance_norm(x, 101)
    assert np.allclose(v, si.variance_norm(x, 101)[c], rtol=1e-9)


SAMPLE_LOGS = ROOT / "sample_logs"


@pytest.mark.parametrize("annotations", [True, False])
def test_samples_per_pose_longer_than_the_holds_is_named_as_the_cause(annotations):
    """Tester's F21: --samples-per-pose 100000 said "found 0 still pose(s)" and advised
    recording more poses, not a word about the option that left all 26 out."""
    from imucal.analysis.calibrate import detect_intervals, resolve_gravity

    data = load_imu(SAMPLE_LOGS / "multi_position.mcap")
    settings = CalibrationSettings(use_annotations=annotations)
    ivs = detect_intervals(data, settings, resolve_gravity(settings)[0]).intervals
    lengths = sorted(iv.samples for iv in ivs)
    # annotated holds are fixed: one more than the second longest keeps one pose; the
    # detector's grow with its threshold, so beyond the recording leaves none for it
    n = lengths[-2] + 1 if annotations else data.n + 1
    extra = () if annotations else ("--no-annotations",)
    proc = run_here("calibrate", SAMPLE_LOGS / "multi_position.mcap", "--samples-per-pose", n,
                   *extra, check=False)
    short = sum(k < n for k in lengths)
    assert_one_line_error(proc, f"--samples-per-pose {n} left out {short} of the {len(ivs)} "
                          f"still intervals", f"they hold {lengths[0]:,} to {lengths[-1]:,}",
                          f"--samples-per-pose {lengths[0]} or less")
    assert proc.returncode == 2
    ok = run_here("calibrate", SAMPLE_LOGS / "multi_position.mcap", "--samples-per-pose",
                 lengths[0], *extra, "--json")  # every interval kept
    assert json.loads(ok.stdout)["poses"] == len(ivs)


def test_a_recording_too_short_is_named_so_not_moving(tmp_path):
    # a 1 s still recording ends where a still start of 2 s was needed: it did not move
    run_here("simulate", "static", "-o", tmp_path / "s1.mcap", "--duration", "1")
    run_here("export", tmp_path / "s1.mcap", "-o", tmp_path / "s1.csv")
    proc = run_here("calibrate", tmp_path / "s1.csv", check=False)
    assert_one_line_error(proc, "the recording is only 1.0 s long")
    assert "moves" not in proc.stderr and "at least 2 s" in proc.stderr
    # one that does move after 1 s (of 5) is still told so
    rng = np.random.default_rng(0)
    t = np.arange(500) / 100.0
    acc = np.tile([0.0, 0.0, 9.81], (500, 1)) + rng.normal(0, 0.02, (500, 3))
    acc[100:, 0] += 3.0 * np.sin(2 * np.pi * 2.0 * t[100:])
    rows = np.column_stack([t, acc, rng.normal(0, 0.001, (500, 3))])
    p = tmp_path / "moves.csv"
    np.savetxt(p, rows, delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="")
    assert_one_line_error(run_here("calibrate", p, check=False),
                          "does not start still: the sensor moves after")


G_TRUE = np.radians(np.array([[0.02, 0.08, -0.05], [-0.1, 0.01, 0.06], [0.04, -0.07, 0.03]])) / 9.81
"""A g-sensitivity of the MPU-6050's datasheet size (≈ 0.1 deg/s per g), rad/s per m/s²."""


def test_gyro_g_sensitivity_is_found_and_its_bias_sigma_covers(tmp_path):
    """Simulated captures (14 poses, default noise with random walk) with a gyro that reads
    G·a more at rest: the F test accepts the term on every axis, G is within 4σ of truth and
    the bias (the intercept) within 4σ; without the term it is not accepted (today's σ)."""
    z, zg = [], []
    for seed in range(6):
        path = tmp_path / f"g_{seed}.mcap"
        simulate(SimSettings(scenario="multi-position", seed=seed, poses=14, samples_per_pose=200,
                             warmup_c=0.0)).write(path)
        d = load_imu(path)
        tp = d.truth_params
        st = CalibrationSettings(latitude_deg=tp["latitude_deg"], height_m=tp["height_m"])
        assert calibrate(d, st).gyro_g_sensitivity is None
        a_cal = (d.accel - tp["accel_bias"]) @ np.linalg.inv(np.array(tp["accel_T"])).T
        r = calibrate(replace(d, gyro=d.gyro + a_cal @ G_TRUE.T), st)
        gs = r.gyro_g_sensitivity
        assert gs is not None and gs.accepted.all(), seed
        zg.append(((gs.matrix - G_TRUE) / gs.sigma).ravel())
        z.append((r.gyro_bias - np.array(tp["gyro_bias"])) / r.gyro_bias_sigma)
        out = r.to_json()["gyro"]["g_sensitivity"]
        assert np.allclose(out["matrix"], gs.matrix) and out["accepted"] == [True] * 3
    assert np.abs(np.concatenate(zg)).max() < 4.0, zg
    assert np.abs(np.concatenate(z)).max() < 4.0, z


@needs_shared
def test_xsens_gyro_bias_sigma_is_what_held_out_poses_show():
    """imu_tk's Xsens capture (44 poses): the still gyro means depend on orientation (p < 1e-15
    on every axis); after G·a the bias 1σ is < 0.02 deg/s (0.25–0.49 read as random walk), and
    the bias from the first half of the poses agrees with that from the second half within
    3σ (their σ combined) — a check without truth."""
    from imucal.algo.gyro_calibration import gyro_bias

    acc = np.loadtxt(XSENS / "xsens_acc.mat")
    gyr = np.loadtxt(XSENS / "xsens_gyro.mat")
    n = min(len(acc), len(gyr))
    d = ImuData(t=acc[:n, 0] - acc[0, 0], accel=(acc[:n, 1:] - 32768) / 414.5,
                gyro=(gyr[:n, 1:] - 32768) / 4772, temp=None, rate_hz=100.0, source="csv",
                name="xsens")
    r = calibrate(d, CalibrationSettings(gravity_mps2=9.81744))
    gs = r.gyro_g_sensitivity
    assert gs is not None and gs.accepted.all() and gs.p_value.max() < 1e-15
    dps_per_g = np.degrees(np.abs(gs.matrix).max(axis=1)) * 9.81
    assert np.all((0.05 < dps_per_g) & (dps_per_g < 0.3)), dps_per_g
    assert np.degrees(r.gyro_bias_sigma).max() < 0.02
    ivs = r.intervals
    ups = [(iv.accel_mean - r.accel_bias) @ r.accel_matrix.T for iv in ivs]
    t_mid = np.array([d.t[iv.start] for iv in ivs])
    half = t_mid < np.median(t_mid)
    parts = []
    for sel in (half, ~half):
        k = np.flatnonzero(sel)
        parts.append(gyro_bias([d.gyro[ivs[i].start:ivs[i].stop] for i in k],
                               [ups[i] for i in k], None, t_mid=t_mid[k], gravity_mps2=9.81744))
    assert all(p.g_sensitivity is not None for p in parts)
    z = (parts[0].bias - parts[1].bias) / np.hypot(parts[0].sigma, parts[1].sigma)
    assert np.abs(z).max() < 3.0, z


def _ferraris_like(seed: int, rate: float = 200.0):
    """Gyro of a Ferraris-like session with known M: 12 moves of ±90°/180° about body axes
    (smooth sin² rate profiles, 0.5 s holds), and a 360° turn about each axis the first time
    it points vertically; white noise 2 mrad/s, up vectors with 1 mrad noise."""
    from imucal.algo import quaternion as quat

    rng = np.random.default_rng(seed)
    m_true = (np.eye(3) + np.diag(rng.uniform(-0.02, 0.02, 3))
              + rng.uniform(-0.01, 0.01, (3, 3)) * (1 - np.eye(3)))
    minv = np.linalg.inv(m_true)
    b = rng.uniform(-0.02, 0.02, 3)
    e = np.eye(3)
    plan = [(0, 90), (1, 90), (2, 180), (0, -90), (1, 180), (0, 90), (2, 90), (1, -90),
            (0, 180), (2, -90), (1, 90), (0, -90)]
    q = np.array([1.0, 0, 0, 0])
    gyro, ups, trans, turned = [], [], [], []
    n = 0
    def hold():
        nonlocal n
        k = int(0.5 * rate)
        gyro.append(b + rng.normal(0, 0.002, (k, 3)))
        up = quat.rotate_inverse(q, np.array([0, 0, 1.0]))
        ups.append(up + rng.normal(0, 1e-3, 3))
        n += k
        return n
    def move(axis, deg, dur):
        nonlocal q, n
        k = int(dur * rate)
        s = (np.arange(k) + 0.5) / k
        theta = math.radians(deg)
        w = (2 * theta / dur) * np.sin(np.pi * s) ** 2
        gyro.append((w[:, None] * axis) @ minv.T + b + rng.normal(0, 0.002, (k, 3)))
        q = quat.multiply(q, quat.from_rotvec(theta * axis))
        q = q / np.linalg.norm(q)
        n += k
    end = hold()
    done = set()
    for ax, deg in plan:
        move(e[ax], deg, 1.0 + abs(deg) / 180)
        start = end
        end = hold()
        trans.append((start - 1, end - int(0.5 * rate)))
        up = quat.rotate_inverse(q, np.array([0, 0, 1.0]))
        j = int(np.argmax(np.abs(up)))
        if j not in done and abs(up[j]) > 0.999:
            done.add(j)
            move(np.sign(up[j]) * e[j], 360.0, 2.0)
            start = end
            end = hold()
            trans.append((start - 1, end - int(0.5 * rate)))
            turned.append(len(trans) - 1)
    g = np.concatenate(gyro)
    t = np.arange(len(g)) / rate
    u = np.array(ups)
    return g, t, b, trans, u[:-1], u[1:], m_true, turned



def test_turn_angle_is_the_rotation_about_up():
    """turn_angle_rad (closed_turns' raw angle and gyro.closed_turns' angle_deg): a sin² rate
    profile turning 360° about a tilted up, plus a rate across it, integrates to 2π about up
    (the trapezoid's error at 200 Hz is below 1e-6 rad), signed by the right-hand rule."""
    from imucal.algo.gyro_calibration import turn_angle_rad

    up = np.array([0.3, -0.2, 0.9])
    u = up / np.linalg.norm(up)
    across = np.cross(u, [1.0, 0.0, 0.0])
    t = np.arange(401) / 200.0
    w = 2 * np.pi * np.sin(np.pi * t / 2.0) ** 2  # ∫ over 2 s = 2π
    rates = w[:, None] * u + 0.3 * np.cos(t)[:, None] * across
    assert turn_angle_rad(rates, t, 5.0 * up) == pytest.approx(2 * np.pi, abs=1e-6)
    assert turn_angle_rad(rates, t, -up) == pytest.approx(-2 * np.pi, abs=1e-6)


def test_closed_turns_are_found_and_fitted_against_truth():
    """Simulated truth (a Ferraris-like gyro session with known M): the three full turns are
    found — and no other move — and the fit with them recovers M within 3.5σ on every entry;
    each turn closes at 360° within 3σ of the closure σ M's uncertainty gives."""
    from imucal.algo.gyro_calibration import closed_turns, fit_gyro_rotations

    z = []
    for seed in range(6):
        g, t, b, trans, u0, u1, m_true, turned = _ferraris_like(seed)
        k = closed_turns(g, t, b, trans, u0, u1)
        assert list(np.flatnonzero(k)) == turned and k.max() == 1
        f = fit_gyro_rotations(g, t, b, trans, u0, u1, turns=k)
        z.append(((f.matrix - m_true) / f.sigma.reshape(3, 3)).ravel())
        assert np.all(np.abs(f.turn_closure_rad) < 3 * f.turn_closure_sigma_rad)
        # without closed turns the fit is the moves-only one
        f0 = fit_gyro_rotations(g, t, b, trans, u0, u1, turns=np.zeros(len(k), int))
        assert np.array_equal(f0.matrix, fit_gyro_rotations(g, t, b, trans, u0, u1).matrix)
    assert np.abs(np.concatenate(z)).max() < 3.5, z


@needs_shared
def test_ferraris_full_turns_close_at_360(tmp_path):
    """The Ferraris example's three 360° turns (x_rot, y_rot, z_rot in the session list) are
    used: before, the moves alone (the up vector is blind to a turn about the vertical) left
    the y turn 4.2° (1.2 %) short at 3σ; now each turn closes within 2σ (M's σ and the
    assumed 1° return combined), M's diagonal agrees with the Ferraris method's (the turns
    alone: ∫(ω − b)/360° per axis) within 2σ, and a turn held out of the fit closes within
    3σ of what the others predict."""
    from imucal.algo.gyro_calibration import closed_turns, fit_gyro_rotations
    from imucal.analysis.calibrate import _transitions

    df = pd.read_csv(FERRARIS / "example_ferraris_session.csv")
    regions = json.loads((FERRARIS / "example_ferraris_session_list.json").read_text())
    csv = tmp_path / "ferraris.csv"
    pd.DataFrame({"t": df.n_samples / 102.4, "ax": df.acc_x, "ay": df.acc_y, "az": df.acc_z,
                  "gx": df.gyr_x, "gy": df.gyr_y, "gz": df.gyr_z}).to_csv(csv, index=False)
    out = json.loads(run_here("calibrate", csv, "--gyro-unit", "dps", "--json").stdout)
    turns = out["gyro"]["closed_turns"]
    assert len(turns) == 3 and "(3 of them closed full turns)" in out["gyro"]["reason"]
    for name, tr in zip(("x_rot", "y_rot", "z_rot"), turns, strict=True):
        assert abs(tr["start"] - regions[name]["start"]) < 5
        assert abs(tr["end"] - regions[name]["end"]) < 5
        assert abs(abs(tr["angle_deg"]) - 360.0) == pytest.approx(abs(tr["closure_deg"]),
                                                                  abs=0.05)
        assert abs(tr["closure_deg"]) < 2 * math.hypot(tr["closure_sigma_deg"], 1.0), tr
    assert abs(turns[1]["closure_deg"]) < 1.5
    m = np.array(out["gyro"]["matrix"])
    ms = np.array(out["gyro"]["matrix_sigma"])
    bias = np.degrees(out["gyro"]["bias"])
    gyr = df[["gyr_x", "gyr_y", "gyr_z"]].to_numpy()
    t = (df.n_samples / 102.4).to_numpy()
    cols = []
    for j, name in enumerate(("x_rot", "y_rot", "z_rot")):
        a, b = regions[name]["start"], regions[name]["end"]
        turned = np.trapezoid(gyr[a:b + 1] - bias, t[a:b + 1], axis=0)
        cols.append(turned / (360.0 * np.sign(turned[j])))
    m_ferraris = np.linalg.inv(np.column_stack(cols))
    z = (np.diag(m) - np.diag(m_ferraris)) / np.hypot(np.diag(ms), 1.0 / 360.0)
    assert np.abs(z).max() < 2.0, z
    # held out: each turn in turn left out of the fit, predicted by the rest
    d = load_imu(csv, CsvUnits(gyro_unit="dps"))
    r = calibrate(d)
    ups = [(iv.accel_mean - r.accel_bias) @ r.accel_matrix.T for iv in r.intervals]
    ups = [u / np.linalg.norm(u) for u in ups]
    trans, u0, u1 = _transitions(d, r.intervals, ups)
    k = closed_turns(d.gyro, d.t, r.gyro_bias, trans, u0, u1)
    for i in np.flatnonzero(k):
        kk = k.copy()
        kk[i] = 0
        f = fit_gyro_rotations(d.gyro, d.t, r.gyro_bias, trans, u0, u1, turns=kk)
        a, b = trans[i]
        ax = int(np.argmax(np.abs(u0[i])))
        rate = (d.gyro[a:b + 1] - r.gyro_bias) @ f.matrix.T @ u0[i]
        short = abs(math.degrees(np.trapezoid(rate, d.t[a:b + 1]))) - 360.0
        sig = math.hypot(360.0 * f.sigma.reshape(3, 3)[ax, ax], 1.0)
        assert abs(short) < 3 * sig, (i, short, sig)


def test_gyro_matrix_sigma_covers_and_rest_readings_beat_one_bias(tmp_path):
    """Simulated multi-position captures (default noise and warm-up, 14 poses × 2 s): the gyro
    matrix' 1σ covers its error against the simulator's truth in the recording's clock and the
    calibrated accelerometer's frame (sim.truth.gyro_matrix_truth "frame": what the moves
    determine) about like a 1σ, and taking each move's rest readings off (before and after it)
    instead of the capture's one bias leaves a smaller error than the one bias does.
    (bench/bench_calibration.py --only gyro-coverage: 50 seeds, 64 % / 93 % within 1σ / 2σ,
    RMS error 2.8 → 2.1e-4.) Against the sensor's own T_g⁻¹ per true second the board clock's
    error (±0.1 %) is in every entry of the diagonal, which no residual shows."""
    from imucal.algo.gyro_calibration import closed_turns, fit_gyro_rotations
    from imucal.analysis.calibrate import _transitions
    from imucal.sim.truth import gyro_matrix_truth

    z, e_now, e_one = [], [], []
    for seed in range(8):
        path = tmp_path / f"g{seed}.mcap"
        sim = simulate(SimSettings(scenario="multi-position", seed=seed, poses=14,
                                   samples_per_pose=200))
        sim.write(path)
        d = load_imu(path)
        r = calibrate(d, CalibrationSettings(latitude_deg=50.45))
        truth = gyro_matrix_truth(sim, r.accel_matrix)
        z.append((r.gyro_matrix - truth["frame"]).ravel() / r.gyro_matrix_sigma)
        e_now.append(r.gyro_matrix - truth["frame"])
        ups = [(iv.accel_mean - r.accel_bias) @ r.accel_matrix.T for iv in r.intervals]
        ups = [u / np.linalg.norm(u) for u in ups]
        trans, u0, u1 = _transitions(d, r.intervals, ups)
        k = closed_turns(d.gyro, d.t, r.gyro_bias, trans, u0, u1)
        one = fit_gyro_rotations(d.gyro, d.t, r.gyro_bias, trans, u0, u1, turns=k)
        e_one.append(one.matrix - truth["frame"])
        # the board clock: the diagonal's relative error against true seconds is −ε / (1 + ε)
        rel = np.diag(r.gyro_matrix - truth["sensor"]) / np.diag(truth["sensor"])
        clock = sim.host_clock_error
        assert np.abs(rel + clock / (1 + clock)).max() < 1e-3
    a = np.abs(np.concatenate(z))
    assert 0.5 < np.mean(a < 1) < 0.85 and np.mean(a < 2) > 0.88 and a.max() < 6.0, a
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    assert rms(e_now) < 0.85 * rms(e_one), (rms(e_now), rms(e_one))


@needs_shared
def test_six_position_method_uses_the_ferraris_full_turns(tmp_path):
    """--method six (the Ferraris session's six axis poses in the closed form) calibrates the
    gyro from every still pose and the moves between them, its three 360° turns included — as
    the multi-position method does — instead of the six poses' 5 moves (bias only, before):
    each turn closes within 2σ (the matrix' σ and the assumed 1° return), the diagonal agrees
    with the Ferraris method's own (the turns alone) within 2σ, and gyro.calibrated says so."""
    df = pd.read_csv(FERRARIS / "example_ferraris_session.csv")
    regions = json.loads((FERRARIS / "example_ferraris_session_list.json").read_text())
    csv = tmp_path / "ferraris.csv"
    t = (df.n_samples / 102.4).to_numpy()
    pd.DataFrame({"t": t, "ax": df.acc_x, "ay": df.acc_y, "az": df.acc_z,
                  "gx": df.gyr_x, "gy": df.gyr_y, "gz": df.gyr_z}).to_csv(csv, index=False)
    out = json.loads(run_here("calibrate", csv, "--gyro-unit", "dps", "--method", "six",
                              "--json").stdout)
    gyro = out["gyro"]
    assert out["accel"]["method"] == "six"
    assert gyro["calibrated"] == ["bias", "scale", "misalignment"]
    assert "all 14 still poses" in gyro["reason"] and "3 of them closed full turns" in \
        gyro["reason"]
    assert len(out["static_intervals"]["intervals"]) == 6  # the accelerometer's six
    turns = gyro["closed_turns"]
    for name, tr in zip(("x_rot", "y_rot", "z_rot"), turns, strict=True):
        assert abs(tr["start"] - regions[name]["start"]) < 5
        assert abs(tr["closure_deg"]) < 2 * math.hypot(tr["closure_sigma_deg"], 1.0), tr
    m, ms = np.array(gyro["matrix"]), np.array(gyro["matrix_sigma"])
    gyr = df[["gyr_x", "gyr_y", "gyr_z"]].to_numpy()
    cols = []
    for j, name in enumerate(("x_rot", "y_rot", "z_rot")):
        a, b = regions[name]["start"], regions[name]["end"]
        turned = np.trapezoid(gyr[a:b + 1] - np.degrees(gyro["bias"]), t[a:b + 1], axis=0)
        cols.append(turned / (360.0 * np.sign(turned[j])))
    m_ferraris = np.linalg.inv(np.column_stack(cols))
    z = (np.diag(m) - np.diag(m_ferraris)) / np.hypot(np.diag(ms), 1.0 / 360.0)
    assert np.abs(z).max() < 2.0, z


def test_gyro_not_calibrated_is_said_so(tmp_path):
    """Six poses and their 5 moves do not determine the gyro matrix: the JSON says the bias
    alone was calibrated (gyro.calibrated, the reason counting the moves in time order) and
    the human table says "not calibrated" instead of a 0.000 % scale error."""
    path = ROOT / "sample_logs" / "six_position.mcap"
    out = json.loads(run_here("calibrate", path, "--json").stdout)
    assert out["gyro"]["calibrated"] == ["bias"] and out["gyro"]["matrix_sigma"] is None
    assert out["gyro"]["reason"].startswith("5 rotations between poses")
    human = run_here("calibrate", path).stdout
    assert "not calibrated" in human and "scale error, %" in human
    assert "0.000" not in human.split("gyroscope")[1]
    multi = json.loads(run_here("calibrate", ROOT / "sample_logs" / "multi_position.mcap",
                                "--json").stdout)
    assert multi["gyro"]["calibrated"] == ["bias", "scale", "misalignment"]
