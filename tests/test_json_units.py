"""The units the --json objects state (session 8 T8-7): calibrate's and tempcal's calibration
objects carry a ``units`` map per object (docs/conventions.md §3.3) whose units are those the
numbers are in (checked against the simulator's truth), and fuse's ``parameters`` are the
method's own settings, time constants in s (§3.5)."""

import json
from numbers import Number

import numpy as np
import pytest
from conftest import ROOT, make_session, run_here

from imucal.io.load import load_imu
from imucal.sim.simulator import WarmupSettings

FLIGHT = ROOT / "sample_logs" / "flight.mcap"
COUNTS = {"model", "poses", "samples", "bins", "order", "rejected_bins", "threshold_multiplier",
          "start", "end"}
"""Numbers without a unit (counts, indices, a model's parameter count, a multiplier)."""


def _numeric_keys(obj: dict) -> set[str]:
    def numeric(v) -> bool:
        return isinstance(v, Number) and not isinstance(v, bool) or \
            isinstance(v, list) and bool(v) and all(numeric(x) for x in v)
    return {k for k, v in obj.items() if numeric(v) and k not in COUNTS}


def test_calibrate_json_states_the_units_its_numbers_are_in(multi_session):
    obj = json.loads(run_here("calibrate", multi_session, "--json").stdout)
    truth = load_imu(multi_session).truth_params
    for where in ("accel", "gyro", "temperature_c"):
        assert _numeric_keys(obj[where]) <= set(obj[where]["units"]), where
    assert set(obj["units"]) == {"gravity", "reference_temperature_c"}
    assert obj["static_intervals"]["units"]["intervals.mean"] == "m/s²"
    # the units are those of the numbers: the simulated board's bias, gravity and pose means
    assert obj["accel"]["units"]["bias"] == "m/s²"
    assert np.abs(np.array(obj["accel"]["bias"]) - truth["accel_bias"]).max() < 0.015
    assert obj["gyro"]["units"]["bias"] == "rad/s"
    assert np.abs(np.array(obj["gyro"]["bias"]) - truth["gyro_bias"]).max() < 2e-3
    assert obj["units"]["gravity"] == "m/s²" and abs(obj["gravity"] - 9.8062) < 1e-3
    means = [np.linalg.norm(iv["mean"]) for iv in obj["static_intervals"]["intervals"]]
    assert np.allclose(means, truth["gravity"], rtol=0.1)  # uncalibrated: within 10 %
    assert obj["accel"]["units"]["residual_rms"] == "m/s²" and obj["accel"]["residual_rms"] < 0.05
    # the file written is the same object: its units too
    out = multi_session.parent / "units_cal.json"
    run_here("calibrate", multi_session, "-o", out, "--force")
    assert json.loads(out.read_text())["accel"]["units"] == obj["accel"]["units"]


def test_preflight_json_states_its_units_as_a_map(tmp_path):
    """Finding T11-9: calibrate --method preflight's ``preflight.units`` was the string
    "rad/s", which a reader iterating the map fails on and which named seconds, temperatures
    and fractions rad/s; ``gyro.bias_sigma`` had no unit. A map now, every number's unit
    (checked against the simulated preflight's own seconds and temperatures)."""
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path / "ground.mcap"
    simulate(SimSettings(scenario="preflight", seed=1)).write(path)
    obj = json.loads(run_here("calibrate", path, "--method", "preflight", "--json").stdout)
    pre, units = obj["preflight"], obj["preflight"]["units"]
    assert isinstance(units, dict)
    assert _numeric_keys(pre) <= set(units), _numeric_keys(pre) - set(units)
    for key in ("sigma_parts", "drift_over_time"):
        nested = {f"{key}.{k}" for k in _numeric_keys(pre[key])}
        assert nested <= set(units), nested - set(units)
    assert units["residual_bias"] == "rad/s" and units["seconds"] == units["t_s"] == "s"
    assert units["temperature_c"] == "°C" and units["still_fraction"] == "1"
    data = load_imu(path)
    assert abs(pre["seconds"] - (data.t[-1] - data.t[0])) < 1.0
    assert 0 <= pre["still_fraction"] <= 1 and 0 < pre["temperature_c"] < 80
    assert _numeric_keys(obj["gyro"]) <= set(obj["gyro"]["units"])  # bias_sigma among them
    assert obj["gyro"]["units"]["bias_sigma"] == "rad/s"


def test_tempcal_json_states_the_units_of_its_temperature_model(sim_dir):
    warm = make_session(sim_dir, "units_warm", scenario="warm-up", seed=22, duration_s=600.0,
                        warmup=WarmupSettings(start_c=15.0, end_c=40.0, tau_s=120.0))
    obj = json.loads(run_here("tempcal", warm, "--json").stdout)
    tm = obj["temperature_model"]
    assert set(tm["units"]) == {"center_c", "valid_range_c", "bin_width_c", "span_c"}
    for sensor, unit in (("accel", "m/s²"), ("gyro", "rad/s")):
        assert _numeric_keys(tm[sensor]) <= set(tm[sensor]["units"]), sensor
        assert tm[sensor]["units"]["residual_rms"] == unit
        assert tm[sensor]["units"]["coefficients"].startswith(unit + " per °C^k")
        assert obj["truth_max_error"]["units"][sensor] == unit
    assert _numeric_keys(obj["accel"]) <= set(obj["accel"]["units"])
    assert _numeric_keys(obj["gyro"]) <= set(obj["gyro"]["units"])
    # in the stated units the fitted change is the simulator's within a few mg / 0.1 deg/s
    assert max(obj["truth_max_error"]["accel"]) < 0.03
    assert max(obj["truth_max_error"]["gyro"]) < np.radians(0.1)
    # the gyro's coefficients (rad/s per °C^k): its bias change over the valid range is the
    # size of an MPU-6050's (a few deg/s at most, not degrees or millidegrees per second)
    lo, hi = tm["valid_range_c"]
    c = np.array(tm["gyro"]["coefficients"])
    t = np.linspace(lo, hi, 50) - tm["center_c"]
    change = (t[:, None] ** np.arange(c.shape[1])) @ c.T
    assert 1e-3 < np.ptp(change, axis=0).max() < np.radians(5.0)


@pytest.mark.parametrize(("method", "args", "expected"), [
    ("complementary", [], {"gain": 0.95, "time_constant": None, "time_constant_s": None,
                           "effective_gain": 0.95}),
    ("compensation", [], {"order": 3, "time_constant": 5.0, "time_constant_s": 5.0,
                          "form": "vector"}),
    ("compensation", ["--order", "1", "--time-constant", "4"],
     {"order": 1, "time_constant": 4.0, "time_constant_s": 4.0, "form": "vector"}),
    ("quaternion", ["--tau", "2"], {"tau": 2.0, "tau_s": 2.0}),
    ("smoother", [], {"tau": 3.0, "tau_s": 3.0}),
    ("gyro", ["--kinematics", "euler"], {"kinematics": "euler"}),
    ("vqf", [], {}),
    ("accel", [], {}),
])
def test_fuse_json_parameters_are_the_methods_own(method, args, expected):
    obj = json.loads(run_here("fuse", FLIGHT, "--method", method, *args, "--json").stdout)
    assert obj["parameters"] == expected
    if obj["inflight_drift"] is not None:
        assert obj["inflight_drift"]["units"] == "rad/s"
