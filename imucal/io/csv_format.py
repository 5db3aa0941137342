"""Fast, exact writing of numeric CSV columns (docs/conventions.md §3): ``%.6f`` for time and
``%.9g`` for values, the same bytes as Python's ``%`` formatting (correctly rounded), written in
blocks of rows instead of one Python string per value.

A block is formatted by numpy (:mod:`imucal.io.csv_cells`: no numba, so that a command that
compiles nothing, ``export`` above all, never loads numba and LLVM), or, in a process where
numba is loaded already (a command whose analysis compiled kernels) and the CSV is long, by the
compiled kernel here, ≈ 1.5× as fast per row. Both round by scaling to an integer (one
correctly rounded product; at an apparent tie the product's exact error decides, ties to even,
as Python's correctly rounded conversion does); a magnitude outside the plain range (or, for
the kernel, a NaN to be written as ``nan``) sends its row to :func:`format_rows_reference`
(Python's own formatting), so the output is always the reference's. Numbers are written as
numbers, never as per-sample Python objects."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from imucal._numba import njit
from imucal.io.csv_cells import two_product

FIXED6 = 1
"""Column kind: ``%.6f`` (time)."""
GENERAL9 = 0
"""Column kind: ``%.9g`` (values)."""
FORMATS = {FIXED6: "%.6f", GENERAL9: "%.9g"}
BLOCK_ROWS = 16384
"""Rows formatted per kernel call: its buffers (the block's values and their text, ≈ 260 B per
row of 8 columns) are a fixed 4 MB, not 17 MB as at 65 536 rows (issue 19 item 1); the calls'
own cost is still small against a block's formatting."""
KERNEL_ROWS = 50_000
"""A CSV of at least this many rows is written by the compiled kernel when numba is loaded
already (a command whose analysis compiled kernels: loading the formatter's from the cache then
costs ≈ 0.3 s, and it is ≈ 1.5× as fast per row as the vectorised cells); otherwise by
:mod:`imucal.io.csv_cells` (numpy only: a CSV written by a command that compiles nothing never
loads numba, issue 19 items 1 and 3)."""
_ROW_BYTES = 24  # per value: sign, 16 digits/point/exponent, comma — with room to spare

_P10 = np.array([10.0 ** i for i in range(23)])


@njit(cache=True)
def _digits(out, pos, m, width):  # m ≥ 0 as `width` digits (zero-padded)
    for i in range(width - 1, -1, -1):
        out[pos + i] = 48 + m % 10
        m //= 10
    return pos + width


@njit(cache=True)
def _ndigits(m):
    n = 1
    while m >= 10:
        m //= 10
        n += 1
    return n


_two_product = njit(cache=True)(two_product)
"""(hi, lo) with hi + lo = x·y exactly: :func:`imucal.io.csv_cells.two_product` compiled."""


@njit(cache=True)
def _round_scaled(s, a, p, divide):
    """s = a·p (or a/p), correctly rounded, rounded to the nearest integer as the exact a·p
    would be, ties to even (s < 2⁵⁰). Away from a tie of s the side is s's own: the product's
    error is below half of s's last place, and s − ⌊s⌋ − ½ is a whole number of those places."""
    f = math.floor(s)
    m = np.int64(f)
    d = (s - f) - 0.5
    if d > 0:
        return m + 1
    if d < 0:
        return m
    if divide:  # the sign of a/p − s is that of a − s·p
        hi, lo = _two_product(s, p)
        r = a - hi
        err = 0.0 if r == lo else (1.0 if r > lo else -1.0)
    else:
        hi, lo = _two_product(a, p)
        err = lo + (hi - s)
    if err > 0 or (err == 0 and m % 2 == 1):
        return m + 1
    return m


@njit(cache=True)
def _fixed6(out, pos, x):
    neg = math.copysign(1.0, x) < 0
    a = abs(x)
    if a >= 1e9:
        return -1
    m = _round_scaled(a * 1e6, a, 1e6, False)
    if neg:
        out[pos] = 45
        pos += 1
    ip = m // 1000000
    pos = _digits(out, pos, ip, _ndigits(ip))
    out[pos] = 46
    return _digits(out, pos + 1, m % 1000000, 6)


@njit(cache=True)
def _general9(out, pos, x, p10):
    neg = math.copysign(1.0, x) < 0
    a = abs(x)
    if neg:
        out[pos] = 45
        pos += 1
    if a == 0.0:
        out[pos] = 48
        return pos + 1
    if a < 1e-280 or a > 1e280:
        return -1
    e = int(math.floor(math.log10(a)))
    s = 0.0
    for _ in range(3):  # log10 may be off by one next to a power of ten
        k = 8 - e
        if k > 22 or k < -22:
            return -1
        s = a * p10[k] if k >= 0 else a / p10[-k]
        if s >= 1e9:
            e += 1
        elif s < 1e8:
            e -= 1
        else:
            break
    if s >= 1e9 or s < 1e8:
        return -1
    k = 8 - e
    m = _round_scaled(s, a, p10[k] if k >= 0 else p10[-k], k < 0)
    if m == 1000000000:
        m = 100000000
        e += 1
    nd = 9  # significant digits kept: trailing zeros dropped
    while nd > 1 and m % 10 == 0:
        m //= 10
        nd -= 1
    if -4 <= e < 9:
        if e < 0:
            out[pos] = 48
            out[pos + 1] = 46
            pos += 2
            for _ in range(-e - 1):
                out[pos] = 48
                pos += 1
            return _digits(out, pos, m, nd)
        if nd <= e + 1:
            return _digits(out, pos, m * np.int64(p10[e + 1 - nd]), e + 1)
        d = np.int64(p10[nd - e - 1])
        pos = _digits(out, pos, m // d, e + 1)
        out[pos] = 46
        return _digits(out, pos + 1, m % d, nd - e - 1)
    if nd == 1:
        out[pos] = 48 + m
        pos += 1
    else:
        d = np.int64(p10[nd - 1])
        out[pos] = 48 + m // d
        out[pos + 1] = 46
        pos = _digits(out, pos + 2, m % d, nd - 1)
    out[pos] = 101
    out[pos + 1] = 45 if e < 0 else 43
    ae = abs(e)
    return _digits(out, pos + 2, ae, max(2, _ndigits(ae)))


@njit(cache=True)
def _format_block(values, kinds, blank, out, p10):
    """Rows of ``values`` (n × k) as CSV lines into ``out``: (bytes written, rows written); it
    stops before the first row it refuses."""
    pos = 0
    n, k = values.shape
    for r in range(n):
        start = pos
        for j in range(k):
            if j:
                out[pos] = 44
                pos += 1
            x = values[r, j]
            if not math.isfinite(x):
                if blank:
                    continue
                if math.isnan(x):
                    return start, r
                if x < 0:
                    out[pos] = 45
                    pos += 1
                out[pos] = 105
                out[pos + 1] = 110
                out[pos + 2] = 102
                pos += 3
                continue
            pos = _fixed6(out, pos, x) if kinds[j] == FIXED6 else _general9(out, pos, x, p10)
            if pos < 0:
                return start, r
        out[pos] = 10
        pos += 1
    return pos, n


def format_rows_reference(values: np.ndarray, kinds: Sequence[int], blank: bool) -> bytes:
    """The plain reference: each value by Python's ``%`` (non-finite as empty when ``blank``)."""
    fmts = [FORMATS[k] for k in kinds]
    lines = []
    for row in values.tolist():
        lines.append(",".join("" if blank and not math.isfinite(v) else f % v
                              for f, v in zip(fmts, row, strict=True)))
    return ("\n".join(lines) + "\n").encode() if lines else b""


def format_rows_compiled(values: np.ndarray, kinds: Sequence[int], blank: bool,
                         out: np.ndarray | None = None) -> bytes | memoryview:
    """Rows of ``values`` (n × k float64) as CSV lines by the compiled kernel, identical to
    :func:`format_rows_reference`."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    kind = np.asarray(kinds, np.int8)
    need = values.shape[0] * values.shape[1] * _ROW_BYTES + values.shape[0]
    if out is None or out.size < need:
        out = np.empty(need, np.uint8)
    parts: list[bytes] = []
    done = 0
    while True:
        pos, rows = _format_block(values[done:], kind, blank, out, _P10)
        if done + rows == values.shape[0] and not parts:
            return out.data[:pos]  # the buffer itself (a memoryview), no copy
        parts.append(bytes(out[:pos]))
        done += rows
        if done == values.shape[0]:
            return b"".join(parts)
        parts.append(format_rows_reference(values[done:done + 1], kinds, blank))
        done += 1


def format_rows(values: np.ndarray, kinds: Sequence[int], blank: bool,
                out: np.ndarray | None = None, compiled: bool | None = None,
                ) -> bytes | memoryview:
    """Rows of ``values`` (n × k float64) as CSV lines, identical to
    :func:`format_rows_reference`: by the vectorised cells of :mod:`imucal.io.csv_cells`
    (numpy only), or by the compiled kernel (``compiled``; None: when numba is loaded already
    and there are at least :data:`KERNEL_ROWS` rows)."""
    if compiled is None:
        compiled = _kernel_pays(values.shape[0])
    if compiled:
        return format_rows_compiled(values, kinds, blank, out)
    from imucal.io.csv_cells import format_rows_vectorised

    return format_rows_vectorised(values, kinds, blank)


def _kernel_pays(rows: int) -> bool:
    return rows >= KERNEL_ROWS and "numba" in sys.modules


def write_columns(path: str | Path, cols: dict[str, np.ndarray], blank: bool = True,
                  fixed: Sequence[str] = ("t",)) -> None:
    """Write named 1-D columns (equal length) as a CSV: a header line, then ``%.6f`` for the
    ``fixed`` columns and ``%.9g`` for the others, block by block (memory: one block)."""
    names = list(cols)
    n = len(next(iter(cols.values()))) if cols else 0

    def fill(s: int, e: int, block: np.ndarray) -> None:
        for j, c in enumerate(names):
            block[:, j] = cols[c][s:e]

    write_blocks(path, names, n, fill, blank, fixed)


def write_blocks(path: str | Path, names: Sequence[str], n: int,
                 fill: Callable[[int, int, np.ndarray], None], blank: bool = True,
                 fixed: Sequence[str] = ("t",), block_rows: int = BLOCK_ROWS) -> None:
    """As :func:`write_columns`, with the values of rows s … e−1 put into ``block``
    ((e − s) × len(names) float64) by ``fill(s, e, block)``, for consecutive blocks of
    ``block_rows`` rows in order: columns derived from others are computed a block at a time
    instead of as whole-recording arrays."""
    kinds = [FIXED6 if c in fixed else GENERAL9 for c in names]
    rows = min(int(block_rows), max(n, 1))
    block = np.empty((rows, len(names)), np.float64)
    compiled = _kernel_pays(n)
    out = np.empty(rows * len(names) * _ROW_BYTES + rows, np.uint8) if compiled else None
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        for s in range(0, n, rows):
            m = min(rows, n - s)
            fill(s, s + m, block[:m])
            f.write(format_rows(block[:m], kinds, blank, out, compiled))


_reference = format_rows_reference
