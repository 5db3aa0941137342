"""Facts of the MPU-6050 that every part of imucal shares (datasheet PS-MPU-6000A rev 3.4,
register map RM-MPU-6000A rev 4.2).

Units: accelerometer ranges in g0, gyro ranges in deg/s, sensitivities in LSB per unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from imucal.errors import ImucalError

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
OPERATING_TEMPERATURE_C = (-40.0, 85.0)
"""The operating temperature range, °C (datasheet)."""

WHO_AM_I_VALUE = 0x68
DEFAULT_ADDRESS = 0x68

FIFO_BYTES = 1024
"""FIFO size of the MPU-6050 (73 whole 14-byte samples; 1024 is not a multiple of 14)."""

SETTLE_S = 0.1
"""Wait after wake before sampling counts: the gyro needs ≈ 30 ms to settle (product spec: gyro
start-up time), the Linux inv_mpu6050 driver waits 100 ms; the first samples after it are still
discarded (``SETTLE_DISCARD``)."""
SETTLE_DISCARD = 1
"""Samples dropped at the start of a capture, as the Linux driver drops the first gyro sample."""


@dataclass(frozen=True)
class Chip:
    """A chip that answers WHO_AM_I like an MPU-6050 or a register-compatible relative."""

    who_am_i: int
    name: str
    fifo_bytes: int = FIFO_BYTES
    differs: str = ""
    """What differs from the MPU-6050 register map as imucal uses it ("" if nothing): the
    capture warns with it."""


_MPU6500_FAMILY = ("its FIFO holds 512 bytes (36 samples: it fills twice as fast), the "
                   "accelerometer low-pass filter is set in ACCEL_CONFIG2 (0x1D), not by --dlpf "
                   "(it stays at the reset default, about 218 Hz), and its temperature scale is "
                   "333.87 LSB/°C from 21 °C, not 340 LSB/°C from 36.53 °C")

COMPATIBLE_CHIPS: dict[int, Chip] = {c.who_am_i: c for c in (
    Chip(0x68, "MPU-6050"),  # also MPU-6000 and MPU-9150 (the same die)
    Chip(0x69, "MPU-6050 (clone)", differs="it answers 0x69 (WHO_AM_I bit 0 set), which genuine "
         "chips never do; its register map is assumed to be the MPU-6050's"),
    Chip(0x72, "MPU-6050 (clone)", differs="it answers 0x72, not an InvenSense value; its "
         "register map is assumed to be the MPU-6050's"),
    Chip(0x70, "MPU-6500", 512, _MPU6500_FAMILY),
    Chip(0x71, "MPU-9250", 512, _MPU6500_FAMILY),
    Chip(0x73, "MPU-9255", 512, _MPU6500_FAMILY),
    Chip(0x98, "ICM-20689 (or a clone answering 0x98)", 512, _MPU6500_FAMILY),
)}
"""WHO_AM_I values imucal records from, with the chip's name (the Linux inv_mpu6050 driver's
WHOAMI table for the InvenSense parts; 0x69 and 0x72 are values reported for GY-521 clones)."""

OTHER_CHIPS = {0x74: "MPU-6515", 0xAF: "ICM-20608", 0xAE: "ICM-20608-D", 0xA6: "ICM-20609",
               0x11: "ICM-20600", 0x12: "ICM-20602", 0x20: "ICM-20690", 0xA9: "IAM-20680",
               0x78: "MPU-6880", 0xEA: "ICM-20948", 0x00: "nothing (SDA stuck low?)",
               0xFF: "nothing (SDA floating? no pull-ups?)"}
"""WHO_AM_I values of chips imucal does not record from (named in the refusal)."""


def identify_chip(who_am_i: int, where: str) -> Chip:
    """The chip answering ``who_am_i``; an ImucalError naming what was read otherwise."""
    chip = COMPATIBLE_CHIPS.get(who_am_i)
    if chip is not None:
        return chip
    known = OTHER_CHIPS.get(who_am_i)
    what = f" ({known})" if known else ""
    accepted = ", ".join(f"{hex(c.who_am_i)} {c.name}" for c in COMPATIBLE_CHIPS.values())
    raise ImucalError(f"{where} answers WHO_AM_I = {hex(who_am_i)}{what}: not an MPU-6050 or a "
                      f"compatible chip (accepted: {accepted}); check the wiring (SDA/SCL) and "
                      "--address")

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


ACCEL_OUTPUT_RATE_HZ = 1000.0
"""The accelerometer's output rate: at higher sample rates (DLPF_CFG 0 or 7, SMPLRT_DIV < 7) the
FIFO repeats each accelerometer value until the next 1 kHz update."""


def accel_repeat_note(dlpf_cfg: int, smplrt_div: int) -> str:
    """What to tell the user about the accelerometer at this rate ("" at 1 kHz or below)."""
    rate = sample_rate_hz(dlpf_cfg, smplrt_div)
    if rate <= ACCEL_OUTPUT_RATE_HZ:
        return ""
    return (f"at {rate:g} Hz the accelerometer repeats its samples (its output rate is 1 kHz); "
            "gyro and temperature are sampled at the full rate")


MIN_RATE_HZ = 1000.0 / 256
"""The slowest sample rate an MPU-6050 runs at: 1 kHz gyro output / (1 + SMPLRT_DIV 255)
≈ 3.9 Hz."""


def check_sample_rate(rate_hz: float, dlpf_cfg: int | None = None,
                      limit_hz: float | None = None, limit_reason: str = "") -> None:
    """Refuse a sample rate the MPU-6050 cannot run at (every command's ``--rate``: capture's
    sources and the simulator alike): from :data:`MIN_RATE_HZ` to the gyro output rate of
    ``dlpf_cfg`` (8 kHz with DLPF_CFG 0, 1 kHz otherwise; 8 kHz when the DLPF is not known),
    or to ``limit_hz`` where the source itself is no faster (``limit_reason`` says why: the
    simulator's ceiling is worded as the simulator's, never as a DLPF_CFG that would not lift
    it)."""
    hi = 8000.0 if dlpf_cfg is None else gyro_output_rate_hz(dlpf_cfg)
    why = ("the MPU-6050's rates" if dlpf_cfg is None else
           "the MPU-6050's rates with DLPF_CFG 0" if hi > 1000.0 else
           f"the MPU-6050's rates with DLPF_CFG {dlpf_cfg}; DLPF_CFG 0 allows up to 8000 Hz")
    if limit_hz is not None and limit_hz <= hi:
        hi, why = limit_hz, limit_reason
    if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= hi):
        raise ImucalError(f"--rate {rate_hz:g} is out of range: it must be between "
                          f"{MIN_RATE_HZ:.4g} (1 kHz / 256) and {hi:g} Hz ({why})")


def divider_for_rate(rate_hz: float, dlpf_cfg: int) -> int:
    """The SMPLRT_DIV (0..255) whose sample rate is closest to ``rate_hz``."""
    div = round(gyro_output_rate_hz(dlpf_cfg) / rate_hz) - 1
    return int(min(255, max(0, div)))
