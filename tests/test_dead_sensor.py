"""A sensor that is not measuring (unpowered, a stuck I2C bus, another device at its address)
gives the same counts in every sample: a session of them is warned, like a wrong range
(tester's F4: all-zero samples went through drift with mean 0, std 0 and no word)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here

from imucal.io.load import dead_sensor_doubt
from imucal.session.reader import read_session
from imucal.session.writer import write_session

SAMPLES = ROOT / "sample_logs"


def _with_raw(tmp_path, fill) -> object:
    session = read_session(SAMPLES / "static.mcap")
    raw = session.raw.copy()
    fill(raw)
    path = tmp_path / "dead.mcap"
    write_session(path, dataclasses.replace(session, raw=raw))
    return path


@pytest.mark.parametrize(("fill", "needle"), [
    (lambda r: r.__setitem__(np.s_[:, [0, 1, 2, 4, 5, 6]], 0), "accelerometer and the gyro"),
    (lambda r: r.__setitem__(np.s_[:, 4:7], -1), "the gyro read the same counts"),
    (lambda r: r.__setitem__(np.s_[:, 0:3], 0), "the accelerometer read the same counts"),
])
def test_constant_counts_are_warned(tmp_path, fill, needle):
    path = _with_raw(tmp_path, fill)
    proc = run_here("drift", path, "--json", check=False)
    assert needle in proc.stderr and "not measuring" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("name", ["flight.mcap", "static.mcap", "six_position.mcap",
                                  "multi_position.mcap"])
def test_no_doubt_about_the_sample_logs(name):
    assert dead_sensor_doubt(read_session(SAMPLES / name)) is None


FUSE_METHODS = ["gyro", "accel", "complementary", "compensation", "quaternion", "vqf",
                "vqf-offline", "smoother"]


@pytest.fixture(scope="module")
def dead_accel_sessions(tmp_path_factory):
    """static.mcap with the accelerometer at 0 counts on every sample: with the gyro also 0 (an
    MPU-6050 left asleep) and with its gyro kept (tester10's T10-8)."""
    tmp = tmp_path_factory.mktemp("dead_accel")
    session = read_session(SAMPLES / "static.mcap")
    paths = {}
    for name, cols in (("asleep", [0, 1, 2, 4, 5, 6]), ("accel", [0, 1, 2])):
        raw = session.raw.copy()
        raw[:, cols] = 0
        paths[name] = tmp / f"{name}.mcap"
        write_session(paths[name], dataclasses.replace(session, raw=raw))
    return paths


@pytest.mark.parametrize("which", ["asleep", "accel"])
@pytest.mark.parametrize("method", FUSE_METHODS)
def test_fuse_refuses_a_dead_accelerometer(dead_accel_sessions, which, method):
    """Every method refuses alike (one check in the library, not per method): before, quaternion
    raised ZeroDivisionError, the smoother LinAlgError, and the other six returned a level
    "attitude" with exit 0."""
    proc = run_here("fuse", dead_accel_sessions[which], "--method", method, check=False)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    error = [line for line in proc.stderr.splitlines() if line.startswith("imucal: error:")]
    assert len(error) == 1, proc.stderr
    assert "accelerometer reads the same value on every sample" in error[0]
    assert "PWR_MGMT_1" in error[0] and "internal error" not in proc.stderr
    assert proc.stdout == ""


def test_api_fuse_refuses_a_dead_accelerometer(dead_accel_sessions):
    import imucal
    from imucal.errors import ImucalError

    with pytest.raises(ImucalError, match="the same value on every sample"):
        imucal.fuse(dead_accel_sessions["asleep"], "quaternion")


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
    from imucal.io.load import dead_csv_sensors, load_imu

    assert dead_csv_sensors(load_imu(still_csv)) == []
