"""Sessions without the ``imucal.counter`` record (written before it, or by another tool with
imucal's schemas): restarts and gaps come from the samples' own counter, device clock and log
time, as in a file with the record; what only the record can tell (the device's dropouts inside
a lost first chunk) is said to be unknown, never silently left out (docs/session-format.md,
"Layout and robustness")."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from test_restart import read_warned, restarted, write

from imucal.session import writer as sw
from imucal.session.reader import read_session


@pytest.fixture
def no_record(monkeypatch):
    monkeypatch.setattr(sw.SessionWriter, "_write_first_counter", lambda self, counter: None)


def _with_dropouts(n: int = 5000):
    counter, dev, log = restarted(n, [3500], [2.0])
    keep = np.ones(n, bool)
    keep[[50, 51, 52, 300, 3000, 3001, 3600]] = False  # 4 in the first chunk, 3 later
    return counter[keep], dev[keep], log[keep]


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_restarts_and_gaps_without_the_record(tmp_path, no_record, layout):
    counter, dev, log = _with_dropouts()
    path = tmp_path / "old.mcap"
    raw = write(path, counter, dev, log, layout)
    s, warned = read_warned(path)
    assert "imucal.counter" not in s.metadata
    assert np.array_equal(s.raw, raw)
    assert s.restarts == [3500 - 6]  # (6 dropped before it)
    assert s.dropped == 7 and s.lost_before == 0
    assert sum("restarted once" in w for w in warned) == 1


def _damage_first_chunk(path, out):
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    data = bytearray(path.read_bytes())
    data[chunks[0].chunk_start_offset + chunks[0].chunk_length // 2] ^= 0x20
    out.write_bytes(bytes(data))


def _read_with_first_chunk_damaged(tmp_path):
    """The dropout session written in blocks, read with its first chunk damaged: (the counter
    written, the session read, the warnings)."""
    counter, dev, log = _with_dropouts()
    path = tmp_path / "written.mcap"
    write(path, counter, dev, log, "blocks")
    bad = tmp_path / "bad.mcap"
    _damage_first_chunk(path, bad)
    return (counter, *read_warned(bad))


def test_a_lost_first_chunk_without_the_record_says_what_it_cannot_count(tmp_path, no_record):
    counter, s, warned = _read_with_first_chunk_damaged(tmp_path)
    lost = len(counter) - s.samples
    # the sequence counts the samples written before the first sound one; the device's own 4
    # dropouts among them only the record could count: said, not silently left out
    assert s.lost_before == lost and s.dropped == 3 + lost
    said = [w for w in warned if "imucal.counter" in w]
    assert len(said) == 1 and "\n" not in said[0] and "cannot" in said[0]


def test_sequence_numbers_that_count_nothing_are_said(tmp_path, no_record, monkeypatch):
    # another tool writing every message's sequence as 0 (the MCAP spec allows it): a lost
    # first chunk's samples cannot be counted from the file at all — said so
    counter, dev, log = _with_dropouts()
    path = tmp_path / "other.mcap"
    write(path, counter, dev, log, "samples")
    # every message's sequence 0: rewritten through the mcap library
    from mcap.writer import Writer

    out = tmp_path / "zero.mcap"
    with open(path, "rb") as f, open(out, "wb") as g:
        r = make_reader(f)
        w = Writer(g, chunk_size=1 << 16)
        w.start()
        ids: dict[int, int] = {}
        schemas: dict[int, int] = {}
        for schema, channel, message in r.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in ids:
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                     schemas[schema.id], channel.metadata)
            w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time,
                          sequence=0)
        for md in r.iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        w.finish()
    bad = tmp_path / "bad.mcap"
    _damage_first_chunk(out, bad)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(bad)
    warned = [str(w.message) for w in caught]
    assert s.samples < len(counter) and s.lost_before == 0
    said = [w for w in warned if "imucal.counter" in w]
    assert len(said) == 1 and "cannot" in said[0]


def test_a_file_with_the_record_keeps_counting_the_dropouts(tmp_path):
    counter, s, warned = _read_with_first_chunk_damaged(tmp_path)
    assert s.dropped == 7 + len(counter) - s.samples  # the 4 inside the lost chunk counted
    assert not any("imucal.counter" in w for w in warned)
