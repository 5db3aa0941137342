"""drift's Gauss–Markov term (imucal/algo/noise_model.py): a first-order Gauss–Markov bias's
hump fitted as its own term — σ and correlation time against the simulator's truth, the white
noise density under it right — and absent on sensors without one (docs/conventions.md §3.4)."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import SHARED_DATA, broad_longest_rest, run_here

from imucal.algo import allan
from imucal.algo import noise_model as nm
from imucal.analysis.drift import drift
from imucal.analysis.drift_settings import DriftSettings
from imucal.errors import ImucalError
from imucal.io.load import load_imu
from imucal.mpu6050 import G0
from imucal.sim.sensor_model import (
    DEFAULT_NOISE,
    GaussMarkov,
    NoiseSettings,
    gauss_markov_reference,
)
from imucal.sim.simulator import SimSettings, simulate


def test_the_closed_form_has_the_standards_limits_and_peak():
    """IEEE Std 952 annex C: inside T_c the process is a random walk of rate q_c
    (σ² = q_c·τ/3), far past it white noise of density √q_c·T_c (σ² = q_c·T_c²/τ, less
    1.5·q_c·T_c³/τ²), and its ADEV peaks at 1.89·T_c; the series taken for small τ/T_c joins
    the closed form."""
    corr = 0.2
    small = np.array([1e-6, 1e-5, 1e-4])
    assert np.allclose(nm.gauss_markov_avar(small, corr), small / 3 * (1 - 3 * small / (4 * corr)),
                       rtol=1e-6)
    big = np.array([1e3, 1e4])
    assert np.allclose(nm.gauss_markov_avar(big, corr), corr**2 / big * (1 - 1.5 * corr / big),
                       rtol=1e-6)
    tau = np.exp(np.linspace(math.log(0.01), math.log(10), 20001))
    peak = tau[np.argmax(np.sqrt(nm.gauss_markov_avar(tau, corr)) / 1.0)]
    assert abs(peak / (1.89 * corr) - 1) < 0.01
    edge = 0.05 * corr * np.array([1 - 1e-9, 1 + 1e-9])
    below, above = nm.gauss_markov_avar(edge, corr)
    assert abs(below / above - 1) < 1e-8


def test_simulated_gauss_markov_has_the_closed_forms_allan_curve():
    """The simulator's process (σ 2 mrad/s, T_c 0.05 s, 1 kHz, 600 s), block by block, is the
    plain recursion on the same draws, and its overlapping ADEV (allantools' oadev) is the
    closed form's within its own 99 % interval at every τ from 20 samples to 5 s (the closed
    form is of a process averaged over τ; a single sample of the discrete one differs by
    √(3/2) at τ = one sample, much less from a few on)."""
    sigma, corr, dt = 2e-3, 0.05, 1e-3
    rng = np.random.default_rng(4)
    gm = GaussMarkov(rng, sigma, corr, dt)
    x = np.concatenate([gm.steps(rng, n) for n in (8192, 100, 3, 591_705)])
    ref = gauss_markov_reference(np.random.default_rng(4), sigma, corr, dt, 20_000)
    assert np.allclose(x[:20_000], ref, rtol=1e-12, atol=1e-15)
    assert abs(x.std() / sigma - 1) < 0.05
    r = allan.oadev([x], 1 / dt, allan.tau_grid(len(x), 1 / dt, "log", 5))
    keep = (r.tau >= 20 * dt) & (r.tau <= 5.0)
    q = 2 * sigma**2 / corr
    want = np.sqrt(q * nm.gauss_markov_avar(r.tau[keep], corr))
    lo, hi = allan.confidence_interval(r.adev[keep], r.edf[keep], 0.99)
    assert np.all((lo <= want[:, None]) & (want[:, None] <= hi)), (r.tau[keep], r.adev[keep] / want[:, None])


def _session(tmp_path, corr_s: float, dlpf: int, seed: int, gyro_dps: float = 0.1,
             accel_mg: float = 5.0, duration_s: float = 120.0):
    noise = replace(DEFAULT_NOISE, gyro_gm_sigma=math.radians(gyro_dps), gyro_gm_tau_s=corr_s,
                    accel_gm_sigma=accel_mg * 1e-3 * G0, accel_gm_tau_s=corr_s)
    sim = simulate(SimSettings("static", seed=seed, rate_hz=1000, dlpf_cfg=dlpf,
                               duration_s=duration_s, noise=noise))
    path = tmp_path / f"gm_{corr_s}_{dlpf}.mcap"
    sim.write(path)
    return load_imu(path), sim


@pytest.mark.parametrize(("corr_s", "dlpf", "seed", "as_csv"), [
    (0.05, 0, 1, False), (0.2, 0, 3, True), (0.5, 0, 2, False), (0.2, 1, 2, True)])
def test_the_hump_is_fitted_and_the_white_noise_under_it_is_right(tmp_path, corr_s, dlpf,
                                                                  seed, as_csv):
    """1 kHz, 120 s, white noise at the datasheet density and a Gauss–Markov bias on all six
    axes (gyro σ 0.1 deg/s, accelerometer 5 mg). Without the term the white density came out
    22–38 % low (τ_c 0.05 and 0.2 s; behind DLPF 1, 184 Hz, as a CSV with --dlpf 1) or not at
    all (the gyro at τ_c 0.05 s: "not resolved"): the hump's rise was taken for quantisation
    and a bias instability. Now: N within 10 % on every axis, σ within 20 %, T_c within 35 %
    (120 s hold 240 correlation times of 0.5 s: a few % of σ² from the samples alone), no bias
    instability; the JSON says it (keys beside the old ones)."""
    data, sim = _session(tmp_path, corr_s, dlpf, seed)
    settings = DriftSettings()
    if as_csv:  # the samples as a CSV: the filter not recorded
        data = replace(data, config=None)
        settings = DriftSettings(dlpf_cfg=dlpf) if dlpf else settings
    res = drift(data, settings)
    eff = sim.effective_noise()
    truth = {"gyro": (eff["gyro_noise_density"], math.radians(0.1)),
             "accel": (eff["accel_noise_density"], 5e-3 * G0)}
    for name, (n_true, sigma_true) in truth.items():
        s = res.sensors[name]
        for f in s.fits:
            gm = f.terms["gauss_markov"]
            assert "gauss_markov" in f.chosen and gm.value is not None, (name, f.chosen, gm.note)
            assert abs(f.terms["white"].value / n_true - 1) < 0.10, (name, f.terms["white"])
            assert abs(gm.value / sigma_true - 1) < 0.20, (name, gm.value)
            assert abs(gm.correlation_time_s / corr_s - 1) < 0.35, (name, gm.correlation_time_s)
            lo, hi = gm.correlation_time_ci
            assert lo < gm.correlation_time_s < hi
            assert f.terms["bias_instability"].value is None
        out = res.to_json()[name]
        assert out["gauss_markov_sigma"] == s.term("gauss_markov")
        assert out["gauss_markov_tau_c_s"] == s.correlation_times()
        assert out["units"]["gauss_markov_tau_c_s"] == "s"
        term = out["noise_terms"][0]["terms"]["gauss_markov"]
        assert term["tau_c_s"] == s.fits[0].terms["gauss_markov"].correlation_time_s
        assert len(term["tau_c_ci68"]) == 2
    notes = res.kalibr()["notes"]
    assert any(n.startswith("gyroscope: a Gauss–Markov bias (x σ") for n in notes), notes


def test_no_hump_is_fitted_on_sensors_without_one(tmp_path):
    """The simulator's plain sensors (white noise, bias random walk; 1 kHz DLPF 0 as a CSV,
    100 Hz DLPF 3): no Gauss–Markov term on any axis, its keys null, and the figures as before
    the term existed (the white noise within 5 % of the truth)."""
    for rate, dlpf, seed in ((1000, 0, 1), (100, 3, 4)):
        sim = simulate(SimSettings("static", seed=seed, rate_hz=rate, dlpf_cfg=dlpf,
                                   duration_s=300.0))
        path = tmp_path / f"plain_{rate}.mcap"
        sim.write(path)
        data = load_imu(path)
        res = drift(replace(data, config=None) if rate == 1000 else data)
        eff = sim.effective_noise()
        for name in ("gyro", "accel"):
            s = res.sensors[name]
            assert s.term("gauss_markov") == [None] * 3
            assert res.to_json()[name]["gauss_markov_tau_c_s"] == [None] * 3
            for f in s.fits:
                assert "gauss_markov" not in f.chosen
                assert f.terms["gauss_markov"].note
                assert abs(f.terms["white"].value / eff[f"{name}_noise_density"] - 1) < 0.05
        assert not any("Gauss" in n for n in res.kalibr()["notes"])


BROAD_09 = SHARED_DATA / "broad" / "09_undisturbed_fast_rotation_with_breaks_B.mat"


@pytest.mark.skipif(not BROAD_09.exists(), reason="BROAD not present")
def test_a_real_sensors_vibration_bump_is_no_gauss_markov_hump():
    """BROAD trial 09's longest rest (30 s at 285.7 Hz): the gyro's y axis has a bump at
    ≈ 40 ms whose curve then falls back faster than τ^−½ (σ√τ from 1.8e-4 to 6e-5 rad/s·√s
    over two decades: a vibration's peak, not a Gauss–Markov process, whose σ²τ never falls).
    A Gauss–Markov term fits it better than the power laws at short τ but lies 1.5–3× above
    the curve past it: it is refused, and the fit is the one without the term."""
    data = broad_longest_rest(BROAD_09)
    gyro = drift(data).sensors["gyro"]
    assert gyro.term("gauss_markov") == [None] * 3
    assert "past it lies" in gyro.fits[1].terms["gauss_markov"].note


def test_cli_reports_the_hump_and_the_simulator_takes_one(tmp_path):
    """`simulate --gyro-gm σ τc` makes the bias; `drift --json` gives its σ and τ_c (new keys:
    the old ones unchanged in meaning), the human table a row for it, the Kalibr file a
    comment (its values stay the white noise and the random walk)."""
    mcap = tmp_path / "gm.mcap"
    run_here("simulate", "static", "-o", mcap, "--rate", "1000", "--dlpf", "0", "--duration",
             "60", "--seed", "5", "--gyro-gm", "0.1", "0.05")
    out = json.loads(run_here("drift", mcap, "--json", "--kalibr", tmp_path / "k.yaml").stdout)
    g = out["gyro"]
    assert all(abs(v / math.radians(0.1) - 1) < 0.2 for v in g["gauss_markov_sigma"])
    assert all(abs(v / 0.05 - 1) < 0.35 for v in g["gauss_markov_tau_c_s"])
    assert out["accel"]["gauss_markov_sigma"] == [None] * 3  # none simulated there
    assert out["kalibr"]["gyroscope_noise_density"] == max(g["noise_density"])
    assert "# gyroscope: a Gauss–Markov bias" in (tmp_path / "k.yaml").read_text()
    human = run_here("drift", mcap).stdout
    gyro_table, accel_table = human.split("accelerometer\n")
    assert "Gauss–Markov" in gyro_table and "Gauss–Markov" not in accel_table


@pytest.mark.parametrize("kw", [dict(gyro_gm_sigma=1e-3), dict(accel_gm_sigma=-1.0),
                                dict(gyro_gm_sigma=float("nan"), gyro_gm_tau_s=1.0)])
def test_the_simulators_settings_refuse_a_gauss_markov_without_a_time(kw):
    with pytest.raises(ImucalError):
        NoiseSettings(**kw)
