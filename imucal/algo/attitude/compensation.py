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
on z = 1, and run with ``scipy.signal.lfilter``. ``compensate`` is the scheme on any angle
series; ``compensation`` applies it to the tilt error vector of the gyro channel (valid at any
attitude), ``compensation_euler`` to roll and pitch as the thesis writes it. Yaw is the gyro's
(no reference in 6 axes).
"""

from __future__ import annotations

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.attitude import kernels
from imucal.algo.attitude.gyro_integration import strapdown
from imucal.algo.attitude.tilt import initial_attitude, tilt_angles


def filter_coefficients(order: int, time_constant: float, dt: float):
    """Discrete (b, a) of F(p) for the sample period dt."""
    from scipy import signal  # ≈ 1 s to import: only for this method (issue 19 item 3)

    t = float(time_constant)
    if t <= 0:
        raise ValueError("time constant must be positive")
    if order == 1:
        num, den = [1.0], [t, 1.0]
    elif order == 3:
        num, den = [3 * t, 1.0], [t**3, 3 * t**2, 3 * t, 1.0]
    else:
        raise ValueError("order must be 1 or 3")
    b, a, _ = signal.cont2discrete((num, den), dt, method="bilinear")
    return np.ravel(b), np.ravel(a)


def compensate(x_gyro: np.ndarray, x_acc: np.ndarray, dt: float, order: int,
               time_constant: float) -> np.ndarray:
    """x̂ = x_gyro − F·(x_gyro − x_acc) for angle series (radians; differences wrapped)."""
    from scipy import signal

    b, a = filter_coefficients(order, time_constant, dt)
    # the difference, wrapped to (−π, π] and then made continuous across ±π crossings
    e = np.unwrap(np.angle(np.exp(1j * (np.asarray(x_gyro) - np.asarray(x_acc)))))
    zi = signal.lfilter_zi(b, a) * e[0]
    fe, _ = signal.lfilter(b, a, e, zi=zi)
    return x_gyro - fe


def compensation_euler(gyro, accel, t, rate_hz: float, order: int = 3,
                       time_constant: float = 2.0) -> np.ndarray:
    """The thesis' form on the Euler angles roll and pitch (breaks near pitch ±90° and when the
    gyro channel's drift is not small)."""
    q_g = strapdown(gyro, t, initial_attitude(accel, rate_hz))
    roll_g, pitch_g, yaw_g = quat.to_euler(q_g)
    roll_a, pitch_a = tilt_angles(accel)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / rate_hz
    roll = compensate(roll_g, roll_a, dt, order, time_constant)
    pitch = compensate(pitch_g, pitch_a, dt, order, time_constant)
    return quat.from_euler(roll, pitch, yaw_g)


def compensation(gyro, accel, t, rate_hz: float, order: int = 3,
                 time_constant: float = 2.0, bias=None) -> np.ndarray:
    """Attitude (N×4) by the compensation scheme applied to the tilt error vector.

    The gyro channel is the strapdown attitude q_g; the accelerometer's vertical, seen in the
    gyro channel's world frame, differs from z by the small rotation ε (the x_acc − x_gyro of
    the scheme, a 2-vector of world-frame tilt angles). Each component goes through F(p) and
    the result corrects the gyro channel: q̂ = Exp(F·ε) ⊗ q_g. For small tilts this is the
    thesis' per-angle scheme; written on the vector it holds at any attitude.

    ``bias`` (3, rad/s): the attitude of ``gyro − bias``, the difference formed only for the
    strapdown and freed with it; the error vector goes once it is filtered, and the correction
    is applied in place (memory, issue 19 item 5: the same values)."""
    q_g = strapdown(gyro if bias is None else gyro - np.asarray(bias, float), t,
                    initial_attitude(accel, rate_hz))
    eps = kernels.tilt_error(q_g, np.ascontiguousarray(accel, float))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / rate_hz
    b, a = filter_coefficients(order, time_constant, dt)
    from scipy import signal

    zi = signal.lfilter_zi(b, a)[:, None] * eps[0][None, :]
    corr, _ = signal.lfilter(b, a, eps, axis=0, zi=zi)
    del eps
    # Exp(F·ε) ⊗ q_g into q_g a block of rows at a time: every row is its own, so this is the
    # whole-array result without a second N×4 array
    for a in range(0, len(q_g), quat.BLOCK):
        q_g[a:a + quat.BLOCK] = kernels.world_correct(
            np.ascontiguousarray(corr[a:a + quat.BLOCK]), q_g[a:a + quat.BLOCK])
    return q_g
