"""VQF (Laidig & Seel 2023) through the ``vqf`` package, 6D (no magnetometer): online (causal,
full version) and offline. Needs regular sampling: the median period is used."""

from __future__ import annotations

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.attitude.offline_vqf import offline_vqf
from imucal.algo.timebase import step_cap
from imucal.errors import ImucalError

BLOCK = quat.BLOCK
"""Samples per ``VQF.updateBatch`` call of the online filter: its state persists from call to
call, so block after block is the one whole-recording call to the bit, without its full-length
outputs the caller does not use (the bias σ at rows not asked for: 8 B per sample) nor the gyro
less the bias removed first (24 B per sample; issue 19 item 5)."""


def vqf_attitude(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, offline: bool = False,
                 bias: np.ndarray | None = None):
    """Attitude (N×4) and bias (N×3) from VQF (:func:`vqf_run`)."""
    q, b, _, _ = vqf_run(gyro, accel, t, offline, bias)
    return q, b


def hole_rows(t: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The holes in regular samples of period ``ts``: for each interval that spans two
    periods or more (round(dt/ts) ≥ 2: a dropped sample, not a jittering clock), the rows
    that follow it and how many periods VQF is to step over it — all of them up to
    :func:`~imucal.algo.timebase.step_cap`, no more beyond (:func:`capped_periods`); None
    without one. VQF steps by one fixed period whatever the time stamps say, so a hole of
    ten samples (35 ms on BROAD's 285.7 Hz) was integrated as one period: nine periods of
    rotation lost, offline VQF 0.645° → 1.342° on BROAD trial 06 (session 6, T6-16)."""
    if len(t) < 2 or not ts > 0:
        return None
    periods = np.rint(np.diff(t) / ts)
    k = np.flatnonzero(periods >= 2)
    return None if not len(k) else (k + 1, capped_periods(periods[k], ts))


def capped_periods(periods: np.ndarray, ts: float) -> np.ndarray:
    """``periods`` (the sample periods of ``ts`` s each hole spans), each at most those of
    :func:`~imucal.algo.timebase.step_cap`: across a longer gap VQF integrates that much, as
    the other filters integrate a sample's rate over at most the step cap. Filled whole, a
    gap of a recording stepped over (a multirotor's, where the accelerometer does not show
    the tilt) was a straight line of rate and specific force VQF integrated as if measured
    (session 7, T7-9: BROAD trial 15 with a 1 s hole, offline VQF 0.48° → 2.24°, 14° in the
    5 s before it), and its rows took memory in proportion to the gap (a pause of 10⁶ s in a
    60 s drone recording: 2·10⁸ rows)."""
    cap = max(2, int(round(step_cap(1.0 / ts) / ts)))
    return np.minimum(np.asarray(periods), cap).astype(np.int64)


def fill_holes(x: np.ndarray, rows: np.ndarray, periods: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """``x`` (N×3) with each hole (:func:`hole_rows`) filled by ``periods − 1`` rows
    interpolated linearly between its neighbours (a rate integrated over them is the
    trapezoid over the hole), and where the original rows are in the result."""
    extra = np.zeros(len(x), np.int64)
    extra[rows] = periods - 1
    where = np.arange(len(x)) + np.cumsum(extra)
    out = np.empty((int(where[-1]) + 1, x.shape[1]))
    out[where] = x
    for k, m in zip(rows.tolist(), periods.tolist(), strict=True):
        f = (np.arange(1, m) / m)[:, None]
        out[where[k - 1] + 1:where[k]] = x[k - 1] + f * (x[k] - x[k - 1])
    return out, where


VQF_TAU_ACC_S = 3.0
"""VQF's accelerometer low-pass time constant (its default ``tauAcc``), s: over this much of a
piece after a gap the accelerometer is averaged to start the online filter aligned
(:func:`vqf_run` ``acc0``)."""
VQF_BIAS_SIGMA_MOTION_DPS = 0.1
VQF_BIAS_FORGETTING_S = 100.0
"""VQF's defaults ``biasSigmaMotion`` (deg/s) and ``biasForgettingTime`` (s): the random walk its
bias estimate allows for, by which its σ grows over a gap."""


def vqf_run(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, offline: bool = False,
            bias: np.ndarray | None = None, sigma_rows: np.ndarray | None = None,
            acc0: np.ndarray | None = None, bias_sigma_rad_s: float | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Attitude (N×4), bias (N×3, rad/s), VQF's rest detection (N, bool: where it learnt
    the bias at rest; never, and its estimate comes from motion alone) and the bias' 1σ (rad/s:
    VQF's ``biasSigma``, one value per sample, the uncertainty in the worst direction, from an
    upper bound of its covariance's largest eigenvalue) of ``gyro − bias`` (``bias``: 3 values,
    rad/s, removed first; None: none). ``sigma_rows`` (ascending sample indices): the σ at
    those rows only; None: every sample. Online: a block of :data:`BLOCK` samples at a time;
    offline: :func:`~imucal.algo.attitude.offline_vqf.offline_vqf`, also a block at a time
    (:func:`vqf_run_reference` is the package's one call on whole arrays). Holes are filled
    first (:func:`fill_holes`), over at most the step cap (:func:`hole_rows`).

    Online only, for a piece after a gap (analysis/fuse.py ``_vqf_pieces``): ``acc0`` (the
    specific force at the first sample, sensor frame; :func:`~imucal.algo.attitude.tilt.
    start_in_motion`) starts the filter aligned to it, its inclination making ``acc0``
    vertical and its accelerometer low-pass settled there, instead of averaging its first
    samples from a level start; ``bias_sigma_rad_s`` is its bias estimate's starting 1σ
    (VQF's ``biasSigmaInit``, 0.5 deg/s, without)."""
    try:
        from vqf import VQF
    except ImportError:  # pragma: no cover - vqf is a dependency
        raise ImucalError("the vqf method needs the vqf package: pip install vqf") from None
    ts = float(np.median(np.diff(t)))
    holes = hole_rows(t, ts)
    if holes is not None:  # VQF on the holes filled, its results at the samples' rows
        g2, where = fill_holes(np.asarray(gyro, float), *holes)
        a2, _ = fill_holes(np.asarray(accel, float), *holes)
        t2 = t[0] + ts * np.arange(len(g2))
        rows2 = None if sigma_rows is None else where[np.asarray(sigma_rows)]
        q, bq, rest, sigma = vqf_run(g2, a2, t2, offline, bias, rows2, acc0, bias_sigma_rad_s)
        del g2, a2
        return q[where], bq[where], rest[where], sigma if rows2 is not None else sigma[where]
    b = None if bias is None else np.asarray(bias, np.float64)
    if offline:  # offlineVQF's result to the bit, a block at a time (its own: ≈ 170 B/sample)
        return offline_vqf(gyro, accel, ts, b, sigma_rows)
    n = len(gyro)
    q = np.empty((n, 4))
    bq = np.empty((n, 3))
    rest = np.empty(n, bool)
    rows = np.arange(n) if sigma_rows is None else np.asarray(sigma_rows)
    sigma = np.empty(len(rows))
    f = VQF(ts)
    if acc0 is not None:
        _start_aligned(f, np.asarray(acc0, np.float64))
    if bias_sigma_rad_s is not None:
        f.setBiasEstimate(np.zeros(3), float(bias_sigma_rad_s))
    for s in range(0, n, BLOCK):
        g = np.ascontiguousarray(gyro[s:s + BLOCK] if b is None else gyro[s:s + BLOCK] - b,
                                 dtype=np.float64)
        r = f.updateBatch(g, np.ascontiguousarray(accel[s:s + BLOCK], dtype=np.float64))
        q[s:s + BLOCK] = r["quat6D"]
        bq[s:s + BLOCK] = r["bias"]
        rest[s:s + BLOCK] = r["restDetected"]
        i, j = np.searchsorted(rows, [s, s + BLOCK])
        sigma[i:j] = r["biasSigma"][rows[i:j] - s]
    return q, bq, rest, sigma


def _start_aligned(f, acc0: np.ndarray) -> None:
    """VQF ``f``, not yet run, started at the tilt that makes ``acc0`` vertical, its
    accelerometer low-pass (in its inertial frame, the first sample's) settled at ``acc0``."""
    from vqf import VQF

    from imucal.algo.attitude.tilt import tilt_quaternion

    state, c = f.state, f.coeffs
    b, a = np.asarray(c["accLpB"], np.float64), np.asarray(c["accLpA"], np.float64)
    state["accQuat"] = np.asarray(tilt_quaternion(acc0), np.float64)
    state["accLpState"] = np.concatenate([VQF.filterInitialState(float(x), b, a) for x in acc0])
    state["lastAccLp"] = acc0
    f.state = state


def vqf_run_reference(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray,
                      offline: bool = False, bias: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`vqf_run` by one ``updateBatch`` (or ``offlineVQF``) call on whole arrays."""
    from vqf import VQF, offlineVQF

    ts = float(np.median(np.diff(t)))
    g = np.ascontiguousarray(gyro if bias is None else gyro - np.asarray(bias, float),
                             dtype=np.float64)
    a = np.ascontiguousarray(accel, dtype=np.float64)
    out = offlineVQF(g, a, None, ts) if offline else VQF(ts).updateBatch(g, a)
    return np.asarray(out["quat6D"]), np.asarray(out["bias"]), \
        np.asarray(out["restDetected"], bool), np.asarray(out["biasSigma"])
