"""The thesis' mutual-compensation scheme (chapter 5):

    x̂ = x_gyro − F(p)·(x_gyro − x_acc)

x_gyro: roll and pitch from the gyro integrated through the full kinematics (quaternions);
x_acc: the accelerometer's tilt. F passes the gyro channel's low-frequency error and stops the
accelerometer's noise:
    order 1:  F(p) = 1/(Tp + 1)                    (1 − F ∝ p: constant errors rejected)
    order 3:  F(p) = (3Tp + 1)/(Tp + 1)³           (1 − F = T²p²(Tp + 3)/(Tp + 1)³:
              constant and ramp errors of the gyro channel are rejected, a parabola leaves
              the bounded offset 6aT²; the thesis neglects the "+3" for large T and calls it
              third-order astatism)
F is discretised by the bilinear (Tustin) transform, which keeps the zeros of 1 − F at p = 0
on z = 1, and run as ``scipy.signal.lfilter`` runs it (both by :mod:`imucal.algo.iir`, to the
bit: scipy.signal costs ≈ 75 MB of imports, issue 19 item 5). ``compensate`` is the scheme on
any angle series; ``compensation`` applies it to the tilt error vector of the gyro channel (valid at any
attitude), ``compensation_euler`` to roll and pitch as the thesis writes it. Yaw is the gyro's
(no reference in 6 axes).
"""

from __future__ import annotations

import numpy as np

from imucal.algo import iir
from imucal.algo import quaternion as quat
from imucal.algo.attitude import kernels
from imucal.algo.attitude.gyro_integration import strapdown
from imucal.algo.attitude.tilt import initial_attitude, tilt_angles


def filter_coefficients(order: int, time_constant: float, dt: float):
    """Discrete (b, a) of F(p) for the sample period dt (``scipy.signal.cont2discrete``'s
    bilinear transform: :func:`imucal.algo.iir.tustin`)."""
    t = float(time_constant)
    if t <= 0:
        raise ValueError("time constant must be positive")
    if order == 1:
        num, den = [1.0], [t, 1.0]
    elif order == 3:
        num, den = [3 * t, 1.0], [t**3, 3 * t**2, 3 * t, 1.0]
    else:
        raise ValueError("order must be 1 or 3")
    return iir.tustin(num, den, dt)


def compensate(x_gyro: np.ndarray, x_acc: np.ndarray, dt: float, order: int,
               time_constant: float) -> np.ndarray:
    """x̂ = x_gyro − F·(x_gyro − x_acc) for angle series (radians; differences wrapped)."""
    b, a = filter_coefficients(order, time_constant, dt)
    # the difference, wrapped to (−π, π] and then made continuous across ±π crossings
    e = np.unwrap(np.angle(np.exp(1j * (np.asarray(x_gyro) - np.asarray(x_acc)))))
    zi = iir.lfilter_zi(b, a) * e[0]
    fe, _ = iir.lfilter(b, a, e, zi)
    return x_gyro - fe


def compensation_euler(gyro, accel, t, rate_hz: float, order: int = 3,
                       time_constant: float = 2.0, bias=None) -> np.ndarray:
    """The thesis' form on the Euler angles roll and pitch (breaks near pitch ±90° and when the
    gyro channel's drift is not small), of ``gyro − bias`` (``bias``: 3 values, rad/s, or
    None). :func:`compensate` of each angle a block of rows at a time into the gyro channel's
    own angles (the wrapped differences unwrapped across the blocks, the filter's state carried
    on): the whole-array result to the bit with a block's temporaries (issue 19 item 5;
    tests/test_memory.py)."""
    q_g = strapdown(gyro, t, initial_attitude(accel, rate_hz), bias=bias)
    roll_g, pitch_g, yaw_g = quat.to_euler(q_g)
    del q_g
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / rate_hz
    b, a = filter_coefficients(order, time_constant, dt)
    zi_0 = iir.lfilter_zi(b, a)
    angles = (roll_g, pitch_g)
    unwrap = (quat.Unwrap(), quat.Unwrap())
    zi: list[np.ndarray | None] = [None, None]
    for s in range(0, len(roll_g), quat.BLOCK):
        e = min(len(roll_g), s + quat.BLOCK)
        for c, x_acc in enumerate(tilt_angles(accel[s:e])):
            x = angles[c][s:e]
            d = unwrap[c].next(np.angle(np.exp(1j * (x - x_acc))))
            state = zi[c]
            if state is None:
                state = zi_0 * d[0]
            fe, zi[c] = iir.lfilter(b, a, d, state)
            x -= fe  # into the gyro channel's angle: x̂ = x_gyro − F·(x_gyro − x_acc)
    return quat.from_euler(roll_g, pitch_g, yaw_g)


def compensation(gyro, accel, t, rate_hz: float, order: int = 3,
                 time_constant: float = 2.0, bias=None) -> np.ndarray:
    """Attitude (N×4) by the compensation scheme applied to the tilt error vector.

    The gyro channel is the strapdown attitude q_g; the accelerometer's vertical, seen in the
    gyro channel's world frame, differs from z by the small rotation ε (the x_acc − x_gyro of
    the scheme, a 2-vector of world-frame tilt angles). Each component goes through F(p) and
    the result corrects the gyro channel: q̂ = Exp(F·ε) ⊗ q_g. For small tilts this is the
    thesis' per-angle scheme; written on the vector it holds at any attitude.

    ``bias`` (3, rad/s): the attitude of ``gyro − bias`` (formed a block at a time by the
    strapdown). ε, its filtering (the filter's state carried from block to block) and the
    correction in place go a block of rows at a time: the whole-array result to the bit
    without ε's and F·ε's N×2 arrays (memory, issue 19 item 5; tests/test_memory.py)."""
    q_g = strapdown(gyro, t, initial_attitude(accel, rate_hz), bias=bias)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / rate_hz
    b, a = filter_coefficients(order, time_constant, dt)
    zi = None
    for s in range(0, len(q_g), quat.BLOCK):
        e = min(len(q_g), s + quat.BLOCK)
        eps = kernels.tilt_error(q_g[s:e], np.ascontiguousarray(accel[s:e], float))
        if zi is None:
            zi = iir.lfilter_zi(b, a)[:, None] * eps[0][None, :]
        corr, zi = iir.lfilter(b, a, eps, zi)
        q_g[s:e] = kernels.world_correct(np.ascontiguousarray(corr), q_g[s:e])
    return q_g
