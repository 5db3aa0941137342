"""What an output may replace, and files that are not files (docs/conventions.md §3, README
"Outputs are safe"): a CSV of IMU samples or attitudes that imucal did not write is a recording,
refused as a session is; a CSV imucal wrote is replaced only by a command writing that kind of
CSV (re-running an export); FIFOs and devices are refused as inputs and outputs."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here

SAMPLES = ROOT / "sample_logs"


def _foreign_samples_csv(path):
    """A contract CSV another tool wrote (numpy's own number format): a recording."""
    rng = np.random.default_rng(0)
    n = 400
    t = np.arange(n) * 0.01
    acc = np.c_[rng.normal(0, 0.02, (n, 2)), 9.81 + rng.normal(0, 0.02, n)]
    gyr = rng.normal(0, 0.001, (n, 3))
    np.savetxt(path, np.c_[t, acc, gyr], delimiter=",", header="t,ax,ay,az,gx,gy,gz",
               comments="")
    return path.read_bytes()


def _foreign_reference_csv(path):
    t = np.arange(200) * 0.01
    np.savetxt(path, np.c_[t, np.ones(200), np.zeros((200, 3))], delimiter=",",
               header="t,qw,qx,qy,qz", comments="", fmt="%.5f")
    return path.read_bytes()


@pytest.mark.parametrize("args", [
    ("report", SAMPLES / "static.mcap", "-o"), ("fuse", SAMPLES / "flight.mcap", "-o"),
    ("export", SAMPLES / "flight.mcap", "-o"),
    ("calibrate", SAMPLES / "multi_position.mcap", "-o"),
    ("drift", SAMPLES / "static.mcap", "--kalibr")])
def test_a_csv_recording_is_never_written_over(tmp_path, args):
    command, source, option = args
    target = tmp_path / "rec.csv"
    before = _foreign_samples_csv(target)
    proc = run_here(command, source, option, target, check=False)
    assert_one_line_error(proc, f"{option} {target}", "IMU samples", "imucal did not write",
                          "a recording", "another output name")
    assert proc.returncode == 2 and target.read_bytes() == before


def test_a_foreign_reference_is_never_written_over(tmp_path):
    truth = tmp_path / "mocap.csv"
    before = _foreign_reference_csv(truth)
    for args in (("fuse", SAMPLES / "flight.mcap", "-o", truth),
                 ("export", SAMPLES / "flight.mcap", "-o", tmp_path / "x.csv",
                  "--reference", truth)):
        proc = run_here(*args, check=False)
        assert_one_line_error(proc, str(truth), "attitudes", "imucal did not write",
                              "a recording")
        assert truth.read_bytes() == before and not (tmp_path / "x.csv").exists()


def test_rerunning_a_command_replaces_its_own_csv_but_not_another_kind(tmp_path):
    flight = SAMPLES / "flight.mcap"
    samples, ref, att, table = (tmp_path / n for n in ("f.csv", "f.ref.csv", "att.csv",
                                                       "table.csv"))
    for _ in range(2):  # the second run replaces the first one's files
        run_here("export", flight, "-o", samples, "--reference", ref)
        run_here("fuse", flight, "-o", att)
        run_here("report", SAMPLES / "static.mcap", "-o", table)  # no attitude columns
    first = samples.read_bytes()
    run_here("export", flight, "-o", samples, "--calibration", _identity_cal(tmp_path))
    assert samples.read_bytes() == first  # replaced (by the same numbers)
    run_here("export", flight, "-o", table)  # a per-sample table is IMU samples too
    run_here("fuse", flight, "-o", ref)  # an attitude CSV over an exported reference
    for args, target, kind in ((("fuse", flight, "-o", samples), samples, "IMU samples"),
                               (("report", flight, "-o", att), att, "attitudes"),
                               (("report", flight, "-o", tmp_path / "r.html", "--summary",
                                 samples), samples, "IMU samples")):
        before = target.read_bytes()
        proc = run_here(*args, check=False)
        assert_one_line_error(proc, str(target), kind, "writes", "another output name")
        assert target.read_bytes() == before


def _identity_cal(tmp_path):
    import json

    path = tmp_path / "id.json"
    path.write_text(json.dumps({"format": "imucal-calibration/1", "gravity": 9.80665,
                                "accel": {"bias": [0, 0, 0],
                                          "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
                                "gyro": {"bias": [0, 0, 0],
                                         "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}}))
    return path


def test_csv_table_kind_knows_imucal_s_writers(tmp_path):
    from imucal.io.imu_csv import write_imu_csv, write_reference_csv
    from imucal.io.load import load_imu
    from imucal.io.output import ATTITUDE_CSV, SAMPLES_CSV, csv_table_kind

    data = load_imu(SAMPLES / "flight.mcap")
    data.accel[3, 1] = np.nan  # written empty
    write_imu_csv(tmp_path / "s.csv", data)
    write_imu_csv(tmp_path / "frd.csv", data, frame="frd")
    write_reference_csv(tmp_path / "r.csv", data.t[:50], np.tile([1.0, 0, 0, 0], (50, 1)))
    assert csv_table_kind(tmp_path / "s.csv") == (SAMPLES_CSV, True)
    assert csv_table_kind(tmp_path / "frd.csv") == (SAMPLES_CSV, True)
    assert csv_table_kind(tmp_path / "r.csv") == (ATTITUDE_CSV, True)
    _foreign_samples_csv(tmp_path / "f.csv")
    assert csv_table_kind(tmp_path / "f.csv") == (SAMPLES_CSV, False)
    text = (tmp_path / "s.csv").read_text().splitlines()
    (tmp_path / "spaced.csv").write_text(text[0].replace(",", ", ") + "\n" + "\n".join(text[1:]))
    assert csv_table_kind(tmp_path / "spaced.csv") == (SAMPLES_CSV, False)  # edited by hand
    header = "t,ax,ay,az,gx,gy,gz\n# "  # a note whose ° the 64 KiB sniff cuts in two
    cut = header + "x" * (65535 - len(header)) + "° C\n" + "0.01,0,0,9.8,0,0,0\n" * 3
    (tmp_path / "cut.csv").write_text(cut, encoding="utf-8")
    assert csv_table_kind(tmp_path / "cut.csv") == (SAMPLES_CSV, False)
    (tmp_path / "other.csv").write_text("time,x,y\n0.000000,1,2\n")
    assert csv_table_kind(tmp_path / "other.csv") is None
    assert csv_table_kind(SAMPLES / "flight.mcap") is None


def _run(*args, timeout=60):
    env = dict(os.environ)
    env.pop("IMUCAL_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "imucal", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=timeout)


def test_fifos_and_devices_are_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    for args in (("info", fifo), ("fuse", fifo), ("repair", fifo, "-o", tmp_path / "x.mcap"),
                 ("fuse", SAMPLES / "flight.mcap", "--reference", fifo)):
        proc = _run(*args)  # before: blocked in open() until killed
        assert_one_line_error(proc, str(fifo), "named pipe", "not a regular file")
        assert proc.returncode == 2
    proc = _run("fuse", SAMPLES / "flight.mcap", "-o", fifo)  # before: blocked after the work
    assert_one_line_error(proc, f"-o {fifo}", "named pipe", "not a regular file")
    proc = _run("info", "/dev/zero")  # before: "the file is empty"
    assert_one_line_error(proc, "/dev/zero", "character device", "not a regular file")
    assert "empty" not in proc.stderr
    proc = _run("fuse", SAMPLES / "flight.mcap", "-o", "/dev/null")  # still written in place
    assert proc.returncode == 0, proc.stderr


def _another_run_writes(monkeypatch, out, text=b"the other run's recording"):
    """Another run finishing at ``out`` while this one writes: its file appears just before
    this run's rename (at the fsync of this run's finished temporary file)."""
    real = os.fsync

    def fsync(fd):
        if not out.exists():
            out.write_bytes(text)
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return text


@pytest.mark.parametrize("links", [True, False])
def test_atomic_output_without_replace_keeps_a_file_that_appeared(tmp_path, monkeypatch,
                                                                   links):
    """Session 8 T8-19: a file that appears at -o while a recording is written (another run
    passed the same check at its start) is kept, this one refused; hard links or not."""
    from imucal.errors import ImucalError
    from imucal.io.output import atomic_output

    out = tmp_path / "race.mcap"
    if not links:
        def no_link(src, dst):
            raise OSError(1, "Operation not permitted")  # EPERM: a FAT stick

        monkeypatch.setattr(os, "link", no_link)
    with atomic_output(out, replace=False) as tmp:  # nothing there: written as before
        tmp.write_bytes(b"first")
    assert out.read_bytes() == b"first"
    out.unlink()
    other = _another_run_writes(monkeypatch, out)
    with pytest.raises(ImucalError, match=r"-o .*race\.mcap appeared while this ran \(25 "
                       r"bytes\) — another run wrote it\? It is kept and this session is not "
                       "written"):
        with atomic_output(out, replace=False) as tmp:
            tmp.write_bytes(b"second")
    assert out.read_bytes() == other
    assert sorted(p.name for p in tmp_path.iterdir()) == ["race.mcap"]  # no .part left
    with atomic_output(out) as tmp:  # replace (--force): the new file
        tmp.write_bytes(b"third")
    assert out.read_bytes() == b"third"


def test_two_runs_to_one_output_never_lose_a_recording(tmp_path, monkeypatch):
    """Session 8 T8-19: `simulate -o race.mcap` twice at once both said "wrote" and the later
    rename replaced the other's recording; so could import and repair. The later one is now
    refused (exit 2, one line), the first's file kept; with --force it replaces it."""
    from conftest import SHARED_DATA

    broken = tmp_path / "broken.mcap"
    run_here("simulate", "static", "--duration", "60", "-o", broken)
    data = broken.read_bytes()
    broken.write_bytes(data[: len(data) * 2 // 3])  # cut short: what repair takes
    ulg = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    runs = [("simulate", "static", "--duration", "5"), ("repair", broken)]
    if ulg.exists():
        runs.append(("import", ulg))
    for args in runs:
        out = tmp_path / f"{args[0]}.mcap"
        with monkeypatch.context() as m:
            other = _another_run_writes(m, out)
            proc = run_here(*args, "-o", out, check=False)
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("imucal: error:")]
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(errors) == 1 and "appeared while this ran" in errors[0] and "It is kept" \
            in errors[0] and "add --force to replace the session" in errors[0], proc.stderr
        assert "wrote" not in proc.stdout + proc.stderr.replace("another run wrote", "")
        assert out.read_bytes() == other, args
        assert [p.name for p in tmp_path.iterdir() if ".part" in p.name] == []
        run_here(*args, "-o", out, "--force")
        assert out.read_bytes()[:8] == b"\x89MCAP0\r\n", args
