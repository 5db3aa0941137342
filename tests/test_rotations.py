"""ArduPilot's rotation enumeration (imucal.algo.rotations) against the rotations ArduPilot's
own code spells out: the right-angle cases as component swaps (its Vector3 rotate), entry 38
as the matrix ArduPilot writes out, and the group property its header states (every
composition of two listed rotations is listed)."""

import numpy as np
import pytest

from imucal.algo.rotations import (
    ARDUPILOT_ROTATIONS,
    ardupilot_rotation,
    ardupilot_rotation_name,
)

V = np.array([1.0, 2.0, 3.0])


@pytest.mark.parametrize(("code", "expected"), [
    (0, (1, 2, 3)),
    (2, (-2, 1, 3)),       # YAW_90: x = −y, y = x
    (4, (-1, -2, 3)),      # YAW_180
    (6, (2, -1, 3)),       # YAW_270
    (8, (1, -2, -3)),      # ROLL_180
    (12, (-1, 2, -3)),     # PITCH_180
    (16, (1, -3, 2)),      # ROLL_90: y = −z, z = y
    (20, (1, 3, -2)),      # ROLL_270
    (24, (3, 2, -1)),      # PITCH_90: x = z, z = −x
    (25, (-3, 2, 1)),      # PITCH_270
    (10, (2, 1, -3)),      # ROLL_180_YAW_90
    (37, (-3, -1, 2)),     # ROLL_90_YAW_270: ROLL_90 then x = y, y = −x
])
def test_right_angle_rotations_are_component_swaps(code, expected):
    assert np.array_equal(ardupilot_rotation(code) @ V, np.array(expected, float))


def test_roll_90_pitch_68_yaw_293_is_arduPilots_matrix():
    m = np.array([[0.143039, 0.368776, -0.918446],
                  [-0.332133, -0.856289, -0.395546],
                  [-0.932324, 0.361625, 0.0]])
    assert np.abs(ardupilot_rotation(38) - m).max() < 1e-6


def test_every_entry_is_a_rotation_and_right_angles_form_a_group():
    mats = {c: ardupilot_rotation(c) for c in ARDUPILOT_ROTATIONS}
    for m in mats.values():
        assert np.allclose(m @ m.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(m), 1)
    # the entries of right angles only: all 24 rotations of the cube, each listed, and closed
    right = [m for c, m in mats.items()
             if all(a % 90 == 0 for a in ARDUPILOT_ROTATIONS[c][1:])]
    distinct = []
    for m in right:
        if not any(np.allclose(m, d) for d in distinct):
            distinct.append(m)
    assert len(distinct) == 24
    for a in distinct:
        for b in distinct:
            assert any(np.allclose(a @ b, m, atol=1e-12) for m in distinct)
    assert np.allclose(mats[26], mats[14]) and np.allclose(mats[27], mats[10])


def test_unknown_and_custom_codes():
    assert ardupilot_rotation(100) is None and ardupilot_rotation(44) is None
    assert ardupilot_rotation_name(8) == "ROTATION_ROLL_180"
    assert ardupilot_rotation_name(101) == "ROTATION_CUSTOM_1"


def test_quaternion_cross_and_rotate_equal_np_cross_to_the_bit():
    """imucal.algo.quaternion.cross (what rotate uses) against np.cross, and rotate against
    its np.cross form, byte for byte: broadcast either way, stacked, single vectors, signed
    zeros."""
    from imucal.algo import quaternion as quat

    def rotate_np(q, v):
        q, v = np.asarray(q, float), np.asarray(v, float)
        t = 2.0 * np.cross(q[..., 1:], v)
        return v + q[..., :1] * t + np.cross(q[..., 1:], t)

    rng = np.random.default_rng(0)
    for shq, shv in [((4,), (500, 3)), ((500, 4), (3,)), ((500, 4), (500, 3)), ((4,), (3,)),
                     ((7, 50, 4), (50, 3)), ((1, 4), (20, 3))]:
        q, v = rng.normal(size=shq), rng.normal(size=shv)
        q.flat[::7], v.flat[::5] = 0.0, -0.0
        for got, want in ((quat.cross(q[..., 1:], v), np.cross(q[..., 1:], v)),
                          (quat.rotate(q, v), rotate_np(q, v))):
            assert got.shape == want.shape and got.tobytes() == want.tobytes()
