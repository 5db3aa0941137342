"""True motion for the simulator: attitude, body rate and linear acceleration as exact functions of
time, so that truth can be evaluated at any instant (internal 1 kHz sensor clock or output samples).

Frames: world = local east-north-up (z up); body = the sensor's axes. ``omega`` is the body rate
relative to the world frame, in the body frame (rad/s); ``accel`` is the linear acceleration in
the world frame (m/s², gravity excluded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imucal.algo import quaternion as quat


@dataclass
class Motion:
    q: np.ndarray
    omega: np.ndarray
    accel: np.ndarray
    vib_accel: np.ndarray | None = None
    """Body-frame vibration added to the specific force (m/s²), not part of the attitude truth."""
    vib_gyro: np.ndarray | None = None
    """Body-frame vibration added to the rate (rad/s)."""


@dataclass
class PoseSpan:
    start: float
    stop: float
    label: str
    up: np.ndarray
    """World up in the sensor frame while the pose is held (unit vector)."""


def min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk profile s(τ) on τ∈[0,1] and its first two derivatives (per unit τ)."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - 3 * tau + 2 * tau**2)
    return s, ds, dds


def q_up(up_sensor: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """An attitude whose world up seen in the sensor frame is ``up_sensor``, turned by ``yaw``."""
    u = np.asarray(up_sensor, float) / np.linalg.norm(up_sensor)
    z = np.array([0.0, 0.0, 1.0])
    # rotation taking sensor vector u onto world z
    axis = np.cross(u, z)
    s = np.linalg.norm(axis)
    c = float(np.dot(u, z))
    if s < 1e-12:
        q = np.array([1.0, 0, 0, 0]) if c > 0 else np.array([0.0, 1.0, 0, 0])
    else:
        q = quat.from_rotvec(axis / s * np.arctan2(s, c))
    return quat.multiply(quat.from_rotvec(np.array([0, 0, yaw])), q)


@dataclass
class Still:
    """The sensor at rest in one attitude."""

    q0: np.ndarray
    duration: float
    poses: list[PoseSpan] = field(default_factory=list)

    def evaluate(self, t: np.ndarray) -> Motion:
        n = len(t)
        return Motion(np.tile(self.q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)))


@dataclass
class PoseSequence:
    """Still poses joined by hand-like moves: a minimum-jerk rotation about a fixed body axis,
    with the sensor lifted and set down a little to the side."""

    starts: np.ndarray  # segment start times, s
    kinds: np.ndarray  # 0 hold, 1 move
    q_start: np.ndarray  # attitude at each segment start
    rotvec: np.ndarray  # body rotation vector of each move (rad); zero for holds
    lift: np.ndarray  # per move: (lift height m, side x m, side y m)
    duration: float
    poses: list[PoseSpan] = field(default_factory=list)

    def evaluate(self, t: np.ndarray) -> Motion:
        t = np.asarray(t, float)
        i = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.starts) - 1)
        ends = np.append(self.starts[1:], self.duration)
        length = (ends - self.starts)[i]
        tau = (t - self.starts[i]) / length
        move = self.kinds[i] == 1
        s, ds, dds = min_jerk(np.where(move, tau, 0.0))
        r = self.rotvec[i]
        # a hold's rotation vector is 0·0 = +0, whose exp is exactly [1, 0, 0, 0]: only the
        # moves' rows go through from_rotvec (row by row the same operations, the same bits)
        turn = np.empty((len(t), 4))
        turn[:] = (1.0, 0.0, 0.0, 0.0)
        turn[move] = quat.from_rotvec(s[move, None] * r[move])
        q = quat.multiply(self.q_start[i], turn)
        omega = (ds / length)[:, None] * r
        h, sx, sy = self.lift[i].T
        up = h * 2 * np.pi**2 / length**2 * np.cos(2 * np.pi * tau) * move
        side = dds / length**2 * move
        accel = np.stack([sx * side, sy * side, up], axis=-1)
        return Motion(q, omega, accel)


def pose_sequence(
    attitudes: list[np.ndarray],
    labels: list[str],
    hold: np.ndarray,
    move: np.ndarray,
    rng: np.random.Generator,
    lead_in: float = 0.0,
) -> PoseSequence:
    """Hold each attitude for ``hold[i]`` s, moving to the next in ``move[i]`` s. A still
    ``lead_in`` (s) in the first attitude comes before the first pose."""
    starts, kinds, qs, rv, lift, poses = [], [], [], [], [], []
    t = 0.0
    if lead_in > 0:
        starts.append(t)
        kinds.append(0)
        qs.append(attitudes[0])
        rv.append(np.zeros(3))
        lift.append(np.zeros(3))
        t += lead_in
    for k, qa in enumerate(attitudes):
        starts.append(t)
        kinds.append(0)
        qs.append(qa)
        rv.append(np.zeros(3))
        lift.append(np.zeros(3))
        poses.append(PoseSpan(t, t + hold[k], labels[k], quat.rotate_inverse(qa, np.array([0, 0, 1.0]))))
        t += hold[k]
        if k + 1 < len(attitudes):
            d = quat.multiply(quat.conjugate(qa), attitudes[k + 1])
            starts.append(t)
            kinds.append(1)
            qs.append(qa)
            rv.append(quat.to_rotvec(d))
            ang = rng.uniform(0, 2 * np.pi)
            side = rng.uniform(0.0, 0.1)
            lift.append(np.array([rng.uniform(0.03, 0.15), side * np.cos(ang),
                                  side * np.sin(ang)]))
            t += move[k]
    return PoseSequence(np.array(starts), np.array(kinds), np.array(qs), np.array(rv),
                        np.array(lift), t, poses)


@dataclass
class Sines:
    """Σ aᵢ·sin(2π fᵢ t + φᵢ), faded in by a minimum-jerk ramp of ``ramp`` s starting at ``t0``."""

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray
    t0: float = 0.0
    ramp: float = 1.0

    def value_and_rate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arg = 2 * np.pi * self.freq[None, :] * t[:, None] + self.phase[None, :]
        g = np.sin(arg) @ self.amp
        dg = np.cos(arg) @ (self.amp * 2 * np.pi * self.freq)
        w, dw, _ = min_jerk((t - self.t0) / self.ramp)
        return w * g, dw / self.ramp * g + w * dg


@dataclass(frozen=True)
class Hover:
    """A smooth on/off envelope: ``on_s`` of manoeuvring, then ``off_s`` of hovering, repeating
    after ``t0``; ramps of ``ramp_s`` (minimum jerk). value_and_rate(t) → (e, ė)."""

    t0: float
    on_s: float = 8.0
    off_s: float = 4.0
    ramp_s: float = 1.0

    def value_and_rate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        period = self.on_s + self.off_s
        ph = np.mod(t - self.t0, period)
        up, dup, _ = min_jerk(ph / self.ramp_s)
        down, ddown, _ = min_jerk((ph - (self.on_s - self.ramp_s)) / self.ramp_s)
        e = up - down
        de = (dup - ddown) / self.ramp_s
        before = t < self.t0
        e[before] = 0.0
        de[before] = 0.0
        return e, de


@dataclass
class Flight:
    """Smooth roll/pitch/yaw manoeuvres with linear accelerations and motor vibration, with
    hover pauses (steady attitude, motors still running) between manoeuvres."""

    roll: Sines
    pitch: Sines
    yaw: Sines
    yaw0: float
    accel_axes: list[Sines]
    vib_freq: np.ndarray  # Hz, per harmonic
    vib_accel_amp: np.ndarray  # harmonic × axis, m/s²
    vib_gyro_amp: np.ndarray  # harmonic × axis, rad/s
    vib_phase: np.ndarray  # harmonic × axis
    t_takeoff: float
    duration: float
    poses: list[PoseSpan] = field(default_factory=list)
    hover: Hover | None = None

    def evaluate(self, t: np.ndarray) -> Motion:
        t = np.asarray(t, float)
        e, de = self.hover.value_and_rate(t) if self.hover is not None else (1.0, 0.0)
        r0, dr0 = self.roll.value_and_rate(t)
        p0, dp0 = self.pitch.value_and_rate(t)
        r, dr = e * r0, de * r0 + e * dr0
        p, dp = e * p0, de * p0 + e * dp0
        y, dy = self.yaw.value_and_rate(t)
        q = quat.from_euler(r, p, self.yaw0 + y)
        omega = quat.euler_rates_to_body(r, p, dr, dp, dy)
        accel = np.asarray(e)[..., None] * np.stack([ax.value_and_rate(t)[0] for ax in self.accel_axes],
                                        axis=-1) if self.hover is not None else np.stack(
            [ax.value_and_rate(t)[0] for ax in self.accel_axes], axis=-1)
        on, _, _ = min_jerk((t - self.t_takeoff) / 2.0)
        arg = 2 * np.pi * self.vib_freq[None, :, None] * t[:, None, None] + self.vib_phase[None]
        s = np.sin(arg)
        vib_a = on[:, None] * np.einsum("nha,ha->na", s, self.vib_accel_amp)
        vib_g = on[:, None] * np.einsum("nha,ha->na", s, self.vib_gyro_amp)
        return Motion(q, omega, accel, vib_a, vib_g)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly evenly spread unit vectors."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    rho = np.sqrt(1 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def min_jerk_integral(tau: np.ndarray) -> np.ndarray:
    """∫₀^τ s(u) du of the minimum-jerk profile (0 before 0, τ − 1/2 after 1)."""
    tau = np.asarray(tau, float)
    c = np.clip(tau, 0.0, 1.0)
    return np.where(tau > 1.0, tau - 0.5, c**4 * (2.5 - 3.0 * c + c * c))


@dataclass(frozen=True)
class RateProfile:
    """A smoothed trapezoid of a rate: ramps up over ``ramp_s`` (minimum jerk) from ``t0``,
    holds ``hold_s`` at ``rate``, ramps down. angle_rate_acc(t) → (angle, rate, its rate)."""

    t0: float
    ramp_s: float
    hold_s: float
    rate: float

    def angle_rate_acc(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self.ramp_s
        u1 = (t - self.t0) / r
        u2 = (t - self.t0 - r - self.hold_s) / r
        s1, d1, _ = min_jerk(u1)
        s2, d2, _ = min_jerk(u2)
        inside1 = (u1 > 0) & (u1 < 1)
        inside2 = (u2 > 0) & (u2 < 1)
        angle = self.rate * r * (min_jerk_integral(u1) - min_jerk_integral(u2))
        rate = self.rate * (s1 - s2)
        acc = self.rate / r * (np.where(inside1, d1, 0.0) - np.where(inside2, d2, 0.0))
        return angle, rate, acc


@dataclass
class Multirotor:
    """A multirotor's flight (scenario ``drone``) or its pre-flight stand (``preflight``):
    still with the motors off until ``t_arm``, idling on the ground (vibration at
    ``idle_level`` of full, at ``idle_fraction`` of the motor frequency) until ``t_takeoff``,
    then flying: hovers that keep turning slowly in yaw (pirouettes), long coordinated turns
    (banked so that the specific force stays along the body z axis: roll = −atan(v·ψ̇/g), with
    the centripetal acceleration v·ψ̇ in the world frame), and small position-hold wobbles.

    Rotor vibration: four motors at slightly different frequencies around ``motor_hz`` (beats),
    each with a second harmonic; ``vib_accel_amp`` per motor × axis (m/s², body frame) and
    ``vib_gyro_amp`` (rad/s). The chip's DLPF and decimation alias it as on real hardware."""

    yaw0: float
    turns: list[RateProfile]
    """Coordinated turns (heading rate profiles, rad/s) and their speeds ``turn_speed``."""
    turn_speed: list[float]
    pirouettes: list[RateProfile]
    wobble_roll: Sines
    wobble_pitch: Sines
    wobble_accel: list[Sines]
    motor_hz: np.ndarray
    """Per motor, Hz (full throttle)."""
    vib_accel_amp: np.ndarray
    """motor × harmonic × axis, m/s²."""
    vib_gyro_amp: np.ndarray
    """motor × harmonic × axis, rad/s."""
    vib_phase: np.ndarray
    """motor × harmonic × axis."""
    t_arm: float
    t_takeoff: float
    duration: float
    idle_level: float = 0.3
    idle_fraction: float = 0.4
    gravity: float = 9.81
    poses: list[PoseSpan] = field(default_factory=list)

    def _heading(self, t: np.ndarray):
        psi = np.full(len(t), self.yaw0)
        dpsi = np.zeros(len(t))
        ddpsi = np.zeros(len(t))
        a_c = np.zeros(len(t))
        da_c = np.zeros(len(t))
        for prof, v in zip(self.turns, self.turn_speed, strict=True):
            a, r, dr = prof.angle_rate_acc(t)
            psi += a
            dpsi += r
            ddpsi += dr
            a_c += v * r
            da_c += v * dr
        for prof in self.pirouettes:
            a, r, dr = prof.angle_rate_acc(t)
            psi += a
            dpsi += r
            ddpsi += dr
        return psi, dpsi, a_c, da_c

    def evaluate(self, t: np.ndarray) -> Motion:
        t = np.asarray(t, float)
        psi, dpsi, a_c, da_c = self._heading(t)
        g = self.gravity
        bank = -np.arctan(a_c / g)
        dbank = -(da_c / g) / (1.0 + (a_c / g) ** 2)
        wr, dwr = self.wobble_roll.value_and_rate(t)
        wp, dwp = self.wobble_pitch.value_and_rate(t)
        r, dr = bank + wr, dbank + dwr
        p, dp = wp, dwp
        q = quat.from_euler(r, p, psi)
        omega = quat.euler_rates_to_body(r, p, dr, dp, dpsi)
        centripetal = np.stack([-np.sin(psi) * a_c, np.cos(psi) * a_c, np.zeros(len(t))], -1)
        wobble = np.stack([ax.value_and_rate(t)[0] for ax in self.wobble_accel], axis=-1)
        accel = centripetal + wobble
        # vibration: envelope and motor frequency from off → idle → flight
        arm, _, _ = min_jerk(t - self.t_arm)
        fly, _, _ = min_jerk((t - self.t_takeoff) / 2.0)
        level = arm * (self.idle_level + (1.0 - self.idle_level) * fly)
        # phase = 2π∫f dt with f = f_m·(idle + (1 − idle)·fly(t)), exact
        idle = self.idle_fraction
        cycles = (idle * t[:, None] + (1 - idle) * 2.0 * min_jerk_integral(
            (t - self.t_takeoff) / 2.0)[:, None]) * self.motor_hz[None, :]
        harm = np.arange(1, self.vib_accel_amp.shape[1] + 1)
        arg = 2 * np.pi * cycles[:, :, None, None] * harm[None, None, :, None] \
            + self.vib_phase[None]
        s = np.sin(arg)  # n × motor × harmonic × axis
        vib_a = level[:, None] * np.einsum("nmha,mha->na", s, self.vib_accel_amp)
        vib_g = level[:, None] * np.einsum("nmha,mha->na", s, self.vib_gyro_amp)
        return Motion(q, omega, accel, vib_a, vib_g)
@dataclass
class HandTremor:
    """A hand holding the sensor after ``t0``: small rotations (physiological tremor at 8–12 Hz
    and slow sway below 1 Hz, each a sum of sines of a body rotation vector) and a little
    linear motion of the hand, on top of a base trajectory. Before ``t0`` (the sensor on a
    table) the base motion is unchanged."""

    base: PoseSequence
    t0: float
    rot_amp: np.ndarray
    """K×3 rotation-vector amplitudes, rad."""
    rot_freq: np.ndarray
    """K×3, Hz."""
    rot_phase: np.ndarray
    pos_amp: np.ndarray
    """M×3 hand displacement amplitudes, m (world frame)."""
    pos_freq: np.ndarray
    pos_phase: np.ndarray

    @property
    def duration(self) -> float:
        return self.base.duration

    @property
    def poses(self) -> list[PoseSpan]:
        return self.base.poses

    def evaluate(self, t: np.ndarray) -> Motion:
        t = np.asarray(t, float)
        m = self.base.evaluate(t)
        on = (t >= self.t0)[:, None]
        w = 2 * np.pi * self.rot_freq
        arg = w[None] * t[:, None, None] + self.rot_phase[None]
        rot = np.sum(self.rot_amp[None] * np.sin(arg), axis=1) * on
        rate = np.sum(self.rot_amp[None] * w[None] * np.cos(arg), axis=1) * on
        q = quat.multiply(m.q, quat.from_rotvec(rot))
        wp = 2 * np.pi * self.pos_freq
        argp = wp[None] * t[:, None, None] + self.pos_phase[None]
        acc = -np.sum(self.pos_amp[None] * wp[None] ** 2 * np.sin(argp), axis=1) * on
        # small angles: the body rate of q·exp(rot) is the base rate plus d(rot)/dt
        return Motion(q, m.omega + rate, m.accel + acc)


def hand_tremor(base: PoseSequence, t0: float, rng: np.random.Generator,
                tremor_dps: float = 0.7, sway_dps: float = 0.7,
                hand_mm: float = 0.1) -> HandTremor:
    """Tremor and sway with RMS body rates of about ``tremor_dps`` and ``sway_dps`` (deg/s;
    together ≈ 1 deg/s) and hand motion of about ``hand_mm`` (mm)."""
    f_tremor = rng.uniform(8.0, 12.0, (3, 3))
    f_sway = rng.uniform(0.2, 1.0, (3, 3))
    freq = np.concatenate([f_tremor, f_sway])
    rates = np.concatenate([np.full((3, 3), tremor_dps), np.full((3, 3), sway_dps)])
    # a sine of amplitude A at f has RMS rate 2πfA/√2; three per axis share the RMS
    amp = np.radians(rates) * math.sqrt(2.0 / 3.0) / (2 * np.pi * freq)
    pos_f = rng.uniform(1.0, 3.0, (2, 3))
    pos_a = np.full((2, 3), hand_mm * 1e-3 / math.sqrt(2.0))
    return HandTremor(base, t0, amp, freq, rng.uniform(0, 2 * np.pi, (6, 3)), pos_a, pos_f,
                      rng.uniform(0, 2 * np.pi, (2, 3)))
