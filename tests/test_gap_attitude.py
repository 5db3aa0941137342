"""A gap in the samples (a dropout, a paused log): the rotation across it is not measured.
The complementary filter integrates a sample's rate over at most ``step_cap`` of it (it used to
extrapolate one sample's rate over the whole gap: ±70° for a second after an hour's gap on a
still sensor), and fuse warns of any gap longer than that (tester's F13)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.algo.attitude.complementary import (
    complementary,
    complementary_angles,
    complementary_angles_reference,
    step_cap,
)
from imucal.algo.attitude.gaps import (
    bias_random_walk_rad_s,
    carried_sigma,
    hold_heading,
    turning,
    yaw_rad,
)
from imucal.algo.attitude.quaternion_filter import QuaternionFilterSettings
from imucal.analysis.fuse import (
    SMOOTH_FILL_PIECES,
    SMOOTH_PIECE_MIN_ROWS,
    _rest_bias,
    fuse,
    gap_pieces,
    gap_warning,
    inclination_errors_deg,
    merge_short_pieces,
    smoother_holes,
)
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.imu_data import ImuData
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth


@pytest.fixture(scope="module")
def still(tmp_path_factory) -> ImuData:
    path = tmp_path_factory.mktemp("gaps") / "still.mcap"
    simulate(SimSettings(scenario="static", seed=3, duration_s=40.0)).write(path)
    return calibrated_with_truth(path)[0]


def with_gap(data: ImuData, seconds: float) -> tuple[ImuData, int]:
    t = data.t.copy()
    m = len(t) // 2
    t[m:] += seconds
    truth = data.truth_q
    return dataclasses.replace(data, t=t, truth_q=truth), m


def test_step_cap_keeps_every_ordinary_step():
    assert step_cap(1000.0) == 0.05 and step_cap(200.0) == 0.05
    assert step_cap(10.0) == pytest.approx(0.2)  # a slow log: two periods


@pytest.mark.parametrize("method", ["complementary", "quaternion", "smoother"])
@pytest.mark.parametrize("gap_s", [10.0, 3600.0])
def test_filters_do_not_swing_after_a_gap(still, gap_s, method):
    data, m = with_gap(still, gap_s)
    r = fuse(data, fuse_settings(method))
    assert data.truth_q is not None
    e = inclination_errors_deg(r.q, data.truth_q)
    assert e[m:m + 2 * int(data.rate_hz)].max() < 1.0, e[m:m + 400].max()
    assert any("gap(s) in the samples" in w and f"{gap_s:.3g} s" in w for w in r.warnings)
    # the gyro method extrapolates, and is warned the same way
    g = fuse(data, fuse_settings("gyro"))
    assert any("gyro method extrapolates" in w for w in g.warnings)


def test_capped_filter_equals_its_reference_on_gaps(still):
    data, _ = with_gap(still, 100.0)
    cap = step_cap(data.rate_hz)
    got = complementary_angles(data.gyro, data.accel, data.t, 0.98, cap)
    ref = complementary_angles_reference(data.gyro, data.accel, data.t, 0.98, cap)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    q = complementary(data.gyro, data.accel, data.t, 0.98, max_dt=cap)
    np.testing.assert_array_equal(q, quat.from_euler(*got))


def test_no_gap_no_warning_and_no_change(still):
    assert gap_warning(still) is None
    cap = step_cap(still.rate_hz)
    np.testing.assert_array_equal(
        complementary(still.gyro, still.accel, still.t, 0.95, max_dt=cap),
        complementary(still.gyro, still.accel, still.t, 0.95))


@pytest.mark.parametrize("tail", [1, 2, 5, 70])
def test_smoother_takes_a_short_piece_after_a_gap(still, tail):
    t = still.t.copy()
    t[-tail:] += 100.0
    data = dataclasses.replace(still, t=t)
    r = fuse(data, fuse_settings("smoother"))
    assert r.q.shape == (data.n, 4) and np.all(np.isfinite(r.q))
    assert data.truth_q is not None
    e = inclination_errors_deg(r.q, data.truth_q)
    assert e[:-tail].max() < 1.0
    # a piece under SMOOTH_PIECE_MIN_ROWS joins the one before it (T6-18): one piece
    assert any("pieces" in n for n in r.notes) == (tail >= SMOOTH_PIECE_MIN_ROWS)


# ------------------------------------------------------------- the bias carried across gaps
SAMPLE_FLIGHT = Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap"


def without_rows(data: ImuData, a: int, z: int) -> ImuData:
    """``data`` with rows a … z−1 taken out (a dropout of z − a samples: a hole in t)."""
    return keep_rows(data, np.r_[0:a, z:data.n])


@pytest.fixture(scope="module")
def flight() -> ImuData:
    import imucal

    return imucal.load(SAMPLE_FLIGHT)


def rmse(r, truth) -> float:
    e = inclination_errors_deg(r.q, truth)
    return float(np.sqrt(np.mean(e * e)))


@pytest.mark.parametrize("method", ["quaternion", "vqf", "vqf-offline", "smoother"])
def test_an_uncalibrated_flight_keeps_its_accuracy_across_a_hole(flight, method):
    """Session 6, T6-6: the sample flight (an uncalibrated board, ≈ 15 deg/s of bias) with a
    0.5 s hole at t = 15 s. The smoother smoothed the piece after it from a bias of 0 ± 0.5
    deg/s and never learnt it: 17.5° of inclination RMSE (2.3° without the hole); the
    quaternion filter and VQF took ≈ 6 s to come back from 35°: 10.1°, 10.7°, 5.8° (offline).
    The bias carried, the tilt re-aligned: within 10 % of the recording without the hole."""
    holed = without_rows(flight, 3000, 3100)
    assert flight.truth_q is not None and holed.truth_q is not None
    whole = rmse(fuse(flight, fuse_settings(method)), flight.truth_q)
    r = fuse(holed, fuse_settings(method))
    got = rmse(r, holed.truth_q)
    assert got < 1.1 * whole, (got, whole)
    e = inclination_errors_deg(r.q, holed.truth_q)
    assert e[3000:3000 + 4 * int(holed.rate_hz)].max() < 8.0  # no 35° after the hole
    # the heading is held across the hole (the smoother's restarted at 0)
    _, _, yaw = quat.to_euler(r.q[2999:3001])
    assert abs(math.remainder(float(yaw[1] - yaw[0]), 2 * math.pi)) < math.radians(2.0)
    assert any("pieces between the gaps" in n for n in r.notes)
    assert any("keeps its gyro bias" in w for w in r.warnings)
    assert not any("return to the accelerometer" in w for w in r.warnings)


@pytest.mark.parametrize("seed", [1, 2])
def test_simulated_dropouts_cost_the_smoother_little(tmp_path, seed):
    """The simulator's own dropouts (``--gaps 3``) on an uncalibrated flight: the smoother
    gave 9.8° and 19.3° (seeds 1, 2) where 2.8° and 1.8° without them; its bias after the last
    gap was 0 ± 0.49 deg/s where the board's is ≈ 15 deg/s. Now within 15 % of the gap-free
    flight, the bias within 5σ (and 0.1 deg/s) of the simulator's."""
    import imucal

    runs = {}
    for gaps in (0, 3):
        path = tmp_path / f"f{gaps}.mcap"
        simulate(SimSettings(scenario="flight", seed=seed, duration_s=60.0, gaps=gaps)
                 ).write(path)
        data = imucal.load(path)
        assert data.truth_q is not None and data.truth_params is not None
        runs[gaps] = data, fuse(data, fuse_settings("smoother"))
    (d0, r0), (d3, r3) = runs[0], runs[3]
    assert len(gap_pieces(d3.t, step_cap(d3.rate_hz))) > 1
    assert d3.truth_q is not None and d0.truth_q is not None
    assert rmse(r3, d3.truth_q) < 1.15 * rmse(r0, d0.truth_q)
    assert r3.bias is not None and r3.bias_sigma is not None and d3.truth_params is not None
    err = np.abs(r3.bias[-1] - np.asarray(d3.truth_params["gyro_bias"]))
    assert np.all(err < np.maximum(5 * r3.bias_sigma[-1], 1e-9)), (err, r3.bias_sigma[-1])
    assert np.degrees(err).max() < 0.1


def test_many_dropouts_after_a_still_start_learn_the_bias_and_its_sigma(tmp_path):
    """Findings R6-4, the simulator's own dropouts: ``--gaps 60`` on a 60 s uncalibrated
    flight (seed 3), its first piece shorter than its still start: the first rest's bias is
    removed, and the smoother started from it within the prior's ±0.5 deg/s, which pieces
    too short to learn anything carried to the end (18.48/−8.60/5.99 ± 0.43 deg/s, the board's
    18.25/−8.63/5.94). Now from the rest's own σ: within 0.05 deg/s and 5σ of the truth, the
    σ under 0.1 deg/s."""
    import imucal

    path = tmp_path / "g60.mcap"
    simulate(SimSettings(scenario="flight", seed=3, duration_s=60.0, gaps=60)).write(path)
    data = imucal.load(path)
    assert data.truth_params is not None
    r = fuse(data, fuse_settings("smoother"))
    assert r.bias is not None and r.bias_sigma is not None
    err = np.abs(r.bias[-1] - np.asarray(data.truth_params["gyro_bias"]))
    assert np.degrees(err).max() < 0.05, np.degrees(err)
    assert np.all(err < 5 * r.bias_sigma[-1]), (err, r.bias_sigma[-1])
    assert np.degrees(r.bias_sigma[-1]).max() < 0.1, np.degrees(r.bias_sigma[-1])


def test_carried_sigma_grows_by_the_random_walk():
    walk = bias_random_walk_rad_s(0.1, 100.0)
    assert walk == pytest.approx(math.radians(0.1) / 10.0)
    s = carried_sigma(np.array([3e-4, 0.0, 1e-3]), 400.0, walk)
    np.testing.assert_allclose(s, np.sqrt(np.array([3e-4, 0.0, 1e-3]) ** 2 + walk ** 2 * 400))
    np.testing.assert_array_equal(carried_sigma(np.ones(3), 0.0, walk), np.ones(3))


def test_hold_heading_turns_about_the_vertical_only():
    rng = np.random.default_rng(5)
    q = quat.from_euler(rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(-3, 3, 50))
    held = hold_heading(q.copy(), 2.5)
    assert yaw_rad(held[0]) == pytest.approx(2.5, abs=1e-12)
    np.testing.assert_allclose(quat.inclination_error(held, q), 0.0, atol=1e-7)
    _, _, y0 = quat.to_euler(q)
    _, _, y1 = quat.to_euler(held)
    np.testing.assert_allclose(np.remainder(y1 - y0 - (y1[0] - y0[0]) + 1, 2 * np.pi), 1.0,
                               atol=1e-9)


def test_smoother_after_a_piece_too_short_to_estimate():
    """PX4's sample_log_small has one sample before a 0.16 s gap: that piece's bias σ is
    infinite (nothing learnt), and the piece after it took it as its prior (the drift
    smoother raised LinAlgError on the infinite prior); it now starts from its own prior, and
    finds the quaternion filter's bias, run on the same log, to within 0.2 mrad/s with a
    finite σ."""
    from conftest import SHARED_DATA

    from imucal.io.load import load_imu

    d = load_imu(SHARED_DATA / "flight_logs" / "sample_log_small.ulg")
    assert gap_pieces(d.t, step_cap(d.rate_hz))[0] == slice(0, 1)
    s = fuse(d, fuse_settings("smoother"))
    peer = fuse(d, fuse_settings("quaternion"))
    assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.bias_sigma[-1]))
    assert np.abs(np.asarray(s.bias)[-1] - np.asarray(peer.bias)[-1]).max() < 2e-4


def test_merge_short_pieces_joins_a_short_piece_to_its_neighbour():
    s = slice
    assert merge_short_pieces([s(0, 1), s(1, 50), s(50, 51), s(51, 90), s(90, 92)], 10) == \
        [s(0, 51), s(51, 92)]
    assert merge_short_pieces([s(0, 3), s(3, 6), s(6, 9)], 10) == [s(0, 9)]
    assert merge_short_pieces([s(0, 30), s(30, 60)], 10) == [s(0, 30), s(30, 60)]


def test_one_sample_pieces_do_not_break_the_smoother(flight):
    """Session 6, T6-18: a piece of one sample between two gaps (here at the start, in the
    middle and at the end of the sample flight) was smoothed alone: its σ NaN, the next
    piece's prior NaN, an internal error (LinAlgError). Now each joins its neighbour: the
    attitude as accurate as with the holes alone."""
    n = flight.n
    keep = np.ones(n, bool)
    keep[1:41] = False  # the first sample alone, then 0.2 s missing
    keep[4950:5000] = keep[5001:5051] = False  # one sample between two gaps
    keep[n - 51:n - 1] = False  # the last sample alone
    holed = without_rows(flight, 0, 0)
    idx = np.flatnonzero(keep)
    holed = dataclasses.replace(
        holed, t=flight.t[idx], accel=flight.accel[idx], gyro=flight.gyro[idx],
        temp=None if flight.temp is None else flight.temp[idx],
        truth_q=None if flight.truth_q is None else flight.truth_q[idx],
        truth_omega=None if flight.truth_omega is None else flight.truth_omega[idx],
        saturated=None if flight.saturated is None else flight.saturated[idx])
    assert [p.stop - p.start for p in gap_pieces(holed.t, step_cap(holed.rate_hz))][:1] == [1]
    assert holed.truth_q is not None and flight.truth_q is not None
    r = fuse(holed, fuse_settings("smoother"))
    assert r.bias_sigma is not None and np.isfinite(r.bias_sigma).all()
    assert np.isfinite(r.q).all()
    whole = rmse(fuse(flight, fuse_settings("smoother")), flight.truth_q)
    assert rmse(r, holed.truth_q) < 1.15 * whole


def test_the_shipped_px4_log_smooths_against_its_own_attitude():
    """T6-18: PX4's sample_log_small (its first sample followed by a 161 ms gap: a piece of one
    sample) crashed the smoother; docs/flight-logs.md quotes 0.0763° against the log's own
    attitude estimate."""
    import json
    import subprocess
    import sys

    from conftest import SHARED_DATA

    px4 = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    out = subprocess.run([sys.executable, "-m", "imucal", "fuse", str(px4), "--method",
                          "smoother", "--reference", "log", "--json"],
                         capture_output=True, text=True, check=True).stdout
    got = json.loads(out)
    assert got["inclination_rmse_deg"] < 0.1, got["inclination_rmse_deg"]


def test_a_drone_keeps_its_filter_across_dropouts(tmp_path):
    """A multirotor's accelerometer reads its thrust along the body's z in flight: re-aligned
    from it after each dropout the quaternion filter started 27° off and stayed so (seed 1,
    --gaps 4: 4.4° → 15.1°). Its accelerometer does not show the tilt, so its filter carries
    its state over the gaps, as before: within 15 % of the drone without them."""
    import imucal

    rmses = []
    for gaps in (0, 4):
        path = tmp_path / f"d{gaps}.mcap"
        simulate(SimSettings(scenario="drone", seed=1, duration_s=60.0, gaps=gaps)).write(path)
        data = imucal.load(path)
        assert data.truth_q is not None
        r = fuse(data, fuse_settings("quaternion"))
        rmses.append(rmse(r, data.truth_q))
        if gaps:
            assert not any("pieces between the gaps" in n for n in r.notes)
    assert rmses[1] < 1.15 * rmses[0], rmses


def test_fill_holes_interpolates_between_the_neighbours():
    from imucal.algo.attitude.vqf_wrapper import fill_holes, hole_rows

    t = np.array([0.0, 0.01, 0.02, 0.05, 0.06, 0.074, 0.08])  # a 3-period hole, jitter
    x = np.arange(7, dtype=float)[:, None] * np.array([[1.0, 2.0, -1.0]])
    holes = hole_rows(t, 0.01)
    assert holes is not None
    np.testing.assert_array_equal(holes[0], [3])
    np.testing.assert_array_equal(holes[1], [3])
    out, where = fill_holes(x, *holes)
    np.testing.assert_array_equal(where, [0, 1, 2, 5, 6, 7, 8])
    np.testing.assert_array_equal(out[where], x)
    np.testing.assert_allclose(out[3:5, 0], [2 + 1 / 3, 2 + 2 / 3])
    assert hole_rows(np.arange(10) * 0.01, 0.01) is None


BROAD_06 = Path(__file__).resolve().parents[2] / "shared" / "data" / "broad" / \
    "06_undisturbed_fast_rotation_A.mat"


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("method", ["vqf", "vqf-offline"])
def test_vqf_integrates_a_short_hole(method):
    """Session 6, T6-16: BROAD trial 06 (fast rotation, 285.7 Hz) with 10 samples (35 ms)
    missing at t = 98 s, below step_cap: VQF steps by one fixed period, so the hole's nine
    further periods of rotation were lost: 0.645° → 1.342° (online), 0.605° → 0.855°
    (offline). The hole filled by its neighbours' interpolation: within 3 % of the trial
    without it."""
    from conftest import broad_trial

    from imucal.analysis.fuse import inclination_rmse_deg

    data, m = broad_trial(str(BROAD_06))
    q_true = np.asarray(m["opt_quat"], float)
    keep = np.r_[0:27999, 28009:data.n]  # the tester's awk 'NR<28000 || NR>=28010'
    holed = keep_rows(data, keep)
    ok = np.all(np.isfinite(q_true), axis=1)
    whole = inclination_rmse_deg(fuse(data, fuse_settings(method)).q[ok], q_true[ok])
    got = inclination_rmse_deg(fuse(holed, fuse_settings(method)).q[ok[keep]],
                               q_true[keep][ok[keep]])
    assert got < 1.03 * whole, (got, whole)


@pytest.mark.parametrize("seed", [3, 4])
def test_a_gap_that_ends_in_a_coordinated_turn_is_not_realigned(tmp_path, seed):
    """Session 6, T6-20: simulated drones with ``--gaps 10``, whose gaps end in coordinated
    turns (|a| 1.06-1.26 g, turning at 20-40 deg/s): the accelerometer reads "level" there,
    and pieces re-aligned from it started the bank angle off: quaternion 17.3° and 13.8°
    (seeds 3, 4; 2.7° and 2.6° without the gaps), smoother 12.5° and 4.4°. Within twice the
    gap-free RMSE now (the smoother: a piece that starts in a turn joins the one before)."""
    import imucal

    data = {}
    for gaps in (0, 10):
        path = tmp_path / f"d{gaps}.mcap"
        simulate(SimSettings(scenario="drone", seed=seed, duration_s=60.0, gaps=gaps)
                 ).write(path)
        data[gaps] = imucal.load(path)
    d0, d10 = data[0], data[10]
    assert d0.truth_q is not None and d10.truth_q is not None
    assert len(gap_pieces(d10.t, step_cap(d10.rate_hz))) > 5
    for method in ("quaternion", "smoother"):
        whole = rmse(fuse(d0, fuse_settings(method)), d0.truth_q)
        got = rmse(fuse(d10, fuse_settings(method)), d10.truth_q)
        assert got < 2.0 * max(whole, 2.5), (method, got, whole)


def broad_holes(trial: str, count: int) -> tuple[ImuData, np.ndarray, np.ndarray, list[int]]:
    """A BROAD trial (its data, truth, the rows the truth holds) and ``count`` rows spread
    evenly over its scored movement, where the tests below cut holes."""
    from conftest import broad_trial

    path = next((BROAD_06.parent).glob(f"{trial}_*.mat"))
    data, m = broad_trial(str(path))
    q_true = np.asarray(m["opt_quat"], float)
    ok = np.all(np.isfinite(q_true), axis=1)
    moving = np.flatnonzero(np.squeeze(m["movement"]).astype(bool))
    return data, q_true, ok, [int(moving[int((j + 0.5) / count * len(moving))])
                              for j in range(count)]


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("trial", ["06", "09", "21", "26"])
def test_a_hand_held_rotation_is_no_coordinated_turn_anywhere(trial):
    """Session 7, T7-1: BROAD's hand-held rotations pass the quaternion filter's turn
    condition (norm above g, a rate about the accelerometer's direction) in 0.5 s window after
    window, so gaps.turning called 15–54 of 60 holes' pieces coordinated turns (trials 06, 09,
    21, 26) and the smoother stepped over those gaps: a 0.3 s hole in trial 06 at 86.7 s
    0.606° → 5.37°. A turn's rate and bank are steady in the sensor's frame, a hand's swing:
    now none of them is one."""
    data, _, _, rows = broad_holes(trial, 60)
    b_rest, g_rest, b_first = _rest_bias(data, [], np.zeros(3))  # as fuse's smoother
    g = data.gyro - (b_rest if b_rest is not None else b_first)
    s = QuaternionFilterSettings()
    after = int(round(0.3 * data.rate_hz))
    called = [k for k in rows if turning(g[k + after:], data.accel[k + after:],
                                         data.t[k + after:], 3.0, g_rest,
                                         s.disturbance_mps2, math.radians(s.turn_rate_dps))]
    assert not called, [round(float(data.t[k]), 1) for k in called]


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("trial", ["06", "09", "21"])
def test_a_hole_in_a_hand_held_rotation_costs_the_smoother_little(trial):
    """Session 7, T7-1: BROAD trials 06, 09 and 21 with one hole of 0.3 s or 1 s at each of
    8 places in their movement. The smoother stepped over those whose next piece it took for
    a coordinated turn: up to 4.5°, 5.6°, 6.9° (0.61°, 0.65°, 0.78° without the hole); now
    each piece after a hole is re-aligned, and every hole costs under 20 % (offline VQF on the
    same samples: up to 16 %)."""
    from imucal.analysis.fuse import inclination_rmse_deg

    data, q_true, ok, rows = broad_holes(trial, 8)
    s = fuse_settings("smoother")
    whole = inclination_rmse_deg(fuse(data, s).q[ok], q_true[ok])
    worst = {}
    for seconds in (0.3, 1.0):
        for k in rows:
            keep = np.r_[0:k, k + int(round(seconds * data.rate_hz)):data.n]
            r = fuse(keep_rows(data, keep), s)
            worst[(seconds, round(float(data.t[k]), 1))] = inclination_rmse_deg(
                r.q[ok[keep]], q_true[keep][ok[keep]])
    assert max(worst.values()) < 1.2 * whole, (whole, worst)


def keep_rows(data: ImuData, keep: np.ndarray) -> ImuData:
    """``data`` with only the rows ``keep`` (a mask or row numbers: a lossy link, a dropout)."""
    def cut(x):
        return None if x is None else x[keep]
    return dataclasses.replace(data, t=data.t[keep], accel=data.accel[keep],
                               gyro=data.gyro[keep], temp=cut(data.temp),
                               truth_q=cut(data.truth_q), truth_omega=cut(data.truth_omega),
                               saturated=cut(data.saturated))


# inclination RMSE (deg) against the truth before fuse ran in pieces (the whole recording,
# the gaps stepped over), measured on the sample flight thinned as in each test
LOSSY_BEFORE_DEG = {"quaternion": 61.13, "vqf": 30.47, "vqf-offline": 29.47, "smoother": 5.06}
EVERY_SECOND_BEFORE_DEG = {"quaternion": 2.52, "vqf-offline": 2.65, "smoother": 7.05}
"""(the smoother: 4.50° after a5c8cbc, 2.26° with the holes filled)"""


@pytest.mark.parametrize("method", ["quaternion", "vqf", "vqf-offline", "smoother"])
def test_a_lossy_link_keeping_3_samples_of_20(flight, method):
    """Tester's g_many: the sample flight with 3 samples of every 20 kept (3-sample pieces,
    no rest left). Merged into one piece stepping over every gap the smoother gave 65°, and
    the quaternion filter and VQF, not re-aligned, 61/46/16°; re-aligned after each gap,
    4.9–5.1°: no worse than 10 % over before, and within 6° of the truth for every method."""
    i = np.arange(flight.n)
    lossy = keep_rows(flight, (i + 1) % 20 < 3)
    assert lossy.truth_q is not None
    got = rmse(fuse(lossy, fuse_settings(method)), lossy.truth_q)
    assert got < min(1.1 * LOSSY_BEFORE_DEG[method], 6.0), got


@pytest.mark.parametrize("method", ["quaternion", "vqf-offline", "smoother"])
def test_a_dropout_every_second_after_a_still_start(flight, method):
    """Tester2 R6-4: 12 samples lost every 200 (1 s): no piece is 1 s long, so none has a
    rest, and the smoother's bias stayed at its prior (0 ± 0.5 deg/s against the board's ≈ 15)
    however the recording starts still: its still start's bias is now removed first."""
    i = np.arange(flight.n)
    holed = keep_rows(flight, i % 200 >= 12)
    assert holed.truth_q is not None
    r = fuse(holed, fuse_settings(method))
    got = rmse(r, holed.truth_q)
    assert got < 1.1 * EVERY_SECOND_BEFORE_DEG[method], got
    if method == "smoother":  # the bias learnt, within 1 deg/s of the gap-free smoother's
        whole = fuse(flight, fuse_settings(method))
        assert np.allclose(np.degrees(r.bias[-1]), np.degrees(whole.bias[-1]), atol=1.0)
        # findings R6-4: the holes (60 ms) are filled and smoothed across, so the bias and
        # its σ are learnt as without them (σ 0.44 deg/s, the prior's, and 4.50° before;
        # 2.27° gap-free, σ 0.023 deg/s)
        assert r.bias_sigma is not None and whole.bias_sigma is not None
        assert np.all(r.bias_sigma[-1] < 2.0 * whole.bias_sigma[-1]), np.degrees(
            r.bias_sigma[-1])
        assert got < 1.1 * rmse(whole, flight.truth_q), got


def test_smoother_holes_are_the_intervals_over_the_step_cap_up_to_the_fill_limit():
    t = np.arange(400) * 0.005
    t[40:] += 0.06   # a 65 ms interval: filled (13 periods)
    t[70:] += 0.3    # a 305 ms one: a gap the smoother splits at
    t[90:] += 0.003  # an 8 ms one (under the step cap): stepped over, as before
    t[300:] += 0.1   # a 105 ms one between stretches of 1.05 and 0.5 s
    rows, periods, where = smoother_holes(t, 200.0)
    assert rows.tolist() == [40, 300] and periods.tolist() == [13, 21]
    assert where[39] == 39 and where[40] == 52 and where[299] == 311 and where[-1] == 431
    assert smoother_holes(np.arange(100) * 0.005, 200.0) is None
    # only beside a stretch shorter than short_s: the first hole has 0.2 s before it; the
    # last, 1.05 s before and 0.5 s after
    assert smoother_holes(t, 200.0, short_s=0.1) is None
    for short_s, filled in ((0.3, [40]), (0.6, [40, 300])):
        h = smoother_holes(t, 200.0, short_s=short_s)
        assert h is not None and h[0].tolist() == filled


def test_a_hole_between_long_stretches_of_a_fast_rotation_is_not_filled():
    """BROAD trial 06 with 25 samples (88 ms) missing at t = 98 s: a fast hand-held rotation
    interpolated over them cost 0.608° → 0.659°; between stretches of more than 2τ each the
    smoother runs each alone instead (0.608°, as before the holes were filled)."""
    from conftest import broad_trial

    data, _ = broad_trial(str(BROAD_06))
    keep = np.r_[0:27999, 28024:data.n]
    holed = keep_rows(data, keep)
    assert smoother_holes(holed.t, holed.rate_hz, SMOOTH_FILL_PIECES * 3.0) is None
    assert smoother_holes(holed.t, holed.rate_hz) is not None  # (it is one)
    r = fuse(holed, fuse_settings("smoother"))
    assert any("pieces" in n for n in r.notes) and not any("filled" in n for n in r.notes)


def test_a_tiny_piece_between_two_gaps_hands_on_the_bias_before_it(flight):
    """A 2-sample piece between two 0.2 s gaps in the middle of the sample flight (≈ 15 deg/s
    of bias): it learns no bias (σ infinite), and the piece after it started from its own
    prior, zero: 17.6° where 2.27° without the gaps. Now it starts from the bias before the
    tiny piece, its σ grown since."""
    m = flight.n // 2
    keep = np.ones(flight.n, bool)
    keep[m:m + 40] = keep[m + 42:m + 82] = False
    holed = keep_rows(flight, keep)
    assert holed.truth_q is not None and flight.truth_q is not None
    r = fuse(holed, fuse_settings("smoother"))
    whole = fuse(flight, fuse_settings("smoother"))
    assert np.allclose(np.degrees(r.bias[-1]), np.degrees(whole.bias[-1]), atol=0.1)
    assert rmse(r, holed.truth_q) < 1.15 * rmse(whole, flight.truth_q)


def test_vqf_steps_over_a_long_gap_by_the_step_cap_only():
    """Session 7, T7-9: every hole was filled whole, however long: a pause of 10⁶ s in a
    200 Hz recording asked for 2·10⁸ rows. A hole is now filled over the step cap at most
    (0.05 s: 10 periods at 200 Hz), as the other filters integrate a gap."""
    from imucal.algo.attitude.vqf_wrapper import hole_rows

    t = np.r_[np.arange(100) * 0.005, 1e6 + np.arange(100) * 0.005, 2e6 + np.arange(3) * 0.005]
    rows, periods = hole_rows(t, 0.005)
    np.testing.assert_array_equal(rows, [100, 200])
    np.testing.assert_array_equal(periods, [10, 10])
    short = np.r_[np.arange(10), 14 + np.arange(10)] * 0.005  # 5 periods: filled whole
    np.testing.assert_array_equal(hole_rows(short, 0.005)[1], [5])


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("method", ["vqf", "vqf-offline"])
def test_vqf_across_a_long_hole_it_steps_over(method):
    """Session 7, T7-9: BROAD trial 15 (fast translation: the accelerometer does not show the
    tilt, so VQF steps over the gaps) with a 1 s hole at 60 % of its movement: the hole filled
    by a straight line of rate and specific force, VQF integrated it as if measured, online
    5.96° and offline 2.77° mean over 12 places (0.43°, 0.48° without the hole), 13.6° and
    4.6° at worst (8.3°, 3.5° at the 4 places here); filled over the step cap only, under
    2.2° and 1.3°. Both now re-align after such a gap (see the next but one test): online
    VQF, started aligned, 1.48° at worst stepping over, 0.79° re-aligned."""
    from imucal.analysis.fuse import inclination_rmse_deg

    data, q_true, ok, rows = broad_holes("15", 4)
    s = fuse_settings(method)
    got = []
    for k in rows:
        keep = np.r_[0:k, k + int(round(data.rate_hz)):data.n]
        r = fuse(keep_rows(data, keep), s)
        # both re-align after a gap amid a swing
        assert any("pieces" in n for n in r.notes)
        got.append(inclination_rmse_deg(r.q[ok[keep]], q_true[keep][ok[keep]]))
    assert max(got) < (1.0 if method == "vqf" else 1.3), got


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("method", ["vqf-offline", "smoother"])
def test_a_method_run_in_pieces_does_not_say_it_steps_over(method):
    """Session 7 (T7-1's addendum): offline VQF and the smoother, run in pieces after BROAD
    trial 06's 0.3 s hole, said both "the filters step over the gaps" and "run in 2 pieces
    between the gaps"; now only the second."""
    data, _, _, rows = broad_holes("06", 1)
    r = fuse(keep_rows(data, np.r_[0:rows[0], rows[0] + 86:data.n]), fuse_settings(method))
    assert any("run in 2 pieces" in n for n in r.notes), r.notes
    assert not any("step over" in n for n in r.notes), r.notes


@pytest.mark.skipif(not BROAD_06.exists(), reason="BROAD not present")
@pytest.mark.parametrize("method", ["quaternion", "vqf-offline", "vqf"])
def test_a_gap_amid_a_swing_is_re_aligned_where_the_accelerometer_hides_the_tilt(method):
    """BROAD trial 15 (fast translation): the accelerometer does not show the tilt, so the
    quaternion filter and offline VQF stepped over every gap, and a 0.3 s hole in the hand's
    swing (the gyro's spread 70–220 deg/s either side) cost them up to 6.1° and 2.8° (0.42°,
    0.48° without it; 12 places; 2.4° and 1.2° at the 4 here). A gap amid a swing is
    re-aligned now: under 0.8° at each (the simulated drones, under 24 deg/s at every gap,
    still step over). Online VQF too, since it starts aligned after a gap (stepping over:
    1.03, 2.21, 0.67, 0.61°; now 0.50, 0.43, 0.61, 0.58°)."""
    from imucal.analysis.fuse import inclination_rmse_deg

    data, q_true, ok, rows = broad_holes("15", 4)
    s = fuse_settings(method)
    got = []
    for k in rows:
        keep = np.r_[0:k, k + int(round(0.3 * data.rate_hz)):data.n]
        r = fuse(keep_rows(data, keep), s)
        got.append(inclination_rmse_deg(r.q[ok[keep]], q_true[keep][ok[keep]]))
    assert max(got) < 0.8, got


def test_a_filter_that_steps_over_the_gaps_says_so(tmp_path):
    """Session 7: where the accelerometer does not show the tilt (a multirotor) the quaternion
    filter steps over the gaps, but said nothing of it, and the gap warning said it re-aligned
    after each gap; now a note says it steps over and the warning says when it re-aligns."""
    import imucal

    path = tmp_path / "d.mcap"
    simulate(SimSettings(scenario="drone", seed=3, duration_s=30.0, gaps=4)).write(path)
    r = fuse(imucal.load(path), fuse_settings("quaternion"))
    assert any("step over the gaps" in n for n in r.notes), r.notes
    assert not any("pieces" in n for n in r.notes), r.notes
    assert any("where the accelerometer shows the tilt" in w for w in r.warnings), r.warnings


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_online_vqf_re_aligned_after_gaps_as_the_quaternion_filter(tmp_path, seed):
    """Simulated flights (60 s, the simulator's ``--gaps 20``): the accelerometer shows the
    tilt, so fuse runs VQF afresh after each gap. A fresh online VQF averaged its first samples
    from a level start and its bias σ restarted at VQF's 0.5 deg/s: inclination RMSE 3.62,
    3.75, 3.68° (seeds 1-3) where 2.92, 2.25, 2.14° gap-free and the quaternion filter, which
    starts each piece aligned to the accelerometer of its first 3 s in the gyro's frame, 2.96,
    2.47, 2.84°. Started the same way, its σ carried and grown over the gap: 2.96, 2.48,
    2.80° — within 5 % of the quaternion filter's."""
    import imucal

    path = tmp_path / "gaps.mcap"
    simulate(SimSettings(scenario="flight", seed=seed, duration_s=60.0, gaps=20)).write(path)
    data = imucal.load(path)
    assert data.truth_q is not None
    r = fuse(data, fuse_settings("vqf"))
    assert any("pieces between the gaps" in n for n in r.notes), r.notes
    rq = fuse(data, fuse_settings("quaternion"))
    got, quaternion = rmse(r, data.truth_q), rmse(rq, data.truth_q)
    assert got < 1.05 * quaternion, (got, quaternion)
    # VQF's σ goes on across each gap, grown (not back at its 0.5 deg/s start)
    assert r.bias_sigma is not None
    starts = np.flatnonzero(np.diff(data.t) > step_cap(data.rate_hz)) + 1
    before, after = r.bias_sigma[starts - 1, 0], r.bias_sigma[starts, 0]
    assert np.all(after >= before - 1e-12) and np.all(after <= before + math.radians(0.01))
