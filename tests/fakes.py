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
                 overflow_at: int | None = None, overflow_lost: int = 0):
        super().__init__(daemon=True)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.raw = raw
        self.rate = rate_hz
        self.fault = fault
        self.vanish_after = vanish_after
        self.text = text
        self.who = who_am_i
        self.overflow_at = overflow_at
        self.overflow_lost = overflow_lost
        self.cfg = (2, 250, 3, 9, 0x68)
        self.streaming = text
        self.sent = 0
        self.stop_flag = False
        self.commands: list[str] = []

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
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        self._command(line.decode())
                if not self.streaming:
                    time.sleep(0.005)
                    continue
                k = min(batch, len(self.raw) - self.sent)
                if self.vanish_after is not None and self.sent + k > self.vanish_after:
                    k = self.vanish_after - self.sent
                rows = self.raw[self.sent:self.sent + k]
                if self.text:
                    out = "".join("a/g:\t" + "\t".join(str(int(v)) for v in
                                                      (*r[0:3], *r[4:7], r[3])) + "\r\n"
                                  for r in rows).encode()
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


class FakeMpuBus:
    """An smbus2-like bus with a register-level MPU-6050: configuration registers, WHO_AM_I,
    FIFO count and FIFO_R_W reads popping 14-byte samples, and the overflow flag when more than
    1024 bytes pile up (the chip then keeps the newest, as the real one wraps)."""

    def __init__(self, samples: np.ndarray, rate_hz: float, who_am_i: int = 0x68,
                 address: int = 0x68, read_period_s: float | None = None):
        """``read_period_s``: the chip's clock advances by this much at every INT_STATUS read
        (once per FIFO read) instead of with the wall clock — deterministic on a loaded
        machine; ``advance(s)`` adds a stall."""
        self.read_period = read_period_s
        self.vt = 0.0
        self.samples = samples
        self.rate = rate_hz
        self.who = who_am_i
        self.address = address
        self.regs = np.zeros(256, np.uint8)
        self.fifo = bytearray()
        self.produced = 0
        self.t0 = None
        self.overflow = False
        self.dropped_by_chip = 0
        self.closed = False

    def _now(self) -> float:
        return self.vt if self.read_period is not None else time.monotonic()

    def advance(self, seconds: float) -> None:
        self.vt += seconds

    def _tick(self) -> None:
        if self.t0 is None or not (self.regs[0x6A] & 0x40) or self.regs[0x23] != 0xF8:
            return
        due = min(len(self.samples), int((self._now() - self.t0) * self.rate + 1e-9))
        while self.produced < due:
            s = self.samples[self.produced].astype(">i2").tobytes()
            self.produced += 1
            if len(self.fifo) + 14 > 1024:
                self.overflow = True
                self.dropped_by_chip += 1
                del self.fifo[:14]
            self.fifo += s

    def write_byte_data(self, addr, reg, value):
        self._check(addr)
        self.regs[reg] = value
        if reg == 0x6A and value & 0x04:
            self.fifo.clear()
            self.overflow = False
        if reg == 0x23 and value == 0xF8:  # sampling into the FIFO (re)starts now
            self.t0 = self._now() - self.produced / self.rate

    def read_byte_data(self, addr, reg):
        self._check(addr)
        self._tick()
        if reg == 0x75:
            return self.who
        if reg == 0x3A:
            if self.read_period is not None:
                self.vt += self.read_period
                self._tick()
            v = 0x10 if self.overflow else 0
            self.overflow = False
            return v
        if reg == 0x72:
            return (len(self.fifo) >> 8) & 0xFF
        if reg == 0x73:
            return len(self.fifo) & 0xFF
        return int(self.regs[reg])

    def read_i2c_block_data(self, addr, reg, length):
        self._check(addr)
        assert reg == 0x74 and length <= 32
        out = list(self.fifo[:length])
        del self.fifo[:length]
        return out

    def _check(self, addr):
        if addr != self.address:
            raise OSError(121, "Remote I/O error")

    def close(self):
        self.closed = True
