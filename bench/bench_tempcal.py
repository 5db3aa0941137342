"""Temperature calibration benchmark: fit time of a 45-minute 100 Hz warm-up (target < 2 s) and
accuracy against the simulator's truth, beside a per-sample least-squares cubic (numpy polyfit
on every sample, what a simple offline script does) measured in the same run.

    python bench/bench_tempcal.py [--seeds 1 2 3] [--minutes 45]

For each seed: a warm-up 12 → 48 °C; the largest error of the fitted bias change against the
truth across the valid range (gyro deg/s, accelerometer mg); and a held-out second warm-up of
the same unit (14 → 46 °C along another curve, fresh noise) corrected with the fit: the bias
spread (largest minus smallest 1 °C-bin mean) before and after. "datasheet" is the datasheet's
white noise alone; "with RW" adds the simulator's default bias random walk, which a single
warm-up cannot tell from temperature dependence.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imucal.algo.temperature_model import bin_by_temperature  # noqa: E402
from imucal.analysis.tempcal import tempcal  # noqa: E402
from imucal.io.calibration_file import apply_calibration  # noqa: E402
from imucal.io.load import load_imu  # noqa: E402
from imucal.sim.sensor_model import DEFAULT_NOISE, NoiseSettings  # noqa: E402
from imucal.sim.simulator import SimSettings, WarmupSettings, simulate  # noqa: E402

G0 = 9.80665
DATASHEET = NoiseSettings(accel_random_walk=0.0, gyro_random_walk=0.0)


def spread(temp, v):
    b = bin_by_temperature(temp, v, width_c=1.0, min_samples=50)
    return np.ptp(b.value, axis=0)


def truth_change(tm, t, ref):
    def f(x, c):
        return (np.asarray(x)[..., None] - tm["reference_c"]) ** np.arange(c.shape[1]) @ c.T

    return {k: f(t, np.asarray(tm[k])) - f(ref, np.asarray(tm[k])) for k in ("accel", "gyro")}


def per_sample_fit(data, order=3):
    """The peer: an ordinary least-squares cubic through every sample (no bins, no weights)."""
    x = data.temp - 30.0
    return {k: np.stack([np.polynomial.polynomial.polyfit(x, getattr(data, k)[:, i], order)
                         for i in range(3)]) for k in ("accel", "gyro")}


def run(seed: int, minutes: float, noise, tmp: Path) -> dict:
    a_path, b_path = tmp / f"a{seed}.mcap", tmp / f"b{seed}.mcap"
    simulate(SimSettings(scenario="warm-up", seed=seed, duration_s=minutes * 60.0,
                         noise=noise)).write(a_path)
    simulate(SimSettings(scenario="warm-up", seed=seed, duration_s=minutes * 60.0 / 2,
                         noise=noise, warmup=WarmupSettings(start_c=14.0, end_c=46.0,
                                                            tau_s=240.0, run=1))).write(b_path)
    a = load_imu(a_path)
    t0 = time.perf_counter()
    r = tempcal(a)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    peer = per_sample_fit(a)
    peer_s = time.perf_counter() - t0
    lo, hi = r.valid_range_c
    grid = np.linspace(lo, hi, 200)
    ref = r.reference_temperature_c
    truth = truth_change(a.truth_params["temperature_model"], grid, ref)
    peer_err = {}
    for k in ("accel", "gyro"):
        c = peer[k]

        def pe(x, c=c):
            return np.stack([np.polynomial.polynomial.polyval(np.asarray(x) - 30.0, c[i])
                             for i in range(3)], axis=-1)

        peer_err[k] = np.abs(pe(grid) - pe(ref) - truth[k]).max()
    b = load_imu(b_path)
    cb = apply_calibration(b, r.calibration())
    red = {k: 1 - spread(b.temp, getattr(cb, k)) / spread(b.temp, getattr(b, k))
           for k in ("accel", "gyro")}
    return {"n": a.n, "fit_s": fit_s, "peer_s": peer_s,
            "gyro_err_dps": math.degrees(max(r.truth["gyro"])),
            "accel_err_mg": max(r.truth["accel"]) / G0 * 1e3,
            "peer_gyro_err_dps": math.degrees(peer_err["gyro"]),
            "peer_accel_err_mg": peer_err["accel"] / G0 * 1e3,
            "orders": r.gyro.orders + r.accel.orders,
            "gyro_reduction": float(red["gyro"].min()), "accel_reduction": float(red["accel"].min())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--minutes", type=float, default=45.0)
    args = ap.parse_args()
    print(f"warm-up 12 → 48 °C in {args.minutes:g} min at 100 Hz; held-out 14 → 46 °C in "
          f"{args.minutes / 2:g} min (same unit, fresh noise)")
    print(f"{'noise':10s} {'seed':>4s} {'samples':>8s} {'fit s':>6s} {'peer s':>6s} "
          f"{'gyro err':>9s} {'peer':>7s} {'accel err':>9s} {'peer':>7s} "
          f"{'held-out spread reduction g/a':>30s}  orders")
    with tempfile.TemporaryDirectory() as d:
        for label, noise in (("datasheet", DATASHEET), ("with RW", DEFAULT_NOISE)):
            rows = []
            for seed in args.seeds:
                r = run(seed, args.minutes, noise, Path(d))
                rows.append(r)
                print(f"{label:10s} {seed:4d} {r['n']:8d} {r['fit_s']:6.2f} {r['peer_s']:6.2f} "
                      f"{r['gyro_err_dps']:7.4f}°/s {r['peer_gyro_err_dps']:7.4f} "
                      f"{r['accel_err_mg']:7.3f}mg {r['peer_accel_err_mg']:7.3f} "
                      f"{100 * r['gyro_reduction']:14.1f} % / {100 * r['accel_reduction']:5.1f} %"
                      f"  {r['orders']}")
            print(f"{label:10s}  max: fit {max(r['fit_s'] for r in rows):.2f} s "
                  f"(target < 2 s, {max(r['fit_s'] / r['peer_s'] for r in rows):.1f}× the "
                  f"per-sample polyfit), gyro {max(r['gyro_err_dps'] for r in rows):.4f} deg/s "
                  f"(target 0.01), accel {max(r['accel_err_mg'] for r in rows):.3f} mg "
                  f"(target 1), smallest held-out reduction gyro "
                  f"{100 * min(r['gyro_reduction'] for r in rows):.1f} %, accel "
                  f"{100 * min(r['accel_reduction'] for r in rows):.1f} % (target 90 %)")


if __name__ == "__main__":
    main()
