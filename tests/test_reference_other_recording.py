"""A reference of another recording is warned even when both rest level at the start (session 9
T9-16): the rates its attitude implies do not follow the gyro's (of this recording they differ
by the gyro's noise and scale error, a few per cent; of another by more than their motion).
And `batch --reference FILE` with several files is refused: one recording's reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, make_session, run_here

from imucal.analysis.reference_check import check_reference_rates
from imucal.io.load import load_imu

FLIGHT = ROOT / "sample_logs" / "flight.mcap"


@pytest.fixture(scope="module")
def flights(sim_dir):
    return [load_imu(make_session(sim_dir, f"refflight{s}", scenario=sc, seed=s))
            for s, sc in ((1, "flight"), (2, "flight"), (3, "drone"))]


def _on(d, ref):
    q = np.full((d.n, 4), np.nan)
    k = min(d.n, ref.n)
    q[:k] = ref.truth_q[:k]
    return q


def test_the_truth_of_the_same_recording_follows_its_gyro(flights):
    for d in flights:
        assert check_reference_rates(d.gyro, d.t, d.truth_q, d.name) is None


def test_another_recordings_reference_is_warned(flights):
    for d, other in zip(flights, flights[1:] + flights[:1], strict=True):
        w = check_reference_rates(d.gyro, d.t, _on(d, other), "ref.csv")
        assert w is not None and w.startswith("ref.csv: its rotation does not follow"), w
        share = float(w.split("by ")[1].split(" %")[0])
        assert share > 100, w  # more than the motion itself (measured 110–480 %)


def test_the_cli_warns_the_documented_case(tmp_path, flights):
    """The tester's: the sample flight's truth as the reference of another simulated flight
    (both take off level): 35° RMSE, and the warning now says why."""
    truth = tmp_path / "fl_truth.csv"
    run_here("export", FLIGHT, "-o", tmp_path / "fl.csv", "--reference", truth)
    other = make_session(tmp_path, "f1", scenario="flight", seed=1)
    proc = run_here("fuse", other, "--reference", truth, "--method", "quaternion")
    assert "fl_truth.csv: its rotation does not follow the gyro's" in proc.stderr
    own = run_here("fuse", FLIGHT, "--reference", truth, "--method", "quaternion")
    assert "does not follow" not in own.stderr
    # batch: one recording's reference for two files is refused
    two = run_here("batch", "fuse", other, FLIGHT, "--reference", truth, "--workers", "0",
                   check=False)
    assert_one_line_error(two, f"--reference {truth} is one recording's reference",
                          "score each file alone")
