"""`imucal batch` benchmark: wall time of N simulated sessions serially (in this process) and on a
local Dask cluster of W worker processes (target: ≥ 1.6× with 2 workers on a 2-core machine), and
Dask's per-task overhead, measured in the same run.

    python bench/bench_batch.py [--sessions 20] [--workers 2] [--poses 26] [--samples 1500]

The sessions are simulated multi-position captures (different seeds: different boards); the
command is `calibrate` (the same task the CLI submits: imucal/batch/tasks.py). Serial: one file
is run first so numba's kernels are compiled, as a warm worker's are. Cluster: the wall time
with the cluster's start (what `imucal batch` costs from the command line), and on a running,
warmed cluster (what a long batch or an existing scheduler sees). Per-task overhead: the wall
time per no-op task on the running cluster (submit, schedule, run, gather), and the batch's
wall time against its tasks' own time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imucal.batch.runner import (  # noqa: E402
    ALLOWED_FAILURES,
    BatchSettings,
    run_batch,
)
from imucal.sim.simulator import SimSettings, simulate  # noqa: E402


def _noop(i: int) -> int:
    return i


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--poses", type=int, default=26)
    ap.add_argument("--samples", type=int, default=1500, help="samples per pose")
    ap.add_argument("--noop-tasks", type=int, default=200)
    args = ap.parse_args()

    import dask
    from distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory() as d:
        files = []
        for i in range(args.sessions):
            p = Path(d) / f"board{i:02d}.mcap"
            simulate(SimSettings(scenario="multi-position", seed=100 + i, poses=args.poses,
                                 samples_per_pose=args.samples)).write(p)
            files.append(p)
        options = {"latitude": 50.0}
        print(f"{args.sessions} sessions of {args.poses} poses × {args.samples} samples; "
              f"`calibrate --latitude 50`; {os.cpu_count()} cores")

        run_batch("calibrate", files[:1], options, BatchSettings(workers=0))  # JIT warm-up
        t0 = time.perf_counter()
        serial = run_batch("calibrate", files, options, BatchSettings(workers=0))
        t_serial = time.perf_counter() - t0
        assert serial["failed"] == 0
        task_s = sum(r["batch"]["seconds"] for r in serial["results"])
        print(f"serial:                       {t_serial:7.2f} s  ({task_s / len(files):.3f} s "
              "per file)")

        t0 = time.perf_counter()
        cold = run_batch("calibrate", files, options, BatchSettings(workers=args.workers))
        t_cold = time.perf_counter() - t0
        assert cold["failed"] == 0
        print(f"{args.workers} workers, cluster start:     {t_cold:7.2f} s  "
              f"speed-up {t_serial / t_cold:.2f}×")

        t0 = time.perf_counter()
        with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
            cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1,
                                   processes=True, dashboard_address=None, silence_logs=50)
        t_start = time.perf_counter() - t0
        try:
            addr = cluster.scheduler_address
            t0 = time.perf_counter()
            first = run_batch("calibrate", files[:args.workers], options,
                              BatchSettings(scheduler_address=addr))  # imports, numba cache
            t_first = time.perf_counter() - t0
            first_task = max(r["batch"]["seconds"] for r in first["results"])
            print(f"  cluster start {t_start:.2f} s; first file on each fresh worker "
                  f"{t_first:.2f} s wall ({first_task:.2f} s in the task: imports, numba's "
                  f"cached kernels, against {task_s / len(files):.2f} s warm)")
            t0 = time.perf_counter()
            warm = run_batch("calibrate", files, options, BatchSettings(scheduler_address=addr))
            t_warm = time.perf_counter() - t0
            assert warm["failed"] == 0
            warm_task_s = sum(r["batch"]["seconds"] for r in warm["results"])
            print(f"{args.workers} workers, running cluster:   {t_warm:7.2f} s  "
                  f"speed-up {t_serial / t_warm:.2f}× (target ≥ 1.6× with 2 workers)")
            ideal = warm_task_s / args.workers
            print(f"  tasks' own time {warm_task_s:.2f} s: ideal wall {ideal:.2f} s, overhead "
                  f"{(t_warm - ideal) / len(files) * 1e3:.1f} ms per file")
            same = all(a["file"] == b["file"] and a["gyro"] == b["gyro"] and
                       a["accel"] == b["accel"] for a, b in
                       zip(serial["results"], warm["results"], strict=True))
            print(f"  rows equal to the serial run to the last digit: {same}")
            t0 = time.perf_counter()
            run_batch("calibrate", files, options, BatchSettings(workers=0))
            t_serial2 = time.perf_counter() - t0
            print(f"serial again (the machine is shared): {t_serial2:7.2f} s; running cluster "
                  f"against the mean of both serial runs: "
                  f"{(t_serial + t_serial2) / 2 / t_warm:.2f}×")
            with Client(addr) as client:
                client.gather(client.map(_noop, range(20), pure=False))
                t0 = time.perf_counter()
                futs = client.map(_noop, range(args.noop_tasks), pure=False)
                client.gather(futs)
                t_noop = time.perf_counter() - t0
            print(f"per-task overhead (no-op tasks): {t_noop / args.noop_tasks * 1e3:.2f} ms "
                  f"per task ({args.noop_tasks} tasks, {args.workers} workers)")
        finally:
            cluster.close()


if __name__ == "__main__":
    main()
