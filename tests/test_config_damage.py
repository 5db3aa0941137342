"""A damaged configuration record that still names one of the chip's ranges, in a session
written before the metadata checksums (finding T15; newer ones refuse it: test_integrity): the
metadata record sits outside the CRC-checked chunks, so only the counts can tell
(io/load.config_doubt)."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, SHARED_DATA, run_here

from imucal.errors import ImucalWarning
from imucal.io.load import config_doubt, dead_sensor_doubt
from imucal.session.reader import read_session
from imucal.sim.scenarios import SCENARIOS
from imucal.sim.simulator import SimSettings, simulate

SAMPLES = ROOT / "sample_logs"


def _with_range(tmp_path, old_sample_log, name: str, new: bytes):
    data = bytearray(old_sample_log(name).read_bytes())
    key = b"accel_range_g\x01\x00\x00\x00"  # the string map's key, then the value's length 1
    at = data.index(key) + len(key)
    data[at : at + 1] = new
    path = tmp_path / f"r{new.decode()}.mcap"
    path.write_bytes(bytes(data))
    return path


def test_a_wrong_accel_range_in_the_configuration_is_warned(tmp_path, old_sample_log):
    bad = _with_range(tmp_path, old_sample_log, "flight.mcap", b"2")  # written at ±8 g
    proc = run_here("export", bad, "-o", tmp_path / "x.csv")
    assert "accel_range_g" in proc.stderr and "±2 g" in proc.stderr, proc.stderr
    assert "at ±8 g it would read" in proc.stderr
    drift = run_here("drift", bad, "--json")
    assert "configuration may be wrong" in drift.stderr


@pytest.mark.parametrize("name", ["flight.mcap", "static.mcap", "six_position.mcap",
                                  "multi_position.mcap"])
def test_no_doubt_about_the_sample_logs(name):
    assert config_doubt(read_session(SAMPLES / name)) is None


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_no_doubt_about_any_simulated_scenario(tmp_path, scenario):
    kw = {"samples_per_pose": 150} if "position" in scenario or scenario == "hand-held" \
        else {"duration_s": 20.0}
    path = tmp_path / "s.mcap"
    simulate(SimSettings(scenario=scenario, seed=7, **kw)).write(path)
    session = read_session(path)
    assert config_doubt(session) is None and dead_sensor_doubt(session) is None


LOGS = SHARED_DATA / "flight_logs"


@pytest.mark.skipif(not LOGS.exists(), reason="shared flight logs not present")
@pytest.mark.parametrize("log", ["sample_log_small.ulg", "sample_appended_multiple.ulg",
                                 "sample_logging_tagged_and_default_params.ulg", "test.BIN"])
def test_no_doubt_about_imported_flight_logs(tmp_path, log):
    out = tmp_path / "imported.mcap"
    run_here("import", LOGS / log, "-o", out)
    session = read_session(out)
    assert config_doubt(session) is None and dead_sensor_doubt(session) is None


def _with_dlpf(tmp_path, old_sample_log, new: bytes):
    data = bytearray(old_sample_log("static.mcap").read_bytes())
    key = b"dlpf_cfg\x01\x00\x00\x00"  # the string map's key, then the value's length 1
    at = data.index(key) + len(key)
    data[at : at + 1] = new
    path = tmp_path / f"d{new.decode()}.mcap"
    path.write_bytes(bytes(data))
    return path


def test_a_damaged_dlpf_setting_is_warned_and_taken_as_unknown(tmp_path, old_sample_log):
    """Tester's F11: dlpf_cfg = 9 was shown, reported and written to the Kalibr file unwarned."""
    assert read_session(SAMPLES / "static.mcap").config.dlpf_cfg == 3
    bad = _with_dlpf(tmp_path, old_sample_log, b"9")
    with pytest.warns(ImucalWarning, match="dlpf_cfg = '9'"):
        assert read_session(bad).config.dlpf_cfg == -1
    info = run_here("info", bad)
    assert "dlpf_cfg = '9'" in info.stderr and "DLPF_CFG unknown" in info.stdout
    kalibr = tmp_path / "imu.yaml"
    drift = run_here("drift", bad, "--json", "--kalibr", kalibr)
    out = json.loads(drift.stdout)
    assert out["dlpf_cfg"] is None and any("dlpf_cfg = '9'" in w for w in out["warnings"])
    assert "DLPF_CFG" not in kalibr.read_text()
    ok = _with_dlpf(tmp_path, old_sample_log, b"6")  # every setting of the chip reads without a word
    assert "dlpf_cfg" not in run_here("info", ok).stderr
