"""A ROS 2 bag whose header.stamp never changes (a driver that fills the header once) is read on
the bag's log times, as one whose stamps are zero, with a note naming the stamp (finding T9-18;
docs/flight-logs.md, the ROS row). Before, 1,999 of 2,000 samples were dropped as "out of
sequence" and the bag refused with "1 sample(s): at least 2 are needed"."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_here

STAMP_S = 1_700_000_000
LOG0_NS = 1_700_000_000_000_000_000


def _bag(path, stamp_ns, n: int = 2000, step_ns: int = 5_000_000):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    imu_t = store.types["sensor_msgs/msg/Imu"]
    header_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    q_t, v_t = store.types["geometry_msgs/msg/Quaternion"], store.types["geometry_msgs/msg/Vector3"]
    cov = np.zeros(9)
    qcov = np.array([-1.0] + [0.0] * 8)
    with Writer(path, version=8) as w:
        con = w.add_connection("/imu/data", imu_t.__msgtype__, typestore=store)
        for k in range(n):
            s = stamp_ns(k)
            msg = imu_t(header_t(time_t(s // 10**9, s % 10**9), "imu"), q_t(0, 0, 0, 1), qcov,
                        v_t(0.01 * k, 0.0, 0.0), cov, v_t(0.0, 0.0, 9.81), cov)
            w.write(con, LOG0_NS + k * step_ns, store.serialize_cdr(msg, imu_t.__msgtype__))
    return path


def test_a_constant_stamp_falls_back_to_the_log_times(tmp_path):
    from imucal.logs import read_log

    bag = _bag(tmp_path / "rosconst", lambda k: STAMP_S * 10**9)
    d = read_log(bag)
    assert d.n == 2000  # was refused: 1 sample left
    assert np.allclose(d.t, np.arange(2000) * 0.005, atol=1e-9)
    assert np.allclose(d.gyro[:, 0], 0.01 * np.arange(2000))  # each sample at its own time
    note = ("/imu/data: header.stamp is 1700000000.000000000 s on every message (the driver "
            "does not stamp its samples); using the bag's log times")
    assert note in d.notes
    out = json.loads(run_here("info", str(bag), "--json").stdout)
    assert out["samples"] == 2000 and abs(out["mean_rate_hz"] - 200.0) < 1e-6


def test_stamps_that_advance_are_kept(tmp_path):
    """Stamps 5 ms apart offset from the log times (the samples' own instants) stay the time."""
    from imucal.logs import read_log

    bag = _bag(tmp_path / "rosstep", lambda k: STAMP_S * 10**9 + 3_000_000 + k * 4_000_000)
    d = read_log(bag)
    assert d.n == 2000 and np.allclose(d.t, np.arange(2000) * 0.004, atol=1e-9)
    assert not any("every message" in n for n in d.notes)


@pytest.mark.parametrize("zeros", [range(1000), [100], range(0, 2000, 7)])
def test_a_zero_stamp_on_some_messages_takes_their_log_time(tmp_path, zeros):
    """A driver that stamps 0 until its clock syncs (or now and then): those messages have no
    stamp, and the log time is theirs (session 11 T11-7). Before, half of a bag whose first half
    was stamped 0 was dropped as "corrupt time stamps" (its first 60 s gone from every
    analysis); one zero stamp was sorted to the front, then dropped."""
    from imucal.logs import read_log

    zero = set(zeros)
    bag = _bag(tmp_path / "roszero", lambda k: 0 if k in zero else LOG0_NS + k * 5_000_000)
    d = read_log(bag)
    assert d.n == 2000 and not d.log_info["warnings"]
    assert np.allclose(d.t, np.arange(2000) * 0.005, atol=1e-9)
    assert np.allclose(d.gyro[:, 0], 0.01 * np.arange(2000))  # each sample at its own time
    first = min(zero) + 1
    assert (f"/imu/data: header.stamp is 0 on {len(zero):,} of 2,000 messages (the first: "
            f"message {first:,}), a message without a stamp: the bag's log time used for "
            f"{'them' if len(zero) > 1 else 'it'}") in d.notes
