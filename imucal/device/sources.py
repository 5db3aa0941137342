"""Sample sources for `imucal capture`: the imucal firmware over serial (binary frames), a
sketch printing text lines, an MPU-6050 on Linux I2C, and the simulator in real time."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

from imucal import mpu6050
from imucal.device import serial_protocol as sp
from imucal.errors import ImucalError
from imucal.session.model import SensorConfig


class DeviceGone(Exception):
    """The device vanished (USB unplugged, port closed): end the capture cleanly."""


class NoSamplesInLines(ImucalError):
    """A text capture whose first lines hold no sample at all (a sketch printing g and deg/s
    as decimals): refused, its empty recording removed (finding T8-12)."""


TEXT_LINES_WITHOUT_SAMPLE = 100
"""Lines refused in a row before the first sample after which a text capture is refused: a
sketch's banner is a few lines, this is a second of a sketch printing at 100 Hz."""
_DECIMALS = re.compile(r"-?\d+\.\d+")
_LABELLED = re.compile(r"[A-Za-z][A-Za-z_]*\s*[=:]\s*-?\d")
"""A value with its name before it: 'AcX = -1234' (the Arduino playground's MPU-6050 sketch),
'ax:-1234' (the Serial Plotter's labelled format)."""


@dataclass
class Chunk:
    raw: np.ndarray
    counter: np.ndarray
    device_time_us: np.ndarray
    log_time_ns: np.ndarray
    events: list[str] = field(default_factory=list)
    restarts: list[int] = field(default_factory=list)
    """Rows at which the source saw the device restart (a text sketch's own sample number
    begun again): the recorder keeps them as a new run, whatever its clock says."""
    temperature: bool = True
    """The samples carry the chip's temperature (False: a text sketch that prints none; their
    temperature counts are 0, and the recorder marks the session so: session 9 T9-19)."""


def _now_ns() -> int:
    return time.time_ns()


class _Unwrap32:
    """u32 device counters/timestamps → monotonically continued u64."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.base = 0

    def __call__(self, v: np.ndarray) -> np.ndarray:
        v = v.astype(np.int64)
        if v.size == 0:
            return v
        out = np.empty_like(v)
        prev = self.last
        steps = np.diff(v, prepend=v[0] if prev is None else prev)
        wraps = np.cumsum(steps < -(1 << 31))
        out[:] = v + self.base + (wraps << 32)
        self.base += int(wraps[-1]) << 32
        self.last = int(v[-1])
        return out


class SerialBinarySource:
    """The imucal firmware over a serial port (``port`` is a pyserial object or a path).

    A board that resets mid-capture (a brown-out, the reset button, a watchdog) comes back
    silent, waiting for its configuration: after :data:`SILENCE_S` without a byte the source
    sends the configuration and START again (every :data:`SILENCE_S` while it stays silent), so
    the recording goes on as a new run (the counter and the device clock start again at 0: a
    restart, docs/session-format.md), and says so in the capture's events."""

    SILENCE_S = 1.0
    """No byte for this long while streaming: the board is taken to have reset."""

    def __init__(self, port, baud: int, accel_range_g: int, gyro_range_dps: int, dlpf: int,
                 rate_hz: float, address: int = mpu6050.DEFAULT_ADDRESS,
                 handshake_timeout: float = 3.0, allow_overload: bool = False) -> None:
        """``allow_overload``: record a rate above the link's ceiling (the FIFO then overflows
        over and over; the losses are counted) instead of refusing it."""
        import serial

        self.ser = port if not isinstance(port, str) else _open(port, baud)
        self.decoder = sp.FrameDecoder()
        self.overflows = 0
        self.lost = 0
        div = mpu6050.divider_for_rate(rate_hz, dlpf)
        self._start_lines = (f"CFG {accel_range_g} {gyro_range_dps} {dlpf} {div} {address}\n"
                             .encode() + b"START\n")
        try:
            self.ser.reset_input_buffer()
            self.ser.write(b"STOP\n" + self._start_lines)
            self.ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise ImucalError(f"cannot write to {self.ser.port}: {exc}") from None
        deadline = time.monotonic() + handshake_timeout
        reply = None
        self._pending: list[Chunk] = []
        self._dev = _Unwrap32()
        self._cnt = _Unwrap32()
        while reply is None and time.monotonic() < deadline:
            try:
                data = self.ser.read(max(1, self.ser.in_waiting or 1))
            except (serial.SerialException, OSError) as exc:
                raise ImucalError(f"{self.ser.port} disconnected during the handshake ({exc})"
                                  ) from None
            dec = self.decoder.feed(data)
            for ftype, payload in dec.other:
                if ftype == sp.T_CONFIG:
                    reply = sp.ConfigReply.decode(payload)
            if len(dec.counter) and reply is not None:
                self._pending.append(self._chunk(dec))
        if reply is None:
            raise ImucalError(f"no answer from the imucal firmware on {self.ser.port} at {baud} "
                              "baud within 3 s; is it flashed (docs/serial-protocol.md), is the "
                              "baud rate right? For another sketch's text output use "
                              "--format text")
        chip = mpu6050.identify_chip(reply.who_am_i, "the sensor behind the firmware")
        if not allow_overload:
            _check_link(reply, self)
        self.config = SensorConfig(
            accel_range_g=reply.accel_range_g, gyro_range_dps=reply.gyro_range_dps,
            dlpf_cfg=reply.dlpf, smplrt_div=reply.smplrt_div,
            rate_hz=mpu6050.sample_rate_hz(reply.dlpf, reply.smplrt_div),
            i2c_address=reply.address, source="serial",
            firmware_version=reply.version, host=_hostname(),
            start_time=_iso_now(), device=chip.name)
        self.reply = reply
        notes = [n for n in (chip.differs and f"the chip is an {chip.name}: {chip.differs}",
                             mpu6050.accel_repeat_note(reply.dlpf, reply.smplrt_div)) if n]
        self.config.note = "; ".join(notes)
        self._heard = self._asked = time.monotonic()
        self._silent_since: float | None = None
        if notes:
            self._pending.insert(0, Chunk(np.zeros((0, 7), np.int16), np.zeros(0, np.uint32),
                                          np.zeros(0, np.uint64), np.zeros(0, np.uint64), notes))

    def _chunk(self, dec: sp.Decoded) -> Chunk:
        events = []
        for ftype, payload in dec.other:
            if ftype == sp.T_CONFIG and getattr(self, "reply", None) is not None:
                again = sp.ConfigReply.decode(payload)
                if (again.accel_range_g, again.gyro_range_dps, again.dlpf, again.smplrt_div) != (
                        self.reply.accel_range_g, self.reply.gyro_range_dps, self.reply.dlpf,
                        self.reply.smplrt_div):
                    events.append(
                        "the firmware answered with another configuration "
                        f"(±{again.accel_range_g} g, ±{again.gyro_range_dps} deg/s, DLPF "
                        f"{again.dlpf}, divider {again.smplrt_div}) than the recording's "
                        f"(±{self.reply.accel_range_g} g, ±{self.reply.gyro_range_dps} deg/s, "
                        f"DLPF {self.reply.dlpf}, divider {self.reply.smplrt_div}): stop the "
                        "capture, its samples from here on are not in the recorded ranges")
            elif ftype == sp.T_STATUS:
                st = sp.Status.decode(payload)
                if st.fifo_overflows > self.overflows:
                    events.append(f"FIFO overflow on the device ({st.samples_lost} samples lost "
                                  "so far)")
                self.overflows, self.lost = st.fifo_overflows, st.samples_lost
        n = len(dec.counter)
        return Chunk(dec.raw, self._cnt(dec.counter).astype(np.uint64).astype(np.uint32),
                     self._dev(dec.t_us).astype(np.uint64),
                     np.full(n, _now_ns(), np.uint64), events)

    def read(self, timeout: float = 0.1) -> Chunk | None:

        if self._pending:
            return self._pending.pop(0)
        data = _read_available(self.ser, timeout)
        now = time.monotonic()
        if not data:
            return self._if_silent(now)
        self._heard = now
        events = []
        if self._silent_since is not None:
            events.append(f"the firmware answered again after {now - self._silent_since:.1f} s "
                          "of silence: recording on (a restart of the device's counter and "
                          "clock is kept as a new run)")
            self._silent_since = None
        ch = self._chunk(self.decoder.feed(data))
        ch.events[:0] = events
        return ch

    def _if_silent(self, now: float) -> Chunk | None:
        """After :data:`SILENCE_S` without a byte: the configuration and START sent again
        (a board that reset waits for them), with an event the first time."""
        if now - self._heard < self.SILENCE_S or now - self._asked < self.SILENCE_S:
            return None
        self._asked = now
        try:
            self.ser.write(self._start_lines)
            self.ser.flush()
        except Exception as exc:  # noqa: BLE001 - pyserial raises several kinds when gone
            raise DeviceGone(str(exc)) from None
        if self._silent_since is not None:
            return None
        self._silent_since = self._heard
        return Chunk(np.zeros((0, 7), np.int16), np.zeros(0, np.uint32), np.zeros(0, np.uint64),
                     np.zeros(0, np.uint64),
                     [f"no data from the firmware for {now - self._heard:.1f} s while streaming "
                      "(the board reset or browned out?): sent its configuration and START "
                      "again"])

    def close(self) -> None:
        try:
            self.ser.write(b"STOP\n")
            self.ser.close()
        except Exception:  # noqa: BLE001 - the port may already be gone
            pass


TEMP_STEP_COUNTS = 2.0
"""TEMP_OUT moves by at most this many counts per line on average (0.006 °C; a board warming by
1 °C/min at 10 Hz moves it 0.6)."""
GYRO_STEP_COUNTS = 3.0
"""A column moving by this many counts per line on average (and 3× the fourth) is no
temperature: a still MPU-6050 at ±250 deg/s moves ≈ 5–7 (its noise, 0.03–0.05 deg/s rms, is
4–6.5 counts; the mean step of white noise is 1.13× that)."""
REGISTER_ORDER_NOTE = ("the lines hold seven values in the MPU-6050's register order, ax ay az "
                       "temp gx gy gz (the fourth is steady like TEMP_OUT, the seventh moves "
                       "like a gyro): read so; docs/serial-protocol.md")


def register_order(values: list[tuple[int, ...]]) -> bool:
    """Whether lines of seven values are ``ax ay az temp gx gy gz`` (a sketch dumping registers
    0x3B–0x48) rather than the documented ``ax ay az gx gy gz temp`` (finding T9-21): the fourth
    column steady as a temperature and within TEMP_OUT's span (−40…85 °C), the seventh moving
    as no temperature does. Where both are steady (a still board at ±2000 deg/s) the order
    cannot be told and the documented one stands."""
    if len(values) < 5:
        return False
    a = np.asarray(values, float)
    step = np.mean(np.abs(np.diff(a, axis=0)), axis=0)
    t4 = mpu6050.temperature_c(a[:, 3])
    return bool(step[3] <= TEMP_STEP_COUNTS and step[6] >= GYRO_STEP_COUNTS
                and step[6] >= 3 * step[3] and np.all((t4 >= -40) & (t4 <= 85)))


class SerialTextSource:
    """Lines of 6 or 7 integers (ax ay az gx gy gz [temp]) from any sketch; the user states the
    ranges and rate; counter and timestamps are the host's.

    Text carries no CRC, so what can be checked is checked (docs/serial-protocol.md): every line
    has the field count the first lines had, every value is an int16, and a value that jumps
    away from both its neighbours while they agree (a corrupted digit) is refused. A sketch that
    prints its own sample number first (a column that counts up by one) has it used as the
    counter, so lost lines are counted exactly. Every refused line is a loss: it advances the
    counter, so it shows as dropped. `imucal info` marks such a session unverified.

    Each line is stamped when it arrived: the lines of one read (a USB-serial adapter delivers
    them in packets) are spread back from the read's time at the nominal period, never before
    the previous line's stamp, so the stamps strictly increase (finding T7-5); the line held back
    for the neighbour check keeps its own stamp."""

    ORDER_LINES = 50
    """Lines of seven values held before their order is judged (:func:`register_order`)."""
    SPIKE_COUNTS = 4096
    """A jump of 1/16 of the int16 span, away from both neighbours while they agree within half
    of it, is not motion but a corrupted digit."""

    def __init__(self, port, baud: int, accel_range_g: int, gyro_range_dps: int,
                 rate_hz: float) -> None:
        self.ser = port if not isinstance(port, str) else _open(port, baud)
        self.n = 0
        self.partial = b""
        self.bad_lines = 0
        self.layout: int | None = None
        """Fields per line, fixed by the first lines."""
        self.sequence: bool | None = None
        """Whether the first field is the sketch's own sample number (decided on the first
        lines)."""
        self._start: list[tuple[int, tuple[int, ...], tuple[int, int]]] = []
        self._held: tuple[int, tuple[int, ...], tuple[int, int]] | None = None
        """The last line, waiting for the next one to judge it against both neighbours."""
        self._prev: tuple[int, ...] | None = None
        self._last_seq: int | None = None
        self._wrapped16 = False  # the sample numbers wrapped at 16 bits (_unwrapped)
        self._restart: tuple[int, tuple[int, ...], tuple[int, int]] | None = None
        self._jump: tuple[int, tuple[int, ...], tuple[int, int]] | None = None
        """A line whose sample number jumps ahead, judged by the next line: lost lines when
        the next continues from it, a garbled number when the next continues the old one."""
        """A line whose sample number went back: the sketch restarted if the next line goes on
        from it (a garbled digit does not), else it is refused."""
        self._restarted: set[tuple[int, int]] = set()
        self._parsed = False
        """A line has parsed as numbers (a sample, or a candidate for one)."""
        self.register_order = False
        """Seven values in the chip's register order, ax ay az temp gx gy gz (judged on the
        first lines: :func:`register_order`)."""
        self._order_told = False
        self._last_refused = ""
        self._bad_before = 0
        """Lines refused before the first that parsed (a sketch's banner): the first sample's
        counter goes on from them, so no gap counts them as dropped (finding T8-6)."""
        """(sample number, device stamp) of the accepted lines that begin a run."""
        self.config = SensorConfig(accel_range_g=accel_range_g, gyro_range_dps=gyro_range_dps,
                                   dlpf_cfg=-1, smplrt_div=0, rate_hz=rate_hz,
                                   source="serial-text", host=_hostname(), start_time=_iso_now(),
                                   note="text lines; counter and time from the host")
        self.t0 = time.monotonic_ns()
        self._period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0
        self._last_mono_ns = self.t0

    def _stamps(self, m: int) -> list[tuple[int, int]]:
        """(device µs since the start, host log ns) of the ``m`` complete lines of one read:
        the last at the read's time, the others back from it at the nominal period, none at
        or before the previous line's (1 µs apart at least)."""
        mono, wall = time.monotonic_ns(), _now_ns()
        out = []
        for j in range(m):
            at = max(mono - (m - 1 - j) * self._period_ns, self._last_mono_ns + 1000)
            self._last_mono_ns = at
            out.append(((at - self.t0) // 1000, wall - (mono - at)))
        return out

    def read(self, timeout: float = 0.1) -> Chunk | None:

        data = _read_available(self.ser, timeout)
        if not data:
            return None
        lines = (self.partial + data).split(b"\n")
        self.partial = lines.pop()
        lines = [ln for ln in lines if ln.strip()]
        stamps = self._stamps(len(lines))
        bad0, before0 = self.bad_lines, self._bad_before
        rows: list[tuple[int, tuple[int, ...], tuple[int, int]]] = []
        for ln, stamp in zip(lines, stamps, strict=True):
            index = self.n  # every line received counts: a refused one is a loss
            self.n += 1
            text = ln.decode("ascii", "replace")
            v = sp.parse_text_line(text, max_fields=8)
            if v is None:
                self.bad_lines += 1
                if not self._parsed:  # before the first sample (a sketch's banner): no loss
                    self._bad_before += 1
                    self._last_refused = text.strip()
                    if self._bad_before >= TEXT_LINES_WITHOUT_SAMPLE:
                        raise NoSamplesInLines(_no_samples(self._bad_before, text.strip()))
                continue
            self._parsed = True
            rows.extend(self._check(index, v, stamp))
        events = []
        lost = self.bad_lines - self._bad_before
        if lost > bad0 - before0:
            events.append(f"{lost} text line(s) refused so far (malformed or implausible); "
                          "counted as dropped")
        elif self._bad_before > before0:  # before the first sample: no counter counts them
            events.append(f"{self._bad_before} text line(s) before the first sample refused (a "
                          "sketch's banner?): not samples, not counted as dropped")
        if not rows:
            return Chunk(np.zeros((0, 7), np.int16), np.zeros(0, np.uint32),
                         np.zeros(0, np.uint64), np.zeros(0, np.uint64), events) if events \
                else None
        return self._chunk(rows, events)

    def _chunk(self, rows: list[tuple[int, tuple[int, ...], tuple[int, int]]],
               events: list[str]) -> Chunk:
        n = len(rows)
        raw = np.zeros((n, 7), np.int16)
        a = np.array([v for _, v, _s in rows], dtype=np.int64)
        raw[:, 0:3] = a[:, 0:3]
        temperature = a.shape[1] == 7
        if temperature and self.register_order:  # ax ay az temp gx gy gz, as the chip has them
            raw[:, 3:7] = a[:, 3:7]
            if not self._order_told:
                self._order_told = True
                events = [*events, REGISTER_ORDER_NOTE]
        else:
            raw[:, 4:7] = a[:, 3:6]
            if temperature:
                raw[:, 3] = a[:, 6]  # (else 0 counts, no measurement: the session says so)
        counter = np.array([c for c, _, _s in rows], dtype=np.uint64).astype(np.uint32)
        dev = np.array([d for _, _, (d, _w) in rows], dtype=np.uint64)
        log = np.array([w for _, _, (_d, w) in rows], dtype=np.uint64)
        restarts = [i for i, (c, _, (d, _w)) in enumerate(rows) if (c, d) in self._restarted]
        if restarts:
            self._restarted -= {(int(counter[i]), int(dev[i])) for i in restarts}
            events = [*events, "the sketch restarted (its sample number began again): the "
                      "lines after it are kept as a new run"]
        return Chunk(raw, counter, dev, log, events, restarts, temperature)

    def _layout(self) -> tuple[int, bool]:
        """(fields per line, whether the first is a sample number) from the lines held."""
        counts = [len(x) for _, x, _s in self._start]
        layout = max(set(counts), key=counts.count)
        firsts = [x[0] for _, x, _s in self._start if len(x) == layout]
        sequence = layout in (7, 8) and len(firsts) >= 3 and all(
            b - a == 1 for a, b in zip(firsts, firsts[1:], strict=False))
        return layout, sequence

    def _fix_layout(self) -> list[tuple[int, tuple[int, ...], tuple[int, int]]]:
        """Fix the layout (and the order of seven values) on the lines held, then judge them."""
        self.layout, self.sequence = self._layout()
        if not self.sequence and self.layout == 8:
            self.layout = -1  # 8 fields without a sequence column: not a known layout
        if self.layout - int(self.sequence) == 7:
            first = int(self.sequence)
            values = [x[first:] for _, x, _s in self._start if len(x) == self.layout]
            self.register_order = register_order(values)
        start, self._start = self._start, []
        out = []
        for i, x, st in start:
            out.extend(self._check(i, x, st))
        return out

    def _check(self, index: int, v: tuple[int, ...], stamp: tuple[int, int]
               ) -> list[tuple[int, tuple[int, ...], tuple[int, int]]]:
        """Judge one parsed line (its arrival ``stamp``); returns the lines that are now
        accepted (counter, values, stamp)."""
        if self.layout is None:  # the first lines fix the layout
            self._start.append((index, v, stamp))
            if len(self._start) < 5:
                return []
            layout, sequence = self._layout()
            if layout - int(sequence) == 7 and len(self._start) < self.ORDER_LINES:
                return []  # seven values: their order is judged on more lines
            return self._fix_layout()
        if len(v) != self.layout:
            self.bad_lines += 1
            return []
        if not self.sequence and any(x < -32768 or x > 32767 for x in v):
            self.bad_lines += 1
            return []
        if self.sequence:
            seq, v = self._unwrapped(v[0]), v[1:]
            if seq < 0:  # below a 16-bit int's range: not a sample number
                self.bad_lines += 1
                return []
            kept: list[tuple[int, tuple[int, ...], tuple[int, int]]] = []
            jump, self._jump = self._jump, None
            if jump is not None:
                last = self._last_seq if self._last_seq is not None else jump[0] - 1
                if last < seq < jump[0]:  # the old numbering goes on: the jump was garbled
                    self.bad_lines += 1
                else:  # lines were lost (or the next line does not tell): the jump holds
                    self._last_seq = jump[0]
                    kept = self._accept(*jump)
            return kept + self._judge_sequence(seq, v, stamp)
        return self._accept(index, v, stamp)

    def _unwrapped(self, first: int) -> int:
        """A line's sample number, unwrapped: a sketch's ``int`` counter (16 bits on an AVR)
        runs 32767 → −32768 → … → −1 → 0 and an ``unsigned int`` one 65535 → 0; both count on
        (read as 16 bits, carried over 65,536 where the last number was within 10,000 of the
        wrap). A number of 65,536 or more (a 32-bit counter) is taken as it is."""
        if first < -32768 or first >= 65536:
            return first
        u = first + 65536 if first < 0 else first
        last = self._last_seq
        if last is None:
            return u
        base = last - last % 65536 if self._wrapped16 else 0
        if last % 65536 >= 65536 - 10_000 and 0 < u + 65536 - last % 65536 <= 10_000 and \
                last - last % 65536 == base:
            self._wrapped16 = True  # a 16-bit counter: its later numbers are carried on
            return base + 65536 + u  # across the wrap
        return base + u

    def _judge_sequence(self, seq: int, v: tuple[int, ...], stamp: tuple[int, int]
                        ) -> list[tuple[int, tuple[int, ...], tuple[int, int]]]:
        """A line of a sketch that numbers its samples: a restart of the numbering and a jump
        ahead are each judged by the line after them."""
        cand, self._restart = self._restart, None
        if cand is not None and seq == cand[0] + 1:  # the sketch restarted at cand
            self._restarted.add((cand[0], cand[2][0]))
            self._last_seq = cand[0]
            out = self._accept(*cand)
            self._last_seq = seq
            return out + self._accept(seq, v, stamp)
        if cand is not None:
            self.bad_lines += 1
        if self._last_seq is not None and not 0 < seq - self._last_seq <= 10_000:
            if seq < self._last_seq:
                self._restart = (seq, v, stamp)  # judged by the next line
            else:
                self.bad_lines += 1
            return []
        if self._last_seq is not None and seq - self._last_seq > 1:
            self._jump = (seq, v, stamp)  # judged by the next line
            return []
        self._last_seq = seq
        return self._accept(seq, v, stamp)

    def _accept(self, index: int, v: tuple[int, ...], stamp: tuple[int, int]
                ) -> list[tuple[int, tuple[int, ...], tuple[int, int]]]:
        """A line that passed its own checks, held back to be judged against its neighbours
        (the spike test); returns the lines now accepted."""
        out = []
        held, self._held = self._held, (index, v, stamp)
        if held is not None:
            if self._spike(self._prev, held[1], v):
                self.bad_lines += 1
                if (held[0], held[2][0]) in self._restarted:  # the run begins with the next
                    self._restarted.discard((held[0], held[2][0]))
                    self._restarted.add((index, stamp[0]))
            else:
                out.append(held)
                self._prev = held[1]
        return out

    def _spike(self, prev, cur, nxt) -> bool:
        if prev is None:
            return False
        t = self.SPIKE_COUNTS
        return any(abs(c - p) > t and abs(c - q) > t and abs(p - q) <= t // 2
                   for p, c, q in zip(prev, cur, nxt, strict=True))

    def flush(self) -> Chunk | None:
        """The last lines, held back for the neighbour checks: accepted at the end (a jump of
        the sample number with nothing after it to judge it: taken as lines lost)."""
        rows = []
        if self.layout is None and len(self._start) >= 5:  # a short recording of 7 values
            rows = self._fix_layout()
        if self._jump is not None:
            jump, self._jump = self._jump, None
            self._last_seq = jump[0]
            rows += self._accept(*jump)
        if self._held is not None:
            held, self._held = self._held, None
            rows.append(held)
        return self._chunk(rows, []) if rows else None

    def close(self) -> None:
        try:
            self.ser.close()
        except Exception:  # noqa: BLE001
            pass


class I2CSource:
    """An MPU-6050 on a Linux I2C bus (smbus2), FIFO read in bursts."""

    def __init__(self, bus, address: int, accel_range_g: int, gyro_range_dps: int, dlpf: int,
                 rate_hz: float, clock=time.monotonic_ns, sleep=time.sleep) -> None:
        """``clock`` (ns) and ``sleep`` (s) time the reads (tests pass an emulator's)."""
        from imucal.device.i2c import USABLE_FRACTION, Mpu6050

        self.clock = clock
        self.sleep = sleep
        if isinstance(bus, int):
            try:
                from smbus2 import SMBus

                bus = SMBus(bus)
            except (OSError, FileNotFoundError) as exc:
                raise ImucalError(f"cannot open /dev/i2c-{bus} ({exc}); enable I2C "
                                  "(raspi-config) and check --bus") from None
        self.dev = Mpu6050(bus, address, clock=clock, sleep=sleep)
        chip = self.dev.check()
        div = mpu6050.divider_for_rate(rate_hz, dlpf)
        self.dev.configure(accel_range_g, gyro_range_dps, dlpf, div)
        self.rate = mpu6050.sample_rate_hz(dlpf, div)
        self.capacity_hz = self.dev.capacity_hz()
        if self.rate > USABLE_FRACTION * self.capacity_hz:
            raise ImucalError(_bus_too_slow(self.rate, self.capacity_hz, dlpf))
        notes = [n for n in (chip.differs and f"the chip is an {chip.name}: {chip.differs}",
                             mpu6050.accel_repeat_note(dlpf, div)) if n]
        self.events = list(notes)
        if self.rate > 0.7 * self.capacity_hz:  # little slack: after a stall it barely catches up
            fifo_ms = 1000 * (chip.fifo_bytes // 14) / self.rate
            self.events.append(f"the I2C bus carries about {self.capacity_hz:.0f} samples/s: "
                               f"{self.rate:g} Hz keeps it {100 * self.rate / self.capacity_hz:.0f}"
                               f" % busy, so after a stall the FIFO ({fifo_ms:.0f} ms) is slow to "
                               "drain and fills up easily (a faster bus clock helps: "
                               "docs/serial-protocol.md, Linux I2C)")
        self.config = SensorConfig(accel_range_g=accel_range_g, gyro_range_dps=gyro_range_dps,
                                   dlpf_cfg=dlpf, smplrt_div=div, rate_hz=self.rate,
                                   i2c_address=address, source="i2c", host=_hostname(),
                                   start_time=_iso_now(), firmware_version=f"WHO_AM_I {hex(chip.who_am_i)}",
                                   device=chip.name, note="; ".join(notes))
        self.started = False

    def read(self, timeout: float = 0.1) -> Chunk | None:
        if not self.started:  # start with an empty FIFO: set-up time is not a loss
            self.dev.start()
            self.started = True
            self.t0 = self.clock()
        self.sleep(min(timeout, 0.02))
        try:
            burst = self.dev.read_fifo()
        except OSError as exc:
            raise DeviceGone(str(exc)) from None
        now = self.clock()
        events, self.events = self.events, []
        if burst.lost:
            events.append(f"{burst.reason}: {burst.lost} samples lost")
        n = len(burst.raw)
        if n == 0:
            if not events:
                return None
            return Chunk(np.zeros((0, 7), np.int16), np.zeros(0, np.uint32),
                         np.zeros(0, np.uint64), np.zeros(0, np.uint64), events)
        index = burst.first_index - mpu6050.SETTLE_DISCARD + np.arange(n)
        counter = index.astype(np.uint64).astype(np.uint32)
        period_us = 1e6 / self.rate
        dev = np.maximum((now - self.t0) / 1000.0 - period_us * (n - 1 - np.arange(n)), 0.0)
        return Chunk(burst.raw, counter, dev.astype(np.uint64), np.full(n, _now_ns(), np.uint64),
                     events)

    def close(self) -> None:
        try:
            self.dev.bus.close()
        except Exception:  # noqa: BLE001
            pass


def _check_link(reply: sp.ConfigReply, src: SerialBinarySource) -> None:
    """Refuses a rate the firmware's link cannot carry (docs/serial-protocol.md, rate ceilings)."""
    from imucal.device import link

    i2c_hz = reply.i2c_10khz * 10_000 or link.DEFAULT_I2C_HZ
    rate = mpu6050.sample_rate_hz(reply.dlpf, reply.smplrt_div)
    cap = link.capacity_hz(reply.baud, i2c_hz)
    if rate <= cap:
        return
    src.close()
    fits = link.highest_rate_hz(reply.baud, i2c_hz, reply.dlpf)
    raise ImucalError(f"at {reply.baud} baud with the sensor's I2C at {i2c_hz / 1000:g} kHz the "
                      f"firmware carries about {cap:.0f} samples/s: {rate:g} Hz would overflow the "
                      f"FIFO over and over; use --rate {fits:.0f} or lower (docs/serial-protocol.md, "
                      "rate ceilings)")


def _bus_too_slow(rate_hz: float, capacity_hz: float, dlpf: int) -> str:
    from imucal.device.i2c import USABLE_FRACTION

    fits = [r for r in (mpu6050.sample_rate_hz(dlpf, d) for d in range(256))
            if r <= USABLE_FRACTION * capacity_hz]
    lower = f"--rate {fits[0]:g} or lower" if fits else "a lower --rate"
    return (f"the I2C bus carries about {capacity_hz:.0f} samples/s in FIFO bursts, too few for "
            f"{rate_hz:g} Hz (the FIFO would overflow all the time); raise the bus clock "
            "(on a Raspberry Pi: dtparam=i2c_arm_baudrate=400000 in /boot/firmware/config.txt, "
            f"then reboot) or use {lower} (docs/serial-protocol.md, rate ceilings)")


class SimSource:
    """The simulator streamed in real time (``speed`` × real time)."""

    def __init__(self, settings, speed: float = 1.0) -> None:
        from imucal.sim.simulator import simulate

        self.sim = simulate(settings)
        self.config = self.sim.config
        self.config.source = "sim"
        self.blocks = self.sim.blocks()
        self.buf: list = []
        self.speed = speed
        self.t_start = time.monotonic()
        self.done = False
        self.poses = self.sim.pose_annotations()

    def read(self, timeout: float = 0.1) -> Chunk | None:
        elapsed = (time.monotonic() - self.t_start) * self.speed
        while not self.buf or self.buf[-1].t[-1] < elapsed:
            b = next(self.blocks, None)
            if b is None:
                self.done = True
                break
            self.buf.append(b)
        if not self.buf:
            raise DeviceGone("the simulated recording ended")
        cat = self.buf if len(self.buf) == 1 else self.buf
        out = []
        keep = []
        for b in cat:
            sel = b.t <= elapsed
            if sel.any():
                out.append((b.raw[sel], b.counter[sel], b.device_time_us[sel], b.log_time_ns[sel]))
            if (~sel).any():
                keep.append(_slice_block(b, ~sel))
        self.buf = keep
        if not out:
            time.sleep(min(timeout, 0.01))
            if self.done and not self.buf:
                raise DeviceGone("the simulated recording ended")
            return None
        raw, counter, device_time_us, log_time_ns = (np.concatenate([o[i] for o in out])
                                                     for i in range(4))
        return Chunk(raw, counter, device_time_us, log_time_ns)

    def close(self) -> None:
        pass


def _slice_block(b, sel):
    from imucal.sim.simulator import SimBlock

    return SimBlock(b.raw[sel], b.counter[sel], b.device_time_us[sel], b.log_time_ns[sel],
                    b.q[sel], b.omega[sel], b.t[sel])


def _no_samples(n: int, line: str) -> str:
    """Why a text capture is refused when its first ``n`` lines hold no sample (``line``: the
    last of them)."""
    shown = line if len(line) <= 60 else line[:57] + "…"
    if len(_LABELLED.findall(line)) >= 6:  # (finding T9-21)
        return (f"the first {n} lines from the port hold no sample: each value has its name "
                f"before it ({shown!r}: the Arduino playground's 'AcX = … | Tmp = …' or the "
                "Serial Plotter's 'ax:…,ay:…'), while --format text reads the bare int16 counts; "
                "print the values alone, ax ay az gx gy gz [temp] separated by spaces, tabs or "
                "commas (one Serial.print per value, no names)")
    if len(_DECIMALS.findall(line)) >= 3:
        return (f"the first {n} lines from the port hold no sample: they hold decimal numbers "
                f"({shown!r}), while --format text reads the raw int16 counts (ax ay az gx gy gz "
                "[temp]); print the raw registers (i2cdevlib's MPU6050_raw example), or save "
                "the output as a CSV (t,ax,ay,az,gx,gy,gz) and read it with --accel-unit g "
                "--gyro-unit dps")
    return (f"the first {n} lines from the port hold no sample ({shown!r}): --format text reads "
            "lines of 6 or 7 integers, the raw counts ax ay az gx gy gz [temp] (after a label "
            "such as 'a/g:' if any); check the sketch's output and --baud")


def _read_available(ser, timeout: float) -> bytes:
    """What the port has (at least one byte, or nothing after ``timeout``); a vanished device
    raises DeviceGone."""
    import serial

    try:
        if ser.timeout != timeout:  # changing it reconfigures the port: only when needed
            ser.timeout = timeout
        return ser.read(max(1, ser.in_waiting))
    except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
        raise DeviceGone(str(exc)) from None


def _open(path: str, baud: int):
    import serial

    try:
        return serial.Serial(path, baudrate=baud, timeout=0.1)
    except (serial.SerialException, OSError) as exc:
        raise ImucalError(f"cannot open {path}: {exc}. Is the Arduino plugged in, is the port "
                          "right (ls /dev/ttyUSB* /dev/ttyACM*), and may you use it (dialout "
                          "group)?") from None


def _hostname() -> str:
    import socket

    return socket.gethostname()


def _iso_now() -> str:
    from datetime import datetime, timezone

    return datetime.now(timezone.utc).isoformat(timespec="seconds")




AnySource = SerialBinarySource | SerialTextSource | I2CSource | SimSource
"""Any of the capture's sample sources (each has open(), read() -> Chunk and close())."""
