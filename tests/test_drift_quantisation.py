"""drift shows the quantisation term (and the rate ramp) when its noise model keeps it (session
9 T9-3): the table had no row for it, so a gyro whose model was quantisation alone showed only
"≤" bounds; the JSON `units` names both terms' units. Checked on rate data built from white
phase noise of a known Q (σ²(τ) = 3Q²/τ²)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_here

RATE, N = 100.0, 30_000
Q_RAD = 2e-4
"""The gyro's quantisation, rad (σ of the phase noise whose difference is the rate)."""
N_RADS = 2e-4
"""… with a white rate noise under it, rad/s/√Hz (white dominates past τ = 3Q²/N² = 3 s)."""


@pytest.fixture(scope="module")
def quantised(tmp_path_factory):
    rng = np.random.default_rng(9)
    phase = rng.normal(0.0, Q_RAD, (N + 1, 3))
    gyro = np.diff(phase, axis=0) * RATE + rng.normal(0.0, N_RADS * math.sqrt(RATE), (N, 3))
    accel = rng.normal(0.0, 0.004 * math.sqrt(RATE), (N, 3)) + [0.0, 0.0, 9.80665]
    p = tmp_path_factory.mktemp("q") / "quantised.csv"
    np.savetxt(p, np.column_stack([np.arange(N) / RATE, accel, gyro]), fmt="%.9f",
               delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="")
    return p


def test_the_quantisation_the_model_keeps_is_in_the_table_and_json(quantised):
    obj = json.loads(run_here("drift", quantised, "--json").stdout)
    g = obj["gyro"]
    assert g["units"]["quantization"] == "rad" and g["units"]["rate_ramp"] == "rad/s²"
    assert obj["accel"]["units"]["quantization"] == "m/s"
    assert all("quantization" in f["chosen"] for f in g["noise_terms"])
    q = np.array(g["quantization"])
    assert np.all(np.abs(q / Q_RAD - 1) < 0.1), q  # the known Q, in the unit stated
    out = run_here("drift", quantised).stdout
    row = next(line for line in out.splitlines() if "quantisation, deg" in line)
    shown = [float(c.split("±")[0]) for c in row.split("│")[2:5]]
    assert np.allclose(shown, np.degrees(q), rtol=0.01), (row, q)
    assert "quantisation, m/s" not in out  # the accelerometer's model has none: no row
