"""Every command that reads a flight log names the source (and instance) its figures are of, in
its human output and as the JSON's `log_source` (docs/flight-logs.md, "Sources and the choice
among them"), worded as `info`'s `source` row and `import`'s summary: `ArduPilot
DataFlash:IMU2[1]`. Before, fuse, calibrate and drift said nothing of it: a user could not
tell IMU from IMU2, or PX4's sensor_combined from a sensor_accel instance."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here
from test_logs import DF_FORMATS, _df_file

FLIGHT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "flight_logs"
needs_data = pytest.mark.skipif(not (FLIGHT / "test.BIN").is_file(),
                                reason="shared flight logs not present")


@needs_data
@pytest.mark.parametrize(("imu", "label"), [(None, "IMU[0]"), ("1", "IMU2[1]")])
def test_fuse_names_the_dataflash_instance(imu, label):
    args = ["fuse", FLIGHT / "test.BIN"] + ([] if imu is None else ["--imu", imu])
    said = run_here(*args).stdout
    assert f"  source: ArduPilot DataFlash:{label} (the log holds 2 IMU sources" in said
    obj = json.loads(run_here(*args, "--json").stdout)
    assert obj["log_source"] == f"ArduPilot DataFlash:{label}"
    # the same words as info's (what the user looks up the source in)
    info = json.loads(run_here("info", *args[1:], "--json").stdout)
    assert info["source"] == obj["log_source"]


@needs_data
def test_drift_and_its_kalibr_note_name_the_ulog_source(tmp_path):
    log = FLIGHT / "sample_log_small.ulg"
    said = run_here("drift", log).stdout
    assert "  source: PX4 ULog:sensor_combined (the log holds 4 IMU sources" in said
    obj = json.loads(run_here("drift", log, "--json", "--kalibr", tmp_path / "k.yaml").stdout)
    assert obj["log_source"] == "PX4 ULog:sensor_combined"
    assert obj["source"] == "sample_log_small.ulg"  # the key as before: the input's name
    assert "from sample_log_small.ulg (PX4 ULog:sensor_combined)" in \
        (tmp_path / "k.yaml").read_text()


def test_a_session_has_no_log_source(flight_session):
    said = run_here("fuse", flight_session).stdout
    assert "source:" not in said
    assert json.loads(run_here("fuse", flight_session, "--json").stdout)["log_source"] is None


def _two_imu_log(path: Path, session: Path) -> None:
    """The simulated multi-position session as an ArduPilot log of two IMUs: instance 0 a copy
    turned by 90° about z (another board's mounting), instance 1 the session's samples (FRD:
    x, −y, −z)."""
    from imucal.io.load import load_imu

    d = load_imu(session)
    frd = np.array([1.0, -1.0, -1.0])
    acc, gyr = d.accel * frd, d.gyro * frd
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    recs = []
    for k in range(d.n):
        t = 1_000_000 + int(round(d.t[k] * 1e6))
        for inst, a, g in ((0, turned @ acc[k], turned @ gyr[k]), (1, acc[k], gyr[k])):
            recs.append(("IMU", (t, inst, *g, *a, 0, 0, 30.0, 1, 1, 100, 100)))
    _df_file(path, {"IMU": DF_FORMATS["IMU"]}, recs)


def test_calibrate_names_the_instance_in_its_output_and_file(tmp_path, multi_session):
    log = tmp_path / "two.bin"
    _two_imu_log(log, multi_session)
    cal = tmp_path / "cal.json"
    said = run_here("calibrate", log, "--imu", "1", "-o", cal).stdout
    assert "  source: ArduPilot DataFlash:IMU[1] (the log holds 2 IMU sources" in said
    assert json.loads(cal.read_text())["log_source"] == "ArduPilot DataFlash:IMU[1]"
    obj = json.loads(run_here("calibrate", log, "--json").stdout)
    assert obj["log_source"] == "ArduPilot DataFlash:IMU[0]"
