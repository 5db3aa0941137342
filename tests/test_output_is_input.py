"""Session 12 T12-11: `tempcal --calibration cal.json --px4 cal.json` (or --ardupilot) wrote a
parameter file over its own input calibration, exit 0. Every output option of every command is
now checked against every input option in one loop (io.output.check_outputs); the one
documented exception, `tempcal --calibration cal.json -o cal.json`, still adds the model in
place (README "Outputs are safe")."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import ROOT, assert_one_line_error, run_here

SAMPLES = ROOT / "sample_logs"
STATIC = SAMPLES / "static.mcap"
MULTI = SAMPLES / "multi_position.mcap"


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "cal.json"
    run_here("calibrate", MULTI, "-o", path)
    return path


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    path = tmp_path_factory.mktemp("warm") / "warm.mcap"
    run_here("simulate", "warm-up", "--seed", "1", "--duration", "600", "-o", path)
    return path


def _attitude_csv(path):
    path.write_text("t,qw,qx,qy,qz\n" + "".join(f"{i * 0.01:.6f},1,0,0,0\n"
                                                 for i in range(200)))


# command, its other arguments, its output options (with a suffix it accepts), its input
# options ("" is the recording itself)
COMMANDS = [
    ("tempcal", [], {"-o": ".json", "--ardupilot": ".parm", "--px4": ".params"},
     ["", "--calibration"]),
    ("calibrate", ["--method", "preflight"], {"-o": ".json"}, ["", "--calibration"]),
    ("drift", [], {"--kalibr": ".yaml"}, ["", "--calibration"]),
    ("fuse", [], {"-o": ".csv"}, ["", "--calibration", "--reference"]),
    ("export", [], {"-o": ".csv", "--reference": ".csv"}, ["", "--calibration"]),
    ("report", [], {"-o": ".html", "--summary": ".csv"},
     ["", "--calibration", "--attitude", "--reference"]),
]
REQUIRED = {"export": ("-o", ".csv"), "report": ("-o", ".html")}
CASES = [(cmd, extra, out, suffix, inp) for cmd, extra, outs, ins in COMMANDS
         for out, suffix in outs.items() for inp in ins
         if (cmd, out, inp) != ("tempcal", "-o", "--calibration")]  # the documented exception


@pytest.mark.parametrize(("cmd", "extra", "out", "suffix", "inp"), CASES,
                         ids=[f"{c[0]} {c[2]} = {c[4] or 'SESSION'}" for c in CASES])
def test_no_output_may_be_an_input(tmp_path, calibration, cmd, extra, out, suffix, inp):
    target = tmp_path / f"x{suffix}"
    if inp == "":
        shutil.copyfile(STATIC, target)
    elif inp == "--calibration":
        shutil.copyfile(calibration, target)
    else:
        _attitude_csv(target)
    before = target.read_bytes()
    args = [cmd, target if inp == "" else STATIC, *extra]
    if inp:
        args += [inp, target]
    args += [out, target]
    required = REQUIRED.get(cmd)
    if required is not None and required[0] != out:  # the command's -o, elsewhere
        args += [required[0], tmp_path / f"other{required[1]}"]
    proc = run_here(*args, check=False)
    named = f"{inp} {target}" if inp else str(target)
    assert_one_line_error(proc, f"{out} {target} is the input {named}", "destroy the input",
                          "nothing was written")
    assert proc.returncode == 2 and target.read_bytes() == before


@pytest.mark.parametrize("pair", [("--px4", ".params"), ("--ardupilot", ".parm")])
def test_tempcal_parameter_file_over_its_calibration_with_another_o(tmp_path, calibration,
                                                                    warm, pair):
    """The finding's third case: -o elsewhere, --px4 naming the --calibration file."""
    option, _ = pair
    cal = tmp_path / "cx.json"
    shutil.copyfile(calibration, cal)
    before = cal.read_bytes()
    out = tmp_path / "out.json"
    proc = run_here("tempcal", warm, "--calibration", cal, "-o", out, option, cal, check=False)
    assert_one_line_error(proc, f"{option} {cal} is the input --calibration {cal}")
    assert cal.read_bytes() == before and not out.exists()


def test_tempcal_adds_its_model_in_place_still(tmp_path, calibration, warm):
    cal = tmp_path / "cal.json"
    shutil.copyfile(calibration, cal)
    static = json.loads(cal.read_text())
    params = tmp_path / "tc.params"
    run_here("tempcal", warm, "--calibration", cal, "-o", cal, "--px4", params)
    obj = json.loads(cal.read_text())
    assert "temperature_model" in obj
    assert obj["accel"]["bias"] == static["accel"]["bias"]
    assert obj["gyro"]["matrix"] == static["gyro"]["matrix"]
    assert "TC_G0_X0_0" in params.read_text()
