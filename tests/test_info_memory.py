"""`imucal info` of a session never decodes the ground truth into its data (it only counts it):
its peak is the session read's, not the read's plus the decoded samples beside the truth
(session 7, T7-8: 170 B per sample, more than export or drift), and what it reports is what the
whole-session description gave. Peaks are each child process's peak RSS (tracemalloc counts
buffers the reader allocates but never touches), from /proc/self/status' VmHWM."""

import json
import subprocess
import sys
import warnings

import pytest

from imucal.analysis.info import _add_data, _session_info, describe
from imucal.io.imu_data import from_session
from imucal.session.reader import read_session

CHILD = r"""
import json, sys, warnings
from imucal.analysis.info import _add_data, _session_info, describe
from imucal.io.imu_data import from_session
from imucal.session.reader import read_session
path, mode = sys.argv[1], sys.argv[2]
if mode == "read":
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(path, check_blocks=True)
    n = s.samples
elif mode == "info":
    n = describe(path)["samples"]
else:  # info as it was: the whole session, its truth too, and its data decoded beside it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(path, check_blocks=True)
    info = _session_info(path, s)
    _add_data(info, from_session(s))
    n = info["samples"]
# VmHWM is this process image's own peak; ru_maxrss keeps the forking parent's RSS across
# fork and exec (a pytest worker grown to 1 GB made all three children report that)
hwm = next(int(line.split()[1]) for line in open("/proc/self/status")
           if line.startswith("VmHWM:"))
print(n, hwm * 1024)
"""


def _peak(path, mode: str) -> tuple[int, int]:
    out = subprocess.run([sys.executable, "-c", CHILD, str(path), mode], check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[0]), int(out[1])


def _whole(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        session = read_session(path, check_blocks=True)
    info = _session_info(path, session)
    _add_data(info, from_session(session))
    return info


def test_info_peaks_at_the_read_and_says_the_same(sim_dir):
    """20 minutes at 1 kHz (the reader's own buffers are a smaller share of a longer one)."""
    from imucal.sim.simulator import SimSettings, simulate

    path = sim_dir / "info_mem.mcap"
    if not path.exists():
        simulate(SimSettings(scenario="static", seed=9, rate_hz=1000.0, duration_s=1200.0,
                             gaps=3)).write(path)
    n, read = _peak(path, "read")
    _, info = _peak(path, "info")
    _, whole = _peak(path, "whole")
    assert n > 1_000_000
    # the decoded samples (t, accel, gyro, temp, saturated: 70 B per sample) and the session's
    # other arrays (26 B) fit under the read's peak once the truth (60 B) and the host's log
    # times (8 B) are let go; kept, they came on top of it
    assert info <= read + 10 * n, (read / n, info / n, whole / n)
    # and under it: the truth's values never decoded (read_session(truth=False)), nor the
    # samples' float arrays (info's figures from the counts): on a 1 h 1 kHz session info's
    # peak 403 -> 294 MB (the read's with the truth: 393 MB)
    assert info <= read - 15 * n, (read / n, info / n, whole / n)
    assert whole >= read + 30 * n, (read / n, info / n, whole / n)  # what the test tells apart
    described = describe(path)
    assert described["has_truth"] and described["gap_count"] == 3
    assert json.dumps(described, sort_keys=True) == json.dumps(_whole(path), sort_keys=True)


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_info_of_a_small_session_is_unchanged(sim_dir, layout):
    from imucal.sim.simulator import SimSettings, simulate

    path = sim_dir / f"info_small_{layout}.mcap"
    if not path.exists():
        simulate(SimSettings(scenario="flight", seed=3, duration_s=20.0, gaps=2)).write(
            path, layout=layout, ros_imu=True)
    described = describe(path)
    assert described["has_truth"] and described["gap_count"] >= 1
    assert json.dumps(described, sort_keys=True) == json.dumps(_whole(path), sort_keys=True)
