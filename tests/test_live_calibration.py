"""`capture --live --calibration` and `replay --live --calibration` (docs/live-view.md, "A
calibration in the live view"): the live view's SI samples and attitude are the calibrated
ones — through the command path, a replay's attitude is `imucal fuse --method quaternion
--calibration` on the same recording, sample for sample (to test_live.py's 1e-9) — the
recording stays the raw counts, and a calibration fuse refuses is refused the same way
before anything is recorded or served."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from conftest import assert_one_line_error, run_cli, run_here  # noqa: E402
from test_live import TOPICS, finish, start_cli, transform_q  # noqa: E402

from imucal.live import messages as lm  # noqa: E402
from imucal.live.client import FoxgloveClient  # noqa: E402


def truth_calibration(session, out, matrix_sigma: bool = True, temperature: bool = True,
                      valid_range_c: tuple[float, float] | None = None):
    """A calibration file that undoes a simulated session's errors (the simulator's own
    ``{bias, matrix}``; its drawn linear temperature coefficients as the temperature model over
    ``valid_range_c``, default the session's temperatures ± 1 °C), the gyro bias left 0.3 deg/s
    off (a realistic residual, as sim.truth.calibrated_with_truth). ``matrix_sigma``: the gyro
    matrix 1σ 0 (the true matrix), which the tilt anchors take."""
    from imucal.io.calibration_file import write_calibration
    from imucal.io.load import load_imu

    d = load_imu(session)
    tp = d.truth_params
    gyro_bias = np.array(tp["gyro_bias"]) + np.radians(0.3)
    obj: dict = {"format": "imucal-calibration/2", "gravity": 9.81,
                 "accel": {"bias": tp["accel_bias"],
                           "matrix": tp["accel_calibration"]["matrix"]},
                 "gyro": {"bias": gyro_bias.tolist(),
                          "matrix": tp["gyro_calibration"]["matrix"]}}
    if matrix_sigma:
        obj["gyro"]["matrix_sigma"] = np.zeros((3, 3)).tolist()
    if temperature:
        lo, hi = valid_range_c or (float(d.temp.min()) - 1.0, float(d.temp.max()) + 1.0)
        ref = float(tp["temp_ref_c"])
        obj["reference_temperature_c"] = ref
        obj["temperature_model"] = {
            "center_c": ref, "valid_range_c": [lo, hi],
            "accel": {"coefficients": [[0.0, c] for c in tp["accel_tempco"]]},
            "gyro": {"coefficients": [[0.0, c] for c in tp["gyro_tempco"]]}}
    write_calibration(out, obj)
    return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A 20 s simulated flight at 200 Hz that starts still (the live filter's contract with
    fuse: docs/live-view.md), its calibration file from its truth."""
    from imucal.sim.simulator import SimSettings, simulate

    d = tmp_path_factory.mktemp("livecal")
    path = d / "flight.mcap"
    simulate(SimSettings(scenario="flight", rate_hz=200, duration_s=20.0, seed=2)).write(path)
    return path, truth_calibration(path, d / "cal.json")


@pytest.mark.alone  # replays in real time (conftest: alone under -n 2)
def test_replay_live_calibration_shows_what_fuse_calibration_gives(flight, tmp_path):
    """`replay --live --calibration cal.json` through the client the live tests use: every
    attitude on /tf equals `imucal fuse --method quaternion --calibration cal.json -o` on the
    same recording at that sample (to 1e-9, test_live.py's tolerance; the CSV's 9 digits
    within it), the SI samples are fuse's calibrated samples, /imu/raw the counts. Without the
    calibration the same attitude is measurably off fuse's calibrated one (the calibration is
    what the view shows)."""
    from imucal.algo import quaternion as quat
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import QuaternionFuse
    from imucal.io.attitude_csv import read_attitude_csv
    from imucal.io.calibration_file import apply_calibration, read_calibration
    from imucal.io.load import load_imu
    from imucal.session import schema as ss
    from imucal.session.reader import read_session

    path, cal = flight
    s = read_session(path)
    p, url = start_cli("replay", path, "--live", "--live-port", "0", "--speed", "4",
                       "--calibration", cal)
    c = FoxgloveClient(url, expect=TOPICS + (lm.TRUTH_TF_TOPIC,))
    out, err = finish(p)
    c.wait_closed(5)
    c.close()
    assert "replayed" in out and "warning" not in err.lower(), err
    att = tmp_path / "att.csv"
    run_cli("fuse", path, "--method", "quaternion", "--calibration", cal, "-o", att)
    _, q_fuse = read_attitude_csv(att)
    # each /tf message at its sample: the replay's times are the recording's own
    dev = s.device_time_us.astype(np.int64)
    time_ns = int(s.log_time_ns[0]) + (dev - dev[0]) * 1000
    tf = c.topic(lm.TF_TOPIC)
    idx = np.searchsorted(time_ns, tf.log_time_ns)
    assert np.array_equal(time_ns[idx], tf.log_time_ns)
    q_live = np.array([transform_q(m) for m in tf.payloads])
    assert len(q_live) > 200  # one per block of the view (15 ms at 4× real time) after 1 s
    gap = np.abs(q_live - q_fuse[idx]).max()
    assert gap < 1e-9, gap
    # and fuse's own numbers, not the CSV's 9 digits (the library call the command makes)
    data = load_imu(path)
    calibrated = apply_calibration(data, read_calibration(cal))
    exact = np.abs(q_live - fuse(calibrated, QuaternionFuse()).q[idx]).max()
    assert exact < 1e-9, exact
    # the calibration is what made it so: fuse's attitude without it is off
    plain = fuse(data, QuaternionFuse()).q
    off = np.degrees(quat.inclination_error(plain[idx], q_fuse[idx]))
    assert off.max() > 0.3, off.max()
    # the SI samples: fuse's calibrated samples (the same correction, chunk by chunk)
    si = np.frombuffer(b"".join(c.topic(lm.SI_TOPIC).payloads), lm.SI_PAYLOAD)
    assert np.array_equal(si["counter"], s.counter)
    assert np.abs(si["accel"] - calibrated.accel).max() < 1e-12
    assert np.abs(si["gyro"] - calibrated.gyro).max() < 1e-12
    assert np.abs(si["accel"] - data.accel).max() > 0.05  # not the nominal sensitivity
    raw = np.frombuffer(b"".join(c.topic(lm.RAW_TOPIC).payloads), ss.SAMPLE_PAYLOAD)
    assert np.array_equal(raw["raw"], s.raw)  # the counts, uncorrected
    status = json.loads(c.topic(lm.STATUS_TOPIC).payloads[-1])
    assert status["calibration"] == str(cal)
    meta = {ch["topic"]: ch.get("metadata", {}) for ch in c.channels.values()}
    assert meta[lm.SI_TOPIC]["calibration"] == str(cal)
    print(f"replay --live --calibration vs fuse --calibration: {len(q_live)} attitudes, max "
          f"|Δq| {gap:.2e} against its CSV, {exact:.2e} against its numbers; uncalibrated "
          f"fuse off by up to {off.max():.2f}°")


@pytest.mark.alone  # records in real time (conftest: alone under -n 2)
def test_capture_live_calibration_shows_calibrated_samples_and_records_the_counts(
        flight, tmp_path):
    """`capture --source sim --live --calibration`: the view's SI samples are the recording's
    counts at the nominal sensitivity, corrected by the calibration as fuse corrects them;
    the file holds the counts exactly as a capture without --live and --calibration does."""
    from imucal.io.calibration_file import calibrated_samples, read_calibration
    from imucal.io.imu_data import sample_values
    from imucal.session.reader import read_session

    _, cal = flight
    live, plain = tmp_path / "live.mcap", tmp_path / "plain.mcap"
    p, url = start_cli("capture", "--source", "sim", "--rate", "200", "--duration", "3",
                       "--live", "--live-port", "0", "--calibration", cal, "-o", live)
    c = FoxgloveClient(url, expect=TOPICS)
    finish(p)
    c.wait_closed(5)
    c.close()
    run_cli("capture", "--source", "sim", "--rate", "200", "--duration", "3", "-o", plain)
    a, b = read_session(live), read_session(plain)
    assert a.samples == b.samples >= 600
    assert np.array_equal(a.raw, b.raw) and np.array_equal(a.counter, b.counter)
    si = np.frombuffer(b"".join(c.topic(lm.SI_TOPIC).payloads), lm.SI_PAYLOAD)
    assert len(si) > 300
    pos = np.searchsorted(a.counter, si["counter"])
    accel, gyro, temp = sample_values(a.raw[pos], a.config)
    want_a, want_g = calibrated_samples(read_calibration(cal), accel, gyro, temp)
    assert np.abs(si["accel"] - want_a).max() < 1e-12
    assert np.abs(si["gyro"] - want_g).max() < 1e-12
    assert np.abs(si["gyro"] - gyro).max() > np.radians(0.2)  # the bias taken off
    status = json.loads(c.topic(lm.STATUS_TOPIC).payloads[-1])
    assert status["calibration"] == str(cal) and status["final"]
    meta = {ch["topic"]: ch.get("metadata", {}) for ch in c.channels.values()}
    assert meta[lm.SI_TOPIC]["calibration"] == str(cal)
    assert "calibration" not in meta[lm.RAW_TOPIC]  # the counts, whatever the calibration


def _bad_calibrations(tmp_path, good) -> dict[str, object]:
    bad = {"missing": tmp_path / "nope.json"}
    bad["not JSON"] = tmp_path / "garbled.json"
    bad["not JSON"].write_text("{\"format\": ")  # type: ignore[union-attr]
    bad["not a calibration"] = tmp_path / "other.json"
    bad["not a calibration"].write_text(json.dumps({"format": "x"}))  # type: ignore[union-attr]
    implausible = json.loads(good.read_text())
    implausible["gyro"]["bias"] = [1.0, 0.0, 0.0]  # rad/s: beyond any MPU-6050
    bad["implausible"] = tmp_path / "implausible.json"
    bad["implausible"].write_text(json.dumps(implausible))  # type: ignore[union-attr]
    bad["a directory"] = tmp_path
    return bad


def test_a_calibration_fuse_refuses_is_refused_alike_before_anything_starts(flight, tmp_path):
    """Missing, malformed, not a calibration, implausible, a directory: `capture --live
    --calibration` and `replay --live --calibration` stop with fuse's own one-line refusal
    (the same line), before the device is opened or the view served — no recording is left
    and no URL printed."""
    path, good = flight
    for what, bad in _bad_calibrations(tmp_path, good).items():
        ref = run_here("fuse", path, "--method", "quaternion", "--calibration", bad,
                       check=False)
        assert_one_line_error(ref, str(bad))
        out = tmp_path / "never.mcap"
        for args in (("capture", "--source", "sim", "--duration", "1", "--live",
                      "--live-port", "0", "--calibration", bad, "-o", out),
                     ("replay", path, "--live", "--live-port", "0", "--no-wait",
                      "--calibration", bad)):
            proc = run_here(*args, check=False)
            assert_one_line_error(proc, str(bad))
            assert proc.stderr.strip() == ref.stderr.strip(), (what, args[0])
            assert "ws://" not in proc.stdout, (what, args[0])
            assert not out.exists()


def test_calibration_without_live_is_refused_with_the_reason(flight, tmp_path):
    """`capture --calibration` without --live: the calibration changes only the live view,
    so it is refused (a user expecting a calibrated recording learns it is not), naming the
    fix; nothing is recorded."""
    _, cal = flight
    out = tmp_path / "x.mcap"
    proc = run_here("capture", "--source", "sim", "--duration", "1", "--calibration", cal,
                    "-o", out, check=False)
    assert_one_line_error(proc, "--calibration", "--live", "raw counts")
    assert not out.exists()


def test_a_replay_outside_the_temperature_model_is_told_and_filtered_as_fuse_does(flight,
                                                                                 tmp_path):
    """A recording whose temperatures leave the model's valid range: the replay's calibration
    warns what `fuse --calibration` warns (the same line) and tells the filter what fuse's
    notes tell it (the model not applied to every sample: the datasheet's temperature
    bound), so that the two still agree."""
    from imucal.filter_settings import CalibrationApplied
    from imucal.io.calibration_file import apply_calibration, read_calibration
    from imucal.io.load import load_imu
    from imucal.live.calibration import live_calibration

    path, _ = flight
    data = load_imu(path)
    top = float(data.temp.max())  # a model made warmer than this flight ever got
    narrow = truth_calibration(path, tmp_path / "narrow.json", valid_range_c=(top + 1.0,
                                                                               top + 5.0))
    within = truth_calibration(path, tmp_path / "within.json")
    for cal_path, in_range in ((narrow, False), (within, True)):
        fused = apply_calibration(data, read_calibration(cal_path))
        live = live_calibration(cal_path, data.temp, data.name, data.rate_hz, recorded=True)
        assert live.applied.temperature_model is in_range
        want = CalibrationApplied.of(fused)
        assert (live.applied.calibrated, live.applied.temperature_model) == \
            (want.calibrated, want.temperature_model) == (True, in_range)
        assert np.array_equal(live.applied.gyro_matrix_sigma, want.gyro_matrix_sigma)
        notes = [n for n in fused.notes if "outside the temperature model" in n]
        assert list(live.warnings) == notes and len(notes) == (0 if in_range else 1)
    # a capture's temperatures are still to come: the model counts as applied
    assert live_calibration(narrow).applied.temperature_model


def test_another_boards_calibration_is_warned_of_as_fuse_warns(flight, tmp_path):
    """A calibration that leaves the still start's gyro 10 deg/s off (another board's, or an
    old one): `replay --live --calibration` warns as `fuse --calibration` does (a warning, not a
    refusal, as in fuse: docs/live-view.md); the right board's file is not warned of."""
    path, good = flight
    other = json.loads(good.read_text())
    other["gyro"]["bias"][2] += float(np.radians(10.0))
    wrong = tmp_path / "other_board.json"
    wrong.write_text(json.dumps(other))
    fused = run_cli("fuse", path, "--method", "quaternion", "--calibration", wrong)
    assert "another board's" in fused.stderr
    for cal, warned in ((wrong, True), (good, False)):
        proc = run_cli("replay", path, "--live", "--live-port", "0", "--no-wait", "--speed",
                       "50", "--calibration", cal)
        assert ("another board's" in proc.stderr) is warned, proc.stderr
        if warned:
            line = next(ln for ln in proc.stderr.splitlines() if "another board's" in ln)
            assert "after --calibration the gyro bias of the still start is still 10." in line
