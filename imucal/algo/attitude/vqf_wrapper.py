"""VQF (Laidig & Seel 2023) through the ``vqf`` package, 6D (no magnetometer): online (causal,
full version) and offline. Needs regular sampling: the median period is used."""

from __future__ import annotations

import numpy as np

from imucal.errors import ImucalError


def vqf_attitude(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, offline: bool = False):
    """Attitude (N×4) and bias (N×3) from VQF."""
    q, bias, _ = vqf_run(gyro, accel, t, offline)
    return q, bias


def vqf_run(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, offline: bool = False,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude (N×4), bias (N×3, rad/s) and VQF's rest detection (N, bool: where it learnt
    the bias at rest; never, and its estimate comes from motion alone)."""
    try:
        from vqf import VQF, offlineVQF
    except ImportError:  # pragma: no cover - vqf is a dependency
        raise ImucalError("the vqf method needs the vqf package: pip install vqf") from None
    ts = float(np.median(np.diff(t)))
    g = np.ascontiguousarray(gyro, dtype=np.float64)
    a = np.ascontiguousarray(accel, dtype=np.float64)
    if offline:
        out = offlineVQF(g, a, None, ts)
    else:
        out = VQF(ts).updateBatch(g, a)
    return np.asarray(out["quat6D"]), np.asarray(out["bias"]), \
        np.asarray(out["restDetected"], bool)
