"""Finding T8-18: `calibrate -o cal.json` over a cal.json that tempcal had extended dropped its
temperature model without a word (the warm-up's fit gone from the file every --calibration
command reads). Refused without --force; with it, warned with the way back."""

from __future__ import annotations

import json

from conftest import ROOT, assert_one_line_error, run_here

MULTI = ROOT / "sample_logs" / "multi_position.mcap"


def _with_model(path):
    obj = json.loads(path.read_text())
    obj["temperature_model"] = {"valid_range_c": [12.0, 48.0], "center_c": 30.0,
                                "accel": {"coefficients": [[0.0]] * 3},
                                "gyro": {"coefficients": [[0.0]] * 3}}
    path.write_text(json.dumps(obj))


def test_calibrate_over_a_temperature_model_is_refused_then_warned(tmp_path):
    cal = tmp_path / "cal.json"
    run_here("calibrate", MULTI, "--latitude", "50.45", "-o", cal)
    run_here("calibrate", MULTI, "--latitude", "50.45", "-o", cal)  # no model: replaced
    _with_model(cal)
    before = cal.read_text()
    proc = run_here("calibrate", MULTI, "--latitude", "50.45", "-o", cal, check=False)
    assert_one_line_error(proc, "holds a temperature model (tempcal's, valid 12–48 °C)",
                          "--force", "imucal tempcal")
    assert cal.read_text() == before
    proc = run_here("calibrate", MULTI, "--latitude", "50.45", "-o", cal, "--force")
    assert "held a temperature model" in proc.stderr and "imucal tempcal" in proc.stderr
    assert "temperature_model" not in json.loads(cal.read_text())
