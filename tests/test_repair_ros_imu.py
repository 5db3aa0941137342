"""repair keeps a --ros-imu session's /imu/data, and a cut file counts the /imu/data messages it
lost (finding T7-3; docs/session-format.md, "Damage")."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

from imucal.session import schema as ss
from imucal.session.model import SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter

N = 6000


@pytest.fixture(scope="module", params=["blocks", "samples"])
def recorded(request, tmp_path_factory) -> Path:
    """N samples at 200 Hz recorded with --ros-imu, written in pieces as capture does."""
    path = tmp_path_factory.mktemp("r") / f"{request.param}.mcap"
    rng = np.random.default_rng(7)
    raw = rng.integers(-3000, 3000, (N, 7)).astype(np.int16)
    counter = np.arange(N, dtype=np.uint32)
    dev = np.arange(N, dtype=np.uint64) * 5000
    log = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.uint64) * 5_000_000
    with SessionWriter(path, SensorConfig(source="serial", rate_hz=200.0), ros_imu=True,
                       layout=request.param) as w:
        for a in range(0, N, 1000):
            w.write_samples(raw[a:a + 1000], counter[a:a + 1000], dev[a:a + 1000],
                            log[a:a + 1000])
    return path


def _ros_imu_messages(path: Path) -> int | None:
    info = json.loads(run_here("info", str(path), "--json").stdout)
    return next((c["messages"] for c in info["channels"] if c["topic"] == ss.ROS_IMU_TOPIC),
                None)


def test_repair_keeps_the_ros_imu_channel(recorded, tmp_path):
    out = tmp_path / "copy.mcap"
    run_here("repair", str(recorded), "-o", str(out))
    assert _ros_imu_messages(out) == N
    samples = tmp_path / "samples.mcap"
    run_here("repair", str(recorded), "-o", str(samples), "--layout", "samples")
    assert _ros_imu_messages(samples) == N
    without = tmp_path / "without.mcap"
    r = run_here("repair", str(recorded), "-o", str(without), "--no-ros-imu")
    assert _ros_imu_messages(without) is None and "without /imu/data" in r.stderr + r.stdout
    assert np.array_equal(read_session(without).raw, read_session(recorded).raw)


@pytest.mark.parametrize("fraction", [0.6, 0.8, 0.95])
def test_a_cut_file_counts_its_lost_ros_imu_messages_and_repair_writes_them_again(
        recorded, tmp_path, fraction):
    data = recorded.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * fraction)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(cut)
    kept = _ros_imu_messages(cut) or 0
    lost = s.lost_messages.get(ss.ROS_IMU_TOPIC, 0)
    assert lost >= s.samples - kept  # every recovered sample without its /imu/data is counted
    if kept < s.samples:
        assert lost > 0
    out = tmp_path / "fixed.mcap"
    run_here("repair", str(cut), "-o", str(out))
    assert _ros_imu_messages(out) == s.samples
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fixed = read_session(out)
    assert ss.ROS_IMU_TOPIC not in fixed.lost_messages  # written again: none missing in the copy
    assert fixed.samples == s.samples
