"""bench/bench_attitude.py's BROAD gyro-bias truth is the trials' rests (the mean gyro where the
optical rate is ≈ 0), not the median of gyro − optical rate over the trial: checked on a
simulated session whose bias is known, and for what it says of BROAD itself."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth

ROOT = Path(__file__).resolve().parents[1]
BROAD = ROOT.parent / "shared" / "data" / "broad"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_attitude",
                                                  ROOT / "bench" / "bench_attitude.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_rest_truth_is_the_simulators_bias(tmp_path):
    """A simulated flight (its still start before take-off, then manoeuvres) scored as BROAD is:
    at its rest the rests' truth equals the simulator's residual bias to 0.15 mrad/s on every
    axis (the Earth's rate, 0.07 mrad/s, is in the gyro and not in that truth); held after it
    through the flight, it misses the warming sensor's bias by what that moved (≤ 0.5 mrad/s
    here: BROAD's trials end in a rest, between which the truth is interpolated)."""
    bench = _bench()
    p = tmp_path / "f.mcap"
    simulate(SimSettings(scenario="flight", seed=2, duration_s=30.0)).write(p)
    d, truth = calibrated_with_truth(p)
    d = dataclasses.replace(d, temp=None)
    movement = d.t > 5.0  # the take-off at 5 s: the first 5 s are the rest
    est, rest, moved = bench.broad_rest_truth(d, d.truth_q, movement)
    assert rest[:int(4 * d.rate_hz)].mean() > 0.9 and not rest[movement].any()
    assert np.abs(est[rest] - truth[rest]).max() < 0.00015, np.abs(est - truth).max(axis=0)
    assert np.abs(est - truth).max() < 0.0005
    assert moved == 0.0  # one rest: first and last are the same
    # the old truth, the median of gyro − optical rate over the trial, is further off
    from imucal.algo import quaternion as quat

    q = d.truth_q
    w = quat.to_rotvec(quat.multiply(quat.conjugate(q[:-1]), q[1:])) * d.rate_hz
    old = np.median(d.gyro[:-1] - w, axis=0)
    assert np.abs(old - truth[0]).max() > np.abs(est[0] - truth[0]).max()


@pytest.mark.skipif(not BROAD.exists(), reason="../shared/data/broad not present")
def test_broad_rests_agree_from_start_to_end():
    """Every BROAD trial has ≥ 60 s of rest; its first and last rests' mean gyro differ by at
    most 0.6 mrad/s (measured 0.02–0.53), below the old truth's 0.1–1.6 mrad/s uncertainty."""
    bench = _bench()
    for d, q_true, mask in bench.trials():
        est, rest, moved = bench.broad_rest_truth(d, q_true, mask)
        assert rest.sum() / d.rate_hz > 60.0, d.name
        assert moved < 0.0006, (d.name, moved)
        assert est.shape == (d.n, 3) and np.all(np.isfinite(est))


def test_truth_sigma_is_the_truths_error():
    """broad_truth_sigma's 1σ is what the rests' truth misses a random-walk bias by: a still
    gyro (the bias a random walk of 2e-5 rad/s/√s, white noise 2 mrad/s at 100 Hz), rests at
    0–20 s, 50–60 s and 85–100 s of 120 s, 300 draws: the truth's error over its σ has a mean
    square within 0.8–1.3 inside a rest, at a rest's end, between rests and held after the
    last; without the random walk the σ misses it (mean square > 2 between the rests), and
    the consecutive rests' χ²/dof is ≈ 1."""
    from imucal.algo.attitude.offline_bias import bias_trajectory
    from imucal.io.imu_data import ImuData

    bench = _bench()
    rate, n, draws, rw = 100.0, 12000, 300, 2e-5
    t = np.arange(n) / rate
    rest = ((t < 20) | ((t >= 50) & (t < 60)) | ((t >= 85) & (t < 100)))
    rng = np.random.default_rng(7)
    probes = {"inside": 1000, "end": 1999, "between": 3500, "after": 11500}
    z2 = {k: [] for k in probes}
    z2_no_rw, chis = [], []
    for _ in range(draws):
        b = np.cumsum(rng.normal(0.0, rw / np.sqrt(rate), (n, 3)), axis=0)
        gyro = b + rng.normal(0.0, 0.002, (n, 3))
        d = ImuData(t=t, accel=np.tile([0.0, 0.0, 9.81], (n, 1)), gyro=gyro, temp=None,
                    rate_hz=rate, source="test", name="still")
        truth = bias_trajectory(t, gyro, rest, min_samples=int(2 * rate))
        sg, chi2, pairs = bench.broad_truth_sigma(d, rest, rw)
        assert pairs == 2
        chis.append(chi2)
        for k, i in probes.items():
            z2[k].append(((truth[i] - b[i]) / sg[i]) ** 2)
        sg0, _, _ = bench.broad_truth_sigma(d, rest, 1e-9)
        z2_no_rw.append(((truth[probes["between"]] - b[probes["between"]])
                         / sg0[probes["between"]]) ** 2)
    for k in probes:
        assert 0.8 < np.mean(z2[k]) < 1.3, (k, np.mean(z2[k]))
    assert np.mean(z2_no_rw) > 2.0
    assert 0.8 < np.mean(chis) < 1.3, np.mean(chis)


def test_perfect_start_starts_from_the_bias_given(tmp_path):
    """bench_attitude._perfect_start_yaw_deg runs the quaternion method as fuse does but from the
    bias it is given (its mean over the first second, σ 0.02 mrad/s) instead of the still start's
    estimate: its z estimate starts there to 1e-9 rad/s, where fuse's own starts 1 mrad/s away
    (the offset added here; the rest updates then pull it towards the gyro's mean, as they
    would not with the whole bias itself) — if fuse stopped calling run_quaternion_filter by
    that name, the mock would not apply and the "perfect start" figures would be fuse's own."""
    from imucal.algo.attitude.offline_bias import first_rest
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import fuse_settings

    bench = _bench()
    p = tmp_path / "f.mcap"
    simulate(SimSettings(scenario="flight", seed=2, duration_s=20.0)).write(p)
    d, truth = calibrated_with_truth(p)
    fr = first_rest(d.gyro, d.accel, d.t, d.rate_hz)
    assert fr is not None and fr[0] == 0
    wb = truth + np.array([0.0, 0.0, 0.001])
    _, z = bench._perfect_start_yaw_deg(d, d.truth_q, wb, fr)
    z0 = wb[:min(fr[1], int(round(d.rate_hz))), 2].mean()
    assert abs(z[0] - z0) < 1e-9
    own = fuse(d, fuse_settings("quaternion")).bias
    assert own is not None and abs(own[0, 2] - z0) > 0.0008


def _rotation(n: int, fs: float, lag_samples: float):
    """A smooth 3-axis rotation (rates a few rad/s, 0.3–1.7 Hz) sampled at fs: its attitude
    (N×4, from a fine integration) and its rate read lag_samples late (N×3)."""
    from imucal.algo import quaternion as quat

    fine = 10
    t = np.arange(n * fine) / (fs * fine)

    def rate(tt):
        return np.stack([2.0 * np.sin(2 * np.pi * 0.3 * tt), 1.5 * np.sin(2 * np.pi * 1.1 * tt + 1),
                         1.0 * np.sin(2 * np.pi * 1.7 * tt + 2)], axis=1)

    w = rate(t + 0.5 / (fs * fine))  # the step's midpoint rate
    q = np.empty((len(t), 4))
    q[0] = [1.0, 0.0, 0.0, 0.0]
    steps = quat.from_rotvec(w / (fs * fine))
    for k in range(1, len(t)):
        q[k] = quat.multiply(q[k - 1], steps[k - 1])
    q_s = q[::fine]
    return q_s, rate(np.arange(n) / fs - lag_samples / fs)


def test_truth_lag_is_the_gyros_delay():
    """truth_lag_samples finds a gyro read 1.2 samples late against the attitude's central
    difference to the grid's tenth (and 0 for one on time), and aligned_rmse_deg scores an
    attitude one sample late against that truth ≈ 0 at shift −1 where the raw RMSE is not."""
    bench = _bench()
    fs = 100.0
    q, late = _rotation(2000, fs, 1.2)
    assert bench.truth_lag_samples(late, q, fs) == pytest.approx(1.2, abs=0.05)
    _, on_time = _rotation(2000, fs, 0.0)
    assert bench.truth_lag_samples(on_time, q, fs) == pytest.approx(0.0, abs=0.05)
    q_late = np.vstack([q[:1], q[:-1]])  # the attitude of sample k − 1 at k
    mask = np.ones(len(q), bool)
    from imucal.analysis.fuse import inclination_rmse_deg

    raw = inclination_rmse_deg(q_late, q, mask)
    assert raw > 0.5
    assert bench.aligned_rmse_deg(q_late, q, mask, -1.0) < 1e-6
    assert bench.aligned_rmse_deg(q_late, q, mask, 0.0) == pytest.approx(raw, rel=1e-3)
