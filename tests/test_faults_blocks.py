"""Damage to block-layout sessions (docs/session-format.md, "The block layout"): flipped bits
anywhere, a cut at any byte, a writer killed between its flushes. The reader returns exactly a
subset of what was written, never a sample twice or one never written, counts every lost
sample, and repair writes a complete block-layout copy that says the same."""

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_faults import _flip as flip  # the per-sample layout's fault tests' own
from test_faults import flips_in  # 1–3 flips, each in a record of a kind drawn first

from imucal.errors import ImucalError
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter, write_session

N = 3000
KINDS = {mr.OP_HEADER: "header", mr.OP_SCHEMA: "schema", mr.OP_CHANNEL: "channel",
         mr.OP_METADATA: "metadata", mr.OP_CHUNK: "chunk", mr.OP_MESSAGE_INDEX: "index",
         mr.OP_DATA_END: "data end", mr.OP_STATISTICS: "statistics",
         mr.OP_CHUNK_INDEX: "chunk index", mr.OP_METADATA_INDEX: "metadata index",
         mr.OP_SUMMARY_OFFSET: "summary offset", mr.OP_FOOTER: "footer"}


class Blocks:
    """A block-layout session of known content, its bytes, and its records' places."""

    def __init__(self, directory: Path, compression: str, killed: bool) -> None:
        rng = np.random.default_rng(12)
        self.raw = rng.integers(-32768, 32768, (N, 7)).astype(np.int16)
        self.counter = np.arange(N, dtype=np.uint32)
        self.dev = (np.arange(N, dtype=np.uint64) * 1000 + 17).astype(np.uint64)
        self.log = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.uint64) * 1_000_000
        self.q = rng.normal(size=(N, 4))
        self.omega = rng.normal(size=(N, 3))
        self.path = directory / f"b{compression or 'none'}{int(killed)}.mcap"
        w = SessionWriter(self.path, SensorConfig(source="serial", rate_hz=1000.0),
                          with_truth=True, truth_params={"gravity": 9.81},
                          compression=compression, chunk_samples=500, layout="blocks")
        w.write_pose(Pose(0, 10, 400, "z up", [0.0, 0.0, 1.0]), int(self.log[10]))
        piece = 333 if killed else N  # a capture's flushes: blocks of what a second brought
        for a in range(0, N, piece):
            s = slice(a, a + piece)
            w.write_samples(self.raw[s], self.counter[s], self.dev[s], self.log[s])
            w.write_truth(self.counter[s], self.q[s], self.omega[s], self.log[s])
            if killed:
                w.flush()
        if killed:
            w.abort()  # killed: no summary, no footer
        else:
            w.close()
        self.killed = killed
        self.data = self.path.read_bytes()
        self.records: list[tuple[str, int, int]] = [("magic", 0, 8)]
        pos = len(mr.MAGIC)
        while pos + 9 <= len(self.data) - (0 if killed else len(mr.MAGIC)):
            op, length = mr._REC_HEAD.unpack_from(self.data, pos)
            self.records.append((KINDS.get(op, hex(op)), pos, pos + 9 + length))
            pos += 9 + length
        self.chunks = []  # (start, end, channel id, counters)
        for kind, a, b in self.records:
            if kind != "chunk":
                continue
            ch = mr.parse_chunk(memoryview(self.data)[a + 9 : b])
            rec = mr.decompress(ch.data, ch.compression, ch.uncompressed_size)
            cid = int.from_bytes(rec[9:11], "little")
            fields = {1: ss.SAMPLE_BLOCK3_FIELDS, 2: ss.TRUTH_BLOCK_FIELDS}.get(cid)
            cols = ss.decode_block(fields, rec[ss.MESSAGE_HEADER_SIZE:]) if fields else None
            counter = None if cols is None else cols["counter"].copy() if cid == 2 else \
                (cols["counter_offset"] + cols["counter_base"]).astype(np.uint32)
            self.chunks.append((a, b, cid, counter))
        self.first_chunk = self.chunks[0][0]
        self.summary = next((a for k, a, _b in self.records if k == "data end"), len(self.data))

    def last_chunk(self, cid: int) -> tuple[int, int]:
        a, b, _c, _n = [c for c in self.chunks if c[2] == cid][-1]
        return a, b


@pytest.fixture(scope="module", params=[("zstd", False), ("zstd", True), ("lz4", False),
                                        ("", True)],
                ids=["zstd", "zstd-killed", "lz4", "none-killed"])
def blocks(request, tmp_path_factory) -> Blocks:
    return Blocks(tmp_path_factory.mktemp("b"), *request.param)


def read(b: Blocks, data: bytes, tmp: Path):
    """Damaged bytes read: a one-line ImucalError, or a session of written samples only."""
    p = tmp / "damaged.mcap"
    p.write_bytes(data)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            s = read_session(p)
    except ImucalError as exc:
        assert str(exc) and "\n" not in str(exc)
        return None
    c = s.counter.astype(np.int64)
    assert np.all(c < N) and len(np.unique(c)) == len(c) and np.all(np.diff(c) > 0)
    assert np.array_equal(s.raw, b.raw[c]), "a sample that was never written"
    assert np.array_equal(s.device_time_us, b.dev[c]) and np.array_equal(s.log_time_ns, b.log[c])
    if s.truth is not None:
        tc = s.truth.counter.astype(np.int64)
        assert np.all(tc < N) and len(np.unique(tc)) == len(tc)
        assert np.array_equal(s.truth.q, b.q[tc]) and np.array_equal(s.truth.omega, b.omega[tc])
    if s.samples < N or (s.truth is not None and len(s.truth.counter) < N):
        assert s.truncated  # a loss is never silent
    if s.truth is not None:  # the truth its recovered samples lack is counted (T6-21)
        lacking = s.samples - int(np.isin(s.counter, s.truth.counter).sum())
        assert s.lost_messages.get(ss.TRUTH_TOPIC, 0) >= lacking
    lines = [str(w.message) for w in caught if "recovered" in str(w.message)]
    assert len(lines) == (1 if s.truncated else 0) and "\n" not in "".join(lines)
    return s


def kept_sound_chunks(b: Blocks, s, damaged: list[int], cut: int) -> None:
    """Every chunk wholly before ``cut`` that no damaged byte touches is in ``s``."""
    have = {1: set(s.counter.tolist()),
            2: set() if s.truth is None else set(s.truth.counter.tolist())}
    for a, e, cid, counters in b.chunks:
        if counters is None or e > cut or any(a <= x < e for x in damaged):
            continue
        assert set(counters.tolist()) <= have[cid], f"the sound chunk at {a} was lost"


def exact_losses(b: Blocks, s, damaged: list[int], cut: int) -> None:
    """The samples lost are counted exactly (as dropped, and the truth as lost messages)
    whenever the file can tell: its summary is sound, or its last chunk is."""
    sound_summary = not b.killed and cut == len(b.data) and not any(x >= b.summary
                                                                    for x in damaged)
    for cid, got, lost in ((1, s.samples, s.dropped),
                           (2, 0 if s.truth is None else len(s.truth.counter),
                            s.lost_messages.get(ss.TRUTH_TOPIC, 0))):
        a, e = b.last_chunk(cid)
        if sound_summary or (e <= cut and not any(a <= x < e for x in damaged)):
            assert got + lost == N, (cid, got, lost)
        else:
            assert got + lost <= N


def repaired_says_the_same(s, tmp: Path) -> None:
    from imucal.commands.repair import repair_metadata

    fixed = tmp / "fixed.mcap"
    write_session(fixed, s, layout="blocks",
                  extra_metadata=repair_metadata(s, "damaged.mcap"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = read_session(fixed)
    assert np.array_equal(again.raw, s.raw) and np.array_equal(again.counter, s.counter)
    assert again.dropped == s.dropped and again.lost_messages == s.lost_messages
    assert [c["topic"] for c in again.channels][:1] == [ss.SAMPLE_BLOCK_TOPIC]


SETTINGS = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


@SETTINGS
@given(data=st.data())
def test_bit_flips_in_block_sessions(blocks, tmp_path, data):
    flips = data.draw(flips_in(blocks))
    s = read(blocks, flip(blocks.data, flips), tmp_path)
    at = [p for p, _ in flips]
    if all(p >= blocks.first_chunk for p in at):  # the header, schemas and metadata intact
        assert s is not None
        kept_sound_chunks(blocks, s, at, len(blocks.data))
        exact_losses(blocks, s, at, len(blocks.data))
        if s.samples:
            repaired_says_the_same(s, tmp_path)


@SETTINGS
@given(data=st.data())
def test_cuts_of_block_sessions(blocks, tmp_path, data):
    """A cut at any byte (a writer killed mid-chunk, a copy cut short), with at most one flipped
    bit before it."""
    cut = data.draw(st.integers(0, len(blocks.data) - 1))
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(cut - 1, 0)), st.integers(0, 7)),
                               max_size=1)) if cut else []
    s = read(blocks, flip(blocks.data[:cut], flips), tmp_path)
    at = [p for p, _ in flips]
    if cut > blocks.first_chunk and all(p >= blocks.first_chunk for p in at):
        assert s is not None and s.truncated
        kept_sound_chunks(blocks, s, at, cut)
        exact_losses(blocks, s, at, cut)
        if not at:  # a plain cut keeps exactly the chunks before it, from the first sample
            whole = [c for a, e, cid, c in blocks.chunks if cid == 1 and e <= cut]
            assert s.samples == sum(len(c) for c in whole) and s.dropped == 0
            if s.samples:
                repaired_says_the_same(s, tmp_path)


def test_a_lost_block_is_counted_from_its_neighbours(tmp_path):
    """A flipped bit in the middle of one zstd chunk: its samples (and only they) are missing,
    counted as dropped from the counters on either side, and named in the warning."""
    b = Blocks(tmp_path, "zstd", killed=False)
    sample_chunks = [c for c in b.chunks if c[2] == 1]
    for a, e, _cid, counters in (sample_chunks[0], sample_chunks[2], sample_chunks[-1]):
        s = read(b, flip(b.data, [((a + e) // 2, 3)]), tmp_path)
        assert s is not None and s.truncated and "fails its CRC" in s.truncation
        assert s.samples == N - len(counters) and s.dropped == len(counters)
        assert not set(s.counter.tolist()) & set(counters.tolist())
        assert s.lost_messages == {ss.SAMPLE_TOPIC: len(counters)}


def test_a_killed_capture_keeps_every_flushed_block_and_repair_completes_it(tmp_path):
    """SIGKILL during `imucal capture` (block layout, one block per one-second flush): every
    complete block before the kill loads, consecutive from the first sample, the file is named
    unfinished in one line, and repair writes a complete block-layout copy of the same samples."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                             "--duration", "60", "-o", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        for _ in range(300):  # the file exists once the capture runs (start-up may be slow)
            if out.exists() and out.stat().st_size > 4096:
                break
            time.sleep(0.1)
        time.sleep(2.5)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(out)
    assert s.layout == "blocks" and s.truncated and s.samples > 50
    assert [str(w.message).count("\n") for w in caught if "recovered" in str(w.message)] == [0]
    c = s.counter.astype(np.int64)
    assert np.array_equal(c, c[0] + np.arange(len(c))) and s.dropped == 0
    fixed = tmp_path / "fixed.mcap"
    from conftest import run_here

    run_here("repair", out, "-o", fixed)
    again = read_session(fixed)
    assert again.layout == "blocks" and np.array_equal(again.raw, s.raw)
    assert np.array_equal(again.log_time_ns, s.log_time_ns) and again.dropped == 0
