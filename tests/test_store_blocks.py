"""The block layout of the session store (docs/session-format.md, "The block layout"): one
message per chunk holding each field as an array. Exact round trips, the same session as the
per-sample layout, every reading path equal, and other MCAP readers decoding every message."""

import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_store import _read_both, assert_same_session, random_samples

from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig
from imucal.session.reader import read_session, read_session_reference
from imucal.session.writer import SessionWriter, write_session

CFG = SensorConfig(accel_range_g=4, gyro_range_dps=1000, dlpf_cfg=2, smplrt_div=4,
                   rate_hz=1000.0, source="serial", start_time="2026-12-12T08:00:00+00:00")


def write_both(tmp_path: Path, n: int, *, compression: str | None = None,
               chunk_samples: int | None = None, piece: int = 7777, seed: int = 0,
               ros_imu: bool = False, flush: bool = False) -> tuple[Path, Path, tuple]:
    """The same samples, truth and poses written in both layouts, in uneven pieces (as a live
    capture delivers them), with a flush after each when ``flush`` (capture's one-second
    flushes)."""
    raw, counter, dev, log = random_samples(n, seed=seed, counter0=(1 << 32) - 1000)
    rng = np.random.default_rng(seed + 1)
    q, omega = rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    paths = []
    for layout in ("samples", "blocks"):
        path = tmp_path / f"{layout}.mcap"
        with SessionWriter(path, CFG, truth_params={"gravity": 9.81}, with_truth=True,
                           compression=compression, chunk_samples=chunk_samples,
                           layout=layout, ros_imu=ros_imu) as w:
            for a in range(0, n, piece):
                s = slice(a, a + piece)
                w.write_samples(raw[s], counter[s], dev[s], log[s])
                w.write_truth(counter[s], q[s], omega[s], log[s])
                if a % (3 * piece) == 0:
                    w.write_pose(Pose(a // piece, a, a + 100, "z up", [0.0, 0.0, 1.0]),
                                 int(log[a]))
                if flush:
                    w.flush()
        paths.append(path)
    return paths[0], paths[1], (raw, counter, dev, log, q, omega)


def same_data(a, b) -> None:
    for f in ("raw", "counter", "device_time_us", "log_time_ns"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert getattr(a, f).dtype == getattr(b, f).dtype, f
    for f in ("counter", "q", "omega"):
        assert np.array_equal(getattr(a.truth, f), getattr(b.truth, f)), f
    assert a.poses == b.poses and a.metadata == b.metadata and a.config == b.config
    assert a.truth_params == b.truth_params
    assert (a.truncated, a.dropped, a.lost_before, a.lost_after, a.lost_messages) == \
        (b.truncated, b.dropped, b.lost_before, b.lost_after, b.lost_messages)


@pytest.mark.parametrize("compression", [None, "lz4", ""])
@pytest.mark.parametrize("flush", [False, True], ids=["bulk", "flushed"])
def test_block_layout_reads_as_the_per_sample_one(tmp_path, monkeypatch, compression, flush):
    """Bit-exact: every field, truth, poses, metadata, counts; the planned path, the general
    path and the mcap library's reader agree; imucal's block layout is read by its summary
    (tests/test_block_chunks.py compares that with the per-chunk planned path)."""
    per_sample, blocks, (raw, counter, dev, log, q, omega) = write_both(
        tmp_path, 30_001, compression=compression, flush=flush, piece=1000 if flush else 7777)
    from imucal.session import reader as rd

    taken = []
    indexed = rd._Reader.process_indexed
    monkeypatch.setattr(rd._Reader, "process_indexed",
                        lambda self, *a: taken.append("summary") or indexed(self, *a))
    (fast, fast_warn), (general, general_warn) = _read_both(blocks, monkeypatch)
    assert taken == ["summary"] and not fast_warn and not general_warn  # read by its summary
    assert_same_session(fast, general)
    assert not fast.truncated and np.array_equal(fast.raw, raw)
    assert np.array_equal(fast.log_time_ns, log) and np.array_equal(fast.truth.q, q)
    same_data(fast, read_session(per_sample))
    slow = read_session_reference(blocks)
    assert np.array_equal(slow["raw"], raw) and np.array_equal(slow["counter"], counter)
    assert np.array_equal(slow["device_time_us"], dev) and np.array_equal(slow["log_time"], log)
    assert fast.compression == ("lz4" if compression is None else compression)
    sample = next(c for c in fast.channels if c["topic"] == ss.SAMPLE_BLOCK_TOPIC)
    assert sample["samples"] == 30_001 and sample["schema"] == ss.SAMPLE_BLOCK3_SCHEMA


def _decoded_block(m) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(raw N×7, counter, device time, log time) of a sample block message as another reader
    decodes it (mcap_ros2, rosbags), by the schema's comments (docs/session-format.md)."""
    if hasattr(m, "counts"):  # revision 3
        k = len(m.counter_offset)
        raw = np.asarray(m.counts, np.int16).reshape(k, 7)
        counter = ((int(m.counter_base) + np.asarray(m.counter_offset, np.int64))
                   % (1 << 32)).astype(np.uint32)
    else:
        raw = np.array([m.accel_x, m.accel_y, m.accel_z, m.temperature, m.gyro_x, m.gyro_y,
                        m.gyro_z], np.int16).T
        counter = np.asarray(m.counter, np.uint32)
    dev = np.uint64(m.device_time_base_us) + np.asarray(m.device_time_offset_us, np.uint64)
    log = np.uint64(m.log_time_base_ns) + np.asarray(m.log_time_offset_ns, np.uint64)
    return raw, counter, dev, log


@pytest.mark.parametrize("revision", [3, 2])
def test_every_block_message_decodes_with_other_readers(tmp_path, monkeypatch, revision):
    """The mcap library (with mcap_ros2) and rosbags (ROS 2's Python reader) decode every
    message from its ros2msg schema: odd and even sample counts (CDR padding between the
    arrays), the MCAP log time being the first sample's and the sequence its index; revision 3
    (the counts row by row, the counter as a base plus offsets) and revision 2 alike."""
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    from imucal.session import writer

    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", revision)
    _, blocks, (raw, counter, dev, log, q, omega) = write_both(tmp_path, 9_999, piece=777,
                                                               chunk_samples=2049, ros_imu=True)
    monkeypatch.undo()
    got = {ss.SAMPLE_BLOCK_TOPIC: 0, ss.TRUTH_BLOCK_TOPIC: 0, ss.ROS_IMU_TOPIC: 0}
    with open(blocks, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for sch, ch, message, m in reader.iter_decoded_messages():
            i = got.get(ch.topic)
            if ch.topic == ss.SAMPLE_BLOCK_TOPIC:
                assert sch.name == {3: ss.SAMPLE_BLOCK3_SCHEMA, 2: ss.SAMPLE_BLOCK2_SCHEMA}[revision]
                m_raw, m_counter, m_dev, m_log = _decoded_block(m)
                k = len(m_counter)
                assert message.log_time == log[i] and message.sequence == i
                assert np.array_equal(m_raw, raw[i : i + k])
                assert np.array_equal(m_counter, counter[i : i + k])
                assert m.device_time_base_us == dev[i] and m.log_time_base_ns == log[i]
                assert np.array_equal(m_dev, dev[i : i + k])
                assert np.array_equal(m_log, log[i : i + k])
            elif ch.topic == ss.TRUTH_BLOCK_TOPIC:
                k = len(m.counter)
                assert np.array_equal(np.array([m.qw, m.qx, m.qy, m.qz]).T, q[i : i + k])
                assert np.array_equal(np.array([m.wx, m.wy, m.wz]).T, omega[i : i + k])
            elif ch.topic == ss.ROS_IMU_TOPIC:
                k = 1  # /imu/data stays one standard message per sample
            else:
                continue
            got[ch.topic] = i + k
    assert got == {ss.SAMPLE_BLOCK_TOPIC: 9_999, ss.TRUTH_BLOCK_TOPIC: 9_999,
                   ss.ROS_IMU_TOPIC: 9_999}
    counts = {}
    with AnyReader([blocks]) as reader:
        for conn, _t, data in reader.messages():
            m = reader.deserialize(data, conn.msgtype)
            if conn.topic == ss.SAMPLE_BLOCK_TOPIC:
                i = counts.get(conn.topic, 0)
                m_raw, m_counter, m_dev, m_log = _decoded_block(m)
                k = len(m_counter)
                assert np.array_equal(m_raw, raw[i : i + k])
                assert np.array_equal(m_counter, counter[i : i + k])
                assert np.array_equal(m_dev, dev[i : i + k])
                assert np.array_equal(m_log, log[i : i + k])
                counts[conn.topic] = i + k
    assert counts == {ss.SAMPLE_BLOCK_TOPIC: 9_999}


def test_block_chunks_follow_the_one_second_rule(tmp_path):
    """One block message per chunk, about a second at the nominal rate (at least 2048
    samples), lz4 by default: what a flipped bit can cost (docs/session-format.md)."""
    for rate, want in ((1000.0, 2048), (4000.0, 4000), (100.0, 2048)):
        raw, counter, dev, log = random_samples(10_000, seed=5)
        path = tmp_path / f"r{int(rate)}.mcap"
        with SessionWriter(path, SensorConfig(rate_hz=rate), layout="blocks") as w:
            w.write_samples(raw, counter, dev, log)
        sizes = []
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
            assert summary is not None
            for ci in summary.chunk_indexes:
                assert ci.compression == "lz4"
                assert len(ci.message_index_offsets) == 1
            for _s, _c, message in make_reader(open(path, "rb")).iter_messages():
                n = ss.block_samples(ss.SAMPLE_BLOCK3_FIELDS, len(message.data))
                sizes.append(n)
        assert sizes[:-1] == [want] * (len(sizes) - 1) and sum(sizes) == 10_000


def test_write_session_converts_a_session_between_layouts(tmp_path, flight_session):
    """A simulated flight rewritten in either layout reads back the same session."""
    s = read_session(flight_session)
    for layout in ("blocks", "samples"):
        out = tmp_path / f"{layout}.mcap"
        write_session(out, s, layout=layout)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            same_data(read_session(out), s)
    # LZ4 blocks (the default): 0.51× the per-sample file here, the float64 truth being most of
    # it (zstd-3 blocks: 0.46×; docs/session-format.md, "Size")
    assert (tmp_path / "blocks.mcap").stat().st_size < 0.55 * (tmp_path / "samples.mcap").stat().st_size


@pytest.mark.parametrize("fields", [ss.SAMPLE_BLOCK3_FIELDS, ss.SAMPLE_BLOCK2_FIELDS,
                                    ss.SAMPLE_BLOCK_FIELDS, ss.TRUTH_BLOCK_FIELDS],
                         ids=["raw3", "raw2", "raw1", "truth"])
@pytest.mark.parametrize("n", [1, 2, 3, 2047, 2048, 2049])
def test_block_payload_sizes_name_their_sample_count(n, fields):
    """A block's size gives its sample count (how the reader plans a chunk's rows before
    decompressing it), and decoding inverts encoding (revision 2's and 3's bases are scalars,
    revision 3's counts n × 7)."""
    rng = np.random.default_rng(n)
    cols = {name: rng.integers(0, 1000, (n, ss.sequence_width(dt)) if dt[0] == "(" else
                               n if ss.is_sequence(dt) else 1).astype(np.dtype(dt).base)
            for name, dt in fields}
    payload = ss.encode_block(fields, {k: v[0] if not ss.is_sequence(dt) else v
                                       for (k, v), (_k, dt) in zip(cols.items(), fields,
                                                                   strict=True)})
    assert ss.block_samples(fields, len(payload)) == n
    if fields is ss.SAMPLE_BLOCK3_FIELDS:  # the counts row by row: 7 × n elements
        layout, _size = ss.block_layout(fields, n)
        length_at, at = next((la, a) for name, la, a, _d in layout if name == "counts")
        assert int.from_bytes(payload[length_at : length_at + 4], "little") == 7 * n
        assert payload[at : at + 14 * n] == cols["counts"].astype("<i2").tobytes()
    back = ss.decode_block(fields, payload)
    assert back is not None and all(np.array_equal(back[k], v) for k, v in cols.items())
    assert ss.decode_block(fields, payload[:-2]) is None


def test_info_and_export_say_the_same_of_either_layout(tmp_path):
    """A sample log converted to blocks by `imucal repair --layout blocks`: `info --json` has
    the same keys and values but for the file's own (name, size, layout, channels), and
    `export` writes the same bytes."""
    import json

    from conftest import ROOT, run_here

    log = ROOT / "sample_logs" / "flight.mcap"
    blocks = tmp_path / "flight_blocks.mcap"
    run_here("repair", log, "-o", blocks, "--layout", "blocks")
    a = json.loads(run_here("info", log, "--json").stdout)
    b = json.loads(run_here("info", blocks, "--json").stdout)
    assert (a["layout"], b["layout"]) == ("samples", "blocks")
    own = {"file", "file_bytes", "recovered_bytes", "layout", "channels", "compression"}
    assert a.keys() == b.keys() and {k: a[k] for k in a.keys() - own} == \
        {k: b[k] for k in b.keys() - own}
    assert b["file_bytes"] < 0.7 * a["file_bytes"]
    run_here("export", log, "-o", tmp_path / "a.csv")
    run_here("export", blocks, "-o", tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_blocks_end_where_a_time_offset_would_not_fit(tmp_path):
    """Revision 2 keeps each time as the block's first sample's plus a uint32 offset: a block
    ends before a sample whose device or log time is earlier than the first's (a device reset,
    a host clock stepped back) or more than 2³²−1 µs / ns after it (log time: 4.29 s, so at
    100 Hz a block holds at most 430 samples); every sample reads back bit-exact."""
    n = 5000
    raw, counter, dev, log = random_samples(n, seed=9)
    log = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.uint64) * 10_000_000  # 100 Hz
    dev[3000:] -= dev[3000] - 5  # the device reset: its clock restarts near 0
    log[4000:] -= np.uint64(2_000_000_000)  # the host's clock stepped back 2 s
    dev[4500:] += np.uint64(1 << 33)  # a device-time jump no uint32 offset holds
    path = tmp_path / "b.mcap"
    with SessionWriter(path, SensorConfig(rate_hz=100.0), layout="blocks") as w:
        for a in range(0, n, 777):
            w.write_samples(raw[a : a + 777], counter[a : a + 777], dev[a : a + 777],
                            log[a : a + 777])
    s = read_session(path)
    assert np.array_equal(s.raw, raw) and np.array_equal(s.device_time_us, dev)
    assert np.array_equal(s.log_time_ns, log) and np.array_equal(s.counter, counter)
    slow = read_session_reference(path)
    assert np.array_equal(slow["device_time_us"], dev) and np.array_equal(slow["log_time"], log)
    starts = []
    with open(path, "rb") as f:
        for _s, ch, message in make_reader(f).iter_messages(log_time_order=False):
            if ch.topic == ss.SAMPLE_BLOCK_TOPIC:
                starts.append(message.sequence)
    ends = [*starts[1:], n]
    assert all(0 < e - a <= 430 for a, e in zip(starts, ends, strict=True))
    for at in (3000, 4000, 4500):  # each step starts a block
        assert at in starts
    for a, e in zip(starts, ends, strict=True):
        assert np.all(dev[a:e] >= dev[a]) and np.all(dev[a:e] - dev[a] <= ss.OFFSET_LIMIT)
        assert np.all(log[a:e] >= log[a]) and np.all(log[a:e] - log[a] <= ss.OFFSET_LIMIT)
        if e < n:  # and it ended only because the next sample did not fit
            nxt = e
            assert (dev[nxt] < dev[a] or dev[nxt] - dev[a] > ss.OFFSET_LIMIT
                    or log[nxt] < log[a] or log[nxt] - log[a] > ss.OFFSET_LIMIT
                    or e - a == w.chunk_samples)


def test_revision_2_blocks_still_read(tmp_path, monkeypatch):
    """Sessions written with block revision 2 (each count its own array, the counter whole:
    the layout imucal wrote until revision 3) read as before, on every path, and as the mcap
    library's reference decoding reads them."""
    from imucal.session import writer

    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", 2)
    per_sample, blocks, (raw, counter, dev, log, q, omega) = write_both(tmp_path, 20_001)
    monkeypatch.undo()
    (fast, fast_warn), (general, general_warn) = _read_both(blocks, monkeypatch)
    assert not fast_warn and not general_warn
    assert_same_session(fast, general)
    sample = next(c for c in fast.channels if c["topic"] == ss.SAMPLE_BLOCK_TOPIC)
    assert sample["schema"] == ss.SAMPLE_BLOCK2_SCHEMA
    same_data(fast, read_session(per_sample))
    assert np.array_equal(fast.raw, raw) and np.array_equal(fast.counter, counter)
    slow = read_session_reference(blocks)
    assert np.array_equal(slow["raw"], raw) and np.array_equal(slow["counter"], counter)
    assert np.array_equal(slow["device_time_us"], dev) and np.array_equal(slow["log_time"], log)


def test_revision_1_blocks_still_read(tmp_path, monkeypatch):
    """Sessions written with the first block revision (whole uint64 times, the day it was
    introduced) read as before, on every path."""
    from imucal.session import writer

    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", 1)
    per_sample, blocks, (raw, counter, dev, log, q, omega) = write_both(tmp_path, 20_001)
    monkeypatch.undo()
    (fast, fast_warn), (general, general_warn) = _read_both(blocks, monkeypatch)
    assert not fast_warn and not general_warn
    assert_same_session(fast, general)
    sample = next(c for c in fast.channels if c["topic"] == ss.SAMPLE_BLOCK_TOPIC)
    assert sample["schema"] == ss.SAMPLE_BLOCK_SCHEMA
    same_data(fast, read_session(per_sample))
    assert np.array_equal(fast.device_time_us, dev) and np.array_equal(fast.log_time_ns, log)
    slow = read_session_reference(blocks)
    assert np.array_equal(slow["device_time_us"], dev) and np.array_equal(slow["log_time"], log)
