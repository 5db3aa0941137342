"""Flight-log loading: imucal's reader against the parsers it builds on, in the same run.

For each PX4 ULog in ../shared/data/flight_logs:
  pyulog full      ULog(path): pyulog's own parse of the whole file (the peer)
  pyulog filtered  ULog(path, message_name_filter_list=imucal's topics): the part imucal asks for
  imucal           imucal.io.load.load_imu(path): pyulog (filtered) + source listing, pairing,
                   FRD → sensor frame, attitude conversion and slerp, gaps → ImuData
Target (issue 14): imucal ≤ 1.5 × pyulog full. For the ArduPilot log: imucal's load against
pymavlink's own recv_match over the IMU messages.

    python bench/bench_logs.py [--repeat R]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "flight_logs"
sys.path.insert(0, str(ROOT))


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    from pymavlink import DFReader
    from pyulog import ULog

    from imucal.io.load import load_imu
    from imucal.logs.ulog import TOPICS

    if not DATA.exists():
        sys.exit(f"needs {DATA}")
    quiet = contextlib.redirect_stdout(io.StringIO())
    print(f"{'file':46s} {'MB':>5s} {'pyulog full':>12s} {'filtered':>9s} {'imucal':>8s} "
          f"{'imucal/full':>11s} {'imucal/filt':>11s}")
    worst = 0.0
    for path in sorted(DATA.glob("*.ulg")):
        with quiet:
            load_imu(path)  # warm the imports and the page cache
            full = best_of(lambda p=path: ULog(str(p)), args.repeat)
            filt = best_of(lambda p=path: ULog(str(p), message_name_filter_list=TOPICS),
                           args.repeat)
            ours = best_of(lambda p=path: load_imu(p), args.repeat)
        worst = max(worst, ours / full)
        print(f"{path.name:46s} {path.stat().st_size / 1e6:5.2f} {full * 1e3:10.1f}ms "
              f"{filt * 1e3:7.1f}ms {ours * 1e3:6.1f}ms {ours / full:11.2f} {ours / filt:11.2f}")
    print(f"worst imucal / pyulog full: {worst:.2f} (target ≤ 1.5) "
          f"{'PASS' if worst <= 1.5 else 'FAIL'}")

    path = DATA / "test.BIN"
    if path.exists():
        def pymavlink_loop() -> int:
            with contextlib.redirect_stderr(io.StringIO()):
                r = DFReader.DFReader_binary(str(path), zero_time_base=False)
                n = 0
                while r.recv_match(type=["IMU", "IMU2", "ATT"]) is not None:
                    n += 1
            return n

        with quiet:
            load_imu(path)
            peer = best_of(pymavlink_loop, args.repeat)
            ours = best_of(lambda: load_imu(path), args.repeat)
        print(f"{path.name}: pymavlink index + recv_match(IMU, IMU2, ATT) {peer * 1e3:.1f} ms, "
              f"imucal {ours * 1e3:.1f} ms, ratio {ours / peer:.2f}")


if __name__ == "__main__":
    main()
