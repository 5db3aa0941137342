"""A sample rate that changes mid-way, in words: the rates in order and the times where they
change (:func:`imucal.algo.timebase.rate_changes` finds them). The contract CSV's reader
refuses such a file (imucal/io/imu_csv.py ``check_rate_changes``), the flight-log readers
warn (imucal/logs/common.py); docs/conventions.md §3.1."""

from __future__ import annotations

import numpy as np


def rate_change_text(t: np.ndarray, offset_s: float = 0.0, clock: str = "") -> str | None:
    """``"200 Hz then 100 Hz; at t = 23 s"`` (``clock`` ``"t = "``): the rates of ``t`` in
    order and the times (``t`` + ``offset_s``) where they change, when
    :func:`imucal.algo.timebase.rate_changes` finds a change; None otherwise."""
    from imucal.algo.timebase import rate_changes

    changes = rate_changes(t)
    if not changes:
        return None
    n = t.size - 1
    cuts = sorted({c.start for c in changes if c.start > 0} | {c.stop for c in changes
                                                               if c.stop < n})
    edges = [0, *cuts, n]
    parts = [f"{1.0 / float(np.median(np.diff(t[a:z + 1]))):.4g} Hz"
             for a, z in zip(edges[:-1], edges[1:], strict=True)]
    at = ", ".join(f"{t[i] + offset_s:.6g}" for i in cuts[:5]) + (" …" if len(cuts) > 5 else "")
    return f"{' then '.join(parts[:6])}{' …' if len(parts) > 6 else ''}; at {clock}{at} s"
