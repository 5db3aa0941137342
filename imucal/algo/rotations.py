"""ArduPilot's sensor-rotation enumeration (``enum Rotation``: AHRS_ORIENTATION, the drivers'
and compass orientations) as rotation matrices.

ArduPilot rotates a vector ``v`` by rotation ``r`` as ``R @ v`` with ``R`` the direction-cosine
matrix of the rotation's Euler angles (roll about x, then pitch about y, then yaw about z:
``R = Rz(yaw) · Ry(pitch) · Rx(roll)``, the 321 order ArduPilot uses for its ``from_euler``),
which its own tests check for every entry. The angles are those the names say; entry 38 is
roll 90°, pitch 68.8°, yaw 293.3°. The custom rotations (100 and up, set by further
parameters) are not covered (docs/temperature-calibration.md, "Frames").
"""

from __future__ import annotations

import numpy as np

ARDUPILOT_ROTATIONS: dict[int, tuple[str, float, float, float]] = {
    code: (name, roll, pitch, yaw) for code, (name, roll, pitch, yaw) in enumerate([
        ("NONE", 0, 0, 0), ("YAW_45", 0, 0, 45), ("YAW_90", 0, 0, 90),
        ("YAW_135", 0, 0, 135), ("YAW_180", 0, 0, 180), ("YAW_225", 0, 0, 225),
        ("YAW_270", 0, 0, 270), ("YAW_315", 0, 0, 315), ("ROLL_180", 180, 0, 0),
        ("ROLL_180_YAW_45", 180, 0, 45), ("ROLL_180_YAW_90", 180, 0, 90),
        ("ROLL_180_YAW_135", 180, 0, 135), ("PITCH_180", 0, 180, 0),
        ("ROLL_180_YAW_225", 180, 0, 225), ("ROLL_180_YAW_270", 180, 0, 270),
        ("ROLL_180_YAW_315", 180, 0, 315), ("ROLL_90", 90, 0, 0),
        ("ROLL_90_YAW_45", 90, 0, 45), ("ROLL_90_YAW_90", 90, 0, 90),
        ("ROLL_90_YAW_135", 90, 0, 135), ("ROLL_270", 270, 0, 0),
        ("ROLL_270_YAW_45", 270, 0, 45), ("ROLL_270_YAW_90", 270, 0, 90),
        ("ROLL_270_YAW_135", 270, 0, 135), ("PITCH_90", 0, 90, 0), ("PITCH_270", 0, 270, 0),
        ("PITCH_180_YAW_90", 0, 180, 90), ("PITCH_180_YAW_270", 0, 180, 270),
        ("ROLL_90_PITCH_90", 90, 90, 0), ("ROLL_180_PITCH_90", 180, 90, 0),
        ("ROLL_270_PITCH_90", 270, 90, 0), ("ROLL_90_PITCH_180", 90, 180, 0),
        ("ROLL_270_PITCH_180", 270, 180, 0), ("ROLL_90_PITCH_270", 90, 270, 0),
        ("ROLL_180_PITCH_270", 180, 270, 0), ("ROLL_270_PITCH_270", 270, 270, 0),
        ("ROLL_90_PITCH_180_YAW_90", 90, 180, 90), ("ROLL_90_YAW_270", 90, 0, 270),
        ("ROLL_90_PITCH_68_YAW_293", 90, 68.8, 293.3), ("PITCH_315", 0, 315, 0),
        ("ROLL_90_PITCH_315", 90, 315, 0), ("PITCH_7", 0, 7, 0), ("ROLL_45", 45, 0, 0),
        ("ROLL_315", 315, 0, 0)])
}
"""code → (name without ROTATION_, roll, pitch, yaw in degrees)."""

ARDUPILOT_CUSTOM_ROTATIONS = {100: "CUSTOM_OLD", 101: "CUSTOM_1", 102: "CUSTOM_2"}
"""Codes whose angles are further parameters (CUSTOM_ROTx_*): not covered here."""


def euler_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Rz(yaw) · Ry(pitch) · Rx(roll), degrees: the matrix that rotates a vector as ArduPilot's
    rotation of those Euler angles does."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    m = np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                  [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                  [-sp, sr * cp, cr * cp]])
    m[np.abs(m) < 1e-15] = 0.0  # exact zeros for the right angles (no −0 / 6e-17 noise)
    return m


def ardupilot_rotation(code: int) -> np.ndarray | None:
    """The 3×3 matrix of ArduPilot rotation ``code`` (v_rotated = M @ v), or None when the code
    is not one of the fixed rotations (custom or unknown)."""
    entry = ARDUPILOT_ROTATIONS.get(int(code))
    return None if entry is None else euler_matrix(*entry[1:])


def ardupilot_rotation_name(code: int) -> str:
    """ROTATION_… name of a code, custom ones included; ``rotation N`` for an unknown code."""
    if int(code) in ARDUPILOT_ROTATIONS:
        return "ROTATION_" + ARDUPILOT_ROTATIONS[int(code)][0]
    if int(code) in ARDUPILOT_CUSTOM_ROTATIONS:
        return "ROTATION_" + ARDUPILOT_CUSTOM_ROTATIONS[int(code)]
    return f"rotation {int(code)}"
