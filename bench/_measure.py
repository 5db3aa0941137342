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


# Child-process scripts the memory benchmarks run (bench_memory, bench_export): each in a fresh
# interpreter, so that what it allocates is not counted in the benchmark's own peak.
STRIP = """
import sys
from dataclasses import replace
from imucal.session.reader import read_session
from imucal.session.writer import write_session
write_session(sys.argv[2], replace(read_session(sys.argv[1]), truth=None))
"""
"""Rewrite session argv[1] as argv[2] without its ground truth, as a real recording is."""

DECODED = """
import sys
from imucal.io.load import load_imu
d = load_imu(sys.argv[1])
base = d.t.nbytes + d.accel.nbytes + d.gyro.nbytes + (d.temp.nbytes if d.temp is not None else 0)
print(d.n, base, sum(a.nbytes for a in (d.truth_q, d.truth_omega) if a is not None))
"""
"""Print the sample count, the decoded arrays' bytes and the decoded truth's bytes of argv[1]."""
