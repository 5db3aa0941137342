"""The settings of `imucal drift` (frozen, validated on construction) and the names of their
choices; kept free of the numerical imports so that the command line lists the choices cheaply."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from imucal.algo.clipped_stats import BASIC_VALUES, DEFAULT_CLIP, ClipSettings
from imucal.errors import ImucalError


class TauSpacing(str, Enum):
    """The Allan τ grid: octave (1, 2, 4, … samples) or log (per decade)."""

    OCTAVE = "octave"
    LOG = "log"


TAU_SPACINGS = tuple(m.value for m in TauSpacing)


MAX_WINDOW = 1_000_000
"""The largest clipped-drift window C, samples (the estimate needs several whole windows)."""
MAX_CLIP_SIGMA = 100.0
"""The widest clip half-width k, σ (beyond it nothing is ever clipped)."""


@dataclass(frozen=True)
class DriftSettings:
    """How to characterise a still recording; validated on construction."""

    clip: ClipSettings = DEFAULT_CLIP
    """Window C (samples), clip half-width k (σ) and basic value of the clipped drift estimate."""
    tau_spacing: str = "octave"
    """Allan τ grid: octave (1, 2, 4, … samples) or log (``per_decade`` per decade)."""
    per_decade: int = 10
    """τ values per decade of the log grid (count)."""
    max_series_points: int = 2000
    """Window estimates kept for plots (count; decimated by averaging beyond it)."""

    def __post_init__(self) -> None:
        if not 2 <= self.clip.window <= MAX_WINDOW:
            raise ImucalError(f"--window must be within 2..{MAX_WINDOW:,} samples (got "
                              f"{self.clip.window:,})")
        if not 0 < self.clip.k <= MAX_CLIP_SIGMA:  # also refuses NaN
            raise ImucalError(f"--clip must be within 0 < k ≤ {MAX_CLIP_SIGMA:g} σ (got "
                              f"{self.clip.k:g})")
        if self.clip.basic not in BASIC_VALUES:
            raise ImucalError(f"--basic must be one of {', '.join(BASIC_VALUES)}")
        if self.tau_spacing not in TAU_SPACINGS:
            raise ImucalError("--tau must be octave or log")
        if self.per_decade < 1 or self.max_series_points < 2:
            raise ImucalError("per_decade must be ≥ 1 and max_series_points ≥ 2")


DEFAULT_DRIFT = DriftSettings()
