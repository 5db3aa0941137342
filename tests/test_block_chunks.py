"""Reading a sound block-layout file by its verified summary (imucal/session/block_chunks.py):
the same session, bit for bit, as the per-chunk decoding and the general path, for every block
schema, codec, odd and even sample counts, chunks of several LZ4 blocks and blocks cut short by
the times; any damage sends the file back to the walk, with the same samples and warnings."""

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from test_store import assert_same_session, random_samples

from imucal.errors import ImucalError
from imucal.session import reader as rd
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session import writer
from imucal.session.model import Pose, SensorConfig
from imucal.session.reader import read_session, read_session_reference
from imucal.session.writer import SessionWriter

CFG = SensorConfig(accel_range_g=4, gyro_range_dps=1000, dlpf_cfg=2, smplrt_div=4,
                   rate_hz=1000.0, source="serial", start_time="2026-12-14T08:00:00+00:00")


def _write(path: Path, n: int, *, compression: str | None = None, chunk_samples: int | None = None,
           truth: bool = True, steps: bool = False, seed: int = 0) -> tuple:
    raw, counter, dev, log = random_samples(n, seed=seed, counter0=(1 << 32) - 3000)
    if steps:  # host clock stepped back and forth: blocks end early (docs: the writer's rule)
        log = log.copy()
        log[n // 3 :] -= np.uint64(5_000_000_000)
        log[n // 2 :] += np.uint64(9_000_000_000)
    rng = np.random.default_rng(seed + 1)
    q, omega = rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    with SessionWriter(path, CFG, with_truth=truth, compression=compression,
                       chunk_samples=chunk_samples, layout="blocks") as w:
        for a in range(0, n, 7777):
            s = slice(a, a + 7777)
            w.write_samples(raw[s], counter[s], dev[s], log[s])
            if truth:
                w.write_truth(counter[s], q[s], omega[s], log[s])
            if a % (3 * 7777) == 0:
                w.write_pose(Pose(a // 7777, a, a + 100, "z up", [0.0, 0.0, 1.0]), int(log[a]))
    return raw, counter, dev, log, q, omega


def _read(path: Path, monkeypatch, fast: bool, planned: bool = True):
    """(session, warnings, whether it was read by the summary) with the fast path on or off."""
    monkeypatch.setattr(rd, "_FAST", fast)
    monkeypatch.setattr(rd, "_PLANNED", planned)
    used = []
    read = rd._Reader.read_once

    def spy(self, fast):
        read(self, fast)
        used.append(self.fast)

    monkeypatch.setattr(rd._Reader, "read_once", spy)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            s = read_session(path)
    finally:
        monkeypatch.undo()
    return s, [str(w.message) for w in caught], used[-1]


def _same(a, b) -> None:
    assert_same_session(a, b)
    assert a.poses == b.poses and a.metadata == b.metadata and a.channels == b.channels
    assert (a.truncated, a.truncation, a.recovered_bytes, a.compression, a.layout, a.dropped,
            a.lost_before, a.lost_after, a.lost_messages, a.notes) == \
        (b.truncated, b.truncation, b.recovered_bytes, b.compression, b.layout, b.dropped,
         b.lost_before, b.lost_after, b.lost_messages, b.notes)


@pytest.mark.parametrize(("compression", "chunk_samples", "n", "steps"), [
    (None, None, 30_001, False),     # lz4, 2048-sample chunks (one LZ4 block each), odd tail
    ("zstd", None, 20_000, False),
    ("", 2049, 12_345, False),       # uncompressed, odd counts (CDR padding)
    (None, 9001, 40_000, False),     # chunks of several LZ4 blocks
    (None, None, 30_000, True),      # blocks cut short where the host clock steps
])
@pytest.mark.parametrize("revision", [3, 2])
def test_read_by_the_summary_equals_the_per_chunk_decoding(tmp_path, monkeypatch, compression,
                                                           chunk_samples, n, steps, revision):
    """The summary path, the planned path and the general path read the same arrays, byte for
    byte, as the mcap library's reference decoding: the block revision imucal writes (3) and
    the one it wrote before (2)."""
    path = tmp_path / "b.mcap"
    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", revision)
    raw, counter, dev, log, q, omega = _write(path, n, compression=compression,
                                              chunk_samples=chunk_samples, steps=steps)
    monkeypatch.undo()
    fast, fast_warn, used = _read(path, monkeypatch, True)
    assert used, "a sound block file is read by its summary"
    chunked, chunked_warn, used_slow = _read(path, monkeypatch, False)
    general, general_warn, _ = _read(path, monkeypatch, False, planned=False)
    assert not used_slow and fast_warn == chunked_warn == general_warn == []
    _same(fast, chunked)
    _same(fast, general)
    assert np.array_equal(fast.raw, raw) and np.array_equal(fast.counter, counter)
    assert np.array_equal(fast.device_time_us, dev) and np.array_equal(fast.log_time_ns, log)
    assert np.array_equal(fast.truth.q, q) and np.array_equal(fast.truth.omega, omega)
    assert len(fast.poses) == len(range(0, n, 3 * 7777))
    slow = read_session_reference(path)
    for name, got in (("raw", fast.raw), ("counter", fast.counter),
                      ("device_time_us", fast.device_time_us), ("log_time", fast.log_time_ns)):
        assert got.dtype == slow[name].dtype and got.tobytes() == slow[name].tobytes(), name
    with open(path, "rb") as f:  # the schema of the revision written
        schemas = {s.name for s in make_reader(f).get_summary().schemas.values()}
    assert {3: ss.SAMPLE_BLOCK3_SCHEMA, 2: ss.SAMPLE_BLOCK2_SCHEMA}[revision] in schemas


def test_revision_1_blocks_read_by_the_summary(tmp_path, monkeypatch):
    from imucal.session import writer

    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", 1)
    path = tmp_path / "r1.mcap"
    raw, counter, dev, log, _q, _omega = _write(path, 10_001)
    monkeypatch.undo()
    fast, fast_warn, used = _read(path, monkeypatch, True)
    chunked, chunked_warn, _ = _read(path, monkeypatch, False)
    assert used and fast_warn == chunked_warn == []
    _same(fast, chunked)
    slow = read_session_reference(path)
    assert np.array_equal(fast.raw, slow["raw"]) and np.array_equal(fast.device_time_us, dev)
    assert np.array_equal(fast.log_time_ns, log)


def _chunks(path: Path) -> list[tuple[int, int]]:
    src = mr.PreadFile(path)
    start, _, _ = mr.parse_footer(src)
    out = [mr.parse_chunk_index(src.read(body, ln)) for op, body, ln
           in mr.iter_records(src, start, src.size - 8 - mr.FOOTER_SIZE)
           if op == mr.OP_CHUNK_INDEX]
    src.close()
    return out


def test_damage_goes_back_to_the_walk(tmp_path, monkeypatch):
    """A flipped bit in a chunk's records, its header, its message index or its LZ4 frame, a
    chunk shorter than indexed: read as without the fast path (the walk names the damage), with
    the same samples, counts and warnings; a chunk's records moved to another place likewise."""
    path = tmp_path / "b.mcap"
    _write(path, 30_000)
    data = path.read_bytes()
    chunks = _chunks(path)
    off, ln = chunks[len(chunks) // 2]
    cases = {
        "records": off + ln - 200,         # inside the LZ4 block: fails the CRC
        "frame header": off + 55,          # the LZ4 frame's content size
        "chunk header": off + 30,          # its CRC field
        "message index": off + ln + 12,    # the message index's byte length
        "compression": off + 42,           # 'lz4' -> another name
        "size word": off + 66,             # the LZ4 block's size
    }
    for what, at in cases.items():
        bad = bytearray(data)
        bad[at] ^= 0x10
        p = tmp_path / f"{what}.mcap"
        p.write_bytes(bytes(bad))
        fast, fast_warn, used = _read(p, monkeypatch, True)
        slow, slow_warn, _ = _read(p, monkeypatch, False)
        assert not used, what
        assert fast_warn == slow_warn, what
        _same(fast, slow)
    sound, _, _ = _read(path, monkeypatch, True)
    assert fast.samples < sound.samples or fast.truncated


def test_a_file_of_other_layouts_is_read_as_before(tmp_path, monkeypatch):
    """The per-sample layout and a block file with /imu/data (a per-sample channel) are not read
    by the summary: as before."""
    raw, counter, dev, log = random_samples(5000)
    for layout, ros_imu in (("samples", False), ("blocks", True)):
        p = tmp_path / f"{layout}.mcap"
        with SessionWriter(p, CFG, layout=layout, ros_imu=ros_imu) as w:
            w.write_samples(raw, counter, dev, log)
        s, warn, used = _read(p, monkeypatch, True)
        assert not used and not warn and np.array_equal(s.raw, raw)


def _rewrite_with_mcap_ros2(src: Path, dst: Path, change) -> int:
    """``src``'s /imu/raw_block messages written again by mcap_ros2's Writer (all in one chunk,
    as its default chunking puts them), ``change(i, fields)`` applied to message i; returns the
    messages written."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer

    with open(src, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = list(reader.iter_decoded_messages(topics=["/imu/raw_block"],
                                                 log_time_order=False))
        f.seek(0)
        meta = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    with open(dst, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef(msgs[0][0].name, msgs[0][0].data.decode())
        for name, values in meta:
            w._writer.add_metadata(name, values)
        for i, (_s, _c, message, m) in enumerate(msgs):
            fields = {k: getattr(m, k) for k in m.__slots__}
            fields = {k: (list(v) if not np.isscalar(v) else v) for k, v in fields.items()}
            w.write_message("/imu/raw_block", schema, change(i, fields), log_time=message.log_time,
                            publish_time=message.publish_time, sequence=message.sequence)
        w.finish()
    return len(msgs)


@pytest.mark.parametrize("revision", [3, 2])
@pytest.mark.parametrize("what", ["short", "empty"])
def test_a_malformed_block_message_loses_only_itself(tmp_path, monkeypatch, what, revision):
    """Finding R6-7: another writer's file with several block messages in one chunk, one of
    them malformed (an array one element short — one sample's counts in revision 3 —, or every
    array empty): the sound blocks before and after it are read, its samples are counted as
    dropped and lost, and the warning says what is wrong with it."""
    src = tmp_path / "src.mcap"
    monkeypatch.setattr(writer, "SAMPLE_BLOCK_REVISION", revision)
    raw, counter, dev, log, _q, _omega = _write(src, 12_000, truth=False)
    monkeypatch.undo()
    short = "counts" if revision == 3 else "accel_x"

    def change(i, fields):
        if i == 2:
            if what == "short":
                fields[short] = fields[short][: -7 if revision == 3 else -1]
            else:
                fields = {k: ([] if isinstance(v, list) else v) for k, v in fields.items()}
        return fields

    path = tmp_path / f"{what}.mcap"
    assert _rewrite_with_mcap_ros2(src, path, change) == 6
    bad = slice(2 * 2048, 3 * 2048)
    keep = np.ones(12_000, bool)
    keep[bad] = False
    for planned in (True, False):
        s, warn, _ = _read(path, monkeypatch, True, planned=planned)
        assert s.samples == 12_000 - 2048 and np.array_equal(s.raw, raw[keep])
        assert np.array_equal(s.counter, counter[keep]) and np.array_equal(s.log_time_ns, log[keep])
        assert s.dropped == 2048 and s.lost_messages == {"/imu/raw": 2048}
        assert len(warn) == 1 and "5 of its 6 records recovered" in warn[0]
        assert "message of sequence 4,096 is not laid out as its schema" in warn[0]
        if what == "short" and revision == 3:
            assert ("counts has 14,329 elements (7 per sample, 14,336 for 2,048 samples), "
                    "device_time_offset_us 2,048") in warn[0]
        elif what == "short":
            assert "accel_x has 2,047 elements, device_time_offset_us 2,048" in warn[0]
        assert "lost 2,048 samples" in warn[0] and "ValueError" not in warn[0]


@pytest.fixture(scope="module")
def sound_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("flips") / "b.mcap"
    _write(path, 9_000)
    return path.read_bytes()


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(0, 1, exclude_max=True), st.integers(0, 7), st.booleans())
def test_a_flip_or_cut_anywhere_reads_as_without_the_summary_path(tmp_path, monkeypatch,
                                                                  sound_file, where, bit, cut):
    """A bit flipped, or the file cut, anywhere: the same session and warnings (or the same
    error) with the summary path as without it."""
    data = bytearray(sound_file)
    at = int(where * len(data))
    if cut:
        data = data[:at]
    else:
        data[at] ^= 1 << bit
    path = tmp_path / "d.mcap"
    path.write_bytes(bytes(data))
    got = []
    for fast in (True, False):
        try:
            got.append(_read(path, monkeypatch, fast)[:2])
        except ImucalError as exc:
            got.append((None, [str(exc)]))
    (a, a_warn), (b, b_warn) = got
    assert a_warn == b_warn
    assert (a is None) == (b is None)
    if a is not None:
        _same(a, b)


@pytest.mark.parametrize("where", ["boundary", "inside", "none", "wrap"])
def test_the_workers_counter_check_equals_the_whole_arrays(tmp_path, monkeypatch, where):
    """The summary path's workers check that the device counter steps only forward group by
    group, and the main thread the steps between groups (instead of a pass over the whole
    counter): a counter stepping back exactly where one group ends and the next begins, or
    inside a group, is found as by the walk (the same warning and rows); a counter that wraps
    at 2³² is forward."""
    n = 6 * 2048
    raw, counter, dev, log = random_samples(n, seed=3, counter0=(1 << 32) - 5000)
    if where == "boundary":  # one group per chunk: the step back between chunks 2 and 3
        counter = counter.copy()
        counter[3 * 2048 :] -= np.uint32(3000)
    elif where == "inside":
        counter = counter.copy()
        counter[3 * 2048 + 100 :] -= np.uint32(3000)
    path = tmp_path / "c.mcap"
    with SessionWriter(path, CFG, with_truth=False, layout="blocks") as w:
        w.write_samples(raw, counter, dev, log)
    monkeypatch.setattr(rd, "_FAST_GROUP_BYTES", 1)
    monkeypatch.setattr(rd, "_FAST_GROUP_MIN", 1)  # each group one chunk
    checked: list = []
    spans_forward = rd._spans_forward
    monkeypatch.setattr(rd, "_spans_forward", lambda c, sp: checked.append(
        (len(sp), spans_forward(c, sp))) or checked[-1][1])
    fast, fast_warn, used = _read(path, monkeypatch, True)
    # several groups, each checked by a worker; the answer the whole counter's
    assert used and len(checked) == 1 and checked[0][0] >= 6
    assert checked[0][1] == (where not in ("boundary", "inside"))
    walked, walked_warn, _ = _read(path, monkeypatch, False)
    _same(fast, walked)
    assert fast_warn == walked_warn
    assert bool(fast_warn) == (where in ("boundary", "inside"))
    if fast_warn:
        assert "steps back" in fast_warn[0]
    assert rd._spans_forward(counter, [(1, 0, n, True)])
    assert not rd._spans_forward(counter, [(1, 0, 100, True), (1, 200, n, True)])  # a gap
    assert not rd._spans_forward(counter, [(1, 0, 100, False), (1, 100, n, True)])
    assert rd._spans_forward(counter, [(1, 0, 3 * 2048, True), (1, 3 * 2048, n, True)]) == (
        where != "boundary")


@pytest.mark.parametrize("where", ["back in a chunk", "repeat in a chunk", "back between chunks",
                                   "none"])
def test_the_counter_check_from_the_offsets_equals_the_walk(tmp_path, monkeypatch, where):
    """Revision 3's workers tell whether the counter steps only forward from each chunk's
    uint16 offsets (a step within a chunk forward exactly when the offset grows) and the counter
    at the chunks' edges, groups of several chunks each: a step back inside a chunk (to a value
    the chunk's offsets still hold), a counter value repeated, a step back from one chunk of a
    group into the next are each found as by the walk (the same warning and rows)."""
    n = 12 * 2048
    raw, counter, dev, log = random_samples(n, seed=4, counter0=(1 << 32) - 7000)  # wraps
    counter = counter.copy()
    if where == "back in a chunk":
        counter[5 * 2048 + 1000 :] -= np.uint32(500)  # offsets 0..999 then 500..: still fit
    elif where == "repeat in a chunk":
        counter[7 * 2048 + 50 :] -= np.uint32(1)
    elif where == "back between chunks":
        counter[6 * 2048 :] -= np.uint32(3000)
    path = tmp_path / "c.mcap"
    with SessionWriter(path, CFG, with_truth=False, layout="blocks") as w:
        w.write_samples(raw, counter, dev, log)
    checked: list = []
    spans_forward = rd._spans_forward
    monkeypatch.setattr(rd, "_spans_forward", lambda c, sp: checked.append(
        (sp, spans_forward(c, sp))) or checked[-1][1])
    fast, fast_warn, used = _read(path, monkeypatch, True)
    (spans, forward), = checked
    assert used and 2 <= len(spans) < 12  # groups of several chunks, each checked by a worker
    assert forward == (where == "none")
    walked, walked_warn, _ = _read(path, monkeypatch, False)
    _same(fast, walked)
    assert fast_warn == walked_warn and bool(fast_warn) == (where != "none")


def test_offsets_forward_is_counter_steps_forward():
    """block_chunks._offsets_forward (from a run's uint16 offsets and its counter) says what
    model.counter_steps_forward of the counter says, for runs of 1 to 5 chunks of 1 to 40
    samples, bases near 2³² (the counter wrapping), offsets growing, repeating or falling by
    any amount, and steps between chunks of 0, ±1, 2³¹ ± 1."""
    from imucal.session import block_chunks as bc
    from imucal.session.model import counter_steps_forward

    rng = np.random.default_rng(7)
    seen = {True: 0, False: 0}
    for _ in range(3000):
        k, n = int(rng.integers(1, 6)), int(rng.integers(1, 41))
        steps = rng.integers(1, 3000, (k, n)).astype(np.int64)
        steps[:, 0] = 0
        if rng.random() < 0.5:  # a defect inside a chunk
            steps[rng.integers(k), rng.integers(n)] = rng.choice([0, -1, -5, -60000])
        offsets = np.cumsum(steps, axis=1)
        offsets -= np.minimum(offsets.min(axis=1), 0)[:, None]
        if offsets.max() > 65535:
            continue
        offsets = offsets.astype(np.uint16)
        base = np.zeros(k, np.int64)
        base[0] = int(rng.integers(0, 1 << 32)) if rng.random() < 0.5 else (1 << 32) - 100
        for j in range(1, k):
            between = int(rng.choice([1, 17, 0, -1, (1 << 31) - 1, 1 << 31, (1 << 31) + 1])) \
                if rng.random() < 0.3 else int(rng.integers(1, 5000))
            base[j] = base[j - 1] + int(offsets[j - 1, -1]) + between
        counter = ((base[:, None] + offsets) % (1 << 32)).astype(np.uint32)
        want = counter_steps_forward(counter.ravel())
        assert bc._offsets_forward(offsets, counter) == want, (offsets, base)
        seen[want] += 1
    assert min(seen.values()) > 500  # both answers met often


def test_the_summary_path_reads_a_map_of_the_file_as_it_reads_by_pread(tmp_path, monkeypatch):
    """The summary path reads the chunks from a memory map taken under a read lease
    (records.PreadFile.leased_map): the same session, byte for byte, as by pread; a file open
    for writing elsewhere (a recording) gets no lease and is read by pread, the same again."""
    path = tmp_path / "s.mcap"
    _write(path, 30_001)
    maps = []
    leased = mr.PreadFile.leased_map

    def spy(self):
        maps.append(leased(self))
        return maps[-1]

    preads = []
    read_into = mr.PreadFile.read_into
    monkeypatch.setattr(mr.PreadFile, "leased_map", spy)
    monkeypatch.setattr(mr.PreadFile, "read_into",
                        lambda self, *a: preads.append(a) or read_into(self, *a))
    mapped, mapped_warn, used = _read(path, monkeypatch, True)
    assert used and maps and maps[-1] is not None and maps[-1].closed
    assert preads == []  # every group viewed in the map
    monkeypatch.setattr(rd, "_MAP", False)
    by_pread, pread_warn, _ = _read(path, monkeypatch, True)
    _same(mapped, by_pread)
    assert mapped_warn == pread_warn == []
    monkeypatch.setattr(mr.PreadFile, "leased_map", spy)
    with open(path, "r+b"):  # open for writing: no read lease
        maps.clear()
        held, _, used = _read(path, monkeypatch, True)
    assert used and maps == [None]
    _same(held, by_pread)


def test_a_leased_map_keeps_the_file_from_being_cut_while_it_is_read(tmp_path):
    """While the summary path's map is held, another process's truncate of the file waits for
    its release (so no mapped page vanishes under the reader, which would end it by SIGBUS):
    the file keeps its size until then, and is cut only after."""
    import subprocess
    import sys
    import time

    path = tmp_path / "s.mcap"
    _write(path, 5_000, truth=False)
    size = path.stat().st_size
    src = mr.PreadFile(path)
    try:
        mapped = src.leased_map()
        assert mapped is not None and len(mapped) == size
        cut = subprocess.Popen([sys.executable, "-c", f"import os; os.truncate({str(path)!r}, 0)"])
        time.sleep(1.0)
        assert cut.poll() is None and path.stat().st_size == size  # waiting for the lease
        assert bytes(mapped[-len(mr.MAGIC):]) == mr.MAGIC
        src.release_map(mapped)
        assert cut.wait(timeout=30) == 0
        assert path.stat().st_size == 0
    finally:
        src.close()


def test_every_checked_header_byte_sends_the_file_back_to_the_walk(tmp_path, monkeypatch):
    """The summary path compares each group's chunk record headers, LZ4 frame headers and the
    message index headers after them with the bytes the chunk index implies
    (block_chunks.Expected, made once for the whole table): a bit flipped in any of those
    bytes of a chunk, its CRC or its LZ4 end mark sends the file back to the
    walk, which then reads it (the same session and warnings as a walk alone); a flip in the
    chunk's start or end time, which no reader checks, is read by the summary path as the walk
    reads it."""
    path = tmp_path / "s.mcap"
    _write(path, 20_000, truth=False)
    with open(path, "rb") as f:
        index = sorted(make_reader(f).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)
    chunk = index[len(index) // 2]
    at, end = chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length
    width = 9 + 8 + 8 + 8 + 4 + 4 + len("lz4") + 8
    sound = path.read_bytes()
    positions = [at + i for i in range(width + 19)] + [end - 4 + i for i in range(4 + 15)]
    for k, pos in enumerate(positions):
        data = bytearray(sound)
        data[pos] ^= 1 << (k % 8)
        path.write_bytes(bytes(data))
        fast, fast_warn, used = _read(path, monkeypatch, True)
        walked, walked_warn, _ = _read(path, monkeypatch, False)
        _same(fast, walked)
        assert fast_warn == walked_warn
        assert used == (9 <= pos - at < 25), pos - at


def test_groups_are_runs_of_consecutive_block_chunks_of_about_the_group_size():
    """block_chunks.groups (each group views its rows of the table) equals the plain definition:
    the block chunks split where another chunk lies between and where the running decompressed
    size crosses a multiple of the group size, on 500 random tables."""
    from imucal.session import block_chunks as bc

    rng = np.random.default_rng(1)
    for _ in range(500):
        k = int(rng.integers(1, 60))
        table = np.zeros(k, bc.INDEX)
        table["uncompressed"], table["offset"] = rng.integers(1, 5000, k), np.arange(k)
        block = rng.random(k) < 0.8
        n, start = rng.integers(1, 100, k), rng.integers(0, 1000, k)
        group_bytes = int(rng.integers(1, 20_000))
        b = np.flatnonzero(block)
        csum = np.cumsum(table["uncompressed"][b])
        cuts = [i for i in range(1, len(b))
                if b[i] != b[i - 1] + 1 or csum[i] // group_bytes != csum[i - 1] // group_bytes]
        want = [idx for idx in np.split(b, cuts) if idx.size]
        got = bc.groups(table, block, n, start, group_bytes)
        assert len(got) == len(want)
        for idx, (gidx, g) in zip(want, got, strict=True):
            assert np.array_equal(gidx, idx) and g.at == idx[0]
            assert np.array_equal(g.rows, table[idx]) and np.array_equal(g.n, n[idx])
            assert np.array_equal(g.start, start[idx])
