"""`batch report`'s -o is checked against every file the run writes in --report-dir: each
board's NAME.html and its NAME.summary.csv (docs/batch.md; tester12's T12-18: -o
REPORT_DIR/NAME.summary.csv had replaced that board's own summary with the batch's)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import assert_one_line_error, make_session, run_here

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fleet12g")
    for seed in (11, 12):
        make_session(d, f"s{seed}", scenario="static", seed=seed, duration_s=60.0)
    return d


def test_o_naming_a_boards_summary_csv_is_refused_before_anything_is_written(fleet, tmp_path):
    rep = tmp_path / "rep"
    proc = run_here("batch", "report", fleet, "--workers", "0", "--report-dir", rep,
                    "-o", rep / "s11.summary.csv", check=False)
    assert proc.returncode == 2
    assert_one_line_error(proc, f"-o {rep / 's11.summary.csv'}", "--report-dir s11.summary.csv",
                          "same file", "different names", "nothing was written")
    assert not rep.exists()  # refused before the folder was made


def test_a_rerun_with_o_over_a_boards_summary_leaves_that_summary_whole(fleet, tmp_path):
    rep = tmp_path / "rep"
    run_here("batch", "report", fleet, "--workers", "0", "--report-dir", rep,
             "-o", rep / "index.csv")
    own = rep / "s11.summary.csv"
    before = own.read_bytes()
    # the board's own summary: the report's table rows, not the batch's one row per file
    assert before.split(b"\n", 1)[0].decode().strip() == "source,table,name,axis,value,unit,note"
    for o in (own, rep / "s12.summary.csv", rep / "s12.html"):
        proc = run_here("batch", "report", fleet, "--workers", "0", "--report-dir", rep,
                        "-o", o, "--force", check=False)
        assert_one_line_error(proc, "same file", f"--report-dir {o.name}")
    assert own.read_bytes() == before
    index = (rep / "index.csv").read_text().splitlines()
    assert len(index) == 3 and index[0].startswith("file,")  # a header and the two boards


def test_the_made_unique_names_summaries_are_checked_too(fleet, tmp_path):
    """Two inputs named s11 get s11.html and s11-2.html; -o s11-2.summary.csv is refused."""
    other = tmp_path / "b"
    other.mkdir()
    (other / "s11.mcap").write_bytes((fleet / "s11.mcap").read_bytes())
    rep = tmp_path / "rep"
    proc = run_here("batch", "report", fleet / "s11.mcap", other / "s11.mcap", "--workers", "0",
                    "--report-dir", rep, "-o", rep / "s11-2.summary.csv", check=False)
    assert_one_line_error(proc, "--report-dir s11-2.summary.csv", "same file")
    assert not rep.exists()
