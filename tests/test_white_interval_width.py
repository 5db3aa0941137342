"""The white-noise density's 68 % interval is as wide as the estimate's spread over simulated
truth (finding T9-15), on 300-s records past the DLPF.

The interval's variance was scaled by the fit's χ² per degree of freedom where above 1. On
curves the model follows exactly that χ² averages 1.21 (not 1: the fit weighs the points by
their own variance, not the τ correlation n − p assumes), so a white-dominated axis got an
interval ≈ 12 % too wide: white noise through the DLPF, 300 s at 100 Hz, 600 axes: coverage
0.72 / 0.70 (accel / gyro densities), the spread of N̂/N 0.0131 against a mean half-width of
0.0143. Without the factor: 0.66 / 0.70, (N̂² − N²)/σ of standard deviation 1.01 / 0.98.

The noise is made as the simulator makes it (white and a bias random walk at 1 kHz, the
second-order DLPF, every tenth sample) and fitted as ``drift`` fits it (from 1/bandwidth, the
bias instability trusted to a tenth of the record), so each axis costs one fit, not a session.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from imucal.algo import allan
from imucal.algo.noise_model import NoiseFitSettings, fit_noise
from imucal.analysis.drift import fit_start
from imucal.analysis.drift_settings import dlpf_bandwidth_hz
from imucal.sim.sensor_model import DEFAULT_NOISE

INTERNAL_HZ, STEP, SECONDS = 1000.0, 10, 300.0
SEEDS = range(40)
"""40 records × 3 axes of the accelerometer's densities (white-dominated: its random walk
meets the white line at ≈ 70 s)."""


def _density_through(sos: np.ndarray, density: float) -> float:
    """The white density the decimated output carries (the simulator's effective_noise)."""
    rate = INTERNAL_HZ / STEP
    f = np.abs(np.arange(-(STEP // 2) - 1, STEP // 2 + 2)) * rate
    _, h = signal.sosfreqz(sos, worN=f[f < INTERNAL_HZ / 2], fs=INTERNAL_HZ)
    return density * math.sqrt(float(np.sum(np.abs(h) ** 2)))


def test_the_white_interval_is_as_wide_as_the_estimates_spread():
    white, walk = DEFAULT_NOISE.accel_noise_density, DEFAULT_NOISE.accel_random_walk
    sos = signal.butter(2, 44.0 / (INTERNAL_HZ / 2), output="sos")  # DLPF_CFG 3's accel
    truth = _density_through(sos, white)
    rate = INTERNAL_HZ / STEP
    n_int = int(SECONDS * INTERNAL_HZ)
    ratios, half, hits = [], [], []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        x = rng.standard_normal((n_int, 3)) * white * math.sqrt(INTERNAL_HZ)
        x += np.cumsum(rng.standard_normal((n_int, 3)) * walk / math.sqrt(INTERNAL_HZ), axis=0)
        y = signal.sosfilt(sos, x, axis=0)[::STEP]
        r = allan.oadev_grids([y], rate, [allan.tau_grid(len(y), rate, "log", 10)])[0]
        start = fit_start(r.tau, r.adev, r.edf, dlpf_bandwidth_hz(3), "dlpf_cfg")
        nfs = NoiseFitSettings(tau_min_s=start.tau_min_s, tau_trust_s=SECONDS / 10)
        for c in range(3):
            w = fit_noise(r.tau, r.adev[:, c], r.edf[:, c], nfs).terms["white"]
            assert w.value is not None and w.ci is not None
            ratios.append(w.value / truth)
            half.append((w.ci[1] - w.ci[0]) / 2 / truth)
            hits.append(w.ci[0] <= truth <= w.ci[1])
    ratios_a = np.array(ratios)
    spread = float(np.std(ratios_a, ddof=1))
    # 120 axes: the spread's own sampling error is 1/√240 ≈ 6.5 %; before 1.12-1.14 × the
    # spread, now ≈ 1.0
    width = float(np.mean(half)) / spread
    assert 0.88 < width < 1.08, (width, spread, np.mean(half))
    # a 68.3 % interval holds the truth on 0.60…0.77 of 120 axes nineteen times in twenty
    assert 0.58 <= float(np.mean(hits)) <= 0.78, np.mean(hits)
    assert abs(float(np.mean(ratios_a)) - 1.0) < 2.5 * spread / math.sqrt(len(ratios_a))
