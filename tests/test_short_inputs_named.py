"""Refusals name the input, and a recording too short to calibrate is called that rather than
blamed on a --window that was never given; fuse's text of a 2-sample CSV says what it could
not compute (finding T7-10; docs/conventions.md §3)."""
from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT, assert_one_line_error, run_here

FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.fixture(scope="module")
def two(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("two")
    full = d / "full.csv"
    run_here("export", str(FLIGHT), "-o", str(full))
    out = d / "two.csv"
    out.write_text("".join(full.read_text().splitlines(keepends=True)[:3]))
    return out


def test_calibrate_names_the_input_when_it_finds_no_poses():
    proc = run_here("calibrate", str(FLIGHT), check=False)
    assert_one_line_error(proc, f"{FLIGHT}: found fewer than 4 still poses")


def test_a_two_sample_csv_is_too_short_not_a_window_problem(two):
    proc = run_here("calibrate", str(two), check=False)
    assert_one_line_error(proc, f"{two}: 2 samples over", "too short to calibrate")
    assert "--window" not in proc.stderr
    given = run_here("calibrate", str(two), "--window", "0.3", check=False)
    assert_one_line_error(given, f"{two}: --window 0.3 s is longer than the recording")


def test_fuse_of_two_samples_says_what_it_did_not_compute(two):
    out = run_here("fuse", str(two), "--method", "smoother").stdout
    assert "in-flight gyro drift: not computed" in out
    assert "(not learnt: σ unbounded)" in out  # was "± " and nothing: Rich took [inf…] as markup
