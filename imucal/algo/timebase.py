"""Sample instants from the device's counter and timestamps.

The MPU-6050 samples on its own clock; the counter numbers its samples exactly, while the
device timestamp carries the read-out latency (jitter). A straight-line fit of timestamp against
counter recovers the sample period and removes the jitter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal.algo.median import median


@dataclass
class Timebase:
    t: np.ndarray
    """Sample instants, s, from the first sample."""
    period_s: float
    residual_rms_s: float
    fitted: bool
    """True if t comes from the counter fit; False if the raw timestamps were used."""
    note: str = ""
    """What was wrong with the timestamps and what was done instead ("" when nothing was): a
    clock that stood still or stepped coarsely (:func:`fit_advancing`), one that never
    advanced."""


def fit_timebase(counter: np.ndarray, device_time_us: np.ndarray,
                 host_stamped: bool = False, nominal_rate_hz: float = 0.0) -> Timebase:
    """Sample instants (s) from an unwrapped int64 counter and device timestamps (µs).

    Uses the counter fit when its residuals are below a quarter period (a regular sample clock);
    otherwise the timestamps themselves. ``host_stamped``: the stamps are the host's arrival
    times (a text sketch read over USB serial): the latency only ever delays them, in bursts
    far over a quarter period, so when the plain fit fails the instants are taken under the
    earliest arrivals (:func:`fit_arrival_floor`).

    Stamps that stand still for a stretch or step coarsely (a host clock that sticks, some VMs
    and boards without an RTC: :func:`stamp_stands`) are not used as they are: where the plain
    fit fails and the stamps do not strictly increase — or, ``host_stamped``, stand still
    longer than :data:`ARRIVAL_WINDOW_S` — the instants are the counter at the period of the
    rows where the stamps advance (:func:`fit_advancing`), said in :attr:`Timebase.note`; stamps
    that never advance give no period: the instants are the counter at ``nominal_rate_hz``
    (the configured rate) when given, with a note saying so."""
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
        return _unfitted(x, y, nominal_rate_hz)
    dx *= slope  # resid = y − (ym + slope·(x − xm)), without further N-sample arrays
    dx += ym
    np.subtract(y, dx, out=dx)
    dx *= dx
    rms = float(np.sqrt(np.mean(dx)))
    del dx
    if rms < 0.25 * slope:
        x *= slope
        return Timebase(x, slope, rms, True)
    stood = host_stamped and stamp_stands(y)[1] * slope > ARRIVAL_WINDOW_S
    if host_stamped and not stood:
        floor = fit_arrival_floor(x, y, slope)
        if floor is not None:
            return floor
    if stood or not bool(np.all(np.diff(y) > 0)):
        return _unfitted(x, y, nominal_rate_hz)
    return Timebase(y, slope, rms, False)


STAND_STEP_S = 2e-6
"""A step of the stamps this small or less (s) is the clock standing still: a text capture's
stamps are spread at least 1 µs apart however long its clock stands (docs/serial-protocol.md)."""


def stamp_stands(y: np.ndarray) -> tuple[int, int, int]:
    """How the stamps ``y`` (s) stand still: the steps of at most :data:`STAND_STEP_S`, the
    longest run of them (steps in a row) and the row that run begins at (0, 0, -1: none)."""
    still = np.diff(y) <= STAND_STEP_S
    count = int(np.count_nonzero(still))
    if not count:
        return 0, 0, -1
    edges = np.diff(np.r_[0, still.view(np.int8), 0])
    begin, end = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    j = int(np.argmax(end - begin))
    return count, int(end[j] - begin[j]), int(begin[j])


SPLIT_DEVIATIONS = 8.0
""":func:`fit_advancing` cuts the advancing rows where a step's stamps move this many median
deviations off the median period times the counter's step (a clock that stood still and went
on from where it stopped, rather than catching up; a long stall of the read-out)."""


def fit_advancing(x: np.ndarray, y: np.ndarray) -> float | None:
    """The sample period, s, of a counter ``x`` (steps from the first sample) whose stamps
    ``y`` (s) stand still now and then or step coarsely: only the rows where the stamps
    advance (by more than :data:`STAND_STEP_S`) are used — a coarse clock's ticks, the rows
    around a stretch it stood still, less the row after a stand over twice the median one
    plus a row (no tick's first) — cut into pieces where a step between them falls behind
    the mean period by over :data:`SPLIT_DEVIATIONS` median deviations and two periods,
    and by more than any step runs ahead of it (a late arrival): the clock stood
    still and went on from there, not catching up. The period is the pooled
    least-squares slope within the pieces (each piece its own offset) when that halves the
    residual of one line through them all (its squares under a quarter), else that line's.
    None when no piece holds two such rows or the slope is not positive."""
    adv = np.flatnonzero(np.r_[True, np.diff(y) > STAND_STEP_S])
    if adv.size > 2:  # the row after a stand longer than a tick's is no tick's first: its
        step = np.diff(x[adv])  # stamp is the clock read when it went on (up to a tick early)
        adv = np.r_[adv[0], adv[1:][step <= 2.0 * float(median(step)) + 1.0]]
    xs, ys = x[adv], y[adv]
    if xs.size < 2:
        return None
    dx, dy = np.diff(xs), np.diff(ys)
    p0 = float((ys[-1] - ys[0]) / (xs[-1] - xs[0]))
    ahead = dy - p0 * dx  # (a coarse clock's ticks: a period off at most, without latency)
    # the clock lost time (stood still and went on from there): more than a late arrival's
    # lead over the line explains anywhere, and far more than the usual deviation
    lost = max(SPLIT_DEVIATIONS * float(median(np.abs(ahead))) + 2.0 * abs(p0),
               float(ahead.max()))
    cut = -ahead > lost
    piece = np.r_[0, np.cumsum(cut)]
    count = np.bincount(piece).astype(np.float64)
    mx = np.bincount(piece, xs) / count
    my = np.bincount(piece, ys) / count
    cx, cy = xs - mx[piece], ys - my[piece]
    sxx = float(np.dot(cx, cx))
    if not sxx > 0:
        return None
    slope = float(np.dot(cx, cy) / sxx)
    if cut.any():  # pieces only where they fit far better than one line: a cut at a stall
        ax, ay = xs - xs.mean(), ys - ys.mean()  # costs the pieces' slope its leverage there
        one = float(np.dot(ax, ay) / np.dot(ax, ax))
        if np.sum((cy - slope * cx) ** 2) > 0.25 * np.sum((ay - one * ax) ** 2):
            slope = one
    return slope if np.isfinite(slope) and slope > 0 else None


def _unfitted(x: np.ndarray, y: np.ndarray, nominal_rate_hz: float) -> Timebase:
    """The instants of a counter ``x`` whose stamps ``y`` neither fit a line nor strictly
    increase: the counter at :func:`fit_advancing`'s period, else at the nominal rate, else
    (no rate known) the stamps as they are; what the stamps did said in the note."""
    n = x.size
    stands, longest, at = stamp_stands(y)
    advancing = n - 1 - stands
    if stands:
        saw = (f"the sample timestamps stand still over {stands:,} of {n - 1:,} steps "
               f"(the longest {longest:,} steps from row {at:,})")
    else:
        saw = f"the sample timestamps step back {int(np.count_nonzero(np.diff(y) < 0)):,} times"
    saw += (" (a clock that sticks or steps coarsely — a host clock on some VMs, a board "
            "without an RTC — or samples stamped together)")
    period = fit_advancing(x, y) if advancing else None
    if period is not None:
        t = x * period
        resid = y - t
        resid -= float(np.mean(resid))
        return Timebase(t, period, float(np.sqrt(np.mean(resid * resid))), True,
                        f"{saw}: the instants are the counter at the period of the "
                        f"{advancing:,} steps where they advance ({period * 1e3:.4f} ms)")
    if nominal_rate_hz > 0:
        return Timebase(x / nominal_rate_hz, 1.0 / nominal_rate_hz, 0.0, False,
                        f"{saw}, giving no sample rate: the instants are the counter at the "
                        f"configured {nominal_rate_hz:g} Hz (not measured)")
    return Timebase(y, float(median(np.diff(y))) if n > 1 else float("nan"), 0.0, False,
                    f"{saw}, giving no sample rate: the timestamps are used as they are")


ARRIVAL_WINDOW_S = 0.5
"""How far ahead :func:`fit_arrival_floor` looks for a less delayed arrival: longer than a
USB adapter's packet or a host's stall."""
ARRIVAL_MAX_LATENCY_S = 0.25
"""The largest median delay of the arrival stamps behind the instants under them that is taken
as latency; more is not a sketch printing at a steady rate."""


def _floor_period(x: np.ndarray, y: np.ndarray, period_s: float, w: int) -> float:
    """The period of the earliest arrivals: a straight line through each ``w``-sample block's
    least delayed line (refitted without blocks more than three median deviations above it, a
    stall or a counter slip), or ``period_s`` when too few blocks."""
    k = x.size // w
    if k < 4:
        return period_s
    r = y - period_s * x
    at = np.argmin(r[: k * w].reshape(k, w), axis=1) + np.arange(k) * w
    xs, rs = x[at], r[at]
    keep = np.ones(k, bool)
    b = 0.0
    for _ in range(3):
        b, a = np.polyfit(xs[keep], rs[keep], 1)
        dev = np.abs(rs - (a + b * xs))
        keep = dev <= 3.0 * float(median(dev[keep])) + 1e-9
        if keep.sum() < 4:
            return period_s
    out = period_s + float(b)
    return out if out > 0 else period_s


def fit_arrival_floor(x: np.ndarray, y: np.ndarray, period_s: float) -> Timebase | None:
    """Sample instants under host arrival stamps, or None when they are not latency.

    ``x`` counter steps from the first sample, ``y`` arrival stamps (s) from the first one,
    ``period_s`` the plain fit's period. A line arrives after it was sampled, never before, so
    with samples ``period_s`` apart sample i was taken no later than any later line's arrival
    less the periods between them: the instant is the least of those bounds over the next
    :data:`ARRIVAL_WINDOW_S` (a forward running minimum). Lines the counter misses or counts
    twice (a text sketch's merged or split lines) only shift the bounds after them, so the
    estimate recovers within the window. The instants strictly increase (a step of at least a
    microsecond) and never come after their own arrival."""
    from scipy.ndimage import minimum_filter1d

    n = x.size
    w = int(np.clip(round(ARRIVAL_WINDOW_S / period_s), 2, 1 << 16))
    if n < 8:
        return None
    period_s = _floor_period(x, y, period_s, w)
    z = y - period_s * x
    # window [i, i + w − 1]: scipy centres it (i − w//2 …), a negative origin moves it ahead
    floor = minimum_filter1d(z, size=w, mode="nearest", origin=-(w // 2))
    t = floor + period_s * x
    delay = y - t
    if float(median(delay)) > ARRIVAL_MAX_LATENCY_S:
        return None
    steps = np.maximum(np.diff(t), 1e-6)
    t = np.concatenate(([0.0], np.cumsum(steps)))
    return Timebase(t, period_s, float(np.sqrt(np.mean(delay * delay))), True)


RUN_JOIN_S = 1.0
"""How much of each run, s, on either side of a device restart :func:`fit_runs` compares with
the host's clock (the least offset over it: a sample arrives after it was taken, never before,
so the least delayed arrival on either side is on the same footing — one log time for a read's
samples included, where a median follows the read's phase — and the two clocks' rates cannot
part by a sample over it)."""
RUN_JOIN_MIN_ROWS = 8
"""… and at least this many samples (or the whole run, when shorter)."""


def fit_runs(counter: np.ndarray, device_time_us: np.ndarray, host_time_ns: np.ndarray,
             starts: list[int] | np.ndarray, host_stamped: bool = False,
             nominal_rate_hz: float = 0.0) -> Timebase:
    """Sample instants (s, from the first sample) of a recording in which the device restarted
    at the rows ``starts`` (its counter and clock begun again; docs/session-format.md, "A
    device that restarts"): each run between them gets :func:`fit_timebase` of its own counter
    and device time, and each later run is placed after the one before by the host's clock
    (``host_time_ns``, the log time): the least host time minus run time over the last
    :data:`RUN_JOIN_S` of the run before and over the first of the run after gives the gap
    between them, at least one sample period. ``period_s`` is the runs' mean period weighted
    by their steps; ``fitted`` when every run of two samples or more was fitted. Without
    ``starts``, :func:`fit_timebase` itself (``host_stamped`` as there)."""
    n = len(counter)
    edges = [0, *[int(i) for i in starts if 0 < int(i) < n], n]
    if len(edges) == 2:
        return fit_timebase(counter, device_time_us, host_stamped, nominal_rate_hz)
    host = (np.asarray(host_time_ns, dtype=np.int64) - int(host_time_ns[0])) * 1e-9
    t = np.empty(n, np.float64)
    steps = 0
    weighted = squares = 0.0
    fitted = True
    prev: tuple[np.ndarray, float, float] | None = None  # (its host - t tail, its last t, period)
    notes: list[str] = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        tb = fit_timebase(counter[a:b], device_time_us[a:b], host_stamped, nominal_rate_hz)
        if tb.note and tb.note not in notes:
            notes.append(tb.note)
        local = tb.t
        period = tb.period_s if np.isfinite(tb.period_s) and tb.period_s > 0 else np.nan
        if b - a > 1:
            fitted &= tb.fitted
            steps += b - a - 1
            weighted += (b - a - 1) * (period if np.isfinite(period) else 0.0)
            squares += (b - a) * tb.residual_rms_s ** 2
        k = _join_rows(period, b - a)
        if prev is None:
            shift = 0.0
        else:
            tail, last, prev_period = prev
            gap_host = float(np.min(host[a:a + k] - local[:k])) - float(np.min(tail))
            one = np.nanmax([prev_period, period, 0.0]) or 1e-6
            shift = max(gap_host, last + one)
        t[a:b] = local + shift
        tail = host[max(a, b - k):b] - t[max(a, b - k):b]
        prev = (tail, float(t[b - 1]), period)
    period_s = weighted / steps if steps and weighted > 0 else float("nan")
    rms = float(np.sqrt(squares / n)) if n else 0.0
    return Timebase(t, period_s, rms, fitted, "; ".join(notes))


def _join_rows(period_s: float, rows: int) -> int:
    """The rows of a run :func:`fit_runs` compares with the host's clock at each of its ends."""
    if not np.isfinite(period_s) or period_s <= 0:
        return rows
    return min(rows, max(RUN_JOIN_MIN_ROWS, int(round(RUN_JOIN_S / period_s))))


CLOCK_BLOCKS = 256
"""Blocks :func:`device_clock_rate` cuts a recording into (each a few of the host's reads)."""
CLOCK_MIN_BLOCKS = 16
CLOCK_STEP_S = 0.1
"""A jump of the least delayed arrivals' offset (host − device time) this large between two
neighbouring blocks is the host's clock set (an NTP step; a slew moves it by microseconds a
second): :func:`device_clock_rate` then measures over the longest stretch between such jumps
(before: a 0.5 s step back mid-way through 10 minutes gave 1,648 ppm for a clock 20 ppm slow)."""
CLOCK_MIN_BASELINE_S = 60.0
"""The shortest span of host time, s, over which :func:`device_clock_rate` gives a rate: over
a minute a millisecond's worth of latency left in the floor is under 20 ppm."""


@dataclass(frozen=True)
class DeviceClock:
    """How fast a device's clock runs against the host's, from the whole recording."""

    rate_error_ppm: float
    """(device seconds per host second − 1) · 10⁶: positive, the device clock runs fast."""
    rate_error_sigma_ppm: float
    """Its 1σ, from the scatter of the least delayed arrivals about the line."""
    baseline_s: float
    """The span of host time it was measured over, s."""


def device_clock_rate(t_device_s: np.ndarray, host_time_ns: np.ndarray,
                      blocks: int = CLOCK_BLOCKS,
                      time_base_residual_s: float = 0.0) -> DeviceClock | None:
    """The device clock's rate against the host's, from the instants on the device's clock
    (``t_device_s``, s: the fitted time base) and the host's arrival stamps (``host_time_ns``,
    the samples' log time: a sample arrives after it was taken, by a latency that is never
    negative, in bursts, often one stamp for a whole read). Of each of ``blocks`` blocks the
    least delayed arrival (host − device time least) is taken; those minima lie on or above
    the line host − t = a + b·t, b the rate of the host's clock against the device's, and
    reach down to it wherever a read came soon after its last sample. The line is the edge of
    their lower convex hull over the middle of the recording (the support line that leaves
    them all above it closest on average): a straight-line fit through them instead follows
    the sawtooth of the read phase, when the host reads at a steady period (a USB adapter's
    latency timer) that beats with the sample period — 3 ppm over 6 minutes where the hull
    edge is within 0.6. The device's rate error is 1/(1 + b) − 1; its 1σ is the scatter of
    the minima above the line over the baseline's leverage (the read phase's sawtooth
    included: on the cautious side), and in quadrature the error of ``t_device_s``'s own rate:
    a straight-line fit of the device's stamps against its counter whose residuals are
    ``time_base_residual_s`` rms (their jitter and µs rounding) has a relative slope error of
    residual·√12 / (√n · span) — the rate is read against that time base (session 9 T9-14:
    without it a simulated 300 ppm clock read 300.0012 ± 4.4e-7 ppm). None when under
    :data:`CLOCK_MIN_BASELINE_S` of host time or :data:`CLOCK_MIN_BLOCKS` blocks. Works block
    by block (no temporary the length of the recording). A host clock set mid-way (the minima
    jump by over :data:`CLOCK_STEP_S`) leaves the longest stretch between such jumps, its span
    the baseline."""
    t = np.asarray(t_device_s)
    n = t.size
    if n != len(host_time_ns) or n < 2 * CLOCK_MIN_BLOCKS:
        return None
    h0 = int(host_time_ns[0])
    k = int(min(blocks, n // 8))
    if k < CLOCK_MIN_BLOCKS:
        return None
    xs, ds = _least_delayed(t, host_time_ns, h0, k)
    baseline = (int(host_time_ns[n - 1]) - h0) * 1e-9
    jump = np.abs(np.diff(ds)) > CLOCK_STEP_S
    if jump.any():  # the host's clock set (NTP): the longest stretch it ran on through
        piece = np.r_[0, np.cumsum(jump)]
        spans = np.array([np.ptp(xs[piece == j]) for j in range(int(piece[-1]) + 1)])
        keep = piece == int(np.argmax(spans))
        if int(keep.sum()) < CLOCK_MIN_BLOCKS:
            return None
        xs, ds = xs[keep], ds[keep]
        baseline = float((xs[-1] + ds[-1]) - (xs[0] + ds[0]))
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ds))) or \
            baseline < CLOCK_MIN_BASELINE_S or float(xs[-1] - xs[0]) < CLOCK_MIN_BASELINE_S:
        return None
    slope = _lower_hull_slope(xs, ds)
    if slope is None or not 1.0 + slope > 0:
        return None
    on = int(np.argmin(ds - slope * xs))  # a minimum on the hull edge
    above = ds - ds[on] - slope * (xs - xs[on])
    sxx = float(np.sum((xs - xs.mean()) ** 2))
    sigma_b = float(np.sqrt(np.mean(above * above) / sxx)) if sxx > 0 else float("inf")
    err = 1.0 / (1.0 + slope) - 1.0
    hull_ppm = sigma_b / (1.0 + slope) ** 2 * 1e6
    span = float(t[-1] - t[0])
    fit_ppm = (time_base_residual_s * math.sqrt(12.0) / (math.sqrt(n) * span) * 1e6
               if time_base_residual_s > 0 and span > 0 else 0.0)
    return DeviceClock(float(err * 1e6), float(math.hypot(hull_ppm, fit_ppm)), float(baseline))


def _least_delayed(t: np.ndarray, host_time_ns: np.ndarray, h0: int, k: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Of each of ``k`` equal blocks of samples, the least delayed arrival: its instant ``t``
    (s) and its delay, host − t (s, the host's stamps ns from ``h0``). Block by block (no
    temporary the length of the recording); :func:`device_clock_rate` and
    :func:`host_instants_ns` fit their lines to these."""
    n = t.size
    edges = np.linspace(0, n, k + 1).astype(np.int64)
    xs, ds = np.empty(k), np.empty(k)
    for j in range(k):
        a, b = int(edges[j]), int(edges[j + 1])
        d = (np.asarray(host_time_ns[a:b]).astype(np.int64) - h0) * 1e-9 - t[a:b]
        i = int(np.argmin(d))
        xs[j], ds[j] = float(t[a + i]), float(d[i])
    return xs, ds


def _lower_hull_slope(x: np.ndarray, y: np.ndarray) -> float | None:
    """The slope of the edge of the lower convex hull of the points (``x`` increasing) that
    spans the mean of ``x``: of the lines with every point on or above them, the one closest
    to them on average (None when the x do not increase)."""
    if not bool(np.all(np.diff(x) > 0)):
        return None
    hull: list[int] = []
    for i in range(len(x)):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (x[b] - x[a]) * (y[i] - y[a]) - (y[b] - y[a]) * (x[i] - x[a]) <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    xm = float(np.mean(x))
    for a, b in zip(hull[:-1], hull[1:], strict=True):
        if x[a] <= xm <= x[b]:
            return float((y[b] - y[a]) / (x[b] - x[a]))
    return None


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
RATE_CHANGE_SMALL = 0.03
"""A smaller change than :data:`RATE_CHANGE_FRACTION` counts where the timestamps resolve it:
a block whose mean one-period step (its steps within :data:`RATE_CHANGE_FRACTION` of the
recording's median interval — a dropped sample's longer step left out, a jittering clock's
both steps in) is this far (relative) from the median block's, and :data:`RATE_CHANGE_SE`
standard errors of that mean. An MPU-6050's rate is 1 kHz / (1 + SMPLRT_DIV), so one step of
the divider changes it by 1 / (1 + SMPLRT_DIV): 10 % at 100 Hz, 3 % at 33 Hz. Real recordings
vary far less from block to block: at most 0.70 % (PX4's sample_appended_multiple.ulg, a 4.0 /
4.8 ms jitter; 3.2 standard errors), 0.05 % (imu_tk's Xsens capture; 5.2)."""
RATE_CHANGE_SE = 10.0
"""Standard errors (each block's: the scatter of its one-period steps over √their count) a
:data:`RATE_CHANGE_SMALL` change must also exceed: a jittering clock's block means stray by a
few (its timestamps do not resolve a change of that size), a changed rate by many."""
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
    :data:`RATE_CHANGE_FRACTION` — or, where the timestamps resolve it, the blocks' mean
    one-period step from the median block's by more than :data:`RATE_CHANGE_SMALL` — for at
    least :data:`RATE_CHANGE_MIN_BLOCKS` blocks in a row: a sample rate that changes mid-way
    (200 Hz, then 100 Hz; 100 Hz, then 111 Hz), which a gap count would read as a dropped
    sample at every step of the slower part (or not at all, and integrate it at the wrong
    period). A block counts only when :data:`RATE_CHANGE_HELD` of its intervals are near its
    median (near the recording's, for the smaller change): dropped samples, at random or in
    bursts, give none (a regular pattern, every other sample lost for seconds, is a rate change
    to the reader and counts). The edges are placed to the step: the split that best separates
    intervals near one median from those near the other."""
    d = np.diff(np.asarray(t, dtype=np.float64))
    b = RATE_BLOCK_STEPS
    nb = d.size // b
    if nb < RATE_CHANGE_MIN_BLOCKS:
        return []
    period = float(median(d))
    if not period > 0:
        return []
    parts = [d[:nb * b].reshape(nb, b)]
    if d.size > nb * b and d.size - nb * b >= b // 2:  # the tail's partial block counts too
        parts.append(d[nb * b:][None, :])
    off = np.concatenate([_off_rate(x, median(x, axis=1), period) for x in parts])
    off |= _off_slightly(parts, period)
    edges = np.diff(np.concatenate([[0], off.astype(np.int8), [0]]))
    runs = [(a, z) for a, z in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1),
                                   strict=True) if z - a >= RATE_CHANGE_MIN_BLOCKS]
    if not runs:
        return []
    rest = np.ones(d.size, bool)
    for a, z in runs:
        rest[a * b:z * b] = False
    if rest.any():  # the recording's rate: its median outside the changes
        period = float(median(d[rest]))
    out = []
    for a, z in runs:
        lo, hi = a * b, min(z * b, d.size)
        other = float(median(d[lo:hi]))
        # each edge between the stretch and the block beside it (its own median: a smaller
        # change may be measured from the other side of the recording's median step)
        start = lo if a == 0 else _edge(d, max(0, lo - b), min(d.size, lo + b),
                                        float(median(d[lo - b:lo])), other)
        stop = hi if hi >= d.size else _edge(d, max(0, hi - b), min(d.size, hi + b), other,
                                             float(median(d[hi:hi + b])))
        out.append(RateChange(int(start), int(stop), period, other))
    return out


def _off_slightly(parts: list[np.ndarray], period: float) -> np.ndarray:
    """Per block (the rows of ``parts``, in order): its period read from its span — the time
    its steps cover over the whole numbers of periods they are nearest (a dropped sample's
    step counts two), over the steps within :data:`RATE_CHANGE_FRACTION` of such a multiple,
    when they are :data:`RATE_CHANGE_HELD` of them — is more than :data:`RATE_CHANGE_SMALL`
    and :data:`RATE_CHANGE_SE` standard errors from the median such block's. A span averages
    a clock's jitter out (PX4's alternating 4.0 / 4.8 ms steps read 4.4 ms), which a median
    cannot. The standard error takes each step's scatter about its multiple as its own (the
    larger reading: stamps jittering about a steady clock scatter the steps, not the span)."""
    per, se, held = [], [], []
    for x in parts:
        n = np.rint(x / period)
        near = (n >= 1) & (np.abs(x - n * period) <= RATE_CHANGE_FRACTION * period)
        count = near.sum(axis=1)
        whole = np.where(near, n, 0.0).sum(axis=1)
        pb = np.where(near, x, 0.0).sum(axis=1) / np.maximum(whole, 1.0)
        r = np.where(near, x - n * pb[:, None], 0.0)
        sd = np.sqrt((r * r).sum(axis=1) / np.maximum(count - 1, 1))
        per.append(pb)
        se.append(sd * np.sqrt(count) / np.maximum(whole, 1.0))
        held.append(count >= RATE_CHANGE_HELD * x.shape[1])
    pb, s, h = np.concatenate(per), np.concatenate(se), np.concatenate(held)
    if not h.any():
        return h
    ref = _most_common(pb[h], RATE_CHANGE_SMALL, period)
    dev = np.abs(pb - ref)
    return h & (dev > RATE_CHANGE_SMALL * ref) & (dev > RATE_CHANGE_SE * s)


def _most_common(v: np.ndarray, within: float, period: float) -> float:
    """The period most blocks share: the median of the values within ``within`` (relative)
    of the value that has the most others that near (ties: the one nearest ``period``, the
    recording's median step) — not the median of them all, which two rates of about as many
    blocks each put on the block where the rate changes, off both."""
    x = np.sort(v)
    near = (np.searchsorted(x, x * (1 + within), side="right")
            - np.searchsorted(x, x * (1 - within), side="left"))
    best = np.flatnonzero(near == near.max())
    c = x[best[np.argmin(np.abs(x[best] - period))]]
    return float(median(x[np.abs(x - c) <= within * c]))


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


QUANTUM_PERIOD_RANGE = (0.9, 1.1)
"""Mean step / quantum of timestamps whose resolution is the sample period (:func:`quantised_timebase`):
a clock within 10 % of its stamps' resolution (an MPU-6050 near a 1 kHz rate stamped by
``millis()``): a little fast, so that two samples now and then share a stamp, or a little slow
with the stamp taken when the sample is read, whose latency puts a repeat beside a two-quanta
step now and then (findings R6-2)."""
QUANTUM_TOLERANCE = 0.01
"""How near an integer number of quanta every step must be (a decimal number's binary error,
not a clock's jitter)."""
BAND_QUANTA = 1.5
"""The widest band about a straight line (in quanta) that holds the stamps of evenly spaced
rows: a regular clock's instants quantised (floor or round) lie in a band one quantum wide;
half a quantum more allows for the stamping's own jitter (a stamp taken when the sample is
read, a tie rounded either way). A sample dropped mid-way widens it to about two quanta, a
gap to its length."""
NET_REPEATS_MIN = 3
"""The fewest quanta the clock must fall behind (or, a slow clock, ahead of) its stamps over
the file (|rows − 1 − span / q|: the repeats a fast clock makes, or the two-quanta steps a
slow one does, less those the stamping's jitter pairs with the others) for the line to place
every sample: with one such repeat the stamps allow lines a sample apart at
the ends; from three the instants are within a quarter of a sample peak to peak (simulated
floor and round quantisation, 1000–50 000 rows, clocks 0.01–9 % fast, stamp jitter up to
0.2 quantum; about 0.8 / this number of a sample)."""
COARSER, GAP, FEW, STRAY = "coarser", "gap", "few", "stray"
""":attr:`QuantisedTime.why_not`: stamps more than one sample apart (``%.2f`` at 200 Hz); a step
of more than two quanta (samples missing, which such stamps cannot count); the clock fallen
fewer than :data:`NET_REPEATS_MIN` quanta behind; stamps that no straight line holds within
:data:`BAND_QUANTA` (a dropped sample, a wandering clock)."""


@dataclass(frozen=True)
class QuantisedTime:
    """Timestamps whose resolution (``quantum_s``) is about the sample period, so that rows
    repeat a stamp now and then: :func:`quantised_timebase`."""

    quantum_s: float
    period_s: float
    """The sample period, s: the fitted line's slope (when :attr:`t` is None the mean step of
    at most two quanta: the mean step, a gap's left out)."""
    repeats: int
    """Steps of zero (two rows with one stamp)."""
    first_repeat: int
    """The first such step: rows ``first_repeat`` and ``first_repeat + 1`` share a stamp."""
    t: np.ndarray | None
    """The instants, s (on the stamps' clock), of evenly spaced rows (the straight line of
    the stamps against the row number), when the stamps fit one (:data:`BAND_QUANTA`); None
    when they do not (:attr:`why_not`)."""
    band_s: float
    """The width of the narrowest band about a straight line that holds every stamp, s."""
    residual_max_s: float
    """The largest difference between a stamp and its instant, s."""
    why_not: str
    """Why :attr:`t` is None ("" when it is given): :data:`COARSER`, :data:`GAP`,
    :data:`FEW` or :data:`STRAY`."""
    why_at: int
    """The row :attr:`why_not` is about: the first after a gap, the stamp farthest from the
    least-squares line (−1 when none)."""
    behind_quanta: int
    """How many quanta the clock fell behind the stamps over the rows (rows − 1 − span / q,
    a gap's steps left out; negative: a slow clock, ahead of them)."""
    pieces: tuple[tuple[int, float], ...] = ()
    """When :attr:`t` comes from straight lines on stretches of the rows (the clock's rate
    changed mid-way, :func:`piecewise_line`): each stretch's first row and its step per row,
    s; () for one line."""
    periods_s: tuple[float, float] | None = None
    """For :data:`STRAY`: the stamps' step per row fitted on the first and on the last third
    of the rows, s, when they drift apart by more than ``RATE_DRIFT_QUANTA`` quanta over a
    third (the clock's rate changes: :func:`rate_drift`); None otherwise (a dropped
    sample?)."""


def quantised_timebase(t: np.ndarray) -> QuantisedTime | None:
    """Whether ``t`` (non-decreasing, s) repeats stamps because its resolution is the sample
    period: every step a whole number of one quantum (to :data:`QUANTUM_TOLERANCE`), the
    mean step within :data:`QUANTUM_PERIOD_RANGE` of it, and some steps zero. None otherwise
    (repeats of another kind: duplicated rows). A mean step under the range is a resolution
    coarser than the sample period (:data:`COARSER`, not reconstructed).

    Quantising a regular clock's instants t₀ + k·P at q (floor or round) puts every stamp
    within one quantum-wide band about the line t₀ + k·P (below it, or centred). So when a
    straight line of the stamps against the row number k holds them all within
    :data:`BAND_QUANTA`, and the clock has fallen at least :data:`NET_REPEATS_MIN` quanta
    behind the stamps, the rows are taken as consecutive samples and their instants are that
    line — the least-squares one, as the counter fit does for a session
    (:func:`fit_timebase`): within a quarter of a sample of the truth peak to peak, plus one
    constant offset under a quantum (a floor's stamps are early by half of one).
    A dropped sample shifts the stamps after it by a period against the row number, which
    no line absorbs; one near either end, or in a file of only a few repeats, may stay
    inside the band, and each instant is then still within the band of its stamp."""
    t = np.asarray(t, dtype=np.float64)
    d = np.diff(t)
    if d.size < 2 or (d < 0).any():
        return None
    zero = d == 0
    if not zero.any() or zero.all():
        return None
    q = float(np.min(d[~zero]))
    steps = d / q
    whole = np.rint(steps)
    if np.abs(steps - whole).max() > QUANTUM_TOLERANCE:
        return None
    short = whole <= 2  # (a gap's step is no sample period)
    period = float(d[short].mean())
    lo, hi = QUANTUM_PERIOD_RANGE
    first = int(np.flatnonzero(zero)[0])
    repeats = int(zero.sum())
    nan = float("nan")
    if period >= hi * q:  # zeros beside longer steps: rows duplicated, not a fine clock
        return None  # (or a resolution finer than these samples' spacing)
    if period < lo * q:
        return QuantisedTime(q, period, repeats, first, None, nan, nan, COARSER, -1, 0)
    gap = np.flatnonzero(~short)
    if gap.size:
        return QuantisedTime(q, period, repeats, first, None, nan, nan, GAP, int(gap[0]) + 1, 0)
    behind = int(round(d.size - float(t[-1] - t[0]) / q))
    if abs(behind) < NET_REPEATS_MIN:
        return QuantisedTime(q, period, repeats, first, None, nan, nan, FEW, -1, behind)
    k = np.arange(t.size, dtype=np.float64)
    k -= k.mean()
    tc = t - t.mean()
    slope = float(np.dot(k, tc) / np.dot(k, k))
    band, worst = _band(k, tc, slope, q)
    if band > BAND_QUANTA * q:
        drift = rate_drift(t, q)
        pieces = piecewise_line(t, q)
        if pieces is None:
            return QuantisedTime(q, period, repeats, first, None, band, nan, STRAY, worst,
                                 behind, periods_s=drift)
        fit, starts = pieces
        return QuantisedTime(q, float((fit[-1] - fit[0]) / (t.size - 1)), repeats, first, fit,
                             band, float(np.abs(t - fit).max()), "", -1, behind, starts)
    if _bow(k, tc) > PIECE_BOW_QUANTA * q:  # one line holds them, but they bow: a rate that
        pieces = piecewise_line(t, q)  # changed a little, placed better on two stretches
        if pieces is not None:
            fit, starts = pieces
            return QuantisedTime(q, float((fit[-1] - fit[0]) / (t.size - 1)), repeats, first,
                                 fit, band, float(np.abs(t - fit).max()), "", -1, behind,
                                 starts)
    fit = k * slope
    fit += float(t.mean())
    return QuantisedTime(q, slope, repeats, first, fit, band, float(np.abs(t - fit).max()),
                         "", -1, behind)


RATE_DRIFT_QUANTA = 3.0
""":func:`rate_drift`: how far (in quanta) the lines of the first and the last third of the rows
must drift apart over a third for a changed rate."""


def rate_drift(t: np.ndarray, q: float) -> tuple[float, float] | None:
    """The step per row of ``t`` on its first and on its last third of the rows (least
    squares), when the two lines drift apart by more than ``RATE_DRIFT_QUANTA`` quanta over a
    third: a clock whose rate changed (a warming oscillator), not a dropped sample, which
    moves a third's slope by at most 1.5 quanta per third's length. None otherwise."""
    m = t.size // 3
    if m < 10:
        return None
    k = np.arange(m, dtype=np.float64)
    k -= k.mean()
    kk = float(np.dot(k, k))
    a = float(np.dot(k, t[:m] - t[:m].mean()) / kk)
    b = float(np.dot(k, t[-m:] - t[-m:].mean()) / kk)
    return (a, b) if abs(b - a) * m > RATE_DRIFT_QUANTA * q else None


PIECE_MIN_ROWS = 1000
"""The shortest stretch :func:`piecewise_line` fits a line to, rows."""
MAX_PIECES = 2
"""The most stretches :func:`piecewise_line` splits the rows into."""
PIECE_JOIN_QUANTA = 0.25
"""Neighbouring stretches' lines must meet within this (quanta) where they join: a dropped
sample between them is a step of a whole period."""
PIECE_BOW_QUANTA = 0.125
"""A stretch's stamps may bow from its line by at most this (quanta; a least-squares parabola's
sag over the stretch): a rate that drifts smoothly is no two straight lines, which would
leave its instants up to 0.6 of a sample off (a simulated warming clock)."""


def piecewise_line(t: np.ndarray, q: float
                   ) -> tuple[np.ndarray, tuple[tuple[int, float], ...]] | None:
    """Instants of evenly spaced rows whose clock changed its rate mid-way (a warming
    oscillator that changed its rate once; findings R6-2): the rows split where two lines
    fit best (least squares), while a stretch's stamps do not lie within :data:`BAND_QUANTA`
    of its own line, its stamps not bowing from it more than :data:`PIECE_BOW_QUANTA`, each
    stretch at least :data:`PIECE_MIN_ROWS` rows holding the clock :data:`NET_REPEATS_MIN`
    quanta or more off its stamps (as one line needs), at most :data:`MAX_PIECES`, and the
    lines meeting within :data:`PIECE_JOIN_QUANTA` at each join (a dropped sample there
    would leave a period). The instants (each stretch's line) and each stretch's first row
    and step per row; None when no such split holds them."""
    todo = [(0, t.size)]
    done: list[tuple[int, int, np.ndarray, float]] = []
    while todo:
        a, z = todo.pop()
        seg = t[a:z]
        k = np.arange(seg.size, dtype=np.float64)
        k -= k.mean()
        tc = seg - seg.mean()
        slope = float(np.dot(k, tc) / np.dot(k, k))
        if _band(k, tc, slope, q)[0] <= BAND_QUANTA * q and _bow(k, tc) <= PIECE_BOW_QUANTA * q:
            if abs(round((seg.size - 1) - float(seg[-1] - seg[0]) / q)) < NET_REPEATS_MIN:
                return None
            done.append((a, z, k * slope + float(seg.mean()), slope))
            continue
        if seg.size < 2 * PIECE_MIN_ROWS or len(done) + len(todo) + 2 > MAX_PIECES:
            return None
        j = a + _best_split(seg, PIECE_MIN_ROWS)
        todo += [(j, z), (a, j)]
    done.sort(key=lambda p: p[0])
    for (_, _, left, s_left), (_, _, right, _) in zip(done[:-1], done[1:], strict=True):
        if abs(right[0] - (left[-1] + s_left)) > PIECE_JOIN_QUANTA * q:
            return None
    fit = np.concatenate([p[2] for p in done])
    if not (np.diff(fit) > 0).all():
        return None
    return fit, tuple((p[0], p[3]) for p in done)


def _bow(k: np.ndarray, tc: np.ndarray) -> float:
    """How far stamps (centred) bow from a straight line against the row number (centred):
    the sag of their least-squares parabola over the rows, s."""
    return abs(float(np.polyfit(k, tc, 2)[0])) * float(k[-1]) ** 2


def _best_split(seg: np.ndarray, least: int) -> int:
    """The row j (``least`` ≤ j ≤ len − ``least``) where a line on rows [0, j) and one on
    [j, len) leave the least squared residual (prefix sums: every split at once)."""
    n = seg.size
    k = np.arange(n, dtype=np.float64)
    y = seg - seg[0]

    def sse(c: np.ndarray, sk: np.ndarray, sy: np.ndarray, skk: np.ndarray, sky: np.ndarray,
            syy: np.ndarray) -> np.ndarray:
        var_k = skk - sk * sk / c
        cov = sky - sk * sy / c
        return syy - sy * sy / c - np.divide(cov * cov, var_k, out=np.zeros_like(c),
                                             where=var_k > 0)

    sums = [np.concatenate([[0.0], np.cumsum(v)]) for v in (np.ones(n), k, y, k * k, k * y,
                                                            y * y)]
    j = np.arange(least, n - least + 1)
    left = sse(*(s[j] for s in sums))
    right = sse(*(s[n] - s[j] for s in sums))
    return int(j[np.argmin(left + right)])


def _band(k: np.ndarray, tc: np.ndarray, slope: float, q: float) -> tuple[float, int]:
    """The narrowest band's width about a line of ``tc`` (centred) against ``k`` (centred),
    and the row farthest from the least-squares line (``slope``). The width at a slope is the
    peak-to-peak residual, a convex function of the slope, minimised by golden-section search
    within 4 quanta over the rows of the least-squares slope (any line holding the stamps
    within two quanta is that close to it)."""
    r = tc - slope * k
    worst = int(np.argmax(np.abs(r - 0.5 * (r.max() + r.min()))))
    span = 4.0 * q / max(float(k[-1] - k[0]), 1.0)

    def width(b: float) -> float:
        res = tc - b * k
        return float(res.max() - res.min())

    a, z = slope - span, slope + span
    g = (np.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = z - g * (z - a), a + g * (z - a)
    f1, f2 = width(x1), width(x2)
    for _ in range(40):
        if f1 < f2:
            z, x2, f2 = x2, x1, f1
            x1 = z - g * (z - a)
            f1 = width(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (z - a)
            f2 = width(x2)
    return min(f1, f2, width(slope)), worst


HOST_MAP_BLOCKS = 256
"""Blocks :func:`host_instants_ns` takes the least delayed arrival of (as
:data:`CLOCK_BLOCKS`)."""


def host_instants_ns(t_s: np.ndarray, host_time_ns: np.ndarray,
                     blocks: int = HOST_MAP_BLOCKS) -> np.ndarray:
    """The fitted sample instants ``t_s`` (s, on the device's clock: the time base of one run)
    on the host's clock, ns since the epoch: the line host = a + (1 + b)·t under the host's
    arrival stamps ``host_time_ns`` (a sample arrives after it was taken, by a latency that is
    never negative, in bursts) — b from the lower convex hull of each block's least delayed
    arrival (as :func:`device_clock_rate`, here at any baseline: a board clock 0.1 % off
    parts from the host's by 5 ms in 5 s), a so that every arrival is on or after its
    instant, the least delayed ones on it. So the instants keep the fit's regular steps (no
    read-out jitter) and run at the host's rate, the least latency of the link ahead of the
    true instants. Under 2 samples, or without an increasing ``t_s``, the arrival stamps
    themselves. int64."""
    t = np.asarray(t_s, dtype=np.float64)
    host = np.asarray(host_time_ns).astype(np.int64)
    n = t.size
    if n < 2 or host.size != n or not bool(np.all(np.isfinite(t))) or not t[-1] > t[0]:
        return host.copy()
    h0 = int(host[0])
    d = (host - h0) * 1e-9 - t
    k = int(max(1, min(blocks, n // 8)))
    xs, ds = _least_delayed(t, host, h0, k)
    slope = _lower_hull_slope(xs, ds) if k >= 2 else None
    if slope is None or not 1.0 + slope > 0:
        slope = 0.0
    offset = float(np.min(d - slope * t))  # every arrival on or after its instant
    return h0 + np.round((offset + (1.0 + slope) * t) * 1e9).astype(np.int64)
