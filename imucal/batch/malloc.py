"""glibc's malloc on Dask workers: undo ``MALLOC_TRIM_THRESHOLD_`` (docs/batch.md "Speed").

Dask's nanny starts every worker process with ``MALLOC_TRIM_THRESHOLD_=65536`` (its config key
``distributed.nanny.pre-spawn-environ``), so that freed memory goes back to the system at once.
Setting that variable (or ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TOP_PAD_``, ``MALLOC_MMAP_MAX_``,
or their ``GLIBC_TUNABLES`` names) switches off glibc's *dynamic* mmap threshold: every
allocation above 128 KiB — every numpy temporary of a session's length — is then a fresh
``mmap``, its pages faulted in one by one, and unmapped again on ``free``. A calibration task
then takes ~80 000 page faults instead of a few thousand and runs 1.5–2× slower than in a plain
process (measured: bench/bench_batch.py prints both).

imucal starts its own local workers without the variable (imucal/batch/runner.py). Workers it
does not start (``--scheduler``: ``dask worker``, a deployment's workers) have it, so each task
first calls :func:`restore_malloc`: once per process, when the environment switched the dynamic
threshold off, it sets the mmap threshold to the ceiling glibc's dynamic rule rises to (32 MiB
on 64-bit, ``DEFAULT_MMAP_THRESHOLD_MAX``) and the trim threshold to twice that (the dynamic
rule's own pairing) with ``mallopt``. glibc cannot switch the dynamic rule back on, so this is
where a plain process ends up after its first large ``free``: a session's arrays come from the
heap again. The cost is what the plain process pays too: up to 64 MiB of freed memory per arena
stays in the worker between tasks. Other C libraries (musl, macOS, Windows) have neither the
variable's effect nor ``mallopt``: there it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Mapping

MALLOC_ENVIRONMENT = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_",
                      "MALLOC_MMAP_MAX_")
"""glibc's variables that each switch the dynamic mmap threshold off (read at process start)."""

MALLOC_TUNABLES = ("glibc.malloc.trim_threshold", "glibc.malloc.mmap_threshold",
                   "glibc.malloc.top_pad", "glibc.malloc.mmap_max")
"""The same settings as ``GLIBC_TUNABLES`` names."""

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""``mallopt`` parameters (glibc's malloc.h)."""

MMAP_THRESHOLD_BYTES = 4 * 1024 * 1024 * ctypes.sizeof(ctypes.c_long)
"""glibc's ``DEFAULT_MMAP_THRESHOLD_MAX``: the ceiling of its dynamic mmap threshold (32 MiB on
64-bit systems)."""

TRIM_THRESHOLD_BYTES = 2 * MMAP_THRESHOLD_BYTES
"""The dynamic rule sets the trim threshold to twice the mmap threshold."""

_state: str | None = None


def dynamic_threshold_disabled(environ: Mapping[str, str] | None = None) -> bool:
    """Whether the environment this process started with switched glibc's dynamic mmap
    threshold off (see the module's text)."""
    env = os.environ if environ is None else environ
    if any(env.get(k) for k in MALLOC_ENVIRONMENT):
        return True
    tunables = env.get("GLIBC_TUNABLES", "")
    return any(t in tunables for t in MALLOC_TUNABLES)


def is_glibc() -> bool:
    """Whether this process runs on glibc (Linux with the GNU C library)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    except (ValueError, OSError):  # the name is unknown off glibc
        return False


def restore_malloc() -> str:
    """Once per process: glibc's large-allocation thresholds as a plain process has them, if the
    environment switched them off. Returns what was done: ``"restored"`` (mallopt applied),
    ``"default"`` (nothing was switched off), ``"not glibc"`` or ``"failed"`` (mallopt refused;
    the task runs anyway, slower)."""
    global _state
    if _state is None:
        _state = _restore()
    return _state


def malloc_state() -> str | None:
    """What :func:`restore_malloc` did in this process (None: not called yet)."""
    return _state


def _restore() -> str:
    if not is_glibc():
        return "not glibc"
    if not dynamic_threshold_disabled():
        return "default"
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return "failed"
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    ok = mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and ok
    return "restored" if ok else "failed"
