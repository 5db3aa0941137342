"""imu_tk's multi-position procedure (Tedaldi, Pretto, Menegatti, ICRA 2014), reproduced with
imucal's pieces, to compare with its published settings: threshold from the initial still
period, multipliers 2…10 kept by the lowest *summed* cost, the first N samples of each interval,
its upper-triangular T·K accelerometer frame, and the gyro from the rotations between poses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imucal.algo import multi_position as mp
from imucal.algo import static_intervals as si
from imucal.algo.gyro_calibration import GyroRotationFit, fit_gyro_rotations


@dataclass
class ImuTkResult:
    multiplier: int
    intervals: list[si.Interval]
    fit: mp.MultiPositionFit
    upper: np.ndarray
    """imu_tk's T·K (upper-triangular) with UᵀU = CᵀC; 1/diag = its inverse scales."""
    gyro_bias: np.ndarray
    gyro: GyroRotationFit | None


def imu_tk(t, acc, gyr=None, gravity=9.81744, n_init=5000, window=101,
           multipliers=range(2, 11), n_samples=100, gyro_scale0=1.0 / 6258.0) -> ImuTkResult:
    vn = si.variance_norm(acc, window)
    base = si.initial_variance_norm(acc, n_init)
    best = None
    for k in multipliers:
        valid = [iv for iv in si.detect(vn, k * base, window) if iv.end - iv.start >= n_samples]
        if len(valid) < 12:
            continue
        fit = mp.fit(np.concatenate([acc[iv.start:iv.start + n_samples] for iv in valid]),
                     gravity)
        if best is None or fit.cost < best[1].cost:
            best = (k, fit, valid)
    if best is None:
        raise ValueError("imu_tk: fewer than 12 still intervals at every threshold multiplier")
    k, fit, valid = best
    u = mp.upper_factor(fit.matrix.T @ fit.matrix)
    gb = np.zeros(3)
    gf = None
    if gyr is not None:
        gb = gyr[: n_init + 1].mean(axis=0)
        cal = (acc - fit.bias) @ u.T
        ups = np.array([cal[iv.start:iv.end + 1].mean(0) for iv in valid])
        ups /= np.linalg.norm(ups, axis=1, keepdims=True)
        trans = [(int(np.searchsorted(t, t[a.end])), int(np.searchsorted(t, t[b.start])) - 1)
                 for a, b in zip(valid[:-1], valid[1:], strict=True)]
        gf = fit_gyro_rotations(gyr * gyro_scale0, t, gb * gyro_scale0, trans, ups[:-1],
                                ups[1:])
        gf.matrix = gf.matrix * gyro_scale0
    return ImuTkResult(k, valid, fit, u, gb, gf)
