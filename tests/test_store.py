"""The MCAP session store: exact round trips, agreement with the mcap library, truncation, bad input."""

import struct
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from imucal.errors import ImucalError, ImucalWarning
from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig, unwrap_counter
from imucal.session.reader import read_session, read_session_reference, truncation_reason
from imucal.session.writer import SessionWriter, write_session


def random_samples(n: int, seed: int = 0, counter0: int = 0):
    rng = np.random.default_rng(seed)
    raw = rng.integers(-32768, 32768, (n, 7), dtype=np.int64).astype(np.int16)
    raw[0] = [-32768, 32767, 0, -1, 1, 32767, -32768]  # extremes survive bit-exactly
    counter = ((counter0 + np.arange(n, dtype=np.int64)) % (1 << 32)).astype(np.uint32)
    dev = np.cumsum(rng.integers(900, 1100, n)).astype(np.uint64)
    log = (1_700_000_000_000_000_000 + np.arange(n, dtype=np.uint64) * 1_000_000).astype(np.uint64)
    return raw, counter, dev, log


@pytest.mark.parametrize("compression", ["lz4", "zstd", ""])
def test_round_trip_is_bit_exact(tmp_path, compression):
    n = 50_001
    raw, counter, dev, log = random_samples(n, counter0=(1 << 32) - 1000)  # counter wraps
    cfg = SensorConfig(accel_range_g=4, gyro_range_dps=1000, dlpf_cfg=2, smplrt_div=4,
                       rate_hz=200.0, i2c_address=0x69, source="serial", firmware_version="1.2",
                       host="bench", start_time="2026-12-12T08:00:00+00:00")
    q = np.random.default_rng(1).normal(size=(n, 4))
    omega = np.random.default_rng(2).normal(size=(n, 3))
    path = tmp_path / "s.mcap"
    with SessionWriter(path, cfg, truth_params={"gravity": 9.81, "m": [[1, 2], [3, 4]]},
                       with_truth=True, compression=compression, chunk_samples=4096, layout="samples") as w:
        for a in range(0, n, 7777):  # uneven pieces, as a live capture delivers them
            s = slice(a, a + 7777)
            w.write_samples(raw[s], counter[s], dev[s], log[s])
            w.write_truth(counter[s], q[s], omega[s], log[s])
        w.write_pose(Pose(0, 5, 900, "z up", [0.0, 0.0, 1.0]), int(log[5]))
        w.write_pose(Pose(1, 1000, 2000, "x up"), int(log[1000]))
    s = read_session(path)
    assert not s.truncated
    assert s.raw.dtype == np.int16 and np.array_equal(s.raw, raw)
    assert np.array_equal(s.counter, counter)
    assert np.array_equal(s.device_time_us, dev)
    assert np.array_equal(s.log_time_ns, log)
    assert np.array_equal(s.truth.q, q) and np.array_equal(s.truth.omega, omega)
    assert s.config == cfg
    assert s.truth_params == {"gravity": 9.81, "m": [[1, 2], [3, 4]]}
    assert [p.label for p in s.poses] == ["z up", "x up"] and s.poses[0].expected_up == [0, 0, 1]
    assert s.dropped == 0
    assert unwrap_counter(s.counter)[-1] - unwrap_counter(s.counter)[0] == n - 1


def test_fast_reader_equals_mcap_library_reader(multi_session):
    fast = read_session(multi_session)
    slow = read_session_reference(multi_session)
    assert np.array_equal(fast.raw, slow["raw"])
    assert np.array_equal(fast.counter, slow["counter"])
    assert np.array_equal(fast.device_time_us, slow["device_time_us"])
    assert np.array_equal(fast.log_time_ns, slow["log_time"])


def test_reads_files_written_by_the_mcap_library(tmp_path):
    """Chunks mixing channels, schemas inside chunks, message indexes, zstd: the general layout
    other tools (mcap CLI, Foxglove) write. The fast path must split runs correctly."""
    n = 3000
    raw, counter, dev, log = random_samples(n, seed=4)
    path = tmp_path / "lib.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=20_000)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(ss.SAMPLE_SCHEMA, "ros2msg", ss.SAMPLE_MSGDEF.encode())
        cid = w.register_channel(ss.SAMPLE_TOPIC, "cdr", sid)
        other = w.register_channel("/other", "json", 0)
        w.add_metadata(ss.CONFIG_METADATA, {"accel_range_g": "8", "source": "serial"})
        for i in range(n):
            payload = struct.pack("<IQI7h", ss.CDR_LE_HEADER, int(dev[i]), int(counter[i]),
                                  *raw[i].tolist())
            w.add_message(cid, log_time=int(log[i]), data=payload, publish_time=int(log[i]))
            if i % 97 == 0:  # interleave another channel's variable-size messages
                w.add_message(other, log_time=int(log[i]), data=b'{"x": %d}' % i,
                              publish_time=int(log[i]))
        w.finish()
    s = read_session(path)
    assert s.samples == n and np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.config.accel_range_g == 8 and s.config.source == "serial"
    assert s.compression == "zstd"


def test_imucal_messages_without_their_configuration_are_refused(tmp_path):
    """T7-2: another tool's copy of the messages without the metadata (``mcap filter`` without
    --include-metadata) holds raw counts whose ranges are unknown: refused, not read at
    ±2 g / ±250 deg/s."""
    n = 500
    raw, counter, dev, log = random_samples(n, seed=5)
    path = tmp_path / "nometa.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4)
        w.start(profile="ros2", library="mcap-cli")
        sid = w.register_schema(ss.SAMPLE_SCHEMA, "ros2msg", ss.SAMPLE_MSGDEF.encode())
        cid = w.register_channel(ss.SAMPLE_TOPIC, "cdr", sid)
        for i in range(n):
            payload = struct.pack("<IQI7h", ss.CDR_LE_HEADER, int(dev[i]), int(counter[i]),
                                  *raw[i].tolist())
            w.add_message(cid, log_time=int(log[i]), data=payload, publish_time=int(log[i]))
        w.finish()
    with pytest.raises(ImucalError, match=r"no configuration record \(imucal.config.*"
                                          r"--include-metadata"):
        read_session(path)


def test_messages_decode_with_ros2_tools(flight_session, tmp_path):
    """Foxglove / ROS 2 readers decode every field from the ros2msg schema and CDR payload
    (the per-sample layout; test_store_blocks.py decodes the block layout)."""
    from mcap_ros2.decoder import DecoderFactory

    s = read_session(flight_session)
    per_sample = tmp_path / "per_sample.mcap"
    write_session(per_sample, s, layout="samples")
    seen = {}
    with open(per_sample, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _sch, ch, _msg, dec in reader.iter_decoded_messages(
                topics=[ss.SAMPLE_TOPIC, ss.TRUTH_TOPIC]):
            if ch.topic not in seen:
                seen[ch.topic] = dec
            if len(seen) == 2:
                break
    m = seen[ss.SAMPLE_TOPIC]
    assert [m.accel_x, m.accel_y, m.accel_z, m.temperature, m.gyro_x, m.gyro_y, m.gyro_z] == \
        s.raw[0].tolist()
    assert m.counter == s.counter[0] and m.device_time_us == s.device_time_us[0]
    t = seen[ss.TRUTH_TOPIC]
    assert [t.qw, t.qx, t.qy, t.qz] == s.truth.q[0].tolist() and t.counter == s.truth.counter[0]


def _write_unclosed(path, n=40_000, chunk=4096):
    raw, counter, dev, log = random_samples(n, seed=9)
    w = SessionWriter(path, SensorConfig(source="serial"), chunk_samples=chunk, layout="samples")
    w.write_samples(raw, counter, dev, log)
    w.flush()
    w.abort()  # the process died: no summary, no footer
    return raw


def test_unclosed_file_loads_everything_flushed(tmp_path):
    path = tmp_path / "crash.mcap"
    raw = _write_unclosed(path)
    with pytest.warns(ImucalWarning, match="no summary"):
        s = read_session(path)
    assert s.truncated and np.array_equal(s.raw, raw)
    assert s.config.source == "serial"
    # the reason is a field of the session, not smuggled through its metadata
    assert "no summary" in s.truncation and truncation_reason(s) == s.truncation
    assert all(not k.startswith("_") for k in s.metadata)


@pytest.mark.parametrize("cut", [0.93, 0.5, 0.11])
def test_file_cut_mid_chunk_loads_up_to_last_complete_chunk(tmp_path, cut):
    path = tmp_path / "cut.mcap"
    raw = _write_unclosed(path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    with pytest.warns(ImucalWarning, match="cut short"):
        s = read_session(path)
    assert s.truncated and 0 < s.samples < len(raw)
    assert s.samples % 4096 == 0  # whole chunks only
    assert np.array_equal(s.raw, raw[: s.samples])
    assert s.recovered_bytes <= s.file_bytes


def test_repair_writes_a_complete_file(tmp_path):
    path = tmp_path / "cut.mcap"
    raw = _write_unclosed(path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.7)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        broken = read_session(path)
    fixed = tmp_path / "fixed.mcap"
    write_session(fixed, broken, layout="samples")
    s = read_session(fixed)
    assert not s.truncated and np.array_equal(s.raw, raw[: broken.samples])
    with open(fixed, "rb") as f:  # indexed: the mcap library finds the summary
        summary = make_reader(f).get_summary()
    assert summary.statistics.channel_message_counts[1] == broken.samples


def test_corrupt_chunk_is_caught_by_crc(tmp_path):
    path = tmp_path / "flip.mcap"
    with SessionWriter(path, SensorConfig(), compression="", chunk_samples=1000, layout="samples") as w:
        raw, counter, dev, log = random_samples(5000)
        w.write_samples(raw, counter, dev, log)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.warns(ImucalWarning, match="CRC"):
        s = read_session(path)
    # the damaged chunk is skipped, every other one is read
    assert s.truncated and s.samples == 4000 and s.dropped == 1000
    assert np.array_equal(s.raw, raw[s.counter]) and np.array_equal(s.counter, counter[s.counter])


@pytest.mark.parametrize(
    "content, needle",
    [(b"", "empty"), (b"t,ax\n1,2\n", "not an MCAP"), (b"\x89MCAP0\r\n", "cut short at byte 8")],
)
def test_bad_files_raise_one_clear_error(tmp_path, content, needle):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(ImucalError, match=needle), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        read_session(path)


def test_wrong_schema_is_refused(tmp_path):
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", b"float64 x")
        cid = w.register_channel(ss.SAMPLE_TOPIC, "cdr", sid)
        w.add_message(cid, log_time=1, data=b"\x00\x01\x00\x00" + bytes(8), publish_time=1)
        w.finish()
    with pytest.raises(ImucalError, match="sensor_msgs/msg/Imu"):
        read_session(path)


@pytest.mark.parametrize("capacity", [None, 5000], ids=["no-capacity", "too-small"])
def test_copies_past_the_preallocation_equal_the_reference(tmp_path, monkeypatch, capacity):
    """Runs past a sink's preallocated rows (a damaged or missing count) are copied on the main
    thread into parts; those, and the rows the workers filled before, equal the mcap library's
    reading of the same file. (The general path: the planned one sizes its output from the
    message indexes.)"""
    from imucal.session import reader as rd

    monkeypatch.setattr(rd, "_PLANNED", False)

    n = 40_000
    raw, counter, dev, log = random_samples(n, seed=11)
    path = tmp_path / "p.mcap"
    with SessionWriter(path, SensorConfig(source="serial"), with_truth=True,
                       chunk_samples=3000, layout="samples") as w:
        w.write_samples(raw, counter, dev, log)
        w.write_truth(counter, np.ones((n, 4)), np.zeros((n, 3)), log)
    monkeypatch.setattr(rd._Reader, "capacity_for", lambda self, cid, dtype: capacity)
    s = read_session(path)
    slow = read_session_reference(path)
    assert s.samples == n and np.array_equal(s.raw, slow["raw"]) and np.array_equal(s.raw, raw)
    assert np.array_equal(s.counter, slow["counter"])
    assert np.array_equal(s.device_time_us, slow["device_time_us"])
    assert np.array_equal(s.log_time_ns, slow["log_time"])
    assert np.array_equal(s.truth.counter, counter)


def test_runs_before_a_malformed_record_in_a_sound_chunk_are_kept(tmp_path):
    """A chunk that checks out but holds a malformed message after a run of samples (another
    writer's bug): the run is read, the record is named as damaged, nothing else is lost."""
    from imucal.session import records as mr
    from imucal.session.writer import POSE_CHANNEL, SAMPLE_CHANNEL

    n = 3000
    raw, counter, dev, log = random_samples(n, seed=12)
    path = tmp_path / "m.mcap"
    w = SessionWriter(path, SensorConfig(source="serial"), layout="samples")
    rec = np.empty(n, ss.SAMPLE_RECORD)
    w._fill_header(rec, SAMPLE_CHANNEL, log)
    p = rec["payload"]
    p["encap"], p["device_time_us"], p["counter"], p["raw"] = ss.CDR_LE_HEADER, dev, counter, raw
    bad = struct.pack("<BQH", mr.OP_MESSAGE, 2, POSE_CHANNEL)  # a message too short to hold
    w._write_chunk(rec.tobytes() + bad, int(log[0]), int(log[-1]), SAMPLE_CHANNEL, log,
                   np.arange(n, dtype=np.uint64) * rec.dtype.itemsize)
    w.write_samples(raw[:10], counter[:10] + n, dev[:10], log[:10] + 10**10)  # a later chunk
    w.close()
    with pytest.warns(ImucalWarning, match="damaged record"):
        s = read_session(path)
    assert s.samples == n + 10
    assert np.array_equal(s.raw[:n], raw) and np.array_equal(s.counter[:n], counter)
    assert np.array_equal(s.raw[n:], raw[:10])


def _read_both(path, monkeypatch):
    """The session read by the planned path and by the general one (warnings kept apart)."""
    from imucal.session import reader as rd

    out = []
    for planned in (True, False):
        monkeypatch.setattr(rd, "_PLANNED", planned)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out.append((read_session(path), [str(w.message) for w in caught]))
    return out


def assert_same_session(a, b) -> None:
    for f in ("raw", "counter", "device_time_us", "log_time_ns"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert getattr(a, f).dtype == getattr(b, f).dtype, f
    assert (a.truth is None) == (b.truth is None)
    if a.truth is not None:
        for f in ("counter", "q", "omega"):
            assert np.array_equal(getattr(a.truth, f), getattr(b.truth, f)), f
    assert a.poses == b.poses and a.channels == b.channels and a.metadata == b.metadata
    assert (a.truncated, a.truncation, a.recovered_bytes, a.dropped, a.lost_before,
            a.lost_after) == (b.truncated, b.truncation, b.recovered_bytes, b.dropped,
                              b.lost_before, b.lost_after)


@pytest.mark.parametrize("compression", ["lz4", "zstd", ""])
def test_planned_path_equals_general_path(tmp_path, monkeypatch, compression):
    """The planned path (workers fill the rows each chunk's message index gives it) and the
    general one (the main thread places every run) read the same arrays, poses and counts:
    several channels, uneven pieces, LZ4 chunks of several blocks; and the mcap library reads
    the same samples."""
    n = 70_000
    raw, counter, dev, log = random_samples(n, seed=21)
    q = np.random.default_rng(3).normal(size=(n, 4))
    path = tmp_path / "p.mcap"
    with SessionWriter(path, SensorConfig(rate_hz=1000.0), with_truth=True, ros_imu=True,
                       compression=compression, layout="samples") as w:
        for a in range(0, n, 9999):
            s = slice(a, a + 9999)
            w.write_samples(raw[s], counter[s], dev[s], log[s])
            w.write_truth(counter[s], q[s], q[s, :3], log[s])
            w.write_pose(Pose(a // 9999, a, a + 100, "z up"), int(log[a]))
    from imucal.session import reader as rd

    taken = []
    planned = rd._Reader.process_planned
    monkeypatch.setattr(rd._Reader, "process_planned",
                        lambda self, *a: taken.append(planned(self, *a)) or taken[-1])
    (fast, fast_warn), (general, general_warn) = _read_both(path, monkeypatch)
    assert taken == [True]  # imucal's own layout is read by the planned path
    assert not fast.truncated and not fast_warn and not general_warn
    assert_same_session(fast, general)
    assert np.array_equal(fast.raw, raw) and np.array_equal(fast.truth.q, q)
    assert len(fast.poses) == 8
    slow = read_session_reference(path)
    assert np.array_equal(fast.raw, slow["raw"]) and np.array_equal(fast.log_time_ns, slow["log_time"])


def test_planned_path_equals_general_path_on_damage(tmp_path, monkeypatch):
    """Flipped bits in LZ4 chunks of several blocks: both paths keep the same messages (those
    of the sound blocks), name the same damage and count the same losses."""
    n = 40_000
    raw, counter, dev, log = random_samples(n, seed=22)
    path = tmp_path / "d.mcap"
    with SessionWriter(path, SensorConfig(rate_hz=1000.0), with_truth=True, layout="samples") as w:
        w.write_samples(raw, counter, dev, log)
        w.write_truth(counter, np.ones((n, 4)), np.zeros((n, 3)), log)
    data = path.read_bytes()
    rng = np.random.default_rng(4)
    first = data.index(b"\x04\x22\x4d\x18")  # the first chunk's LZ4 frame
    for at in rng.integers(first, len(data) - 1000, 6):
        bad = tmp_path / "bad.mcap"
        b = bytearray(data)
        b[at] ^= 1 << int(rng.integers(8))
        bad.write_bytes(bytes(b))
        (fast, _), (general, _) = _read_both(bad, monkeypatch)
        assert_same_session(fast, general)
        c = fast.counter.astype(np.int64)
        assert np.array_equal(fast.raw, raw[c]) and np.array_equal(fast.log_time_ns, log[c])


@pytest.mark.parametrize("options", [
    {"block_linked": False, "block_checksum": True},  # as imucal writes them
    {"block_linked": False},
    {"block_linked": True},  # sessions written before independent blocks
    {"block_linked": False, "block_checksum": True, "content_checksum": True,
     "store_size": False},
], ids=["imucal", "no-checksums", "linked", "content-checksum"])
@pytest.mark.parametrize("decoder", ["ctypes", "lz4.block"])
def test_decoding_lz4_into_a_buffer_equals_lz4_frame(monkeypatch, options, decoder):
    """records.decompress_into (block by block into a reused buffer) equals lz4.frame's
    decompress, with the LZ4 library's block decoder or with lz4.block (its fallback), on
    compressible data, incompressible data (blocks stored raw) and a short last block; and it
    refuses a frame that does not decode to the declared size."""
    import os

    import lz4.frame

    from imucal.session import records as mr

    if decoder == "lz4.block":
        monkeypatch.setattr(mr, "_LZ4_DECODE", False)
    else:
        assert mr._lz4_block_decoder() is not None
    rng = np.random.default_rng(0)
    data = rng.integers(0, 20, 300_000).astype(np.uint8).tobytes() + os.urandom(70_000) + bytes(9)
    frame = lz4.frame.compress(data, **options)
    out = np.empty(len(data) + 100, np.uint8)
    got = mr.decompress_into(frame, "lz4", len(data), out)
    assert bytes(got) == data == lz4.frame.decompress(frame)
    for size in (len(data) - 1, len(data) + 1):
        with pytest.raises(ValueError):
            mr.decompress_into(frame, "lz4", size, out)
