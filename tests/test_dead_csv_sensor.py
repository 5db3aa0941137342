"""A CSV sensor whose three columns hold one value on every row is not measuring (finding
T10-7): an accelerometer of exactly 0 (an MPU-6050 left asleep) is refused as such, not as a
unit mismatch; a gyro of one value, or an accelerometer stuck at a non-zero one, is warned."""

from __future__ import annotations

import pytest
from conftest import ROOT, assert_one_line_error, run_here

SAMPLES = ROOT / "sample_logs"


# ------------------------------------------------------------ a CSV whose sensor reads one value
@pytest.fixture(scope="module")
def still_csv(tmp_path_factory):
    out = tmp_path_factory.mktemp("dead") / "still.csv"
    run_here("export", SAMPLES / "static.mcap", "-o", out)
    return out


def _zeroed(src, out, cols, value=0.0):
    import pandas as pd

    d = pd.read_csv(src)
    d[cols] = value
    d.to_csv(out, index=False)
    return out


@pytest.mark.parametrize("args", [("fuse",), ("calibrate", "--accel-unit", "g"), ("drift",)])
def test_a_csv_accelerometer_reading_zero_is_refused_as_not_measuring(tmp_path, still_csv, args):
    """Finding T10-7: it was refused as 'the file's unit does not match --accel-unit mps2', a
    fix no unit makes true; the MPU-6050 powers up asleep and reads 0."""
    f = _zeroed(still_csv, tmp_path / "zacc.csv", ["ax", "ay", "az"])
    proc = run_here(args[0], f, *args[1:], check=False)
    assert_one_line_error(proc, f"{f}: the accelerometer reads exactly 0 on all 17,927 samples",
                          "PWR_MGMT_1 (0x6B) = 0x40", "not measuring")
    assert "unit does not match" not in proc.stderr and proc.returncode == 2


def test_a_csv_accelerometer_stuck_at_one_value_is_warned(tmp_path, still_csv):
    f = _zeroed(still_csv, tmp_path / "stuck.csv", ["ax", "ay", "az"], 9.81)  # 1 g, never moving
    proc = run_here("info", f)
    assert "stuck.csv: the accelerometer reads one value on all 17,927 samples" in proc.stderr
    assert "a stuck I2C bus" in proc.stderr


@pytest.mark.parametrize("command", ["fuse", "drift", "info"])
def test_a_csv_gyro_reading_zero_is_warned(tmp_path, still_csv, command):
    """A zero gyro was fused and characterised without a word (bias [0, 0, 0] ± 0.017 deg/s,
    noise density null); its accelerometer is still analysed."""
    f = _zeroed(still_csv, tmp_path / "zgyro.csv", ["gx", "gy", "gz"])
    proc = run_here(command, f, "--json")
    said = f"{f.name}: the gyro reads exactly 0 on all 17,927 samples"
    assert said in proc.stderr and "not measuring" in proc.stderr, proc.stderr
    import json

    assert any(said in w for w in json.loads(proc.stdout)["warnings"])


def test_no_doubt_about_an_exported_csv(still_csv):
    from imucal.io.load import dead_sensors, load_imu

    assert dead_sensors(load_imu(still_csv)) == []
