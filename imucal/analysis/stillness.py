"""Whether a recording is still for drift and noise: each 1 s window's variance against the
MPU-6050's datasheet noise floor. Numpy only (no numba or scipy), so that ``report -o x.csv``
decides as ``imucal drift`` does without the compiled kernels (issue 19 items 1 and 3)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from imucal import mpu6050
from imucal.algo.static_intervals import block_variance_norm

STILL_FACTOR = 25.0
"""A 1 s window whose variance exceeds this many times the datasheet noise floor
(:func:`noise_floor_variance`) is motion: 5× the datasheet's noise in σ, generous enough for a
board noisier than typical, a table's vibration, quantisation and a DLPF setting not recorded,
while the gravity a tilt of a few degrees moves, or a gyro turning at 1 deg/s, exceeds it."""


def noise_floor_variance(rate_hz: float, dlpf_cfg: int | None) -> tuple[float, float]:
    """The per-axis sample variance of a still MPU-6050 (accelerometer m²/s⁴, gyro rad²/s²)
    from the datasheet noise densities N: N²·fs for white noise sampled at fs (the Allan and
    Kalibr convention, σ = N·√fs), or N²·2·B when the DLPF's noise bandwidth B (π/2 × its −3 dB
    bandwidth; an unknown setting counts as DLPF 0, the widest) exceeds fs/2 and aliases into
    the samples — the larger of the two."""
    acc_bw, _, gyro_bw, _, _ = mpu6050.DLPF_TABLE.get(dlpf_cfg if dlpf_cfg is not None else 0,
                                                       mpu6050.DLPF_TABLE[0])
    acc_n = mpu6050.ACCEL_NOISE_DENSITY_UG * 1e-6 * mpu6050.G0
    gyro_n = math.radians(mpu6050.GYRO_NOISE_DENSITY_DPS)
    return (acc_n ** 2 * max(rate_hz, math.pi * acc_bw),
            gyro_n ** 2 * max(rate_hz, math.pi * gyro_bw))


def window_ratios(accel: Any, gyro: Any, rate_hz: float, dlpf_cfg: int | None
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """(ratio, centre index) of each 1 s window, for the accelerometer and the gyro: the
    window's variance norm over the noise floor's (:func:`noise_floor_variance`) of three
    axes. ``accel``/``gyro``: N×3 arrays, or anything that slices to one (rows ``a:b``) and
    has a length, read a block at a time."""
    w = max(11, int(round(rate_hz)) | 1)
    floors = noise_floor_variance(rate_hz, dlpf_cfg)
    out = []
    for x, floor in zip((accel, gyro), floors, strict=True):
        vn, centres = block_variance_norm(x, w)
        out.append((vn / (math.sqrt(3.0) * floor), centres))  # the norm of three axes
    return out


def still_window_fraction(accel: Any, gyro: Any, rate_hz: float, dlpf_cfg: int | None,
                          factor: float = STILL_FACTOR) -> float:
    """The fraction of 1 s windows :func:`imucal.analysis.drift.motion_warning` counts still
    (neither sensor above ``factor`` × its noise floor); 1.0 for a recording under one
    window."""
    (ra, _), (rg, _) = window_ratios(accel, gyro, rate_hz, dlpf_cfg)
    if not ra.size or not rg.size:
        return 1.0
    return float(1.0 - ((ra > factor) | (rg > factor)).mean())
