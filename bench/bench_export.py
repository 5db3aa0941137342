"""CSV export benchmark (issue 19 item 1): ``imucal export -o x.csv`` end to end against the same
loader followed by ``pyarrow.csv.write_csv`` of the same columns, in fresh processes, interleaved
(so a loaded machine slows both alike); also the peak RSS of each against the decoded arrays
(t, accel, gyro, temp as float64: 64 bytes per sample) and a bare ``import numpy`` process.

Two sessions of the same samples: the simulated one (its ground truth, 56 B per sample more,
counts as decoded, since the loader decodes it there), and the same rewritten without its truth,
as a real recording is (what bench/bench_memory.py measures by default): 64 B per sample
decoded. ``report -o x.csv`` of the real one is measured beside them (it analyses before it
writes, so its time is given against the same pyarrow peer only as an indication).

A recording that moves (``--no-moving`` leaves it out): a simulated flight of about the same
samples, without its truth. Its ``report -o x.csv`` holds the attitude (fuse's default method,
the calibration analyse tries deciding first); its peer is the same loader, the same analysis
by the whole arrays (``analyse(table_only=True)``, what ``report`` ran before it went block by
block) and ``pyarrow.csv.write_csv`` of the same 15 columns (``csv_columns``).

Targets: imucal's time ≤ 1.3× the peer's, its peak ≤ 1.5× the decoded arrays (above the bare
interpreter's own footprint), for both sessions, at 1 M and at 3.6 M samples.

    python bench/bench_export.py [--samples N] [--repeat R] [--no-report] [--no-moving]
Needs pyarrow (pip install '.[bench]').
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from _measure import DECODED, STRIP

WORK = Path(__file__).resolve().parent / "_work"
TIME_TARGET = 1.3
MEMORY_TARGET = 1.5

PEER = """
import sys
from pathlib import Path
import pyarrow as pa, pyarrow.csv as pc
from imucal.commands.common import load_input
d = load_input(Path(sys.argv[1]), truth=False)  # the loader export itself uses
cols = {"t": d.t, "ax": d.accel[:, 0], "ay": d.accel[:, 1], "az": d.accel[:, 2],
        "gx": d.gyro[:, 0], "gy": d.gyro[:, 1], "gz": d.gyro[:, 2]}
if d.temp is not None:
    cols["temp"] = d.temp
pc.write_csv(pa.table(cols), sys.argv[2])
"""


PEER_MOVING = """
import sys
from pathlib import Path
import pyarrow as pa, pyarrow.csv as pc
from imucal.analysis.report_plan import analyse
from imucal.commands.common import load_input
from imucal.report.session_report import csv_columns
d = load_input(Path(sys.argv[1]), truth=False)
pc.write_csv(pa.table(csv_columns(analyse(d, table_only=True))), sys.argv[2])
"""
"""The moving recording's peer: the loader, the whole-array analysis, pyarrow's writer."""

PEER_FUSE = """
import sys
from pathlib import Path
import pyarrow as pa, pyarrow.csv as pc
from imucal.analysis.fuse import fuse
from imucal.analysis.report_plan import ReportContent
from imucal.commands.common import load_input
from imucal.report.session_report import csv_columns
d = load_input(Path(sys.argv[1]), truth=False)
c = ReportContent(data=d, raw=d, fused=[(fuse(d), None)])
pc.write_csv(pa.table(csv_columns(c)), sys.argv[2])
"""
"""A lighter peer of the moving recording (indicative): the loader, fuse's default method
alone (not the calibration analyse tries first) and pyarrow's writer of the same table."""


def run(cmd: list[str]) -> tuple[float, int, float]:
    """(wall s, peak RSS bytes, CPU s: user + system) of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return wall, ru.ru_maxrss * 1024, ru.ru_utime + ru.ru_stime


def sessions(n: int) -> tuple[Path, Path]:
    """The simulated session of n samples, and the same without its ground truth."""
    WORK.mkdir(exist_ok=True)
    path = WORK / f"export_{n}.mcap"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "imucal", "simulate", "static", "-o", str(path),
                        "--rate", "1000", "--duration", str(n / 1000.0), "--seed", "1"],
                       check=True, stdout=subprocess.DEVNULL)
    real = path.with_name(path.stem + "_real.mcap")
    if not real.exists():
        subprocess.run([sys.executable, "-c", STRIP, str(path), str(real)], check=True)
    return path, real


def moving_session(n: int) -> Path:
    """A simulated flight of about n samples at 1 kHz (the simulator drops a few), without
    its truth."""
    WORK.mkdir(exist_ok=True)
    path = WORK / f"export_flight_{n}.mcap"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "imucal", "simulate", "flight", "-o", str(path),
                        "--rate", "1000", "--duration", str(n / 1000.0), "--seed", "1"],
                       check=True, stdout=subprocess.DEVNULL)
    real = path.with_name(path.stem + "_real.mcap")
    if not real.exists():
        subprocess.run([sys.executable, "-c", STRIP, str(path), str(real)], check=True)
    return real


def decoded_bytes(path: Path) -> tuple[int, int, int]:
    """(samples, bytes of t/accel/gyro/temp, bytes of the truth arrays) as the loader decodes
    them, in a child (this process stays small: a child's ru_maxrss starts from its parent's)."""
    out = subprocess.run([sys.executable, "-c", DECODED, str(path)], check=True,
                         capture_output=True, text=True).stdout.split()
    n, base, truth = (int(v) for v in out)
    return n, base, truth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-report", action="store_true", help="leave out report -o x.csv")
    ap.add_argument("--no-moving", action="store_true",
                    help="leave out report -o x.csv of a recording that moves")
    ap.add_argument("--moving-only", action="store_true",
                    help="only report -o x.csv of the recording that moves, and its peer")
    a = ap.parse_args()
    load_start = os.getloadavg()[0]
    sim, real = sessions(a.samples)
    moving = None if a.no_moving else moving_session(a.samples)
    py = sys.executable
    outs = {"export": WORK / "ours.csv", "export real": WORK / "ours_real.csv",
            "report real": WORK / "report_real.csv", "report moving": WORK / "moving.csv"}
    cases = {
        "export": [py, "-m", "imucal", "export", str(sim), "-o", str(outs["export"])],
        "pyarrow": [py, "-c", PEER, str(sim), str(WORK / "peer.csv")],
        "export real": [py, "-m", "imucal", "export", str(real), "-o",
                        str(outs["export real"])],
        "pyarrow real": [py, "-c", PEER, str(real), str(WORK / "peer_real.csv")],
        "report real": [py, "-m", "imucal", "report", str(real), "-o",
                        str(outs["report real"])],
        "load only": [py, "-c", "import sys; from pathlib import Path; from imucal.commands."
                      "common import load_input; load_input(Path(sys.argv[1]), truth=False)",
                      str(real)],
        "bare": [py, "-c", "import numpy"],
    }
    if a.no_report:
        del cases["report real"]
    if moving is not None:
        cases["report moving"] = [py, "-m", "imucal", "report", str(moving), "-o",
                                  str(outs["report moving"])]
        cases["pyarrow moving"] = [py, "-c", PEER_MOVING, str(moving),
                                   str(WORK / "peer_moving.csv")]
        cases["fuse+pyarrow"] = [py, "-c", PEER_FUSE, str(moving), str(WORK / "peer_fuse.csv")]
        if a.moving_only:
            cases = {k: cases[k] for k in ("report moving", "pyarrow moving", "fuse+pyarrow",
                                           "bare")}
    res: dict[str, list[tuple[float, int, float]]] = {k: [] for k in cases}
    for _ in range(a.repeat):
        for k, cmd in cases.items():
            if k in outs:
                outs[k].unlink(missing_ok=True)  # export refuses to overwrite
            res[k].append(run(cmd))
    n, base_b, truth_b = decoded_bytes(sim)
    n_real, base_real, _ = decoded_bytes(real)
    assert n_real == n, (n, n_real)
    dec = {"sim": base_b + truth_b, "real": base_real}
    if moving is not None:
        n_moving, dec["moving"], _ = decoded_bytes(moving)
    bare_t = min(w for w, _, _ in res["bare"])
    bare_m = min(m for _, m, _ in res["bare"])

    def best(k: str) -> float:
        return min(w for w, _, _ in res[k])

    def cpu(k: str) -> float:
        return min(c for _, _, c in res[k])

    def top(k: str) -> int:
        return max(m for _, m, _ in res[k])

    print(f"{n} samples; decoded {dec['sim'] / 1e6:.0f} MB with the simulated truth, "
          f"{dec['real'] / 1e6:.0f} MB without (a real recording); best time / highest peak of "
          f"{a.repeat}, interleaved (absolute times on a loaded machine are indicative only; "
          f"load average {load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end); "
          "memory above a bare interpreter with "
          f"numpy ({bare_m / 1e6:.0f} MB, {bare_t:.2f} s)")
    rows = [("export", "sim"), ("pyarrow", "sim"), ("export real", "real"),
            ("pyarrow real", "real"), ("report real", "real"), ("load only", "real"),
            ("report moving", "moving"), ("pyarrow moving", "moving"),
            ("fuse+pyarrow", "moving")]
    if moving is not None:
        print(f"  moving: a simulated flight of {n_moving} samples, decoded "
              f"{dec['moving'] / 1e6:.0f} MB (no truth)")
    for k, s in rows:
        if k not in res:
            continue
        m = top(k)
        print(f"  {k:14s} {best(k):6.2f} s   peak {m / 1e6:5.0f} MB = {(m - bare_m) / dec[s]:.2f}× "
              f"decoded ({'incl. truth' if s == 'sim' else 'no truth'})")
    for ours, peer, s in (("export", "pyarrow", "sim"), ("export real", "pyarrow real", "real"),
                          ("report real", "pyarrow real", "real"),
                          ("report moving", "pyarrow moving", "moving"),
                          ("report moving", "fuse+pyarrow", "moving")):
        if ours not in res:
            continue
        pairs = [o / p for (o, _, _), (p, _, _) in zip(res[ours], res[peer], strict=True)]
        mem = (top(ours) - bare_m) / dec[s]
        target = "" if ours == "report real" or peer == "fuse+pyarrow" else \
            f" (target ≤ {TIME_TARGET})"
        print(f"  {ours:14s} time / {peer}: best {best(ours) / best(peer):.2f}, per pair "
              + ", ".join(f"{r:.2f}" for r in pairs) + target
              + f"; CPU time {cpu(ours):.2f} / {cpu(peer):.2f} s = {cpu(ours) / cpu(peer):.2f}")
        above = (f"; above the load alone {(top(ours) - top('load only')) / dec[s]:+.2f}× "
                 "decoded" if s == "real" else "")
        print(f"  {ours:14s} memory / decoded: {mem:.2f} (target ≤ {MEMORY_TARGET}); peak / "
              f"{peer}'s {top(ours) / top(peer):.2f}{above}")
    if "export" in res:
        print(f"  size ours {outs['export'].stat().st_size / 1e6:.0f} MB, "
              f"pyarrow {(WORK / 'peer.csv').stat().st_size / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
