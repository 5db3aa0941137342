"""``read_session(truth=False)``: a simulated session's ground truth only counted, its values
never decoded (info, calibrate, drift, tempcal, preflight, export without a reference: none of
them looks at it). The read's peak loses the truth's q and ω (56 B per sample), and everything
else the reader says of the file — its losses, its rows out of order, its channels — is what the
whole read says. Peaks are a child process's VmHWM (as tests/test_info_memory.py)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from fakes import chunk_spans

from imucal.session.model import SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter

CHILD = r"""
import sys, warnings
from imucal.session.reader import read_session
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    s = read_session(sys.argv[1], check_blocks=True, truth=sys.argv[2] == "1")
hwm = next(int(line.split()[1]) for line in open("/proc/self/status")
           if line.startswith("VmHWM:"))
print(s.samples, hwm * 1024)
"""


def _peak(path: Path, truth: bool) -> tuple[int, int]:
    out = subprocess.run([sys.executable, "-c", CHILD, str(path), "1" if truth else "0"],
                         check=True, capture_output=True, text=True).stdout.split()
    return int(out[0]), int(out[1])


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_the_truth_left_out_is_off_the_reads_peak(sim_dir, layout):
    """10 minutes at 1 kHz, each layout (the block layout's fast path and the per-sample
    channel's planned path). Measured on a 1 h session (3.57 M samples): 393 → 202 MB."""
    from imucal.sim.simulator import SimSettings, simulate

    path = sim_dir / f"truth_left_out_{layout}.mcap"
    if not path.exists():
        simulate(SimSettings(scenario="static", seed=9, rate_hz=1000.0, duration_s=600.0,
                             gaps=3)).write(path, layout=layout)
    n, whole = _peak(path, True)
    _, lean = _peak(path, False)
    assert n > 500_000
    # q and ω are 56 B per sample; the reader's buffers for them go too
    assert lean <= whole - 40 * n, (whole / n, lean / n)


N = 2400


def _written(directory: Path, layout: str) -> tuple[Path, bytes]:
    rng = np.random.default_rng(11)
    raw = rng.integers(-32768, 32768, (N, 7)).astype(np.int16)
    counter = np.arange(N, dtype=np.uint32)
    dev = np.arange(N, dtype=np.uint64) * 1000 + 17
    log = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.uint64) * 1_000_000
    path = directory / f"t_{layout}.mcap"
    with SessionWriter(path, SensorConfig(source="serial", rate_hz=1000.0), with_truth=True,
                       truth_params={"gravity": 9.81}, chunk_samples=400, layout=layout) as w:
        for a in range(0, N, 400):
            s = slice(a, a + 400)
            w.write_samples(raw[s], counter[s], dev[s], log[s])
            w.write_truth(counter[s], rng.normal(size=(400, 4)), rng.normal(size=(400, 3)),
                          log[s])
    return path, path.read_bytes()


def _both(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_session(path), read_session(path, truth=False)


def _same_but_truth(whole, lean) -> None:
    assert whole.truth is not None and lean.truth is None
    assert lean.truth_left_out and not whole.truth_left_out
    for f in dataclasses.fields(whole):
        if f.name in ("truth", "truth_left_out"):
            continue
        a, b = getattr(whole, f.name), getattr(lean, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b), f.name
        else:
            assert a == b, f.name


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_what_the_truth_tells_of_the_file_is_the_same(tmp_path, layout):
    path, data = _written(tmp_path, layout)
    _same_but_truth(*_both(path))  # whole (the fast and planned paths)
    head, spans, tail = chunk_spans(data)
    moved = tmp_path / "moved.mcap"  # chunks swapped and one written twice: the general path
    order = [*range(len(spans))]
    order[1], order[4] = order[4], order[1]
    moved.write_bytes(head + b"".join(spans[i] for i in [*order, 3]) + tail)
    whole, lean = _both(moved)
    assert whole.truncated and "ground-truth rows" in whole.truncation
    _same_but_truth(whole, lean)
    for fraction in (0.4, 0.75, 0.97):  # cut short: the truth its samples lack is counted
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        whole, lean = _both(cut)
        assert whole.truncated
        _same_but_truth(whole, lean)


def test_a_session_without_truth_has_none_left_out(tmp_path):
    path = tmp_path / "plain.mcap"
    with SessionWriter(path, SensorConfig(source="serial", rate_hz=100.0)) as w:
        w.write_samples(np.zeros((500, 7), np.int16), np.arange(500, dtype=np.uint32),
                        np.arange(500, dtype=np.uint64) * 10_000,
                        1_700_000_000_000_000_000 + np.arange(500, dtype=np.uint64) * 10**7)
    s = read_session(path, truth=False)
    assert s.truth is None and not s.truth_left_out
