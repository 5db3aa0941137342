"""VQF on a recording with no rest (session 4, T18): offline VQF's bias estimate stays inside
its ±2 deg/s, so the at-the-limit warning never fired, yet the uncalibrated board's bias is
[-5.2, 18.8, 17.2] deg/s and the attitude 23° off with no word; it gets the no-rest warning the
quaternion filter and the smoother give."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from conftest import ROOT, run_here

from imucal.io.imu_csv import write_imu_csv, write_reference_csv
from imucal.io.load import load_imu

FLIGHT = ROOT / "sample_logs" / "flight.mcap"
NO_REST = "no rest in the recording to learn the gyro bias from"


@pytest.fixture(scope="module")
def norest(tmp_path_factory):
    """The shipped flight's t = 5.5 … 17.0 s (the tester's rows 1100 … 3400): it moves
    throughout, and its board is uncalibrated."""
    data = load_imu(FLIGHT)
    a, b = 1098, 3399
    out = tmp_path_factory.mktemp("norest")
    path, ref = out / "norest.csv", out / "norest.ref.csv"
    write_imu_csv(path, dataclasses.replace(data, t=data.t[a:b] - data.t[a],
                                            accel=data.accel[a:b], gyro=data.gyro[a:b],
                                            temp=data.temp[a:b]))
    write_reference_csv(ref, data.t[a:b] - data.t[a], data.truth_q[a:b])
    return path, ref


def test_offline_vqf_without_rest_is_warned(norest):
    path, ref = norest
    out = json.loads(run_here("fuse", path, "--method", "vqf-offline", "--reference", ref,
                              "--json").stdout)
    assert out["inclination_rmse_deg"] > 10  # 23.3°: the warning is about a real error
    w = [x for x in out["warnings"] if NO_REST in x]
    assert len(w) == 1 and w[0].startswith("vqf-offline: ") and "±20 deg/s" in w[0], out
    # VQF's own σ (biasSigma) widened by the bias an uncalibrated board may have (±20 deg/s
    # uniform: 20/√3 = 11.5 deg/s), as the quaternion filter's and the smoother's are
    assert "(its σ says so)" in w[0]
    assert min(out["gyro_bias"]["final_sigma"]) > math.radians(20.0) / math.sqrt(3.0)
    # online VQF's estimate sits at its limit: that warning, not a second one
    out = json.loads(run_here("fuse", path, "--method", "vqf", "--reference", ref,
                              "--json").stdout)
    assert any("sits at its limit of ±2 deg/s" in x for x in out["warnings"])
    assert not any(NO_REST in x for x in out["warnings"])


def test_vqf_with_a_still_start_is_not_warned():
    for method in ("vqf", "vqf-offline"):
        out = json.loads(run_here("fuse", FLIGHT, "--method", method, "--json").stdout)
        assert not any(NO_REST in x for x in out["warnings"]), out["warnings"]
        assert out["inclination_rmse_deg"] < 3.0
