"""Drift's trend and its 1σ (imucal/algo/trend.py, docs/conventions.md §3.4; session 8 T8-13:
"drift trend, mg per h 3.292" was printed without an uncertainty on a recording whose truth has
no trend)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from imucal.algo.trend import slope_sigma

FS = 100.0
WIN = 100  # 1 s windows
M = 180


def _trials(n_white: float, k_walk: float, trials: int, seed: int):
    """(slope / σ, slope / ordinary least-squares σ) of window means of white noise of density
    ``n_white`` plus a bias random walk ``k_walk``, no trend: the z-scores."""
    rng = np.random.default_rng(seed)
    n = M * WIN
    t = (np.arange(n) / FS).reshape(M, WIN).mean(axis=1)
    xm = t - t.mean()
    parts = []
    for k in range(0, trials, 100):  # 100 records at a time: 14 MB each array
        m = min(100, trials - k)
        y = rng.normal(0, n_white * np.sqrt(FS), (m, n)) \
            + np.cumsum(rng.normal(0, k_walk / np.sqrt(FS), (m, n)), axis=1)
        parts.append(y.reshape(m, M, WIN).mean(axis=2))
    wm = np.concatenate(parts)
    slope = (wm - wm.mean(axis=1, keepdims=True)) @ xm / (xm @ xm)
    v = 0.5 * np.mean(np.diff(wm, axis=1) ** 2, axis=1)
    sigma = np.array([slope_sigma(t, np.array([vi]), np.array([k_walk]))[0] for vi in v])
    res = wm - wm.mean(axis=1, keepdims=True) - np.outer(slope, xm)
    ols = np.sqrt(np.sum(res ** 2, axis=1) / (M - 2) / (xm @ xm))
    return slope / sigma, slope / ols


@pytest.mark.parametrize("n_white, k_walk", [(4e-3, 0.0), (4e-3, 5e-4), (4e-3, 5e-3),
                                             (1e-4, 1e-3)])
def test_the_trends_sigma_covers_68_percent_of_trendless_records(n_white, k_walk):
    """White noise, a random walk, both: with no trend the slope lies within its σ in 68 % of
    1500 simulated records (±4 %) and its z-score's spread is 1 (±6 %)."""
    z, _ = _trials(n_white, k_walk, 1500, 1)
    assert abs(np.mean(np.abs(z) < 1) - 0.683) < 0.04, np.mean(np.abs(z) < 1)
    assert abs(np.std(z) - 1) < 0.06, np.std(z)


def test_the_residuals_scatter_underrates_a_random_walks_trend():
    """Why the σ comes from the noise model: the ordinary least-squares σ (from the residuals)
    puts far fewer than 68 % of a random walk's trendless records within 1σ."""
    _, z_ols = _trials(4e-3, 5e-3, 1000, 2)
    assert np.mean(np.abs(z_ols) < 1) < 0.3


def test_drift_trend_of_trendless_simulated_recordings_within_its_sigma(tmp_path):
    """Simulated still recordings (180 s, seeds 1–8; the truth: white noise and a bias random
    walk, no trend): drift's trends lie within 1σ on 75 % of the 48 axes (55–90 % allowed),
    within 2σ on all but at most 2; the sample log's accelerometer trend (3.292 mg/h on x)
    has σ at least the white noise's alone (≈ 2.1 mg/h over 180 s)."""
    from imucal.analysis.drift import drift
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    z = []
    for seed in range(1, 9):
        p = tmp_path / f"s{seed}.mcap"
        simulate(SimSettings(scenario="static", seed=seed, duration_s=180.0)).write(p)
        r = drift(load_imu(p))
        for s in ("accel", "gyro"):
            sd = r.sensors[s]
            z.append(sd.trend_per_hour / sd.trend_sigma_per_hour)
    z = np.abs(np.concatenate(z))
    assert 0.55 <= np.mean(z < 1) <= 0.9, z
    assert np.sum(z >= 2) <= 2, z
    r = drift(load_imu(ROOT / "sample_logs" / "static.mcap"))
    a = r.sensors["accel"]
    mg = 1e3 / 9.80665
    assert abs(a.trend_per_hour[0] * mg - 3.292) < 0.001
    assert np.all(a.trend_sigma_per_hour * mg > 2.0)
    assert np.all(np.abs(a.trend_per_hour) < 2 * a.trend_sigma_per_hour)
    sig = r.to_json()["accel"]["drift_trend_sigma_per_hour"]
    assert np.allclose(sig, a.trend_sigma_per_hour)
