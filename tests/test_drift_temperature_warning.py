"""drift's "biases follow the temperature" warning judges the data drift analysed: after a
--calibration's temperature model the per-°C slopes are ≈ 0 and the warning is not given; without
it, it is (tester12's T12-17; docs/conventions.md §3: a warning says something true of this
input or this result)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_here

from imucal.io.load import load_imu


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    d = tmp_path_factory.mktemp("warm12g")
    rec, cal = d / "warm.mcap", d / "cal.json"
    run_here("simulate", "warm-up", "--seed", "1", "--duration", "900", "-o", rec)
    run_here("tempcal", rec, "-o", cal)
    return rec, cal


def _true_slope(rec, sensor: str) -> np.ndarray:
    """The least-squares per-°C slope of the simulator's true bias(T) (its cubic) over the
    recording's temperatures: what drift's slope of the window estimates measures."""
    data = load_imu(rec)
    model = data.truth_params["temperature_model"]
    x = data.temp - model["reference_c"]
    return np.array([np.polyfit(data.temp, np.polyval(c[::-1], x), 1)[0]
                     for c in model[sensor]])


def _drift(*args):
    proc = run_here("drift", *args, "--json")
    return json.loads(proc.stdout), proc.stderr


def test_without_the_model_the_biases_follow_the_temperature_and_are_warned(warm):
    rec, _ = warm
    doc, err = _drift(rec)
    slope = np.array(doc["gyro"]["temperature_slope_per_c"])
    true = _true_slope(rec, "gyro")  # rad/s/°C
    assert np.allclose(slope, true, rtol=0.1, atol=3e-5), (slope, true)
    hot = [w for w in doc["warnings"] if "temperature varied" in w]
    assert len(hot) == 1 and "biases follow it (accelerometer and gyro;" in hot[0], hot
    assert "temperature varied" in err  # printed as well


def test_with_the_models_calibration_the_slopes_are_gone_and_so_is_the_warning(warm):
    rec, cal = warm
    doc, err = _drift(rec, "--calibration", cal)
    raw = np.array(_drift(rec)[0]["gyro"]["temperature_slope_per_c"])
    for sensor in ("accel", "gyro"):
        slope = np.abs(doc[sensor]["temperature_slope_per_c"])
        true = np.abs(_true_slope(rec, sensor))
        assert np.all(slope < 0.02 * true.max()), (sensor, slope, true)
    assert np.all(np.abs(doc["gyro"]["temperature_slope_per_c"]) < 0.01 * np.abs(raw).max())
    assert doc["temperature_c"]["max"] - doc["temperature_c"]["min"] > 1.0  # it did vary
    assert not any("temperature" in w for w in doc["warnings"]), doc["warnings"]
    assert "biases follow" not in err


def test_a_model_that_leaves_a_slope_is_warned_as_such():
    """The reference twin of the rule: a slope beyond 5σ after an applied model is named."""
    from imucal.analysis.drift import _temperature_warning

    follows = {"accel": np.array([0.1, 0.2, 0.3]), "gyro": np.array([0.5, 7.0, 12.0])}
    w = _temperature_warning(20.0, follows, "applied")
    assert w is not None and "still follow it after the calibration's temperature model" in w
    assert "(gyro;" in w and "accelerometer" not in w
    assert _temperature_warning(20.0, {"gyro": np.array([0.5, 4.9, 1.0])}, None) is None
    assert _temperature_warning(0.9, follows, None) is None  # within 1 °C: nothing to say


@pytest.mark.parametrize("k_walk", [0.0, 2e-5, 2e-4])
def test_the_per_degree_slopes_sigma_covers_68_percent_of_slope_free_records(k_walk):
    """slope_sigma against a regressor (the windows' temperatures along a warm-up's exponential,
    12 → 48 °C, τ 900 s): window means of white noise (0.0052 deg/s in a 1 s window) plus a
    bias random walk, no temperature slope: within 1σ in 68 % of 3000 records (±3 %), z-spread
    1 (±5 %)."""
    from imucal.algo.trend import slope_sigma

    rng = np.random.default_rng(12)
    t = np.arange(900) + 0.5  # 1 s windows over 900 s
    temp = 48.0 - 36.0 * np.exp(-t / 900.0)
    v = 9e-5 ** 2  # a 9e-5 rad/s/√Hz density averaged over 1 s
    y = rng.normal(0, np.sqrt(v), (3000, t.size)) \
        + np.cumsum(rng.normal(0, k_walk * np.sqrt(np.diff(t, prepend=0.0)), (3000, t.size)),
                    axis=1)
    xm = temp - temp.mean()
    slope = (y - y.mean(axis=1, keepdims=True)) @ xm / (xm @ xm)
    sigma = slope_sigma(t, np.array([v]), np.array([k_walk]), regressor=temp)[0]
    z = slope / sigma
    assert abs(np.mean(np.abs(z) < 1) - 0.683) < 0.03, np.mean(np.abs(z) < 1)
    assert abs(np.std(z) - 1) < 0.05, np.std(z)
