"""A flight log whose IMU stops measuring part-way (all six axes repeating one sample's values
for 50 samples and 1 s or more: a hung I2C bus repeating its last bytes, a brown-out reading 0,
the logger writing on): read as a captured session is read (finding T11-6), through the one
shared step every reader's samples pass (imucal.logs.common.to_imu_data → imucal.io.load
.left_out_dead): the stretch left out as a gap inside the log, as lost at an end, each named in
a warning with its log time, sample numbers and length. Before, all three readers returned
those samples as data (a still sensor for drift, an attitude for fuse). The ULog is the shared
one with a stretch of its own bytes overwritten; the DataFlash log and the ROS 2 bag are written
(the shared test.BIN holds 45 samples, fewer than a stretch; no bag is shared) from the shared
ULog's real samples."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SHARED_DATA, run_here
from test_logs import DF_FORMATS, _df_file, _write_bag

from imucal.io.load import dead_stretches
from imucal.logs import SourceSelection, read_log

FLIGHT = SHARED_DATA / "flight_logs"
ULG = FLIGHT / "sample_appended_multiple.ulg"
LOGS = sorted(p for p in FLIGHT.glob("*") if p.suffix.lower() in (".ulg", ".bin"))
needs_data = pytest.mark.skipif(not ULG.exists(), reason="the shared flight logs are not present")


def _combined():
    """The shared ULog's sensor_combined: timestamps µs, gyro and accelerometer (FRD, float32)."""
    from pyulog import ULog

    d = ULog(str(ULG)).get_dataset("sensor_combined").data
    gyro = np.stack([d[f"gyro_rad[{k}]"] for k in range(3)], axis=1).astype("<f4")
    accel = np.stack([d[f"accelerometer_m_s2[{k}]"] for k in range(3)], axis=1).astype("<f4")
    return d["timestamp"].astype(np.int64), gyro, accel


def _held_ulog(tmp_path, i: int, j: int):
    """The shared ULog with sensor_combined samples i … j − 1 reading sample i − 1's six values
    (their bytes in the file overwritten: each value's 12 bytes are found once)."""
    _, gyro, accel = _combined()
    b = bytearray(ULG.read_bytes())
    for k in range(i, j):
        for values in (gyro, accel):
            x = values[k].tobytes()
            p = b.find(x)
            assert p > 0 and b.find(x, p + 1) < 0
            b[p:p + 12] = values[i - 1].tobytes()
    path = tmp_path / "held.ulg"
    path.write_bytes(bytes(b))
    return path


@needs_data
def test_a_ulog_whose_imu_holds_its_values_loses_the_stretch_as_a_gap(tmp_path):
    whole = read_log(ULG)
    data = read_log(_held_ulog(tmp_path, 1000, 1400))
    # samples 999 … 1399 (the one repeated, and the 400 repeating it) left out: a gap
    keep = np.ones(whole.n, bool)
    keep[999:1400] = False
    assert data.n == whole.n - 401
    np.testing.assert_array_equal(data.accel, whole.accel[keep])
    np.testing.assert_array_equal(data.gyro, whole.gyro[keep])
    assert data.dropped == whole.dropped + 401 and data.lost_before == data.lost_after == 0
    gap = data.gaps[data.gaps[:, 0] == 999]
    assert gap.tolist() == [[999, 401]]
    (dead,) = data.dead_stretches
    assert (dead.samples, dead.at, dead.row) == (401, "gap", 999)
    t_log = whole.log_info["t0_log_s"] + whole.t
    assert dead.duration_s == pytest.approx(whole.t[1399] - whole.t[999], abs=1e-9)
    (said,) = [w for w in data.log_info["warnings"] if "stopped measuring" in w]
    assert said.startswith("sensor_combined: the accelerometer and gyro read the values ")
    assert (f"on all 401 samples from log time {t_log[999]:.3f} s (sample 1,000 of 2,373) to "
            f"log time {t_log[1399]:.3f} s (sample 1,400 of 2,373), 1.6 s") in said
    assert "those 401 samples are left out as a gap" in said
    assert data.log_info["source"]["samples"] == whole.n - 401


@needs_data
def test_a_ulog_dead_to_its_end_counts_the_loss_and_every_command_says_so(tmp_path):
    whole = read_log(ULG)
    path = _held_ulog(tmp_path, 2001, whole.n)  # repeating sample 2,000 (its 2,001st) on
    data = read_log(path)
    assert data.n == 2000 and data.lost_after == whole.n - 2000
    assert data.dropped == whole.dropped + whole.n - 2000
    assert data.dead_stretches[0].at == "end"
    assert any("(sample 2,001 of 2,373) to the end" in w and "lost at the end" in w
               for w in data.log_info["warnings"])
    for command in ("drift", "fuse"):
        proc = run_here(command, path, "--json")
        assert proc.returncode == 0, proc.stderr
        got = json.loads(proc.stdout)
        assert sum("stopped measuring" in w for w in got["warnings"]) == 1, command
        assert got["samples"] == 2000
        assert "stopped measuring" in proc.stderr


def _df_log(path, gyro, accel, step_us: int = 5000) -> None:
    """A DataFlash log of IMU records (ArduPilot's message: FRD gyro, accelerometer, T)."""
    recs = [("IMU", (1_000_000 + k * step_us, 0, *gyro[k], *accel[k], 0, 0, 45.0, 1, 1, 200,
                     200)) for k in range(len(gyro))]
    _df_file(path, {"IMU": DF_FORMATS["IMU"]}, recs)


@needs_data
def test_a_dataflash_log_whose_imu_stops_loses_the_start_and_a_gap(tmp_path):
    """The shared ULog's first 1,200 real samples as a 200 Hz DataFlash IMU log, its sensor
    reading 0 for the first 300 records (a brown-out at power-up) and repeating record 699
    over records 700 … 999 (a hung bus, 1.5 s): both left out, the first as lost at the
    start."""
    _, gyro, accel = _combined()
    gyro, accel = gyro[:1200].copy(), accel[:1200].copy()
    whole = tmp_path / "whole.bin"
    _df_log(whole, gyro, accel)
    gyro[:300] = accel[:300] = 0.0
    gyro[700:1000], accel[700:1000] = gyro[699], accel[699]
    path = tmp_path / "dead.bin"
    _df_log(path, gyro, accel)
    full, data = read_log(whole), read_log(path)
    assert full.n == 1200 and not full.dead_stretches and full.dropped == 0
    keep = np.ones(1200, bool)
    keep[:300] = keep[699:1000] = False
    assert data.n == int(keep.sum()) == 599
    np.testing.assert_array_equal(data.accel, full.accel[keep])
    assert data.lost_before == 300 and data.gaps.tolist() == [[399, 301]]
    assert data.dropped == 601
    start, gap = data.dead_stretches
    assert (start.at, start.samples, gap.at, gap.samples) == ("start", 300, "gap", 301)
    said = [w for w in data.log_info["warnings"] if "stopped measuring" in w]
    assert len(said) == 2 and said[0].startswith("IMU[0]: the accelerometer and gyro read 0 "
                                                 "on every axis on all 300 samples from log "
                                                 "time 1.000 s (sample 1 of 1,200)")
    assert "lost at the start" in said[0] and "(sample 700 of 1,200) to log time 5.995 s " \
        "(sample 1,000 of 1,200), 1.5 s" in said[1] and "as a gap" in said[1]


@needs_data
def test_a_ros_bag_whose_imu_reads_zero_to_its_end_loses_the_end(tmp_path):
    """The shared ULog's samples as a ROS 2 bag (200 Hz stamps), the driver publishing 0 on
    every axis from message 1,500 on: the 873 left out as lost at the end, named."""
    _, gyro, accel = _combined()
    n = len(gyro)
    t0 = 1_700_000_000 * 10**9
    t_ns = t0 + np.arange(n) * 5_000_000
    acc, gyr = accel.astype(float), gyro.astype(float)
    acc[1500:] = gyr[1500:] = 0.0
    bag = tmp_path / "bag"
    _write_bag(bag, {"/imu/data": (t_ns, acc, gyr)})
    data = read_log(bag)
    assert data.n == 1500 and data.lost_after == n - 1500 and data.dropped == n - 1500
    np.testing.assert_array_equal(data.accel, acc[:1500])
    (said,) = [w for w in data.log_info["warnings"] if "stopped measuring" in w]
    assert f"on all {n - 1500:,} samples from log time 1700000007.500 s (sample 1,501 of " \
        f"{n:,}) to the end" in said and "lost at the end" in said


@needs_data
@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_the_shared_logs_hold_no_dead_stretch(path):
    """No false alarm on real logs: every source of every shared log reads whole."""
    first = read_log(path)
    for s in first.log_info["sources"]:
        data = read_log(path, SourceSelection(imu=s["instance"], topic=s["topic"]))
        assert not data.dead_stretches and not dead_stretches(data.accel, data.gyro, data.t)
        assert not any("stopped measuring" in w for w in data.log_info["warnings"])
