"""Multi-position accelerometer calibration (thesis §5, eq. 5.13–5.20; MPM/MMPM).

In every still pose of unknown orientation the calibrated specific force has the norm of local
gravity: ‖C·(l − b)‖ = g. The forward model (thesis eq. 5.14) is l = L·S·a + b with

    L = [[1, 0, 0], [α_yz, 1, 0], [α_zy, α_zx, 1]],   S = diag(s_x, s_y, s_z),

so C = (L·S)⁻¹ is lower-triangular: the x axis is the reference, y lies in the x–y plane. Nine
unknowns p = (b, s, α) are found by Gauss–Newton with Levenberg–Marquardt damping on the residuals
r_i = ‖C·(l_i − b)‖ − g, with an analytic Jacobian; the covariance is σ̂²·(JᵀJ)⁻¹.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imucal.algo.median import median

PARAMS = ("bias_x", "bias_y", "bias_z", "scale_x", "scale_y", "scale_z",
          "alpha_yz", "alpha_zy", "alpha_zx")
_TRI = ((1, 0), (2, 0), (2, 1))  # positions of α_yz, α_zy, α_zx in L


def forward_matrix(scale: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """A = L(α)·S(s) of the forward model l = A·a + b."""
    a_yz, a_zy, a_zx = angles  # the entries of L at _TRI
    lower = np.array([[1.0, 0.0, 0.0], [a_yz, 1.0, 0.0], [a_zy, a_zx, 1.0]], dtype=np.float64)
    return lower * np.asarray(scale)[None, :]


def params_from_forward(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scale, angles) of a lower-triangular forward matrix A."""
    s = np.diag(forward).copy()
    lower = forward / s[None, :]
    return s, np.array([lower[i, j] for i, j in _TRI])


def lower_factor(m: np.ndarray) -> np.ndarray:
    """The lower-triangular C with positive diagonal and CᵀC = m (m symmetric positive definite)."""
    p = np.eye(3)[::-1]
    lp = np.linalg.cholesky(p @ m @ p)
    return p @ lp.T @ p


def upper_factor(m: np.ndarray) -> np.ndarray:
    """The upper-triangular U with positive diagonal and UᵀU = m (imu_tk's T·K form)."""
    return np.linalg.cholesky(m).T


def triangular_from_matrix(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scale, angles) of the lower-triangular calibration with the same norms as ``matrix``
    (any C with ‖C·x‖ = ‖matrix·x‖ for all x)."""
    c = lower_factor(matrix.T @ matrix)
    return params_from_forward(np.linalg.inv(c))


def ellipsoid_fit(samples: np.ndarray, gravity: float) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic ellipsoid fit: (bias, M) with (l − b)ᵀM(l − b) = g² — a start value that needs
    no nominal scale (e.g. raw counts)."""
    x = np.asarray(samples, float)
    mu = x.mean(axis=0)
    span = np.abs(x - mu).max()
    z = (x - mu) / span
    a, b, c = z.T
    d = np.stack([a * a, b * b, c * c, 2 * a * b, 2 * a * c, 2 * b * c,
                  2 * a, 2 * b, 2 * c, np.ones_like(a)], axis=1)
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    v = vt[-1]
    q = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    lin = v[6:9]
    if np.trace(q) < 0:
        q, lin, v = -q, -lin, -v
    center = -np.linalg.solve(q, lin)
    k = center @ q @ center - v[9]
    m = q / k * gravity**2
    bias = mu + center * span
    m = m / span**2
    return bias, m


@dataclass
class MultiPositionFit:
    bias: np.ndarray
    scale: np.ndarray
    angles: np.ndarray
    """α_yz, α_zy, α_zx (rad, the entries of L; small-angle non-orthogonalities)."""
    cov: np.ndarray
    """9×9 covariance of (bias, scale, angles)."""
    residual_rms: float
    residual_rms_start: float
    cost: float
    """½·Σr² at the solution (m/s²)²."""
    iterations: int
    samples: int
    normal_condition: float
    """Condition number of the scaled normal matrix JᵀJ (free parameters)."""
    model: int = 9
    """Parameters fitted: 3 (bias), 6 (bias, scale) or 9 (bias, scale, non-orthogonality)."""
    noise_floor_chi2: float | None = None
    """Σ rᵢ²/vᵢ of the pose-mean residuals against their noise floor (fit_pose_stats)."""
    between_pose_sigma: float = 0.0
    """Extra scatter of the pose means beyond the noise floor (m/s², e.g. bias drift)."""
    poses: int = 0
    temp_coef: np.ndarray | None = None
    """Bias temperature slope c (m/s² per °C) when fitted (``dtemp``); the bias holds at T_ref."""
    temp_coef_sigma: np.ndarray | None = None

    @property
    def forward(self) -> np.ndarray:
        return forward_matrix(self.scale, self.angles)

    @property
    def matrix(self) -> np.ndarray:
        """C = (L·S)⁻¹ of ``corrected = matrix @ (measured − bias)``."""
        return np.linalg.inv(self.forward)

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov), 0, None))


MODELS = (3, 6, 9)
NOMINAL = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], float)
MODEL_NAMES = {3: "bias only", 6: "bias + scale", 9: "bias + scale + non-orthogonality"}


def free_parameters(model: int) -> np.ndarray:
    """Mask of the fitted parameters of the nested models 3 ⊂ 6 ⊂ 9."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}")
    return np.arange(9) < model


def scaled_condition(h: np.ndarray) -> float:
    """Condition number of a normal matrix scaled to unit diagonal (∞ when singular)."""
    d = np.sqrt(np.diag(h))
    if not np.all(d > 0):
        return math.inf
    return float(np.linalg.cond(h / np.outer(d, d)))


def _calibrated(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, u = C(l − b) N×3, ‖u‖ N) for parameters p = (b, s, α): what the residuals and
    their Jacobian at p are made of (:func:`fit` computes them once per trial point)."""
    c = np.linalg.inv(forward_matrix(p[3:6], p[6:9]))
    u = (x - p[:3]) @ c.T
    return c, u, np.sqrt(np.add.reduce(u * u, axis=1))  # np.linalg.norm(u, axis=1)'s sum


def _jacobian_of(s: np.ndarray, c: np.ndarray, u: np.ndarray, n: np.ndarray) -> np.ndarray:
    """J N×9 = ∂r/∂p at scale ``s`` from :func:`_calibrated`'s (C, u, ‖u‖)."""
    e = u / n[:, None]  # ∂r/∂u
    jac = np.empty((len(u), 9))
    jac[:, 0:3] = -e @ c  # ∂u/∂b = −C
    jac[:, 3:6] = -e * u / s[None, :]  # ∂u/∂s_j = −e_j u_j / s_j
    for k, (i, j) in enumerate(_TRI):  # ∂u/∂α_ij = −C e_i s_j u_j
        jac[:, 6 + k] = -(e @ c[:, i]) * s[j] * u[:, j]
    return jac


def residuals(p: np.ndarray, x: np.ndarray, gravity: float) -> np.ndarray:
    """r_i = ‖C(l_i − b)‖ − g for parameters p = (b, s, α)."""
    return _calibrated(p, x)[2] - gravity


def jacobian(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u = C(l − b) N×3, J N×9 = ∂r/∂p), analytic (module docstring)."""
    c, u, n = _calibrated(p, x)
    return u, _jacobian_of(p[3:6], c, u, n)


def fit(
    samples: np.ndarray,
    gravity: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    max_iter: int = 100,
    tol: float = 1e-15,
    weights: np.ndarray | None = None,
    model: int = 9,
    dtemp: np.ndarray | None = None,
) -> MultiPositionFit:
    """Solve ‖C(l − b)‖ = g over ``samples`` (N×3 still readings, or pose means with
    ``weights`` = samples per pose: residuals are scaled by √weight).

    ``model``: 9 (bias, scale, non-orthogonality), 6 (bias and scale; α = 0) or 3 (bias only;
    s = 1, α = 0) — the parameters left out are held at their nominal values, and their rows
    of the covariance are zero. ``start`` = (bias, scale, angles); default: nominal (0, 1, 0)
    when the readings' norms are within 20 % of g, else an ellipsoid fit. ``dtemp`` (per row,
    T − T_ref in °C): also fit a bias temperature slope c (l = A·a + b + c·(T − T_ref)), so b
    is the bias at T_ref."""
    x = np.asarray(samples, dtype=np.float64)
    sw = None if weights is None else np.sqrt(np.asarray(weights, dtype=np.float64))
    free9 = free_parameters(model)
    dt = None if dtemp is None else np.asarray(dtemp, float)
    free = free9 if dt is None else np.concatenate([free9, np.ones(3, bool)])
    n_par = len(free)

    def eff(p):
        return x if dt is None else x - dt[:, None] * p[9:12]

    def state(p):  # what the residuals and the Jacobian at p are made of, computed once
        return (p, *_calibrated(p[:9], eff(p)))

    def res(st):
        r = st[3] - gravity
        return r if sw is None else r * sw

    def jac_of(st):
        j = _jacobian_of(st[0][3:6], *st[1:])
        if dt is not None:
            j = np.hstack([j, j[:, :3] * dt[:, None]])
        j = j[:, free]
        return j if sw is None else j * sw[:, None]

    if start is None:
        norms = np.linalg.norm(x, axis=1)
        if abs(median(norms) / gravity - 1) < 0.2:
            p = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], float)
        else:
            b0, m0 = ellipsoid_fit(x, gravity)
            s0, a0 = params_from_forward(np.linalg.inv(lower_factor(m0)))
            p = np.concatenate([b0, s0, a0])
    else:
        p = np.concatenate([np.asarray(v, float) for v in start])
    p[~free9] = NOMINAL[~free9]
    if dt is not None:
        p = np.concatenate([p, np.zeros(3)])
    st = state(p)
    r = res(st)
    cost = 0.5 * r @ r
    rms_start = float(np.sqrt(np.mean((st[3] - gravity) ** 2)))
    lam = 1e-3
    iterations = 0
    jac = None  # the Jacobian at p, once computed
    for _ in range(max_iter):
        iterations += 1
        jac = jac_of(st)
        h = jac.T @ jac
        grad = jac.T @ r
        damp, neg_grad = np.diag(np.diag(h)), -grad
        improved = False
        for _ in range(30):
            step = np.zeros(n_par)
            step[free] = np.linalg.solve(h + lam * damp, neg_grad)
            p_new = p + step
            if p_new[3:6].min() <= 0:
                lam *= 10
                continue
            st_new = state(p_new)
            r_new = res(st_new)
            cost_new = 0.5 * r_new @ r_new
            if cost_new <= cost:
                improved = True
                break
            lam *= 10
        if not improved:
            break
        done = cost - cost_new <= tol * max(cost, 1e-300) or np.max(np.abs(step)) < 1e-14
        p, r, cost, st, jac = p_new, r_new, cost_new, st_new, None
        lam = max(lam / 10, 1e-12)
        if done:
            break
    if jac is None:
        jac = jac_of(st)
    h = jac.T @ jac
    k = int(free.sum())
    dof = max(len(x) - k, 1)
    sigma2 = (r @ r) / dof
    cond = scaled_condition(h)
    cov = np.zeros((n_par, n_par))
    try:
        cov[np.ix_(free, free)] = sigma2 * np.linalg.inv(h)
    except np.linalg.LinAlgError:
        cov[np.ix_(free, free)] = np.nan
    return MultiPositionFit(
        bias=p[:3].copy(), scale=p[3:6].copy(), angles=p[6:9].copy(), cov=cov[:9, :9],
        residual_rms=float(np.sqrt(np.mean((st[3] - gravity) ** 2))),
        residual_rms_start=rms_start,
        cost=float(cost), iterations=iterations, samples=len(x), normal_condition=cond,
        model=model, temp_coef=None if dt is None else p[9:12].copy(),
        temp_coef_sigma=None if dt is None else np.sqrt(np.clip(np.diag(cov)[9:12], 0, None)),
    )


@dataclass
class PoseStats:
    """Per-pose statistics of still readings — all a pose-mean fit needs, computed in one pass
    over the still samples (so a fit never touches the samples again)."""

    mean: np.ndarray
    """P×3 pose means."""
    count: np.ndarray
    """P samples per pose."""
    cov: np.ndarray
    """P×3×3 per-sample covariance within each pose."""
    long_run_cov: np.ndarray
    """P×3×3 covariance of block means × block length: the per-sample covariance a pose
    mean's variance is divided from (n·var(mean)); equals ``cov`` for white noise and exceeds
    it when the noise is correlated (a DLPF below the sample rate, hand tremor)."""
    blocks: np.ndarray
    """P blocks per pose behind ``long_run_cov``."""


def pose_stats(poses: list[np.ndarray], block: int = 1) -> PoseStats:
    """Statistics of each pose's samples (N_i×3); ``block``: samples per block for the
    long-run covariance (a few correlation times of the sensor's low-pass filter)."""
    block = max(int(block), 1)
    p = len(poses)
    mean = np.zeros((p, 3))
    count = np.zeros(p)
    cov = np.zeros((p, 3, 3))
    lr = np.zeros((p, 3, 3))
    nb = np.zeros(p)
    for i, x in enumerate(poses):
        x = np.asarray(x, np.float64)
        n = len(x)
        m = x.mean(axis=0)
        d = x - m
        mean[i], count[i] = m, n
        cov[i] = d.T @ d / max(n - 1, 1)
        k = n // block
        if block == 1 or k < 2:
            lr[i], nb[i] = cov[i], n if block == 1 else 0
            continue
        bm = d[: k * block].reshape(k, block, 3).mean(axis=1)
        bm -= bm.mean(axis=0)
        lr[i] = bm.T @ bm / (k - 1) * block
        nb[i] = k
    return PoseStats(mean, count, cov, lr, nb)


def _floor_weights(p: np.ndarray, stats: PoseStats, pooled: np.ndarray) -> np.ndarray:
    """vᵢ: the variance of pose i's mean residual from the noise floor, aᵢᵀ·D·aᵢ / nᵢ with
    aᵢ = Cᵀeᵢ the residual's gradient with respect to the reading."""
    c = np.linalg.inv(forward_matrix(p[3:6], p[6:9]))
    u = (stats.mean - p[:3]) @ c.T
    e = u / np.linalg.norm(u, axis=1, keepdims=True)
    a = e @ c
    return np.einsum("ij,jk,ik->i", a, pooled, a) / stats.count


PM_SEEDS = 4
"""Refits at most :func:`paule_mandel` spends on seeding its bisection."""
PM_SEED_STEP = 2e-5
"""Relative distance either side of the seeds' root estimate at which :func:`paule_mandel`
brackets it (well inside the bisection's final 1e-3 step)."""


def paule_mandel(residuals_at, r0: np.ndarray, v: np.ndarray, dof: int,
                 seeds: int = PM_SEEDS) -> float:
    """The between-pose scatter τ² with Σ rᵢ(τ²)²/(vᵢ + τ²) = dof (Paule–Mandel), where
    ``residuals_at(τ²)`` refits with weights 1/(vᵢ + τ²) and returns the residuals; ``r0``: the
    residuals at τ² = 0 (whose sum exceeds ``dof``).

    The result is the bisection's: τ² in (0, 10·max r0² + 1e-30], halved until the bracket
    is narrower than 1e-3 of its upper end, at most 40 times, and the upper end returned. The
    sum falls as τ² grows (it is the minimum over the parameters of a sum of terms that each
    fall), so a probe that left the sum above ``dof`` at τ²ₐ says so for every τ² ≤ τ²ₐ, and
    one at or below it at τ²_b for every τ² ≥ τ²_b: the bisection refits only at midpoints
    that no probe so far decides. The probes are seeded near the root: τ² that solves the
    equation with the last residuals held fixed (Newton, a few refits, each from the last
    one's residuals), then either side of it by :data:`PM_SEED_STEP`, so that the
    bisection's midpoints, of which only the last few come near the root, are mostly decided
    already — about 7 refits instead of 15–20, the same τ² to the bit."""
    above = 0.0  # the largest τ² known to leave the sum above dof (τ² = 0: r0's)
    below = math.inf  # the smallest known to leave it at or below dof

    def probe(t: float) -> np.ndarray:
        nonlocal above, below
        rt = residuals_at(t)
        if np.sum(rt**2 / (v + t)) > dof:
            above = max(above, t)
        else:
            below = min(below, t)
        return rt

    lo, hi = 0.0, float(np.max(r0**2)) * 10 + 1e-30
    r2 = r0**2
    t = 0.0
    for i in range(seeds):
        t_new = _fixed_residual_root(r2, v, dof, t if i else 0.0, hi)
        if i == seeds - 2 or (i and abs(t_new - t) <= PM_SEED_STEP * 0.5 * t_new):
            for side in (1.0 - PM_SEED_STEP, 1.0 + PM_SEED_STEP):  # bracket the estimate
                if above < t_new * side < below:
                    probe(t_new * side)
            break
        t = t_new
        r2 = probe(t) ** 2
    for _ in range(40):  # the bisection, its decisions from the probes where they tell
        mid = 0.5 * (lo + hi)
        if mid <= above:
            lo = mid
        elif mid >= below:
            hi = mid
        elif np.sum(probe(mid) ** 2 / (v + mid)) > dof:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-3 * hi:
            break
    return hi


def paule_mandel_reference(residuals_at, r0: np.ndarray, v: np.ndarray, dof: int) -> float:
    """:func:`paule_mandel` as plain bisection, a refit at every midpoint (its reference:
    tests/test_paule_mandel.py keeps the two equal to the bit)."""
    lo, hi = 0.0, float(np.max(r0**2)) * 10 + 1e-30
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        rm = residuals_at(mid)
        if np.sum(rm**2 / (v + mid)) > dof:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-3 * hi:
            break
    return hi


def _fixed_residual_root(r2: np.ndarray, v: np.ndarray, dof: int, t0: float,
                         cap: float) -> float:
    """τ² ≥ 0 with Σ r2ᵢ/(vᵢ + τ²) = dof for fixed squared residuals r2 (Newton from below:
    the sum is convex and falls in τ², so from a point where it exceeds dof the steps rise
    to the root); ``t0`` where to start (moved to 0 if the sum is not above dof there),
    ``cap`` the largest τ² returned."""
    t = t0 if np.sum(r2 / (v + t0)) > dof else 0.0
    for _ in range(50):
        w = 1.0 / (v + t)
        f = float(np.sum(r2 * w)) - dof
        if f <= 0:
            break
        step = f / float(np.sum(r2 * w * w))
        t += step
        if step <= 1e-12 * t:
            break
    return min(t, cap)


def fit_pose_stats(
    stats: PoseStats,
    gravity: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    model: int = 9,
    between_poses: bool = True,
    dtemp: np.ndarray | None = None,
) -> MultiPositionFit:
    """Fit the pose means, each weighted by the inverse variance of its residual.

    Fitting means removes the bias the noise puts into a per-sample norm (E‖u + ε‖ ≈ ‖u‖ +
    σ²/g, which no number of samples averages away) while losing no information: the Jacobian
    is the same for every sample of a pose. Each mean's variance has two parts: the noise floor
    (the pooled long-run covariance of the poses' samples, so correlated noise is not counted
    as independent samples) and, with ``between_poses``, an extra scatter τ² common to all
    poses (bias drift with temperature or time, placement) estimated so that χ² equals its
    degrees of freedom (Paule–Mandel). The covariance is (JᵀWJ)⁻¹ with those weights: it
    reaches the Cramér–Rao bound for white noise and widens when the poses disagree beyond it.
    ``dtemp`` (per pose, T − T_ref in °C): a bias temperature slope is fitted too (three more
    parameters), so the bias holds at T_ref."""
    k = model + (0 if dtemp is None else 3)
    dt = None if dtemp is None else np.asarray(dtemp, float)
    w_lr = np.maximum(stats.blocks - 1, 0)
    pooled = (np.tensordot(w_lr, stats.long_run_cov, axes=1) / w_lr.sum() if w_lr.sum() > 0
              else np.tensordot(stats.count, stats.cov, axes=1) / stats.count.sum())
    first = fit(stats.mean, gravity, start=start, weights=stats.count, model=model, dtemp=dt)
    p = np.concatenate([first.bias, first.scale, first.angles])
    v = _floor_weights(p, stats, pooled)
    start_p = (p[:3], p[3:6], p[6:9])

    def eff(f: MultiPositionFit) -> np.ndarray:
        return stats.mean if dt is None else stats.mean - dt[:, None] * f.temp_coef

    def refit(extra: float):
        f = fit(stats.mean, gravity, start=start_p, weights=1.0 / (v + extra), model=model,
                dtemp=dt)
        q = np.concatenate([f.bias, f.scale, f.angles])
        r = residuals(q, eff(f), gravity)
        return f, q, r

    result, p, r = refit(0.0)
    chi2 = float(np.sum(r**2 / v))
    dof = len(stats.mean) - k
    tau2 = 0.0
    if between_poses and dof > 0 and chi2 > dof:
        tau2 = paule_mandel(lambda t: refit(t)[2], r, v, dof)
        result, p, r = refit(tau2)
    free = free_parameters(model)
    means = eff(result)
    _, jac = jacobian(p, means)
    if dt is not None:
        jac = np.hstack([jac, jac[:, :3] * dt[:, None]])
        free = np.concatenate([free, np.ones(3, bool)])
    jw = jac[:, free] / np.sqrt(v + tau2)[:, None]
    h = jw.T @ jw
    cov = np.zeros((len(free), len(free)))
    try:
        cov[np.ix_(free, free)] = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        cov[np.ix_(free, free)] = np.nan
    c = np.linalg.inv(forward_matrix(p[3:6], p[6:9]))
    u = (means - p[:3]) @ c.T
    a = (u / np.linalg.norm(u, axis=1, keepdims=True)) @ c
    within = np.einsum("ij,ijk,ik->i", a, stats.cov, a)
    n_all = stats.count.sum()
    result.cov = cov[:9, :9]
    if dt is not None:
        result.temp_coef_sigma = np.sqrt(np.clip(np.diag(cov)[9:12], 0, None))
    result.samples = int(n_all)
    result.residual_rms = float(np.sqrt(np.sum(stats.count * (r**2 + within)) / n_all))
    result.normal_condition = scaled_condition(h)
    result.noise_floor_chi2 = float(np.sum(r**2 / v))
    result.between_pose_sigma = math.sqrt(tau2)
    result.poses = len(stats.mean)
    return result


_WANDER_TAU2 = np.concatenate([[0.0], np.logspace(-3, 3, 25)])
"""Grid of the iid scatter τ² the restricted likelihood is taken over, × the median noise
floor of a pose mean."""
_WANDER_Q2 = np.concatenate([[0.0], np.logspace(-4, 4, 161)])
"""Grid of the random walk's rate q², × (median noise floor) / (the capture's span)."""
WANDER_MIN_DOF = 6
"""Residual degrees of freedom (poses − parameters) from which q² is the posterior mean; with
fewer the likelihood's tail is too heavy for one, and q² is its maximum."""


def _reml_wander(r: np.ndarray, j: np.ndarray, v: np.ndarray, s1: np.ndarray, v0: float,
                 span_s: float) -> float:
    """q² from the restricted likelihood of the residuals ``r`` (n) of a fit with design ``j``
    (n×k), given the noise floor ``v`` (n) and the random walk's shape ``s1`` (n×n, for q² = 1),
    with an iid scatter τ² beside it: the residuals projected onto the complement of the
    design's columns, z = Kᵀr (KᵀJ = 0, so z = Kᵀε whatever the fit's weights), are normal with
    covariance Kᵀ(diag(v) + τ²I + q²S)K. Over a grid of (τ², q²) (:data:`_WANDER_TAU2`,
    :data:`_WANDER_Q2`), τ² integrated out, q² is its posterior mean for a prior flat in q (the
    random walk's density, m/s²/√s): from one capture's 20–30 residuals the likelihood is wide
    and skewed, and its maximum falls below the truth more often than not (12 simulated
    captures: 58 % of the bias errors within 1σ, 81 % within 2σ, against 72 % and 94 % with
    the mean). With fewer than :data:`WANDER_MIN_DOF` degrees of freedom: the maximum."""
    n, k = j.shape
    u, _, _ = np.linalg.svd(j, full_matrices=True)
    kk = u[:, k:]
    z = kk.T @ r
    d0 = kk.T @ (v[:, None] * kk)
    d1 = kk.T @ kk
    d2 = kk.T @ s1 @ kk
    taus = _WANDER_TAU2 * v0
    qs = _WANDER_Q2 * v0 / span_s
    cov = (d0[None, None] + taus[:, None, None, None] * d1[None, None]
           + qs[None, :, None, None] * d2[None, None])
    sign, logdet = np.linalg.slogdet(cov)
    sol = np.linalg.solve(cov, np.broadcast_to(z, cov.shape[:-1])[..., None])[..., 0]
    ll = np.where(sign > 0, -0.5 * (logdet + np.einsum("i,abi->ab", z, sol)), -np.inf)
    if n - k < WANDER_MIN_DOF:
        return float(qs[np.unravel_index(int(np.argmax(ll)), ll.shape)[1]])
    like = np.exp(ll - ll.max()).sum(axis=0)[1:]  # τ² integrated out (q² = 0 has no mass
    w = like * np.sqrt(qs[1:])  # under a prior flat in q); the log grid's dq ∝ q
    return float((w * qs[1:]).sum() / w.sum())


def bias_wander(fit: MultiPositionFit, stats: PoseStats, gravity: float, t_mid: np.ndarray,
                dtemp: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(9×9 covariance to add to ``fit.cov``, q²) for the accelerometer bias' random walk
    during the capture, which the fit's covariance leaves out: it weights the pose means as
    independent (noise floor + an iid scatter τ², :func:`fit_pose_stats`), while a bias that
    wanders is shared by neighbouring poses and averages out far more slowly — and a bias
    temperature slope fitted across a warming capture takes up its trend and extrapolates it.

    Model: each pose mean's residual holds aᵢ·W(tᵢ) (aᵢ the residual's gradient with respect
    to the reading, W a random walk of rate q² per axis from the recording's start,
    Cov(W(tᵢ), W(tⱼ)) = q²·min(tᵢ, tⱼ)·I: the bias is the one at the start, as the simulator's
    truth), beside the noise floor and an iid scatter τ². q² is estimated from the residuals'
    restricted likelihood (:func:`_reml_wander`), and the random walk's share of the
    parameters' covariance is q²·G·S·Gᵀ, G = (JᵀWJ)⁻¹JᵀW the fit's weighted least-squares gain,
    S_ij = aᵢ·aⱼ·min(tᵢ, tⱼ): the slope's confounding is included (J holds its columns).
    ``t_mid``: each pose's centre time, s from the start."""

    t = np.asarray(t_mid, float)
    n = len(stats.mean)
    dt = None if dtemp is None else np.asarray(dtemp, float)
    p = np.concatenate([fit.bias, fit.scale, fit.angles])
    means = stats.mean if dt is None else stats.mean - dt[:, None] * fit.temp_coef
    free = free_parameters(fit.model)
    _, jac = jacobian(p, means)
    if dt is not None:
        jac = np.hstack([jac, jac[:, :3] * dt[:, None]])
        free = np.concatenate([free, np.ones(3, bool)])
    k = int(free.sum())
    if n - k < 3 or not np.all(np.isfinite(t)):
        return np.zeros((9, 9)), 0.0
    w_lr = np.maximum(stats.blocks - 1, 0)
    pooled = (np.tensordot(w_lr, stats.long_run_cov, axes=1) / w_lr.sum() if w_lr.sum() > 0
              else np.tensordot(stats.count, stats.cov, axes=1) / stats.count.sum())
    v = _floor_weights(p, stats, pooled)
    wts = 1.0 / (v + fit.between_pose_sigma ** 2)
    j = jac[:, free]
    try:
        g_free = np.linalg.solve((j * wts[:, None]).T @ j, (j * wts[:, None]).T)
    except np.linalg.LinAlgError:
        return np.zeros((9, 9)), 0.0
    c = np.linalg.inv(forward_matrix(p[3:6], p[6:9]))
    u = (means - p[:3]) @ c.T
    a = (u / np.linalg.norm(u, axis=1, keepdims=True)) @ c
    s1 = (a @ a.T) * np.minimum.outer(t, t)
    r = residuals(p, means, gravity)
    q2 = _reml_wander(r, j, v, s1, float(median(v)), max(float(t.max()), 1e-9))
    add = np.zeros((len(free), len(free)))
    add[np.ix_(free, free)] = q2 * (g_free @ s1 @ g_free.T)
    return add[:9, :9], float(q2)


def fit_poses(
    poses: list[np.ndarray],
    gravity: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    model: int = 9,
    block: int = 1,
) -> MultiPositionFit:
    """:func:`fit_pose_stats` on the samples of each pose (N_i×3 arrays)."""
    return fit_pose_stats(pose_stats(poses, block), gravity, start=start, model=model)


def cramer_rao(bias, scale, angles, true_accel: np.ndarray, noise_sigma: float) -> np.ndarray:
    """Cramér–Rao bound (9×9) for (b, s, α) with white Gaussian noise ``noise_sigma`` (measured
    units, per axis) on readings whose true specific forces are ``true_accel`` (N×3): the
    inverse Fisher information Σ JᵢJᵢᵀ / var(rᵢ), var(rᵢ) = σ²·‖Cᵀeᵢ‖²."""
    p = np.concatenate([bias, scale, angles])
    a = forward_matrix(scale, angles)
    x = np.asarray(true_accel) @ a.T + np.asarray(bias)
    u, jac = jacobian(p, x)
    c = np.linalg.inv(a)
    e = u / np.linalg.norm(u, axis=1, keepdims=True)
    var = noise_sigma**2 * np.sum((e @ c) ** 2, axis=1)
    fisher = (jac / var[:, None]).T @ jac
    return np.linalg.inv(fisher)


def missing_directions(up_vectors: np.ndarray, min_cos: float = 0.5) -> list[str]:
    """The sensor directions (±x, ±y, ±z) that no pose brought within acos(min_cos) (60°) of
    vertical: the poses leave them unexplored."""
    u = np.asarray(up_vectors, float)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    out = []
    for k, name in enumerate("xyz"):
        if u[:, k].max() < min_cos:
            out.append(f"+{name}")
        if (-u[:, k]).max() < min_cos:
            out.append(f"-{name}")
    return out


MIN_DOF_TEMPERATURE = 4
"""Poses beyond the parameters a fit with a bias temperature slope needs: with fewer, the
slope takes up the scatter that should widen σ."""
MAX_VIF = 100.0
"""A parameter whose variance inflation (its σ with the others fitted / with them known) exceeds
this is confounded with others: the poses do not separate it."""
MAX_SIGMA = np.array([0.2, 0.2, 0.2, 0.01, 0.01, 0.01, 0.0087, 0.0087, 0.0087])
"""Largest 1σ for a parameter to count as determined: 20 mm/s² (2 mg) of bias, 1 % of scale,
0.5° of non-orthogonality — a fit that cannot do better than that has not measured it."""
ADVICE = {
    "bias_x": "x pointing up and down", "bias_y": "y pointing up and down",
    "bias_z": "z pointing up and down", "scale_x": "x pointing up and down",
    "scale_y": "y pointing up and down", "scale_z": "z pointing up and down",
    "alpha_yz": "x and y both tilted about 45°", "alpha_zy": "x and z both tilted about 45°",
    "alpha_zx": "y and z both tilted about 45°",
}


@dataclass
class ModelCandidate:
    model: int
    fit: MultiPositionFit | None
    bic: float
    """χ² against the noise floor + k·ln(poses)."""
    identifiable: bool
    weak: list[str]
    """Parameters the poses' geometry does not separate (names of PARAMS): more poses fix it."""
    why: str
    loose: list[str] = field(default_factory=list)
    """Parameters separated but with a 1σ beyond MAX_SIGMA: the model does not fit the poses."""


@dataclass
class ModelChoice:
    model: int
    fit: MultiPositionFit
    candidates: dict[int, ModelCandidate]
    reason: str
    advice: list[str]
    """Poses that would determine the parameters left out ("add poses with …")."""


def weak_parameters(result: MultiPositionFit) -> list[str]:
    """Free parameters of a fit that its poses do not determine (variance inflation or 1σ)."""
    confounded, loose = weak_parameter_kinds(result)
    return [p for p in PARAMS if p in confounded or p in loose]


def weak_parameter_kinds(result: MultiPositionFit) -> tuple[list[str], list[str]]:
    """(the free parameters the poses' geometry does not separate — variance inflation over
    :data:`MAX_VIF`, which more or other poses fix —, those separated but whose 1σ exceeds
    :data:`MAX_SIGMA`: the fit leaves too large a residual, a model that does not describe
    the sensor rather than missing poses; session 9 T9-20)."""
    free = free_parameters(result.model)
    names = [PARAMS[i] for i in np.flatnonzero(free)]
    cov = result.cov[np.ix_(free, free)]
    if not np.all(np.isfinite(cov)):
        return names, []
    try:
        h = np.linalg.inv(cov)
    except np.linalg.LinAlgError:
        return names, []
    vif = np.diag(cov) * np.diag(h)
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    confounded = (vif > MAX_VIF) | ~np.isfinite(vif)
    loose = ~confounded & (sig > MAX_SIGMA[free])
    return ([n for n, b in zip(names, confounded, strict=True) if b],
            [n for n, b in zip(names, loose, strict=True) if b])


def advice_for(weak: list[str]) -> list[str]:
    out: list[str] = []
    for name in weak:
        text = f"add poses with {ADVICE[name]}"
        if text not in out:
            out.append(text)
    return out


def select_model(stats: PoseStats, gravity: float,
                 start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 models: tuple[int, ...] = MODELS,
                 dtemp: np.ndarray | None = None) -> ModelChoice:
    """Fit the nested models (3 ⊂ 6 ⊂ 9) and choose the one the poses support: among the
    identifiable ones (every parameter determined: variance inflation ≤ MAX_VIF, 1σ ≤ MAX_SIGMA,
    and at least one pose more than parameters), the lowest BIC, with χ² of the pose means
    against their noise floor. Raises ValueError (with the reason) when none is identifiable."""
    n = len(stats.mean)
    cands: dict[int, ModelCandidate] = {}
    extra = 0 if dtemp is None else 3
    for m in models:
        need = m + extra + (1 if dtemp is None else MIN_DOF_TEMPERATURE)
        if n < need:
            cands[m] = ModelCandidate(m, None, math.inf, False, [],
                                      f"{n} poses cannot determine {m + extra} parameters "
                                      f"(need ≥ {need})")
            continue
        try:
            f = fit_pose_stats(stats, gravity, start=start, model=m, dtemp=dtemp)
        except (np.linalg.LinAlgError, ValueError):
            cands[m] = ModelCandidate(m, None, math.inf, False, [], "the fit failed")
            continue
        weak, loose = weak_parameter_kinds(f)
        ok = not weak and not loose and np.isfinite(f.normal_condition)
        assert f.noise_floor_chi2 is not None  # fit_pose_stats always sets it
        bic = float(f.noise_floor_chi2) + (m + extra) * math.log(n)
        why = f"condition {f.normal_condition:.3g}"
        if weak:
            why += f"; not determined: {', '.join(weak)}"
        if loose:  # the poses separate them; the model leaves too large a residual (T9-20)
            why += (f"; {', '.join(loose)} {'is' if len(loose) == 1 else 'are'} determined "
                    "but loose: the model does not fit the poses (their 1σ beyond "
                    "2 mg / 1 % / 0.5°)")
        cands[m] = ModelCandidate(m, f, bic, ok, weak, why, loose)
    good = [c for c in cands.values() if c.identifiable]
    if not good:
        smallest = cands[min(models)]
        raise ValueError(smallest.why)
    best = min(good, key=lambda c: c.bic)
    larger = [c for c in cands.values() if c.model > best.model]
    missing: list[str] = []
    for c in larger:
        if not c.identifiable:
            left_out = [w for w in c.weak if w not in PARAMS[:best.model]]
            missing += left_out or list(PARAMS[best.model:c.model])
    advice = advice_for(missing)
    parts = [f"{MODEL_NAMES[best.model]} ({best.model} parameters)"]
    for c in sorted(cands.values(), key=lambda c: c.model):
        if c.model == best.model:
            continue
        if not c.identifiable and c.loose and not c.weak:
            parts.append(f"{c.model}: does not fit (BIC {c.bic - best.bic:+.1f} against it; "
                         f"{c.why})")
        elif not c.identifiable:
            parts.append(f"{c.model}: not identifiable ({c.why})")
        else:
            parts.append(f"{c.model}: BIC {c.bic - best.bic:+.1f} against it")
    reason = "; ".join(parts)
    assert best.fit is not None  # an identifiable candidate has its fit
    return ModelChoice(best.model, best.fit, cands, reason, advice)
