"""Noise-term benchmark: the IEEE-952 fit by model selection (NNLS in σ², BIC with the τ
correlation) — speed against the bounded nonlinear solver on the same curves, accuracy of N, K
(and B) over many simulated still recordings with the coverage of the reported 68 % intervals,
the noise fit's start when the sensor's filter is unknown (a CSV, a flight log) against the
session's recorded DLPF, the Gauss–Markov term against truth (with it and without it), and
`imucal drift` of 1 h at 1 kHz end to end (target ≤ 5 s).

    python bench/bench_noise.py [--seeds 20] [--lowpass-seeds 3] [--gm-seeds 5] [--skip-drift]
    python bench/bench_noise.py --only-gm | --only-drift
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from imucal.algo import allan
from imucal.algo import noise_model as nm
from imucal.sim.sensor_model import random_walk_steps, white_sigma


def white_rw(rng, n: int, rate: float, white: float, walk: float) -> np.ndarray:
    y = rng.standard_normal((n, 3)) * white_sigma(white, rate)
    return y + np.cumsum(random_walk_steps(rng, walk, n, 1.0 / rate), axis=0)


def flicker(rng, n: int, rate: float, b: float) -> np.ndarray:
    f = np.fft.rfftfreq(n, 1 / rate)
    psd = np.zeros_like(f)
    psd[1:] = b**2 / (2 * math.pi * f[1:])
    amp = np.sqrt(psd * rate / n / 2) * n
    spec = rng.standard_normal((f.size, 3)) + 1j * rng.standard_normal((f.size, 3))
    return np.fft.irfft(spec * amp[:, None], n, axis=0)


def curves(y: np.ndarray, rate: float):
    return allan.oadev([y], rate, allan.tau_grid(len(y), rate, "log", 10))


def speed() -> None:
    y = white_rw(np.random.default_rng(0), 360_000, 100.0, 1.5e-3, 4e-5)
    r = curves(y, 100.0)
    design = nm._design(r.tau)[:, :5]
    var, edf = r.adev[:, 0] ** 2, r.edf[:, 0]
    nm.nnls_irls(design, var, edf)
    t0 = time.perf_counter()
    for _ in range(20):
        nm.nnls_irls(design, var, edf)
    t_fast = (time.perf_counter() - t0) / 20
    t0 = time.perf_counter()
    for _ in range(3):
        nm.nnls_irls_reference(design, var, edf)
    t_slow = (time.perf_counter() - t0) / 3
    t0 = time.perf_counter()
    for c in range(3):
        nm.fit_noise(r.tau, r.adev[:, c], r.edf[:, c])
    t_sel = (time.perf_counter() - t0) / 3
    print(f"one 5-term fit ({len(r.tau)} τ): NNLS {t_fast * 1e3:.2f} ms, bounded least squares "
          f"(reference) {t_slow * 1e3:.1f} ms — {t_slow / t_fast:.0f}× faster; the whole model "
          f"selection (all subsets) {t_sel * 1e3:.1f} ms per axis")


def accuracy(seeds: int) -> None:
    rate = 100.0
    cases = [("1 h, white 1.5e-3 + RW 4e-5 (issue 12)", 1, 1.5e-3, 4e-5, 0.0),
             ("3 h, white 1.5e-3 + RW 4e-5", 3, 1.5e-3, 4e-5, 0.0),
             ("3 h, white 1.5e-3 + B 7.5e-4 + RW 1e-4", 3, 1.5e-3, 1e-4, 7.5e-4)]
    print(f"\naccuracy over {seeds} seeds × 3 axes (ratio to truth; coverage of the 68 % "
          "interval; how often B is reported)")
    print(f"{'case':42s} {'N max|err|':>10s} {'K rms err':>9s} {'K max|err|':>10s} "
          f"{'K>25 %':>7s} {'K null':>6s} {'N cov':>6s} {'K cov':>6s} {'B rep.':>6s} "
          f"{'B max|err|':>10s}")
    for label, hours, n_true, k_true, b_true in cases:
        n = int(hours * 3600 * rate)
        nr, kr, ncov, kcov, brep, br = [], [], [], [], 0, []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            y = white_rw(rng, n, rate, n_true, k_true)
            if b_true:
                y += flicker(rng, n, rate, b_true)
            r = curves(y, rate)
            s = nm.NoiseFitSettings(tau_trust_s=n / rate / 10)
            for c in range(3):
                f = nm.fit_noise(r.tau, r.adev[:, c], r.edf[:, c], s)
                w, k, b = (f.terms[x] for x in ("white", "random_walk", "bias_instability"))
                nr.append(w.value / n_true)
                kr.append(np.nan if k.value is None else k.value / k_true)
                ncov.append(w.ci is not None and w.ci[0] <= n_true <= w.ci[1])
                kcov.append(k.ci is not None and k.ci[0] <= k_true <= k.ci[1])
                if b.value is not None:
                    brep += 1
                    br.append(b.value / b_true if b_true else np.nan)
        nr, kr = np.array(nr), np.array(kr)
        berr = f"{np.nanmax(np.abs(np.array(br) - 1)):10.3f}" if b_true and br else f"{'—':>10s}"
        print(f"{label:42s} {np.max(np.abs(nr - 1)):10.4f} "
              f"{np.sqrt(np.nanmean((kr - 1) ** 2)):9.3f} {np.nanmax(np.abs(kr - 1)):10.3f} "
              f"{int(np.sum(np.abs(kr - 1) > 0.25)):4d}/{len(kr):<2d} {int(np.isnan(kr).sum()):6d} "
              f"{np.mean(ncov):6.2f} {np.mean(kcov):6.2f} {brep:3d}/{len(kr):<2d} {berr}")


WORK = Path(__file__).resolve().parent / "_work"

LOWPASS_CASES = [(1000, 0), (1000, 1), (1000, 3), (500, 3), (200, 5), (100, 6), (1000, 6),
                 (250, 2), (500, 1)]
"""(rate Hz, DLPF_CFG): findings T6-4's table, the slowest filter at the fastest rate, and two
filters near the Nyquist frequency (no peak, a flattened first step)."""


def unknown_lowpass(seeds: int, duration_s: float = 60.0) -> None:
    """The noise fit's start with the filter unknown (a CSV, a flight log: the session with its
    DLPF_CFG taken away) against the session's own 1/bandwidth start, on simulated still
    sessions: the worst |N/truth − 1| of either over seeds × 3 axes, and how many axes got a
    bias instability (none is simulated)."""
    import dataclasses

    from imucal.analysis.drift import drift
    from imucal.io.load import load_imu
    from imucal.sim.simulator import SimSettings, simulate

    WORK.mkdir(exist_ok=True)
    print(f"\nfilter unknown vs recorded: {seeds} seeds × 3 axes of {duration_s:g} s still "
          "sessions (worst |N/truth − 1|; axes with an invented bias instability; the start)")
    print(f"{'rate, DLPF':12s} {'sensor':6s} {'recorded':>9s} {'unknown':>9s} {'B rec.':>6s} "
          f"{'B unk.':>6s} {'start, 1/bandwidth':>20s}  how")
    for rate, dlpf in LOWPASS_CASES:
        rows: dict[str, list] = {"gyro": [0.0, 0.0, 0, 0, set(), set()],
                                 "accel": [0.0, 0.0, 0, 0, set(), set()]}
        for seed in range(seeds):
            p = WORK / f"lowpass_{rate}_{dlpf}_{seed}_{duration_s:g}.mcap"
            if not p.exists():
                simulate(SimSettings(scenario="static", seed=seed, duration_s=duration_s,
                                     rate_hz=float(rate), dlpf_cfg=dlpf)).write(p)
            d = load_imu(p)
            assert d.config is not None and d.truth_params is not None
            unknown = dataclasses.replace(d, config=dataclasses.replace(d.config, dlpf_cfg=None))
            rec, unk = drift(d), drift(unknown)
            for name, row in rows.items():
                truth = d.truth_params["noise_effective"][f"{name}_noise_density"]
                for k, r in ((0, rec), (1, unk)):
                    n = np.array([np.nan if v is None else v for v in
                                  r.sensors[name].term("white")]) / truth
                    row[k] = max(row[k], float(np.nanmax(np.abs(n - 1))) if np.isfinite(n).any()
                                 else math.inf)
                    row[2 + k] += sum(v is not None for v in r.sensors[name].term("bias_instability"))
                bw = min(mpu6050_bandwidths(dlpf))
                row[4].add(f"{unk.sensors[name].fit_start.tau_min_s * bw:.2f}")
                row[5].add(unk.sensors[name].fit_start.source)
        for name, row in rows.items():
            print(f"{f'{rate} Hz, {dlpf}':12s} {name:6s} {row[0]:9.3f} {row[1]:9.3f} "
                  f"{row[2]:6d} {row[3]:6d} {'/'.join(sorted(row[4])):>20s}  "
                  f"{', '.join(sorted(row[5]))}")


GM_CASES = ((0.05, 2e-3), (0.2, 1e-3), (0.5, 2e-3))
"""(correlation time s, gyro σ rad/s) of the Gauss–Markov cases: white noise at the datasheet
density (8.73e-5 rad/s/√Hz) beneath, 1 kHz, no filter (findings R6-3's CSVs)."""


def gauss_markov(seeds: int, duration_s: float = 120.0, rate: float = 1000.0) -> None:
    """The Gauss–Markov term against truth: white noise plus a first-order Gauss–Markov bias
    (the simulator's process, :class:`imucal.sim.sensor_model.GaussMarkov`), fitted from the
    first τ with the term and without it (the power laws alone, as before it): |N/truth − 1|
    worst and median, σ and τc over truth (min–max), and how often the term is found; then
    how often it is found on white + random walk alone (none is there)."""
    from imucal.sim.sensor_model import GaussMarkov

    white = 8.73e-5
    print(f"\nGauss–Markov term: {seeds} seeds × 3 axes, {duration_s:g} s at {rate:g} Hz, white "
          f"{white:.3g} + a Gauss–Markov bias (|N/truth − 1| worst / median; without: the "
          "power laws alone)")
    print(f"{'τc s, σ':14s} {'N without':>16s} {'N with':>16s} {'σ/true':>11s} "
          f"{'τc/true':>11s} {'found':>7s} {'σ cov':>6s} {'τc cov':>6s}  (of the 68 % intervals)")
    n = int(duration_s * rate)

    def worst_median(x: list[float]) -> str:
        return f"{max(x):7.3f} / {float(np.median(x)):6.3f}"

    def span(x: list[float]) -> str:
        return f"{min(x):.2f}–{max(x):.2f}" if x else "—"

    for corr, sigma in GM_CASES:
        with_: list[float] = []
        without: list[float] = []
        sig: list[float] = []
        tc: list[float] = []
        found = cov_s = cov_t = 0
        for seed in range(seeds):
            rng = np.random.default_rng([seed, int(corr * 1000)])
            y = rng.standard_normal((n, 3)) * white_sigma(white, rate)
            y += GaussMarkov(rng, sigma, corr, 1 / rate).steps(rng, n)
            r = curves(y, rate)
            for c in range(3):
                for on, out in ((True, with_), (False, without)):
                    f = nm.fit_noise(r.tau, r.adev[:, c], r.edf[:, c],
                                     nm.NoiseFitSettings(tau_trust_s=duration_s / 10,
                                                         gauss_markov=on))
                    v = f.terms["white"].value
                    out.append(math.inf if v is None else abs(v / white - 1))
                    g = f.terms["gauss_markov"]
                    if on and g.value is not None and g.correlation_time_s is not None:
                        found += 1
                        sig.append(g.value / sigma)
                        tc.append(g.correlation_time_s / corr)
                        cov_s += g.ci is not None and g.ci[0] <= sigma <= g.ci[1]
                        ci_t = g.correlation_time_ci
                        cov_t += ci_t is not None and ci_t[0] <= corr <= ci_t[1]
        print(f"{f'{corr:g}, {sigma:.0e}':14s} {worst_median(without):>16s} "
              f"{worst_median(with_):>16s} {span(sig):>11s} {span(tc):>11s} "
              f"{found:3d}/{3 * seeds} {cov_s / max(found, 1):6.0%} {cov_t / max(found, 1):6.0%}")
    false = 0
    for seed in range(seeds):
        y = white_rw(np.random.default_rng([seed, 7]), n, rate, white, 2e-5)
        r = curves(y, rate)
        false += sum(nm.fit_noise(r.tau, r.adev[:, c], r.edf[:, c],
                                  nm.NoiseFitSettings(tau_trust_s=duration_s / 10)
                                  ).terms["gauss_markov"].value is not None for c in range(3))
    print(f"white + random walk (no hump): the term found on {false}/{3 * seeds} axes")


def mpu6050_bandwidths(dlpf: int) -> tuple[float, float]:
    from imucal import mpu6050

    acc_bw, _, gyro_bw, _, _ = mpu6050.DLPF_TABLE[dlpf]
    return acc_bw, gyro_bw


def drift_1khz(repeat: int = 3) -> None:
    """`imucal drift` of a 1 h 1 kHz still session end to end (start-up, load, analysis, JSON),
    best of ``repeat`` warm runs (the first run fills numba's cache and is not counted), with
    `imucal info` of the same file (start-up + open) beside it; the session is simulated once
    into bench/_work and reused."""
    WORK.mkdir(exist_ok=True)
    p = WORK / "still_1h_1khz.mcap"
    if not p.exists():
        subprocess.run([sys.executable, "-m", "imucal", "simulate", "static", "-o", str(p),
                        "--duration", "3600", "--rate", "1000", "--seed", "2"], check=True,
                       capture_output=True)
    cmd = [sys.executable, "-m", "imucal", "drift", str(p), "--json"]
    info = [sys.executable, "-m", "imucal", "info", str(p)]
    subprocess.run(cmd, check=True, capture_output=True)  # warm (numba cache)
    times, t_info = [], []
    for _ in range(repeat):  # interleaved, so a change in the machine's load hits both
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run(info, check=True, capture_output=True)
        t_info.append(time.perf_counter() - t0)
    load = os.getloadavg()[0]
    print(f"\n`imucal drift` of 1 h at 1 kHz (3.6 M samples), end to end: best {min(times):.2f} s "
          f"of {len(times)} ({', '.join(f'{x:.2f}' for x in times)}; target ≤ 5 s: ratio "
          f"{min(times) / 5.0:.2f}); `imucal info` of the same file (start-up + open) best "
          f"{min(t_info):.2f} s; load average {load:.1f} on {os.cpu_count()} CPUs")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--skip-drift", action="store_true")
    ap.add_argument("--only-drift", action="store_true", help="just the 1 h 1 kHz drift run")
    ap.add_argument("--gm-seeds", type=int, default=5,
                    help="seeds of the Gauss–Markov comparison (0: skip it)")
    ap.add_argument("--only-gm", action="store_true", help="just the Gauss–Markov comparison")
    ap.add_argument("--lowpass-seeds", type=int, default=3,
                    help="seeds of the filter-unknown comparison (0: skip it)")
    a = ap.parse_args()
    if a.only_gm:
        gauss_markov(a.gm_seeds)
        return
    if not a.only_drift:
        speed()
        accuracy(a.seeds)
        if a.lowpass_seeds:
            unknown_lowpass(a.lowpass_seeds)
        if a.gm_seeds:
            gauss_markov(a.gm_seeds)
    if not a.skip_drift:
        drift_1khz()


if __name__ == "__main__":
    main()
