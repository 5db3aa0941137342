"""A flight-log sample whose accelerometer (or gyro) reads exactly 0.0 on all three axes amid
samples that do not: a zero block inside one record, which leaves the message sequence whole
(finding T11-2). It was returned as data without a word (ULog sample 1,000's accelerometer
(0, −0, −0): drift's az σ 0.109 → 0.231 m/s², a noise density made up); now dropped and counted
as the other values no IMU measures are (docs/flight-logs.md, "Damaged logs")."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA

import imucal
from imucal.io.load import zeroed_samples

FLIGHT = SHARED_DATA / "flight_logs"
ULG = FLIGHT / "sample_appended_multiple.ulg"
BIN = FLIGHT / "test.BIN"
needs_data = pytest.mark.skipif(not (ULG.exists() and BIN.exists()),
                                reason="the shared flight logs are not present")


def _zeroed_ulog(tmp_path, sample: int = 1000):
    from pyulog import ULog

    b = bytearray(ULG.read_bytes())
    d = ULog(str(ULG)).get_dataset("sensor_combined").data
    acc = np.array([d[f"accelerometer_m_s2[{k}]"][sample] for k in range(3)], "<f4").tobytes()
    p = b.find(acc)
    assert p > 0 and b.find(acc, p + 1) < 0
    b[p:p + 12] = bytes(12)
    path = tmp_path / "acc0.ulg"
    path.write_bytes(bytes(b))
    return path


def _zero_triples(data) -> int:
    return int(((data.accel == 0).all(axis=1) | (data.gyro == 0).all(axis=1)).sum())


@needs_data
def test_a_ulog_sample_with_a_zeroed_accelerometer_is_dropped_and_named(tmp_path):
    whole = imucal.load(ULG)
    data = imucal.load(_zeroed_ulog(tmp_path))
    assert _zero_triples(data) == 0 and data.n == whole.n - 1
    said = [w for w in data.log_info["warnings"] if "exactly 0 on three axes" in w]
    assert len(said) == 1 and "1 sample(s)" in said[0] and "sample 1001 of" in said[0], said
    # the statistics are the undamaged log's again, not the zero's (σ z 0.231 before)
    std0, std = whole.accel.std(axis=0), data.accel.std(axis=0)
    assert np.allclose(std, std0, rtol=0.01), (std, std0)


@needs_data
@pytest.mark.parametrize(("offset", "size", "what"), [
    (50522, 12, "1 accelerometer exactly 0"),  # IMU record 20's AccX..Z
    (50510, 24, "1 gyro exactly 0"),  # its GyrX..Z too: the whole sample 0
])
def test_a_dataflash_sample_zeroed_is_dropped_and_named(tmp_path, offset, size, what):
    b = bytearray(BIN.read_bytes())
    b[offset:offset + size] = bytes(size)
    path = tmp_path / "zeroed.BIN"
    path.write_bytes(bytes(b))
    whole, data = imucal.load(BIN), imucal.load(path)
    assert _zero_triples(data) == 0 and data.n == whole.n - 1
    said = data.log_info["warnings"]
    assert any(what in w and "sample 21 of 45" in w for w in said), said


def test_zeroed_samples_are_short_runs_amid_samples_that_are_not():
    v = np.ones((12, 3))
    v[[3, 6, 7, 9, 10, 11]] = 0.0  # one, two, and three at the end
    v[5] = [0.0, 0.0, 1e-9]  # two axes exactly 0 is a value
    v[3, 1] = -0.0
    np.testing.assert_array_equal(np.flatnonzero(zeroed_samples(v)), [3, 6, 7])
    w = np.ones((8, 3))
    w[2:5] = 0.0  # three running: a sensor reading 0, not a zeroed record
    w[0] = 0.0  # the first: nothing before it to tell
    assert not zeroed_samples(w).any() and not zeroed_samples(np.zeros((5, 3))).any()


def test_a_csv_row_with_a_zeroed_accelerometer_is_refused_naming_its_line(tmp_path):
    """The same in a CSV (the tester's still.csv with row 5,001's ax, ay, az = 0) was warned
    as motion and made az's noise density 0.00408 → 0.01046 m/s²/√Hz: refused now, as any
    row holding no measurement is, naming its line."""
    from conftest import ROOT, assert_one_line_error, run_here

    path = tmp_path / "s.csv"
    run_here("export", ROOT / "sample_logs" / "static.mcap", "-o", path)
    lines = path.read_text().splitlines(True)
    f = lines[5001].split(",")
    lines[5001] = ",".join([f[0], "0", "0", "0", *f[4:]])
    path.write_text("".join(lines))
    proc = run_here("drift", path, check=False)
    assert_one_line_error(proc, "s.csv", "line 5,002", "exactly 0 on all three axes",
                          "remove that row")
