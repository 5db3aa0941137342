"""CSV export benchmark (issue 19 item 1): ``imucal export -o x.csv`` end to end against the same
loader followed by ``pyarrow.csv.write_csv`` of the same columns, in fresh processes, interleaved
(so a loaded machine slows both alike); also the peak RSS of each against the decoded arrays
(t, accel, gyro, temp as float64: 64 bytes per sample) and a bare ``import numpy`` process.

Targets: imucal's time ≤ 1.3× the peer's, its peak ≤ 1.5× the decoded arrays (above the bare
interpreter's own footprint).

    python bench/bench_export.py [--samples N] [--repeat R]
Needs pyarrow (pip install '.[bench]').
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

WORK = Path(__file__).resolve().parent / "_work"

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


def run(cmd: list[str]) -> tuple[float, int]:
    """(wall s, peak RSS bytes) of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return wall, ru.ru_maxrss * 1024


def session(n: int) -> Path:
    WORK.mkdir(exist_ok=True)
    path = WORK / f"export_{n}.mcap"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "imucal", "simulate", "static", "-o", str(path),
                        "--rate", "1000", "--duration", str(n / 1000.0), "--seed", "1"],
                       check=True, stdout=subprocess.DEVNULL)
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    src = session(a.samples)
    py = sys.executable
    cases = {
        "imucal": [py, "-m", "imucal", "export", str(src), "-o", str(WORK / "ours.csv")],
        "pyarrow": [py, "-c", PEER, str(src), str(WORK / "peer.csv")],
        "load only": [py, "-c", "import sys; from pathlib import Path; from imucal.commands."
                      "common import load_input; load_input(Path(sys.argv[1]), truth=False)", str(src)],
        "bare": [py, "-c", "import numpy"],
    }
    res: dict[str, list[tuple[float, int]]] = {k: [] for k in cases}
    for _ in range(a.repeat):
        for k, cmd in cases.items():
            if k == "imucal":
                (WORK / "ours.csv").unlink(missing_ok=True)  # export refuses to overwrite
            res[k].append(run(cmd))
    n = sum(1 for _ in open(WORK / "ours.csv", "rb")) - 1
    from imucal.session.reader import read_session

    truth = read_session(src).truth is not None  # a simulated session decodes its truth too
    decoded = (64 + (56 if truth else 0)) * n
    bare_t = min(w for w, _ in res["bare"])
    bare_m = min(m for _, m in res["bare"])
    print(f"{n} samples, {decoded / 1e6:.0f} MB decoded"
          f"{' incl. truth' if truth else ''}; best of {a.repeat}, interleaved "
          f"(absolute times on a loaded machine are indicative only; load average "
          f"{os.getloadavg()[0]:.1f})")
    for k in ("imucal", "pyarrow", "load only"):
        w = min(x for x, _ in res[k])
        m = max(x for _, x in res[k])
        print(f"  {k:8s} {w:6.2f} s   peak {m / 1e6:7.0f} MB = {(m - bare_m) / decoded:.2f}× "
              f"decoded above a bare interpreter ({bare_m / 1e6:.0f} MB, {bare_t:.2f} s)")
    ours = min(x for x, _ in res["imucal"])
    peer = min(x for x, _ in res["pyarrow"])
    pairs = [o / p for (o, _), (p, _) in zip(res["imucal"], res["pyarrow"], strict=True)]
    print(f"  time ratio imucal/pyarrow: best {ours / peer:.2f}, per pair "
          + ", ".join(f"{r:.2f}" for r in pairs) + "  (target ≤ 1.3)")
    mem = (max(x for _, x in res["imucal"]) - bare_m) / decoded
    load_m = max(x for _, x in res["load only"])
    print(f"  memory imucal/decoded: {mem:.2f}  (target ≤ 1.5); imucal's peak / pyarrow's "
          f"{max(x for _, x in res['imucal']) / max(x for _, x in res['pyarrow']):.2f}, "
          f"the writer's own addition above the load "
          f"{(max(x for _, x in res['imucal']) - load_m) / decoded:.2f}× decoded")
    print(f"  size ours {(WORK / 'ours.csv').stat().st_size / 1e6:.0f} MB, "
          f"pyarrow {(WORK / 'peer.csv').stat().st_size / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
