"""Every writer refuses to replace a file imucal did not write (session 5 T4): a vehicle's whole
parameter dump under `--ardupilot X.parm` / `--px4 X.params`, a Kalibr camera chain under
`--kalibr`, notes under `report -o`, another tool's calibration JSON under `calibrate -o` — one
line naming --force, the file untouched; with --force it is replaced. A file imucal wrote (its
header comment, its "format" key, its title, its header row) is replaced as before, so
re-running the README's workflows just works (README "Outputs are safe")."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import ROOT, assert_one_line_error, make_session, run_here

SAMPLES = ROOT / "sample_logs"
MADLAB_CAL = ROOT.parent / "shared" / "data" / "madlab_ferraris" / "example_cal.json"

VEHICLE_PARM = b"FRAME_CLASS,1\nINS_ACCOFFS_X,0.1\nSERIAL1_BAUD,57\n"
QGC_PARAMS = (b"# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n#\n"
              b"# Vehicle-Id Component-Id Name Value Type\n1\t1\tBAT1_N_CELLS\t4\t6\n")
CAMCHAIN = b"cam0:\n  camera_model: pinhole\n"
NOTES = b"important notes\n"


@pytest.fixture(scope="module")
def warm(sim_dir):
    return make_session(sim_dir, "warm_report", scenario="warm-up", seed=4, duration_s=300.0)


def _writers(warm):
    """(arguments before the output, the option, a foreign file's name and bytes, what imucal
    writes there first)."""
    return [
        (("tempcal", warm), "--ardupilot", "vehicle.parm", VEHICLE_PARM, b"# imucal tempcal"),
        (("tempcal", warm), "--px4", "vehicle.params", QGC_PARAMS, b"# Onboard parameters"),
        (("tempcal", warm), "-o", "tc.json", b'{"some": "other tool"}', b'{\n  "format"'),
        (("drift", SAMPLES / "static.mcap"), "--kalibr", "camchain.yaml", CAMCHAIN, b"# IMU noise"),
        (("report", SAMPLES / "static.mcap"), "-o", "notes.html", b"<html>my notes</html>\n",
         b"<!DOCTYPE html>"),
        (("report", SAMPLES / "static.mcap", "-o", "{tmp}/r.html"), "--summary", "notes.csv",
         b"a,b\n1,2\n", b"source,table,name"),
        (("calibrate", SAMPLES / "six_position.mcap"), "-o", "victim.json",
         MADLAB_CAL.read_bytes(), b'{\n  "format": "imucal-calibration/'),
        (("fuse", SAMPLES / "flight.mcap"), "-o", "notes.txt", NOTES, b"t,roll_deg,pitch_deg"),
        (("export", SAMPLES / "static.mcap"), "-o", "notes.dat", NOTES, b"t,ax,ay,az"),
        (("batch", "drift", SAMPLES / "static.mcap", "--workers", "0"), "-o", "notes.csv", NOTES,
         b"file,board,ok,error,"),
    ]


@pytest.mark.parametrize("i", range(10))
def test_a_file_imucal_did_not_write_is_refused_and_replaced_with_force(tmp_path, warm, i):
    before_args, option, name, foreign, ours = _writers(warm)[i]
    args = [str(a).replace("{tmp}", str(tmp_path)) for a in before_args]
    target = tmp_path / name
    target.write_bytes(foreign)
    proc = run_here(*args, option, target, check=False)
    assert proc.returncode == 2
    assert_one_line_error(proc, f"{option} {target}", "imucal did not write", "--force",
                          "nothing was written")
    assert target.read_bytes() == foreign
    run_here(*args, option, target, "--force")
    assert target.read_bytes().startswith(ours)
    run_here(*args, option, target)  # now imucal's own: re-running replaces it without --force
    assert target.read_bytes().startswith(ours)


def test_the_readme_workflow_reruns_in_place(tmp_path, warm):
    """README: `calibrate -o cal.json`, then `tempcal … --calibration cal.json -o cal.json
    --ardupilot tcal.parm --px4 tc.params`, twice (the second calibrate over tempcal's model
    needs --force, as the README says); a calibration written by hand (keys in
    another order) is imucal's too; an empty file (mktemp) holds nothing to lose."""
    cal, parm, params = tmp_path / "cal.json", tmp_path / "tcal.parm", tmp_path / "tc.params"
    for again in (False, True):
        if again:  # cal.json now holds tempcal's model, which calibrate would not carry (T8-18)
            before = cal.read_bytes()
            proc = run_here("calibrate", SAMPLES / "six_position.mcap", "-o", cal, check=False)
            assert_one_line_error(proc, "cal.json", "temperature model", "--force")
            assert proc.returncode == 2 and cal.read_bytes() == before
        run_here("calibrate", SAMPLES / "six_position.mcap", "-o", cal, *(["--force"] * again))
        run_here("tempcal", warm, "--calibration", cal, "-o", cal, "--ardupilot", parm,
                 "--px4", params)
        assert "temperature_model" in json.loads(cal.read_text())
    obj = json.loads(cal.read_text())
    hand = tmp_path / "hand.json"
    fmt = obj.pop("format")
    hand.write_text(json.dumps({**obj, "format": fmt}))  # edited: "format" no longer first
    run_here("tempcal", warm, "--calibration", hand, "-o", hand)
    empty = tmp_path / "empty.json"
    empty.write_bytes(b"")
    run_here("calibrate", SAMPLES / "six_position.mcap", "-o", empty)
    assert json.loads(empty.read_text())["format"].startswith("imucal-calibration/")


def test_calibrate_o_must_be_json_as_report_o_must_be_html_or_csv(tmp_path):
    for args in (("calibrate", SAMPLES / "six_position.mcap"), ("tempcal", SAMPLES / "static.mcap")):
        proc = run_here(*args, "-o", tmp_path / "cal.txt", check=False)
        assert_one_line_error(proc, "cal.txt", "calibration file is JSON", ".json")
        assert proc.returncode == 2 and not (tmp_path / "cal.txt").exists()
    run_here("calibrate", SAMPLES / "six_position.mcap", "-o", "/dev/null")  # a device: as it is


def test_imucal_wrote_knows_each_writer(tmp_path):
    from imucal.io.output import imucal_wrote

    cal = tmp_path / "cal.json"
    run_here("calibrate", SAMPLES / "six_position.mcap", "-o", cal)
    run_here("drift", SAMPLES / "static.mcap", "--kalibr", tmp_path / "imu.yaml")
    run_here("report", SAMPLES / "static.mcap", "-o", tmp_path / "r.html", "--summary",
             tmp_path / "s.csv")
    for name in ("cal.json", "imu.yaml", "r.html", "s.csv"):
        assert imucal_wrote(tmp_path / name), name
    foreign = {"vehicle.parm": VEHICLE_PARM, "vehicle.params": QGC_PARAMS,
               "camchain.yaml": CAMCHAIN, "notes.html": b"<html><title>my imucal notes</title>",
               "other.json": b'{"format": "madlab", "note": "imucal-"}',
               "list.json": b"[1, 2]", "bad.json": b"{not json", "notes.txt": NOTES,
               "comment.txt": b"# my notes\nno mention here\n"}
    for name, content in foreign.items():
        (tmp_path / name).write_bytes(content)
        assert not imucal_wrote(tmp_path / name), name
    shutil.copy(MADLAB_CAL, tmp_path / "madlab.json")
    assert not imucal_wrote(tmp_path / "madlab.json")


def test_batch_report_o_inside_report_dir_as_documented(tmp_path, monkeypatch):
    """README and docs/batch.md, exactly: `imucal batch report fleet/ --report-dir reports -o
    reports/index.html` on a fresh folder (N1: the -o check had refused the folder --report-dir
    was about to make); then again over its own files, and a foreign index refused."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fleet").mkdir()
    shutil.copy(SAMPLES / "six_position.mcap", tmp_path / "fleet" / "a.mcap")
    for _ in range(2):
        run_here("batch", "report", "fleet/", "--report-dir", "reports", "-o",
                 "reports/index.html", "--workers", "0")
        page = (tmp_path / "reports" / "index.html").read_text()
        assert 'href="a.html"' in page and (tmp_path / "reports" / "a.html").exists()
        assert (tmp_path / "reports" / "a.summary.csv").exists()
    (tmp_path / "reports" / "a.html").write_bytes(NOTES)
    proc = run_here("batch", "report", "fleet/", "--report-dir", "reports", "--workers", "0",
                    check=False)
    assert_one_line_error(proc, "reports/a.html", "imucal did not write", "--force")
    assert (tmp_path / "reports" / "a.html").read_bytes() == NOTES
    run_here("batch", "report", "fleet/", "--report-dir", "reports", "--workers", "0", "--force")
    assert (tmp_path / "reports" / "a.html").read_bytes().startswith(b"<!DOCTYPE html>")
    # a missing folder that is not --report-dir is still refused before anything is read
    proc = run_here("batch", "report", "fleet/", "--report-dir", "reports", "-o",
                    "elsewhere/index.html", "--workers", "0", check=False)
    assert_one_line_error(proc, "elsewhere", "does not exist")
