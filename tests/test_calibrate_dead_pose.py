"""A pose that falls inside a dead stretch (the sensor stopped measuring: all six axes repeat one
sample's values; the loader leaves those samples out, finding T11-6) was lost without calibrate
saying why a pose was missing: `--method six` said only "missing: z down", the default method
"not diverse enough … add poses". Now calibrate names the pose (or the part of it) lost to the
stretch in a warning, and a refusal for too few or too alike poses names the stretch and the pose
to record again (docs/cli.md, calibrate)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import ROOT, run_here

from imucal.analysis.calibrate import calibrate
from imucal.io.load import load_imu
from imucal.session.reader import read_session
from imucal.session.writer import write_session

SIX = ROOT / "sample_logs" / "six_position.mcap"
COLS = [0, 1, 2, 4, 5, 6]


@pytest.fixture(scope="module")
def six():
    return read_session(SIX)


def _captured(tmp_path, session, name: str, a: int | None = None, b: int | None = None):
    """The simulated six-position session as a captured one (a simulation's noise-free poses
    are exempt), rows a … b − 1 repeating row a − 1's six values (a hung bus)."""
    raw = session.raw.copy()
    if a is not None:
        raw[a:b, COLS] = raw[a - 1, COLS]
    path = tmp_path / name
    write_session(path, dataclasses.replace(
        session, raw=raw, truth=None, config=dataclasses.replace(session.config, source="serial")))
    return path


def assert_refused(proc, *needles: str) -> None:
    """Exit 2, the loader's warning of the stretch, then the refusal in one line."""
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 2 and "stopped measuring there" in lines[0], proc.stderr
    assert lines[1].startswith("imucal: error: ") and all(x in lines[1] for x in needles), \
        lines[1]


def test_a_pose_lost_whole_is_named_in_the_refusal(tmp_path, six):
    """The z down pose (rows 2,959 … 3,524) held at row 2,958's values: left out, so the six
    poses are five; both methods refuse, naming the pose and its stretch."""
    a, b = six.pose_rows(six.poses[1])
    assert six.poses[1].label == "z down" and (a, b) == (2959, 3525)
    path = _captured(tmp_path, six, "zdown.mcap", a, b)
    where = "from t = 29.857 s (sample 2,958) to t = 35.570 s (sample 3,524), 5.7 s"
    six_method = run_here("calibrate", path, "--method", "six", "-o", tmp_path / "c.json",
                          check=False)
    assert_refused(six_method, "missing: z down (5 still poses found)",
                          f"the sensor stopped measuring during the z down pose (all its 566 "
                          f"samples, {where}): those samples are left out, record that pose "
                          "again")
    default = run_here("calibrate", path, "-o", tmp_path / "c.json", check=False)
    assert_refused(default, "the 5 poses are not diverse enough",
                          "the sensor stopped measuring during the z down pose (all its 566")
    detector = run_here("calibrate", path, "--no-annotations", "-o", tmp_path / "c.json",
                        check=False)
    assert_refused(detector, "not diverse enough", "the sensor stopped measuring for "
                          f"5.7 s (567 samples {where}; left out): any pose held then is lost — "
                          "record it again")


def test_a_pose_cut_short_is_warned_and_the_rest_calibrates(tmp_path, six):
    """The last 300 rows of the x up pose (3,954 … 4,531) held at row 4,231's: that pose keeps
    277 of its 578 samples, said so, and the accelerometer's bias stays on the simulator's
    truth as closely as the undamaged recording's does."""
    a, b = six.pose_rows(six.poses[2])
    assert six.poses[2].label == "x up" and (a, b) == (3954, 4532)
    path = _captured(tmp_path, six, "xup.mcap", 4232, b)
    data = load_imu(path)
    assert data.n == six.samples - 301 and data.dead_stretches[0].poses == (("the x up pose",
                                                                              301, 578),)
    got = calibrate(data)
    said = [w for w in got.warnings if "dead stretch" in w]
    assert said == ["the x up pose lost 301 of its 578 samples to the sensor's dead stretch from "
                    "t = 42.706 s (sample 4,231) to t = 45.734 s (sample 4,531), 3.0 s (the "
                    "sensor stopped measuring; left out): its other 277 are used"]
    assert [iv.samples for iv in got.intervals if iv.label == "x up"] == [277]
    whole = calibrate(load_imu(_captured(tmp_path, six, "whole.mcap")))
    truth = np.array(six.truth_params["accel_bias"])
    assert np.abs(whole.accel_bias - truth).max() < 0.01
    assert np.abs(got.accel_bias - truth).max() < 0.01
    assert np.abs(got.accel_bias - whole.accel_bias).max() < 0.002  # 0.2 mg
    proc = run_here("calibrate", path, "--no-annotations", "--json", "-o", tmp_path / "c.json")
    warned = json.loads(proc.stdout)["warnings"]
    assert sum(w.startswith("xup.mcap: the accelerometer and gyro read") for w in warned) == 1
    assert any(w.startswith("the 301 samples from t = 42.706 s (sample 4,231) to t = 45.734 s "
                            "(sample 4,531), 3.0 s were left out (the sensor stopped measuring "
                            "there): a pose held then is lost to them, or cut short — the 6 "
                            "still pose(s) found lie outside them") for w in warned), warned


def test_no_dead_stretch_no_word(tmp_path, six):
    got = calibrate(load_imu(_captured(tmp_path, six, "whole.mcap")))
    assert not any("stopped measuring" in w for w in got.warnings)
