"""``report --reference`` of a still recording scores the attitude against it (finding T9-17):
the reference was read and its coverage warned about, then dropped — no attitude section, the
RMSE nowhere. The section's RMSE is the one ``fuse`` prints for the same recording and
reference (the report's default method, complementary)."""

from __future__ import annotations

import json
import re

import pytest
from conftest import run_here


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    d = tmp_path_factory.mktemp("still_ref")
    session = d / "still.mcap"
    run_here("simulate", "static", "-o", str(session), "--duration", "40", "--seed", "3")
    ref = d / "ref.csv"
    run_here("export", str(session), "-o", str(d / "still.csv"), "--reference", str(ref))
    return session, ref


def test_a_still_recording_with_a_reference_gets_its_attitude_scored(still, tmp_path):
    session, ref = still
    out = tmp_path / "r.html"
    run_here("report", str(session), "--reference", str(ref), "-o", str(out))
    html = out.read_text()
    m = re.search(r"Inclination RMSE against the reference: ([0-9.]+)°", html)
    assert m is not None and "<h2>Attitude (complementary)" in html  # was: neither
    fused = json.loads(run_here("fuse", str(session), "--reference", str(ref), "--method",
                                "complementary", "--json").stdout)
    assert float(m.group(1)) == pytest.approx(fused["inclination_rmse_deg"], abs=5e-4)
    assert fused["inclination_rmse_deg"] < 5.0  # its own truth: the uncalibrated board's 2.6°


def test_without_a_reference_a_still_recording_has_no_attitude(still, tmp_path):
    session, _ = still
    out = tmp_path / "r.html"
    run_here("report", str(session), "-o", str(out))
    assert "<h2>Attitude" not in out.read_text()  # the simulated truth alone adds none
