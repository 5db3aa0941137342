"""A sensor that is not measuring (unpowered, a stuck I2C bus, another device at its address)
gives the same counts in every sample: a session of them is warned, like a wrong range
(tester's F4: all-zero samples went through drift with mean 0, std 0 and no word)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT, run_here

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
