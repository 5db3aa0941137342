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
