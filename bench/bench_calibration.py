"""Calibration benchmark: accuracy against truth and the Cramér–Rao bound, the thesis'
observations on samples per pose, the imu_tk and Ferraris reference results, and speed.

    python bench/bench_calibration.py [--trials 200]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from imucal.algo import multi_position as mp
from imucal.algo import six_position as sp
from imucal.algo import static_intervals as si

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
G = 9.81
SIGMA = 400e-6 * 9.80665 * math.sqrt(2 * 1.11 * 44.0)  # datasheet density through DLPF 3
TRUE = (np.array([0.30, -0.25, 0.55]), np.array([1.021, 0.984, 1.012]),
        np.array([0.0080, -0.0060, 0.0090]))
NAMES = ["b_x m/s²", "b_y m/s²", "b_z m/s²", "s_x", "s_y", "s_z", "α_yz rad", "α_zy rad",
         "α_zx rad"]


def poses(n: int, rng) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def trial(rng, n_poses: int, spp: int, rw: float = 0.0, rate: float = 100.0,
          use: str = "means"):
    b, s, a = TRUE
    ups = poses(n_poses, rng)
    f = np.repeat(ups * G, spp, axis=0)
    x = f @ mp.forward_matrix(s, a).T + b + rng.normal(0, SIGMA, f.shape)
    drift = np.zeros(3)
    if rw > 0:  # bias random walk over the whole session (m/s³/√Hz)
        walk = np.cumsum(rng.normal(0, rw / math.sqrt(rate), f.shape), axis=0)
        drift = walk.mean(axis=0)
        x += walk
    fit = mp.fit_poses(list(x.reshape(n_poses, spp, 3)), G) if use == "means" else mp.fit(x, G)
    est = np.concatenate([fit.bias, fit.scale, fit.angles])
    truth = np.concatenate([b + drift, s, a])
    return est - truth, fit, f


def monte_carlo(trials: int, use: str) -> None:
    rng = np.random.default_rng(1)
    errs, times = [], []
    crbs = []
    for _ in range(trials):
        t0 = time.perf_counter()
        e, fit, f = trial(rng, 26, 4000, use=use)
        times.append(time.perf_counter() - t0)
        errs.append(e)
        crbs.append(np.diag(mp.cramer_rao(*TRUE, f, SIGMA)))
    rmse = np.sqrt(np.mean(np.square(errs), axis=0))
    crb = np.sqrt(np.mean(crbs, axis=0))
    print(f"\nMonte-Carlo ({use}): {trials} trials, 26 random poses × 4000 samples, white noise "
          f"σ = {SIGMA * 1e3:.1f} mm/s² per axis (datasheet density, DLPF 3)")
    print(f"{'parameter':10s} {'truth':>10s} {'last est.':>12s} {'RMSE':>10s} {'CRB':>10s} "
          f"{'RMSE/CRB':>9s}")
    truth = np.concatenate(TRUE)
    last = truth + errs[-1]
    for i, name in enumerate(NAMES):
        print(f"{name:10s} {truth[i]:10.5f} {last[i]:12.6f} {rmse[i]:10.3e} {crb[i]:10.3e} "
              f"{rmse[i] / crb[i]:9.3f}")
    print(f"mean RMSE/CRB {np.mean(rmse / crb):.3f} (target within 10 % of the bound); "
          f"fit time {np.median(times) * 1e3:.0f} ms per 104 000-sample fit")


def samples_per_pose() -> None:
    print("\nRMSE against samples per pose (26 poses, 40 trials each): white noise only, "
          "with a bias random walk of 1e-4 m/s³/√Hz at 100 Hz (the simulator's default), and the "
          "thesis' per-sample fit (white noise)")
    print(f"{'N/pose':>7s} {'bias RMSE':>11s} {'×√N':>8s} {'scale RMSE':>11s} | "
          f"{'bias RMSE (RW)':>14s} {'scale RMSE (RW)':>15s} {'scale (samples)':>14s}")
    rng = np.random.default_rng(2)
    for n in (250, 500, 1000, 2000, 4000, 7000, 10000, 20000):
        w = np.array([trial(rng, 26, n)[0] for _ in range(40)])
        r = np.array([trial(rng, 26, n, rw=1e-4)[0] for _ in range(40)])
        ps = np.array([trial(rng, 26, n, use="samples")[0] for _ in range(20)])
        sp_ = np.sqrt(np.mean(ps[:, 3:6] ** 2))
        bw = np.sqrt(np.mean(w[:, :3] ** 2))
        sw = np.sqrt(np.mean(w[:, 3:6] ** 2))
        br = np.sqrt(np.mean(r[:, :3] ** 2))
        sr = np.sqrt(np.mean(r[:, 3:6] ** 2))
        print(f"{n:7d} {bw:11.2e} {bw * math.sqrt(n):8.4f} {sw:11.2e} | {br:14.2e} {sr:15.2e}"
          f" {sp_:14.2e}")


def imu_tk() -> None:
    d = SHARED / "imu_tk_xsens"
    if not d.exists():
        print("\nimu_tk data not found; skipped")
        return
    acc = np.loadtxt(d / "xsens_acc.mat")
    gyr = np.loadtxt(d / "xsens_gyro.mat")
    t, x, g = acc[:, 0], acc[:, 1:], gyr[:, 1:]
    from imucal.algo.imu_tk import imu_tk as imu_tk_procedure

    r = imu_tk_procedure(t, x, g)
    k, ivs, fit, u = r.multiplier, r.intervals, r.fit, r.upper
    print("\nimu_tk xsens data, imu_tk's settings (summed cost, first 100 samples per interval):")
    print(f"  multiplier {k}, {len(ivs)} intervals, cost ½Σr² = {fit.cost:.7f}, bias "
          f"{np.round(fit.bias, 2).tolist()} counts, inverse scales "
          f"{np.round(1 / np.diag(u), 1).tolist()} counts per m/s²")
    print("  reference: multiplier 6, 38 intervals, 0.1201312, [33124.18, 33275.18, 32364.42], "
          "≈ 414.5 / 412.0 / 414.6")
    cal = (x - fit.bias) @ u.T
    norms = [np.linalg.norm(cal[iv.start:iv.end].mean(0)) for iv in ivs]
    print(f"  static norm σ across poses after calibration: {np.std(norms):.2e} m/s² "
          "(reference ≈ 1.1e-3)")
    print(f"  gyro bias {np.round(r.gyro_bias, 2).tolist()} counts (reference [32777.14, "
          f"32459.81, 32511.84]); inverse scales {np.round(1 / np.diag(r.gyro.matrix)).tolist()}"
          " (reference ≈ 4778 / 4764 / 4774)")
    vn = si.variance_norm(x, 101)
    base = si.initial_variance_norm(x, 5000)
    rows = []
    for m in range(2, 11):
        cand = [iv for iv in si.detect(vn, m * base, 101) if iv.end - iv.start >= 100]
        rows.append((m, cand, None, mp.fit(np.concatenate([x[iv.start:iv.end] for iv in cand]),
                                           9.81744)))
    # imucal's defaults: every still sample, multiplier by the lowest residual per sample
    k2, ivs2, _, fall = min(rows, key=lambda r: r[3].residual_rms)
    u2 = mp.upper_factor(fall.matrix.T @ fall.matrix)
    cal2 = (x - fall.bias) @ u2.T
    norms2 = [np.linalg.norm(cal2[iv.start:iv.end].mean(0)) for iv in ivs2]
    print(f"  imucal's defaults (all still samples, per-sample residual): multiplier {k2}, "
          f"{len(ivs2)} intervals, {fall.samples} samples, residual RMS "
          f"{fall.residual_rms:.4f} m/s² (imu_tk's choice: "
          f"{math.sqrt(2 * fit.cost / fit.samples):.4f}), bias {np.round(fall.bias, 2).tolist()}, "
          f"inverse scales {np.round(1 / np.diag(u2), 1).tolist()}, bias 1σ "
          f"{np.round(fall.sigma[:3], 3).tolist()} counts, static norm σ {np.std(norms2):.2e}")


def ferraris() -> None:
    d = SHARED / "madlab_ferraris"
    if not d.exists():
        return
    import pandas as pd

    df = pd.read_csv(d / "example_ferraris_session.csv")
    regions = json.loads((d / "example_ferraris_session_list.json").read_text())
    acc = df[["acc_x", "acc_y", "acc_z"]].to_numpy()
    gyr = df[["gyr_x", "gyr_y", "gyr_z"]].to_numpy()
    names = {"x_p": "x up", "x_a": "x down", "y_p": "y up", "y_a": "y down", "z_p": "z up",
             "z_a": "z down"}
    means = {names[k]: acc[v["start"]:v["end"]].mean(0) for k, v in regions.items() if k in names}
    r = sp.six_position(means, 9.81)
    static = np.concatenate([gyr[regions[k]["start"]:regions[k]["end"]] for k in names])
    norms = [np.linalg.norm(((acc[regions[k]["start"]:regions[k]["end"]] - r.bias) @ r.matrix.T)
                            .mean(0)) for k in names]
    print("\nFerraris example session (MaD Lab), six-position on the annotated poses:")
    print(f"  bias {np.round(r.bias, 3).tolist()} m/s² (reference [0.537, -0.616, 0.399]); scales "
          f"{np.round(r.scale, 4).tolist()} (reference [0.9968, 1.0024, 1.0234]); gyro bias "
          f"{np.round(static.mean(0), 3).tolist()} deg/s (reference [-0.600, -0.370, 0.059]); "
          f"static norms {min(norms):.4f}–{max(norms):.4f} m/s² (reference 9.8095–9.8106)")


def _metric(c: np.ndarray, forward_true: np.ndarray) -> float:
    """Rotation-invariant accuracy of a fitted accelerometer: max|(C·M)ᵀ(C·M) − I|/2."""
    q = c @ forward_true
    return float(np.abs(q.T @ q - np.eye(3)).max() / 2)


def oracle(seeds: int) -> None:
    """Detected still intervals against an oracle that knows exactly which samples are still
    (the simulator's true hold spans), on 26-pose captures at 200 Hz with 20 s holds."""
    import tempfile

    from imucal.analysis.calibrate import CalibrationSettings, calibrate
    from imucal.io.imu_data import PoseSpan
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    det, orc, zb = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            p = Path(tmp) / f"o{seed}.mcap"
            sim = simulate(SimSettings(scenario="multi-position", seed=seed, poses=26,
                                       rate_hz=200.0, samples_per_pose=4000))
            sim.write(p)
            d = load_imu(p)
            m_true = np.array(d.truth_params["accel_T"])
            rate = sim.true_rate
            spans = [PoseSpan(i, int(np.ceil(ps.start * rate)), int(np.floor(ps.stop * rate)))
                     for i, ps in enumerate(sim.trajectory.poses)]
            d.poses = spans
            r_o = calibrate(d, CalibrationSettings())
            d.poses = []
            r_d = calibrate(d, CalibrationSettings())
            orc.append(_metric(r_o.accel_matrix, m_true))
            det.append(_metric(r_d.accel_matrix, m_true))
            tp = d.truth_params
            truth = (np.array(tp["accel_bias"]) + np.array(tp["accel_tempco"])
                     * (r_d.reference_temperature_c - tp["temp_ref_c"]))
            zb.append((r_d.accel_bias - truth) / r_d.accel_sigma[:3])
    det_m, orc_m = float(np.mean(det)), float(np.mean(orc))
    print(f"\noracle ratio: 26 poses × 20 s at 200 Hz, {seeds} seeds (default noise, warm-up): "
          f"max|(C·M)ᵀ(C·M) − I|/2 detected {det_m:.2e}, oracle (true still spans) {orc_m:.2e}"
          f" — ratio {det_m / orc_m:.2f} (target ≤ 1.2); per seed "
          + " ".join(f"{a / b:.2f}" for a, b in zip(det, orc, strict=True)))
    z = np.concatenate(zb)
    print(f"  detected fits' biases against the drawn bias: {np.mean(np.abs(z) < 1):.0%} within "
          f"1σ, max |z| {np.abs(z).max():.2f} — the drawn bias leaves out the bias random walk's "
          "offset common to the whole 10-minute capture, which no calibration can see and which "
          "exceeds these fits' 1σ (with the random walk off: 67 % within 1σ, max 3.0, measured "
          "on 4 seeds)")


def coverage(seeds: int) -> None:
    """The reported 1σ of each accelerometer bias against its error, over simulated captures."""
    import tempfile

    from imucal.analysis.calibrate import calibrate
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    cases = [("multi-position, 14 poses × 2 s", dict(scenario="multi-position", poses=14,
                                                    samples_per_pose=200, warmup_c=0.0)),
             ("multi-position, 14 poses, +6 °C drift", dict(
                 scenario="multi-position", poses=14, samples_per_pose=200, warmup_c=6.0,
                 warmup_tau_s=60.0)),
             ("hand-held, 10 poses × 2–4 s", dict(scenario="hand-held", warmup_c=0.0)),
             ("hand-held, +6 °C drift", dict(scenario="hand-held", warmup_c=6.0,
                                             warmup_tau_s=60.0))]
    print(f"\ncoverage of the accelerometer bias 1σ ({seeds} seeds × 3 axes each; a 1σ covers "
          "68 %, 2σ 95 %):")
    print(f"{'case':40s} {'model':>6s} {'≤1σ':>6s} {'≤2σ':>6s} {'max|z|':>7s} {'refused':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, kw in cases:
            zs, models, refused = [], [], 0
            for seed in range(seeds):
                p = Path(tmp) / "c.mcap"
                simulate(SimSettings(seed=seed, **kw)).write(p)
                d = load_imu(p)
                d.poses = []
                try:
                    r = calibrate(d)
                except Exception:  # noqa: BLE001 - counted and shown
                    refused += 1
                    continue
                tp = d.truth_params
                truth = (np.array(tp["accel_bias"]) + np.array(tp["accel_tempco"])
                         * (r.reference_temperature_c - tp["temp_ref_c"]))
                zs.append((r.accel_bias - truth) / r.accel_sigma[:3])
                models.append(r.accel_model)
            z = np.abs(np.concatenate(zs)) if zs else np.zeros(1)
            common = max(set(models), key=models.count) if models else 0
            print(f"{label:40s} {common:6d} {np.mean(z < 1):6.0%} {np.mean(z < 2):6.0%} "
                  f"{z.max():7.2f} {refused:8d}")


def gyro_coverage(seeds: int) -> None:
    """The gyro matrix' reported 1σ (``gyro.matrix_sigma``) against its error over simulated
    captures, for the rotation fit with the capture's one bias (before) and as calibrate makes
    it now (each move's rest readings when they fit clearly better, ``REST_GAIN``), against the
    three truths of :func:`imucal.sim.truth.gyro_matrix_truth`."""
    import tempfile

    from imucal.algo.gyro_calibration import closed_turns, fit_gyro_rotations
    from imucal.analysis.calibrate import CalibrationSettings, _transitions, calibrate
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate
    from imucal.sim.truth import gyro_matrix_truth

    cases = [("multi-position, 14 poses × 2 s", dict(scenario="multi-position", poses=14,
                                                    samples_per_pose=200), seeds),
             ("hand-held, 10 poses × 2–4 s", dict(scenario="hand-held"), max(seeds // 2, 4))]
    print("\ngyro matrix 1σ coverage: simulated captures (default noise, warm-up), 9 entries "
          "each; a 1σ covers 68 %, 2σ 95 %")
    print(f"{'case':32s} {'fit':9s} {'truth':7s} {'RMS error':>10s} {'mean 1σ':>9s} {'≤1σ':>5s} "
          f"{'≤2σ':>5s} {'≤3σ':>5s} {'diag RMS':>9s}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, kw, n in cases:
            err: dict[tuple[str, str], list] = {}
            for seed in range(n):
                p = Path(tmp) / "g.mcap"
                sim = simulate(SimSettings(seed=seed, **kw))
                sim.write(p)
                d = load_imu(p)
                r = calibrate(d, CalibrationSettings(latitude_deg=50.45))
                if r.gyro_matrix_sigma is None:
                    continue
                ups = [(iv.accel_mean - r.accel_bias) @ r.accel_matrix.T for iv in r.intervals]
                ups = [u / np.linalg.norm(u) for u in ups]
                trans, u0, u1 = _transitions(d, r.intervals, ups)
                k = closed_turns(d.gyro, d.t, r.gyro_bias, trans, u0, u1)
                one = fit_gyro_rotations(d.gyro, d.t, r.gyro_bias, trans, u0, u1, turns=k)
                fits = {"one bias": (one.matrix, one.sigma),
                        "now": (r.gyro_matrix, r.gyro_matrix_sigma)}
                truth = gyro_matrix_truth(sim, r.accel_matrix)
                for fname, (m_fit, sig) in fits.items():
                    for tname, m in truth.items():
                        err.setdefault((fname, tname), []).append(((m_fit - m).ravel(), sig))
            for (fname, tname), v in err.items():
                e = np.array([x[0] for x in v])
                sg = np.array([x[1] for x in v])
                z = np.abs(e / sg)
                diag = np.sqrt(np.mean(e[:, [0, 4, 8]] ** 2))
                print(f"{label:32s} {fname:9s} {tname:7s} {np.sqrt(np.mean(e ** 2)):10.2e} "
                      f"{np.mean(sg):9.2e} {np.mean(z < 1):5.0%} {np.mean(z < 2):5.0%} "
                      f"{np.mean(z < 3):5.0%} {diag:9.2e}")
    print("  sensor: the board's clock error (±0.1 % drawn) is in every turn the fit integrates "
          "and in no residual; frame: the calibrated accelerometer's own error turns the frame "
          "the up vectors are in (both in docs/conventions.md §3.3)")


def speed() -> None:
    import tempfile

    from imucal.analysis.calibrate import CalibrationSettings, calibrate
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "m.mcap"
        simulate(SimSettings(scenario="multi-position", seed=1, poses=26,
                             samples_per_pose=4000)).write(p)
        d = load_imu(p)
        calibrate(d)  # warm up (numba cache)
        t0 = time.perf_counter()
        r = calibrate(d, CalibrationSettings(latitude_deg=50.45))
        t_ann = time.perf_counter() - t0
        d.poses = []
        t0 = time.perf_counter()
        r2 = calibrate(d, CalibrationSettings(latitude_deg=50.45))
        t_det = time.perf_counter() - t0
        print(f"\nspeed: 26 poses × 4000 samples ({d.n:,} samples in the session): calibrate "
              f"with annotations {t_ann:.2f} s, with detection over 9 multipliers {t_det:.2f} s "
              f"({len(r.intervals)} / {len(r2.intervals)} poses)")
        for rate, target in ((100.0, 2.0), (1000.0, 5.0)):
            p = Path(tmp) / f"h{int(rate)}.mcap"
            spp = int(round(3600 / 26 * rate))
            simulate(SimSettings(scenario="multi-position", seed=1, poses=26, rate_hz=rate,
                                 samples_per_pose=spp)).write(p)
            cmd = [sys.executable, "-m", "imucal", "calibrate", str(p), "--json"]
            subprocess.run(cmd, check=True, capture_output=True)
            times = []
            for _ in range(2):
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times.append(time.perf_counter() - t0)
            print(f"  `imucal calibrate` of 1 h at {rate:g} Hz (26 poses, annotations), end to "
                  f"end: best {min(times):.2f} s of 2 (target ≤ {target:g} s: ratio "
                  f"{min(times) / target:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=8, help="seeds for the oracle ratio and the "
                    "coverage table")
    ap.add_argument("--gyro-seeds", type=int, default=50, help="captures for the gyro matrix' "
                    "coverage")
    ap.add_argument("--only", choices=["gyro-coverage"], help="run one section only")
    a = ap.parse_args()
    if a.only == "gyro-coverage":
        gyro_coverage(a.gyro_seeds)
        return
    monte_carlo(a.trials, "means")
    monte_carlo(max(a.trials // 4, 10), "samples")
    samples_per_pose()
    imu_tk()
    ferraris()
    oracle(a.seeds)
    coverage(a.seeds * 3)
    gyro_coverage(a.gyro_seeds)
    speed()


if __name__ == "__main__":
    main()
