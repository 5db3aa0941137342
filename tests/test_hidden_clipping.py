"""Clipping before the DLPF (T6-7): the simulator's ADC saturates before its digital low-pass,
and info, fuse and calibrate say when a filtered output may hide it (docs/conventions.md,
"Saturation")."""

import json

import numpy as np
import pytest
from conftest import ROOT, make_session, run_here

from imucal import mpu6050
from imucal.algo.hidden_clipping import MEAN_SHIFT_G, hidden_clipping
from imucal.analysis.saturation import clipping_check
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate

NEEDLE = "may have clipped before the low-pass"


def _drone(accel_range_g: int) -> SimSettings:
    return SimSettings(scenario="drone", seed=1, duration_s=30.0, vibration_g=4.0,
                       motor_hz=150.0, accel_range_g=accel_range_g, dlpf_cfg=3)


@pytest.fixture(scope="module")
def drones(sim_dir):
    return {r: make_session(sim_dir, f"drone_vib4_{r}g", **vars(_drone(r))) for r in (2, 16)}


def test_rectified_offset_as_clipping_predicts(drones):
    """(a) the ±2 g drone's accelerometer mean differs from the unclipped simulation's (±16 g:
    the same motion, errors and noise, nothing near its range) by the mean shift of the sensed
    waveform clipped at ±2 g, and on the 1 g axis only."""
    a2, a16 = (load_imu(drones[r]).accel for r in (2, 16))
    seen: list = []
    for _ in simulate(_drone(2)).blocks(adc_input=seen.append):
        pass
    sensed = np.concatenate([b.accel for b in seen])  # what the session's ADC saturated
    lim = 32768 * mpu6050.accel_scale(2)
    predicted = np.clip(sensed, -lim, lim).mean(axis=0) - sensed.mean(axis=0)
    measured = a2.mean(axis=0) - a16.mean(axis=0)
    assert predicted[2] < -0.5  # m/s²: −0.696 (0.071 g)
    assert abs(measured[2] - predicted[2]) < 0.02 * abs(predicted[2])
    assert np.all(np.abs(measured[:2]) < 2e-3)
    # and the detector's measure of it: the mean magnitude while vibrating, less at rest
    c2, c16 = (clipping_check(load_imu(drones[r])) for r in (2, 16))
    assert c2.mean_shift_g < -MEAN_SHIFT_G and abs(c16.mean_shift_g) < 0.005
    assert abs(c2.mean_shift_g - predicted[2] / mpu6050.G0) < 0.02  # −0.084 against −0.071 g


def test_info_flags_the_clipped_drone_only(drones):
    """(b), (c) info: the ±2 g drone has no sample at ±32767 yet is flagged, ±16 g is not."""
    for r, flagged in ((2, True), (16, False)):
        proc = run_here("info", drones[r], "--json")
        info = json.loads(proc.stdout)
        assert info["saturated_samples"] == 0
        assert info["possibly_clipped"] is flagged
        assert (NEEDLE in (info["clipping_warning"] or "")) is flagged
        assert (NEEDLE in proc.stderr) is flagged
    human = run_here("info", drones[2])
    assert "clipping" in human.stdout and "--accel-range" in human.stderr


def test_fuse_flags_the_clipped_drone_only(drones):
    for r, flagged in ((2, True), (16, False)):
        proc = run_here("fuse", drones[r], "--method", "quaternion", "--json")
        assert any(NEEDLE in w for w in json.loads(proc.stdout)["warnings"]) is flagged
        assert (NEEDLE in proc.stderr) is flagged


@pytest.mark.parametrize("name", ["static", "flight", "six_position", "multi_position"])
def test_sample_logs_not_flagged(name):
    info = json.loads(run_here("info", ROOT / "sample_logs" / f"{name}.mcap", "--json").stdout)
    assert info["possibly_clipped"] is False and info["clipping_warning"] is None


@pytest.mark.parametrize("scenario,seed", [("drone", 0), ("drone", 2), ("preflight", 1),
                                           ("hand-held", 1), ("flight", 3)])
def test_default_simulations_not_flagged(scenario, seed):
    """Nothing reaches the range in the scenarios' defaults (their vibration included)."""
    kw = {} if scenario == "hand-held" else {"duration_s": 40.0}
    sim = simulate(SimSettings(scenario=scenario, seed=seed, **kw))
    raw = np.concatenate([b.raw for b in sim.blocks()])
    c = hidden_clipping(raw[:, :3] * sim.config.accel_scale, raw[:, 4:] * sim.config.gyro_scale,
                        sim.nominal_rate, sim.config.accel_range_g, sim.config.gyro_range_dps,
                        mpu6050.G0)
    assert not c.possible, c


def test_near_range_counts():
    """A filtered output within 10 % of the range counts (per axis), below it does not."""
    g0, lim = mpu6050.G0, np.radians(250.0)
    acc = np.zeros((100, 3))
    acc[:, 2] = g0
    acc[10:13, 0] = 1.85 * g0  # within 10 % of ±2 g
    acc[20, 1] = -1.79 * g0    # not
    gyr = np.zeros((100, 3))
    gyr[5:7, 2] = -0.95 * lim
    c = hidden_clipping(acc, gyr, 100.0, 2, 250, g0)
    assert c.near_range.tolist() == [3, 0, 0, 0, 0, 2] and c.possible
    assert c.mean_shift_g is None  # no vibrating windows: the mean is not compared


def test_calibrate_flags_a_knock_near_the_range(multi_session):
    """calibrate: a pose capture at ±2 g knocked between two poses (a 1.9 g shock through the
    DLPF, outside the still poses, so the fit keeps its accuracy) says the signal may have
    clipped before the low-pass; the same capture untouched does not."""
    from imucal.analysis.calibrate import calibrate

    data = load_imu(multi_session)
    assert data.config.accel_range_g == 2
    clean = calibrate(data)
    assert not any(NEEDLE in w for w in clean.warnings)
    still = np.zeros(data.n, bool)
    for iv in clean.intervals:
        still[iv.start:iv.stop] = True
    moving = np.flatnonzero(~still)
    k = moving[len(moving) // 2]
    data.accel = data.accel.copy()
    data.accel[k:k + 3, 0] = 1.9 * mpu6050.G0
    knocked = calibrate(data)
    msg = [w for w in knocked.warnings if NEEDLE in w]
    assert len(msg) == 1 and "3 samples on ax within 10%" in msg[0] and "--accel-range" in msg[0]
    assert np.allclose(knocked.accel_bias, clean.accel_bias, atol=1e-3)


def test_simulate_says_what_its_adc_clipped(tmp_path):
    args = ["drone", "--seed", "1", "--duration", "30", "--vibration-g", "4", "--motor-hz",
            "150", "--dlpf", "3"]
    out = {r: run_here("simulate", *args, "--accel-range", str(r), "-o",
                       tmp_path / f"d{r}.mcap").stdout for r in (2, 16)}
    assert "the ADC clipped internal samples at the full-scale range (±2 g" in out[2]
    assert "az 13 %" in out[2] and "ADC clipped" not in out[16]


def _check(**kw):
    sim = simulate(SimSettings(scenario="drone", vibration_g=4.0, **kw))
    raw = np.concatenate([b.raw for b in sim.blocks()])
    return hidden_clipping(raw[:, :3] * sim.config.accel_scale, raw[:, 4:] * sim.config.gyro_scale,
                           sim.nominal_rate, sim.config.accel_range_g, sim.config.gyro_range_dps,
                           mpu6050.G0)


def test_the_readme_example_is_flagged():
    """Finding T8-15: `simulate drone --vibration-g 4 --accel-range 2` (seed 0) moves az's mean
    by −0.117 g, yet the DLPF leaves its windows 0.02–0.04 g of sample-to-sample change, under
    the 0.05 g that counted as vibrating: 16 windows, no warning. Steady windows above the rest
    level count too (STEADY_DEG). Over seeds 0–7: ±2 g flagged 6 of 8 (was 3), the same drones
    at ±16 g 0 of 8 (was 2, seeds 6 and 7 at −0.08 and −0.035 g), the default drone 0 of 8."""
    clipped, wide = _check(seed=0, accel_range_g=2), _check(seed=0, accel_range_g=16)
    assert clipped.possible and clipped.mean_pulled_down, clipped
    assert not wide.possible, wide
    for seed in (6, 7):  # unclipped: no longer flagged
        assert not _check(seed=seed, accel_range_g=16).possible
