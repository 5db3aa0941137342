"""Checksums beyond the chunk CRCs (finding T15): every metadata record's own CRC-32, checked on
every read, and the data-end record's data_section_crc, checked by info and repair
(docs/session-format.md, "Checksums"). The mcap library is the peer for the data-section CRC."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, close_nested, run_here
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imucal.errors import ImucalError
from imucal.session import integrity
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter

SAMPLES = ROOT / "sample_logs"
CONFIG = SensorConfig(accel_range_g=8, gyro_range_dps=500, dlpf_cfg=3, smplrt_div=4,
                      rate_hz=200.0, source="serial", note="bench 2")
TRUTH = {"gravity": 9.80665, "gyro_bias": [0.01, -0.02, 0.03], "latitude_deg": 50.45}


def _write(path: Path, n: int = 3000, close: bool = True) -> np.ndarray:
    rng = np.random.default_rng(3)
    raw = rng.integers(-3000, 3000, (n, 7)).astype(np.int16)
    counter = np.arange(n, dtype=np.uint32)
    t = np.arange(n, dtype=np.uint64) * 5_000_000 + 1_700_000_000_000_000_000
    w = SessionWriter(path, CONFIG, truth_params=TRUTH, with_truth=True, chunk_samples=1000, layout="samples")
    for i in range(0, n, 500):  # as a capture or the simulator feeds it
        s = slice(i, i + 500)
        w.write_samples(raw[s], counter[s], counter[s].astype(np.uint64) * 5000, t[s])
        w.write_truth(counter[s], np.tile([1.0, 0, 0, 0], (len(raw[s]), 1)),
                      np.zeros((len(raw[s]), 3)), t[s])
    w.write_pose(Pose(0, 10, 400, "z up", [0.0, 0.0, 1.0]), int(t[10]))
    if close:
        w.close()
    else:
        w.flush()
        w.abort()
    return raw


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every top-level record of the data section and summary."""
    out, pos = [], len(mr.MAGIC)
    while pos + 9 <= len(data) - len(mr.MAGIC):
        op, length = mr._REC_HEAD.unpack_from(data, pos)
        if pos + 9 + length > len(data):
            break
        out.append((op, pos, pos + 9 + length))
        pos += 9 + length
    return out


def _data_end(data: bytes) -> tuple[int, int]:
    (at,) = [a for op, a, _ in _records(data) if op == mr.OP_DATA_END]
    return at, mr._U32.unpack_from(data, at + 9)[0]


class _Written(tuple):
    def __repr__(self) -> str:  # hypothesis prints it with every failure: not the bytes
        return f"<session {self[0]}>"


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, bytes, np.ndarray]:
    p = tmp_path_factory.mktemp("integrity") / "s.mcap"
    raw = _write(p)
    return _Written((p, p.read_bytes(), raw))


# ----------------------------------------------------------------------- what the writer writes
def test_the_data_section_crc_is_the_crc_of_every_byte_before_the_data_end(written):
    p, data, _ = written
    at, crc = _data_end(data)
    assert crc != 0 and crc == zlib.crc32(data[:at])
    from mcap.stream_reader import StreamReader

    n = sum(1 for _ in StreamReader(open(p, "rb"), validate_crcs=True).records)  # the peer
    assert n > 10


def test_every_metadata_record_carries_its_own_checksum_and_reads_without_it(written):
    p, data, _ = written
    from mcap.reader import make_reader

    with open(p, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert set(meta) == {ss.CONFIG_METADATA, ss.TRUTH_METADATA, ss.COUNTER_METADATA}
    for name, values in meta.items():
        assert list(values)[-1] == integrity.METADATA_CRC_KEY
        plain = {k: v for k, v in values.items() if k != integrity.METADATA_CRC_KEY}
        assert int(values[integrity.METADATA_CRC_KEY]) == zlib.crc32(
            mr.pstr(name) + mr.string_map(plain))
    s = read_session(p)
    assert not s.truncated and s.config == CONFIG and s.truth_params == TRUTH
    assert all(integrity.METADATA_CRC_KEY not in v for v in s.metadata.values())


@pytest.mark.parametrize("name", ["flight.mcap", "static.mcap", "six_position.mcap",
                                  "multi_position.mcap"])
def test_sessions_written_before_the_checksums_read_as_the_sample_logs_do(name, old_sample_log):
    """The sample logs carry the checksums; the same sessions as older imucal wrote them (no
    checksums, data-end CRC 0, no imucal.counter record) read complete, with the same samples,
    truth and metadata."""
    new, old = (SAMPLES / name).read_bytes(), old_sample_log(name).read_bytes()
    assert _data_end(new)[1] == zlib.crc32(new[: _data_end(new)[0]])
    assert _data_end(old)[1] == 0 and integrity.METADATA_CRC_KEY.encode() not in old
    a = read_session(SAMPLES / name, check_blocks=True)
    b = read_session(old_sample_log(name), check_blocks=True)
    assert not a.truncated and not b.truncated and a.samples > 1000
    assert np.array_equal(a.raw, b.raw) and np.array_equal(a.counter, b.counter)
    # the truth is floating point made now by this numpy: equal to 1e-12 (conftest.close_nested)
    assert np.allclose(a.truth.q, b.truth.q, rtol=0, atol=1e-12)
    assert a.config == b.config and close_nested(a.truth_params, b.truth_params)
    # older imucal wrote no imucal.counter record (the first sample's counter) either
    assert a.metadata.pop(ss.COUNTER_METADATA) == {"first": str(int(a.counter[0]))}
    truth_key = ss.TRUTH_METADATA
    assert {k: v for k, v in a.metadata.items() if k != truth_key} == {
        k: v for k, v in b.metadata.items() if k != truth_key}
    assert close_nested([vars(p) for p in a.poses], [vars(p) for p in b.poses])


# ----------------------------------------------------------------------- finding T15
def _overwrite(data: bytes, key: bytes, new: bytes) -> bytes:
    b = bytearray(data)
    at = b.index(key + len(new).to_bytes(4, "little")) + len(key) + 4
    b[at : at + len(new)] = new
    return bytes(b)


def test_t15_a_gyro_range_overwritten_by_another_is_refused_in_one_line_and_repaired(
        tmp_path, written):
    p, data, raw = written
    bad = tmp_path / "meta_gyro250.mcap"
    bad.write_bytes(_overwrite(data, b"gyro_range_dps", b"250"))  # "500" → "250"
    for cmd in (("fuse", bad, "--json"), ("info", bad), ("export", bad, "-o", tmp_path / "x.csv")):
        proc = run_here(*cmd, check=False)
        assert proc.returncode == 2 and proc.stdout == "", (cmd, proc.stdout)
        err = proc.stderr.strip()
        assert err.count("\n") == 0 and "imucal.config" in err and "fails its checksum" in err
        assert "imucal repair" in err, err
    assert not (tmp_path / "x.csv").exists()
    fixed = tmp_path / "fixed.mcap"
    proc = run_here("repair", bad, "-o", fixed)
    assert "gyro_range_dps '250' → '500'" in proc.stdout, proc.stdout
    s = read_session(fixed, warn=False)
    assert s.config == CONFIG and np.array_equal(s.raw, raw) and s.truth_params == TRUTH
    assert "restored" in s.metadata[ss.REPAIR_METADATA]["problem"]
    info = run_here("info", fixed, "--json")
    assert '"truncated": false' in info.stdout


def test_both_ranges_overwritten_are_restored_too(tmp_path, written):
    _, data, _ = written
    bad = tmp_path / "both.mcap"
    bad.write_bytes(_overwrite(_overwrite(data, b"gyro_range_dps", b"250"), b"accel_range_g",
                               b"2"))
    with pytest.raises(ImucalError, match="fails its checksum"):
        read_session(bad)
    s = read_session(bad, restore_metadata=True, warn=False)
    assert s.config == CONFIG and s.truncated and "accel_range_g '2' → '8'" in s.truncation


def test_damage_the_checksum_cannot_explain_is_refused_by_repair_too(tmp_path, written):
    _, data, _ = written
    bad = tmp_path / "note.mcap"
    bad.write_bytes(_overwrite(_overwrite(data, b"note", b"bench 3"), b"gyro_range_dps",
                               b"250"))  # two changes: no single one restores the record
    proc = run_here("repair", bad, "-o", tmp_path / "fixed.mcap", check=False)
    assert proc.returncode == 2 and "cannot be restored" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and not (tmp_path / "fixed.mcap").exists()


def test_a_damaged_truth_record_is_left_out_and_named_not_read(tmp_path, written):
    _, data, raw = written
    bad = tmp_path / "truth.mcap"
    bad.write_bytes(data.replace(b"50.45", b"51.45", 1))  # latitude_deg, a JSON value
    with pytest.warns(Warning, match="imucal.truth metadata record fails its checksum"):
        s = read_session(bad)
    assert s.truth_params is None and s.truncated and np.array_equal(s.raw, raw)
    s = read_session(bad, restore_metadata=True, warn=False)  # one flipped bit: restored
    assert s.truth_params == TRUTH


def test_a_damaged_checksum_key_is_not_a_record_without_one(tmp_path, written):
    _, data, _ = written
    bad = tmp_path / "key.mcap"
    bad.write_bytes(data.replace(b"metadata_crc32", b"metadata_crc33", 1))  # imucal.config's
    with pytest.raises(ImucalError, match="fails its checksum"):
        read_session(bad)
    assert read_session(bad, restore_metadata=True, warn=False).config == CONFIG


# ----------------------------------------------------------------------- never read silently
def _metadata_spans(data: bytes) -> list[tuple[int, int]]:
    return [(a, b) for op, a, b in _records(data) if op == mr.OP_METADATA]


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_damaged_metadata_is_never_read_as_data(written, tmp_path_factory, draw):
    """Bit flips and multi-byte overwrites anywhere in the metadata records (their headers too):
    the session is refused, or read with the configuration and truth as written, or read with
    the damaged record left out and the session marked damaged (which every command warns) —
    also when repair restores what the checksums allow."""
    p, data, raw = written
    spans = _metadata_spans(data)
    a, b = draw.draw(st.sampled_from(spans))
    bad = bytearray(data)
    if draw.draw(st.booleans()):
        for _ in range(draw.draw(st.integers(1, 3))):
            i = draw.draw(st.integers(a, b - 1))
            bad[i] ^= 1 << draw.draw(st.integers(0, 7))
    else:
        i = draw.draw(st.integers(a, b - 1))
        new = draw.draw(st.binary(min_size=1, max_size=8))
        if draw.draw(st.booleans()):  # digits and letters, as a value overwritten by another
            new = bytes(48 + c % 10 if c < 128 else 97 + c % 26 for c in new)
        bad[i : i + len(new)] = new[: len(bad) - i]
    if bytes(bad) == data:
        return
    path = tmp_path_factory.mktemp("damage") / "d.mcap"
    path.write_bytes(bytes(bad))
    for restore in (False, True):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = read_session(path, restore_metadata=restore, check_blocks=restore)
        except ImucalError:
            continue
        assert s.config == CONFIG, (restore, s.config)
        assert np.array_equal(s.raw, raw)
        if s.truth_params != TRUTH:
            assert s.truncated and s.truth_params is None, s.truth_params
        assert s.truncated or bytes(bad[a:b]) == data[a:b]


# ----------------------------------------------------------------------- the data section
def test_info_and_repair_name_a_damaged_message_index_which_the_mcap_library_refuses(
        tmp_path, written):
    _, data, raw = written
    from mcap.stream_reader import CRCValidationError, StreamReader

    (_, a, _b) = next(r for r in _records(data) if r[0] == mr.OP_MESSAGE_INDEX)
    bad_bytes = bytearray(data)
    bad_bytes[a + 9 + 6 + 3] ^= 0x10  # the first entry's log time: no other check covers it
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(bad_bytes))
    with pytest.raises(CRCValidationError):
        for _ in StreamReader(open(bad, "rb"), validate_crcs=True).records:
            pass
    s = read_session(bad)  # a load relies on the chunk CRCs: the samples are as written
    assert not s.truncated and np.array_equal(s.raw, raw)
    proc = run_here("info", bad)
    assert "data section fails its CRC" in proc.stderr and "imucal repair" in proc.stderr
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", bad, "-o", fixed)
    s = read_session(fixed, check_blocks=True)
    assert np.array_equal(s.raw, raw) and s.config == CONFIG
    for _ in StreamReader(open(fixed, "rb"), validate_crcs=True).records:
        pass


def test_a_killed_capture_still_loads_and_repairs_and_its_metadata_is_checked(tmp_path):
    p = tmp_path / "killed.mcap"
    raw = _write(p, close=False)
    data = p.read_bytes()
    cut = data[: len(data) * 6 // 10]  # the file ends inside a chunk, as a kill leaves it
    p.write_bytes(cut)
    with pytest.warns(Warning, match="cut short"):
        s = read_session(p)
    assert s.config == CONFIG and 0 < s.samples < len(raw)
    assert np.array_equal(s.raw, raw[: s.samples])
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", p, "-o", fixed)
    s2 = read_session(fixed, check_blocks=True)
    assert not s2.truncated and s2.samples == s.samples and s2.config == CONFIG
    at, crc = _data_end(fixed.read_bytes())
    assert crc == zlib.crc32(fixed.read_bytes()[:at])
    bad = tmp_path / "killed250.mcap"
    bad.write_bytes(_overwrite(cut, b"gyro_range_dps", b"250"))
    with pytest.raises(ImucalError, match="fails its checksum"):
        read_session(bad)
    run_here("repair", bad, "-o", tmp_path / "fixed2.mcap")
    assert read_session(tmp_path / "fixed2.mcap").config == CONFIG


def test_a_configuration_record_of_damaged_type_is_refused_or_read_by_its_checksum(
        tmp_path, old_sample_log):
    """The configuration record's type byte damaged: in an old session (no checksums) the
    ranges are unknown — refused, not read as ±2 g / ±250 deg/s; in a new one the record's own
    checksum says what it is, and it is read, the damage named."""
    for source in (old_sample_log("flight.mcap"), SAMPLES / "flight.mcap"):
        data = bytearray(source.read_bytes())
        (a, _b) = next((a, b) for op, a, b in _records(bytes(data)) if op == mr.OP_METADATA)
        for kind in (0x55, mr.OP_METADATA ^ 0x08):  # not a record type; a channel record's
            data[a] = kind
            bad = tmp_path / "lost.mcap"
            bad.write_bytes(bytes(data))
            if source == SAMPLES / "flight.mcap":
                with pytest.warns(Warning, match="imucal.config metadata record's type byte"):
                    s = read_session(bad)
                assert s.config.gyro_range_dps == 500 and s.config.accel_range_g == 8
            else:
                with pytest.raises(ImucalError, match=r"imucal.config\) is missing"):
                    read_session(bad)


# ----------------------------------------------------------------------- streams
def _imucal(*args: str, stdout) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "imucal", *args], stdout=stdout,
                          stderr=subprocess.PIPE, env=env, timeout=300, cwd=ROOT / "tests")


def _simulate(*args: str, stdout) -> subprocess.CompletedProcess:
    return _imucal("simulate", "static", "--duration", "3", *args, stdout=stdout)


def test_simulate_into_a_pipe_writes_the_same_session_as_into_a_file(tmp_path):
    path = tmp_path / "a.mcap"
    assert _simulate("-o", str(path), stdout=subprocess.PIPE).returncode == 0
    piped = _simulate("-o", "/dev/stdout", stdout=subprocess.PIPE)
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout == path.read_bytes()  # nothing else on stdout: "wrote" is on stderr
    assert b"wrote /dev/stdout" in piped.stderr
    copy = tmp_path / "b.mcap"
    copy.write_bytes(piped.stdout)
    s = read_session(copy, check_blocks=True)
    assert not s.truncated and s.samples == 299


def test_simulate_to_a_terminal_is_refused_in_one_line(tmp_path):
    import pty

    main, tty = pty.openpty()
    try:
        proc = _simulate("-o", "/dev/stdout", stdout=tty)
    finally:
        os.close(tty)
        os.close(main)
    err = proc.stderr.decode().strip()
    assert proc.returncode == 2 and err.count("\n") == 0 and "is a terminal" in err, err


def test_export_into_a_pipe_carries_the_csv_alone(tmp_path):
    """The "wrote" line went to stdout after the CSV's last row."""
    path = tmp_path / "a.csv"
    assert _imucal("export", str(SAMPLES / "flight.mcap"), "-o", str(path),
                   stdout=subprocess.PIPE).returncode == 0
    piped = _imucal("export", str(SAMPLES / "flight.mcap"), "-o", "/dev/stdout",
                    stdout=subprocess.PIPE)
    assert piped.returncode == 0 and piped.stdout == path.read_bytes()
    assert b"wrote /dev/stdout (5999 samples)" in piped.stderr


@pytest.mark.skipif(not (SHARED_DATA / "flight_logs" / "sample_log_small.ulg").exists(),
                    reason="shared flight logs not present")
def test_import_into_a_pipe_is_a_session_and_json_beside_it_is_refused(tmp_path):
    log = str(SHARED_DATA / "flight_logs" / "sample_log_small.ulg")
    piped = _imucal("import", log, "-o", "/dev/stdout", stdout=subprocess.PIPE)
    assert piped.returncode == 0 and b"wrote /dev/stdout" in piped.stderr, piped.stderr
    copy = tmp_path / "imported.mcap"
    copy.write_bytes(piped.stdout)
    s = read_session(copy, check_blocks=True)
    assert not s.truncated and s.samples > 1000 and "imucal.import" in s.metadata
    both = _imucal("import", log, "-o", "/dev/stdout", "--json", stdout=subprocess.PIPE)
    err = both.stderr.decode().strip()
    assert both.returncode == 2 and both.stdout == b"" and err.count("\n") == 0, err
    assert "--json" in err


@pytest.mark.parametrize("args", [
    ("fuse", "flight.mcap", "-o"), ("calibrate", "six_position.mcap", "-o"),
    ("drift", "static.mcap", "--kalibr"), ("tempcal", "static.mcap", "-o")])
@pytest.mark.parametrize("into", ["pipe", "file", "named"])
def test_an_output_on_stdout_beside_json_is_refused(tmp_path, args, into):
    """tester10's T10-9: `fuse -o /dev/stdout --json | …` gave the attitude CSV then the JSON
    object on one stream (calibrate: two JSON documents; drift: Kalibr YAML then JSON), and with
    stdout a file the JSON was lost, exit 0. The file named both as the output and as stdout's
    redirection (`-o mix.out --json > mix.out`) is the same stream."""
    command, session, option = args
    mix = tmp_path / "mix.out"
    with open(mix, "wb") as f:
        out = ("/dev/stdout" if into != "named" else str(mix))
        proc = _imucal(command, str(SAMPLES / session), option, out, "--json",
                       stdout=subprocess.PIPE if into == "pipe" else f)
    err = proc.stderr.decode().strip()
    assert proc.returncode == 2 and err.count("\n") == 0, err
    assert f"{option} {out} and --json would both write to the standard output" in err, err
    assert proc.stdout in (None, b"") and mix.read_bytes() == b""


# ----------------------------------------------------------------------- restoring
def _bodies(data: bytes) -> dict[str, bytes]:
    out = {}
    for a, b in _metadata_spans(data):
        name, _ = mr.parse_metadata(data[a + 9 : b])
        out[name] = data[a + 9 : b]
    return out


def test_restore_finds_what_trying_every_bit_finds(written):
    """integrity.restore looks a flipped string bit up by the CRC's linearity; the reference
    parses and checks every one of the record's bits: the same answer, also for flips in the
    lengths, the checksum's key and digits (and, at bit 7, text that is no longer UTF-8)."""
    _, data, _ = written
    bodies = _bodies(data)
    rng = np.random.default_rng(5)
    cases = [(ss.CONFIG_METADATA, int(i), int(b)) for i, b in
             zip(rng.integers(0, len(bodies[ss.CONFIG_METADATA]), 24), rng.integers(0, 8, 24),
                 strict=True)]
    cases += [(ss.CONFIG_METADATA, 0, 2), (ss.CONFIG_METADATA, 30, 7),
              (ss.TRUTH_METADATA, 60, 7), (ss.TRUTH_METADATA, len(bodies[ss.TRUTH_METADATA]) - 3, 0)]
    for name, i, bit in cases:
        body = bytearray(bodies[name])
        body[i] ^= 1 << bit
        fast, ref = integrity.restore(bytes(body)), integrity.restore_reference(bytes(body))
        assert fast is not None and ref is not None and fast[:2] == ref[:2], (name, i, bit)
        assert fast[0] == name and fast[1] == read_session(written[0]).metadata[name]


def test_a_flip_that_breaks_the_text_is_refused_and_restored_by_repair(tmp_path, written):
    p, data, raw = written
    b = bytearray(data)
    b[b.index(b"bench 2")] ^= 0x80  # "b" → 0xe2: no longer UTF-8
    bad = tmp_path / "utf8.mcap"
    bad.write_bytes(bytes(b))
    proc = run_here("info", bad, check=False)
    err = proc.stderr.strip()
    assert proc.returncode == 2 and err.count("\n") == 0 and "imucal.config) is missing" in err
    assert "imucal repair" in err, err
    s = read_session(bad, restore_metadata=True, warn=False)
    assert s.config == CONFIG and np.array_equal(s.raw, raw) and "restored" in s.truncation


def test_a_capture_closed_cleanly_carries_the_data_section_crc(tmp_path):
    out = tmp_path / "cap.mcap"
    run_here("capture", "--source", "sim", "--duration", "2", "--speed", "20", "-o", out)
    data = out.read_bytes()
    at, crc = _data_end(data)
    assert crc != 0 and crc == zlib.crc32(data[:at])
    s = read_session(out, check_blocks=True)
    assert not s.truncated and s.samples == 200
    assert [m for m in _bodies(data)] == [ss.CONFIG_METADATA, ss.COUNTER_METADATA]


@pytest.mark.parametrize("closed", [False, True])
def test_a_zero_crc_in_an_imucal_chunk_is_damage_not_no_crc(tmp_path, closed):
    """tester10's T10-3: MCAP lets a writer put 0 for "no CRC computed", but imucal's writer
    always computes it, so in a session imucal wrote a chunk whose CRC field reads 0 is damaged.
    Its CRC field zeroed and a bit flipped in its samples: the damaged value came back as a
    sample, in a file cut short (no footer, so no data-section CRC) with only the not-closed
    warning, and in a closed file (the summary's fast path; the data-section CRC is checked by
    info and repair only) with no warning at all."""
    path = tmp_path / "nc.mcap"
    run_here("simulate", "static", "-o", path, "--duration", "30", "--seed", "2",
             "--compression", "none")
    data = bytearray(path.read_bytes())
    recs = _records(bytes(data))
    chunks = [(a, b) for op, a, b in recs if op == mr.OP_CHUNK]
    a, b = chunks[3]  # samples (chunks[4] holds ground truth); 10,440 bytes each
    assert b - a == chunks[5][1] - chunks[5][0] == 10440
    data[a + 9 + 24 : a + 9 + 28] = bytes(4)  # start, end, size (u64 each), then the CRC
    data[b - 100] ^= 0x10  # inside the chunk's last message: a sample's value
    cut = len(data) if closed else next(e for op, s, e in recs if s >= chunks[5][1])
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(bytes(data[:cut]))
    good = tmp_path / "good.mcap"
    good.write_bytes(path.read_bytes()[:cut])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(bad)
    words = " ".join(str(w.message) for w in caught)
    assert "CRC" in words, words
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # not closed, when cut
        ref = read_session(good)
    keep = np.isin(ref.counter, s.counter)
    assert s.samples < ref.samples
    np.testing.assert_array_equal(s.raw, ref.raw[keep])
