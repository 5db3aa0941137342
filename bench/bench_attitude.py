"""Attitude benchmark on BROAD (real IMU, optical ground truth) and speed on 1e6 samples.

Every method runs side by side on the same arrays: imucal's methods, VQF (``vqf`` package,
online and offline, 6D) and Madgwick / Mahony (the ``ahrs`` package, default gains). Metric:
inclination RMSE over the ``movement`` samples (../shared/data/README.md), per trial and mean.
imucal's parameters are its defaults (chosen on the simulator and on principle: τ = 3 s as
VQF's default accelerometer time constant, T = 5 s for the compensation scheme from the
simulated-flight sweep); nothing is tuned per trial.

    python bench/bench_attitude.py [--no-ahrs] [--speed-samples 1000000]
"""

from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path

import numpy as np
import scipy.io as sio

from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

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


def broad(use_ahrs: bool) -> None:
    names = list(IMUCAL) + (["madgwick (ahrs)", "mahony (ahrs)"] if use_ahrs else [])
    rows = []
    best_compl = []
    for d, q_true, mask in trials():
        row = {}
        for name, s in IMUCAL.items():
            row[name] = inclination_rmse_deg(fuse(d, s).q, q_true, mask)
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
    print(f"targets: smoother {mean['smoother']:.3f} < VQF offline {mean['vqf (offline)']:.3f}: "
          f"{mean['smoother'] < mean['vqf (offline)']}; quaternion {mean['quaternion']:.3f} ≤ "
          f"1.1 × VQF online {mean['vqf (online)']:.3f}: "
          f"{mean['quaternion'] <= 1.1 * mean['vqf (online)']}; compensation beats the best "
          f"complementary: {mean['compensation 3rd'] < bc.min()}")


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




def reference_free(seeds=(1, 2, 3, 4, 5)) -> None:
    """How well the reference-free score picks the complementary gain truth would pick."""
    import tempfile

    from imucal.analysis.fuse import parse_range, sweep
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    vals = parse_range("0.8:0.995:0.005")
    print("\nreference-free complementary gain choice on simulated 120 s flights (hover pauses):")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            p = Path(tmp) / f"f{seed}.mcap"
            simulate(SimSettings(scenario="flight", seed=seed)).write(p)
            d = load_imu(p)
            truth = sweep(d, "complementary", vals, d.truth_q)
            try:
                free = sweep(d, "complementary", vals, None)
            except ImucalError as exc:
                print(f"  seed {seed}: {exc}")
                continue
            i = int(np.argmin(np.abs(vals - free.best)))
            print(f"  seed {seed}: truth picks K = {truth.best:.3f} ({np.nanmin(truth.scores):.2f}°),"
                  f" reference-free picks K = {free.best:.3f} (truth RMSE there "
                  f"{truth.scores[i]:.2f}°)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-ahrs", action="store_true")
    ap.add_argument("--speed-samples", type=int, default=1_000_000)
    a = ap.parse_args()
    if not SHARED.exists():
        raise SystemExit("../shared/data/broad not found")
    broad(not a.no_ahrs)
    speed(a.speed_samples)
    reference_free()


if __name__ == "__main__":
    main()
