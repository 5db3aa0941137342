"""The live attitude: the `quaternion` method of `imucal fuse` (quaternion_filter.py) run
sample by sample or chunk by chunk, its whole state carried between calls.

The offline function restarts its low-passes, detectors, strapdown and bias covariance at
every call, so it cannot be fed 10-sample chunks. ``_run`` is the offline per-sample loop
(quaternion_filter._filter, with its coefficients QuaternionCoefficients and their layout)
with the state moved into one array that persists between calls; its loop body is the offline
one, line for line. Fed in chunks of any size, :class:`LiveAttitude` gives, sample for sample,
the attitude ``imucal fuse --method quaternion`` gives on the whole recording: the same start
attitude (mean tilt of the first 0.5 s), the same initial alignment (``still_start``: when the
first second is still, its mean gyro reading and σ start the bias), the same opening of the
bias estimate by the temperature's changes. tests/test_live.py keeps the two equal, so a change
to the offline filter that is not made here fails there. It holds back the first second to
find that start, as the offline method does, and emits those attitudes once it has them.
"""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo.attitude import quaternion_filter as qf
from imucal.algo.attitude.offline_bias import still_start
from imucal.algo.attitude.quaternion_filter import (
    DEFAULT_QUATERNION,
    QuaternionCoefficients,
    QuaternionFilterSettings,
    initial_variance,
)
from imucal.algo.attitude.tilt import initial_attitude
from imucal.algo.quaternion_kernels import q_exp as _exp
from imucal.algo.quaternion_kernels import q_mul as _mul
from imucal.algo.quaternion_kernels import q_rotate as _rot

N_LP = 14
"""Low-pass channels of the filter: the accelerometer in frame I (3), R (9) and R·b (2)."""
# the state, one array: strapdown q_g, correction q_c, bias b, covariance P (row-major), the
# two low-pass stages s1, s2 and output y, their snapshots at a turn's start, the rest and turn
# detectors' averages (long/short gyro and accelerometer, the disturbance average), then the
# scalars (rest, steady, disturbance and calm times, vertical rate, gravity seen when still,
# time of the last sample, the temperature's low-pass and whether it has started)
_QG, _QC, _BS, _PS = 0, 4, 8, 11
_S1, _S2, _Y, _SN1, _SN2, _SNY = 20, 34, 48, 62, 76, 90
_RG, _RS, _RA, _RSA, _RD = 104, 107, 110, 113, 116
_REST_T, _STEADY_T, _DIST_T, _CALM_T, _WZ, _GREF, _TPREV, _TLP, _TON = range(119, 128)
STATE_SIZE = 128
OUT_COLUMNS = 12
"""Per sample: q (4), bias (3), bias variance (3), rest flag, turn flag."""


@njit(cache=True, nogil=True)
def _init_state(gyr0, acc0, coef, q0, b0, p0, state):
    """The offline loop's start (quaternion_filter._filter): q_g = 1, q_c = q0, P = diag(p0),
    the low-passes steady at the first sample (accelerometer, R of q0, R·b0), the detectors
    at the first sample, gravity as configured."""
    state[:] = 0.0
    state[_QG] = 1.0
    for i in range(4):
        state[_QC + i] = q0[i]
    for i in range(3):
        state[_BS + i] = b0[i]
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
        x0[12 + i] = x0[3 + 3 * i] * b0[0] + x0[4 + 3 * i] * b0[1] + x0[5 + 3 * i] * b0[2]
    bq0, bq2, bqa2 = coef[qf._B0], coef[qf._B2], coef[qf._A2]
    for i in range(N_LP):
        if bq0 > 0.0:
            state[_S1 + i] = (1.0 - bq0) * x0[i]
            state[_S2 + i] = (bq2 - bqa2) * x0[i]
        else:
            state[_S1 + i] = x0[i]
            state[_S2 + i] = x0[i]
        state[_Y + i] = x0[i]
        state[_SN1 + i] = state[_S1 + i]
        state[_SN2 + i] = state[_S2 + i]
        state[_SNY + i] = x0[i]
    for i in range(3):
        state[_RG + i] = gyr0[i]
        state[_RS + i] = gyr0[i]
        state[_RA + i] = acc0[i]
        state[_RSA + i] = acc0[i]
        state[_RD + i] = acc0[i]
    state[_GREF] = coef[qf._G]
    state[_TPREV] = np.nan


@njit(cache=True, nogil=True)
def _run(gyr, acc, t, temp, coef, dt0, temp_al, tempco2, state, out):
    """Advance the filter over one chunk, in place on ``state``. ``dt0``: the interval before
    the first sample when none came before (the offline loop's t[1] − t[0]); ``temp`` (°C),
    ``temp_al`` and ``tempco2``: the temperature low-pass and the bias variance per °C of it
    (quaternion_filter.temperature_variance, sample by sample); ``out`` (N × OUT_COLUMNS)."""
    n = gyr.shape[0]
    bq0, bq1, bq2, bqa1, bqa2 = coef[qf._B0], coef[qf._B1], coef[qf._B2], coef[qf._A1], \
        coef[qf._A2]
    tau, dist = coef[qf._TAU], coef[qf._DIST]
    estimate = coef[qf._ESTIMATE] > 0.0
    m = N_LP
    gw, gx, gy, gz = state[_QG], state[_QG + 1], state[_QG + 2], state[_QG + 3]
    cw, cx, cy, cz = state[_QC], state[_QC + 1], state[_QC + 2], state[_QC + 3]
    b = state[_BS:_PS].copy()
    P = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            P[i, j] = state[_PS + 3 * i + j]
    s1 = state[_S1:_S2].copy()
    s2 = state[_S2:_Y].copy()
    y = state[_Y:_SN1].copy()
    snap1 = state[_SN1:_SN2].copy()
    snap2 = state[_SN2:_SNY].copy()
    snapy = state[_SNY:_RG].copy()
    rg = state[_RG:_RS].copy()
    rs = state[_RS:_RA].copy()
    ra = state[_RA:_RSA].copy()
    rsa = state[_RSA:_RD].copy()
    rd = state[_RD:_REST_T].copy()
    rest_time = state[_REST_T]
    steady_time = state[_STEADY_T]
    dist_time = state[_DIST_T]
    calm_time = state[_CALM_T]
    wz = state[_WZ]
    g_ref = state[_GREF]
    t_prev = state[_TPREV]
    t_lp = state[_TLP]
    t_on = state[_TON] > 0.0
    xin = np.empty(m)
    r0 = np.zeros(3)
    H = np.zeros((3, 3))
    e = np.zeros(3)
    w = np.zeros(3)
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    PHt = np.empty((3, 3))
    K = np.empty((3, 3))
    HP = np.empty((3, 3))
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
        elif math.isnan(t_prev):
            dt = dt0
        else:
            dt = t[0] - t_prev
        # the temperature's low-pass and the bias variance its change adds
        pe = 0.0
        if tempco2 > 0.0 and math.isfinite(temp[k]):
            if not t_on:
                t_lp = temp[k]
                t_on = True
            lp = temp_al * temp[k] + (1.0 - temp_al) * t_lp
            pe = tempco2 * abs(lp - t_lp)
            t_lp = lp
        # --- rest detection
        al = dt / (coef[qf._REST_TAU] + dt) if coef[qf._REST_TAU] > 0 else 1.0
        als = dt / (coef[qf._REST_SHORT] + dt) if coef[qf._REST_SHORT] > 0 else 1.0
        ald = dt / (coef[qf._DIST_TAU] + dt) if coef[qf._DIST_TAU] > 0 else 1.0
        dg = 0.0
        da = 0.0
        for i in range(3):
            rd[i] += ald * (acc[k, i] - rd[i])
            rg[i] += al * (gyr[k, i] - rg[i])
            rs[i] += als * (gyr[k, i] - rs[i])
            ra[i] += al * (acc[k, i] - ra[i])
            rsa[i] += als * (acc[k, i] - rsa[i])
            dg += (rs[i] - rg[i]) ** 2
            da += (rsa[i] - ra[i]) ** 2
        steady = dg < coef[qf._REST_GYR] ** 2 and da < coef[qf._REST_ACC] ** 2
        steady_time = steady_time + dt if steady else 0.0
        turn2 = (rg[0] - b[0]) ** 2 + (rg[1] - b[1]) ** 2 + (rg[2] - b[2]) ** 2
        if steady_time >= coef[qf._REST_MIN] and turn2 < coef[qf._TURN] ** 2:
            # still, not turning (whatever the rest gate says): gravity's norm
            g_ref = math.sqrt(ra[0] * ra[0] + ra[1] * ra[1] + ra[2] * ra[2])
        if steady and estimate:  # χ² gate: the rest rate must be the bias, not a slow turn
            for i in range(3):
                for j in range(3):
                    S[i, j] = P[i, j]
                S[i, i] += coef[qf._GATE_VAR]
            qf._inv3(S, Si)
            d2 = 0.0
            for i in range(3):
                for j in range(3):
                    d2 += (rg[i] - b[i]) * Si[i, j] * (rg[j] - b[j])
            steady = d2 < coef[qf._GATE2]
        rest_time = rest_time + dt if steady else 0.0
        at_rest = rest_time >= coef[qf._REST_MIN]
        out[k, 10] = 1.0 if at_rest else 0.0
        # --- a turn: the averaged norm above gravity seen when still, and turning about the
        # vertical (the rate in the world frame by the current attitude)
        nrd = math.sqrt(rd[0] * rd[0] + rd[1] * rd[1] + rd[2] * rd[2])
        ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
        _, _, vz = _rot(ow, ox, oy, oz, gyr[k, 0] - b[0], gyr[k, 1] - b[1], gyr[k, 2] - b[2])
        wz += ald * (vz - wz)
        h = 0.5 if dist_time > 0.0 else 1.0  # hysteresis: half the thresholds to stay
        off_g = dist > 0 and nrd - g_ref > h * dist and abs(wz) > h * coef[qf._TURN]
        out[k, 11] = 1.0 if off_g else 0.0
        if off_g and dist_time == 0.0:  # the low-pass as it was when the norm left g
            snap1[:] = s1
            snap2[:] = s2
            snapy[:] = y
        was = coef[qf._DIST_MIN] <= dist_time <= coef[qf._DIST_MIN] + coef[qf._DIST_MAX]
        calm_time = 0.0 if off_g else calm_time + dt
        # a turn stays one turn through dips shorter than disturbance_grace_s
        if off_g or (dist_time > 0.0 and calm_time < coef[qf._GRACE]):
            dist_time += dt
        else:
            dist_time = 0.0
        disturbed = coef[qf._DIST_MIN] <= dist_time <= coef[qf._DIST_MIN] + coef[qf._DIST_MAX]
        if disturbed and not was:  # confirmed: take back what the low-pass took in since
            s1[:] = snap1
            s2[:] = snap2
            y[:] = snapy
        # --- strapdown step: the sample's rate over the interval that ends at it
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
        if tau > 0:
            if not disturbed:  # the low-pass takes in the sample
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
                if bq0 > 0.0:  # second-order Butterworth, direct form II transposed
                    for i in range(m):
                        y[i] = bq0 * xin[i] + s1[i]
                        s1[i] = bq1 * xin[i] - bqa1 * y[i] + s2[i]
                        s2[i] = bq2 * xin[i] - bqa2 * y[i]
                else:  # two first-order stages (critically damped), for irregular sampling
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
                    hx, hy = 0.5 * ey / qw_, -0.5 * ex / qw_  # rotation taking e to z
                    c0, c1 = 2.0 * hx, 2.0 * hy
                    corrected = not disturbed  # a held low-pass says nothing of the bias
                    cw, cx, cy, cz = _mul(qw_, hx, hy, 0.0, cw, cx, cy, cz)
                    nrm = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
                    cw, cx, cy, cz = cw / nrm, cx / nrm, cy / nrm, cz / nrm
        # --- bias: Kalman prediction and update
        if estimate and dt > 0:
            for i in range(3):
                if P[i, i] < coef[qf._P0]:
                    P[i, i] += coef[qf._V] * dt + pe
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
            if update:  # K = P·Hᵀ·(H·P·Hᵀ + W)⁻¹, b += K·e, P −= K·H·P
                for i in range(3):
                    for j in range(3):
                        PHt[i, j] = P[i, 0] * H[j, 0] + P[i, 1] * H[j, 1] + P[i, 2] * H[j, 2]
                        HP[i, j] = H[i, 0] * P[0, j] + H[i, 1] * P[1, j] + H[i, 2] * P[2, j]
                for i in range(3):
                    for j in range(3):
                        S[i, j] = H[i, 0] * PHt[0, j] + H[i, 1] * PHt[1, j] \
                            + H[i, 2] * PHt[2, j]
                    S[i, i] += w[i]
                qf._inv3(S, Si)
                for i in range(3):
                    for j in range(3):
                        K[i, j] = PHt[i, 0] * Si[0, j] + PHt[i, 1] * Si[1, j] \
                            + PHt[i, 2] * Si[2, j]
                for i in range(3):
                    b[i] += K[i, 0] * e[0] + K[i, 1] * e[1] + K[i, 2] * e[2]
                for i in range(3):
                    for j in range(3):
                        S[i, j] = P[i, j] - (K[i, 0] * HP[0, j] + K[i, 1] * HP[1, j]
                                             + K[i, 2] * HP[2, j])
                for i in range(3):
                    for j in range(3):
                        P[i, j] = 0.5 * (S[i, j] + S[j, i])
        ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = ow, ox, oy, oz
        for i in range(3):
            out[k, 4 + i] = b[i]
            out[k, 7 + i] = P[i, i]
    state[_QG], state[_QG + 1], state[_QG + 2], state[_QG + 3] = gw, gx, gy, gz
    state[_QC], state[_QC + 1], state[_QC + 2], state[_QC + 3] = cw, cx, cy, cz
    state[_BS:_PS] = b
    for i in range(3):
        for j in range(3):
            state[_PS + 3 * i + j] = P[i, j]
    state[_S1:_S2] = s1
    state[_S2:_Y] = s2
    state[_Y:_SN1] = y
    state[_SN1:_SN2] = snap1
    state[_SN2:_SNY] = snap2
    state[_SNY:_RG] = snapy
    state[_RG:_RS] = rg
    state[_RS:_RA] = rs
    state[_RA:_RSA] = ra
    state[_RSA:_RD] = rsa
    state[_RD:_REST_T] = rd
    state[_REST_T] = rest_time
    state[_STEADY_T] = steady_time
    state[_DIST_T] = dist_time
    state[_CALM_T] = calm_time
    state[_WZ] = wz
    state[_GREF] = g_ref
    state[_TLP] = t_lp
    state[_TON] = 1.0 if t_on else 0.0
    if n > 0:
        state[_TPREV] = t[n - 1]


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
        dt = 1.0 / self.rate_hz  # quaternion_filter.temperature_variance, per sample
        self.temp_al = dt / (settings.temperature_tau_s + dt)
        self.tempco2 = math.radians(settings.bias_tempco_dps_per_c) ** 2 \
            if settings.bias_tempco_dps_per_c > 0 else 0.0
        self._held: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._held_n = 0
        self.started = False
        self.bias = np.zeros(3)
        """The latest gyro bias estimate, rad/s."""
        self.bias_sigma = np.zeros(3)
        self.at_rest = False
        self.turning = False

    def update(self, gyro: np.ndarray, accel: np.ndarray, t: np.ndarray,
               temp: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``temp``: the sensor's temperature, °C (None: its term is left out)."""
        gyro = np.ascontiguousarray(gyro, float)
        accel = np.ascontiguousarray(accel, float)
        t = np.ascontiguousarray(t, float)
        temp = np.full(len(t), np.nan) if temp is None else np.ascontiguousarray(temp, float)
        if not self.started:
            self._held.append((gyro, accel, t, temp))
            self._held_n += len(t)
            if self._held_n <= self.align_n:
                return np.zeros((0, 4)), np.zeros(0)
            gyro, accel, t, temp = (np.concatenate([h[i] for h in self._held])
                                    for i in range(4))
            self._held.clear()
            q0 = np.asarray(initial_attitude(accel, self.rate_hz), float)
            start = still_start(gyro, accel, self.rate_hz, self.align_s)
            b0, b0_sigma = (np.zeros(3), None) if start is None else start
            _init_state(gyro[0], accel[0], self.coef, q0, np.asarray(b0, float),
                        initial_variance(self.settings, b0_sigma), self.state)
            self.started = True
        n = len(t)
        if n == 0:
            return np.zeros((0, 4)), t
        out = np.empty((n, OUT_COLUMNS))
        _run(gyro, accel, t, temp, self.coef, t[1] - t[0] if n > 1 else 1.0 / self.rate_hz,
             self.temp_al, self.tempco2, self.state, out)
        last = out[-1]
        self.bias = last[4:7].copy()
        self.bias_sigma = np.sqrt(np.maximum(last[7:10], 0.0))
        self.at_rest = bool(last[10])
        self.turning = bool(last[11])
        return out[:, 0:4], t

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before a capture needs them."""
        LiveAttitude(self.rate_hz, self.settings, align_s=2 / self.rate_hz).update(
            np.zeros((4, 3)), np.tile([0.0, 0.0, 9.8], (4, 1)), np.arange(4) / self.rate_hz,
            np.full(4, 25.0))
