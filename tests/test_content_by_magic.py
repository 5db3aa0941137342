"""A file is read by its content, its suffix deciding only when the content names no format
(finding T9-5; docs/flight-logs.md, "how it is recognised"): a DataFlash log, a CSV or an MCAP
saved as ``.ulg`` / ``.bin`` / ``.mcap`` is read as what it is, with the same samples as the
correctly named file; a compressed file is refused in one line naming its format and the command
that unpacks it, not called a damaged log or a space-separated CSV."""

from __future__ import annotations

import bz2
import gzip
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
