"""Stand-ins for hardware: an Arduino running the imucal protocol (or a text sketch) behind a
real pseudo-terminal, and a register-level MPU-6050 behind the smbus2 interface."""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import numpy as np

from imucal.device import serial_protocol as sp


class FakeArduino(threading.Thread):
    """Speaks the imucal protocol on the master side of a pty; ``port`` is the slave's path,
    which pyserial opens as it would open /dev/ttyUSB0."""

    def __init__(self, raw: np.ndarray, rate_hz: float = 1000.0, fault=None,
                 vanish_after: int | None = None, text: bool = False, who_am_i: int = 0x68,
                 overflow_at: int | None = None, overflow_lost: int = 0,
                 reset_after: int | None = None, reset_boot_s: float = 0.3,
                 text_temperature: bool = True):
        """``reset_after``: after sending that many samples the board resets (a brown-out):
        silent for ``reset_boot_s``, then back at its default configuration, not streaming,
        its counter and clock at 0, deaf to commands while it boots."""
        super().__init__(daemon=True)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.raw = raw
        self.rate = rate_hz
        self.fault = fault
        self.vanish_after = vanish_after
        self.text = text
        self.text_temperature = text_temperature
        self.who = who_am_i
        self.overflow_at = overflow_at
        self.overflow_lost = overflow_lost
        self.cfg = (2, 250, 3, 9, 0x68)
        self.streaming = text
        self.sent = 0
        self.stop_flag = False
        self.commands: list[str] = []
        self.reset_after = reset_after
        self.reset_boot_s = reset_boot_s
        self.booting_until = 0.0

    def _write(self, data: bytes) -> None:
        if self.fault is not None:
            data = self.fault(data)
        view = memoryview(data)
        while view:
            _, w, _ = select.select([], [self.master], [], 1.0)
            if not w:
                continue
            n = os.write(self.master, view)
            view = view[n:]

    def run(self) -> None:
        buf = b""
        counter = 0
        t_us = 0
        period_us = int(1e6 / self.rate)
        batch = max(1, int(self.rate * 0.005))
        try:
            while not self.stop_flag and self.sent < len(self.raw):
                r, _, _ = select.select([self.master], [], [], 0.0)
                if r:
                    buf += os.read(self.master, 1024)
                    if time.monotonic() < self.booting_until:
                        buf = b""  # the bootloader does not hear the host
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        self._command(line.decode())
                if not self.streaming:
                    time.sleep(0.005)
                    continue
                k = min(batch, len(self.raw) - self.sent)
                if self.vanish_after is not None and self.sent + k > self.vanish_after:
                    k = self.vanish_after - self.sent
                if self.reset_after is not None and self.sent + k > self.reset_after:
                    k = self.reset_after - self.sent
                if k == 0:  # the reset: everything the firmware had is gone
                    self.reset_after = None
                    self.streaming = False
                    self.cfg = (2, 250, 3, 9, 0x68)
                    counter = t_us = 0
                    self.booting_until = time.monotonic() + self.reset_boot_s
                    continue
                rows = self.raw[self.sent:self.sent + k]
                if self.text:
                    temp = 4 if self.text_temperature else 3  # i2cdevlib's sketch: none
                    out = "".join("a/g:\t" + "\t".join(str(int(v)) for v in
                                                      (*r[0:3], *r[4:7], *r[3:temp]))
                                  + "\r\n" for r in rows).encode()
                else:
                    c = np.arange(counter, counter + k, dtype=np.uint32)
                    t = (t_us + np.arange(k) * period_us).astype(np.uint32)
                    out = sp.encode_samples(c, t, rows)
                    if self.overflow_at is not None and self.sent <= self.overflow_at < \
                            self.sent + k:
                        out += sp.Status(1, self.overflow_lost, 0).encode()
                        counter += self.overflow_lost
                        t_us += self.overflow_lost * period_us
                    counter += k
                    t_us += k * period_us
                self._write(out)
                self.sent += k
                if self.vanish_after is not None and self.sent >= self.vanish_after:
                    break
                time.sleep(k / self.rate)
        finally:
            time.sleep(0.05)
            os.close(self.master)

    def _command(self, line: str) -> None:
        self.commands.append(line.strip())
        parts = line.split()
        if not parts or self.text:  # a text sketch ignores the host
            return
        if parts[0] == "CFG":
            self.cfg = tuple(int(p) for p in parts[1:6])
        if parts[0] in ("HELLO", "CFG"):
            a, g, d, div, addr = self.cfg
            self._write(sp.ConfigReply("fake0001", a, g, d, div, addr, self.who, 1000000).encode())
        elif parts[0] == "START":
            self.streaming = True
        elif parts[0] == "STOP":
            self.streaming = False

    def close(self) -> None:
        self.stop_flag = True
        self.join(timeout=5)
        try:
            os.close(self.slave)
        except OSError:
            pass


GYRO_TRANSIENT_LSB = 3000.0
"""Gyro offset right after wake in the fakes' settling transient (decays with SETTLE_TAU_S)."""
SETTLE_TAU_S = 0.01


class FakeMpuBus:
    """An smbus2-like bus with a register-level MPU-6050 that behaves like the chip in the ways
    a reader can get wrong (register map RM-MPU-6000A rev 4.2), on its own clock:

    - the sample clock (1 or 8 kHz / (1 + SMPLRT_DIV)) runs from wake; sample k of ``samples``
      is the true signal at tick k, ``output[k]`` what the chip made of it: above 1 kHz the
      accelerometer repeats (its output rate is 1 kHz), and the gyro carries a settling
      transient after wake (3000 LSB decaying with τ = 10 ms);
    - the FIFO is a byte queue of ``fifo_bytes``: when full, each new byte overwrites the oldest
      (so the queue loses its 14-byte alignment) and raises INT_STATUS.FIFO_OFLOW, which only a
      read of INT_STATUS clears (FIFO_RESET does not);
    - FIFO_COUNT is latched when its high byte is read; reading an empty FIFO repeats the last
      byte read;
    - time passes with the bus: every byte takes 9 clocks of ``bus_hz``, every transfer a START/
      STOP and ``transfer_s`` of host overhead, and the chip keeps sampling during a transfer,
      byte by byte; ``sleep(s)`` (the host's sleep) and ``advance(s)`` (a stall) add time.
    ``clock_ns`` is the host's clock on the same time line (``clock_ppm`` puts the chip's sample
    clock off it). Deterministic on a loaded machine.

    The FIFO_EN write that (re)starts the FIFO takes effect at its data byte, as on the chip: a
    sample taken while it is on the bus is not in the FIFO (``enable_races`` counts the FIFO_EN
    writes that met one). ``enable_race_at`` (0..1) makes every FIFO_EN write meet one: the host
    is delayed before it (by less than a period) so that the chip takes a sample that far into
    the write; ``after_enable_s`` then stalls the host once the write is done, so that the first
    FIFO count after it already holds samples (the Linux driver's first-after-reset window then
    opens at the write; docs/serial-protocol.md).
    """

    def __init__(self, samples: np.ndarray, who_am_i: int = 0x68, address: int = 0x68,
                 bus_hz: float = 400_000.0, transfer_s: float = 20e-6, fifo_bytes: int = 1024,
                 clock_ppm: float = 0.0, enable_race_at: float | None = None,
                 after_enable_s: float = 0.0):
        self.samples = samples
        self.enable_race_at = enable_race_at
        self.after_enable_s = after_enable_s
        self.enable_races = 0
        self.who = who_am_i
        self.address = address
        self.bit_ns = 1e9 / bus_hz
        self.transfer_ns = int(transfer_s * 1e9)
        self.fifo_bytes = fifo_bytes
        self.clock_scale = 1.0 + 1e-6 * clock_ppm  # the chip's clock against the host's
        self.t_ns = 0
        self.regs = np.zeros(256, np.uint8)
        self.fifo = bytearray()
        self.fifo_index: list[int] = []  # the tick each FIFO byte came from (for the tests)
        self.overflow = False
        self.overflows = 0
        self.latched_count = 0
        self.last_byte = 0
        self.closed = False
        self.reads_of: dict[int, int] = {}
        self.before_fifo_block = None
        self.output = np.zeros_like(samples, dtype=np.int16)  # what the chip produced per tick
        self._device_reset()

    # time -----------------------------------------------------------------------------------
    def clock_ns(self) -> int:
        return self.t_ns

    def sleep(self, seconds: float) -> None:
        self._pass(int(seconds * 1e9))

    advance = sleep

    @property
    def vt(self) -> float:
        return self.t_ns * 1e-9

    @property
    def produced(self) -> int:
        return self.tick

    def _period_ns(self) -> int:
        dlpf = int(self.regs[0x1A]) & 7
        return int(round((125_000 if dlpf in (0, 7) else 1_000_000) * (1 + int(self.regs[0x19]))
                         * self.clock_scale))

    def _pass(self, ns: float) -> None:
        self.t_ns += int(round(ns))
        while self.awake and self.next_tick_ns <= self.t_ns and self.tick < len(self.samples):
            self._sample(self.next_tick_ns)
            self.next_tick_ns += self._period_ns()

    def _sample(self, t_ns: int) -> None:
        k = self.tick
        self.tick += 1
        row = self.samples[k].astype(np.int16).copy()
        if (t_ns - self.accel_at_ns) >= 1_000_000 or self.accel_row is None:
            self.accel_at_ns = t_ns - (t_ns - self.wake_ns) % 1_000_000
            self.accel_row = row[0:3].copy()
        row[0:3] = self.accel_row
        bump = GYRO_TRANSIENT_LSB * np.exp(-(t_ns - self.wake_ns) * 1e-9 / SETTLE_TAU_S)
        row[4:7] = np.clip(row[4:7].astype(np.int64) + int(round(bump)), -32768, 32767)
        self.output[k] = row
        self.regs[0x3B:0x49] = np.frombuffer(row.astype(">i2").tobytes(), np.uint8)
        if not (self.regs[0x6A] & 0x40) or self.regs[0x23] != 0xF8:
            return
        b = row.astype(">i2").tobytes()
        spill = len(self.fifo) + len(b) - self.fifo_bytes
        if spill > 0:  # the oldest bytes are overwritten
            del self.fifo[:spill]
            del self.fifo_index[:spill]
            if not self.overflow:
                self.overflows += 1
            self.overflow = True
        self.fifo += b
        self.fifo_index += [k] * len(b)

    def _bytes(self, n: int, transfer: bool = True) -> None:
        """n bytes (9 clocks each) and, for a new transfer, START/STOP and the host overhead."""
        self._pass(n * 9 * self.bit_ns + ((3 * self.bit_ns + self.transfer_ns) if transfer else 0))

    # registers -------------------------------------------------------------------------------
    def _device_reset(self) -> None:
        self.regs[:] = 0
        self.regs[0x6B] = 0x40  # SLEEP
        self.fifo.clear()
        self.fifo_index.clear()
        self.overflow = False
        self.awake = False
        self.tick = 0
        self.wake_ns = 0
        self.next_tick_ns = 0
        self.accel_at_ns = 0
        self.accel_row = None

    def _write(self, reg: int, value: int) -> None:
        if reg == 0x6B:
            if value & 0x80:
                self._device_reset()
                return
            was = self.awake
            self.awake = not (value & 0x40)
            if self.awake and not was:  # the sample clock starts at wake
                self.wake_ns = self.t_ns
                self.tick = 0
                self.accel_row = None
                self.next_tick_ns = self.t_ns + self._period_ns()
        if reg == 0x6A and value & 0x04:  # FIFO_RESET: the queue, not the overflow flag
            self.fifo.clear()
            self.fifo_index.clear()
            value &= ~0x04
        if reg == 0x75:
            return
        self.regs[reg] = value

    def _read(self, reg: int) -> int:
        self.reads_of[reg] = self.reads_of.get(reg, 0) + 1
        if reg == 0x75:
            return self.who
        if reg == 0x3A:
            v = 0x10 if self.overflow else 0
            self.overflow = False
            return v
        if reg == 0x72:
            self.latched_count = len(self.fifo)
            return (self.latched_count >> 8) & 0xFF
        if reg == 0x73:
            return self.latched_count & 0xFF
        if reg == 0x74:
            if self.fifo:
                self.last_byte = self.fifo.pop(0)
                self.fifo_index.pop(0)
            return self.last_byte
        return int(self.regs[reg])

    # smbus2 ----------------------------------------------------------------------------------
    def write_byte_data(self, addr, reg, value):
        self._check(addr)
        enable = reg == 0x23 and int(value) == 0xF8 and self.awake
        if enable and self.enable_race_at is not None:
            write_ns = 3 * 9 * self.bit_ns + 3 * self.bit_ns + self.transfer_ns
            wait = (self.next_tick_ns - self.t_ns - self.enable_race_at * write_ns) \
                % self._period_ns()
            self._pass(wait)  # the host is delayed before the write
        tick = self.tick
        self._bytes(3)
        self._write(reg, int(value))  # at the data byte: a sample taken meanwhile is not kept
        if enable:
            self.enable_races += self.tick != tick
            self._pass(int(self.after_enable_s * 1e9))

    def read_byte_data(self, addr, reg):
        self._check(addr)
        self._bytes(4)
        return self._read(reg)

    def read_i2c_block_data(self, addr, reg, length):
        self._check(addr)
        assert length <= 32
        if reg == 0x74 and self.before_fifo_block is not None:
            self.before_fifo_block(self)  # a test's hook: e.g. the host stalls mid-burst
        self._bytes(3)
        out = []
        for _ in range(length):
            self._bytes(1, transfer=False)  # the chip keeps sampling during the transfer
            out.append(self._read(reg))
            if reg != 0x74:
                reg += 1
        return out

    def _check(self, addr):
        if addr != self.address:
            self._bytes(1)
            raise OSError(121, "Remote I/O error")

    def close(self):
        self.closed = True


class TextPort:
    """A serial port that delivers the given bytes in pieces, then nothing (a text sketch's
    output, read without a pty)."""

    def __init__(self, data: bytes, piece: int = 997) -> None:
        self.data, self.pos, self.piece, self.timeout, self.port = data, 0, piece, 0.1, "fake"

    @property
    def in_waiting(self) -> int:
        return min(self.piece, len(self.data) - self.pos)

    def read(self, n: int) -> bytes:
        out = self.data[self.pos:self.pos + max(n, 1)]
        self.pos += len(out)
        return out

    def close(self) -> None:
        pass


def chunk_spans(data: bytes) -> tuple[bytes, list[bytes], bytes]:
    """A session file's bytes as its head, each chunk with its message indexes, and its tail
    (to swap or repeat chunks as a copy tool might)."""
    from imucal.session import records as mr

    starts, end, pos = [], None, len(mr.MAGIC)
    while pos + 9 <= len(data):
        op, length = mr._REC_HEAD.unpack_from(data, pos)
        if op == mr.OP_CHUNK:
            starts.append(pos)
        elif op == mr.OP_DATA_END:
            end = pos
            break
        pos += 9 + length
    assert end is not None
    spans = [data[a:b] for a, b in zip(starts, [*starts[1:], end], strict=True)]
    return data[: starts[0]], spans, data[end:]
