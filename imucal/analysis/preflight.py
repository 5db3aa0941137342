"""`imucal calibrate --method preflight` as a library call: the thesis' pre-flight gyro bias
calibration (:mod:`imucal.algo.attitude.preflight`) on a session of the system standing still
before take-off (motors idling allowed), giving a calibration file whose gyro bias is replaced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from imucal.algo import gravity as grav
from imucal.algo import quaternion as quat
from imucal.algo.attitude.offline_bias import rest_mask
from imucal.algo.attitude.preflight import (
    DEFAULT_PREFLIGHT,
    PreflightSettings,
    loop_response,
    preflight_loop,
    sensor_drift,
)
from imucal.algo.attitude.tilt import initial_attitude
from imucal.analysis.calibrate_settings import check_latitude
from imucal.errors import ImucalError
from imucal.io.calibration_file import Calibration, to_json, with_units
from imucal.io.imu_data import ImuData
from imucal.mpu6050 import G0

MIN_STILL_FRACTION = 0.9
MIN_SECONDS = 10.0


@dataclass
class PreflightResult:
    residual_bias: np.ndarray
    """Gyro bias of the samples as given (after the base calibration), sensor frame, rad/s."""
    sigma: np.ndarray
    """1σ of residual_bias, rad/s."""
    bias: np.ndarray
    """The calibration file's new gyro bias (in the measured units' frame), rad/s."""
    up: np.ndarray
    """World up in the sensor frame while standing."""
    seconds: float
    still_fraction: float
    t: np.ndarray
    """Times of the loop's drift estimate over time (decimated), s."""
    drift: np.ndarray
    """The loop's horizontal drift estimate over time (sensor frame, rad/s, decimated)."""
    earth_rate: str
    base: Calibration | None
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    """What the user should act on (no base calibration given …), worded; stderr and --json
    "warnings" (docs/conventions.md §3)."""
    temperature_c: float | None = None
    """The temperature at the end (5 s mean), where the bias holds, °C."""
    temperature_change_c: float | None = None
    """End minus start (5 s means), °C."""
    sigma_parts: dict[str, np.ndarray] = field(default_factory=dict)
    """What σ holds (rad/s, per axis): noise, wander, temperature_slope."""

    def calibration(self) -> Calibration:
        b = self.base
        if b is None:
            return Calibration(np.zeros(3), np.eye(3), self.bias, np.eye(3), G0)
        # the base's temperature model (and its reference temperature) stay: the samples were
        # corrected with it, so the new bias holds at that reference temperature
        return replace(b, gyro_bias=self.bias, details=None)

    def to_json(self) -> dict[str, Any]:
        obj = to_json(self.calibration())
        m_inv = np.linalg.inv(self.calibration().gyro_matrix)
        obj["gyro"]["bias_sigma"] = np.sqrt((m_inv ** 2) @ self.sigma ** 2).tolist()
        obj["preflight"] = {
            "residual_bias": self.residual_bias.tolist(), "sigma": self.sigma.tolist(),
            "seconds": self.seconds, "still_fraction": self.still_fraction,
            "up_in_sensor": self.up.tolist(), "earth_rate": self.earth_rate,
            "holds_at": "the end of the recording (take-off)", "t_s": self.seconds,
            "temperature_c": self.temperature_c,
            "temperature_change_c": self.temperature_change_c,
            "horizontal_axes": "the loop's integral correction at the end, less the loop's "
                               "own error there on the fitted gyro model",
            "vertical_axis": "mean of the gyro along the vertical, moved to the end along "
                             "the fitted temperature slope",
            "sigma_parts": {k: v.tolist() for k, v in self.sigma_parts.items()},
            "drift_over_time": {"t_s": self.t.tolist(), "drift": self.drift.tolist(),
                                "axes": "horizontal only (the loop does not see the vertical)"},
            "notes": self.notes,
        }
        # the units maps again, with gyro.bias_sigma and the preflight object's (it was the
        # string "rad/s", which named seconds and temperatures rad/s too: finding T11-9)
        return with_units(obj)


MIN_TEMP_SLOPE_C = 0.3
"""A temperature range (°C, 5 s means) below which no temperature slope is fitted."""
TEMP_WARNING_C = 0.5
"""A temperature change over the pre-flight (°C) that is warned of."""
BIN_S = 5.0
"""The bins of the wander and slope fits, s."""


@dataclass
class _Wander:
    temp_smooth: np.ndarray | None
    """The temperature, 5 s running mean, °C (None: no temperature)."""
    slope: np.ndarray
    """The gyro bias' temperature slope, rad/s/°C (zeros when not fitted)."""
    slope_sigma: np.ndarray
    q2: np.ndarray
    """The bias' random-walk rate beyond the slope, rad²/s³ per axis."""


def _wander(g: np.ndarray, t: np.ndarray, temp: np.ndarray | None,
            rate_hz: float) -> _Wander:
    """The gyro's slow change over a still recording from bin means (:data:`BIN_S`): a
    temperature slope fitted when the temperature moves (≥ :data:`MIN_TEMP_SLOPE_C`), and the
    random-walk rate of what is left, from the increments of consecutive bins less their
    noise (as calibrate's gyro_bias does with consecutive poses)."""
    from scipy.ndimage import uniform_filter1d

    span = float(t[-1] - t[0])
    width = min(BIN_S, span / 8.0)
    k = np.minimum(((t - t[0]) / width).astype(int), max(1, int(span / width)) - 1)
    nb = int(k.max()) + 1
    cnt = np.bincount(k, minlength=nb).astype(float)
    ok = cnt > 0
    gm = np.stack([np.bincount(k, g[:, j], nb) for j in range(3)], axis=1)[ok] / cnt[ok, None]
    tb = np.bincount(k, t, nb)[ok] / cnt[ok]
    # each bin mean's noise from the difference of its two halves' means (a mean of white
    # noise over a bin varies by a quarter of that difference's square), pooled over the bins
    half = (((t - t[0]) / width) % 1.0 >= 0.5).astype(int)
    kh = 2 * k + half
    ch = np.maximum(np.bincount(kh, minlength=2 * nb).astype(float), 1.0)
    hm = np.stack([np.bincount(kh, g[:, j], 2 * nb) for j in range(3)], axis=1) / ch[:, None]
    both = (np.bincount(kh, minlength=2 * nb).reshape(nb, 2) > 0).all(axis=1)
    hd = (hm[0::2] - hm[1::2])[both]
    noise2 = np.broadcast_to((hd ** 2).mean(axis=0) / 4.0 if len(hd) else np.zeros(3),
                             gm.shape)
    temp_s = None
    slope = np.zeros(3)
    slope_sigma = np.zeros(3)
    resid = gm - gm.mean(axis=0)
    if temp is not None:
        temp_s = uniform_filter1d(np.asarray(temp, float), max(1, int(round(BIN_S * rate_hz))),
                                  mode="nearest")
        th = np.bincount(k, temp_s, nb)[ok] / cnt[ok]
        dth = th - th.mean()
        sxx = float(dth @ dth)
        if th.max() - th.min() >= MIN_TEMP_SLOPE_C and len(th) >= 3:
            slope = dth @ resid / sxx
            resid = resid - dth[:, None] * slope
            s2 = (resid ** 2).sum(axis=0) / (len(th) - 2)
            slope_sigma = np.sqrt(s2 / sxx)
    q2 = np.zeros(3)
    if len(tb) >= 3 and span > 0:
        dm = np.diff(resid, axis=0)
        expected = noise2[1:] + noise2[:-1]
        q2 = np.maximum(0.0, (dm ** 2 - expected).sum(axis=0)) / float(tb[-1] - tb[0])
    return _Wander(temp_s, slope, slope_sigma, q2)


def preflight_calibration(data: ImuData, settings: PreflightSettings = DEFAULT_PREFLIGHT,
                          base: Calibration | None = None,
                          latitude_deg: float | None = None) -> PreflightResult:
    """The gyro bias from a still (or idling) pre-flight session. ``data`` are the samples
    with ``base`` applied already (when given); the result's ``bias`` is base's gyro bias
    corrected by what the loop found."""
    if latitude_deg is not None:
        check_latitude(latitude_deg)
    if data.n < 3 or data.duration_s < MIN_SECONDS:
        raise ImucalError(f"preflight calibration needs at least {MIN_SECONDS:g} s of the system "
                          f"standing still; this session has {data.duration_s:.1f} s: record "
                          f"{MIN_SECONDS:g} s or more with the vehicle still before take-off")
    # still, allowing motor vibration: the rest test on 50 ms averages
    from scipy.ndimage import uniform_filter1d

    w = max(1, int(round(0.05 * data.rate_hz)))
    still = rest_mask(uniform_filter1d(data.gyro, w, axis=0, mode="nearest"),
                      uniform_filter1d(data.accel, w, axis=0, mode="nearest"), data.rate_hz,
                      window_s=1.0, gyro_dps=2.0, acc=0.5)
    frac = float(still.mean())
    if frac < MIN_STILL_FRACTION:
        raise ImucalError(f"preflight calibration needs the system standing still (vibration is "
                          f"fine): only {frac:.0%} of the session is still; record it standing, "
                          f"before take-off, or use --method multi on a pose capture")
    g, a, t = data.gyro, data.accel, data.t
    q, d = preflight_loop(g, a, t, initial_attitude(a, data.rate_hz), settings)
    drift = sensor_drift(q, d)
    up = quat.rotate_inverse(q[-1], np.array([0.0, 0.0, 1.0]))
    wb = _wander(g, t, data.temp, data.rate_hz)
    # for σ, how the loop's end reading weighs the bias over time: its lag behind the end (a
    # ramp's response) and the temperature it holds for (the temperature's response)
    span = float(t[-1] - t[0])
    temp_s = wb.temp_smooth
    x = np.zeros((len(t), 2))
    x[:, 1] = 1e-4 * (t - t[-1]) / span
    if temp_s is not None:
        x[:, 0] = 1e-4 * (temp_s - temp_s[-1])
    r = loop_response(t, a.mean(axis=0), x, settings) / 1e-4
    lag_h = max(0.0, -float(r[1]) * span)
    dtemp_h = float(r[0])  # the loop's temperature minus the end's, °C
    dtemp_v = 0.0 if temp_s is None else float(temp_s.mean() - temp_s[-1])
    lag_v = 0.5 * span
    # the estimate as the method reads it: the loop's horizontal reading at the end (its noise
    # the spread over the last T_max) and the mean gyro along up (its σ with a 0.1 s
    # correlation time)
    tail = t >= t[-1] - min(settings.max_time_constant_s, 0.5 * data.duration_s)
    h_sigma = drift[tail].std(axis=0)
    along = g @ up
    n_eff = max(1.0, len(g) / max(1.0, 0.1 * data.rate_hz))
    v_sigma = float(along.std() / math.sqrt(n_eff))
    read = drift[-1] - up * float(up @ drift[-1]) + up * float(along.mean())
    # ... moved to the end: the same method run without noise on the fitted model of the gyro
    # (its mean, plus the temperature slope times the temperature's change) misses the model's
    # value at the end by what the method itself lags and mixes in (the loop's memory of a
    # warming bias, its attitude turning with the vertical drift, its final tilt); that error
    # is taken out (session 4 T4: the loop's reading was 0.2-1.5 mrad/s off otherwise). The
    # model is run with the recorded accelerometer, not its mean: under rotor vibration the
    # mean of the sample directions the loop aligns with wanders by mrad as the motors beat,
    # the loop's up with it, and the vertical bias (up to 20 deg/s uncalibrated) turns into
    # the horizontal axes by that wander; the model's loop has the same wander and the same
    # vertical bias, so the difference cancels it (finding T9-13: 0.78 mrad/s, 6.9σ, on the
    # y axis of simulated preflight seed 6; tests/test_preflight_vibration_leak.py)
    model = np.broadcast_to(g.mean(axis=0), g.shape)
    if temp_s is not None:
        model = model + (temp_s - temp_s.mean())[:, None] * wb.slope
    qm, dm = preflight_loop(model, a, t, initial_attitude(a, data.rate_hz), settings)
    up_m = quat.rotate_inverse(qm[-1], np.array([0.0, 0.0, 1.0]))
    dr_m = sensor_drift(qm[-1:], dm[-1:])[0]
    own = dr_m + up_m * float(up_m @ model.mean(axis=0)) - model[-1]
    residual = read - own
    notes = []
    earth = "not removed (give --latitude)"
    if latitude_deg is not None:
        omega = grav.earth_rate_enu(latitude_deg)
        residual = residual - up * float(omega[2])
        h = float(math.hypot(omega[0], omega[1]))
        earth = "vertical part removed; horizontal part not (no heading in 6 axes)"
        notes.append(f"the horizontal Earth rate Ω·cos B = {math.degrees(h):.4f} deg/s is in the "
                     "horizontal axes' estimate (its direction needs the heading)")
    # 1σ (README, calibrate --method preflight): the noise of each reading, the bias' wander
    # between what the reading averages and the end (a random walk of rate q² over the lag:
    # q²·lag·2/3, the mean over a span D: q²·D/3), the temperature slope's own error over the
    # temperature moved, and a 0.005 deg/s floor
    u2 = up ** 2
    noise2 = h_sigma ** 2 * (1 - u2) + (v_sigma * up) ** 2
    wander2 = wb.q2 * 2.0 / 3.0 * (lag_h * (1 - u2) + lag_v * u2)
    temp2 = wb.slope_sigma ** 2 * (dtemp_h ** 2 * (1 - u2) + dtemp_v ** 2 * u2)
    sigma = np.sqrt(noise2 + wander2 + temp2 + math.radians(0.005) ** 2)
    m = np.eye(3) if base is None else base.gyro_matrix
    b0 = np.zeros(3) if base is None else base.gyro_bias
    warnings = []
    if base is None:
        warnings.append("no --calibration given: the accelerometer and gyro matrices written are "
                     "the identity; give the calibration file to keep them")
    else:
        from imucal.analysis.board_check import calibrated_bias_warning

        other = calibrated_bias_warning(data, residual)
        if other is not None:  # the file written would keep that board's matrices (session 4 T14)
            warnings.append(other + "; the file written keeps its accelerometer part and gyro "
                            "matrix under the new bias")
    from imucal.analysis.saturation import hidden_clipping_warning

    clipped = hidden_clipping_warning(data)  # idling motors' vibration clipped before the DLPF
    if clipped is not None:
        warnings.append(clipped)
    temp_end: float | None = None
    temp_change: float | None = None
    if temp_s is not None and data.temp is not None:
        n5 = max(1, int(round(BIN_S * data.rate_hz)))
        temp_end = float(np.mean(data.temp[-n5:]))
        temp_change = temp_end - float(np.mean(data.temp[:n5]))
        modelled = base is not None and base.temperature is not None
        if abs(temp_change) >= TEMP_WARNING_C and not modelled:
            warnings.append(
                f"the temperature changed by {temp_change:+.1f} °C during the pre-flight "
                f"(to {temp_end:.1f} °C at the end): the gyro bias moved with it (fitted "
                f"slope {np.round(np.degrees(wb.slope), 4).tolist()} deg/s/°C); the bias given "
                "is the one at the end (take-off) and its σ includes the slope, but it will "
                "keep moving as the board warms in flight; calibrate the temperature "
                "dependence (imucal tempcal) and give that file with --calibration")
    k = max(1, int(math.ceil(len(t) / 200)))
    parts = {"noise": np.sqrt(noise2), "wander": np.sqrt(wander2),
             "temperature_slope": np.sqrt(temp2)}
    return PreflightResult(residual, sigma, b0 + np.linalg.solve(m, residual), up,
                           data.duration_s, frac, t[::k], drift[::k], earth, base, notes,
                           warnings, temp_end, temp_change, parts)
