"""A ROS 2 MCAP bag cut short (a `ros2 bag record` killed by a crash or power loss: no summary,
its last chunk incomplete) is read as the bag it is, its complete Imu messages up to the cut,
with a warning (session 11, T11-1). It was taken for an imucal session and refused as "cut short
at byte 43, before any samples: nothing to recover (the recording stopped while its header was
written)" — by info, import and repair alike — with thousands of messages in it. A bag folder
the recorder left without its metadata.yaml reads through its one bag file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here
from test_logs import _write_bag

N = 6000  # ≈ 2.2 MB of Imu messages: two whole 1 MiB chunks and the start of a third
T0_NS = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    rng = np.random.default_rng(5)
    t = T0_NS + np.arange(N) * 5_000_000  # 200 Hz
    acc = rng.normal(0, 0.05, (N, 3)) + [0, 0, 9.81]
    gyr = rng.normal(0, 0.01, (N, 3))
    out = tmp_path_factory.mktemp("bag") / "rec"
    _write_bag(out, {"/imu/data": (t, acc, gyr)}, "mcap")
    return out / "rec.mcap"


def _chunk_ends(path: Path) -> list[int]:
    """Where each of the file's top-level chunk records ends."""
    import struct

    b = path.read_bytes()
    pos, ends = 8, []
    while pos + 9 <= len(b):
        op, length = struct.unpack_from("<BQ", b, pos)
        pos += 9 + length
        if op == 0x06:
            ends.append(pos)
    return ends


@pytest.mark.parametrize("where", ["after a chunk", "inside the first chunk"])
def test_a_cut_mcap_bag_reads_its_complete_messages(tmp_path, whole, where):
    from imucal.io.load import input_kind, load_imu

    ends = _chunk_ends(whole)
    assert len(ends) >= 2
    cut_at = ends[0] + 5000 if where == "after a chunk" else ends[0] // 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[:cut_at])
    assert input_kind(cut) == "rosbag"
    full, d = load_imu(whole), load_imu(cut)
    assert 0 < d.n < N
    # the first messages of the whole bag, bit for bit
    assert np.array_equal(d.accel, full.accel[:d.n]) and np.array_equal(d.gyro, full.gyro[:d.n])
    assert np.array_equal(d.t, full.t[:d.n])
    if where == "after a chunk":  # the first chunk whole, and the start of the second read too
        assert d.n > N // 3
    proc = run_here("info", cut)
    assert proc.returncode == 0 and "ros2 bag:/imu/data[0]" in proc.stdout
    assert f"cut.mcap: the bag's MCAP file has no summary at its end (the recording did not " \
        f"end cleanly: cut short at byte {cut_at:,}): read the {d.n:,} complete Imu messages " \
        "before the cut" in proc.stderr
    imported = run_here("import", cut, "-o", tmp_path / "s.mcap")
    assert f"{d.n:,} samples of ros2 bag:/imu/data[0]" in imported.stdout
    # repair is for imucal sessions: a bag, cut or not, is named as one (was: "nothing to
    # recover (the recording stopped while its header was written)")
    rep = run_here("repair", cut, "-o", tmp_path / "r.mcap", check=False)
    assert_one_line_error(rep, "cut.mcap is a ROS bag: flight logs need no repair",
                          "imucal import")


def test_a_bag_cut_before_any_message_says_so(tmp_path, whole):
    cut = tmp_path / "head.mcap"
    cut.write_bytes(whole.read_bytes()[:400])  # the header and the first chunk's start
    proc = run_here("info", cut, check=False)
    assert_one_line_error(proc, "head.mcap: the ROS 2 MCAP bag is cut short at byte 400",
                          "no complete sensor_msgs/msg/Imu message before it")


def test_a_bag_folder_without_its_metadata_reads_its_bag_file(tmp_path, whole):
    folder = tmp_path / "killed"
    folder.mkdir()
    shutil.copyfile(whole, folder / "killed_0.mcap")  # rosbag2 writes metadata.yaml on close
    proc = run_here("info", folder, "--json")
    assert proc.returncode == 0 and '"samples": 6000' in proc.stdout
    assert "killed has no metadata.yaml (the recorder did not close the bag): read its bag " \
        "file killed_0.mcap" in proc.stdout


def test_a_cut_imucal_session_is_still_a_session(tmp_path, flight_session):
    """The channels a cut file declares before its first message tell an imucal session (its
    /imu/raw_block, and /imu/data with --ros-imu) from a bag."""
    from imucal.io.load import input_kind

    ros = tmp_path / "ros.mcap"
    run_here("repair", flight_session, "-o", ros, "--ros-imu")
    for src in (flight_session, ros):
        cut = tmp_path / f"cut_{src.name}"
        cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
        assert input_kind(cut) == "session"


# ------------------------------------------------------------------ damaged bags (T11-11)
def _rewrite(src: Path, out: Path, compression: str) -> list[int]:
    """The bag's messages rewritten by the mcap library's Writer (which computes chunk CRCs;
    256 KiB chunks, ``compression``); the offsets of its chunks."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f, open(out, "wb") as o:
        w = Writer(o, compression=CompressionType[compression], chunk_size=256 * 1024)
        w.start(profile="ros2", library="test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for s, c, m in make_reader(f).iter_messages():
            if s.id not in schemas:
                schemas[s.id] = w.register_schema(s.name, s.encoding, s.data)
            if c.id not in channels:
                channels[c.id] = w.register_channel(c.topic, c.message_encoding,
                                                    schemas[s.id], c.metadata)
            w.add_message(channels[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return _chunk_starts(out)


def _chunk_starts(path: Path) -> list[int]:
    import struct

    b = path.read_bytes()
    pos, starts = 8, []
    while pos + 9 <= len(b):
        op, length = struct.unpack_from("<BQ", b, pos)
        if op == 0x06:
            starts.append(pos)
        pos += 9 + length
    return starts


def _same_samples(got, whole) -> None:
    """Every sample returned is the whole bag's at the same log time, with the same values."""
    t_got = np.round(got.t * 1e9).astype(np.int64) + got.log_info["t0_log_ns"]
    t_all = np.round(whole.t * 1e9).astype(np.int64) + whole.log_info["t0_log_ns"]
    k = np.minimum(np.searchsorted(t_all, t_got), t_all.size - 1)
    same = (t_all[k] == t_got) & (whole.accel[k] == got.accel).all(1) & \
        (whole.gyro[k] == got.gyro).all(1)
    assert same.all(), np.flatnonzero(~same)[:3]


@pytest.mark.parametrize("compression", ["NONE", "LZ4", "ZSTD"])
@pytest.mark.parametrize("chunk", [0, 3])
def test_a_chunk_failing_its_crc_costs_its_own_messages(tmp_path, whole, compression, chunk):
    """One flipped bit in a chunk: was 'the bag cannot be read (ReaderError: Chunk checksum
    mismatch.)' (LZ4: 'LZ4F_decompress failed'), the whole bag refused; the first chunk holds
    the channel's declaration, which the summary has too."""
    from imucal.io.load import load_imu

    crc = tmp_path / "crc.mcap"
    starts = _rewrite(whole, crc, compression)
    b = bytearray(crc.read_bytes())
    b[starts[chunk] + 2000] ^= 4
    flipped = tmp_path / "flip.mcap"
    flipped.write_bytes(bytes(b))
    full, got = load_imu(whole), load_imu(flipped)
    assert 0.6 * N < got.n < N  # a 256 KiB chunk of the 2.2 MB: ≈ 1/8 of the messages
    _same_samples(got, full)
    said = [w for w in got.log_info["warnings"] if "failed its CRC or did not decompress" in w]
    assert said and f"(the first at byte {starts[chunk]:,})" in said[0], got.log_info["warnings"]


def test_a_zeroed_block_in_a_chunk_without_crc_is_read_past_and_said(tmp_path, whole):
    """rosbags writes no chunk CRC: 4 KiB of zeros in a chunk lost the rest of the chunk's
    messages as a logger gap, without a word, and returned the message they began in as
    accel (0, 0, 0) (T11-11 b); now the walk reads on after the damage, drops that message
    and says so."""
    from imucal.io.load import load_imu

    start = _chunk_starts(whole)[1]
    b = bytearray(whole.read_bytes())
    b[start + 100_000:start + 100_000 + 4096] = bytes(4096)
    zeroed = tmp_path / "zeroed.mcap"
    zeroed.write_bytes(bytes(b))
    full, got = load_imu(whole), load_imu(zeroed)
    _same_samples(got, full)
    assert N - got.n <= 4096 // 300 + 2, got.n  # the messages in the zeroed bytes, and one
    said = [w for w in got.log_info["warnings"] if "records that stop parsing" in w]
    assert said and f"in the chunk at byte {start:,}" in said[0], got.log_info["warnings"]
