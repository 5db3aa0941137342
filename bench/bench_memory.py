"""Peak memory benchmark (issue 19 item 5): the peak RSS of every analysis command (report, drift,
calibrate, fuse, tempcal; export and report -o x.csv of a still and of a moving recording for
item 1; info, which only counts the ground truth: session 7, T7-8) on a 1 kHz session, each in a
fresh process,
against the bytes of the arrays the load decodes, measured on the loaded data: t, accel, gyro,
temp (64 B per sample), and a simulated session's ground truth q and ω (56 B more).

The sessions are simulated, then (by default) rewritten without their ground truth, as a real
recording is: what a 10 h log from the sensor costs. ``--with-truth`` measures the simulated
sessions themselves (their decoded truth counts as decoded arrays).

Two figures per command:
- whole process: peak RSS above a bare interpreter that imported numpy, per sample — this
  includes the libraries' fixed cost (numba/LLVM, scipy, … ≈ 150–250 MB);
- per added sample: each command also runs on a session a fifth as long, and the difference of
  the two peaks over the difference of the sample counts is what grows with the recording
  (what decides how long a recording fits in memory).
Each is given against the decoded arrays with the truth (what this session decodes) and
without it (what a real recording decodes: 64 B per sample).

Target: peak ≤ 3× the decoded arrays, for 1 h at 1 kHz (the default, 3.6 M samples): a row is
'ok' when both its whole-process and its per-added-sample figure are within it.
``fuse`` runs with every method ``imucal fuse --method`` takes (the row ``fuse`` is the
default method; ``fuse smoother`` …), and with the Euler forms of compensation and gyro.

    python bench/bench_memory.py [--samples N] [--only drift report "fuse vqf" ...]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from _measure import DECODED, STRIP

from imucal.analysis.fuse_settings import DEFAULT_FUSE, FuseMethod

WORK = Path(__file__).resolve().parent / "_work"
TARGET = 3.0


def peak(cmd: list[str]) -> tuple[int, float]:
    """(peak RSS bytes, wall s) of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    if status != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return ru.ru_maxrss * 1024, time.perf_counter() - t0


def sessions(n: int, with_truth: bool) -> dict[str, Path]:
    """Still (report, drift, fuse, export), poses (calibrate), warm-up (tempcal), a flight
    (report -o x.csv of a recording that moves): n samples."""
    WORK.mkdir(exist_ok=True)
    py = [sys.executable, "-m", "imucal", "simulate"]
    out = {"static": WORK / f"mem_static_{n}.mcap", "poses": WORK / f"mem_multi_{n}.mcap",
           "warm": WORK / f"mem_warm_{n}.mcap", "flight": WORK / f"mem_flight_{n}.mcap"}
    args = {"static": ["static", "--duration", str(n / 1000.0), "--seed", "1"],
            "flight": ["flight", "--duration", str(n / 1000.0), "--seed", "4"],
            # 26 poses with moves between them, held long enough to make n
            "poses": ["multi-position", "--poses", "26", "--samples-per-pose",
                      str(max(400, n // 30)), "--seed", "2"],
            "warm": ["warm-up", "--duration", str(n / 1000.0), "--seed", "3"]}
    for k, path in out.items():
        if not path.exists():
            subprocess.run([*py, *args[k], "-o", str(path), "--rate", "1000"], check=True,
                           stdout=subprocess.DEVNULL)
    if with_truth:
        return out
    real = {}
    for k, path in out.items():  # the same recording as the sensor gives it: no truth
        real[k] = path.with_name(path.stem + "_real.mcap")
        if not real[k].exists():  # (in a child: see decoded_bytes)
            subprocess.run([sys.executable, "-c", STRIP, str(path), str(real[k])], check=True)
    return real



def decoded_bytes(path: Path) -> tuple[int, int, int]:
    """(samples, bytes of t/accel/gyro/temp, bytes of the truth arrays) as the loader decodes,
    in a child process: this one stays small, since a child's peak RSS starts from its
    parent's (Linux keeps the old memory's high-water mark across exec)."""
    out = subprocess.run([sys.executable, "-c", DECODED, str(path)], check=True,
                         capture_output=True, text=True).stdout.split()
    n, base, truth = (int(v) for v in out)
    return n, base, truth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=3_600_000)
    ap.add_argument("--only", nargs="*", help="commands to run (default: all)")
    ap.add_argument("--with-truth", action="store_true",
                    help="the simulated sessions as they are, with their ground truth")
    a = ap.parse_args()
    py = [sys.executable, "-m", "imucal"]
    bare, _ = peak([sys.executable, "-c", "import numpy"])

    def out(name: str) -> str:
        return str(WORK / name)

    def cases(s: dict[str, Path]) -> dict[str, tuple[Path, list[str]]]:
        st = str(s["static"])
        return {
            "report": (s["static"], [*py, "report", st, "-o", out("mem_report.html")]),
            "report -o csv": (s["static"], [*py, "report", st, "-o", out("mem.csv")]),
            "report -o csv moving": (s["flight"], [*py, "report", str(s["flight"]), "-o",
                                                  out("mem.csv")]),
            "drift": (s["static"], [*py, "drift", st, "--json"]),
            "calibrate": (s["poses"], [*py, "calibrate", str(s["poses"]), "-o",
                                       out("mem_cal.json")]),
            "fuse": (s["static"], [*py, "fuse", st, "-o", out("mem_fuse.csv")]),
            **{f"fuse {m.value}": (s["static"], [*py, "fuse", st, "--method", m.value, "-o",
                                                 out("mem_fuse.csv")])
               for m in FuseMethod if m.value != DEFAULT_FUSE.method},
            "fuse comp euler": (s["static"], [*py, "fuse", st, "--method", "compensation",
                                              "--form", "euler", "-o", out("mem_fuse.csv")]),
            "fuse gyro euler": (s["static"], [*py, "fuse", st, "--method", "gyro",
                                              "--kinematics", "euler", "-o",
                                              out("mem_fuse.csv")]),
            "tempcal": (s["warm"], [*py, "tempcal", str(s["warm"]), "-o",
                                    out("mem_tempcal.json")]),
            "export": (s["static"], [*py, "export", st, "-o", out("mem_export.csv")]),
            "info": (s["static"], [*py, "info", st, "--json"]),
        }

    big = cases(sessions(a.samples, a.with_truth))
    small = cases(sessions(a.samples // 5, a.with_truth))
    names = [k for k in big if not a.only or k in a.only]
    print(f"peak RSS above a bare `import numpy` ({bare / 1e6:.0f} MB), one run each; "
          f"'decoded' is measured on the loaded arrays (target ≤ {TARGET:g}×)")
    print(f"{'command':20s} {'samples':>9s} {'peak':>8s} {'B/sample':>9s} {'×dec+truth':>10s} "
          f"{'×dec':>6s} | {'added B/s':>9s} {'×dec+truth':>10s} {'×dec':>6s} {'wall':>6s}")
    for name in names:
        res = []
        for src, cmd in (small[name], big[name]):
            for f in ("mem_report.html", "mem.csv", "mem_cal.json", "mem_fuse.csv",
                      "mem_tempcal.json", "mem_export.csv"):
                (WORK / f).unlink(missing_ok=True)
            n, base_b, truth_b = decoded_bytes(src)
            m, wall = peak(cmd)
            res.append((n, m, wall, base_b / n, truth_b / n))
        (n0, m0, *_), (n, m, wall, dec, tru) = res
        per = (m - bare) / n
        marginal = (m - m0) / (n - n0)
        # the whole process's peak, against what the load decodes (and the added bytes too)
        verdict = "ok" if max(per, marginal) <= TARGET * (dec + tru) else "OVER"
        print(f"{name:20s} {n:9d} {m / 1e6:6.0f}MB {per:9.1f} {per / (dec + tru):10.2f} "
              f"{per / dec:6.2f} | {marginal:9.1f} {marginal / (dec + tru):10.2f} "
              f"{marginal / dec:6.2f} {wall:5.1f}s  {verdict} (target ≤ {TARGET:g}×)",
              flush=True)
    print(f"decoded per sample: {dec:.0f} B (t, accel, gyro, temp) + {tru:.0f} B truth")


if __name__ == "__main__":
    main()
