"""The thesis' complementary filter (its Arduino part), for roll and pitch:

    angle_k = K·(angle_{k−1} + ω_k·dt_k) + (1 − K)·angle_acc,k

with dt from the timestamps; roll uses gx, pitch gy (the thesis' small-angle form), yaw is the
integrated gz. K = 0 is the accelerometer alone, K = 1 the gyro alone (drifts). The equivalent
time constant is T = K·dt/(1 − K). Constant K: a first-order IIR filter; it runs in the same
compiled recursion as ``complementary_masked`` (a per-sample K, used to hold out accelerometer
samples), so the default ``fuse`` does not import ``scipy.signal`` (≈ 1 s; issue 19 item 3).
``complementary_angles_reference`` is the filter by ``scipy.signal.lfilter``; a test keeps
them equal.
"""

from __future__ import annotations

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat
from imucal.algo.attitude.tilt import tilt_angles
from imucal.algo.timebase import GAP_EXTRAPOLATION_S, step_cap  # noqa: F401 - re-exported


def _dt(t: np.ndarray, max_dt: float | None = None) -> np.ndarray:
    d = np.diff(t, prepend=t[0])
    if len(t) > 1:
        d[0] = t[1] - t[0]
    if max_dt is not None:
        np.minimum(d, max_dt, out=d)
    return d


def complementary_angles(gyro, accel, t, gain: float, max_dt: float | None = None):
    """(roll, pitch, yaw) in rad; ``max_dt`` (s): the longest step integrated
    (:func:`step_cap`; None: every step whole)."""
    k = float(gain)
    if not 0.0 <= k <= 1.0:
        raise ValueError("gain must be within 0..1")
    roll, pitch = complementary_masked(gyro, accel, t, np.full(len(t), k), max_dt)
    dt = _dt(np.asarray(t, float), max_dt)
    yaw = np.cumsum(gyro[:, 2] * dt) - gyro[0, 2] * dt[0]
    return roll, pitch, yaw


def complementary_angles_reference(gyro, accel, t, gain: float, max_dt: float | None = None):
    """:func:`complementary_angles` as a first-order IIR filter by ``scipy.signal.lfilter``."""
    from scipy import signal

    k = float(gain)
    if not 0.0 <= k <= 1.0:
        raise ValueError("gain must be within 0..1")
    dt = _dt(np.asarray(t, float), max_dt)
    roll_a, pitch_a = tilt_angles(accel)
    out = []
    for w, acc in ((gyro[:, 0], roll_a), (gyro[:, 1], pitch_a)):
        u = k * w * dt + (1.0 - k) * acc
        u[0] = acc[0]  # start from the accelerometer's angle
        y, _ = signal.lfilter([1.0], [1.0, -k], u, zi=[0.0])
        out.append(y)
    yaw = np.cumsum(gyro[:, 2] * dt) - gyro[0, 2] * dt[0]
    return out[0], out[1], yaw


@njit(cache=True, nogil=True)
def _masked(w, acc, dt, gains, out):
    y = acc[0]
    out[0] = y
    for i in range(1, w.shape[0]):
        k = gains[i]
        y = k * (y + w[i] * dt[i]) + (1.0 - k) * acc[i]
        out[i] = y


def complementary_masked(gyro, accel, t, gains: np.ndarray, max_dt: float | None = None):
    """Roll and pitch (rad) with a per-sample gain (1 where the accelerometer is held out);
    ``max_dt`` as :func:`complementary_angles`'."""
    dt = _dt(np.asarray(t, float), max_dt)
    roll_a, pitch_a = tilt_angles(accel)
    res = []
    for c, acc in ((0, roll_a), (1, pitch_a)):
        y = np.empty(len(t))
        _masked(np.ascontiguousarray(gyro[:, c], float), np.ascontiguousarray(acc, float), dt,
                np.ascontiguousarray(gains, float), y)
        res.append(y)
    return res[0], res[1]


def _continue_plain(y, w, acc, dt, k, out):
    """:func:`_continue` as plain Python on the block's values as Python floats (what runs
    under :func:`imucal._numba.plain_below`): the same operations in the same order, so the
    compiled kernel's values to the bit, ≈ 0.15 µs a sample instead of numba's import and cache
    load (≈ 70 MB and 0.5-1 s: ``report -o x.csv`` of a recording that moves, issue 19 item 1;
    tests/test_memory.py)."""
    steps = (w * dt).tolist()  # each product as the kernel forms it, vectorised
    pulls = ((1.0 - k) * acc).tolist()
    vals = []
    append = vals.append
    for u, v in zip(steps, pulls, strict=True):
        y = k * (y + u) + v
        append(y)
    out[:] = vals
    return y


@njit(cache=True, nogil=True, plain=_continue_plain)
def _continue(y, w, acc, dt, k, out):
    """:func:`_masked`'s recursion at a constant gain, from ``y`` (the previous block's last
    angle) over a block; returns its last angle."""
    for i in range(w.shape[0]):
        y = k * (y + w[i] * dt[i]) + (1.0 - k) * acc[i]
        out[i] = y
    return y


def complementary(gyro, accel, t, gain: float = 0.95, bias=None,
                  max_dt: float | None = None) -> np.ndarray:
    """The attitude quaternions (N×4) of :func:`complementary_angles` of ``gyro − bias``
    (``bias``: 3 values, rad/s, or None), a block of :data:`quaternion.BLOCK` rows at a time
    (:func:`complementary_blocks`): the result is
    ``from_euler(*complementary_angles(gyro − bias, …))`` to the bit with temporaries of a
    block instead of ≈ 80 B per sample (issue 19 item 5; tests/test_memory.py). ``max_dt``
    (s): the longest step integrated (:func:`step_cap`)."""
    gyro = np.asarray(gyro)
    out = np.empty((len(t), 4))
    for s, e, q in complementary_blocks(t, lambda s, e: (gyro[s:e], accel[s:e]), gain, bias,
                                        max_dt):
        out[s:e] = q
    return out


def complementary_blocks(t, rows, gain: float = 0.95, bias=None, max_dt: float | None = None,
                         block: int = quat.BLOCK):
    """:func:`complementary` a block at a time: yields (s, e, the quaternions of rows s … e−1)
    for consecutive blocks of ``block`` rows, ``rows(s, e)`` giving those rows' (gyro, accel)
    (N×3 each): the recursions carry their state from block to block, the yaw's running sum
    its total, and every other value is its row's own, so the blocks joined are
    :func:`complementary`'s result to the bit whatever ``block`` is — nothing of the
    recording's size beside ``t`` (``report -o x.csv`` of a recording that moves, from its
    counts, issue 19 item 1)."""
    k = float(gain)
    if not 0.0 <= k <= 1.0:
        raise ValueError("gain must be within 0..1")
    t = np.asarray(t, float)
    n = len(t)
    b = np.zeros(3) if bias is None else np.asarray(bias, float)
    y = [0.0, 0.0]
    total = 0.0
    first = 0.0
    for s in range(0, n, block):
        e = min(n, s + block)
        gyro, accel = rows(s, e)
        dt = np.empty(e - s)
        if s == 0:  # = _dt(t)[s:e]
            dt[0] = t[1] - t[0] if n > 1 else 0.0
            np.subtract(t[1:e], t[:e - 1], out=dt[1:])
        else:
            np.subtract(t[s:e], t[s - 1:e - 1], out=dt)
        if max_dt is not None:
            np.minimum(dt, max_dt, out=dt)
        angles = []
        for c, acc in enumerate(tilt_angles(accel)):
            w = gyro[:, c] - b[c]
            a = np.empty(e - s)
            if s == 0:  # _masked's start: the accelerometer's angle
                a[0] = y[c] = acc[0]
                y[c] = _continue(y[c], w[1:], acc[1:], dt[1:], k, a[1:])
            else:
                y[c] = _continue(y[c], w, acc, dt, k, a)
            angles.append(a)
        w = gyro[:, 2] - b[2]
        w *= dt
        if s == 0:
            first = w[0]  # gyro[0, 2]·dt[0]
        else:
            w[0] += total  # the running sum goes on: the same additions as one cumsum
        np.cumsum(w, out=w)
        total = w[-1]
        w -= first
        yield s, e, quat._from_euler(angles[0], angles[1], w)


def equivalent_time_constant(gain: float, dt: float) -> float:
    """T = K·dt/(1 − K), s (∞ for K = 1)."""
    return float("inf") if gain >= 1.0 else gain * dt / (1.0 - gain)
