"""A damaged configuration record that still names one of the chip's ranges: the metadata
record sits outside the CRC-checked chunks, so only the counts can tell (io/load.config_doubt)."""

from __future__ import annotations

import pytest
from conftest import ROOT, SHARED_DATA, run_cli

from imucal.io.load import config_doubt, dead_sensor_doubt
from imucal.session.reader import read_session
from imucal.sim.scenarios import SCENARIOS
from imucal.sim.simulator import SimSettings, simulate

SAMPLES = ROOT / "sample_logs"


def _with_range(tmp_path, name: str, new: bytes):
    data = bytearray((SAMPLES / name).read_bytes())
    key = b"accel_range_g\x01\x00\x00\x00"  # the string map's key, then the value's length 1
    at = data.index(key) + len(key)
    data[at : at + 1] = new
    path = tmp_path / f"r{new.decode()}.mcap"
    path.write_bytes(bytes(data))
    return path


def test_a_wrong_accel_range_in_the_configuration_is_warned(tmp_path):
    bad = _with_range(tmp_path, "flight.mcap", b"2")  # written at ±8 g
    proc = run_cli("export", bad, "-o", tmp_path / "x.csv")
    assert "accel_range_g" in proc.stderr and "±2 g" in proc.stderr, proc.stderr
    assert "at ±8 g it would read" in proc.stderr
    drift = run_cli("drift", bad, "--json")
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
    run_cli("import", LOGS / log, "-o", out)
    session = read_session(out)
    assert config_doubt(session) is None and dead_sensor_doubt(session) is None
