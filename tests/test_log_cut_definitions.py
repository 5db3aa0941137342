"""A flight log cut short inside its format definitions (a copy that stopped early) says so and
names the fix, "copy the whole log again", at every offset — not "log the IMU topics and
record again", advice for a logger configured without them (session 6 T6-15; the earlier fix,
session 4 T12, covered cuts after the IMU topic's definition only). And at no cut offset of
either shared log is the logging configuration blamed."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_here

FLIGHT = ROOT.parent / "shared" / "data" / "flight_logs"
needs_data = pytest.mark.skipif(not FLIGHT.is_dir(), reason="shared flight logs not present")


def _definitions_end(name: str) -> int:
    """Where the definitions end: the ULog's first subscription ('A') message, the DataFlash
    log's first record that is not an FMT record."""
    data = (FLIGHT / name).read_bytes()
    if name.endswith(".ulg"):
        pos = 16
        while data[pos + 2] != 0x41:
            pos += 3 + (data[pos] | data[pos + 1] << 8)
        return pos
    pos = 0
    while data[pos + 2] == 0x80:  # FMT records are 89 bytes
        pos += 89
    return pos


def _offsets(end: int, start: int, n: int, seed: int) -> list[int]:
    rng = np.random.default_rng(seed)
    picks = {start, start + 1, end - 1, end} | set(rng.integers(start, end, n).tolist())
    return sorted(picks)


@needs_data
@pytest.mark.parametrize(("name", "start"), [("sample_log_small.ulg", 17), ("test.BIN", 1)])
def test_cut_inside_the_definitions_at_many_offsets(tmp_path, name, start):
    end = _definitions_end(name)
    assert end > 1000  # the logs' definitions: 60954 bytes (ULog), 11570 bytes (130 FMT)
    data = (FLIGHT / name).read_bytes()
    for size in _offsets(end, start, 25, seed=len(name)):
        cut = tmp_path / f"c{size}{(FLIGHT / name).suffix}"
        cut.write_bytes(data[:size])
        proc = run_here("info", cut, check=False)
        assert_one_line_error(proc, f"cut short at byte {size} inside its format definitions "
                              "(before any data", "copy the whole log again")
        assert "record again" not in proc.stderr
        cut.unlink()


@needs_data
@pytest.mark.parametrize("name", ["sample_log_small.ulg", "test.BIN"])
def test_no_cut_blames_the_logging_configuration(tmp_path, name):
    """Past the definitions too (before the first IMU sample, inside the data): a cut log is
    read up to its cut, or refused as cut short — never "log the IMU topics"."""
    data = (FLIGHT / name).read_bytes()
    end = _definitions_end(name)
    for size in _offsets(len(data) - 1, end, 12, seed=3):
        cut = tmp_path / f"d{size}{(FLIGHT / name).suffix}"
        cut.write_bytes(data[:size])
        proc = run_here("info", cut, check=False)
        assert "Traceback" not in proc.stderr
        assert "log the IMU topics" not in proc.stderr, (size, proc.stderr)
        if proc.returncode:
            assert "cut short" in proc.stderr, (size, proc.stderr)
        cut.unlink()


def test_dataflash_cut_inside_a_record_before_any_imu_format(tmp_path):
    """ArduPilot writes an FMT record when a type is first logged: a log cut inside a record
    before any IMU format may have lost the IMU to the cut, so the copy comes first."""
    from test_logs import _df_file

    whole = tmp_path / "att.bin"
    _df_file(whole, {"ATT": (0x82, "QfffHH", "TimeUS,Roll,Pitch,Yaw,ErrRP,ErrYaw")},
             [("ATT", [1000 * k, 0.0, 0.0, 0.0, 0, 0]) for k in range(20)])
    cut = tmp_path / "cut.bin"
    size = whole.stat().st_size - 7
    cut.write_bytes(whole.read_bytes()[:size])
    assert_one_line_error(run_here("info", cut, check=False), f"cut short at byte {size}, "
                          "before any IMU record or its FMT record (it holds: ATT, FMT)",
                          "copy the whole log again", "LOG_BITMASK")
