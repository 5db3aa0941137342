"""Capture through real pseudo-terminals and an smbus2-level MPU-6050 emulator: bit-exact
samples, exact drop counting, fault injection, a vanishing port, text sketches, I2C overflow
recovery, guided poses, and the CLI."""

import numpy as np
import pytest
from conftest import assert_one_line_error, run_cli
from fakes import FakeArduino, FakeMpuBus

from imucal.device import capture as cap
from imucal.device import serial_protocol as sp
from imucal.device.sources import I2CSource, SerialBinarySource, SerialTextSource
from imucal.errors import ImucalError
from imucal.session.reader import read_session


def samples(n, seed=0):
    rng = np.random.default_rng(seed)
    raw = rng.integers(-2000, 2000, (n, 7)).astype(np.int16)
    raw[:, 2] += 16000
    return raw


def run_binary(tmp_path, fake, n_expected, **kw):
    fake.start()
    src = SerialBinarySource(fake.port, 1_000_000, 4, 500, 2, 1000.0, **kw)
    path = tmp_path / "cap.mcap"
    stats = cap.record(src, path, duration=None,
                       stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0)
    fake.close()
    return read_session(path, warn=False), stats, src


def test_binary_capture_is_bit_exact(tmp_path):
    raw = samples(3000)
    s, stats, src = run_binary(tmp_path, FakeArduino(raw, 1000.0), 3000)
    assert np.array_equal(s.raw, raw) and s.dropped == 0 and stats.dropped == 0
    assert np.array_equal(s.counter, np.arange(3000))
    assert s.config.accel_range_g == 4 and s.config.gyro_range_dps == 500
    assert s.config.dlpf_cfg == 2 and s.config.smplrt_div == 0
    assert s.config.firmware_version == "fake0001" and s.config.source == "serial"


def test_fifo_overflow_is_counted_exactly(tmp_path):
    raw = samples(2000, 1)
    fake = FakeArduino(raw, 1000.0, overflow_at=700, overflow_lost=37)
    s, stats, src = run_binary(tmp_path, fake, 2000)
    assert s.dropped == 37 and stats.dropped == 37 and stats.overflows == 1
    assert np.array_equal(s.raw, raw)  # everything that was sent arrived


@pytest.mark.parametrize("kind", ["garbage", "bitflips", "drop", "duplicate", "truncate"])
def test_faults_never_corrupt_and_lost_samples_are_counted(tmp_path, kind):
    rng = np.random.default_rng(7)
    raw = samples(4000, 2)

    def fault(data: bytes) -> bytes:
        b = bytearray(data)
        if rng.random() < 0.3:
            i = int(rng.integers(0, len(b)))
            if kind == "garbage":
                b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8))
            elif kind == "bitflips":
                b[i] ^= 1 << int(rng.integers(0, 8))
            elif kind == "drop":
                del b[i:i + int(rng.integers(1, 5))]
            elif kind == "duplicate":
                b[i:i] = b[i:i + int(rng.integers(1, 30))]
            elif kind == "truncate":
                del b[i:i + int(rng.integers(5, 27))]
        return bytes(b)

    s, stats, _ = run_binary(tmp_path, FakeArduino(raw, 2000.0, fault=fault), 4000)
    c = s.unwrapped_counter()
    assert len(c) > 3000 and np.all(np.diff(c) > 0)  # in order, no duplicates emitted
    assert np.array_equal(s.raw, raw[c])  # every stored sample is the one sent, bit for bit
    assert s.dropped == (c[-1] - c[0] + 1) - len(c) == stats.dropped


def test_port_vanishing_mid_capture_keeps_a_valid_file(tmp_path):
    raw = samples(5000, 3)
    fake = FakeArduino(raw, 1000.0, vanish_after=1500)
    fake.start()
    src = SerialBinarySource(fake.port, 1_000_000, 2, 250, 3, 100.0)
    path = tmp_path / "gone.mcap"
    stats = cap.record(src, path, duration=60.0)
    fake.close()
    assert stats.ended_by.startswith("device gone")
    s = read_session(path)
    assert not s.truncated and s.samples == 1500 and np.array_equal(s.raw, raw[:1500])


def test_no_answer_is_a_clear_error(tmp_path):
    fake = FakeArduino(samples(100_000), text=True)  # a text sketch never answers
    fake.start()
    with pytest.raises(ImucalError, match="--format text"):
        SerialBinarySource(fake.port, 115200, 2, 250, 3, 100.0, handshake_timeout=0.5)
    fake.close()


def test_not_an_mpu6050_is_refused(tmp_path):
    fake = FakeArduino(samples(10), who_am_i=0x71)
    fake.start()
    with pytest.raises(ImucalError, match="not an MPU-6050"):
        SerialBinarySource(fake.port, 1_000_000, 2, 250, 3, 100.0)
    fake.close()


def test_frame_encoders_agree():
    """The vectorised encoder (emulators, benchmarks) equals the one-frame-at-a-time one."""
    raw = samples(50, 9)
    c = np.arange(4294967290, 4294967290 + 50, dtype=np.uint64).astype(np.uint32)
    t = (np.arange(50) * 977).astype(np.uint32)
    one_by_one = b"".join(sp.encode_sample(int(c[i]), int(t[i]), raw[i]) for i in range(50))
    assert sp.encode_samples(c, t, raw) == one_by_one


def test_text_format_capture(tmp_path):
    raw = samples(800, 4)
    fake = FakeArduino(raw, 500.0, text=True)
    src = SerialTextSource(fake.port, 115200, 2, 250, 500.0)
    fake.start()  # the sketch prints from now on (a line begun before we listen is cut)
    path = tmp_path / "text.mcap"
    cap.record(src, path, stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0)
    fake.close()
    s = read_session(path)
    assert np.array_equal(s.raw, raw) and s.config.source == "serial-text"
    for line, expect in (("a/g:\t1\t-2\t3\t4\t5\t6", (1, -2, 3, 4, 5, 6)),
                         ("1,2,3,4,5,6,7", (1, 2, 3, 4, 5, 6, 7)), ("1 2 3", None),
                         ("x: 1 2 3 4 5 y", None), ("99999 0 0 0 0 0", None)):
        assert sp.parse_text_line(line) == expect


def test_i2c_driver_reads_every_sample(tmp_path):
    raw = samples(600, 5)
    bus = FakeMpuBus(raw, 1000.0, read_period_s=0.02)  # 20 samples per read: never overflows
    src = I2CSource(bus, 0x68, 8, 1000, 1, 1000.0, clock=lambda: int(bus.vt * 1e9))
    assert bus.regs[0x1C] == 2 << 3 and bus.regs[0x1B] == 2 << 3 and bus.regs[0x1A] == 1
    assert bus.regs[0x19] == 0 and bus.regs[0x23] == 0xF8
    path = tmp_path / "i2c.mcap"
    cap.record(src, path, stop=lambda: bus.produced >= len(raw) and len(bus.fifo) == 0)
    s = read_session(path)
    assert np.array_equal(s.raw, raw) and s.dropped == 0 and s.config.source == "i2c"
    assert bus.closed


def test_i2c_overflow_recovery_counts_the_loss(tmp_path):
    """A reader that stalls for 150 ms at 1 kHz: the 1024-byte FIFO (73 samples) overflows,
    the driver resets it and the counter jumps by the samples produced meanwhile."""
    raw = samples(3000, 6)
    bus = FakeMpuBus(raw, 1000.0, read_period_s=0.01)
    src = I2CSource(bus, 0x68, 2, 250, 3, 1000.0, clock=lambda: int(bus.vt * 1e9))
    rec = cap.Recorder(tmp_path / "ovf.mcap", src.config)
    for k in range(40):
        ch = src.read(0.001)
        if ch is not None:
            rec.add(ch)
        if k == 10:
            bus.advance(0.15)  # the reader stalls for 150 ms
    rec.close()
    s = read_session(tmp_path / "ovf.mcap")
    # the stall overflows the FIFO (a loaded machine may add another one by its own delays)
    assert rec.stats.overflows >= 1 and s.dropped > 73
    c = s.unwrapped_counter()
    first_gap = int(np.flatnonzero(np.diff(c) > 1)[0]) + 1
    assert np.array_equal(s.raw[:first_gap], raw[:first_gap])  # before the loss: intact
    # the driver's estimate of each loss is within a few samples of what the chip overwrote
    produced_before_last = bus.produced - len(bus.fifo) // 14
    assert abs((s.samples + s.dropped) - produced_before_last) <= 25 * rec.stats.overflows


def test_i2c_refuses_other_chips():
    with pytest.raises(ImucalError, match="not an MPU-6050"):
        I2CSource(FakeMpuBus(samples(10), 100.0, who_am_i=0x70), 0x68, 2, 250, 3, 100.0)
    with pytest.raises(ImucalError, match="no device answers"):
        I2CSource(FakeMpuBus(samples(10), 100.0), 0x69, 2, 250, 3, 100.0)


class PoseSource:
    """A still sensor the "user" moves when told: ``place(up)`` sets the orientation."""

    def __init__(self, rate=200.0):
        from imucal.session.model import SensorConfig

        self.config = SensorConfig(rate_hz=rate, source="test")
        self.up = np.array([0.0, 0.0, 1.0])
        self.n = 0
        self.rng = np.random.default_rng(0)

    def place(self, up):
        self.up = np.asarray(up, float) / np.linalg.norm(up)

    def read(self, timeout=0.1):
        from imucal.device.sources import Chunk

        k = 50
        raw = np.zeros((k, 7), np.int16)
        raw[:, 0:3] = np.rint(self.up * 16384 + self.rng.normal(0, 20, (k, 3)))
        raw[:, 4:7] = np.rint(self.rng.normal(0, 3, (k, 3)))
        c = np.arange(self.n, self.n + k, dtype=np.uint32)
        self.n += k
        dev = (c.astype(np.uint64) * 5000).astype(np.uint64)
        return Chunk(raw, c, dev, dev * 1000)

    def close(self):
        pass


def test_guided_six_position(tmp_path):
    src = PoseSource()
    said = []
    script = {"z up": (0, 0, 1), "z down": (0, 0, -1), "x up": (1, 0, 0), "x down": (-1, 0, 0),
              "y up": (0, 1, 0), "y down": (0, -1, 0)}
    wrong_once = {"done": False}

    def say(msg):
        said.append(msg)
        for label, up in script.items():
            if f"with its {label}" in msg:
                if label == "x up" and not wrong_once["done"]:
                    wrong_once["done"] = True
                    src.place((0, 1, 0))  # the user gets it wrong once
                else:
                    src.place(up)

    path = tmp_path / "six.mcap"
    stats = cap.guided(src, path, "six-position", 6, 400, say)
    assert stats.ended_by == "done" and stats.poses == 6
    assert any("Expected x up" in m for m in said)
    s = read_session(path)
    assert [p.label for p in s.poses] == list(script)
    from imucal.analysis.calibrate import calibrate
    from imucal.io.imu_data import from_session

    assert calibrate(from_session(s)).method == "six"


def test_guided_multi_position_warns_on_repeats(tmp_path):
    src = PoseSource()
    said = []
    ups = iter([(0, 0, 1), (0, 0, 1), (1, 0, 0), (0, 1, 0), (-1, 1, 0)])

    def say(msg):
        said.append(msg)
        if msg.startswith("Pose") and "turn the sensor" in msg:
            src.place(next(ups))

    stats = cap.guided(src, tmp_path / "m.mcap", "multi-position", 4, 300, say)
    assert stats.poses == 4 and any("repeats pose 1" in m for m in said)


def test_capture_cli(tmp_path):
    out = tmp_path / "sim.mcap"
    proc = run_cli("capture", "--source", "sim", "--speed", "50", "--duration", "4", "-o", out)
    assert "duration reached" in proc.stdout
    assert read_session(out).samples > 350
    assert_one_line_error(run_cli("capture", "-o", out, check=False), "--port")
    assert_one_line_error(run_cli("capture", "--port", "/dev/nonexistent-tty", "-o", out,
                                  check=False), "cannot open")


def test_sigterm_stops_cleanly_with_a_valid_file(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "term.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                             "--duration", "60", "-o", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(300):  # the file exists once the capture runs (start-up may be slow)
        if out.exists():
            break
        time.sleep(0.1)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "stopped" in stdout, stderr
    s = read_session(out)
    assert not s.truncated and 20 < s.samples < 6000
    assert not os.path.exists(str(out) + ".tmp")
