"""Allan deviation benchmark: imucal's overlapping ADEV against allantools' oadev
(data_type='freq') on the same arrays — identical values, speed ratio, peak memory.

    python bench/bench_allan.py [--sizes 1000000 10000000]

Each run is a fresh process (so peak memory is its own); both use the octave τ grid.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import reset_peak, rss_kib  # noqa: E402


def data(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.normal(0, 8.7e-4, n) + np.cumsum(rng.normal(0, 2e-6, n)) + 0.01


def child(kind: str, n: int) -> None:
    import allantools

    from imucal.algo import allan

    y = data(n)
    rate = 100.0
    if kind == "imucal":  # compile outside the timing (numba caches on disk too)
        allan.oadev([y[:1000, None]], rate, np.array([1, 2]))
    base = rss_kib()
    reset_peak()
    t0 = time.perf_counter()
    if kind == "imucal":
        ms = allan.tau_grid(n, rate, "octave", stop_ratio=2)
        r = allan.oadev([y[:, None]], rate, ms)
        taus, dev = r.tau, r.adev[:, 0]
    else:
        taus, dev, _, _ = allantools.oadev(y, rate=rate, data_type="freq", taus="octave")
    dt = time.perf_counter() - t0
    peak = rss_kib("VmHWM")
    print(json.dumps({"s": dt, "peak_bytes": (peak - base) * 1024, "taus": taus.tolist(),
                      "dev": dev.tolist(), "input_bytes": y.nbytes}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000_000, 10_000_000])
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child[0], int(a.child[1]))
        return
    for n in a.sizes:
        res = {}
        for kind in ("imucal", "allantools"):
            out = subprocess.run([sys.executable, __file__, "--child", kind, str(n)],
                                 capture_output=True, text=True, check=True)
            res[kind] = json.loads(out.stdout)
        im, at = res["imucal"], res["allantools"]
        k = min(len(im["dev"]), len(at["dev"]))
        same_tau = np.allclose(im["taus"][:k], at["taus"][:k], rtol=0, atol=0)
        rel = float(np.max(np.abs(np.array(im["dev"][:k]) / np.array(at["dev"][:k]) - 1)))
        print(f"N = {n:,}: {k} τ values (same τ: {same_tau}), max relative difference {rel:.1e} "
              "(target ≤ 1e-9)")
        print(f"  imucal     {im['s']:.3f} s, peak extra memory {im['peak_bytes'] / 1e6:.0f} MB "
              f"({im['peak_bytes'] / im['input_bytes']:.2f}× the input)")
        print(f"  allantools {at['s']:.3f} s, peak extra memory {at['peak_bytes'] / 1e6:.0f} MB "
              f"({at['peak_bytes'] / at['input_bytes']:.2f}× the input)")
        print(f"  speed ratio {at['s'] / im['s']:.1f}× (target ≥ 3 on 1e7)")


if __name__ == "__main__":
    main()
