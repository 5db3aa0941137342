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
        if self.clip.window < 2:
            raise ImucalError("--window must be at least 2 samples")
        if not self.clip.k > 0:
            raise ImucalError("--clip must be positive")
        if self.clip.basic not in BASIC_VALUES:
            raise ImucalError(f"--basic must be one of {', '.join(BASIC_VALUES)}")
        if self.tau_spacing not in TAU_SPACINGS:
            raise ImucalError("--tau must be octave or log")
        if self.per_decade < 1 or self.max_series_points < 2:
            raise ImucalError("per_decade must be ≥ 1 and max_series_points ≥ 2")


DEFAULT_DRIFT = DriftSettings()
