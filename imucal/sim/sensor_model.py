"""The MPU-6050 error model used by the simulator: per-unit errors drawn within datasheet
tolerances, noise at the datasheet densities, bias random walk and temperature dependence.

Measured (before the DLPF and quantisation), in SI units, sensor frame:
    accel = T_a · f + b_a + c_a·(temp − temp_ref) + rw_a(t) [+ gm_a(t)] + white noise
    gyro  = T_g · ω + b_g + c_g·(temp − temp_ref) + rw_g(t) [+ gm_g(t)] + white noise
with T = diag(1 + s) + cross-axis terms, and gm an optional first-order Gauss–Markov bias
(σ, correlation time; none by default). The calibration that undoes it in the project's
convention ``corrected = matrix @ (measured − bias)`` is matrix = T⁻¹, bias = b.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from imucal.errors import ImucalError
from imucal.mpu6050 import ACCEL_NOISE_DENSITY_UG, G0, GYRO_NOISE_DENSITY_DPS


@dataclass(frozen=True)
class ErrorTolerances:
    """Half-widths of the uniform distributions errors are drawn from (datasheet values)."""

    accel_bias_mg: tuple[float, float, float] = (50.0, 50.0, 80.0)
    accel_scale: float = 0.03
    accel_cross_axis: float = 0.02
    gyro_bias_dps: float = 20.0
    gyro_scale: float = 0.03
    gyro_cross_axis: float = 0.02
    accel_tempco_mg_per_c: tuple[float, float, float] = (0.5, 0.5, 0.86)
    gyro_tempco_dps_per_c: float = 0.16


DATASHEET_TOLERANCES = ErrorTolerances()


GM_SIGMA_UNITS = {"accel": ("mg", 1e3 / G0), "gyro": ("deg/s", 180.0 / math.pi)}
"""The unit a Gauss–Markov σ is given and worded in (simulate --accel-gm/--gyro-gm) and its
value per SI unit (m/s², rad/s)."""


@dataclass(frozen=True)
class NoiseSettings:
    """Noise parameters in continuous-time units (Kalibr's convention)."""

    accel_noise_density: float = ACCEL_NOISE_DENSITY_UG * 1e-6 * G0
    """m/s²/√Hz (datasheet 400 µg/√Hz)."""
    gyro_noise_density: float = math.radians(GYRO_NOISE_DENSITY_DPS)
    """rad/s/√Hz (datasheet 0.005 deg/s/√Hz)."""
    accel_random_walk: float = 1.0e-4
    """Bias random walk, m/s³/√Hz."""
    gyro_random_walk: float = 2.0e-5
    """Bias random walk, rad/s²/√Hz."""
    accel_gm_sigma: float = 0.0
    """A first-order Gauss–Markov bias on each accelerometer axis: its stationary σ, m/s²
    (0: none)."""
    accel_gm_tau_s: float = 0.0
    """Its correlation time, s."""
    gyro_gm_sigma: float = 0.0
    """The same on each gyro axis, rad/s (0: none)."""
    gyro_gm_tau_s: float = 0.0
    """Its correlation time, s."""

    def __post_init__(self) -> None:
        for name in ("accel", "gyro"):
            sigma, tau = getattr(self, f"{name}_gm_sigma"), getattr(self, f"{name}_gm_tau_s")
            if not (math.isfinite(sigma) and sigma >= 0 and math.isfinite(tau) and tau >= 0) \
                    or (sigma > 0 and tau <= 0):
                unit, per_si = GM_SIGMA_UNITS[name]
                raise ImucalError(f"the {name} Gauss–Markov bias needs σ ≥ 0 {unit} and, when "
                                  f"σ > 0, a correlation time > 0 s (got σ {sigma * per_si:g} "
                                  f"{unit}, τc {tau:g} s)")

    def as_truth(self) -> dict:
        """The settings for a session's truth: the Gauss–Markov fields only when that bias is
        simulated (a session without one records what it always did)."""
        d = asdict(self)
        for name in ("accel", "gyro"):
            if not d[f"{name}_gm_sigma"]:
                del d[f"{name}_gm_sigma"], d[f"{name}_gm_tau_s"]
        return d


DEFAULT_NOISE = NoiseSettings()


@dataclass
class SensorErrors:
    """One unit's deterministic errors, SI units, sensor frame."""

    accel_bias: np.ndarray
    accel_T: np.ndarray
    gyro_bias: np.ndarray
    gyro_T: np.ndarray
    accel_tempco: np.ndarray
    """m/s² per °C."""
    gyro_tempco: np.ndarray
    """rad/s per °C."""

    @classmethod
    def ideal(cls) -> SensorErrors:
        z = np.zeros(3)
        return cls(z, np.eye(3), z.copy(), np.eye(3), z.copy(), z.copy())

    @classmethod
    def draw(cls, rng: np.random.Generator, tol: ErrorTolerances = DATASHEET_TOLERANCES):
        def t_matrix(scale: float, cross: float) -> np.ndarray:
            m = rng.uniform(-cross, cross, (3, 3))
            np.fill_diagonal(m, 1.0 + rng.uniform(-scale, scale, 3))
            return m

        ab = rng.uniform(-1, 1, 3) * np.array(tol.accel_bias_mg) * 1e-3 * G0
        at = t_matrix(tol.accel_scale, tol.accel_cross_axis)
        gb = np.radians(rng.uniform(-tol.gyro_bias_dps, tol.gyro_bias_dps, 3))
        gt = t_matrix(tol.gyro_scale, tol.gyro_cross_axis)
        ac = rng.uniform(-1, 1, 3) * np.array(tol.accel_tempco_mg_per_c) * 1e-3 * G0
        gc = np.radians(rng.uniform(-1, 1, 3) * tol.gyro_tempco_dps_per_c)
        return cls(ab, at, gb, gt, ac, gc)

    def to_dict(self) -> dict:
        """JSON-ready; includes the calibration that undoes the errors (matrix = T⁻¹)."""
        d = {k: np.asarray(v).tolist() for k, v in asdict(self).items()}
        d["accel_calibration"] = {"bias": self.accel_bias.tolist(),
                                  "matrix": np.linalg.inv(self.accel_T).tolist()}
        d["gyro_calibration"] = {"bias": self.gyro_bias.tolist(),
                                 "matrix": np.linalg.inv(self.gyro_T).tolist()}
        return d


def white_sigma(density: float, internal_rate_hz: float) -> float:
    """Per-sample σ of white noise with the given density at the given rate: density·√rate."""
    return density * math.sqrt(internal_rate_hz)


class GaussMarkov:
    """A first-order Gauss–Markov process on three axes, exact at its sample spacing:
    x[k+1] = a·x[k] + σ·√(1 − a²)·w[k], a = e^(−dt/T_c), started from its stationary
    distribution; block by block, its state carried across blocks."""

    def __init__(self, rng: np.random.Generator, sigma: float, corr_s: float, dt: float):
        self.sigma, self.a = sigma, math.exp(-dt / corr_s)
        self.state = rng.standard_normal(3) * sigma

    def steps(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """The next n×3 values."""
        from scipy import signal

        drive = rng.standard_normal((n, 3)) * (self.sigma * math.sqrt(1.0 - self.a**2))
        out, _ = signal.lfilter([1.0], [1.0, -self.a], drive, axis=0,
                                 zi=(self.a * self.state)[None, :])
        self.state = out[-1]
        return out


def gauss_markov_reference(rng: np.random.Generator, sigma: float, corr_s: float, dt: float,
                           n: int) -> np.ndarray:
    """:class:`GaussMarkov`'s first n values by the plain recursion (the same draws)."""
    a = math.exp(-dt / corr_s)
    x = rng.standard_normal(3) * sigma
    drive = rng.standard_normal((n, 3)) * (sigma * math.sqrt(1.0 - a**2))
    out = np.empty((n, 3))
    for k in range(n):
        x = a * x + drive[k]
        out[k] = x
    return out


def random_walk_steps(rng, density: float, n: int, dt: float) -> np.ndarray:
    """n×3 increments of a bias random walk with density (units/s/√Hz)."""
    steps = rng.standard_normal((n, 3))
    steps *= density * math.sqrt(dt)  # in place: the same products
    return steps
