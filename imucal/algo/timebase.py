"""Sample instants from the device's counter and timestamps.

The MPU-6050 samples on its own clock; the counter numbers its samples exactly, while the
device timestamp carries the read-out latency (jitter). A straight-line fit of timestamp against
counter recovers the sample period and removes the jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Timebase:
    t: np.ndarray
    """Sample instants, s, from the first sample."""
    period_s: float
    residual_rms_s: float
    fitted: bool
    """True if t comes from the counter fit; False if the raw timestamps were used."""


def fit_timebase(counter: np.ndarray, device_time_us: np.ndarray) -> Timebase:
    """Sample instants (s) from an unwrapped int64 counter and device timestamps (µs).

    Uses the counter fit when its residuals are below a quarter period (a regular sample clock);
    otherwise the timestamps themselves."""
    c = np.asarray(counter, dtype=np.int64)
    ts = np.asarray(device_time_us, dtype=np.float64) * 1e-6
    n = c.size
    if n < 2:
        return Timebase(np.zeros(n), float("nan"), 0.0, False)
    x = (c - c[0]).astype(np.float64)
    y = ts
    y -= ts[0]  # ts is this function's own copy: in place (memory, issue 19 item 5)
    xm, ym = x.mean(), y.mean()
    dx = x - xm
    sxx = np.dot(dx, dx)
    if sxx > 0:
        dy = y - ym
        slope = float(np.dot(dx, dy) / sxx)
        del dy
    else:
        slope = float("nan")
    if not np.isfinite(slope) or slope <= 0:
        return Timebase(y, float(np.median(np.diff(y))) if n > 1 else float("nan"), 0.0, False)
    dx *= slope  # resid = y − (ym + slope·(x − xm)), without further N-sample arrays
    dx += ym
    np.subtract(y, dx, out=dx)
    dx *= dx
    rms = float(np.sqrt(np.mean(dx)))
    del dx
    if rms < 0.25 * slope:
        x *= slope
        return Timebase(x, slope, rms, True)
    return Timebase(y, slope, rms, False)


GAP_EXTRAPOLATION_S = 0.05
"""Across a gap in the samples the rotation is not measured: a filter integrates a sample's
rate over at most this much of the interval before it (or two nominal periods, when longer;
:func:`step_cap`) and takes the rest as unmeasured, so the accelerometer brings roll and
pitch back within the filter's time constant. Extrapolating one sample's rate over a whole
gap (a residual bias of 0.3 mrad/s over an hour's gap is 60°) is worse than no guess."""


def step_cap(rate_hz: float) -> float:
    """The longest interval, s, over which a sample's rate is integrated (see
    :data:`GAP_EXTRAPOLATION_S`): never shorter than two nominal sample periods, so every
    ordinary step, jitter included, is integrated whole."""
    return max(GAP_EXTRAPOLATION_S, 2.0 / rate_hz) if rate_hz > 0 else np.inf
