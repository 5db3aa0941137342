"""The smoother's drift smoother of the gyro bias (imucal.algo.attitude.drift_smoother): its
Kalman/RTS core against the batch least-squares solution of the same linear-Gaussian model,
and the bias it finds against a known truth."""

import math

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.attitude.drift_smoother import (
    drift_bias,
    drift_sums,
    drift_sums_reference,
    rts,
    rts_compiled,
)
from imucal.algo.attitude.gyro_integration import strapdown


def test_drift_sums_compiled_equals_reference():
    """The compiled step sums of R·dt·weight equal the numpy version (irregular steps)."""
    rng = np.random.default_rng(5)
    n = 1000
    q = rng.normal(size=(n, 4))
    dt = rng.uniform(0.004, 0.006, n)
    weights = rng.normal(size=(n, 5))
    nodes = np.unique(np.concatenate([[0, n - 1], rng.integers(1, n - 1, 30)]))
    assert np.allclose(drift_sums(q, dt, weights, nodes),
                       drift_sums_reference(q, dt, weights, nodes), atol=1e-12)


def test_rts_equals_batch_least_squares():
    """The RTS smoother's means are the MAP estimate of the whole trajectory: the weighted
    least-squares solution of prior, dynamics and measurements stacked (a random 3-state
    system with process noise, some nodes without measurements)."""
    rng = np.random.default_rng(3)
    n, J = 3, 12
    F = np.eye(n) + 0.1 * rng.normal(size=(J - 1, n, n))
    A = rng.normal(size=(J - 1, n, n)) * 0.2
    Q = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(n)
    x0, P0 = rng.normal(size=n), np.diag(rng.uniform(0.5, 2.0, n))
    meas = []
    for j in range(J):
        mj = []
        if j % 3 != 1:
            H = rng.normal(size=(2, n))
            mj.append((H, rng.normal(size=2), np.diag(rng.uniform(0.1, 0.5, 2))))
        meas.append(mj)
    xs, Ps = rts(F, Q, x0, P0, meas)
    # batch: minimise Σ |r|² over the stacked, whitened residuals (prior, dynamics, measurements)
    rows, rhs = [], []

    def add(block_cols: list[tuple[int, np.ndarray]], y: np.ndarray, cov: np.ndarray) -> None:
        w = np.linalg.cholesky(np.linalg.inv(cov)).T
        row = np.zeros((len(y), J * n))
        for j, m in block_cols:
            row[:, j * n:(j + 1) * n] = m
        rows.append(w @ row)
        rhs.append(w @ y)

    add([(0, np.eye(n))], x0, P0)
    for j in range(J - 1):
        add([(j + 1, np.eye(n)), (j, -F[j])], np.zeros(n), Q[j])
    for j, mj in enumerate(meas):
        for H, y, R in mj:
            add([(j, H)], y, R)
    A_all, b_all = np.vstack(rows), np.concatenate(rhs)
    x_batch = np.linalg.lstsq(A_all, b_all, rcond=None)[0].reshape(J, n)
    cov = np.linalg.inv(A_all.T @ A_all)
    assert np.allclose(xs, x_batch, atol=1e-9)
    for j in range(J):
        assert np.allclose(Ps[j], cov[j * n:(j + 1) * n, j * n:(j + 1) * n], atol=1e-9)


def test_rts_compiled_equals_reference():
    """The compiled RTS smoother (each node's measurements as one stacked update) equals the
    plain one (sequential updates): a random 6-state system, nodes with none, one or two
    measurements of different sizes, as the drift smoother's (accelerometer 2, rest 3)."""
    rng = np.random.default_rng(11)
    n, J = 6, 40
    F = np.eye(n) + 0.05 * rng.normal(size=(J - 1, n, n))
    A = rng.normal(size=(J - 1, n, n)) * 0.1
    Q = A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(n)
    x0, P0 = rng.normal(size=n), np.diag(rng.uniform(0.5, 2.0, n))
    meas = []
    for j in range(J):
        mj = []
        if j % 4 != 1:
            mj.append((rng.normal(size=(2, n)), rng.normal(size=2),
                       np.diag(rng.uniform(0.01, 0.5, 2))))
        if j % 5 == 0:
            mj.append((rng.normal(size=(3, n)), rng.normal(size=3),
                       np.diag(rng.uniform(0.01, 0.5, 3))))
        meas.append(mj)
    xs, Ps = rts(F, Q, x0, P0, meas)
    xc, Pc = rts_compiled(F, Q, x0, P0, meas)
    assert np.allclose(xc, xs, rtol=1e-9, atol=1e-11)
    assert np.allclose(Pc, Ps, rtol=1e-9, atol=1e-11)


def _linear_acceleration(t: np.ndarray, q: np.ndarray, seed: int) -> np.ndarray:
    """Sensor-frame specific force of gravity plus smooth horizontal and vertical motion
    (sines of 0.1–0.6 Hz, 0.5 m/s² each axis, in the world frame) and white noise."""
    rng = np.random.default_rng(seed)
    a_w = np.zeros((len(t), 3))
    for c in range(3):
        for f in rng.uniform(0.1, 0.6, 3):
            a_w[:, c] += 0.5 / 3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    a_w[:, 2] += 9.81
    return quat.rotate_inverse(q, a_w) + rng.normal(0, 0.04, (len(t), 3))


def _tumbling(seconds: float = 120.0, rate_hz: float = 100.0, seed: int = 0):
    """A sensor turning smoothly about every axis (tilts to ±50°, heading free), its gyro
    without error, its accelerometer reading gravity and some motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    w = np.zeros((len(t), 3))
    for c in range(3):
        for f, a in zip(rng.uniform(0.03, 0.3, 3), rng.uniform(0.2, 0.6, 3), strict=True):
            w[:, c] += a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    w[t < 5.0] = 0.0  # still at the start
    q = strapdown(w, t, np.array([1.0, 0.0, 0.0, 0.0]))
    return t, w, _linear_acceleration(t, q, seed), q


def test_drift_bias_finds_a_warming_bias_from_the_tilt_drift():
    """Constant bias plus a temperature coefficient on every axis, rest only in the first 5 s:
    the smoother, started 2 mrad/s off, finds the bias on all three axes within 0.5 mrad/s
    over the whole recording (it moves by 1.8 to 2.4 mrad/s; the axes are observed as the
    sensor turns), and its σ covers the error; the scale matrix stays near zero (the gyro has
    no scale error)."""
    t, w, accel, _ = _tumbling()
    rate = 100.0
    temp = 25.0 + 3.0 * (1.0 - np.exp(-t / 100.0))
    b_true = np.array([0.004, -0.003, 0.005])[None] \
        + np.array([0.0008, -0.0005, 0.0006])[None] * (temp - 25.0)[:, None]
    rng = np.random.default_rng(1)
    gyro = w + b_true + rng.normal(0, 0.003, w.shape)
    rest = t < 5.0
    b, sigma, scale = drift_bias(gyro, accel, t, rate, b_true[0] + 0.002, rest,
                                 np.zeros(len(t), bool), 3.0, np.full(3, math.radians(0.5)),
                                 math.radians(0.16), temp)
    err = np.abs(b - b_true)
    assert err.max() < 5e-4, err.max(axis=0)
    assert np.all(err < 3 * sigma + 5e-5)
    # 0.3 %, a tenth of the datasheet prior's 3 %: over _tumbling seeds 0-3 it is 0.11-0.23 %
    # (0.14-0.22 % before the rests were weighed by batch means)
    assert np.abs(scale).max() < 0.003, scale


def test_drift_bias_abstains_on_what_the_recording_does_not_observe():
    """Level, turning only about the vertical after a still start, warming: the vertical
    axis' temperature coefficient is not observed, so the estimate keeps the rest's value
    (the prior's k = 0) and its σ grows to cover the drift it cannot see; the horizontal axes
    (observed through the tilt) are found."""
    rate = 100.0
    t = np.arange(int(120 * rate)) / rate
    w = np.zeros((len(t), 3))
    w[:, 2] = np.where(t > 5.0, 0.3 * np.sin(2 * np.pi * 0.05 * t), 0.0)
    temp = 25.0 + 0.03 * t
    b_true = np.array([0.002, 0.001, -0.003])[None] \
        + np.array([0.0005, -0.0005, 0.001])[None] * (temp - 25.0)[:, None]
    gyro = w + b_true + np.random.default_rng(2).normal(0, 0.003, w.shape)
    q = strapdown(w, t, np.array([1.0, 0.0, 0.0, 0.0]))
    accel = _linear_acceleration(t, q, 4)
    b, sigma, _ = drift_bias(gyro, accel, t, rate, b_true[0], t < 5.0, np.zeros(len(t), bool),
                             3.0, np.full(3, math.radians(0.5)), math.radians(0.16), temp)
    late = t > 60.0
    assert np.abs(b[late, :2] - b_true[late, :2]).max() < 3e-4
    # vertical: held where the rest put it, and the σ says so
    assert np.abs(b[late, 2] - b_true[0, 2]).max() < 3e-4
    assert np.all(np.abs(b[late, 2] - b_true[late, 2]) < 2 * sigma[late, 2])


def _manoeuvring(seed: int):
    """:func:`_tumbling` with a warming bias and three 8 s manoeuvres of 2 m/s² horizontal
    acceleration (a half sine, slow enough for the accelerometer's low-pass to keep most of
    it): the gyro, the accelerometer, t, the true bias and the temperature."""
    t, w, accel, q = _tumbling(seed=seed)
    temp = 25.0 + 3.0 * (1.0 - np.exp(-t / 100.0))
    b_true = np.array([0.004, -0.003, 0.005])[None] \
        + np.array([0.0008, -0.0005, 0.0006])[None] * (temp - 25.0)[:, None]
    rng = np.random.default_rng(10 + seed)
    gyro = w + b_true + rng.normal(0, 0.003, w.shape)
    a_w = np.zeros((len(t), 3))
    for t0 in (30.0, 62.0, 95.0):
        m = (t >= t0) & (t < t0 + 8.0)
        a_w[m, 0] = 2.0 * np.sin(np.pi * (t[m] - t0) / 8.0)
        a_w[m, 1] = a_w[m, 0] * math.cos(rng.uniform(0, 2 * np.pi))
    return gyro, accel + quat.rotate_inverse(q, a_w), t, b_true, temp


def test_drift_bias_weighs_down_the_nodes_a_manoeuvre_moves():
    """The accelerometer's node residuals taken as Student-t (accel_dof, the default 4): the
    few nodes the manoeuvres move are weighed down instead of widening every node's σ, so the
    bias is found about 2.5–6× closer to the truth than with Gaussian residuals (accel_dof
    None: RMS 0.92 / 1.65 mrad/s on seeds 0 / 2, against 0.16 / 0.60), and its σ still covers
    the error."""
    import dataclasses

    from imucal.algo.attitude.drift_smoother import DEFAULT_DRIFT

    for seed in (0, 2):
        gyro, accel, t, b_true, temp = _manoeuvring(seed)
        rms = {}
        for dof in (None, 4.0):
            b, sigma, _ = drift_bias(gyro, accel, t, 100.0, b_true[0] + 0.002, t < 5.0,
                                     np.zeros(len(t), bool), 3.0, np.full(3, math.radians(0.5)),
                                     math.radians(0.16), temp,
                                     dataclasses.replace(DEFAULT_DRIFT, accel_dof=dof))
            err = np.abs(b - b_true)
            rms[dof] = float(np.sqrt(np.mean(err ** 2)))
            if dof is not None:
                assert DEFAULT_DRIFT.accel_dof == dof
                assert err.max() < 1.5e-3, (seed, err.max(axis=0))
                assert np.mean(err < 2 * sigma) > 0.99
        assert rms[4.0] < 0.5 * rms[None], (seed, rms)


def test_drift_bias_takes_no_rest_fragments():
    """A rest detector's fragment of 0.15 s just after a rest (its flicker as a motion starts:
    BROAD trial 26) is no rest: the node whose interval holds 2.5 s of the real rest and the
    fragment measures the real rest's mean rate, so the bias there is the truth within
    0.3 mrad/s and its σ (with the fragment, as before: 3-34 mrad/s off)."""
    from imucal.algo.attitude.drift_smoother import _rest_runs

    rest = np.zeros(20, bool)
    rest[0:6] = rest[7:9] = rest[12:19] = True
    assert _rest_runs(rest, 3) == [(0, 6), (12, 19)]
    assert _rest_runs(rest, 2) == [(0, 6), (7, 9), (12, 19)]
    rate = 100.0
    t, w, _, _ = _tumbling()
    w[t < 7.0] = 0.0
    q = strapdown(w, t, np.array([1.0, 0.0, 0.0, 0.0]))
    accel = _linear_acceleration(t, q, 0)
    b_true = np.array([0.004, -0.003, 0.005])
    gyro = w + b_true + np.random.default_rng(1).normal(0, 0.003, w.shape)
    # the fragment is moving, and is the leftover after the node's five 0.5 s batch blocks
    # (4.5-7 s), which its rest mean counts and its variance did not
    frag = (t >= 7.05) & (t < 7.2)
    rest = (t < 7.0) | frag
    assert np.abs(w[frag]).max() > 0.05
    b, sigma, _ = drift_bias(gyro, accel, t, rate, b_true + 0.002, rest, np.zeros(len(t), bool),
                             3.0, np.full(3, math.radians(0.5)), 0.0)
    near = (t > 4.5) & (t < 8.0)
    err = np.abs(b[near] - b_true)
    assert err.max() < 3e-4, err.max(axis=0)
    assert np.all(err < 3 * sigma[near])


def _hovering(seed: int, seconds: float = 120.0, rate_hz: float = 100.0):
    """A flight of 8 s manoeuvres (roll and pitch up to ≈ 40°, 1.5 m/s² of linear
    acceleration at 0.1–0.6 Hz) and 4 s level hovers (no linear acceleration) after a 5 s
    still start, turning in yaw throughout, its gyro warming 1.5 °C (every axis' bias moving
    3–4 mrad/s): gyro, accelerometer, t, the true bias, temperature, attitude."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    ph = np.mod(t - 5.0, 12.0)
    e = np.clip(np.minimum(ph, 8.0 - ph), 0.0, 1.0) * (t > 5.0)  # 1 s ramps
    w = np.zeros((len(t), 3))
    for c in range(2):
        for f, a in zip(rng.uniform(0.05, 0.3, 3), rng.uniform(0.1, 0.3, 3), strict=True):
            w[:, c] += e * a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    w[:, 2] = 0.2 * np.sin(2 * np.pi * 0.03 * t) * (t > 5.0)
    q = strapdown(w, t, np.array([1.0, 0.0, 0.0, 0.0]))
    a_w = np.zeros((len(t), 3))
    for c in range(3):
        for f in rng.uniform(0.1, 0.6, 3):
            a_w[:, c] += e * 1.5 / 3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    a_w[:, 2] += 9.81
    accel = quat.rotate_inverse(q, a_w) + rng.normal(0, 0.04, (len(t), 3))
    temp = 25.0 + 1.5 * (1.0 - np.exp(-t / 300.0))
    b_true = np.array([0.004, -0.003, 0.005])[None] \
        + np.array([0.002, -0.0015, 0.0025])[None] * (temp - 25.0)[:, None]
    gyro = w + b_true + rng.normal(0, 0.003, w.shape)
    return gyro, accel, t, b_true, temp, q


def test_drift_bias_measures_the_tilt_at_the_hovers():
    """The hovers between manoeuvres are quasi-static nodes (quasi_static_runs: all ten),
    each measuring frame I's tilt from its own mean instead of the grid's low-pass, which
    keeps the manoeuvres' linear acceleration: the heading the bias error integrates is 2×
    smaller or better (seeds 0 and 4: 0.50 → 0.23°, 1.38 → 0.46°; seeds 1, 3 and 5: 0.65 →
    0.47°, 0.44 → 0.28°, 2.23 → 0.39°), and the σ covers the error. Seed 2 is the exception
    since S's z-row cross-axis terms are not estimated (gyro_z_cross_axis_sigma): the grid
    alone does well there, 0.18° against 0.28° with the hovers (with them estimated, as
    before, 0.49° → 0.20°, and seeds 0, 1, 3 0.95 → 0.29°, 0.58 → 0.51°, 1.10 → 0.35°)."""
    import dataclasses

    from imucal.algo.attitude.drift_smoother import DEFAULT_DRIFT, quasi_static_runs

    for seed in (0, 4):
        gyro, accel, t, b_true, temp, q = _hovering(seed)
        runs = quasi_static_runs(accel, 100.0, np.ones(len(t), bool), DEFAULT_DRIFT)
        assert len(runs) == 10 and all(np.mod(t[(a + z) // 2] - 5.0, 12.0) > 8.0
                                       for a, z in runs[1:])  # the still start, the hovers
        up = quat.rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
        yaw = {}
        for acc in (None, DEFAULT_DRIFT.quasi_static_acc_mps2):
            b, sigma, _ = drift_bias(gyro, accel, t, 100.0, b_true[0] + 0.001, t < 5.0,
                                     np.zeros(len(t), bool), 3.0, np.full(3, math.radians(0.5)),
                                     math.radians(0.16), temp,
                                     dataclasses.replace(DEFAULT_DRIFT, quasi_static_acc_mps2=acc))
            err = b - b_true
            yaw[acc] = float(np.abs(np.cumsum(np.einsum("ij,ij->i", err, up)) / 100.0).max())
            if acc is not None:
                assert np.mean(np.abs(err) < 2 * sigma) > 0.99
        assert yaw[DEFAULT_DRIFT.quasi_static_acc_mps2] < 0.5 * yaw[None], (seed, yaw)


def test_temperature_offset_equals_uniform_filter():
    """The drift smoother's ΔT made for rows on demand (TemperatureOffset: the running sum's
    compiled kernel _box_sums, kept every block) equals ΔT of scipy's uniform_filter1d (mode
    nearest) to the bit, by blocks, blocks overlapping by a row, odd slices and index sets;
    the kernel equals its plain version."""
    from scipy.ndimage import uniform_filter1d

    from imucal.algo.attitude.drift_smoother import (
        TemperatureOffset,
        _box_sums,
        box_sums_reference,
    )

    rng = np.random.default_rng(11)
    for n, size in [(1, 1), (10, 3), (1000, 5000), (70_000, 1), (200_001, 500), (300_000, 5000)]:
        x = 25.0 + np.cumsum(rng.normal(0, 0.01, n)) + np.round(rng.normal(0, 1, n)) / 340
        tt = uniform_filter1d(x, size, mode="nearest")
        want = tt - tt[0]
        d = TemperatureOffset(x, size)
        b = 65536
        assert np.array_equal(np.concatenate([d.rows(a, a + b) for a in range(0, n, b)]), want)
        assert np.array_equal(np.concatenate(
            [d.rows(max(a - 1, 0), a + b)[1 if a else 0:] for a in range(0, n, b)]), want)
        a, z = n // 3, n // 3 + 7001
        assert np.array_equal(d.rows(a, z), want[a:z])
        idx = np.unique(rng.integers(0, n, 40))
        assert np.array_equal(d.at(idx), want[idx])
        k = min(n - 1, 5)
        out1, out2 = np.empty(n - k), np.empty(n - k)
        s0 = d.marks[0]
        r1 = _box_sums(d.x, size, 0, s0, k, n, out1)
        r2 = box_sums_reference(d.x, size, 0, s0, k, n, out2)
        assert np.array_equal(out1, out2) and r1 == r2
        assert np.array_equal(out1 - d.t0, want[k:])
