"""Saturation the output counts do not show: clipping before the DLPF (docs/conventions.md,
"Saturation"), worded for info, calibrate and fuse."""

from __future__ import annotations

from imucal import mpu6050
from imucal.algo.hidden_clipping import NEAR_RANGE_FRACTION, HiddenClipping, hidden_clipping
from imucal.io.imu_data import ImuData

_AXES = ("ax", "ay", "az", "gx", "gy", "gz")


def clipping_check(data: ImuData) -> HiddenClipping | None:
    """:func:`~imucal.algo.hidden_clipping.hidden_clipping` of ``data``; None when its ranges
    or its DLPF setting are not known (a CSV in SI units, a flight log or its import)."""
    cfg = data.config
    if cfg is None or cfg.dlpf_cfg < 0 or not cfg.accel_range_g:  # -1: unknown
        return None
    return hidden_clipping(data.accel, data.gyro, data.rate_hz, cfg.accel_range_g,
                           cfg.gyro_range_dps or None, mpu6050.G0)


def hidden_clipping_warning(data: ImuData, check: HiddenClipping | None = None) -> str | None:
    """The warning when ``data`` may have clipped before its low-pass (``check``: its
    :func:`clipping_check`, if already made); None when nothing suggests it."""
    check = clipping_check(data) if check is None else check
    if check is None or not check.possible:
        return None
    cfg = data.config
    assert cfg is not None  # clipping_check gave a result
    parts = []
    near = [(_AXES[k], int(c)) for k, c in enumerate(check.near_range) if c]
    if near:
        parts.append(", ".join(f"{c:,} samples on {a}" for a, c in near)
                     + f" within {NEAR_RANGE_FRACTION:.0%} of the full-scale range")
    if check.mean_pulled_down:
        assert check.mean_shift_g is not None and check.vibrating_mean_g is not None
        parts.append(f"the accelerometer's mean magnitude while vibrating is "
                     f"{-check.mean_shift_g:.3f} g below that at rest "
                     f"({check.vibrating_mean_g:.3f} against {check.rest_mean_g:.3f} g), the "
                     "rectified mean of a vibration clipped at the range")
    wider = [opt for opt, hit in (
        ("--accel-range", check.near_range[:3].any() or check.mean_pulled_down),
        ("--gyro-range", check.near_range[3:].any())) if hit]
    return (f"{data.name}: the signal may have clipped before the low-pass (±{cfg.accel_range_g} g"
            f", ±{cfg.gyro_range_dps} deg/s, DLPF_CFG {cfg.dlpf_cfg}): " + "; ".join(parts)
            + ". The DLPF filters after the ADC, so its output stays inside the range when the "
            "input clipped (no count at ±32767 shows it) and keeps a shifted mean; record with "
            f"a wider {' and '.join(wider)}"
            + (" or damp the vibration" if check.mean_pulled_down else ""))
