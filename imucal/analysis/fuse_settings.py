"""The settings of `imucal fuse` and `imucal sweep`: one frozen type per method (its type selects
the method), each with its defaults and validation, and the sweep grids.

Kept free of the numerical imports so that the command line can list the choices cheaply."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from enum import Enum
from typing import Any, ClassVar

from imucal.errors import ImucalError


class FuseMethod(str, Enum):
    """The attitude methods (docs: README, fuse)."""

    GYRO = "gyro"
    ACCEL = "accel"
    COMPLEMENTARY = "complementary"
    COMPENSATION = "compensation"
    QUATERNION = "quaternion"
    VQF = "vqf"
    VQF_OFFLINE = "vqf-offline"
    SMOOTHER = "smoother"


class SweepMethod(str, Enum):
    """The methods with a parameter to sweep."""

    COMPLEMENTARY = "complementary"
    COMPENSATION = "compensation"
    QUATERNION = "quaternion"


class Kinematics(str, Enum):
    """gyro: quaternion integration or the thesis' Euler-angle equations."""

    QUATERNION = "quaternion"
    EULER = "euler"


class Form(str, Enum):
    """compensation: the vector form (any attitude) or the thesis' roll/pitch form."""

    VECTOR = "vector"
    EULER = "euler"


MAX_TIME_CONSTANT_S = 1e6
"""The largest time constant (T, τ) accepted, s: beyond it the filter is the gyro alone."""


def check_time_constant(value: float, option: str) -> None:
    """Refuse a time constant that is not finite, positive and at most
    :data:`MAX_TIME_CONSTANT_S` (``option``: its command-line name, for the message)."""
    if not (math.isfinite(value) and 0.0 < value <= MAX_TIME_CONSTANT_S):
        raise ImucalError(f"{option} must be a finite time in seconds within 0 < T ≤ "
                          f"{MAX_TIME_CONSTANT_S:g} (got {value:g})")


METHODS = tuple(m.value for m in FuseMethod)
KINEMATICS = tuple(m.value for m in Kinematics)
FORMS = tuple(m.value for m in Form)


@dataclass(frozen=True)
class AccelFuse:
    """``accel``: tilt from the accelerometer alone (no parameters)."""

    method: ClassVar[str] = "accel"


@dataclass(frozen=True)
class GyroFuse:
    """``gyro``: rate integration only (drifts)."""

    method: ClassVar[str] = "gyro"
    kinematics: str = "quaternion"
    """quaternion or euler (the thesis' Euler-angle equations)."""
    initial_bias: bool = True
    """Subtract the gyro mean of the first rest within the first 60 s (pre-flight bias
    calibration; a rest holds one rate: ``imucal.algo.attitude.offline_bias.initial_bias``),
    when there is one."""

    def __post_init__(self) -> None:
        if self.kinematics not in KINEMATICS:
            raise ImucalError("--kinematics must be quaternion or euler")


@dataclass(frozen=True)
class ComplementaryFuse:
    """``complementary``: the thesis' Arduino filter."""

    method: ClassVar[str] = "complementary"
    gain: float = 0.95
    """K in angle = K·(angle + ω·dt) + (1 − K)·angle_acc (dimensionless, 0..1)."""
    initial_bias: bool = True
    """As :attr:`GyroFuse.initial_bias`."""
    time_constant_s: float | None = None
    """T, s: when given, the gain is K = T/(T + dt) at the recording's rate (so a value
    transfers between sample rates) and ``gain`` is not used."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.gain <= 1.0:
            raise ImucalError("--gain must be within 0..1 (0: accelerometer only, 1: gyro only)")
        if self.time_constant_s is not None:
            check_time_constant(self.time_constant_s, "--time-constant")

    def gain_at(self, rate_hz: float) -> float:
        """K at ``rate_hz``: from the time constant when one is given."""
        if self.time_constant_s is None:
            return self.gain
        return gain_for_time_constant(self.time_constant_s, 1.0 / rate_hz)


def gain_for_time_constant(time_constant_s: float, dt_s: float) -> float:
    """K = T/(T + dt): the complementary gain with time constant T (the inverse of
    T = K·dt/(1 − K))."""
    return time_constant_s / (time_constant_s + dt_s)


@dataclass(frozen=True)
class CompensationFuse:
    """``compensation``: the thesis' mutual-compensation scheme."""

    method: ClassVar[str] = "compensation"
    order: int = 3
    """Order of F(p): 1 or 3."""
    time_constant_s: float = 5.0
    """T of F(p), s."""
    form: str = "vector"
    """vector (any attitude) or euler (the thesis' roll/pitch form)."""
    initial_bias: bool = True
    """As :attr:`GyroFuse.initial_bias`."""

    def __post_init__(self) -> None:
        if self.order not in (1, 3):
            raise ImucalError("--order must be 1 or 3")
        check_time_constant(self.time_constant_s, "--time-constant")
        if self.form not in FORMS:
            raise ImucalError("--form must be vector or euler")


@dataclass(frozen=True)
class QuaternionFuse:
    """``quaternion``: the quaternion complementary filter with bias estimation."""

    method: ClassVar[str] = "quaternion"
    tau_s: float = 3.0
    """Accelerometer low-pass time constant, s."""

    def __post_init__(self) -> None:
        check_time_constant(self.tau_s, "--tau")


@dataclass(frozen=True)
class VqfFuse:
    """``vqf`` / ``vqf-offline``: VQF (Laidig & Seel), online or offline."""

    offline: bool = False
    initial_bias: bool = True
    """As :attr:`GyroFuse.initial_bias`: VQF's own bias estimate is limited to
    :data:`VQF_BIAS_CLIP_DPS`, far below an uncalibrated MPU-6050's bias (up to ±20 deg/s), so
    the pre-flight bias is removed first and VQF tracks what is left."""

    @property
    def method(self) -> str:
        return "vqf-offline" if self.offline else "vqf"


VQF_BIAS_CLIP_DPS = 2.0
"""VQF's gyro bias limit, deg/s (the ``vqf`` package's default ``biasClip``): its estimate
never leaves ±this."""


@dataclass(frozen=True)
class SmootherFuse:
    """``smoother``: offline and zero-lag, the most accurate on the sample flight and BROAD."""

    method: ClassVar[str] = "smoother"
    tau_s: float = 3.0
    """Accelerometer low-pass time constant, s."""

    def __post_init__(self) -> None:
        check_time_constant(self.tau_s, "--tau")


FuseSettings = (AccelFuse | GyroFuse | ComplementaryFuse | CompensationFuse | QuaternionFuse
                | VqfFuse | SmootherFuse)
"""The settings of one method; their type selects the method."""

DEFAULT_FUSE: ComplementaryFuse = ComplementaryFuse()
METHOD_DEFAULTS: dict[str, FuseSettings] = {
    "gyro": GyroFuse(), "accel": AccelFuse(), "complementary": DEFAULT_FUSE,
    "compensation": CompensationFuse(), "quaternion": QuaternionFuse(), "vqf": VqfFuse(),
    "vqf-offline": VqfFuse(offline=True), "smoother": SmootherFuse(),
}
"""Every method's default settings, by method name (the order of :data:`METHODS`)."""
FUSE_TYPES = (AccelFuse, GyroFuse, ComplementaryFuse, CompensationFuse, QuaternionFuse, VqfFuse,
              SmootherFuse)


def fuse_settings(method: str, **parameters: Any) -> FuseSettings:
    """The settings of ``method`` with those of ``parameters`` that the method has (the rest
    are ignored, so one set of command-line options serves every method)."""
    if method not in METHOD_DEFAULTS:
        raise ImucalError(f"--method must be one of {', '.join(METHODS)}")
    if (method == "complementary" and parameters.get("gain") is not None
            and parameters.get("time_constant_s") is not None):
        raise ImucalError("give --gain or --time-constant, not both (the time constant sets "
                          "the gain K = T/(T + dt))")
    base = METHOD_DEFAULTS[method]
    names = {f.name for f in fields(base)} - {"offline"}
    return replace(base, **{k: v for k, v in parameters.items()
                            if k in names and v is not None})



def inapplicable_parameters(method: str, given: set[str] | dict[str, Any]) -> list[str]:
    """Of the settings fields ``given`` (e.g. the options a user typed: ``tau_s``), those
    ``method``'s settings do not have, in the order given: :func:`fuse_settings` would ignore
    them, and a user who typed one expects it to act."""
    if method not in METHOD_DEFAULTS:
        raise ImucalError(f"--method must be one of {', '.join(METHODS)}")
    names = {f.name for f in fields(METHOD_DEFAULTS[method])} - {"offline"}
    return [g for g in given if g not in names]


SWEEP_PARAMETERS: dict[str, tuple[str, str]] = {
    "complementary": ("gain", "gain"),
    "compensation": ("time_constant_s", "time_constant"),
    "quaternion": ("tau_s", "tau"),
}
"""Method → (the settings field a sweep varies, its name in sweep results)."""
SWEEP_GRIDS: dict[str, str] = {
    "complementary": "0:1:0.05",
    "compensation": "0.5,1,2,3,5,8,13",
    "quaternion": "0.5,1,2,3,4,6,10",
}
"""Explicit grids, in the parameter itself (:func:`parse_range` text)."""
SWEEP_TIME_CONSTANTS_S: dict[str, tuple[float, float, int]] = {
    "complementary": (0.01, 100.0, 17),
    "compensation": (0.1, 100.0, 13),
    "quaternion": (0.1, 30.0, 11),
}
"""The default sweep: (first, last, points) of a log grid of the method's time constant (the
complementary filter's T = K·dt/(1 − K), the compensation T, the quaternion τ), refined
around its minimum."""
