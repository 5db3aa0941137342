"""A sensor that stops measuring mid-recording (finding T11-6): from some sample on, or for a
stretch, all six axes repeat one sample's values exactly (0 after a brown-out, the last values
read on a hung I2C bus, the logger writing on). Read without a word before: fuse wrote an
attitude through 167° of roll for the dead half and drift's accelerometer mean was half of
gravity. Now refused in one line naming the stretch (docs/conventions.md §3.1)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here

from imucal.io.load import DEAD_STRETCH_ROWS, dead_stretch
from imucal.session.reader import read_session
from imucal.session.writer import write_session

STATIC = ROOT / "sample_logs" / "static.mcap"


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> tuple[np.ndarray, str]:
    path = tmp_path_factory.mktemp("dead") / "static.csv"
    run_here("export", STATIC, "-o", path)
    header = path.read_text().split("\n", 1)[0]
    return np.loadtxt(path, delimiter=",", skiprows=1)[:3000], header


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


def test_a_session_whose_counts_stop_changing_is_refused(tmp_path):
    """A captured session (not a simulation, whose noise-free poses may hold still counts):
    from sample 5,000 on the chip's registers read 0."""
    session = read_session(STATIC)
    raw = session.raw.copy()
    raw[5000:, [0, 1, 2, 4, 5, 6]] = 0
    path = tmp_path / "dead.mcap"
    write_session(path, dataclasses.replace(
        session, raw=raw, truth=None, config=dataclasses.replace(session.config,
                                                                 source="serial")))
    proc = run_here("drift", path, check=False)
    assert_one_line_error(proc, "dead.mcap", "read 0 on every axis", "(sample 5,000) to the end",
                          "stopped measuring")
