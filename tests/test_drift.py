"""Drift statistics and Allan deviation: allantools side by side, recovery of simulated noise
parameters, no invented bias instability, clipping robustness, gaps, temperature, CLI."""

import json
import math
import os
import subprocess
import sys

import allantools
import numpy as np
import pytest
from conftest import assert_one_line_error, run_here

from imucal.algo import allan
from imucal.algo.clipped_stats import ClipSettings, clipped_mean, clipped_window_means
from imucal.algo.noise_model import fit_noise
from imucal.analysis.drift import DriftSettings, drift
from imucal.io.load import load_imu
from imucal.sim.sensor_model import NoiseSettings
from imucal.sim.simulator import SimSettings, simulate


def test_identical_to_allantools():
    rng = np.random.default_rng(0)
    y = rng.normal(0, 1e-3, 200_000) + np.cumsum(rng.normal(0, 1e-6, 200_000)) + 0.37
    taus, ad, _, ns = allantools.oadev(y, rate=100.0, data_type="freq", taus="octave")
    ms = np.round(taus * 100.0).astype(np.int64)
    r = allan.oadev([y[:, None]], 100.0, ms)
    assert np.array_equal(r.tau, taus)
    assert np.max(np.abs(r.adev[:, 0] / ad - 1)) < 1e-9
    assert np.array_equal(r.n_terms, ns)
    # log-spaced grid too
    taus2, ad2, _, _ = allantools.oadev(y, rate=100.0, data_type="freq", taus="log10")
    r2 = allan.oadev([y[:, None]], 100.0, np.round(taus2 * 100.0).astype(np.int64))
    assert np.max(np.abs(r2.adev[:, 0] / ad2 - 1)) < 1e-9


def test_fast_kernel_equals_reference():
    y = np.random.default_rng(1).normal(size=(5000, 1))
    ms = np.array([1, 2, 3, 7, 50, 1000])
    s, c = allan.oadev_sums(y, 50.0, ms)
    fast = np.sqrt(s[:, 0] / (2 * c)) / ms * 50.0
    assert np.allclose(fast, allan.oadev_reference(y, 50.0, ms), rtol=1e-12)


@pytest.mark.parametrize("d", [1, 3, 6, 7])
def test_compiled_sums_equal_plain_twin_to_the_last_bit(d):
    y = np.random.default_rng(d).normal(size=(3000, d)) + 0.2
    phase = allan.to_phase(y, 50.0)
    ms = np.array([1, 2, 3, 7, 50, 700, 1499])
    assert np.array_equal(allan._sums(phase, ms), allan._sums_reference(phase, ms))


def test_columns_side_by_side_equal_each_array_alone():
    rng = np.random.default_rng(5)
    a, g = rng.normal(size=(9000, 3)) + 9.8, rng.normal(size=(9000, 3)) * 1e-3
    ms = allan.tau_grid(9000, 100.0, "log")
    both = allan.oadev([(a[:4000], g[:4000]), (a[4000:], g[4000:])], 100.0, ms)
    for cols, x in ((slice(0, 3), a), (slice(3, 6), g)):
        one = allan.oadev([x[:4000], x[4000:]], 100.0, ms)
        part = both.columns(cols)
        for f in ("adev", "edf", "ci_low", "ci_high"):
            assert np.array_equal(getattr(part, f), getattr(one, f))


def test_several_grids_in_one_pass_equal_separate_passes():
    y = np.random.default_rng(3).normal(size=(20_000, 3))
    a, b = allan.tau_grid(20_000, 100.0, "octave"), allan.tau_grid(20_000, 100.0, "log")
    both = allan.oadev_grids([y[:7000], y[7000:]], 100.0, [a, b])
    for grid, r in zip((a, b), both, strict=True):
        one = allan.oadev([y[:7000], y[7000:]], 100.0, grid)
        assert np.array_equal(r.adev, one.adev) and np.array_equal(r.edf, one.edf)


def test_confidence_interval_brackets_and_shrinks():
    y = np.random.default_rng(2).normal(size=(100_000, 1))
    r = allan.oadev([y], 100.0, allan.tau_grid(100_000, 100.0))
    assert np.all(r.ci_low[:, 0] < r.adev[:, 0]) and np.all(r.adev[:, 0] < r.ci_high[:, 0])
    width = (r.ci_high - r.ci_low)[:, 0] / r.adev[:, 0]
    assert width[0] < 0.02 and width[-1] > 0.3  # long τ: few independent clusters


@pytest.fixture(scope="module")
def three_hours(tmp_path_factory):
    noise = NoiseSettings(gyro_random_walk=1e-4, accel_random_walk=5e-4)
    path = tmp_path_factory.mktemp("drift") / "still3h.mcap"
    simulate(SimSettings(scenario="static", seed=4, duration_s=3 * 3600.0, rate_hz=100.0,
                         noise=noise)).write(path)
    return load_imu(path), noise


def test_recovers_simulated_noise_parameters(three_hours):
    data, noise = three_hours
    eff = data.truth_params["noise_effective"]
    r = drift(data)
    for name, nd_true, rw_true in (("gyro", eff["gyro_noise_density"], noise.gyro_random_walk),
                                   ("accel", eff["accel_noise_density"], noise.accel_random_walk)):
        s = r.sensors[name]
        nd = np.array(s.term("white"), float)
        rw = np.array(s.term("random_walk"), float)
        assert np.all(np.abs(nd / nd_true - 1) < 0.05), (name, nd / nd_true)
        assert np.all(np.abs(rw / rw_true - 1) < 0.15), (name, rw / rw_true)
        assert s.term("bias_instability") == [None, None, None]  # none simulated, none invented
    k = r.kalibr()
    assert k["gyroscope_noise_density"] == max(r.sensors["gyro"].term("white"))
    assert math.isclose(k["update_rate"], data.rate_hz)


def test_reports_bias_instability_when_there_is_a_floor():
    """White noise plus a 1/f (flicker) process: a flat ADEV region; B = floor / 0.664."""
    rng = np.random.default_rng(5)
    n, rate = 2**21, 100.0
    f = np.fft.rfftfreq(n, 1 / rate)
    spec = rng.normal(size=f.size) + 1j * rng.normal(size=f.size)
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0
    flicker = np.fft.irfft(spec, n)
    flicker *= 2e-5 / np.std(flicker[: n // 1000])  # scale so the floor sits well above white
    y = rng.normal(0, 1e-4 * math.sqrt(rate), n) * 0.01 + flicker
    r = allan.oadev([y[:, None]], rate, allan.tau_grid(n, rate, "log"))
    fit = fit_noise(r.tau, r.adev[:, 0], r.edf[:, 0])
    b = fit.terms["bias_instability"]
    assert b.value is not None and b.tau_range[1] / b.tau_range[0] > 2.5
    floor = np.median(r.adev[(r.tau > b.tau_range[0]) & (r.tau < b.tau_range[1]), 0])
    assert b.value * 0.664 == pytest.approx(floor, rel=0.2)


def test_clipped_mean_is_robust_to_spikes_and_bumps():
    """One-sided spikes (knocks) and short bumps bias the plain mean; the thesis' clipped
    windows take most of it out. (A bump filling a third of a window mostly passes: k·σ grows
    with it — the estimator is meant for impulsive outliers.)"""
    rng = np.random.default_rng(6)
    bias = 0.0123
    base = bias + rng.normal(0, 0.01, 100_000)
    spiky = base.copy()
    spiky[rng.choice(100_000, 300, replace=False)] += rng.uniform(0.5, 2.0, 300)
    bumpy = base.copy()
    for start in rng.choice(99_000, 60, replace=False):
        bumpy[start:start + 5] += 0.2
    for x, ratio in ((spiky, 0.2), (bumpy, 0.4)):
        plain = abs(x.mean() - bias)
        for basic in ("mean", "median", "running"):
            est, _ = clipped_mean(x, ClipSettings(basic=basic))
            assert abs(est - bias) < ratio * plain, (basic, abs(est - bias), plain)
    clean, sigma = clipped_mean(base)
    assert abs(clean - bias) < 4 * sigma
    # the thesis' arithmetic: population σ, clip to ±kσ around the window mean
    w = np.array([0.0, 0.0, 0.0, 10.0])
    sd = w.std()
    expect = np.clip(w, w.mean() - sd, w.mean() + sd).mean()
    assert clipped_window_means(w, ClipSettings(window=4))[0] == pytest.approx(expect)


def test_gaps_split_windows_and_allan(tmp_path):
    path = tmp_path / "gaps.mcap"
    simulate(SimSettings(scenario="static", seed=8, duration_s=600.0, gaps=5)).write(path)
    d = load_imu(path)
    assert d.dropped > 0
    r = drift(d, DriftSettings(max_series_points=10**9))
    expect = sum((s.stop - s.start) // 100 for s in d.segments())
    assert len(r.sensors["gyro"].series) == expect and r.segments == len(d.segments())
    # splitting at gaps gives the same curve as the gap-free stream would, within noise
    whole = allan.oadev([d.gyro], d.rate_hz, allan.tau_grid(d.n, d.rate_hz))
    split = r.sensors["gyro"].allan
    k = min(len(whole.tau), len(split.tau), 8)
    assert np.allclose(split.adev[:k], whole.adev[:k], rtol=0.05)


def test_temperature_slope(tmp_path):
    path = tmp_path / "warm.mcap"
    simulate(SimSettings(scenario="static", seed=9, duration_s=3600.0, warmup_c=6.0,
                         warmup_tau_s=900.0, noise=NoiseSettings(gyro_random_walk=0.0,
                                                                 accel_random_walk=0.0))).write(path)
    d = load_imu(path)
    r = drift(d)
    true = np.array(d.truth_params["gyro_tempco"])
    est = r.sensors["gyro"].temp_slope
    big = np.abs(true) > np.radians(0.03)
    assert np.allclose(est[big], true[big], rtol=0.1)
    assert any("temperature varied" in w for w in r.warnings)
    # the report plots the window estimates against their temperatures
    from imucal.report import builder
    from imucal.report.html_report import Report

    rep = Report("t")
    builder.drift_sections(rep, r, d)
    assert "gyro against temperature" in rep.render()


def test_drift_cli_contract(tmp_path, gappy_session):
    yaml = tmp_path / "imu.yaml"
    out = json.loads(run_here("drift", gappy_session, "--json", "--kalibr", yaml).stdout)
    for sensor in ("accel", "gyro"):
        s = out[sensor]
        for key in ("mean", "std", "clipped_mean", "noise_density", "random_walk",
                    "bias_instability"):
            assert len(s[key]) == 3, key
        assert len(s["allan"]["tau_s"]) == len(s["allan"]["adev"]) > 5
        assert all(len(row) == 3 for row in s["allan"]["adev"])
    assert out["dlpf_cfg"] == 3 and out["dropped"] > 0
    values = dict(line.split(":", 1) for line in yaml.read_text().splitlines()
                  if line and not line.startswith("#") and ":" in line)
    nd = float(values["gyroscope_noise_density"].split("#")[0])
    assert nd == pytest.approx(max(out["gyro"]["noise_density"]))
    assert float(values["update_rate"].split("#")[0]) == pytest.approx(out["rate_hz"], rel=1e-5)
    human = run_here("drift", gappy_session).stdout
    assert "noise density" in human and "bias instability" in human
    assert_one_line_error(run_here("drift", gappy_session, "--basic", "mode", check=False),
                          "--basic")


def _white_rw(rng, n, rate, white, walk):
    """White rate noise (units/√Hz) plus a random walk (units/s/√Hz), n×3, straight from the
    simulator's noise models (no session: the same processes, much faster)."""
    from imucal.sim.sensor_model import random_walk_steps, white_sigma

    y = rng.standard_normal((n, 3)) * white_sigma(white, rate)
    return y + np.cumsum(random_walk_steps(rng, walk, n, 1.0 / rate), axis=0)


def _flicker(rng, n, rate, b):
    """Flicker (bias-instability) noise with IEEE 952's one-sided PSD B²/(2πf), n×3."""
    f = np.fft.rfftfreq(n, 1 / rate)
    psd = np.zeros_like(f)
    psd[1:] = b**2 / (2 * math.pi * f[1:])
    amp = np.sqrt(psd * rate / n / 2) * n
    spec = (rng.standard_normal((f.size, 3)) + 1j * rng.standard_normal((f.size, 3)))
    return np.fft.irfft(spec * amp[:, None], n, axis=0)


def _fits(y, rate):
    from imucal.algo.noise_model import NoiseFitSettings

    r = allan.oadev([y], rate, allan.tau_grid(len(y), rate, "log", 10))
    s = NoiseFitSettings(tau_trust_s=len(y) / rate / 10)
    return [fit_noise(r.tau, r.adev[:, c], r.edf[:, c], s) for c in range(3)]


def test_random_walk_reported_on_one_hour():
    """Issue 12's case: 1 h at 100 Hz, white 1.5e-3 rad/s/√Hz, random walk 4e-5 rad/s²/√Hz —
    the +½ slope is plain from τ ≈ 100 s, so K is reported on every axis (never null)."""
    n_true, k_true, rate = 1.5e-3, 4e-5, 100.0
    for seed in range(3):
        fits = _fits(_white_rw(np.random.default_rng(seed), 360_000, rate, n_true, k_true), rate)
        for f in fits:
            n, k = f.terms["white"], f.terms["random_walk"]
            assert abs(n.value / n_true - 1) < 0.05, (seed, n.value / n_true)
            assert k.value is not None, (seed, f.chosen, k.note)
            assert abs(k.value / k_true - 1) < 0.25, (seed, k.value / k_true)
            assert k.ci[0] < k.value < k.ci[1] and n.ci[0] < n.value < n.ci[1]
            assert f.terms["bias_instability"].value is None  # none simulated, none invented
            assert f.chosen[:2] == ("white", "random_walk") or "white" in f.chosen


def test_three_terms_with_bias_instability():
    """3 h of white noise + a flicker floor + a random walk: all three terms, each close."""
    n_true, b_true, k_true, rate = 1.5e-3, 7.5e-4, 1e-4, 100.0
    rng = np.random.default_rng(0)
    n = 3 * 360_000
    y = _white_rw(rng, n, rate, n_true, k_true) + _flicker(rng, n, rate, b_true)
    for f in _fits(y, rate):
        assert abs(f.terms["white"].value / n_true - 1) < 0.05
        assert abs(f.terms["random_walk"].value / k_true - 1) < 0.25, f.terms["random_walk"]
        b = f.terms["bias_instability"]
        assert b.value is not None and abs(b.value / b_true - 1) < 0.25, b


def test_band_limited_white_noise_is_not_a_bias_instability(tmp_path):
    """The DLPF makes ADEV·√τ creep up towards N for many τ beyond 1/bandwidth; without the
    band-limit nuisance term that deficit is taken for a flat (bias-instability) term."""
    from imucal.algo.noise_model import NoiseFitSettings

    path = tmp_path / "fast.mcap"
    simulate(SimSettings(scenario="static", seed=2, duration_s=900.0, rate_hz=1000.0,
                         noise=NoiseSettings(accel_random_walk=0.0, gyro_random_walk=0.0))
             ).write(path)
    d = load_imu(path)
    eff = d.truth_params["noise_effective"]
    r = allan.oadev([d.gyro], d.rate_hz, allan.tau_grid(d.n, d.rate_hz, "log", 10))
    for c in range(3):
        f = fit_noise(r.tau, r.adev[:, c], r.edf[:, c], NoiseFitSettings(tau_min_s=1 / 42.0))
        assert f.terms["bias_instability"].value is None, f.chosen
        assert abs(f.terms["white"].value / eff["gyro_noise_density"] - 1) < 0.02


def test_nnls_equals_bounded_least_squares_reference():
    from imucal.algo import noise_model as nm

    y = _white_rw(np.random.default_rng(4), 200_000, 100.0, 1.5e-3, 4e-5)
    r = allan.oadev([y], 100.0, allan.tau_grid(len(y), 100.0, "log", 10))
    design = nm._design(r.tau)[:, [1, 2, 3]]
    var = r.adev[:, 0] ** 2
    fast, _, _ = nm.nnls_irls(design, var, r.edf[:, 0])
    slow = nm.nnls_irls_reference(design, var, r.edf[:, 0])
    big = fast > 1e-3 * fast.max()
    assert np.allclose(fast[big], slow[big], rtol=1e-4), (fast, slow)


def test_the_irls_convergence_test_is_np_allclose():
    """nnls_irls's stop (noise_model._allclose_rel, np.allclose's test written out for finite
    values) answers as np.allclose(rtol=1e-6, atol=0) on values at and about the tolerance,
    zeros of either sign, infinities and NaN, so the fit stops where it did."""
    import warnings

    from imucal.algo import noise_model as nm

    rng = np.random.default_rng(0)
    specials = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, 1.0, 1.0 + 1e-6])
    for _ in range(3000):
        n = int(rng.integers(1, 6))
        b = rng.choice(specials, n) if rng.random() < 0.4 else rng.normal(size=n)
        with np.errstate(all="ignore"):
            a = (b * (1 + rng.choice([0.0, 1e-7, 9.9e-7, 1e-6, 1.01e-6, 1e-5], n))
                 if rng.random() < 0.7 else rng.choice(specials, n))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # and warns of nothing
            assert nm._allclose_rel(a, b, 1e-6) == np.allclose(a, b, rtol=1e-6, atol=0.0)


def test_kalibr_file_never_holds_null(tmp_path, gappy_session):
    """60 s cannot show a random walk: the file holds an upper bound, says so, and the bound is
    not below the simulated truth."""
    yaml = tmp_path / "imu.yaml"
    out = json.loads(run_here("drift", gappy_session, "--json", "--kalibr", yaml).stdout)
    text = yaml.read_text()
    assert "null" not in text
    values = {k.strip(): float(v.split("#")[0]) for k, v in
              (line.split(":", 1) for line in text.splitlines()
               if line and not line.startswith("#") and ":" in line and "rostopic" not in line)}
    truth = NoiseSettings()
    assert values["gyroscope_random_walk"] >= truth.gyro_random_walk
    assert values["accelerometer_random_walk"] >= truth.accel_random_walk
    if None in out["gyro"]["random_walk"]:
        assert "upper bound" in text
        terms = out["gyro"]["noise_terms"][out["gyro"]["random_walk"].index(None)]["terms"]
        assert terms["random_walk"]["upper_bound"] > 0 and "upper bound" in \
            terms["random_walk"]["note"]


def test_warns_when_the_sensor_moved(gappy_session):
    d = load_imu(gappy_session)
    assert not any("moved" in w for w in drift(d).warnings)
    d.accel = d.accel.copy()
    d.accel[3000:3100] += np.random.default_rng(0).normal(0, 3.0, (100, 3))
    moved = [w for w in drift(d).warnings if "sensor moved" in w]
    assert moved and 28.0 < float(moved[0].split("t = ")[1].split(" s")[0]) < 33.0, moved


@pytest.mark.parametrize("basic", ["mean", "median", "running"])
def test_chunked_clipped_windows_equal_one_pass_to_the_last_bit(basic):
    from imucal.algo.clipped_stats import clipped_window_means_reference

    rng = np.random.default_rng(11)
    x = rng.normal(size=(300_077, 3)) * 1e-2 + 9.81
    x[::997] += 0.5  # outliers to clip
    for window in (7, 100, 40_000):
        s = ClipSettings(window=window, k=1.0, basic=basic)
        assert np.array_equal(clipped_window_means(x, s), clipped_window_means_reference(x, s))


def test_chunked_block_variance_equals_one_pass_to_the_last_bit():
    from imucal.algo.static_intervals import block_variance_norm

    rng = np.random.default_rng(12)
    x = rng.normal(size=(400_003, 3)) + 9.8
    for window in (11, 1001, 150_001):
        v, c = block_variance_norm(x, window)
        n = len(x) // window
        whole = np.linalg.norm(x[: n * window].reshape(n, window, 3).var(axis=1, ddof=1), axis=1)
        assert np.array_equal(v, whole) and len(c) == n


def test_phase_kernel_and_chi2_quantile_equal_their_references():
    from scipy import stats

    rng = np.random.default_rng(13)
    a, g = rng.normal(size=(5000, 3)) + 9.8, rng.normal(size=(5000, 3)) * 1e-3
    assert np.array_equal(allan.to_phase((a, g), 7.0), allan._to_phase_reference((a, g), 7.0))
    assert np.array_equal(allan.to_phase(a[:, 0], 100.0), allan._to_phase_reference(a[:, 0], 100.0))
    edf = np.concatenate([np.linspace(1, 10, 50), np.logspace(0, 7, 50)])
    for q in (0.5 + 0.683 / 2, 0.5 - 0.683 / 2, 0.975):
        assert np.array_equal(allan.chi2_ppf(q, edf), stats.chi2.ppf(q, edf))


def test_column_mean_std_equals_numpy_to_the_last_bit():
    from imucal.algo.clipped_stats import column_mean_std

    x = np.random.default_rng(14).normal(size=(200_001, 3)) * 1e-2 + 9.81
    m, s = column_mean_std(x)
    assert np.array_equal(m, x.mean(axis=0)) and np.array_equal(s, x.std(axis=0))


@pytest.mark.parametrize("d", [1, 3, 6, 7])
def test_numpy_twins_equal_the_compiled_kernels_to_the_last_bit(d, monkeypatch):
    """The numpy twins drift runs on a recording of moderate length (plain_below) against the
    compiled Allan, phase, clipped-mean and mean/σ kernels; small blocks so that the running
    sums cross block boundaries."""
    from imucal.algo import clipped_stats as cs

    monkeypatch.setattr(allan, "PLAIN_BLOCK_ROWS", 701)
    rng = np.random.default_rng(20 + d)
    y = rng.normal(size=(3001, d)) * 1e-2 + 0.3
    y[::97] += 0.4
    phase = allan.to_phase(y, 50.0)
    ms = np.array([1, 2, 3, 7, 50, 700, 1499, 1500])
    assert np.array_equal(allan._sums_plain(phase, ms), allan._sums(phase, ms))
    mean = y.mean(axis=0)
    for c0 in (0, 2):
        a, b = (np.zeros((len(y) + 1, d + 2)) for _ in range(2))
        allan._phase_columns_plain(y, mean, 1 / 50.0, a, c0)
        allan._phase_columns(y, mean, 1 / 50.0, b, c0)
        assert np.array_equal(a, b)
    if d > 1:
        for window in (7, 100, 1500):
            m = len(y) // window
            a, b = np.empty((m, d)), np.empty((m, d))
            cs._clipped_means_plain(y, window, 1.0, a)
            cs._clipped_means_kernel(y, window, 1.0, b)
            assert np.array_equal(a, b)
        a, b = np.empty((2, d)), np.empty((2, d))
        cs._column_mean_std_plain(y, a)
        cs._column_mean_std_kernel(y, b)
        assert np.array_equal(a, b)


def test_drift_of_a_short_recording_by_the_twins_equals_the_compiled_kernels(tmp_path):
    """drift --json of a recording under drift.PLAIN_ROWS (numpy twins) and with every kernel
    compiled (IMUCAL_JIT=always): the same bytes."""
    path = tmp_path / "still.mcap"
    simulate(SimSettings(scenario="static", seed=3, duration_s=300.0)).write(path)
    outs = []
    for env in ({}, {"IMUCAL_JIT": "always"}):
        r = subprocess.run([sys.executable, "-m", "imucal", "drift", str(path), "--json"],
                           capture_output=True, text=True, env={**os.environ, **env}, check=True)
        outs.append(r.stdout)
    assert outs[0] == outs[1] and '"allan"' in outs[0]


def test_warns_when_the_calibration_is_another_boards(tmp_path):
    # as fuse and calibrate --method preflight: a still gyro bias beyond 5 deg/s after
    # --calibration means the file is another board's (seed 0 is another board than seed 1)
    run_here("simulate", "multi-position", "-o", tmp_path / "multi.mcap", "--seed", "1")
    run_here("calibrate", tmp_path / "multi.mcap", "-o", tmp_path / "cal.json")
    for seed, other in (("0", True), ("1", False)):
        still = tmp_path / f"still{seed}.mcap"
        run_here("simulate", "static", "-o", still, "--duration", "30", "--seed", seed)
        proc = run_here("drift", still, "--calibration", tmp_path / "cal.json")
        assert ("probably another board's" in proc.stderr) is other, proc.stderr
        warnings = json.loads(run_here("drift", still, "--calibration", tmp_path / "cal.json",
                                       "--json").stdout)["warnings"]
        assert any("another board's" in w for w in warnings) is other
        bias = max(abs(b) for b in json.loads(run_here(
            "drift", still, "--calibration", tmp_path / "cal.json", "--json").stdout)
            ["gyro"]["mean"])
        assert (math.degrees(bias) > 5) is other


@pytest.mark.parametrize(("duration_s", "shown"), [(6.0, "6.0 s"), (90.0, "1.5 min")])
def test_drift_shows_a_short_recordings_length_in_seconds_or_minutes(tmp_path, duration_s, shown):
    """A 6 s log was "0.00 h" in drift's summary line: below an hour it is in seconds or
    minutes; --json keeps duration_s."""
    path = tmp_path / "s.mcap"
    simulate(SimSettings(scenario="static", seed=3, duration_s=duration_s, rate_hz=200.0)).write(path)
    proc = run_here("drift", path)
    first = proc.stdout.splitlines()[0]
    assert f"samples, {shown} at " in first, first
    out = json.loads(run_here("drift", path, "--json").stdout)
    assert out["duration_s"] == pytest.approx(duration_s, rel=0.01)  # seconds, as before
