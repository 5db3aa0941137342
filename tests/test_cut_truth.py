"""A session cut short counts the ground truth its recovered samples lack (finding T6-21).

Ground truth is one message per sample (the same counter), so in a file cut before its last
truth chunks the reader knows how many truth messages are missing against the samples it
recovered: they are named in the warning, in ``lost_messages`` and in repair's ``imucal.repair``
record, and the repaired copy keeps saying so (docs/session-format.md, "Damage")."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

from imucal.session import schema as ss
from imucal.session.model import SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter

N = 6000


def _written(path: Path, layout: str) -> None:
    """N samples, each with its truth, written in pieces as the simulator does (a piece of
    samples, then its truth)."""
    rng = np.random.default_rng(3)
    raw = rng.integers(-32768, 32768, (N, 7)).astype(np.int16)
    counter = np.arange(N, dtype=np.uint32)
    dev = np.arange(N, dtype=np.uint64) * 5000
    log = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.uint64) * 5_000_000
    q = rng.normal(size=(N, 4))
    omega = rng.normal(size=(N, 3))
    with SessionWriter(path, SensorConfig(source="serial", rate_hz=200.0), with_truth=True,
                       truth_params={"gravity": 9.81}, layout=layout) as w:
        for a in range(0, N, 1000):
            s = slice(a, a + 1000)
            w.write_samples(raw[s], counter[s], dev[s], log[s])
            w.write_truth(counter[s], q[s], omega[s], log[s])


@pytest.fixture(scope="module", params=["blocks", "samples"])
def whole(request, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("t") / f"{request.param}.mcap"
    _written(path, request.param)
    return path


def _read(path: Path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(path)
    return s, " ".join(str(w.message) for w in caught)


@pytest.mark.parametrize("fraction", [0.35, 0.5, 0.7, 0.83, 0.95, 0.999])
def test_a_cut_session_counts_the_truth_its_samples_lack(whole, tmp_path, fraction):
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    s, warned = _read(cut)
    assert s.truncated and s.samples > 0
    truth = np.empty(0, np.uint32) if s.truth is None else s.truth.counter
    # every sample written had its truth: the ones recovered without it are what was lost (the
    # truth of samples after the cut may be kept: its blocks need not end with the samples')
    missing = s.samples - len(set(truth.tolist()) & set(s.counter.tolist()))
    assert s.lost_messages.get(ss.TRUTH_TOPIC, 0) == missing
    if missing:
        assert f"lost {missing:,} ground-truth messages" in warned
    proc = run_here("repair", cut, "-o", tmp_path / "fixed.mcap")
    assert (f"lost {missing:,} ground-truth messages" in proc.stdout + proc.stderr) == bool(missing)
    fixed, warned_again = _read(tmp_path / "fixed.mcap")
    assert not fixed.truncated and not warned_again
    assert fixed.samples == s.samples
    assert fixed.lost_messages == s.lost_messages
    record = json.loads(fixed.metadata[ss.REPAIR_METADATA]["lost_messages"])
    assert record.get(ss.TRUTH_TOPIC, 0) == missing
    info = json.loads(run_here("info", tmp_path / "fixed.mcap", "--json").stdout)
    assert info["lost_messages"] == s.lost_messages and info["truncated"] is False
    # a copy of the copy cut again never counts the same loss twice
    again = tmp_path / "again.mcap"
    fixed_bytes = (tmp_path / "fixed.mcap").read_bytes()
    again.write_bytes(fixed_bytes[: len(fixed_bytes) - 40])  # the footer and part of the summary
    s2, _ = _read(again)
    if s2.samples == s.samples:
        assert s2.lost_messages.get(ss.TRUTH_TOPIC, 0) == missing


def test_the_cuts_tried_lose_truth_in_both_layouts(whole, tmp_path):
    """The cuts above are not all trivial: some lose truth while keeping its samples."""
    data = whole.read_bytes()
    lost = []
    for fraction in (0.5, 0.83):
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        lost.append(_read(cut)[0].lost_messages.get(ss.TRUTH_TOPIC, 0))
    assert max(lost) > 0, lost
