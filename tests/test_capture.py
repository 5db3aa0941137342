"""Capture through real pseudo-terminals and an smbus2-level MPU-6050 emulator: bit-exact
samples, exact drop counting, fault injection, a vanishing port, text sketches, I2C overflow
recovery, guided poses, and the CLI."""

import json

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here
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
    fake = FakeArduino(samples(10), who_am_i=0xFF)
    fake.start()
    with pytest.raises(ImucalError, match=r"WHO_AM_I = 0xff \(nothing.*accepted: 0x68 MPU-6050"):
        SerialBinarySource(fake.port, 1_000_000, 2, 250, 3, 100.0)
    fake.close()


def test_clone_chip_is_accepted_and_named_in_the_session(tmp_path):
    raw = samples(500, 12)
    s, stats, src = run_binary(tmp_path, FakeArduino(raw, 1000.0, who_am_i=0x98), 500)
    assert np.array_equal(s.raw, raw) and s.config.device.startswith("ICM-20689")
    assert "512 bytes" in s.config.note and any("ICM-20689" in e for e in stats.events)
    assert stats.overflows == 0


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


def i2c_source(bus, rate=1000.0, dlpf=1, accel=8, gyro=1000):
    return I2CSource(bus, 0x68, accel, gyro, dlpf, rate, clock=bus.clock_ns, sleep=bus.sleep)


def identify(bus, raw):
    """The chip's sample number of each recorded row (-1 if the chip never produced it)."""
    index = {row.tobytes(): i for i, row in enumerate(bus.output[:bus.produced])}
    return np.array([index.get(row.tobytes(), -1) for row in raw])


def record_i2c(tmp_path, bus, src, until=None, stall=None, spare=0):
    """Reads until the fake has produced all its samples and the FIFO is empty (with ``spare``:
    until it has at most that many left, so that it never stops sampling while the host is
    away, which a real chip does not); ``stall(k)`` may stall the host before read k."""
    rec = cap.Recorder(tmp_path / "i2c.mcap", src.config)
    k = 0
    while ((bus.produced < len(bus.samples) - spare or (not spare and len(bus.fifo)))
           and (until is None or k < until)):
        if stall is not None:
            stall(k)
        ch = src.read(0.02)
        if ch is not None:
            rec.add(ch)
        k += 1
    rec.close()
    src.close()
    return read_session(tmp_path / "i2c.mcap"), rec.stats


def test_fake_chip_behaves_like_the_register_map():
    """The emulator's own behaviour, as the register map states it: FIFO_COUNT latched by its
    high byte, an empty FIFO repeating its last byte, byte-level overwrite at overflow with the
    flag left standing by FIFO_RESET, and the sample clock running during transfers."""
    raw = samples(400, 11)
    bus = FakeMpuBus(raw)
    bus.write_byte_data(0x68, 0x6B, 0x01)  # wake
    bus.write_byte_data(0x68, 0x1A, 1)  # 1 kHz
    bus.write_byte_data(0x68, 0x6A, 0x40)
    bus.write_byte_data(0x68, 0x23, 0xF8)
    bus.advance(0.0101)
    n = len(bus.fifo)
    hi = bus.read_byte_data(0x68, 0x72)
    bus.advance(0.005)  # five more samples arrive: the low byte still reads the latched count
    assert (hi << 8 | bus.read_byte_data(0x68, 0x73)) == n != len(bus.fifo)
    k = bus.fifo_index[0]
    got = bus.read_i2c_block_data(0x68, 0x74, 28)
    assert got[:14] == list(bus.output[k].astype(">i2").tobytes())
    bus.write_byte_data(0x68, 0x6A, 0x44)  # FIFO_RESET
    assert len(bus.fifo) == 0 and bus.read_i2c_block_data(0x68, 0x74, 3) == [got[-1]] * 3
    bus.advance(0.2)  # 200 samples into 1024 bytes: overwritten byte by byte
    assert bus.overflow and len(bus.fifo) == 1024
    first = bus.fifo_index[0]
    assert bus.fifo_index.count(first) < 14  # the oldest sample is cut: the alignment is gone
    bus.write_byte_data(0x68, 0x6A, 0x44)
    assert bus.read_byte_data(0x68, 0x3A) & 0x10  # FIFO_RESET left the flag; reading clears it
    assert not bus.read_byte_data(0x68, 0x3A) & 0x10
    t = bus.produced
    bus.read_i2c_block_data(0x68, 0x74, 28)  # 31 bytes at 400 kHz ≈ 0.7 ms
    assert bus.produced in (t, t + 1) and bus.vt > 0.2


def test_i2c_driver_reads_every_sample_settled(tmp_path):
    raw = samples(1500, 5)
    bus = FakeMpuBus(raw)
    src = i2c_source(bus)
    assert bus.regs[0x1C] == 2 << 3 and bus.regs[0x1B] == 2 << 3 and bus.regs[0x1A] == 1
    assert bus.regs[0x19] == 0 and bus.regs[0x23] == 0xF8
    s, stats = record_i2c(tmp_path, bus, src)
    where = identify(bus, s.raw)
    # a contiguous run of what the chip produced, bit for bit, numbered without gaps
    assert s.samples > 1300 and s.dropped == 0 and stats.overflows == 0
    assert np.array_equal(where, where[0] + np.arange(s.samples))
    assert np.array_equal(s.unwrapped_counter(), np.arange(s.samples))
    # settled: no sample from the first 100 ms after wake (the gyro transient), and the gyro
    # equals the true signal
    assert where[0] >= 100 and np.array_equal(s.raw, raw[where])
    assert s.config.source == "i2c" and s.config.device == "MPU-6050" and bus.closed


@pytest.mark.parametrize("ppm,exact", [(0.0, True), (5000.0, False)])
def test_i2c_overflow_never_returns_shifted_samples_and_counts_the_loss(tmp_path, ppm, exact):
    """The host stalls at random (a loaded Linux machine), and sometimes inside a burst: the
    FIFO overflows, byte by byte, also while it is being read. Every stored sample is one the
    chip produced, in order, and each counter gap is the number of samples really lost: exactly
    when the chip's clock runs with the host's, within one when it is 0.5 % off (the period is
    fitted as the capture goes)."""
    raw = samples(8000, 6)
    bus = FakeMpuBus(raw, clock_ppm=ppm)
    src = i2c_source(bus)
    rng = np.random.default_rng(3)
    state = {"blocks": 0}

    def stall_mid_burst(b):
        state["blocks"] += 1
        if state["blocks"] % 37 == 0:
            b.advance(float(rng.uniform(0.02, 0.09)))

    bus.before_fifo_block = stall_mid_burst

    def stall(k):
        if rng.random() < 0.08:
            bus.advance(float(rng.uniform(0.03, 0.12)))

    s, stats = record_i2c(tmp_path, bus, src, stall=stall)
    where = identify(bus, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)  # never a shifted sample
    c = s.unwrapped_counter()
    jumps = np.flatnonzero(np.diff(c) > 1)
    assert stats.overflows >= 5 and len(jumps) >= 5
    assert np.array_equal(np.diff(where) > 1, np.diff(c) > 1)  # gaps where samples are missing
    error = np.diff(c)[jumps] - np.diff(where)[jumps]
    assert np.abs(error).max() <= (0 if exact else 1), error
    assert (error == 0).mean() > 0.8
    assert s.dropped == (c[-1] - c[0] + 1) - s.samples


def _i2c_gap_errors(tmp_path, bus):
    """Records from ``bus`` (up to its last 1000 samples) with the host stalling 80-120 ms
    before 8 % of the reads (the FIFO overflows); each counter gap less the samples really
    missing there."""
    rng = np.random.default_rng(3)

    def stall(k):
        if rng.random() < 0.08:
            bus.advance(float(rng.uniform(0.08, 0.12)))

    s, stats = record_i2c(tmp_path, bus, i2c_source(bus), stall=stall, spare=1000)
    where = identify(bus, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)  # never a shifted sample
    c = s.unwrapped_counter()
    assert np.array_equal(np.diff(where) > 1, np.diff(c) > 1)
    assert s.dropped == (c[-1] - c[0] + 1) - s.samples
    jumps = np.flatnonzero(np.diff(c) > 1)
    return np.diff(c)[jumps] - np.diff(where)[jumps], stats


@pytest.mark.parametrize("ppm,tolerance,wrong", [(0.0, 0, 0), (5000.0, 1, 2)])
@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
@pytest.mark.parametrize("hold_s", [0.003, 0.012])
def test_i2c_overflow_counts_the_loss_when_a_sample_falls_during_the_fifo_enable(
        tmp_path, hold_s, fraction, ppm, tolerance, wrong):
    """After every overflow's reset the chip takes a sample while the FIFO_EN write is on the
    bus (that far into it), which is not in the FIFO, and the host is then held (a loaded
    machine), so the first count after the reset already holds samples and the window that
    count opens begins before the write: the sample before the first fits it too. Bounded by the
    write's end as well, every gap is exact (0.5 % off: within one, at most 2 off). Without that
    bound (b02010d's parent), held 3 ms: 5-6 of 7 gaps one short (0.5 % off: 5 of 7). Held
    12 ms, past the driver's polling time (3 periods + 5 ms), the first count was never taken
    and the loss was extrapolated from the last good count: 6 of 6 gaps one or two short
    (0.5 % off: 4-5 of 7); the driver now polls at least once."""
    bus = FakeMpuBus(samples(7000, 6), clock_ppm=ppm, enable_race_at=fraction,
                     after_enable_s=hold_s)
    error, stats = _i2c_gap_errors(tmp_path, bus)
    assert stats.overflows >= 5 and len(error) >= 5
    assert bus.enable_races >= stats.overflows  # the race was met at every re-enable
    assert np.abs(error).max() <= tolerance and np.count_nonzero(error) <= wrong, error


def test_i2c_stale_overflow_flag_does_not_discard_the_next_burst():
    """FIFO_RESET leaves INT_STATUS.FIFO_OFLOW standing: after a reset the driver must clear it,
    or the next good burst is thrown away as if it had overflowed."""
    from imucal.device.i2c import Mpu6050

    bus = FakeMpuBus(samples(2000, 8))
    dev = Mpu6050(bus, clock=bus.clock_ns, sleep=bus.sleep)
    dev.check()
    dev.configure(2, 250, 1, 0)
    dev.start(discard=0)
    at_start = bus.produced
    bus.advance(0.09)  # 90 samples into a 73-sample FIFO
    first = dev.read_fifo()
    assert first.lost >= 73 and len(first.raw) == 0 and "overflow" in first.reason
    bus.advance(0.02)
    good = dev.read_fifo()
    assert good.lost == 0 and 19 <= len(good.raw) <= 21
    where = identify(bus, good.raw)
    assert np.array_equal(where, where[0] + np.arange(len(where)))
    assert abs(good.first_index - (where[0] - at_start)) <= 1  # numbered from the start


@pytest.mark.parametrize("bus_hz,rate,keeps_up", [(100e3, 1000.0, False), (62.5e3, 500.0, False),
                                                  (62.5e3, 333.3, True), (400e3, 1000.0, True)])
def test_i2c_rate_either_keeps_up_or_is_refused(tmp_path, bus_hz, rate, keeps_up):
    """1 kHz needs 14 kB/s of FIFO reads: a 100 kHz bus (the Raspberry Pi default) carries about
    700 samples/s, a Pi 3's 62.5 kHz about 440. The driver measures what the bus carries and
    refuses a rate it cannot sustain, naming the fix; a rate it accepts loses nothing."""
    raw = samples(2000, 9)
    bus = FakeMpuBus(raw, bus_hz=bus_hz)
    if not keeps_up:
        with pytest.raises(ImucalError, match="dtparam=i2c_arm_baudrate=400000"):
            i2c_source(bus, rate=rate)
        return
    s, stats = record_i2c(tmp_path, bus, i2c_source(bus, rate=rate))
    where = identify(bus, s.raw)
    assert s.dropped == 0 and stats.overflows == 0 and s.samples > 1500
    # 333 Hz keeps a 62.5 kHz bus 76 % busy: accepted with a warning
    assert any("% busy" in e for e in stats.events) == (bus_hz < 400e3)
    assert np.array_equal(where, where[0] + np.arange(s.samples))


def test_i2c_accelerometer_repeats_above_1khz(tmp_path):
    """At 2 kHz (DLPF 0, SMPLRT_DIV 3) the chip repeats each accelerometer value once: the
    recording keeps what the chip produced and says so."""
    raw = samples(3000, 10)
    bus = FakeMpuBus(raw)
    s, stats = record_i2c(tmp_path, bus, i2c_source(bus, rate=2000.0, dlpf=0))
    assert s.config.rate_hz == 2000.0 and s.dropped == 0
    where = identify(bus, s.raw)
    assert (where >= 0).all() and np.array_equal(s.raw[:, 4:7], raw[where, 4:7])
    pairs = s.raw[(where % 2 == 0)[:-1].nonzero()[0]]
    nxt = s.raw[(where % 2 == 0)[:-1].nonzero()[0] + 1]
    assert np.array_equal(pairs[:, 0:3], nxt[:, 0:3]) or \
        np.array_equal(s.raw[1::2][:len(s.raw[2::2]), 0:3], s.raw[2::2, 0:3])
    assert "accelerometer repeats" in s.config.note and any("repeats" in e for e in stats.events)


@pytest.mark.parametrize("who,name,warns", [(0x68, "MPU-6050", False), (0x72, "clone", True),
                                            (0x98, "ICM-20689", True), (0x70, "MPU-6500", True)])
def test_i2c_accepts_compatible_chips_and_names_them(who, name, warns):
    src = i2c_source(FakeMpuBus(samples(100), who_am_i=who))
    assert name in src.config.device and src.config.firmware_version == f"WHO_AM_I {hex(who)}"
    assert bool(src.events) == warns and (not warns or "FIFO" in src.events[0] or
                                          "register map" in src.events[0])


def test_i2c_refuses_other_chips_saying_what_was_read():
    with pytest.raises(ImucalError, match=r"0x12 \(ICM-20602\): not an MPU-6050.*accepted: 0x68"):
        i2c_source(FakeMpuBus(samples(10), who_am_i=0x12))
    with pytest.raises(ImucalError, match="no device answers"):
        I2CSource(FakeMpuBus(samples(10), address=0x69), 0x68, 2, 250, 3, 100.0)


class PoseSource:
    """A still sensor the "user" moves when told: ``place(up)`` sets the orientation."""

    def __init__(self, rate=200.0):
        from imucal.session.model import SensorConfig

        self.config = SensorConfig(rate_hz=rate, source="test")
        self.up = np.array([0.0, 0.0, 1.0])
        self.n = 0
        self.rng = np.random.default_rng(0)

        self.bumps = []
        """(first sample, samples, up): the sensor knocked to ``up`` for a moment."""

    def place(self, up):
        self.up = np.asarray(up, float) / np.linalg.norm(up)

    def bump(self, after, n, up):
        """Knock the sensor to ``up`` for ``n`` samples, ``after`` samples from now."""
        self.bumps.append((self.n + after, n, np.asarray(up, float) / np.linalg.norm(up)))

    def read(self, timeout=0.1):
        from imucal.device.sources import Chunk

        k = 50
        raw = np.zeros((k, 7), np.int16)
        ups = np.tile(self.up, (k, 1))
        for first, n, up in self.bumps:
            ups[max(0, first - self.n):max(0, first + n - self.n)] = up
        raw[:, 0:3] = np.rint(ups * 16384 + self.rng.normal(0, 20, (k, 3)))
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


def test_guided_pose_is_checked_over_its_whole_span(tmp_path):
    """Session 8, T8-11: the guide checked only a pose's last second (``Recorder.last`` keeps
    one second) but annotated the whole span. A knock 250 samples into the z-down hold (50
    samples tilted 30°, 1.3 s before the pose's end at 200 Hz) was annotated as still; now the
    hold starts again after it and the pose holds none of it."""
    src = PoseSource()
    said = []
    script = {"z up": (0, 0, 1), "z down": (0, 0, -1), "x up": (1, 0, 0), "x down": (-1, 0, 0),
              "y up": (0, 1, 0), "y down": (0, -1, 0)}

    def say(msg):
        said.append(msg)
        for label, up in script.items():
            if f"with its {label}" in msg:
                src.place(up)
                if label == "z down" and not src.bumps:
                    src.bump(250, 50, (0.5, 0, -np.sqrt(0.75)))

    path = tmp_path / "six.mcap"
    stats = cap.guided(src, path, "six-position", 6, 400, say)
    assert stats.ended_by == "done" and stats.poses == 6
    first, n, _ = src.bumps[0]
    s = read_session(path)
    for p in s.poses:
        assert p.stop_counter - p.start_counter + 1 == 400  # exactly the samples checked
        assert p.stop_counter < first or p.start_counter >= first + n, (p, first)
        a, b = s.pose_rows(p)
        acc = s.raw[a:b, 0:3] * s.config.accel_scale
        assert np.linalg.norm(acc.std(axis=0)) < 0.03  # the noise (20 counts, 0.012 m/s²/axis)
    assert sum("moved during the pose" in m for m in said) == 1


def test_guided_capture_of_the_simulator_annotates_its_still_poses(tmp_path):
    """Session 8, T8-11: `capture --source sim --scenario six-position --guided six-position`
    annotated five of six poses over the turn to the next (accelerometer σ 6.8–9.9 m/s²) and
    calibrate failed on it. Each annotated pose now lies inside the simulator's own still hold
    of that label (its truth), and calibrate recovers the simulated accelerometer bias."""
    from imucal.analysis.calibrate import calibrate
    from imucal.device.sources import SimSource
    from imucal.io.imu_data import from_session
    from imucal.sim.simulator import SimSettings

    spp = 1000
    settings = SimSettings(scenario="six-position", rate_hz=100.0, **cap.sim_guided_poses(
        "six-position", "six-position", 6, spp, 100.0))
    src = SimSource(settings, speed=400.0)
    truth = {p.label: p for p in src.poses}
    bias = np.array(src.sim.errors.to_dict()["accel_bias"])
    path = tmp_path / "guided.mcap"
    stats = cap.guided(src, path, "six-position", 6, spp, say=lambda msg: None)
    assert stats.ended_by == "done"
    s = read_session(path)
    assert [p.label for p in s.poses] == [label for label, _ in cap.SIX]
    for p in s.poses:
        t = truth[p.label]
        assert t.start_counter <= p.start_counter and p.stop_counter <= t.stop_counter, (p, t)
    result = calibrate(from_session(s))
    assert np.abs(result.accel_bias - bias).max() < 0.02  # m/s², 2 mg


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
    proc = run_here("capture", "--source", "sim", "--speed", "50", "--duration", "4", "-o", out)
    assert "duration reached" in proc.stdout
    assert read_session(out).samples > 350
    assert_one_line_error(run_here("capture", "-o", out, check=False), "already exists")
    other = tmp_path / "other.mcap"
    assert_one_line_error(run_here("capture", "-o", other, check=False), "--port")
    assert_one_line_error(run_here("capture", "--port", "/dev/nonexistent-tty", "-o", other,
                                  check=False), "cannot open")


def test_sigterm_stops_cleanly_with_a_valid_file(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "term.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                             "-o", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(300):  # the file exists once the capture runs (start-up may be slow)
        if out.exists():
            break
        time.sleep(0.1)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    # open-ended: SIGTERM is the stop button, as Ctrl-C (a --duration cut short by it is
    # interrupted, exit 143: tests/test_sigterm.py)
    assert proc.returncode == 0 and "stopped (SIGTERM)" in stdout, stderr
    s = read_session(out)
    assert not s.truncated and 20 < s.samples < 6000
    assert not os.path.exists(str(out) + ".tmp")


@pytest.mark.parametrize("speed", ["1000", "20"])
def test_duration_is_the_recording_s_own_time_whatever_the_speed(tmp_path, speed):
    """Tester's F10: --duration 5 --speed 100 recorded 980 samples (9.8 s), a different count
    each run: a source's read at high speed returns many seconds of samples at once."""
    out = tmp_path / "d.mcap"
    proc = run_here("capture", "--source", "sim", "--scenario", "static", "--rate", "100",
                   "--duration", "3", "--speed", speed, "-o", out)
    assert "duration reached" in proc.stdout
    s = read_session(out)
    assert s.samples == 300 and s.dropped == 0
    span_s = (int(s.device_time_us[-1]) - int(s.device_time_us[0])) * 1e-6
    assert 2.9 < span_s < 3.0


def test_a_board_that_resets_mid_capture_is_restarted_and_recorded_on(tmp_path):
    """A brown-out: the imucal firmware comes back silent at its defaults, waiting for its
    configuration. The source sends CFG and START again after a second of silence, and the
    recording goes on as a second run (a restart: every sample kept, none counted as dropped)."""
    raw = samples(3000, 9)
    fake = FakeArduino(raw, 500.0, reset_after=1200, reset_boot_s=0.3)
    fake.start()
    src = SerialBinarySource(fake.port, 1_000_000, 4, 500, 2, 500.0)
    path = tmp_path / "reset.mcap"
    stats = cap.record(src, path, duration=None,
                       stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0)
    fake.close()
    s = read_session(path, warn=False)
    assert np.array_equal(s.raw, raw)  # both runs, every sample
    assert s.dropped == 0 and len(s.restarts) >= 1 and int(s.restarts[0]) == 1200
    # asked again (more than once if the fake was slow to boot on a busy machine)
    assert sum(c.startswith("CFG 4 500 2") for c in fake.commands) >= 2
    words = " ".join(stats.events)
    assert "no data from the firmware" in words and "answered again" in words


@pytest.mark.parametrize("poses", ["1", "3"])
def test_guided_multi_position_refuses_poses_calibrate_cannot_fit(tmp_path, poses):
    """Session 9 T9-7: `--guided multi-position --poses 3` recorded a guided session that
    calibrate then refused (it needs 4 poses); the capture is refused before it starts."""
    out = tmp_path / "g.mcap"
    proc = run_here("capture", "--source", "sim", "--scenario", "multi-position", "--guided",
                    "multi-position", "--poses", poses, "--speed", "1000", "-o", out,
                    check=False)
    assert_one_line_error(proc, f"--poses {poses}: `imucal calibrate` needs at least 4 poses",
                          "give --poses 12 or more")
    assert not out.exists()
    # the 4 is calibrate's own: a 3-pose recording is refused by it
    three = tmp_path / "three.mcap"
    run_here("simulate", "multi-position", "--poses", "3", "--samples-per-pose", "300", "-o",
             three)
    assert "a calibration needs at least 4" in run_here("calibrate", three, check=False).stderr


def test_guided_multi_position_warns_of_a_partial_model_and_calibrates(tmp_path):
    out = tmp_path / "g4.mcap"
    proc = run_here("capture", "--source", "sim", "--scenario", "multi-position", "--guided",
                    "multi-position", "--poses", "4", "--speed", "1000", "-o", out)
    assert "--poses 4: a calibration of 4 poses fits the accelerometer's bias only" in \
        proc.stderr
    obj = json.loads(run_here("calibrate", out, "--json").stdout)
    assert obj["poses"] == 4 and obj["accel"]["model"] == 3  # bias only, as warned


def test_a_text_sketch_without_temperature_records_none(tmp_path):
    """Session 9 T9-19: a sketch printing six values (i2cdevlib's MPU6050_raw) got a made-up
    25.00 °C on every sample, which info showed, export wrote and --calibration's temperature
    model corrected by. The session now says it has none, as an imported log without one."""
    raw = samples(800, 4)
    fake = FakeArduino(raw, 500.0, text=True, text_temperature=False)
    src = SerialTextSource(fake.port, 115200, 2, 250, 500.0)
    fake.start()
    path = tmp_path / "six.mcap"
    cap.record(src, path, stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0)
    fake.close()
    s = read_session(path)
    assert np.array_equal(s.raw[:, [0, 1, 2, 4, 5, 6]], raw[:, [0, 1, 2, 4, 5, 6]])
    assert s.metadata["imucal.capture"] == {"temperature": "none"}
    info = json.loads(run_here("info", path, "--json").stdout)
    assert info["temperature_c"] is None
    from imucal.io.load import load_imu

    assert load_imu(path).temp is None
    out = tmp_path / "six.csv"
    run_here("export", path, "-o", out)
    assert "temp" not in out.read_text().splitlines()[0].split(",")
    # a sketch that prints the temperature keeps it
    fake = FakeArduino(raw, 500.0, text=True)
    src = SerialTextSource(fake.port, 115200, 2, 250, 500.0)
    fake.start()
    seven = tmp_path / "seven.mcap"
    cap.record(src, seven, stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0)
    fake.close()
    assert "imucal.capture" not in read_session(seven).metadata
    assert load_imu(seven).temp is not None
