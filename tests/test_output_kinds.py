"""An output replaces only a file of its own kind (README "Outputs are safe", docs/conventions.md
§3.1; session 12 T12-1): `fuse -o cal.json` wrote an attitude CSV over a calibration file
holding tempcal's temperature model, `drift --kalibr cal.json` a Kalibr YAML over it, `drift
--kalibr r.html` over a report — exit 0, "wrote". Each of imucal's outputs (calibration file,
Kalibr file, parameter files, HTML report, summary CSVs, CSVs of samples and attitudes,
sessions) is known by its content; another kind is refused in one line naming the file, what it
is and the fix (another name), with --force too (as a CSV of another kind always was); the same
kind is replaced as before."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import ROOT, assert_one_line_error, run_here

MULTI = ROOT / "sample_logs" / "multi_position.mcap"
STATIC = ROOT / "sample_logs" / "static.mcap"
FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.fixture(scope="module")
def outputs(tmp_path_factory) -> dict[str, Path]:
    """One file of each kind, as imucal writes it (copied afresh for each test)."""
    d = tmp_path_factory.mktemp("kinds")
    cal = d / "cal.json"
    run_here("calibrate", MULTI, "--latitude", "50.45", "-o", cal)
    obj = json.loads(cal.read_text())  # as tempcal extends it (its 45-minute warm-up's fit)
    obj["temperature_model"] = {"valid_range_c": [12.0, 48.0], "center_c": 30.0,
                                "accel": {"coefficients": [[0.0]] * 3},
                                "gyro": {"coefficients": [[0.0]] * 3}}
    cal.write_text(json.dumps(obj, indent=2))
    run_here("drift", STATIC, "--kalibr", d / "imu.yaml")
    run_here("report", STATIC, "-o", d / "r.html", "--summary", d / "summary.csv")
    run_here("fuse", FLIGHT, "-o", d / "att.csv")
    run_here("export", STATIC, "-o", d / "samples.csv")
    return {"calibration": cal, "kalibr": d / "imu.yaml", "report": d / "r.html",
            "summary": d / "summary.csv", "attitude": d / "att.csv",
            "samples": d / "samples.csv", "session": STATIC}


WHAT = {"calibration": "a calibration file (imucal-calibration JSON)",
        "kalibr": "a Kalibr IMU noise file (YAML)", "report": "an HTML report",
        "summary": "a report's summary CSV",
        "attitude": "a CSV of attitudes (t, qw … qz: a reference or attitude CSV)",
        "samples": "a CSV of IMU samples (t, ax … gz)"}

# (command line with {out} for the output, the option, what it writes, the kinds it may replace)
WRITERS = {
    "fuse -o": (["fuse", str(FLIGHT), "-o", "{out}"], "-o", "a CSV of attitudes", "attitude"),
    "drift --kalibr": (["drift", str(STATIC), "--kalibr", "{out}"], "--kalibr",
                       "a Kalibr IMU noise file", "kalibr"),
    "export -o": (["export", str(STATIC), "-o", "{out}"], "-o", "a CSV of IMU samples",
                  "samples"),
    "calibrate -o": (["calibrate", str(MULTI), "--latitude", "50.45", "-o", "{out}"], "-o",
                     "a calibration file", "calibration"),
    "report --summary": (["report", str(STATIC), "-o", "{dir}/new.html", "--summary", "{out}"],
                         "--summary", "a report's summary CSV", "summary"),
    "simulate -o --force": (["simulate", "static", "--duration", "5", "-o", "{out}",
                             "--force"], "-o", "an MCAP session", "session"),
}
PAIRS = [("fuse -o", "calibration"), ("fuse -o", "kalibr"), ("fuse -o", "report"),
         ("fuse -o", "summary"), ("drift --kalibr", "calibration"), ("drift --kalibr", "report"),
         ("drift --kalibr", "summary"), ("export -o", "calibration"), ("export -o", "kalibr"),
         ("calibrate -o", "kalibr"), ("report --summary", "calibration"),
         ("report --summary", "kalibr"), ("simulate -o --force", "calibration"),
         ("simulate -o --force", "report"), ("simulate -o --force", "attitude")]


def _line(writer: str, out: Path, tmp_path: Path, *extra: str) -> list[str]:
    args = WRITERS[writer][0]
    return [a.format(out=out, dir=tmp_path) for a in args] + list(extra)


def _copy(outputs: dict[str, Path], kind: str, tmp_path: Path, name: str | None = None) -> Path:
    src = outputs[kind]
    out = tmp_path / (name or src.name)
    shutil.copyfile(src, out)
    return out


@pytest.mark.parametrize(("writer", "kind"), PAIRS)
def test_another_kind_of_output_is_refused_with_or_without_force(outputs, tmp_path, writer,
                                                                 kind):
    # a name the writer takes (calibrate -o: .json); the content decides
    name = "x.json" if writer == "calibrate -o" else None
    out = _copy(outputs, kind, tmp_path, name)
    before = out.read_bytes()
    option, writes = WRITERS[writer][1], WRITERS[writer][2]
    for extra in ([], ["--force"]) if "--force" not in writer else ([],):
        proc = run_here(*_line(writer, out, tmp_path, *extra), check=False)
        assert_one_line_error(proc, f"{option} {out} is {WHAT[kind]}, and {option} writes "
                              f"{writes}: choose another output name (an output replaces "
                              "only a file of its own kind; nothing was written)")
        assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary, no -o


@pytest.mark.parametrize("writer", ["fuse -o", "drift --kalibr", "export -o", "calibrate -o",
                                    "report --summary"])
def test_the_same_kind_is_replaced(outputs, tmp_path, writer):
    """Re-running a command over its own output just works (no --force)."""
    kind = WRITERS[writer][3]
    out = _copy(outputs, kind, tmp_path)
    if kind == "calibration":  # its temperature model has a check of its own (T8-18)
        obj = json.loads(out.read_text())
        del obj["temperature_model"]
        out.write_text(json.dumps(obj))
    inode = out.stat().st_ino
    proc = run_here(*_line(writer, out, tmp_path), check=False)
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_ino != inode  # a new file renamed into place (the same bytes, maybe)
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


def test_a_report_replaces_a_report_and_a_session_replaces_a_session_with_force(outputs,
                                                                                tmp_path):
    rep = _copy(outputs, "report", tmp_path)
    run_here("report", STATIC, "-o", rep)
    assert "<title>imucal" in rep.read_text()
    session = tmp_path / "s.mcap"
    run_here("simulate", "static", "--duration", "5", "-o", session)
    run_here("simulate", "static", "--duration", "6", "-o", session, "--force")
    proc = run_here("simulate", "static", "--duration", "5", "-o", session, check=False)
    assert_one_line_error(proc, "already exists", "--force")


def test_the_calibration_file_with_a_temperature_model_survives_the_tester_s_slips(outputs,
                                                                                   tmp_path):
    """The finding's own sequence: fuse -o, drift --kalibr, export -o over cal.json."""
    cal = _copy(outputs, "calibration", tmp_path)
    before = cal.read_bytes()
    for line in (["fuse", FLIGHT, "-o", cal], ["drift", STATIC, "--kalibr", cal],
                 ["export", STATIC, "-o", cal], ["fuse", FLIGHT, "-o", cal, "--force"]):
        proc = run_here(*line, check=False)
        assert proc.returncode == 2 and "is a calibration file" in proc.stderr, proc.stderr
    assert cal.read_bytes() == before
    assert "temperature_model" in json.loads(cal.read_text())


def test_a_session_writer_with_force_never_replaces_a_recording_of_another_kind(tmp_path):
    """`simulate --force` over a samples CSV imucal did not write (a recording) is refused,
    as every output is; over a file imucal did not write, it replaces it (--force)."""
    csv = tmp_path / "log.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n0.0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")
    proc = run_here("simulate", "static", "--duration", "5", "-o", csv, "--force", check=False)
    assert_one_line_error(proc, f"-o {csv} is a CSV of IMU samples", "a recording")
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    run_here("simulate", "static", "--duration", "5", "-o", notes, "--force")
    assert notes.read_bytes()[:8] != b"my notes"
