"""fuse --method quaternion / smoother on recordings that do not start still (session 4
findings T8, T5): the bias and gravity of the recording's first rest start both methods
(imucal/analysis/fuse.py `_rest_bias`), and without any rest the result says so. Scored
against the simulator's truth, side by side with VQF run on the same samples."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import imucal
from imucal.analysis.fuse import fuse, inclination_errors_deg, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings

ROOT = Path(__file__).resolve().parents[1]
FLIGHT = ROOT / "sample_logs" / "flight.mcap"  # = simulate flight --seed 4 --duration 30


@pytest.fixture(scope="module")
def flight():
    return imucal.load(FLIGHT)


def _cut(d, a: int, b: int | None = None):
    """Samples a … b of ``d``, t from 0, as a CSV of them (or a session whose first chunk is
    lost) reads."""
    k = slice(a, b)
    return dataclasses.replace(d, t=d.t[k] - d.t[a], accel=d.accel[k], gyro=d.gyro[k],
                               temp=d.temp[k], truth_q=d.truth_q[k],
                               truth_omega=d.truth_omega[k], gaps=np.zeros((0, 2), np.int64))


def _score(d, method: str):
    r = fuse(d, fuse_settings(method))
    return r, inclination_rmse_deg(r.q, d.truth_q)


def test_flight_without_its_still_start(flight):
    """The shipped flight less its first 2048 samples (10.2 s: the still start and the first
    manoeuvre): was 68.4° (quaternion) and 42.1° (smoother), their bias ≈ 0 against the
    true −5.2, 18.8, 17.2 deg/s; VQF then took a slow turn for the pre-flight bias, 3.9° /
    2.2°, and since the strict rest (e1d796c) finds none: 45.6° / 16.9°, warned."""
    late = _cut(flight, 2048)
    true_bias = np.degrees(flight.truth_params["gyro_bias"])
    # now 3.18° (quaternion) and 2.40° (smoother) (with the true bias removed instead of the
    # steadiest stretch's the smoother is 2.33°: the rest of its gap is not the start)
    for method, peer, ratio in (("quaternion", "vqf", 1.0), ("smoother", "vqf-offline", 1.15)):
        r, rmse = _score(late, method)
        _, peer_rmse = _score(late, peer)
        assert rmse < 3.5 if method == "quaternion" else rmse < 2.6, (method, rmse, peer_rmse)
        assert rmse < ratio * peer_rmse, (method, rmse, peer_rmse)
        err = np.degrees(r.bias[-1]) - true_bias
        # x, y seen by the tilt; z from a hover that keeps turning slowly (≈ 1 deg/s)
        assert np.all(np.abs(err[:2]) < 0.5), (method, err)
        assert abs(err[2]) < 2.0, (method, err)
        # its "rest" (t = 17.2 … 18.7 s of the flight) is a slow turn whose yaw rate ramps by
        # 9 deg/s: not taken for a rest, but said, and the bias σ holds that spread (session 4,
        # T8: z 0.86 deg/s off with σ 0.47 deg/s, 2.3–3.5σ; now within 1σ on z)
        assert any("no rest holding one rate: the gyro bias of the steadiest stretch" in n
                   and "the bias σ includes that spread" in n for n in r.notes), r.notes
        sigma = np.degrees(r.bias_sigma[-1])
        assert sigma[2] > 2.0 and abs(err[2]) < sigma[2], (method, err, sigma)
        assert not r.warnings, r.warnings


def test_a_ramping_rate_is_not_a_rest():
    """rest_mask compares each sample with its centred window's mean, which a rate ramping
    linearly passes; first_rest(strict=True) checks a stretch against its own mean."""
    from imucal.algo.attitude.offline_bias import first_rest

    fs, n = 200.0, 1200
    t = np.arange(n) / fs
    rng = np.random.default_rng(0)
    gyro = rng.normal(0, np.radians(0.05), (n, 3))
    accel = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 0.04, (n, 3))
    still = gyro.copy()
    gyro[:, 2] += np.radians(1.0 + 6.0 * (t - 3.0))  # a yaw rate ramping 6 deg/s per second
    assert first_rest(gyro, accel, t, fs) is not None  # the plain test takes it for a rest
    assert first_rest(gyro, accel, t, fs, strict=True) is None
    assert first_rest(still, accel, t, fs, strict=True) == (0, n)  # a rest stays one
    gyro[600:, 2] = still[600:, 2] + np.radians(18.0)  # a bias held from t = 3 s: found there
    a, b = first_rest(gyro, accel, t, fs, strict=True)
    assert 600 <= a < 900 and b == n, (a, b)  # rest_mask starts it a window after the step


def test_smoother_on_the_shipped_flight(flight):
    """T5/T2: the smoother was 6.0° off over the still, level start (the accelerometer alone
    2.2°) and 3.90° overall against offline VQF's 2.29°: its backward pass, starting in the
    turning hover at the end from a zero bias, judged the still start a coordinated turn."""
    r, rmse = _score(flight, "smoother")
    _, peer = _score(flight, "vqf-offline")
    assert rmse <= peer, (rmse, peer)
    still = flight.t < 5.0
    e = inclination_errors_deg(r.q[still], flight.truth_q[still])
    acc = inclination_errors_deg(fuse(flight, fuse_settings("accel")).q[still],
                                 flight.truth_q[still])
    # the accelerometer's own tilt there is off by its uncalibrated bias, which no filter
    # can see (2.24°): the smoother is now next to it (2.38°; offline VQF 2.37°), was 6.0°
    assert math.sqrt(np.mean(e ** 2)) < 1.1 * math.sqrt(np.mean(acc ** 2)), (e.max(), acc.max())


def test_no_rest_is_said(flight):
    """8 s of manoeuvres, no rest: no method learns a 20 deg/s bias from that. The two say
    so, and their σ covers the truth instead of claiming 0.5 deg/s."""
    k = (flight.t >= 8.0) & (flight.t < 16.0)
    moving = _cut(flight, int(np.argmax(k)), int(np.argmax(k)) + int(k.sum()))
    true_bias = np.degrees(flight.truth_params["gyro_bias"])
    for method in ("quaternion", "smoother"):
        r, _ = _score(moving, method)
        assert any("no rest in the recording" in w for w in r.warnings), r.warnings
        sigma = np.degrees(r.bias_sigma[-1])
        assert np.all(sigma > 11.0), sigma
        assert np.all(np.abs(np.degrees(r.bias[-1]) - true_bias) < 3 * sigma)


def test_start_in_motion_against_truth(flight):
    """The quaternion filter's start on a recording that starts in motion: the accelerometer
    averaged over the first τ in the gyro's frame (tilt.start_in_motion) is within 2° of the
    true vertical at the first sample, where the mean over the sensor's own frame
    (quaternion_filter.start_accel) is 11° off."""
    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.quaternion_filter import start_accel
    from imucal.algo.attitude.tilt import start_in_motion

    late = _cut(flight, 2048)
    up_true = quat.rotate(quat.conjugate(late.truth_q[0]), np.array([0.0, 0.0, 1.0]))

    def off_deg(v: np.ndarray) -> float:
        return math.degrees(math.acos(float(np.clip(v @ up_true / np.linalg.norm(v), -1, 1))))

    b = np.asarray(flight.truth_params["gyro_bias"])
    assert off_deg(start_accel(late.accel, late.t)) > 8.0
    assert off_deg(start_in_motion(late.gyro - b, late.accel, late.t, 3.0)) < 2.0


PREFLIGHT_METHODS = ("gyro", "complementary", "compensation", "vqf", "vqf-offline")


def test_no_preflight_bias_is_warned_naming_the_fixes(flight):
    """tester2-5 R1: the shipped (uncalibrated, ≈ 19 deg/s of bias) flight less its first 2048
    samples starts in flight, so the methods that take a pre-flight bias find no rest and
    remove none: gyro 77°, online VQF 45.6°, offline VQF 16.9° of inclination RMSE, which
    gyro gave with only a note. Each now warns once, naming --calibration and the methods that
    estimate the bias in flight; those two (and every method on a still start, and after
    --calibration) do not."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    late = _cut(flight, 2048)
    for method in PREFLIGHT_METHODS:
        r, rmse = _score(late, method)
        said = [w for w in r.warnings if "no pre-flight gyro bias was removed" in w]
        assert len(said) == 1, (method, r.warnings)
        assert said[0].startswith(f"{method}: the recording does not start still")
        assert "--calibration cal.json" in said[0] and "imucal calibrate" in said[0]
        assert "--method quaternion or smoother" in said[0]
        assert "\n" not in said[0]
        if method != "complementary":  # what it costs (complementary 5.7°: its gain)
            assert rmse > 10.0, (method, rmse)
        whole = fuse(flight, fuse_settings(method))
        assert not any("pre-flight" in w for w in whole.warnings), (method, whole.warnings)
        calibrated = dataclasses.replace(late, notes=[*late.notes, CALIBRATION_APPLIED])
        rc = fuse(calibrated, fuse_settings(method))
        assert not any("no pre-flight gyro bias" in w for w in rc.warnings), rc.warnings
    for method in ("quaternion", "smoother"):
        r, rmse = _score(late, method)
        assert not any("pre-flight" in w for w in r.warnings), (method, r.warnings)
        assert rmse < 3.5, (method, rmse)


def test_no_preflight_bias_warning_on_stderr_and_in_json(flight, tmp_path):
    from conftest import run_here

    from imucal.io.imu_csv import write_imu_csv

    late = _cut(flight, 2048)
    p = tmp_path / "late.csv"
    write_imu_csv(p, late)
    r = run_here("fuse", str(p), "--method", "gyro", "--json")
    out = json.loads(r.stdout)
    said = [w for w in out["warnings"] if "no pre-flight gyro bias was removed" in w]
    assert len(said) == 1, out["warnings"]
    assert said[0] in r.stderr, r.stderr
    r = run_here("fuse", str(p), "--method", "smoother", "--json")
    assert not any("pre-flight" in w for w in json.loads(r.stdout)["warnings"])


def test_still_start_reads_only_its_rows(flight):
    """still_start of the first still_start_reads(N) rows is still_start of all N (the
    smoother's backward pass makes only those rows of its reversed gyro): on the shipped
    flight (still start: the first second's mean and σ), the flight reversed (ends in
    motion) and the flight without its still start, each repeated four times (longer than the
    first rest's 60 s search, so that the rows read are fewer than all)."""
    from imucal.algo.attitude.offline_bias import (
        alignment_sigma,
        still_start,
        still_start_reads,
        still_window_rows,
    )

    fs = flight.rate_hz
    cut = _cut(flight, 2048)
    cases = [(np.concatenate([g] * 4), np.concatenate([a] * 4))  # longer than the search
             for g, a in ((flight.gyro, flight.accel), (flight.gyro[::-1], flight.accel[::-1]),
                          (cut.gyro, cut.accel))]
    found = []
    for g, a in cases:
        whole = still_start(g, a, fs)
        m = still_start_reads(len(g), fs)
        assert m < len(g)
        part = still_start(g[:m], a[:m], fs)
        assert (whole is None) == (part is None)
        if whole is not None and part is not None:
            assert (whole.rows, whole.window_rows) == (part.rows, part.window_rows)
            assert np.array_equal(whole.bias_rad_s, part.bias_rad_s)
            assert np.array_equal(whole.sigma_rad_s, part.sigma_rad_s)
        found.append(whole)
    start = found[0]
    assert start is not None and found[1] is None and found[2] is None
    n = still_window_rows(fs)
    assert start.rows == start.window_rows == n == round(fs)
    assert np.array_equal(start.bias_rad_s, flight.gyro[:n].mean(axis=0))
    assert np.array_equal(start.sigma_rad_s, alignment_sigma(flight.gyro[:n], fs))
