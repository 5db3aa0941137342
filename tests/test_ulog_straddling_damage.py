"""A ULog damaged by a block of zeroed bytes: the data message in which the damage begins has
a sound header and size, so pyulog reads it, with the zeroed bytes as its values (accel
(0, −0, −0), a gyro of −3.3e-43). It ends where the message sequence breaks and is dropped as
a gap with the bytes pyulog skips (docs/flight-logs.md "Damaged logs"; session 10, T10-1).
The damaged copies are made in tmp_path from the shared logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

FLIGHT = SHARED_DATA / "flight_logs"
LOGS = ("sample_appended_multiple.ulg", "sample_log_small.ulg")
needs_data = pytest.mark.skipif(not all((FLIGHT / n).exists() for n in LOGS),
                                reason="shared flight logs not present")
_SOUND: dict[str, tuple] = {}


def _read(path: Path):
    from imucal.logs import read_raw
    from imucal.logs.common import SourceSelection

    return read_raw(path, "ulog", SourceSelection())


def _sound(name: str):
    if name not in _SOUND:
        _SOUND[name] = _read(FLIGHT / name)
    return _SOUND[name]


def _first_data(raw: bytes) -> int:
    """8 KiB after the first data message (damage in the definitions, or in the messages just
    after them, is another test's)."""
    pos = 16
    while raw[pos + 2] != ord("D"):
        pos += 3 + (raw[pos] | raw[pos + 1] << 8)
    return pos + 8192


@needs_data
@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.tuples(st.sampled_from(LOGS), st.floats(0.0, 0.999), st.sampled_from([64, 4096])))
@example(case=("sample_appended_multiple.ulg", 365301, 4096))  # the tester's: accel (0, −0, −0)
@example(case=("sample_appended_multiple.ulg", 55576, 4096))
@example(case=("sample_appended_multiple.ulg", 376730, 4096))  # the last sample, az = −0
@example(case=("sample_log_small.ulg", 433342, 64))  # az = −5.6e-45 instead of 9.569
@example(case=("sample_log_small.ulg", 589557, 64))  # all zero
@example(case=("sample_log_small.ulg", 702166, 64))
def test_no_sample_of_a_zeroed_block_is_returned(tmp_path, case):
    name, where, n = case
    raw = bytearray((FLIGHT / name).read_bytes())
    start = _first_data(raw)
    off = int(where) if where >= 1 else start + int(where * (len(raw) - start - n))
    raw[off:off + n] = bytes(n)
    path = tmp_path / f"z{off}_{n}.ulg"
    path.write_bytes(raw)
    sound, got = _sound(name), _read(path)
    assert got.source.label == sound.source.label
    # every sample returned is one of the undamaged log's, with the same values
    k = np.searchsorted(sound.t_s, got.t_s)
    k = np.minimum(k, sound.t_s.size - 1)
    same = (sound.t_s[k] == got.t_s) & (sound.accel[k] == got.accel).all(1) & \
        (sound.gyro[k] == got.gyro).all(1)
    bad = np.flatnonzero(~same)
    assert bad.size == 0, (off, n, bad[:3], got.accel[bad[:3]], got.gyro[bad[:3]])
    if got.t_s.size < sound.t_s.size:  # the damage cost samples: it is said
        assert any("damaged" in w or "corrupt" in w for w in got.warnings), got.warnings


def _first_data_message(raw: bytes) -> int:
    """The offset of the first data message ('D'): where the data section's samples begin."""
    pos = 16
    while raw[pos + 2] != ord("D"):
        pos += 3 + (raw[pos] | raw[pos + 1] << 8)
    return pos


@needs_data
@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.tuples(st.sampled_from(LOGS), st.integers(-64, 8192), st.sampled_from([64, 4096])))
@example(case=("sample_appended_multiple.ulg", 0, 64))  # was refused: "damaged … before any data"
@example(case=("sample_appended_multiple.ulg", 5, 64))  # was refused the same way
@example(case=("sample_log_small.ulg", 0, 64))  # pyulog lost sync: 1228 of 1298 samples read
def test_damage_at_the_start_of_the_data_is_read_past(tmp_path, case):
    """Zeroed bytes at (or just after) the first data message: the log is read on from the next
    valid message, with the damage warning, and no sample of the damaged bytes is returned
    (before session 11, pyulog's byte-by-byte resync locked onto a false boundary there and read
    no data: the log was refused)."""
    name, where, n = case
    raw = bytearray((FLIGHT / name).read_bytes())
    off = _first_data_message(raw) + where
    raw[off:off + n] = bytes(n)
    path = tmp_path / f"s{off}_{n}.ulg"
    path.write_bytes(raw)
    sound, got = _sound(name), _read(path)  # read, not refused
    assert got.source.label == sound.source.label
    k = np.minimum(np.searchsorted(sound.t_s, got.t_s), sound.t_s.size - 1)
    same = (sound.t_s[k] == got.t_s) & (sound.accel[k] == got.accel).all(1) & \
        (sound.gyro[k] == got.gyro).all(1)
    assert not (~same).any(), (off, n, np.flatnonzero(~same)[:3])
    if got.t_s.size < sound.t_s.size:  # the damage cost samples: it is said
        assert any("corrupt in places" in w for w in got.warnings), got.warnings
    # at most the samples the zeroed bytes held are missing (a message is ≥ 40 bytes), and
    # each lost one shows as a gap
    assert sound.t_s.size - got.t_s.size <= n // 40 + 1, (sound.t_s.size, got.t_s.size)


@needs_data
def test_a_zeroed_first_data_message_reads_with_the_damage_named(tmp_path):
    """The CLI: the whole log but the damaged bytes, and the warning says where (the start of
    the data), exit 0."""
    import json

    from conftest import run_here

    raw = bytearray((FLIGHT / "sample_appended_multiple.ulg").read_bytes())
    off = _first_data_message(raw)
    raw[off:off + 64] = bytes(64)
    path = tmp_path / "z.ulg"
    path.write_bytes(raw)
    proc = run_here("info", path, "--json")
    assert proc.returncode == 0
    assert f"its message sequence breaks at byte {off} of {len(raw)}, at the start of the " \
        "data, before its first data message" in proc.stderr
    assert json.loads(proc.stdout)["samples"] == 2373  # every sample: the 64 bytes held none
