"""Facts of the MPU-6050 that every part of imucal shares (datasheet PS-MPU-6000A rev 3.4,
register map RM-MPU-6000A rev 4.2).

Units: accelerometer ranges in g0, gyro ranges in deg/s, sensitivities in LSB per unit.
"""

from __future__ import annotations

import math

G0 = 9.80665
"""Standard gravity in m/s² (the unit "g" of the datasheet); local gravity is a calibration input."""

ACCEL_SENSITIVITY = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
"""LSB per g0 for each full-scale range (AFS_SEL 0..3), keyed by the range in g."""

GYRO_SENSITIVITY = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
"""LSB per deg/s for each full-scale range (FS_SEL 0..3), keyed by the range in deg/s."""

ACCEL_RANGES = tuple(ACCEL_SENSITIVITY)
GYRO_RANGES = tuple(GYRO_SENSITIVITY)

# DLPF_CFG 0..6: (accel bandwidth Hz, accel delay ms, gyro bandwidth Hz, gyro delay ms, gyro Fs kHz)
DLPF_TABLE = {
    0: (260.0, 0.0, 256.0, 0.98, 8.0),
    1: (184.0, 2.0, 188.0, 1.9, 1.0),
    2: (94.0, 3.0, 98.0, 2.8, 1.0),
    3: (44.0, 4.9, 42.0, 4.8, 1.0),
    4: (21.0, 8.5, 20.0, 8.3, 1.0),
    5: (10.0, 13.8, 10.0, 13.4, 1.0),
    6: (5.0, 19.0, 5.0, 18.6, 1.0),
}

TEMP_SENSITIVITY = 340.0
"""LSB per °C of the temperature sensor."""
TEMP_OFFSET_C = 36.53
"""°C at raw temperature 0."""

WHO_AM_I_VALUE = 0x68
DEFAULT_ADDRESS = 0x68

ACCEL_NOISE_DENSITY_UG = 400.0
"""Datasheet accelerometer noise density, µg/√Hz."""
GYRO_NOISE_DENSITY_DPS = 0.005
"""Datasheet gyro rate noise density, deg/s/√Hz."""


def accel_scale(range_g: int) -> float:
    """m/s² per LSB at the nominal sensitivity of ``range_g`` (2, 4, 8 or 16)."""
    return G0 / ACCEL_SENSITIVITY[int(range_g)]


def gyro_scale(range_dps: int) -> float:
    """rad/s per LSB at the nominal sensitivity of ``range_dps`` (250, 500, 1000 or 2000)."""
    return math.radians(1.0) / GYRO_SENSITIVITY[int(range_dps)]


def temperature_c(raw):
    """Temperature in °C from the raw TEMP_OUT value (scalar or array)."""
    return raw / TEMP_SENSITIVITY + TEMP_OFFSET_C


def gyro_output_rate_hz(dlpf_cfg: int) -> float:
    """Gyro output rate before the sample-rate divider, Hz (8 kHz with DLPF 0 or 7, else 1 kHz)."""
    return 8000.0 if dlpf_cfg in (0, 7) else 1000.0


def sample_rate_hz(dlpf_cfg: int, smplrt_div: int) -> float:
    """Sample rate = gyro output rate / (1 + SMPLRT_DIV), Hz."""
    return gyro_output_rate_hz(dlpf_cfg) / (1 + smplrt_div)


def divider_for_rate(rate_hz: float, dlpf_cfg: int) -> int:
    """The SMPLRT_DIV (0..255) whose sample rate is closest to ``rate_hz``."""
    div = round(gyro_output_rate_hz(dlpf_cfg) / rate_hz) - 1
    return int(min(255, max(0, div)))
