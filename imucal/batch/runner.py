"""Run one command over many files on Dask: a local cluster of worker processes, or an existing
scheduler (docs/batch.md).

Dask is imported here only, inside the functions that use it (``import imucal`` stays light).
"""

from __future__ import annotations

import glob
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imucal.errors import ImucalError

INPUT_SUFFIXES = (".mcap", ".csv", ".ulg", ".bin", ".db3")
"""What a directory contributes: sessions, CSVs and flight logs (ROS 2 bag folders, recognised by
their metadata.yaml, are taken whole)."""

RETRIES = 2
"""How often Dask re-runs a task that raised (a file's own errors never raise: they are rows)."""

ALLOWED_FAILURES = 3
"""How often a task may be on a worker that died before Dask gives up on it (Dask's
``distributed.scheduler.allowed-failures``); the file then becomes an error row."""

LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
    # Dask's nanny starts each worker with MALLOC_TRIM_THRESHOLD_=65536, which switches glibc's
    # dynamic mmap threshold off: every large numpy temporary becomes a fresh mmap and its page
    # faults, and a task runs 1.5-2x slower than in a plain process (imucal/batch/malloc.py).
    # None drops the variable from what the nanny sets (distributed/nanny.py,
    # _get_env_variables: "unsetting a variable in a config override by setting its value to
    # None"); OMP/MKL/OPENBLAS_NUM_THREADS=1 stay (a task runs on one thread anyway).
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}
"""Dask settings of the local clusters imucal starts (docs/batch.md "Speed")."""

NO_WORKER_TIMEOUT_S = 120.0
"""How long the cluster may have no live worker while files are still waiting before those files
become error rows (a nanny that could not restart its worker on an overloaded machine, a
scheduler whose workers all left): a batch never waits forever."""

_POLL_S = 1.0


@dataclass(frozen=True)
class BatchSettings:
    """Where a batch runs: ``workers`` local worker processes (None: one per core; 0: serially in
    this process), or the Dask scheduler at ``scheduler_address`` (tcp://host:8786)."""

    workers: int | None = None
    scheduler_address: str | None = None
    retries: int = RETRIES
    no_worker_timeout_s: float = NO_WORKER_TIMEOUT_S

    def __post_init__(self) -> None:
        if not self.no_worker_timeout_s > 0:
            raise ImucalError("the no-worker timeout must be a positive number of seconds")
        if self.workers is not None and self.workers < 0:
            raise ImucalError("--workers must be 0 (serial, in this process) or more")
        if self.workers is not None and self.scheduler_address is not None:
            raise ImucalError("give --workers or --scheduler, not both")
        if self.scheduler_address is not None and "://" not in self.scheduler_address and \
                ":" not in self.scheduler_address:
            raise ImucalError(f"--scheduler {self.scheduler_address}: give the scheduler's "
                              "address, e.g. tcp://host:8786")


DEFAULT_BATCH = BatchSettings()


def expand_inputs(patterns: Iterable[str | Path],
                  skipped: list[tuple[Path, str]] | None = None) -> list[Path]:
    """Files from globs, directories (their recordings, recursively, in name order) and plain
    paths, each once, in the order given. A pattern that matches nothing is an error.

    A folder's or a glob's files leave out what imucal wrote that is not a recording
    (:func:`imucal.io.output.own_non_recording`: summary CSVs — the batch's own earlier ``-o``
    and ``--report-dir`` summaries among them — and attitude CSVs), so that a batch run again
    over a folder holding its earlier outputs has the same inputs (finding T12-5); each left out
    is appended to ``skipped`` as (file, what it is). A recording is never left out, even where
    this run's ``-o`` names it (the output check refuses that -o). A file named explicitly is
    taken as given (and refused by the command if it is not a recording)."""
    from imucal.io.output import own_non_recording

    out: list[Path] = []
    seen: set[str] = set()

    def leave_out(q: Path) -> bool:
        why = own_non_recording(q) if q.is_file() else None
        if why is not None and skipped is not None and os.path.realpath(q) not in {
                os.path.realpath(p) for p, _ in skipped}:
            skipped.append((q, why))
        return why is not None

    def add(p: Path) -> None:
        key = os.path.realpath(p)  # a link to a file already listed is the same file
        if key not in seen:
            seen.add(key)
            out.append(p)

    for pat in patterns:
        s = str(pat)
        if not s.strip():  # Path("") is ".": an empty argument must not mean this folder
            raise ImucalError("an input is an empty string: give sessions, logs, CSVs, folders or "
                              "globs (use . for the current folder)")
        matches = sorted(glob.glob(s, recursive=True)) if glob.has_magic(s) else [s]
        if not matches:
            raise ImucalError(f"{s}: matches no file (check the pattern, or quote it so the "
                              "shell does not expand it first)")
        expanded = glob.has_magic(s)
        for m in matches:
            p = Path(m)
            if p.is_dir() and not (p / "metadata.yaml").exists():
                found = [q for q in sorted(p.rglob("*")) if _is_recording(q)]
                kept = [q for q in found if not leave_out(q)]
                if not kept:
                    left = f" (its {len(found)} such file(s) are outputs imucal wrote: " \
                        f"{', '.join(str(q) for q in found[:3])}{' …' if len(found) > 3 else ''})" \
                        if found else ""
                    raise ImucalError(f"{p}: holds no recordings ({', '.join(INPUT_SUFFIXES)} "
                                      f"or ROS 2 bag folders){left}")
                for q in kept:
                    add(q)
            elif not p.exists():
                raise ImucalError(f"{p}: no such file or folder")
            elif expanded and _is_recording(p) and leave_out(p):
                continue
            else:
                add(p)
    if not out:
        raise ImucalError("no input files: give sessions, logs, CSVs, folders or globs")
    return out


def _is_recording(p: Path) -> bool:
    if p.name.startswith("."):
        return False
    if p.is_dir():
        return (p / "metadata.yaml").exists()
    if p.parent.joinpath("metadata.yaml").exists():
        return False  # a bag's own files: the bag folder is the recording
    return p.suffix.lower() in INPUT_SUFFIXES


def report_paths(files: list[Path], report_dir: Path) -> list[Path]:
    """One report file per input in ``report_dir``: the input's name, made unique."""
    used: dict[str, int] = {}
    out = []
    for f in files:
        stem = f.name if f.is_dir() else f.stem
        n = used.get(stem, 0)
        used[stem] = n + 1
        out.append(report_dir / (f"{stem}.html" if n == 0 else f"{stem}-{n + 1}.html"))
    return out


def report_summary_path(report: str | Path) -> Path:
    """The summary CSV written beside one file's report ``NAME.html`` in ``--report-dir``:
    ``NAME.summary.csv`` (docs/batch.md)."""
    return Path(report).with_suffix(".summary.csv")


def run_batch(command: str, files: list[Path], options: dict[str, Any],
              settings: BatchSettings = DEFAULT_BATCH,
              report_files: list[Path] | None = None,
              on_result: Callable[[dict[str, Any]], None] | None = None,
              task: Callable[..., dict[str, Any]] | None = None) -> dict[str, Any]:
    """Run ``command`` on every file; the batch document ``{"results": [...], "failed": N}``
    with the rows in the order of ``files`` (see :func:`imucal.batch.tasks.run_file`), and
    ``cluster`` saying where it ran. ``on_result`` is called as each file finishes; ``task``
    replaces :func:`~imucal.batch.tasks.run_file` (same arguments and row; for tests)."""
    from imucal.batch.tasks import command_function, run_file

    task = task or run_file

    command_function(command)  # an unknown command fails before a cluster starts
    reports: list[str | None] = [None] * len(files) if not report_files \
        else [str(p) for p in report_files]
    jobs = [(str(f), r) for f, r in zip(files, reports, strict=True)]
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    if settings.workers == 0 and settings.scheduler_address is None:
        for i, (f, r) in enumerate(jobs):
            row = task(command, f, options, r)
            rows[i] = row
            if on_result is not None:
                on_result(row)
        where: dict[str, Any] = {"kind": "serial", "workers": 0}
    else:
        where = _run_on_dask(task, command, jobs, options, settings, rows, on_result)
    done = [r for r in rows if r is not None]
    return {"command": command, "results": done,
            "failed": sum(1 for r in done if not r["ok"]), "cluster": where}


def _run_on_dask(task: Callable[..., dict[str, Any]], command: str,
                 jobs: list[tuple[str, str | None]], options: dict[str, Any],
                 settings: BatchSettings, rows: list[dict[str, Any] | None],
                 on_result: Callable[[dict[str, Any]], None] | None) -> dict[str, Any]:
    import dask
    from distributed import Client, wait

    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster: Any = None
        if settings.scheduler_address is not None:
            try:
                client = Client(settings.scheduler_address, timeout="10s")
            except OSError as exc:
                raise ImucalError(f"--scheduler {settings.scheduler_address}: cannot reach a "
                                  f"Dask scheduler there ({_one_line(exc)}); start one with "
                                  "`dask scheduler` (docs/batch.md)") from None
            where: dict[str, Any] = {"kind": "scheduler", "address": settings.scheduler_address}
        else:
            n = settings.workers or os.cpu_count() or 1
            cluster = start_local_cluster(n)
            client = Client(cluster)
            from imucal.batch.worker_signals import CleanUpOnTerm

            client.register_plugin(CleanUpOnTerm())  # a stopped worker leaves no .part (T12-2)
            where = {"kind": "local", "workers": n}
        try:
            if where["kind"] == "scheduler":
                where["workers"] = len(client.nthreads())
            futures = {}
            for i, (f, r) in enumerate(jobs):
                fut = client.submit(task, command, f, options, r, pure=False,
                                    retries=settings.retries, key=f"imucal-{command}-{i}-"
                                    f"{os.getpid()}-{id(jobs)}")
                futures[fut] = i
            pending = set(futures)
            without_worker_since: float | None = None
            while pending:
                try:
                    done, pending = wait(pending, timeout=_POLL_S,
                                         return_when="FIRST_COMPLETED")
                except TimeoutError:  # distributed.wait raises when nothing finished in time
                    done = set()
                for fut in done:
                    i = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a dead worker, after Dask's retries
                        killed = type(exc).__name__ == "KilledWorker"
                        after = (f" after {ALLOWED_FAILURES} retries on other workers"
                                 if killed else "")
                        row = _cluster_error_row(jobs[i][0], f"the task failed on the cluster"
                                                 f"{after}: {type(exc).__name__}: "
                                                 f"{_one_line(exc)}")
                    rows[i] = row
                    if on_result is not None:
                        on_result(row)
                if not pending or done:
                    without_worker_since = None
                    continue
                if client.scheduler_info().get("workers"):
                    without_worker_since = None
                    continue
                now = time.monotonic()
                if without_worker_since is None:
                    without_worker_since = now
                elif now - without_worker_since >= settings.no_worker_timeout_s:
                    waited = settings.no_worker_timeout_s
                    for fut in sorted(pending, key=futures.__getitem__):
                        i = futures[fut]
                        fut.cancel()
                        row = _cluster_error_row(
                            jobs[i][0], f"no live worker on the cluster for {waited:g} s (its "
                            "workers died and none was restarted or joined): the file was not "
                            "run; run the batch again, or with --workers 0 in this process")
                        rows[i] = row
                        if on_result is not None:
                            on_result(row)
                    pending = set()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return where


def start_local_cluster(workers: int) -> Any:
    """A Dask ``LocalCluster`` of ``workers`` worker processes of one thread each, no dashboard,
    started with :data:`LOCAL_CLUSTER_CONFIG` (its workers keep glibc's malloc defaults)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=50)


def _cluster_error_row(file: str, error: str) -> dict[str, Any]:
    """A file's row when the cluster, not the file, failed it."""
    return {"file": file, "ok": False, "error": error,
            "batch": {"board": {"id": f"file:{Path(file).name}", "source": "file name"},
                      "warnings": []}}


def _one_line(text: object) -> str:
    return " ".join(str(text).split())
