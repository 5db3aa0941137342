"""SIGTERM in a local cluster's Dask worker (docs/conventions.md §3; session 12 T12-2).

A worker's tasks run in threads, and a signal reaches only a process's main thread (the
worker's event loop): the ``with atomic_output(…)`` of a report being written cannot clean up
when the worker is stopped — by the nanny when the batch is interrupted and the cluster closes,
or by systemd, which sends SIGTERM to every process of the service. The plugin's handler
removes the worker's open temporaries (imucal.io.output.remove_temporaries) and then lets the
signal take its usual course (the handler that was there before, Python's default: the worker
ends). Imported only where Dask runs (imucal.batch.runner).
"""

from __future__ import annotations

import os
import signal
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin


def _on_term(signum: int, frame: Any) -> None:
    from imucal.io.output import remove_temporaries

    remove_temporaries()
    before = _BEFORE.get(signum, signal.SIG_DFL)
    if callable(before):
        before(signum, frame)
        return
    signal.signal(signum, before)
    os.kill(os.getpid(), signum)  # the usual course, now that nothing is left half-written


_BEFORE: dict[int, Any] = {}


def install() -> None:
    """Take SIGTERM in this (worker) process: the temporaries first (once; main thread only)."""
    import threading

    if threading.current_thread() is not threading.main_thread() or signal.SIGTERM in _BEFORE:
        return
    before = signal.getsignal(signal.SIGTERM)
    if before == signal.SIG_IGN:
        return
    _BEFORE[signal.SIGTERM] = before
    signal.signal(signal.SIGTERM, _on_term)


class CleanUpOnTerm(WorkerPlugin):
    """Installs :func:`install` in each worker of a local cluster (its setup runs in the
    worker's event loop, the process's main thread)."""

    name = "imucal-clean-up-on-sigterm"

    def setup(self, worker: Any) -> None:
        install()
