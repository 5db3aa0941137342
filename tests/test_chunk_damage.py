"""Damage that takes samples: what a command says when a damaged chunk held every sample, how
small a chunk the writers make (one flipped bit must cost about a second, not the recording),
samples lost at the edges counted as dropped, and what a repaired file remembers of the loss."""

from __future__ import annotations

import numpy as np
from conftest import assert_one_line_error, run_cli
from mcap.reader import make_reader

from imucal.session.model import SensorConfig
from imucal.session.writer import SessionWriter


def _samples(n: int, rate_hz: float = 100.0):
    rng = np.random.default_rng(5)
    raw = np.zeros((n, 7), np.int16)
    raw[:, 2] = 16384 + rng.integers(-20, 20, n)  # flat board at ±2 g: 1 g on z
    raw[:, 3] = -2000
    counter = np.arange(n, dtype=np.uint32)
    dev = (np.arange(n) * (1e6 / rate_hz)).astype(np.uint64)
    log = (1_700_000_000_000_000_000 + np.arange(n, dtype=np.uint64) * int(1e9 / rate_hz))
    return raw, counter, dev, log.astype(np.uint64)


def _chunk_offsets(path) -> list[tuple[int, int]]:
    """(start, length) of every chunk, from the file's chunk index (the mcap library's reading)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes)


def _flip(path, at: int, out) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0x04
    out.write_bytes(bytes(data))


def test_a_damaged_only_chunk_of_samples_is_named_not_an_empty_session(tmp_path):
    path = tmp_path / "one.mcap"
    with SessionWriter(path, SensorConfig(), chunk_samples=10_000) as w:
        w.write_samples(*_samples(500))
    (start, length), = _chunk_offsets(path)
    bad = tmp_path / "bad.mcap"
    _flip(path, start + length // 2, bad)
    for args in (("export", bad, "-o", tmp_path / "x.csv"), ("fuse", bad), ("drift", bad)):
        proc = run_cli(*args, check=False)
        assert proc.returncode == 2, proc.stderr
        assert_one_line_error(proc)
        assert "holds no samples" not in proc.stderr, proc.stderr
        assert "damaged" in proc.stderr and "no sample could be recovered" in proc.stderr
