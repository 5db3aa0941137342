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


RATE_BLOCK_STEPS = 200
"""Steps per block in which :func:`rate_changes` takes the median sample interval."""
RATE_CHANGE_FRACTION = 0.25
"""A block's median interval this far (relative) from the whole recording's is off the rate:
beyond a jittering clock's two steps (PX4's 4.0 and 4.8 ms are 20 % apart)."""
RATE_CHANGE_HELD = 0.75
"""The share of a block's intervals within :data:`RATE_CHANGE_FRACTION` of its median when
the block holds one rate (a clock's jitter included); random dropped samples, however many,
spread the intervals over 1, 2, 3 … periods and never hold this much at one longer interval."""
RATE_CHANGE_MIN_BLOCKS = 2
"""Consecutive blocks off the rate that make a sustained change (an isolated run of dropped
samples moves one block's median at most)."""


@dataclass(frozen=True)
class RateChange:
    """A stretch sampled at another interval than the recording's median: the steps
    [start, stop) of ``np.diff(t)``, i.e. from sample ``start`` to sample ``stop`` (t[start]
    is where the change begins, t[stop] where it ends), with the recording's median interval
    and the stretch's."""

    start: int
    stop: int
    period_s: float
    """The recording's median sample interval, s."""
    stretch_period_s: float
    """The stretch's median sample interval, s."""


def rate_changes(t: np.ndarray) -> list[RateChange]:
    """Stretches of ``t`` (strictly increasing, s) where the median sample interval of
    :data:`RATE_BLOCK_STEPS`-step blocks differs from the whole recording's by more than
    :data:`RATE_CHANGE_FRACTION`, for at least :data:`RATE_CHANGE_MIN_BLOCKS` blocks in a row:
    a sample rate that changes mid-way (200 Hz, then 100 Hz), which a gap count would read as
    a dropped sample at every step of the slower part. A block counts only when
    :data:`RATE_CHANGE_HELD` of its intervals are near its median: dropped samples, at random
    or in bursts, give none (a regular pattern, every other sample lost for seconds, is a
    rate change to the reader and counts). The edges are placed to the step: the split that
    best separates intervals near one median from those near the other."""
    d = np.diff(np.asarray(t, dtype=np.float64))
    b = RATE_BLOCK_STEPS
    nb = d.size // b
    if nb < RATE_CHANGE_MIN_BLOCKS:
        return []
    period = float(np.median(d))
    if not period > 0:
        return []
    blocks = d[:nb * b].reshape(nb, b)
    off = _off_rate(blocks, np.median(blocks, axis=1), period)
    if d.size > nb * b and d.size - nb * b >= b // 2:  # the tail's partial block counts too
        tail = d[nb * b:][None, :]
        off = np.append(off, _off_rate(tail, np.median(tail, axis=1), period))
    edges = np.diff(np.concatenate([[0], off.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = []
    for a, z in zip(starts, stops, strict=True):
        if z - a < RATE_CHANGE_MIN_BLOCKS:
            continue
        lo, hi = a * b, min(z * b, d.size)
        other = float(np.median(d[lo:hi]))
        start = lo if a == 0 else _edge(d, max(0, lo - b), min(d.size, lo + b), period, other)
        stop = hi if hi >= d.size else _edge(d, max(0, hi - b), min(d.size, hi + b), other,
                                             period)
        out.append(RateChange(int(start), int(stop), period, other))
    return out


def _off_rate(blocks: np.ndarray, med: np.ndarray, period: float) -> np.ndarray:
    """Per block (row): its median interval is off ``period`` and most of its intervals are
    near that median (one other rate, not dropped samples)."""
    f = RATE_CHANGE_FRACTION
    held = (np.abs(blocks / med[:, None] - 1.0) <= f).mean(axis=1) >= RATE_CHANGE_HELD
    return (np.abs(med / period - 1.0) > f) & held


def _edge(d: np.ndarray, lo: int, hi: int, before: float, after: float) -> int:
    """The step k in [lo, hi] that best splits d[lo:hi] into intervals nearer ``before``
    (lo … k−1) and nearer ``after`` (k … hi−1), on a log scale."""
    x = np.log(d[lo:hi])
    near_after = np.abs(x - np.log(after)) < np.abs(x - np.log(before))
    score = np.concatenate([[0], np.cumsum(np.where(near_after, -1, 1))])  # before-like − after-like
    return lo + int(np.argmax(score))
