"""A flight log cut short before its first IMU sample says so (session 4, T12: it said "log the
IMU topics and record again", advice for a logger configured without them), and a ROS 2 bag
with a damaged SQLite file names the fix that gets its readable rows back (T16)."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess

import pytest
from conftest import ROOT, assert_one_line_error, run_here

FLIGHT = ROOT.parent / "shared" / "data" / "flight_logs"
needs_data = pytest.mark.skipif(not FLIGHT.is_dir(), reason="shared flight logs not present")


@needs_data
@pytest.mark.parametrize(("name", "size", "first", "inside_definitions"), [
    ("sample_log_small.ulg", 18_432, "sensor_combined", True),
    ("sample_log_small.ulg", 40_000, "sensor_combined", True),
    ("sample_log_small.ulg", 62_000, "sensor_combined", False),
    ("test.BIN", 1310, "IMU", True),
])
def test_a_log_cut_before_its_first_imu_sample(tmp_path, name, size, first, inside_definitions):
    cut = tmp_path / f"cut{size}{(FLIGHT / name).suffix}"
    cut.write_bytes((FLIGHT / name).read_bytes()[:size])
    proc = run_here("info", cut, check=False)
    assert proc.returncode == 2, proc
    if inside_definitions:  # session 6 T6-15
        assert f"{cut.name}: the file is cut short at byte {size} inside its format " \
            "definitions (before any data; it defines the format of " in proc.stderr
        assert first in proc.stderr and "copy the whole log again" in proc.stderr
    else:
        assert f"{cut.name}: the file is cut short at byte {size}, before " in proc.stderr
        assert f"first {first} " in proc.stderr and "no IMU data to read" in proc.stderr
    assert "record again" not in proc.stderr, proc.stderr


@needs_data
def test_whole_logs_still_read():
    for name in ("test.BIN", "sample_log_small.ulg"):
        assert run_here("info", FLIGHT / name).returncode == 0


def test_a_damaged_ros2_bag_names_the_fix(tmp_path):
    """A bag written with rosbags from the shipped flight, its .db3 cut to half: refused in one
    line naming SQLite's own recovery, which gives the readable half back."""
    pytest.importorskip("rosbags")
    if shutil.which("sqlite3") is None:
        pytest.skip("the sqlite3 command is not installed")
    import numpy as np
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    imu_t = store.types["sensor_msgs/msg/Imu"]
    header_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    q_t, v_t = store.types["geometry_msgs/msg/Quaternion"], store.types["geometry_msgs/msg/Vector3"]
    bag = tmp_path / "bag"
    cov = np.zeros(9)
    with Writer(bag, version=8) as w:
        con = w.add_connection("/imu", imu_t.__msgtype__, typestore=store)
        for k in range(3000):
            ns = 1_000_000_000 + k * 5_000_000
            msg = imu_t(header_t(time_t(ns // 10**9, ns % 10**9), "imu"), q_t(0, 0, 0, 1), cov,
                        v_t(0.01, 0.0, 0.0), cov, v_t(0.0, 0.0, 9.81), cov)
            w.write(con, ns, store.serialize_cdr(msg, imu_t.__msgtype__))
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[:db.stat().st_size // 2])
    proc = run_here("info", bag, check=False)
    assert proc.returncode == 2 and "database disk image is malformed" in proc.stderr, proc.stderr
    assert f"`sqlite3 {db.name} .dump | sed" in proc.stderr, proc.stderr
    # the fix, as named, gives a readable bag back
    fixed = tmp_path / "fixed"
    fixed.mkdir()
    shutil.copy(bag / "metadata.yaml", fixed)
    named = proc.stderr.split("`")[1].replace(f"{db.stem}.recovered.db3",
                                              str(fixed / db.name))
    subprocess.run(named, shell=True, cwd=bag, capture_output=True, check=False)  # as the user
    con = sqlite3.connect(fixed / db.name)
    n = con.execute("select count(*) from messages").fetchone()[0]
    con.close()
    assert 500 < n < 3000, n
    assert run_here("info", fixed, check=False).returncode == 0


PARM_START, PARM_BYTES, PARM_END = 11_570, 31, 15_383
"""test.BIN's parameter block: after its 130 FMT records (11,570 bytes), 123 PARM records of
31 bytes, then its first data (the IMU record at 15,561 after two more FMT records)."""


@needs_data
@pytest.mark.parametrize("size", [11_880, PARM_START + PARM_BYTES, 13_000, 14_019, PARM_END,
                                  15_561, 11_885])
def test_a_dataflash_log_cut_inside_its_parameter_block(tmp_path, size):
    """Session 8 T8-5: a copy that stops in the PARM block (at a record's end, or inside one)
    was told to log the IMU topics; it is a copy cut short, and the message counts the whole
    parameters it holds."""
    data = (FLIGHT / "test.BIN").read_bytes()
    assert data[PARM_END + 2] == 0x80 and data[PARM_END - PARM_BYTES + 2] != 0x80
    cut = tmp_path / f"cut{size}.BIN"
    cut.write_bytes(data[:size])
    proc = run_here("info", cut, check=False)
    parms = (min(size, PARM_END) - PARM_START) // PARM_BYTES
    held = f"{parms} PARM record{'s' * (parms > 1)}"
    assert_one_line_error(proc, f"{cut.name}: the file is cut short at byte {size} inside its "
                          f"start-up block (its format definitions and {held}, "
                          "before any data record; its FMT records declare IMU, IMU2",
                          "copy the whole log from the vehicle again")
    assert "log the IMU topics" not in proc.stderr and "record again" not in proc.stderr


def test_a_whole_dataflash_log_without_imu_records_is_told_to_log_them(tmp_path):
    """The advice kept where it is right: parameters and data, but no IMU logged."""
    from test_logs import _df_file

    log = tmp_path / "noimu.bin"
    _df_file(log, {"PARM": (0x81, "QNf", "TimeUS,Name,Value"),
                   "ATT": (0x82, "QfffHH", "TimeUS,Roll,Pitch,Yaw,ErrRP,ErrYaw")},
             [("PARM", [0, b"LOG_BITMASK", 0.0])] * 5
             + [("ATT", [1000 * k, 0.0, 0.0, 0.0, 0, 0]) for k in range(20)])
    proc = run_here("info", log, check=False)
    assert_one_line_error(proc, "no IMU data with both accelerometer and gyro (it holds: ATT, "
                          "FMT, PARM)", "log the IMU topics and record again")
