"""Every key of every command's --json, and every column of `report -o x.csv`, is stated in
docs/ or the README (the project's rule: every contract is in docs/; session 12 T12-7 found
fuse `final_attitude_deg`, sweep `equivalent_time_constant_s`, drift `window_estimates`,
`discrete`, `kalibr`, `tau_ranges_s`, `temperature_slope_per_c`, `settings`, info
`nominal_rate_hz`, `config`, `truth_params`, tempcal `truth_max_error` and the report CSV's
columns in none), and drift's `units` names every number of its sensor objects as
docs/conventions.md §3.4 says, in the units the numbers are in (checked against the samples
and the simulator's true bias(T))."""

from __future__ import annotations

import json
import re
from numbers import Number

import numpy as np
import pytest
from conftest import ROOT, make_session, run_here

from imucal.io.load import load_imu
from imucal.sim.simulator import WarmupSettings

LOGS = ROOT / "sample_logs"


def _documented_names() -> set[str]:
    """The names written in backticks anywhere in docs/*.md and README.md."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in
                     [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"])
    names: set[str] = set()
    for code in re.findall(r"`([^`]*)`", text):
        names.update(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", code))
    return names


def _keys(obj, path: str = ""):
    """(dotted path, key) of every key, lists' objects included; a map keyed by numbers (a
    model's parameter count) is data, not keys; a `units` map's dotted names are paths."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not k.isdigit():
                for part in k.split("."):
                    yield path + k, part
            yield from _keys(v, f"{path}{k}.")
    elif isinstance(obj, list):
        for x in obj[:5]:
            yield from _keys(x, f"{path}[].")


@pytest.fixture(scope="module")
def warm(sim_dir):
    return make_session(sim_dir, "units_warm", scenario="warm-up", seed=22, duration_s=600.0,
                        warmup=WarmupSettings(start_c=15.0, end_c=40.0, tau_s=120.0))


@pytest.fixture(scope="module")
def outputs(warm) -> dict[str, dict]:
    runs = {"info static": ("info", LOGS / "static.mcap"),
            "info flight": ("info", LOGS / "flight.mcap"),
            "fuse": ("fuse", LOGS / "flight.mcap", "--method", "quaternion"),
            "fuse smoother": ("fuse", LOGS / "flight.mcap", "--method", "smoother"),
            "sweep": ("sweep", LOGS / "flight.mcap"),
            "drift": ("drift", LOGS / "static.mcap"),
            "drift warm": ("drift", warm),
            "calibrate": ("calibrate", LOGS / "multi_position.mcap"),
            "calibrate six": ("calibrate", LOGS / "six_position.mcap"),
            "tempcal": ("tempcal", warm)}
    return {name: json.loads(run_here(*args, "--json").stdout) for name, args in runs.items()}


@pytest.mark.parametrize("command", ["info static", "info flight", "fuse", "fuse smoother",
                                     "sweep", "drift", "drift warm", "calibrate", "calibrate six",
                                     "tempcal"])
def test_every_json_key_is_documented(outputs, command):
    documented = _documented_names()
    missing = sorted({path for path, key in _keys(outputs[command]) if key not in documented})
    assert missing == [], f"{command} --json keys in no doc: {missing}"


def test_the_report_csv_columns_are_documented(tmp_path):
    """A still session's table (t … temp) and a flight's (… and the attitude): every column
    named in docs/conventions.md, in the order it lists them."""
    text = (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8")
    said = re.search(r"`imucal report INPUT -o x\.csv` writes.*?\n\n", text, re.S)
    assert said is not None
    order = re.findall(r"[a-z_]+", " ".join(re.findall(r"`([^`]*)`", said.group(0))))
    for session in ("static.mcap", "flight.mcap"):
        out = tmp_path / f"{session}.csv"
        run_here("report", LOGS / session, "-o", out)
        header = out.read_text().splitlines()[0].split(",")
        assert ("roll_deg" in header) == (session == "flight.mcap")
        assert set(header) <= set(order), set(header) - set(order)
        assert header == sorted(header, key=order.index)


def _numbers(obj: dict, prefix: str = "") -> set[str]:
    """Dotted paths of the numbers (or lists of numbers, nulls allowed) of an object."""
    def numeric(v) -> bool:
        if isinstance(v, list):
            return bool(v) and all(x is None or numeric(x) for x in v) and \
                any(x is not None for x in v)
        return isinstance(v, Number) and not isinstance(v, bool)
    out = set()
    for k, v in obj.items():
        if isinstance(v, dict) and k not in ("units", "kalibr"):
            out |= _numbers(v, f"{prefix}{k}.")
        elif numeric(v):
            out.add(prefix + k)
    return out


@pytest.mark.parametrize("command", ["drift", "drift warm"])
def test_drift_units_name_every_number(outputs, command):
    """Was: `units` named mean … gauss_markov_tau_c_s only — not std, clipped_mean(_sigma),
    the trend, the temperature slope, the discrete σ, the window estimates, the Allan curve."""
    for name in ("accel", "gyro"):
        obj = outputs[command][name]
        got = _numbers({k: v for k, v in obj.items() if k != "noise_terms"})
        # a path is named by itself or by an object holding it (`tau_ranges_s`: all s)
        unnamed = {p for p in got if not any(".".join(p.split(".")[:i]) in obj["units"]
                                             for i in range(1, p.count(".") + 2))}
        assert unnamed == set(), unnamed
        assert {"std", "clipped_mean", "clipped_mean_sigma", "drift_trend_per_hour",
                "temperature_slope_per_c"} <= set(obj["units"])


def test_drift_numbers_are_in_the_units_named(outputs, warm):
    """std is the samples' (the sensor's unit), the trend the window estimates' slope per hour,
    the temperature slope the simulator's bias(T) slope per °C over the windows' temperatures."""
    obj = outputs["drift warm"]
    data = load_imu(warm)
    tm = data.truth_params["temperature_model"]
    for name, u in (("accel", "m/s²"), ("gyro", "rad/s")):
        s, units = obj[name], obj[name]["units"]
        assert units["std"] == units["clipped_mean"] == units["clipped_mean_sigma"] == u
        x = data.accel if name == "accel" else data.gyro
        assert np.allclose(s["std"], x.std(axis=0), rtol=1e-9)
        assert np.allclose(s["clipped_mean"], s["mean"], atol=3 * np.max(s["std"]))
        w = s["window_estimates"]
        assert units["window_estimates.t_s"] == "s" and units["window_estimates.values"] == u
        assert len(w["t_s"]) < 2000  # every window, not decimated: the trend's own points
        per_hour = np.polyfit(np.array(w["t_s"]) / 3600, np.array(w["values"]), 1)[0]
        assert units["drift_trend_per_hour"] == f"{u}/h"
        assert np.allclose(s["drift_trend_per_hour"], per_hour, rtol=1e-6)
        temps = np.array(w["temp_c"])
        assert units["window_estimates.temp_c"] == "°C" and 14 < temps.min() < temps.max() < 41
        c = np.asarray(tm[name], float)
        true = ((temps[:, None] - tm["reference_c"]) ** np.arange(c.shape[1])) @ c.T
        true_slope = np.polyfit(temps, true, 1)[0]
        assert units["temperature_slope_per_c"] == f"{u}/°C"
        assert np.allclose(s["temperature_slope_per_c"], true_slope, rtol=0.05), \
            (s["temperature_slope_per_c"], true_slope)
        assert units["temperature_fit_r2"] == "1" and all(0.5 < r <= 1 for r in
                                                          s["temperature_fit_r2"])
        rate = obj["rate_hz"]
        assert units["discrete.noise_sigma_per_sample"] == u
        assert np.allclose(s["discrete"]["noise_sigma_per_sample"],
                           np.array(s["noise_density"]) * np.sqrt(rate))
        assert units["allan.adev"] == u and units["allan.tau_s"] == "s"
