"""Session store benchmark: imucal's chunk reader against the mcap library and Parquet.

Builds a 10-million-sample session (simulated static MPU-6050 at 1 kHz, so the data compress
like real data), then in fresh processes measures the load time and peak memory of:
  imucal   read_session (chunks decompressed whole, records viewed with numpy)
  mcap     the mcap library's iter_messages over the same file (no payload decoding)
  parquet  pyarrow reading the same arrays from a Parquet file (to numpy)
and the writer's throughput. Targets (issue 2): ≥ 50× faster than mcap, within 2× of parquet,
peak memory ≤ 2× the decoded arrays, writing ≥ 1 M samples/s.

    python bench/bench_store.py [--samples N] [--repeat R] [--skip-mcap]
Needs pyarrow (pip install '.[bench]').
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

WORK = Path(__file__).resolve().parent / "_work"


def build(n: int, path: Path, parquet: Path) -> dict:
    from imucal.session.writer import SessionWriter
    from imucal.sim.simulator import SimSettings, simulate

    sim = simulate(SimSettings(scenario="static", seed=1, rate_hz=1000.0, duration_s=n / 990.0 + 5))
    parts = {k: [] for k in ("raw", "counter", "device_time_us", "log_time_ns")}
    got = 0
    for b in sim.blocks():
        for k in parts:
            parts[k].append(getattr(b, k))
        got += len(b.raw)
        if got >= n:
            break
    arrays = {k: np.concatenate(v)[:n] for k, v in parts.items()}
    t0 = time.perf_counter()
    with SessionWriter(path, sim.config) as w:
        step = 1_000_000
        for i in range(0, n, step):
            s = slice(i, i + step)
            w.write_samples(arrays["raw"][s], arrays["counter"][s], arrays["device_time_us"][s],
                            arrays["log_time_ns"][s])
    write_s = time.perf_counter() - t0
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {f"raw{i}": arrays["raw"][:, i] for i in range(7)}
    cols.update(counter=arrays["counter"], device_time_us=arrays["device_time_us"],
                log_time_ns=arrays["log_time_ns"])
    pq.write_table(pa.table(cols), parquet)
    decoded = sum(a.nbytes for a in arrays.values())
    return {"write_s": write_s, "decoded_bytes": decoded, "file_bytes": path.stat().st_size,
            "parquet_bytes": parquet.stat().st_size}


CHILD = {
    "imucal": """
from imucal.session.reader import read_session
def run(p, pq):
    s = read_session(p)
    return s.samples
""",
    "mcap": """
from mcap.reader import make_reader
def run(p, pq):
    n = 0
    with open(p, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
    return n
""",
    "parquet": """
import pyarrow.parquet as pq_
def run(p, pq):
    t = pq_.read_table(pq)
    arrays = {c: t[c].to_numpy() for c in t.column_names}
    return len(arrays['counter'])
""",
}


def child(kind: str, path: str, parquet: str, repeat: int) -> None:
    ns: dict = {}
    exec(CHILD[kind], ns)
    base = rss_kib("VmRSS")
    reset_peak()
    times = []
    n = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        n = ns["run"](path, parquet)
        times.append(time.perf_counter() - t0)
    peak = rss_kib("VmHWM")
    print(json.dumps({"n": n, "best_s": min(times), "median_s": float(np.median(times)),
                      "peak_extra_bytes": (peak - base) * 1024}))


def measure(kind: str, path: Path, parquet: Path, repeat: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", kind, str(path), str(parquet),
                          str(repeat)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-mcap", action="store_true", help="skip the slow mcap iteration")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        kind, path, parquet, repeat = a.child
        child(kind, path, parquet, int(repeat))
        return
    WORK.mkdir(exist_ok=True)
    path, parquet = WORK / f"store_{a.samples}.mcap", WORK / f"store_{a.samples}.parquet"
    b = build(a.samples, path, parquet)
    n = a.samples
    print(f"session: {n:,} samples, {b['file_bytes'] / 1e6:.0f} MB (lz4), parquet "
          f"{b['parquet_bytes'] / 1e6:.0f} MB; decoded arrays {b['decoded_bytes'] / 1e6:.0f} MB")
    print(f"write: {n / b['write_s'] / 1e6:.2f} M samples/s (target ≥ 1)")
    res = {k: measure(k, path, parquet, a.repeat) for k in ("imucal", "parquet")}
    if not a.skip_mcap:
        res["mcap"] = measure("mcap", path, parquet, 1)
    for k, r in res.items():
        assert r["n"] == n, (k, r["n"])
        print(f"{k:8s} load best {r['best_s']:.3f} s (median {r['median_s']:.3f} s), "
              f"peak extra memory {r['peak_extra_bytes'] / 1e6:.0f} MB "
              f"({r['peak_extra_bytes'] / b['decoded_bytes']:.2f}× decoded)")
    im = res["imucal"]["median_s"]
    print(f"imucal vs parquet: {im / res['parquet']['median_s']:.2f}× the time (target ≤ 2)")
    if "mcap" in res:
        print(f"imucal vs mcap iter_messages: {res['mcap']['best_s'] / im:.0f}× faster "
              "(target ≥ 50)")


if __name__ == "__main__":
    main()
