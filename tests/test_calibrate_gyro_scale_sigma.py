"""calibrate's gyroscope table prints the scale error with its 1σ (session 9 T9-10), propagated
from the file's gyro.matrix_sigma; checked against the simulator's truth on the shipped
multi-position sample (its matrix is on the board's clock: corrected by gyro.device_clock)."""

from __future__ import annotations

import json

import numpy as np
from conftest import ROOT, run_here

from imucal.commands.calibrate import gyro_scale_sigma
from imucal.io.load import load_imu

MULTI = ROOT / "sample_logs" / "multi_position.mcap"


def test_the_gyro_scale_error_has_its_sigma_and_it_holds_the_truth():
    obj = json.loads(run_here("calibrate", MULTI, "--json").stdout)
    g = obj["gyro"]
    sigma = gyro_scale_sigma(np.array(g["matrix"]), g["matrix_sigma"])
    assert sigma is not None
    # near the identity the scale is 1/M_ii: its σ the diagonal's, times scale²
    scale = np.array(g["scale"])
    diag = np.diag(np.array(g["matrix_sigma"])) * scale ** 2
    assert np.allclose(sigma, diag, rtol=0.1), (sigma, diag)
    # against the truth, in true seconds (the fit's clock is the board's, ε fast)
    eps = g["device_clock"]["rate_error_ppm"] * 1e-6
    m_true = np.array(load_imu(MULTI).truth_params["gyro_calibration"]["matrix"])
    true_scale = np.linalg.norm(np.linalg.inv(m_true), axis=1)
    z = (scale / (1 + eps) - true_scale) / sigma
    assert np.all(np.abs(z) < 3), z  # measured: 2.2, 0.2, 1.4
    out = run_here("calibrate", MULTI).stdout
    row = [line for line in out.splitlines() if "scale error, %" in line][-1]  # the gyro's
    cells = [c.strip() for c in row.split("│")[2:5]]
    assert all("±" in c for c in cells), row
    assert np.allclose([float(c.split("±")[1]) for c in cells], sigma * 100, atol=6e-4)
