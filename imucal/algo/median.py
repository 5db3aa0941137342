"""``np.median`` to the bit, without the import of ``numpy.ma`` that numpy's first median makes.

numpy checks every median of floats for NaNs through ``np.ma.isMaskedArray``, and its first
call imports ``numpy.ma`` for it: ≈ 14 ms of CPU, on the path of every short command that
takes a median of its time steps (``info`` of a flight log: issue 19 item 3, ``info`` ≤ 0.4 s).
:func:`median` is numpy's own ``_median`` (the same partition, the same mean of the middle one
or two values, NaN where the values hold one) without that check; tests/test_median.py keeps
it equal to ``np.median``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def median(a: Any, axis: int | None = None) -> Any:
    """``np.median(a, axis)`` (a float for a whole array, an array along an axis)."""
    a = np.asanyarray(a)
    if type(a) is not np.ndarray or a.dtype.kind not in "biuf":  # masked, complex, dates, …
        return np.median(a, axis=axis)
    size = a.size if axis is None else a.shape[axis]
    if size == 0:  # numpy's warning and NaN
        return np.median(a, axis=axis)
    half = size // 2
    kth = [half - 1, half] if size % 2 == 0 else [half]
    floats = a.dtype.kind == "f"
    if floats:
        kth.append(-1)  # the largest value last: a NaN, when there is one
    part = np.partition(a, kth, axis=axis)
    if part.shape == ():
        return part.item()
    ax = 0 if axis is None else axis
    indexer = [slice(None)] * part.ndim
    indexer[ax] = slice(half, half + 1) if size % 2 == 1 else slice(half - 1, half + 1)
    out = np.mean(part[tuple(indexer)], axis=ax)
    if floats:
        last = part.take(-1, axis=ax)
        nan = np.isnan(last)
        if nan.any():
            if isinstance(out, np.generic):
                return last
            np.copyto(out, last, where=nan)
    return out
