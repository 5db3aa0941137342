"""Shared helpers for the benchmarks: peak memory of this process (Linux)."""

from __future__ import annotations

import resource
from pathlib import Path


def rss_kib(field: str = "VmRSS") -> int:
    """VmRSS / VmHWM of this process, KiB (ru_maxrss would carry the parent's peak over exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def reset_peak() -> None:
    """Reset VmHWM to the current RSS (Linux ≥ 4.0: write 5 to /proc/self/clear_refs)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
