"""The fresh-eyes tester's findings that were left open (wording, consistency of options and
outputs across commands): each reproduced as a user runs the CLI."""

from conftest import ROOT, assert_one_line_error, run_cli

MULTI = ROOT / "sample_logs" / "multi_position.mcap"
STATIC = ROOT / "sample_logs" / "static.mcap"


def test_calibrate_window_longer_than_the_still_start_is_worded_as_such():
    """`--window 1e9` used to say "the sensor moves after 0.0 s"."""
    proc = run_cli("calibrate", MULTI, "--no-annotations", "--window", "1e9", check=False)
    assert_one_line_error(proc, "--window 1e+09 s is not shorter than the still start",
                          "--init 10 s")
    assert "moves after" not in proc.stderr and proc.returncode == 2


def test_calibrate_window_longer_than_the_recording_names_the_recording():
    proc = run_cli("calibrate", MULTI, "--no-annotations", "--threshold", "1", "--window",
                   "1e9", check=False)
    assert_one_line_error(proc, "--window 1e+09 s is longer than the recording (223.1 s)")


def test_drift_window_too_long_for_the_recording_suggests_a_window_that_fits():
    proc = run_cli("drift", STATIC, "--window", "900000", check=False)
    assert_one_line_error(proc, "17,927 samples is too short", "--window of at most 1,792")
