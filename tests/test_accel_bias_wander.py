"""The accelerometer bias' 1σ includes its random walk during the capture (finding T9-11;
imucal.algo.multi_position.bias_wander): on the README's multi-position capture (the simulator's
default 1e-4 m/s²/√s bias random walk, a warm-up the 9-parameter fit with a temperature slope
follows) the errors against the simulated truth, taken where the calibration holds its bias
(``reference_temperature_c``, as bench/bench_calibration.py's coverage), were up to 14σ with 44 %
of the axes within 2σ (22 % within 1σ); with the random walk in the 1σ, 94 % within 2σ (72 %
within 1σ) and at most 3.5σ on these six and six more seeds."""

from __future__ import annotations

import numpy as np
import pytest

SEEDS = (11, 12, 13, 14, 15, 16)  # the finding's captures


@pytest.fixture(scope="module")
def z_scores(tmp_path_factory) -> np.ndarray:
    from imucal.analysis.calibrate import calibrate
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    d = tmp_path_factory.mktemp("wander")
    zs = []
    for seed in SEEDS:
        p = d / f"m{seed}.mcap"
        simulate(SimSettings(scenario="multi-position", seed=seed)).write(p)
        data = load_imu(p)
        r = calibrate(data)
        tp = data.truth_params
        truth = (np.array(tp["accel_bias"]) + np.array(tp["accel_tempco"])
                 * (r.reference_temperature_c - tp["temp_ref_c"]))
        zs.append((r.accel_bias - truth) / r.accel_sigma[:3])
    return np.abs(np.concatenate(zs))


def test_the_accel_bias_sigma_covers_the_random_walk(z_scores):
    assert len(z_scores) == 18
    assert z_scores.max() < 5.0  # was 14.2
    assert np.mean(z_scores < 2) >= 0.7  # was 0.44
    assert np.mean(z_scores < 1) >= 0.5  # was 0.22


def _synthetic(seed: int, q2: float):
    """30 poses in random orientations, 20 s apart, 500 samples of 0.04 m/s² noise each, the
    bias walking at rate q² (m²/s³) from 0 at t = 0: (fit, stats, times, true bias)."""
    from imucal.algo import multi_position as mp

    ups = np.random.default_rng(3).standard_normal((30, 3))
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    r = np.random.default_rng(seed)
    t = np.arange(30) * 20.0 + 10.0
    steps = r.standard_normal((30, 3)) * np.sqrt(q2 * np.diff(t, prepend=0.0))[:, None]
    bias = np.array([0.1, -0.05, 0.2])
    poses = [9.80665 * u + bias + w + r.standard_normal((500, 3)) * 0.04
             for u, w in zip(ups, np.cumsum(steps, axis=0), strict=True)]
    stats = mp.pose_stats(poses)
    return mp.fit_pose_stats(stats, 9.80665, model=9), stats, t, bias


def test_a_known_walk_is_covered_and_no_walk_adds_little():
    """Simulated pose means with a walk of rate 1e-7 m²/s³ (20 seeds × 3 axes): the fit's own
    1σ covers 42 % of the bias errors within 2σ (25 % within 1σ), with the walk's share 98 %
    (80 %), q² found at 1.25e-7 (median); without a walk the estimate of q² is 6–12e-9, what
    30 poses cannot exclude, a tenth of that."""
    from imucal.algo import multi_position as mp

    z_fit, z_all, q_hat = [], [], []
    for seed in range(20):
        fit, stats, t, bias = _synthetic(seed, 1e-7)
        add, q2 = mp.bias_wander(fit, stats, 9.80665, t)
        err = fit.bias - bias
        z_fit.append(err / np.sqrt(np.diag(fit.cov)[:3]))
        z_all.append(err / np.sqrt(np.diag(fit.cov + add)[:3]))
        q_hat.append(q2)
    z_fit_a, z_all_a = np.abs(np.concatenate(z_fit)), np.abs(np.concatenate(z_all))
    assert np.mean(z_fit_a < 2) < 0.6
    assert np.mean(z_all_a < 2) >= 0.9 and np.mean(z_all_a < 1) >= 0.6
    assert 0.5 < np.median(q_hat) / 1e-7 < 2.0
    none = [mp.bias_wander(*_synthetic(seed, 0.0)[:2], 9.80665, _synthetic(seed, 0.0)[2])[1]
            for seed in range(5)]
    assert max(none) < 0.2 * np.median(q_hat)
