"""Offline VQF a block at a time (imucal/algo/attitude/offline_vqf.py) against the vqf package's
``offlineVQF`` on the same samples (issue 19 item 5): their time, interleaved A, B, A, B … in one
process (the median of the per-pair ratios), each one's peak memory above its inputs in a process
of its own, and whether they agree to the bit (attitude, bias, rest flags, bias σ).

Samples: a synthetic 1 kHz recording (still stretches, turns, accelerometer noise), the gyro
with a constant bias removed first as ``fuse`` does. Targets: the same bits; time ≤ 1.3× the
package's; memory: a few bytes per sample besides the outputs (the package: ≈ 170).

    python bench/bench_vqf_offline.py [--samples 1000000] [--pairs 3] [--memory-samples 3600000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np


def recording(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gyro, accel (n×3, float64, C order; made a block at a time: no n-sized temporaries) and
    the bias to remove."""
    rng = np.random.default_rng(seed)
    g = np.empty((n, 3))
    a = np.empty((n, 3))
    for s in range(0, n, 1 << 16):
        e = min(s + (1 << 16), n)
        t = np.arange(s, e) / 1000.0
        moving = (np.floor(t / 20.0) % 3 != 0)[:, None]  # still one 20 s in three
        g[s:e] = 0.01 + rng.normal(0.0, 0.004, (e - s, 3)) + moving * np.c_[
            0.6 * np.sin(0.5 * t), 0.4 * np.cos(0.3 * t), 0.3 * np.sin(0.2 * t)]
        a[s:e] = rng.normal(0.0, 0.05, (e - s, 3)) + [0.2, -0.3, 9.8] + moving * np.c_[
            np.sin(t), np.cos(1.3 * t), 0.5 * np.sin(0.7 * t)]
    return g, a, np.array([0.009, 0.011, 0.010])


def run(which: str, g: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple:
    """The result by ``which`` (imucal's blocks, also on a short recording, or the package)."""
    if which == "imucal":
        from imucal.algo.attitude.offline_vqf import offline_vqf

        return offline_vqf(g, a, 0.001, b, whole_below=0)
    from vqf import offlineVQF

    out = offlineVQF(np.ascontiguousarray(g - b), a, None, 0.001)
    return out["quat6D"], out["bias"], out["restDetected"], out["biasSigma"]


CHILD = """
import resource, sys
sys.path.insert(0, sys.argv[3])
from bench_vqf_offline import recording, run
n = int(sys.argv[2])
g, a, b = recording(2000)
run(sys.argv[1], g, a, b)  # libraries loaded, kernels compiled
g, a, b = recording(n)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
out = run(sys.argv[1], g, a, b)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(before, after, sum(x.nbytes for x in out))
"""


def memory(which: str, n: int) -> tuple[float, float]:
    """(peak above the inputs, of it the outputs) per sample, in a fresh process."""
    out = subprocess.run([sys.executable, "-c", CHILD, which, str(n),
                          os.path.dirname(os.path.abspath(__file__))],
                         check=True, capture_output=True, text=True).stdout.split()
    before, after, outputs = (int(v) for v in out)
    return (after - before) / n, outputs / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--memory-samples", type=int, default=3_600_000)
    o = ap.parse_args()
    if o.memory_samples:  # first: a child's peak RSS starts from its parent's at the fork
        print(f"peak memory above the inputs (48 B/sample), {o.memory_samples} samples, each "
              "in a fresh process:")
        for which in ("imucal", "vqf"):
            per, outputs = memory(which, o.memory_samples)
            print(f"  {which:7s} {per:6.1f} B/sample, of it the outputs {outputs:5.1f} "
                  f"(its own: {per - outputs:6.1f})", flush=True)
    g, a, b = recording(o.samples)
    for which in ("imucal", "vqf"):  # compiled / loaded before timing
        run(which, g[:2000], a[:2000], b)
    ratios = []
    same = True
    print(f"{o.samples} samples at 1 kHz, load average {os.getloadavg()[0]:.2f} at the start")
    for k in range(o.pairs):
        t0 = time.perf_counter()
        ours = run("imucal", g, a, b)
        t1 = time.perf_counter()
        peer = run("vqf", g, a, b)
        t2 = time.perf_counter()
        same &= all(np.array_equal(x, y) for x, y in zip(ours, peer, strict=True))
        del ours, peer
        ratios.append((t1 - t0) / (t2 - t1))
        print(f"  pair {k + 1}: imucal blocks {t1 - t0:6.2f} s  vqf.offlineVQF {t2 - t1:6.2f} s  "
              f"ratio {ratios[-1]:.2f}", flush=True)
    if ratios:
        print(f"time ratio (median of pairs): {np.median(ratios):.2f} (target ≤ 1.3), "
              f"load average {os.getloadavg()[0]:.2f} at the end")
        print(f"same bits (attitude, bias, rest, σ): {same}")


if __name__ == "__main__":
    main()
