"""A text sketch's lines are stamped as they arrive, and their instants are fitted under the
earliest arrivals (finding T7-5: every line of one read shared a stamp, so t repeated, the
in-flight drift divided by zero steps and the exported CSV was refused)."""
from __future__ import annotations

import numpy as np
import pytest

from imucal.algo.timebase import fit_timebase
from imucal.device import sources
from imucal.device.sources import SerialTextSource

RATE_HZ = 200.0
P_S = 1.0 / RATE_HZ


def _arrivals(n: int, seed: int, slips: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray,
                                                                       np.ndarray]:
    """(counter, stamps µs, true instants s) of a sketch printing at RATE_HZ (its crystal 30 ppm
    off) whose lines reach the host in a USB adapter's packets (flushed every 16 ms), read with
    host jitter and a 120 ms stall every few seconds (the lines queue up), stamped as
    SerialTextSource stamps a read's lines; at each index in ``slips`` a line is lost in a merge
    (a sample the host's line counter misses)."""
    rng = np.random.default_rng(seed)
    true = np.arange(n) * P_S * (1 + 3e-5)
    packet = 0.016
    read_at = np.ceil(true / packet) * packet  # the packet that carries each line
    jitter = rng.exponential(0.0004, int(read_at[-1] / packet) + 2)
    read_at = read_at + jitter[np.round(read_at / packet).astype(int)]
    for at in range(int(3 / P_S), n, int(4.3 / P_S)):  # a stall: lines wait for the next read
        stop = np.searchsorted(true, true[at] + 0.12)
        read_at[at:stop] = read_at[stop] if stop < n else read_at[at] + 0.12
    read_at = np.maximum.accumulate(read_at)
    keep = np.ones(n, bool)
    keep[list(slips)] = False
    counter = np.cumsum(keep) - 1  # the host counts lines: a merged one is not seen
    stamps = np.empty(n)
    last = -1.0
    reads, first = np.unique(read_at, return_index=True)
    bounds = [*first.tolist(), n]
    for r, a, b in zip(reads, bounds[:-1], bounds[1:], strict=True):
        for j in range(a, b):  # the last line of a read at its time, the others back from it
            stamps[j] = max(r - (b - 1 - j) * P_S, last + 1e-6)
            last = stamps[j]
    return counter[keep], np.round(stamps[keep] * 1e6).astype(np.uint64), true[keep]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("slips", [(), (700, 1800, 2600)])
def test_instants_under_bursty_arrivals(seed, slips):
    counter, stamps, true = _arrivals(3000, seed, slips)
    plain = fit_timebase(counter, stamps)
    tb = fit_timebase(counter, stamps, host_stamped=True)
    truth = true - true[0]
    err = tb.t - truth
    err -= np.median(err)  # the least latency is a constant offset
    raw_err = (stamps - stamps[0]) * 1e-6 - truth
    raw_err -= np.median(raw_err)
    assert not plain.fitted  # the bursts are far over a quarter period
    assert tb.fitted and np.all(np.diff(tb.t) > 0)
    assert np.percentile(np.abs(err), 99) < 0.25 * P_S  # within a quarter period
    assert np.percentile(np.abs(raw_err), 99) > 0.5 * P_S  # the stamps alone are not
    assert abs(tb.period_s - P_S) / P_S < 2e-3


def test_a_host_stamped_fit_keeps_a_clean_fit_exact():
    counter = np.arange(1000)
    stamps = (np.arange(1000) * 5000 + 7).astype(np.uint64)
    a = fit_timebase(counter, stamps)
    b = fit_timebase(counter, stamps, host_stamped=True)
    assert a.fitted and np.array_equal(a.t, b.t)


class _Port:
    """A serial port that delivers the queued byte strings, one per read."""

    def __init__(self, reads: list[bytes]) -> None:
        self.reads = reads
        self.timeout = 0.1

    @property
    def in_waiting(self) -> int:
        return len(self.reads[0]) if self.reads else 0

    def read(self, _n: int) -> bytes:
        return self.reads.pop(0) if self.reads else b""

    def close(self) -> None:
        pass


def test_lines_of_one_read_get_their_own_stamps(monkeypatch):
    lines = [b"%d %d %d 1 2 3\n" % (i, -i, 16000 + i) for i in range(40)]
    reads = [b"".join(lines[0:10]), b"".join(lines[10:13]), b"".join(lines[13:40])]
    clock = {"t": 1_000_000_000}
    monkeypatch.setattr(sources.time, "monotonic_ns", lambda: clock["t"])
    monkeypatch.setattr(sources, "_now_ns", lambda: 1_700_000_000_000_000_000 + clock["t"])
    src = SerialTextSource(_Port(reads), 115200, 2, 250, RATE_HZ)
    chunks = []
    for step_ms in (50, 16, 160):
        clock["t"] += step_ms * 1_000_000
        c = src.read(0.1)
        if c is not None:
            chunks.append(c)
    clock["t"] += 3_000_000_000  # the capture ends long after the last line arrived
    chunks.append(src.flush())
    dev = np.concatenate([c.device_time_us for c in chunks]).astype(np.int64)
    log = np.concatenate([c.log_time_ns for c in chunks]).astype(np.int64)
    assert len(dev) == 40 and np.all(np.diff(dev) > 0) and np.all(np.diff(log) > 0)
    # the last read's 27 lines: the last at the read's time, the others 5 ms apart before it
    assert dev[-1] == (50 + 16 + 160) * 1000
    assert np.all(np.diff(dev[13:]) == 5000)
    # the held line keeps its arrival stamp, not the flush's 3 s later
    assert log[-1] - log[0] < 1_000_000_000
