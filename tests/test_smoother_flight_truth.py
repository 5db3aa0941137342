"""The smoother on simulated flights against the simulator's truth (issue 13: on every flight
seed, inclination RMSE ≤ offline VQF's, yaw drift no worse than offline VQF's, bias within
5 mrad/s). Two seeds where it failed:

* seed 49: the backward pass, starting in motion with its wide prior, took a hover yawing at
  2 deg/s (111.9–114.2 s) for a rest; the drift smoother held the bias to that rest's rate
  (36.5 mrad/s off) and the still start's by a temperature coefficient 25× the datasheet's
  bound: yaw drift 114.3° (offline VQF 40.6°), the z bias 35 mrad/s off at the end;
* seed 27: a climb while yawing (80.7–85.8 s) was taken for a coordinated turn, its
  accelerometer left out: inclination RMSE 1.038° against offline VQF's 0.415°.
"""

from __future__ import annotations

import numpy as np
import pytest

from imucal.algo import quaternion as quat


def _yaw_drift_deg(q: np.ndarray, q_true: np.ndarray) -> float:
    _, _, y = quat.to_euler(quat.multiply(q, quat.conjugate(q_true)))
    y = np.degrees(np.unwrap(y))
    return float(np.abs(y - y[0]).max())


def _flight(tmp_path, seed: int):
    from imucal.sim.simulator import SimSettings, simulate
    from imucal.sim.truth import calibrated_with_truth

    p = tmp_path / f"flight{seed}.mcap"
    simulate(SimSettings(scenario="flight", seed=seed)).write(p)
    return calibrated_with_truth(p)


@pytest.fixture(scope="module")
def fused():
    """fuse's smoother and offline VQF on a flight seed, each computed once."""
    import tempfile
    from pathlib import Path

    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import fuse_settings

    cache: dict = {}

    def get(seed: int, method: str):
        if (seed, method) not in cache:
            with tempfile.TemporaryDirectory() as tmp:
                d, truth = _flight(Path(tmp), seed)
            cache[seed, method] = (d, truth, fuse(d, fuse_settings(method)))
        return cache[seed, method]
    return get


def test_a_yawing_hover_is_not_a_rest_flight_seed_49(fused):
    d, truth, r = fused(49, "smoother")
    sel = d.t > d.t[0] + 10.0
    err = np.abs(np.asarray(r.bias)[sel] - truth[sel]).max()
    assert err < 0.005, err  # was 0.035 rad/s
    _, _, ro = fused(49, "vqf-offline")
    yaw, yaw_o = _yaw_drift_deg(r.q, d.truth_q), _yaw_drift_deg(ro.q, d.truth_q)
    assert yaw < 2.0 and yaw <= yaw_o, (yaw, yaw_o)  # was 114.3° (offline VQF 40.6°)


def test_a_climb_while_yawing_is_not_a_turn_flight_seed_27(fused):
    from imucal.analysis.fuse import inclination_rmse_deg

    d, _, r = fused(27, "smoother")
    _, _, ro = fused(27, "vqf-offline")
    inc = inclination_rmse_deg(r.q, d.truth_q, None)
    inc_o = inclination_rmse_deg(ro.q, d.truth_q, None)
    assert inc <= inc_o, (inc, inc_o)  # was 1.038° against 0.415°


def test_the_heading_of_eight_held_out_flights_seeds_28_to_35(fused):
    """The z bias, which only the tilt a manoeuvre gives it shows (issue 13): the hovers
    weighed as they measure (0.3 mrad: quasi_static_floor_rad), S's z-row cross-axis terms,
    which are confounded with it exactly then, not estimated (gyro_z_cross_axis_sigma), and
    the temperature coefficient's prior the uniform's σ within the bound: flight seeds 28–35
    (held out from the tuning) summed yaw 18.2° → 12.9° (offline VQF 19.0°); seed 31, its
    temperature coefficient found with the wrong sign before, 3.36° → 0.55° (0.65°); every
    inclination still ≤ offline VQF's."""
    from imucal.analysis.fuse import inclination_rmse_deg

    total = 0.0
    for seed in range(28, 36):
        d, _, r = fused(seed, "smoother")
        _, _, ro = fused(seed, "vqf-offline")
        yaw = _yaw_drift_deg(r.q, d.truth_q)
        total += yaw
        if seed == 31:
            assert yaw < 1.0, yaw  # was 3.36°
        assert inclination_rmse_deg(r.q, d.truth_q, None) <= inclination_rmse_deg(
            ro.q, d.truth_q, None), seed
    assert total < 15.0, total  # was 18.2°
