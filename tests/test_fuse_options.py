"""fuse and sweep take an option of another method as an error, not silently (tester's F12):
``fuse --method vqf --gain 0.9`` would report VQF's attitude as if K = 0.9 had been used; the
sweep's advice is an option value fuse takes, and a best value at the grid's edge is warned;
``parameters.gain`` in fuse --json is null when --time-constant set the gain (F17)."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, run_here

from imucal.analysis.fuse_settings import METHODS, inapplicable_parameters

FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.mark.parametrize(("method", "args", "flag"), [
    ("vqf", ["--gain", "0.9"], "--gain"),
    ("gyro", ["--tau", "5"], "--tau"),
    ("quaternion", ["--order", "1"], "--order"),
    ("smoother", ["--kinematics", "euler"], "--kinematics"),
    ("accel", ["--time-constant", "0.4"], "--time-constant"),
])
def test_fuse_refuses_another_methods_option(method, args, flag):
    proc = run_here("fuse", FLIGHT, "--method", method, *args, check=False)
    assert proc.returncode == 2
    assert f"{flag} does not apply to --method {method}" in proc.stderr, proc.stderr


@pytest.mark.parametrize(("method", "args"), [
    ("quaternion", ["--tau", "2"]), ("complementary", ["--gain", "0.97"]),
    ("compensation", ["--order", "1", "--time-constant", "4"]),
    ("gyro", ["--kinematics", "euler"]),
])
def test_fuse_takes_its_own_options(method, args):
    out = json.loads(run_here("fuse", FLIGHT, "--method", method, *args, "--json").stdout)
    assert out["method"] == method


def test_every_method_knows_its_parameters():
    for m in METHODS:
        assert inapplicable_parameters(m, set()) == []
    assert inapplicable_parameters("complementary", {"gain", "time_constant_s", "tau_s"}) == \
        ["tau_s"]


def test_gain_is_null_when_the_time_constant_set_it():
    p = json.loads(run_here("fuse", FLIGHT, "--time-constant", "0.2", "--json").stdout)
    assert p["parameters"]["gain"] is None and 0.9 < p["parameters"]["effective_gain"] < 1
    p = json.loads(run_here("fuse", FLIGHT, "--json").stdout)
    assert p["parameters"]["gain"] == 0.95


def test_sweep_refuses_another_methods_grid():
    proc = run_here("sweep", FLIGHT, "--method", "quaternion", "--gains", "0.9", check=False)
    assert proc.returncode == 2 and "--method quaternion sweeps --taus" in proc.stderr


def test_sweep_advice_is_an_option_fuse_takes_and_edges_are_warned():
    proc = run_here("sweep", FLIGHT, "--gains", "1")  # the gyro alone: T = ∞
    assert "fuse with --gain 1" in proc.stdout and "--time-constant inf" not in proc.stdout
    proc = run_here("sweep", FLIGHT, "--gains", "0.5,1")
    assert "grid's first (0.5)" in proc.stderr
    proc = run_here("sweep", FLIGHT, "--gains", "0.9,0.95,0.99")
    assert "use --time-constant" in proc.stdout
