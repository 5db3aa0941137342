"""Chunks swapped or written twice (a copy tool, a file system, a ``cat``-joined file; finding
R6-1): in either layout the reader warns in one line, marks the session damaged and gives the
samples and ground truth back in counter order without the repeats; ``repair`` writes that
order and records the problem in ``imucal.repair`` (docs/session-format.md)."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from fakes import chunk_spans
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imucal.commands.repair import repair_metadata
from imucal.session import schema as ss
from imucal.session.model import SensorConfig, unwrap_counter
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter, write_session

N = 2400


class Written:
    """A session of known content and the byte spans of its chunks (each with its indexes)."""

    def __init__(self, directory: Path, layout: str, first: int) -> None:
        rng = np.random.default_rng(7)
        self.raw = rng.integers(-32768, 32768, (N, 7)).astype(np.int16)
        self.counter = ((first + np.arange(N, dtype=np.int64)) % (1 << 32)).astype(np.uint32)
        self.dev = (np.arange(N, dtype=np.uint64) * 1000 + 17).astype(np.uint64)
        self.log = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.uint64) * 1_000_000
        self.q = rng.normal(size=(N, 4))
        self.omega = rng.normal(size=(N, 3))
        self.path = directory / f"w_{layout}_{first}.mcap"
        w = SessionWriter(self.path, SensorConfig(source="serial", rate_hz=1000.0),
                          with_truth=True, truth_params={"gravity": 9.81},
                          chunk_samples=400, layout=layout)
        w.write_samples(self.raw, self.counter, self.dev, self.log)
        w.write_truth(self.counter, self.q, self.omega, self.log)
        w.close()
        self.data = self.path.read_bytes()
        self.head, self.spans, self.tail = chunk_spans(self.data)
        assert len(self.spans) >= 6


@pytest.fixture(scope="module", params=[("blocks", 0), ("samples", 0),
                                        ("blocks", (1 << 32) - 1000)],
                ids=["blocks", "samples", "blocks-rollover"])
def written(request, tmp_path_factory) -> Written:
    return Written(tmp_path_factory.mktemp("order"), *request.param)


def test_a_real_rollover_is_not_a_step_back():
    c = np.array([2**32 - 2, 2**32 - 1, 0, 1, 3], dtype=np.uint32)
    assert unwrap_counter(c).tolist() == [2**32 - 2, 2**32 - 1, 2**32, 2**32 + 1, 2**32 + 3]
    back = np.array([5000, 5001, 1000, 1001], dtype=np.uint32)  # was read as a 2³² jump
    assert unwrap_counter(back).tolist() == [5000, 5001, 1000, 1001]


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_swapped_and_repeated_chunks_load_in_order(written, tmp_path, data):
    w = written
    order = data.draw(st.permutations(range(len(w.spans))), label="order")
    for i, at in data.draw(st.lists(st.tuples(st.integers(0, len(w.spans) - 1),
                                              st.integers(0, len(w.spans))), max_size=3),
                           label="repeats"):
        order = [*order[:at], i, *order[at:]]
    p = tmp_path / "moved.mcap"
    p.write_bytes(w.head + b"".join(w.spans[i] for i in order) + w.tail)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(p)
    assert np.array_equal(s.raw, w.raw) and np.array_equal(s.counter, w.counter)
    assert np.array_equal(s.device_time_us, w.dev) and np.array_equal(s.log_time_ns, w.log)
    assert s.truth is not None and np.array_equal(s.truth.counter, w.counter)
    assert np.array_equal(s.truth.q, w.q) and np.array_equal(s.truth.omega, w.omega)
    assert s.dropped == 0
    lines = [str(m.message) for m in caught]
    if order != sorted(order) or len(order) > len(set(order)):
        assert s.truncated and "steps back or repeats" in s.truncation
        assert len(lines) == 1 and "\n" not in lines[0] and "steps back or repeats" in lines[0]
    fixed = tmp_path / "fixed.mcap"
    write_session(fixed, s, layout=s.layout, extra_metadata=repair_metadata(s, p.name))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = read_session(fixed)
    assert np.array_equal(again.raw, w.raw) and np.array_equal(again.counter, w.counter)
    assert np.array_equal(again.log_time_ns, w.log) and again.truth is not None
    assert np.array_equal(again.truth.counter, w.counter) and again.dropped == 0
    if s.truncated:
        assert "steps back or repeats" in again.metadata[ss.REPAIR_METADATA]["problem"]
        assert json.loads(again.metadata[ss.REPAIR_METADATA]["lost_messages"]) == {}


def test_a_counter_repeated_with_other_values_drops_both(tmp_path):
    raw = np.arange(70, dtype=np.int16).reshape(10, 7)
    counter = np.arange(10, dtype=np.uint32)
    counter[5] = 4  # sample 5 claims sample 4's counter: which one is sample 4 is unknown
    p = tmp_path / "rep.mcap"
    t = np.arange(10, dtype=np.uint64)
    w = SessionWriter(p, SensorConfig(source="serial", rate_hz=1000.0))
    w.write_samples(raw, counter, t * 1000, 1_700_000_000_000_000_000 + t * 1_000_000)
    w.close()
    with pytest.warns(Warning, match="sharing a counter with different values"):
        s = read_session(p)
    assert s.counter.tolist() == [0, 1, 2, 3, 6, 7, 8, 9] and s.dropped == 2
    assert np.array_equal(s.raw, raw[[0, 1, 2, 3, 6, 7, 8, 9]])


@given(st.integers(0, (1 << 32) - 1),
       st.lists(st.sampled_from([0, 1, 2, 7, (1 << 31) - 1, 1 << 31, (1 << 31) + 1,
                                 (1 << 32) - 1, (1 << 32) - 2]), max_size=12))
def test_counter_steps_forward_is_the_unwrapped_counter_increasing(first, steps):
    """The load's quick order check says what the unwrapped counter's steps say (a step of
    2³¹ or more modulo 2³² is a step back, a real rollover a step forward)."""
    from imucal.session.model import counter_steps_forward

    counter = ((first + np.cumsum([0, *steps])) % (1 << 32)).astype(np.uint32)
    u = unwrap_counter(counter)
    assert counter_steps_forward(counter) == (u.size < 2 or bool(np.all(np.diff(u) > 0)))


@pytest.mark.parametrize("at", [1, 65_535, 65_536, 65_537, 131_072, 199_999])
def test_counter_steps_forward_sees_a_step_back_anywhere(at):
    """The check goes block by block: a step back (or a repeat) at any row is seen."""
    from imucal.session.model import counter_steps_forward

    counter = ((np.arange(200_000, dtype=np.int64) + (1 << 32) - 70_000) % (1 << 32)
               ).astype(np.uint32)
    assert counter_steps_forward(counter)
    for bad in (counter[at - 1], counter[at - 1] - np.uint32(5)):
        c = counter.copy()
        c[at] = bad
        assert not counter_steps_forward(c), (at, bad)
