"""Signs in a low-pass filtered output that its input clipped before the filter.

The MPU-6050's DLPF is digital, after the ADC: a rotor vibration beyond the full-scale range
clips at the ADC, and the filtered output then stays inside the range (its counts never reach
±32767, which is all a count of saturated samples sees) while carrying the clipped waveform's
rectified mean. Two signs of it survive the filter (docs/conventions.md, "Saturation"):

- samples within :data:`NEAR_RANGE_FRACTION` of the full-scale range: a low-pass output comes
  near the range only when its input was there or beyond;
- the accelerometer's mean magnitude while it vibrates below the same at rest: clipping a
  vibration about the 1 g axis' mean at a symmetric range cuts more of its side away from 0,
  pulling that mean towards 0, while the vehicle's specific force in flight averages 1 g or more
  as at rest (unclipped, the vibration only adds to the magnitude).

Neither proves clipping, and a clipped vibration that shifts the mean less than
:data:`MEAN_SHIFT_G` is not seen: the flag says "may have clipped".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imucal.algo.median import median

NEAR_RANGE_FRACTION = 0.10
"""A sample within this fraction of the full-scale range counts as near it."""
WINDOW_S = 0.5
"""The accelerometer's mean and vibration are taken over windows this long."""
QUIET_G = 0.02
"""A window whose sample-to-sample RMS change (per √2) is below this is at rest, g (the
MPU-6050's noise is a few mg at any DLPF setting)."""
VIBRATING_G = 0.05
"""A window whose sample-to-sample RMS change is above this vibrates, g."""
STEADY_DEG = 3.0
"""A window whose accelerometer direction turns less than this between its halves' means, deg,
and whose sample-to-sample change is at least :data:`QUIET_G`, vibrates too: the DLPF leaves
little of a rotor's vibration sample to sample (a hovering drone's 0.02–0.04 g), while a turn of
the sensor, which shortens a window's mean vector, is excluded (finding T8-15)."""
MIN_WINDOWS = 4
"""At least this many windows of each kind (2 s) for the mean comparison."""
MEAN_SHIFT_G = 0.03
"""The mean magnitude while vibrating is this far below the rest's, g, or more: flagged (well
beyond what the unit's bias and scale errors make of a multirotor's small tilts)."""
CHUNK_ROWS = 1 << 16
"""Rows looked at a time (the temporaries stay a few MB for any recording's length)."""


@dataclass(frozen=True)
class HiddenClipping:
    """What :func:`hidden_clipping` found."""

    near_range: np.ndarray
    """Samples within :data:`NEAR_RANGE_FRACTION` of the range, per axis (ax, ay, az, gx, gy,
    gz), those at the range itself included."""
    rest_mean_g: float | None
    """Median over the windows at rest of the accelerometer's mean magnitude, g (None: fewer
    than :data:`MIN_WINDOWS` such windows, or fewer vibrating ones)."""
    vibrating_mean_g: float | None
    """The same over the vibrating windows, g."""

    @property
    def mean_shift_g(self) -> float | None:
        """Vibrating less rest mean magnitude, g (negative: the vibration pulled it down)."""
        if self.rest_mean_g is None or self.vibrating_mean_g is None:
            return None
        return self.vibrating_mean_g - self.rest_mean_g

    @property
    def mean_pulled_down(self) -> bool:
        shift = self.mean_shift_g
        return shift is not None and shift <= -MEAN_SHIFT_G

    @property
    def possible(self) -> bool:
        return bool(self.near_range.any()) or self.mean_pulled_down


def hidden_clipping(accel: np.ndarray, gyro: np.ndarray | None, rate_hz: float,
                    accel_range_g: float, gyro_range_dps: float | None,
                    g0_mps2: float) -> HiddenClipping:
    """Signs of clipping before a low-pass in ``accel`` (N×3, m/s²) and ``gyro`` (N×3, rad/s,
    or None), sampled at ``rate_hz``, for the full-scale ranges given (``g0_mps2``: the unit
    g of ``accel_range_g``)."""
    a_lim = (1.0 - NEAR_RANGE_FRACTION) * accel_range_g * g0_mps2
    g_lim = None if gyro is None or gyro_range_dps is None else \
        np.radians((1.0 - NEAR_RANGE_FRACTION) * gyro_range_dps)
    w = int(round(WINDOW_S * rate_hz)) if np.isfinite(rate_hz) else 0
    w = max(w, 2)
    near = np.zeros(6, np.int64)
    mean_mag, change, turn = [], [], []
    step = w * max(1, CHUNK_ROWS // w)  # whole windows a chunk at a time: bounded temporaries
    for i in range(0, len(accel), step):
        a = accel[i:i + step]
        for k in range(3):  # column by column: faster than one count along an axis
            near[k] += np.count_nonzero(np.abs(a[:, k]) >= a_lim)
            if g_lim is not None:
                assert gyro is not None
                near[3 + k] += np.count_nonzero(np.abs(gyro[i:i + step, k]) >= g_lim)  # NaN: no
        n = len(a) // w
        if n:
            blocks = a[: n * w].reshape(n, w, 3)
            mean_mag.append(np.linalg.norm(blocks.mean(axis=1), axis=1) / g0_mps2)
            step2 = np.diff(blocks, axis=1)
            np.square(step2, out=step2)
            ss = step2[:, :, 0] + step2[:, :, 1] + step2[:, :, 2]
            change.append(np.sqrt(ss.mean(axis=1) / 2.0) / g0_mps2)
            h = w // 2
            first, second = blocks[:, :h].mean(axis=1), blocks[:, h:].mean(axis=1)
            cos = np.einsum("ij,ij->i", first, second) / np.maximum(
                np.linalg.norm(first, axis=1) * np.linalg.norm(second, axis=1), 1e-12)
            turn.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    rest = vib = None
    if mean_mag:
        mags, changes = np.concatenate(mean_mag), np.concatenate(change)
        steady = np.concatenate(turn) < STEADY_DEG
        quiet = changes < QUIET_G
        shaking = (changes > VIBRATING_G) | (~quiet & steady)
        if quiet.sum() >= MIN_WINDOWS and shaking.sum() >= MIN_WINDOWS:
            rest = float(median(mags[quiet]))
            vib = float(median(mags[shaking]))
    return HiddenClipping(near, rest, vib)
