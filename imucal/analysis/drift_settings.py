"""The settings of `imucal drift` (frozen, validated on construction) and the names of their
choices; kept free of the numerical imports so that the command line lists the choices cheaply."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from imucal import mpu6050
from imucal.algo.clipped_stats import BASIC_VALUES, DEFAULT_CLIP, ClipSettings
from imucal.errors import ImucalError


class TauSpacing(str, Enum):
    """The Allan τ grid: octave (1, 2, 4, … samples) or log (per decade)."""

    OCTAVE = "octave"
    LOG = "log"


TAU_SPACINGS = tuple(m.value for m in TauSpacing)


MAX_WINDOW = 1_000_000
"""The largest clipped-drift window C, samples (the estimate needs several whole windows)."""
MAX_BANDWIDTH_HZ = 100_000.0
"""The largest --bandwidth-hz (a filter above the sample rate's Nyquist frequency leaves the
samples white; any value beyond it means the same)."""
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
    bandwidth_hz: float | None = None
    """The samples' low-pass bandwidth (−3 dB, Hz) for an input that does not record its DLPF
    (a CSV, an imported flight log): the noise fit starts at τ = 1/bandwidth. None: found from
    the Allan curve's low-pass peak (README, drift)."""
    dlpf_cfg: int | None = None
    """The MPU-6050's DLPF_CFG (0..6) for such an input: the bandwidth of its table, the fit's
    start exactly as for a session that records it."""

    def lowpass_hz(self) -> float | None:
        """The bandwidth the settings give (of ``dlpf_cfg`` the lower of the accelerometer's
        and the gyro's, as for a recorded DLPF_CFG), or None."""
        if self.dlpf_cfg is not None:
            return dlpf_bandwidth_hz(self.dlpf_cfg)
        return self.bandwidth_hz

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
        if self.bandwidth_hz is not None and self.dlpf_cfg is not None:
            raise ImucalError("give --bandwidth-hz or --dlpf, not both (DLPF_CFG names a "
                              "bandwidth)")
        if self.bandwidth_hz is not None and not (math.isfinite(self.bandwidth_hz)
                                                  and 0 < self.bandwidth_hz <= MAX_BANDWIDTH_HZ):
            raise ImucalError(f"--bandwidth-hz must be within 0 < f ≤ {MAX_BANDWIDTH_HZ:g} Hz "
                              f"(got {self.bandwidth_hz:g}): the samples' low-pass, e.g. 44 for "
                              "DLPF_CFG 3")
        if self.dlpf_cfg is not None and self.dlpf_cfg not in mpu6050.DLPF_TABLE:
            raise ImucalError(f"--dlpf must be 0..6 (got {self.dlpf_cfg})")


def dlpf_bandwidth_hz(dlpf_cfg: int) -> float:
    """The lower of the accelerometer's and the gyro's bandwidth of a DLPF_CFG, Hz."""
    acc_bw, _, gyro_bw, _, _ = mpu6050.DLPF_TABLE[dlpf_cfg]
    return min(acc_bw, gyro_bw)


DEFAULT_DRIFT = DriftSettings()
