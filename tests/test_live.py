"""The live Foxglove view (`capture --live`, `replay --live`): a real WebSocket client
(subprotocol foxglove.sdk.v1) against a simulated 1 kHz capture, checked against the session
file it wrote; the live attitude filter against the offline quaternion method; the bounded
queue against a stalled view and a stalled viewer."""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from imucal.session import schema as ss

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from imucal.live import messages as lm  # noqa: E402
from imucal.live.client import FoxgloveClient  # noqa: E402

TOPICS = (lm.RAW_TOPIC, lm.SI_TOPIC, lm.TF_TOPIC, lm.BOARD_TOPIC, lm.STATE_TOPIC,
          lm.STATUS_TOPIC)


# ---------------------------------------------------------------- helpers
def start_cli(*args: str) -> tuple[subprocess.Popen, str]:
    """Start `imucal ARGS` and return it with the live view's URL from its first lines (a
    thread keeps reading its output for :func:`finish`, all of it). SIGINT is the default in
    the command, as in a terminal (a shell's background jobs inherit it ignored)."""
    import signal

    env = dict(os.environ)
    env.pop("IMUCAL_DEBUG", None)
    p = subprocess.Popen([sys.executable, "-m", "imucal", *map(str, args)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []
    found = threading.Event()

    def read() -> None:
        assert p.stdout is not None
        for line in p.stdout:
            lines.append(line)
            if re.search(r"ws://[\d.]+:\d+", line):
                found.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    p.lines, p.reader = lines, reader  # type: ignore[attr-defined]
    deadline = time.monotonic() + 60
    while not found.wait(0.1):
        if p.poll() is not None or time.monotonic() > deadline:
            p.kill()
            raise AssertionError(f"no live view URL: {p.stderr.read()}")
    m = re.search(r"ws://[\d.]+:\d+", "".join(lines))
    assert m is not None
    return p, m.group(0)


def finish(p: subprocess.Popen, timeout: float = 60, status: int = 0) -> tuple[str, str]:
    """Wait for a command from :func:`start_cli`: its whole stdout and stderr."""
    p.wait(timeout=timeout)
    p.reader.join(10)  # type: ignore[attr-defined]
    assert p.stderr is not None
    err = p.stderr.read()
    assert p.returncode == status, err
    return "".join(p.lines), err  # type: ignore[attr-defined]


def pb_fields(buf: bytes) -> dict[int, list]:
    """A protobuf message's fields (number → values; doubles decoded, messages as bytes)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(buf, i)
        elif wt == 1:
            v = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wt == 2:
            n, i = _varint(buf, i)
            v = buf[i:i + n]
            i += n
        elif wt == 5:
            v = struct.unpack_from("<f", buf, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wt}")
        out.setdefault(num, []).append(v)
    return out


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    v = shift = 0
    while True:
        b = buf[i]
        i += 1
        v |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return v, i


def transform_q(payload: bytes) -> np.ndarray:
    """(w, x, y, z) of a foxglove.FrameTransform (rotation = field 5; Quaternion x y z w = 1..4)."""
    f = pb_fields(payload)
    r = pb_fields(f[5][0])
    return np.array([r.get(4, [0.0])[0], r.get(1, [0.0])[0], r.get(2, [0.0])[0],
                     r.get(3, [0.0])[0]])


def test_protobuf_reader_reads_the_sdk_encoding():
    from foxglove.messages import FrameTransform, Quaternion, Timestamp

    msg = FrameTransform(timestamp=Timestamp(5, 7), parent_frame_id="world", child_frame_id="imu",
                         rotation=Quaternion(x=0.1, y=-0.2, z=0.3, w=0.927))
    assert np.allclose(transform_q(msg.encode()), [0.927, 0.1, -0.2, 0.3])
    assert pb_fields(msg.encode())[3] == [b"imu"]


# ---------------------------------------------------------------- the live attitude
@pytest.fixture(scope="module")
def flight_1khz(tmp_path_factory):
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path_factory.mktemp("live") / "flight.mcap"
    simulate(SimSettings(scenario="flight", rate_hz=1000, duration_s=12.0, seed=3)).write(path)
    return path


def feed(la, data, sizes) -> np.ndarray:
    out, i = [], 0
    for k in sizes:
        if i >= data.n:
            break
        q, _ = la.update(data.gyro[i:i + k], data.accel[i:i + k], data.t[i:i + k],
                         data.temp[i:i + k])
        out.append(q)
        i += k
    return np.concatenate(out)


@pytest.fixture(scope="module")
def drone_1khz(tmp_path_factory):
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path_factory.mktemp("live") / "drone.mcap"
    simulate(SimSettings(scenario="drone", rate_hz=1000, duration_s=40.0, seed=1)).write(path)
    return path


@pytest.mark.parametrize("session", ["flight_1khz", "drone_1khz"])
def test_live_attitude_in_chunks_equals_offline_quaternion_method(session, request):
    """Fed in chunks of 1..40 samples, the live filter gives, sample for sample, what
    `imucal fuse --method quaternion` gives on the whole recording (the peer), and so tracks
    the simulator's truth as well as it does: on a flight, and on a drone whose warming,
    coordinated turns and vibration exercise the temperature and turn paths."""
    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.quaternion_filter import run_quaternion_filter
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import QuaternionFuse
    from imucal.io.load import load_imu
    from imucal.live.attitude import LiveAttitude

    data = load_imu(request.getfixturevalue(session))
    ref = fuse(data, QuaternionFuse())
    rng = np.random.default_rng(1)
    q = feed(LiveAttitude(data.rate_hz), data, rng.integers(1, 41, data.n))
    assert q.shape == ref.q.shape
    assert np.abs(q - ref.q).max() < 1e-9
    err = np.degrees(quat.inclination_error(q, data.truth_q))
    # the simulated flight swings ±60°; the drone vibrates at 0.5–3 g through 40 s of turns
    assert np.sqrt(np.mean(err ** 2)) < (3.0 if session == "flight_1khz" else 6.0)
    if session == "drone_1khz":  # the paths were taken
        from imucal.algo.attitude.tilt import initial_attitude

        r = run_quaternion_filter(data.gyro, data.accel, data.t,
                                  initial_attitude(data.accel, data.rate_hz), temp=data.temp)
        assert r.turning.any()
        assert np.ptp(data.temp) > 0.5
    # one sample at a time over the first 3 s: the same again
    short = np.s_[:3000]
    one = feed(LiveAttitude(data.rate_hz), data, [1] * 3000)
    assert np.abs(one - ref.q[short]).max() < 1e-9


def test_live_attitude_on_calibrated_samples_equals_offline_quaternion_method(tmp_path):
    """On a simulated flight calibrated with its true errors (gyro matrix 1σ 0, the bias left
    0.3 deg/s off), the live filter made for those samples (LiveAttitude.for_data) gives what
    `imucal fuse --method quaternion` gives: the same tilt anchors, which after a calibration
    take its residual errors (imucal/filter_settings.py, one code path). The filter with the
    uncalibrated anchors, which the live attitude ran before, is measurably off that."""
    from imucal.algo import quaternion as quat
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import QuaternionFuse
    from imucal.live.attitude import LiveAttitude
    from imucal.sim.simulator import SimSettings, simulate
    from imucal.sim.truth import calibrated_with_truth

    path = tmp_path / "flight.mcap"
    simulate(SimSettings(scenario="flight", rate_hz=100, duration_s=120.0, seed=3)).write(path)
    data, _ = calibrated_with_truth(path)
    ref = fuse(data, QuaternionFuse())
    sizes = np.random.default_rng(2).integers(1, 41, data.n)
    live = LiveAttitude.for_data(data)
    assert live.settings.level_gyro_scale_sigma == 0.0  # the calibration's own matrix 1σ
    q = feed(live, data, sizes)
    assert q.shape == ref.q.shape and np.abs(q - ref.q).max() < 1e-9
    uncalibrated = feed(LiveAttitude(data.rate_hz), data, sizes)
    off = np.degrees(quat.inclination_error(uncalibrated, ref.q))
    assert off.max() > 0.05, off.max()
    err = np.degrees(quat.inclination_error(q, data.truth_q))
    assert np.sqrt(np.mean(err ** 2)) < 1.5


def test_live_attitude_kernel_equals_its_python_form(flight_1khz, monkeypatch):
    """The compiled kernel and the same code run by Python agree (house rule for kernels)."""
    from imucal.algo.attitude import quaternion_filter as qf
    from imucal.io.load import load_imu
    from imucal.live import attitude as la_mod

    data = load_imu(flight_1khz)
    sizes = [7] * 400
    fast = feed(la_mod.LiveAttitude(data.rate_hz), data, sizes)
    for name in ("_run", "_init_state", "temperature_offset_chunk"):
        monkeypatch.setattr(la_mod, name, getattr(qf, name).py_func)
    monkeypatch.setattr(qf, "_inv3", qf._inv3.py_func)
    slow = feed(la_mod.LiveAttitude(data.rate_hz), data, sizes)
    assert np.abs(fast - slow).max() < 1e-12


# ---------------------------------------------------------------- the bounded queue
@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
def test_a_stalled_view_never_stalls_the_offer_and_counts_what_it_skipped(monkeypatch):
    from imucal.device.capture import CaptureStats
    from imucal.device.sources import Chunk
    from imucal.live.server import LiveView
    from imucal.live.settings import LiveSettings
    from imucal.session.model import SensorConfig

    view = LiveView(SensorConfig(rate_hz=1000.0), LiveSettings(port=0, queue_s=0.5))
    gate = {"open": False}
    real = view._publish

    def slow(it):
        while not gate["open"]:
            time.sleep(0.01)
        real(it)

    monkeypatch.setattr(view, "_publish", slow)
    n, chunks = 10, 300  # 3000 samples offered; the view may hold 500
    t_all = time.perf_counter()
    for k in range(chunks):
        c = np.arange(k * n, (k + 1) * n, dtype=np.uint32)
        ch = Chunk(np.zeros((n, 7), np.int16), c, c.astype(np.uint64) * 1000,
                   np.zeros(n, np.uint64))
        view.offer(ch, CaptureStats(samples=(k + 1) * n))
    t_all = time.perf_counter() - t_all
    gate["open"] = True
    rep = view.close()
    # a view that made the capture wait would take ≥ 10 ms per offer here (3 s in all)
    assert t_all < 1.0, f"300 offers took {t_all * 1e3:.0f} ms"
    # the view holds at most 500 waiting, and at most as many in hand (the batch it took
    # before it stalled): everything else was skipped, and counted
    assert rep.view_dropped >= n * chunks - 2 * 500, rep
    assert rep.published + rep.view_dropped == n * chunks, rep


def test_settings_are_validated_and_loopback_is_the_default():
    from imucal.errors import ImucalError
    from imucal.live.settings import DEFAULT_LIVE, LiveSettings

    assert DEFAULT_LIVE.host == "127.0.0.1" and DEFAULT_LIVE.loopback
    assert LiveSettings(host="localhost").loopback and LiveSettings(host="::1").loopback
    assert not LiveSettings(host="0.0.0.0").loopback
    assert not LiveSettings(host="192.168.1.5").loopback
    for bad in (LiveSettings(port=70000), LiveSettings(host=" "), LiveSettings(queue_s=0)):
        with pytest.raises(ImucalError):
            bad.validate()


# ---------------------------------------------------------------- capture --live
@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
def test_capture_live_1khz_reaches_the_viewer_and_the_file_holds_everything(tmp_path):
    """A 1 kHz simulated capture with --live: a client subscribed to every channel receives
    ≥ 99 % of the samples recorded after it subscribed, byte for byte as stored, within 50 ms;
    the session holds every sample."""
    from imucal.session.reader import read_session

    out = tmp_path / "live.mcap"
    p, url = start_cli("capture", "--source", "sim", "--rate", "1000", "--duration", "4",
                       "--live", "--live-port", "0", "-o", out)
    c = FoxgloveClient(url, expect=TOPICS)
    stdout, _ = finish(p)
    c.wait_closed(5)
    c.close()
    assert url.startswith("ws://127.0.0.1:")
    s = read_session(out)
    assert s.samples >= 3990 and s.dropped == 0
    raw = c.topic(lm.RAW_TOPIC)
    assert raw.encoding == "cdr" and raw.schema_name == ss.SAMPLE_SCHEMA
    got = np.frombuffer(b"".join(raw.payloads), ss.SAMPLE_PAYLOAD)
    after = s.counter >= got["counter"].min()
    frac = np.isin(s.counter[after], got["counter"]).mean()
    assert frac >= 0.99, f"received {frac:.4f} of the samples"
    assert len(np.unique(got["counter"])) == len(got)  # no sample twice
    # byte for byte what the file stores
    pos = np.searchsorted(s.counter, got["counter"])
    assert np.array_equal(got["raw"], s.raw[pos])
    assert np.array_equal(got["device_time_us"], s.device_time_us[pos])
    recv = np.array(raw.recv_time_ns)
    lat_ms = (recv - np.array(raw.log_time_ns)) / 1e6
    # steady state: from 0.5 s after subscribing (the first messages to a new viewer can wait
    # some tens of ms while its subscriptions are set up)
    steady = lat_ms[recv > c.subscribed_ns + 500_000_000]
    p99 = np.percentile(steady, 99)
    assert p99 < 50, (f"latency median {np.median(steady):.1f} ms, p99 {p99:.1f} ms (load "
                      f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    assert lat_ms.min() > -5  # the timestamps are the samples' host times, not later
    # SI: the same samples at the nominal sensitivity
    si = np.frombuffer(b"".join(c.topic(lm.SI_TOPIC).payloads), lm.SI_PAYLOAD)
    assert np.isin(s.counter[after], si["counter"]).mean() >= 0.99
    pos = np.searchsorted(s.counter, si["counter"])
    assert np.allclose(si["accel"], s.raw[pos, 0:3] * s.config.accel_scale)
    assert np.allclose(si["gyro"], s.raw[pos, 4:7] * s.config.gyro_scale)
    # the attitude: ~50 Hz of unit quaternions; at rest it is the tilt of the accelerometer
    tf = c.topic(lm.TF_TOPIC)
    assert tf.schema_name == "foxglove.FrameTransform" and len(tf.payloads) >= 100
    q = np.array([transform_q(m) for m in tf.payloads])
    assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-9)
    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.tilt import tilt_quaternion

    a = s.raw[-1000:, 0:3].mean(axis=0) * s.config.accel_scale
    assert np.degrees(quat.inclination_error(q[-1:], tilt_quaternion(a)[None])[0]) < 1.0
    status = [json.loads(m) for m in c.topic(lm.STATUS_TOPIC).payloads]
    assert status[-1]["final"] and status[-1]["samples"] == s.samples
    assert status[-1]["view_dropped"] == 0 and status[-1]["dropped"] == 0
    assert 900 < np.median([st["rate_hz"] for st in status]) < 1100
    state = [json.loads(m) for m in c.topic(lm.STATE_TOPIC).payloads]
    assert state[-1]["still"] and 20 < state[-1]["temperature_c"] < 40
    roll, pitch, _ = quat.to_euler(q[-1])  # at rest: the state's angles are the attitude's
    assert abs(state[-1]["roll_deg"] - np.degrees(roll)) < 0.5
    assert abs(state[-1]["pitch_deg"] - np.degrees(pitch)) < 0.5
    assert "live view: " in stdout and "0 skipped by the view" in stdout
    print(f"received {frac:.4%}; steady latency median {np.median(steady):.2f} ms, p99 "
          f"{p99:.2f} ms, max {steady.max():.2f} ms; over all {lat_ms.max():.2f} ms max")


@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
def test_a_viewer_that_stops_reading_costs_the_recording_nothing(tmp_path):
    from imucal.session.reader import read_session

    out = tmp_path / "stalled.mcap"
    t0 = time.monotonic()
    p, url = start_cli("capture", "--source", "sim", "--rate", "1000", "--duration", "4",
                       "--live", "--live-port", "0", "-o", out)
    c = FoxgloveClient(url, expect=TOPICS, read=False)  # subscribes, then never reads
    finish(p)
    wall = time.monotonic() - t0
    c.close()
    s = read_session(out)
    assert s.samples >= 3990 and s.dropped == 0
    assert np.all(np.diff(s.counter.astype(np.int64)) == 1)
    assert wall < 40  # it did not wait for the viewer


def test_busy_port_and_bad_options_are_one_line_errors(tmp_path):
    from conftest import assert_one_line_error, run_cli

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        proc = run_cli("capture", "--source", "sim", "--duration", "1", "--live",
                       "--live-port", str(port), "-o", tmp_path / "x.mcap", check=False)
    assert_one_line_error(proc, str(port), "--live-port")
    proc = run_cli("capture", "--source", "sim", "--duration", "1", "--live", "--live-port",
                   "70000", "-o", tmp_path / "y.mcap", check=False)
    assert_one_line_error(proc, "--live-port")
    proc = run_cli("replay", tmp_path / "x.mcap", check=False)
    assert_one_line_error(proc, "--live")


# ---------------------------------------------------------------- replay --live
@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
def test_replay_streams_a_recorded_session(tmp_path):
    from imucal.session.reader import read_session
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path / "flight.mcap"
    simulate(SimSettings(scenario="flight", rate_hz=200, duration_s=6.0, seed=2)).write(path)
    s = read_session(path)
    p, url = start_cli("replay", path, "--live", "--live-port", "0", "--speed", "3")
    c = FoxgloveClient(url, expect=TOPICS + (lm.TRUTH_TF_TOPIC,))
    t0 = time.monotonic()
    out, _ = finish(p)
    wall = time.monotonic() - t0
    c.wait_closed(5)
    c.close()
    raw = c.topic(lm.RAW_TOPIC)
    got = np.frombuffer(b"".join(raw.payloads), ss.SAMPLE_PAYLOAD)
    assert np.array_equal(got["counter"], s.counter)  # every sample, in order (it waited)
    assert np.array_equal(got["raw"], s.raw)
    # the recording's own time axis
    dev = s.device_time_us.astype(np.int64)
    assert np.array_equal(np.array(raw.log_time_ns), int(s.log_time_ns[0]) + (dev - dev[0]) * 1000)
    # at 3× real time: about 2 s (plus the grace after subscribing)
    assert 1.5 < wall < 6, wall
    spread = (raw.recv_time_ns[-1] - raw.recv_time_ns[0]) / 1e9
    assert 1.6 < spread < 2.6, spread
    # the estimate and the simulator's truth side by side
    est = np.array([transform_q(m) for m in c.topic(lm.TF_TOPIC).payloads])
    tru = np.array([transform_q(m) for m in c.topic(lm.TRUTH_TF_TOPIC).payloads])
    from imucal.algo import quaternion as quat

    k = min(len(est), len(tru))
    assert k > 50
    err = np.degrees(quat.inclination_error(est[-k:], tru[-k:]))
    assert np.median(err) < 5.0
    status = json.loads(c.topic(lm.STATUS_TOPIC).payloads[-1])
    assert status["mode"] == "replay" and status["progress"] == 1.0 and status["speed"] == 3.0
    assert "replayed" in out


def test_the_foxglove_layout_shows_channels_and_fields_that_exist():
    """docs/foxglove-layout.json: every panel is placed, every path names a published topic
    and a field its schema has; it plots three accel and three gyro axes, has the 3D view of
    the board and the status."""
    from conftest import ROOT

    doc = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    placed: list[str] = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(doc["layout"])
    assert sorted(placed) == sorted(doc["configById"])
    fields = {lm.SI_TOPIC: {ln.split()[1] for ln in lm.SI_MSGDEF.splitlines()
                            if ln and not ln.startswith("#")},
              lm.STATE_TOPIC: set(lm.STATE_SCHEMA["properties"]),
              lm.STATUS_TOPIC: set(lm.STATUS_SCHEMA["properties"])}
    paths = []
    for pid, cfg in doc["configById"].items():
        paths += [p["value"] for p in cfg.get("paths", [])]
        paths += [cfg[k] for k in ("path", "topicPath") if k in cfg]
        for topic in cfg.get("topics", {}):
            assert topic in TOPICS + (lm.TRUTH_TF_TOPIC,), (pid, topic)
    for p in paths:
        topic, _, field = p.partition(".")
        assert topic in fields, p
        assert not field or field in fields[topic], p
    assert {f"/imu/si.{a}_{x}" for a in ("accel", "gyro") for x in "xyz"} <= set(paths)
    assert any(k.startswith("3D!") for k in doc["configById"])
    assert lm.STATUS_TOPIC in paths


# ---------------------------------------------------------------- capture --guided --live
def test_guided_capture_live_shows_the_pose_progress_and_records_what_the_simulator_gives(
        tmp_path):
    """`capture --guided multi-position --live` from the simulator: the state channel carries
    the instructions the command printed and the poses recorded so far (ending at all of
    them), and the session holds the simulator's own samples, every one, byte for byte."""
    from imucal.session.reader import read_session
    from imucal.sim.simulator import SimSettings, simulate

    out = tmp_path / "guided.mcap"
    p, url = start_cli("capture", "--source", "sim", "--scenario", "multi-position", "--guided",
                       "multi-position", "--poses", "4", "--samples-per-pose", "200",
                       "--speed", "10", "--live", "--live-port", "0", "-o", out)
    c = FoxgloveClient(url, expect=TOPICS)
    stdout, _ = finish(p, timeout=180)
    c.wait_closed(5)
    c.close()
    assert "4 pose(s); all poses recorded" in stdout
    printed = " ".join(stdout.split())  # Rich wraps long lines
    states = [json.loads(m) for m in c.topic(lm.STATE_TOPIC).payloads]
    assert len(states) > 10
    assert all(st["poses_planned"] == 4 for st in states)
    for text in {st["instruction"] for st in states} - {""}:
        assert f"▶ {text}" in printed, text
    assert any(re.match(r"Pose \d/4: turn the sensor", st["instruction"]) for st in states)
    recorded = [st["poses_recorded"] for st in states]
    assert recorded == sorted(recorded) and len(set(recorded)) >= 3, recorded
    for st in states:  # the count never lags the instruction that announces it
        m = re.match(r"Pose (\d) recorded", st["instruction"])
        assert m is None or st["poses_recorded"] >= int(m[1]), st
    assert recorded[-1] == 4 and states[-1]["instruction"] == "All poses recorded."
    # the session: the poses, and every sample exactly as the simulator streams it
    s = read_session(out)
    assert [p.label for p in s.poses] == ["pose 1", "pose 2", "pose 3", "pose 4"]
    assert all(p.stop_counter - p.start_counter + 1 >= 200 for p in s.poses)
    cfg = s.config
    from imucal.device.capture import sim_guided_poses

    # the simulator follows the guide: its 4 poses, each held 200 samples + 3 s
    sim = simulate(SimSettings(scenario="multi-position", rate_hz=cfg.rate_hz,
                               accel_range_g=cfg.accel_range_g,
                               gyro_range_dps=cfg.gyro_range_dps, dlpf_cfg=cfg.dlpf_cfg,
                               **sim_guided_poses("multi-position", "multi-position", 4, 200,
                                                  cfg.rate_hz)))
    blocks, n = [], 0
    for b in sim.blocks():
        blocks.append(b)
        n += len(b.counter)
        if n >= s.samples:
            break
    for name in ("raw", "counter", "device_time_us", "log_time_ns"):
        want = np.concatenate([getattr(b, name) for b in blocks])[:s.samples]
        assert np.array_equal(getattr(s, name), want), name
    got = np.frombuffer(b"".join(c.topic(lm.RAW_TOPIC).payloads), ss.SAMPLE_PAYLOAD)
    assert len(got) > 0.9 * s.samples
    pos = np.searchsorted(s.counter, got["counter"])
    assert np.array_equal(got["raw"], s.raw[pos])


def test_guided_capture_writes_the_same_bytes_with_and_without_the_view(tmp_path,
                                                                      monkeypatch):
    """The same guided capture (a scripted source; the capture's clock held still so that
    pose times and flushes cannot differ) recorded with a live view that a client watches, and
    without one: the two files are identical, although the view skipped most chunks (the
    source hands over thousands of samples at once)."""
    import types

    from test_capture import PoseSource

    from imucal.device import capture as cap
    from imucal.live.server import LiveView
    from imucal.live.settings import LiveSettings

    monkeypatch.setattr(cap, "time", types.SimpleNamespace(
        monotonic=lambda: 0.0, time_ns=lambda: 1_767_225_600_000_000_000, sleep=time.sleep))

    def record(path, view):
        src = PoseSource()
        ups = iter([(0, 0, 1), (1, 0, 0), (0, 1, 0), (-1, 1, 0)])

        def say(msg):
            if view is not None:
                view.say(msg)
            if msg.startswith("Pose") and "turn the sensor" in msg:
                src.place(next(ups))

        return cap.guided(src, path, "multi-position", 3, 300, say,
                          observer=None if view is None else view.offer)

    view = LiveView(PoseSource().config, LiveSettings(port=0), poses_planned=3)
    client = FoxgloveClient(view.url, expect=TOPICS)
    deadline = time.monotonic() + 10
    while not view.watched() and time.monotonic() < deadline:
        time.sleep(0.02)
    with_view = record(tmp_path / "live.mcap", view)
    rep = view.close()
    client.wait_closed(5)
    client.close()
    without = record(tmp_path / "plain.mcap", None)
    assert with_view.poses == without.poses == 3
    assert rep.published > 0 and rep.published + rep.view_dropped == with_view.samples
    assert (tmp_path / "live.mcap").read_bytes() == (tmp_path / "plain.mcap").read_bytes()
    last = json.loads(client.topic(lm.STATE_TOPIC).payloads[-1])
    assert last["poses_recorded"] == 3 and last["instruction"] == "All poses recorded."


# ---------------------------------------------------------------- replay --live always ends
@pytest.fixture(scope="module")
def short_1khz(tmp_path_factory):
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path_factory.mktemp("live") / "short.mcap"
    simulate(SimSettings(scenario="flight", rate_hz=1000, duration_s=3.0, seed=4)).write(path)
    return path


@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
@pytest.mark.parametrize("viewer", ["reading", "stalled"])
def test_replay_exits_in_bounded_time_whatever_the_viewer_does(short_1khz, viewer):
    """`replay --live` of a 3 s session at 2× real time ends (exit status 0) within a bound of
    its 1.5 s of streaming while a viewer stays connected: one that reads everything, and one
    that subscribed and then stopped reading with a tiny receive buffer (so the server's
    sends to it block after a few messages)."""
    p, url = start_cli("replay", short_1khz, "--live", "--live-port", "0", "--speed", "2")
    t0 = time.monotonic()
    c = FoxgloveClient(url, expect=TOPICS, read=viewer == "reading",
                       recv_buffer_bytes=None if viewer == "reading" else 4096)
    try:
        out, _ = finish(p, timeout=60)
        wall = time.monotonic() - t0
        c.wait_closed(5)
    finally:
        c.close()
    # 0.5 s grace after subscribing, 1.5 s of samples, the close (≤ 3 s join, 0.2 s for the
    # last status, ≤ 3 s stop) and the interpreter's exit
    print(f"replay exited {wall:.2f} s after the viewer subscribed ({viewer})")
    assert wall < 12, f"replay took {wall:.1f} s to exit"
    assert "replayed" in out
    if viewer == "reading":
        from imucal.session.reader import read_session

        got = np.frombuffer(b"".join(c.topic(lm.RAW_TOPIC).payloads), ss.SAMPLE_PAYLOAD)
        assert np.array_equal(got["counter"], read_session(short_1khz).counter)


@pytest.mark.alone  # measures real time (conftest: alone under -n 2)
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_replay_waiting_for_a_viewer_stops_at_once_on_a_signal(short_1khz, sig):
    """Nobody subscribes (a viewer connected with no panel open never does): the replay says
    what it waits for, and Ctrl-C (status 130) or SIGTERM (taken as Ctrl-C, status 143:
    docs/conventions.md §3) end it within a bound; the session is untouched."""
    import signal

    before = short_1khz.read_bytes()
    p, _ = start_cli("replay", short_1khz, "--live", "--live-port", "0")
    time.sleep(1.0)
    t0 = time.monotonic()
    p.send_signal(getattr(signal, sig))
    out, err = finish(p, timeout=30, status=143 if sig == "SIGTERM" else 130)
    wall = time.monotonic() - t0
    assert wall < 6, f"{sig}: {wall:.1f} s to exit"
    assert "waiting for a viewer to subscribe" in " ".join(out.split())
    assert err.endswith(f"imucal: interrupted; {short_1khz} is unchanged (a replay writes "
                        "nothing)\n"), err
    assert short_1khz.read_bytes() == before


def test_replay_schedule_never_goes_back_nor_stalls_on_a_clock_jump():
    """The schedule of a device clock that steps back and jumps an hour ahead: monotonic, the
    step back plays at once, the jump as MAX_GAP_S."""
    from imucal.live.replay import MAX_GAP_S, schedule_s

    dev = np.array([0, 1000, 2000, 1500, 2500, 3_600_000_000, 3_600_001_000], np.uint64)
    t = schedule_s(dev)
    assert np.all(np.diff(t) >= 0)
    assert np.allclose(t, [0, 0.001, 0.002, 0.002, 0.003, 0.003 + MAX_GAP_S,
                           0.004 + MAX_GAP_S])
