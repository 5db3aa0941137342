"""Small consistency points a tester found (F15, F17): what the help says is what the option
does, a refusal names the value that works, a list that stops short says so, a source too slow
for the method is warned."""

from __future__ import annotations

import json

import pytest
from conftest import SHARED_DATA, run_here

LOGS = SHARED_DATA / "flight_logs"
TAGGED = LOGS / "sample_logging_tagged_and_default_params.ulg"
SMALL = LOGS / "sample_log_small.ulg"
needs_logs = pytest.mark.skipif(not LOGS.exists(), reason="shared flight logs not present")


@needs_logs
def test_info_says_when_its_gap_list_stops_short():
    info = json.loads(run_here("info", TAGGED, "--json").stdout)
    assert info["gap_count"] > 100 and len(info["gaps"]) == 100 and info["gaps_truncated"]
    info = json.loads(run_here("info", SMALL, "--json").stdout)
    assert info["gaps_truncated"] is False and len(info["gaps"]) == info["gap_count"]


@needs_logs
def test_drift_names_the_window_that_fits():
    proc = run_here("drift", TAGGED, check=False)
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert "the longest holds" in line and "give --window" in line
    fits = line.split("give --window ")[1].split()[0].replace(",", "")
    assert run_here("drift", TAGGED, "--window", fits, "--json").returncode == 0
    assert run_here("drift", TAGGED, "--window", str(int(fits) + 1), check=False).returncode == 2


def test_calibrate_help_says_what_calibration_is_for():
    out = " ".join(run_here("calibrate", "--help").stdout.split())
    assert "--method preflight: the calibration whose gyro bias" in out.replace("│ ", "")


@needs_logs
def test_fuse_warns_of_a_source_slower_than_the_chip_runs():
    out = json.loads(run_here("fuse", SMALL, "--topic", "sensor_accel", "--imu", "1",
                             "--json").stdout)
    assert out["rate_hz"] < 3.9 and any("below the slowest" in w for w in out["warnings"])
    out = json.loads(run_here("fuse", SMALL, "--json").stdout)
    assert not any("below the slowest" in w for w in out["warnings"])


@needs_logs
def test_import_warns_of_temperatures_the_encoding_cannot_hold(tmp_path):
    import dataclasses

    import numpy as np

    from imucal.logs import read_log
    from imucal.logs.import_session import import_log
    from imucal.session.reader import read_session

    data = read_log(SMALL)
    assert data.temp is not None
    hot = dataclasses.replace(data, temp=np.full(data.n, 150.0))
    res = import_log(hot, tmp_path / "hot.mcap")
    assert any("temperatures outside" in w and "132.9" in w for w in res.warnings)
    assert "temperatures outside" in read_session(tmp_path / "hot.mcap").metadata[
        "imucal.import"]["warnings"]
    res = import_log(data, tmp_path / "ok.mcap")
    assert res.warnings == []


@needs_logs
def test_import_names_a_clamp_of_either_sensor_and_does_not_call_it_rounding(tmp_path):
    """Session 7 T7-12: a crash logged by a ±32 g / ±4000 deg/s IMU — 10 samples at 25 g and 40
    at 3000 deg/s — stored at ±16 g / ±2000 deg/s: both clamps warned and recorded, and the
    summary's "rounding ≤ 88 m/s²" is the clamp's change, said as such; the rounding of the
    values the ranges hold stays within half a count."""
    import dataclasses
    import math

    from imucal import mpu6050
    from imucal.logs import read_log
    from imucal.logs.import_session import import_log
    from imucal.session.reader import read_session

    data = read_log(SMALL)
    accel, gyro = data.accel.copy(), data.gyro.copy()
    accel[100:110, 0] = 25 * 9.80665
    gyro[200:240, 2] = math.radians(3000.0)
    res = import_log(dataclasses.replace(data, accel=accel, gyro=gyro), tmp_path / "crash.mcap")
    sa, sg = mpu6050.accel_scale(16), mpu6050.gyro_scale(2000)
    assert (res.accel_range_g, res.gyro_range_dps) == (16, 2000)
    assert any(w.startswith("10 accelerometer samples beyond ±156.9 m/s²") for w in res.warnings)
    assert any(w.startswith("40 gyro samples beyond ±34.87 rad/s") for w in res.warnings)
    clamp_a, clamp_g = 25 * 9.80665 - 32767 * sa, math.radians(3000.0) - 32767 * sg
    assert res.clamp == pytest.approx((clamp_a, clamp_g), rel=1e-9)
    assert res.rounding[0] <= sa / 2 + 1e-12 and res.rounding[1] <= sg / 2 + 1e-12
    assert res.max_error_accel_mps2 == pytest.approx(clamp_a)  # the largest change, as before
    meta = read_session(tmp_path / "crash.mcap").metadata["imucal.import"]
    assert f"clamped: largest change {clamp_a:.3g} m/s², {clamp_g:.3g} rad/s" in meta["quantisation"]
    assert "accelerometer samples beyond" in meta["warnings"]
    assert "gyro samples beyond" in meta["warnings"]
    from imucal.logs.import_session import changes_text

    summary = changes_text(res.rounding, res.clamp, ".2g", "rounding ≤ ")  # the CLI's words
    assert summary.startswith("rounding ≤ ") and summary.endswith(
        f"; clamped: largest change {clamp_a:.2g} m/s², {clamp_g:.2g} rad/s")
    plain = import_log(data, tmp_path / "ok.mcap")
    assert plain.clamp == (None, None) and plain.rounding[0] == plain.max_error_accel_mps2
    assert "clamped" not in read_session(tmp_path / "ok.mcap").metadata["imucal.import"][
        "quantisation"]
