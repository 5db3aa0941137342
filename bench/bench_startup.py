"""Start-up benchmark (issue 19 item 3): wall time of short commands in fresh processes against a
bare ``python -c 'import numpy'``, interleaved (best and median of R runs each), and the demo's
first run (an empty numba cache) against its warm run (the same cache again).

Targets: ``info`` ≤ 0.4 s, ``fuse`` / ``calibrate`` of a sample log ≤ 0.8 s warm, the demo's first
run ≤ 1.3× its warm run. On a loaded machine the absolute times are indicative; the ratio to the
bare interpreter measured alongside is the steadier figure.

    python bench/bench_startup.py [--repeat R] [--skip-demo]
For where the time goes: python -X importtime -m imucal info <log> 2>&1 | sort -t'|' -k2 -n
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
ULOG = ROOT.parent / "shared" / "data" / "flight_logs" / "sample_log_small.ulg"


# as installed: pip writes every module's bytecode at install; a shell that sets
# PYTHONDONTWRITEBYTECODE (as some CI and sandboxes do) would have every run of a source tree
# recompile imucal's modules (≈ 0.2 s), which no installed user pays
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall(cmd: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True,
                   env=env or ENV)
    return time.perf_counter() - t0


def load() -> str:
    try:
        return "load average " + " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "load average unknown"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-demo", action="store_true")
    a = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        im = [py, "-m", "imucal"]
        cases = {
            "bare python -c 'import numpy'": [py, "-c", "import numpy"],
            "info flight.mcap": [*im, "info", str(SAMPLES / "flight.mcap")],
            "info sample_log_small.ulg": [*im, "info", str(ULOG)],
            "fuse flight.mcap": [*im, "fuse", str(SAMPLES / "flight.mcap")],
            "fuse sample_log_small.ulg": [*im, "fuse", str(ULOG)],
            "calibrate six_position.mcap": [*im, "calibrate", str(SAMPLES / "six_position.mcap"),
                                            "-o", str(work / "c.json")],
            "calibrate multi_position.mcap": [*im, "calibrate",
                                              str(SAMPLES / "multi_position.mcap"),
                                              "-o", str(work / "c.json")],
        }
        for cmd in cases.values():  # warm numba's cache and the OS's file cache
            (work / "c.json").unlink(missing_ok=True)
            wall(cmd)
        times: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(a.repeat):
            for k, cmd in cases.items():
                (work / "c.json").unlink(missing_ok=True)
                times[k].append(wall(cmd))
        bare = min(times["bare python -c 'import numpy'"])
        targets = {"info": 0.4, "fuse": 0.8, "calibrate": 0.8}
        print(f"best / median of {a.repeat} interleaved runs (loaded machine: absolute times "
              f"indicative; {load()})")
        for k, ts in times.items():
            target = targets.get(k.split()[0])
            print(f"  {k:32s} {min(ts):5.2f} / {statistics.median(ts):5.2f} s  "
                  f"{min(ts) / bare:4.1f}× bare" + (f"  (target ≤ {target} s)" if target else ""))
        if a.skip_demo:
            return
        cache = work / "numba-cache"
        env = {**ENV, "NUMBA_CACHE_DIR": str(cache)}
        first = wall([py, "-m", "imucal", "demo", "-o", str(work / "d1")], env)
        warm = wall([py, "-m", "imucal", "demo", "-o", str(work / "d2")], env)
        print(f"  demo first run (empty numba cache) {first:6.2f} s, warm {warm:6.2f} s: "
              f"{first / warm:.2f}×  (target ≤ 1.3; {load()})")


if __name__ == "__main__":
    main()
