"""A CSV's t that cannot be an MPU-6050's clock in seconds is refused in one line: one that
never advances or stops advancing (finding T8-20: an internal error, or "its resolution is
coarser than the sample period"), and one 1000× too fast (finding T8-21: read without a
word, noise densities 30× too low)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here, static_csv_rows

STATIC = ROOT / "sample_logs" / "static.mcap"


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> tuple[np.ndarray, str]:
    return static_csv_rows(tmp_path_factory, 2000)


def _write(path: Path, data: np.ndarray, header: str, tfmt: str = "%.6f") -> Path:
    np.savetxt(path, data, delimiter=",", header=header, comments="",
               fmt=[tfmt] + ["%.9g"] * (data.shape[1] - 1))
    return path


@pytest.mark.parametrize("value", [5.0, 0.0, 2147.483647])
@pytest.mark.parametrize("command", ["info", "drift", "fuse"])
def test_a_t_that_never_advances_is_refused(rows, tmp_path, value, command):
    data, header = rows
    data = data.copy()
    data[:, 0] = value
    path = _write(tmp_path / "const_t.csv", data, header)
    proc = run_here(command, path, check=False)
    assert_one_line_error(proc, "const_t.csv", "on every row", "t must increase")


def test_two_rows_of_one_t_are_refused(rows, tmp_path):
    data, header = rows
    data = data[:2].copy()
    data[:, 0] = 1.0
    proc = run_here("info", _write(tmp_path / "two.csv", data, header), check=False)
    assert_one_line_error(proc, "two.csv", "on every row")


def test_a_clock_that_stops_is_named(rows, tmp_path):
    data, header = rows
    data = data.copy()
    data[1000:, 0] = data[999, 0]
    proc = run_here("info", _write(tmp_path / "stuck.csv", data, header), check=False)
    assert_one_line_error(proc, "stuck.csv", "t stops advancing at line 1001", "last 1,001 rows")
    assert "coarser" not in proc.stderr


@pytest.mark.parametrize(("factor", "fmt"), [(1e-3, "%.9f"), (1e-5, "%.12f")])
def test_a_t_1000_times_too_fast_is_refused(rows, tmp_path, factor, fmt):
    data, header = rows
    data = data.copy()
    data[:, 0] *= factor
    path = _write(tmp_path / "fast.csv", data, header, fmt)
    for command in ("info", "drift"):
        proc = run_here(command, path, check=False)
        assert_one_line_error(proc, "fast.csv", "above the MPU-6050's fastest", "multiply")


def test_an_8_khz_csv_is_still_read(rows, tmp_path):
    data, header = rows
    data = data.copy()
    data[:, 0] = np.arange(len(data)) / 7900.0
    run_here("info", _write(tmp_path / "fast_ok.csv", data, header, "%.9f"))


@pytest.mark.parametrize("command", ["info", "drift", "fuse"])
def test_a_t_that_restarts_is_named_a_restart_not_rows_to_sort(rows, tmp_path, command):
    """Finding T11-5: from row 1,000 on, t 5 s less (a logger or board that reset, its clock
    from 0 again, the logger writing on). Refused as "time goes backwards … sort the rows";
    sorted as advised, the two runs interleave into one recording at twice the rate, which
    every command read without a word (the tester's: 198 Hz, noise densities 30 % low). Now
    named as a restart with the fixes that keep the runs apart; two rows out of order still
    get the advice to sort."""
    data, header = rows
    data = data.copy()
    data[999:, 0] -= 5.0
    path = _write(tmp_path / "restart.csv", data, header)
    proc = run_here(command, path, check=False)
    assert_one_line_error(proc, "restart.csv", "t restarts at line 1001", "sample periods",
                          "split the samples at line 1001", "add the first run's end")
    assert "sort the rows or" not in proc.stderr
    swapped = data.copy()
    swapped[999:, 0] += 5.0
    swapped[[100, 101]] = swapped[[101, 100]]
    proc = run_here(command, _write(tmp_path / "swapped.csv", swapped, header), check=False)
    assert_one_line_error(proc, "swapped.csv", "time goes backwards at line 103",
                          "sort the rows")
