"""A CSV whose values are printed with too few decimals (an Arduino's ``Serial.print(x, 2)`` in
g: steps of 10 mg against the MPU-6050's ≈ 4 mg of noise) is read with a warning that names the
axes, the step and how much the rounding adds to the noise figures (session 9 T9-2): the
rounding's white noise (q²/12) is measured as the sensor's. The predicted share is checked
against drift's noise density of the same samples unrounded."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, run_here

import imucal

G0 = 9.80665
STATIC = ROOT / "sample_logs" / "static.mcap"


@pytest.fixture(scope="module")
def printed(tmp_path_factory):
    """The shipped still recording as CSVs in g and deg/s: unrounded, and rounded as sketches
    print (accel to 2 decimals, gyro to 2; accel to 3, gyro to 1)."""
    d = imucal.load(STATIC)
    out = tmp_path_factory.mktemp("printed")
    a, g = d.accel / G0, np.degrees(d.gyro)
    paths = {}
    for name, (da, dg) in {"full": (9, 9), "ard2": (2, 2), "ard31": (3, 1)}.items():
        p = out / f"{name}.csv"
        cols = np.column_stack([d.t, a, g])
        fmt = ["%.6f"] + [f"%.{da}f"] * 3 + [f"%.{dg}f"] * 3
        np.savetxt(p, cols, fmt=fmt, delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="")
        paths[name] = p
    return paths


def _drift(path):
    obj = json.loads(run_here("drift", path, "--accel-unit", "g", "--gyro-unit", "dps",
                              "--json").stdout)
    return obj, np.array(obj["accel"]["noise_density"]), np.array(obj["gyro"]["noise_density"])


def test_values_printed_to_two_decimals_are_warned_with_the_share_they_add(printed):
    _, a_full, g_full = _drift(printed["full"])
    obj, a2, g2 = _drift(printed["ard2"])
    coarse = [w for w in obj["warnings"] if "are printed to" in w]
    assert len(coarse) == 1, obj["warnings"]
    w = coarse[0]
    assert w.startswith("ard2.csv: ax, ay, az are printed to 0.01 g (every value a multiple")
    assert "gx" not in w  # 0.01 deg/s is fine against the gyro's 0.05 deg/s of noise
    assert "print 2–3 more decimals" in w and "\n" not in w
    # the share it names is the noise density's rise against the same samples unrounded
    # (measured: +25 % named, +24 to +29 % on the three axes)
    named = float(w.split("≈ +")[1].split(" %")[0]) / 100
    rise = a2 / a_full - 1
    assert 0.15 < named < 0.35 and np.all(np.abs(rise - named) < 0.06), (named, rise)
    assert np.allclose(g2, g_full, rtol=0.01)  # the gyro, not coarse, is unchanged


def test_a_gyro_printed_to_one_decimal_is_warned_and_a_fine_print_is_not(printed):
    _, _, g_full = _drift(printed["full"])
    obj, _, g1 = _drift(printed["ard31"])
    coarse = [w for w in obj["warnings"] if "are printed to" in w]
    assert len(coarse) == 1 and "gx, gy, gz are printed to 0.1 deg/s" in coarse[0], coarse
    assert "ax" not in coarse[0]  # 0.001 g adds under 1 % to 4 mg
    named = float(coarse[0].split("≈ +")[1].split(" %")[0]) / 100
    assert np.all(np.abs(g1 / g_full - 1 - named) < 0.06), (named, g1 / g_full - 1)
    full, _, _ = _drift(printed["full"])
    assert not [w for w in full["warnings"] if "printed to" in w]
