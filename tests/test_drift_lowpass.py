"""The noise fit's start when the input does not record its low-pass (a CSV, an imported flight
log): found from the Allan curve's low-pass peak, checked against simulated truth (the same
samples as a session that records its DLPF_CFG) and against IEEE Std 952's exponentially
correlated noise; --dlpf / --bandwidth-hz."""

import json
import math

import numpy as np
import pytest
from conftest import SHARED_DATA, assert_one_line_error, broad_longest_rest, make_session, run_here
from scipy import signal

from imucal import mpu6050
from imucal.algo import allan
from imucal.algo.noise_model import LOWPASS_PEAK_FACTOR, lowpass_peak
from imucal.analysis.drift import drift
from imucal.analysis.drift_settings import DriftSettings
from imucal.errors import ImucalError
from imucal.io.load import load_imu

CASES = [(1000, 0), (1000, 1), (1000, 3), (500, 3), (200, 5), (100, 6), (250, 2)]
"""(rate Hz, DLPF_CFG) of the report (findings T6-4): at 1 kHz with DLPF 3, 500 Hz with 3, 200 Hz
with 5 and 100 Hz with 6 a CSV's white noise was "≤" 19× below the truth, or 35 % low with an
invented bias instability; and a filter near the Nyquist frequency (94 Hz at 250 Hz), whose
curve does not rise but falls slower than τ^−½ at first."""

TOLERANCE = 0.15
"""|N/truth − 1| of every axis of both inputs: 120 s at 100 Hz leave the session itself 11 %
off on one axis (seed 3)."""


def _adev(x: np.ndarray, rate: float) -> allan.AllanResult:
    return allan.oadev([x[:, None]], rate, allan.tau_grid(len(x), rate, "log", 10))


@pytest.mark.parametrize("ratio", [4, 12, 24, 100])
def test_peak_of_a_second_order_lowpass_is_half_its_period(ratio):
    """The MPU-6050's DLPF (second order; a Butterworth as the simulator has it) sampled at
    `ratio` × its bandwidth: the Allan curve peaks at ≈ 0.5/bandwidth, so the fit's start
    (LOWPASS_PEAK_FACTOR × the peak) is ≈ 1/bandwidth, the known-DLPF path's."""
    rng = np.random.default_rng(ratio)
    rate, fc = 1000.0, 1000.0 / ratio
    x = signal.sosfilt(signal.butter(2, fc / (rate / 2), output="sos"), rng.standard_normal(400_000))
    r = _adev(x, rate)
    peak = lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0])
    assert peak is not None
    assert 0.35 < peak * fc < 0.65, peak * fc
    assert 0.7 < LOWPASS_PEAK_FACTOR * peak * fc < 1.3


def test_peak_of_exponentially_correlated_noise_is_at_1_89_correlation_times():
    """IEEE Std 952 annex C: first-order Gauss-Markov noise of correlation time T has its ADEV
    maximum at τ = 1.89·T."""
    rng = np.random.default_rng(1)
    rate, corr_s = 1000.0, 0.02
    a = math.exp(-1 / (rate * corr_s))
    x = signal.lfilter([1 - a], [1, -a], rng.standard_normal(1_000_000))
    r = _adev(x, rate)
    peak = lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0])
    assert peak == pytest.approx(1.89 * corr_s, rel=0.15)


def test_white_samples_show_no_lowpass_and_quantisation_is_passed_over():
    rng = np.random.default_rng(2)
    white = rng.standard_normal(200_000)
    r = _adev(white, 100.0)
    assert lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0]) is None
    # quantisation noise (IEEE Std 952: the rate's quantisation is the difference of the
    # angle's, slope −1 at the first τ) on a filtered signal: the curve falls, then rises to
    # the filter's peak, which is the one found
    sos = signal.butter(2, 10 / 500, output="sos")
    x = (signal.sosfilt(sos, rng.standard_normal(400_001))[1:]
         + np.diff(rng.uniform(-0.5, 0.5, 400_001)) * 0.4)
    r = _adev(x, 1000.0)
    assert r.adev[1, 0] < r.adev[0, 0]  # it does fall first
    assert 0.35 < lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0]) * 10 < 0.65
    # white noise (slope −½) in front of the same filtered signal — a Gauss-Markov bias's
    # hump under white samples (findings R6-3): the curve is white from its first τ, no filter
    x = signal.sosfilt(sos, rng.standard_normal(400_000)) + rng.uniform(-0.5, 0.5, 400_000) * 0.4
    r = _adev(x, 1000.0)
    assert lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0]) is None


@pytest.mark.parametrize("ratio", [2.66, 4])
def test_a_filter_near_nyquist_ends_where_the_slope_reaches_white(ratio):
    """fs/bandwidth 2.66 (DLPF_CFG 2 at 250 Hz): no peak — the curve falls from one sample —
    but its first step is flatter than τ^−½ (σ²·τ at 65 % of N²); white noise from ≈
    1/bandwidth, where the slope first reaches WHITE_SLOPE. At 4 the curve rises (a peak)."""
    from imucal.algo.noise_model import lowpass_end

    rng = np.random.default_rng(7)
    rate = 1000.0
    fc = rate / ratio
    x = signal.sosfilt(signal.butter(2, fc / (rate / 2), output="sos"), rng.standard_normal(400_000))
    r = _adev(x, rate)
    peak = lowpass_peak(r.tau, r.adev[:, 0], r.edf[:, 0])
    if ratio < 3:
        assert peak is None
        assert 0.6 < lowpass_end(r.tau, r.adev[:, 0]) * fc < 1.3
    else:
        assert peak is not None
    white = _adev(rng.standard_normal(400_000), rate)
    assert lowpass_end(white.tau, white.adev[:, 0]) == white.tau[0]
    walk = _adev(np.cumsum(rng.standard_normal(400_000)), rate)  # no white part at all
    assert lowpass_end(walk.tau, walk.adev[:, 0]) is None


def test_a_short_recordings_wobble_is_not_a_lowpass():
    """6.5 s of white noise at 200 Hz (PX4's sample_log_small is such a bench log): the long
    τ have a few degrees of freedom and wobble up now and then; without the significance test
    a sixth of the axes got a "peak" there and a fit starting near the recording's end."""
    found = 0
    for seed in range(40):
        x = np.random.default_rng(seed).standard_normal((1300, 3))
        r = allan.oadev([x], 200.0, allan.tau_grid(1300, 200.0, "log", 10))
        found += sum(lowpass_peak(r.tau, r.adev[:, c], r.edf[:, c]) is not None
                     for c in range(3))
    assert found == 0


def test_segments_too_short_to_pass_the_filter_are_warned(pairs):
    """A gappy log whose stretches end inside the low-pass: no terms, and a warning naming
    where the fit would start and how far the stretches reach (not N from inside the filter)."""
    from dataclasses import replace

    from imucal.algo.clipped_stats import ClipSettings

    d = load_imu(pairs[1000, 3][1])
    keep = (np.arange(d.n) % 40) < 30  # 30-sample stretches: τ ≤ 7 ms, the peak at 12 ms
    n = int(keep.sum())
    gaps = np.array([[i, 10] for i in range(30, n, 30)], np.int64)
    cut = replace(d, t=d.t[keep], accel=d.accel[keep], gyro=d.gyro[keep],
                  temp=None if d.temp is None else d.temp[keep], gaps=gaps)
    assert max(s.stop - s.start for s in cut.segments()) == 30
    r = drift(cut, DriftSettings(clip=ClipSettings(window=20)))
    assert r.sensors["gyro"].term("white") == [None, None, None]
    assert any("noise terms are not fitted" in w and "record longer" in w for w in r.warnings)


@pytest.fixture(scope="module")
def pairs(sim_dir):
    """The report's sessions (static, 120 s, seed 3) and the same samples exported as CSVs."""
    out = {}
    for rate, dlpf in CASES:
        m = make_session(sim_dir, f"lp_{rate}_{dlpf}", scenario="static", seed=3,
                         duration_s=120.0, rate_hz=float(rate), dlpf_cfg=dlpf)
        c = m.with_suffix(".csv")
        if not c.exists():
            run_here("export", str(m), "-o", str(c))
        out[rate, dlpf] = m, c
    return out


@pytest.mark.parametrize("case", CASES)
def test_a_csv_gives_the_sessions_white_noise_and_invents_no_bias_instability(pairs, case):
    session, csv = pairs[case]
    m, c = load_imu(session), load_imu(csv)
    assert m.config.dlpf_cfg == case[1] and (c.config is None or c.config.dlpf_cfg is None)
    eff = m.truth_params["noise_effective"]
    rm, rc = drift(m), drift(c)
    for name in ("gyro", "accel"):
        truth = eff[f"{name}_noise_density"]
        for r in (rm, rc):
            s = r.sensors[name]
            for f in s.fits:
                w = f.terms["white"]
                assert w.value is not None, (case, name, f.chosen, w.note)
                assert abs(w.value / truth - 1) < TOLERANCE, (case, name, w.value / truth)
                assert f.terms["bias_instability"].value is None, (case, name, f.chosen)
                # the fit never starts inside the filter (≥ 0.75/bandwidth: σ²·τ within
                # 11 % of N² there for the second-order DLPF; the rest is the band-limit term)
                bw = mpu6050.DLPF_TABLE[case[1]][2 if name == "gyro" else 0]
                assert f.tau_min * bw > 0.75, (case, name, f.tau_min)
        # the same samples: the CSV's figures are the session's within 2 % (its start may be a
        # τ of the grid earlier or later)
        nm = np.array(rm.sensors[name].term("white"))
        nc = np.array(rc.sensors[name].term("white"))
        assert np.allclose(nc, nm, rtol=0.02), (case, name, nc / nm)
        st = rc.sensors[name].fit_start
        assert st.source == ("adev_slope" if case == (250, 2) else "adev_peak")
        assert st.tau_min_s == pytest.approx(1 / mpu6050.DLPF_TABLE[case[1]][2], rel=0.3)
        assert rm.sensors[name].fit_start.source == "dlpf_cfg"


def test_cli_reports_the_fit_start_and_takes_dlpf_or_bandwidth(pairs, tmp_path):
    session, csv = pairs[1000, 3]
    out = json.loads(run_here("drift", str(csv), "--json").stdout)
    for name in ("gyro", "accel"):
        st = out[name]["fit_tau_min"]
        assert st["from"] == "adev_peak" and st["bandwidth_hz"] is None
        assert st["tau_s"] == pytest.approx(LOWPASS_PEAK_FACTOR * st["adev_peak_s"])
        assert all(v is not None for v in out[name]["noise_density"])
    ses = json.loads(run_here("drift", str(session), "--json").stdout)
    assert ses["gyro"]["fit_tau_min"]["from"] == "dlpf_cfg"
    assert ses["gyro"]["fit_tau_min"]["tau_s"] == pytest.approx(1 / 42.0)
    given = json.loads(run_here("drift", str(csv), "--json", "--dlpf", "3").stdout)
    assert given["gyro"]["fit_tau_min"] == {**ses["gyro"]["fit_tau_min"], "from": "--dlpf",
                                            "adev_peak_s": given["gyro"]["fit_tau_min"]
                                            ["adev_peak_s"]}
    assert np.allclose(given["gyro"]["noise_density"], ses["gyro"]["noise_density"], rtol=1e-3)
    assert not [w for w in given["warnings"] if "inside the low-pass" in w]
    bw = json.loads(run_here("drift", str(csv), "--json", "--bandwidth-hz", "20").stdout)
    assert bw["gyro"]["fit_tau_min"]["tau_s"] == pytest.approx(0.05)
    assert bw["gyro"]["fit_tau_min"]["from"] == "--bandwidth-hz"
    assert not [w for w in bw["warnings"] if "inside the low-pass" in w]
    # a bandwidth far above the filter the curve shows: used as given, and warned
    wrong = json.loads(run_here("drift", str(csv), "--json", "--bandwidth-hz", "500").stdout)
    assert wrong["gyro"]["fit_tau_min"]["tau_s"] == pytest.approx(0.002)
    inside = [w for w in wrong["warnings"] if "inside the low-pass" in w]
    assert len(inside) == 2 and "near 41.5 Hz" in " ".join(inside), inside
    human = run_here("drift", str(csv), "--kalibr", str(tmp_path / "imu.yaml")).stdout
    assert "the Allan curve peaks at" in " ".join(human.split())
    assert "low-pass peak" in (tmp_path / "imu.yaml").read_text()
    assert_one_line_error(run_here("drift", str(session), "--dlpf", "5", check=False),
                          "records DLPF_CFG 3", "--dlpf")
    # the filter the session records: no contradiction (a batch of sessions and CSVs)
    same = json.loads(run_here("drift", str(session), "--json", "--dlpf", "3").stdout)
    assert same == ses
    assert_one_line_error(run_here("drift", str(csv), "--bandwidth-hz", "-4", check=False),
                          "--bandwidth-hz must be")
    assert_one_line_error(run_here("drift", str(csv), "--dlpf", "7", check=False),
                          "--dlpf must be 0..6")


@pytest.mark.parametrize("kw", [{"bandwidth_hz": 0.0}, {"bandwidth_hz": math.nan},
                                {"bandwidth_hz": math.inf}, {"dlpf_cfg": -1},
                                {"dlpf_cfg": 3, "bandwidth_hz": 44.0}])
def test_settings_refuse_a_bandwidth_that_is_none(kw):
    with pytest.raises(ImucalError):
        DriftSettings(**kw)


BROAD_TRIAL = SHARED_DATA / "broad" / "01_undisturbed_slow_rotation_A.mat"


@pytest.mark.skipif(not BROAD_TRIAL.exists(), reason="BROAD not present")
def test_a_real_sensors_rest_gets_one_white_noise_and_no_bias_instability():
    """The longest rest (39 s at 285.7 Hz) of BROAD trial 01, a real IMU whose filter no file
    records: its gyro's Allan curve rises to a peak at ≈ 35 ms. Fitted from one sample, x and
    y got "bias instabilities" of 680 and 410 deg/h and white-noise bounds 14× the z axis'
    density; past the peak the three axes agree and no flat term is claimed."""
    data = broad_longest_rest(BROAD_TRIAL)
    gyro = drift(data).sensors["gyro"]
    assert gyro.fit_start.source == "adev_peak" and 0.02 < gyro.fit_start.adev_peak_s < 0.06
    assert gyro.term("bias_instability") == [None, None, None]
    density = [t.value if t.value is not None else t.upper_bound
               for t in (f.terms["white"] for f in gyro.fits)]
    assert max(density) / min(density) < 1.3, density


def test_dlpf_given_for_a_csv_sets_the_motion_warnings_noise_floor(pairs):
    """A CSV counts as DLPF 0 for the motion check (the widest floor: 8× DLPF 6's at 100 Hz);
    with --dlpf 6 a wobble of 0.01 rad/s for 5 s, under DLPF 0's floor × 25, is warned."""
    from dataclasses import replace

    d = load_imu(pairs[100, 6][1])
    gyro = d.gyro.copy()
    part = (d.t > 50) & (d.t < 55)
    gyro[part] += 0.01 * np.sin(2 * np.pi * 2.0 * d.t[part])[:, None]
    wobbly = replace(d, gyro=gyro)
    assert not [w for w in drift(wobbly).warnings if "the sensor moved" in w]
    moved = [w for w in drift(wobbly, DriftSettings(dlpf_cfg=6)).warnings
             if "the sensor moved" in w]
    assert moved and "t = 5" in moved[0], moved


def _white_plus_gauss_markov(rate: float, duration_s: float, white: float, corr_s: float,
                             sigma: float, seed: int):
    """ImuData of white noise of density `white` (both sensors, no low-pass) plus a first-order
    Gauss-Markov bias of σ `sigma` and correlation time `corr_s` on every axis."""
    from imucal.io.imu_data import ImuData

    rng = np.random.default_rng(seed)
    n = int(rate * duration_s)
    a = math.exp(-1 / (rate * corr_s))

    def sensor(base: list[float]) -> np.ndarray:
        gm = signal.lfilter([1], [1, -a], rng.standard_normal((n, 3)) * sigma
                            * math.sqrt(1 - a * a), axis=0)
        return np.ascontiguousarray(rng.standard_normal((n, 3)) * white * math.sqrt(rate)
                                    + gm + np.array(base))

    return ImuData(t=np.arange(n) / rate, accel=sensor([0, 0, 9.80665]),
                   gyro=sensor([0.01, -0.02, 0.005]), temp=None, rate_hz=rate, source="csv",
                   name="gm")


@pytest.mark.parametrize(("corr_s", "sigma"), [(0.5, 2e-3), (0.2, 1e-3)])
def test_a_bias_hump_over_white_samples_is_not_a_lowpass(corr_s, sigma):
    """Findings R6-3: samples white at their own spacing (no filter) with a Gauss-Markov bias
    whose hump peaks under 1 s (1.89 correlation times). The hump was taken for the low-pass,
    the fit started past it and the gyro's noise density came out 6–26× the truth; the curve
    falls as τ^−½ from its first τ, so the fit starts there and N is the truth's."""
    truth = 8.73e-5
    gyro = drift(_white_plus_gauss_markov(1000.0, 60.0, truth, corr_s, sigma, 1)).sensors["gyro"]
    assert gyro.fit_start.source == "white"
    for n in gyro.term("white"):
        assert n is not None and abs(n / truth - 1) < 0.1, n


def test_a_fit_started_past_a_late_peak_is_warned():
    """A curve that rises from its first τ to a peak past the slowest DLPF's (0.1 s) — here a
    Gauss-Markov bias with no white noise under it — may be a bias process: the start past it
    is used but warned."""
    res = drift(_white_plus_gauss_markov(200.0, 60.0, 1e-9, 0.2, 1e-3, 2))
    gyro = res.sensors["gyro"]
    assert gyro.fit_start.source == "adev_peak" and gyro.fit_start.adev_peak_s > 0.1
    hump = [w for w in res.warnings if "a bias process, not the low-pass?" in w]
    assert len(hump) == 2 and "\n" not in hump[0]
    assert "gyro's Allan curve peaks at" in " ".join(hump), hump
