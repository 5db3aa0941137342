"""Attitude benchmark on BROAD (real IMU, optical ground truth), on simulated flights (the
``flight`` scenario and the ``drone`` scenario at several rotor-vibration levels), the sweep,
the pre-flight gyro calibration's time to accuracy, and speed on 1e6 samples.

Every method runs side by side on the same arrays: imucal's methods, VQF (``vqf`` package,
online and offline, 6D) and Madgwick / Mahony (the ``ahrs`` package, default gains). Metric:
inclination RMSE over the ``movement`` samples (../shared/data/README.md), per trial and mean.
BROAD's optical truth leads the IMU: the gyro matches the optical rate (the truth's central
difference) best 1.2–1.3 samples later on every trial, so every method's attitude, integrated
from that gyro, lags the truth by ≈ 0.7 samples, which at the trials' rates is a large,
common part of every RMSE (≈ 0.2° of 0.54°). The BROAD table is therefore printed twice: raw,
and against the truth moved by the lag estimated once per trial from the data
(:func:`truth_lag_samples`: the gyro against the optical rate, no method involved; the
strapdown step to sample k takes sample k's rate, so an attitude lags by that lag less half a
sample), the same shift for every method (a benchmark correction only, nothing a method sees).
imucal's parameters are its defaults (chosen on the simulator and on principle: τ = 3 s as
VQF's default accelerometer time constant, T = 5 s for the compensation scheme from the
simulated-flight sweep); nothing is tuned per trial.

    python bench/bench_attitude.py [--no-ahrs] [--speed-samples 1000000] [--seeds 0,1,2,3,4,5]

Bias error: the largest |estimate − truth| of any axis after the first 10 s (the simulator's
truth: its drawn bias and temperature coefficient at the sensor's temperature, less the
calibration applied; BROAD: the mean gyro over the trial's rests, where the optical rate is ≈ 0,
interpolated in time between them — :func:`broad_rest_truth`, which the output also explains). "Right or
abstains": at every such sample and axis |error| < max(5 mrad/s, 2σ) — within the target, or
the filter's own 1σ says it does not know to within it (a warming sensor's vertical axis in
level flight, which nothing in 6 axes observes). Yaw drift: the largest heading error against
the truth over the recording (6 axes have no heading reference). Per simulated case the
quaternion filter's yaw is also shown run with the simulator's true bias: the floor a bias
estimate is judged against (the rest of the yaw error: the attitude's own, the gyro's random
walk and the Earth's rate, which the truth leaves out). That truth is not the whole bias the
gyro carries: the rate random walk (2e-5 rad/s²/√Hz: 0.22 mrad/s 1σ after 120 s) and the
Earth's rate (≈ 0.05 mrad/s about the vertical) a filter's estimate follows at the still
start, so VQF can lie below that floor; :func:`whole_bias` adds them (regenerated from the
simulation), and the per-case table "yaw with the WHOLE bias" gives each method's yaw with
it — what its integration and correction cost, the bias estimate left out — beside the plain
gyro integration's (against the truth, and against the truth delayed by the DLPF's group
delay less half a sample) and the noise-driven 1σ of the heading
(:func:`noise_yaw_sigma_deg`). Coverage: the share of samples × axes
after 10 s, and the axes of the final estimate (``fuse --json``'s ``gyro_bias.final`` and
``final_sigma``), whose |error| ≤ 2σ. BROAD's truth was the median of gyro − optical rate over
the trial, itself uncertain by 0.1–1.5 mrad/s (the differentiated optical rate's noise, the
gyro's 1.065 mrad/s count steps), more than the σ after a rest; it is now the rests' mean gyro
(the first and the last rest of a trial differ by 0.02–0.53 mrad/s, printed per trial). VQF's own
σ (``biasSigma``) is scored the same way. On BROAD the coverage is also printed with the truth's
own 1σ added in quadrature (:func:`broad_truth_sigma`: the rests' mean noise, and the bias'
random walk between, within and beyond the rests, 0.06–0.18 mrad/s — as large as the
smoother's σ — at the sensor model's rate, which BROAD's consecutive rests confirm, χ²/dof
≈ 1.1 over 29 pairs); lenient where a method leans on the same rests (correlated errors), so
the strict figure stands beside it.
The same two figures for the smoother: its floor is :func:`smooth` itself with the true bias as
its offline bias trajectory (the zero-phase integration that gives its heading, and its blend),
its coverage from its bias σ over time (``fuse --json``'s ``gyro_bias`` for the smoother). The
targets keep the strict "yaw ≤ VQF's yaw"; a separate floor-adjusted count beside it takes
yaw ≤ max(VQF's yaw, the method's own true-bias floor). A floor is the method's with the true
bias, not a bound on other methods: VQF can lie below it. Beside the yaw target, per scenario,
the count a filter would reach whose bias is the whole truth until take-off and then held
(:func:`_held_start_yaw_deg`): what is left is the drift in flight, which VQF does not see
either — its yaw below such a filter's is its estimate's noise going the drift's way. Last,
per case the z bias's drift in flight (:func:`_print_z_drift`): the whole bias's, its
temperature part, and how much of it VQF's and the quaternion filter's estimates followed —
and the quaternion filter started from the whole bias exactly (:func:`_perfect_start_yaw_deg`),
which tells the yaw its in-flight learning costs from the yaw its start's estimate costs.

    python bench/bench_attitude.py --only sim --no-ahrs --seeds 6,7,8,9,10,11   # held out
"""

from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io as sio

from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData
from imucal.sim.truth import calibrated_with_truth

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "broad"
IMUCAL = {
    "accel": fuse_settings("accel"),
    "complementary K=0.98": fuse_settings("complementary", gain=0.98),
    "compensation 1st": fuse_settings("compensation", order=1),
    "compensation 3rd": fuse_settings("compensation", order=3),
    "quaternion": fuse_settings("quaternion"),
    "smoother": fuse_settings("smoother"),
    "vqf (online)": fuse_settings("vqf"),
    "vqf (offline)": fuse_settings("vqf-offline"),
}


def trials():
    for f in sorted(glob.glob(str(SHARED / "*.mat"))):
        m = sio.loadmat(f)
        fs = float(m["sampling_rate"].item())
        n = len(m["imu_acc"])
        d = ImuData(t=np.arange(n) / fs, accel=np.ascontiguousarray(m["imu_acc"]),
                    gyro=np.ascontiguousarray(m["imu_gyr"]), temp=None, rate_hz=fs,
                    source="broad", name=Path(f).stem)
        yield d, m["opt_quat"], m["movement"].ravel().astype(bool)


def _print_coverage(covs: list) -> None:
    """The summary of per-case (fraction of samples, final axes) within 2σ."""
    print(f"  coverage: {100 * np.mean([c[0] for c in covs]):.1f} % of samples, final estimate "
          f"{sum(c[1] for c in covs)}/{3 * len(covs)} axes within 2σ")


def truth_lag_samples(gyro: np.ndarray, q_true: np.ndarray, rate_hz: float) -> float:
    """The shift s (samples, a tenth's resolution over ±2) that best matches the gyro at
    i + s to the optical rate at i (the truth's central difference, in the sensor frame;
    least squares over the samples whose truth and neighbours are known)."""
    from imucal.algo import quaternion as quat

    ok = np.all(np.isfinite(q_true), axis=1)
    q = np.where(ok[:, None], q_true, [1.0, 0.0, 0.0, 0.0])
    w = np.zeros_like(gyro)
    w[1:-1] = quat.to_rotvec(quat.multiply(quat.conjugate(q[:-2]), q[2:])) * rate_hz / 2.0
    good = np.zeros(len(q), bool)
    good[3:-3] = (ok[:-2] & ok[1:-1] & ok[2:])[2:-2]
    best, lag = np.inf, 0.0
    for s in np.round(np.arange(-2.0, 2.001, 0.1), 1):
        j = int(np.floor(s))
        fr = s - j
        g = (1.0 - fr) * np.roll(gyro, -j, axis=0) + fr * np.roll(gyro, -(j + 1), axis=0)
        e = float(np.mean(np.sum((g[good] - w[good]) ** 2, axis=1)))
        if e < best:
            best, lag = e, float(s)
    return lag


def aligned_rmse_deg(q: np.ndarray, q_true: np.ndarray, mask: np.ndarray, shift: float
                     ) -> float:
    """Inclination RMSE (deg) of ``q`` at sample i against the truth's vertical at i + shift
    (linear interpolation between its samples, renormalised), over ``mask`` where both
    neighbours are known."""
    from imucal.algo.attitude import kernels

    ok = np.all(np.isfinite(q_true), axis=1)
    up_t = kernels.up_in_sensor(np.where(ok[:, None], q_true, [1.0, 0.0, 0.0, 0.0]))
    up = kernels.up_in_sensor(np.ascontiguousarray(q, float))
    j = int(np.floor(shift))
    fr = shift - j
    n = len(up)
    i = np.arange(max(0, -j), min(n, n - j - 1))
    i = i[mask[i] & ok[i + j] & ok[i + j + 1]]
    u_t = (1.0 - fr) * up_t[i + j] + fr * up_t[i + j + 1]
    u_t /= np.linalg.norm(u_t, axis=1, keepdims=True)
    u = up[i]
    ang = np.arctan2(np.linalg.norm(np.cross(u, u_t), axis=1), np.sum(u * u_t, axis=1))
    return float(np.degrees(np.sqrt(np.mean(ang ** 2))))


def broad(use_ahrs: bool) -> None:
    names = list(IMUCAL) + (["madgwick (ahrs)", "mahony (ahrs)"] if use_ahrs else [])
    rows = []
    aligned_rows = []
    best_compl = []
    for d, q_true, mask in trials():
        row = {}
        lag = truth_lag_samples(d.gyro, q_true, d.rate_hz)
        shift = 0.5 - lag  # the attitude at k holds the rate of sample k: half a sample early
        arow: dict[str, float] = {"lag": lag, "shift": shift}
        for name, s in IMUCAL.items():
            q = fuse(d, s).q
            row[name] = inclination_rmse_deg(q, q_true, mask)
            arow[name] = aligned_rmse_deg(q, q_true, mask, shift)
        best_compl.append([inclination_rmse_deg(
            fuse(d, fuse_settings("complementary", gain=k)).q, q_true, mask)
            for k in (0.9, 0.95, 0.98, 0.99, 0.995, 0.998)])
        if use_ahrs:
            from ahrs.filters import Madgwick, Mahony

            row["madgwick (ahrs)"] = inclination_rmse_deg(
                Madgwick(gyr=d.gyro, acc=d.accel, frequency=d.rate_hz).Q, q_true, mask)
            row["mahony (ahrs)"] = inclination_rmse_deg(
                Mahony(gyr=d.gyro, acc=d.accel, frequency=d.rate_hz).Q, q_true, mask)
        rows.append((d.name, row))
        aligned_rows.append((d.name, arow))
    print("BROAD, inclination RMSE (deg) over the movement samples")
    short = [n.replace(" (online)", "").replace(" (offline)", "-off")[:13] for n in names]
    print(f"{'trial':34s} " + " ".join(f"{s:>13s}" for s in short))
    for name, row in rows:
        print(f"{name[:34]:34s} " + " ".join(f"{row[n]:13.3f}" for n in names))
    mean = {n: float(np.mean([r[n] for _, r in rows])) for n in names}
    print(f"{'mean':34s} " + " ".join(f"{mean[n]:13.3f}" for n in names))
    bc = np.mean(best_compl, axis=0)
    print(f"best-tuned complementary (K grid 0.9…0.998, chosen on BROAD itself): "
          f"{bc.min():.3f}° — compensation 3rd order: {mean['compensation 3rd']:.3f}°")
    print("per trial: smoother ≤ offline VQF, quaternion ≤ 1.1 × VQF")
    for name, row in rows:
        s, vo = row["smoother"], row["vqf (offline)"]
        q, v = row["quaternion"], row["vqf (online)"]
        print(f"  {name[:34]:34s} {'yes' if s <= vo else 'NO ':3s} ({s / vo:.4f})  "
              f"{'yes' if q <= 1.1 * v else 'NO ':3s} ({q / v:.4f})")
    _print_aligned(aligned_rows, rows)
    print(f"targets: smoother {mean['smoother']:.3f} < VQF offline {mean['vqf (offline)']:.3f}: "
          f"{mean['smoother'] < mean['vqf (offline)']}; quaternion {mean['quaternion']:.3f} ≤ "
          f"1.1 × VQF online {mean['vqf (online)']:.3f}: "
          f"{mean['quaternion'] <= 1.1 * mean['vqf (online)']}; compensation beats the best "
          f"complementary: {mean['compensation 3rd'] < bc.min()}")


def _print_aligned(aligned: list[tuple[str, dict]], raw: list[tuple[str, dict]]) -> None:
    """imucal's methods against BROAD's truth moved by its lag (module docstring), and the
    smoother against offline VQF per trial, raw and aligned."""
    names = list(IMUCAL)
    short = [n.replace(" (online)", "").replace(" (offline)", "-off")[:13] for n in names]
    print("BROAD aligned: the same, against the truth moved by the lag estimated per trial from "
          "the gyro and the optical rate (the same shift for every method)")
    print(f"{'trial':26s} {'lag':>4s} {'shift':>5s} " + " ".join(f"{s:>13s}" for s in short))
    for name, row in aligned:
        print(f"{name[:26]:26s} {row['lag']:+4.1f} {row['shift']:+5.1f} "
              + " ".join(f"{row[n]:13.3f}" for n in names))
    print(f"{'mean':37s}"
          + " ".join(f"{float(np.mean([r[n] for _, r in aligned])):13.3f}" for n in names))
    print("per trial: smoother / offline VQF, raw and aligned")
    for (name, row), (_, arow) in zip(raw, aligned, strict=True):
        s, vo = row["smoother"], row["vqf (offline)"]
        sa, va = arow["smoother"], arow["vqf (offline)"]
        print(f"  {name[:34]:34s} raw {s:.4f} / {vo:.4f} {'yes' if s <= vo else 'NO ':3s} "
              f"({s / vo:.4f})   aligned {sa:.4f} / {va:.4f} {'yes' if sa <= va else 'NO ':3s} "
              f"({sa / va:.4f})")
    nr = sum(r["smoother"] <= r["vqf (offline)"] for _, r in raw)
    na = sum(r["smoother"] <= r["vqf (offline)"] for _, r in aligned)
    print(f"  smoother ≤ offline VQF: raw {nr}/{len(raw)}, aligned {na}/{len(aligned)} trials")


def speed(n: int) -> None:
    d0, _, _ = next(trials())
    reps = int(np.ceil(n / d0.n))
    gyro = np.tile(d0.gyro, (reps, 1))[:n]
    accel = np.tile(d0.accel, (reps, 1))[:n]
    d = ImuData(t=np.arange(n) / d0.rate_hz, accel=accel, gyro=gyro, temp=None,
                rate_hz=d0.rate_hz, source="broad", name="tiled")
    small = ImuData(t=d.t[:2000], accel=accel[:2000], gyro=gyro[:2000], temp=None,
                    rate_hz=d.rate_hz, source="broad", name="warm")
    print(f"\nspeed on {n:,} samples (samples/s, best of 3; numba kernels compiled beforehand)")
    out = {}
    for name, s in IMUCAL.items():
        fuse(small, s)
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            fuse(d, s)
            best = min(best, time.perf_counter() - t0)
        out[name] = n / best
        print(f"  {name:22s} {n / best / 1e6:8.2f} M samples/s")
    print(f"  causal methods vs VQF batch ({out['vqf (online)'] / 1e6:.2f} M/s): " + ", ".join(
        f"{k} {v / out['vqf (online)']:.2f}×" for k, v in out.items()
        if k in ("complementary K=0.98", "compensation 3rd", "quaternion")))
    print(f"  smoother vs VQF offline: {out['smoother'] / out['vqf (offline)']:.2f}×")




def reference_free(seeds=range(30)) -> None:
    """How well the reference-free score picks the complementary gain truth would pick: sweep's
    default grid and refinement, with and without truth, on simulated 120 s flights (seeds 0–9
    tried the score's variants, 10–19 held out, 20–29 fresh after both); the ratio is the truth
    RMSE at the reference-free choice over the truth-best RMSE (imucal/analysis/fuse.py
    reference_free_score, README "sweep")."""
    import statistics
    import tempfile

    from imucal.analysis.fuse import sweep
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    print("\nreference-free complementary gain choice on simulated 120 s flights (hover pauses):")
    ratios: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            p = Path(tmp) / f"f{seed}.mcap"
            simulate(SimSettings(scenario="flight", seed=seed)).write(p)
            d = load_imu(p)
            truth = sweep(d, "complementary", None, d.truth_q)
            try:
                free = sweep(d, "complementary", None, None)
            except ImucalError as exc:
                print(f"  seed {seed}: {exc}")
                continue
            at = inclination_rmse_deg(fuse(d, fuse_settings("complementary",
                                                              gain=free.best)).q, d.truth_q)
            ratios[seed] = at / truth.best_score
            edge = " (no optimum inside the grid)" if any(
                "no optimum" in w for w in free.warnings) else ""
            print(f"  seed {seed}: truth picks K = {truth.best:.4f} ({truth.best_score:.3f}°), "
                  f"reference-free picks K = {free.best:.4f}{edge} (truth RMSE there {at:.3f}°, "
                  f"ratio {ratios[seed]:.3f})")
    for name, lo, hi in (("seeds 0–9 (tuned)", 0, 10), ("seeds 10–19 (held out)", 10, 20),
                         ("seeds 20–29 (fresh)", 20, 30)):
        r = [v for k, v in ratios.items() if lo <= k < hi]
        if r:
            print(f"  {name}: ratio median {statistics.median(r):.3f}, worst {max(r):.3f}")


COMPARED = ("vqf", "vqf-offline", "quaternion", "smoother", "compensation", "gyro")


def _yaw_drift_deg(q: np.ndarray, q_true: np.ndarray) -> float:
    from imucal.algo import quaternion as quat

    ok = np.all(np.isfinite(q_true), axis=1)
    e = quat.multiply(q[ok], quat.conjugate(q_true[ok]))
    _, _, y = quat.to_euler(e)
    y = np.degrees(np.unwrap(y))
    return float(np.abs(y - y[0]).max())


def _bias_error(bias, t: np.ndarray, truth: np.ndarray) -> float | None:
    if bias is None or np.ndim(bias) != 2:
        return None
    sel = t > t[0] + 10.0
    return float(np.abs(np.asarray(bias)[sel] - truth[sel]).max())


def _right_or_abstains(r, t: np.ndarray, truth: np.ndarray) -> bool | None:
    """|error| < max(5 mrad/s, 2σ) at every sample after the first 10 s and every axis."""
    if r.bias is None or r.bias_sigma is None or np.ndim(r.bias) != 2:
        return None
    sel = t > t[0] + 10.0
    e = np.abs(np.asarray(r.bias)[sel] - truth[sel])
    return bool(np.all(e < np.maximum(0.005, 2.0 * np.asarray(r.bias_sigma)[sel])))


def _coverage(r, t: np.ndarray, truth: np.ndarray, truth_sigma: np.ndarray | None = None
              ) -> tuple[float, int]:
    """A method's bias σ against its error (the quaternion filter's, the smoother's): the
    fraction of the samples × axes after the first 10 s with |error| ≤ 2σ, and the axes of the
    final estimate (fuse --json's gyro_bias.final and final_sigma) within 2σ. ``truth_sigma``
    (N×3): the truth's own 1σ (BROAD's, :func:`broad_truth_sigma`), added to the method's in
    quadrature — as if the two errors were independent; where both lean on the same rest
    samples they are correlated and the test is lenient, so the strict figure (truth exact) is
    printed beside it."""
    sel = t > t[0] + 10.0
    e = np.abs(np.asarray(r.bias)[sel] - truth[sel])
    sg = np.asarray(r.bias_sigma)[sel]
    if truth_sigma is not None:  # the truth's own σ, in quadrature (independent errors)
        sg = np.sqrt(np.square(sg) + np.square(truth_sigma[sel]))
    return float(np.mean(e <= 2.0 * sg)), int(np.sum(e[-1] <= 2.0 * sg[-1]))


def _yaw_sigma_deg(r, t: np.ndarray) -> float:
    """The heading's 1σ the filter's own bias σ implies at the end: ∫ σ dt (the bias error
    held, so the integral adds linearly; σ the RMS of the three axes, as the vertical one is
    a mix of them), deg — a yardstick for the yaw differences between two filters."""
    sg = np.sqrt(np.mean(np.square(np.asarray(r.bias_sigma)), axis=1))
    return float(np.degrees(np.sum(0.5 * (sg[1:] + sg[:-1]) * np.diff(t))))


def _oracle_yaw_deg(d: ImuData, q_true: np.ndarray, truth_bias: np.ndarray) -> float:
    """The quaternion filter's yaw drift given the simulator's true bias (no estimate): what
    the rest of the yaw error (the attitude's own, the gyro's random walk and the Earth's rate,
    which the truth leaves out) costs, the floor a bias estimate is judged against (the
    method's settings, METHOD_QUATERNION: its turn test; the anchors need an estimate)."""
    from imucal.algo.attitude.quaternion_filter import METHOD_QUATERNION, run_quaternion_filter
    from imucal.algo.attitude.tilt import initial_attitude

    r = run_quaternion_filter(d.gyro, d.accel, d.t, initial_attitude(d.accel, d.rate_hz),
                              METHOD_QUATERNION, bias=truth_bias)
    return _yaw_drift_deg(r.q, q_true)


def whole_bias(st: Any, d: ImuData, truth_bias: np.ndarray) -> np.ndarray:
    """The whole gyro bias a filter sees in the simulated session of ``st`` (SimSettings),
    calibrated as :func:`calibrated_with_truth` made ``d`` and ``truth_bias``: that truth (the
    temperature coefficient at the sensor's temperature less the calibration's offset) plus
    what it leaves out because no calibration removes it — the gyro's rate random walk (the
    simulator's ``gyro_random_walk``, regenerated by running the same simulation again and
    keeping its steps, through the calibration's matrix) and the Earth's rate
    (``earth_rate_enu``, in the sensor frame by the true attitude). N×3, rad/s. With it, a
    filter's yaw is what its integration and correction cost, the bias estimate left out."""
    from unittest import mock

    from imucal.algo import quaternion as quat
    from imucal.sim import simulator as simmod
    from imucal.sim.sensor_model import random_walk_steps

    steps: list[np.ndarray] = []

    def keep(rng, density, n, dt):
        x = random_walk_steps(rng, density, n, dt)
        steps.append(x)
        return x

    sim = simmod.simulate(st)
    counters = []
    with mock.patch.object(simmod, "random_walk_steps", keep):
        for b in sim.blocks():
            counters.append(b.counter)
    walk = np.cumsum(np.vstack(steps[1::2]), axis=0)  # each block: accelerometer, then gyro
    walk = walk[np.concatenate(counters) * sim.step]  # at the output samples
    assert d.truth_params is not None and d.truth_q is not None and len(walk) == d.n
    m = np.array(d.truth_params["gyro_calibration"]["matrix"])
    earth = quat.rotate_inverse(d.truth_q, np.broadcast_to(
        np.asarray(d.truth_params["earth_rate_enu"], float), (d.n, 3)))
    return truth_bias + walk @ m.T + earth


def _vqf_fixed_yaw_deg(d: ImuData, q_true: np.ndarray, bias: np.ndarray) -> float:
    """VQF's (online, 6D) yaw drift with its bias estimation off and ``bias`` (N×3) removed
    from the gyro first: VQF's integration and correction alone, as the floors are ours."""
    from vqf import VQF

    f = VQF(float(np.median(np.diff(d.t))), restBiasEstEnabled=False,
            motionBiasEstEnabled=False)
    q = f.updateBatch(np.ascontiguousarray(d.gyro - bias, dtype=np.float64),
                      np.ascontiguousarray(d.accel, dtype=np.float64))["quat6D"]
    return _yaw_drift_deg(q, q_true)


def _strapdown_floors(d: ImuData, q_true: np.ndarray, bias: np.ndarray
                      ) -> tuple[float, float, float]:
    """The yaw drift of the gyro integration alone with ``bias`` removed, against the truth
    at each sample's instant and against the truth that instant less the net delay of the
    samples' attitude: the DLPF's group delay (a second-order Butterworth at the configured
    gyro bandwidth: √2/(2π·f_c), 5.4 ms at DLPF_CFG 3) less half a sample (each reading is
    integrated over the interval that ends at it) — what is left with it is the gyro's own
    noise; and, against the truth, integrated on the true sample instants (the simulator's
    ``true_rate_hz``; NaN with gaps) instead of the recording's timebase, the device clock's,
    which runs up to ±1e-3 off (``host_clock_error``) and scales every integrated angle by
    that (on a drone's hundreds of degrees of turning, more than a degree of heading)."""
    from imucal import mpu6050
    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.gyro_integration import strapdown

    q = strapdown(d.gyro, d.t, q_true[0], bias=bias)
    assert d.truth_params is not None and d.truth_omega is not None
    bw = mpu6050.DLPF_TABLE[int(d.truth_params["dlpf_cfg"])][2]
    delay = np.sqrt(2.0) / (2.0 * np.pi * bw) - 0.5 / d.rate_hz
    late = quat.multiply(q_true, quat.from_rotvec(-d.truth_omega * delay))
    true_t = float("nan")
    if not len(d.gaps):
        t = d.t[0] + np.arange(d.n) / float(d.truth_params["true_rate_hz"])
        true_t = _yaw_drift_deg(strapdown(d.gyro, t, q_true[0], bias=bias), q_true)
    return _yaw_drift_deg(q, q_true), _yaw_drift_deg(q, late), true_t


def noise_yaw_sigma_deg(d: ImuData, rest_s: float) -> float:
    """The heading's 1σ at the end of a recording that any unbiased estimator must have when
    the vertical bias is known only from a still start of ``rest_s`` seconds (level flight:
    nothing else observes it), from the simulator's gyro noise alone: the start's mean off by
    N/√rest_s, held for the flight time T; the rate random walk q, ∫ of which spreads as
    q·√(T³/3); the angle random walk N·√T. deg. (The temperature coefficient, drawn within
    the datasheet's bound, is not noise and not counted.)"""
    assert d.truth_params is not None
    nz = d.truth_params["noise"]
    n, q = nz["gyro_noise_density"], nz["gyro_random_walk"]
    big_t = float(d.t[-1] - d.t[0]) - rest_s
    var = (n * big_t) ** 2 / max(rest_s, 1e-9) + q * q * big_t ** 3 / 3.0 + n * n * big_t
    return float(np.degrees(np.sqrt(var)))


def _oracle_smoother_yaw_deg(d: ImuData, q_true: np.ndarray, truth_bias: np.ndarray) -> float:
    """The smoother's yaw drift given the simulator's true bias: :func:`smooth` itself (its
    zero-phase integration, blend weight, forward–backward passes and vertical turn, default
    settings, on the same gyro the quaternion floor uses) with its offline bias trajectory
    replaced by the truth (σ 0: the blend weight then counts no bias error) — the turns it
    leaves out still its own. The smoother's floor, as :func:`_oracle_yaw_deg` is the
    quaternion filter's."""
    from unittest import mock

    from imucal.algo.attitude import smoother as sm

    own = sm._offline_bias

    def true_bias(gyro, accel, t, rate_hz, s, temp):
        _, _, turns, scale = own(gyro, accel, t, rate_hz, s, temp)
        return truth_bias, np.zeros_like(truth_bias), turns, scale

    with mock.patch.object(sm, "_offline_bias", true_bias):
        q, _ = sm.smooth(d.gyro, d.accel, d.t, d.rate_hz, temp=d.temp)
    return _yaw_drift_deg(q, q_true)


def _row(d: ImuData, q_true: np.ndarray, truth_bias: np.ndarray, mask=None,
         oracle: bool = False, truth_sigma: np.ndarray | None = None,
         sim: Any = None) -> dict:
    row: dict[str, Any] = {}
    z_est: dict[str, np.ndarray] = {}  # the z bias estimates (in-flight drift, _print_z_drift)
    for m in COMPARED:
        t0 = time.perf_counter()
        r = fuse(d, fuse_settings(m))
        el = time.perf_counter() - t0
        if m in ("vqf", "quaternion") and r.bias is not None and np.ndim(r.bias) == 2:
            z_est[m] = np.asarray(r.bias)[:, 2]
        row[m] = (inclination_rmse_deg(r.q, q_true, mask), _yaw_drift_deg(r.q, q_true),
                  _bias_error(r.bias, d.t, truth_bias), d.n / el,
                  _right_or_abstains(r, d.t, truth_bias))
        if m == "quaternion":
            row["coverage"] = _coverage(r, d.t, truth_bias)
            row["yaw_sigma"] = _yaw_sigma_deg(r, d.t)
        if m == "smoother":
            row["coverage_s"] = _coverage(r, d.t, truth_bias)
        if m in ("vqf", "vqf-offline"):  # VQF's own biasSigma (fuse --json's sigma)
            row[f"coverage {m}"] = _coverage(r, d.t, truth_bias)
        if truth_sigma is not None and m in ("vqf", "vqf-offline", "quaternion", "smoother"):
            row[f"coverage+truth {m}"] = _coverage(r, d.t, truth_bias, truth_sigma)
    row["oracle"] = _oracle_yaw_deg(d, q_true, truth_bias) if oracle else None
    row["oracle_s"] = _oracle_smoother_yaw_deg(d, q_true, truth_bias) if oracle else None
    row["whole"] = None
    if oracle and sim is not None:  # the floors with the whole bias (SimSettings ``sim``)
        from imucal.algo.attitude.offline_bias import first_rest

        wb = whole_bias(sim, d, truth_bias)
        fr = first_rest(d.gyro, d.accel, d.t, d.rate_hz)
        rest_s = 0.0 if fr is None or fr[0] != 0 else float(d.t[fr[1] - 1] - d.t[0])
        row["whole"] = (_oracle_yaw_deg(d, q_true, wb), _vqf_fixed_yaw_deg(d, q_true, wb),
                        _oracle_smoother_yaw_deg(d, q_true, wb),
                        noise_yaw_sigma_deg(d, rest_s) if rest_s > 0 else float("nan"),
                        *_strapdown_floors(d, q_true, wb))
        row["held_start"] = _held_start_yaw_deg(d, q_true, wb, fr) if rest_s > 0 else None
        if rest_s > 0 and len(z_est) == 2:
            j = fr[1] - 1  # the end of the still start
            ps_yaw, ps_z = _perfect_start_yaw_deg(d, q_true, wb, fr)
            row["z_drift"] = (wb[-1, 2] - wb[j, 2], truth_bias[-1, 2] - truth_bias[j, 2],
                              z_est["vqf"][-1] - z_est["vqf"][j],
                              z_est["quaternion"][-1] - z_est["quaternion"][j],
                              ps_z[-1] - ps_z[j], ps_yaw)
    return row


def _perfect_start_yaw_deg(d: ImuData, q_true: np.ndarray, wb: np.ndarray,
                           rest: tuple[int, int]) -> tuple[float, np.ndarray]:
    """The quaternion method as ``fuse`` runs it (its settings, temperature, start attitude),
    but started from the whole bias ``wb`` exactly — its mean over the first second of the
    still start ``rest`` ([0, j) rows: the filter's start is its first sample's, and a drone
    idling before take-off warms up through its still start), σ 0.02 mrad/s on each axis — in
    place of the still start's estimate, and then learning as it does: its yaw drift (deg) and
    its z bias estimate (N). What the recording's own information does to the bias with a
    perfect start: the yaw the learning costs or saves, the start's estimate left out."""
    from unittest import mock

    import imucal.analysis.fuse as fuse_mod

    own = fuse_mod.run_quaternion_filter
    b0 = wb[:max(min(rest[1], int(round(d.rate_hz))), 1)].mean(axis=0)

    def perfect(*args, **kw):
        kw["b0"], kw["b0_sigma"] = b0, np.full(3, PERFECT_START_SIGMA_RAD_S)
        return own(*args, **kw)

    with mock.patch.object(fuse_mod, "run_quaternion_filter", perfect):
        r = fuse(d, fuse_settings("quaternion"))
    assert r.bias is not None
    return _yaw_drift_deg(r.q, q_true), np.asarray(r.bias)[:, 2]


PERFECT_START_SIGMA_RAD_S = 2e-5
"""The σ :func:`_perfect_start_yaw_deg` gives its exact start (0.02 mrad/s: the whole bias's own
rate random walk over a still start of a few seconds, 2e-5 rad/s²/√Hz · √4 s, is twice that)."""


Z_DRIFT_BINS = (0.0, 0.15, 0.4, 0.8, np.inf)
"""|in-flight drift of the whole z bias| bins (mrad/s) of :func:`_print_z_drift`."""


def _print_z_drift(rows: list[tuple[str, dict]]) -> None:
    """Per case the z bias's drift in flight (sensor z, the end of the still start to the end):
    the whole bias's, its temperature part (the simulator's truth), VQF's and the quaternion
    filter's change of estimate, and the quaternion filter's with a perfect start
    (:func:`_perfect_start_yaw_deg`); then per scenario the least-squares slope of each
    change on the whole bias's drift (1: follows it, 0: holds its start) and the yaw wins
    (quaternion ≤ VQF) by the drift's size (:data:`Z_DRIFT_BINS`)."""
    zr = [(n, r) for n, r in rows if r.get("z_drift") is not None]
    if not zr:
        return
    print("in-flight drift of the z gyro bias (sensor z, mrad/s, from the end of the still start "
          "to the end): the whole bias's (whole_bias), its temperature part (the truth), the "
          "change of VQF's estimate and the quaternion filter's, and the quaternion filter's "
          "started from the whole bias exactly (_perfect_start_yaw_deg) with its yaw beside "
          "the two yaws")
    print(f"  {'case':28s} {'whole':>7s} {'temp.':>7s} {'VQF':>7s} {'quat.':>7s} {'perfect':>8s}"
          f"   {'yaw VQF':>7s} {'quat.':>6s} {'perfect start':>13s}")
    for name, row in zr:
        w, tp, v, q, ps, py = row["z_drift"]
        print(f"  {name[:28]:28s} {w * 1e3:7.3f} {tp * 1e3:7.3f} {v * 1e3:7.3f} {q * 1e3:7.3f} "
              f"{ps * 1e3:8.3f}   {row['vqf'][1]:7.2f} {row['quaternion'][1]:6.2f} {py:13.2f}")
    for kind in dict.fromkeys(n.split()[0] for n, _ in zr):
        z = np.array([r["z_drift"] for n, r in zr if n.split()[0] == kind])
        yq = np.array([r["quaternion"][1] for n, r in zr if n.split()[0] == kind])
        yv = np.array([r["vqf"][1] for n, r in zr if n.split()[0] == kind])
        w = z[:, 0]
        den = float(np.sum((w - w.mean()) ** 2))

        def slope(c: np.ndarray, w=w, den=den) -> float:
            return float(np.sum((w - w.mean()) * (c - c.mean())) / den) if den > 0 else np.nan
        bins = []
        for lo, hi in zip(Z_DRIFT_BINS[:-1], Z_DRIFT_BINS[1:], strict=True):
            m = (np.abs(w) * 1e3 >= lo) & (np.abs(w) * 1e3 < hi)
            if m.any():
                bins.append(f"[{lo:g}, {hi:g}) {int(np.sum(yq[m] <= yv[m]))}/{int(m.sum())}")
        print(f"  {kind}: slope on the whole bias's drift — VQF {slope(z[:, 2]):.2f}, quaternion "
              f"{slope(z[:, 3]):.2f}, perfect start {slope(z[:, 4]):.2f}; quaternion yaw ≤ VQF's "
              f"by |drift| (mrad/s): " + ", ".join(bins) + f"; perfect start ≤ VQF "
              f"{int(np.sum(z[:, 5] <= yv))}/{len(yv)}")


def _held_start_yaw_deg(d: ImuData, q_true: np.ndarray, wb: np.ndarray,
                        rest: tuple[int, int]) -> float:
    """The quaternion filter's yaw drift given the whole bias ``wb`` exactly until the end of
    the still start ``rest`` ([0, j) rows) and held at its value there after it: the best any
    estimator can do that knows the bias perfectly at take-off and learns nothing in flight
    (where six axes do not observe the vertical axis's drift with the warming sensor's
    temperature and the rate random walk) — the yaw target beside it."""
    from imucal.algo.attitude.quaternion_filter import METHOD_QUATERNION, run_quaternion_filter
    from imucal.algo.attitude.tilt import initial_attitude

    b = wb.copy()
    b[rest[1]:] = wb[rest[1] - 1]
    r = run_quaternion_filter(d.gyro, d.accel, d.t, initial_attitude(d.accel, d.rate_hz),
                              METHOD_QUATERNION, bias=b)
    return _yaw_drift_deg(r.q, q_true)


def _print_held(rows: list[tuple[str, dict]]) -> None:
    """The count of :func:`_held_start_yaw_deg` at or below VQF's yaw beside the quaternion
    filter's own."""
    held = [(n, r["held_start"], r["vqf"][1], r["quaternion"][1]) for n, r in rows
            if r.get("held_start") is not None]
    if not held:
        return
    print("  the whole bias exact until take-off (the end of the still start), held after it "
          "(_held_start_yaw_deg: nothing learnt in flight), per scenario: its yaw ≤ VQF's in "
          "how many cases, against the quaternion filter's count, and the medians:")
    for kind in dict.fromkeys(x[0].split()[0] for x in held):
        h, v, q = (np.array([x[i] for x in held if x[0].split()[0] == kind]) for i in (1, 2, 3))
        print(f"    {kind}: held start {int(np.sum(h <= v))}/{len(h)}, quaternion "
              f"{int(np.sum(q <= v))}/{len(h)}; median held start {np.median(h):.2f}°, "
              f"quaternion {np.median(q):.2f}°, VQF {np.median(v):.2f}°")


def _print_rows(title: str, rows: list[tuple[str, dict]]) -> dict:
    print(f"\n{title}")
    print(f"{'case':28s} " + " ".join(f"{m:>24s}" for m in COMPARED))
    print(f"{'':28s} " + " ".join(f"{'incl° yaw° bias mrad/s':>24s}" for _ in COMPARED))
    for name, row in rows:
        cells = []
        for m in COMPARED:
            rm, yw, be, _, _ = row[m]
            cells.append(f"{rm:6.2f} {yw:6.2f} " + (f"{be * 1e3:6.2f}" if be is not None
                                                   else f"{'—':>6s}"))
        print(f"{name[:28]:28s} " + " ".join(f"{c:>24s}" for c in cells))
    worst = {}
    checks = []
    for name, row in rows:
        q, v, s, vo = row["quaternion"][0], row["vqf"][0], row["smoother"][0], \
            row["vqf-offline"][0]
        ok = (q <= 1.1 * v, s <= vo, row["quaternion"][1] <= row["vqf"][1],
              row["smoother"][1] <= row["vqf-offline"][1],
              (row["quaternion"][2] or 0) <= 0.005, (row["smoother"][2] or 0) <= 0.005,
              row["quaternion"][4] is not False, row["smoother"][4] is not False)
        checks.append((name, ok))
        worst[name] = (q / v, s / vo, row["quaternion"][1], row["vqf"][1], row["smoother"][1],
                       row["vqf-offline"][1])
    print("targets per case (quaternion ≤ 1.1×VQF, smoother ≤ offline VQF, quaternion yaw ≤ "
          "VQF yaw, smoother yaw ≤ offline VQF yaw, quaternion / smoother bias ≤ 5 mrad/s, "
          "quaternion / smoother bias right or abstains):")
    for name, ok in checks:
        w = worst[name]
        print(f"  {name[:28]:28s} " + " ".join("yes" if x else "NO " for x in ok)
              + f"   ratios q/VQF {w[0]:.2f}, smoother/offline {w[1]:.2f}, yaw {w[2]:.2f}° vs "
              f"VQF {w[3]:.2f}°, smoother {w[4]:.2f}° vs offline {w[5]:.2f}°")
    print("  met in " + ", ".join(f"{sum(c[1][i] for c in checks)}/{len(checks)}" for i in
                                  range(len(checks[0][1]))) + " cases")
    if rows[0][1]["oracle"] is not None:
        fq = sum(row["quaternion"][1] <= max(row["vqf"][1], row["oracle"]) for _, row in rows)
        fs = sum(row["smoother"][1] <= max(row["vqf-offline"][1], row["oracle_s"])
                 for _, row in rows)
        print(f"  floor-adjusted yaw (NOT the strict yaw targets above, which stand): yaw ≤ "
              f"max(VQF's yaw, the method's own yaw with the true bias) — quaternion vs VQF "
              f"{fq}/{len(rows)}, smoother vs offline VQF {fs}/{len(rows)} cases")
        # Whether the per-case yaw target can be met at all: the same filter told the bias'
        # whole deterministic part (its start and its temperature coefficient, the truth)
        # still has the gyro's rate random walk to meet; where VQF's yaw is below that, VQF's
        # estimate went the random walk's way, which no estimate of the bias can know.
        for who, own, peer, key in (("quaternion filter", "oracle", "vqf", "VQF's"),
                                    ("smoother", "oracle_s", "vqf-offline", "offline VQF's")):
            lose = [name for name, row in rows if row[own] > row[peer][1]]
            print(f"  the {who} told the true bias (start and temperature coefficient exact; "
                  f"only the rate random walk unknown): yaw ≤ {key} in "
                  f"{len(rows) - len(lose)}/{len(rows)} cases"
                  + (f"; above it in {', '.join(lose)}" if lose else ""))
    print("quaternion filter per case: yaw drift against VQF's"
          + (" and the same filter's with the true bias (the floor a bias estimate is judged "
             "against)" if rows[0][1]["oracle"] is not None else "")
          + "; the heading's 1σ its bias σ implies (∫σ dt); its bias σ against its error "
          "(samples × axes after 10 s within 2σ; axes of the final estimate, fuse --json's "
          "final and final_sigma, within 2σ)")
    for name, row in rows:
        cov, end = row["coverage"]
        orc = f", true-bias {row['oracle']:6.2f}°" if row["oracle"] is not None else ""
        print(f"  {name[:28]:28s} yaw {row['quaternion'][1]:6.2f}° vs VQF {row['vqf'][1]:6.2f}°"
              f"{orc}, 1σ from the bias σ {row['yaw_sigma']:6.2f}°; within 2σ: "
              f"{100 * cov:5.1f} % of samples, final {end}/3 axes")
    _print_coverage([row["coverage"] for _, row in rows])
    print("smoother per case: yaw drift against offline VQF's"
          + (" and the smoother's with the true bias (its floor: smooth() with the truth as "
             "its offline bias trajectory)" if rows[0][1]["oracle_s"] is not None else "")
          + "; its bias σ against its error (samples × axes after 10 s within 2σ; axes of the "
          "final estimate, fuse --json's final and final_sigma, within 2σ)")
    for name, row in rows:
        cov, end = row["coverage_s"]
        orc = f", true-bias {row['oracle_s']:6.2f}°" if row["oracle_s"] is not None else ""
        print(f"  {name[:28]:28s} yaw {row['smoother'][1]:6.2f}° vs offline VQF "
              f"{row['vqf-offline'][1]:6.2f}°{orc}; within 2σ: {100 * cov:5.1f} % of samples, "
              f"final {end}/3 axes")
    _print_coverage([row["coverage_s"] for _, row in rows])
    if rows[0][1].get("whole") is not None:
        _print_whole(rows)
        _print_held(rows)
        _print_z_drift(rows)
    for m in ("vqf", "vqf-offline"):
        covs = [row[f"coverage {m}"] for _, row in rows]
        print(f"{m}: its own bias σ (biasSigma, the worst direction's, fuse --json's sigma) "
              f"against its error: {100 * np.mean([c[0] for c in covs]):.1f} % of samples × "
              f"axes after 10 s within 2σ, final estimate {sum(c[1] for c in covs)}/"
              f"{3 * len(covs)} axes")
    if "coverage+truth smoother" in rows[0][1]:
        print("with the truth's own 1σ (broad_truth_sigma: its rests' mean noise and the bias' "
              "random walk between and within them) added in quadrature — lenient where the "
              "method leans on the same rests, so the strict figures above stand beside it:")
        for m in ("quaternion", "smoother", "vqf", "vqf-offline"):
            covs = [row[f"coverage+truth {m}"] for _, row in rows]
            print(f"  {m:12s} {100 * np.mean([c[0] for c in covs]):5.1f} % of samples × axes "
                  f"after 10 s within 2σ, final estimate {sum(c[1] for c in covs)}/"
                  f"{3 * len(covs)} axes; per case "
                  + " ".join(f"{100 * c[0]:.1f}" for c in covs))
    speeds = {m: np.mean([row[m][3] for _, row in rows]) for m in COMPARED}
    print("  mean speed, M samples/s: " + ", ".join(f"{m} {v / 1e6:.2f}" for m, v in
                                                   speeds.items()))
    return dict(rows)


def _print_whole(rows: list[tuple[str, dict]]) -> None:
    """The yaw floors with the whole bias (:func:`whole_bias`) beside the estimates' yaw."""
    print("yaw with the WHOLE bias (whole_bias: the truth above plus the gyro's rate random "
          "walk and the Earth's rate, which the truth above leaves out and a filter's estimate "
          "follows — VQF's yaw below the true-bias floor is that, not a better integration): "
          "the quaternion filter's, VQF's (its bias estimation off) and the smoother's; the "
          "rest is the gyro integration's own (strapdown: the gyro alone, the whole bias "
          "removed), the DLPF's delay against the truth's instant (strapdown against the "
          "truth delayed by it) and, where turning adds up, the device clock's error (strapdown "
          "on the true sample instants: _strapdown_floors). Beside them the noise-driven "
          "1σ of any unbiased estimator (noise_yaw_sigma_deg: the still start's mean, the rate "
          "and angle random walks, at the end)")
    print(f"  {'case':28s} {'quaternion':>10s} {'VQF':>7s} {'smoother':>9s} {'off.VQF':>8s}"
          f"   {'floors: quaternion':>18s} {'VQF':>6s} {'smoother':>9s} {'strapdown':>9s} "
          f"{'delayed':>8s} {'true t':>7s}   {'noise 1σ':>8s}")
    for name, row in rows:
        fq, fv, fs, sg, sd, sl, st = row["whole"]
        print(f"  {name[:28]:28s} {row['quaternion'][1]:10.2f} {row['vqf'][1]:7.2f} "
              f"{row['smoother'][1]:9.2f} {row['vqf-offline'][1]:8.2f}   {fq:18.2f} {fv:6.2f} "
              f"{fs:9.2f} {sd:9.2f} {sl:8.2f} {st:7.2f}   {sg:8.2f}")
    d = np.array([row["whole"][0] - row["whole"][1] for _, row in rows])
    gap = np.array([row["quaternion"][1] - row["vqf"][1] for _, row in rows])
    sg = np.array([row["whole"][3] for _, row in rows])
    print(f"  whole-bias floors, quaternion − VQF: max |difference| {np.abs(d).max():.3f}°; "
          f"the cases where the quaternion filter's yaw is above VQF's: "
          + (", ".join(f"{n} by {g:.2f}° ({g / s:.2f} noise σ)" for (n, _), g, s
                       in zip(rows, gap, sg, strict=True) if g > 0) or "none"))


BROAD_REST_RATE_DPS = 0.5
"""A BROAD sample is at rest for the bias truth when it is not a ``movement`` sample and the
optical rate, averaged over 0.5 s, is below this (its noise at rest: a median 0.02–0.12 deg/s)."""


def broad_rest_truth(d: ImuData, q_true: np.ndarray, mask: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, float]:
    """BROAD's gyro bias truth (N×3, rad/s): the mean gyro over each rest of ≥ 2 s (not
    ``movement``, the 0.5 s optical rate below :data:`BROAD_REST_RATE_DPS`: nothing turns, so
    the gyro reads its bias), interpolated in time between the rests (held before the first
    and after the last). The rest mask, and the largest difference (rad/s, any axis) between
    the first and the last rest's means: what the bias moved across the trial, the truth's
    own uncertainty. The mean, not the median: the gyro's counts are 1.065 mrad/s apart and a
    rest's median snaps to one of them (the first and last rests' medians differ by exactly 0
    or one count on every trial), where the mean resolves well below a count (the 10 %
    trimmed mean is within 0.11 mrad/s of it)."""
    from scipy.ndimage import uniform_filter1d

    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.offline_bias import bias_trajectory

    ok = np.all(np.isfinite(q_true), axis=1)
    q = np.where(ok[:, None], q_true, [1.0, 0, 0, 0])
    w = np.zeros((d.n, 3))
    w[:-1] = quat.to_rotvec(quat.multiply(quat.conjugate(q[:-1]), q[1:])) * d.rate_hz
    good = np.zeros(d.n, bool)
    good[:-1] = ok[:-1] & ok[1:]
    w[~good] = 0.0
    rate = np.linalg.norm(uniform_filter1d(w, max(1, int(0.5 * d.rate_hz)), axis=0), axis=1)
    rest = ~mask & good & (rate < np.radians(BROAD_REST_RATE_DPS))
    m = int(2.0 * d.rate_hz)
    truth = bias_trajectory(d.t, d.gyro, rest, min_samples=m)
    dd = np.diff(np.concatenate([[0], rest.astype(int), [0]]))
    runs = [(a, b) for a, b in zip(np.flatnonzero(dd == 1), np.flatnonzero(dd == -1),
                                   strict=True) if b - a >= m]
    moved = float(np.abs(d.gyro[slice(*runs[0])].mean(axis=0)
                         - d.gyro[slice(*runs[-1])].mean(axis=0)).max()) if runs else np.nan
    return truth, rest, moved


def _rest_runs(rest: np.ndarray, m: int) -> list[tuple[int, int]]:
    """The runs [a, b) of ``rest`` at least ``m`` samples long (those the truth averages)."""
    dd = np.diff(np.concatenate([[0], rest.astype(int), [0]]))
    return [(a, b) for a, b in zip(np.flatnonzero(dd == 1).tolist(),
                                   np.flatnonzero(dd == -1).tolist(), strict=True) if b - a >= m]


def broad_truth_sigma(d: ImuData, rest: np.ndarray, rate_random_walk: float | None = None
                      ) -> tuple[np.ndarray, float, int]:
    """The 1σ (N×3, rad/s) of :func:`broad_rest_truth`'s truth against the bias itself, and
    the χ² per degree of freedom of the consecutive rests' differences under the same model
    (with their number of pairs): the bias a random walk (``rate_random_walk``, rad/s/√s;
    None: the drift smoother's sensor model), each rest's mean gyro its mean over the rest
    plus the noise of that mean (batch means of 0.5 s, as the smoother weighs a rest). The
    truth at t, w₁·M₁ + w₂·M₂ (the two rests' means interpolated at their mean times, one held
    before the first and after the last), misses b(t) by the Brownian motion's
    Var(b(t) − Σ wᵢ·b̄ᵢ) = q·(t − 2Σ wᵢ·E min(t, uᵢ) + Σ wᵢwⱼ·E min(uᵢ, uⱼ)), uᵢ uniform over
    rest i, plus Σ wᵢ²·Var(noise of Mᵢ): within a long rest its ends as well as between rests
    and beyond them. χ² ≈ 1 says BROAD's rests move as the model says."""
    from imucal.algo.attitude.drift_smoother import DEFAULT_DRIFT, _mean_variance

    q = (DEFAULT_DRIFT.rate_random_walk if rate_random_walk is None else rate_random_walk) ** 2
    t = d.t - d.t[0]
    runs = _rest_runs(rest, int(2.0 * d.rate_hz))
    if not runs:
        return np.full((d.n, 3), np.inf), float("nan"), 0
    lo = np.array([t[a] for a, _ in runs])
    hi = np.array([t[b - 1] for _, b in runs])
    tc = np.array([t[a:b].mean() for a, b in runs])
    v = np.array([_mean_variance(d.gyro[a:b], d.rate_hz, 0.5) for a, b in runs])  # K×3
    means = np.array([d.gyro[a:b].mean(axis=0) for a, b in runs])
    k = len(runs)
    i1 = np.clip(np.searchsorted(tc, t) - 1, 0, k - 1)
    i2 = np.minimum(i1 + 1, k - 1)
    span = np.where(i2 > i1, tc[i2] - tc[i1], 1.0)
    w2 = np.where(i2 > i1, np.clip((t - tc[i1]) / span, 0.0, 1.0), 0.0)
    w1 = 1.0 - w2

    def e_min_t(i: np.ndarray) -> np.ndarray:  # E min(t, u), u uniform over rest i
        a, b = lo[i], hi[i]
        inside = ((t * t - a * a) / 2.0 + t * (b - t)) / np.maximum(b - a, 1e-12)
        return np.where(t <= a, t, np.where(t >= b, (a + b) / 2.0, inside))

    e_self = lo + (hi - lo) / 3.0  # E min(u, u'), u, u' uniform over the same rest
    e_cross = (lo[i1] + hi[i1]) / 2.0  # rest i1 before rest i2: E min = E u₁
    var_b = (t - 2.0 * (w1 * e_min_t(i1) + w2 * e_min_t(i2)) + w1 ** 2 * e_self[i1]
             + w2 ** 2 * e_self[i2] + 2.0 * w1 * w2 * np.where(i2 > i1, e_cross, e_self[i1]))
    var = q * np.maximum(var_b, 0.0)[:, None] + w1[:, None] ** 2 * v[i1] \
        + (w2 ** 2 * (i2 > i1))[:, None] * v[i2]
    # the consecutive rests: Var(M₂ − M₁) = q·(tc₂ − tc₁ − (L₁ + L₂)/6) + the two means'
    # noise (E(b̄₂ − b̄₁)² of the Brownian motion, L a rest's length)
    if k < 2:
        return np.sqrt(var), float("nan"), 0
    dm = np.diff(means, axis=0)
    dv = q * (np.diff(tc) - (hi[:-1] - lo[:-1]) / 6.0 - (hi[1:] - lo[1:]) / 6.0)[:, None] \
        + v[:-1] + v[1:]
    return np.sqrt(var), float(np.mean(dm ** 2 / dv)), k - 1


def broad_bias_yaw() -> None:
    """BROAD with yaw drift and bias error (truth bias: :func:`broad_rest_truth`)."""
    rows = []
    moved = []
    for d, q_true, mask in trials():
        truth, rest, mv = broad_rest_truth(d, q_true, mask)
        ts, chi2, pairs = broad_truth_sigma(d, rest)
        moved.append((d.name, float(rest.sum()) / d.rate_hz, mv, ts, chi2, pairs))
        rows.append((d.name, _row(d, q_true, truth, mask, truth_sigma=ts)))
    print("\nBROAD bias truth: the mean gyro over the trial's rests (not `movement`, optical "
          f"rate over 0.5 s < {BROAD_REST_RATE_DPS:g} deg/s, each rest ≥ 2 s), interpolated in "
          "time between them — at rest the gyro reads its bias. Not the median of gyro − "
          "optical rate over the trial (uncertain by 0.1–1.6 mrad/s: the optical rate's "
          "differentiation noise and the gyro's 1.065 mrad/s count step), nor a rest's median "
          "(it snaps to a count). How far the bias moved from the first rest to the last, the "
          "truth's own uncertainty between them:")
    for name, secs, mv, ts, chi2, pairs in moved:
        print(f"  {name[:34]:34s} rest {secs:5.1f} s, first vs last rest {mv * 1e3:5.2f} mrad/s,"
              f" truth 1σ median {np.median(ts) * 1e3:5.3f} max {ts.max() * 1e3:5.3f} mrad/s, "
              f"consecutive rests χ²/dof {chi2:4.2f} ({pairs} pairs)")
    n_p = sum(m[5] for m in moved)
    chi = sum(m[4] * m[5] for m in moved if m[5]) / max(n_p, 1)
    print(f"  the truth's 1σ (broad_truth_sigma): its rests' mean noise and the bias' random "
          f"walk at the sensor model's rate, which BROAD's own consecutive rests confirm: χ²/dof "
          f"{chi:.2f} over {n_p} pairs × 3 axes")
    _print_rows("BROAD: inclination RMSE over movement, yaw drift, bias error against the rests' "
                "truth", rows)


def simulated(seeds: list[int]) -> None:
    import tempfile

    from imucal.sim.simulator import SimSettings, simulate

    cases = [(f"flight seed {s}", SimSettings(scenario="flight", seed=s)) for s in seeds]
    vib = (0.5, 1.5, 3.0)
    cases += [(f"drone seed {s} {v:g} g", SimSettings(scenario="drone", seed=s, vibration_g=v))
              for s in seeds for v in vib]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, st in cases:
            p = Path(tmp) / "s.mcap"
            simulate(st).write(p)
            d, truth = calibrated_with_truth(p)
            assert d.truth_q is not None  # the simulator's recordings carry it
            rows.append((name, _row(d, d.truth_q, truth, oracle=True, sim=st)))
    _print_rows("simulated flights (calibrated, gyro bias 0.3 deg/s off): inclination RMSE, "
                "yaw drift, bias error", rows)


def _rest_error(d: ImuData, truth: np.ndarray, r: tuple[int, int] | None,
                b: np.ndarray | None = None) -> float:
    """The largest |bias − truth| of a rest [a, b) (mrad/s; its mean gyro unless ``b``)."""
    if r is None:
        return float("nan")
    m = d.gyro[r[0]:r[1]].mean(axis=0) if b is None else b
    return float(np.abs(m - truth[(r[0] + r[1]) // 2]).max()) * 1e3


TURNS = ((8.0, 3.0), (10.0, 2.0), (4.0, 3.0))
"""Slow yaw turns put before a simulated still start: rate (deg/s) falling to 0 over s."""


def slow_turn(seeds: list[int]) -> None:
    """The pre-flight rest behind a slow turn into the still start (issue 13's leftovers): the
    bias error of the stretch :func:`rest_mask` alone passes (the finder every pre-flight
    method used) against :func:`initial_bias` (one rate held, the finder they all use now),
    and each method's inclination RMSE and yaw drift with the turn against without it."""
    import tempfile

    from imucal.algo.attitude.offline_bias import first_rest, initial_bias
    from imucal.sim.simulator import SimSettings, simulate
    from imucal.sim.truth import with_slow_turn

    methods = ("complementary", "compensation", "gyro", "vqf", "vqf-offline", "quaternion",
               "smoother")
    print("\nslow yaw turn before the still start (60 s, drones at 1.5 g; the methods' figures "
          "with the turn → without it; yaw drift over the whole recording, inclination over "
          "the original's samples):")
    print(f"{'case':34s} {'bias err mrad/s':>22s}   " + " ".join(f"{m[:12]:>25s}"
                                                              for m in methods))
    print(f"{'':34s} {'rest_mask now':>22s}   " + " ".join(f"{'incl°       yaw°':>25s}"
                                                            for _ in methods))
    with tempfile.TemporaryDirectory() as tmp:
        for kind, seed in [("flight", s) for s in seeds] + [("drone", s) for s in seeds[:4]]:
            p = Path(tmp) / "t.mcap"
            simulate(SimSettings(scenario=kind, seed=seed, duration_s=60.0,
                                 vibration_g=1.5 if kind == "drone" else None)).write(p)
            d, truth = calibrated_with_truth(p)
            assert d.truth_q is not None
            base = {m: fuse(d, fuse_settings(m)).q for m in methods}
            for rate, secs in TURNS:
                dd, tr = with_slow_turn(d, truth, rate, secs)
                assert dd.truth_q is not None
                old = first_rest(dd.gyro, dd.accel, dd.t, dd.rate_hz)
                b = initial_bias(dd.gyro, dd.accel, dd.t, dd.rate_hz)
                found = first_rest(dd.gyro, dd.accel, dd.t, dd.rate_hz, strict=True)

                after = dd.t >= secs
                cells = []
                for m in methods:
                    q = fuse(dd, fuse_settings(m)).q
                    cells.append(f"{inclination_rmse_deg(q[after], dd.truth_q[after]):5.2f}→"
                                 f"{inclination_rmse_deg(base[m], d.truth_q):5.2f} "
                                 f"{_yaw_drift_deg(q, dd.truth_q):6.1f}→"
                                 f"{_yaw_drift_deg(base[m], d.truth_q):5.1f}")
                name = f"{kind} {seed}, {rate:g} deg/s → 0 in {secs:g} s"
                print(f"{name:34s} {_rest_error(dd, tr, old):10.2f} "
                      f"{_rest_error(dd, tr, found, b):10.2f}   "
                      + " ".join(f"{c:>25s}" for c in cells), flush=True)


def sweep_bench() -> None:
    """The old fixed grid against the log-T grid with refinement, on 120 s flights."""
    import tempfile

    from imucal.analysis.fuse import parse_range, sweep
    from imucal.sim.simulator import SimSettings, simulate

    print("\nsweep: K grid 0:1:0.05 vs log grid of T refined (Brent in log T), "
          "complementary, 120 s flights")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (1, 2, 3):
            p = Path(tmp) / "f.mcap"
            simulate(SimSettings(scenario="flight", seed=seed)).write(p)
            d, _ = calibrated_with_truth(p, 0.0)
            old = sweep(d, "complementary", parse_range("0:1:0.05"), d.truth_q)
            t0 = time.perf_counter()
            new = sweep(d, "complementary", None, d.truth_q)
            el = time.perf_counter() - t0
            dense = parse_range("0.95:0.9999:0.0001")
            brute = sweep(d, "complementary", dense, d.truth_q)
            print(f"  seed {seed}: grid best K {old.best:.2f} {np.nanmin(old.scores):.3f}°; "
                  f"refined K {new.best:.5f} (T {new.best_time_constant_s:.3f} s) "
                  f"{new.best_score:.3f}° in {len(new.values)} evaluations, {el:.1f} s; dense "
                  f"K grid (step 1e-4) best {np.nanmin(brute.scores):.3f}° → refined/dense "
                  f"{new.best_score / np.nanmin(brute.scores):.4f}")
            for method in ("compensation", "quaternion"):
                r = sweep(d, method, None, d.truth_q)
                print(f"    {method}: best {r.parameter} {r.best:.3g} s, {r.best_score:.3f}° "
                      f"({len(r.values)} evaluations)")


def preflight_curves(seeds: list[int]) -> None:
    """Time to accuracy of the gyro bias standing on the ground: the pre-flight loop, plain
    averaging of the gyro, and the quaternion filter's Kalman in-run estimate."""
    import tempfile

    from imucal.algo.attitude.preflight import preflight_loop, running_mean, sensor_drift
    from imucal.algo.attitude.quaternion_filter import run_quaternion_filter
    from imucal.algo.attitude.tilt import initial_attitude
    from imucal.sim.simulator import SimSettings, simulate

    times = (1, 2, 5, 10, 20, 30, 60, 120)
    print("\npre-flight gyro calibration: bias error of the horizontal axes (mrad/s, worst "
          "of x, y) after t s on the ground; truth = the bias at that instant (warming)")
    print(f"{'case':26s} {'method':10s} " + " ".join(f"{t:>6d}s" for t in times))
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for vib in (0.0, 1.0, 3.0):
                p = Path(tmp) / "g.mcap"
                simulate(SimSettings(scenario="preflight", seed=seed, duration_s=125.0,
                                     vibration_g=vib)).write(p)
                d, truth = calibrated_with_truth(p, 1.0)
                q0 = initial_attitude(d.accel, d.rate_hz)
                q, dd = preflight_loop(d.gyro, d.accel, d.t, q0)
                est = {"loop": sensor_drift(q, dd), "mean": running_mean(d.gyro),
                       "kalman": run_quaternion_filter(d.gyro, d.accel, d.t, q0).bias}
                for name, b in est.items():
                    cells = []
                    for ts in times:
                        k = min(int(np.searchsorted(d.t, ts)), d.n - 1)
                        cells.append(f"{np.abs(b[k, :2] - truth[k, :2]).max() * 1e3:7.3f}")
                    print(f"{f'seed {seed}, {vib:g} g idling':26s} {name:10s} " + " ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-ahrs", action="store_true")
    ap.add_argument("--speed-samples", type=int, default=1_000_000)
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    ap.add_argument("--only", default="", help="comma list of sections: broad, broad-bias, "
                    "sim, sweep, preflight, turn, speed, free")
    a = ap.parse_args()
    seeds = [int(x) for x in a.seeds.split(",")]
    only = set(a.only.split(",")) if a.only else {"broad", "broad-bias", "sim", "sweep",
                                                  "preflight", "turn", "speed", "free"}
    if not SHARED.exists() and only & {"broad", "broad-bias", "speed"}:
        raise SystemExit("../shared/data/broad not found")
    if "broad" in only:
        broad(not a.no_ahrs)
    if "broad-bias" in only:
        broad_bias_yaw()
    if "sim" in only:
        simulated(seeds)
    if "sweep" in only:
        sweep_bench()
    if "preflight" in only:
        preflight_curves(seeds)
    if "turn" in only:
        slow_turn(seeds)
    if "speed" in only:
        speed(a.speed_samples)
    if "free" in only:
        reference_free()


if __name__ == "__main__":
    main()
