"""An option that does not apply to the input is refused in one line naming why, never ignored
(session 5 T9; README: "An option the chosen source does not take … is refused, not ignored"):
--topic on a CSV, a range on SI CSV values, the CSV unit options on a session or flight log,
tempcal's parameter-file options without their file; a --topic a session does not hold names
the session's own IMU channel instead of asking to record again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import SHARED_DATA, assert_one_line_error, run_here

ROOT = Path(__file__).resolve().parents[1]
FLIGHT = ROOT / "sample_logs" / "flight.mcap"
STATIC = ROOT / "sample_logs" / "static.mcap"
SMALL = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"


@pytest.fixture(scope="module")
def csv(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("opts") / "f.csv"
    run_here("export", str(STATIC), "-o", str(path))
    return path


@pytest.mark.parametrize("command", ["fuse", "info", "drift"])
def test_topic_on_a_csv_is_refused(csv, command):
    assert_one_line_error(run_here(command, str(csv), "--topic", "IMU", check=False),
                          "f.csv: --topic IMU: a CSV has no topics", "omit --topic")


def test_a_range_on_si_csv_values_is_refused_and_applies_to_counts(csv):
    assert_one_line_error(run_here("fuse", str(csv), "--accel-range", "4", check=False),
                          "--accel-range 4: a range scales raw counts only",
                          "read in mps2", "--accel-unit counts")
    assert_one_line_error(run_here("drift", str(csv), "--gyro-unit", "dps", "--gyro-range",
                                   "2000", check=False),
                          "--gyro-range 2000", "read in dps")
    # at their defaults they change nothing and pass; with counts the range is used (the
    # exported SI values read as ±4 g counts are far from 1 g: the plausibility check says so)
    ok = json.loads(run_here("info", str(csv), "--accel-range", "2", "--json").stdout)
    assert ok["samples"] > 0
    proc = run_here("fuse", str(csv), "--accel-unit", "counts", "--accel-range", "4",
                    check=False)
    assert proc.returncode == 2 and "--accel-range 4" in proc.stderr and "1 g" in proc.stderr


@pytest.mark.parametrize("args", [("--accel-unit", "g"), ("--gyro-unit", "dps"),
                                  ("--accel-range", "8"), ("--gyro-range", "500")])
@pytest.mark.parametrize("command", ["fuse", "info", "calibrate", "export"])
def test_csv_unit_options_on_a_session_are_refused(tmp_path, command, args):
    extra = ["-o", str(tmp_path / "x.csv")] if command == "export" else []
    proc = run_here(command, str(FLIGHT), *args, *extra, check=False)
    assert_one_line_error(proc, f"flight.mcap: {' '.join(args)}: the unit options apply to a "
                          "CSV only", "an imucal session records its own units")
    assert not (tmp_path / "x.csv").exists()


def test_report_csv_of_a_session_refuses_a_unit_option_too(tmp_path):
    out = tmp_path / "r.csv"  # the table written from the counts (its own path)
    assert_one_line_error(run_here("report", str(FLIGHT), "-o", str(out), "--gyro-range", "500",
                                   check=False), "--gyro-range 500", "apply to a CSV only")
    assert not out.exists()


@pytest.mark.skipif(not SMALL.exists(), reason="shared flight logs not present")
def test_csv_unit_options_on_a_flight_log_are_refused():
    proc = run_here("fuse", str(SMALL), "--accel-unit", "counts", check=False)
    assert_one_line_error(proc, "--accel-unit counts: the unit options apply to a CSV only",
                          "a flight log records its own units")


def test_a_topic_a_session_does_not_hold_names_its_own_imu():
    proc = run_here("fuse", str(FLIGHT), "--topic", "/imu/data", check=False)
    assert_one_line_error(proc, "flight.mcap: --topic /imu/data: not in this session",
                          "its IMU is /imu/raw (omit --topic)")
    assert "record again" not in proc.stderr
    ok = json.loads(run_here("fuse", str(FLIGHT), "--topic", "/imu/raw", "--json").stdout)
    assert ok["samples"] > 0
    assert_one_line_error(run_here("info", str(FLIGHT), "--imu", "2", check=False),
                          "--imu 2: an imucal session or CSV holds one IMU")


@pytest.mark.parametrize("args, needles", [
    (("--ardupilot-imu", "2"), ("--ardupilot-imu 2", "give --ardupilot or omit")),
    (("--px4-accel-id", "5"), ("--px4-accel-id 5", "give --px4 or omit it")),
    (("--px4-instance", "1", "--px4-gyro-id", "7"),
     ("--px4-instance 1, --px4-gyro-id 7", "omit them")),
])
def test_tempcal_parameter_file_options_without_their_file_are_refused(args, needles):
    assert_one_line_error(run_here("tempcal", str(STATIC), *args, check=False), *needles)
