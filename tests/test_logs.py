"""Flight logs (PX4 ULog, ArduPilot DataFlash, ROS 2 bags) in, sessions ROS tools open out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_cli

from imucal.io.load import load_imu
from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter

SAMPLE_LOGS = sorted((ROOT / "sample_logs").glob("*.mcap"))


# ------------------------------------------------------------------ sessions in ROS tools
def _any_reader_messages(path: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path]) as r:
        for con, _t, raw in r.messages():
            out.setdefault(con.topic, []).append(r.deserialize(raw, con.msgtype))
    return out


@pytest.mark.parametrize("path", SAMPLE_LOGS, ids=lambda p: p.name)
def test_every_sample_log_opens_with_rosbags(path):
    msgs = _any_reader_messages(path)
    session = read_session(path)
    assert len(msgs["/imu/raw"]) == session.samples
    raw = np.array([[m.accel_x, m.accel_y, m.accel_z, m.temperature, m.gyro_x, m.gyro_y,
                     m.gyro_z] for m in msgs["/imu/raw"]])
    assert np.array_equal(raw, session.raw)
    poses = msgs.get("/imucal/poses", [])
    assert [(p.pose, p.start_counter, p.stop_counter, p.label) for p in poses] == \
        [(p.pose, p.start_counter, p.stop_counter, p.label) for p in session.poses]


def test_ros_imu_channel_equals_the_si_data(tmp_path):
    out = tmp_path / "six.mcap"
    run_cli("simulate", "six-position", "-o", out, "--samples-per-pose", "150", "--seed", "2",
            "--ros-imu")
    data = load_imu(out)
    msgs = _any_reader_messages(out)
    imu = msgs["/imu/data"]
    assert len(imu) == data.n and imu[0].header.frame_id == "imu"
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                     m.linear_acceleration.z] for m in imu])
    gyr = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                    for m in imu])
    assert np.array_equal(acc, data.accel) and np.array_equal(gyr, data.gyro)
    assert all(m.orientation_covariance[0] == -1 for m in imu)  # orientation not estimated
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in imu])
    assert np.array_equal(stamps, read_session(out).log_time_ns.astype(np.int64))
    # the mcap library's ROS 2 decoder agrees, and imucal's reader counts the channel
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(out, "rb") as f:
        decoded = [m for _s, _c, _m, m in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=[ss.ROS_IMU_TOPIC])]
    assert np.allclose([m.linear_acceleration.z for m in decoded], acc[:, 2], rtol=0, atol=0)
    chans = {c["topic"]: c["messages"] for c in read_session(out).channels}
    assert chans[ss.ROS_IMU_TOPIC] == data.n


def test_kalibr_yaml_names_the_ros_topic(tmp_path):
    out = tmp_path / "still.mcap"
    run_cli("simulate", "static", "-o", out, "--duration", "40", "--ros-imu")
    run_cli("drift", out, "--kalibr", tmp_path / "imu.yaml")
    assert "rostopic: /imu/data" in (tmp_path / "imu.yaml").read_text()
    plain = tmp_path / "plain.mcap"
    run_cli("simulate", "static", "-o", plain, "--duration", "40")
    run_cli("drift", plain, "--kalibr", tmp_path / "imu2.yaml")
    text = (tmp_path / "imu2.yaml").read_text()
    assert "rostopic: /imu/data" in text and "--ros-imu" in text and "/imu/raw" not in text


def test_pose_cdr_round_trip_and_legacy_json(tmp_path):
    for up in (None, [0.0, 0.6, 0.8]):
        for label in ("", "z up", "pose 12 ü"):
            d = ss.decode_pose(ss.encode_pose(5, 1 << 33, 3, label, up))
            assert d["start_counter"] == 5 and d["stop_counter"] == 1 << 33 and d["pose"] == 3
            assert d["label"] == label and d.get("expected_up") == up
    # a session written before poses were CDR: a JSON channel under a jsonschema
    from mcap.writer import Writer

    path = tmp_path / "legacy.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="old imucal")
        sid = w.register_schema(ss.SAMPLE_SCHEMA, "ros2msg", ss.SAMPLE_MSGDEF.encode())
        pid = w.register_schema(ss.LEGACY_POSE_SCHEMA, "jsonschema", b"{}")
        cs = w.register_channel(ss.SAMPLE_TOPIC, "cdr", sid)
        cp = w.register_channel(ss.POSE_TOPIC, "json", pid)
        w.add_metadata(ss.CONFIG_METADATA, SensorConfig().to_metadata())
        rec = np.zeros(1, ss.SAMPLE_PAYLOAD)
        rec["encap"] = ss.CDR_LE_HEADER
        for i in range(10):
            rec["counter"] = i
            rec["raw"] = [0, 0, 16384, 0, 1, 2, 3]
            w.add_message(cs, log_time=i, publish_time=i, data=rec.tobytes())
        w.add_message(cp, log_time=0, publish_time=0, data=json.dumps(
            {"pose": 0, "start_counter": 1, "stop_counter": 8, "label": "z up"}).encode())
        w.finish()
    s = read_session(path)
    assert s.samples == 10 and s.poses == [Pose(0, 1, 8, "z up")]
    run_cli("repair", path, "-o", tmp_path / "new.mcap")  # rewritten: ROS tools open it
    msgs = _any_reader_messages(tmp_path / "new.mcap")
    assert len(msgs["/imu/raw"]) == 10 and msgs["/imucal/poses"][0].label == "z up"


def test_writer_message_indexes_cover_every_message(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "x.mcap"
    with SessionWriter(path, SensorConfig(), chunk_samples=100) as w:
        n = 250
        raw = np.zeros((n, 7), np.int16)
        w.write_samples(raw, np.arange(n, dtype=np.uint32), np.arange(n, dtype=np.uint64) * 10,
                        np.arange(n, dtype=np.uint64) * 10_000)
        w.write_pose(Pose(0, 3, 40, "z up", [0, 0, 1]), 30_000)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counted = 0
    for ci in summary.chunk_indexes:
        assert len(ci.message_index_offsets) == 1
        counted += (ci.message_index_length - 15) // 16
    assert counted == 251
