"""Does a reference attitude agree with the recording it is scored against?

At the recording's rests the accelerometer measures gravity's reaction: a unit vector along the
world's up, in the sensor frame. A reference in the convention of docs/conventions.md §2
(scalar first, sensor → world, world z up) gives that same vertical as ``R(q)ᵀ·(0, 0, 1)``;
uncalibrated, an MPU-6050 agrees with it within a few degrees. A reference written in another
convention — scalar last (scipy's ``Rotation.as_quat()``, ROS ``x, y, z, w``), world → sensor,
a NED world, a flight controller's FRD body → NED — disagrees by tens of degrees and would be
scored without a word (session 5 T5: 136.6° instead of 2.29°). :func:`check_reference_vertical`
refuses such a reference when one of those readings fits and the documented one does not, and
warns when none fits (a reference of another recording, or another mounting). It never
corrects the reference: the user fixes the file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal.algo import quaternion as quat
from imucal.errors import ImucalError

DISAGREE_DEG = 20.0
"""A reference whose vertical is further than this (median over the rest samples) from the
accelerometer's is not in the documented convention, or not of this recording."""

ATTITUDE_DISAGREE_DEG = 4.0
"""An attitude CSV (``report --attitude``, docs/conventions.md §3.5) shown as this recording's
whose vertical is further than this from the accelerometer's at rest is warned. Fused from the
recording itself an attitude agrees far closer: within 2.5° by every method but gyro (the
sample flight, a simulated flight, test.BIN, sample_log_small.ulg, multi_position), which
integrates without gravity (7.6° after multi_position's 3 minutes); the sample flight's
smoother attitude shown for test.BIN is 5.2° off (session 6 T6-9)."""

MIN_REST_SAMPLES = 20
"""Fewer rest samples with a known reference attitude than this: no check."""

_UP = np.array([0.0, 0.0, 1.0])
_FRD = np.array([1.0, -1.0, -1.0])  # sensor frame ↔ FRD body frame: (x, −y, −z)


@dataclass(frozen=True)
class Reading:
    """One way a reference file's quaternions may have been meant."""

    name: str
    """How the file reads this way (the error's words)."""
    fix: str
    """What makes the file the documented convention."""
    up: Callable[[np.ndarray], np.ndarray]
    """The world's up in the sensor frame (N×3) from the file's quaternions as read (N×4)."""


def _scalar_last(q: np.ndarray) -> np.ndarray:
    """The file's columns (qw, qx, qy, qz) holding x, y, z, w: the quaternion (w, x, y, z)."""
    return q[:, [3, 0, 1, 2]]


_LAST_FIX = ("write the columns in the order t, qw, qx, qy, qz (scalar first; from scipy: "
             "Rotation.as_quat(scalar_first=True))")
_INVERSE_FIX = "write its conjugate (qw, −qx, −qy, −qz): sensor → world"
_NED_FIX = ("turn it into sensor → ENU (z up): rotate the world by 180° about the "
            "north–east diagonal")
_FRD_FIX = ("turn it into the sensor frame and ENU: q_ENU←NED ⊗ q ⊗ q_FRD←sensor "
            "(the sensor frame is FRD's (x, −y, −z))")

READINGS: tuple[Reading, ...] = (
    Reading("scalar last (x, y, z, w — scipy's as_quat() order, ROS's) under the qw, qx, qy, "
            "qz header", _LAST_FIX, lambda q: quat.rotate_inverse(_scalar_last(q), _UP)),
    Reading("world → sensor (the inverse rotation)", _INVERSE_FIX,
            lambda q: quat.rotate(q, _UP)),
    Reading("sensor → NED (world z down)", _NED_FIX, lambda q: quat.rotate_inverse(q, -_UP)),
    Reading("FRD body → NED (a flight controller's attitude)", _FRD_FIX,
            lambda q: _FRD * quat.rotate_inverse(q, -_UP)),
    Reading("scalar last and world → sensor", f"{_LAST_FIX}, and {_INVERSE_FIX}",
            lambda q: quat.rotate(_scalar_last(q), _UP)),
    Reading("scalar last and sensor → NED", f"{_LAST_FIX}, and {_NED_FIX}",
            lambda q: quat.rotate_inverse(_scalar_last(q), -_UP)),
    Reading("scalar last and FRD body → NED", f"{_LAST_FIX}, and {_FRD_FIX}",
            lambda q: _FRD * quat.rotate_inverse(_scalar_last(q), -_UP)),
)
"""The conventions a reference is commonly written in instead of docs/conventions.md §2's."""


def _median_angle_deg(up: np.ndarray, a_unit: np.ndarray) -> float:
    up = up / np.linalg.norm(up, axis=1, keepdims=True)
    c = np.clip(np.sum(up * a_unit, axis=1), -1.0, 1.0)
    return float(np.degrees(np.median(np.arccos(c))))


def vertical_disagreement(accel: np.ndarray, q_ref: np.ndarray, rest: np.ndarray
                          ) -> tuple[float, list[tuple[float, Reading]]] | None:
    """(median angle, degrees, between the reference's vertical in the documented reading and
    the accelerometer's at the ``rest`` samples; each other reading's median angle, best
    first), or None when fewer than :data:`MIN_REST_SAMPLES` rest samples have a reference."""
    ok = rest & np.all(np.isfinite(q_ref), axis=1)
    a = accel[ok]
    norm = np.linalg.norm(a, axis=1)
    good = norm > 0
    if int(good.sum()) < MIN_REST_SAMPLES:
        return None
    a_unit = a[good] / norm[good, None]
    q = quat.normalize(q_ref[ok][good])
    documented = _median_angle_deg(quat.rotate_inverse(q, _UP), a_unit)
    others = sorted(((_median_angle_deg(r.up(q), a_unit), r) for r in READINGS),
                    key=lambda x: x[0])
    return documented, others


def check_reference_vertical(accel: np.ndarray, q_ref: np.ndarray, rest: np.ndarray,
                             rest_s: float, name: str, limit_deg: float = DISAGREE_DEG,
                             doubt: str | None = None) -> str | None:
    """Refuse (ImucalError) a reference (N×4 on the data's samples, NaN where unknown) whose
    vertical disagrees with the accelerometer's at rest by more than :data:`DISAGREE_DEG` while
    another common convention (:data:`READINGS`) agrees within it (and within half the
    documented reading's angle): the error names that convention and the fix. A warning (the
    returned text) when no reading fits; None when the reference agrees, or there is too
    little rest to tell. ``limit_deg``, ``doubt``: the angle warned beyond and the warning's
    question, for an attitude CSV (:data:`ATTITUDE_DISAGREE_DEG`)."""
    found = vertical_disagreement(accel, q_ref, rest)
    if found is None:
        return None
    documented, others = found
    if documented <= limit_deg:
        return None
    best, reading = others[0]
    said = (f"{name}: its vertical disagrees with the accelerometer's gravity by "
            f"{documented:.0f}° at rest (median over {rest_s:.1f} s of rest)")
    if documented > DISAGREE_DEG and best <= DISAGREE_DEG and best <= documented / 2:
        raise ImucalError(f"{said}, but agrees within {best:.1f}° read as {reading.name}: "
                          f"{reading.fix} (docs/conventions.md §2, §3.2)")
    if doubt is not None:
        return f"{said}: {doubt}"
    return (f"{said}; no common mix-up (scalar last, inverse, NED, FRD) fits either: is it "
            "this recording's, with the sensor mounted as recorded? Its inclination RMSE "
            "measures that disagreement (the convention: docs/conventions.md §2, §3.2)")
