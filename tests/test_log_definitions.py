"""Damage to a flight log's definitions (tester3 F6–F8): a ULog format definition or a
DataFlash FMT record with a flipped bit loses the records it describes. The source it held is
named as lost, with what is read instead; a file left without IMU data says it is damaged
(docs/flight-logs.md, "Damaged logs"). The damaged files are made in tmp_path from the shared
logs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import SHARED_DATA, assert_one_line_error, run_cli

FLIGHT = SHARED_DATA / "flight_logs"
needs_data = pytest.mark.skipif(not (FLIGHT / "test.BIN").exists(),
                                reason="shared flight logs not present")


def _edited(tmp_path: Path, src: str, name: str, edit) -> Path:
    b = bytearray((FLIGHT / src).read_bytes())
    edit(b)
    out = tmp_path / name
    out.write_bytes(bytes(b))
    return out


def _name_flip(b: bytearray) -> None:
    i = b.find(b"sensor_combined:")
    b[b.find(b"gyro_rad", i)] ^= 0x20  # 'gyro_rad' -> 'Gyro_rad' in the format definition


def _type_flip(b: bytearray) -> None:
    i = b.find(b"sensor_combined:")
    b[b.rfind(b"float[3]", i, b.find(b"gyro_rad", i))] ^= 0x01  # 'float[3]' -> 'gloat[3]'


def _imu_fmt_flip(b: bytearray) -> None:
    b[b.find(b"IMU\x00") + 5] ^= 1  # IMU's format 'Qffffff…' -> 'Qgfffff…'


@needs_data
def test_a_damaged_field_name_skips_the_topic_and_names_it(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "nameflip.ulg", _name_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages" in lost[0], out["log"]["warnings"]
    assert "no gyro_rad[3] field" in lost[0] and "reading sensor_accel+sensor_gyro[0]" in lost[0]
    assert lost[0] in proc.stderr
    # the other sources stay readable, by name too
    out = json.loads(run_cli("info", path, "--topic", "sensor_accel", "--imu", "1",
                             "--json").stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[1]" and out["samples"] == 6
    assert_one_line_error(run_cli("fuse", path, "--topic", "sensor_combined", check=False),
                          "--topic sensor_combined", "cannot be read", "gyro_rad[3]",
                          "sensor_accel+sensor_gyro[0]")


@needs_data
def test_a_damaged_field_type_names_the_source_lost(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "defflip.ulg", _type_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages)" in lost[0], out["log"]["warnings"]
    assert "unknown type 'gloat'" in lost[0] and "field gyro_rad" in lost[0]
    assert "reading sensor_accel+sensor_gyro[0] instead, 6 samples at 1.0 Hz" in lost[0]


@needs_data
def test_a_ulog_that_lost_sync_is_reported_damaged_not_misconfigured(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "lostsync.ulg", lambda b: b.pop(32076))
    proc = run_cli("info", path, check=False)
    assert_one_line_error(proc, "lostsync.ulg", "damaged", "breaks at byte 32079 of 921630",
                          "in the definitions", "could not be attributed")
    assert proc.returncode == 2 and "record again" not in proc.stderr
    # a log that holds no IMU topic keeps its own advice
    head = tmp_path / "head.ulg"
    head.write_bytes((FLIGHT / "sample_log_small.ulg").read_bytes()[:3000])
    assert_one_line_error(run_cli("info", head, check=False), "no IMU data", "record again")


@needs_data
def test_a_damaged_imu_fmt_record_is_named_in_the_source_choice(tmp_path):
    path = _edited(tmp_path, "test.BIN", "fmtflip.BIN", _imu_fmt_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "ArduPilot DataFlash:IMU2[1]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and lost[0].startswith("IMU[0] (45 records, the first at byte "), lost
    assert "'QgfffffIIfBBHH'" in lost[0] and "damaged FMT record" in lost[0]
    assert "reading IMU2[1] instead" in lost[0] and "another sensor than IMU[0]" in lost[0]
    assert lost[0] in proc.stderr
    proc = run_cli("drift", path, "--imu", "0", "--window", "4", check=False)
    assert_one_line_error(proc, "--imu 0", "cannot be read", "IMU[0] (45 records",
                          "IMU2[1] (45 samples")
    assert proc.returncode == 2
