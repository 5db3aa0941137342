"""The host's clock set back (an NTP correction of −0.5 … −30 s) mid-recording, the samples
stamped a read at a time (a busy USB host: one log time for a read's samples), maybe around a
device restart (docs/session-format.md, "A device that restarts"). Before: a step back of 5 s
or more at a restart, or a restart inside one read's samples, lost the run before it as
"sharing a counter with different values" (200 of 3,000 samples kept); 30 s back anywhere in a
recording with a restart kept 1,000-1,400 of 3,000 and found the restart at the wrong row."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_restart import read_warned, restarted, write

from imucal.algo.timebase import RUN_JOIN_S
from imucal.io.load import load_imu

PERIOD_S = 0.01
ERRORS: list[float] = []  # the largest error of each case away from the step, in samples


def true_t(n: int, starts: list[int], off_s: list[float]) -> np.ndarray:
    """The samples' true instants (s from the first) of :func:`test_restart.restarted`."""
    run = np.zeros(n, int)
    for s in starts:
        run[s:] += 1
    return np.arange(n) * PERIOD_S + np.concatenate([[0.0], np.cumsum(off_s)])[run]


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_a_clock_set_back_keeps_every_sample_and_each_restart(tmp_path_factory, data):
    n = data.draw(st.integers(1200, 4000), label="n")
    starts = sorted(data.draw(st.sets(st.integers(300, n - 300), max_size=2), label="restarts"))
    if len(starts) == 2 and starts[1] - starts[0] < 300:
        starts = starts[:1]
    off = [data.draw(st.floats(0.2, 5.0), label="off") for _ in starts]
    step_at = data.draw(st.integers(1, n - 1), label="step at")
    step_s = data.draw(st.floats(0.5, 30.0), label="step back s")
    read = data.draw(st.sampled_from([1, 8, 24, 48]), label="samples per read")
    layout = data.draw(st.sampled_from(["blocks", "samples"]), label="layout")
    counter, dev, log = restarted(n, starts, off)
    log = log.astype(np.int64)
    if read > 1:  # a read's samples share its time, a few ms after its last sample
        last = np.minimum((np.arange(n) // read + 1) * read - 1, n - 1)
        log = log[last] + 3_000_000
    log[step_at:] -= int(step_s * 1e9)
    d = tmp_path_factory.mktemp("step")
    path = d / "w.mcap"
    raw = write(path, counter, dev, log.astype(np.uint64), layout)
    s, warned = read_warned(path)
    assert s.samples == n and np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.restarts == starts and s.dropped == 0 and not s.truncated
    assert not any("steps back or repeats" in w for w in warned)  # no damage seen
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data_ = load_imu(path)
    assert np.all(np.diff(data_.t) > 0)
    err = np.abs(data_.t - true_t(n, starts, off))
    near = [i for i in starts if abs((step_at - i) * PERIOD_S) < RUN_JOIN_S + 0.1]
    # the runs joined on the host's clock where it ran on: within a quarter sample of the truth
    # (before the least arrival offset, the median: up to 19.5 samples off for 48-sample reads)
    join = 0.25 * PERIOD_S
    if not near:
        assert err.max() < join
        ERRORS.append(err.max() / PERIOD_S)
    else:  # the clock set back while the board was off: the gap it measured is off by the step
        assert err.max() <= step_s + join


def test_a_restart_inside_one_read(tmp_path):
    # 24 samples a read sharing one log time, the device restarting inside a read: before,
    # the log time standing at the restart hid it and 2,800 of 3,000 samples were dropped
    counter, dev, log = restarted(3000, [1400], [1.5])
    last = np.minimum((np.arange(3000) // 24 + 1) * 24 - 1, 2999)
    log = log[last] + 3_000_000
    path = tmp_path / "r.mcap"
    raw = write(path, counter, dev, log, "blocks")
    s, warned = read_warned(path)
    assert s.samples == 3000 and np.array_equal(s.raw, raw) and s.restarts == [1400]
    assert len(warned) == 1 and "restarted once" in warned[0]


@pytest.mark.parametrize("step_s", [0.0, -0.5, -5.0, -30.0, 2.0])
def test_device_clock_rate_across_a_clock_step(step_s):
    # 10 minutes at 100 Hz of a device clock 20 ppm slow, arrivals 2 ms + exp(2 ms) late, the
    # host's clock set by step_s half-way: before, -0.5 s gave 1,648 ppm (σ 104), -30 s 111,301
    from imucal.algo.timebase import device_clock_rate

    rng = np.random.default_rng(0)
    n = 60_000
    t = np.arange(n) * PERIOD_S
    host = 1_700_000_000_000_000_000 + np.round(
        (t * (1 + 20e-6) + 0.002 + rng.exponential(0.002, n)) * 1e9).astype(np.int64)
    host[n // 2:] += int(step_s * 1e9)
    dc = device_clock_rate(t, host)
    assert dc is not None
    assert abs(dc.rate_error_ppm - (1 / (1 + 20e-6) - 1) * 1e6) < 0.1
    assert dc.baseline_s > (290 if step_s else 599)
