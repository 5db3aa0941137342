"""A damaged session's warning names `imucal repair` only when repair has samples to write
(session 9 T9-9): a file cut inside its first chunk of samples recovers none, and its warning
said "`imucal repair … -o FIXED.mcap` writes a complete file" while repair refuses it."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, run_here

STATIC = ROOT / "sample_logs" / "static.mcap"


@pytest.mark.parametrize("size", [5_000, 30_000])
def test_a_cut_without_samples_says_there_is_nothing_to_repair(tmp_path, size):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(STATIC.read_bytes()[:size])
    info = run_here("info", cut, "--json")
    obj = json.loads(info.stdout)
    assert obj["samples"] == 0 and obj["rate_hz"] is None
    warned = [w for w in info.stderr.splitlines() if w.startswith("warning: cut.mcap:")]
    assert len(warned) == 1, info.stderr
    assert "no sample could be recovered" in warned[0] and "nothing to repair" in warned[0]
    assert "imucal repair" not in warned[0] and "copy the file again" in warned[0]
    # …as repair itself says
    rep = run_here("repair", cut, "-o", tmp_path / "x.mcap", check=False)
    assert rep.returncode == 2 and "nothing to repair" in rep.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_a_cut_with_samples_is_still_sent_to_repair_which_writes_them(tmp_path):
    data = STATIC.read_bytes()
    cut = tmp_path / "half.mcap"
    cut.write_bytes(data[:len(data) // 2])
    info = run_here("info", cut, "--json")
    n = json.loads(info.stdout)["samples"]
    assert 0 < n < 17_927
    assert f"recovered {n:,} samples" in info.stderr
    assert "`imucal repair half.mcap -o FIXED.mcap` writes a complete file" in info.stderr
    out = tmp_path / "fixed.mcap"
    run_here("repair", cut, "-o", out)
    assert json.loads(run_here("info", out, "--json").stdout)["samples"] == n
