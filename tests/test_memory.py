"""Work done a block at a time to bound memory (issue 19 item 5) gives the bytes and values of the
whole-array version: the attitude CSV against its plain writer, the in-flight drift against the
formula on whole arrays."""

import filecmp
import itertools
import math

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.analysis.fuse import inflight_drift
from imucal.io.attitude_csv import write_attitude_csv, write_attitude_csv_reference


@pytest.mark.parametrize("n", [0, 1, 7, 65536, 65537, 200_001])
def test_attitude_csv_in_blocks_equals_plain_writer(tmp_path, n):
    rng = np.random.default_rng(n)
    q = quat.normalize(rng.normal(size=(n, 4)))
    q[::977] = np.nan  # written as nan, as np.char.mod does
    t = np.arange(n) / 1000.0 + 12.5
    write_attitude_csv(tmp_path / "a.csv", t, q)
    write_attitude_csv_reference(tmp_path / "b.csv", t, q)
    assert filecmp.cmp(tmp_path / "a.csv", tmp_path / "b.csv", shallow=False)


def _inflight_whole(q, gyro, t, window_s=5.0, max_points=2000):
    dq = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    dt = np.maximum(np.diff(t), 1e-9)
    d = gyro[1:] - quat.to_rotvec(dq) / dt[:, None]
    tm = t[1:]
    w = max(1, int(round(window_s / float(np.median(dt)))))
    m = len(d) // w
    if m == 0:
        return tm[:1], d.mean(axis=0, keepdims=True)
    k = max(1, int(math.ceil(m / max_points)))
    return (tm[: m * w].reshape(m, w).mean(axis=1)[::k],
            d[: m * w].reshape(m, w, 3).mean(axis=1)[::k])


@pytest.mark.parametrize("n,rate,window_s", [(50, 100.0, 5.0), (300_000, 100.0, 5.0),
                                             (700_001, 1000.0, 5.0), (200_000, 1000.0, 0.01),
                                             (200_000, 1000.0, 150.0)])
def test_inflight_drift_in_chunks_equals_whole_arrays(n, rate, window_s):
    rng = np.random.default_rng(3)
    t = np.arange(n) / rate
    q = quat.normalize(rng.normal(size=(n, 4)) * 0.01 + [1.0, 0.0, 0.0, 0.0])
    g = rng.normal(size=(n, 3))
    a, b = inflight_drift(q, g, t, window_s), _inflight_whole(q, g, t, window_s)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_variance_norm_in_blocks_equals_whole_arrays():
    from imucal.algo import static_intervals as si

    def whole(x, window):
        window = si._odd_window(window)
        h, n = window // 2, len(x)
        out = np.full(n, np.nan)
        if n <= window:
            return out
        xc = np.asarray(x, dtype=np.float64) - np.mean(x, axis=0)
        c1, c2 = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
        np.cumsum(xc, axis=0, out=c1[1:])
        np.cumsum(xc * xc, axis=0, out=c2[1:])
        s1, s2 = c1[window:] - c1[:-window], c2[window:] - c2[:-window]
        var = np.maximum((s2 - s1 * s1 / window) / (window - 1), 0.0)
        out[h: n - h] = np.linalg.norm(var, axis=1)
        return out

    rng = np.random.default_rng(4)
    for n in (5, 12, 65_547, 300_007):
        x = rng.normal(size=(n, 3)) + 9.8
        for window in (11, 1001):
            assert np.array_equal(si.variance_norm(x, window), whole(x, window), equal_nan=True)
    # blocks of centres smaller and larger than the window (the prefix sums carried on)
    x = rng.normal(size=(20_011, 3)) * np.where(np.arange(20_011) % 3000 < 1500, 1.0, 5.0)[:, None]
    for window in (11, 101, 1001):
        for block in (1, 7, 100, 1000, 5000):
            assert np.array_equal(si.variance_norm(x, window, block), whole(x, window),
                                  equal_nan=True), (window, block)


def test_still_start_in_blocks_equals_whole_arrays(monkeypatch):
    """static_intervals.still_start a block at a time (no copy of the variance norm) is the
    whole-array form's answer: the first centre above the factor, finite values only."""
    from imucal.algo import static_intervals as si

    def whole(vnorm, window, factor=4.0):
        h = si._odd_window(window) // 2
        v = vnorm[h:]
        v = v[np.isfinite(v)]
        if len(v) == 0:
            return 0
        ref = float(np.median(v[: si._odd_window(window)]))
        above = np.flatnonzero(v > factor * ref)
        return int(len(v) + 2 * h if len(above) == 0 else above[0] + h)

    rng = np.random.default_rng(9)
    for n in (0, 5, 20, 1000, 70_000):
        for window in (11, 1001):
            for trial in range(4):
                move = rng.integers(0, max(n, 1))
                x = rng.normal(size=(n, 3)) * np.where(np.arange(n) > move, 3.0, 1.0)[:, None]
                v = si.variance_norm(x, window)
                if trial == 1 and n:
                    v[rng.integers(0, n, 50)] = np.nan  # NaNs inside (a NaN sample)
                if trial == 2:
                    v[:] = np.nan
                for block in (7, 1 << 14):
                    monkeypatch.setattr(si, "VARIANCE_BLOCK", block)
                    assert si.still_start(v, window) == whole(v, window), (n, window, trial)


def test_plain_twins_of_the_rest_kernels_equal_them():
    """The rest detector's kernels and their vectorised twins (what runs under plain_below:
    report -o x.csv of a recording that moves, without numba) give the same booleans."""
    from imucal.algo.attitude import offline_bias as ob

    rng = np.random.default_rng(2)
    for n in (1, 2, 5, 300, 20_000):
        x = np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0) + rng.normal(0, 0.05, (n, 3))
        for w in (3, 150, 501):
            a, b = np.zeros(n, bool), np.zeros(n, bool)
            ob._steady.compiled()(x, w, 0.1, a)
            ob._steady_plain(x, w, 0.1, b)
            assert np.array_equal(a, b), (n, w)
            c, d = np.zeros(n, bool), np.zeros(n, bool)
            ob._all_steady.compiled()(a, w, c)
            ob._all_steady_plain(a, w, d)
            assert np.array_equal(c, d), (n, w)


@pytest.mark.parametrize("n", [65536, 65537, 200_003])
def test_euler_conversions_in_blocks_equal_whole_arrays(n):
    rng = np.random.default_rng(n)
    r, p, y = rng.uniform(-3, 3, (3, n))
    assert np.array_equal(quat.from_euler(r, p, y), quat._from_euler(r, p, y))
    assert np.array_equal(quat.from_euler(r, p, np.broadcast_to(0.3, (n,))),
                          quat._from_euler(r, p, np.full(n, 0.3)))
    q = rng.normal(size=(n, 4))
    for a, b in zip(quat.to_euler(q), quat._to_euler(q), strict=True):
        assert np.array_equal(a, b)
    q32 = q.astype(np.float32)
    for a, b in zip(quat.to_euler(q32), quat._to_euler(q32), strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def _rest_whole(gyro, accel, rate_hz, window_s=1.5, gyro_dps=2.0, acc=0.5):
    """rest_mask as it was on whole arrays: (n + 1) × 6 prefix sums and an (n + 1) count
    (np.cumsum adds in order, as the kernel did), the squared distances summed x, y, z."""
    n = len(gyro)
    w = max(3, int(round(window_s * rate_hz)))
    h = w // 2
    k = np.arange(n)
    a = np.maximum(0, k - h)
    b = np.minimum(n, k - h + w)
    short = b - a < w
    a = np.where(short & (k - h < 0), 0, np.where(short, max(0, n - w), a))
    b = np.where(short & (k - h < 0), min(w, n), np.where(short, n, b))
    m = (b - a).astype(float)
    steady = np.ones(n, bool)
    for x, thr in ((gyro, math.radians(gyro_dps)), (accel, acc)):
        c = np.vstack([np.zeros(3), np.cumsum(x, axis=0)])
        d = (x[:, 0] - (c[b, 0] - c[a, 0]) / m) ** 2
        d += (x[:, 1] - (c[b, 1] - c[a, 1]) / m) ** 2
        d += (x[:, 2] - (c[b, 2] - c[a, 2]) / m) ** 2
        steady &= d < thr * thr
    ok = np.concatenate([[0.0], np.cumsum(steady.astype(float))])
    return ok[b] - ok[a] >= b - a - 1e-9


@pytest.mark.parametrize("n,rate,window_s", [(1, 100.0, 1.5), (2, 100.0, 1.5), (100, 100.0, 1.5),
                                             (151, 100.0, 1.5), (20_000, 100.0, 1.5),
                                             (50_001, 1000.0, 0.5), (3000, 1000.0, 0.003)])
def test_rest_mask_running_sums_equal_whole_arrays(n, rate, window_s):
    """The rest detector with running window sums (2 B per sample) gives the prefix-sum arrays'
    result to the bit, thresholds put at the noisy parts' median distance so that many samples
    sit on the edge, the compiled kernels and their plain Python both."""
    from imucal.algo.attitude.offline_bias import rest_mask

    rng = np.random.default_rng(n)
    quiet = np.where(np.arange(n) % 4000 < 2500, 0.2, 1.0)[:, None]  # still, then noisy
    g = rng.normal(0, 0.01, (n, 3)) * quiet + 0.3
    a = np.array([0, 0, 9.8]) + rng.normal(0, 0.05, (n, 3)) * quiet
    g[n // 4: n // 3] += 1.0
    a[n // 2: n // 2 + n // 50] += 2.0
    dps = math.degrees(0.01 * math.sqrt(3))
    acc = 0.05 * math.sqrt(3)
    want = _rest_whole(g, a, rate, window_s, dps, acc)
    assert 0 < want.sum() < n or n < 200
    assert np.array_equal(rest_mask(g, a, rate, window_s, dps, acc), want)
    if n <= 3000:  # the kernels' own source as plain Python (what plain_below runs)
        from imucal.algo.attitude import offline_bias as ob

        w = max(3, int(round(window_s * rate)))
        sg, sa, out = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        ob._steady.py_func(g, w, math.radians(dps), sg)
        ob._steady.py_func(a, w, acc, sa)
        ob._all_steady.py_func(sg & sa, w, out)
        assert np.array_equal(out, want)


@pytest.mark.parametrize("n", [1, 2, 1000, 65536, 65537, 200_001])
def test_complementary_in_blocks_equals_whole_arrays(n):
    """The complementary filter a block at a time (state, yaw sum carried over) is
    from_euler(complementary_angles(gyro − bias)) on whole arrays, to the bit; compiled and
    as plain Python (what a short recording runs)."""
    from imucal._numba import plain_below
    from imucal.algo.attitude.complementary import complementary, complementary_angles

    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.0009, 0.0011, n))
    g = rng.normal(0, 0.3, (n, 3)) + [0.01, -0.02, 0.03]
    a = np.array([0.5, -0.3, 9.8]) + rng.normal(0, 0.5, (n, 3))
    bias = np.array([0.011, -0.019, 0.031])
    for k in (0.95, 0.0, 1.0, 0.9993):
        want = quat.from_euler(*complementary_angles(g - bias, a, t, k))
        assert np.array_equal(complementary(g, a, t, k, bias=bias), want)
        if k == 0.95:
            assert np.array_equal(complementary(g - bias, a, t, k), want)
    with plain_below(10**9):  # the recursion's plain twin (Python floats), as report's CSV
        assert np.array_equal(complementary(g, a, t, 0.95, bias=bias),
                              quat.from_euler(*complementary_angles(g - bias, a, t, 0.95)))
    if n <= 1000:
        from imucal.algo.attitude import complementary as cm

        plain = cm._continue.py_func
        cm._continue, saved = plain, cm._continue
        try:
            with plain_below(10**9):
                assert np.array_equal(complementary(g, a, t, 0.95, bias=bias),
                                      quat.from_euler(*complementary_angles(g - bias, a, t, 0.95)))
        finally:
            cm._continue = saved


@pytest.mark.parametrize("n", [1, 65536, 65537, 65538, 300_001])
def test_final_euler_equals_whole_arrays(n):
    """FuseResult.final_euler_deg is euler_deg()'s last values (yaw unwrapped over turns) to
    the bit."""
    from imucal.analysis.fuse import FuseResult

    rng = np.random.default_rng(n)
    yaw = np.cumsum(rng.normal(0.002, 0.05, n))  # many turns: the unwrap's corrections add up
    q = quat.from_euler(rng.normal(0, 0.3, n), rng.normal(0, 0.3, n), yaw)
    r = FuseResult("x", q, None)
    want = tuple(float(v[-1]) for v in r.euler_deg())
    assert abs(want[2]) > 360 or n == 1
    got = r.final_euler_deg()
    assert all(np.float64(a).tobytes() == np.float64(b).tobytes()
               for a, b in zip(got, want, strict=True))


@pytest.mark.parametrize("n,r", [(1, 1), (50, 3), (1000, 1), (5000, 37), (3000, 4000)])
def test_dilate_equals_binary_dilation(n, r):
    """drift_smoother.dilate: scipy's binary dilation by 2r + 1 ones, from a running count."""
    from scipy.ndimage import binary_dilation

    from imucal.algo.attitude.drift_smoother import dilate

    rng = np.random.default_rng(n + r)
    for density in (0.001, 0.02, 0.5):
        mask = rng.random(n) < density
        want = binary_dilation(mask, np.ones(2 * r + 1, bool))
        assert np.array_equal(dilate(mask, r), want)


@pytest.mark.parametrize("n", [5, 65537, 200_001])
def test_compensation_in_place_equals_whole_arrays(n):
    """compensation(gyro, …, bias=b): the correction applied a block at a time into the gyro
    channel's attitude is the whole-array Exp(F·ε) ⊗ q_g of gyro − b, to the bit."""
    from scipy import signal

    from imucal.algo.attitude import kernels
    from imucal.algo.attitude.compensation import compensation, filter_coefficients
    from imucal.algo.attitude.gyro_integration import strapdown
    from imucal.algo.attitude.tilt import initial_attitude

    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.0009, 0.0011, n))
    g = rng.normal(0, 0.3, (n, 3))
    a = np.array([0.5, -0.3, 9.8]) + rng.normal(0, 0.5, (n, 3))
    b = np.array([0.011, -0.019, 0.031])
    q_g = strapdown(g - b, t, initial_attitude(a, 1000.0))
    eps = kernels.tilt_error(q_g, a)
    fb, fa = filter_coefficients(3, 2.0, float(np.median(np.diff(t))))
    corr, _ = signal.lfilter(fb, fa, eps, axis=0, zi=signal.lfilter_zi(fb, fa)[:, None] * eps[0])
    want = kernels.world_correct(np.ascontiguousarray(corr), q_g)
    assert np.array_equal(compensation(g, a, t, 1000.0, 3, 2.0, bias=b), want)
    assert np.array_equal(compensation(g - b, a, t, 1000.0, 3, 2.0), want)


def _motion(n: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.0009, 0.0011, n))
    g = rng.normal(0, 0.3, (n, 3))
    a = np.array([0.5, -0.3, 9.8]) + rng.normal(0, 0.5, (n, 3))
    return t, g, a, np.array([0.011, -0.019, 0.031])


@pytest.mark.parametrize("n", [0, 1, 2, 65536, 65537, 131_073])
def test_strapdown_with_bias_in_blocks_equals_the_difference(n):
    """strapdown(g, t, q0, bias=b) (g − b a block at a time, each block from the last
    attitude of the one before) is strapdown(g − b, …) to the bit; b constant or N×3."""
    from imucal.algo.attitude.gyro_integration import strapdown

    t, g, _, b = _motion(n, n)
    q0 = np.array([0.9, 0.1, -0.2, 0.3])
    assert np.array_equal(strapdown(g, t, q0, bias=b), strapdown(g - b, t, q0))
    bn = b + np.random.default_rng(1).normal(0, 0.01, (n, 3))
    assert np.array_equal(strapdown(g, t, q0, bias=bn), strapdown(g - bn, t, q0))


@pytest.mark.parametrize("n", [1, 2, 65536, 65537, 131_073])
def test_euler_kinematics_in_blocks_equals_whole_arrays(n):
    """euler_kinematics a block at a time (g − b, angles and quaternions of a block) equals
    the N×3 angles of the whole gyro − b turned into quaternions, as it was."""
    from imucal.algo.attitude import gyro_integration as gi

    t, g, _, b = _motion(n, n)
    q0 = quat.normalize(np.array([0.9, 0.1, -0.2, 0.3]))
    r0, p0, y0 = quat.to_euler(q0)
    angles = np.empty((n, 3))
    gi._euler(np.ascontiguousarray(g - b), t, float(r0), float(p0), float(y0), angles)
    want = quat.from_euler(angles[:, 0], angles[:, 1], angles[:, 2])
    assert np.array_equal(gi.euler_kinematics(g, t, q0, bias=b), want)
    assert np.array_equal(gi.euler_kinematics(g - b, t, q0), want)


@pytest.mark.parametrize("n", [2, 65537, 200_001])
def test_compensation_euler_in_blocks_equals_whole_arrays(n):
    """compensation_euler (each angle's wrapped difference unwrapped and filtered a block at a
    time, into the gyro channel's angles) equals compensate() on the whole angles, as it was."""
    from imucal.algo.attitude.compensation import compensate, compensation_euler
    from imucal.algo.attitude.gyro_integration import strapdown
    from imucal.algo.attitude.tilt import initial_attitude, tilt_angles

    t, g, a, b = _motion(n, n)
    g[:, 0] += 3.0  # roll turns through ±180° (the unwrap across blocks matters)
    q_g = strapdown(g - b, t, initial_attitude(a, 1000.0))
    roll_g, pitch_g, yaw_g = quat.to_euler(q_g)
    roll_a, pitch_a = tilt_angles(a)
    dt = float(np.median(np.diff(t)))
    want = quat.from_euler(compensate(roll_g, roll_a, dt, 3, 2.0),
                           compensate(pitch_g, pitch_a, dt, 3, 2.0), yaw_g)
    assert np.array_equal(compensation_euler(g, a, t, 1000.0, 3, 2.0, bias=b), want)
    assert np.array_equal(compensation_euler(g - b, a, t, 1000.0, 3, 2.0), want)


@pytest.mark.parametrize("sizes", [[1], [5], [1, 1, 3], [65536, 65537], [3, 0, 70_000, 1]])
def test_unwrap_in_blocks_equals_np_unwrap(sizes):
    rng = np.random.default_rng(len(sizes))
    p = np.cumsum(rng.normal(0, 2.5, sum(sizes)))
    p = np.angle(np.exp(1j * p))
    p[::7] = np.pi  # the boundary case np.unwrap decides by the sign of the difference
    u = quat.Unwrap()
    got, a = [], 0
    for k in sizes:
        got.append(u.next(p[a:a + k]))
        a += k
    assert np.array_equal(np.concatenate(got), np.unwrap(p))


@pytest.mark.parametrize("n", [3, 65537, 140_000])
def test_vqf_in_blocks_equals_one_batch(n):
    """VQF.updateBatch block after block (its state persists) is the one whole-recording call,
    attitude and bias, to the bit; gyro − bias formed a block at a time."""
    from imucal.algo.attitude.vqf_wrapper import vqf_run, vqf_run_reference

    t, g, a, b = _motion(n, n)
    t = np.arange(n) / 1000.0
    g[n // 2:] *= 0.001  # still for the second half: VQF's rest detection has something to do
    a[n // 2:] = [0.5, -0.3, 9.8]
    for got, want in zip(vqf_run(g, a, t, bias=b), vqf_run_reference(g, a, t, bias=b),
                         strict=True):
        assert np.array_equal(got, want)


@pytest.mark.parametrize("scenario,block", [("flight", 997), ("flight", 1 << 16),
                                            ("warm-up", 4096)])
def test_quaternion_filter_in_blocks_equals_one_run(sim_dir, scenario, block):
    """filter_blocks (the kernel a block at a time, its state carried) gives every output of
    run_quaternion_filter to the bit: from an alignment and from the prior, estimating the
    bias (with the temperature's term: the warm-up) or given it; and fuse's quaternion method
    with bias_rows keeps the same attitude and the rows of the same bias and σ."""
    from conftest import make_session

    from imucal.algo.attitude.quaternion_filter import (
        METHOD_QUATERNION,
        QuaternionFilterSettings,
        filter_blocks,
        run_quaternion_filter,
    )
    from imucal.algo.attitude.tilt import initial_attitude
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import fuse_settings
    from imucal.io.load import load_imu

    d = load_imu(make_session(sim_dir, f"blocks_{scenario}", scenario=scenario, seed=3,
                              duration_s=40.0, rate_hz=1000.0))
    g, a, t = d.gyro, d.accel, d.t
    q0 = initial_attitude(a, d.rate_hz)
    fixed = np.full((d.n, 3), 0.002) + np.linspace(0, 0.001, d.n)[:, None]
    for qs, kw in itertools.product(  # the smoother's settings and the quaternion method's
            (QuaternionFilterSettings(), METHOD_QUATERNION),
            ({"b0": g[:500].mean(axis=0), "b0_sigma": np.full(3, 1e-3), "temp": d.temp},
             {"temp": d.temp}, {"bias": fixed})):
        want = run_quaternion_filter(g, a, t, q0, qs, **kw)
        got = {f: np.empty_like(getattr(want, f)) for f in
               ("q", "bias", "bias_sigma", "rest", "turning")}
        for a0, z, r in filter_blocks(g, a, t, q0, qs, block=block, **kw):
            for f, arr in got.items():
                arr[a0:z] = getattr(r, f)
        for f, arr in got.items():
            assert np.array_equal(arr, getattr(want, f)), (kw.keys(), f)
    rows = np.unique(np.append(np.arange(0, d.n, 333), d.n - 1))
    whole = fuse(d, fuse_settings("quaternion"))
    part = fuse(d, fuse_settings("quaternion"), bias_rows=rows)
    assert np.array_equal(part.q, whole.q) and np.array_equal(part.bias_rows, rows)
    assert np.array_equal(part.bias, whole.bias[rows])
    assert np.array_equal(part.bias_sigma, whole.bias_sigma[rows])


def _two_passes_whole(gyro, accel, t, rate_hz, s, temp):
    """smoother._two_passes as it was: both passes on whole arrays (run_quaternion_filter),
    the backward one's inputs reversed into copies, the combination on whole arrays."""
    from imucal.algo.attitude.offline_bias import still_start
    from imucal.algo.attitude.quaternion_filter import run_quaternion_filter, turn_mask
    from imucal.algo.attitude.smoother import _reverse
    from imucal.algo.attitude.tilt import initial_attitude

    st = still_start(gyro, accel, rate_hz)
    b0, s0 = (None, None) if st is None else (st.bias_rad_s, st.sigma_rad_s)
    fwd = run_quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz), s.bias, b0,
                                s0, temp=temp)
    gr, tr = _reverse(gyro, t)
    ar = accel[::-1]
    st = still_start(gr, ar, rate_hz)
    b1, s1 = (None, None) if st is None else (st.bias_rad_s, st.sigma_rad_s)
    bwd = run_quaternion_filter(gr, ar, tr, initial_attitude(ar, rate_hz), s.bias, b1, s1,
                                temp=None if temp is None else np.asarray(temp)[::-1])
    turns = turn_mask(fwd.turning, t, s.bias) | turn_mask(bwd.turning, tr, s.bias)[::-1]
    rest = fwd.rest | bwd.rest[::-1]
    bb = -np.concatenate([bwd.bias[::-1][1:], bwd.bias[:1]])
    sb = np.concatenate([bwd.bias_sigma[::-1][1:], bwd.bias_sigma[:1]])
    wf, wb = 1.0 / fwd.bias_sigma ** 2, 1.0 / sb ** 2
    bias = (wf * fwd.bias + wb * bb) / (wf + wb)
    return bias, 1.0 / np.sqrt(wf + wb), turns, rest, b0


@pytest.mark.parametrize("scenario,seconds", [("flight", 40.0), ("drone", 30.0),
                                              ("warm-up", 20.0)])
def test_smoother_passes_in_blocks_equal_whole_arrays(sim_dir, scenario, seconds,
                                                      monkeypatch):
    """The smoother's two passes and its forward–backward vertical, run a block at a time
    (filter_blocks; the backward pass's inputs made a block at a time), equal the whole-array
    passes to the bit; blocks of 997 samples put many edges in."""
    from conftest import make_session

    from imucal.algo.attitude import kernels, quaternion_filter, smoother
    from imucal.io.load import load_imu

    d = load_imu(make_session(sim_dir, f"passes_{scenario}", scenario=scenario, seed=5,
                              duration_s=seconds, rate_hz=1000.0))
    s = smoother.DEFAULT_SMOOTHER
    want = _two_passes_whole(d.gyro, d.accel, d.t, d.rate_hz, s, d.temp)
    for block in (997, quaternion_filter.BLOCK):
        monkeypatch.setattr(quaternion_filter, "BLOCK", block)
        monkeypatch.setattr(quaternion_filter.filter_blocks, "__defaults__",
                            (*quaternion_filter.filter_blocks.__defaults__[:-1], block))
        got = smoother._two_passes(d.gyro, d.accel, d.t, d.rate_hz, s, d.temp)
        for x, y in zip(got[:4], want[:4], strict=True):
            assert np.array_equal(x, y)
        assert (got[4] is None) == (want[4] is None)
        bias = want[0]
        up = smoother.forward_backward_vertical(d.gyro, d.accel, d.t, d.rate_hz, bias, s.tau_s)
        ref = kernels.up_in_sensor(smoother.forward_backward(d.gyro, d.accel, d.t, d.rate_hz,
                                                             bias, s.tau_s))
        assert np.array_equal(up, ref)


@pytest.mark.parametrize("n,block", [(13, 4), (1000, 1000), (1001, 100), (70_000, 1 << 16)])
def test_filtfilt_in_blocks_equals_whole_arrays(n, block):
    """The smoother's two-way low-pass a block at a time (state carried forward, then
    backward), into a new array or in place, equals the whole-array sosfilt pair."""
    from scipy import signal

    from imucal.algo.attitude.smoother import _filtfilt, _filtfilt_blocks

    rng = np.random.default_rng(n)
    x = np.cumsum(rng.normal(0, 1, (n, 3)), axis=0) + [0.0, 0.0, 9.8]
    sos = signal.butter(2, 0.075, fs=100.0, output="sos")
    want = _filtfilt(sos, x, 7)
    got = _filtfilt_blocks(sos, x, 7, block=block)
    assert np.array_equal(got, want) and got.flags.f_contiguous
    y = x.copy()
    assert np.array_equal(_filtfilt_blocks(sos, y, 7, out=y, block=block), want)


@pytest.mark.parametrize("scenario,seconds,rate", [("drone", 90.0, 1000.0),
                                                   ("flight", 40.0, 200.0)])
def test_drift_smoother_in_blocks_equals_whole_arrays(sim_dir, scenario, seconds, rate,
                                                      monkeypatch):
    """The drift smoother's runs a block of nodes at a time (_pass_blocks) give the bias, σ
    and scale of the whole-array runs (_pass_whole) to the bit, and its trajectory's rows
    (BiasTrajectory.rows/at/sigma_at) the arrays drift_bias returns; small blocks put many
    edges in."""
    import functools

    from conftest import make_session

    from imucal.algo.attitude import drift_smoother as ds
    from imucal.algo.attitude import smoother
    from imucal.io.load import load_imu

    d = load_imu(make_session(sim_dir, f"drift_{scenario}", scenario=scenario, seed=3,
                              duration_s=seconds, rate_hz=rate))
    s = smoother.DEFAULT_SMOOTHER
    bias, _, turns, rest, b0 = smoother._two_passes(d.gyro, d.accel, d.t, d.rate_hz, s, d.temp)
    guess = b0 if b0 is not None else np.median(bias, axis=0)
    args = (d.gyro, d.accel, d.t, d.rate_hz, guess, rest, turns, s.tau_s, np.full(3, 0.01),
            1e-4, d.temp, s.drift)
    want = ds.drift_trajectory(*args, whole=True)
    n = d.n
    rows = np.array([0, 1, n // 3, n - 2, n - 1])
    plain = ds._pass_blocks
    for block in (997, 65536):
        monkeypatch.setattr(ds, "_pass_blocks", functools.partial(plain, block=block))
        got = ds.drift_trajectory(*args)
        assert np.array_equal(got.rows(0, n), want.rows(0, n))
        assert np.array_equal(got.sigma_rows(0, n), want.sigma_rows(0, n))
        assert np.array_equal(got.scale, want.scale)
        monkeypatch.undo()
    b, sg, scale = ds.drift_bias(*args)
    assert np.array_equal(b, want.rows(0, n)) and np.array_equal(sg, want.sigma_rows(0, n))
    assert np.array_equal(want.at(rows), b[rows]) and np.array_equal(want.sigma_at(rows),
                                                                      sg[rows])
    assert np.array_equal(scale, want.scale)


@pytest.mark.parametrize("turns", [False, True])
@pytest.mark.parametrize("n", [10, 1000, 150_001])
def test_zero_phase_in_blocks_equals_whole_arrays(n, turns):
    """The zero-phase estimate with frame I integrated a block at a time, the low-pass in the
    result's memory and a vertical blended in as rows are made equals zero_phase_whole and
    the blend on its whole result; the bias as N×3 or as a function of its rows."""
    from imucal.algo.attitude import kernels, smoother

    rng = np.random.default_rng(n)
    rate = 1000.0
    t = np.arange(n) / rate
    gyro = rng.normal(0, 0.3, (n, 3))
    accel = rng.normal(0, 1.0, (n, 3)) + [0.0, 0.0, 9.8]
    bias = rng.normal(0, 0.01, (n, 3))
    leave = (np.arange(n) % 700 > 500) if turns else None
    want = smoother.zero_phase_whole(gyro, accel, t, rate, bias, 0.5, leave)
    for b in (bias, lambda a, z: bias[a:z]):
        assert np.array_equal(smoother.zero_phase(gyro, accel, t, rate, b, 0.5, leave), want)
    up = kernels.up_in_sensor(quat.normalize(rng.normal(size=(n, 4))))
    blended = kernels.turn_vertical(want, smoother._unit_mean(kernels.up_in_sensor(want),
                                                              up.copy(), 0.3))
    assert np.array_equal(smoother.zero_phase(gyro, accel, t, rate, bias, 0.5, leave,
                                              up.copy(), 0.3), blended)


@pytest.mark.parametrize("n,r", [(1000, 1), (1000, 7), (70_000, 2), (300_001, 133)])
def test_decimate_by_columns_equals_whole_arrays(n, r):
    """_decimate a column at a time, without the padded copy, equals decimate_whole, and so
    does scipy's Welch estimate of it (its sums depend on the input's layout)."""
    from scipy import signal

    from imucal.algo.attitude.smoother import _decimate, decimate_whole

    rng = np.random.default_rng(r)
    x = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    got, want = _decimate(x, r), decimate_whole(x, r)
    assert np.array_equal(got, want)
    seg = min(len(got), 600)
    assert np.array_equal(signal.welch(got, fs=10.0, nperseg=seg, axis=0)[1],
                          signal.welch(want, fs=10.0, nperseg=seg, axis=0)[1])


@pytest.mark.parametrize("n", [1, 2, 65536, 65537, 200_001])
def test_strapdown_blocks_equal_strapdown(n):
    """strapdown_blocks' rows are strapdown's, with a bias of 3 values, N×3 or rows."""
    from imucal.algo.attitude.gyro_integration import strapdown, strapdown_blocks

    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.0009, 0.0011, n))
    g = rng.normal(0, 1, (n, 3))
    b = rng.normal(0, 0.01, (n, 3))
    q0 = quat.normalize(rng.normal(size=4))
    for bias, ref in ((None, g), (b[0], g - b[0]), (b, g - b), (lambda a, z: b[a:z], g - b)):
        want = strapdown(ref, t, q0)
        got = np.empty((n, 4))
        for s, e, q in strapdown_blocks(g, t, q0, bias):
            got[s:e] = q
        assert np.array_equal(got, want)


@pytest.mark.parametrize("seconds,rate", [(70.0, 1000.0), (60.0, 100.0)])
def test_blend_weight_in_blocks_equals_whole_arrays(sim_dir, seconds, rate):
    """The smoother's blend weight with frame I integrated a block at a time (twice), the
    bias as N×3 or as a function of its rows and its σ as N×3 or as bias_power, equals
    blend_weight_whole (frame I held, decimate_whole) to the bit; a simulated flight with a
    gyro scale uncertainty of 0.3, where the weight is inside (0, 1) and moves with σ."""
    from conftest import make_session

    from imucal.algo.attitude import smoother
    from imucal.io.load import load_imu

    d = load_imu(make_session(sim_dir, f"blend_flight_{rate:g}", scenario="flight", seed=4,
                              duration_s=seconds, rate_hz=rate))
    rng = np.random.default_rng(2)
    bias = rng.normal(0, 0.002, (d.n, 3))
    sigma = np.abs(rng.normal(0, 0.05, (d.n, 3)))
    want = smoother.blend_weight_whole(d.gyro, d.accel, d.t, d.rate_hz, bias, 3.0, 0.3, sigma)
    assert 0.0 < want < 1.0
    assert smoother.blend_weight(d.gyro, d.accel, d.t, d.rate_hz, bias, 3.0, 0.3,
                                 sigma) == want
    assert smoother.blend_weight(d.gyro, d.accel, d.t, d.rate_hz, lambda a, z: bias[a:z], 3.0,
                                 0.3, bias_sq=smoother.bias_power(lambda a, z: sigma[a:z],
                                                                  d.n)) == want
    assert smoother.blend_weight(d.gyro, d.accel, d.t, d.rate_hz, bias[0], 3.0, 0.3) == \
        smoother.blend_weight_whole(d.gyro, d.accel, d.t, d.rate_hz, bias[0], 3.0, 0.3)
