"""What an attitude method carries across a gap in the samples (a dropout longer than
:func:`imucal.algo.timebase.step_cap`), where the rotation is not measured.

A gyro's bias does not change across a dropout: the next stretch starts from the bias
estimated before it, its σ grown by the bias's random walk over the gap's duration
(:func:`carried_sigma`). The attitude does: roll and pitch are re-aligned from the
accelerometer after the gap — unless the stretch after it starts in a coordinated turn
(:func:`turning`), where the accelerometer reads "level" and the smoother carries on across
the gap instead — and the heading (which 6 axes cannot measure) is held — the
stretch after the gap starts at the last heading before it (:func:`hold_heading`), off by the
turn about the vertical made during the gap, which nothing measured (README, fuse)."""

from __future__ import annotations

import math

import numpy as np

from imucal.algo import quaternion as quat


def bias_random_walk_rad_s(sigma_motion_dps: float, forgetting_s: float) -> float:
    """The bias's random walk, rad/s/√s, that lets it drift by ``sigma_motion_dps`` in
    ``forgetting_s`` (the quaternion filter's process noise without a temperature,
    QuaternionFilterSettings.bias_forgetting_s)."""
    return math.radians(sigma_motion_dps) / math.sqrt(forgetting_s)


def carried_sigma(sigma_rad_s: np.ndarray, gap_s: float, random_walk_rad_s: float
                  ) -> np.ndarray:
    """The 1σ (3, rad/s) of a bias known to ``sigma_rad_s`` before a gap of ``gap_s``, after
    it: grown by the random walk ``random_walk_rad_s`` (rad/s/√s) over the gap."""
    s = np.asarray(sigma_rad_s, float)
    return np.sqrt(s * s + random_walk_rad_s ** 2 * max(float(gap_s), 0.0))


def yaw_rad(q: np.ndarray) -> float:
    """The heading (ZYX yaw, rad) of one attitude ``q`` (4)."""
    w, x, y, z = (float(c) for c in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def hold_heading(q: np.ndarray, heading_rad: float) -> np.ndarray:
    """``q`` (N×4) turned about the world vertical so that its first row's heading is
    ``heading_rad``: roll and pitch (the inclination) unchanged, the heading's course after
    the first row the same, in place."""
    d = 0.5 * (heading_rad - yaw_rad(q[0]))
    turn = np.array([math.cos(d), 0.0, 0.0, math.sin(d)])
    for a in range(0, len(q), quat.BLOCK):  # a block's temporaries (issue 19 item 5)
        q[a:a + quat.BLOCK] = quat.multiply(turn, q[a:a + quat.BLOCK])
    return q


def turning(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, seconds: float,
            gravity_mps2: float, disturbance_mps2: float, turn_rate_rad_s: float) -> bool:
    """Whether the first ``seconds`` of a stretch (``gyro`` with its bias removed) are a
    coordinated turn: in :data:`TURN_WINDOW_S` windows, for half of them or more in a row,
    (1) the quaternion filter's turn detector's condition
    (QuaternionFilterSettings.disturbance_mps2, turn_rate_dps) — the specific force's mean
    norm more than ``disturbance_mps2`` above ``gravity_mps2`` (the norm seen at rest) and the
    mean rate about the accelerometer's mean direction (the vertical the accelerometer shows)
    above ``turn_rate_rad_s`` — and (2) held steady, as a banked turn is: its rate varies
    within the window by less (rms about the window's mean) than its rate about that
    direction, that direction is within :data:`TURN_STEADY_DEG` of the previous window's
    (the body holds its bank in the sensor's frame) and the rate about it turns the same way
    as in the previous window (a turn does not reverse).

    In such a turn the accelerometer reads "level" (g/cos φ along the body's z axis), and a
    tilt re-aligned from it is off by the bank angle (session 6, T6-20); a stretch that
    rotates with the norm at g (a pitch or roll manoeuvre) or accelerates without turning is
    not one: its accelerometer, averaged in the gyro's frame
    (:func:`imucal.algo.attitude.tilt.start_in_motion`), shows the vertical. Nor is a
    hand-held fast rotation, which passes (1) window after window while its rate and axis
    swing (session 7, T7-1; the smoother stepped over such gaps, BROAD trial 06 with a 0.3 s
    hole at 86.7 s 0.606° → 5.37°): there the rate's spread in a window was 200–300 deg/s
    against 4–135 about the vertical and the direction moved up to 96° from one window to the
    next; at 120.7 s a hand turned it back and forth about the vertical at ±170–197 deg/s. The
    simulated drones' turns: a spread under 24 deg/s, the direction moving under 14°, one
    sense. Over 60 holes in each of BROAD's 10 trials (1) held in 0–54 of them, (1) and (2) in
    none; the drones' (seeds 0–5, ``--gaps 10``) all 20 still pass."""
    n = max(1, int(np.searchsorted(t, t[0] + seconds)))
    w = max(1, int(np.searchsorted(t, t[0] + TURN_WINDOW_S)))
    steady = math.cos(math.radians(TURN_STEADY_DEG))
    run = longest = 0
    up_before, sense_before = None, 0.0
    for a in range(0, n, w):  # window by window: a turn lasts, a swing does not
        acc = np.asarray(accel[a:min(a + w, n)], float)
        rate = np.asarray(gyro[a:min(a + w, n)], float)
        norm = float(np.linalg.norm(acc, axis=1).mean())
        m = acc.mean(axis=0)
        up = m / max(float(np.linalg.norm(m)), 1e-12)
        mean_rate = rate.mean(axis=0)
        about_up = float(mean_rate @ up)
        spread = rate_spread(rate)
        held = up_before is None or (float(up @ up_before) >= steady
                                     and about_up * sense_before > 0.0)
        up_before, sense_before = up, about_up
        run = run + 1 if norm - gravity_mps2 > disturbance_mps2 and \
            abs(about_up) > turn_rate_rad_s and spread < abs(about_up) and held else 0
        longest = max(longest, run)
    return longest * TURN_WINDOW_S >= 0.5 * seconds


TURN_STEADY_DEG = 15.0
"""How far, degrees, the accelerometer's mean direction may move from one of
:func:`turning`'s windows to the next in a coordinated turn: the simulated drones' turns
(rotor vibration, position-hold wobbles) move it under 14°; a hand-held rotation's swings
it by tens of degrees (BROAD trial 06 after its hole at 86.7 s: 38–96°, once 4°)."""

TURN_WINDOW_S = 0.5
"""The windows :func:`turning` checks one by one: the quaternion filter's turn detector's
average (QuaternionFilterSettings.disturbance_tau_s). A turn holds in consecutive windows over
half the stretch it looks at or more; a hand-held fast rotation's norm and axis swing from
one to the next (BROAD trial 06 after its 0.32 s gap: 1 s at most, against 2.5 s for the
simulated drone seed 3's turn at 19 s; the mean over 3 s passed both, and the smoother stepped
over BROAD's gap: 0.61° → 4.67°)."""


SWING_RATE_DPS = 50.0
"""The gyro's rms spread about its mean, deg/s, in the 0.5 s (:data:`TURN_WINDOW_S`) before a
gap and in those after it (:func:`swinging`), beyond which fuse's quaternion filter and
offline VQF re-align after the gap even where the accelerometer does not show the tilt: a
hand swinging the sensor (BROAD trial 15, fast translation: 70–220 deg/s at 12 places), whose
rotation across a 0.3 s gap no filter integrates (quaternion 0.42° → 2.05° mean, 6.1° at
worst, stepping over it); the simulated drones' flight: under 24 deg/s at every gap (seeds
0–5, --gaps 10)."""


def swinging(gyro: np.ndarray, t: np.ndarray, k: int, limit_rad_s: float) -> bool:
    """Whether the gyro's rms spread about its mean exceeds ``limit_rad_s`` both in the
    :data:`TURN_WINDOW_S` before row ``k`` (the first after a gap) and in that after it."""
    a = int(np.searchsorted(t, t[k - 1] - TURN_WINDOW_S))
    z = int(np.searchsorted(t, t[k] + TURN_WINDOW_S))
    return all(len(w) > 1 and rate_spread(w) > limit_rad_s
               for w in (np.asarray(gyro[a:k], float), np.asarray(gyro[k:z], float)))


def rate_spread(rate: np.ndarray) -> float:
    """The rms spread of ``rate`` (N×3) about its mean, in its unit."""
    return math.sqrt(float(np.square(rate - rate.mean(axis=0)).sum(axis=1).mean()))
