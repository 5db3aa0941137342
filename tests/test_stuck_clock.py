"""A clock that sticks (returns one value for a stretch) or steps coarsely (some VMs, a Raspberry
Pi without an RTC) stamping the samples: the time base must not collapse (a zero or infinite
period, instants that stand still or run back) and says what it saw (docs/session-format.md,
"Sample instants from a clock that sticks"). Before: every stamp equal gave a period of 0 and
t = 0 on every row ("t is 0 s on every row" from calibrate, info silent with duration 0 s); a
clock stuck for 20 s of a minute gave 103.8 Hz (I2C) or instants 19 s off (a text capture)
without a word; 1 s steps gave the stamps themselves as t (5,940 of 5,999 steps zero)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_here
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imucal.algo.timebase import fit_timebase
from imucal.session.model import SensorConfig
from imucal.session.writer import SessionWriter

T0 = 1_700_000_000_000_000_000
ERRORS: list[float] = []  # the largest error of each case, in samples (figures for the docs)


def stamped(n: int, rate_hz: float, seed: int, quantum_s: float = 0.0,
            stuck: tuple[float, float] | None = None, catch_up: bool = True,
            host_stamped: bool = False, drop_every: int = 0):
    """(counter, stamps µs, true instants s from the first sample) of a device sampling at
    ``rate_hz`` (its own regular clock: the truth) whose samples are stamped on arrival (1 ms +
    an exponential 2 ms late) by a clock that reads in steps of ``quantum_s`` and stands still
    over ``stuck`` = (from s, for s), then catching up or going on from where it stopped; a
    text capture's stamps (``host_stamped``) at least 1 µs apart; every ``drop_every``-th
    sample lost (the counter jumps)."""
    rng = np.random.default_rng(seed)
    counter = np.arange(n, dtype=np.int64)
    if drop_every:
        counter = counter[counter % drop_every != drop_every - 1]
    true = counter / rate_hz
    arrive = np.maximum.accumulate(true + 0.001 + rng.exponential(0.002, true.size)) + 100.0
    clock = arrive.copy()
    if stuck is not None:
        a, length = stuck[0] + 100.0, stuck[1]
        inside = (arrive >= a) & (arrive < a + length)
        clock[inside] = a
        if not catch_up:
            clock[arrive >= a + length] -= length
    if quantum_s:
        clock = np.floor(clock / quantum_s) * quantum_s
    clean = np.polyfit(counter - counter[0], arrive, 1)[0]  # (the arrivals on a true clock)
    stamped.reference_s = float(np.abs((counter - counter[0]) * clean - (true - true[0])).max())
    us = np.round(clock * 1e6).astype(np.int64)
    if host_stamped:
        k = np.arange(us.size)  # each at least 1 µs after the one before, however long the
        us = np.maximum.accumulate(us - k) + k  # clock stands (SerialTextSource._stamps)
    return counter, us.astype(np.uint64), true - true[0]


def check_against_truth(tb, true, rate_hz, advancing):
    assert np.isfinite(tb.period_s) and tb.period_s > 0
    assert np.all(np.diff(tb.t) > 0)
    err = np.abs(tb.t - true).max()
    # a quarter of a sample, or what the stamps allow: 4 × the error of the least-squares
    # line through the same arrivals on a clock that neither stuck nor stepped (pieces on either
    # side of a stand halve the leverage; their latency,
    # bunched), plus the ticks' own scatter (a period and the 2 ms of latency) over the
    # leverage of the advancing rows (docs/session-format.md)
    limit = 4.0 * stamped.reference_s + 2.0 * (1 / rate_hz + 0.002) * np.sqrt(12.0 / advancing)
    assert err < max(0.25 / rate_hz, limit), f"instants {err * 1e3:.3f} ms off the truth"
    ERRORS.append(err * rate_hz)
    assert tb.period_s == pytest.approx(1 / rate_hz, rel=2e-4)


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(rate=st.sampled_from([50.0, 100.0, 200.0, 400.0]), seed=st.integers(0, 10_000),
       seconds=st.floats(30.0, 120.0), quantum=st.sampled_from([0.0, 0.004, 0.0156, 0.1, 0.5]),
       stuck_at=st.floats(0.1, 0.8), stuck_for=st.floats(0.0, 25.0), catch_up=st.booleans(),
       host=st.booleans(), drop=st.sampled_from([0, 97]))
def test_a_stuck_or_coarse_clock_keeps_the_instants(rate, seed, seconds, quantum, stuck_at,
                                                    stuck_for, catch_up, host, drop):
    n = int(seconds * rate)
    stuck = (stuck_at * seconds * 0.7, stuck_for) if stuck_for > 0.05 else None
    counter, us, true = stamped(n, rate, seed, quantum, stuck, catch_up, host, drop)
    tb = fit_timebase(counter, us, host_stamped=host, nominal_rate_hz=rate)
    if host and not tb.note:  # stamps that never stood still long: the arrival floor as
        assert np.all(np.diff(tb.t) > 0)  # before (its tolerance: tests/test_text_timestamps)
        return
    check_against_truth(tb, true, rate, int(np.count_nonzero(np.diff(us.astype(float)) > 2)))
    if stuck is not None and stuck_for > 1.0:
        assert "stand still" in tb.note and "the instants are the counter" in tb.note


def test_stamps_that_never_advance_take_the_configured_rate():
    counter, us, _ = stamped(6000, 100.0, 1)
    us[:] = 5_000_000
    tb = fit_timebase(counter, us, nominal_rate_hz=100.0)
    assert tb.period_s == 0.01 and np.allclose(tb.t, np.arange(6000) * 0.01)
    assert not tb.fitted and "giving no sample rate" in tb.note and "configured 100 Hz" in tb.note
    none = fit_timebase(counter, us)  # no rate known: the stamps, said so (no collapse)
    assert "giving no sample rate" in none.note


def _write(path, source, counter, us, rate):
    n = len(counter)
    rng = np.random.default_rng(3)
    raw = rng.integers(-100, 100, (n, 7)).astype(np.int16)
    raw[:, 2] += 16384
    log = (T0 + np.arange(n) * int(1e9 / rate)).astype(np.uint64)
    w = SessionWriter(path, SensorConfig(source=source, rate_hz=rate), layout="blocks")
    w.write_samples(raw, counter.astype(np.uint32), us, log)
    w.close()


@pytest.mark.parametrize("source", ["i2c", "serial-text"])
@pytest.mark.parametrize("case", ["never", "stuck20s", "coarse1s"])
def test_info_says_what_the_clock_did(tmp_path, source, case):
    rate = 100.0
    if case == "never":
        counter, us, true = stamped(6000, rate, 2)
        us[:] = 5_000_000
        said = "giving no sample rate"
    elif case == "stuck20s":
        counter, us, true = stamped(6000, rate, 2, stuck=(20.0, 20.0))
        said = "the longest 1,9"
    else:
        counter, us, true = stamped(6000, rate, 2, quantum_s=1.0)
        said = "stand still over"
    path = tmp_path / "s.mcap"
    _write(path, source, counter, us, rate)
    r = run_here("info", "--json", str(path))
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["rate_hz"] == pytest.approx(rate, rel=1e-3)
    assert info["duration_s"] == pytest.approx(true[-1], abs=0.0025)
    assert any(said in n and "the instants are the counter" in n for n in info["notes"])
    assert "Traceback" not in r.stderr
