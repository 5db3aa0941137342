"""Gyro bias over a whole recording, offline: the mean gyro reading of every rest period
(gyro and accelerometer steady within thresholds over a centred window), linearly interpolated
in time between rests and held before the first and after the last."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit
from imucal.algo.median import median


@njit(cache=True, nogil=True)
def _window(k, n, h, w):
    """The centred window [a, b) of sample k; near the ends the w samples at the end."""
    a = max(0, k - h)
    b = min(n, k - h + w)
    if b - a < w:
        a, b = (0, min(w, n)) if k - h < 0 else (max(0, n - w), n)
    return a, b


def _steady_plain(x, w, thr, out):
    """:func:`_steady` vectorised (what runs under :func:`imucal._numba.plain_below`): the
    booleans of :func:`steady_samples_numpy`, the same as the kernel's."""
    xa = np.asarray(x, float)
    out[:] = _steady_columns(lambda j: xa[:, j], len(xa), w, thr)


@njit(cache=True, nogil=True, plain=_steady_plain)
def _steady(x, w, thr, out):
    """out[k]: the squared distance of x's row k from its window's mean is below thr². The
    window sums are differences of the prefix sums c[i] = x[0] + … + x[i−1], each formed by
    adding the rows in order as a prefix-sum array would (so the same bits), but by two
    running accumulators at the window's ends instead of an (n + 1) × 3 array (a and b only
    grow with k; issue 19 item 5)."""
    n = x.shape[0]
    h = w // 2
    ca = np.zeros(3)  # c[ia]
    cb = np.zeros(3)  # c[ib]
    ia = 0
    ib = 0
    for k in range(n):
        a, b = _window(k, n, h, w)
        while ia < a:
            for j in range(3):
                ca[j] = ca[j] + x[ia, j]
            ia += 1
        while ib < b:
            for j in range(3):
                cb[j] = cb[j] + x[ib, j]
            ib += 1
        m = b - a
        d = 0.0
        for j in range(3):
            d += (x[k, j] - (cb[j] - ca[j]) / m) ** 2
        out[k] = d < thr * thr


def _all_steady_plain(steady, w, out):
    """:func:`_all_steady` vectorised (under :func:`imucal._numba.plain_below`): the booleans of
    :func:`rest_from_steady_numpy`, the same as the kernel's."""
    out[:] = _all_steady_counts(steady, w)


@njit(cache=True, nogil=True, plain=_all_steady_plain)
def _all_steady(steady, w, out):
    """out[k]: every sample of k's window is steady (counts by two running ends, as
    :func:`_steady`)."""
    n = steady.shape[0]
    h = w // 2
    na = 0  # steady samples before ia
    nb = 0
    ia = 0
    ib = 0
    for k in range(n):
        a, b = _window(k, n, h, w)
        while ia < a:
            na += steady[ia]
            ia += 1
        while ib < b:
            nb += steady[ib]
            ib += 1
        out[k] = nb - na == b - a


def steady_samples(x: np.ndarray, rate_hz: float, window_s: float, threshold: float
                   ) -> np.ndarray:
    """True where a row of ``x`` (N×3) is within ``threshold`` (its norm) of its centred
    window's mean (the window as :func:`rest_mask`'s); 1 byte per sample."""
    w = max(3, int(round(window_s * rate_hz)))
    out = np.zeros(len(x), np.bool_)
    _steady(np.ascontiguousarray(x, float), w, float(threshold), out)
    return out


def rest_from_steady(steady: np.ndarray, rate_hz: float, window_s: float) -> np.ndarray:
    """True where every sample of the centred window is steady (:func:`steady_samples` of the
    gyro and of the accelerometer, and-ed)."""
    w = max(3, int(round(window_s * rate_hz)))
    out = np.zeros(len(steady), np.bool_)
    _all_steady(np.ascontiguousarray(steady, np.bool_), w, out)
    return out


BLOCK_ROWS = 1 << 16
"""Rows per block of the vectorised twins below (their temporaries a few MB, not N-sized)."""


def _windows(k0: int, k1: int, n: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi) of :func:`_window` for the samples k0 … k1 − 1, vectorised."""
    lo = np.clip(np.arange(k0, k1) - w // 2, 0, max(n - w, 0))
    return lo, np.minimum(lo + w, n)


def running_mean_nearest(x: np.ndarray, w: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter1d(x, w, axis=0, mode="nearest")`` of an N×3 array to the
    bit, in numpy: scipy keeps a running sum (the first window's added in order, then each
    next the last plus entering − leaving) and divides it by w, and that running sum is a
    cumulative sum of those steps, which ``np.cumsum`` adds in the same order; a block at a
    time, the sum carried (tests/test_attitude.py holds it to scipy's)."""
    x = np.asarray(x, float)
    n = len(x)
    out = np.empty((n, x.shape[1]))
    if n == 0:
        return out
    w = max(1, int(w))
    left = w // 2  # the samples of the extended line before x[0] (x[0] repeated), as scipy's

    def ext(i0: int, i1: int) -> np.ndarray:  # the extended line's rows i0 … i1 − 1
        return x[np.clip(np.arange(i0, i1) - left, 0, n - 1)]

    total = np.add.accumulate(ext(0, w), axis=0)[-1]
    out[0] = total / w
    for k0 in range(1, n, BLOCK_ROWS):
        k1 = min(n, k0 + BLOCK_ROWS)
        steps = np.empty((k1 - k0 + 1, x.shape[1]))
        steps[0] = total
        np.subtract(ext(k0 - 1 + w, k1 - 1 + w), ext(k0 - 1, k1 - 1), out=steps[1:])
        np.cumsum(steps, axis=0, out=steps)
        total = steps[-1].copy()
        np.divide(steps[1:], w, out=out[k0:k1])
    return out


def steady_samples_numpy(x: np.ndarray | Callable[[int], np.ndarray], rate_hz: float,
                         window_s: float, threshold: float, smooth_w: int = 0) -> np.ndarray:
    """:func:`steady_samples` vectorised (no numba): the same prefix sums (``np.cumsum`` adds
    in order as the kernel's running accumulators), the same squared distances summed over
    the axes in order, so the same booleans (tests/test_attitude.py). ``smooth_w``: of each
    column first averaged over that many samples (:func:`running_mean_nearest`), = this of the
    averaged array. One column (averaged), its prefix sums and the squared distances at a
    time: 24 bytes per sample besides the result. ``x`` may be a function of the axis (0-2)
    giving its column (N float64): a session's counts converted one column at a time."""
    w = max(3, int(round(window_s * rate_hz)))
    if callable(x):
        column = x
    else:
        xa = np.asarray(x, float)
        column = lambda j: xa[:, j]  # noqa: E731
    n = len(column(0))
    if smooth_w:
        def smoothed(j: int) -> np.ndarray:
            return running_mean_nearest(column(j)[:, None], smooth_w)[:, 0]
        return _steady_columns(smoothed, n, w, threshold)
    return _steady_columns(column, n, w, threshold)


def _steady_columns(column: Callable[[int], np.ndarray], n: int, w: int, threshold: float
                    ) -> np.ndarray:
    """:func:`_steady`'s booleans of the columns ``column(0 … 2)`` (``n`` float64 each) at
    the window of ``w`` samples, vectorised."""
    d = np.zeros(n)
    c = np.zeros(n + 1)
    for j in range(3):
        col = column(j)
        np.cumsum(col, out=c[1:])
        for k0 in range(0, n, BLOCK_ROWS):
            k1 = min(n, k0 + BLOCK_ROWS)
            lo, hi = _windows(k0, k1, n, w)
            e = col[k0:k1] - (c[hi] - c[lo]) / (hi - lo)
            d[k0:k1] += e * e
        del col
    del c
    return d < float(threshold) * float(threshold)


def rest_from_steady_numpy(steady: np.ndarray, rate_hz: float, window_s: float) -> np.ndarray:
    """:func:`rest_from_steady` vectorised (no numba): counts of steady samples by prefix
    sums (exact integers)."""
    return _all_steady_counts(steady, max(3, int(round(window_s * rate_hz))))


def _all_steady_counts(steady: np.ndarray, w: int) -> np.ndarray:
    """:func:`_all_steady`'s booleans at the window of ``w`` samples, vectorised."""
    n = len(steady)
    c = np.zeros(n + 1, np.int64 if n >= 2**31 - 1 else np.int32)
    np.cumsum(steady, out=c[1:])
    out = np.empty(n, np.bool_)
    for k0 in range(0, n, BLOCK_ROWS):
        k1 = min(n, k0 + BLOCK_ROWS)
        lo, hi = _windows(k0, k1, n, w)
        out[k0:k1] = c[hi] - c[lo] == hi - lo
    return out


def rest_mask(gyro: np.ndarray, accel: np.ndarray, rate_hz: float, window_s: float = 1.5,
              gyro_dps: float = 2.0, acc: float = 0.5) -> np.ndarray:
    """True where the sensor is still: within a centred window, no gyro sample deviates from
    the window mean by more than ``gyro_dps`` and no accelerometer sample by more than ``acc``
    (compiled; ``rest_mask_reference`` is the plain version). Memory: two bytes per sample
    besides the result."""
    steady = steady_samples(gyro, rate_hz, window_s, math.radians(gyro_dps))
    steady &= steady_samples(accel, rate_hz, window_s, float(acc))
    return rest_from_steady(steady, rate_hz, window_s)


def rest_mask_reference(gyro: np.ndarray, accel: np.ndarray, rate_hz: float,
                        window_s: float = 1.5, gyro_dps: float = 2.0,
                        acc: float = 0.5) -> np.ndarray:
    """The plain version of :func:`rest_mask` (scipy's uniform filter, edge windows held)."""
    w = max(3, int(round(window_s * rate_hz)))
    n = len(gyro)
    out = np.zeros(n, bool)
    h = w // 2
    lo = np.clip(np.arange(n) - h, 0, max(n - w, 0))
    hi = np.minimum(lo + w, n)
    cg = np.vstack([np.zeros(3), np.cumsum(gyro, axis=0)])
    ca = np.vstack([np.zeros(3), np.cumsum(accel, axis=0)])
    m = (hi - lo)[:, None]
    dev_g = np.linalg.norm(gyro - (cg[hi] - cg[lo]) / m, axis=1) < math.radians(gyro_dps)
    dev_a = np.linalg.norm(accel - (ca[hi] - ca[lo]) / m, axis=1) < acc
    ok = np.concatenate([[0], np.cumsum(dev_g & dev_a)])
    out[:] = ok[hi] - ok[lo] >= hi - lo
    return out


def bias_trajectory(t: np.ndarray, gyro: np.ndarray, rest: np.ndarray,
                    fallback: np.ndarray | None = None, min_samples: int = 50) -> np.ndarray:
    """N×3 bias: rest-period means interpolated over time (``fallback`` where no rest)."""
    d = np.diff(np.concatenate([[0], rest.astype(int), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    tc, bs = [], []
    for a, b in zip(starts, ends, strict=True):
        if b - a >= min_samples:
            tc.append(t[a:b].mean())
            bs.append(gyro[a:b].mean(axis=0))
    if not tc:
        base = np.zeros(3) if fallback is None else np.asarray(fallback, float)
        return np.tile(base, (len(t), 1))
    tca, bsa = np.array(tc), np.array(bs)
    return np.stack([np.interp(t, tca, bsa[:, c]) for c in range(3)], axis=1)


STEADY_BLOCK = 1 << 16
"""Rows :func:`_steady_over` compares with the mean at a time: a rest of an hour's static
recording (:func:`first_rest` ``strict`` over all of it, the gyro-range check) took 32 B per
sample of temporaries at once, which put fuse over issue 19 item 5's 3× the decoded arrays;
the same numbers, row by row."""


def _steady_over(x: np.ndarray, thr: float) -> bool:
    """Every row of ``x`` within ``thr`` (its norm) of the rows' mean."""
    mean, limit = x.mean(axis=0), thr * thr
    for s in range(0, len(x), STEADY_BLOCK):
        d = x[s:s + STEADY_BLOCK] - mean
        if not np.einsum("ij,ij->i", d, d).max(initial=0.0) < limit:
            return False
    return True


ONE_RATE_DPS = 0.03
"""The most the gyro's mean may move across a rest of a few seconds (deg/s, from one third of
it to another) beyond what its own noise explains, plus :data:`BIAS_SLOPE_DPS_PER_S` per
second of it: a bias holds one value over seconds, a turn's rate does not."""

BIAS_SLOPE_DPS_PER_S = 0.002
"""How fast a still gyro's bias may move, deg/s per second: a warming MPU-6050 moves by up to
≈ 0.16 deg/s/°C (the datasheet's bound the quaternion filter's prior takes, README) at up to
≈ 0.005 °C/s (self-heating after power-up, 1.5 °C over a 300 s time constant), 0.0008 deg/s
per s; the random walk far less. A sensor warming faster is not one rest: imucal's own
``simulate warm-up`` heats at 0.04 °C/s in its first minute (0.16 °C/s over 600 s), its bias
moving 0.006–0.019 deg/s per s, and its first rest is the first 3–10 s, not the 60 s
:func:`rest_mask` passes. Kept so on purpose: that short rest is the nearer to the bias at the
start (the simulator's over the first second: 0.05–0.28 deg/s off on the worst axis against
0.34 for the 60 s mean on the default warm-up, 0.21 against 0.72 at 600 s; tester2-5 R3), and
an allowance of 0.02 deg/s per s would let 1.2 deg/s of rate change across a minute pass."""


CORRELATION_S = 0.1
"""How long a still gyro's noise stays correlated, s: the DLPF's impulse response (DLPF_CFG 6,
5 Hz, ≈ 0.05–0.1 s) and vibration aliased to a few Hz; as :func:`alignment_sigma` allows."""


def holds_one_rate(gyro: np.ndarray, m: int, rate_hz: float | None = None,
                   floor_dps: float = ONE_RATE_DPS) -> bool:
    """Whether the rate of ``gyro`` (a stretch of at least ``m`` samples, ``m`` those of the
    shortest rest; ``rate_hz`` None: ``m`` a second) holds one value: the means of its three
    thirds agree within max(``floor_dps`` + :data:`BIAS_SLOPE_DPS_PER_S` × its length, 5
    standard errors of their difference) on every axis. The noise is that of the means of
    blocks of m/20 samples, measured by their second differences :data:`CORRELATION_S` apart
    (their median square, which neither a linear trend through the stretch nor a turn's last
    steps inflate), a third's mean counted as one independent block per that lag, so a
    drone's vibration on the ground and a 5 Hz DLPF's slow noise widen the tolerance and a slow
    turn's ramp does not (successive differences of 50 ms blocks were correlated noise's
    half. 1 s still windows inside real rests refused, before → now: simulated static sessions
    at DLPF 3–6 18 → 1 of 928, grounded drones idling 6 → 0 of 494, flights at DLPF 6 7 → 4 of
    47, simulated drones/flights/hand-held at DLPF 3 3 → 1 of 713; tester2-5 R2).
    :func:`rest_mask`'s per-sample test and :func:`steady_part`'s ±2 deg/s about the mean pass
    a yaw rate ramping by 2.7 deg/s per second over the second (8 deg/s falling to 0 over
    3 s: its mean, 4.3 deg/s off, was taken for the bias). Measured (with successive
    differences, DLPF 3): none of 2,164 still windows of 1, 2 and 5 s refused (the sample
    static session, a PX4 log on the ground, BROAD's rests, simulated drones at 3 g before and
    after arming); a turn's tail of that ramp is let into a 1 s rest for at most 0.1 s
    (0.013 deg/s of mean). A 1 s window of slow noise is a short sample of it, so
    :func:`still_start` also takes a first rest that starts at 0."""
    block = max(1, m // 20)
    k = len(gyro) // block
    if k < 6:
        return True
    bm = gyro[:k * block].reshape(k, block, -1).mean(axis=1)
    # blocks within CORRELATION_S of each other are not independent (a 5 Hz DLPF, vibration
    # aliased low): their noise from second differences at a lag of `lag` blocks, whose median
    # square (a χ²₁ median is 0.455 of its mean; 6σ² for independent blocks) a linear trend
    # does not reach and the few steep steps of a turn's tail do not inflate; and a third's
    # mean counted as shortest / lag independent blocks
    lag = min(max(1, math.ceil(CORRELATION_S * (rate_hz if rate_hz else float(m)) / block)),
              (k - 1) // 2)
    d2 = bm[2 * lag:] - 2.0 * bm[lag:k - lag] + bm[:k - 2 * lag]
    sigma2 = median(np.square(d2), axis=0) / (6.0 * 0.4549)
    edges = [0, k // 3, 2 * k // 3, k]
    thirds = np.array([bm[edges[i]:edges[i + 1]].mean(axis=0) for i in range(3)])
    shortest = min(edges[i + 1] - edges[i] for i in range(3)) / lag
    seconds = len(gyro) / (rate_hz if rate_hz else float(m))
    tol = np.maximum(math.radians(floor_dps + BIAS_SLOPE_DPS_PER_S * seconds),
                     5.0 * np.sqrt(2.0 * sigma2 / shortest))
    return bool(np.all(thirds.max(axis=0) - thirds.min(axis=0) <= tol))


def steady_part(gyro: np.ndarray, accel: np.ndarray, a: int, b: int, m: int,
                gyro_dps: float = 2.0, acc: float = 0.5, rate_hz: float | None = None
                ) -> tuple[int, int] | None:
    """The first stretch of at least ``m`` samples within [a, b) whose every gyro and
    accelerometer sample is within ``gyro_dps`` / ``acc`` of the stretch's own mean and whose
    rate holds one value (:func:`holds_one_rate`), extended a quarter of ``m`` at a time (an
    eighth of its length once that is more) while it stays so, or None.

    :func:`rest_mask` compares each sample with its own centred window's mean, which a rate
    changing linearly passes whatever its slope: a slow turn whose yaw rate ramps by 6 deg/s
    per second over 1.5 s (the shipped flight at t = 17 s, up to 5 deg/s) was a "rest", its
    mean rate taken for bias (z 0.86 deg/s off, session 4 T8). A bias is the rate of a stretch
    that holds one value, so the stretch is checked against its own mean, and its thirds
    against each other (a gentler ramp stays within ±2 deg/s of the mean over a second)."""
    thr_g = math.radians(gyro_dps)

    def ok(i: int, j: int) -> bool:
        return _steady_over(gyro[i:j], thr_g) and _steady_over(accel[i:j], acc) and \
            holds_one_rate(gyro[i:j], m, rate_hz)

    if b - a >= m and ok(a, b):
        return a, b
    step = max(1, m // 4)
    for i in range(a, b - m + 1, step):
        if ok(i, i + m):
            j = i + m
            while j < b:  # grow it while it holds, by an eighth of itself (at least a step)
                longer = min(b, j + max(step, (j - i) // 8))
                if not ok(i, longer):
                    break
                j = longer
            return i, j
    return None


def search_rows(n: int, rate_hz: float, search_s: float = 60.0) -> int:
    """How many of ``n`` samples :func:`first_rest` looks at for a search of ``search_s``
    (:func:`initial_bias`'s default): the rows a caller converting a block at a time gives it
    (``report -o x.csv``, imucal/analysis/report_table.py)."""
    return n if math.isinf(search_s) else min(n, max(3, int(round(search_s * rate_hz))))


def first_rest(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
               min_s: float = 1.0, search_s: float = 60.0, strict: bool = False,
               ) -> tuple[int, int] | None:
    """The samples [a, b) of the first rest period (:func:`rest_mask`) of at least ``min_s``
    within the first ``search_s``, or None when there is none. ``strict``: its samples also
    steady about the period's own mean (:func:`steady_part`: the first such stretch of a
    candidate), which a rate ramping through the period is not."""
    if not len(t) or not rate_hz > 0:
        return None
    n = search_rows(len(t), rate_hz, search_s)
    rest = rest_mask(gyro[:n], accel[:n], rate_hz)
    z = np.zeros(1, np.int8)  # int8 throughout: [0] would make it 16 B per sample of int64
    d = np.diff(np.concatenate([z, rest.astype(np.int8), z]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    m = max(2, int(math.ceil(min_s * rate_hz)) + 1)  # t[b - 1] − t[a] ≥ min_s at a regular rate
    for a, b in zip(starts, ends, strict=True):
        if t[b - 1] - t[a] < min_s:
            continue
        if not strict:
            return int(a), int(b)
        part = steady_part(gyro, accel, int(a), int(b), m, rate_hz=rate_hz)
        if part is not None and t[part[1] - 1] - t[part[0]] >= min_s * (1 - 1e-9):
            return part
    return None


def initial_bias(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                 min_s: float = 1.0, search_s: float = 60.0) -> np.ndarray | None:
    """The mean gyro reading of the first rest of at least ``min_s`` within the first
    ``search_s`` (the thesis' pre-flight bias calibration), or None when there is none. A rest
    is a stretch holding one rate (:func:`first_rest` ``strict``, the one the quaternion
    filter and the smoother start from): :func:`rest_mask` alone passes a rate ramping
    linearly through its window, so a slow turn into or out of the still start was averaged
    into the bias."""
    found = first_rest(gyro, accel, t, rate_hz, min_s, search_s, strict=True)
    if found is None:
        return None
    return gyro[found[0]:found[1]].mean(axis=0)


def alignment_sigma(gyro: np.ndarray, rate_hz: float) -> np.ndarray:
    """1σ (rad/s) of a still period's mean gyro as a bias: the white noise averaged over the
    period with the samples' correlation (a 0.1 s correlation time allowed for the DLPF and
    aliased vibration), and a floor of 0.01 deg/s for the bias that is not white."""
    n_eff = max(1.0, len(gyro) / max(1.0, 0.1 * rate_hz))
    return np.sqrt(gyro.var(axis=0) / n_eff + math.radians(0.01) ** 2)


@dataclass(frozen=True)
class StillStart:
    """:func:`still_start`'s initial alignment, as a real-time INS does it: the starting bias
    and its 1σ, and the first rows they are the mean of."""

    bias_rad_s: np.ndarray
    """The mean gyro reading of the first :attr:`rows` (3, rad/s)."""
    sigma_rad_s: np.ndarray
    """Its 1σ as a bias (3, rad/s; :func:`alignment_sigma`)."""
    rows: int
    """How many first rows were averaged: :attr:`window_rows`, or the first rest's when the
    window alone did not pass but that rest starts at 0 and covers it."""
    window_rows: int
    """The rows of the first ``seconds`` (:func:`still_window_rows`); ``rows`` equals it when
    those alone were still."""


def still_window_rows(rate_hz: float, seconds: float = 1.0) -> int:
    """The rows of the first ``seconds`` that :func:`still_start` tests (at least 2)."""
    return max(2, int(round(seconds * rate_hz)))


def still_start_reads(n: int, rate_hz: float, seconds: float = 1.0) -> int:
    """How many first rows of an ``n``-row recording :func:`still_start` reads (its window
    and one more, for its length test, and the first rest's search, :func:`search_rows`, and
    one more): given only those, it finds what it finds in all ``n``."""
    return min(n, max(still_window_rows(rate_hz, seconds) + 1, search_rows(n, rate_hz) + 1))


def still_start(gyro: np.ndarray, accel: np.ndarray, rate_hz: float,
                seconds: float = 1.0) -> StillStart | None:
    """Initial alignment, as a real-time INS does it: when the recording starts still, the
    mean gyro reading of its first rows and its 1σ as the starting bias; else None. Still
    are the first ``seconds`` when they are a rest as :func:`first_rest` ``strict`` has it
    (:func:`rest_mask` and :func:`steady_part`); when they alone do not pass but the first
    strict rest starts at 0 and covers them, that rest's rows are averaged."""
    n = still_window_rows(rate_hz, seconds)
    if len(gyro) <= n:
        return None
    rows = _still_rows(gyro, accel, rate_hz, seconds, n)
    if rows is None:
        return None
    return StillStart(gyro[:rows].mean(axis=0), alignment_sigma(gyro[:rows], rate_hz), rows, n)


def _still_rows(gyro: np.ndarray, accel: np.ndarray, rate_hz: float, seconds: float, n: int
                ) -> int | None:
    """:attr:`StillStart.rows` (``n``: the window's rows, fewer than the recording's), or
    None when the recording does not start still."""
    # still as a rest is (first_rest strict): a slow turn ramping through the first second
    # passes rest_mask, and its mean rate started the bias (8 deg/s falling to 0 over 3 s:
    # the quaternion filter's bias 117 mrad/s off, its yaw 363° off in 60 s)
    if rest_mask(gyro[:n], accel[:n], rate_hz, window_s=min(seconds, 1.0)).all() and \
            steady_part(gyro, accel, 0, n, n, rate_hz=rate_hz) == (0, n):
        return n
    # the first second alone is a short sample of slow noise (DLPF 6, a drone idling: its
    # thirds may differ by more than its own noise says; tester2-5 R2); a first rest that
    # starts at 0 and covers the second is a still start too, its whole mean the bias
    t = np.arange(search_rows(len(gyro), rate_hz)) / rate_hz  # all first_rest reads of it
    found = first_rest(gyro, accel, t, rate_hz, min_s=seconds, strict=True)
    if found is not None and found[0] == 0 and found[1] >= n:
        return int(found[1])
    return None
