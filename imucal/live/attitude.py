"""The live attitude: the `quaternion` method of `imucal fuse` (quaternion_filter.py) run
sample by sample or chunk by chunk, its whole state carried between calls.

The offline function starts its low-passes, detectors, strapdown and bias covariance afresh
at every call, so it cannot be fed 10-sample chunks; its loop, quaternion_filter._run, keeps
that whole state in one array, which here persists between calls (the same compiled loop, not
a copy of it; the temperature's term comes from quaternion_filter.temperature_offset_chunk,
its low-pass carried between calls too). Fed in chunks of any size, :class:`LiveAttitude`
gives, sample for sample, the attitude ``imucal fuse --method quaternion`` gives on the whole
recording: the same start attitude (mean tilt of the first 0.5 s), the same initial alignment
(``still_start``: when the first second is still, its mean gyro reading and σ start the bias),
the same temperature term of the bias estimate, and on calibrated samples the same tilt
anchors (:meth:`LiveAttitude.for_data` and ``for_calibration`` take their settings where fuse
does, imucal/filter_settings.py). tests/test_live.py keeps the two equal. It holds
back the first second to find that start, as the offline method does, and emits those
attitudes once it has them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from imucal.algo.attitude.offline_bias import still_start
from imucal.algo.attitude.quaternion_filter import (
    METHOD_QUATERNION,
    STATE_SIZE,
    QuaternionCoefficients,
    QuaternionFilterSettings,
    _init_state,
    _run,
    initial_variance,
    start_accel,
    temperature_offset_chunk,
)
from imucal.algo.attitude.tilt import initial_attitude
from imucal.filter_settings import NONE_APPLIED, CalibrationApplied, quaternion_settings

if TYPE_CHECKING:
    from imucal.io.imu_data import ImuData

_NO_FIXED_BIAS = np.zeros((1, 3))
"""quaternion_filter._run's fixed bias, unused here (the live filter estimates it)."""


class LiveAttitude:
    """The quaternion filter as a stream: ``update(gyro, accel, t)`` with N×3 rad/s, N×3 m/s²
    and N times in s returns the attitudes (M×4, scalar first, sensor → world) and their times
    for the samples it can now answer for: nothing until more than ``align_s`` of data has come,
    then everything held back, then each chunk as it comes. ``rate_hz`` is the nominal rate: it
    sets the coefficients (the offline filter takes them from the median interval) and the
    length of the alignment."""

    def __init__(self, rate_hz: float, settings: QuaternionFilterSettings = METHOD_QUATERNION,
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
        self.temp_state = np.zeros(3)
        """The temperature low-pass's state (temperature_offset_chunk)."""
        dt = 1.0 / self.rate_hz  # quaternion_filter.temperature_offset, per sample
        self.temp_al = dt / (settings.temperature_tau_s + dt)
        self.use_temp = settings.bias_tempco_dps_per_c > 0
        self._held: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._held_n = 0
        self.started = False
        self.bias = np.zeros(3)
        """The latest gyro bias estimate, rad/s."""
        self.bias_sigma = np.zeros(3)
        self.at_rest = False
        self.turning = False
        self.start_bias: np.ndarray | None = None
        """The mean gyro of a still start (``still_start``: the initial bias, rad/s), once the
        filter has started; None before, or when it did not start still."""

    @classmethod
    def for_data(cls, data: ImuData, align_s: float = 1.0) -> LiveAttitude:
        """The live filter for samples such as ``data``'s (an ImuData, a calibration applied
        to it or not), at ``data.rate_hz``: the settings ``fuse --method quaternion`` takes for
        them (:func:`imucal.filter_settings.quaternion_settings` of what its notes say: after a
        calibration, the tilt anchors' remaining sensor errors are the calibration's, its gyro
        matrix 1σ among them, and a temperature model narrows the bias's temperature bound),
        the one place that decides them."""
        return cls.for_calibration(data.rate_hz, CalibrationApplied.of(data), align_s)

    @classmethod
    def for_calibration(cls, rate_hz: float, applied: CalibrationApplied = NONE_APPLIED,
                        align_s: float = 1.0) -> LiveAttitude:
        """The live filter at ``rate_hz`` for samples a calibration left as ``applied`` says
        (the live view's, which corrects each chunk as it comes), with the settings
        ``fuse --method quaternion`` takes for such samples (:meth:`for_data`)."""
        return cls(rate_hz, quaternion_settings(applied), align_s)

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
            if self.use_temp and bool(np.all(np.isfinite(temp))):
                # a temperature from the start: the bias is b + c·θ, its drift the gyro's own
                # (quaternion_filter.uses_temperature, as offline)
                self.coef = QuaternionCoefficients.from_settings(
                    self.settings, np.arange(3) / self.rate_hz, temperature=True).as_array()
            q0 = np.asarray(initial_attitude(accel, self.rate_hz), float)
            start = still_start(gyro, accel, self.rate_hz, self.align_s)
            b0, b0_sigma = (np.zeros(3), None) if start is None else \
                (start.bias_rad_s, start.sigma_rad_s)
            self.start_bias = None if start is None else np.array(start.bias_rad_s, float)
            _init_state(gyro[0], start_accel(accel, t), self.coef, q0, np.asarray(b0, float),
                        initial_variance(self.settings, b0_sigma), b0_sigma is not None,
                        self.state)
            self.started = True
        n = len(t)
        if n == 0:
            return np.zeros((0, 4)), t
        theta = np.empty(n)
        temperature_offset_chunk(temp, self.temp_al, self.use_temp, self.temp_state, theta)
        q = np.empty((n, 4))
        b = np.empty((n, 3))
        p = np.empty((n, 3))
        rest = np.zeros(n, np.bool_)
        turn = np.zeros(n, np.bool_)
        _run(gyro, accel, t, theta, _NO_FIXED_BIAS, False, self.coef,
             t[1] - t[0] if n > 1 else 1.0 / self.rate_hz, self.state, q, b, p, rest, turn)
        self.bias = b[-1].copy()
        self.bias_sigma = np.sqrt(np.maximum(p[-1], 0.0))
        self.at_rest = bool(rest[-1])
        self.turning = bool(turn[-1])
        return q, t

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before a capture needs them."""
        LiveAttitude(self.rate_hz, self.settings, align_s=2 / self.rate_hz).update(
            np.zeros((4, 3)), np.tile([0.0, 0.0, 9.8], (4, 1)), np.arange(4) / self.rate_hz,
            np.full(4, 25.0))
