"""The live attitude: the `quaternion` method of `imucal fuse` (quaternion_filter.py) run
sample by sample or chunk by chunk, its whole state carried between calls.

The offline function restarts its low-passes, rest detector, strapdown and bias covariance at
every call, so it cannot be fed 10-sample chunks. ``_run`` is the offline per-sample loop
(quaternion_filter._filter, with its coefficients QuaternionCoefficients and its layout) with
the state moved into arrays that persist between calls. Fed in chunks of any size,
:class:`LiveAttitude` gives, sample for sample, the attitude ``imucal fuse --method quaternion``
gives on the whole recording: the same start attitude (mean tilt of the first 0.5 s) and the
same initial alignment (``still_start``: when the first second is still, its mean gyro reading
and σ start the bias). tests/test_live.py keeps the two equal, so a change to the offline
filter that is not made here fails there. It holds back the first second to find that start,
as the offline method does, and emits those attitudes once it has them.
"""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo.attitude import quaternion_filter as qf
from imucal.algo.attitude.kernels import _exp, _mul, _rot
from imucal.algo.attitude.offline_bias import still_start
from imucal.algo.attitude.quaternion_filter import (
    DEFAULT_QUATERNION,
    QuaternionCoefficients,
    QuaternionFilterSettings,
    initial_variance,
)
from imucal.algo.attitude.tilt import initial_attitude

N_LP = 14
"""Low-pass channels of the filter: the accelerometer in frame I (3), R (9) and R·b (2)."""
# the state, one array: strapdown q_g, correction q_c, bias b, covariance P (row-major), the
# two low-pass stages s1, s2, the rest detector's long/short gyro and accelerometer averages,
# and (rest time, time of the last sample, rest detector not yet started)
_QG, _QC, _BS, _PS, _S1, _S2, _RST, _SCAL, STATE_SIZE = 0, 4, 8, 11, 20, 34, 48, 60, 63
OUT_COLUMNS = 11
"""Per sample: q (4), bias (3), bias variance (3), rest flag (1)."""


@njit(cache=True, nogil=True)
def _init_state(acc0, coef, q0, b0, p0, state):
    """The offline loop's start: q_g = 1, q_c = q0, P = diag(p0), the low-passes steady at the
    first sample (accelerometer, R of q0, R·b0), the rest detector at the first sample."""
    state[:] = 0.0
    q_g = state[_QG:_QC]
    q_c = state[_QC:_BS]
    b = state[_BS:_PS]
    s1 = state[_S1:_S2]
    s2 = state[_S2:_RST]
    scal = state[_SCAL:STATE_SIZE]
    q_g[0], q_g[1], q_g[2], q_g[3] = 1.0, 0.0, 0.0, 0.0
    for i in range(4):
        q_c[i] = q0[i]
    for i in range(3):
        b[i] = b0[i]
        state[_PS + 4 * i] = p0[i]
    x0 = np.zeros(N_LP)
    x0[0], x0[1], x0[2] = acc0[0], acc0[1], acc0[2]
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        r0 = _rot(q0[0], q0[1], q0[2], q0[3], e[0], e[1], e[2])
        for i in range(3):
            x0[3 + 3 * i + j] = r0[i]
    for i in range(2):
        x0[12 + i] = x0[3 + 3 * i] * b[0] + x0[4 + 3 * i] * b[1] + x0[5 + 3 * i] * b[2]
    bq0, bq2, bqa2 = coef[qf._B0], coef[qf._B2], coef[qf._A2]
    for i in range(N_LP):
        if bq0 > 0.0:
            s1[i] = (1.0 - bq0) * x0[i]
            s2[i] = (bq2 - bqa2) * x0[i]
        else:
            s1[i] = x0[i]
            s2[i] = x0[i]
    scal[0] = 0.0  # rest time
    scal[1] = np.nan  # time of the last sample: none yet
    scal[2] = 1.0  # the rest detector starts at the first sample it sees


@njit(cache=True, nogil=True)
def _run(gyr, acc, t, coef, dt0, state, out):
    """Advance the filter over one chunk, in place on ``state``; ``dt0`` is the interval
    before the first sample when no sample came before (the offline loop's t[1] − t[0]);
    ``out`` (N × OUT_COLUMNS) receives q, bias, bias variance and the rest flag."""
    n = gyr.shape[0]
    q_g = state[_QG:_QC]
    q_c = state[_QC:_BS]
    b_state = state[_BS:_PS]
    s1 = state[_S1:_S2]
    s2 = state[_S2:_RST]
    rst = state[_RST:_SCAL]
    scal = state[_SCAL:STATE_SIZE]
    P = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            P[i, j] = state[_PS + 3 * i + j]
    bq0, bq1, bq2, bqa1, bqa2 = coef[qf._B0], coef[qf._B1], coef[qf._B2], coef[qf._A1], \
        coef[qf._A2]
    tau, g, rej = coef[qf._TAU], coef[qf._G], coef[qf._REJECT]
    estimate = coef[qf._ESTIMATE] > 0.0
    gw, gx, gy, gz = q_g[0], q_g[1], q_g[2], q_g[3]
    cw, cx, cy, cz = q_c[0], q_c[1], q_c[2], q_c[3]
    b = b_state.copy()
    m = N_LP
    rg = rst[0:3].copy()
    rs = rst[3:6].copy()
    ra = rst[6:9].copy()
    rsa = rst[9:12].copy()
    if scal[2] > 0.0 and n > 0:
        for i in range(3):
            rg[i] = gyr[0, i]
            rs[i] = gyr[0, i]
            ra[i] = acc[0, i]
            rsa[i] = acc[0, i]
        scal[2] = 0.0
    rest_time = scal[0]
    t_prev = scal[1]
    xin = np.empty(m)
    y = np.empty(m)
    r0 = np.zeros(3)
    H = np.zeros((3, 3))
    e = np.zeros(3)
    w = np.zeros(3)
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
        elif math.isnan(t_prev):
            dt = dt0
        else:
            dt = t[0] - t_prev
        # --- rest detection
        al = dt / (coef[qf._REST_TAU] + dt) if coef[qf._REST_TAU] > 0 else 1.0
        als = dt / (coef[qf._REST_SHORT] + dt) if coef[qf._REST_SHORT] > 0 else 1.0
        dg = 0.0
        da = 0.0
        for i in range(3):
            rg[i] += al * (gyr[k, i] - rg[i])
            rs[i] += als * (gyr[k, i] - rs[i])
            ra[i] += al * (acc[k, i] - ra[i])
            rsa[i] += als * (acc[k, i] - rsa[i])
            dg += (rs[i] - rg[i]) ** 2
            da += (rsa[i] - ra[i]) ** 2
        steady = dg < coef[qf._REST_GYR] ** 2 and da < coef[qf._REST_ACC] ** 2
        if steady and estimate:  # χ² gate: the rest rate must be the bias, not a slow turn
            S = P.copy()
            for i in range(3):
                S[i, i] += coef[qf._GATE_VAR]
            Si = qf._inv3(S)
            d2 = 0.0
            for i in range(3):
                for j in range(3):
                    d2 += (rg[i] - b[i]) * Si[i, j] * (rg[j] - b[j])
            steady = d2 < coef[qf._GATE2]
        rest_time = rest_time + dt if steady else 0.0
        at_rest = rest_time >= coef[qf._REST_MIN]
        out[k, 10] = 1.0 if at_rest else 0.0
        # --- strapdown step
        dw, dx, dy, dz = _exp((gyr[k, 0] - b[0]) * dt, (gyr[k, 1] - b[1]) * dt,
                              (gyr[k, 2] - b[2]) * dt)
        gw, gx, gy, gz = _mul(gw, gx, gy, gz, dw, dx, dy, dz)
        nrm = math.sqrt(gw * gw + gx * gx + gy * gy + gz * gz)
        gw, gx, gy, gz = gw / nrm, gx / nrm, gy / nrm, gz / nrm
        # --- accelerometer into frame I, low-pass there; the correction c (world x, y)
        c0 = 0.0
        c1 = 0.0
        corrected = False
        sx, sy, sz = acc[k, 0], acc[k, 1], acc[k, 2]
        na = math.sqrt(sx * sx + sy * sy + sz * sz)
        if abs(na - g) <= rej * g and tau > 0:
            xin[0], xin[1], xin[2] = _rot(gw, gx, gy, gz, sx, sy, sz)
            ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
            for j in range(3):
                e[:] = 0.0
                e[j] = 1.0
                r0[0], r0[1], r0[2] = _rot(ow, ox, oy, oz, e[0], e[1], e[2])
                for i in range(3):
                    xin[3 + 3 * i + j] = r0[i]
            for i in range(2):
                xin[12 + i] = xin[3 + 3 * i] * b[0] + xin[4 + 3 * i] * b[1] \
                    + xin[5 + 3 * i] * b[2]
            if bq0 > 0.0:
                for i in range(m):
                    y[i] = bq0 * xin[i] + s1[i]
                    s1[i] = bq1 * xin[i] - bqa1 * y[i] + s2[i]
                    s2[i] = bq2 * xin[i] - bqa2 * y[i]
            else:
                a1 = dt / (0.5 * tau + dt)
                for i in range(m):
                    s1[i] += a1 * (xin[i] - s1[i])
                    s2[i] += a1 * (s1[i] - s2[i])
                    y[i] = s2[i]
            # --- inclination correction: turn q_c·lp to vertical
            ex, ey, ez = _rot(cw, cx, cy, cz, y[0], y[1], y[2])
            ne = math.sqrt(ex * ex + ey * ey + ez * ez)
            if ne > 0:
                ex, ey, ez = ex / ne, ey / ne, ez / ne
                qw_ = math.sqrt(max((ez + 1.0) * 0.5, 0.0))
                if qw_ > 1e-6:
                    hx, hy = 0.5 * ey / qw_, -0.5 * ex / qw_
                    c0, c1 = 2.0 * hx, 2.0 * hy
                    corrected = True
                    cw, cx, cy, cz = _mul(qw_, hx, hy, 0.0, cw, cx, cy, cz)
                    nrm = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
                    cw, cx, cy, cz = cw / nrm, cx / nrm, cy / nrm, cz / nrm
        # --- bias: Kalman prediction and update
        if estimate and dt > 0:
            for i in range(3):
                if P[i, i] < coef[qf._P0]:
                    P[i, i] += coef[qf._V] * dt
            update = False
            if at_rest:
                H[:, :] = 0.0
                for i in range(3):
                    H[i, i] = 1.0
                    e[i] = rg[i] - b[i]
                    w[i] = coef[qf._W_REST]
                update = True
            elif corrected:
                for i in range(3):
                    for j in range(3):
                        H[i, j] = y[3 + 3 * i + j]
                hb0 = H[0, 0] * b[0] + H[0, 1] * b[1] + H[0, 2] * b[2]
                hb1 = H[1, 0] * b[0] + H[1, 1] * b[1] + H[1, 2] * b[2]
                hb2 = H[2, 0] * b[0] + H[2, 1] * b[1] + H[2, 2] * b[2]
                e[0] = -c0 / dt + y[12] - hb0
                e[1] = -c1 / dt + y[13] - hb1
                e[2] = -hb2
                w[0], w[1], w[2] = coef[qf._W_MOTION], coef[qf._W_MOTION], coef[qf._W_VERT]
                for i in range(3):
                    e[i] = min(max(e[i], -coef[qf._CLIP]), coef[qf._CLIP])
                update = True
            if update:
                PHt = P @ H.T
                S = H @ PHt
                for i in range(3):
                    S[i, i] += w[i]
                K = PHt @ qf._inv3(S)
                b += K @ e
                P = P - K @ (H @ P)
                P = 0.5 * (P + P.T)
        ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = ow, ox, oy, oz
        for i in range(3):
            out[k, 4 + i] = b[i]
            out[k, 7 + i] = P[i, i]
    q_g[0], q_g[1], q_g[2], q_g[3] = gw, gx, gy, gz
    q_c[0], q_c[1], q_c[2], q_c[3] = cw, cx, cy, cz
    b_state[:] = b
    for i in range(3):
        for j in range(3):
            state[_PS + 3 * i + j] = P[i, j]
    rst[0:3] = rg
    rst[3:6] = rs
    rst[6:9] = ra
    rst[9:12] = rsa
    scal[0] = rest_time
    if n > 0:
        scal[1] = t[n - 1]


class LiveAttitude:
    """The quaternion filter as a stream: ``update(gyro, accel, t)`` with N×3 rad/s, N×3 m/s²
    and N times in s returns the attitudes (M×4, scalar first, sensor → world) and their times
    for the samples it can now answer for: nothing until more than ``align_s`` of data has come,
    then everything held back, then each chunk as it comes. ``rate_hz`` is the nominal rate: it
    sets the coefficients (the offline filter takes them from the median interval) and the
    length of the alignment."""

    def __init__(self, rate_hz: float, settings: QuaternionFilterSettings = DEFAULT_QUATERNION,
                 align_s: float = 1.0) -> None:
        if not rate_hz > 0:
            raise ValueError("the live attitude needs a positive nominal rate")
        self.rate_hz = float(rate_hz)
        self.settings = settings
        self.align_s = float(align_s)
        self.align_n = max(2, int(round(align_s * rate_hz)))
        self.coef = QuaternionCoefficients.from_settings(
            settings, np.arange(3) / self.rate_hz).as_array()
        self.state = np.zeros(STATE_SIZE)
        self._held: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._held_n = 0
        self.started = False
        self.bias = np.zeros(3)
        """The latest gyro bias estimate, rad/s."""
        self.bias_sigma = np.zeros(3)
        self.at_rest = False

    def update(self, gyro: np.ndarray, accel: np.ndarray, t: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        gyro = np.ascontiguousarray(gyro, float)
        accel = np.ascontiguousarray(accel, float)
        t = np.ascontiguousarray(t, float)
        if not self.started:
            self._held.append((gyro, accel, t))
            self._held_n += len(t)
            if self._held_n <= self.align_n:
                return np.zeros((0, 4)), np.zeros(0)
            gyro, accel, t = (np.concatenate([h[i] for h in self._held]) for i in range(3))
            self._held.clear()
            q0 = np.asarray(initial_attitude(accel, self.rate_hz), float)
            start = still_start(gyro, accel, self.rate_hz, self.align_s)
            b0, b0_sigma = (np.zeros(3), None) if start is None else start
            _init_state(accel[0], self.coef, q0, np.asarray(b0, float),
                        initial_variance(self.settings, b0_sigma), self.state)
            self.started = True
        n = len(t)
        if n == 0:
            return np.zeros((0, 4)), t
        out = np.empty((n, OUT_COLUMNS))
        _run(gyro, accel, t, self.coef, t[1] - t[0] if n > 1 else 1.0 / self.rate_hz,
             self.state, out)
        last = out[-1]
        self.bias = last[4:7].copy()
        self.bias_sigma = np.sqrt(np.maximum(last[7:10], 0.0))
        self.at_rest = bool(last[10])
        return out[:, 0:4], t

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before a capture needs them."""
        LiveAttitude(self.rate_hz, self.settings, align_s=2 / self.rate_hz).update(
            np.zeros((4, 3)), np.tile([0.0, 0.0, 9.8], (4, 1)), np.arange(4) / self.rate_hz)
