"""What a report leaves out it says (finding T8-1): a still recording that drift refuses (a
flight log whose gaps leave no whole window) gets the refusal where the drift and noise
section would be, and on the command's output — not a report of raw plots alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, run_here

from imucal.analysis.report_plan import analyse
from imucal.io.load import load_imu
from imucal.report.html_report import Report
from imucal.report.session_report import add_sections

PX4 = SHARED_DATA / "flight_logs" / "sample_logging_tagged_and_default_params.ulg"


def test_a_still_recording_drift_refuses_says_why():
    raw = load_imu(ROOT / "sample_logs" / "static.mcap")
    idx = np.arange(60, raw.n, 60)  # a sample lost every 60: no gap-free window of 100
    gappy = dataclasses.replace(raw, gaps=np.stack([idx, np.ones_like(idx)], axis=1))
    c = analyse(gappy)
    assert c.drift is None and c.drift_note is not None
    assert f"{len(idx):,} gaps" in c.drift_note and "--window" in c.drift_note
    rep = Report("r", "")
    add_sections(rep, c)
    html = rep.render()
    assert "Allan deviation and noise parameters" in html and "Not computed" in html
    assert c.drift_note.split(": ", 1)[1][:40] in html


def test_a_whole_still_recording_has_no_note():
    c = analyse(load_imu(ROOT / "sample_logs" / "static.mcap"))
    assert c.drift is not None and c.drift_note is None


@pytest.mark.skipif(not PX4.exists(), reason="no shared data")
def test_the_px4_log_of_the_finding(tmp_path):
    proc = run_here("report", PX4, "-o", tmp_path / "ulg.html")
    assert "note: no drift and noise section" in proc.stdout and "--window 29" in proc.stdout
    # tester10's T10-5: report has no --window; the note says whose option it is
    assert f"(the option named is imucal drift's: `imucal drift {PX4} --window …`)" \
        in proc.stdout
    html = (tmp_path / "ulg.html").read_text()
    assert "Not computed" in html and "665 gaps" in html
    assert "the option named is imucal drift&#x27;s" in html


def test_a_still_recording_with_one_pose_gets_no_advice_to_record_poses():
    """tester10's T10-5 addendum: a still recording (its one pose annotation made the report
    try a calibration) was told to record six poses and given --min-poses, which report lacks."""
    raw = load_imu(ROOT / "sample_logs" / "static.mcap")
    assert len(raw.poses) == 1
    c = analyse(raw)
    assert c.calibration is None and c.drift is not None
    assert c.calibration_note == ("a still recording in one orientation: no poses to calibrate "
                                  "(its drift and noise are analysed)")


def test_calibrate_options_in_a_report_note_are_named_as_calibrate_s():
    from imucal.analysis.report_plan import try_calibrate

    raw = load_imu(ROOT / "sample_logs" / "static.mcap")
    found, note = try_calibrate(raw)
    assert found is None and note is not None and "--min-poses" in note
    assert note.endswith("(the option named is imucal calibrate's: `imucal calibrate "
                         f"{raw.shown} --min-poses …`)"), note


def test_an_unresolved_noise_term_is_its_upper_bound_in_the_report(tmp_path):
    """Finding T8-4: drift shows `≤ 1.24e-03` (not resolved, an upper bound) where the report
    showed "—" (no such term), the summary an empty value without a note, and the Kalibr line
    the bound as if fitted."""
    from imucal.analysis.drift import drift
    from imucal.report.session_report import summary_rows

    raw = load_imu(ROOT / "sample_logs" / "static.mcap")
    c = analyse(raw)
    assert c.drift is not None
    bounds = [(s, t, ax, ub) for s in ("accel", "gyro")
              for t in ("white", "random_walk", "bias_instability")
              for ax, ub in zip("xyz", c.drift.sensors[s].upper_bounds(t), strict=True)
              if ub is not None]
    assert bounds, "the sample log resolves every term: the test needs one that it does not"
    sensor, term, ax, ub = bounds[0]
    rep = Report("r", "")
    add_sections(rep, c)
    html = rep.render()
    assert f"≤ {ub:.3e}" in html and "not resolved" in html
    rows = {(r[2], r[3]): r for r in summary_rows(c, "static.mcap")}
    row = rows[(f"{sensor}_{term}", ax)]
    assert row[4] == "" and f"at most {ub:.3g}" in row[6], row
    k = drift(raw).kalibr()  # its accelerometer random walk is the x axis' bound
    assert any(n.startswith("accelerometer_random_walk: an upper bound") for n in k["notes"])
    assert f"≤ {k['accelerometer_random_walk']:.3e} m/s³/√Hz" in html
    assert "≤ : an upper bound" in html


def test_fuse_and_sweep_warnings_name_their_options_as_those_commands(tmp_path):
    """Finding T11-3: the report printed fuse's and sweep's warnings as they are, their fixes
    naming options `report` does not take: "… or compensation --form vector" and "widen the
    grid (--gains)" (`imucal report … --form vector`: "No such option: --form"). Now each such
    warning says whose option it is and how to run it; --method, which report takes, stays."""
    from imucal.analysis.report_plan import options_of
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path / "fl4.mcap"
    simulate(SimSettings(scenario="flight", seed=4)).write(path)
    raw = load_imu(path)
    c = analyse(raw)
    said = [w for f, _ in c.fused for w in f.warnings] + (c.sweep.warnings if c.sweep else [])
    form = [w for w in said if "--form vector" in w]
    assert form and all(
        f"(the option named is imucal fuse's: `imucal fuse {raw.shown} --method "
        "compensation --form vector`)" in w for w in form), form
    grid = options_of("sweep", "the best value is the grid's first (0.740741): the optimum may "
                      "lie beyond it; widen the grid (--gains)", raw)
    assert grid.endswith(f"(the option named is imucal sweep's: `imucal sweep {raw.shown} "
                         "--gains …`)"), grid
    assert options_of("fuse", "use --method quaternion", raw) == "use --method quaternion"


def test_the_options_report_takes_are_those_it_lists():
    """options_of passes the options report takes itself (REPORT_OPTIONS): the same set as
    `imucal report --help` lists."""
    import re

    from imucal.analysis.report_plan import REPORT_OPTIONS

    shown = set(re.findall(r"--[a-z][a-z0-9-]*", run_here("report", "--help").stdout))
    assert shown - {"--help"} == REPORT_OPTIONS
