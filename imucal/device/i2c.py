"""A register-level MPU-6050 driver on an smbus2-style bus (Linux /dev/i2c-N): reset, wake,
configuration, FIFO enable, FIFO count + burst reads, overflow recovery.

The bus object needs ``read_byte_data``, ``write_byte_data`` and ``read_i2c_block_data``
(smbus2.SMBus has them; tests pass a register-level emulator).
"""

from __future__ import annotations

import time

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError

SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG = 0x19, 0x1A, 0x1B, 0x1C
FIFO_EN, INT_STATUS, USER_CTRL, PWR_MGMT_1 = 0x23, 0x3A, 0x6A, 0x6B
FIFO_COUNTH, FIFO_R_W, WHO_AM_I = 0x72, 0x74, 0x75
FIFO_OFLOW_INT = 0x10
FIFO_ALL = 0xF8  # TEMP, XG, YG, ZG, ACCEL: 14 bytes per sample in register order
SAMPLE_BYTES = 14
FIFO_SIZE = 1024
AFS = {2: 0, 4: 1, 8: 2, 16: 3}
FS = {250: 0, 500: 1, 1000: 2, 2000: 3}


class Mpu6050:
    """Talks to one MPU-6050 at ``address`` on ``bus``."""

    def __init__(self, bus, address: int = mpu6050.DEFAULT_ADDRESS) -> None:
        self.bus = bus
        self.address = address
        self.overflows = 0

    def _w(self, reg: int, value: int) -> None:
        self.bus.write_byte_data(self.address, reg, value)

    def _r(self, reg: int) -> int:
        return self.bus.read_byte_data(self.address, reg)

    def check(self) -> int:
        try:
            who = self._r(WHO_AM_I)
        except OSError as exc:
            raise ImucalError(f"no device answers at I2C address {hex(self.address)} "
                              f"({exc}); check the wiring and --address (0x68 or 0x69)") from None
        if who not in (0x68, 0x69, 0x72):  # 0x72: common MPU-6050 clones
            raise ImucalError(f"the device at {hex(self.address)} answers WHO_AM_I = {hex(who)}, "
                              "not an MPU-6050 (0x68); is it another sensor (MPU-6500: 0x70, "
                              "MPU-9250: 0x71)?")
        return who

    def configure(self, accel_range_g: int, gyro_range_dps: int, dlpf: int, div: int) -> None:
        self._w(PWR_MGMT_1, 0x80)  # reset
        time.sleep(0.1)
        self._w(PWR_MGMT_1, 0x01)  # wake, clock from the X gyro PLL
        self._w(SMPLRT_DIV, div)
        self._w(CONFIG, dlpf & 0x07)
        self._w(GYRO_CONFIG, FS[gyro_range_dps] << 3)
        self._w(ACCEL_CONFIG, AFS[accel_range_g] << 3)
        self.reset_fifo()

    def reset_fifo(self) -> None:
        self._w(FIFO_EN, 0x00)
        self._w(USER_CTRL, 0x04)  # FIFO_RESET
        self._w(USER_CTRL, 0x40)  # FIFO_EN
        self._w(FIFO_EN, FIFO_ALL)

    def fifo_count(self) -> int:
        hi = self._r(FIFO_COUNTH)
        lo = self._r(FIFO_COUNTH + 1)
        return (hi << 8) | lo

    def read_fifo(self) -> tuple[np.ndarray, bool]:
        """All whole samples in the FIFO (N×7 int16, register order) and whether it overflowed
        (then it was reset and the samples in it are lost)."""
        if self._r(INT_STATUS) & FIFO_OFLOW_INT:
            self.overflows += 1
            self.reset_fifo()
            return np.zeros((0, 7), np.int16), True
        n = self.fifo_count() // SAMPLE_BYTES
        data = bytearray()
        todo = n * SAMPLE_BYTES
        while todo > 0:
            k = min(28, todo)  # SMBus blocks are at most 32 bytes: two samples a block
            data += bytes(self.bus.read_i2c_block_data(self.address, FIFO_R_W, k))
            todo -= k
        raw = np.frombuffer(bytes(data), ">i2").reshape(-1, 7).astype(np.int16)
        return raw, False
