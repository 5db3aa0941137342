"""The `quaternion` method: a quaternion complementary filter with gyro-bias estimation, correct at
any attitude (no Euler angles inside), with rest detection and rejection of accelerometer
disturbances by linear acceleration.

Structure (inspired by the published structure of VQF, Laidig & Seel 2023; written anew):
  1. strapdown: q_g ← q_g ⊗ exp((ω − b)·dt), the gyro-only attitude in a quasi-inertial frame;
  2. the accelerometer is rotated into that frame, a_I = q_g·a·q_g*, and low-passed there
     (second-order Butterworth, time constant ``tau_s``): linear accelerations, which average out
     in an inertial frame but not in the sensor frame, are filtered away rather than followed;
  3. the inclination correction q_c (a rotation about horizontal axes) turns the low-passed a_I
     to vertical, fully, at every step; the output is q = q_c ⊗ q_g;
  4. gyro bias: at rest (gyro and accelerometer steady for ``rest_s``) the bias follows the
     low-passed gyro (time constant ``rest_tau_s``); in motion it integrates the corrections
     slowly (time constant ``bias_tau_s``), so that linear accelerations cannot drag it;
  5. samples whose |a| is beyond ``reject_g``·g from g can be left out of the low-pass (off by
     default: leaving out only the large peaks of a back-and-forth motion biases the average,
     while the low-pass in frame I already removes linear accelerations that average out).
The attitude at sample k includes that sample's gyro and accelerometer readings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit


@dataclass(frozen=True)
class QuaternionFilterSettings:
    tau_s: float = 3.0
    """Accelerometer low-pass time constant in the quasi-inertial frame, s (the gain)."""
    bias_tau_s: float = 100.0
    """Time constant of bias learning from corrections during motion, s (0: off)."""
    rest_s: float = 1.5
    rest_gyro_dps: float = 2.0
    rest_acc: float = 0.5
    """m/s², deviation from the low-passed accelerometer allowed at rest."""
    rest_tau_s: float = 1.0
    """Time constant of the bias following the gyro at rest, s (0: off)."""
    butterworth: bool = True
    """Low-pass: a second-order Butterworth at f_c = √2/(2πτ) (regular sampling), else two
    first-order stages."""
    reject_g: float = 100.0
    """Accelerometer samples with | |a| − g | > reject_g·g are left out of the low-pass."""
    gravity: float = 9.81


DEFAULT_QUATERNION = QuaternionFilterSettings()


@njit(cache=True, nogil=True)
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True, nogil=True)
def _rotate(qw, qx, qy, qz, vx, vy, vz):
    # v' = q v q*
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + qy * tz - qz * ty,
            vy + qw * ty + qz * tx - qx * tz,
            vz + qw * tz + qx * ty - qy * tx)


@njit(cache=True, nogil=True)
def _filter(gyr, acc, t, q0, b0, tau, bias_tau, rest_n_s, rest_gyr, rest_acc, rest_tau,
            rej, g, out_q, out_b, out_rest, fixed_bias, use_fixed, bq):
    n = gyr.shape[0]
    # q_g starts as identity; the correction starts as the given attitude's inclination
    gw, gx, gy, gz = 1.0, 0.0, 0.0, 0.0
    cw, cx, cy, cz = q0[0], q0[1], q0[2], q0[3]
    bx, by, bz = b0[0], b0[1], b0[2]
    # low-pass state (two first-order stages ≈ critically damped second order), in frame I
    l1x, l1y, l1z = acc[0, 0], acc[0, 1], acc[0, 2]
    l2x, l2y, l2z = l1x, l1y, l1z
    if bq[0] > 0.0:  # biquad state for a steady input equal to the first sample
        l2x, l2y, l2z = (bq[2] - bq[4]) * acc[0, 0], (bq[2] - bq[4]) * acc[0, 1], \
            (bq[2] - bq[4]) * acc[0, 2]
        l1x = (1.0 - bq[0]) * acc[0, 0]
        l1y = (1.0 - bq[0]) * acc[0, 1]
        l1z = (1.0 - bq[0]) * acc[0, 2]
    # rest detection low-passes
    rg0, rg1, rg2 = gyr[0, 0], gyr[0, 1], gyr[0, 2]
    ra0, ra1, ra2 = acc[0, 0], acc[0, 1], acc[0, 2]
    rest_time = 0.0
    for k in range(n):
        dt = t[k] - t[k - 1] if k > 0 else (t[1] - t[0] if n > 1 else 0.0)
        wx, wy, wz = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        sx, sy, sz = acc[k, 0], acc[k, 1], acc[k, 2]
        if use_fixed:
            bx, by, bz = fixed_bias[k, 0], fixed_bias[k, 1], fixed_bias[k, 2]
        # --- rest detection
        al = dt / (rest_n_s / 3.0 + dt) if rest_n_s > 0 else 1.0
        rg0 += al * (wx - rg0)
        rg1 += al * (wy - rg1)
        rg2 += al * (wz - rg2)
        ra0 += al * (sx - ra0)
        ra1 += al * (sy - ra1)
        ra2 += al * (sz - ra2)
        dg = math.sqrt((wx - rg0) ** 2 + (wy - rg1) ** 2 + (wz - rg2) ** 2)
        da = math.sqrt((sx - ra0) ** 2 + (sy - ra1) ** 2 + (sz - ra2) ** 2)
        if dg < rest_gyr and da < rest_acc:
            rest_time += dt
        else:
            rest_time = 0.0
        at_rest = rest_time >= rest_n_s
        out_rest[k] = at_rest
        if at_rest and rest_tau > 0 and not use_fixed:
            be = dt / (rest_tau + dt)
            bx += be * (rg0 - bx)
            by += be * (rg1 - by)
            bz += be * (rg2 - bz)
        # --- strapdown step: the sample's rate over the interval that ends at it
        rx, ry, rz = (wx - bx) * dt, (wy - by) * dt, (wz - bz) * dt
        ang = math.sqrt(rx * rx + ry * ry + rz * rz)
        s = math.sin(0.5 * ang) / ang if ang > 1e-12 else 0.5 - ang * ang / 48.0
        gw, gx, gy, gz = _qmul(gw, gx, gy, gz, math.cos(0.5 * ang), s * rx, s * ry, s * rz)
        nrm = math.sqrt(gw * gw + gx * gx + gy * gy + gz * gz)
        gw, gx, gy, gz = gw / nrm, gx / nrm, gy / nrm, gz / nrm
        # --- accelerometer into frame I, low-pass there
        na = math.sqrt(sx * sx + sy * sy + sz * sz)
        if abs(na - g) <= rej * g and tau > 0:
            ix, iy, iz = _rotate(gw, gx, gy, gz, sx, sy, sz)
            if bq[0] > 0.0:  # second-order Butterworth, direct form II transposed
                yx = bq[0] * ix + l1x
                yy = bq[0] * iy + l1y
                yz = bq[0] * iz + l1z
                l1x = bq[1] * ix - bq[3] * yx + l2x
                l1y = bq[1] * iy - bq[3] * yy + l2y
                l1z = bq[1] * iz - bq[3] * yz + l2z
                l2x = bq[2] * ix - bq[4] * yx
                l2y = bq[2] * iy - bq[4] * yy
                l2z = bq[2] * iz - bq[4] * yz
                fx, fy, fz = yx, yy, yz
            else:  # two first-order stages (critically damped), for irregular sampling
                c1 = dt / (0.5 * tau + dt)
                l1x += c1 * (ix - l1x)
                l1y += c1 * (iy - l1y)
                l1z += c1 * (iz - l1z)
                l2x += c1 * (l1x - l2x)
                l2y += c1 * (l1y - l2y)
                l2z += c1 * (l1z - l2z)
                fx, fy, fz = l2x, l2y, l2z
            # --- inclination correction: turn q_c·lp to vertical
            ex, ey, ez = _rotate(cw, cx, cy, cz, fx, fy, fz)
            ne = math.sqrt(ex * ex + ey * ey + ez * ez)
            if ne > 0:
                ex, ey, ez = ex / ne, ey / ne, ez / ne
                qw_ = math.sqrt(max((ez + 1.0) * 0.5, 0.0))
                if qw_ > 1e-6:
                    dx, dy = 0.5 * ey / qw_, -0.5 * ex / qw_  # rotation taking e to z
                    # bias learning from the correction (world → sensor frame)
                    if bias_tau > 0 and not at_rest and dt > 0 and not use_fixed:
                        # correction rotation vector ≈ 2·(dx, dy, 0), world frame
                        ow, ox, oy, oz = _qmul(cw, cx, cy, cz, gw, gx, gy, gz)
                        vx, vy, vz = _rotate(ow, -ox, -oy, -oz, 2.0 * dx, 2.0 * dy, 0.0)
                        bx -= vx / bias_tau
                        by -= vy / bias_tau
                        bz -= vz / bias_tau
                    cw, cx, cy, cz = _qmul(qw_, dx, dy, 0.0, cw, cx, cy, cz)
                    nrm = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
                    cw, cx, cy, cz = cw / nrm, cx / nrm, cy / nrm, cz / nrm
        # --- output: q = q_c ⊗ q_g after this sample's gyro and accelerometer
        ow, ox, oy, oz = _qmul(cw, cx, cy, cz, gw, gx, gy, gz)
        out_q[k, 0], out_q[k, 1], out_q[k, 2], out_q[k, 3] = ow, ox, oy, oz
        out_b[k, 0], out_b[k, 1], out_b[k, 2] = bx, by, bz


def _butter(tau: float, t: np.ndarray) -> np.ndarray:
    """(b0, b1, b2, a1, a2) of the Butterworth low-pass for the median sample period."""
    from scipy import signal

    if tau <= 0 or len(t) < 3:
        return np.zeros(5)
    dt = float(np.median(np.diff(t)))
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau)
    if not 0 < fc * dt < 0.5:
        return np.zeros(5)
    b, a = signal.butter(2, fc, fs=1.0 / dt)
    return np.array([b[0], b[1], b[2], a[1], a[2]])


def quaternion_filter(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
                      settings: QuaternionFilterSettings = DEFAULT_QUATERNION,
                      b0: np.ndarray | None = None, bias: np.ndarray | None = None):
    """Attitude (N×4), gyro bias (N×3, rad/s), rest flags (N). ``q0``: start attitude;
    ``bias`` (N×3): a known bias trajectory to use instead of estimating it."""
    n = len(t)
    out_q = np.empty((n, 4))
    out_b = np.empty((n, 3))
    out_rest = np.zeros(n, np.bool_)
    s = settings
    _filter(np.ascontiguousarray(gyro, float), np.ascontiguousarray(accel, float),
            np.ascontiguousarray(t, float), np.asarray(q0, float),
            np.zeros(3) if b0 is None else np.asarray(b0, float), s.tau_s, s.bias_tau_s,
            s.rest_s, math.radians(s.rest_gyro_dps), s.rest_acc, s.rest_tau_s, s.reject_g,
            s.gravity, out_q, out_b, out_rest,
            np.zeros((1, 3)) if bias is None else np.ascontiguousarray(bias, float),
            bias is not None, _butter(s.tau_s, t) if s.butterworth else np.zeros(5))
    return out_q, out_b, out_rest
