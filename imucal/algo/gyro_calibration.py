"""Gyroscope calibration: the bias from still intervals (the thesis' clipped statistics, with the
Earth's rotation removed), and scale factors and misalignment from the rotations between still
poses (imu_tk's method: integrating the corrected gyro between consecutive poses must turn the
first pose's gravity direction into the second's).

Frames: sensor frame; up vectors are unit vectors of the world's up direction seen in the sensor
frame (the direction of the calibrated accelerometer's mean in a still pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.clipped_stats import DEFAULT_CLIP, ClipSettings, clipped_mean
from imucal.algo.f_distribution import f_survival
from imucal.algo.gravity import EARTH_RATE
from imucal.algo.integration import integrate_segments, integrate_segments_jacobian


def earth_rate_sensor(up: np.ndarray, latitude_deg: float,
                      heading_deg: float | None = None) -> np.ndarray:
    """The Earth's rotation seen in the sensor frame, rad/s, for a still pose with world up
    ``up`` (unit, sensor frame). Without ``heading_deg`` only the vertical part
    Ω·sin B·up is known; with it (azimuth of the sensor x axis' horizontal projection,
    clockwise from north) the horizontal part Ω·cos B·north is added too."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    b = math.radians(latitude_deg)
    w = EARTH_RATE * math.sin(b) * up
    if heading_deg is None:
        return w
    x = np.array([1.0, 0.0, 0.0])
    x_h = x - up * up[0]  # sensor x projected on the horizontal plane (sensor coordinates)
    if np.linalg.norm(x_h) < 1e-6:
        raise ValueError("the sensor x axis is vertical: heading is undefined")
    x_h /= np.linalg.norm(x_h)
    east_of_x = np.cross(x_h, up)  # 90° clockwise from x_h seen from above
    h = math.radians(heading_deg)
    north = math.cos(h) * x_h - math.sin(h) * east_of_x
    return w + EARTH_RATE * math.cos(b) * north


@dataclass
class GyroBias:
    bias: np.ndarray
    sigma: np.ndarray
    per_interval: np.ndarray
    """I×3 clipped means of each interval, Earth rate removed."""
    earth_rate_removed: str
    """"none", "vertical" or "full"."""
    g_sensitivity: GSensitivity | None = None
    """The orientation-dependent part of the still readings, when the poses show one."""
    rest: np.ndarray | None = None
    """I×3 the gyro's reading at rest in each interval, for the rotation fit: the known
    per-pose parts (Earth rate, G·a) plus the bias there, smoothed through the intervals as a
    random walk (:func:`random_walk_smooth`; the clipped means as read without ``t_mid``)."""
    rest_sigma: np.ndarray | None = None
    """I×3 their 1σ (white noise), rad/s."""


G_SENS_P = 1e-3
"""Significance at which a g-sensitivity term is accepted (F test against the constant bias,
Bonferroni over the three axes: each axis at G_SENS_P / 3)."""
G_SENS_MIN_POSES = 10
"""Poses needed to test a g-sensitivity term (4 parameters per axis, ≥ 6 degrees of freedom)."""
G_SENS_MIN_SPREAD = 0.3
"""Smallest spread of the poses' up vectors (root of the least eigenvalue of their covariance)
for which the three g-sensitivity directions are told apart."""


@dataclass
class GSensitivity:
    """At rest the gyro reads bias + matrix @ a (a the calibrated accelerometer reading, m/s²):
    the linear g-sensitivity of MEMS gyros (datasheets: ≈ 0.1 deg/s per g). Rows of axes whose
    test failed are zero (their bias is the plain weighted mean there)."""

    matrix: np.ndarray
    """3×3, rad/s per m/s²."""
    sigma: np.ndarray
    """3×3 1σ of ``matrix``."""
    p_value: np.ndarray
    """Per gyro axis: the F test's p value against a constant bias."""
    accepted: np.ndarray
    """Per gyro axis: p below :data:`G_SENS_P` / 3."""
    residual_rms: np.ndarray
    """Per axis: RMS of the pose means about the fitted bias + G·a, rad/s (n − 4 dof)."""
    design_cov: np.ndarray
    """3×3: the G block of (XᵀX)⁻¹ (X = [1, a] per pose); times residual_rms² per axis, the
    covariance of that axis' row of G."""


def g_sensitivity_fit(pose_means: np.ndarray, specific_force: np.ndarray) -> GSensitivity | None:
    """Test, per axis, the pose means against bias + G·a (ordinary least squares: each pose
    one observation, its scatter dominated by what is not white noise) with an F test against
    a constant. None when there are too few poses or their orientations do not span space."""
    m = np.asarray(pose_means, float)
    f = np.asarray(specific_force, float)
    n = len(m)
    if n < G_SENS_MIN_POSES:
        return None
    fc = f - f.mean(axis=0)
    g = float(np.mean(np.linalg.norm(f, axis=1)))
    if g <= 0 or np.sqrt(max(np.linalg.eigvalsh(fc.T @ fc / n)[0], 0.0)) < G_SENS_MIN_SPREAD * g:
        return None
    x = np.column_stack([np.ones(n), f])
    coef, *_ = np.linalg.lstsq(x, m, rcond=None)
    res = m - x @ coef
    rss1 = (res ** 2).sum(axis=0)
    rss0 = ((m - m.mean(axis=0)) ** 2).sum(axis=0)
    dof = n - 4
    with np.errstate(divide="ignore", invalid="ignore"):
        stat = np.where(rss1 > 0, (rss0 - rss1) / 3.0 / (rss1 / dof), np.inf)
    p = np.array([f_survival(float(s), 3, dof) if np.isfinite(s) else 0.0 for s in stat])
    accepted = p < G_SENS_P / 3.0
    cov_g = np.linalg.inv(x.T @ x)[1:, 1:]
    s2 = rss1 / dof
    sig = np.sqrt(np.outer(s2, np.diag(cov_g)))
    mat = np.where(accepted[:, None], coef[1:].T, 0.0)
    return GSensitivity(mat, np.where(accepted[:, None], sig, 0.0), p, accepted,
                        np.sqrt(s2), cov_g)


def gyro_bias(gyro_intervals: list[np.ndarray], ups: list[np.ndarray] | None,
              latitude_deg: float | None, heading_deg: float | None = None,
              clip: ClipSettings = DEFAULT_CLIP, dtemp: np.ndarray | None = None,
              t_mid: np.ndarray | None = None,
              gravity_mps2: float | None = None) -> GyroBias:
    """Bias (rad/s) from still intervals: each interval's clipped mean minus the Earth rate it
    sees (when the latitude is known), combined weighted by length. ``dtemp``: each interval's
    mean temperature minus their weighted mean (°C), where the bias then holds; ``t_mid``: each
    interval's centre time, s.

    Its 1σ holds what the estimate depends on, not the white noise alone: (1) the white noise
    of the combined means; (2) the Earth rate left in — without ``heading_deg`` the horizontal
    part Ω·cos B (≈ 0.046 mrad/s at 50°), without ``latitude_deg`` all of Ω — a systematic of
    one unknown heading, per axis Ω_left²·mean_i(1 − u_ij²)/2 (u_i the pose's up; Ω²/3
    without the latitude); (3) the bias' wander during the capture (the MPU-6050's gyro bias
    random-walks by ≈ 0.1–0.4 mrad/s over a few minutes): from the increments of consecutive
    pose means (their white noise and Earth-rate parts taken out) a random-walk rate q², and
    the variance q²·T/3 by which the mean over a capture of span T differs from the bias at its
    start or end. A temperature coefficient's steps are not taken out: while the sensor warms
    steadily they cannot be told from a drift (both grow with time), and a drift mistaken for
    temperature would leave σ far too small; spread over many steps they add little. Without
    ``t_mid`` (or with fewer than 4 poses): twice the pose means' scatter beyond (1) and (2)
    (a random walk's values scatter about their mean by q²T/6).

    g-sensitivity (with ``ups`` and ``gravity_mps2``): the still readings of a MEMS gyro
    depend on its orientation (bias + G·a, a = g·up the specific force); read as wander, that
    orientation-dependent scatter between neighbouring poses inflates (3) many times over.
    With :data:`G_SENS_MIN_POSES` poses or more spanning space, :func:`g_sensitivity_fit` tests
    the term per axis; where it is accepted the bias is the intercept (the reading at zero
    specific force: the weighted mean minus G·ā), its 1σ comes from the pose means' residuals
    about bias + G·a — a per-pose scatter and a random walk told apart by their variogram
    (:func:`residual_variogram`) — plus G's uncertainty at ā."""
    means, sigmas, weights, raw = [], [], [], []
    for k, g in enumerate(gyro_intervals):
        m, s = clipped_mean(g, clip)
        raw.append(m)
        if latitude_deg is not None and ups is not None:
            m = m - earth_rate_sensor(ups[k], latitude_deg, heading_deg)
        means.append(m)
        sigmas.append(s)
        weights.append(len(g))
    w = np.asarray(weights, float)
    w /= w.sum()
    pose_means = np.array(means)
    bias = w @ pose_means
    sig_i = np.array(sigmas)
    white2 = (w[:, None] ** 2 * sig_i ** 2).sum(axis=0)
    earth_i = earth_rate_left_per_pose(ups, latitude_deg, heading_deg, len(w))
    earth2 = w @ earth_i
    wander2 = np.zeros(3)
    q2_rest, noise_rest = np.zeros(3), sig_i ** 2 + earth_i
    if t_mid is not None and len(w) >= 4:
        o = np.argsort(np.asarray(t_mid, float))
        tt = np.asarray(t_mid, float)[o]
        dm = np.diff(pose_means[o], axis=0)
        expected = sig_i[o][1:] ** 2 + sig_i[o][:-1] ** 2 + earth_i[o][1:] + earth_i[o][:-1]
        span = float(tt[-1] - tt[0])
        if span > 0:
            q2 = np.maximum(0.0, (dm ** 2 - expected).sum(axis=0)) / span
            wander2 = q2 * span / 3.0
            tau2, q2_rest = residual_variogram(pose_means, np.asarray(t_mid, float),
                                               noise_rest, len(w))
            noise_rest = noise_rest + tau2
    elif len(w) >= 3:
        s2 = (w[:, None] * (pose_means - bias) ** 2).sum(axis=0) / (1.0 - (w ** 2).sum())
        wander2 = 2.0 * np.maximum(0.0, s2 - w @ sig_i ** 2 - earth2)
    gs = None
    if ups is not None and gravity_mps2 is not None:
        f = gravity_mps2 * np.array([np.asarray(u, float) / np.linalg.norm(u) for u in ups])
        gs = g_sensitivity_fit(pose_means, f)
        if gs is not None and gs.accepted.any():
            acc = gs.accepted
            f_bar = w @ f
            resid = pose_means - f @ gs.matrix.T
            bias = np.where(acc, w @ resid, bias)
            n = len(w)
            wander_g = np.zeros(3)
            iid2 = np.zeros(3)
            if t_mid is not None:
                iid2, q2 = residual_variogram(resid, np.asarray(t_mid, float),
                                              sig_i ** 2 + earth_i, n - 4)
                tt = np.asarray(t_mid, float)
                wander_g = q2 * float(tt.max() - tt.min()) / 3.0
                q2_rest = np.where(acc, q2, q2_rest)
                noise_rest = np.where(acc, sig_i ** 2 + earth_i + iid2, noise_rest)
            else:
                s2 = (w[:, None] * (resid - w @ resid) ** 2).sum(axis=0) / (1.0 - (w ** 2).sum())
                iid2 = np.maximum(0.0, s2 * n / (n - 4) - w @ sig_i ** 2 - earth2)
            wander_g = wander_g + (w ** 2).sum() * iid2
            g_part = gs.residual_rms ** 2 * float(f_bar @ gs.design_cov @ f_bar)
            wander2 = np.where(acc, wander_g + g_part, wander2)
        else:
            gs = None
    sigma = np.sqrt(white2 + earth2 + wander2)
    mode = "none" if latitude_deg is None else ("full" if heading_deg is not None else "vertical")
    # each pose's rest reading for the rotation fit: what is known of it per pose (the Earth
    # rate removed, G·a) plus the bias there, smoothed through the poses as a random walk
    # with a per-pose scatter (:func:`residual_variogram`)
    known = np.array(raw) - pose_means
    varying = pose_means
    if gs is not None:
        tilt = f @ gs.matrix.T  # rows of axes not accepted are 0
        known, varying = known + tilt, pose_means - tilt
    rest = np.array(raw) if t_mid is None else known + random_walk_smooth(
        varying, noise_rest, q2_rest, np.asarray(t_mid, float))
    return GyroBias(bias, sigma, pose_means, mode, gs, rest, sig_i)


def random_walk_smooth(y: np.ndarray, noise2: np.ndarray, q2: np.ndarray,
                       t: np.ndarray) -> np.ndarray:
    """The bias at each pose (n×3, rad/s) from its pose means ``y`` (n×3, measured with
    variances ``noise2``, n×3) as a random walk of rate ``q2`` (3, rad²/s³) through the poses'
    times ``t`` (n, s): a Kalman filter forward in time and the Rauch–Tung–Striebel smoother
    back, per axis. Without a wander (q2 0) every pose gets the inverse-variance mean of all;
    a wander large against the noise leaves each pose its own mean."""
    o = np.argsort(t, kind="stable")
    yy, rr, tt = np.asarray(y, float)[o], np.maximum(np.asarray(noise2, float)[o], 1e-30), t[o]
    n = len(yy)
    xf, pf, pp = np.empty_like(yy), np.empty_like(yy), np.empty_like(yy)
    x, p = yy[0].copy(), rr[0].copy()
    xf[0], pf[0], pp[0] = x, p, p
    for k in range(1, n):
        pk = p + q2 * max(float(tt[k] - tt[k - 1]), 0.0)
        gain = pk / (pk + rr[k])
        x = x + gain * (yy[k] - x)
        p = (1.0 - gain) * pk
        xf[k], pf[k], pp[k] = x, p, pk
    xs = xf.copy()
    for k in range(n - 2, -1, -1):
        c = pf[k] / np.maximum(pp[k + 1], 1e-300)
        xs[k] = xf[k] + c * (xs[k + 1] - xf[k])
    out = np.empty_like(xs)
    out[o] = xs
    return out


def residual_variogram(resid: np.ndarray, t_mid: np.ndarray, known2: np.ndarray,
                       dof: int) -> tuple[np.ndarray, np.ndarray]:
    """Per axis (τ², q²) of pose residuals modelled as a per-pose scatter of variance τ²
    (placement, what G·a leaves) plus a random walk of rate q² (rad²/s³): the variogram
    ½E[(r_j − r_i)²] = τ² + (σ_i² + σ_j²)/2 + q²·|t_j − t_i|/2, fitted over all pairs by
    non-negative least squares (``known2``: n×3 per-pose variances known already — white
    noise, Earth rate; ``dof``: the residuals' degrees of freedom, whose loss is scaled back).
    Consecutive increments alone read an independent per-pose scatter as a random walk and
    extrapolate it over the span (≈ √n times too wide)."""
    n = len(resid)
    i, j = np.triu_indices(n, 1)
    dt = np.abs(t_mid[j] - t_mid[i])
    a = np.column_stack([np.ones(len(i)), dt / 2.0])
    tau2, q2 = np.zeros(3), np.zeros(3)
    for k in range(3):
        y = 0.5 * (resid[j, k] - resid[i, k]) ** 2 * n / max(dof, 1) \
            - 0.5 * (known2[i, k] + known2[j, k])
        tau2[k], q2[k] = nnls_two(a, y)
    return tau2, q2


def nnls_two(a: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """argmin ‖a·x − y‖ over x ≥ 0 for a two-column ``a``, exactly: the unconstrained solution
    when it is non-negative, else the better of the two one-column fits (the optimum of a
    two-variable problem lies on a face). scipy's ``nnls`` gives the same; importing
    scipy.optimize alone costs 0.4 s of every ``calibrate`` (issue 19 item 3)."""
    g = a.T @ a
    c = a.T @ y
    det = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
    if det > 1e-12 * g[0, 0] * g[1, 1]:
        x0 = (g[1, 1] * c[0] - g[0, 1] * c[1]) / det
        x1 = (g[0, 0] * c[1] - g[1, 0] * c[0]) / det
        if x0 >= 0 and x1 >= 0:
            return float(x0), float(x1)
    best, out = math.inf, (0.0, 0.0)
    for col in (0, 1):
        v = max(0.0, float(c[col] / g[col, col])) if g[col, col] > 0 else 0.0
        x = (v, 0.0) if col == 0 else (0.0, v)
        r = float(np.sum((a @ np.array(x) - y) ** 2))
        if r < best:
            best, out = r, x
    return out


def earth_rate_left_per_pose(ups: list[np.ndarray] | None, latitude_deg: float | None,
                             heading_deg: float | None, n: int) -> np.ndarray:
    """n×3: per pose and axis the variance (rad²/s²) of the Earth rate its gyro mean still
    holds: none with the heading (all removed); the horizontal Ω·cos B of an unknown heading
    without it (the rate lies in the pose's horizontal plane: (1 − u_j²)/2 of its square);
    Ω²/3 per axis without the latitude (nothing removed, orientation unknown)."""
    if latitude_deg is None or ups is None:
        return np.full((n, 3), EARTH_RATE ** 2 / 3.0)
    if heading_deg is not None:
        return np.zeros((n, 3))
    u = np.array([np.asarray(x, float) / np.linalg.norm(x) for x in ups])
    h = EARTH_RATE * math.cos(math.radians(latitude_deg))
    return h ** 2 * (1.0 - u ** 2) / 2.0


CLOSED_TURN_MAX_TILT_DEG = 5.0
"""A move is a closed turn when its end pose's up is within this of its start's…"""
CLOSED_TURN_MIN_DEG = 270.0
"""…and the raw gyro turned it about that up by this much or more (k = the nearest whole
number of 360° turns, the raw angle within :data:`CLOSED_TURN_TOLERANCE` of k·360°)."""
CLOSED_TURN_TOLERANCE = 0.1


def closed_turns(gyro: np.ndarray, t: np.ndarray, bias: np.ndarray,
                 transitions: list[tuple[int, int]], up0: np.ndarray,
                 up1: np.ndarray) -> np.ndarray:
    """Per move, the whole number k of 360° turns about the vertical it makes when it is a
    closed turn (start and end pose of the same up, the raw rate about that up integrating to
    k·360° within 10 %: the Ferraris protocol's full turns, the only moves that tell the gyro
    scale about the vertical — the up vector is blind to it), else 0."""
    k = np.zeros(len(transitions), np.int64)
    for i, (a, b) in enumerate(transitions):
        u0 = np.asarray(up0[i], float)
        u1 = np.asarray(up1[i], float)
        cos = float(u0 @ u1 / (np.linalg.norm(u0) * np.linalg.norm(u1)))
        if cos < math.cos(math.radians(CLOSED_TURN_MAX_TILT_DEG)) or b - a < 2:
            continue
        turned = abs(math.degrees(turn_angle_rad(np.asarray(gyro[a:b + 1], float) - bias,
                                                 np.asarray(t[a:b + 1], float), u0)))
        n = round(turned / 360.0)
        if turned >= CLOSED_TURN_MIN_DEG and n >= 1 \
                and abs(turned - 360.0 * n) <= CLOSED_TURN_TOLERANCE * 360.0 * n:
            k[i] = n
    return k


def turn_angle_rad(rates: np.ndarray, t: np.ndarray, up: np.ndarray) -> float:
    """The angle (rad) that ``rates`` (N×3, rad/s, bias removed) turn about ``up`` over the
    times ``t`` (N, s): the trapezoid of their component along ``up``, signed by the
    right-hand rule about it."""
    w = rates @ (up / np.linalg.norm(up))
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)))


@dataclass
class GyroRotationFit:
    matrix: np.ndarray
    """M of corrected = M @ (measured − bias)."""
    sigma: np.ndarray
    """1σ of M's nine entries (row-major 3×3)."""
    residual_rms: float
    """RMS of the up-vector mismatch after the fit (unit vectors; ≈ rad)."""
    residual_rms_start: float
    transitions: int
    turn_closure_rad: np.ndarray | None = None
    """Per closed turn (the moves with ``turns`` > 0, in order): the corrected gyro's rotation
    about the vertical left after its k full turns, rad (signed)."""
    turn_closure_sigma_rad: np.ndarray | None = None
    """Per closed turn: the 1σ of that closure that M's uncertainty gives."""


def _predict(m: np.ndarray, unbiased: np.ndarray, t: np.ndarray, starts, ends,
             up0: np.ndarray) -> np.ndarray:
    return quat.rotate_inverse(_integrate(m, unbiased, t, starts, ends), up0)


def apply_matrix(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x @ m.T for N×3 x, M applied column by column (elementwise): a BLAS call swings from
    0.4 to 48 ms per residual evaluation of a few thousand rows, and by 100× on millions of
    rows, on a busy two-core machine."""
    return x[:, 0:1] * m[:, 0] + x[:, 1:2] * m[:, 1] + x[:, 2:3] * m[:, 2]


def _integrate(m: np.ndarray, unbiased: np.ndarray, t: np.ndarray, starts, ends) -> np.ndarray:
    return integrate_segments(apply_matrix(m, unbiased), t, starts, ends)


def _up_jacobian(q: np.ndarray, d: np.ndarray, up0: np.ndarray) -> np.ndarray:
    """Jacobian (3·S × 9, rows move by move as the up residual ravels) of each move's
    predicted end up Rᵀ·up0 with respect to M, from the moves' rotations ``q`` and their
    derivatives ``d`` (:func:`integrate_segments_jacobian`: R → exp([δθ]×)·R): the predicted
    up moves by Rᵀ(up0 × δθ)."""
    u = up0[:, :, None]
    cross = np.stack([u[:, 1] * d[:, 2] - u[:, 2] * d[:, 1],
                      u[:, 2] * d[:, 0] - u[:, 0] * d[:, 2],
                      u[:, 0] * d[:, 1] - u[:, 1] * d[:, 0]], axis=1)  # S×3×9
    out = quat.rotate_inverse(q[:, None, :], np.swapaxes(cross, 1, 2))  # S×9×3
    return np.swapaxes(out, 1, 2).reshape(-1, 9)


def _closure_jacobian(q: np.ndarray, d: np.ndarray, up0: np.ndarray) -> np.ndarray:
    """Jacobian (S × 9) of :func:`_closure` with respect to M: the rotation vector φ of R
    moves by J_l⁻¹(φ)·δθ, J_l⁻¹ = I − ½[φ]× + (1/θ² − cot(θ/2)/(2θ))·[φ]×², and the closure
    is its component along the unit up."""
    u = up0 / np.linalg.norm(up0, axis=1, keepdims=True)
    phi = quat.to_rotvec(q)
    th2 = (phi * phi).sum(axis=1)
    th = np.sqrt(th2)
    small = th < 1e-2
    safe = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0,
                 1.0 / (safe * safe) - 1.0 / (2.0 * safe * np.tan(0.5 * safe)))
    # uᵀJ_l⁻¹ = u − ½ uᵀ[φ]× + c·uᵀ[φ]×², with uᵀ[φ]× = (u × φ)ᵀ and uᵀ[φ]×² = ((u × φ) × φ)ᵀ
    uxp = np.cross(u, phi)
    row = u - 0.5 * uxp + c[:, None] * np.cross(uxp, phi)
    return np.einsum("sa,sab->sb", row, d)


def _closure(q: np.ndarray, up0: np.ndarray) -> np.ndarray:
    """Rotation about the start pose's up left by each move's rotation q (a closed turn:
    k·360° less this), rad."""
    u = up0 / np.linalg.norm(up0, axis=1, keepdims=True)
    return (quat.to_rotvec(q) * u).sum(axis=1)
def move_samples(gyro: np.ndarray, t: np.ndarray, bias: np.ndarray,
                 transitions: list[tuple[int, int]]):
    """Only the samples the fit integrates: each move's [start, end] copied once (bias removed)
    into one compact array, with the moves' start/end indices into it — every residual
    evaluation then multiplies thousands of samples by M, not the whole session. ``bias``: one
    (3,) for every move, or per move its value at the start and at the end (n_moves×2×3),
    taken off as a straight line in time across the move (:class:`RestReadings`)."""
    gyro = np.asarray(gyro)
    t = np.asarray(t, float)
    if len(transitions) == 0:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    a = np.array([x for x, _ in transitions], np.int64)
    b = np.array([y for _, y in transitions], np.int64)
    lengths = b - a + 1
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    idx = np.concatenate([np.arange(x, y + 1) for x, y in zip(a, b, strict=True)])
    bias = np.asarray(bias, float)
    if bias.ndim == 1:
        return (np.asarray(gyro[idx], float) - bias, t[idx], offsets, offsets + lengths - 1)
    tt = t[idx]
    move = np.repeat(np.arange(len(a)), lengths)
    s = _ramp(tt, offsets, offsets + lengths - 1, move)
    ramp = bias[move, 0] + s[:, None] * (bias[move, 1] - bias[move, 0])
    return (np.asarray(gyro[idx], float) - ramp, tt, offsets, offsets + lengths - 1)


def _ramp(tt: np.ndarray, starts: np.ndarray, ends: np.ndarray, move: np.ndarray) -> np.ndarray:
    """Per compact move sample (:func:`move_samples`), how far through its move it lies in
    time: 0 at the move's first sample, 1 at its last."""
    span = tt[ends] - tt[starts]
    return (tt - tt[starts][move]) / np.where(span > 0, span, 1.0)[move]


@dataclass(frozen=True)
class RestReadings:
    """The still poses around the moves, for :func:`fit_gyro_rotations`: what the gyro reads at
    rest just before and after each move — the bias, the Earth's rotation, a g-sensitivity and
    a warming sensor's drift all in, as they are during the move (:attr:`GyroBias.rest`). Over
    a move the fit takes off the straight line in time from the reading before it to the one
    after. The capture's one bias (:func:`gyro_bias`) misses there what the reading did since
    (a warming MPU-6050's bias moves by up to 0.16 deg/s per °C, its random walk by 0.1–0.4
    mrad/s over minutes) and the Earth rate it holds: 0.3–3 mrad over a 3 s move, as much as
    the up vectors' noise (imucal/analysis/calibrate.py ``REST_GAIN`` says when it is used).
    """

    pose: np.ndarray
    """n_moves×2 int: the still pose before and after each move (rows of ``mean``)."""
    mean: np.ndarray
    """P×3: each pose's gyro reading at rest (its clipped mean, nothing removed), rad/s."""


def fit_gyro_rotations(gyro: np.ndarray, t: np.ndarray, bias: np.ndarray,
                       transitions: list[tuple[int, int]], up0: np.ndarray, up1: np.ndarray,
                       max_iter: int = 30, turns: np.ndarray | None = None,
                       turn_closure_rad: float = math.radians(1.0),
                       rest: RestReadings | None = None) -> GyroRotationFit:
    """Scale factors and misalignment (all nine entries of M) from rotations between poses.

    ``transitions``: (start, end) sample indices of each move (end of one still interval to the
    start of the next); ``up0``/``up1``: the up vectors before and after each move. Gauss–Newton
    with the analytic Jacobian (:func:`integrate_segments_jacobian`: one pass over the moves
    per iteration, where a central difference integrated them 18 times); 1σ from σ̂²(JᵀJ)⁻¹,
    σ̂² over 2 equations per move (the up mismatch of two unit vectors has no component along
    them).

    ``rest`` (:class:`RestReadings`): over each move the gyro's rest readings before and after
    it are taken off (a straight line in time) instead of ``bias``.

    ``turns`` (:func:`closed_turns`): moves that are k full turns about the vertical. The up
    vector cannot see a rotation about the vertical, so such a turn tells nothing about the
    scale along it through the up mismatch; each gives one equation more — its rotation about
    the vertical closes at k·360° — weighted as an up equation of the moves-only fit's
    scatter σ̂ over ``turn_closure_rad`` (how well a full turn by hand returns to its start
    heading). Without closed turns the fit is the moves-only one, to the bit."""
    move_bias = bias if rest is None else rest.mean[np.asarray(rest.pose)]
    unbiased, t, starts, ends = move_samples(gyro, t, move_bias, transitions)
    up0 = np.asarray(up0, float)
    up1 = np.asarray(up1, float)
    n_moves = len(transitions)

    sel = np.zeros(n_moves, bool) if turns is None else np.asarray(turns) > 0
    cs, ce, cu = starts[sel], ends[sel], up0[sel]

    def resid_up(p):
        return (_predict(p.reshape(3, 3), unbiased, t, starts, ends, up0) - up1).ravel()

    def clos(q):  # each closed turn's closure at k·360°, rad
        return _closure(_integrate(q.reshape(3, 3), unbiased, t, cs, ce), cu)

    def jac_up(p):
        q, d = integrate_segments_jacobian(unbiased, t, starts, ends, p.reshape(3, 3))
        return _up_jacobian(q, d, up0)

    def jac_clos(p):
        q, d = integrate_segments_jacobian(unbiased, t, cs, ce, p.reshape(3, 3))
        return _closure_jacobian(q, d, cu)

    p, r, h, rms0 = _gauss_newton(resid_up, np.eye(3).ravel(), max_iter, jac_up)
    dof = max(2 * n_moves - 9, 1)
    closure = closure_sigma = None
    if sel.any():
        s_up = math.sqrt(float(r @ r) / dof)
        weight = s_up / turn_closure_rad

        def resid(q):
            return np.concatenate([resid_up(q), weight * clos(q)])

        def jac(q):
            qq, d = integrate_segments_jacobian(unbiased, t, starts, ends, q.reshape(3, 3))
            return np.concatenate([_up_jacobian(qq, d, up0),
                                   weight * _closure_jacobian(qq[sel], d[sel], cu)])

        p, r, h, _ = _gauss_newton(resid, p, max_iter, jac)
        dof = max(2 * n_moves + int(sel.sum()) - 9, 1)
    try:
        cov = (r @ r) / dof * np.linalg.inv(h)
        sigma = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        cov = None
        sigma = np.full(9, np.nan)
    if sel.any():
        closure = clos(p)
        if cov is not None:
            jc = jac_clos(p)
            closure_sigma = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", jc, cov, jc), 0, None))
        r = r[:3 * n_moves]
    return GyroRotationFit(p.reshape(3, 3), sigma, float(np.sqrt(np.mean(r * r))), rms0,
                           n_moves, closure, closure_sigma)


def _gauss_newton(resid, p: np.ndarray, max_iter: int, jacobian=None):
    """Levenberg–Marquardt-damped Gauss–Newton on ``resid`` from ``p``: (p, r, JᵀJ, RMS of
    the residual at the start). ``jacobian(p)``: resid's Jacobian at p (without it, central
    differences, :func:`_jacobian`). A step refused leaves p as it was, and the next one is
    taken from the same Jacobian (at convergence the damping rises through a dozen refusals,
    each of which computed it again, the moves' integration with its derivative)."""
    r = resid(p)
    rms0 = float(np.sqrt(np.mean(r * r)))
    lam = 1e-6
    h = np.eye(len(p))
    jac = None  # the Jacobian at p, once computed
    for _ in range(max_iter):
        if jac is None:
            jac = _jacobian(resid, p, len(r)) if jacobian is None else jacobian(p)
            h = jac.T @ jac
            damp, neg_grad = np.diag(np.diag(h)), -jac.T @ r
        step = np.linalg.solve(h + lam * damp, neg_grad)
        r_new = resid(p + step)
        if r_new @ r_new < r @ r:
            p, r, jac = p + step, r_new, None
            lam = max(lam / 10, 1e-12)
            if np.abs(step).max() < 1e-10:
                break
        else:
            lam *= 10
            if lam > 1e6:
                break
    return p, r, h, rms0


def _jacobian(f, p: np.ndarray, rows: int) -> np.ndarray:
    """The central-difference Jacobian (``rows`` × len(p)) of ``f`` at ``p``, steps of 1e-6."""
    jac = np.empty((rows, len(p)))
    for k in range(len(p)):
        e = np.zeros(len(p))
        e[k] = 1e-6
        jac[:, k] = (f(p + e) - f(p - e)) / 2e-6
    return jac
