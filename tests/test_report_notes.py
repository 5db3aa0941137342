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
    html = (tmp_path / "ulg.html").read_text()
    assert "Not computed" in html and "665 gaps" in html

