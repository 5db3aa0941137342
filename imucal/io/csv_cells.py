"""The contract CSV's numbers as text with numpy alone (docs/conventions.md §3: ``%.6f`` for
time, ``%.9g`` for values, the bytes of Python's correctly rounded ``%``), so that writing a CSV
loads neither numba nor LLVM (≈ 130 MB and 0.5-1.5 s; issue 19 items 1 and 3).

Each value becomes a *cell* of 32 bytes (eight little-endian uint32 words) holding its text at
fixed places with NUL bytes as holes, e.g. ``-12.5`` as ``··-·|··12|···.|5···|…|,``: the sign,
the integer part right-aligned (its leading zeros holes), the point, the fraction left-aligned
(its trailing zeros holes), the separator. A block of rows is its cells side by side, and its
text is the block's bytes without the holes (one boolean compress); no CSV byte is NUL. The
digits come four at a time from 10 000-entry tables of words.

The rounding is :mod:`imucal.io.csv_format`'s kernel's, vectorised: the value scaled to a
9-digit (``%.9g``) or a micro-unit (``%.6f``) integer by one correctly rounded product, at an
apparent tie the product's exact error (Dekker's two-product) decides, ties to even. A value the
cells cannot take (``%.9g`` of magnitudes outside 1e-14 … 1e280, ``%.6f`` of 1e9 or more) sends
its row to :func:`imucal.io.csv_format.format_rows_reference`. ``tests/test_csv_format.py``
holds both to the reference, value for value.

:func:`count_table` is the same text for every value a sensor column can take (a session's raw
int16 count converted at its sensitivity): ``imucal export`` of a session writes a count's text
by looking it up instead of formatting it again."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

FIXED6 = 1
GENERAL9 = 0
"""Column kinds, as :mod:`imucal.io.csv_format`'s."""
WORDS = 8
"""uint32 words per cell (32 bytes); the last holds the separator."""

_P10F = np.array([10.0 ** i for i in range(23)])


def _digit_tables() -> tuple[np.ndarray, ...]:
    """Words of the four digits of 0 … 9999 (the first digit in the lowest byte): all four;
    leading zeros as holes (0: all holes); the same with 0 as ``0``; trailing zeros as holes
    (0: all holes); two digits of 0 … 99 then two holes."""
    v = np.arange(10000)
    d = np.stack([v // 1000, v // 100 % 10, v // 10 % 10, v % 10], axis=1).astype(np.uint32)
    d += 48
    shift = np.array([0, 8, 16, 24], np.uint32)
    lead, trail = d.copy(), d.copy()
    for i in range(4):
        lead[v < 10 ** (3 - i), i] = 0
        trail[v % 10 ** (4 - i) == 0, i] = 0
    full = (d << shift).sum(axis=1, dtype=np.uint32)
    lead_w = (lead << shift).sum(axis=1, dtype=np.uint32)
    lead_one = lead_w.copy()
    lead_one[0] = 48 << 24
    trail_w = (trail << shift).sum(axis=1, dtype=np.uint32)
    two = full[:100] >> np.uint32(16)
    return full, lead_w, lead_one, trail_w, two


_FULL, _LEAD, _LEAD_ONE, _TRAIL, _TWO = _digit_tables()
_LEAD_FULL = np.concatenate([_LEAD, _FULL])     # [v + 10000 · (a digit comes before v's)]
_LEAD_ONE_FULL = np.concatenate([_LEAD_ONE, _FULL])
_TRAIL_FULL = np.concatenate([_TRAIL, _FULL])   # [v + 10000 · (a digit comes after v's)]
_MINUS = np.uint32(45 << 16)                    # word 0: ··-·
_POINT = np.uint32(46 << 24)                    # word 3 (1 in exponent form): ···.
_ZERO = np.uint32(48 << 24)                     # word 0: ···0
_NAN = (np.uint32(ord("n") << 24), np.uint32(ord("a") | ord("n") << 8))
_INF = (np.uint32(ord("i") << 24), np.uint32(ord("n") | ord("f") << 8))


def two_product(x: np.ndarray, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(hi, lo) with hi + lo = x·y exactly (Dekker's product by Veltkamp splitting), of
    arrays or of floats: also compiled, as :mod:`imucal.io.csv_format`'s kernel of it."""
    hi = x * y
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    cy = 134217729.0 * y
    yh = cy - (cy - y)
    yl = y - yh
    lo = ((xh * yh - hi) + xh * yl + xl * yh) + xl * yl
    return hi, lo


def _round_scaled(s: np.ndarray, a: np.ndarray, p: np.ndarray | float,
                  divide: np.ndarray | bool) -> np.ndarray:
    """s = a·p (or a/p), correctly rounded, rounded to the integer nearest the exact a·p, ties
    to even (float64 integers; s < 2⁵⁰): away from an apparent tie of s its own nearest, at one
    the sign of the product's exact error (csv_format._round_scaled, value for value)."""
    m = np.rint(s)
    tie = np.flatnonzero(np.abs(s - m) == 0.5)
    if tie.size:
        st, at = s[tie], a[tie]
        pt = p[tie] if isinstance(p, np.ndarray) else p
        dv = divide[tie] if isinstance(divide, np.ndarray) else np.full(tie.size, divide)
        hi, lo = two_product(st, pt)  # divide: the sign of a/p − s is that of a − s·p
        r = at - hi
        err = np.where(r == lo, 0.0, np.where(r > lo, 1.0, -1.0))
        hi, lo = two_product(at, pt)
        err = np.where(dv, err, lo + (hi - st))
        f = np.floor(st)
        m[tie] = f + ((err > 0) | ((err == 0) & (np.fmod(f, 2.0) == 1.0)))
    return m


def _split4(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v // 10⁴, v % 10⁴) of float64 integers below 10¹², exactly (the quotient's rounding
    cannot reach the next integer: its distance to it is at least 10⁻⁴)."""
    q = np.floor(v / 1e4)
    return q, v - q * 1e4


def _integer_zone(w: np.ndarray, ip: np.ndarray, neg: np.ndarray) -> None:
    """Words 0-2: the sign and the integer part ip (float64 integers below 10⁹) without its
    leading zeros (at least one digit)."""
    sign = np.where(neg, _MINUS, np.uint32(0))
    if not (ip >= 1e4).any():  # the usual block: at most four integer digits
        w[0] = sign
        w[1] = 0
        np.take(_LEAD_ONE, ip.astype(np.int32), out=w[2])
        return
    i0 = np.floor(ip / 1e8)
    i1, i2 = _split4(ip - i0 * 1e8)
    has0 = i0 > 0
    i0 += 48
    i0 *= 1 << 24
    w[0] = np.where(has0, i0, 0.0)
    w[0] |= sign
    j = i1.astype(np.int32)
    j[has0] += 10000
    np.take(_LEAD_FULL, j, out=w[1])
    j = i2.astype(np.int32)
    j[ip >= 1e4] += 10000
    np.take(_LEAD_ONE_FULL, j, out=w[2])


def _fraction_zone(w: np.ndarray, fr: np.ndarray) -> None:
    """Words 3-6: the point and up to 12 fraction digits (fr: float64 integers below 10¹², the
    digits as one integer) without trailing zeros; no point when fr is 0."""
    w[3] = np.where(fr > 0, _POINT, np.uint32(0))
    f1 = np.floor(fr / 1e8)
    r = fr - f1 * 1e8
    f2, f3 = _split4(r)
    j = f1.astype(np.int32)
    j[r > 0] += 10000
    np.take(_TRAIL_FULL, j, out=w[4])
    j = f2.astype(np.int32)
    j3 = f3.astype(np.int32)
    j[j3 > 0] += 10000
    np.take(_TRAIL_FULL, j, out=w[5])
    np.take(_TRAIL, j3, out=w[6])


def _fixed6(x: np.ndarray, w: np.ndarray, bad: np.ndarray) -> None:
    """``%.6f`` of finite x into w (7 × n words); bad: what the cells cannot take."""
    a = np.abs(x)
    big = ~(a < 1e9)  # and not finite
    if big.any():
        a[big] = 0.0
    m = _round_scaled(a * 1e6, a, 1e6, False)
    over = m >= 1e15  # a just below 1e9 rounded up to it: ten integer digits
    if over.any():
        m[over] = 0.0
    bad |= (big & np.isfinite(x)) | over
    ip = np.floor(m / 1e6)
    _integer_zone(w, ip, np.signbit(x))
    w[3] = _POINT
    f1, f2 = _split4(m - ip * 1e6)
    np.take(_TWO, f1.astype(np.int32), out=w[4])
    np.take(_FULL, f2.astype(np.int32), out=w[5])
    w[6] = 0


def _general9(x: np.ndarray, w: np.ndarray, bad: np.ndarray) -> None:
    """``%.9g`` of finite x into w (7 × n words): positional for decimal exponents −4 … 8,
    else d.dddde±XX; bad: what the cells cannot take."""
    neg = np.signbit(x)
    a = np.abs(x)
    ok = (a >= 1e-280) & (a <= 1e280)  # neither zero nor not finite
    zero = a == 0
    if not ok.all():
        bad |= ~ok & ~zero & np.isfinite(a)
        a[~ok] = 1.0
    e = np.log10(a)
    np.floor(e, out=e)
    e = e.astype(np.int32)  # the decimal exponent, perhaps one off next to a power of ten
    k = 8 - e
    np.clip(k, 0, 22, out=k)
    s = a * _P10F[k]
    redo = np.flatnonzero((e > 8) | (e < -14) | (s >= 1e9) | (s < 1e8))  # (k clipped: redo)
    m_redo = None
    if redo.size:  # the exponent corrected, or a scale that divides: the kernel's loop
        ar, er = a[redo], e[redo]
        br = np.zeros(redo.size, bool)
        for it in range(3):
            kr = 8 - er
            br |= (kr > 22) | (kr < -22)
            kc = np.clip(kr, -22, 22)
            p = _P10F[np.abs(kc)]
            sr = np.where(kc >= 0, ar * p, ar / p)
            hi, lo = sr >= 1e9, sr < 1e8
            if not (hi | lo).any():
                break
            if it == 2:
                br |= hi | lo
                break
            er = er + hi - lo
        br &= ok[redo]
        bad[redo] |= br
        m_redo = _round_scaled(sr, ar, p, kc < 0)
        m_redo[br] = 1e8
        e[redo] = np.where(br, 0, er)
    m = _round_scaled(s, a, _P10F[k], False)  # 10⁸ ≤ m ≤ 10⁹, the 9 significant digits
    if m_redo is not None:
        m[redo] = m_redo
    over = np.flatnonzero(m == 1e9)
    if over.size:
        m[over] = 1e8
        e[over] += 1
    pos = (e >= -4) & (e < 9)
    ec = np.where(pos, e, 0)
    p = _P10F[8 - ec]
    ip = np.floor(m / p)  # exact: m < 2⁵³, and a quotient's distance to the next integer ≥ 1/p
    _integer_zone(w, ip, neg)
    fr = m - ip * p
    fr *= _P10F[ec + 4]  # the fraction's digits on 12 places
    _fraction_zone(w, fr)
    ex = np.flatnonzero(~pos & ok)
    if ex.size:  # d.dddddddde±XX, trailing zeros of the mantissa dropped
        me, ee = m[ex], e[ex].astype(np.int64)
        d0 = np.floor(me / 1e8)
        r = me - d0 * 1e8
        c1, c2 = _split4(r)
        j1, j2 = c1.astype(np.int32), c2.astype(np.int32)
        ae = np.abs(ee)
        w[0, ex] = np.where(neg[ex], _MINUS, np.uint32(0)) | ((d0.astype(np.uint32) + 48) << 24)
        w[1, ex] = np.where(r > 0, _POINT, np.uint32(0))
        w[2, ex] = _TRAIL_FULL[j1 + 10000 * (j2 > 0)]
        w[3, ex] = _TRAIL[j2]
        w[4, ex] = (101 << 8 | np.where(ee < 0, 45, 43) << 16
                    | np.where(ae >= 100, ae // 100 + 48, 0) << 24).astype(np.uint32)
        w[5, ex] = (ae // 10 % 10 + 48 | (ae % 10 + 48) << 8).astype(np.uint32)
        w[6, ex] = 0
    z = np.flatnonzero(zero)
    if z.size:
        w[0, z] = np.where(neg[z], _MINUS, np.uint32(0)) | _ZERO
        w[1:7, z] = 0


def value_cells(x: np.ndarray, kind: int, blank: bool) -> tuple[np.ndarray, np.ndarray]:
    """(words 7 × n uint32, bad n bool): the cells' first seven words of the values x (1-D
    float64) as ``%.6f`` (kind FIXED6) or ``%.9g``; a value that is not finite empty
    (``blank``) or ``nan`` / ``inf`` / ``-inf`` as Python writes it; bad: a value whose text
    the cells cannot hold (its cell is then empty)."""
    w = np.empty((7, x.size), np.uint32)
    bad = np.zeros(x.size, bool)
    (_fixed6 if kind == FIXED6 else _general9)(x, w, bad)
    if not np.isfinite(x).all():
        inf = np.isinf(x)
        nan = np.isnan(x)
        w[:, inf | nan] = 0
        if not blank:
            w[0, nan], w[1, nan] = _NAN
            w[0, inf], w[1, inf] = _INF
            w[0, inf & (x < 0)] |= _MINUS
    if bad.any():
        w[:, bad] = 0
    return w, bad


def format_rows_vectorised(values: np.ndarray, kinds: Sequence[int], blank: bool) -> bytes:
    """Rows of ``values`` (n × k float64) as CSV lines, identical to
    :func:`imucal.io.csv_format.format_rows_reference` (which writes the rows with a value the
    cells cannot hold)."""
    values = np.asarray(values, dtype=np.float64)
    n, k = values.shape
    if n == 0:
        return b""
    cells = np.empty((n, k, WORDS), np.uint32)
    cells[:, :, 7] = 44
    cells[:, -1, 7] = 10
    bad = np.zeros((n, k), bool)
    kinds = list(kinds)
    j = 0
    while j < k:  # runs of columns of one kind together
        j1 = j + 1
        while j1 < k and kinds[j1] == kinds[j]:
            j1 += 1
        w, b = value_cells(values[:, j:j1].ravel(), kinds[j], blank)
        cells[:, j:j1, :7] = w.T.reshape(n, j1 - j, 7)
        bad[:, j:j1] = b.reshape(n, j1 - j)
        j = j1
    return _text(cells, np.flatnonzero(bad.any(axis=1)), values, kinds, blank)


def _text(cells: np.ndarray, bad_rows: np.ndarray, values: np.ndarray | None,
          kinds: Sequence[int], blank: bool) -> bytes:
    """The rows' cells without their holes; the ``bad_rows`` (of ``values``) by the
    reference."""
    if not bad_rows.size:
        flat = cells.reshape(-1).view(np.uint8)
        return flat[flat != 0].tobytes()
    assert values is not None
    from imucal.io.csv_format import format_rows_reference

    parts = []
    s = 0
    for r in [*bad_rows.tolist(), len(cells)]:
        if r > s:
            parts.append(_text(cells[s:r], bad_rows[:0], values, kinds, blank))
        if r < len(cells):
            parts.append(format_rows_reference(values[r:r + 1], kinds, blank))
        s = r + 1
    return b"".join(parts)


@dataclass(frozen=True)
class CountTable:
    """The cells of every value a column of counts can take (:func:`count_table`)."""

    values: np.ndarray
    """float64 per count −32768 … 32767 (index: count + 32768)."""
    cells: np.ndarray
    """65 536 × 8 uint32: each value's cell, ending in the column's separator."""
    bad: np.ndarray
    """65 536 bool: a value the cells cannot hold (its row by the reference)."""


def count_table(values: np.ndarray, last: bool) -> CountTable:
    """The ``%.9g`` cells of ``values``, the 65 536 values of a column of int16 counts
    −32768 … 32767 (a sensor's counts at its sensitivity, converted by the loader's own
    function), each ending in the separator of a last column (newline) or another (comma)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.shape != (65536,):
        raise ValueError(f"a count table has 65536 values, not {values.shape}")
    w, bad = value_cells(values, GENERAL9, True)
    cells = np.empty((len(values), WORDS), np.uint32)
    cells[:, :7] = w.T
    cells[:, 7] = 10 if last else 44
    return CountTable(values, cells, bad)


def write_count_columns(f: BinaryIO, t: np.ndarray, counts: np.ndarray,
                        columns: Sequence[tuple[int, CountTable]], block_rows: int) -> None:
    """Write rows of t (``%.6f``) and of columns looked up by count: ``columns`` holds (column
    of ``counts`` (N × c int16), its :class:`CountTable`); the same bytes as
    :func:`format_rows_vectorised` of t and the counts' values, a block of rows at a time."""
    if counts.dtype != np.int16:  # the tables hold the int16 range only
        raise ValueError(f"counts of dtype {counts.dtype}, not int16")
    n, k = len(t), 1 + len(columns)
    kinds = [FIXED6] + [GENERAL9] * len(columns)
    cells = np.empty((min(n, block_rows), k, WORDS), np.uint32)
    for s in range(0, n, block_rows):
        e = min(n, s + block_rows)
        c = cells[:e - s]
        w, bad = value_cells(t[s:e], FIXED6, True)
        c[:, 0, :7] = w.T
        c[:, 0, 7] = 44
        idx = np.empty(e - s, np.intp)
        for j, (col, table) in enumerate(columns, start=1):
            np.add(counts[s:e, col], np.intp(32768), out=idx)
            c[:, j] = table.cells[idx]
            bad |= table.bad[idx]
        bad_rows = np.flatnonzero(bad)
        values = None
        if bad_rows.size:  # only for the rows the reference writes
            values = np.empty((e - s, k))
            values[:, 0] = t[s:e]
            for j, (col, table) in enumerate(columns, start=1):
                values[:, j] = table.values[counts[s:e, col].astype(np.intp) + 32768]
        f.write(_text(c, bad_rows, values, kinds, True))
