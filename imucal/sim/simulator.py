"""The MPU-6050 simulator: a source of sessions with known truth.

The sensor is modelled in the chip's order: an internal 1 kHz sample clock (with its own frequency
error) at which the ADC samples the sensed value (motion, rotor vibration, errors and noise) and
saturates at the full-scale range (``--accel-range``, ``--gyro-range``); then the digital DLPF
(2nd-order low-pass at the configured bandwidth) at that rate, decimation by SMPLRT_DIV + 1 and
int16 quantisation of the output registers (which clip at ±32767 too). So a vibration beyond the
range clips *before* the low-pass, and the filtered output carries the clipped waveform's
rectified mean (a DC offset) while staying inside the range itself
(docs/conventions.md, "Saturation"). Errors, noise, bias
random walk, temperature dependence, the Earth's rotation and local gravity come from
:mod:`imucal.sim.sensor_model` and :mod:`imucal.algo.gravity`; motion from
:mod:`imucal.sim.trajectory`. Generation runs in fixed blocks, so a session of any length (or a
live stream for ``imucal capture --source sim``) is made in bounded memory.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields, replace
from datetime import datetime
from pathlib import Path

import numpy as np
from scipy import signal

from imucal import mpu6050
from imucal.algo import gravity as grav
from imucal.algo import quaternion as quat
from imucal.errors import ImucalError
from imucal.session.model import Pose, SensorConfig
from imucal.sim import trajectory as tj
from imucal.sim.scenarios import SCENARIOS
from imucal.sim.sensor_model import (
    DATASHEET_TOLERANCES,
    DEFAULT_NOISE,
    GaussMarkov,
    NoiseSettings,
    SensorErrors,
    random_walk_steps,
    white_sigma,
)

INTERNAL_RATE_HZ = 1000.0
BLOCK = 8192
"""Internal samples generated per block (fixed, so results do not depend on how they are read)."""

_DEFAULTS = {
    # rate Hz, duration s, accel range g, gyro range dps
    "static": (100.0, 600.0, 2, 250),
    "six-position": (100.0, None, 2, 250),
    "multi-position": (100.0, None, 2, 250),
    "flight": (200.0, 120.0, 8, 500),  # manoeuvres of 8 s with 4 s hovers between them
    "drone": (200.0, 180.0, 16, 500),  # rotor vibration, coordinated turns, turning hovers
    "preflight": (200.0, 120.0, 16, 500),  # standing on the ground, motors idling
    "warm-up": (100.0, 2700.0, 2, 250),  # 45 minutes still while the sensor warms 12 → 48 °C
    "hand-held": (100.0, None, 2, 250),  # a still start on a table, then poses held by hand
}

POSE_SCENARIOS = ("six-position", "multi-position", "hand-held")
"""Scenarios whose length is the poses they hold (``poses`` × ``samples_per_pose``), not a
duration: ``duration_s`` is refused for them."""
POSE_COUNT_SCENARIOS = ("multi-position", "hand-held")
"""Scenarios that take ``poses`` (six-position always holds its six)."""
MULTIROTOR_SCENARIOS = ("drone", "preflight")
"""Scenarios that take ``vibration_g`` and ``motor_hz``."""
MIN_GAP_SAMPLES = 200
"""A recording shorter than this gets no injected gaps (they start at sample 100 at the
earliest, and end 10 samples before the last at the latest): ``gaps`` is refused for it."""

_DEFAULT_WARMUP_C = {"static": 0.0, "drone": 6.0, "preflight": 6.0}
"""Self-heating after power-up, °C, where it is not 1.5 (motors and ESCs warm a drone's IMU)."""


MAX_DURATION_S = 7 * 86400.0
MAX_SAMPLES = 200_000_000
"""At most 200 M samples (≈ 11 GB on disk): larger is a typo, not a simulation."""
MAX_POSES = 1000
MAX_DEVICE_CLOCK_ERROR_PPM = 20000.0
"""The largest board clock error simulated (``device_clock_error_ppm``), ppm: 2 %."""
MAX_GAPS = 100_000


MAX_SCALE_TEMPCO_PPM_PER_C = 2000.0
"""The largest scale-factor temperature coefficient simulated, ppm/°C: 10× the datasheet's
±0.02 %/°C of the accelerometer (the gyro's ±2 % over −40 … 85 °C is less)."""
MAX_ACCEL_NONLINEAR_MG = 1000.0
"""The largest non-linear accelerometer bias half-width simulated, mg (datasheet: ±35 mg x/y,
±60 mg z over 0 … 70 °C)."""
MAX_GYRO_NONLINEAR_DPS = 200.0
"""The same for the gyro, deg/s (datasheet: ±20 deg/s over −40 … 85 °C)."""


@dataclass(frozen=True)
class WarmupSettings:
    """The warm-up scenario: a still sensor whose temperature rises from ``start_c`` to
    ``end_c`` along a normalised exponential (self-heating or a heated board), with a cubic
    bias(T) on all six axes (docs/temperature-calibration.md)."""

    start_c: float = 12.0
    end_c: float = 48.0
    tau_s: float | None = None
    """Time constant of the rise, s (default: a third of the duration)."""
    accel_nonlinear_mg: float = 5.0
    """Half-width of the quadratic and of the cubic part of the accelerometer bias over
    ±25 °C from temp_ref_c, mg (the linear part is the unit's drawn tempco)."""
    gyro_nonlinear_dps: float = 1.0
    """The same for the gyro, deg/s."""
    scale_tempco_ppm_per_c: float = 0.0
    """Half-width of a temperature coefficient of the scale factors (0: scale fixed)."""
    run: int = 0
    """Noise realisation: another run of the same unit (same seed) gets fresh noise and bias
    random walk but the same errors and temperature dependence (a held-out warm-up)."""

    def __post_init__(self) -> None:
        lo, hi = mpu6050.OPERATING_TEMPERATURE_C
        for name, value in (("start", self.start_c), ("end", self.end_c)):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ImucalError(f"warm-up {name} temperature {value:g} °C: the MPU-6050 "
                                  f"operates within {lo:g} … {hi:g} °C (--temp-from, --temp-to)")
        for what, value, top, unit in (
                ("--scale-tempco", self.scale_tempco_ppm_per_c, MAX_SCALE_TEMPCO_PPM_PER_C,
                 "ppm/°C"),
                ("the accelerometer's non-linear bias", self.accel_nonlinear_mg,
                 MAX_ACCEL_NONLINEAR_MG, "mg"),
                ("the gyro's non-linear bias", self.gyro_nonlinear_dps, MAX_GYRO_NONLINEAR_DPS,
                 "deg/s")):
            if not (math.isfinite(value) and 0.0 <= value <= top):  # also refuses NaN
                raise ImucalError(f"{what} {value:g} {unit}: give a half-width within 0 … "
                                  f"{top:g} {unit} (10× the MPU-6050 datasheet's spread)")


DEFAULT_WARMUP = WarmupSettings()


@dataclass(frozen=True)
class SimSettings:
    """What to simulate. ``None`` means the scenario's default. Validated on construction."""

    scenario: str = "static"
    seed: int = 0
    rate_hz: float | None = None
    duration_s: float | None = None
    """static, flight, drone, preflight, warm-up: length of the session, s (refused for the
    pose scenarios, :data:`POSE_SCENARIOS`)."""
    poses: int | None = None
    """multi-position (default 26), hand-held (default 10): number of poses."""
    samples_per_pose: int | None = None
    """six-position, multi-position (default 4000, as in the thesis), hand-held (default: held
    2–4 s): samples per held pose."""
    accel_range_g: int | None = None
    gyro_range_dps: int | None = None
    dlpf_cfg: int = 3
    latitude_deg: float = 50.45
    height_m: float = 180.0
    gravity_mps2: float | None = None
    """Local gravity; default: normal gravity at the latitude and height."""
    errors: bool = True
    """Draw unit errors within datasheet tolerances (False: an ideal sensor)."""
    noise: NoiseSettings = field(default_factory=lambda: DEFAULT_NOISE)
    temp_c: float = 25.0
    warmup_c: float | None = None
    """Self-heating after power-up, °C (default: 0 for static, 1.5 otherwise)."""
    warmup_tau_s: float = 300.0
    temp_ref_c: float = 25.0
    """Temperature at which the drawn biases hold."""
    jitter_us: float = 30.0
    """Spread of the device timestamp's latency, µs."""
    device_clock_error_ppm: float | None = None
    """How fast the board's clock (its ``micros()``, the device timestamps) runs against true
    time (the host's log times), ppm; default drawn within ±1000 (±0.1 %; an ideal sensor:
    0). An Arduino's ceramic resonator is off by up to ±5000."""
    gaps: int = 0
    """Number of dropouts (each losing 1–50 consecutive samples) to put in the stream."""
    start_time: str = "2026-01-01T00:00:00+00:00"
    """ISO 8601 time of the first sample."""
    vibration_g: float | None = None
    """drone, preflight: rotor vibration amplitude at full throttle, g (before the DLPF; the
    sum over motors and harmonics on the strongest axis); default drawn within 0.5–3 g."""
    motor_hz: float | None = None
    """drone, preflight: rotor vibration frequency at full throttle, Hz (default drawn within
    80–250 Hz); idling on the ground, 40 % of it."""
    warmup: WarmupSettings = DEFAULT_WARMUP
    """warm-up: the temperature profile and bias(T) (other scenarios ignore it)."""
    still_start_s: float | None = None
    """hand-held: the still start on a table before the first pose, s (default 36)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ImucalError(f"the simulation's {f.name} is {value:g}: give a finite "
                                  "number")
        if self.scenario not in SCENARIOS:
            raise ImucalError(
                f"unknown scenario {self.scenario!r}; choose one of {', '.join(SCENARIOS)}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ImucalError(f"the seed must be a non-negative integer (0, 1, 2 …), not "
                              f"{self.seed!r}")
        if self.accel_range_g is not None and self.accel_range_g not in mpu6050.ACCEL_RANGES:
            raise ImucalError(f"accelerometer range must be one of {mpu6050.ACCEL_RANGES} g")
        if self.gyro_range_dps is not None and self.gyro_range_dps not in mpu6050.GYRO_RANGES:
            raise ImucalError(f"gyro range must be one of {mpu6050.GYRO_RANGES} deg/s")
        if self.dlpf_cfg not in mpu6050.DLPF_TABLE:
            raise ImucalError("DLPF setting must be 0..6")
        if self.rate_hz is not None:  # the chip's range (capture's too), and the simulator's
            mpu6050.check_sample_rate(self.rate_hz, self.dlpf_cfg, INTERNAL_RATE_HZ,
                                      f"the simulator's ceiling: it computes {INTERNAL_RATE_HZ:g} "
                                      "samples/s at any DLPF_CFG")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ImucalError("the simulated duration must be positive (seconds)")
        self._check_applies()
        if (self.poses is not None and self.poses < 1) or (
                self.samples_per_pose is not None and self.samples_per_pose < 1):
            raise ImucalError("poses and samples per pose must be at least 1")
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ImucalError("latitude must be between -90 and 90 degrees")
        if self.gravity_mps2 is not None and not self.gravity_mps2 > 0:
            raise ImucalError("gravity must be positive (m/s²)")
        if self.gaps < 0 or self.jitter_us < 0:
            raise ImucalError("gaps and timestamp jitter cannot be negative")
        if self.device_clock_error_ppm is not None and \
                not abs(self.device_clock_error_ppm) <= MAX_DEVICE_CLOCK_ERROR_PPM:
            raise ImucalError(f"--device-clock-ppm must be within ±{MAX_DEVICE_CLOCK_ERROR_PPM:g}"
                              " ppm (a board's crystal or ceramic resonator is off by at most "
                              "±5000)")
        if self.vibration_g is not None and not 0.0 <= self.vibration_g <= 16.0:
            raise ImucalError("--vibration-g must be within 0..16 g")
        if self.motor_hz is not None and not 10.0 <= self.motor_hz <= 480.0:
            raise ImucalError("--motor-hz must be within 10..480 Hz (the internal clock is 1 kHz)")
        w = self.warmup
        if self.scenario == "warm-up" and (w.end_c == w.start_c or w.run < 0 or (
                w.tau_s is not None and not w.tau_s > 0)):
            raise ImucalError("warm-up: the start and end temperatures must differ, the time "
                              "constant be positive and the run number not negative")
        self._check_size()

    def _check_applies(self) -> None:
        """An option the scenario does not take is refused, not ignored (session 5, T8)."""
        sc = self.scenario
        if self.duration_s is not None and sc in POSE_SCENARIOS:
            what = "--samples-per-pose" if sc == "six-position" else "--poses and --samples-per-pose"
            raise ImucalError(f"--duration does not apply to {sc}: its length is the poses it "
                              f"holds; set {what} instead")
        if self.poses is not None and sc not in POSE_COUNT_SCENARIOS:
            raise ImucalError(f"--poses does not apply to {sc} (only to "
                              f"{' and '.join(POSE_COUNT_SCENARIOS)}); leave it out")
        if self.samples_per_pose is not None and sc not in POSE_SCENARIOS:
            raise ImucalError(f"--samples-per-pose does not apply to {sc} (only to "
                              f"{', '.join(POSE_SCENARIOS)}); use --duration")
        for name, value in (("--vibration-g", self.vibration_g), ("--motor-hz", self.motor_hz)):
            if value is not None and sc not in MULTIROTOR_SCENARIOS:
                raise ImucalError(f"{name} does not apply to {sc} (only to drone and "
                                  "preflight); leave it out")
        if sc != "warm-up" and self.warmup != DEFAULT_WARMUP:
            # by value: a warm-up option given its default changes nothing and passes
            options = {"start_c": "--temp-from", "end_c": "--temp-to", "run": "--run",
                       "scale_tempco_ppm_per_c": "--scale-tempco"}
            given = [options.get(f.name, f"the warm-up's {f.name}") for f in fields(WarmupSettings)
                     if getattr(self.warmup, f.name) != getattr(DEFAULT_WARMUP, f.name)]
            one = len(given) == 1
            raise ImucalError(f"{' and '.join(given)} {'does' if one else 'do'} not apply to "
                              f"{sc} (only to warm-up); leave {'it' if one else 'them'} out")

    def _check_size(self) -> None:
        """Bounds that keep a typo from filling the disk (issue 18): say what the bound is."""
        if self.duration_s is not None and self.duration_s > MAX_DURATION_S:
            raise ImucalError(f"the simulated duration {self.duration_s:g} s is longer than "
                              f"{MAX_DURATION_S:g} s (7 days); simulate less")
        rate = self.rate_hz if self.rate_hz is not None else 1000.0
        for what, value, limit in (("poses", self.poses, MAX_POSES),
                                   ("samples per pose", self.samples_per_pose,
                                    MAX_SAMPLES // 50),
                                   ("gaps", self.gaps, MAX_GAPS)):
            if value is not None and value > limit:
                raise ImucalError(f"{value:,} {what} is more than {limit:,}; simulate fewer")
        if self.duration_s is not None and self.duration_s * rate > MAX_SAMPLES:
            raise ImucalError(f"{self.duration_s:g} s at {rate:g} Hz is more than "
                              f"{MAX_SAMPLES:,} samples; simulate less (or a lower --rate)")


DEFAULT_SIM = SimSettings()


@dataclass
class SimBlock:
    raw: np.ndarray
    counter: np.ndarray
    device_time_us: np.ndarray
    log_time_ns: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    t: np.ndarray
    """True sample instants, s since the start."""


@dataclass
class SensedBlock:
    """:meth:`Simulation.sensed`: one block at the internal rate, before the ADC."""

    t: np.ndarray
    """Sample instants, s since the start."""
    q: np.ndarray
    omega: np.ndarray
    temp: np.ndarray
    """Die temperature, °C."""
    accel: np.ndarray
    """Sensed specific force, m/s² (N×3), not yet saturated."""
    gyro: np.ndarray
    """Sensed rate, rad/s (N×3), not yet saturated."""


class Simulation:
    """A configured simulated recording; iterate :meth:`blocks` to generate it."""

    def __init__(self, settings: SimSettings):
        s = settings
        rate, duration, arange, grange = _DEFAULTS[s.scenario]
        s = replace(
            s,
            rate_hz=s.rate_hz or rate,
            accel_range_g=s.accel_range_g or arange,
            gyro_range_dps=s.gyro_range_dps or grange,
            warmup_c=_DEFAULT_WARMUP_C.get(s.scenario, 1.5) if s.warmup_c is None
            else s.warmup_c,
        )  # validated again (SimSettings.__post_init__) with the scenario's defaults filled in
        assert s.rate_hz is not None and s.warmup_c is not None  # resolved above
        assert s.accel_range_g is not None and s.gyro_range_dps is not None
        self.settings = s
        self.rng = np.random.default_rng(s.seed)
        self.div = mpu6050.divider_for_rate(s.rate_hz, s.dlpf_cfg)
        self.step = max(1, round(INTERNAL_RATE_HZ / s.rate_hz))  # internal samples per output
        self.nominal_rate = INTERNAL_RATE_HZ / self.step
        self.gravity = s.gravity_mps2 if s.gravity_mps2 else grav.normal_gravity(s.latitude_deg, s.height_m)
        self.earth_rate = grav.earth_rate_enu(s.latitude_deg)
        self.errors = SensorErrors.draw(self.rng, DATASHEET_TOLERANCES) if s.errors \
            else SensorErrors.ideal()
        self.clock_error = self.rng.uniform(-0.01, 0.01) if s.errors else 0.0
        self.host_clock_error = self.rng.uniform(-1e-3, 1e-3) if s.errors else 0.0
        """The board clock's (the device timestamps') rate error against true time (the
        host's log times), drawn or ``device_clock_error_ppm`` (drawn anyway: the same seed
        draws the same rest)."""
        if s.device_clock_error_ppm is not None:
            self.host_clock_error = s.device_clock_error_ppm * 1e-6
        self.trajectory = self._trajectory()
        self.internal_rate = INTERNAL_RATE_HZ * (1 + self.clock_error)
        self.true_rate = self.internal_rate / self.step
        self.n_out = int(math.floor(self.trajectory.duration * self.true_rate))
        if self.n_out < 2:  # every command refuses fewer (docs/conventions.md §3.7; T9-8)
            raise ImucalError(
                f"--duration {self.trajectory.duration:g} s holds {self.n_out} sample(s) at "
                f"{self.nominal_rate:g} Hz: a recording needs at least 2 (every command "
                f"refuses fewer); give --duration {2.0 / self.nominal_rate * 1.02:.3g} or more")
        self.keep = self._gap_mask()
        self.adc_clipped = np.zeros(6, np.int64)
        """Internal samples the ADC saturated at the full-scale range before the DLPF, per axis
        (ax … gz), counted as :meth:`blocks` generates them."""
        self.temp_poly = self._temperature_dependence() if s.scenario == "warm-up" else None
        if s.scenario == "warm-up" and s.warmup.run:
            self.rng = np.random.default_rng([s.seed, s.warmup.run])
        acc_bw, _, gyr_bw, _, _ = mpu6050.DLPF_TABLE[s.dlpf_cfg]
        nyq = 0.5 * INTERNAL_RATE_HZ
        self.sos_a = signal.butter(2, min(acc_bw, 0.9 * nyq) / nyq, output="sos")
        self.sos_g = signal.butter(2, min(gyr_bw, 0.9 * nyq) / nyq, output="sos")
        self.config = SensorConfig(
            accel_range_g=s.accel_range_g,
            gyro_range_dps=s.gyro_range_dps,
            dlpf_cfg=s.dlpf_cfg,
            smplrt_div=self.div,
            rate_hz=self.nominal_rate,
            source="sim",
            firmware_version=f"simulator {s.scenario}",
            host="simulator",
            start_time=s.start_time,
            note=f"simulated {s.scenario} session, seed {s.seed}",
        )

    # ---------------------------------------------------------------- scenario motion
    def _trajectory(self):
        s, rng = self.settings, self.rng
        _, default_duration, _, _ = _DEFAULTS[s.scenario]
        spp = s.samples_per_pose or 4000
        hold_s = spp / s.rate_hz + 0.4  # margins trimmed from the annotation below
        if s.scenario in ("static", "warm-up"):
            up = np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.01, 3)
            q0 = tj.q_up(up, rng.uniform(-np.pi, np.pi))
            dur = s.duration_s or default_duration
            return tj.Still(q0, dur, [tj.PoseSpan(0.0, dur, "still",
                                                  quat.rotate_inverse(q0, [0, 0, 1.0]))])
        if s.scenario in ("six-position", "multi-position"):
            if s.scenario == "six-position":
                ups = [(0, 0, 1), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)]
                labels = ["z up", "z down", "x up", "x down", "y up", "y down"]
                tilt = np.radians(1.5)
                ups = [np.array(u, float) + rng.normal(0, tilt / 2, 3) for u in ups]
            else:
                n = s.poses or 26
                if n < 1:
                    raise ImucalError("--poses must be at least 1")
                pts = tj.fibonacci_sphere(n) @ _random_rotation(rng).T
                ups = list(pts[rng.permutation(n)])
                labels = [f"pose {i + 1}" for i in range(n)]
            qs = [tj.q_up(u, rng.uniform(-np.pi, np.pi)) for u in ups]
            holds = hold_s + rng.uniform(0, 1.0, len(qs))
            holds[0] += 20.0  # an initial still period, as imu_tk and the detector expect
            moves = rng.uniform(2.0, 4.0, len(qs))
            return tj.pose_sequence(qs, labels, holds, moves, rng)
        if s.scenario in ("drone", "preflight"):
            return self._multirotor(s.duration_s or default_duration)
        if s.scenario == "hand-held":
            return self._hand_held()
        # flight
        dur = s.duration_s or default_duration
        t_takeoff = min(5.0, 0.2 * dur)

        def sines(total_amp: float, fmin: float, fmax: float, k: int = 3) -> tj.Sines:
            w = rng.uniform(0.3, 1.0, k)
            return tj.Sines(total_amp * w / w.sum(), rng.uniform(fmin, fmax, k),
                            rng.uniform(0, 2 * np.pi, k), t_takeoff, 3.0)

        harm = np.array([1.0, 2.0])
        f_motor = rng.uniform(90.0, 160.0)
        return tj.Flight(
            roll=sines(np.radians(60), 0.05, 0.4),
            pitch=sines(np.radians(60), 0.05, 0.4),
            yaw=sines(np.radians(90), 0.02, 0.1),
            yaw0=rng.uniform(-np.pi, np.pi),
            accel_axes=[sines(2.0, 0.1, 0.6), sines(2.0, 0.1, 0.6), sines(1.0, 0.1, 0.6)],
            vib_freq=f_motor * harm,
            vib_accel_amp=rng.uniform(0.5, 3.0, (2, 3)) / harm[:, None],
            vib_gyro_amp=np.radians(rng.uniform(0.1, 0.5, (2, 3))) / harm[:, None],
            vib_phase=rng.uniform(0, 2 * np.pi, (2, 3)),
            t_takeoff=t_takeoff,
            duration=dur,
            hover=tj.Hover(t0=t_takeoff + 3.0),
        )

    def _multirotor(self, dur: float) -> tj.Multirotor:
        """The drone / preflight scenarios (a separate path: the other scenarios' draws are
        untouched, so their sessions stay the same for a seed)."""
        s, rng = self.settings, self.rng
        vib_g = rng.uniform(0.5, 3.0) if s.vibration_g is None else s.vibration_g
        f_m = rng.uniform(80.0, 250.0) if s.motor_hz is None else s.motor_hz
        t_arm = min(3.0, 0.1 * dur)
        flying = s.scenario == "drone"
        t_takeoff = min(10.0, 0.2 * dur) if flying else 2.0 * dur
        motors = f_m * (1.0 + rng.uniform(-0.02, 0.02, 4))
        # per motor × harmonic × axis; z (thrust axis) strongest; second harmonic weaker
        shape = rng.uniform(0.3, 1.0, (4, 2, 3)) * np.array([0.6, 0.6, 1.0]) \
            * np.array([1.0, 0.5])[None, :, None]
        acc_amp = vib_g * mpu6050.G0 * shape / shape[:, :, 2].sum()
        gyr_amp = np.radians(1.5) * vib_g * rng.uniform(0.3, 1.0, (4, 2, 3)) / 4.0
        phase = rng.uniform(0, 2 * np.pi, (4, 2, 3))
        turns: list[tj.RateProfile] = []
        speeds: list[float] = []
        pirouettes: list[tj.RateProfile] = []
        t = t_takeoff + 8.0  # a hover after take-off
        while flying and t < dur - 10.0:
            if rng.uniform() < 0.6:  # a long coordinated turn at 8–15 m/s, bank 15–35°
                v = rng.uniform(8.0, 15.0)
                bank = np.radians(rng.uniform(15.0, 35.0))
                rate = rng.choice([-1.0, 1.0]) * self.gravity * np.tan(bank) / v
                hold = rng.uniform(10.0, 30.0)
                turns.append(tj.RateProfile(t, 3.0, hold, rate))
                speeds.append(v)
                t += hold + 6.0
            else:  # a hover turning slowly in yaw: 3–20 deg/s
                hold = rng.uniform(6.0, 15.0)
                pirouettes.append(tj.RateProfile(t, 2.0, hold, rng.choice([-1.0, 1.0])
                                                 * np.radians(rng.uniform(3.0, 20.0))))
                t += hold + 4.0
            t += rng.uniform(2.0, 6.0)  # hover between

        def wobble(total: float) -> tj.Sines:
            w = rng.uniform(0.3, 1.0, 3)
            amp = total * w / w.sum() if flying else np.zeros(3)
            return tj.Sines(amp, rng.uniform(0.1, 0.8, 3), rng.uniform(0, 2 * np.pi, 3),
                            t_takeoff, 3.0)

        return tj.Multirotor(
            yaw0=rng.uniform(-np.pi, np.pi), turns=turns, turn_speed=speeds,
            pirouettes=pirouettes, wobble_roll=wobble(np.radians(8.0)),
            wobble_pitch=wobble(np.radians(8.0)),
            wobble_accel=[wobble(1.0), wobble(1.0), wobble(0.5)], motor_hz=motors,
            vib_accel_amp=acc_amp, vib_gyro_amp=gyr_amp, vib_phase=phase, t_arm=t_arm,
            t_takeoff=t_takeoff, duration=dur, gravity=self.gravity,
            poses=[] if flying else [tj.PoseSpan(0.0, dur, "still", np.array([0.0, 0.0, 1.0]))])
    def _temperature_dependence(self) -> dict:
        """warm-up: quadratic and cubic bias terms (in powers of T − temp_ref_c) and scale
        tempcos, drawn from their own stream so the unit's other errors stay as for any other
        scenario with this seed."""
        w, e = self.settings.warmup, self.errors
        rng = np.random.default_rng([self.settings.seed, 15])
        a_nl = w.accel_nonlinear_mg * 1e-3 * mpu6050.G0
        g_nl = math.radians(w.gyro_nonlinear_dps)
        accel = np.stack([e.accel_bias, e.accel_tempco, rng.uniform(-1, 1, 3) * a_nl / 25.0 ** 2,
                          rng.uniform(-1, 1, 3) * a_nl / 25.0 ** 3], axis=1)
        gyro = np.stack([e.gyro_bias, e.gyro_tempco, rng.uniform(-1, 1, 3) * g_nl / 25.0 ** 2,
                         rng.uniform(-1, 1, 3) * g_nl / 25.0 ** 3], axis=1)
        ks = w.scale_tempco_ppm_per_c * 1e-6
        return {"accel": accel, "gyro": gyro, "accel_scale_tempco": rng.uniform(-1, 1, 3) * ks,
                "gyro_scale_tempco": rng.uniform(-1, 1, 3) * ks}
    def _hand_held(self):
        """A user's first calibration: the sensor still on a table (``still_start_s``, default
        36 s), then ``poses`` (default 10) held by hand for 2–4 s each (or samples_per_pose),
        with tremor and sway (≈ 1 deg/s) and quick moves: the six faces roughly (hand-placed,
        a few degrees off), then tilts of 20–35° about x or y — never two axes tilted at once,
        so the non-orthogonality between x and y is not determined."""
        s, rng = self.settings, self.rng
        n = s.poses or 10
        if n < 1:
            raise ImucalError("--poses must be at least 1")
        faces = [(0, 0, 1), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)]
        ups = []
        for k in range(n):
            if k < 6:
                u = np.array(faces[k], float) + rng.normal(0, np.radians(5.0), 3)
            else:
                ang = rng.uniform(np.radians(20), np.radians(35)) * rng.choice([-1, 1])
                base = np.array([0, 0, 1.0 if k % 2 == 0 else -1.0])
                axis = np.array([1.0, 0, 0]) if (k // 2) % 2 == 0 else np.array([0, 1.0, 0])
                u = quat.rotate(quat.from_rotvec(axis * ang), base)
            ups.append(u / np.linalg.norm(u))
        labels = [f"pose {i + 1}" for i in range(n)]
        qs = [tj.q_up(u, rng.uniform(-np.pi, np.pi)) for u in ups]
        if s.samples_per_pose:
            holds = np.full(n, s.samples_per_pose / s.rate_hz + 0.4)
        else:
            holds = rng.uniform(2.0, 4.0, n)
        moves = rng.uniform(1.5, 3.0, n)
        lead = 36.0 if s.still_start_s is None else s.still_start_s
        seq = tj.pose_sequence(qs, labels, holds, moves, rng, lead_in=lead)
        # the table start and the first pose: the same attitude, but only the hand shakes
        return tj.hand_tremor(seq, lead, rng)

    def _gap_mask(self) -> np.ndarray | None:
        if self.settings.gaps <= 0:
            return None
        if self.n_out < MIN_GAP_SAMPLES:  # none could be placed: refused, not left out (T8)
            raise ImucalError(f"--gaps {self.settings.gaps}: the recording has {self.n_out} "
                              f"samples, and gaps need at least {MIN_GAP_SAMPLES}; simulate "
                              "longer or leave --gaps out")
        keep = np.ones(self.n_out, bool)
        for _ in range(self.settings.gaps):
            start = int(self.rng.integers(100, self.n_out - 60))
            keep[start : start + int(self.rng.integers(1, 51))] = False
        return keep  # gaps that overlap (a short recording, many gaps) merge into longer ones

    def adc_clipping_note(self) -> str | None:
        """After :meth:`blocks`: what the ADC clipped before the DLPF (None: nothing)."""
        if not self.adc_clipped.any():
            return None
        total = self.n_out * self.step
        cfg = self.config
        parts = [f"{name} {100.0 * c / total:.2g} %" for name, c in
                 zip(("ax", "ay", "az", "gx", "gy", "gz"), self.adc_clipped, strict=True) if c]
        return (f"the ADC clipped internal samples at the full-scale range (±{cfg.accel_range_g} g"
                f", ±{cfg.gyro_range_dps} deg/s) before the DLPF: {', '.join(parts)}; the filtered "
                "output keeps the clipped waveform's shifted mean, mostly inside the range "
                "(docs/conventions.md, Saturation)")

    def gaps_placed(self) -> int:
        """The dropouts in the stream: ``settings.gaps`` less those that merged with another
        (overlapping or touching ones are one gap)."""
        if self.keep is None:
            return 0
        lost = ~self.keep
        return int(np.count_nonzero(lost[1:] & ~lost[:-1]) + lost[0])

    # ---------------------------------------------------------------- annotations and truth
    def pose_annotations(self) -> list[Pose]:
        """Still spans as device-counter ranges (0.2 s trimmed at each end)."""
        out = []
        for i, p in enumerate(self.trajectory.poses):
            a = int(math.ceil((p.start + 0.2) * self.true_rate))
            b = int(math.floor((p.stop - 0.2) * self.true_rate))
            b = min(b, self.n_out - 1)
            if b > a:
                out.append(Pose(i, a, b, p.label, [float(v) for v in p.up]))
        return out

    def truth_params(self) -> dict:
        s = self.settings
        d = {
            "scenario": s.scenario,
            "seed": s.seed,
            "gravity": self.gravity,
            "latitude_deg": s.latitude_deg,
            "height_m": s.height_m,
            "earth_rate_enu": self.earth_rate.tolist(),
            "sample_clock_error": self.clock_error,
            "true_rate_hz": self.true_rate,
            "temp_ref_c": s.temp_ref_c,
            "noise": s.noise.as_truth(),
            "noise_effective": self.effective_noise(),
            "dlpf_cfg": s.dlpf_cfg,
            "frames": "omega on /imucal/truth is relative to the world (ENU) frame; the gyro "
                      "also senses the Earth's rotation earth_rate_enu",
        }
        d.update(self.errors.to_dict())
        if s.device_clock_error_ppm is not None:  # (only when set: the files drawn as before)
            d["device_clock_error"] = self.host_clock_error
        if self.temp_poly is not None:
            w = s.warmup
            d["temperature_model"] = {
                "model": "bias(T) = sum_k coefficients[axis][k] * (T - reference_c)**k; "
                         "scale(T) = scale * (1 + scale_tempco_per_c * (T - reference_c))",
                "reference_c": s.temp_ref_c,
                "accel": self.temp_poly["accel"].tolist(),
                "gyro": self.temp_poly["gyro"].tolist(),
                "accel_scale_tempco_per_c": self.temp_poly["accel_scale_tempco"].tolist(),
                "gyro_scale_tempco_per_c": self.temp_poly["gyro_scale_tempco"].tolist(),
                "profile": {"start_c": w.start_c, "end_c": w.end_c, "tau_s": self._tau_s(),
                            "run": w.run},
            }
        return d

    def effective_noise(self) -> dict:
        """White-noise densities as the output samples carry them (units/√Hz): the DLPF is not a
        perfect anti-alias filter, so decimation folds its skirt into the band,
        N_eff² = N²·(1000/f_internal)·Σₖ|H(k·f_out)|² (as on the real chip)."""
        s = self.settings
        out = {}
        for name, sos, density in (("accel", self.sos_a, s.noise.accel_noise_density),
                                   ("gyro", self.sos_g, s.noise.gyro_noise_density)):
            f_out = INTERNAL_RATE_HZ / self.step
            k = np.arange(-(self.step // 2) - 1, self.step // 2 + 2)
            f = np.abs(k) * f_out
            f = f[f < INTERNAL_RATE_HZ / 2]
            _, h = signal.sosfreqz(sos, worN=f, fs=INTERNAL_RATE_HZ)
            gain = float(np.sum(np.abs(h) ** 2))
            if self.step == 1:
                gain = 1.0
            out[f"{name}_noise_density"] = density * math.sqrt(
                gain * INTERNAL_RATE_HZ / self.internal_rate)
        return out

    # ---------------------------------------------------------------- generation
    @property
    def start_ns(self) -> int:
        """The session's start time (settings.start_time), ns since the Unix epoch."""
        return int(datetime.fromisoformat(self.settings.start_time).timestamp() * 1e9)

    def _tau_s(self) -> float:
        return self.settings.warmup.tau_s or self.trajectory.duration / 3.0

    def temperature(self, t: np.ndarray) -> np.ndarray:
        s = self.settings
        if s.scenario == "warm-up":
            w, tau = s.warmup, self._tau_s()
            rise = (1.0 - np.exp(-t / tau)) / (1.0 - math.exp(-self.trajectory.duration / tau))
            return w.start_c + (w.end_c - w.start_c) * rise
        warmup_c = s.warmup_c if s.warmup_c is not None else 0.0  # resolved in __init__
        return s.temp_c + warmup_c * (1.0 - np.exp(-t / s.warmup_tau_s))

    def sensed(self) -> Iterator[tuple[np.ndarray, SensedBlock]]:
        """The values at the ADC's input, block by block at the internal rate: motion, rotor
        vibration, the unit's errors and noise, before the ADC saturates them at the full-scale
        range (``(k, block)``: the internal sample indices and what they sense). :meth:`blocks`
        is this, saturated, filtered, decimated and quantised; it draws the temperature's and
        the time stamps' noise from the same stream in between, so this on its own has the same
        motion, errors and first block, then other noise: the exact values :meth:`blocks`
        saturates are its ``adc_input``'s."""
        s, e, rng = self.settings, self.errors, self.rng
        n_int = self.n_out * self.step
        dt_int = 1.0 / self.internal_rate
        sig_a = white_sigma(s.noise.accel_noise_density, INTERNAL_RATE_HZ)
        sig_g = white_sigma(s.noise.gyro_noise_density, INTERNAL_RATE_HZ)
        rw_a = np.zeros(3)
        rw_g = np.zeros(3)
        # drawn only when simulated: a session without one keeps its random stream
        gm_a = GaussMarkov(rng, s.noise.accel_gm_sigma, s.noise.accel_gm_tau_s, dt_int) \
            if s.noise.accel_gm_sigma > 0 else None
        gm_g = GaussMarkov(rng, s.noise.gyro_gm_sigma, s.noise.gyro_gm_tau_s, dt_int) \
            if s.noise.gyro_gm_sigma > 0 else None
        still = isinstance(self.trajectory, tj.Still)
        for k0 in range(0, n_int, BLOCK):
            k = np.arange(k0, min(k0 + BLOCK, n_int))
            t = k * dt_int
            m = self.trajectory.evaluate(t)
            temp = self.temperature(t)
            dtemp = (temp - s.temp_ref_c)[:, None]
            up = np.array([0.0, 0.0, self.gravity])
            # a still sensor (one attitude, no motion): every row is its first row's, rotated
            # once and repeated (the same element-wise operations on the same values: the same
            # bits as rotating every row)
            rows = slice(0, 1) if still else slice(None)
            f = quat.rotate_inverse(m.q[rows], m.accel[rows] + up)
            w = m.omega[rows] + quat.rotate_inverse(m.q[rows], self.earth_rate)
            if still:
                f, w = np.repeat(f, len(k), axis=0), np.repeat(w, len(k), axis=0)
            if m.vib_accel is not None:
                f = f + m.vib_accel
                w = w + m.vib_gyro
            steps_a = random_walk_steps(rng, s.noise.accel_random_walk, len(k), dt_int)
            steps_g = random_walk_steps(rng, s.noise.gyro_random_walk, len(k), dt_int)
            ba = np.cumsum(steps_a, axis=0, out=steps_a)
            ba += rw_a  # rw + cumsum: the same sums, in place
            bg = np.cumsum(steps_g, axis=0, out=steps_g)
            bg += rw_g
            rw_a, rw_g = ba[-1].copy(), bg[-1].copy()
            if self.temp_poly is None:
                # f·Tᵀ + bias + tempco·ΔT + walk, added left to right in place (the same sums)
                acc = f @ e.accel_T.T
                acc += e.accel_bias
                acc += e.accel_tempco * dtemp
                acc += ba
                gyr = w @ e.gyro_T.T
                gyr += e.gyro_bias
                gyr += e.gyro_tempco * dtemp
                gyr += bg
            else:
                acc, gyr = self._warmup_sensor(f, w, dtemp)
                acc += ba
                gyr += bg
            if gm_a is not None:
                acc += gm_a.steps(rng, len(k))
            if gm_g is not None:
                gyr += gm_g.steps(rng, len(k))
            noise = rng.standard_normal(acc.shape)
            noise *= sig_a
            acc += noise
            noise = rng.standard_normal(gyr.shape, out=noise)
            noise *= sig_g
            gyr += noise
            yield k, SensedBlock(t, m.q, m.omega, temp, acc, gyr)

    def blocks(self, adc_input: Callable[[SensedBlock], None] | None = None,
               ) -> Iterator[SimBlock]:
        """Generate the session block by block (each a few seconds of output); ``adc_input``
        is given each block of :meth:`sensed` (a copy) before the ADC saturates it."""
        s, rng = self.settings, self.rng
        scale_a = self.config.accel_scale
        scale_g = self.config.gyro_scale
        t0_epoch_ns = self.start_ns
        zi_a = zi_g = None
        for k, b in self.sensed():
            t, temp, acc, gyr = b.t, b.temp, b.accel, b.gyro
            if adc_input is not None:
                adc_input(replace(b, accel=acc.copy(), gyro=gyr.copy()))
            # the ADC's full-scale range, at the internal rate, before the digital DLPF (a value
            # inside it is left as it is: a simulation that never reaches it is unchanged)
            for col, x, scale in ((0, acc, scale_a), (3, gyr, scale_g)):
                lo, hi = -32768 * scale, 32767 * scale
                if x.min() < lo or x.max() > hi:  # (else nothing to count or clip)
                    self.adc_clipped[col:col + 3] += np.count_nonzero((x < lo) | (x > hi),
                                                                      axis=0)
                    np.clip(x, lo, hi, out=x)
            if zi_a is None:
                zi_a = signal.sosfilt_zi(self.sos_a)[:, :, None] * acc[0]
                zi_g = signal.sosfilt_zi(self.sos_g)[:, :, None] * gyr[0]
            acc, zi_a = signal.sosfilt(self.sos_a, acc, axis=0, zi=zi_a)
            gyr, zi_g = signal.sosfilt(self.sos_g, gyr, axis=0, zi=zi_g)
            pick = np.flatnonzero(k % self.step == 0)
            j = k[pick] // self.step  # output sample index = device counter
            if self.keep is not None:
                sel = self.keep[j]
                pick, j = pick[sel], j[sel]
            n = len(j)
            raw = np.empty((n, 7), np.int16)
            raw[:, 0:3] = _quantise(acc[pick], scale_a)
            raw[:, 4:7] = _quantise(gyr[pick], scale_g)
            traw = (temp[pick] - mpu6050.TEMP_OFFSET_C) * mpu6050.TEMP_SENSITIVITY
            raw[:, 3] = _quantise(traw + rng.normal(0, 1.0, n), 1.0)
            ts = t[pick]
            latency = np.abs(rng.normal(0, s.jitter_us, n)) if s.jitter_us > 0 else 0.0
            dev_us = ts * 1e6 * (1 + self.host_clock_error) + latency
            dev_us = np.floor(dev_us / 4.0) * 4.0  # Arduino micros() resolution
            log_ns = t0_epoch_ns + np.round((ts + 2e-3) * 1e9).astype(np.int64)
            yield SimBlock(
                raw=raw,
                counter=j.astype(np.uint32),
                device_time_us=dev_us.astype(np.uint64),
                log_time_ns=log_ns.astype(np.uint64),
                q=b.q[pick],
                omega=b.omega[pick],
                t=ts,
            )

    def _warmup_sensor(self, f: np.ndarray, w: np.ndarray, dtemp: np.ndarray):
        """warm-up: the sensed values with the cubic bias(T) and the scale tempco."""
        e, tp = self.errors, self.temp_poly
        assert tp is not None  # drawn for the warm-up scenario
        powers = dtemp ** np.arange(4)  # N×4: 1, dT, dT², dT³
        acc = (f @ e.accel_T.T) * (1.0 + tp["accel_scale_tempco"] * dtemp) + powers @ tp["accel"].T
        gyr = (w @ e.gyro_T.T) * (1.0 + tp["gyro_scale_tempco"] * dtemp) + powers @ tp["gyro"].T
        return acc, gyr

    def write(self, path: str | Path, compression: str | None = None, progress=None,
              ros_imu: bool = False, layout: str | None = None) -> int:
        """Simulate into a session file; returns the number of samples written.
        ``progress(n)`` is called with the samples done so far; ``compression`` and ``layout``
        as :class:`~imucal.session.writer.SessionWriter`'s (None: its defaults)."""
        from imucal.session.writer import SessionWriter

        n = 0
        t0_epoch_ns = self.start_ns
        with SessionWriter(path, self.config, truth_params=self.truth_params(), with_truth=True,
                           ros_imu=ros_imu, compression=compression, layout=layout) as w:
            for p in self.pose_annotations():
                w.write_pose(p, t0_epoch_ns + int(p.start_counter / self.true_rate * 1e9))
            for b in self.blocks():
                w.write_samples(b.raw, b.counter, b.device_time_us, b.log_time_ns)
                w.write_truth(b.counter, b.q, b.omega, b.log_time_ns)
                n += len(b.raw)
                if progress is not None:
                    progress(n)
        return n


def _quantise(x: np.ndarray, scale: float) -> np.ndarray:
    """Values → int16 counts, rounding, saturating at the int16 limits as the chip does."""
    return np.clip(np.rint(x / scale), -32768, 32767).astype(np.int16)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = quat.normalize(rng.standard_normal(4))
    return quat.to_matrix(q)


def simulate(settings: SimSettings) -> Simulation:
    """Library entry point: a configured :class:`Simulation`."""
    return Simulation(settings)
