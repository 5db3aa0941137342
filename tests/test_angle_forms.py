"""The angle forms warn outside the attitudes they hold at (tester's F20: on BROAD's fast
rotations compensation --form euler scored 44° and complementary 9.5°, with no warning, while
the vector and quaternion methods scored 0.6-0.9°)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA

from imucal.analysis.fuse import euler_form_warning, fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.imu_data import ImuData
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth

TRIAL = SHARED_DATA / "broad" / "06_undisturbed_fast_rotation_A.mat"


@pytest.mark.skipif(not TRIAL.exists(), reason="BROAD not present")
def test_broad_fast_rotation_is_warned_for_the_angle_forms_only():
    import scipy.io as sio

    m = sio.loadmat(TRIAL)
    fs = float(m["sampling_rate"].item())
    n = len(m["imu_acc"])
    data = ImuData(t=np.arange(n) / fs, accel=np.ascontiguousarray(m["imu_acc"]),
                   gyro=np.ascontiguousarray(m["imu_gyr"]), temp=None, rate_hz=fs,
                   source="broad", name=TRIAL.stem)
    q_true = np.asarray(m["opt_quat"], float)
    for method, kw in (("complementary", {}), ("compensation", {"form": "euler"}),
                       ("gyro", {"kinematics": "euler"})):
        r = fuse(data, fuse_settings(method, **kw))
        assert any("outside what" in w for w in r.warnings), (method, r.warnings)
    r = fuse(data, fuse_settings("compensation", form="euler"))
    rv = fuse(data, fuse_settings("compensation"))
    # the warning is deserved: the Euler form is far off where the vector form holds
    assert inclination_rmse_deg(r.q, q_true) > 5 * inclination_rmse_deg(rv.q, q_true)
    for method in ("quaternion", "vqf", "smoother"):
        assert euler_form_warning(data, fuse_settings(method)) is None
    assert euler_form_warning(data, fuse_settings("compensation")) is None


def test_a_level_recording_is_not_warned(tmp_path):
    path = tmp_path / "still.mcap"
    simulate(SimSettings(scenario="static", seed=2, duration_s=20.0)).write(path)
    data = calibrated_with_truth(path)[0]
    for method, kw in (("complementary", {}), ("compensation", {"form": "euler"}),
                       ("gyro", {"kinematics": "euler"})):
        assert euler_form_warning(data, fuse_settings(method, **kw)) is None
