"""The settings of `imucal calibrate` (frozen, validated on construction) and the names of their
choices; kept free of the numerical imports so that the command line lists the choices cheaply."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum

from imucal.algo.clipped_stats import DEFAULT_CLIP, ClipSettings
from imucal.errors import ImucalError


class CalibrationMethod(str, Enum):
    """auto: six for exactly the six axis up/down poses, else multi; six: closed form; multi:
    least squares."""

    AUTO = "auto"
    SIX = "six"
    MULTI = "multi"
    PREFLIGHT = "preflight"
    """The command's gyro-bias-only pre-flight calibration (:mod:`imucal.analysis.preflight`),
    not a method of :class:`CalibrationSettings`."""


class AccelModel(str, Enum):
    """multi: the accelerometer model — chosen by the data, or 3 / 6 / 9 parameters."""

    AUTO = "auto"
    BIAS = "3"
    BIAS_SCALE = "6"
    FULL = "9"


class PoseFit(str, Enum):
    """multi: fit the pose means (weighted by sample counts) or every still sample."""

    MEANS = "means"
    SAMPLES = "samples"


class StartValues(str, Enum):
    """multi start values."""

    AUTO = "auto"
    SIX = "six"
    NOMINAL = "nominal"


class MultiplierSelection(str, Enum):
    """How the detector's threshold multiplier is chosen."""

    MOST_POSES = "most-poses"
    PER_SAMPLE = "per-sample"
    SUMMED = "summed"


class CalibrationExport(str, Enum):
    """Other tools' forms of a calibration."""

    I2CDEVLIB = "i2cdevlib"


HEIGHT_RANGE_M = (-500.0, 9000.0)
"""Heights above the ellipsoid accepted, m: where a sensor is calibrated on the ground (the
Dead Sea shore to above the highest summits); the normal-gravity formula's height term is
linear, right to ~1e-5 m/s² there."""
DEFAULT_WINDOW_S = 0.5
"""The still detector's default window, s."""


def check_latitude(latitude_deg: float) -> None:
    """Refuse a latitude that is not a finite number of degrees within −90..90."""
    if not -90.0 <= latitude_deg <= 90.0:  # also refuses NaN
        raise ImucalError(f"--latitude must be between -90 and 90 degrees (got {latitude_deg:g})")


METHODS = tuple(m.value for m in CalibrationMethod if m is not CalibrationMethod.PREFLIGHT)
"""The methods of :func:`imucal.analysis.calibrate.calibrate`."""
MODELS = tuple(m.value for m in AccelModel)
USES = tuple(m.value for m in PoseFit)
STARTS = tuple(m.value for m in StartValues)
SELECTIONS = tuple(m.value for m in MultiplierSelection)
EXPORTS = tuple(m.value for m in CalibrationExport)


@dataclass(frozen=True)
class CalibrationSettings:
    """How to calibrate; validated on construction (ImucalError names the problem)."""

    method: str = "auto"
    """auto (six-position for exactly the six axis-aligned poses, else multi), six or multi."""
    model: str = "auto"
    """multi: the accelerometer model — auto (chosen by the data), 3 (bias), 6 (bias + scale)
    or 9 (bias + scale + non-orthogonality)."""
    use: str = "means"
    """multi: fit pose means weighted by their sample counts ("means", unbiased and as precise)
    or every still sample ("samples", the thesis' form, biased by the noise by ≈ σ²/g)."""
    start: str = "auto"
    """multi start values: auto (six-position result when all six orientations exist, else
    nominal), six, nominal."""
    gravity_mps2: float | None = None
    """Local gravity; default: normal gravity at ``latitude_deg`` (or at 45°)."""
    latitude_deg: float | None = None
    """Sets normal gravity, and the Earth rate removed from the gyro bias."""
    height_m: float = 0.0
    """Height above the ellipsoid, with ``latitude_deg``."""
    heading_deg: float | None = None
    """Heading of the sensor x axis, clockwise from north: also removes the horizontal Earth
    rate."""
    window_s: float = DEFAULT_WINDOW_S
    """Detector window (rounded to an odd number of samples, at least 11); each still
    interval is then grown back to the hold's ends (half a window at most)."""
    init_s: float = 10.0
    """Initial still period that sets the detector threshold (shorter when the data show the
    sensor moved earlier; at least 2 s)."""
    threshold_m2_per_s4: float | None = None
    """Absolute detector threshold, ‖var‖ in (m/s²)²; overrides init_s and the multipliers."""
    multipliers: tuple[float, ...] = tuple(range(2, 11))
    """Threshold multipliers of the initial period's variance norm to try (dimensionless)."""
    min_still_s: float = 1.0
    samples_per_pose: int | None = None
    """Use only the first N samples of each still interval (imu_tk uses 100)."""
    selection: str = "most-poses"
    """How to pick the threshold multiplier: the most poses, then the lowest residual per
    sample (most-poses); the lowest residual per sample (per-sample); or the lowest summed
    cost (summed, as imu_tk)."""
    min_poses: int = 12
    """Poses the full 9-parameter model needs (fewer: bias + scale at most)."""
    max_angle_deg: float = 5.0
    clip: ClipSettings = DEFAULT_CLIP
    gyro_rotations: bool = True
    use_annotations: bool = True
    turn_closure_deg: float = 1.0
    """How well a full turn about the vertical (the Ferraris protocol's) returns to its start
    heading, deg (1σ): the weight of its closure in the gyro's rotation fit."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ImucalError(f"--method must be one of {', '.join(METHODS)}")
        if self.model not in MODELS:
            raise ImucalError(f"--model must be one of {', '.join(MODELS)}")
        if self.use not in USES:
            raise ImucalError("--use must be samples or means")
        if self.start not in STARTS:
            raise ImucalError("--start must be auto, six or nominal")
        if self.selection not in SELECTIONS:
            raise ImucalError(f"--selection must be one of {', '.join(SELECTIONS)}")
        if self.gravity_mps2 is not None and not 9.7 < self.gravity_mps2 < 9.9:
            raise ImucalError(f"--gravity {self.gravity_mps2} is not a value of g on Earth "
                              "(9.78–9.84 m/s²); give it in m/s²")
        if self.latitude_deg is not None:
            check_latitude(self.latitude_deg)
        lo, hi = HEIGHT_RANGE_M
        if not lo <= self.height_m <= hi:  # also refuses NaN
            raise ImucalError(f"--height {self.height_m:g} m: give the height above the "
                              f"ellipsoid in metres, within {lo:g} … {hi:g}")
        if self.method == "six" and self.model not in ("auto", "6"):
            raise ImucalError(f"--model {self.model} is for --method multi: the six-position "
                              "closed form has its own model (give --method multi, or drop "
                              "--model)")
        if self.method == "six":  # the closed form's: refused, not ignored (finding T8-3)
            default = {f.name: f.default for f in fields(self)}
            multi = [flag for name, flag in (("use", "--use"), ("start", "--start"),
                                             ("min_poses", "--min-poses"))
                     if getattr(self, name) != default[name]]
            if multi:
                raise ImucalError(f"{', '.join(multi)} {'is' if len(multi) == 1 else 'are'} for "
                                  "--method multi: the six-position closed form has no start "
                                  "values, pose weighting or model choice (give --method "
                                  "multi, or drop " + ("it)" if len(multi) == 1 else "them)"))
        if self.heading_deg is not None and not math.isfinite(self.heading_deg):
            raise ImucalError(f"--heading {self.heading_deg:g}: give the x axis' heading in "
                              "degrees clockwise from north (a finite number)")
        if self.height_m != 0.0 and (self.latitude_deg is None or self.gravity_mps2 is not None):
            # the height goes into the normal-gravity formula only (finding T8-2)
            why = ("--gravity gives g itself, which the height would not change" if
                   self.gravity_mps2 is not None else "it goes into the normal-gravity formula "
                   "with the latitude")
            raise ImucalError(f"--height {self.height_m:g} m needs --latitude and no --gravity: "
                              f"{why}; give --latitude (or drop --height)")
        if self.heading_deg is not None and self.latitude_deg is None:
            raise ImucalError(f"--heading {self.heading_deg:g} needs --latitude: the Earth rate "
                              "it takes off the gyro bias is Ω·cos(latitude) along north; give "
                              "--latitude (or drop --heading)")
        for name, flag in (("window_s", "--window"), ("init_s", "--init"),
                           ("min_still_s", "--min-still")):
            value = getattr(self, name)
            if not value > 0:
                raise ImucalError(f"{flag} must be positive (seconds)")
            if not math.isfinite(value):
                raise ImucalError(f"{flag} {value:g}: give a finite number of seconds")
        if self.threshold_m2_per_s4 is None and self.window_s >= self.init_s:
            raise ImucalError(
                f"--window {self.window_s:g} s is not shorter than the still start the detector "
                f"learns its threshold from (--init {self.init_s:g} s): the window must fit "
                f"inside a hold (default {DEFAULT_WINDOW_S:g} s; holds last 2 s or more)")
        if not (math.isfinite(self.turn_closure_deg) and 0 < self.turn_closure_deg <= 30):
            raise ImucalError(f"--turn-closure {self.turn_closure_deg:g}: give how well a full "
                              "turn returns to its start heading, in degrees (0 < x ≤ 30)")
        if self.threshold_m2_per_s4 is not None and not self.threshold_m2_per_s4 > 0:
            raise ImucalError("--threshold must be positive ((m/s²)²)")
        if self.samples_per_pose is not None and self.samples_per_pose < 2:
            raise ImucalError("--samples-per-pose must be at least 2")
        if self.min_poses < 6:
            raise ImucalError("--min-poses must be at least 6")


DEFAULT_CALIBRATION = CalibrationSettings()
