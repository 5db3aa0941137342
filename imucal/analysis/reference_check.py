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

Rests are not needed: over windows of :data:`WINDOW_S` the accelerometer's mean is gravity's
reaction plus the mean linear acceleration, which averages out (a vehicle's velocity changes
little over a second), so the same readings are compared on the windows' low-passed directions
when the recording has no rest (:func:`check_reference_motion`). And one mix-up leaves the
vertical within a few degrees at level attitudes, below :data:`DISAGREE_DEG`: a flight
controller's FRD body → NED (its two half-turns make a turn about the vertical) flips the sign
of the vertical's x component only, so the reference scores twice the pitch. It is told by
which sign of x the accelerometer follows (:func:`pitch_flip`), at rest and in motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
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

LEVEL_PERCENTILE = 10.0
SCALE_TOLERANCE = 0.11
"""The rests' 1 g is the recording's own: the :data:`LEVEL_PERCENTILE` th percentile of the
acceleration's magnitude over the rest samples (a turn, a climb or a tilted hover only add to
it, so the least of it is the level rests'), within ±:data:`SCALE_TOLERANCE` of 1 g — an
uncalibrated MPU-6050's sensitivity (±3 %) and z offset (±80 mg), its datasheet. Against 1 g
itself the sample flight's uncalibrated accelerometer (1.106 g at rest on the ground) kept 11 %
of its ground rests and mostly its hovers, where the thrust tilts the specific force off the
vertical: its own truth read 4.6° off, imucal's smoother attitude 4.9° (session 8 T8-14); on the
recording's own 1 g they read 2.5° and 1.7° (quaternion 2.0°, vqf-offline 1.6°)."""

MIN_REST_SAMPLES = 20
"""Fewer rest samples with a known reference attitude than this: no check."""

WINDOW_S = 1.0
"""The low-pass of the checks during motion: the accelerometer and the reference's vertical
are averaged over windows this long (non-overlapping, from the first sample)."""

STEADY_G = 0.1
STEADY_TURN_DEG = 25.0
"""A window counts when its mean acceleration's magnitude is within this fraction of 1 g
and the reference's vertical turns by under about this (the mean of its unit vectors is
over cos of it) within the window: there the linear acceleration averaged out and the
sensor frame held still enough for the mean to be one direction (a hand's fast
translation, BROAD's trials 15 and 21, leaves tens of degrees in 1 s otherwise)."""

MIN_WINDOWS = 5
"""Fewer windows than this with the reference known on 90 % of their samples: no check during
motion (the recording, or the reference's coverage, is under 5 s)."""

FLIP_MIN_DEG = 5.0
"""The x-flip (FRD → NED) is only said when the documented reading's vertical is further than
this from the accelerometer's along x (RMS over the windows): an uncalibrated MPU-6050's
accelerometer offset (±50 mg on x, ≈ 2.9°, its datasheet) plus a degree or two of mounting
cannot reach it, whereas FRD → NED shows twice the pitch (5° at a pitch of 2.5°)."""

FLIP_RATIO = 3.0
"""… and when the FRD reading's RMS is under 1/FLIP_RATIO of the documented one's. A correct
reference would need the accelerometer's low-passed x to follow minus twice the reference's
pitch — a tilt of the measured specific force against the pitch, at twice its size, sustained
over the recording — which neither a thrust along the body's z (a multicopter accelerating:
its accelerometer keeps to its z axis, so both readings miss by the pitch, ratio ≈ 1) nor
drag nor a hand's motion makes; an offset would have to be over :data:`FLIP_MIN_DEG` and the
attitude held at minus half of it throughout."""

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


def rest_one_g(norm: np.ndarray) -> float:
    """The recording's 1 g (m/s²) from the acceleration's magnitude at its rest samples
    (:data:`LEVEL_PERCENTILE`, :data:`SCALE_TOLERANCE`); 1 g itself without any."""
    if not len(norm):
        return mpu6050.G0
    level = float(np.percentile(norm, LEVEL_PERCENTILE))
    return float(np.clip(level, (1 - SCALE_TOLERANCE) * mpu6050.G0,
                         (1 + SCALE_TOLERANCE) * mpu6050.G0))


def vertical_disagreement(accel: np.ndarray, q_ref: np.ndarray, rest: np.ndarray
                          ) -> tuple[float, list[tuple[float, Reading]]] | None:
    """(median angle, degrees, between the reference's vertical in the documented reading and
    the accelerometer's at the ``rest`` samples; each other reading's median angle, best
    first), or None when fewer than :data:`MIN_REST_SAMPLES` rest samples have a reference.
    Rest samples whose acceleration is more than :data:`STEADY_G` from the recording's 1 g
    (:func:`rest_one_g`) are left out: a
    steady banked turn passes fuse's rest detector (its rates and specific force constant)
    while the accelerometer reads g / cos(bank) along the body's z (a simulated drone, seed 3:
    its truth 21° "off" at such rests, warned, before session 6 T6-17)."""
    ok = rest & np.all(np.isfinite(q_ref), axis=1)
    a = accel[ok]
    norm = np.linalg.norm(a, axis=1)
    one_g = rest_one_g(norm)
    good = (norm > 0) & (np.abs(norm - one_g) <= STEADY_G * one_g)  # not a turn
    if int(good.sum()) < MIN_REST_SAMPLES:
        return None
    a_unit = a[good] / norm[good, None]
    q = quat.normalize(q_ref[ok][good])
    documented = _median_angle_deg(quat.rotate_inverse(q, _UP), a_unit)
    others = sorted(((_median_angle_deg(r.up(q), a_unit), r) for r in READINGS),
                    key=lambda x: x[0])
    return documented, others


def _refuse_or_warn(documented: float, others: list[tuple[float, Reading]], said: str,
                    limit_deg: float = DISAGREE_DEG, doubt: str | None = None) -> str | None:
    """The rest check's decision (:func:`check_reference_vertical`) on the median angles."""
    if documented <= limit_deg:
        return None
    best, reading = others[0]
    if documented > DISAGREE_DEG and best <= DISAGREE_DEG and best <= documented / 2:
        raise ImucalError(f"{said}, but agrees within {best:.1f}° read as {reading.name}: "
                          f"{reading.fix} (docs/conventions.md §2, §3.2)")
    if doubt is not None:
        return f"{said}: {doubt}"
    return (f"{said}; no common mix-up (scalar last, inverse, NED, FRD) fits either: is it "
            "this recording's, with the sensor mounted as recorded? Its inclination RMSE "
            "measures that disagreement (the convention: docs/conventions.md §2, §3.2)")


def window_directions(accel: np.ndarray, q_ref: np.ndarray, rate_hz: float,
                      readings: tuple[Reading, ...] = ()
                      ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(accelerometer, the documented reading's up, each of ``readings``' up), unit vectors
    (W×3 each), averaged over each :data:`WINDOW_S` window whose reference is known on 90 % of
    its samples (over the known ones): the low-passed directions the checks during motion
    compare."""
    n = max(1, int(round(WINDOW_S * rate_hz)))
    m = len(accel) // n
    q = q_ref[:m * n]
    known = np.all(np.isfinite(q), axis=1)
    qk = quat.normalize(q[known])

    def windowed(v: np.ndarray) -> np.ndarray:
        full = np.zeros((m * n, 3))
        full[known] = v
        return full.reshape(m, n, 3).sum(axis=1)

    count = known.reshape(m, n).sum(axis=1)
    a = windowed(accel[:m * n][known])
    ups = [windowed(quat.rotate_inverse(qk, _UP))] + [windowed(r.up(qk)) for r in readings]
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.linalg.norm(a, axis=1) / count
        steady = np.linalg.norm(ups[0], axis=1) / count
    keep = (count >= 0.9 * n) & (np.abs(g - mpu6050.G0) <= STEADY_G * mpu6050.G0) \
        & (steady >= np.cos(np.radians(STEADY_TURN_DEG)))
    for u in ups:
        keep &= np.linalg.norm(u, axis=1) > 0
    unit = [v[keep] / np.linalg.norm(v[keep], axis=1, keepdims=True) for v in (a, *ups)]
    return unit[0], unit[1], unit[2:]


def pitch_flip(a_unit: np.ndarray, up: np.ndarray) -> tuple[float, float]:
    """(RMS, degrees, of the accelerometer's direction minus the documented reading's vertical
    along x; the same for the FRD body → NED reading, whose vertical's x has the other sign),
    over matched unit vectors (N×3): the x-flip statistic (:data:`FLIP_MIN_DEG`,
    :data:`FLIP_RATIO`)."""
    doc = np.sqrt(np.mean((a_unit[:, 0] - up[:, 0]) ** 2))
    frd = np.sqrt(np.mean((a_unit[:, 0] + up[:, 0]) ** 2))
    return float(np.degrees(doc)), float(np.degrees(frd))


def check_pitch_flip(a_unit: np.ndarray, up: np.ndarray, span: str, name: str) -> str | None:
    """The warning (or None) when the accelerometer follows the FRD body → NED reading's
    vertical along x and not the documented one's (:func:`pitch_flip`). A warning, not a
    refusal: a few degrees are at stake, which a mounting offset could also make."""
    doc, frd = pitch_flip(a_unit, up)
    if doc <= FLIP_MIN_DEG or frd * FLIP_RATIO >= doc:
        return None
    return (f"{name}: its vertical is {doc:.1f}° off the accelerometer's along the sensor's x "
            f"axis (RMS over {span}) but {frd:.1f}° read as FRD body → NED (a flight "
            "controller's attitude, as PX4's vehicle_attitude q), which flips the sign of x "
            f"and scores twice the pitch: {_FRD_FIX} (docs/conventions.md §2, §3.2); if it is "
            "sensor → ENU, the sensor is pitched against the reference's body by that much")


def check_reference_motion(accel: np.ndarray, q_ref: np.ndarray, rate_hz: float, name: str,
                           rest_checked: bool) -> str | None:
    """The checks on the low-passed directions (:func:`window_directions`) over the whole
    recording: without rests (``rest_checked`` False) the rest check's rule on their median
    angles (refused when a common convention fits, else warned), then the x-flip
    (:func:`check_pitch_flip`). The returned warning when one fires, or, when there are too
    few windows and no rest, that the convention could not be checked; None otherwise."""
    a_unit, up, ups = window_directions(accel, q_ref, rate_hz,
                                        () if rest_checked else READINGS)
    if len(a_unit) < MIN_WINDOWS:
        if rest_checked:
            return None
        return (f"{name}: the reference's convention could not be checked (no rest in the "
                f"recording, and under {MIN_WINDOWS * WINDOW_S:g} s with a reference "
                "attitude): make sure it is sensor → ENU, scalar first (docs/conventions.md "
                "§2, §3.2)")
    span = f"{len(a_unit) * WINDOW_S:g} s in {WINDOW_S:g} s windows"
    if not rest_checked:
        documented = _median_angle_deg(up, a_unit)
        others = sorted(((_median_angle_deg(u, a_unit), r) for u, r in zip(ups, READINGS,
                                                                             strict=True)),
                        key=lambda x: x[0])
        w = _refuse_or_warn(documented, others,
                            f"{name}: its vertical disagrees with the accelerometer's "
                            f"low-passed direction by {documented:.0f}° (median over {span}; "
                            "no rest in the recording)")
        if w:
            return w
    return check_pitch_flip(a_unit, up, span, name)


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
    return _refuse_or_warn(documented, others,
                           f"{name}: its vertical disagrees with the accelerometer's gravity "
                           f"by {documented:.0f}° at rest (median over {rest_s:.1f} s of rest)",
                           limit_deg, doubt)


RATE_DISAGREE = 0.5
"""A reference whose rates (from its consecutive attitudes) differ from the gyro's, less its
median offset (the bias), by more than this share of their own motion (RMS of both) is warned:
of this recording they differ by its noise and scale error (3 % on simulated flights, drones and
a hand-held recording), of another by more than their motion (110–480 %; session 9 T9-16)."""
RATE_MIN_MOTION_DPS = 5.0
"""… judged only when the reference turns by at least this RMS, deg/s, over at least
:data:`RATE_MIN_S` of samples (a still one says nothing of whose it is)."""
RATE_MIN_S = 10.0


def check_reference_rates(gyro: np.ndarray, t: np.ndarray, q_ref: np.ndarray,
                          name: str) -> str | None:
    """The warning (or None) for a reference whose rotation does not follow the gyro's: the
    body rates its attitude implies (from consecutive quaternions, sensor frame) against the
    gyro's, both known at neighbouring samples, the gyro less its median offset from them (its
    bias): RMS of the difference over RMS of the reference's rates beyond
    :data:`RATE_DISAGREE`. Both rest level at the start when a reference of another flight is
    scored, which the vertical checks then pass (session 9 T9-16)."""
    known = np.all(np.isfinite(q_ref), axis=1)
    pair = known[:-1] & known[1:]
    dt = np.diff(t)
    pair &= dt > 0
    if float(dt[pair].sum()) < RATE_MIN_S:
        return None
    q = quat.normalize(np.where(known[:, None], q_ref, [1.0, 0.0, 0.0, 0.0]))
    w = quat.to_rotvec(quat.multiply(quat.conjugate(q[:-1]), q[1:]))[pair] / dt[pair, None]
    g = 0.5 * (gyro[:-1] + gyro[1:])[pair]
    diff = g - w
    diff -= np.median(diff, axis=0)
    motion = float(np.sqrt(np.mean(np.sum((w - np.median(w, axis=0)) ** 2, axis=1))))
    if np.degrees(motion) < RATE_MIN_MOTION_DPS:
        return None
    ratio = float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1)))) / motion
    if not ratio > RATE_DISAGREE:
        return None
    return (f"{name}: its rotation does not follow the gyro's: the rates its attitude implies "
            f"differ from the gyro's by {100 * ratio:.0f} % of their motion (RMS over "
            f"{float(dt[pair].sum()):.1f} s, the gyro's offset removed; a reference of this "
            "recording differs by a few per cent): is it this recording's, with the sensor "
            "mounted as recorded? Its inclination RMSE measures that disagreement")


def check_reference(accel: np.ndarray, q_ref: np.ndarray, rest: np.ndarray, rate_hz: float,
                    name: str, gyro: np.ndarray | None = None,
                    t: np.ndarray | None = None) -> str | None:
    """Every check of a reference (N×4 on the data's samples, NaN where unknown) against the
    recording: at the rests (:func:`check_reference_vertical`), then on the low-passed
    directions over the whole recording (:func:`check_reference_motion`: the rest check's
    rule when there is no rest, and the x-flip), then, given the ``gyro`` and the samples'
    ``t``, its rates against the gyro's (:func:`check_reference_rates`). Raises ImucalError
    when a common other convention fits clearly; the warning (or None) otherwise, at most
    one."""
    w = check_reference_vertical(accel, q_ref, rest, float(rest.sum()) / rate_hz, name)
    if w:
        return w
    rest_checked = vertical_disagreement(accel, q_ref, rest) is not None
    w = check_reference_motion(accel, q_ref, rate_hz, name, rest_checked)
    if w or gyro is None or t is None:
        return w
    return check_reference_rates(gyro, t, q_ref, name)
