"""The quaternion filter's settings for calibrated samples: the one place `imucal fuse` (the
`quaternion` method and the smoother's bias, analysis/fuse.py) and the live attitude
(live/attitude.py, fed by `capture --live` and `replay --live`) take them from, so that the
live view and `fuse --method quaternion --calibration` agree on calibrated samples
(docs/live-view.md).

Below both: it knows the filter's settings (algo/attitude/quaternion_filter.py) and what a
calibration applied to samples says of them (the notes of io/calibration_file.py), nothing of
fuse's methods nor of the live view.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from imucal import mpu6050
from imucal.algo.attitude.quaternion_filter import (
    METHOD_QUATERNION,
    QuaternionFilterSettings,
    calibrated_anchors,
)

if TYPE_CHECKING:
    from imucal.io.imu_data import ImuData


@dataclass(frozen=True)
class CalibrationApplied:
    """What a calibration applied to the samples tells their attitude filter.

    ``calibrated``: a calibration was applied (the tilt anchors' sensor errors are then what it
    leaves); ``gyro_matrix_sigma``: its gyro matrix 1σ (3×3, None when it gives none: the
    fixed residual is taken); ``temperature_model``: its temperature model corrected every
    sample within the model's valid range (the bias's temperature bound is then what a model
    leaves)."""

    calibrated: bool = False
    gyro_matrix_sigma: np.ndarray | None = None
    temperature_model: bool = False

    @classmethod
    def of(cls, data: ImuData) -> CalibrationApplied:
        """As ``data``'s notes say (:func:`imucal.io.calibration_file.apply_calibration` adds
        them; the temperature model's only when its temperatures were within its range)."""
        from imucal.io.calibration_file import CALIBRATION_APPLIED, TEMPERATURE_MODEL_APPLIED

        return cls(CALIBRATION_APPLIED in data.notes, data.gyro_matrix_sigma,
                   TEMPERATURE_MODEL_APPLIED in data.notes and data.temp is not None)


NONE_APPLIED = CalibrationApplied()


def after_calibration(qs: QuaternionFilterSettings, applied: CalibrationApplied,
                      notes: list[str] | None = None) -> QuaternionFilterSettings:
    """``qs`` with the tilt anchors' gyro matrix and accelerometer direction errors narrowed
    to a calibration's residual when one was applied (finding T9-12) — the gyro's from the
    calibration's own matrix 1σ when it gives one, else the fixed
    ``level_gyro_scale_calibrated_sigma`` — and the bound of the bias's temperature coefficient
    narrowed to what a temperature model leaves (``bias_tempco_tempcal_dps_per_c``) when the
    calibration's model corrected every sample within its valid range
    (docs/temperature-calibration.md); as given otherwise (no model, or samples outside its
    range, where it is clamped). ``notes`` gets what it says."""
    if applied.calibrated:  # the tilt anchors' sensor errors: what is left
        qs = calibrated_anchors(qs, applied.gyro_matrix_sigma)
    if not applied.temperature_model:
        return qs
    if notes is not None:
        notes.append(f"temperature model applied: the gyro's remaining temperature coefficient "
                     f"is taken within ±{qs.bias_tempco_tempcal_dps_per_c:g} deg/s/°C (the "
                     f"datasheet's ±{qs.bias_tempco_dps_per_c:g} without one)")
    return replace(qs, bias_tempco_dps_per_c=qs.bias_tempco_tempcal_dps_per_c)


def quaternion_settings(applied: CalibrationApplied = NONE_APPLIED,
                        tau_s: float = METHOD_QUATERNION.tau_s,
                        gravity_mps2: float = mpu6050.G0, notes: list[str] | None = None
                        ) -> QuaternionFilterSettings:
    """The `quaternion` method's filter settings for samples a calibration left as
    ``applied`` says: METHOD_QUATERNION at ``tau_s`` and ``gravity_mps2``, then
    :func:`after_calibration`."""
    return after_calibration(replace(METHOD_QUATERNION, tau_s=tau_s, gravity_mps2=gravity_mps2),
                             applied, notes)
