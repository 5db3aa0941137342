"""Refusals name the input, and a recording too short to calibrate is called that rather than
blamed on a --window that was never given; fuse's text of a 2-sample CSV says what it could
not compute (finding T7-10; docs/conventions.md §3)."""
from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT, SHARED_DATA, assert_one_line_error, run_here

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


def test_preflight_drift_and_repair_refusals_name_the_input_and_the_fix(tmp_path):
    """Finding T8-5: the preflight path's too-short refusal, drift's no-whole-window refusal of a
    gappy ULog, and repair of an empty file name the input first and say what to do."""
    short = tmp_path / "short.mcap"
    run_here("simulate", "static", "-o", str(short), "--duration", "3")
    proc = run_here("calibrate", str(short), "--method", "preflight", check=False)
    assert_one_line_error(proc, f"{short}: preflight calibration needs at least 10 s",
                          "this session has 3.0 s", "record 10 s or more")
    assert proc.returncode == 2
    ulg = SHARED_DATA / "flight_logs" / "sample_logging_tagged_and_default_params.ulg"
    if ulg.exists():  # CI has ../shared beside the checkout
        proc = run_here("drift", str(ulg), check=False)
        # 2,028 samples in 666 gap-free stretches: the cause, then the two ways out
        assert_one_line_error(proc, f"{ulg}: no gap-free stretch holds a whole window",
                              "665 gaps", "--window 29 or less", "record without gaps")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    proc = run_here("repair", str(empty), "-o", str(tmp_path / "e2.mcap"), check=False)
    assert_one_line_error(proc, f"{empty}: the file is empty (0 bytes)")
    assert proc.returncode == 2 and not (tmp_path / "e2.mcap").exists()
