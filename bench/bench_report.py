"""Report speed and size: `imucal report` on a 1-hour 1 kHz session (3.6 M samples).

    python bench/bench_report.py [--hours 1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    a = ap.parse_args()
    from imucal.sim.simulator import SimSettings, simulate

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "long.mcap"
        t0 = time.perf_counter()
        n = simulate(SimSettings(scenario="static", seed=1, rate_hz=1000.0, dlpf_cfg=1,
                                 duration_s=a.hours * 3600)).write(p)
        print(f"simulated {n:,} samples at 1 kHz in {time.perf_counter() - t0:.1f} s")
        for out in ("report.html", "report.csv"):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "imucal", "report", str(p), "-o",
                            str(Path(tmp) / out)], check=True, capture_output=True)
            dt = time.perf_counter() - t0
            size = (Path(tmp) / out).stat().st_size
            print(f"imucal report -o {out}: {dt:.1f} s (target < 30 s for HTML), "
                  f"{size / 1e6:.2f} MB (HTML target < 5 MB)")


if __name__ == "__main__":
    main()
