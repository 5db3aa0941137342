"""Fault injection (issue 18): outputs never destroy inputs, damaged files never yield numbers
that were not recorded, repair salvages, every input is bounded, and every failure is one line.

The output-safety matrix runs the CLI in-process (``imucal.cli.main``) so that every command ×
every spelling of "the output is the input" stays fast; the rest uses the library directly."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_in_process

from imucal.sim.simulator import SimSettings, simulate


def cli(capsys, *args) -> tuple[int, str, str]:
    """Run `imucal ARGS` in this process through the real error boundary."""
    return run_in_process(capsys, *args)


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("faults")
    path = d / "small.mcap"
    simulate(SimSettings(scenario="static", seed=1, duration_s=4.0)).write(path)
    return path


# ----------------------------------------------------------------------------- 1: outputs
# (command line with {IN} the input and {OUT} the output, which input it overwrites)
OUTPUT_CASES = {
    "fuse": ("fuse", "{IN}", "-o", "{OUT}"),
    "fuse-reference": ("fuse", "{S}", "--reference", "{IN}", "-o", "{OUT}"),
    "fuse-calibration": ("fuse", "{S}", "--calibration", "{IN}", "-o", "{OUT}"),
    "calibrate": ("calibrate", "{IN}", "-o", "{OUT}"),
    "drift-kalibr": ("drift", "{IN}", "--kalibr", "{OUT}"),
    "report-summary": ("report", "{IN}", "-o", "{D}/r.html", "--summary", "{OUT}"),
    "report-csv": ("report", "{IN}", "-o", "{OUT}"),
    "export": ("export", "{IN}", "-o", "{OUT}"),
    "export-reference": ("export", "{IN}", "-o", "{D}/e.csv", "--reference", "{OUT}"),
    "repair": ("repair", "{IN}", "-o", "{OUT}"),
}
FORMS = ("same", "dot", "symlink", "hardlink")


def _spell(form: str, target: Path, workdir: Path) -> str:
    if form == "same":
        return str(target)
    if form == "dot":
        return "./" + os.path.relpath(target, workdir)
    link = workdir / f"link-{form}{target.suffix}"
    if form == "symlink":
        link.symlink_to(target)
    else:
        os.link(target, link)
    return str(link)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("case", sorted(OUTPUT_CASES))
def test_output_equal_to_an_input_is_refused_before_writing(case, form, small, tmp_path,
                                                            capsys, monkeypatch):
    session = tmp_path / "s.mcap"
    session.write_bytes(small.read_bytes())
    csv = tmp_path / "s.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")
    is_csv = case in ("report-csv", "fuse-reference", "fuse-calibration")
    target = csv if is_csv else session
    monkeypatch.chdir(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    out = _spell(form, target, tmp_path)
    args = [a.format(IN=target, OUT=out, S=session, D=tmp_path) for a in OUTPUT_CASES[case]]
    code, _, err = cli(capsys, *args)
    assert code == 2, err
    assert "input" in err and "nothing was written" in err and err.count("\n") == 1, err
    for name, data in before.items():
        assert (tmp_path / name).read_bytes() == data, f"{name} changed"
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]
    assert not (tmp_path / "r.html").exists() and not (tmp_path / "e.csv").exists()


def test_two_outputs_that_are_one_file_are_refused(small, tmp_path, capsys):
    code, _, err = cli(capsys, "export", small, "-o", tmp_path / "e.csv", "--reference",
                       tmp_path / "./e.csv")
    assert code == 2 and "same file" in err, err
    assert not (tmp_path / "e.csv").exists()


def test_outputs_are_renamed_into_place(tmp_path):
    from imucal.errors import ImucalError
    from imucal.io.output import atomic_output

    target = tmp_path / "a.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        assert tmp != target and tmp.parent == target.parent and tmp.suffix == ".csv"
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
    with atomic_output(target) as tmp:
        tmp.write_text("new")
        assert target.read_text() == "old"  # nothing visible until the rename
    assert target.read_text() == "new"
    with pytest.raises(ImucalError, match="no such file or folder"), \
            atomic_output(tmp_path / "missing" / "x.csv") as tmp:
        tmp.write_text("x")


@pytest.mark.parametrize("where,needle", [("/nonexistent-dir/x.csv", "/nonexistent-dir"),
                                          ("/dev/full", "no space left")])
def test_os_errors_on_the_output_are_worded(where, needle, small, capsys):
    code, _, err = cli(capsys, "export", small, "-o", where)
    assert code == 2 and "internal error" not in err and needle in err, err
    assert err.count("\n") == 1, err


def test_usage_errors_are_one_line(capsys, small):
    for args in (("fuse", small, "--gain", "abc"), ("fuse", small, "--bogus"), ("fuze",)):
        code, out, err = cli(capsys, *args)
        assert code == 2 and err.startswith("imucal: error:") and err.count("\n") == 1, err
        assert "--help" in err


def test_numpy_warnings_do_not_leak(capsys, tmp_path):
    from imucal.cli import _show_warning

    _show_warning(RuntimeWarning("invalid value encountered in divide"), RuntimeWarning,
                  "x.py", 1)
    assert capsys.readouterr().err == ""
    from imucal.errors import ImucalWarning

    _show_warning(ImucalWarning("a\nb"), ImucalWarning, "x.py", 1)
    assert capsys.readouterr().err == "warning: a b\n"  # as every command's own warnings




# ----------------------------------------------------------------------------- 3, 4, 8: damage
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from imucal.errors import ImucalError  # noqa: E402
from imucal.session import records as mr  # noqa: E402
from imucal.session.model import Pose, SensorConfig  # noqa: E402

N_SAMPLES, CHUNK = 3000, 500
KINDS = {mr.OP_HEADER: "header", mr.OP_SCHEMA: "schema", mr.OP_CHANNEL: "channel",
         mr.OP_METADATA: "metadata", mr.OP_CHUNK: "chunk", mr.OP_DATA_END: "data end",
         mr.OP_STATISTICS: "statistics", mr.OP_CHUNK_INDEX: "chunk index",
         mr.OP_METADATA_INDEX: "metadata index", mr.OP_SUMMARY_OFFSET: "summary offset",
         mr.OP_FOOTER: "footer"}
FAULTS = {"flips": 0, "truncations": 0}


class Written:
    """A session written with known content, its bytes, and where each record lies."""

    def __init__(self, directory: Path, compression: str, chunk: int = CHUNK) -> None:
        from imucal.session.writer import SessionWriter

        rng = np.random.default_rng(11)
        n = N_SAMPLES
        self.raw = rng.integers(-32768, 32768, (n, 7)).astype(np.int16)
        self.counter = np.arange(n, dtype=np.uint32)
        self.dev = (np.arange(n, dtype=np.uint64) * 1000 + 17).astype(np.uint64)
        self.log = (1_700_000_000_000_000_000 + np.arange(n, dtype=np.uint64) * 1_000_000)
        self.q = rng.normal(size=(n, 4))
        self.omega = rng.normal(size=(n, 3))
        self.path = directory / f"w{compression or 'none'}{chunk}.mcap"
        with SessionWriter(self.path, SensorConfig(source="serial"), with_truth=True,
                           truth_params={"gravity": 9.81}, compression=compression,
                           chunk_samples=chunk, layout="samples") as w:
            w.write_samples(self.raw, self.counter, self.dev, self.log)
            w.write_truth(self.counter, self.q, self.omega, self.log)
            w.write_pose(Pose(0, 10, 400, "z up", [0.0, 0.0, 1.0]), int(self.log[10]))
        self.data = self.path.read_bytes()
        self.records: list[tuple[str, int, int]] = []  # (kind, start, end)
        pos = len(mr.MAGIC)
        while pos + 9 <= len(self.data) - len(mr.MAGIC):
            op, length = mr._REC_HEAD.unpack_from(self.data, pos)
            self.records.append((KINDS.get(op, hex(op)), pos, pos + 9 + length))
            pos += 9 + length
        self.records.append(("magic", 0, 8))
        self.chunks = [(a, b) for k, a, b in self.records if k == "chunk"]
        self.first_chunk = self.chunks[0][0]

    def chunk_counters(self, a: int, b: int) -> tuple[str, np.ndarray] | None:
        """Which channel and counters chunk [a, b) holds (decoded from the pristine bytes)."""
        from imucal.session.reader import parse_chunk_records

        ch = mr.parse_chunk(memoryview(self.data)[a + 9 : b])
        raw = mr.decompress(ch.data, ch.compression, ch.uncompressed_size)
        from imucal.session import schema as ss

        specs = {1: (ss.SAMPLE_RECORD, None), 2: (ss.TRUTH_RECORD, None)}
        items = parse_chunk_records(raw, specs)
        cid, run = items[0]
        if cid is None:
            return None
        return ("raw" if cid == 1 else "truth"), run["payload"]["counter"].copy()


@pytest.fixture(scope="module", params=[("", CHUNK), ("lz4", CHUNK), ("zstd", CHUNK),
                                        ("lz4", N_SAMPLES)],
                ids=["none", "lz4", "zstd", "lz4-blocks"])
def written(request, tmp_path_factory) -> Written:
    """Chunks of 500 samples (one LZ4 block each), and one chunk per channel of several LZ4
    blocks (lz4-blocks: 3 for the samples, 5 for the truth), where damage costs a block."""
    return Written(tmp_path_factory.mktemp("w"), *request.param)


def read_damaged(w: Written, data: bytes, tmp: Path):
    """Read damaged bytes: a clear ImucalError, or a session whose every sample was written."""
    import warnings

    from imucal.session.reader import read_session

    p = tmp / "damaged.mcap"
    p.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = read_session(p)
    except ImucalError as exc:
        assert str(exc) and "\n" not in str(exc)
        return None
    c = s.counter.astype(np.int64)
    assert np.all(c < N_SAMPLES), "a counter that was never written"
    assert np.array_equal(s.raw, w.raw[c]), "a sample that was never written"
    assert np.array_equal(s.device_time_us, w.dev[c]) and np.array_equal(s.log_time_ns, w.log[c])
    assert len(np.unique(c)) == len(c), "a sample returned twice"
    if s.truth is not None:
        tc = s.truth.counter.astype(np.int64)
        assert np.all(tc < N_SAMPLES)
        assert np.array_equal(s.truth.q, w.q[tc]) and np.array_equal(s.truth.omega, w.omega[tc])
    return s


def assert_keeps_undamaged_chunks(w: Written, s, damaged: list[tuple[int, int]], cut: int):
    """Every chunk that is wholly before ``cut`` and touched by no damaged byte is in ``s``."""
    have = {"raw": set(s.counter.tolist()),
            "truth": set() if s.truth is None else set(s.truth.counter.tolist())}
    for a, b in w.chunks:
        if b > cut or any(a <= x < b for x, _ in damaged):
            continue
        got = w.chunk_counters(a, b)
        if got is None:
            continue
        kind, counters = got
        assert set(counters.tolist()) <= have[kind], f"undamaged {kind} chunk at {a} lost"


def assert_keeps_sound_blocks(w: Written, s, damaged: list[tuple[int, int]]):
    """Every sample (and truth record) wholly inside an LZ4 block that no flip touched is in
    ``s``, when the flips in its chunk hit only blocks (their data, checksum or size word): the
    rest of the chunk is read as written, from its sound blocks."""
    from imucal.session import schema as ss

    have = {"raw": set(s.counter.tolist()),
            "truth": set() if s.truth is None else set(s.truth.counter.tolist())}
    for a, b in w.chunks:
        ch = mr.parse_chunk(memoryview(w.data)[a + 9 : b])
        if ch.compression != "lz4" or w.chunk_counters(a, b) is None:
            continue
        frame_at = b - len(ch.data)
        layout = mr.lz4_frame_layout(bytes(ch.data))
        assert layout is not None
        pos, blocks = layout[0], []
        while (n := int.from_bytes(w.data[frame_at + pos : frame_at + pos + 4], "little")):
            blocks.append((frame_at + pos, frame_at + pos + 8 + (n & 0x7FFFFFFF)))
            pos += 8 + (n & 0x7FFFFFFF)
        hits = [x for x, _ in damaged if a <= x < b]
        if any(not any(p <= x < q for p, q in blocks) for x in hits):
            continue  # the chunk's header or the frame's: only the chunk's fate is asserted
        kind, counters = w.chunk_counters(a, b)
        size = (ss.SAMPLE_RECORD if kind == "raw" else ss.TRUTH_RECORD).itemsize
        for i, (p, q) in enumerate(blocks):
            if any(p <= x < q for x in hits):
                continue
            lo, hi = i * mr.LZ4_BLOCK_BYTES, (i + 1) * mr.LZ4_BLOCK_BYTES
            whole = [c for k, c in enumerate(counters.tolist())
                     if lo <= k * size and (k + 1) * size <= hi]
            assert set(whole) <= have[kind], f"sound block {i} of the {kind} chunk at {a} lost"


def _flip(data: bytes, flips: list[tuple[int, int]]) -> bytes:
    b = bytearray(data)
    for pos, bit in flips:
        b[pos] ^= 1 << bit
    return bytes(b)


@st.composite
def flips_in(draw, w: Written):
    """1–3 bit flips, each in a record of a kind drawn first (so every kind is hit; half of
    them in chunks, where the data is)."""
    out = []
    for _ in range(draw(st.integers(1, 3))):
        kinds = sorted({k for k, _, _ in w.records})
        kind = draw(st.sampled_from(kinds + ["chunk"] * len(kinds)))  # half in the chunks
        spans = [(a, b) for k, a, b in w.records if k == kind]
        a, b = draw(st.sampled_from(spans))
        out.append((draw(st.integers(a, b - 1)), draw(st.integers(0, 7))))
    return out


FAULT_SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                 HealthCheck.too_slow])


@FAULT_SETTINGS
@given(data=st.data())
def test_bit_flips_never_yield_unwritten_samples_and_repair_keeps_good_chunks(
        written, tmp_path, data):
    from imucal.session.reader import read_session
    from imucal.session.writer import write_session

    flips = data.draw(flips_in(written))
    FAULTS["flips"] += len(flips)
    s = read_damaged(written, _flip(written.data, flips), tmp_path)
    if all(pos >= written.first_chunk for pos, _ in flips):  # the header region is intact
        assert s is not None
        assert_keeps_undamaged_chunks(written, s, flips, len(written.data))
        assert_keeps_sound_blocks(written, s, flips)
        fixed = tmp_path / "fixed.mcap"
        write_session(fixed, s, layout="samples")
        again = read_session(fixed)
        assert not again.truncated and np.array_equal(again.raw, s.raw)


@FAULT_SETTINGS
@given(data=st.data())
def test_truncations_never_yield_unwritten_samples(written, tmp_path, data):
    cut = data.draw(st.integers(0, len(written.data) - 1))
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(cut - 1, 0)), st.integers(0, 7)),
                               max_size=1)) if cut else []
    FAULTS["truncations"] += 1
    FAULTS["flips"] += len(flips)
    s = read_damaged(written, _flip(written.data[:cut], flips), tmp_path)
    if cut > written.first_chunk and all(p >= written.first_chunk for p, _ in flips):
        assert s is not None and s.truncated
        assert_keeps_undamaged_chunks(written, s, flips, cut)


def test_fault_counts_reported(capsys):
    """Runs last in this module: prints how many faults the property tests injected."""
    with capsys.disabled():
        print(f"\nfault injection: {FAULTS['flips']} bit flips, {FAULTS['truncations']} "
              "truncations")


def _small_session(path: Path, **kw) -> Written:
    from imucal.session.writer import SessionWriter

    raw = np.arange(7000, dtype=np.int16).reshape(1000, 7)
    counter = np.arange(1000, dtype=np.uint32)
    t = np.arange(1000, dtype=np.uint64) * 10_000
    with SessionWriter(path, kw.pop("config", SensorConfig()), chunk_samples=200,
                       layout="samples", **kw) as w:
        w.write_samples(raw, counter, t, t + 1)
    return raw


def test_a_file_cut_after_data_end_is_not_complete(tmp_path):
    from imucal.session.reader import read_session

    p = tmp_path / "s.mcap"
    raw = _small_session(p)
    data = p.read_bytes()
    end = data.rfind(bytes([mr.OP_DATA_END]) + (4).to_bytes(8, "little")) + 13
    p.write_bytes(data[: end + 40])  # the data end record, then part of the summary
    with pytest.warns(Warning, match="summary and footer are missing"):
        s = read_session(p)
    assert s.truncated and np.array_equal(s.raw, raw)


def test_a_damaged_statistics_count_does_not_exhaust_memory(tmp_path):
    """Old files have no summary CRC: a flipped count must still not be believed."""
    from imucal.session.reader import read_session

    p = tmp_path / "s.mcap"
    raw = _small_session(p)
    data = bytearray(p.read_bytes())
    data[-12:-8] = bytes(4)  # footer CRC 0: as files written before it existed
    pos = data.find(bytes([mr.OP_STATISTICS]))
    while mr._REC_HEAD.unpack_from(data, pos)[1] > 200:  # the real Statistics record
        pos = data.find(bytes([mr.OP_STATISTICS]), pos + 1)
    data[pos + 9 + 7] = 0x40  # message_count's top byte: ~4.6e18 messages
    per_channel = pos + 9 + 42 + 4 + 2  # the first per-channel count
    data[per_channel + 7] = 0x40
    p.write_bytes(bytes(data))
    s = read_session(p)
    assert not s.truncated and s.samples == 1000 and np.array_equal(s.raw, raw)


def test_a_damaged_summary_falls_back_to_scanning(tmp_path):
    from imucal.session.reader import read_session

    p = tmp_path / "s.mcap"
    raw = _small_session(p)
    data = bytearray(p.read_bytes())
    data[-60] ^= 0xFF  # inside the summary: its CRC no longer checks out
    p.write_bytes(bytes(data))
    with pytest.warns(Warning, match="summary is damaged"):
        s = read_session(p)
    assert np.array_equal(s.raw, raw)


def test_damaged_metadata_is_a_clear_error_or_left_out(tmp_path):
    from imucal.session import schema as ss
    from imucal.session.reader import read_session
    from imucal.session.writer import SessionWriter

    p = tmp_path / "range.mcap"
    _small_session(p)
    data = p.read_bytes()
    key = b"accel_range_g" + (1).to_bytes(4, "little")
    p.write_bytes(data.replace(key + b"2", key + b"3", 1))  # one flipped bit: "2" -> "3"
    with pytest.raises(ImucalError, match="accel_range_g = '3'"):
        read_session(p)
    p = tmp_path / "truth.mcap"
    with SessionWriter(p, SensorConfig(), layout="samples") as w:
        w._write_metadata(ss.TRUTH_METADATA, {"gravity": "9.81", "noise": "{not json"})
        w.write_samples(np.zeros((10, 7), np.int16), np.arange(10, dtype=np.uint32),
                        np.arange(10, dtype=np.uint64), np.arange(10, dtype=np.uint64))
    with pytest.warns(Warning, match="'noise' is damaged"):
        s = read_session(p)
    assert s.truth_params == {"gravity": 9.81} and s.samples == 10


def test_repair_salvages_chunks_after_a_damaged_one(tmp_path, capsys):
    """Issue 18 item 3: one flipped bit in chunk 1 used to end the recovery there."""
    from imucal.session.reader import read_session

    p = tmp_path / "s.mcap"
    raw = _small_session(p)
    data = bytearray(p.read_bytes())
    chunks = []
    pos = len(mr.MAGIC)
    while pos + 9 <= len(data) - 8:
        op, length = mr._REC_HEAD.unpack_from(data, pos)
        if op == mr.OP_CHUNK:
            chunks.append((pos, pos + 9 + length))
        pos += 9 + length
    a, b = chunks[0]
    data[(a + b) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    code, out, err = cli(capsys, "repair", p, "-o", tmp_path / "fixed.mcap")
    assert code == 0, err
    assert "Recovered 800 samples" in out and "CRC" in out, out
    s = read_session(tmp_path / "fixed.mcap")
    assert not s.truncated and s.samples == 800 and np.array_equal(s.raw, raw[200:])


# ----------------------------------------------------------------------------- 2: captures
def test_capture_never_replaces_a_recording(tmp_path, capsys):
    from imucal.session.reader import read_session
    from imucal.session.writer import SessionWriter

    out = tmp_path / "f.mcap"
    args = ("capture", "--source", "sim", "--duration", "0.3", "--speed", "20", "-o", out)
    code, _, err = cli(capsys, *args)
    assert code == 0, err
    first = out.read_bytes()
    code, _, err = cli(capsys, *args)
    assert code == 2 and "already exists" in err and "--force" in err, err
    assert out.read_bytes() == first
    # another scenario, so the replacement differs from the first recording whatever the clock
    # says (two sim captures started within one second are byte-identical: flaky in CI)
    code, _, err = cli(capsys, *args, "--scenario", "flight", "--force")
    assert code == 0, err
    assert out.read_bytes() != first and read_session(out).samples > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.mcap"]
    # a capture in progress holds its file locked: another one cannot replace it
    live = SessionWriter(tmp_path / "live.mcap", SensorConfig(), layout="samples")
    try:
        code, _, err = cli(capsys, "capture", "--source", "sim", "--duration", "0.3", "--speed",
                           "20", "-o", tmp_path / "live.mcap", "--force")
        assert code == 2 and "being recorded" in err, err
        with pytest.raises(ImucalError, match="being written"):
            SessionWriter(tmp_path / "live.mcap", SensorConfig(), layout="samples")
    finally:
        live.close()


@pytest.mark.parametrize("args,needle", [
    (("--duration", "0"), "--duration 0 is out of range"),
    (("--speed", "0"), "--speed 0 is out of range"),
    (("--baud", "-1"), "--baud -1 is out of range"),
    (("--rate", "nan"), "--rate nan: give a finite number"),
    (("--duration", "1e12"), "between 0.001 and 604800"),
])
def test_capture_bounds(args, needle, tmp_path, capsys):
    code, _, err = cli(capsys, "capture", "--source", "sim", "-o", tmp_path / "x.mcap", *args)
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "x.mcap").exists()


# ----------------------------------------------------------------------------- 11: markup
def test_user_strings_are_never_rich_markup(tmp_path, capsys):
    from imucal.session.writer import SessionWriter

    d = tmp_path / "a["
    d.mkdir()
    p = d / "]x[bold].mcap"
    with SessionWriter(p, SensorConfig(host="[/]", note="[red]x"), layout="samples") as w:
        n = 3000
        rng = np.random.default_rng(0)
        still = np.array([[0, 0, 16384, 0, 0, 0, 0]]) + rng.integers(-20, 20, (n, 7))
        w.write_samples(still.astype(np.int16),
                        np.arange(n, dtype=np.uint32), np.arange(n, dtype=np.uint64) * 10_000,
                        np.arange(n, dtype=np.uint64) * 10_000_000)
    code, out, err = cli(capsys, "info", p)
    assert code == 0, err
    assert "]x[bold].mcap" in out and "[/]" in out
    for args in (("fuse", p, "-o", d / "]att.csv"), ("export", p, "-o", d / "]e.csv"),
                 ("drift", p, "--kalibr", d / "]imu.yaml")):
        code, out, err = cli(capsys, *args)
        assert code == 0 and "a[/]" in out, (args, out, err)


# ----------------------------------------------------------------------------- 10: numba cache
def test_kernels_compile_when_no_cache_can_be_written(monkeypatch):
    from numba.core import caching

    from imucal._numba import njit

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])  # nowhere to write

    def twice(x):
        return 2 * x

    with pytest.raises(RuntimeError, match="cannot cache"):  # what numba itself does
        from numba import njit as numba_njit

        numba_njit(cache=True)(twice)
    assert njit(cache=True, nogil=True)(twice)(21) == 42


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run as an unprivileged user")
def test_analysis_runs_with_unwritable_site_and_home(tmp_path):
    """A service account: cannot write the installed package's __pycache__ nor its HOME."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    code = ("import numpy as np; from imucal.algo.attitude import kernels as k; "
            "import inspect; fs = [v for v in vars(k).values() if hasattr(v, 'py_func')]; "
            "print(len(fs))")
    env = {"HOME": "/nonexistent", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(root),
           "NUMBA_CACHE_DIR": "", "PYTHONDONTWRITEBYTECODE": "1"}

    def run(src: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", src], capture_output=True, text=True,
                              env=env, preexec_fn=lambda: os.setuid(65534), timeout=300, cwd="/")

    try:
        probe = run("import imucal, numba")
    except PermissionError:
        probe = None
    if probe is None or probe.returncode != 0:
        pytest.skip("this interpreter or checkout is not readable by an unprivileged user")
    proc = run(code)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert int(proc.stdout.strip()) > 0


# ----------------------------------------------------------------------------- 6, 7, 9: bounds
def _cal(**over) -> dict:
    d = {"format": "imucal-calibration/1", "gravity": 9.81,
         "accel": {"bias": [0.01, 0, 0], "matrix": np.eye(3).tolist()},
         "gyro": {"bias": [0.001, 0, 0], "matrix": np.eye(3).tolist()}}
    for k, v in over.items():
        if "." in k:
            a, b = k.split(".")
            d[a][b] = v
        else:
            d[k] = v
    return d


@pytest.mark.parametrize("content,needle", [
    (_cal(**{"accel.matrix": (np.eye(3) * 1e200).tolist()}), "scales by"),
    (_cal(**{"gyro.matrix": (-np.eye(3)).tolist()}), "mirrors the axes"),
    (_cal(**{"accel.bias": [100.0, 0, 0]}), "accel bias 100"),
    (_cal(gravity=-9.8), "is not g on Earth"),
    (_cal(gravity="abc"), "not a number"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (None, "is not a file"),
])
def test_absurd_calibration_files_are_refused(content, needle, tmp_path, capsys):
    import json

    from imucal.io.calibration_file import read_calibration

    p = tmp_path / "cal.json"
    if content is None:
        p.mkdir()
    else:
        p.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(ImucalError, match=needle):
        read_calibration(p)
    assert read_calibration(_write_json(tmp_path / "ok.json", _cal())).gravity == 9.81


def _write_json(p: Path, obj) -> Path:
    import json

    p.write_text(json.dumps(obj))
    return p


@pytest.mark.parametrize("args,needle", [
    (("simulate", "static", "-o", "{D}/z.mcap", "--duration", "1e12"), "604800 s (7 days)"),
    (("simulate", "static", "-o", "{D}/z.mcap", "--duration", "nan"), "--duration nan: give a finite number"),
    (("simulate", "static", "-o", "{D}/z.mcap", "--rate", "0"), "between 3.906 (1 kHz / 256) and 1000 Hz"),
    (("simulate", "multi-position", "-o", "{D}/z.mcap", "--poses", "0"), "at least 1"),
    (("simulate", "static", "-o", "{D}/z.mcap", "--gaps", "-1"), "cannot be negative"),
    (("sweep", "{S}", "--gains", "0:1:1e-9"), "at most 1000 are swept"),
    (("sweep", "{S}", "--gains", ""), "the range is empty"),
    (("fuse", "{S}", "--method", "smoother", "--tau", "0"), "--tau"),
    (("drift", "{S}", "--clip", "nan"), "--clip"),
    (("calibrate", "{S}", "--window", "0"), "--window"),
    (("calibrate", "{S}", "--min-poses", "-1"), "--min-poses"),
    (("calibrate", "{S}", "--samples-per-pose", "-1"), "--samples-per-pose"),
    (("fuse", "{ONE}"), "at least 2 are needed"),
    (("calibrate", "{ONE}"), "at least 2 are needed"),
    (("report", "{ONE}", "-o", "{D}/r.html"), "at least 2 are needed"),
    (("fuse", "{HUGE}"), "beyond anything an MPU-6050 measures"),
    (("info", "{HUGE}"), "beyond anything an MPU-6050 measures"),
    (("fuse", "{CSV}", "--accel-unit", "g"), "not about 1 g"),
])
def test_absurd_inputs_are_refused_with_the_bound(args, needle, small, tmp_path, capsys):
    one = tmp_path / "one.csv"
    one.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n")
    huge = tmp_path / "huge.csv"
    huge.write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(f"{i / 100},1e300,0,0,0,0,0\n"
                                                     for i in range(300)))
    csv = tmp_path / "s.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(f"{i / 100},0.1,0,9.8,0,0,0\n"
                                                   for i in range(300)))
    argv = [a.format(D=tmp_path, S=small, ONE=one, HUGE=huge, CSV=csv) for a in args]
    code, _, err = cli(capsys, *argv)
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "z.mcap").exists() and not (tmp_path / "r.html").exists()


# ----------------------------------------------------------------------------- 5: text serial
def _text_capture(lines: list[str]):
    from fakes import TextPort

    from imucal.device.sources import SerialTextSource

    src = SerialTextSource(TextPort("".join(lines).encode("latin-1")), 115200, 2, 250, 100.0)
    chunks = []
    while src.ser.in_waiting:
        ch = src.read(0.0)
        if ch is not None and len(ch.raw):
            chunks.append(ch)
    tail = src.flush()
    if tail is not None:
        chunks.append(tail)
    raw = np.concatenate([c.raw for c in chunks])
    counter = np.concatenate([c.counter for c in chunks]).astype(np.int64)
    return raw, counter, src


def _sent(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    raw = rng.integers(-300, 300, (n, 7))
    raw[:, 2] += 16384
    raw[:, 3] = 2000
    return raw


def _line(r, seq: int | None = None) -> str:
    vals = [*r[0:3], *r[4:7], r[3]]
    return ("" if seq is None else f"{seq}\t") + "\t".join(str(int(v)) for v in vals) + "\r\n"


def test_text_capture_refuses_what_it_cannot_trust():
    sent = _sent(3000)
    rng = np.random.default_rng(5)
    lines = [_line(r) for r in sent]
    corrupt = rng.choice(len(lines), 300, replace=False)
    for i in corrupt:  # a digit or a separator garbled on the wire
        b = bytearray(lines[i].encode())
        j = int(rng.integers(0, len(b) - 2))
        b[j] = int(rng.choice(list(b"0123456789\t -x")))
        lines[i] = b.decode("latin-1")
    for i in rng.choice(len(lines), 20, replace=False):  # a line with a field missing
        lines[i] = "\t".join(lines[i].split("\t")[:6]) + "\r\n"
    raw, counter, src = _text_capture(lines)
    dropped = int(counter[-1] - counter[0] + 1 - len(counter))
    assert dropped == src.bad_lines > 100  # every refused line is counted as a loss
    # what is kept is the line sent under that number, or differs from it by less than a
    # plausible step: a garbled low digit cannot be told from a real value without a CRC
    error = np.abs(raw.astype(np.int64) - sent[counter]).max(axis=1)
    assert np.count_nonzero(error >= src.SPIKE_COUNTS) <= 2, np.sort(error)[-5:]
    assert np.count_nonzero(error) < len(corrupt) // 2


def test_text_capture_uses_a_sequence_column_and_survives_mixed_layouts():
    sent = _sent(500)
    lines = [_line(r, seq=1000 + i) for i, r in enumerate(sent)]
    del lines[100:110]  # ten lines lost on the wire
    raw, counter, src = _text_capture(lines)
    assert src.sequence and len(raw) == 490
    assert np.array_equal(counter, np.r_[1000:1100, 1110:1500])
    assert np.array_equal(raw, sent[counter - 1000])
    mixed = [_line(r) for r in sent[:200]]
    mixed[50:60] = ["\t".join(x.split("\t")[:6]) + "\r\n" for x in mixed[50:60]]  # 6 fields
    raw, counter, src = _text_capture(mixed)  # used to die: "inhomogeneous" array
    assert len(raw) == 190 and src.bad_lines == 10


@pytest.mark.parametrize("args", [
    ("export", "sample_logs/static.mcap", "-o", "/dev/stdout"),
    ("info", "sample_logs/flight.mcap"),
    ("info", "sample_logs/flight.mcap", "--json"),
    ("drift", "sample_logs/static.mcap", "--json"),
], ids=["export-stdout", "info", "info-json", "drift-json"])
def test_a_closed_stdout_pipe_ends_quietly_with_the_sigpipe_status(args, tmp_path):
    """Leftover: `imucal export X -o /dev/stdout | head` ended with "imucal: error:
    /dev/stdout: Broken pipe" (exit 2), and Rich's tables and click ended such a run with exit
    code 1 of their own. A reader that closes the pipe now ends imucal quietly with 141
    (128 + SIGPIPE, what a shell reports for cat or seq cut off by `head`: docs/conventions.md
    §3): nothing on stderr, no traceback."""
    import subprocess
    import sys

    from conftest import ROOT

    env = {k: v for k, v in os.environ.items() if k != "IMUCAL_DEBUG"}
    args = tuple(str(ROOT / a) if a.startswith("sample_logs/") else a for a in args)
    proc = subprocess.Popen([sys.executable, "-m", "imucal", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before imucal writes a byte
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, err
    assert "Broken pipe" not in err and "Traceback" not in err and "error" not in err, err
