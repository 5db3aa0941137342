"""One rest finder for every method's pre-flight gyro bias (issue 13's leftovers): the
complementary, compensation, gyro and VQF methods took the mean gyro of the first stretch
:func:`rest_mask` passes, which a slow turn into the still start passes too (a rate ramping
linearly through its window); they now take the first rest that holds one rate
(:func:`first_rest` ``strict``, which the quaternion filter and the smoother start from), and
that rest's rate is also checked to hold one value across it (:func:`holds_one_rate`), which
a gentle ramp within ±2 deg/s of its mean over a second is not. Scored against the simulator's
truth with a slow yaw turn put in front of a simulated flight's still start."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import yaw_drift_deg

from imucal.algo.attitude.offline_bias import first_rest, holds_one_rate, initial_bias
from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth, with_slow_turn


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    p = tmp_path_factory.mktemp("preflight_rest") / "f.mcap"
    simulate(SimSettings(scenario="flight", seed=3, duration_s=40.0)).write(p)
    return calibrated_with_truth(p)  # the bias left 0.3 deg/s off on every axis


def test_holds_one_rate_against_ramps_vibration_and_warming():
    rng = np.random.default_rng(5)
    fs, m = 200.0, 201
    t = np.arange(int(3 * fs)) / fs
    still = rng.normal(0, math.radians(0.05), (len(t), 3)) + math.radians(0.3)
    assert holds_one_rate(still, m, fs)
    ramp = still.copy()
    ramp[:, 2] += math.radians(2.7) * t  # 2.7 deg/s per s: within ±2 deg/s of the mean over 1 s
    assert not holds_one_rate(ramp[:m], m, fs)
    assert not holds_one_rate(ramp, m, fs)
    gentle = still.copy()
    gentle[:, 2] += math.radians(0.3) * t  # 0.3 deg/s per s: 0.6 deg/s across the 2 s between
    assert not holds_one_rate(gentle, m, fs)  # the thirds' centres
    # a drone idling on the ground: 2 deg/s of white noise and an aliased 7 Hz tone of 1.5
    vib = still + rng.normal(0, math.radians(2.0), still.shape) \
        + math.radians(1.5) * np.sin(2 * np.pi * 7.0 * t)[:, None]
    assert holds_one_rate(vib, m, fs)
    # a sensor warming for 10 min: 0.001 deg/s per s is a bias moving, not a turn
    tl = np.arange(int(600 * fs)) / fs
    warm = rng.normal(0, math.radians(0.05), (len(tl), 3)) + math.radians(0.001) * tl[:, None]
    assert holds_one_rate(warm, m, fs)


@pytest.mark.parametrize(("rate_dps", "seconds"), [(8.0, 3.0), (10.0, 2.0), (4.0, 3.0)])
def test_a_slow_turn_at_the_start_is_not_the_pre_flight_rest(flight, rate_dps, seconds):
    """Measured (flights seeds 0–5, drones 0–3 at 1.5 g, 60 s, 20 turns): the old finder's
    pre-flight bias was 13–21 mrad/s off after an 8 deg/s turn falling to 0 over 3 s (4 deg/s
    over 3 s: 13–18), 7–8.5 after 10 deg/s over 2 s; the strict rest without the thirds' test
    75, 38 and 1.6–2.0 (it took the slower ramps' first second); now 0.03–0.15 mrad/s, the still
    start's own (0.04–0.15 without a turn)."""
    d, truth = flight
    dd, tr = with_slow_turn(d, truth, rate_dps, seconds)
    a, b = first_rest(dd.gyro, dd.accel, dd.t, dd.rate_hz, search_s=60.0, strict=True)
    # the stretch rest_mask alone passes starts inside the turn, the rest after it
    old = first_rest(dd.gyro, dd.accel, dd.t, dd.rate_hz, search_s=60.0)
    assert old is not None and dd.t[old[0]] < seconds - 0.5
    old_err = np.abs(dd.gyro[old[0]:old[1]].mean(axis=0) - tr[(old[0] + old[1]) // 2]).max()
    assert old_err > 0.005, old_err  # what it cost: > 5 mrad/s, the whole target
    assert dd.t[a] > seconds - 0.3 - 1e-9, (dd.t[a], seconds)
    b0 = initial_bias(dd.gyro, dd.accel, dd.t, dd.rate_hz)
    assert b0 is not None
    assert np.abs(b0 - tr[(a + b) // 2]).max() < 0.0005, np.abs(b0 - tr[(a + b) // 2])


def test_every_pre_flight_method_with_a_slow_turn_at_the_start_is_as_without(flight):
    """complementary, compensation, gyro, vqf and vqf-offline on the flight with an 8 deg/s turn
    falling to 0 over 3 s before its still start: their inclination and yaw drift are those of
    the flight without it (on this seed's 60 s flight the old finder's bias, 18 mrad/s off,
    gave compensation and gyro 59° of yaw against 0.2°); the quaternion filter, which took the
    turn's first second for its still alignment (bias 116 mrad/s off, yaw 381°), and the
    smoother keep their bias within 5 mrad/s."""
    d, truth = flight
    dd, tr = with_slow_turn(d, truth, 8.0, 3.0)
    after = dd.t >= 3.0
    for m in ("complementary", "compensation", "gyro", "vqf", "vqf-offline"):
        base = fuse(d, fuse_settings(m))
        turned = fuse(dd, fuse_settings(m))
        rb = inclination_rmse_deg(base.q, d.truth_q)
        rt = inclination_rmse_deg(turned.q[after], dd.truth_q[after])
        assert rt < 1.05 * rb + 0.02, (m, rt, rb)
        if m != "complementary":  # its small-angle form's yaw is not a filter's heading
            yb, yt = yaw_drift_deg(base.q, d.truth_q), yaw_drift_deg(turned.q, dd.truth_q)
            assert yt < yb + 0.5, (m, yt, yb)
    for m in ("quaternion", "smoother"):
        r = fuse(dd, fuse_settings(m))
        sel = dd.t > dd.t[0] + 10.0
        assert np.abs(r.bias[sel] - tr[sel]).max() < 0.005, m


MAX_ERR_DPS = 0.05  # ≈ 3σ of the first rest's mean (the σ still_start gives: 0.010–0.023 deg/s)


@pytest.mark.parametrize(("scenario", "seed", "dlpf", "rate_hz", "duration_s"), [
    ("static", 0, 6, 100.0, 20.0), ("static", 1, 6, 1000.0, 20.0),
    ("flight", 0, 6, 200.0, 30.0), ("flight", 1, 6, 200.0, 30.0),
    ("flight", 3, 6, 200.0, 30.0), ("flight", 5, 6, 200.0, 30.0),
    ("preflight", 5, 3, 200.0, 0.0)])
def test_a_still_start_with_slow_noise_is_a_still_start(tmp_path, scenario, seed, dlpf, rate_hz,
                                                        duration_s):
    """DLPF_CFG 6 (5 Hz) and a drone idling on the ground make the noise slow: the first second's
    thirds differ by more than successive 50 ms blocks' noise said, and still_start refused
    these real still starts (4 of 6 static sessions, 4 of 6 flights at DLPF 6, preflight seed 5;
    tester2-5 R2), while the notes said the first rest starts at 0. Now the blocks' noise is
    measured 0.1 s apart (second differences) and a first strict rest from 0 is a still start;
    its bias is the simulator's within the rest's own noise."""
    from imucal.algo.attitude.offline_bias import still_start

    kw = {} if scenario == "preflight" else {"duration_s": duration_s, "rate_hz": rate_hz}
    p = tmp_path / "s.mcap"
    simulate(SimSettings(scenario=scenario, seed=seed, dlpf_cfg=dlpf, **kw)).write(p)
    d, truth = calibrated_with_truth(p)
    start = still_start(d.gyro, d.accel, d.rate_hz, 1.0)
    assert start is not None
    rest = first_rest(d.gyro, d.accel, d.t, d.rate_hz, strict=True)
    assert rest is not None and rest[0] == 0
    b = start.bias_rad_s
    err = np.degrees(np.abs(b - truth[:rest[1]].mean(axis=0)))
    assert err.max() < MAX_ERR_DPS, err
    r = fuse(d, fuse_settings("quaternion"))
    assert not any("started in motion" in n for n in r.notes), r.notes
    assert any(n.startswith("initial alignment over the first ") for n in r.notes), r.notes
