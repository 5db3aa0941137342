"""The board clock's rate error against the host's (``gyro.device_clock``, docs/conventions.md
§3.3). calibrate integrates the turns between poses on the device's own timestamps, so a board
clock ε fast (an Arduino's ceramic resonator: up to ±0.5 %) makes every turn 1 + ε too long
and the gyro scale 1/(1 + ε) of the sensor's in true seconds. A session's host arrival stamps,
over the whole recording, measure ε to well under a ppm; calibrate reports it and what it does
to the scale, checked here against the simulator's truth."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from conftest import run_here

from imucal.algo.timebase import device_clock_rate
from imucal.errors import ImucalError
from imucal.io.imu_data import from_session
from imucal.session.reader import read_session
from imucal.session.writer import write_session
from imucal.sim.simulator import SimSettings, simulate


def _usb_stamps(t_true: np.ndarray, rng: np.random.Generator, start_ns: int) -> np.ndarray:
    """Host arrival stamps as a serial capture makes them: one stamp per read (every 20 ms)
    for every sample the read returns, after a latency of 2 ms plus an exponential part
    (1 ms mean), with a 50 ms stall in 1 % of the reads."""
    reads = np.arange(0.0, float(t_true[-1]) + 0.1, 0.02)
    delay = 2e-3 + rng.exponential(1e-3, len(reads)) + (rng.random(len(reads)) < 0.01) * 0.05
    i = np.minimum(np.searchsorted(reads, t_true), len(reads) - 1)
    return (start_ns + np.round((reads[i] + delay[i]) * 1e9)).astype(np.uint64)


@pytest.mark.parametrize("ppm", [5000.0, -3000.0, 100.0, 0.0])
def test_the_rate_is_found_under_bursty_latency(ppm):
    rng = np.random.default_rng(int(abs(ppm)) + 1)
    t_true = np.arange(120_000) / 100.0  # 20 minutes at 100 Hz
    clock = device_clock_rate(t_true * (1 + ppm * 1e-6),
                              _usb_stamps(t_true, rng, 1_700_000_000_000_000_000))
    assert clock is not None
    assert abs(clock.rate_error_ppm - ppm) < 0.1, clock
    assert 0 < clock.rate_error_sigma_ppm < 1.0 and abs(clock.baseline_s - 1200.0) < 0.2


def test_too_short_a_baseline_gives_none():
    t = np.arange(5000) / 100.0  # 50 s
    assert device_clock_rate(t, (1_700_000_000_000_000_000 + t * 1e9).astype(np.uint64)) is None


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """A simulated multi-position capture on a board clock 0.5 % fast, its log times made the
    host's bursty arrival stamps; the simulation kept for its truth."""
    d = tmp_path_factory.mktemp("clock")
    sim = simulate(SimSettings(scenario="multi-position", seed=4, poses=18,
                               samples_per_pose=1500, device_clock_error_ppm=5000.0))
    plain = d / "plain.mcap"
    sim.write(plain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(plain)
    t_true = (s.log_time_ns - s.log_time_ns[0]).astype(np.float64) * 1e-9  # exact in the sim
    stamped = dataclasses.replace(s, log_time_ns=_usb_stamps(t_true, np.random.default_rng(5),
                                                             int(s.log_time_ns[0])))
    path = d / "usb.mcap"
    write_session(path, stamped, layout=s.layout)
    return sim, path


def test_calibrate_reports_the_board_clock_and_its_scale_error(capture):
    from imucal.sim.truth import gyro_matrix_truth

    sim, path = capture
    assert sim.host_clock_error == 5000e-6  # the board clock the option set
    out = json.loads(run_here("calibrate", path, "--latitude", "50.45", "--json").stdout)
    clock = out["gyro"]["device_clock"]
    assert abs(clock["rate_error_ppm"] - 5000.0) < 1.0, clock
    # the 1σ is the read phase's sawtooth over the leverage: on the cautious side
    assert abs(clock["rate_error_ppm"] - 5000.0) < clock["rate_error_sigma_ppm"] < 5.0
    assert clock["baseline_s"] > 200.0
    eps = clock["rate_error_ppm"] * 1e-6
    assert clock["scale_error_ppm"] == pytest.approx(-eps / (1 + eps) * 1e6)
    assert out["gyro"]["calibrated"] == ["bias", "scale", "misalignment"]
    m = np.array(out["gyro"]["matrix"])
    truth = gyro_matrix_truth(sim, np.array(out["accel"]["matrix"]))["sensor"]
    before = np.diag(m) / np.diag(truth) - 1  # the scale against true seconds, as fitted
    after = np.diag(m * (1 + eps)) / np.diag(truth) - 1  # corrected by the reported rate
    assert np.all(np.abs(before - clock["scale_error_ppm"] * 1e-6) < 1e-3), before
    assert np.abs(before).min() > 4e-3 and np.abs(after).max() < 1e-3, (before, after)
    text = run_here("calibrate", path, "--latitude", "50.45").stdout
    assert f"device clock {clock['rate_error_ppm']:+.1f} ± " in text and "gyro.device_clock" in text


def test_no_device_clock_where_the_times_are_the_hosts(capture):
    """A text capture's device times are the host's arrival stamps: nothing to compare."""
    _, path = capture
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(path)
    assert from_session(s).device_clock is not None
    text = dataclasses.replace(s, config=dataclasses.replace(s.config, source="serial-text"))
    assert from_session(text).device_clock is None
    lean = dataclasses.replace(s, log_time_ns=np.empty(0, np.uint64))  # let go (info)
    assert from_session(lean).device_clock is None


def test_the_simulators_clock_option():
    drawn = simulate(SimSettings(scenario="static", seed=3, duration_s=5.0))
    set_ = simulate(SimSettings(scenario="static", seed=3, duration_s=5.0,
                                device_clock_error_ppm=-4000.0))
    assert abs(drawn.host_clock_error) <= 1e-3 and set_.host_clock_error == -4000e-6
    assert set_.truth_params()["device_clock_error"] == -4000e-6
    assert "device_clock_error" not in drawn.truth_params()  # (the files drawn as before)
    # the rest of the unit is the seed's as before (the draw is made either way)
    assert set_.truth_params()["gyro_T"] == drawn.truth_params()["gyro_T"]
    with pytest.raises(ImucalError, match="device-clock-ppm"):
        SimSettings(scenario="static", device_clock_error_ppm=30000.0)


@pytest.mark.parametrize(("seed", "ppm"), [(3, 300.0), (3, -2000.0), (4, 300.0), (6, 5000.0)])
def test_the_rate_sigma_holds_the_time_bases_own_error(tmp_path, seed, ppm):
    """Session 9 T9-14: a simulated 300 ppm board clock read 300.0012 ± 4.4e-7 ppm (2,600σ
    off): the 1σ left out the error of the device time base's own rate (its stamps' jitter and
    µs rounding over the recording). Against the simulator's clock error now within 3σ."""
    from imucal.io.load import load_imu

    path = tmp_path / "c.mcap"
    simulate(SimSettings(scenario="six-position", seed=seed,
                         device_clock_error_ppm=ppm)).write(path)
    clock = load_imu(path).device_clock
    assert clock is not None
    err = clock.rate_error_ppm - ppm
    assert abs(err) < 3 * clock.rate_error_sigma_ppm, (err, clock)
    assert clock.rate_error_sigma_ppm < 0.01  # still far below a ppm
