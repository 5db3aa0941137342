"""Sums of long series made a block at a time, to the bit of numpy's own sum of the whole."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

PAIRWISE_LEAF = 1 << 16
"""The longest run whose values :func:`pairwise_sum` makes at once (a multiple of 8)."""


def pairwise_sum(values: Callable[[int, int], np.ndarray], n: int,
                 leaf: int = PAIRWISE_LEAF) -> float:
    """The sum of a float64 series of ``n`` values, ``values(a, b)`` giving values a … b−1 (a
    contiguous 1-D array), with only runs of ≤ ``leaf`` values made at a time.

    It splits as numpy's pairwise summation of a contiguous array does (``np.add.reduce``: a
    run of m > 128 values is the sum of its first m//2 − (m//2) % 8 and of the rest, each
    split the same way), and sums each run of ≤ ``leaf`` with ``np.add.reduce`` itself, so
    the additions are numpy's of the whole series, in the same order: the result is
    ``np.add.reduce`` of the whole series to the bit (tests/test_block_sum.py checks it
    against numpy on the installed version), without the series in memory (tester2-5 R5)."""
    if n <= 0:
        return 0.0
    if leaf < 128 or leaf % 8:
        raise ValueError("leaf must be a multiple of 8 of at least 128")
    return float(_pairwise(values, 0, n, leaf))


def _pairwise(values: Callable[[int, int], np.ndarray], a: int, n: int, leaf: int):
    if n <= leaf:
        return np.add.reduce(np.ascontiguousarray(values(a, a + n), float))
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(values, a, n2, leaf) + _pairwise(values, a + n2, n - n2, leaf)
