"""Damage that takes samples: what a command says when a damaged chunk held every sample, how
small a chunk the writers make (one flipped bit must cost about a second, not the recording),
samples lost at the edges counted as dropped, and what a repaired file remembers of the loss."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, assert_one_line_error, run_here
from mcap.reader import make_reader

from imucal.errors import ImucalWarning
from imucal.session.model import SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import MIN_CHUNK_SAMPLES, SessionWriter


def _samples(n: int, rate_hz: float = 100.0):
    rng = np.random.default_rng(5)
    raw = np.zeros((n, 7), np.int16)
    raw[:, 2] = 16384 + rng.integers(-20, 20, n)  # flat board at ±2 g: 1 g on z
    raw[:, 3] = -2000
    counter = np.arange(n, dtype=np.uint32)
    dev = (np.arange(n) * (1e6 / rate_hz)).astype(np.uint64)
    log = (1_700_000_000_000_000_000 + np.arange(n, dtype=np.uint64) * int(1e9 / rate_hz))
    return raw, counter, dev, log.astype(np.uint64)


def _chunk_offsets(path) -> list[tuple[int, int]]:
    """(start, length) of every chunk, from the file's chunk index (the mcap library's reading)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes)


def _flip(path, at: int, out) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0x04
    out.write_bytes(bytes(data))


def _only_chunk_damaged(tmp_path) -> Path:
    """A 500-sample session in one chunk, with a bit flipped in the middle of that chunk."""
    path = tmp_path / "one.mcap"
    with SessionWriter(path, SensorConfig(), chunk_samples=10_000, layout="samples") as w:
        w.write_samples(*_samples(500))
    (start, length), = _chunk_offsets(path)
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    return bad


def test_a_damaged_only_chunk_of_samples_is_named_not_an_empty_session(tmp_path):
    bad = _only_chunk_damaged(tmp_path)
    for args in (("export", bad, "-o", tmp_path / "x.csv"), ("fuse", bad), ("drift", bad)):
        proc = run_here(*args, check=False)
        assert proc.returncode == 2, proc.stderr
        assert_one_line_error(proc)
        assert "holds no samples" not in proc.stderr, proc.stderr
        assert "damaged" in proc.stderr and "no sample could be recovered" in proc.stderr
    info = json.loads(run_here("info", bad, "--json").stdout)
    assert info["samples"] == 0 and info["dropped"] == 500 and info["lost_before"] == 500


SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def _sample_chunks(path) -> list[tuple[int, int, int]]:
    """(start, length, messages) of every /imu/raw chunk, from the summary (the mcap library)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    raw_id = next(c.id for c in summary.channels.values() if c.topic == "/imu/raw")
    out = []
    for ci in summary.chunk_indexes:
        if raw_id in ci.message_index_offsets:
            n = (ci.message_index_length - 15) // 16  # one 16-byte entry per message
            out.append((ci.chunk_start_offset, ci.chunk_length, n))
    return sorted(out)


@pytest.mark.parametrize("name", ["flight", "static"])
def test_a_flipped_bit_in_a_written_session_costs_one_chunk(tmp_path, name):
    path = SAMPLES / f"{name}.mcap"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        whole = read_session(path)
    chunks = _sample_chunks(path)
    rate = whole.config.rate_hz
    assert max(n for *_, n in chunks) <= max(rate, MIN_CHUNK_SAMPLES)  # not the recording
    start, length, n = chunks[1]
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    with pytest.warns(ImucalWarning, match="damaged"):
        s = read_session(bad)
    assert s.samples == whole.samples - n and s.dropped == n


def test_writers_chunk_about_a_second_at_the_nominal_rate_or_a_minimum(tmp_path):
    """Uncompressed and zstd chunks, whose only check is the chunk's CRC, hold about a second;
    LZ4 chunks 16384 samples (a flipped bit costs one of their checksummed blocks)."""
    for rate, expected in ((100.0, 2048), (1000.0, 2048), (5000.0, 5000), (1e6, 16384),
                           (float("nan"), 16384)):
        for compression in ("zstd", ""):
            w = SessionWriter(tmp_path / f"r{rate}{compression}.mcap", SensorConfig(rate_hz=rate),
                              compression=compression, layout="samples")
            assert w.chunk_samples == expected
            w.close()
        w = SessionWriter(tmp_path / f"r{rate}.mcap", SensorConfig(rate_hz=rate), layout="samples")
        assert w.chunk_samples == 16384
        w.close()


def _lz4_blocks(frame: bytes) -> list[tuple[int, int]]:
    """(start, end) in the frame of every block: its size word, data and checksum."""
    from imucal.session import records as mr

    pos, _flg = mr.lz4_frame_layout(frame)
    out = []
    while (n := int.from_bytes(frame[pos : pos + 4], "little")) != 0:
        out.append((pos, pos + 8 + (n & 0x7FFFFFFF)))
        pos = out[-1][1]
    return out


BLOCK_RECORDS = -(-(1 << 16) // 61) + 1
"""The most 61-byte /imu/raw records that overlap one 64 KB block."""


@pytest.mark.parametrize("planned", [True, False], ids=["planned", "general"])
def test_a_flipped_bit_in_an_lz4_chunk_costs_one_block_not_the_chunk(tmp_path, monkeypatch,
                                                                    planned):
    """An LZ4 chunk of 16384 samples (16 s at 1 kHz) is 16 checksummed 64 KB blocks: a bit
    flipped anywhere in it — in a block's data, its checksum, its size word (the chain of blocks
    breaks and the reader finds the next block by scanning), the frame's header, the chunk
    record's header (read by the summary's chunk index) — costs the
    samples of at most one block (≈ 1.07 s at 1 kHz), and every sample kept is as written."""
    from imucal.session import reader as rd
    from imucal.session import records as mr

    monkeypatch.setattr(rd, "_PLANNED", planned)
    n = 3 * 16384
    raw, counter, dev, log = _samples(n, 1000.0)
    raw[:, 0] = np.random.default_rng(1).integers(-3000, 3000, n)
    path = tmp_path / "s.mcap"
    with SessionWriter(path, SensorConfig(rate_hz=1000.0), layout="samples") as w:
        w.write_samples(raw, counter, dev, log)
    (start, length, k) = _sample_chunks(path)[1]
    assert k == 16384
    data = path.read_bytes()
    frame_at = data.index(mr.LZ4_MAGIC, start)
    blocks = _lz4_blocks(data[frame_at : start + length])
    assert len(blocks) == 16
    rng = np.random.default_rng(2)
    places = [frame_at + int(x) for x in rng.integers(0, blocks[-1][1], 12)]  # anywhere
    places += [frame_at + a + int(rng.integers(0, 4)) for a, _ in blocks[::5]]  # size words
    places += [frame_at + b - 2 for _a, b in blocks[1::7]]  # checksums
    places += [frame_at + 4, frame_at + 5, frame_at + 9]  # FLG, BD, content size
    # the chunk record's own header: its length, times, uncompressed size, CRC, compression
    # name and data length (a header the walk cannot trust is read by the summary's index)
    places += [start + k for k in (2, 12, 26, 34, 38, 42, 46)]
    for at in places:
        bad = tmp_path / "bad.mcap"
        b = bytearray(data)
        b[at] ^= 1 << int(rng.integers(8))
        bad.write_bytes(bytes(b))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = read_session(bad)
        lost = n - s.samples
        assert lost <= BLOCK_RECORDS, (at - frame_at, lost)
        assert s.dropped == lost
        c = s.counter.astype(np.int64)
        assert np.array_equal(s.raw, raw[c]) and np.array_equal(s.log_time_ns, log[c])
        if lost:
            assert s.truncated and "CRC" in s.truncation


def _three_chunks(tmp_path):
    path = tmp_path / "three.mcap"
    data = _samples(3000)
    with SessionWriter(path, SensorConfig(source="serial"), chunk_samples=1000, layout="samples") as w:
        w.write_samples(*data)
    return path, _sample_chunks(path)


@pytest.mark.parametrize(("which", "before", "after"), [(0, 1000, 0), (2, 0, 1000), (1, 0, 0)])
def test_samples_lost_at_either_end_count_as_dropped_also_after_repair(tmp_path, which, before,
                                                                        after):
    path, chunks = _three_chunks(tmp_path)
    start, length, _ = chunks[which]
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    with pytest.warns(ImucalWarning, match="damaged"):
        s = read_session(bad)
    assert s.samples == 2000 and s.dropped == 1000
    assert (s.lost_before, s.lost_after) == (before, after)
    info = json.loads(run_here("info", bad, "--json").stdout)
    assert info["samples"] == 2000 and info["dropped"] == 1000 and info["truncated"]
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", bad, "-o", fixed)
    info = json.loads(run_here("info", fixed, "--json").stdout)
    assert info["samples"] == 2000 and info["dropped"] == 1000 and not info["truncated"]
    assert (info["lost_before"], info["lost_after"]) == (before, after)
    assert info["repaired"]["file"] == "bad.mcap" and info["repaired"]["dropped"] == "1000"
    assert "CRC" in info["repaired"]["problem"]
    assert "repaired" in run_here("info", fixed).stdout
    # the repaired copy's repair keeps the count (a repair of a repair, complete)
    again = tmp_path / "again.mcap"
    run_here("repair", fixed, "-o", again)
    assert json.loads(run_here("info", again, "--json").stdout)["dropped"] == 1000


def test_an_undamaged_file_whose_sequence_starts_late_drops_nothing(tmp_path):
    """A file cut out of a longer recording by another tool keeps its sequence numbers: only
    damage makes them count as lost samples."""
    path = tmp_path / "late.mcap"
    with SessionWriter(path, SensorConfig(), chunk_samples=1000, layout="samples") as w:
        w._counts[1] = 5000  # as if 5000 messages came before
        w.write_samples(*_samples(2000))
    s = read_session(path)
    assert not s.truncated and s.dropped == 0 and s.lost_before == 0


def _chunks_of(path, topic: str) -> list[tuple[int, int, int]]:
    """(start, length, messages) of every chunk holding only ``topic``'s messages."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    cid = next(c.id for c in summary.channels.values() if c.topic == topic)
    return sorted((ci.chunk_start_offset, ci.chunk_length, (ci.message_index_length - 15) // 16)
                  for ci in summary.chunk_indexes if set(ci.message_index_offsets) == {cid})


def _unclosed(path, out) -> None:
    """The file without its summary and footer (a writer that died after its last chunk)."""
    import struct

    data = path.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    out.write_bytes(data[:summary_start])


@pytest.mark.parametrize(("topic", "words"), [("/imucal/truth", "ground-truth messages"),
                                              ("/imu/raw", "samples")])
def test_the_damage_warning_says_what_each_channel_lost(tmp_path, topic, words):
    """Tester's F1: a lost truth chunk was warned as "recovered 12,003 samples" only."""
    path = SAMPLES / "flight.mcap"
    start, length, n = _chunks_of(path, topic)[1]
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    with pytest.warns(ImucalWarning, match=f"; lost {n:,} {words}\\. "):
        s = read_session(bad)  # the summary's count minus those read
    assert s.lost_messages == {topic: n}
    proc = run_here("info", bad, "--json")
    assert json.loads(proc.stdout)["lost_messages"] == {topic: n}
    assert f"lost {n:,} {words}" in proc.stderr
    # without a summary: the gap in the channel's sequence numbers says the same
    unclosed = tmp_path / "unclosed.mcap"
    _unclosed(bad, unclosed)
    with pytest.warns(ImucalWarning, match="summary and footer are missing"):
        s = read_session(unclosed)
    assert s.lost_messages == {topic: n}
    _unclosed(path, unclosed)
    with pytest.warns(ImucalWarning, match="summary and footer are missing"):
        assert read_session(unclosed).lost_messages == {}  # nothing lost, none claimed


def test_a_repaired_copy_records_what_each_channel_lost(tmp_path):
    """Tester's F18: the copy said "dropped 0" and nothing else; its truth loss vanished."""
    path = SAMPLES / "flight.mcap"
    start, length, n = _chunks_of(path, "/imucal/truth")[0]
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    fixed = tmp_path / "fixed.mcap"
    proc = run_here("repair", bad, "-o", fixed)
    assert f"lost {n:,} ground-truth messages" in proc.stdout
    info = json.loads(run_here("info", fixed, "--json").stdout)
    assert not info["truncated"] and info["lost_messages"] == {"/imucal/truth": n}
    assert json.loads(info["repaired"]["lost_messages"]) == {"/imucal/truth": n}
    assert f"{n:,} ground-truth messages" in run_here("info", fixed).stdout
    fuse = json.loads(run_here("fuse", fixed, "--json").stdout)
    assert any("ground truth covers" in w for w in fuse["warnings"]), fuse["warnings"]
    again = tmp_path / "again.mcap"  # a repair of the complete copy keeps the record
    run_here("repair", fixed, "-o", again)
    assert json.loads(run_here("info", again, "--json").stdout)["lost_messages"] == {
        "/imucal/truth": n}


def test_repair_refuses_when_no_sample_survives_and_what_it_does_not_take(tmp_path):
    """Tester's F19: repair wrote a 0-sample session (exit 0), and told a CSV's or a .BIN's
    owner to give "a contract .csv", which repair does not take."""
    bad = _only_chunk_damaged(tmp_path)
    out = tmp_path / "out.mcap"
    proc = run_here("repair", bad, "-o", out, check=False)
    assert_one_line_error(proc, "no sample could be recovered", "nothing to repair",
                          "nothing was written")
    assert proc.returncode == 2 and not out.exists()
    csv = tmp_path / "rec.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")
    flight_logs = SHARED_DATA / "flight_logs"
    for given, needles in ((csv, ("is a CSV", "repair rewrites a damaged session")),
                           (flight_logs / "test.BIN", ("DataFlash", "need no repair",
                                                       "imucal import")),
                           (flight_logs / "sample_log_small.ulg", ("PX4 ULog", "imucal import")),
                           (SAMPLES / "README.md", ("not an MCAP session",))):
        proc = run_here("repair", given, "-o", out, check=False)
        assert_one_line_error(proc, *needles)
        assert "contract .csv" not in proc.stderr and not out.exists()


@pytest.fixture(scope="module")
def three_lz4_chunks(tmp_path_factory):
    """A 1 kHz session of three 16384-sample LZ4 chunks: (path, bytes, samples, chunks)."""
    n = 3 * 16384
    raw, counter, dev, log = _samples(n, 1000.0)
    raw[:, 0] = np.random.default_rng(1).integers(-3000, 3000, n)
    path = tmp_path_factory.mktemp("lz4") / "s.mcap"
    with SessionWriter(path, SensorConfig(rate_hz=1000.0), layout="samples") as w:
        w.write_samples(raw, counter, dev, log)
    return path, path.read_bytes(), raw, _sample_chunks(path)


def _read_quietly(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_session(path)


def _mcap_reads_every_message(path) -> bool:
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages()) > 0
    except Exception:  # noqa: BLE001 - any refusal of the peer reader
        return False


@pytest.mark.parametrize("planned", [True, False], ids=["planned", "general"])
@pytest.mark.parametrize("byte", [0, 1, 2, 5, 9, 10])
def test_a_damaged_lz4_frame_header_is_named_and_every_record_recovered(
        three_lz4_chunks, tmp_path, monkeypatch, planned, byte):
    """Leftover: a flipped bit in an LZ4 frame's header (its flags, block size, content size
    or header checksum) read fine in imucal and was not reported, while the mcap library (and
    Foxglove's reader) refuse that chunk. It is damage now: named, every record recovered from
    the blocks (which pass their own checksums), worded as recovered, not "skipped", and
    `repair` writes a copy the peer reader reads."""
    from imucal.session import reader as rd
    from imucal.session import records as mr

    monkeypatch.setattr(rd, "_PLANNED", planned)
    path, data, raw, chunks = three_lz4_chunks
    start, length, k = chunks[1]
    frame_at = data.index(mr.LZ4_MAGIC, start)
    b = bytearray(data)
    b[frame_at + 4 + byte] ^= 0x10  # FLG, BD, content size (3 bytes), header checksum
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    assert not _mcap_reads_every_message(bad)  # the peer reader refuses the chunk
    with pytest.warns(ImucalWarning) as caught:
        s = read_session(bad)
    assert s.samples == 3 * 16384 and np.array_equal(s.raw, raw)
    message = str(caught[0].message)
    assert s.truncated and "LZ4 frame header" in s.truncation, s.truncation
    assert f"1 damaged chunk, {k:,} of its {k:,} records recovered (the chunk at byte {start}" \
        in message, message
    assert "skipped" not in message
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", bad, "-o", fixed)
    assert _mcap_reads_every_message(fixed)
    again = read_session(fixed)
    assert not again.truncated and np.array_equal(again.raw, raw)


def test_a_chunk_that_loses_a_block_says_how_many_records_it_kept(three_lz4_chunks, tmp_path):
    """Leftover: a chunk whose sound blocks were kept was worded "damaged record skipped"."""
    from imucal.session import records as mr

    path, data, raw, chunks = three_lz4_chunks
    start, length, k = chunks[2]
    frame_at = data.index(mr.LZ4_MAGIC, start)
    a, _b = _lz4_blocks(data[frame_at : start + length])[3]
    b = bytearray(data)
    b[frame_at + a + 100] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    with pytest.warns(ImucalWarning) as caught:
        s = read_session(bad)
    kept = s.samples - 2 * 16384
    assert 0 < kept < k
    message = str(caught[0].message)
    assert (f"1 damaged chunk, {kept:,} of its {k:,} records recovered (the chunk at byte "
            f"{start}: it fails its CRC check)") in message, message
    assert "skipped" not in message and f"lost {k - kept:,} samples" in message


from hypothesis import HealthCheck, settings  # noqa: E402
from hypothesis import given as hypothesis_given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=24, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@hypothesis_given(which=st.integers(0, 2), bit=st.integers(0, 7), closed=st.booleans(),
       planned=st.booleans())
def test_a_chunk_whose_record_type_is_flipped_is_damage_never_a_channel_or_a_silent_loss(
        three_lz4_chunks, tmp_path, monkeypatch, which, bit, closed, planned):
    """Leftover: a chunk's opcode flipped to 0x04 (bit 1) was parsed as a channel record; the
    first chunk's 16,384 samples were then lost without a word. Any flipped bit of a chunk's
    record type is named as damage now, and the chunk — whose header and CRC still check out —
    is read whole, with or without the summary."""
    import struct

    from imucal.session import reader as rd

    monkeypatch.setattr(rd, "_PLANNED", planned)
    path, data, raw, chunks = three_lz4_chunks
    start, _length, k = chunks[which]
    b = bytearray(data)
    if not closed:  # the summary and footer gone: no chunk index to find the chunk by
        del b[struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]:]
    b[start] ^= 1 << bit
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    with pytest.warns(ImucalWarning) as caught:
        s = read_session(bad)
    assert s.samples == 3 * 16384 and np.array_equal(s.raw, raw)
    message = str(caught[0].message)
    assert (f"1 damaged chunk, {k:,} of its {k:,} records recovered (the chunk at byte {start}: "
            f"its record type is damaged (0x{0x06 ^ (1 << bit):02x}, not a chunk's 0x06))"
            ) in message, message


@pytest.mark.parametrize("which", [0, 1, 2])
@pytest.mark.parametrize("at", [2, 38, 46])
def test_a_damaged_chunk_header_is_recovered_by_the_index_also_in_the_first_chunk(
        three_lz4_chunks, tmp_path, which, at):
    """A chunk whose record header is damaged (its length, compression name, data length) is
    read by the summary's chunk index; the first chunk's records were recovered and then
    overwritten by the chunks after it (16,384 samples lost)."""
    path, data, raw, chunks = three_lz4_chunks
    start, _length, k = chunks[which]
    b = bytearray(data)
    b[start + at] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    with pytest.warns(ImucalWarning) as caught:
        s = read_session(bad)
    assert s.samples == 3 * 16384 and np.array_equal(s.raw, raw)
    assert (f"1 damaged chunk, {k:,} of its {k:,} records recovered (the chunk at byte {start}: "
            "damaged chunk header; read by the summary's chunk index)") in str(caught[0].message)


@pytest.mark.parametrize("planned", [True, False], ids=["planned", "general"])
def test_a_damaged_lz4_block_checksum_keeps_every_record_and_info_and_repair_name_it(
        three_lz4_chunks, tmp_path, monkeypatch, planned):
    """A flipped bit in an LZ4 block's own checksum (its data sound, the chunk's CRC passing):
    the general path, which decodes with the LZ4 library, lost that block's ~1,075 records;
    the planned path read it without a word while other readers refuse the chunk. Now every
    record is kept either way, and `info` and `repair` (read_session(check_blocks=True)) name
    the damage; the repaired copy is one the mcap library reads."""
    from imucal.session import reader as rd
    from imucal.session import records as mr

    monkeypatch.setattr(rd, "_PLANNED", planned)
    path, data, raw, chunks = three_lz4_chunks
    start, length, k = chunks[1]
    frame_at = data.index(mr.LZ4_MAGIC, start)
    _a, end = _lz4_blocks(data[frame_at : start + length])[6]
    b = bytearray(data)
    b[frame_at + end - 2] ^= 0x08  # in block 6's checksum
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    assert not _mcap_reads_every_message(bad)
    s = _read_quietly(bad)
    assert s.samples == 3 * 16384 and np.array_equal(s.raw, raw)
    with pytest.warns(ImucalWarning) as caught:
        s = read_session(bad, check_blocks=True)
    assert s.samples == 3 * 16384 and np.array_equal(s.raw, raw)
    assert (f"1 damaged chunk, {k:,} of its {k:,} records recovered (the chunk at byte {start}: "
            "an LZ4 block's own checksum is damaged") in str(caught[0].message)
    proc = run_here("info", bad)
    assert "an LZ4 block's own checksum is damaged" in proc.stderr, proc.stderr
    fixed = tmp_path / "fixed.mcap"
    assert "repaired" in run_here("repair", bad, "-o", fixed).stdout
    assert _mcap_reads_every_message(fixed)
