"""Session 9 T9-10's small items: drift's accelerometer mean is labelled g + bias, replay
of a flight log names the import that makes it a session, and the Python API refuses an option
of the wrong kind or name in one line (calibrate(…, latitude_deg="50") raised a bare
TypeError)."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, SHARED_DATA, assert_one_line_error, run_here

import imucal
from imucal.errors import ImucalError

STATIC = ROOT / "sample_logs" / "static.mcap"
MULTI = ROOT / "sample_logs" / "multi_position.mcap"


def test_drift_labels_the_accelerometer_mean_gravity_and_bias():
    out = run_here("drift", STATIC).stdout
    row = next(line for line in out.splitlines() if "mean (g+bias), mg" in line)
    z = float(row.split("│")[4])
    mean_z = json.loads(run_here("drift", STATIC, "--json").stdout)["accel"]["mean"][2]
    assert abs(z - mean_z / 9.80665 * 1e3) < 0.01 and z > 900  # the axis that carries 1 g
    assert "mean (bias), mg" not in out


@pytest.mark.skipif(not (SHARED_DATA / "flight_logs").is_dir(), reason="no shared logs")
def test_replay_of_a_flight_log_names_the_import(tmp_path):
    log = SHARED_DATA / "flight_logs" / "test.BIN"
    proc = run_here("replay", log, "--live", check=False)
    assert_one_line_error(proc, "is not a session .mcap",
                          f"`imucal import {log} -o test.mcap`")
    # the command it names makes a session replay reads
    out = tmp_path / "test.mcap"
    run_here("import", log, "-o", out)
    assert json.loads(run_here("info", out, "--json").stdout)["samples"] > 0


@pytest.mark.parametrize(("call", "kw", "needle"), [
    ("calibrate", {"latitude_deg": "50"}, "calibrate: latitude_deg must be a number or None, "
                                          "not '50' (str)"),
    ("calibrate", {"min_poses": "12"}, "calibrate: min_poses must be a number, not '12'"),
    ("calibrate", {"use_annotations": 1}, "calibrate: use_annotations must be True or False"),
    ("calibrate", {"latitude": 50.0}, "calibrate has no option latitude; its options: method"),
    ("drift", {"bandwidth_hz": "44"}, "drift: bandwidth_hz must be a number or None"),
])
def test_an_option_of_the_wrong_kind_is_refused_naming_it(call, kw, needle):
    with pytest.raises(ImucalError) as e:
        getattr(imucal, call)(MULTI if call == "calibrate" else STATIC, **kw)
    assert needle in str(e.value), str(e.value)


def test_a_right_option_still_acts():
    r = imucal.calibrate(MULTI, latitude_deg=50.45)
    assert abs(r.gravity - 9.8109) < 1e-3  # normal gravity at 50.45° (the option applied)


def test_replay_of_a_csv_says_it_cannot_be_replayed(tmp_path, monkeypatch):
    """Session 11 T11-4: a CSV was sent to `imucal import still.csv -o still.mcap`, which
    import refuses (it takes flight logs and bags), and whose -o could name the session the
    CSV was exported from; the advice for a log never names a file that is there."""
    monkeypatch.chdir(tmp_path)
    csv = tmp_path / "still.csv"
    run_here("export", STATIC, "-o", csv)
    proc = run_here("replay", csv, "--live", "--no-wait", check=False)
    assert_one_line_error(proc, "still.csv is not a session .mcap",
                          "a CSV or another file cannot be made into one")
    assert "imucal import" not in proc.stderr
    if (SHARED_DATA / "flight_logs" / "test.BIN").is_file():
        (tmp_path / "test.mcap").write_bytes(b"")  # a file of that name is already here
        proc = run_here("replay", SHARED_DATA / "flight_logs" / "test.BIN", "--live",
                        check=False)
        assert_one_line_error(proc, "-o test-session.mcap`")
