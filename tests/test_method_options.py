"""Finding T8-3: the options a calibration method does not take are refused, not ignored
(README: "An option the chosen source does not take … is refused, not ignored — in the
analysis commands too"), as --model already was for --method six and preflight."""

from __future__ import annotations

import pytest
from conftest import ROOT, assert_one_line_error, run_here

SAMPLES = ROOT / "sample_logs"


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    path = tmp_path_factory.mktemp("pre") / "ground.mcap"
    run_here("simulate", "preflight", "--seed", "1", "--duration", "30", "-o", path)
    return path


@pytest.mark.parametrize("args", [["--export", "i2cdevlib"], ["--turn-closure", "2"],
                                  ["--samples-per-pose", "100"], ["--min-poses", "20"],
                                  ["--window", "2"], ["--no-annotations"],
                                  ["--gravity", "9.81"], ["--use", "samples"]])
def test_preflight_refuses_the_pose_methods_options(ground, args):
    proc = run_here("calibrate", ground, "--method", "preflight", *args, check=False)
    assert_one_line_error(proc, f"{args[0]} is for the pose methods", "drop it")


def test_preflight_names_every_option_it_refuses(ground):
    proc = run_here("calibrate", ground, "--method", "preflight", "--export", "i2cdevlib",
                    "--window", "2", check=False)
    assert_one_line_error(proc, "--window, --export are for the pose methods", "drop them")


def test_preflight_with_its_own_options_still_runs(ground):
    proc = run_here("calibrate", ground, "--method", "preflight", "--latitude", "50", "--json")
    assert '"gyro"' in proc.stdout


@pytest.mark.parametrize("args", [["--use", "samples"], ["--start", "nominal"],
                                  ["--min-poses", "20"]])
def test_six_refuses_the_multi_options(args):
    proc = run_here("calibrate", SAMPLES / "six_position.mcap", "--method", "six", *args,
                    check=False)
    assert_one_line_error(proc, f"{args[0]} is for --method multi", "six-position")
