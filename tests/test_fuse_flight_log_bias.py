"""A flight log's IMU is calibrated by its flight stack (PX4, ArduPilot) and is no bare
MPU-6050 (finding T10-4): without a rest, fuse said 'an uncalibrated MPU-6050's is up to ±20
deg/s' and sent the user to `imucal calibrate` and --calibration, which do not apply to a log,
and the smoother's bias 1σ was that prior's, 11.547 deg/s, on a log it fits to 0.05° of the
EKF. A flight log's bound is a calibrated board's, 5 deg/s (1σ 5/√3 = 2.887), and the fix
named is a rest before take-off or a method that estimates the bias in flight."""

import json
import math

import pytest
from conftest import SHARED_DATA, run_here

LOGS = SHARED_DATA / "flight_logs"
ULOG = LOGS / "sample_appended_multiple.ulg"
needs_data = pytest.mark.skipif(not ULOG.exists(), reason="shared flight logs not present")


@needs_data
def test_no_rest_in_a_flight_log_names_its_flight_stack_not_an_mpu6050():
    out = json.loads(run_here("fuse", ULOG, "--method", "smoother", "--reference", "log",
                              "--json").stdout)
    said = [w for w in out["warnings"] if "no rest in the recording" in w]
    assert len(said) == 1, out["warnings"]
    assert "calibrated by its flight stack, may still be up to ±5 deg/s" in said[0]
    assert "MPU-6050" not in said[0] and "imucal calibrate" not in said[0]
    assert "record ≥ 1 s still (on the ground before take-off)" in said[0]
    sigma = [math.degrees(s) for s in out["gyro_bias"]["final_sigma"]]
    # the prior's 5/√3 dominates the data's own σ (≈ 0.02 deg/s); before: 11.547
    assert all(abs(s - 5 / math.sqrt(3)) < 0.01 for s in sigma), sigma
    assert out["inclination_rmse_deg"] < 0.1  # against the EKF: the same attitude as before


@needs_data
@pytest.mark.parametrize("method", ["complementary", "vqf"])
def test_no_pre_flight_rest_in_a_flight_log_names_the_in_flight_methods(method):
    out = json.loads(run_here("fuse", ULOG, "--method", method, "--json").stdout)
    said = [w for w in out["warnings"] if "no pre-flight gyro bias was removed" in w]
    assert len(said) == 1, out["warnings"]
    assert said[0].startswith(f"{method}: the log does not start still")
    assert "flight stack's calibration left (up to ±5 deg/s)" in said[0]
    assert "--calibration" not in said[0] and "MPU-6050" not in said[0]
    assert "--method quaternion or smoother" in said[0]
