"""How a value with its 1σ is written, the same in the terminal tables and the HTML report."""

from __future__ import annotations

import math


def trend_cell(value: float, sigma: float, scale: float, fmt: str) -> str:
    """Drift's trend and its 1σ ("3.292 ± 3.7", session 8 T8-13), both times ``scale`` in
    ``fmt``; the value alone where σ is not determined (NaN)."""
    if not math.isfinite(sigma):
        return fmt % (value * scale)
    return f"{fmt % (value * scale)} ± {fmt % (sigma * scale)}"
