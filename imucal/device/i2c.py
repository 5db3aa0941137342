"""A register-level MPU-6050 driver on an smbus2-style bus (Linux /dev/i2c-N): reset, wake and
settling, configuration, FIFO enable, FIFO count + burst reads, overflow recovery with the loss
counted on the chip's sample clock, and a check that the bus can carry the rate
(docs/serial-protocol.md, "Linux I2C").

What the chip does and this driver relies on (register map RM-MPU-6000A rev 4.2):

- the FIFO holds whole 14-byte samples until it is full; then every new sample overwrites the
  oldest *bytes*, so the FIFO loses its 14-byte alignment and the overflow flag is raised — also
  while a burst is being read, so a burst is only known good when INT_STATUS reads clean *after*
  it;
- INT_STATUS.FIFO_OFLOW is cleared by reading INT_STATUS, not by FIFO_RESET: after every reset the
  driver reads it once, or a flag raised just before the reset would throw away the next good
  burst;
- FIFO_COUNT is latched when its high byte is read: both bytes are read in one transfer;
- reading an empty FIFO repeats the last byte: the driver reads no more than the count says.

The bus object needs ``read_byte_data``, ``write_byte_data`` and ``read_i2c_block_data``
(smbus2.SMBus has them; tests pass a register-level emulator).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError

SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG = 0x19, 0x1A, 0x1B, 0x1C
FIFO_EN, INT_STATUS, USER_CTRL, PWR_MGMT_1 = 0x23, 0x3A, 0x6A, 0x6B
FIFO_COUNTH, FIFO_R_W, WHO_AM_I = 0x72, 0x74, 0x75
FIFO_OFLOW_INT = 0x10
FIFO_ALL = 0xF8  # TEMP, XG, YG, ZG, ACCEL: 14 bytes per sample in register order
SAMPLE_BYTES = 14
FIFO_SIZE = mpu6050.FIFO_BYTES
BLOCK = 28  # SMBus blocks are at most 32 bytes: two samples a block
AFS = {2: 0, 4: 1, 8: 2, 16: 3}
FS = {250: 0, 500: 1, 1000: 2, 2000: 3}
MARGIN_SAMPLES = 2
"""Samples kept free in the FIFO besides those that arrive while a burst is read (the Linux
inv_mpu6050 driver resets when the count comes within two samples of full)."""
USABLE_FRACTION = 0.9
"""Share of the measured bus capacity a capture may use (count and status reads take the rest)."""


@dataclass
class Burst:
    raw: np.ndarray
    """N×7 int16 in register order (accel x y z, temperature, gyro x y z)."""
    first_index: int
    """The chip's sample number of ``raw[0]``, counted from the capture's start (an overflow's
    loss is placed on the sample clock: exact when the chip's clock runs with the host's)."""
    lost: int = 0
    """Samples lost just before this burst (the FIFO overflowed or nearly did and was reset)."""
    reason: str = ""


class SampleClock:
    """The chip's sample clock seen from the host's: tick(k), when sample k was taken, is
    line(k) + phase with line(k) = t_line + (k - k_line) period. Every FIFO count bounds the
    tick of the newest sample in it (taken before the count ended, the next one after it
    began); the bounds narrow the phase down. The period starts nominal and is re-fitted every
    1000 samples from how the phase moved (the chip's clock is not the host's); bounds that
    contradict each other start again from the newest. Times in ns."""

    FIT_SAMPLES = 1000

    def __init__(self, period_ns: float) -> None:
        self.period = period_ns
        self.known = False

    def line(self, k: int) -> float:
        return self.t_line + (k - self.k_line) * self.period

    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    def tick(self, k: int) -> float:
        return self.line(k) + self.mid()

    def observe(self, k: int, lo: float, hi: float) -> None:
        """Sample k was taken at or before ``hi`` and sample k + 1 after ``lo``."""
        if not self.known:
            self.k_line, self.t_line = k, hi
            self.lo, self.hi = lo - self.period - hi, 0.0
            self.k_fit, self.fit_phase = k, self.mid()
            self.known = True
            return
        line = self.line(k)
        lo2, hi2 = lo - self.period - line, hi - line
        self.lo, self.hi = max(self.lo, lo2), min(self.hi, hi2)
        if self.hi < self.lo:  # contradicting: start again from this observation
            self.lo, self.hi = lo2, hi2
        if k - self.k_fit >= self.FIT_SAMPLES:  # the phase moved: the period is off by that
            self.t_line, self.k_line = self.line(k), k
            self.period += (self.mid() - self.fit_phase) / (k - self.k_fit)
            self.k_fit, self.fit_phase = k, self.mid()

    def place(self, lo: float, hi: float) -> int:
        """The sample number whose place on the clock overlaps (lo, hi] most."""
        k0 = self.k_line + int(round((0.5 * (lo + hi) - self.tick(self.k_line)) / self.period))

        def overlap(k: int) -> float:
            base = self.line(k)
            return min(hi, base + self.hi) - max(lo, base + self.lo)

        return max((k0 - 1, k0, k0 + 1), key=overlap)


class Mpu6050:
    """Talks to one MPU-6050 (or a compatible chip) at ``address`` on ``bus``. ``clock`` (ns) and
    ``sleep`` (s) are the host's; tests pass an emulator's."""

    def __init__(self, bus, address: int = mpu6050.DEFAULT_ADDRESS,
                 clock: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.bus = bus
        self.address = address
        self.clock = clock
        self.sleep = sleep
        self.overflows = 0
        self.t_enabled = 0  # host time (ns) the last FIFO_EN write ended (reset_fifo)
        self.chip = mpu6050.COMPATIBLE_CHIPS[mpu6050.WHO_AM_I_VALUE]
        self.rate_hz = 0.0
        self.next_index = 0  # the sample number of the next sample the FIFO hands out
        self.skip = 0

    def _w(self, reg: int, value: int) -> None:
        self.bus.write_byte_data(self.address, reg, value)

    def _r(self, reg: int) -> int:
        return self.bus.read_byte_data(self.address, reg)

    def check(self) -> mpu6050.Chip:
        try:
            who = self._r(WHO_AM_I)
        except OSError as exc:
            raise ImucalError(f"no device answers at I2C address {hex(self.address)} "
                              f"({exc}); check the wiring and --address (0x68 or 0x69)") from None
        self.chip = mpu6050.identify_chip(who, f"the device at I2C address {hex(self.address)}")
        return self.chip

    def configure(self, accel_range_g: int, gyro_range_dps: int, dlpf: int, div: int) -> None:
        self._w(PWR_MGMT_1, 0x80)  # reset
        self.sleep(0.1)
        self._w(PWR_MGMT_1, 0x01)  # wake, clock from the X gyro PLL
        self._w(SMPLRT_DIV, div)
        self._w(CONFIG, dlpf & 0x07)
        self._w(GYRO_CONFIG, FS[gyro_range_dps] << 3)
        self._w(ACCEL_CONFIG, AFS[accel_range_g] << 3)
        self.rate_hz = mpu6050.sample_rate_hz(dlpf, div)
        self.sleep(mpu6050.SETTLE_S)  # the gyro settles after wake
        self.reset_fifo()

    def reset_fifo(self) -> int:
        """Empties the FIFO and restarts it; returns the host time (ns) before which no sample
        taken is in it (and sets :attr:`t_enabled`, before which the sample before the first in
        it was taken)."""
        self._w(FIFO_EN, 0x00)
        self._w(USER_CTRL, 0x04)  # FIFO_RESET
        self._w(USER_CTRL, 0x40)  # FIFO_EN
        t = self.clock()
        self._w(FIFO_EN, FIFO_ALL)
        self.t_enabled = self.clock()
        self._r(INT_STATUS)  # FIFO_RESET leaves the overflow flag: reading clears it
        return t

    def fifo_count(self) -> int:
        hi, lo = self.bus.read_i2c_block_data(self.address, FIFO_COUNTH, 2)  # latched by hi
        return (hi << 8) | lo

    def _read_fifo_bytes(self, todo: int) -> bytes:
        data = bytearray()
        while todo > 0:
            k = min(BLOCK, todo)
            data += bytes(self.bus.read_i2c_block_data(self.address, FIFO_R_W, k))
            todo -= k
        return bytes(data)

    def capacity_hz(self, blocks: int = 8) -> float:
        """Samples per second the bus carries in FIFO bursts, measured (the FIFO is reset after,
        so what the measurement read is never used)."""
        self.reset_fifo()
        t0 = self.clock()
        self._read_fifo_bytes(blocks * BLOCK)
        dt = (self.clock() - t0) * 1e-9
        self.reset_fifo()
        return blocks * BLOCK / SAMPLE_BYTES / dt if dt > 0 else float("inf")

    def start(self, discard: int = mpu6050.SETTLE_DISCARD) -> None:
        """An empty FIFO and sample number 0 from now on; the first ``discard`` samples are
        dropped (the Linux driver drops the first gyro sample after enabling)."""
        self.t_reset = self.reset_fifo()
        self.next_index = 0
        self.t_count = self.t_reset
        self.index_at_count = 0
        self.skip = discard
        self.sample_clock = SampleClock(1e9 / self.rate_hz)

    def _recover(self, reason: str) -> Burst:
        """Resets the FIFO and counts what was lost: the samples the chip took from the next one
        to be handed out up to the first one after the reset, which is polled for and placed on
        the sample clock (or, if that fails, extrapolated from the last good count)."""
        self.overflows += 1
        t_on = self.reset_fifo()
        period = 1e9 / self.rate_hz
        first = None
        prev = t_on
        polls = 0
        # polled at least once: a host held past the time limit right after the reset (a loaded
        # machine) still finds the first sample in the first count
        while polls == 0 or self.clock() - t_on < 3 * period + 5e6:
            polls += 1
            t0 = self.clock()
            count = self.fifo_count()
            t1 = self.clock()
            if count >= SAMPLE_BYTES:
                c = count // SAMPLE_BYTES
                if count % SAMPLE_BYTES == 0 and self.sample_clock.known:
                    # the first new sample came after the previous count began and, c - 1
                    # periods before the newest, before this count ended; the one after the
                    # newest after this count began, the one before the first before the
                    # FIFO_EN write ended (a sample taken during that write is not in the FIFO,
                    # and the first two bounds fit it as well as the next one;
                    # docs/serial-protocol.md)
                    lo = max(prev, t0 - c * period)
                    hi = min(t1 - (c - 1) * period, self.t_enabled + period)
                    first = self.sample_clock.place(lo, hi)
                    self.sample_clock.observe(first + c - 1, lo + c * period, t1)
                break
            prev = t0
        if first is None:
            produced = self.index_at_count + int(round((t_on - self.t_count) * 1e-9 *
                                                       self.rate_hz))
            first = produced
        lost = max(0, first - self.next_index)
        self.next_index += lost
        self.t_count, self.index_at_count = t_on, self.next_index
        return Burst(np.zeros((0, 7), np.int16), self.next_index, lost, reason)

    def read_fifo(self) -> Burst:
        """The whole samples in the FIFO, never misaligned ones: a burst during which the FIFO
        overflowed is discarded with the FIFO reset, and its samples count as lost."""
        t0 = self.clock()
        count = self.fifo_count()
        t1 = self.clock()
        if count >= self.chip.fifo_bytes or count % SAMPLE_BYTES:
            return self._recover("FIFO overflow")
        n = count // SAMPLE_BYTES
        self.t_count = (t0 + t1) // 2
        self.index_at_count = self.next_index + n
        if n:  # the newest sample was taken before the count ended, the next one after it began
            self.sample_clock.observe(self.next_index + n - 1, t0, t1)
        # what arrives while n samples are read must still fit
        per_sample_s = (t1 - t0) * 1e-9 / 5 * (SAMPLE_BYTES + 3 * SAMPLE_BYTES / BLOCK)
        arriving = int(n * per_sample_s * self.rate_hz) + 1
        if count + (arriving + MARGIN_SAMPLES) * SAMPLE_BYTES > self.chip.fifo_bytes:
            return self._recover("FIFO overflow (nearly full: reset before it wrapped)")
        data = self._read_fifo_bytes(n * SAMPLE_BYTES)
        if self._r(INT_STATUS) & FIFO_OFLOW_INT:  # it overflowed during the burst
            return self._recover("FIFO overflow (during a burst, which was discarded)")
        raw = np.frombuffer(data, ">i2").reshape(-1, 7).astype(np.int16)
        first = self.next_index
        self.next_index += n
        if self.skip:
            k = min(self.skip, n)
            self.skip -= k
            raw, first = raw[k:], first + k
        return Burst(raw, first)
