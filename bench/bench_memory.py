"""Peak memory benchmark (issue 19 item 5): peak RSS of ``report``, ``drift`` and ``calibrate`` on
a 1 kHz session, in fresh processes, in bytes per sample above a bare interpreter that imported
numpy, against the arrays the load decodes (t, accel, gyro, temp: 64 B per sample; a simulated
session also decodes its ground truth, q and ω: 56 B more).

Each command also runs on a session a fifth as long: the difference of the two peaks over the
difference of the sample counts is the per-sample cost without the fixed one (the imported
libraries: numba/LLVM, scipy, … ≈ 150–250 MB), which is what grows with the recording.

Target: peak ≤ 3× the decoded arrays (1 h at 1 kHz ≈ 3.6 M samples: --samples 3600000).

    python bench/bench_memory.py [--samples N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

WORK = Path(__file__).resolve().parent / "_work"


def peak(cmd: list[str]) -> tuple[int, float]:
    """(peak RSS bytes, wall s) of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    if status != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return ru.ru_maxrss * 1024, time.perf_counter() - t0


def sessions(n: int) -> tuple[Path, Path]:
    WORK.mkdir(exist_ok=True)
    py = [sys.executable, "-m", "imucal", "simulate"]
    static = WORK / f"mem_static_{n}.mcap"
    if not static.exists():
        subprocess.run([*py, "static", "-o", str(static), "--rate", "1000", "--duration",
                        str(n / 1000.0), "--seed", "1"], check=True, stdout=subprocess.DEVNULL)
    poses = WORK / f"mem_multi_{n}.mcap"
    if not poses.exists():  # 26 poses with moves between them, held long enough to make n
        subprocess.run([*py, "multi-position", "-o", str(poses), "--rate", "1000", "--poses",
                        "26", "--samples-per-pose", str(max(400, n // 30)), "--seed", "2"],
                       check=True, stdout=subprocess.DEVNULL)
    return static, poses


def count(path: Path) -> tuple[int, bool]:
    from imucal.session.reader import read_session

    s = read_session(path)
    return s.samples, s.truth is not None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    a = ap.parse_args()
    py = [sys.executable, "-m", "imucal"]
    bare, _ = peak([sys.executable, "-c", "import numpy"])

    def cases(static: Path, poses: Path) -> dict[str, tuple[Path, list[str]]]:
        return {
            "report": (static, [*py, "report", str(static), "-o", str(WORK / "mem_report.html")]),
            "report -o csv": (static, [*py, "report", str(static), "-o", str(WORK / "mem.csv")]),
            "drift": (static, [*py, "drift", str(static), "--json"]),
            "calibrate": (poses, [*py, "calibrate", str(poses), "-o",
                                  str(WORK / "mem_cal.json")]),
        }

    big, small = cases(*sessions(a.samples)), cases(*sessions(a.samples // 5))
    print(f"peak RSS above a bare `import numpy` ({bare / 1e6:.0f} MB); one run each")
    for name in big:
        res = []
        for src, cmd in (small[name], big[name]):
            for f in ("mem_report.html", "mem.csv", "mem_cal.json"):
                (WORK / f).unlink(missing_ok=True)
            n, truth = count(src)
            m, wall = peak(cmd)
            res.append((n, m, wall))
        (n0, m0, _), (n, m, wall) = res
        decoded = 64 + (56 if truth else 0)
        per = (m - bare) / n
        marginal = (m - m0) / (n - n0)
        print(f"  {name:14s} {n:9d} samples  peak {m / 1e6:6.0f} MB  {per:6.1f} B/sample = "
              f"{per / decoded:4.2f}× decoded ({decoded} B/sample"
              f"{' incl. truth' if truth else ''}), {per / 64:4.2f}× the samples' 64 B; "
              f"per added sample {marginal:6.1f} B = {marginal / decoded:4.2f}× decoded, "
              f"{marginal / 64:4.2f}× 64 B   ({wall:.1f} s; target ≤ 3×)")


if __name__ == "__main__":
    main()
