"""fuse --method vqf / vqf-offline report VQF's own bias σ (``biasSigma``: its estimate's 1σ in
the worst direction), in the shape the quaternion filter's and the smoother's σ have (N×3, the
value repeated on the three axes; docs/conventions.md §3.5): checked against the vqf package run
side by side, and against the simulator's truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, run_here

from imucal.algo.attitude.offline_bias import initial_bias
from imucal.analysis.fuse import fuse
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth

FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.mark.parametrize("method", ["vqf", "vqf-offline"])
def test_vqf_sigma_is_the_vqf_packages_own(method):
    from vqf import VQF, offlineVQF

    d = load_imu(FLIGHT)
    b = initial_bias(d.gyro, d.accel, d.t, d.rate_hz)
    assert b is not None  # the sample flight starts still
    g = np.ascontiguousarray(d.gyro - b)
    ts = float(np.median(np.diff(d.t)))
    peer = (offlineVQF(g, d.accel, None, ts) if method == "vqf-offline" else
            VQF(ts).updateBatch(g, np.ascontiguousarray(d.accel)))["biasSigma"]
    r = fuse(d, fuse_settings(method))
    assert r.bias_sigma.shape == (d.n, 3)
    for j in range(3):
        assert np.array_equal(r.bias_sigma[:, j], peer)
    rows = np.array([0, 17, 2500, d.n - 1])
    part = fuse(d, fuse_settings(method), bias_rows=rows)
    assert np.array_equal(part.bias_sigma, r.bias_sigma[rows])
    out = json.loads(run_here("fuse", FLIGHT, "--method", method, "--json").stdout)
    gb = out["gyro_bias"]
    assert gb["final_sigma"] == [float(peer[-1])] * 3
    assert len(gb["sigma"]) == len(gb["t_s"]) == len(gb["estimate"])
    assert all(len(set(s)) == 1 and s[0] > 0 for s in gb["sigma"])


def test_vqf_sigma_covers_its_error_on_a_simulated_flight(tmp_path):
    """A calibrated flight (the bias left 0.3 deg/s off): VQF's estimate is within 2σ of the
    truth at every sample after 10 s and on every axis (measured: error ≤ 0.64 mrad/s against
    σ ≈ 2 mrad/s on the 120 s flight of seed 0; on a 1.5 g drone VQF's σ does not cover its
    error — its own figure, reported as it is)."""
    p = tmp_path / "f.mcap"
    simulate(SimSettings(scenario="flight", seed=11, duration_s=40.0)).write(p)
    d, truth = calibrated_with_truth(p)
    sel = d.t > d.t[0] + 10.0
    for method in ("vqf", "vqf-offline"):
        r = fuse(d, fuse_settings(method))
        err = np.abs(r.bias[sel] - truth[sel])
        assert err.max() < 0.005, (method, err.max())
        assert np.all(err <= 2.0 * r.bias_sigma[sel]), (method, err.max(), r.bias_sigma[-1])
        # and it is not vacuous: the σ is VQF's, a few mrad/s, not a catch-all
        assert np.all(r.bias_sigma[-1] < 0.005), r.bias_sigma[-1]
