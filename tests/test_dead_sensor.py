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
