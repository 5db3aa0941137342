"""Multi-position accelerometer calibration (thesis §5, eq. 5.13–5.20; MPM/MMPM).

In every still pose of unknown orientation the calibrated specific force has the norm of local
gravity: ‖C·(l − b)‖ = g. The forward model (thesis eq. 5.14) is l = L·S·a + b with

    L = [[1, 0, 0], [α_yz, 1, 0], [α_zy, α_zx, 1]],   S = diag(s_x, s_y, s_z),

so C = (L·S)⁻¹ is lower-triangular: the x axis is the reference, y lies in the x–y plane. Nine
unknowns p = (b, s, α) are found by Gauss–Newton with Levenberg–Marquardt damping on the residuals
r_i = ‖C·(l_i − b)‖ − g, with an analytic Jacobian; the covariance is σ̂²·(JᵀJ)⁻¹.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PARAMS = ("bias_x", "bias_y", "bias_z", "scale_x", "scale_y", "scale_z",
          "alpha_yz", "alpha_zy", "alpha_zx")
_TRI = ((1, 0), (2, 0), (2, 1))  # positions of α_yz, α_zy, α_zx in L


def forward_matrix(scale: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """A = L(α)·S(s) of the forward model l = A·a + b."""
    lower = np.eye(3)
    for (i, j), v in zip(_TRI, angles, strict=True):
        lower[i, j] = v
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
    """Condition number of the scaled normal matrix JᵀJ."""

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


def residuals(p: np.ndarray, x: np.ndarray, gravity: float) -> np.ndarray:
    """r_i = ‖C(l_i − b)‖ − g for parameters p = (b, s, α)."""
    c = np.linalg.inv(forward_matrix(p[3:6], p[6:9]))
    return np.linalg.norm((x - p[:3]) @ c.T, axis=1) - gravity


def jacobian(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u = C(l − b) N×3, J N×9 = ∂r/∂p), analytic (module docstring)."""
    s = p[3:6]
    c = np.linalg.inv(forward_matrix(s, p[6:9]))
    u = (x - p[:3]) @ c.T
    n = np.linalg.norm(u, axis=1)
    e = u / n[:, None]  # ∂r/∂u
    jac = np.empty((len(x), 9))
    jac[:, 0:3] = -e @ c  # ∂u/∂b = −C
    jac[:, 3:6] = -e * u / s[None, :]  # ∂u/∂s_j = −e_j u_j / s_j
    for k, (i, j) in enumerate(_TRI):  # ∂u/∂α_ij = −C e_i s_j u_j
        jac[:, 6 + k] = -(e @ c[:, i]) * s[j] * u[:, j]
    return u, jac


def fit(
    samples: np.ndarray,
    gravity: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    max_iter: int = 100,
    tol: float = 1e-15,
    weights: np.ndarray | None = None,
) -> MultiPositionFit:
    """Solve ‖C(l − b)‖ = g over ``samples`` (N×3 still readings, or pose means with
    ``weights`` = samples per pose: residuals are scaled by √weight).

    ``start`` = (bias, scale, angles); default: nominal (0, 1, 0) when the readings' norms are
    within 20 % of g, else an ellipsoid fit."""
    x = np.asarray(samples, dtype=np.float64)
    sw = None if weights is None else np.sqrt(np.asarray(weights, dtype=np.float64))

    def res(p):
        r = residuals(p, x, gravity)
        return r if sw is None else r * sw

    def jac_of(p):
        _, j = jacobian(p, x)
        return j if sw is None else j * sw[:, None]

    if start is None:
        norms = np.linalg.norm(x, axis=1)
        if abs(np.median(norms) / gravity - 1) < 0.2:
            p = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], float)
        else:
            b0, m0 = ellipsoid_fit(x, gravity)
            s0, a0 = params_from_forward(np.linalg.inv(lower_factor(m0)))
            p = np.concatenate([b0, s0, a0])
    else:
        p = np.concatenate([np.asarray(v, float) for v in start])
    r = res(p)
    cost = 0.5 * r @ r
    rms_start = float(np.sqrt(np.mean(residuals(p, x, gravity) ** 2)))
    lam = 1e-3
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        jac = jac_of(p)
        h = jac.T @ jac
        grad = jac.T @ r
        improved = False
        for _ in range(30):
            step = np.linalg.solve(h + lam * np.diag(np.diag(h)), -grad)
            p_new = p + step
            if p_new[3:6].min() <= 0:
                lam *= 10
                continue
            r_new = res(p_new)
            cost_new = 0.5 * r_new @ r_new
            if cost_new <= cost:
                improved = True
                break
            lam *= 10
        if not improved:
            break
        done = cost - cost_new <= tol * max(cost, 1e-300) or np.max(np.abs(step)) < 1e-14
        p, r, cost = p_new, r_new, cost_new
        lam = max(lam / 10, 1e-12)
        if done:
            break
    jac = jac_of(p)
    h = jac.T @ jac
    dof = max(len(x) - 9, 1)
    sigma2 = (r @ r) / dof
    d = np.sqrt(np.diag(h))
    hs = h / np.outer(d, d)
    cond = float(np.linalg.cond(hs))
    try:
        cov = sigma2 * np.linalg.inv(h)
    except np.linalg.LinAlgError:
        cov = np.full((9, 9), np.nan)
    return MultiPositionFit(
        bias=p[:3].copy(), scale=p[3:6].copy(), angles=p[6:9].copy(), cov=cov,
        residual_rms=float(np.sqrt(np.mean(residuals(p, x, gravity) ** 2))),
        residual_rms_start=rms_start,
        cost=float(cost), iterations=iterations, samples=len(x), normal_condition=cond,
    )


def fit_poses(
    poses: list[np.ndarray],
    gravity: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> MultiPositionFit:
    """Fit pose means weighted by their sample counts, then state the uncertainty from all
    samples.

    Fitting means removes the bias the noise puts into a per-sample norm (E‖u + ε‖ ≈ ‖u‖ +
    σ²/g, which no number of samples averages away) while losing no information: the Jacobian
    is the same for every sample of a pose. The covariance uses the larger of the per-sample
    residual variance and the pose-mean residual variance (which also sees drift between
    poses), so it is honest when the model is not exact."""
    means = np.array([np.mean(p, axis=0) for p in poses])
    counts = np.array([len(p) for p in poses], float)
    result = fit(means, gravity, start=start, weights=counts)
    allx = np.concatenate(poses)
    p = np.concatenate([result.bias, result.scale, result.angles])
    r_all = residuals(p, allx, gravity)
    _, jac = jacobian(p, allx)
    h = jac.T @ jac
    r_means = residuals(p, means, gravity)
    var_samples = float(r_all @ r_all) / max(len(allx) - 9, 1)
    var_means = float(counts @ r_means**2) / max(len(means) - 9, 1)
    try:
        cov = max(var_samples, var_means) * np.linalg.inv(h)
    except np.linalg.LinAlgError:
        cov = np.full((9, 9), np.nan)
    result.cov = cov
    result.samples = len(allx)
    result.residual_rms = float(np.sqrt(np.mean(r_all**2)))
    return result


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
