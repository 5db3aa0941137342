"""A file is read by its content, its suffix deciding only when the content names no format
(finding T9-5; docs/flight-logs.md, "how it is recognised"): a DataFlash log, a CSV or an MCAP
saved as ``.ulg`` / ``.bin`` / ``.mcap`` is read as what it is, with the same samples as the
correctly named file; a compressed file is refused in one line naming its format and the command
that unpacks it, not called a damaged log or a space-separated CSV."""

from __future__ import annotations

import bz2
import gzip
import json
import lzma
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, assert_one_line_error, run_here

FLIGHT = SHARED_DATA / "flight_logs"
STATIC = ROOT / "sample_logs" / "static.mcap"
needs_data = pytest.mark.skipif(not (FLIGHT / "test.BIN").exists(),
                                reason="shared flight logs not present")


@pytest.fixture(scope="module")
def csv(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("magic") / "static.csv"
    run_here("export", str(STATIC), "-o", str(out))
    return out


def _same(a, b) -> None:
    assert a.n == b.n > 0
    assert np.array_equal(a.t, b.t)
    assert np.array_equal(a.accel, b.accel) and np.array_equal(a.gyro, b.gyro)


def test_the_magics_are_the_readers_own():
    from imucal.io import file_magic
    from imucal.logs import dataflash, ulog
    from imucal.session import records

    assert file_magic.ULOG_MAGIC is ulog.MAGIC  # written once: the readers take it from there
    assert file_magic.MCAP_MAGIC is records.MAGIC
    assert file_magic.DATAFLASH_MAGIC == dataflash.HEAD + b"\x80"


def test_the_magics_module_stays_light():
    """Detecting a file by its content imports none of the readers it chooses between (the
    session store, the log readers): they import their magic from it, not it from them."""
    import subprocess
    import sys

    code = ("import sys; import imucal.io.file_magic; "
            "print(sorted(m for m in sys.modules if m.startswith('imucal')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout
    assert eval(out) == ["imucal", "imucal.errors", "imucal.io", "imucal.io.file_magic"]


@needs_data
@pytest.mark.parametrize(("src", "name", "kind"), [
    ("test.BIN", "bin_as.ulg", "dataflash"),   # was "cut short … copy the whole log again"
    ("sample_log_small.ulg", "ulg_as.bin", "ulog"),
    ("test.BIN", "bin_as.mcap", "dataflash"),
    ("sample_log_small.ulg", "ulg_as.bag", "ulog"),  # a bag's suffix: not routed to rosbags
    ("test.BIN", "bin_as.db3", "dataflash"),
])
def test_a_flight_log_under_another_suffix_reads_as_itself(tmp_path, src, name, kind):
    from imucal.io.load import input_kind, load_imu

    renamed = tmp_path / name
    shutil.copyfile(FLIGHT / src, renamed)
    assert input_kind(renamed) == kind
    _same(load_imu(renamed), load_imu(FLIGHT / src))
    proc = run_here("info", str(renamed))
    assert proc.returncode == 0 and "cut short at byte" not in proc.stderr


@pytest.mark.parametrize("name", ["csv_as.ulg", "csv_as.bin", "csv_as.mcap"])
def test_a_csv_under_a_log_suffix_reads_as_a_csv(tmp_path, csv, name):
    from imucal.io.load import input_kind, load_imu

    renamed = tmp_path / name
    shutil.copyfile(csv, renamed)
    assert input_kind(renamed) == "csv"  # was "ulog" / "dataflash" / "session" by the suffix
    _same(load_imu(renamed), load_imu(csv))
    proc = run_here("info", str(renamed), "--json")
    assert proc.returncode == 0 and '"samples": 17927' in proc.stdout


@pytest.mark.parametrize("name", ["mcap_as.ulg", "mcap_as.bin"])
def test_a_session_under_a_log_suffix_reads_as_a_session(tmp_path, name):
    from imucal.io.load import input_kind, load_imu

    renamed = tmp_path / name
    shutil.copyfile(STATIC, renamed)
    assert input_kind(renamed) == "session"
    _same(load_imu(renamed), load_imu(STATIC))


def test_a_damaged_ulog_header_is_still_read_by_its_suffix(tmp_path):
    """Content that names no format (a flipped magic byte) leaves the choice to the suffix, so
    the ULog reader names the damage."""
    if not (FLIGHT / "sample_log_small.ulg").exists():
        pytest.skip("shared flight logs not present")
    b = bytearray((FLIGHT / "sample_log_small.ulg").read_bytes())
    b[0] ^= 0xFF
    (tmp_path / "dmg.ulg").write_bytes(bytes(b))
    assert_one_line_error(run_here("info", str(tmp_path / "dmg.ulg"), check=False),
                          "dmg.ulg: not a readable ULog")


def _gzip(src: Path, out: Path) -> None:
    out.write_bytes(gzip.compress(src.read_bytes()))


def _zip(src: Path, out: Path) -> None:
    with zipfile.ZipFile(out, "w") as z:
        z.write(src, src.name)


def _xz(src: Path, out: Path) -> None:
    out.write_bytes(lzma.compress(src.read_bytes()))


def _bz2(src: Path, out: Path) -> None:
    out.write_bytes(bz2.compress(src.read_bytes()))


@pytest.mark.parametrize(("pack", "name", "fmt", "command"), [
    (_gzip, "st.mcap.gz", "gzip", "gunzip -k st.mcap.gz"),  # was "separated by spaces"
    (_zip, "st.zip", "zip", "unzip st.zip"),
    (_xz, "st.mcap.xz", "xz", "unxz -k st.mcap.xz"),
    (_bz2, "st.csv.bz2", "bzip2", "bunzip2 -k st.csv.bz2"),
    (_gzip, "st.ulg", "gzip", "gunzip -k st.ulg"),  # a packed file under a log's name
])
@pytest.mark.parametrize("command_name", ["info", "drift", "import"])
def test_a_compressed_file_is_refused_naming_the_unpacking(tmp_path, csv, pack, name, fmt,
                                                          command, command_name):
    packed = tmp_path / name
    pack(csv if "csv" in name else STATIC, packed)
    args = [command_name, str(packed)]
    if command_name == "import":
        args += ["-o", str(tmp_path / "out.mcap")]
    proc = run_here(*args, check=False)
    assert_one_line_error(proc, f"{packed}: the file is {fmt}-compressed",
                          f"unpack it first ({command})")
    assert proc.returncode == 2


def test_the_python_api_refuses_a_compressed_file(tmp_path):
    import imucal

    packed = tmp_path / "st.mcap.gz"
    _gzip(STATIC, packed)
    with pytest.raises(imucal.ImucalError, match=r"gzip-compressed.*gunzip -k st\.mcap\.gz"):
        imucal.load(packed)


def test_text_and_binary_are_told_apart():
    from imucal.io.file_magic import compression, is_text

    assert is_text(b"t,ax,ay,az,gx,gy,gz\r\n0.000000,0.1,\t0.2\n")
    assert is_text("t,ax [m/s²]\n".encode()) and is_text("t,ax [m/s\xb2]\n".encode("latin-1"))
    assert not is_text(b"") and not is_text(b"t,ax\x00,ay")
    assert not is_text(bz2.compress(b"t,ax,ay\n" * 100))  # printable magic, binary after
    assert compression(b"BZh91AY&SY") == ("bzip2", "bunzip2 -k {name}")
    assert compression(b"BZh is a word,1,2\n") is None


@pytest.mark.parametrize(("name", "needle"), [
    ("notes.ulg", "notes.ulg: a text file, not a PX4 ULog (it does not start with the ULog magic)"),
    ("notes.bin", "notes.bin: a text file, not an ArduPilot DataFlash log"),
    ("notes.mcap", "notes.mcap: not an MCAP file (bad magic)"),  # the session reader's word
])
def test_text_that_is_no_csv_under_a_log_suffix_is_named_text(tmp_path, name, needle):
    """Not "cut short inside its format definitions … copy the whole log again"."""
    f = tmp_path / name
    f.write_text("time,acc_x\n1,2\n")
    proc = run_here("info", str(f), check=False)
    assert_one_line_error(proc, needle)
    assert "copy the whole log again" not in proc.stderr and proc.returncode == 2


# ------------------------------------------------------------------ ROS bags by their content
_N_BAG = 300
_T0_NS = 1_700_000_000 * 10**9


def _bag_truth():
    rng = np.random.default_rng(11)
    t = _T0_NS + np.arange(_N_BAG) * 5_000_000  # 200 Hz
    return t, rng.normal(0, 0.1, (_N_BAG, 3)) + [0, 0, 9.81], rng.normal(0, 0.01, (_N_BAG, 3))


def _write_ros1(path: Path, t, acc, gyr) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ty = ts.types
    imu, vec = ty["sensor_msgs/msg/Imu"], ty["geometry_msgs/msg/Vector3"]
    with Writer(path) as w:
        con = w.add_connection("/imu", imu.__msgtype__, typestore=ts)
        for i, ti in enumerate(int(x) for x in t):
            stamp = ty["builtin_interfaces/msg/Time"](sec=ti // 10**9, nanosec=ti % 10**9)
            m = imu(header=ty["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="imu"),
                    orientation=ty["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                    orientation_covariance=np.r_[-1.0, np.zeros(8)],
                    angular_velocity=vec(x=gyr[i, 0], y=gyr[i, 1], z=gyr[i, 2]),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=vec(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                    linear_acceleration_covariance=np.zeros(9))
            w.write(con, ti, ts.serialize_ros1(m, imu.__msgtype__))


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    """A ROS 1 bag, a ROS 2 bag's lone .db3 (no metadata.yaml beside it) and a ROS 2 bag's
    .mcap, each of the same 300 samples (:func:`_bag_truth`), under their own names."""
    from test_logs import _write_bag

    out = tmp_path_factory.mktemp("bags")
    t, acc, gyr = _bag_truth()
    _write_ros1(out / "r1.bag", t, acc, gyr)
    for storage in ("sqlite3", "mcap"):
        _write_bag(out / storage, {"/imu/data": (t, acc, gyr)}, storage)
    lone = out / "lone"
    lone.mkdir()
    shutil.copyfile(out / "sqlite3" / "sqlite3.db3", lone / "b.db3")
    return {"ros1": out / "r1.bag", "sqlite": lone / "b.db3",
            "mcap": out / "mcap" / "mcap.mcap"}


@pytest.mark.parametrize(("src", "name"), [
    ("ros1", "r1.dat"),    # was read as a CSV: "the columns are separated by tabs"
    ("ros1", "r1.db3"),    # was "Expected metadata file '.' does not exist"
    ("sqlite", "b.dat"),   # was a CSV "separated by spaces"
    ("sqlite", "b.bag"),   # was opened as a ROS 1 bag
    ("sqlite", "b.db3"),   # a lone .db3, no metadata.yaml: was "Expected metadata file"
    ("mcap", "m.bag"),     # was opened as a ROS 1 bag ("UnicodeDecodeError")
    ("mcap", "m.dat"),     # was "Unrecognized storage format '.dat'"
])
def test_a_bag_under_another_name_reads_as_itself(tmp_path, bags, src, name):
    from imucal.io.load import input_kind, load_imu

    renamed = tmp_path / name
    shutil.copyfile(bags[src], renamed)
    assert input_kind(renamed) == "rosbag"
    d = load_imu(renamed)
    t, acc, gyr = _bag_truth()
    assert d.n == _N_BAG and d.rate_hz == pytest.approx(200)
    assert np.array_equal(d.accel, acc) and np.array_equal(d.gyro, gyr)
    assert np.allclose(d.t, (t - _T0_NS) * 1e-9, rtol=0, atol=1e-9)
    proc = run_here("info", str(renamed), "--json")
    assert proc.returncode == 0 and '"samples": 300' in proc.stdout


@pytest.mark.parametrize(("src", "name", "fmt"), [
    ("ros1", "r1.bag", "ros1 bag"),   # was "ros2 bag"
    ("ros1", "r1.dat", "ros1 bag"),   # by its content, not its name
    ("sqlite", "b.db3", "ros2 bag"),
    ("mcap", "m.mcap", "ros2 bag"),
])
def test_a_bag_is_reported_as_the_ros_version_it_is(tmp_path, bags, src, name, fmt):
    """`info` (its table and --json), a source's `<format>:` and an import name a ROS 1 bag
    "ros1 bag" (until session 11 every bag was "ros2 bag"); its samples still read as a bag's:
    ROS topic kept for --kalibr, stamps sorted."""
    from imucal.io.load import load_imu

    renamed = tmp_path / name
    shutil.copyfile(bags[src], renamed)
    obj = json.loads(run_here("info", str(renamed), "--json").stdout)
    assert obj["format"] == obj["log"]["format"] == fmt
    assert obj["source"] == f"{fmt}:/imu{'' if src == 'ros1' else '/data'}[0]"
    table = run_here("info", str(renamed)).stdout
    assert f"│ format           │ {fmt} " in table
    d = load_imu(renamed)
    assert d.ros_topic == ("/imu" if src == "ros1" else "/imu/data")
    imported = json.loads(run_here("import", str(renamed), "-o", tmp_path / "s.mcap",
                                   "--json").stdout)
    assert imported["source"] == obj["source"] and imported["metadata"]["format"] == fmt


def test_a_session_under_a_bag_suffix_reads_as_a_session(tmp_path):
    from imucal.io.load import input_kind, load_imu

    renamed = tmp_path / "st.bag"
    shutil.copyfile(STATIC, renamed)
    assert input_kind(renamed) == "session"
    _same(load_imu(renamed), load_imu(STATIC))


@pytest.mark.parametrize(("head", "name", "needles"), [
    (b"#ROSBAG V2.0\n\x00\x00\x00garbage", "cut.dat",
     ("cut.dat: not a readable ROS 1 bag", "`rosbag reindex` it")),
    (b"SQLite format 3\x00" + bytes(84) + b"garbage", "bad.bag",
     ("bad.bag: not a readable ROS 2 SQLite bag", "file is not a database",
      "sqlite3 bad.bag .dump")),
    (b"#ROSBAG V2.0\n\x00\x00\x00garbage", "cut.bag",
     ("cut.bag: not a readable ROS 1 bag", "`rosbag reindex` it")),
])
def test_an_unreadable_bag_is_refused_in_one_line_by_its_content(tmp_path, head, name, needles):
    """Named by what its first bytes say it is, whatever its suffix, and never by the link
    the reader opened it through."""
    f = tmp_path / name
    f.write_bytes(head)
    proc = run_here("info", str(f), check=False)
    assert_one_line_error(proc, *needles)
    assert "imucal-bag-" not in proc.stderr and proc.returncode == 2


def test_the_bag_magics(tmp_path):
    """The first bytes name the bag (a cut inside its magic leaves it to the suffix; text that
    only begins like one is text), and a bag is a recording no output replaces."""
    from imucal.io.file_magic import content_kind
    from imucal.io.output import recording_kind

    for i, (head, kind) in enumerate([(b"#ROSBAG V2.0\n\x00", "rosbag1"),
                                      (b"SQLite format 3\x00\x10", "sqlite"),
                                      (b"#ROSBAG V2.0 is not a header\n", "text"),
                                      (b"#ROS", None)]):
        f = tmp_path / f"{i}.csv"
        f.write_bytes(head)
        assert content_kind(f) == kind, head
        assert (recording_kind(f) is not None) == (kind in ("rosbag1", "sqlite")), head


MAT_HEADER = (b"MATLAB 5.0 MAT-file, Platform: posix, Created on: Fri May  7 12:45:38 2021"
              .ljust(116, b" ") + bytes(8) + b"\x00\x01IM" + bytes(64))


@pytest.mark.parametrize("name", ["b.mat", "b.csv"])
@pytest.mark.parametrize("command_name", ["info", "drift", "import"])
def test_a_matlab_file_is_refused_naming_what_to_give(tmp_path, monkeypatch, name, command_name):
    """Session 10 T10-6b: a MAT-file (BROAD's data set) was read as a CSV, 'line 1 holds a
    byte that is not UTF-8 text … fix or remove that line', its name without the folder given."""
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / name).write_bytes(MAT_HEADER)
    monkeypatch.chdir(tmp_path)
    args = [command_name, f"p/{name}"] + (["-o", "out.mcap"] if command_name == "import" else [])
    proc = run_here(*args, check=False)
    assert_one_line_error(proc, f"p/{name}: a MATLAB MAT-file, which imucal does not read",
                          "a CSV with the columns t, ax, ay, az, gx, gy, gz")
    assert "UTF-8" not in proc.stderr and proc.returncode == 2
