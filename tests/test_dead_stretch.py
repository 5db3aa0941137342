"""A sensor that stops measuring mid-recording (finding T11-6): from some sample on, or for a
stretch, all six axes repeat one sample's values exactly (0 after a brown-out, the last values
read on a hung I2C bus, the logger writing on). Read without a word before: fuse wrote an
attitude through 167° of roll for the dead half and drift's accelerometer mean was half of
gravity. Now named in one line: a CSV refused (the user cuts the lines), a captured
session read without the stretch's samples, dropped as a gap or as lost at an end
(docs/conventions.md §3.1)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here, static_csv_rows

from imucal.io.imu_data import from_session
from imucal.io.load import DEAD_STRETCH_ROWS, dead_stretch, load_imu
from imucal.session.reader import read_session
from imucal.session.writer import write_session

STATIC = ROOT / "sample_logs" / "static.mcap"


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> tuple[np.ndarray, str]:
    return static_csv_rows(tmp_path_factory, 3000)


def _write(path, data, header):
    np.savetxt(path, data, delimiter=",", header=header, comments="",
               fmt=["%.6f"] + ["%.9g"] * (data.shape[1] - 1))
    return path


@pytest.mark.parametrize("command", ["info", "drift", "fuse"])
def test_a_sensor_that_reads_zero_from_some_row_on_is_refused(rows, tmp_path, command):
    data, header = rows
    data = data.copy()
    data[1000:, 1:7] = 0.0  # ax … gz from line 1,002 on
    proc = run_here(command, _write(tmp_path / "halfzero.csv", data, header), check=False)
    assert_one_line_error(proc, "halfzero.csv", "read 0 on every axis on all 2,000 samples",
                          "(line 1,002) to the end", "stopped measuring", "cut those samples")


def test_a_sensor_stuck_at_its_last_values_for_a_stretch_is_refused(rows, tmp_path):
    data, header = rows
    data = data.copy()
    data[1000:1400, 1:7] = data[999, 1:7]  # a hung bus repeats the last sample read
    proc = run_here("fuse", _write(tmp_path / "stuck.csv", data, header), check=False)
    assert_one_line_error(proc, "stuck.csv", "on all 401 samples", "(line 1,001) to t = ",
                          "(line 1,401)", "stopped measuring")


def test_a_short_repeat_and_a_live_sensor_are_read(rows, tmp_path):
    data, header = rows
    data = data.copy()
    data[1000:1000 + DEAD_STRETCH_ROWS - 2, 1:7] = data[999, 1:7]  # under 50 samples
    proc = run_here("info", _write(tmp_path / "short.csv", data, header), check=False)
    assert proc.returncode == 0, proc.stderr
    assert dead_stretch(rows[0][:, 1:4], rows[0][:, 4:7], rows[0][:, 0]) is None


COLS = [0, 1, 2, 4, 5, 6]  # a session's raw columns of the accelerometer and the gyro


def _captured(tmp_path, source, name, stuck, zero_from, truth=True):
    """``source`` as a captured session (not a simulation, whose noise-free poses may hold
    still counts), its registers repeating sample stuck[0] − 1 over ``stuck`` (a hung bus) and
    reading 0 from ``zero_from`` on (a brown-out): the path, the original session and the
    samples kept (the live ones)."""
    session = read_session(source)
    raw = session.raw.copy()
    raw[stuck[0]:stuck[1], COLS] = raw[stuck[0] - 1, COLS]
    raw[zero_from:, COLS] = 0
    path = tmp_path / name
    write_session(path, dataclasses.replace(
        session, raw=raw, truth=session.truth if truth else None,
        config=dataclasses.replace(session.config, source="serial")))
    keep = np.ones(session.samples, bool)
    keep[stuck[0] - 1:stuck[1]] = False  # the sample repeated is the stretch's first
    keep[zero_from:] = False
    return path, session, keep


def test_a_session_whose_sensor_stops_part_way_is_read_without_the_dead_stretches(tmp_path):
    """A hung bus for 400 samples mid-way and a brown-out from sample 5,000 to the end: every
    command reads the live samples, the stretches dropped as a gap and as lost at the end, each
    named in a warning (on stderr and in --json "warnings"); refused (exit 2) before."""
    path, session, keep = _captured(tmp_path, STATIC, "dead.mcap", (3000, 3400), 5000,
                                    truth=False)
    n = session.samples
    lives = int(keep.sum())
    assert lives == 5000 - 401
    info = run_here("info", path, "--json")
    assert info.returncode == 0, info.stderr
    got = json.loads(info.stdout)
    assert got["samples"] == lives
    assert got["gap_count"] == 1 and got["gaps"][0]["missing"] == 401
    assert got["lost_after"] == n - 5000
    assert got["dropped"] == n - lives
    assert any("(sample 2,999) to t = " in w and "(sample 3,399)" in w and "as a gap" in w
               for w in got["notes"])
    assert any("read 0 on every axis" in w and "(sample 5,000) to the end" in w and
               "lost at the end" in w for w in got["notes"])
    assert "stopped measuring" in info.stderr and "cut those samples" not in info.stderr
    out = tmp_path / "dead.csv"
    exp = run_here("export", path, "-o", out)
    assert exp.returncode == 0, exp.stderr
    assert exp.stderr.count("stopped measuring") == 2
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    live = session.raw[keep]
    cfg = session.config
    assert len(rows) == lives
    # each value its own count's (to the CSV's 9 digits: far under one count's step)
    np.testing.assert_allclose(rows[:, 1:4], live[:, 0:3] * cfg.accel_scale, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rows[:, 4:7], live[:, 4:7] * cfg.gyro_scale, rtol=0, atol=1e-6)
    full = from_session(session).t  # the live samples at their own instants, the gap in t
    assert np.abs(rows[:, 0] - (full[keep] - full[0])).max() < 1e-3
    drift = run_here("drift", path, "--json")
    assert drift.returncode == 0, drift.stderr
    assert sum("stopped measuring" in w for w in json.loads(drift.stdout)["warnings"]) == 2
    data = load_imu(path)  # what every analysis gets: the live samples alone
    np.testing.assert_array_equal(data.accel, live[:, 0:3] * cfg.accel_scale)
    assert data.n == lives and data.dropped == n - lives and data.lost_after == n - 5000
    assert data.gaps.tolist() == [[2999, 401]]


def test_a_flight_fused_across_a_dead_stretch_stays_on_the_truth(tmp_path):
    """The simulated flight as a captured session with its truth, a hung bus for 300 samples at
    a third and a brown-out from two thirds: fuse reads the 3,698 live samples and its
    inclination against the truth stays as close as on the whole live flight."""
    path, session, keep = _captured(tmp_path, ROOT / "sample_logs" / "flight.mcap",
                                    "fdead.mcap", (1999, 2299), 3999)
    whole = tmp_path / "flive.mcap"
    write_session(whole, dataclasses.replace(
        session, config=dataclasses.replace(session.config, source="serial")))
    got = {}
    for name, p in (("dead", path), ("live", whole)):
        proc = run_here("fuse", p, "--method", "quaternion", "--json")
        assert proc.returncode == 0, proc.stderr
        got[name] = json.loads(proc.stdout)
    assert got["dead"]["samples"] == int(keep.sum()) == 3698
    assert sum("stopped measuring" in w for w in got["dead"]["warnings"]) == 2
    assert got["dead"]["inclination_rmse_deg"] < got["live"]["inclination_rmse_deg"] + 1.0


def test_a_simulated_session_is_kept_whole(tmp_path):
    """A simulation's counts may hold still (noise-free poses): nothing is dropped."""
    session = read_session(STATIC)
    raw = session.raw.copy()
    raw[5000:, COLS] = 0
    path = tmp_path / "sim.mcap"
    write_session(path, dataclasses.replace(session, raw=raw))
    data = load_imu(path)
    assert data.n == session.samples and data.dropped == 0
    assert not any("stopped measuring" in w for w in data.load_warnings)


def test_a_session_whose_sensor_starts_dead_loses_the_start(tmp_path):
    """Registers reading 0 for the first 1,000 samples, then measuring: the 1,000 are lost
    before the first sample (no gap can show them), the rest read from sample 1,000 on."""
    session = read_session(STATIC)
    raw = session.raw.copy()
    raw[:1000, COLS] = 0
    path = tmp_path / "start.mcap"
    write_session(path, dataclasses.replace(
        session, raw=raw, truth=None,
        config=dataclasses.replace(session.config, source="serial")))
    data = load_imu(path)
    assert data.n == session.samples - 1000 and data.lost_before == 1000
    assert not len(data.gaps)
    np.testing.assert_array_equal(data.accel, raw[1000:, 0:3] * session.config.accel_scale)
    assert any("(sample 0) to t = " in w and "(sample 999)" in w and "lost at the start" in w
               for w in data.load_warnings)
