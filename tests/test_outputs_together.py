"""Session 12 T12-15: a command with several outputs that failed writing one left the others
written and its error did not say so (`tempcal -o mo.json --px4 ro/tc.params`: mo.json written,
exit 2). Now a read-only (or unwritable) output folder is refused before anything is read, as
a missing one is, and a command's outputs are renamed into place together only when all are
complete (io.output.all_or_none): a failure writing one leaves none, the old files as they were.
The read-only folder is a real read-only tmpfs (we run as root, which ignores mode bits);
failures after the check are injected into the writer."""

from __future__ import annotations

import errno
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT, assert_one_line_error, run_here

from imucal.errors import ImucalError
from imucal.io import output as io_output

SAMPLES = ROOT / "sample_logs"
STATIC = SAMPLES / "static.mcap"
FLIGHT = SAMPLES / "flight.mcap"


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    path = tmp_path_factory.mktemp("warm") / "warm.mcap"
    run_here("simulate", "warm-up", "--seed", "1", "--duration", "600", "-o", path)
    return path


@pytest.fixture
def read_only(tmp_path):
    where = tmp_path / "ro"
    where.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(where)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True)


def _cases(tmp_path: Path, warm: Path, bad: Path):
    """(command, the output that works, the option whose output fails)."""
    return [
        (["tempcal", warm, "-o", tmp_path / "mo.json", "--px4", bad / "tc.params"],
         tmp_path / "mo.json", "--px4"),
        (["report", STATIC, "-o", tmp_path / "mo.html", "--summary", bad / "s.csv"],
         tmp_path / "mo.html", "--summary"),
        (["export", FLIGHT, "-o", tmp_path / "mo.csv", "--reference", bad / "r.csv"],
         tmp_path / "mo.csv", "--reference"),
    ]


def test_a_read_only_output_folder_is_refused_before_anything_is_written(tmp_path, warm,
                                                                        read_only):
    for args, first, option in _cases(tmp_path, warm, read_only):
        proc = run_here(*args, check=False)
        assert_one_line_error(proc, f"{option} {read_only}", "read-only file system",
                              "choose another path", "nothing was written")
        assert proc.returncode == 2 and not first.exists(), args
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ro"]  # no temporary either


@pytest.mark.parametrize("case", [0, 1, 2], ids=["tempcal", "report", "export"])
def test_a_failure_writing_one_output_leaves_none(tmp_path, warm, monkeypatch, case):
    """The second output fails mid-write (a full disk): the first, complete, is not renamed
    into place; an old file of its name stays as it was."""
    import imucal.io.imu_csv as imu_csv
    import imucal.io.px4_params as px4_params
    import imucal.report.session_report as session_report

    module, name = [(px4_params, "write_px4_params"), (session_report, "write_summary"),
                    (imu_csv, "write_reference_csv")][case]

    def full_disk(path, *args, **kwargs):
        Path(path).write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(module, name, full_disk)
    out = tmp_path / "out"
    out.mkdir()
    args, first, option = _cases(out, warm, out)[case]
    first.write_bytes(b"")  # an old (empty) file of the first output's name
    proc = run_here(*args, check=False)
    assert_one_line_error(proc, "no space left on the device")
    assert proc.returncode == 2
    assert first.read_bytes() == b""  # not replaced
    assert sorted(p.name for p in out.iterdir()) == [first.name]  # no temporary, no second


def test_the_renames_name_what_was_written_when_one_fails(tmp_path, monkeypatch):
    """Renames cannot fail but for a change meanwhile (a folder gone): then the error says
    which outputs are in place."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    real = io_output.os.replace

    def replace(src, dst):
        if Path(dst) == b:
            raise OSError(errno.EROFS, "Read-only file system")
        real(src, dst)

    monkeypatch.setattr(io_output.os, "replace", replace)
    with pytest.raises(ImucalError) as exc, io_output.all_or_none():
        for p in (a, b):
            with io_output.atomic_output(p) as tmp:
                Path(tmp).write_text(p.name)
    assert str(exc.value) == (f"{b}: the file system is read-only (write somewhere else) "
                              f"({a} was written; the rest was not)")
    assert a.read_text() == "a.txt" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert not io_output._WRITING


def test_outputs_appear_only_at_the_end_of_the_block(tmp_path):
    a = tmp_path / "a.txt"
    with io_output.all_or_none():
        with io_output.atomic_output(a) as tmp:
            Path(tmp).write_text("new")
        assert not a.exists()  # complete, held back
    assert a.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
