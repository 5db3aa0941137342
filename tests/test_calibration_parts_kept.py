"""Session 12 T12-12: `tempcal warm.mcap -o cal.json` without --calibration replaced calibrate's
static calibration by the identity (biases 0, matrices I) plus the model, exit 0; `calibrate
--method preflight -o cal.json` dropped the accelerometer's part and a temperature model. T8-18's
rule both ways (io.calibration_file.calibration_loss): an -o over a calibration file holding a
part the new file would not carry is refused, the part and the fix named; with --force,
replaced and warned. A file holding nothing the new one lacks is replaced as before."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here

from imucal.io.calibration_file import parts_held

MULTI = ROOT / "sample_logs" / "multi_position.mcap"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("parts")
    run_here("calibrate", MULTI, "-o", d / "cal.json")
    run_here("simulate", "warm-up", "--seed", "1", "--duration", "600", "-o", d / "warm.mcap")
    run_here("simulate", "preflight", "--seed", "1", "-o", d / "ground.mcap")
    run_here("tempcal", d / "warm.mcap", "-o", d / "model.json")  # identity + the model
    return d


def test_parts_held(files):
    cal = json.loads((files / "cal.json").read_text())
    model = json.loads((files / "model.json").read_text())
    assert parts_held(cal) == {"accel", "gyro bias", "gyro matrix"}
    # what tempcal alone writes: the fit's gyro bias at T_ref, matrices I, no accel bias
    assert parts_held(model) == {"temperature model", "gyro bias"}
    assert np.allclose(model["accel"]["matrix"], np.eye(3))


def test_tempcal_without_calibration_keeps_a_static_calibration(tmp_path, files):
    cal = tmp_path / "cal.json"
    shutil.copyfile(files / "cal.json", cal)
    before = cal.read_bytes()
    proc = run_here("tempcal", files / "warm.mcap", "-o", cal, check=False)
    assert_one_line_error(proc, f"-o {cal} holds a static calibration (calibrate's: accel bias "
                          "and matrix, gyro matrix)", f"add --calibration {cal}", "--force",
                          "nothing was written")
    assert proc.returncode == 2 and cal.read_bytes() == before
    proc = run_here("tempcal", files / "warm.mcap", "-o", cal, "--force")
    assert "held a static calibration" in proc.stderr and "--force" in proc.stderr
    assert json.loads(cal.read_text())["accel"]["bias"] == [0.0, 0.0, 0.0]


def test_tempcal_replaces_what_it_carries(tmp_path, files):
    """Its own earlier file (identity + model), and -o = --calibration (the model in place)."""
    out = tmp_path / "m.json"
    shutil.copyfile(files / "model.json", out)
    proc = run_here("tempcal", files / "warm.mcap", "-o", out)
    assert "held" not in proc.stderr
    cal = tmp_path / "cal.json"
    shutil.copyfile(files / "cal.json", cal)
    static = json.loads(cal.read_text())
    run_here("tempcal", files / "warm.mcap", "--calibration", cal, "-o", cal)
    obj = json.loads(cal.read_text())
    assert obj["accel"]["bias"] == static["accel"]["bias"] and "temperature_model" in obj


@pytest.mark.parametrize(("held", "needle"), [
    ("cal.json", "a static calibration (calibrate's: accel bias and matrix, gyro matrix)"),
    ("model.json", "a temperature model (tempcal's, valid")])
def test_preflight_without_calibration_keeps_what_the_file_holds(tmp_path, files, held, needle):
    out = tmp_path / "p.json"
    shutil.copyfile(files / held, out)
    before = out.read_bytes()
    proc = run_here("calibrate", files / "ground.mcap", "--method", "preflight", "-o", out,
                    check=False)
    assert_one_line_error(proc, f"-o {out} holds {needle}", f"--calibration {out} -o NEW.json",
                          "--force", "nothing was written")
    assert proc.returncode == 2 and out.read_bytes() == before


def test_preflight_replaces_its_own_file_and_builds_on_a_calibration(tmp_path, files):
    out = tmp_path / "p.json"
    run_here("calibrate", files / "ground.mcap", "--method", "preflight", "-o", out)
    proc = run_here("calibrate", files / "ground.mcap", "--method", "preflight", "-o", out)
    assert "held" not in proc.stderr  # the gyro bias alone: nothing lost
    both = tmp_path / "both.json"  # calibrate's + tempcal's, the pre-flight's bias on top
    run_here("tempcal", files / "warm.mcap", "--calibration", files / "cal.json", "-o", both)
    new = tmp_path / "new.json"
    shutil.copyfile(both, new)
    proc = run_here("calibrate", files / "ground.mcap", "--method", "preflight",
                    "--calibration", both, "-o", new)
    obj, base = json.loads(new.read_text()), json.loads(both.read_text())
    assert "temperature_model" in obj and obj["accel"]["matrix"] == base["accel"]["matrix"]
