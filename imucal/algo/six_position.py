"""Six-position accelerometer calibration (closed form; the Ferraris method's accelerometer part).

Each sensor axis is pointed up and down once. With ``l = A·a + b`` (A: scale, misalignment and
mounting rotation; b: bias), the up and down means of axis k give b_k = (l⁺_k + l⁻_k)/2 and the
k-th column of A = (l⁺ − l⁻)/(2g). The scale of axis k is the norm of A's k-th row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = "xyz"
ORIENTATIONS = [f"{a} {d}" for a in AXES for d in ("up", "down")]


@dataclass
class SixPositionResult:
    bias: np.ndarray
    """Measured units (m/s²), sensor frame."""
    forward: np.ndarray
    """A in l = A·a + b."""
    poses: dict[str, int]
    """Orientation label → index of the pose used for it."""

    @property
    def matrix(self) -> np.ndarray:
        """The calibration matrix of ``corrected = matrix @ (measured − bias)``: A⁻¹."""
        return np.linalg.inv(self.forward)

    @property
    def scale(self) -> np.ndarray:
        """Per-axis scale factors (row norms of A; 1 = nominal)."""
        return np.linalg.norm(self.forward, axis=1)

    @property
    def rotation(self) -> np.ndarray:
        """A with unit rows (Ferraris' R)."""
        return self.forward / self.scale[:, None]


def orientation_of(mean: np.ndarray, min_cos: float = 0.9) -> str | None:
    """Which axis points up ("z up", "x down", ...) for a pose's mean specific force, or None
    if no axis is within acos(min_cos) of vertical."""
    u = np.asarray(mean, float) / np.linalg.norm(mean)
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) < min_cos:
        return None
    return f"{AXES[k]} {'up' if u[k] > 0 else 'down'}"


def identify_poses(means: np.ndarray) -> tuple[dict[str, list[int]], list[int]]:
    """Group pose means by orientation; returns (label → pose indices, unassigned indices)."""
    groups: dict[str, list[int]] = {}
    other = []
    for i, m in enumerate(means):
        lab = orientation_of(m)
        if lab is None:
            other.append(i)
        else:
            groups.setdefault(lab, []).append(i)
    return groups, other


def six_position(up_down_means: dict[str, np.ndarray], gravity: float) -> SixPositionResult:
    """Closed-form calibration from the mean reading of each of the six orientations
    (keys "x up", "x down", ..., values 3-vectors in measured units)."""
    missing = [o for o in ORIENTATIONS if o not in up_down_means]
    if missing:
        raise ValueError(f"missing orientation(s): {', '.join(missing)}")
    up = np.stack([up_down_means[f"{a} up"] for a in AXES], axis=1)  # columns: pose axis
    down = np.stack([up_down_means[f"{a} down"] for a in AXES], axis=1)
    bias = np.diag((up + down) / 2.0).copy()
    forward = (up - down) / (2.0 * gravity)
    return SixPositionResult(bias=bias, forward=forward, poses={})
