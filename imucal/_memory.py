"""Freed memory back to the system between the phases of a command (issue 19 items 1, 5).

glibc's malloc serves allocations below its mmap threshold from the heap, and after the first
large ``free`` that threshold rises to 32 MiB (``DEFAULT_MMAP_THRESHOLD_MAX``; see
imucal/batch/malloc.py): a recording's 1-D arrays of up to 4 M samples, and every smaller
temporary, come from the heap then. When they are freed the heap keeps up to its trim threshold
(64 MiB) of them, and whatever sits below a live block, as resident memory — which the next
phase (numba's compiler and the CSV formatter after a load) adds to. :func:`release` hands the
free pages back (``malloc_trim``); elsewhere than glibc it does nothing."""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Callable
from typing import Any

_trim: Callable[[int], Any] | None = None
_looked = False


def release() -> None:
    """Return the heap's free pages to the system (glibc's ``malloc_trim(0)``: a few ms)."""
    global _trim, _looked
    if not _looked:
        _looked = True
        if sys.platform.startswith("linux"):
            try:
                f = ctypes.CDLL(None).malloc_trim
                f.argtypes = [ctypes.c_size_t]
                f.restype = ctypes.c_int
                _trim = f
            except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
                pass
    if _trim is not None:
        _trim(0)
