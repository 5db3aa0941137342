"""`imucal batch` benchmark: wall time of N simulated sessions serially (in this process) and on a
local Dask cluster of W worker processes (target: ≥ 1.6× with 2 workers on a 2-core machine),
Dask's per-task overhead, and each task's own time on a worker against in this process, measured
in the same run.

    python bench/bench_batch.py [--sessions 20] [--workers 2] [--rounds 2] [--poses 26]
                                [--samples 1500] [--no-dask-defaults]

The sessions are simulated multi-position captures (different seeds: different boards); the
command is `calibrate` (the task the CLI submits: imucal/batch/tasks.py). Serial: one file is
run first so numba's kernels are loaded, as a warm worker's are. Cluster: the wall time with the
cluster's start (what `imucal batch` costs from the command line), and on a running, warmed
cluster (what a long batch or an existing scheduler sees), the two interleaved with serial runs
(serial, cluster, serial, cluster, …: the machine may be shared). Per-task overhead: the wall
time per no-op task on the running cluster (submit, schedule, run, gather), and the batch's
wall time against its tasks' own time.

Per task, in this process and on a worker: wall time, CPU time and minor page faults of the
task's thread. A task on a worker used to run ~2× slower than in-process, because Dask's nanny
starts workers with MALLOC_TRIM_THRESHOLD_=65536 (imucal/batch/malloc.py): the page faults show
it. Unless --no-dask-defaults, the last part starts a cluster with Dask's defaults (as
`dask worker` gives) and runs the tasks without and then with imucal's undoing of the setting.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imucal.batch.runner import (  # noqa: E402
    ALLOWED_FAILURES,
    BatchSettings,
    run_batch,
    start_local_cluster,
)
from imucal.sim.simulator import SimSettings, simulate  # noqa: E402


def _noop(i: int) -> int:
    return i


def _measured_task(command: str, path: str, options: dict[str, Any],
                   report_path: str | None, skip_malloc_restore: bool = False) -> dict[str, Any]:
    """The batch task, with its thread's CPU time and minor page faults in the row's "bench"
    (``skip_malloc_restore``: as before imucal undid Dask's malloc setting)."""
    import resource

    from imucal.batch import malloc
    from imucal.batch.tasks import run_file

    if skip_malloc_restore and malloc.malloc_state() is None:
        malloc._state = "skipped (bench)"  # noqa: SLF001 - the bench's before/after only
    who = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)
    r0 = resource.getrusage(who)
    row = run_file(command, path, options, report_path)
    r1 = resource.getrusage(who)
    row["bench"] = {"cpu_s": r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime,
                    "sys_s": r1.ru_stime - r0.ru_stime,
                    "faults": r1.ru_minflt - r0.ru_minflt,
                    "env": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                    "malloc": malloc.malloc_state()}
    return row


def _skipping_task(command: str, path: str, options: dict[str, Any],
                   report_path: str | None) -> dict[str, Any]:
    return _measured_task(command, path, options, report_path, skip_malloc_restore=True)


def _load() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def _per_task(doc: dict[str, Any]) -> dict[str, float]:
    rows = doc["results"]
    assert doc["failed"] == 0, [r["error"] for r in rows if not r["ok"]]
    return {"s": statistics.fmean(r["batch"]["seconds"] for r in rows),
            "cpu": statistics.fmean(r["bench"]["cpu_s"] for r in rows),
            "sys": statistics.fmean(r["bench"]["sys_s"] for r in rows),
            "faults": statistics.fmean(r["bench"]["faults"] for r in rows),
            "total": sum(r["batch"]["seconds"] for r in rows)}


def _fmt(p: dict[str, float]) -> str:
    return (f"{p['s']:.3f} s wall, {p['cpu']:.3f} s CPU ({p['sys']:.3f} s system), "
            f"{p['faults']:6.0f} page faults per task")


def _timed(fn: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="interleaved serial/cluster rounds")
    ap.add_argument("--poses", type=int, default=26)
    ap.add_argument("--samples", type=int, default=1500, help="samples per pose")
    ap.add_argument("--noop-tasks", type=int, default=200)
    ap.add_argument("--no-dask-defaults", action="store_true",
                    help="skip the run on a cluster with Dask's default worker environment")
    args = ap.parse_args()

    from distributed import Client

    os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)  # the workers inherit this process's
    w = args.workers
    with tempfile.TemporaryDirectory() as d:
        files = []
        for i in range(args.sessions):
            p = Path(d) / f"board{i:02d}.mcap"
            simulate(SimSettings(scenario="multi-position", seed=100 + i, poses=args.poses,
                                 samples_per_pose=args.samples)).write(p)
            files.append(p)
        options = {"latitude": 50.0}
        print(f"{args.sessions} sessions of {args.poses} poses × {args.samples} samples; "
              f"`calibrate --latitude 50`; {os.cpu_count()} cores; {_load()}")

        def serial() -> dict[str, Any]:
            return run_batch("calibrate", files, options, BatchSettings(workers=0),
                             task=_measured_task)

        run_batch("calibrate", files[:1], options, BatchSettings(workers=0))  # numba's kernels
        cold, t_cold = _timed(lambda: run_batch("calibrate", files, options,
                                                BatchSettings(workers=w)))
        assert cold["failed"] == 0
        print(f"{w} workers, cluster start included: {t_cold:6.2f} s  ({_load()})")

        cluster, t_start = _timed(lambda: start_local_cluster(w))
        try:
            addr = cluster.scheduler_address

            def on_cluster(task: Any = _measured_task, some: list[Path] = files) -> Any:
                return run_batch("calibrate", some, options,
                                 BatchSettings(scheduler_address=addr), task=task)

            first, t_first = _timed(lambda: on_cluster(some=files[:w]))
            first_task = max(r["batch"]["seconds"] for r in first["results"])
            print(f"  cluster start {t_start:.2f} s; first file on each fresh worker "
                  f"{t_first:.2f} s wall ({first_task:.2f} s in the task: imports, numba's "
                  "cached kernels)")

            serial_walls, cluster_walls, speedups = [], [], []
            serial_docs, cluster_docs = [], []
            for k in range(args.rounds):
                s_doc, t_s = _timed(serial)
                c_doc, t_c = _timed(on_cluster)
                serial_walls.append(t_s)
                cluster_walls.append(t_c)
                speedups.append(t_s / t_c)
                serial_docs.append(s_doc)
                cluster_docs.append(c_doc)
                print(f"round {k + 1}: serial {t_s:6.2f} s, {w} workers (running cluster) "
                      f"{t_c:6.2f} s: speed-up {t_s / t_c:.2f}×  ({_load()})")
            s_last, t_s = _timed(serial)  # serial, cluster, …, serial: each cluster run between two
            serial_walls.append(t_s)
            serial_docs.append(s_last)
            between = [(serial_walls[i] + serial_walls[i + 1]) / 2 / cluster_walls[i]
                       for i in range(args.rounds)]
            print(f"serial again {t_s:6.2f} s; speed-up against the mean of the serial runs "
                  f"either side: {', '.join(f'{x:.2f}×' for x in between)} "
                  f"(median {statistics.median(between):.2f}×; target ≥ 1.6× with 2 workers)")

            def pooled(docs: list[dict[str, Any]]) -> dict[str, float]:
                return _per_task({"results": [r for doc in docs for r in doc["results"]],
                                  "failed": sum(doc["failed"] for doc in docs)})

            s_task, c_task = pooled(serial_docs), pooled(cluster_docs)
            print(f"per task, in this process: {_fmt(s_task)}")
            print(f"per task, on a worker:     {_fmt(c_task)}  "
                  f"(worker/in-process: {c_task['s'] / s_task['s']:.2f}× wall, "
                  f"{c_task['cpu'] / s_task['cpu']:.2f}× CPU)")
            bounds = []
            for s_doc, c_doc in zip(serial_docs, cluster_docs, strict=False):
                by_worker: dict[int, float] = {}
                for r in c_doc["results"]:
                    by_worker[r["batch"]["worker"]] = by_worker.get(r["batch"]["worker"], 0.0) \
                        + r["bench"]["cpu_s"]
                bounds.append(sum(r["bench"]["cpu_s"] for r in s_doc["results"]) /
                              max(by_worker.values()))
            print(f"  from CPU time (what idle cores would allow, before Dask's overhead): "
                  f"Σ serial / busiest worker's Σ = "
                  f"{', '.join(f'{b:.2f}×' for b in bounds)}")
            envs = {(r["bench"]["env"], r["bench"]["malloc"]) for doc in cluster_docs
                    for r in doc["results"]}
            print(f"  workers' MALLOC_TRIM_THRESHOLD_ and malloc state: {sorted(envs, key=str)}")
            t_c = statistics.median(cluster_walls)
            ideal = statistics.median(_per_task(doc)["total"] for doc in cluster_docs) / w
            print(f"  overhead: running cluster {t_c:.2f} s (median) against its tasks' own time "
                  f"/ {w} = {ideal:.2f} s: {(t_c - ideal) / len(files) * 1e3:.1f} ms per file")
            same = all(a["file"] == b["file"] and a["gyro"] == b["gyro"] and
                       a["accel"] == b["accel"] for a, b in
                       zip(serial_docs[0]["results"], cluster_docs[0]["results"], strict=True))
            print(f"  rows equal to the serial run to the last digit: {same}")
            with Client(addr) as client:
                client.gather(client.map(_noop, range(20), pure=False))
                _, t_noop = _timed(lambda: client.gather(
                    client.map(_noop, range(args.noop_tasks), pure=False)))
            print(f"per-task overhead (no-op tasks): {t_noop / args.noop_tasks * 1e3:.2f} ms "
                  f"per task ({args.noop_tasks} tasks, {w} workers)")
        finally:
            cluster.close()

        if not args.no_dask_defaults:
            _dask_defaults(files[: max(2 * w, min(len(files), 8))], options, w, s_task)


def _dask_defaults(files: list[Path], options: dict[str, Any], w: int,
                   s_task: dict[str, float]) -> None:
    """A cluster with Dask's default worker environment (MALLOC_TRIM_THRESHOLD_=65536, as
    `dask worker` gives): the tasks without imucal's undoing of it, then with it."""
    import dask
    from distributed import Client, LocalCluster

    env_before = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=50)
    try:
        s = BatchSettings(scheduler_address=cluster.scheduler_address)
        warm = run_batch("calibrate", files[:w], options, s, task=_skipping_task)
        assert {r["bench"]["malloc"] for r in warm["results"]} == {"skipped (bench)"}
        before, t_before = _timed(lambda: run_batch("calibrate", files, options, s,
                                                    task=_skipping_task))
        b_task = _per_task(before)
        print(f"Dask's default workers ({_load()}), {len(files)} files:")
        print(f"  MALLOC_TRIM_THRESHOLD_={before['results'][0]['bench']['env']}, not undone: "
              f"{_fmt(b_task)} ({b_task['cpu'] / s_task['cpu']:.2f}× the CPU in-process); "
              f"wall {t_before:.2f} s")
        with Client(cluster.scheduler_address) as client:  # new processes: restore is once each
            client.restart()
        run_batch("calibrate", files[:w], options, s, task=_measured_task)
        after, t_after = _timed(lambda: run_batch("calibrate", files, options, s,
                                                  task=_measured_task))
        a_task = _per_task(after)
        states = {r["bench"]["malloc"] for r in after["results"]}
        print(f"  undone by the task ({', '.join(sorted(states))}): {_fmt(a_task)} "
              f"({a_task['cpu'] / s_task['cpu']:.2f}× the CPU in-process); wall {t_after:.2f} s")
    finally:
        cluster.close()
        if env_before is None:  # the nanny put Dask's setting into this process's environment
            os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)


if __name__ == "__main__":
    main()
