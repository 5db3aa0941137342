"""Finding T8-6: a text capture with --duration took, at its end, the line the source held back
for its neighbour check — a line past the duration, after the lines cut there — so every timed
text capture ended with a false dropped sample and one sample past the end; and a sketch's
banner lines, refused before the first sample, were said to be "counted as dropped" while the
count said 0."""

from __future__ import annotations

import os
import time
import tty

import numpy as np
from fakes import FakeArduino

from imucal.device import capture as cap
from imucal.device.sources import Chunk, SerialTextSource
from imucal.session.model import SensorConfig
from imucal.session.reader import read_session


class _HoldingSource:
    """Samples every 10 ms in reads of 10, the newest of each held back (as the text source
    holds a line to judge it against the next one) and given by ``flush`` at the end."""

    def __init__(self) -> None:
        self.config = SensorConfig(source="serial-text", rate_hz=100.0)
        self.k = 0
        self.held: int | None = None

    def _chunk(self, rows: list[int]) -> Chunk:
        n = len(rows)
        raw = np.zeros((n, 7), np.int16)
        raw[:, 2] = 16384
        r = np.array(rows, np.int64)
        return Chunk(raw, r.astype(np.uint32), (r * 10_000).astype(np.uint64),
                     (1_700_000_000_000_000_000 + r * 10_000_000).astype(np.uint64))

    def read(self, timeout: float = 0.1) -> Chunk:
        new = list(range(self.k, self.k + 10))
        self.k += 10
        out = ([self.held] if self.held is not None else []) + new[:-1]
        self.held = new[-1]
        return self._chunk(out)

    def flush(self) -> Chunk | None:
        held, self.held = self.held, None
        return None if held is None else self._chunk([held])

    def close(self) -> None:
        pass


def test_the_held_back_line_past_the_duration_is_not_taken(tmp_path):
    stats = cap.record(_HoldingSource(), tmp_path / "t.mcap", duration=1.0)
    s = read_session(tmp_path / "t.mcap")
    assert stats.ended_by == "duration" and stats.dropped == 0 and s.dropped == 0
    assert s.counter.tolist() == list(range(100))  # the samples < 1 s after the first
    assert int(s.device_time_us[-1]) - int(s.device_time_us[0]) < 1_000_000


def test_a_timed_text_capture_ends_contiguous(tmp_path):
    raw = np.zeros((2000, 7), np.int16)
    raw[:, 4] = np.arange(2000) - 10000  # gx: the line number, as the tester's sketch had it
    raw[:, 2] = 16384
    fake = FakeArduino(raw, 100.0, text=True)
    src = SerialTextSource(fake.port, 115200, 2, 250, 100.0)
    fake.start()
    stats = cap.record(src, tmp_path / "text.mcap", duration=2.0)
    fake.close()
    s = read_session(tmp_path / "text.mcap")
    assert stats.ended_by == "duration" and stats.dropped == 0 and s.dropped == 0, stats
    gx = s.raw[:, 4].astype(int)
    assert np.all(np.diff(gx) == 1), gx  # no line lost at the end
    assert int(s.device_time_us[-1]) - int(s.device_time_us[0]) < 2_000_000


def test_banner_lines_are_not_said_to_be_dropped():
    master, slave = os.openpty()
    tty.setraw(slave)
    src = SerialTextSource(os.ttyname(slave), 115200, 2, 250, 100.0)
    try:
        os.write(master, b"Initializing I2C devices...\r\nTesting device connections...\r\n"
                         b"MPU6050 connection successful\r\n")
        lines = b"".join(b"a/g:\t%d\t0\t16384\t0\t0\t0\r\n" % k for k in range(20))
        os.write(master, lines)
        time.sleep(0.2)
        events = []
        for _ in range(5):
            ch = src.read(0.2)
            if ch is not None:
                events += ch.events
        said = " ".join(events)
        assert "3 text line(s) before the first sample refused" in said, said
        assert "; counted as dropped" not in said
        os.write(master, b"garbage line\r\n" + b"a/g:\t20\t0\t16384\t0\t0\t0\r\n")
        time.sleep(0.2)
        ch = src.read(0.2)
        assert ch is not None and "1 text line(s) refused so far" in " ".join(ch.events) and \
            "; counted as dropped" in " ".join(ch.events)
    finally:
        src.close()
        os.close(master)
        os.close(slave)


def test_a_sketch_printing_decimals_is_refused_and_leaves_no_file(tmp_path):
    """Finding T8-12: a sketch printing g and deg/s as decimals had every line refused for as
    long as it ran, the capture ending with exit 0 and a 0-sample session."""
    import threading

    from conftest import assert_one_line_error, run_here

    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def sketch() -> None:
        while not stop.is_set():
            try:
                os.write(master, b"-0.020,0.010,0.998,0.12,-0.30,0.05\r\n")
            except OSError:
                return
            time.sleep(0.002)

    t = threading.Thread(target=sketch, daemon=True)
    t.start()
    out = tmp_path / "float.mcap"
    try:
        proc = run_here("capture", "--source", "serial", "--port", os.ttyname(slave),
                        "--format", "text", "--rate", "100", "--duration", "30", "-o", out,
                        check=False)
    finally:
        stop.set()
        t.join(2)
        os.close(master)
        os.close(slave)
    assert_one_line_error(proc, "hold no sample", "decimal numbers", "--accel-unit g")
    assert not out.exists()


def test_a_timed_capture_of_a_numbered_sketch_ends_contiguous(tmp_path):
    """The T8-6 addendum: a sketch numbering its lines (k ax ay az gx gy gz, the form whose
    losses are counted exactly) lost its line at the end too (503 samples, 1 dropped)."""
    import threading

    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def sketch() -> None:
        k, t0 = 0, time.monotonic()
        while not stop.is_set() and k < 1000:
            try:
                os.write(master, b"%d 0 0 16384 %d 0 0\r\n" % (k, k - 10000))
            except OSError:
                return
            k += 1
            time.sleep(max(0.0, t0 + k / 100.0 - time.monotonic()))

    src = SerialTextSource(os.ttyname(slave), 115200, 2, 250, 100.0)
    t = threading.Thread(target=sketch, daemon=True)
    t.start()
    try:
        stats = cap.record(src, tmp_path / "seq.mcap", duration=2.0)
    finally:
        stop.set()
        t.join(2)
        os.close(master)
        os.close(slave)
    s = read_session(tmp_path / "seq.mcap")
    assert stats.ended_by == "duration" and stats.dropped == 0 and s.dropped == 0, stats
    assert np.all(np.diff(s.counter.astype(np.int64)) == 1)
    assert int(s.device_time_us[-1]) - int(s.device_time_us[0]) < 2_000_000
