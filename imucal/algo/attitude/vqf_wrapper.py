"""VQF (Laidig & Seel 2023) through the ``vqf`` package, 6D (no magnetometer): online (causal,
full version) and offline. Needs regular sampling: the median period is used."""

from __future__ import annotations

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.attitude.offline_vqf import offline_vqf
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


def vqf_run(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, offline: bool = False,
            bias: np.ndarray | None = None, sigma_rows: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Attitude (N×4), bias (N×3, rad/s), VQF's rest detection (N, bool: where it learnt
    the bias at rest; never, and its estimate comes from motion alone) and the bias' 1σ (rad/s:
    VQF's ``biasSigma``, one value per sample, the uncertainty in the worst direction, from an
    upper bound of its covariance's largest eigenvalue) of ``gyro − bias`` (``bias``: 3 values,
    rad/s, removed first; None: none). ``sigma_rows`` (ascending sample indices): the σ at
    those rows only; None: every sample. Online: a block of :data:`BLOCK` samples at a time;
    offline: :func:`~imucal.algo.attitude.offline_vqf.offline_vqf`, also a block at a time
    (:func:`vqf_run_reference` is the package's one call on whole arrays)."""
    try:
        from vqf import VQF
    except ImportError:  # pragma: no cover - vqf is a dependency
        raise ImucalError("the vqf method needs the vqf package: pip install vqf") from None
    ts = float(np.median(np.diff(t)))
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
