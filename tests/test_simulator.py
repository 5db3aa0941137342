"""The simulator against the physics it claims: noise densities, gravity, Earth rate, attitude
kinematics, sensitivities, saturation, temperature, clock and gaps."""

import math
from dataclasses import replace

import numpy as np
import pytest

from imucal import mpu6050
from imucal.algo import quaternion as quat
from imucal.algo.attitude.gyro_integration import integrate
from imucal.io.imu_data import from_session
from imucal.io.load import load_imu
from imucal.session.reader import read_session
from imucal.sim.sensor_model import DEFAULT_NOISE, NoiseSettings
from imucal.sim.simulator import SimSettings, _quantise, simulate


def adev_at(x: np.ndarray, rate: float, tau: float) -> np.ndarray:
    """Plain non-overlapping Allan deviation at one τ (obvious definition), per column."""
    m = int(round(tau * rate))
    k = len(x) // m
    means = x[: k * m].reshape(k, m, -1).mean(axis=1)
    return np.sqrt(0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0))


def arrays(settings: SimSettings):
    sim = simulate(settings)
    blocks = list(sim.blocks())
    cat = {k: np.concatenate([getattr(b, k) for b in blocks]) for k in
           ("raw", "counter", "device_time_us", "q", "omega", "t")}
    return sim, cat


@pytest.fixture(scope="module")
def static_run():
    s = SimSettings(scenario="static", seed=11, duration_s=1200.0, rate_hz=100.0,
                    noise=replace(DEFAULT_NOISE, accel_random_walk=0.0, gyro_random_walk=0.0))
    return arrays(s)


def test_white_noise_density_matches_datasheet(static_run):
    sim, a = static_run
    acc = a["raw"][:, 0:3] * sim.config.accel_scale
    gyr = a["raw"][:, 4:7] * sim.config.gyro_scale
    rate = sim.true_rate
    ad_a = adev_at(acc, rate, 1.0)
    ad_g = adev_at(gyr, rate, 1.0)
    # ADEV(τ) = N/√τ for white noise: at τ = 1 s it reads the density directly.
    assert np.allclose(ad_a, DEFAULT_NOISE.accel_noise_density, rtol=0.08), ad_a
    assert np.allclose(ad_g, DEFAULT_NOISE.gyro_noise_density, rtol=0.08), ad_g
    assert np.allclose(adev_at(gyr, rate, 10.0), DEFAULT_NOISE.gyro_noise_density / math.sqrt(10),
                       rtol=0.25)


def test_static_norm_is_local_gravity_once_true_errors_removed(static_run):
    sim, a = static_run
    e = sim.errors
    acc = a["raw"][:, 0:3] * sim.config.accel_scale
    corrected = (np.linalg.inv(e.accel_T) @ (acc - e.accel_bias).T).T
    norm = np.linalg.norm(corrected.mean(axis=0))
    assert abs(norm - sim.gravity) < 5e-4
    # and the raw norm is visibly off: the errors are there to calibrate
    assert abs(np.linalg.norm(acc.mean(axis=0)) - sim.gravity) > 0.01
    assert math.isclose(sim.gravity, 9.8110, abs_tol=2e-3)  # normal gravity at 50.45°N, 180 m


def test_gyro_senses_earth_rotation():
    s = SimSettings(scenario="static", seed=2, duration_s=300.0, errors=False,
                    noise=NoiseSettings(accel_random_walk=0.0, gyro_random_walk=0.0,
                                        gyro_noise_density=math.radians(0.005)))
    sim, a = arrays(s)
    gyr = a["raw"][:, 4:7] * sim.config.gyro_scale
    expect = quat.rotate_inverse(a["q"][0], sim.earth_rate)
    # mean of 30 000 samples: white noise leaves ~5e-6 rad/s; quantisation dithered by noise
    assert np.allclose(gyr.mean(axis=0), expect, atol=2.5e-5)
    assert np.linalg.norm(expect) == pytest.approx(7.292115e-5, rel=1e-9)


def test_true_rates_integrate_to_true_attitude():
    sim, a = arrays(SimSettings(scenario="flight", seed=4, duration_s=60.0, rate_hz=200.0))
    q, w, t = a["q"], a["omega"], a["t"]
    # midpoint rate over each step; exact kinematics up to O(dt²)
    mid = 0.5 * (w[1:] + w[:-1])
    q_int = integrate(q[0], np.vstack([mid, mid[-1:]]), np.diff(t))
    err = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q_int * q, axis=1)), 0, 1)))
    assert err.max() < 0.05, err.max()
    roll, pitch, _ = quat.to_euler(q)
    assert 35 < np.degrees(np.abs(roll)).max() <= 60.0 + 1e-9
    assert 35 < np.degrees(np.abs(pitch)).max() <= 60.0 + 1e-9


def test_pose_sequence_rates_are_consistent():
    sim, a = arrays(SimSettings(scenario="multi-position", seed=8, poses=6, samples_per_pose=200))
    q, w, t = a["q"], a["omega"], a["t"]
    mid = 0.5 * (w[1:] + w[:-1])
    q_int = integrate(q[0], np.vstack([mid, mid[-1:]]), np.diff(t))
    err = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q_int * q, axis=1)), 0, 1)))
    assert err.max() < 0.05
    # every annotated pose is still: true rate zero, and sees a distinct up direction
    ups = []
    for p in sim.pose_annotations():
        sel = (a["counter"] >= p.start_counter) & (a["counter"] <= p.stop_counter)
        assert np.abs(w[sel]).max() == 0.0
        ups.append(p.expected_up)
    ups = np.array(ups)
    assert np.all(np.abs(ups @ ups.T - np.eye(len(ups))) < 0.999)


def test_sensitivity_quantisation_and_saturation():
    sim, a = arrays(SimSettings(scenario="static", seed=1, duration_s=20.0, errors=False,
                                accel_range_g=4))
    az = a["raw"][:, 2]
    up = quat.rotate_inverse(a["q"][0], [0, 0, sim.gravity])
    assert abs(az.mean() - up[2] / mpu6050.G0 * 8192) < 1.0  # 8192 LSB/g at ±4 g
    assert a["raw"].dtype == np.int16
    x = np.array([-1e9, -32768.6, -1.5, 0.4, 32767.4, 1e9])
    assert _quantise(x, 1.0).tolist() == [-32768, -32768, -2, 0, 32767, 32767]
    # the simulator's pipeline clips too: a 1 g tilt seen at a ±2 g range with a +150 mg bias
    # stays below the limit, while an absurd gravity saturates every z sample
    sim, a = arrays(SimSettings(scenario="static", seed=1, duration_s=2.0, errors=False,
                                gravity_mps2=30.0))
    assert (a["raw"][:, 2] == 32767).all()
    d = from_session(_session_from(sim, a))
    assert d.saturated[:, 2].all() and not d.saturated[:, 3:].any()


def _session_from(sim, a):
    from imucal.session.model import Session

    return Session(config=sim.config, raw=a["raw"], counter=a["counter"],
                   device_time_us=a["device_time_us"], log_time_ns=a["device_time_us"] * 1000)


def test_temperature_channel():
    sim, a = arrays(SimSettings(scenario="six-position", seed=1, samples_per_pose=100,
                                temp_c=30.0, warmup_c=2.0, warmup_tau_s=10.0))
    temp = mpu6050.temperature_c(a["raw"][:, 3].astype(float))
    truth = sim.temperature(a["t"])
    assert np.abs(temp - truth).max() < 0.02
    assert temp[-100:].mean() == pytest.approx(32.0, abs=0.02)


def test_reproducible_with_seed():
    _, a = arrays(SimSettings(scenario="flight", seed=5, duration_s=5.0))
    _, b = arrays(SimSettings(scenario="flight", seed=5, duration_s=5.0))
    _, c = arrays(SimSettings(scenario="flight", seed=6, duration_s=5.0))
    assert np.array_equal(a["raw"], b["raw"]) and np.array_equal(a["q"], b["q"])
    assert not np.array_equal(a["raw"][:100], c["raw"][:100])


def test_errors_within_datasheet_tolerances():
    for seed in range(20):
        e = simulate(SimSettings(scenario="static", seed=seed, duration_s=1.0)).errors
        assert np.all(np.abs(e.accel_bias[:2]) <= 0.050 * mpu6050.G0)
        assert abs(e.accel_bias[2]) <= 0.080 * mpu6050.G0
        assert np.all(np.abs(np.diag(e.accel_T) - 1) <= 0.03)
        off = e.accel_T - np.diag(np.diag(e.accel_T))
        assert np.all(np.abs(off) <= 0.02)
        assert np.all(np.abs(e.gyro_bias) <= math.radians(20))
        assert np.all(np.abs(np.diag(e.gyro_T) - 1) <= 0.03)


def test_dlpf_shapes_the_noise():
    """The same white density through a narrower DLPF gives a smaller per-sample σ, in the
    ratio of the square roots of the bandwidths (2nd-order Butterworth noise bandwidth)."""
    sig = {}
    for dlpf in (1, 5):
        _, a = arrays(SimSettings(scenario="static", seed=3, duration_s=200.0, rate_hz=500.0,
                                  dlpf_cfg=dlpf, errors=False, gyro_range_dps=250,
                                  noise=NoiseSettings(gyro_noise_density=math.radians(0.05),
                                                      gyro_random_walk=0.0)))
        sig[dlpf] = np.std(a["raw"][:, 4:7].astype(float), axis=0).mean()
    ratio = sig[1] / sig[5]
    assert ratio == pytest.approx(math.sqrt(188.0 / 10.0), rel=0.15), ratio


def test_clock_jitter_removed_by_counter_fit(gappy_session):
    s = read_session(gappy_session)
    d = from_session(s)
    true_rate = s.truth_params["true_rate_hz"]
    c = s.unwrapped_counter()
    t_true = (c - c[0]) / true_rate
    raw_t = (s.device_time_us.astype(float) - float(s.device_time_us[0])) * 1e-6
    host_err = abs(raw_t[-1] / t_true[-1] - 1)  # device clock runs at its own rate
    assert np.abs(d.t - t_true * (1 + host_err * np.sign(raw_t[-1] - t_true[-1]))).max() < 2e-5
    assert d.rate_hz == pytest.approx(true_rate, rel=2e-3)


def test_gaps_counted_exactly(gappy_session):
    sim = simulate(SimSettings(scenario="static", seed=5, duration_s=60.0, gaps=4))
    lost = int((~sim.keep).sum())
    d = load_imu(gappy_session)
    assert lost > 0 and d.dropped == lost
    assert d.n == sim.n_out - lost
    assert sum(s.stop - s.start for s in d.segments()) == d.n


def _drone_vibrating(accel_range_g: int) -> SimSettings:
    return SimSettings(scenario="drone", seed=1, duration_s=30.0, vibration_g=4.0,
                       motor_hz=150.0, accel_range_g=accel_range_g, dlpf_cfg=3)


def test_vibration_clips_before_the_dlpf():
    """T6-7: the ADC saturates at the full-scale range before the digital DLPF, so a 4 g rotor
    vibration on ±2 g leaves the filtered output inside the range (no sample at ±32767) but
    with the clipped waveform's rectified mean: the output's mean shifts from the unclipped
    simulation's (±16 g, the same seed: the same motion, errors and noise) by the mean shift
    that clipping the sensed waveform at ±2 g gives."""
    sim2, seen = simulate(_drone_vibrating(2)), []
    a2 = {"raw": np.concatenate([b.raw for b in sim2.blocks(adc_input=seen.append)])}
    sim16, a16 = arrays(_drone_vibrating(16))
    acc2 = a2["raw"][:, :3] * sim2.config.accel_scale
    acc16 = a16["raw"][:, :3] * sim16.config.accel_scale
    sensed = np.concatenate([b.accel for b in seen])  # what the ADC saturated
    alone = np.concatenate([b.accel for _, b in simulate(_drone_vibrating(2)).sensed()])
    assert np.array_equal(alone[:8192], sensed[:8192])  # the first block: the same draws
    scale = sim2.config.accel_scale
    clipped = np.clip(sensed, -32768 * scale, 32767 * scale)
    assert (clipped != sensed).mean(axis=0)[2] > 0.05  # z (thrust axis) clips, often
    predicted = clipped.mean(axis=0) - sensed.mean(axis=0)
    measured = acc2.mean(axis=0) - acc16.mean(axis=0)
    assert predicted[2] < -0.3  # m/s²: rectification pulls the 1 g axis' mean towards 0
    assert abs(measured[2] - predicted[2]) < 0.02 * abs(predicted[2])
    assert np.all(np.abs(measured[:2] - predicted[:2]) < 2e-3)  # x, y: within ±2 g
    assert not (np.abs(a2["raw"][:, :3].astype(int)) >= 32767).any()  # hidden from the counts
    # the simulator counts what its ADC clipped (simulate's note)
    assert sim2.adc_clipped.tolist() == [0, 0, int((clipped != sensed)[:, 2].sum()), 0, 0, 0]
    assert "az 13 %" in sim2.adc_clipping_note() and not sim16.adc_clipped.any()
    assert sim16.adc_clipping_note() is None
    # a sensed value inside the range is left as it was (the same samples as without the clip)
    assert np.abs(sensed[:, :2]).max() < 2 * mpu6050.G0


def test_clipped_sine_mean_matches_the_closed_form():
    """The prediction used above, for one tone: m + A sin θ clipped at ±R has the mean
    m − E[(m + A sin θ − R)⁺] + E[(−R − m − A sin θ)⁺], with
    E[(A sin θ − c)⁺] = (√(A² − c²) − c·acos(c/A)) / π for |c| < A."""
    def excess(c: float, amp: float) -> float:
        return (math.sqrt(amp * amp - c * c) - c * math.acos(c / amp)) / math.pi if c < amp \
            else 0.0

    m, amp, r = 1.0, 4.0, 2.0  # g: 1 g + a 4 g tone on ±2 g (T6-7)
    theta = np.linspace(0, 2 * np.pi, 1_000_000, endpoint=False)
    numeric = np.clip(m + amp * np.sin(theta), -r, r).mean() - m
    closed = -excess(r - m, amp) + excess(r + m, amp)
    assert abs(numeric - closed) < 1e-6
    assert -0.67 < closed < -0.65  # g: ≈ −0.66 g, most of the 1 g axis' mean


def _spun_up(gyro_range_dps: int):
    """A flight whose rates are 4× the scenario's (≈ 500 deg/s peaks), at a gyro range."""
    sim = simulate(SimSettings(scenario="flight", seed=1, duration_s=30.0,
                               gyro_range_dps=gyro_range_dps))
    evaluate = sim.trajectory.evaluate

    def faster(t):
        m = evaluate(t)
        m.omega = 4.0 * m.omega
        return m

    sim.trajectory.evaluate = faster
    return sim


def test_gyro_clips_before_the_dlpf():
    """The gyro's ADC saturates at its range before the DLPF too: at ±250 deg/s the output's
    mean differs from the ±2000 deg/s one's by the clipped sensed rate's mean shift (x 1.95,
    y −0.66 deg/s here, 7.5 % and 2.5 % of the samples clipped; z stays inside and unchanged)."""
    outs, seen = {}, []
    for r in (250, 2000):
        sim = _spun_up(r)
        raw = np.concatenate([b.raw for b in sim.blocks(seen.append if r == 250 else None)])
        outs[r] = raw[:, 4:7] * sim.config.gyro_scale
    sensed = np.concatenate([b.gyro for b in seen])
    lim = 32768 * mpu6050.gyro_scale(250)
    clipped = np.clip(sensed, -lim, lim)
    predicted = clipped.mean(axis=0) - sensed.mean(axis=0)
    measured = outs[250].mean(axis=0) - outs[2000].mean(axis=0)
    assert (clipped != sensed).mean() > 0.01
    assert np.abs(predicted).max() > math.radians(0.5)
    assert np.allclose(measured, predicted, atol=math.radians(0.02))
