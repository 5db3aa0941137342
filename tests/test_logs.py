"""Flight logs (PX4 ULog, ArduPilot DataFlash, ROS 2 bags) in, sessions ROS tools open out."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, assert_one_line_error, run_here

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
    run_here("simulate", "six-position", "-o", out, "--samples-per-pose", "150", "--seed", "2",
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
    # header.stamp: the fitted instants on the host's clock (docs/session-format.md), which
    # are the simulator's log times (the true instants + 2 ms, exactly) to the ns
    assert np.abs(stamps - read_session(out).log_time_ns.astype(np.int64)).max() <= 1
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
    run_here("simulate", "static", "-o", out, "--duration", "40", "--ros-imu")
    run_here("drift", out, "--kalibr", tmp_path / "imu.yaml")
    assert "rostopic: /imu/data" in (tmp_path / "imu.yaml").read_text()
    plain = tmp_path / "plain.mcap"
    run_here("simulate", "static", "-o", plain, "--duration", "40")
    run_here("drift", plain, "--kalibr", tmp_path / "imu2.yaml")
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
    run_here("repair", path, "-o", tmp_path / "new.mcap")  # rewritten: ROS tools open it
    msgs = _any_reader_messages(tmp_path / "new.mcap")
    assert sum(len(m.counter_offset) for m in msgs["/imu/raw_block"]) == 10  # blocks, revision 3
    assert msgs["/imucal/poses"][0].label == "z up"
    run_here("repair", path, "-o", tmp_path / "per_sample.mcap", "--layout", "samples")
    msgs = _any_reader_messages(tmp_path / "per_sample.mcap")
    assert len(msgs["/imu/raw"]) == 10 and msgs["/imucal/poses"][0].label == "z up"


@pytest.mark.parametrize("layout,messages", [("samples", 251), ("blocks", 4)])
def test_writer_message_indexes_cover_every_message(tmp_path, layout, messages):
    """One index entry per message: per sample, or per block of 100 samples (and the pose)."""
    from mcap.reader import make_reader

    path = tmp_path / "x.mcap"
    with SessionWriter(path, SensorConfig(), chunk_samples=100, layout=layout) as w:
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
    assert counted == messages == summary.statistics.message_count


# ------------------------------------------------------------------ flight logs in
FLIGHT = SHARED_DATA / "flight_logs"
ULOGS = {"sample_log_small.ulg": 1298, "sample_logging_tagged_and_default_params.ulg": 2028,
         "sample_appended_multiple.ulg": 2373}
needs_data = pytest.mark.skipif(not FLIGHT.exists(), reason="needs ../shared/data/flight_logs")


def _pyulog(path: Path, topic: str, multi_id: int = 0) -> dict:
    from pyulog import ULog

    return ULog(str(path), message_name_filter_list=[topic]).get_dataset(topic, multi_id).data


@needs_data
@pytest.mark.parametrize("name", sorted(ULOGS))
def test_ulog_sensor_combined_counts_units_frame(name):
    from imucal.logs import read_log

    data = read_log(FLIGHT / name)
    assert data.n == ULOGS[name] and data.log_info["source"]["topic"] == "sensor_combined"
    d = _pyulog(FLIGHT / name, "sensor_combined")
    frd_acc = np.stack([d[f"accelerometer_m_s2[{i}]"] for i in range(3)], axis=-1)
    frd_gyr = np.stack([d[f"gyro_rad[{i}]"] for i in range(3)], axis=-1)
    assert np.array_equal(data.accel, frd_acc * [1, -1, -1])  # FRD → sensor (x, −y, −z)
    assert np.array_equal(data.gyro, frd_gyr * [1, -1, -1])
    assert np.allclose(data.t, (d["timestamp"] - d["timestamp"][0]) * 1e-6, atol=1e-12)
    assert data.log_info["t0_log_s"] == pytest.approx(d["timestamp"][0] * 1e-6)
    assert 9.5 < np.median(data.accel[:, 2]) < 10.1  # resting level: +g on z, as imucal reads
    assert "(x, −y, −z)" in data.log_info["frame"]
    # gaps: every step longer than 1.5 median periods, with the samples it lost
    dt = np.diff(data.t)
    assert len(data.gaps) == int((dt > 1.5 * np.median(dt)).sum())


@needs_data
def test_ulog_instances_temperature_and_selection():
    from imucal.logs import SourceSelection, read_log

    path = FLIGHT / "sample_logging_tagged_and_default_params.ulg"
    srcs = read_log(path).log_info["sources"]
    per = [s for s in srcs if s["topic"] == "sensor_accel"]
    assert [s["instance"] for s in per] == [0, 1, 2]
    small = FLIGHT / "sample_log_small.ulg"
    for inst in (0, 1, 2):
        data = read_log(small, SourceSelection(imu=inst))
        ref = _pyulog(small, "sensor_accel", inst)
        assert data.n == 6 == len(ref["x"]) and data.temp is not None
        assert np.array_equal(data.temp, ref["temperature"].astype(float))
        assert np.array_equal(data.accel[:, 1], -ref["y"].astype(float))
        assert data.log_info["source"]["instance"] == inst
    by_topic = read_log(small, SourceSelection(topic="sensor_gyro", imu=2))
    assert by_topic.log_info["source"]["instance"] == 2
    default = read_log(small)  # the highest rate with accel and gyro: sensor_combined
    assert default.log_info["source"]["topic"] == "sensor_combined"
    assert default.temp is not None and 39 < default.temp.mean() < 42  # from the selected IMU


@needs_data
def test_dataflash_counts_temperatures_instances():
    from pymavlink import DFReader

    from imucal.logs import SourceSelection, read_log

    path = FLIGHT / "test.BIN"
    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    ref: dict[str, list] = {"IMU": [], "IMU2": []}
    while (m := r.recv_match(type=["IMU", "IMU2"])) is not None:
        ref[m.get_type()].append(m.to_dict())
    for inst, name, temp in ((0, "IMU", 44.4), (1, "IMU2", 39.9)):
        data = read_log(path, SourceSelection(imu=inst))
        rows = ref[name]
        assert data.n == len(rows) == 45
        assert data.temp.mean() == pytest.approx(temp, abs=0.1)
        acc = np.array([[m["AccX"], -m["AccY"], -m["AccZ"]] for m in rows])
        gyr = np.array([[m["GyrX"], -m["GyrY"], -m["GyrZ"]] for m in rows])
        assert np.allclose(data.accel, acc, rtol=1e-6) and np.allclose(data.gyro, gyr, rtol=1e-6)
        t = np.array([m["TimeUS"] for m in rows]) * 1e-6
        assert np.allclose(data.t, t - t[0]) and data.log_info["t0_log_s"] == pytest.approx(t[0])
        assert data.log_info["source"]["names"] == [name]
    by_name = read_log(path, SourceSelection(topic="IMU2"))
    assert by_name.log_info["source"]["instance"] == 1
    # a truncated AHR2 record at the end of this fixture is reported, not read
    assert any("cut short" in w for w in read_log(path).log_info["warnings"])


def test_euler_and_frame_conversions_are_the_conventions():
    from imucal.algo import quaternion as quat
    from imucal.logs.common import euler_deg_to_q, frd_ned_to_sensor_enu, frd_to_sensor

    # level, nose north: FRD→NED is identity; the sensor's z (= −down) is world up, x north
    q = frd_ned_to_sensor_enu(np.array([[1.0, 0, 0, 0]]))
    assert np.allclose(quat.rotate(q, np.array([0, 0, 1.0])), [0, 0, 1])
    assert np.allclose(quat.rotate(q, np.array([1.0, 0, 0])), [0, 1, 0])  # forward → north
    # 30° right roll in FRD/NED (right wing down): in imucal's frame up is seen tilted so that
    # the accelerometer (reading +g along up) gets a −y component, as (x, −y, −z) of FRD's
    qf = euler_deg_to_q(np.array([30.0]), np.array([0.0]), np.array([0.0]))
    up_sensor = quat.rotate_inverse(frd_ned_to_sensor_enu(qf), np.array([0, 0, 1.0]))
    g_frd = quat.rotate_inverse(qf, np.array([0, 0, -9.81]))  # FRD accelerometer at rest
    assert np.allclose(frd_to_sensor(g_frd)[0] / 9.81, up_sensor[0])
    assert np.allclose(np.degrees(quat.to_euler(frd_ned_to_sensor_enu(qf))[0]), 30.0)


@needs_data
def test_dataflash_euler_matches_ahr2_quaternion():
    from pymavlink import DFReader

    from imucal.logs import dataflash
    from imucal.logs.common import euler_deg_to_q

    r = DFReader.DFReader_binary(str(FLIGHT / "test.BIN"), zero_time_base=False)
    recs = dataflash._Records(r, [], [])
    a = recs.get("AHR2")
    q = np.stack([a["Q1"], a["Q2"], a["Q3"], a["Q4"]], axis=-1)
    qe = euler_deg_to_q(a["Roll"], a["Pitch"], a["Yaw"])
    dot = np.abs(np.sum(q * qe, axis=1)) / np.linalg.norm(q, axis=1)
    assert len(dot) >= 20 and np.degrees(2 * np.arccos(np.clip(dot, 0, 1))).max() < 0.05


@needs_data
@pytest.mark.parametrize("name", [*sorted(ULOGS), "test.BIN"])
def test_log_attitude_reference_agrees_with_gravity(name):
    """The EKF's attitude, converted, puts world up where the accelerometer sees it."""
    from imucal.algo import quaternion as quat
    from imucal.logs import read_log

    data = read_log(FLIGHT / name)
    q = data.log_reference_q
    ok = np.isfinite(q[:, 0])
    assert ok.mean() > 0.9
    up = quat.rotate_inverse(q[ok], np.array([0, 0, 1.0]))
    a = data.accel[ok] / np.linalg.norm(data.accel[ok], axis=1)[:, None]
    angle = np.degrees(np.arccos(np.clip(np.sum(up * a, axis=1), -1, 1)))
    # PX4 logs rest or hover: within a degree; the ArduPlane log flies (its EKF sees the
    # manoeuvre's acceleration): within 1.5° once its AHRS_TRIM_X of 2.76° is taken out (2.8°
    # with it left in, 5.5° with its sign wrong). A sign error in the conversion would give
    # ≥ 2×roll.
    limit = 1.5 if name.endswith(".BIN") else 1.0
    assert np.median(angle) < limit
    if name.endswith(".BIN"):
        assert any("AHRS_TRIM_X/Y (2.76°, -0.18°) taken out" in n for n in data.notes)


@needs_data
def test_fuse_on_a_log_against_its_ekf(tmp_path):
    path = FLIGHT / "sample_logging_tagged_and_default_params.ulg"
    out = json.loads(run_here("fuse", path, "--method", "complementary", "--gain", "0.98",
                             "--reference", "log", "--json").stdout)
    assert out["samples"] == 2028 and out["inclination_rmse_deg"] < 1.0
    sweep = json.loads(run_here("sweep", path, "--gains", "0.5,0.9,0.98", "--reference", "log",
                               "--json").stdout)
    assert max(sweep["inclination_rmse_deg"]) < 2.0
    table = run_here("sweep", path, "--gains", "0.5,0.9,0.98", "--reference", "log").stdout
    assert "(against sample_logging_tagged_and_default_params.ulg's own attitude estimate)" \
        in table and "ground truth" not in table  # the log's EKF, not truth (session 4, T1)
    csv = tmp_path / "log.csv"
    run_here("export", path, "-o", csv)
    assert len(csv.read_text().splitlines()) == 2029
    proc = run_here("fuse", ROOT / "sample_logs" / "flight.mcap", "--reference", "log",
                   check=False)
    assert_one_line_error(proc, "--reference log")


@needs_data
def test_every_command_reads_a_log(tmp_path):
    ulg = FLIGHT / "sample_logging_tagged_and_default_params.ulg"
    appended = FLIGHT / "sample_appended_multiple.ulg"
    drift = json.loads(run_here("drift", appended, "--json").stdout)
    assert drift["samples"] == 2373 and len(drift["gyro"]["mean"]) == 3
    info = json.loads(run_here("info", FLIGHT / "test.BIN", "--json").stdout)
    assert info["samples"] == 45 and info["log"]["attitude"] == "ATT"
    assert [(s["names"], s["samples"]) for s in info["log"]["sources"]] == \
        [(["IMU"], 45), (["IMU2"], 45)]
    run_here("report", ulg, "-o", tmp_path / "r.html", "--reference", "log")
    assert "attitude" in (tmp_path / "r.html").read_text().lower()


@needs_data
def test_damaged_logs(tmp_path):
    raw = (FLIGHT / "sample_log_small.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(raw[: len(raw) * 6 // 10])
    proc = run_here("info", cut, "--json")
    out = json.loads(proc.stdout)
    assert 0 < out["samples"] < 1298 and out["truncated"] and "cut short" in proc.stderr
    bad = bytearray(raw)
    mid = len(raw) // 2
    bad[mid : mid + 5000] = np.random.default_rng(1).integers(0, 256, 5000, np.uint8).tobytes()
    (tmp_path / "bad.ulg").write_bytes(bytes(bad))
    out = json.loads(run_here("info", tmp_path / "bad.ulg", "--json").stdout)
    assert 0 < out["samples"] < 1298 and out["truncated"]
    head = tmp_path / "head.ulg"
    head.write_bytes(raw[:3000])
    assert_one_line_error(run_here("info", head, check=False), "cut short at byte 3000 inside "
                          "its format definitions", "copy the whole log again")  # T6-15
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"ULog\x01\x12\x35" + b"\xff" * 100)
    assert_one_line_error(run_here("fuse", junk, check=False), "junk.ulg")

    df = (FLIGHT / "test.BIN").read_bytes()
    bad = bytearray(df)
    bad[30000:31000] = np.random.default_rng(2).integers(0, 256, 1000, np.uint8).tobytes()
    (tmp_path / "bad.BIN").write_bytes(bytes(bad))
    proc = run_here("info", tmp_path / "bad.BIN", "--json")
    out = json.loads(proc.stdout)  # stdout stays one JSON object: pymavlink's chatter is caught
    assert 0 < out["samples"] <= 45 and "damaged" in proc.stderr and "bad header" not in proc.stderr
    first_imu = df.find(b"\xa3\x95" + bytes([_type_id(FLIGHT / "test.BIN", "IMU")]), 2000)
    (tmp_path / "noimu.BIN").write_bytes(df[:first_imu])
    assert_one_line_error(run_here("drift", tmp_path / "noimu.BIN", check=False),
                          "no IMU data", "PARM")
    assert_one_line_error(run_here("info", FLIGHT / "test.BIN", "--imu", "5", check=False),
                          "--imu 5", "IMU2")


def _type_id(path: Path, name: str) -> int:
    from pymavlink import DFReader

    return DFReader.DFReader_binary(str(path)).name_to_id[name]


# ------------------------------------------------------------------ ROS 2 bags in
def _write_bag(path: Path, topics: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
               storage: str = "mcap", frame: str = "imu_link", orientation=None) -> None:
    """A rosbag2 with sensor_msgs/msg/Imu topics: topic → (t_ns, accel N×3, gyro N×3)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        for topic, (t_ns, acc, gyr) in topics.items():
            con = w.add_connection(topic, Imu.__msgtype__, typestore=ts)
            for i, t in enumerate(t_ns):
                q = orientation[i] if orientation is not None else (0.0, 0.0, 0.0, 1.0)
                cov = np.zeros(9)
                cov[0] = 0.0 if orientation is not None else -1.0
                msg = Imu(header=Header(stamp=Time(sec=int(t // 10**9), nanosec=int(t % 10**9)),
                                        frame_id=frame),
                          orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                          orientation_covariance=cov,
                          angular_velocity=Vector3(x=gyr[i, 0], y=gyr[i, 1], z=gyr[i, 2]),
                          angular_velocity_covariance=np.zeros(9),
                          linear_acceleration=Vector3(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                          linear_acceleration_covariance=np.zeros(9))
                w.write(con, int(t), ts.serialize_cdr(msg, Imu.__msgtype__))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_bag_reads_exactly(tmp_path, storage):
    from imucal.logs import SourceSelection, read_log

    rng = np.random.default_rng(3)
    n = 400
    t0 = 1_700_000_000 * 10**9
    fast = (t0 + np.arange(n) * 5_000_000, rng.normal(0, 1, (n, 3)) + [0, 0, 9.81],
            rng.normal(0, 0.01, (n, 3)))
    t_slow = np.delete(t0 + np.arange(n // 2) * 10_000_000, [50, 51, 52])  # 3 lost
    slow = (t_slow, rng.normal(0, 1, (t_slow.size, 3)), rng.normal(0, 1, (t_slow.size, 3)))
    bag = tmp_path / "bag"
    _write_bag(bag, {"/imu/data": fast, "/camera/imu": slow}, storage)
    data = read_log(bag)  # a bag folder; the highest rate by default
    assert data.log_info["source"]["topic"] == "/imu/data" and data.n == n
    assert np.array_equal(data.accel, fast[1]) and np.array_equal(data.gyro, fast[2])
    assert np.allclose(data.t, (fast[0] - t0) * 1e-9) and data.rate_hz == pytest.approx(200)
    assert data.ros_topic == "/imu/data" and data.log_info["source"]["device_id"] == "imu_link"
    other = read_log(bag, SourceSelection(topic="/camera/imu"))
    assert other.n == t_slow.size and other.dropped == 3 and len(other.gaps) == 1
    assert np.array_equal(other.gyro, slow[2])
    assert read_log(bag, SourceSelection(imu=0)).log_info["source"]["topic"] == "/camera/imu"
    if storage == "mcap":  # the .mcap file alone, too
        files = list(bag.glob("*.mcap"))
        assert read_log(files[0]).n == n


def test_ros2_bag_orientation_is_the_log_reference(tmp_path):
    from imucal.algo import quaternion as quat
    from imucal.logs import read_log

    n = 200
    t = 10**18 + np.arange(n) * 10_000_000
    roll = np.radians(np.linspace(-20, 20, n))
    q_wxyz = quat.from_euler(roll, 0 * roll, 0 * roll)
    acc = quat.rotate_inverse(q_wxyz, np.array([0, 0, 9.81]))
    _write_bag(tmp_path / "bag", {"/imu": (t, acc, np.zeros((n, 3)))},
               orientation=q_wxyz[:, [1, 2, 3, 0]])
    data = read_log(tmp_path / "bag")
    assert np.allclose(data.log_reference_q, q_wxyz, atol=1e-12)
    out = json.loads(run_here("fuse", tmp_path / "bag", "--method", "accel", "--reference",
                             "log", "--json").stdout)
    assert out["inclination_rmse_deg"] < 1e-6  # the accelerometer's tilt is the orientation


def test_session_ros_imu_topic_reads_like_a_bag(tmp_path):
    out = tmp_path / "s.mcap"
    run_here("simulate", "static", "-o", out, "--duration", "5", "--ros-imu")
    native = load_imu(out)
    from imucal.logs.common import SourceSelection

    as_ros = load_imu(out, selection=SourceSelection(topic="/imu/data"))
    assert np.array_equal(as_ros.accel, native.accel) and as_ros.n == native.n


# ------------------------------------------------------------------ import
@needs_data
def test_import_a_ulog_and_a_dataflash_log(tmp_path):
    from imucal.logs import SourceSelection, read_log

    ulg = FLIGHT / "sample_logging_tagged_and_default_params.ulg"
    out = tmp_path / "imported.mcap"
    res = json.loads(run_here("import", ulg, "-o", out, "--ros-imu", "--json").stdout)
    log = read_log(ulg)
    sess = load_imu(out)
    assert sess.n == log.n == 2028 == res["samples"]
    assert np.abs(sess.accel - log.accel).max() <= res["max_error_accel_mps2"] + 1e-12
    assert res["max_error_accel_mps2"] <= 0.5 * 2 * 9.80665 / 32768 + 1e-12  # half a count
    assert np.abs(sess.gyro - log.gyro).max() <= res["max_error_gyro_rads"] + 1e-12
    assert np.array_equal(sess.gaps, log.gaps)  # the counter keeps the log's gaps
    assert np.allclose(sess.t, log.t, atol=1e-4)
    s = read_session(out)
    meta = s.metadata["imucal.import"]
    assert meta["ver_hw"] == "PX4_SITL" and meta["format"] == "PX4 ULog"
    assert "(x, −y, −z)" in meta["frame"] and s.config.source == "import:PX4 ULog"
    msgs = _any_reader_messages(out)  # ROS tools open the imported session
    assert len(msgs["/imu/data"]) == 2028
    imu = json.loads(run_here("info", out, "--json").stdout)
    assert imu["imported"]["file"] == ulg.name

    bin_out = tmp_path / "bin.mcap"
    run_here("import", FLIGHT / "test.BIN", "-o", bin_out, "--imu", "1")
    b = load_imu(bin_out)
    src = read_log(FLIGHT / "test.BIN", SourceSelection(imu=1))
    assert b.n == 45 and np.allclose(b.temp, src.temp, atol=1 / 340)  # °C in TEMP_OUT counts
    assert read_session(bin_out).metadata["imucal.import"]["source"].endswith("IMU2[1]")
    no_temp = tmp_path / "appended.mcap"
    run_here("import", FLIGHT / "sample_appended_multiple.ulg", "-o", no_temp)
    assert load_imu(no_temp).temp is None  # the log had none: not invented
    assert_one_line_error(run_here("import", ROOT / "sample_logs" / "static.mcap", "-o",
                                  tmp_path / "x.mcap", check=False), "not a flight log")


@needs_data
def test_ulog_message_walk_compiled_equals_reference():
    from imucal.logs.ulog import _walk_end_bytes, message_walk_end, message_walk_end_reference

    for name in ULOGS:
        raw = np.fromfile(FLIGHT / name, np.uint8)
        for cut in (raw.size, raw.size - 1, raw.size * 2 // 3, 17, 18):
            buf = raw[:cut]
            assert message_walk_end(buf, 16) == message_walk_end_reference(buf, 16) \
                == _walk_end_bytes(buf.tobytes(), 16)
        if name != "sample_appended_multiple.ulg":  # appended data need not walk cleanly
            assert message_walk_end(raw, 16) == raw.size  # a complete file ends on its size


# ------------------------------------------------------------------ synthetic raw/FIFO/batch logs
_ULOG_TYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i",
               "uint16_t": "H", "int16_t": "h", "uint8_t": "B", "int8_t": "b", "float": "f",
               "double": "d", "bool": "?"}


def _ulog_file(path: Path, topics: dict, data: list) -> None:
    """A minimal ULog (the format spec: header, flag bits, F/A/D messages). ``topics``:
    name → [(type, field)] (a type may be 'int16_t[32]'); ``data``: (name, multi_id, values)."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))

    def msg(kind: str, body: bytes) -> None:
        out.extend(struct.pack("<HB", len(body), ord(kind)) + body)

    msg("B", bytes(40))  # flag bits: no compat/incompat flags, no appended data
    structs = {}
    for name, fields in topics.items():
        msg("F", (name + ":" + "".join(f"{t} {f};" for t, f in fields)).encode())
        fmt = "<"
        for t, _field in fields:
            base, _, count = t.partition("[")
            fmt += count.rstrip("]") + _ULOG_TYPES[base]
        structs[name] = (struct.Struct(fmt), fields)
    ids: dict = {}
    for name, multi, _ in data:
        if (name, multi) not in ids:
            ids[(name, multi)] = len(ids)
            msg("A", struct.pack("<BH", multi, ids[(name, multi)]) + name.encode())
    for name, multi, values in data:
        st, fields = structs[name]
        flat: list = []
        for t, f in fields:
            flat.extend(list(values[f]) if "[" in t else [values[f]])
        msg("D", struct.pack("<H", ids[(name, multi)]) + st.pack(*flat))
    path.write_bytes(bytes(out))


_DF_STRUCT = {"Q": "Q", "B": "B", "f": "f", "H": "H", "a": "32h", "I": "I", "h": "h", "N": "16s"}


def _df_file(path: Path, fmts: dict, records: list) -> None:
    """A minimal DataFlash log: FMT records, then ``records`` [(name, values)]; ``fmts``:
    name → (type id, format, columns)."""
    out = bytearray()
    fmt_fmt = "<BB4s16s64s"

    def rec(t: int, body: bytes) -> None:
        out.extend(b"\xa3\x95" + bytes([t]) + body)

    rec(0x80, struct.pack(fmt_fmt, 0x80, 89, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns"))
    structs = {}
    for name, (t, f, cols) in fmts.items():
        st = struct.Struct("<" + "".join(_DF_STRUCT[c] for c in f))
        structs[name] = (t, st)
        rec(0x80, struct.pack(fmt_fmt, t, st.size + 3, name.encode(), f.encode(), cols.encode()))
    for name, vals in records:
        t, st = structs[name]
        flat: list = []
        for v in vals:
            flat.extend(v if isinstance(v, (list, tuple, np.ndarray)) else [v])
        rec(t, st.pack(*flat))
    path.write_bytes(bytes(out))


FIFO_FIELDS = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
               ("uint32_t", "device_id"), ("float", "dt"), ("float", "scale"),
               ("uint8_t", "samples"), ("int16_t[32]", "x"), ("int16_t[32]", "y"),
               ("int16_t[32]", "z")]
SENSOR_FIELDS = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                 ("uint32_t", "device_id"), ("float", "x"), ("float", "y"), ("float", "z"),
                 ("float", "temperature")]


def test_px4_fifo_topics_unroll(tmp_path):
    """sensor_*_fifo: `samples` int16 values × scale per message, dt µs apart, the newest at
    timestamp_sample; the temperature from the same device's sensor_accel."""
    from imucal.logs import SourceSelection, read_log

    rng = np.random.default_rng(1)
    data, t_true, a_true, g_true = [], [], [], []
    t = 1_000_000
    for m in range(60):
        n = int(rng.integers(5, 12))
        t += n * 125
        for name, sink in (("sensor_accel_fifo", a_true), ("sensor_gyro_fifo", g_true)):
            x = rng.integers(-2000, 2000, (3, 32))
            data.append((name, 0, {"timestamp": t + 50, "timestamp_sample": t, "device_id": 77,
                                   "dt": 125.0, "scale": 0.01, "samples": n, "x": x[0],
                                   "y": x[1], "z": x[2]}))
            sink.append(x[:, :n].T * np.float32(0.01))
        t_true.append(t - (n - 1 - np.arange(n)) * 125)
        if m % 10 == 0:
            for nm in ("sensor_accel", "sensor_gyro"):
                data.append((nm, 0, {"timestamp": t, "timestamp_sample": t, "device_id": 77,
                                     "x": 0.0, "y": 0.0, "z": -9.8, "temperature": 40.0 + m}))
    path = tmp_path / "fifo.ulg"
    _ulog_file(path, {"sensor_accel_fifo": FIFO_FIELDS, "sensor_gyro_fifo": FIFO_FIELDS,
                      "sensor_accel": SENSOR_FIELDS, "sensor_gyro": SENSOR_FIELDS}, data)
    d = read_log(path)  # 8 kHz FIFO beats the 1-per-10-messages sensor_accel
    assert d.log_info["source"]["topic"] == "sensor_accel_fifo"
    tt = np.concatenate(t_true) * 1e-6
    assert d.n == tt.size and np.allclose(d.t, tt - tt[0]) and d.rate_hz == pytest.approx(8000)
    assert np.allclose(d.accel, np.concatenate(a_true) * [1, -1, -1], atol=1e-6)
    assert np.allclose(d.gyro, np.concatenate(g_true) * [1, -1, -1], atol=1e-6)
    assert d.temp is not None and 40 <= d.temp.min() and d.temp.max() <= 90
    assert len(d.gaps) == 0
    slow = read_log(path, SourceSelection(topic="sensor_accel"))
    assert slow.n == 6 and slow.accel[0, 2] == pytest.approx(9.8)


DF_FORMATS = {
    "ACC": (201, "QBQfff", "TimeUS,I,SampleUS,AccX,AccY,AccZ"),
    "GYR": (202, "QBQfff", "TimeUS,I,SampleUS,GyrX,GyrY,GyrZ"),
    "ISBH": (203, "QHBBHHQf", "TimeUS,N,type,instance,mul,smp_cnt,SampleUS,smp_rate"),
    "ISBD": (204, "QHHaaa", "TimeUS,N,seqno,x,y,z"),
    "IMU": (205, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
}


def test_dataflash_raw_and_batch_sampler(tmp_path):
    from pymavlink import DFReader

    from imucal.logs import SourceSelection, read_log

    rng = np.random.default_rng(0)
    n = 400
    acc = rng.normal(0, 1, (n, 3)).astype(np.float32)
    gyr = rng.normal(0, 0.1, (n, 3)).astype(np.float32)
    recs = []
    for k in range(n):
        t = 1_000_000 + k * 1000
        if k == 200:
            continue  # one raw sample lost
        recs.append(("ACC", (t + 5, 0, t, *acc[k])))
        recs.append(("GYR", (t + 5, 0, t, *gyr[k])))
        if k % 10 == 0:
            recs.append(("IMU", (t, 0, *gyr[k], *acc[k], 0, 0, 45.0 + k / 1000, 1, 1, 100, 100)))
    batches = {}
    for b in range(3):
        for typ in (0, 1):
            recs.append(("ISBH", (2_000_000 + b, b * 2 + typ, typ, 0, 1000, 64,
                                  2_000_000 + b * 100_000, 1000.0)))
            vals = rng.integers(-3000, 3000, (2, 3, 32))
            for s in range(2):
                recs.append(("ISBD", (2_000_000 + b, b * 2 + typ, s, *vals[s])))
            batches[(b, typ)] = np.concatenate([vals[0], vals[1]], axis=1).T / 1000.0
    path = tmp_path / "raw.bin"
    _df_file(path, DF_FORMATS, recs)
    # pymavlink reads the synthetic file as we meant it
    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    assert r.recv_match(type="ISBD").to_dict()["seqno"] == 0

    raw = read_log(path)  # 1 kHz raw ACC/GYR: the highest rate with both
    assert raw.log_info["source"]["names"] == ["ACC", "GYR"] and raw.n == n - 1
    keep = np.arange(n) != 200
    assert np.array_equal(raw.accel, acc[keep].astype(float) * [1, -1, -1])
    assert np.allclose(raw.gyro, gyr[keep].astype(float) * [1, -1, -1])
    assert raw.dropped == 1 and raw.temp is not None  # temperature from IMU[0]
    batch = read_log(path, SourceSelection(topic="ISBH"))
    assert batch.n == 3 * 64 and batch.rate_hz == pytest.approx(1000)
    a_true = np.concatenate([batches[(b, 0)] for b in range(3)]) * [1, -1, -1]
    g_true = np.concatenate([batches[(b, 1)] for b in range(3)]) * [1, -1, -1]
    assert np.allclose(batch.accel, a_true) and np.allclose(batch.gyro, g_true)
    t_true = np.concatenate([2.0 + b * 0.1 + np.arange(64) * 1e-3 for b in range(3)])
    assert np.allclose(batch.t, t_true - t_true[0]) and len(batch.gaps) == 2


def test_capture_writes_the_ros_imu_channel(tmp_path):
    out = tmp_path / "cap.mcap"
    run_here("capture", "--source", "sim", "--scenario", "static", "--duration", "2", "--speed",
            "20", "--ros-imu", "-o", out)
    s = read_session(out)
    chans = {c["topic"]: c["messages"] for c in s.channels}
    assert s.samples > 100 and chans[ss.ROS_IMU_TOPIC] == s.samples
    assert len(_any_reader_messages(out)["/imu/data"]) == s.samples


def test_calibration_in_frd_is_the_same_correction():
    from imucal.logs.common import FRD_TO_SENSOR, calibration_in_frd

    rng = np.random.default_rng(5)
    cal = {"accel": {"bias": rng.normal(0, 0.1, 3).tolist(),
                     "matrix": (np.eye(3) + np.tril(rng.normal(0, 0.01, (3, 3)))).tolist()},
           "gyro": {"bias": rng.normal(0, 0.01, 3).tolist(), "matrix": np.eye(3).tolist()}}
    frd = calibration_in_frd(cal)
    m_frd = rng.normal(0, 9.8, (50, 3))
    m_s = m_frd * FRD_TO_SENSOR
    for sensor in ("accel", "gyro"):
        c_s, b_s = np.array(cal[sensor]["matrix"]), np.array(cal[sensor]["bias"])
        c_f, b_f = np.array(frd[sensor]["matrix"]), np.array(frd[sensor]["bias"])
        corrected_s = (m_s - b_s) @ c_s.T
        corrected_f = (m_frd - b_f) @ c_f.T
        assert np.allclose(corrected_f, corrected_s * FRD_TO_SENSOR)


@needs_data
def test_export_in_the_log_frame_and_its_attitude(tmp_path):
    import pandas as pd

    path = FLIGHT / "sample_appended_multiple.ulg"
    run_here("export", path, "-o", tmp_path / "frd.csv", "--frame", "log", "--reference",
            tmp_path / "att.csv")
    df = pd.read_csv(tmp_path / "frd.csv")
    d = _pyulog(path, "sensor_combined")
    assert len(df) == 2373
    assert np.allclose(df["az_frd"], d["accelerometer_m_s2[2]"], rtol=1e-7)  # FRD: about −g
    assert np.allclose(df["gy_frd"], d["gyro_rad[1]"], rtol=1e-7, atol=1e-12)
    att = pd.read_csv(tmp_path / "att.csv")
    assert list(att.columns) == ["t", "qw", "qx", "qy", "qz"] and len(att) > 2000
    assert_one_line_error(run_here("export", ROOT / "sample_logs" / "static.mcap", "-o",
                                  tmp_path / "x.csv", "--frame", "log", check=False), "--frame log")


def test_ros1_bag_reads_too(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from imucal.logs import read_log

    ts = get_typestore(Stores.ROS1_NOETIC)
    t_ = ts.types
    Imu, V = t_["sensor_msgs/msg/Imu"], t_["geometry_msgs/msg/Vector3"]
    path = tmp_path / "r1.bag"
    n = 300  # header.seq passes 256: its bytes 00 01 … must not pass for a CDR header
    with Writer(path) as w:
        con = w.add_connection("/imu", Imu.__msgtype__, typestore=ts)
        for i in range(n):
            t = 10**18 + i * 10_000_000
            m = Imu(header=t_["std_msgs/msg/Header"](
                        seq=i, stamp=t_["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                        nanosec=t % 10**9),
                        frame_id="imu"),
                    orientation=t_["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                    orientation_covariance=np.r_[-1.0, np.zeros(8)],
                    angular_velocity=V(x=0.1 * i, y=0, z=0),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=V(x=0, y=0, z=9.8),
                    linear_acceleration_covariance=np.zeros(9))
            w.write(con, t, ts.serialize_ros1(m, Imu.__msgtype__))
    d = read_log(path)
    assert d.n == n and d.rate_hz == pytest.approx(100)
    assert np.allclose(d.gyro[:, 0], 0.1 * np.arange(n)) and np.all(d.accel[:, 2] == 9.8)
    assert d.log_reference_q is None  # orientation_covariance[0] = −1: no orientation


def test_mcap_topics_equal_the_mcap_librarys(tmp_path):
    """log_kind's view of an .mcap's channels (imucal's own summary reader, no mcap import)
    against the mcap library's get_summary: the sample sessions, a ROS 2 bag's .mcap, and
    those cut short, with a damaged footer, an unindexed file and garbage; and log_kind
    tells the bag from the sessions."""
    from imucal.logs import log_kind
    from imucal.logs.rosbag import IMU_TYPE, mcap_imu_topics, mcap_imu_topics_reference

    n = 50
    t = 1_700_000_000 * 10**9 + np.arange(n) * 5_000_000
    _write_bag(tmp_path / "bag", {"/imu/data": (t, np.ones((n, 3)), np.zeros((n, 3)))})
    bag = next((tmp_path / "bag").glob("*.mcap"))
    files = [*SAMPLE_LOGS, bag]
    for src in [SAMPLE_LOGS[0], bag]:
        data = src.read_bytes()
        for name, blob in [("cut", data[:len(data) // 2]), ("cut_tail", data[:-3]),
                           ("footer", data[:-37] + b"\x07" + data[-36:]),
                           ("length", data[:-36] + (1 << 40).to_bytes(8, "little")
                            + data[-28:]),
                           ("length_24", data[:-36] + (24).to_bytes(8, "little") + data[-28:]),
                           ("length_16", data[:-36] + (16).to_bytes(8, "little") + data[-28:]),
                           ("start", data[:-28] + (len(data) * 2).to_bytes(8, "little")
                            + data[-20:]),
                           ("start_inside", data[:-28] + (len(data) // 3).to_bytes(8, "little")
                            + data[-20:]),
                           ("unindexed", data[:-28] + bytes(8) + data[-20:]),
                           ("garbage", bytes(range(256)) * 4), ("tiny", b"\x89MCAP0\r\n")]:
            files.append(tmp_path / f"{src.stem}_{name}.mcap")
            files[-1].write_bytes(blob)
    seen = []
    for f in files:
        got = mcap_imu_topics(f)
        assert got == mcap_imu_topics_reference(f), f.name
        seen.append(got)
    assert seen[len(SAMPLE_LOGS)] is not None and IMU_TYPE in seen[len(SAMPLE_LOGS)].values()
    assert all(s is not None for s in seen[:len(SAMPLE_LOGS) + 1]) and None in seen
    assert log_kind(bag) == "rosbag" and {log_kind(p) for p in SAMPLE_LOGS} == {None}
