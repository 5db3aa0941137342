"""The quaternion method's final gyro bias ± 1σ against the simulator's truth on raw
(uncalibrated) simulated flights (finding T9-12): the tilt anchors took what the gyro's
scale errors × a sustained rate and the accelerometer's tilt errors (turned with the
sensor's heading) made of two hovers' directions as bias — errors of 5–7σ on these seeds
before; the anchors' measurement variance now holds those errors."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

import imucal
from imucal.sim.simulator import SimSettings, simulate


def _final_z(path) -> np.ndarray:
    d = imucal.load(str(path))
    tp = d.truth_params
    temp = uniform_filter1d(d.temp, max(1, int(5 * d.rate_hz)), mode="nearest")
    truth = np.array(tp["gyro_bias"]) + np.array(tp["gyro_tempco"]) * (
        temp[-1] - tp["temp_ref_c"])
    r = imucal.fuse(d, "quaternion")
    return (np.asarray(r.bias)[-1] - truth) / np.asarray(r.bias_sigma)[-1]


def test_quaternion_final_bias_sigma_covers_raw_flights(tmp_path):
    """Flight seeds 1, 2, 4 and 9 (before: |z| up to 7.6, 5 of 12 axes beyond 2σ; the truth
    leaves out the bias' random walk, ≈ 13 mdeg/s over the flight, and the Earth's rate,
    small beside σ ≈ 25–55 mdeg/s): every axis within 2.5σ, and the σ not inflated to cover
    (the mean z² near 1: before 20)."""
    zs = []
    for seed in (1, 2, 4, 9):
        p = tmp_path / f"f{seed}.mcap"
        simulate(SimSettings(scenario="flight", seed=seed)).write(p)
        zs.append(_final_z(p))
    z = np.concatenate(zs)
    assert np.all(np.abs(z) < 2.5), np.round(z, 2)
    assert 0.25 < float(np.mean(z ** 2)) < 2.0, np.round(z, 2)
