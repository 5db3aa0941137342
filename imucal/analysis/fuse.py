"""`imucal fuse` / `imucal sweep` as library calls: attitude from a recording by one of the
methods, its accuracy against ground truth, and the in-flight gyro drift."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np

from imucal import filter_settings, mpu6050
from imucal._numba import plain_below
from imucal.algo import block_sum
from imucal.algo import quaternion as quat
from imucal.algo.attitude.compensation import compensation, compensation_euler
from imucal.algo.attitude.complementary import (
    complementary,
    complementary_masked,
    equivalent_time_constant,
    step_cap,
)
from imucal.algo.attitude.gaps import (
    SWING_RATE_DPS,
    bias_random_walk_rad_s,
    carried_sigma,
    hold_heading,
    swinging,
    turning,
    yaw_rad,
)
from imucal.algo.attitude.gyro_integration import euler_kinematics, strapdown
from imucal.algo.attitude.gyro_scale import accelerometer_shows_rotation
from imucal.algo.attitude.offline_bias import (
    alignment_sigma,
    first_rest,
    initial_bias,
    rest_from_steady,
    rest_from_steady_numpy,
    steady_samples,
    steady_samples_numpy,
    still_start,
)
from imucal.algo.attitude.quaternion_filter import (
    METHOD_QUATERNION,
    QuaternionFilterResult,
    QuaternionFilterSettings,
    filter_blocks,
    run_quaternion_filter,
)
from imucal.algo.attitude.smoother import DEFAULT_SMOOTHER, SmootherSettings, smooth
from imucal.algo.attitude.tilt import initial_attitude, start_in_motion, tilt_quaternion
from imucal.algo.attitude.vqf_wrapper import (
    VQF_BIAS_FORGETTING_S,
    VQF_BIAS_SIGMA_MOTION_DPS,
    VQF_TAU_ACC_S,
    fill_holes,
    vqf_run,
)
from imucal.algo.median import median
from imucal.analysis.board_check import (
    CALIBRATED_BIAS_LIMIT_DPS,
    calibrated_bias_warning,
)
from imucal.analysis.fuse_settings import (
    DEFAULT_FUSE,
    FUSE_TYPES,
    METHOD_DEFAULTS,
    SWEEP_PARAMETERS,
    SWEEP_TIME_CONSTANTS_S,
    VQF_BIAS_CLIP_DPS,
    AccelFuse,
    CompensationFuse,
    ComplementaryFuse,
    FuseSettings,
    GyroFuse,
    QuaternionFuse,
    VqfFuse,
    check_time_constant,
    gain_for_time_constant,
)
from imucal.analysis.gyro_range_check import gyro_range_warning
from imucal.errors import ImucalError
from imucal.filter_settings import CalibrationApplied, after_calibration
from imucal.io.imu_data import ImuData

YAW_NOTE = ("yaw comes from the gyro alone (6 axes have no heading reference) and drifts; "
            "roll and pitch are referenced to gravity")
ACCEL_YAW_NOTE = "yaw is not estimated (0): the accelerometer gives roll and pitch only"
"""fuse's yaw note for ``--method accel``, which reads no gyro (session 6 T6-10)."""


def yaw_note(method: str) -> str:
    """The permanent yaw note of a method's run (docs/conventions.md §3, §3.5)."""
    return ACCEL_YAW_NOTE if method == "accel" else YAW_NOTE


@dataclass
class FuseResult:
    method: str
    q: np.ndarray
    bias: np.ndarray | None
    """Gyro bias estimate (N×3 or 3), rad/s, when the method estimates one (the gyro,
    complementary and compensation methods': the pre-flight bias they subtracted, constant, a
    read-only N×3 view of its 3 values (:func:`_subtracted`); None when they subtracted none)."""
    notes: list[str] = field(default_factory=list)
    bias_sigma: np.ndarray | None = None
    """1σ of the bias estimate (N×3), rad/s, when the method gives one."""
    warnings: list[str] = field(default_factory=list)
    """What makes the attitude doubtful (a bias estimate held at its limit …), worded."""
    bias_rows: np.ndarray | None = None
    """The samples ``bias`` and ``bias_sigma`` are given at (rows of theirs), when :func:`fuse`
    was asked for those rows only; None: every sample."""

    def euler_deg(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r, p, y = quat.to_euler(self.q)
        return np.degrees(r), np.degrees(p), np.degrees(np.unwrap(y))

    def final_euler_deg(self) -> tuple[float, float, float]:
        """The last values of :meth:`euler_deg`, the unwrapped yaw's included, to the bit, with
        a block's temporaries instead of its whole arrays (≈ 80 B per sample; issue 19 item
        5): the same blocks of :func:`quaternion.to_euler`, and ``np.unwrap``'s corrections
        summed in order from block to block."""
        q = self.q
        n = len(q)
        if q.ndim != 2 or n <= quat.BLOCK:
            r, p, y = self.euler_deg()
            return float(r[-1]), float(p[-1]), float(y[-1])
        total = np.float64(0.0)
        prev: np.ndarray | None = None
        for a in range(0, n, quat.BLOCK):
            r, p, y = quat._to_euler(q[a:a + quat.BLOCK])
            dd = np.diff(y) if prev is None else np.diff(np.concatenate([[prev], y]))
            ph = quat.unwrap_corrections(dd)
            if prev is not None:
                ph[0] += total  # the running sum goes on: the same additions as one cumsum
            total = np.cumsum(ph)[-1]
            prev = y[-1]
        return (float(np.degrees(r[-1])), float(np.degrees(p[-1])),
                float(np.degrees(prev + total)))


def _bias0(data: ImuData, initial: bool, notes: list[str],
           warnings: list[str] | None = None, method: str = "") -> np.ndarray:
    """The pre-flight gyro bias to remove (:func:`initial_bias`; zeros when ``initial`` is
    False or there is no rest: :func:`_removed` tells the two apart)."""
    return _removed(data, initial, notes, warnings, method)[0]


def no_preflight_bias_warning(method: str, data: ImuData) -> str | None:
    """The warning when ``method`` (gyro, complementary, compensation, vqf, vqf-offline: the
    methods that take the pre-flight bias of :func:`initial_bias` and, but for VQF's ±2 deg/s,
    learn none of their own) removed none because the recording does not start still, on a
    board without --calibration: its whole bias, up to ±20 deg/s, is taken for rotation
    (the shipped flight without its first 2048 samples: gyro 77°, offline VQF 16.9° of
    inclination RMSE, README); None after --calibration (the fix already given)."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    if CALIBRATION_APPLIED in data.notes:
        return None
    if data.log_info is not None:  # a flight log's IMU: its flight stack's calibration (T10-4)
        return (f"{method}: the log does not start still (no rest of ≥ 1 s holding one rate in "
                "its first 60 s), so no pre-flight gyro bias was removed: what the flight "
                f"stack's calibration left (up to ±{CALIBRATED_BIAS_LIMIT_DPS:g} deg/s) turns "
                "the attitude; use --method quaternion or smoother, which estimate the bias "
                "in flight")
    return (f"{method}: the recording does not start still (no rest of ≥ 1 s holding one rate "
            f"in its first 60 s), so no pre-flight gyro bias was removed and an uncalibrated "
            f"MPU-6050's (up to ±{UNCALIBRATED_BIAS_DPS:g} deg/s) turns the attitude; give "
            "--calibration cal.json (from imucal calibrate), or use --method quaternion or "
            "smoother, which estimate the bias in flight")


def _removed(data: ImuData, initial: bool, notes: list[str],
             warnings: list[str] | None = None, method: str = ""
             ) -> tuple[np.ndarray, bool]:
    """:func:`_bias0` and whether a pre-flight bias was found (and so removed); none found,
    :func:`no_preflight_bias_warning` of ``method`` added to ``warnings``."""
    if not initial:
        return np.zeros(3), False
    b = initial_bias(data.gyro, data.accel, data.t, data.rate_hz)
    if b is None:
        notes.append("the recording does not start still: no pre-flight gyro bias removed")
        w = no_preflight_bias_warning(method, data) if method else None
        if w and warnings is not None:
            warnings.append(w)
        return np.zeros(3), False
    notes.append(f"pre-flight gyro bias removed: {np.round(np.degrees(b), 4).tolist()} deg/s")
    w = calibrated_bias_warning(data, b)
    if w and warnings is not None:
        warnings.append(w)
    return b, True


def _at_limit_warnings(method: str, bias: np.ndarray, limit_rad_s: float,
                       fraction: float = 0.05) -> list[str]:
    """A warning when the method's own bias estimate (N×3, rad/s) sits at its limit (within
    1 %) for more than ``fraction`` of the samples or at the end: the true bias is larger than
    the method can follow, so its attitude drifts (an uncalibrated sensor: give
    --calibration)."""
    bias = np.atleast_2d(bias)
    at = np.empty(bias.shape, bool)  # a block at a time: no N×3 |bias| (issue 19 item 5)
    for a in range(0, len(bias), quat.BLOCK):
        np.greater_equal(np.abs(bias[a:a + quat.BLOCK]), 0.99 * limit_rad_s,
                         out=at[a:a + quat.BLOCK])
    axes = [ax for j, ax in enumerate("xyz") if at[:, j].mean() > fraction or at[-1, j]]
    if not axes:
        return []
    return [f"{method}: its gyro bias estimate sits at its limit of ±"
            f"{math.degrees(limit_rad_s):g} deg/s on {', '.join(axes)} (for "
            f"{100 * at.any(axis=1).mean():.0f} % of the recording): the gyro bias is larger "
            "than the filter can follow and the attitude drifts; calibrate the gyro (imucal "
            "calibrate, then --calibration cal.json) or start the recording still"]




PLAIN_ROWS = 20_000
"""Recordings of up to this many samples run the accelerometer, gyro and complementary methods
(rest detection, integration, the filter's recursion) as plain Python, not numba: for a short
log the loops take milliseconds, numba's import and cache load ≈ 0.5–1 s (issue 19 item 3;
``imucal/_numba.py``). Same results to the bit (``tests/test_attitude.py``)."""


def _simple(data: ImuData, s: AccelFuse | GyroFuse | ComplementaryFuse,
            notes: list[str]) -> FuseResult:
    """The accelerometer, gyro and complementary methods."""
    g, a, t, fs = data.gyro, data.accel, data.t, data.rate_hz
    warnings: list[str] = []
    if isinstance(s, AccelFuse):
        return FuseResult("accel", tilt_quaternion(a), None, notes)
    if isinstance(s, GyroFuse):
        b, removed = _removed(data, s.initial_bias, notes, warnings, "gyro")
        q0 = initial_attitude(a, fs)
        # g − b a block at a time, the constant bias a read-only view (issue 19 item 5)
        q = euler_kinematics(g, t, q0, bias=b) if s.kinematics == "euler" else \
            strapdown(g, t, q0, bias=b)
        return FuseResult("gyro", q, _subtracted(b, removed, len(t)), notes,
                          warnings=warnings)
    b, removed = _removed(data, s.initial_bias, notes, warnings, "complementary")
    k = s.gain_at(fs)
    if s.time_constant_s is not None:
        notes.append(f"T = {s.time_constant_s:g} s is K = {k:.6g} at {fs:g} Hz")
    return FuseResult("complementary", complementary(g, a, t, k, bias=b,
                                                     max_dt=step_cap(fs)),
                      _subtracted(b, removed, len(t)), notes, warnings=warnings)


def _subtracted(b: np.ndarray, removed: bool, n: int) -> np.ndarray | None:
    """The bias estimate of a method that learns none of its own (gyro, complementary,
    compensation): the pre-flight bias it subtracted, constant (a read-only N×3 view, no
    N×3 array: issue 19 item 5); none subtracted: no estimate (None, fuse --json's null), not
    zeros (docs/conventions.md §3.5)."""
    return np.broadcast_to(b, (n, 3)) if removed else None


def gap_starts(t: np.ndarray, cap_s: float) -> np.ndarray:
    """The indices k of the samples that follow a gap longer than ``cap_s`` (t[k] − t[k−1] >
    cap_s), ascending; the time stamps are looked at a block at a time (no recording-sized
    temporary)."""
    found = []
    for s in range(0, max(len(t) - 1, 0), 1 << 20):
        found.append(np.flatnonzero(np.diff(t[s:s + (1 << 20) + 1]) > cap_s) + s + 1)
    return np.concatenate(found) if found else np.zeros(0, np.int64)


GAP_AFTER = {
    "gyro": "the gyro method extrapolates the last rate over at most {cap:g} s of it and is "
            "off by the rest of the rotation from then on",
    "complementary": "the filter returns to the accelerometer's tilt within its time constant",
    "compensation": "the filter returns to the accelerometer's tilt within its time constant",
    "quaternion": "after each gap the filter re-aligns roll and pitch from the accelerometer "
                  "and keeps its gyro bias, the heading held across it — where the "
                  "accelerometer shows the tilt (not a multirotor's in flight: there it steps "
                  "over the gaps keeping its state; the notes say which)",
    "smoother": "after each gap the smoother re-aligns roll and pitch from the accelerometer "
                "(not in a coordinated turn, where it carries on across the gap) and keeps "
                "its gyro bias; the heading is held across it",
}
"""What each method does after a gap (:func:`gap_warning`); VQF's as the quaternion filter's.
The quaternion filter's and VQF's depends on the recording (:func:`_realigned_pieces`), which
the warning does not decide again: their notes say whether they ran in pieces (session 7:
BROAD 15's warning said "re-aligns" where the filter had stepped over)."""


def gap_warning(data: ImuData, method: str = "") -> str | None:
    """A warning when the samples have a gap longer than :func:`step_cap` (a dropout, a
    paused log): the rotation across it is not measured, and what ``method`` does after it
    (:data:`GAP_AFTER`; the accelerometer's tilt is the same after a gap: no warning). None
    without such gaps."""
    if method == "accel":
        return None
    t, cap = data.t, step_cap(data.rate_hz)
    starts = gap_starts(t, cap)
    if not len(starts):
        return None
    gaps = t[starts] - t[starts - 1]
    j = int(np.argmax(gaps))
    after = GAP_AFTER.get("quaternion" if method.startswith("vqf") else method)
    return (f"{len(starts):,} gap(s) in the samples longer than {cap:g} s, the longest "
            f"{gaps[j]:.3g} s after t = {t[starts[j] - 1]:.1f} s: the rotation across a gap is "
            "not measured, so the heading after it is off by the turn made in the gap"
            + ("" if after is None else f" ({after.format(cap=cap)})"))


SMALL_ANGLE_DEG = 30.0
SMALL_ANGLE_SHARE = 0.05
"""The complementary filter integrates gx into roll and gy into pitch (the thesis' small-angle
form): beyond 30° of roll or pitch the neglected coupling (tan 30° ≈ 0.58 of the other rates)
is no longer small. Warned when more than 5 % of the samples are there."""
EULER_PITCH_DEG = 75.0
EULER_SHARE = 0.001
"""The Euler-angle forms (compensation --form euler, gyro --kinematics euler) divide by
cos(pitch): near ±90° they break down. Warned when more than 0.1 % of the samples pass 75°."""


def euler_form_warning(data: ImuData, s: FuseSettings) -> str | None:
    """A warning when the recording's attitude (the accelerometer's tilt, a block at a time)
    leaves the range the method's angle form holds in; None for the vector/quaternion forms."""
    if isinstance(s, ComplementaryFuse):
        limit, share, what = SMALL_ANGLE_DEG, SMALL_ANGLE_SHARE, (
            "the complementary filter's small-angle form (roll from gx, pitch from gy)")
    elif isinstance(s, CompensationFuse) and s.form == "euler":
        limit, share, what = EULER_PITCH_DEG, EULER_SHARE, "the compensation scheme's Euler form"
    elif isinstance(s, GyroFuse) and s.kinematics == "euler":
        limit, share, what = EULER_PITCH_DEG, EULER_SHARE, "the Euler-angle kinematics"
    else:
        return None
    from imucal.algo.attitude.tilt import tilt_angles

    beyond, worst = 0, 0.0
    for i in range(0, data.n, quat.BLOCK):
        roll, pitch = tilt_angles(data.accel[i:i + quat.BLOCK])
        angle = np.abs(pitch) if limit == EULER_PITCH_DEG else np.maximum(np.abs(roll),
                                                                        np.abs(pitch))
        deg = np.degrees(angle)
        beyond += int((deg > limit).sum())
        worst = max(worst, float(deg.max(initial=0.0)))
    if not data.n or beyond <= share * data.n:
        return None
    angle_name = "pitch" if limit == EULER_PITCH_DEG else "roll or pitch"
    return (f"{100 * beyond / data.n:.1f} % of the samples have {angle_name} beyond {limit:g}° "
            f"(up to {worst:.0f}°), outside what {what} holds: its attitude there is off; the "
            "vector and quaternion methods hold at any attitude (--method quaternion, vqf, "
            "smoother, or compensation --form vector)")


def fuse(data: ImuData, s: FuseSettings = DEFAULT_FUSE,
         bias_rows: np.ndarray | None = None) -> FuseResult:
    """Attitude at every sample by the method ``s`` is the settings of; a gap in the samples
    longer than :func:`step_cap` is warned (:func:`gap_warning`). ``bias_rows`` (sample
    indices, ascending): the rows of the bias estimate and its σ to keep, for a caller that
    shows them decimated (``fuse --json``): the quaternion filter, VQF and the smoother then
    give those rows only (:attr:`FuseResult.bias_rows`), not two N×3 arrays (48 B per sample;
    issue 19 item 5) — the same values; None: every sample."""
    result = _fuse(data, s, PLAIN_ROWS, bias_rows)
    result.warnings.extend(input_warnings(data, s))
    return result


def input_warnings(data: ImuData, s: FuseSettings) -> list[str]:
    """What the recording itself makes of a method's attitude, whatever its parameter: gaps
    the filters step over, an attitude beyond the method's angle form (:func:`euler_form_warning`),
    a signal that may have clipped before the DLPF (imucal/analysis/saturation.py), a gyro
    whose scale is not the accelerometer's tilt's (imucal/analysis/gyro_range_check.py: a
    wrong --gyro-range), samples repeated on all six axes (imucal.io.load.repeat_warning),
    samples slower than an MPU-6050 runs. Said by fuse and, for the
    method it sweeps, by sweep."""
    from imucal.analysis.saturation import hidden_clipping_warning
    from imucal.io.load import repeat_warning

    out = [w for w in (gap_warning(data, s.method), euler_form_warning(data, s),
                       hidden_clipping_warning(data), repeat_warning(data),
                       None if s.method == "accel" else gyro_range_warning(data))
           if w is not None]
    if data.rate_hz < mpu6050.MIN_RATE_HZ:
        out.append(
            f"the samples come at {data.rate_hz:.3g} Hz, below the slowest an MPU-6050 runs "
            f"({mpu6050.MIN_RATE_HZ:.1f} Hz): a source logged this slowly (a flight log's "
            "decimated topic) misses most of the motion, so the attitude is a rough sketch; "
            "pick the log's full-rate IMU source (`imucal info` lists them)")
    return out


def dead_accelerometer_error(data: ImuData) -> str | None:
    """Why no method can find an attitude: the accelerometer reads the same value on every
    sample (an MPU-6050 left asleep reads 0, so do an unpowered chip and a stuck I2C bus; a
    calibration makes that constant another). With no gravity direction the tilt filters
    return a level attitude that was never measured and the quaternion filter and the smoother
    divide by its zero norm (tester10's T10-8), so every method is refused here, once. The test
    and the cause are the loader's (:func:`imucal.io.load.dead_sensors`, ``not_measuring``),
    named as for a sensor that reads 0, whatever a calibration made of the zeros. None when it
    varies (or there are too few samples to tell)."""
    from imucal.io.load import dead_sensors, not_measuring

    if "accelerometer" not in dict(dead_sensors(data)):
        return None
    value = ", ".join(f"{v:.4g}" for v in data.accel[0])
    return (f"{data.shown}: the accelerometer reads the same value on every sample ({value} "
            f"m/s²), and without gravity no method has an attitude to find: "
            f"{not_measuring(True)}")


def _fuse(data: ImuData, s: FuseSettings, plain_rows: int,
          bias_rows: np.ndarray | None = None) -> FuseResult:
    """:func:`fuse`, the simple methods as plain Python up to ``plain_rows`` samples."""
    if not isinstance(s, FUSE_TYPES):
        raise ImucalError(f"fuse settings must be one of {', '.join(t.__name__ for t in FUSE_TYPES)}"
                          f", not {type(s).__name__}")
    dead = dead_accelerometer_error(data)
    if dead is not None:
        raise ImucalError(dead)
    g, a, t, fs = data.gyro, data.accel, data.t, data.rate_hz
    if len(data.gaps) and s.method in ("vqf", "vqf-offline", "smoother", "compensation"):
        notes = [f"{data.dropped} dropped samples{STEPPED_OVER}"]
    else:
        notes = []
    if isinstance(s, (AccelFuse, GyroFuse, ComplementaryFuse)):
        with plain_below(plain_rows):
            return _simple(data, s, notes)
    warnings: list[str] = []
    if isinstance(s, CompensationFuse):
        b, removed = _removed(data, s.initial_bias, notes, warnings, "compensation")
        if s.form == "vector":  # gyro − b a block at a time (memory, issue 19 item 5)
            q = compensation(g, a, t, fs, s.order, s.time_constant_s, bias=b)
        else:
            q = compensation_euler(g, a, t, fs, s.order, s.time_constant_s, bias=b)
        return FuseResult("compensation", q, _subtracted(b, removed, len(t)), notes,
                          warnings=warnings)
    if isinstance(s, QuaternionFuse):
        rest_sigma = np.zeros(3)
        b_rest, g_rest, b_first = _rest_bias(data, notes, rest_sigma)
        g_in = g if b_rest is None else g - b_rest
        start = still_start(g_in, a, fs, 1.0)
        b0, b0_sigma = (None, None) if start is None else (start.bias_rad_s, start.sigma_rad_s)
        if start is not None:  # its first rest when longer than the second
            rows = start.rows
            span = "1 s" if rows == start.window_rows else f"{t[rows - 1] - t[0]:.1f} s"
            notes.append(f"initial alignment over the first {span} (still)")
        # started still, it learns the gravity there itself
        qs = quaternion_settings(data, s.tau_s, mpu6050.G0 if b_rest is None else g_rest,
                                 notes)
        acc0 = None
        if b_rest is not None:  # started in motion: its low-pass starts where it settles
            acc0 = start_in_motion(g_in, a, t, s.tau_s)
            notes.append(f"started in motion: the attitude starts from the accelerometer "
                         f"averaged over the first {s.tau_s:g} s in the gyro's frame")
        q0 = initial_attitude(a, fs) if acc0 is None else tilt_quaternion(acc0)
        pieces = _realigned_pieces(data, b_first)
        if len(pieces) > 1:
            r = _quaternion_pieces(g_in, a, t, fs, s.tau_s, q0, qs, b0, b0_sigma, data.temp,
                                   acc0, pieces)
            del g_in
            _note_pieces(notes, len(pieces), fs)
            bq, sigma = (r.bias, r.bias_sigma) if bias_rows is None else \
                (r.bias[bias_rows], r.bias_sigma[bias_rows])
            return _with_rest_bias(FuseResult("quaternion", r.q, bq, notes, sigma,
                                              _calibration_check(data, b_first),
                                              bias_rows=bias_rows),
                                   data, b_rest, b_first is not None or bool(r.rest.any()),
                                   rest_sigma)
        if len(data.gaps):  # stepped over (as VQF and the smoother say of theirs)
            notes.insert(0, f"{data.dropped} dropped samples{STEPPED_OVER}")
        if bias_rows is None:
            r = run_quaternion_filter(g_in, a, t, q0, qs, b0=b0, b0_sigma=b0_sigma,
                                      temp=data.temp, acc0=acc0)
            del g_in
            return _with_rest_bias(FuseResult("quaternion", r.q, r.bias, notes, r.bias_sigma,
                                              _calibration_check(data, b_first)),
                                   data, b_rest, b_first is not None or bool(r.rest.any()),
                                   rest_sigma)
        q, bq, sigma, rested = _quaternion_rows(g_in, a, t, q0, qs, b0, b0_sigma, data.temp,
                                                bias_rows, acc0)
        del g_in
        return _with_rest_bias(FuseResult("quaternion", q, bq, notes, sigma,
                                          _calibration_check(data, b_first),
                                          bias_rows=bias_rows),
                               data, b_rest, b_first is not None or rested, rest_sigma)
    if isinstance(s, VqfFuse):
        b = _bias0(data, s.initial_bias, notes, warnings, s.method)
        # re-aligned after a gap amid a swing too, as the quaternion filter: BROAD 15's 0.3 s
        # holes at 12 places, offline VQF 1.12° → 0.58° mean; online, started aligned
        # (_vqf_pieces), 1.48° → 0.74° (at worst 3.51° → 1.12°), 1 s holes at 4 places 0.87° →
        # 0.58° (a fresh one averaging its first samples cost 3.01° against 1.94° stepped over)
        pieces = _realigned_pieces(data, _first_rest_bias(data))
        if len(pieces) > 1:
            q, bq, rest, sig, inner = _vqf_pieces(g, a, t, s.offline, b, pieces, bias_rows)
            _note_pieces(notes, len(pieces), fs)
        else:
            q, bq, rest, sig = vqf_run(g, a, t, offline=s.offline, bias=b,  # (no N×3 g − b)
                                       sigma_rows=bias_rows)
            inner = bq
        at_limit = _at_limit_warnings(s.method, inner, math.radians(VQF_BIAS_CLIP_DPS))
        del inner
        warnings += at_limit
        # VQF's σ is one value, its worst direction's: given on every axis (the same N×3
        # shape as the other methods' σ; docs/conventions.md §3.5). Its estimate starts at
        # the pre-flight bias with VQF's prior about it, so it is the σ of the sum.
        sigma3 = np.repeat(sig[:, None], 3, axis=1)
        del sig
        if bias_rows is not None:
            fused = FuseResult(s.method, q, bq[bias_rows] + b, notes, sigma3, warnings=warnings,
                               bias_rows=bias_rows)
        else:
            fused = FuseResult(s.method, q, np.add(bq, b, out=bq), notes, sigma3,
                               warnings=warnings)
        if not np.any(b) and not rest.any() and not at_limit:
            # no pre-flight bias and no rest VQF learnt one at: its estimate (within ±2 deg/s)
            # comes from motion alone, an uncalibrated board's bias up to ±20 deg/s (session 4,
            # T18: offline VQF 23.3° here with its estimate inside its limit, no warning)
            fused = _with_rest_bias(fused, data, None, False)
        return fused
    rest_sigma = np.zeros(3)
    b_rest, g_rest, b_first = _rest_bias(data, notes, rest_sigma)
    settings = SmootherSettings(tau_s=s.tau_s, bias=_after_tempcal(
        data, replace(DEFAULT_SMOOTHER.bias, gravity_mps2=g_rest), notes))
    holes = smoother_holes(t, fs, SMOOTH_FILL_PIECES * s.tau_s)
    temp = data.temp
    if holes is None:
        q, bq, sigma, b_rest = _smoothed(g, a, t, fs, temp, settings, b_rest, b_first, notes,
                                         bias_rows)
    else:  # smoothed on the short holes filled, its results at the samples' rows
        h_rows, h_periods, where = holes
        q, bq, sigma, b_rest = _smoothed(
            fill_holes(g, h_rows, h_periods)[0], fill_holes(a, h_rows, h_periods)[0],
            fill_holes(t[:, None], h_rows, h_periods)[0][:, 0], fs,
            None if temp is None else fill_holes(np.asarray(temp, float)[:, None], h_rows,
                                                 h_periods)[0][:, 0],
            settings, b_rest, b_first, notes, None if bias_rows is None else where[bias_rows])
        notes.append(f"{len(h_rows)} hole(s) of up to {SMOOTH_FILL_MAX_S:g} s in the samples "
                     "filled by interpolation: the smoother runs across them")
        q = q[where]
        if bias_rows is None:
            bq, sigma = bq[where], sigma[where]
    return _with_rest_bias(FuseResult("smoother", q, bq, notes, sigma,
                                      _calibration_check(data, b_first), bias_rows=bias_rows),
                           data, b_rest, b_first is not None, rest_sigma)


SMOOTH_FILL_MAX_S = 0.25
"""The longest hole in the samples (an interval over :func:`step_cap`) the smoother fills by
linear interpolation and runs across, s, when a stretch beside it is short
(:data:`SMOOTH_FILL_PIECES`); any other gap splits it into pieces (:func:`_smooth_pieces`).
A dropout of a few samples every second (a USB-serial link's, findings R6-4: 12 samples every
200) left pieces too short for any to learn the bias or the tilt, 4.9° where 2.1° without
the dropouts. A rate interpolated over a quarter of a second of a flight's manoeuvres is off
by a fraction of a degree, which the accelerometer then corrects: the simulator's dropouts (1
to 50 samples, 0.25 s at 200 Hz) with ``--gaps 60`` on uncalibrated flights and drones, seeds
2, 5, 6: 2.8–9.4° split, 1.6–4.0° filled (0.95–6.1° gap-free). In a fast hand-held rotation
it is not (BROAD trial 06 with one 0.09 s hole between long stretches: 0.608° split, 0.659°
filled; 0.32 s: 0.607° split, 2.94° filled), hence only beside a short stretch."""

SMOOTH_FILL_PIECES = 2.0
"""A hole is filled when the gap-free stretch before or after it is shorter than this many
smoother time constants τ: too short to align and smooth alone (a 2nd-order low-pass settles
in about 2τ); between longer stretches each is smoothed alone."""


def smoother_holes(t: np.ndarray, rate_hz: float, short_s: float = math.inf,
                   max_s: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The holes the smoother fills: the intervals over :func:`step_cap` up to ``max_s``
    (:data:`SMOOTH_FILL_MAX_S` when None) with a gap-free stretch shorter than ``short_s``
    before or after them; the rows that follow them and how many sample periods (the median
    interval) each spans (:func:`fill_holes`' arguments), and where the samples are among the
    filled rows (N); None without one."""
    if len(t) < 3:
        return None
    dt = np.diff(t)
    cap = step_cap(rate_hz)
    k = np.flatnonzero((dt > cap) & (dt <= (SMOOTH_FILL_MAX_S if max_s is None else max_s)))
    if len(k) and math.isfinite(short_s):
        edges = np.concatenate([[0], np.flatnonzero(dt > cap) + 1, [len(t)]])
        span = t[edges[1:] - 1] - t[edges[:-1]]  # each gap-free stretch's duration
        at = np.searchsorted(edges, k + 1)  # the stretch that starts after the hole
        k = k[(span[at] < short_s) | (span[at - 1] < short_s)]
    if not len(k):
        return None
    periods = np.maximum(np.rint(dt[k] / float(median(dt))), 1).astype(np.int64)
    extra = np.zeros(len(t), np.int64)
    extra[k + 1] = periods - 1
    return k + 1, periods, np.arange(len(t)) + np.cumsum(extra)


def _smoothed(g: np.ndarray, a: np.ndarray, t: np.ndarray, fs: float, temp: np.ndarray | None,
              settings: SmootherSettings, b_rest: np.ndarray | None,
              b_first: np.ndarray | None, notes: list[str], bias_rows: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The smoother's attitude, bias and σ (the bias at ``bias_rows`` only when given), in
    pieces between the gaps (:func:`_smooth_pieces`) when there are any, and the bias removed
    first and not added back: ``b_rest``, or, when the recording starts still but its first
    piece does not, the first rest's ``b_first``."""
    pieces = merge_short_pieces(gap_pieces(t, step_cap(fs)), SMOOTH_PIECE_MIN_ROWS)
    if (b_rest is None and b_first is not None and len(pieces) > 1
            and still_start(g[pieces[0]], a[pieces[0]], fs, 1.0) is None):
        # the recording starts still but its first piece is too short to (a dropout every
        # second): no piece would learn the bias, each starting from the prior (0 ± 0.5
        # deg/s against 18 on simulated flight seed 3), so the first rest's is removed, and
        # the first piece starts from it known to that rest's σ, not from the prior's (which
        # pieces too short to learn anything carried to the end: ± 0.43 deg/s where the
        # gap-free run has ± 0.02–0.04, findings R6-4)
        b_rest = b_first
        found = first_rest(g, a, t, fs, search_s=math.inf, strict=True)
        if found is not None:
            sig = float(alignment_sigma(g[found[0]:found[1]], fs).max())
            settings = replace(settings, bias=replace(
                settings.bias, bias_sigma_init_dps=min(settings.bias.bias_sigma_init_dps,
                                                       math.degrees(sig))))
    g_in = g if b_rest is None else g - b_rest
    pieces = _turn_merged_pieces(pieces, g_in, a, t, settings.tau_s,
                                 settings.bias.gravity_mps2, settings.bias,
                                 b_first if b_rest is None else None)
    if len(pieces) == 1:  # the bias at bias_rows only (48 B per sample; issue 19 item 5)
        q, bq, sigma = smooth(g_in, a, t, fs, settings, with_sigma=True, temp=temp,
                              bias_rows=bias_rows)
    else:  # each gap-free piece alone, the bias carried across the gaps
        q, bq, sigma = _smooth_pieces(g_in, a, t, fs, settings, temp, pieces)
        _note_pieces(notes, len(pieces), fs)
        if bias_rows is not None:
            bq, sigma = bq[bias_rows], sigma[bias_rows]
    del g_in
    return q, bq, sigma, b_rest


def _turn_merged_pieces(pieces: list[slice], g: np.ndarray, a: np.ndarray, t: np.ndarray,
                        seconds: float, gravity_mps2: float, qs: QuaternionFilterSettings,
                        bias: np.ndarray | None) -> list[slice]:
    """The smoother's ``pieces`` (:func:`gap_pieces`) with each that starts in a coordinated
    turn (:func:`turning` over its first ``seconds``, the tilt its smoother would take from
    the accelerometer: ``g`` less ``bias``, the quaternion filter's turn thresholds in ``qs``,
    ``gravity_mps2`` the norm seen at rest) joined to the piece before it, which carries its
    state across the gap. There the accelerometer reads "level", and a piece smoothed alone
    started the bank angle off (session 6, T6-20: simulated drone seed 3 with --gaps 10,
    12.5° where 2.5° without the gaps)."""
    b = np.zeros(3) if bias is None else np.asarray(bias, float)
    out: list[slice] = []
    for p in pieces:
        if out and turning(g[p] - b, a[p], t[p], seconds, gravity_mps2, qs.disturbance_mps2,
                           math.radians(qs.turn_rate_dps)):
            out[-1] = slice(out[-1].start, p.stop)
        else:
            out.append(p)
    return out


def _first_rest_bias(data: ImuData) -> np.ndarray | None:
    """The mean gyro of the recording's first rest holding one rate (anywhere), or None."""
    found = first_rest(data.gyro, data.accel, data.t, data.rate_hz, search_s=math.inf,
                       strict=True)
    return None if found is None else data.gyro[found[0]:found[1]].mean(axis=0)


def _realigned_pieces(data: ImuData, bias: np.ndarray | None, swing: bool = True
                      ) -> list[slice]:
    """The pieces the quaternion filter and VQF run in (:func:`gap_pieces`), each after a gap
    re-aligned from the accelerometer — when the accelerometer shows the tilt
    (:func:`accelerometer_shows_rotation`, the gyro less ``bias``, the first rest's rate);
    else the whole recording, the filter's state carried over the gaps as before: a
    multirotor's accelerometer reads its thrust along the body's z in flight, and a filter
    re-aligned from it started 27° off and stayed so (simulated drone seed 1, --gaps 4:
    quaternion 4.4° → 15.1°) — except, with ``swing``, after a gap amid a swing
    (:func:`swinging`, :data:`SWING_RATE_DPS`), which the filter could not step over anyway."""
    pieces = merge_short_pieces(gap_pieces(data.t, step_cap(data.rate_hz)),
                                SMOOTH_PIECE_MIN_ROWS)  # (a few samples: stepped over)
    if len(pieces) == 1:
        return [slice(0, data.n)]
    with plain_below(PLAIN_ROWS):
        shows = accelerometer_shows_rotation(data.gyro, data.accel, data.t, data.rate_hz,
                                             np.zeros(3) if bias is None else bias, pieces)
    # it cannot tell (no gap-free window: a lossy link): with a rest's bias the gyro carries
    # the state over the gaps (a dropout each second after a still start: 2.2° stepping over,
    # 4.9° re-aligned); without one, re-aligned after each gap (3 samples of every 20 kept,
    # no rest: 4.9° against 61°)
    if shows or (shows is None and bias is None):
        return pieces
    if shows is None or not swing:
        return [slice(0, data.n)]
    # not shown: stepped over, but for the gaps amid a swing no integration can bridge
    out: list[slice] = []
    for p in pieces:
        if out and not swinging(data.gyro, data.t, p.start, math.radians(SWING_RATE_DPS)):
            out[-1] = slice(out[-1].start, p.stop)
        else:
            out.append(p)
    return out


STEPPED_OVER = ": the filters step over the gaps"
"""The end of fuse's note on a recording with dropped samples, which :func:`_note_pieces`
takes back when the method runs in pieces instead (session 7: offline VQF said both "the
filters step over the gaps" and "run in 2 pieces between the gaps")."""


def _note_pieces(notes: list[str], count: int, fs: float) -> None:
    """``notes`` of a method run in ``count`` pieces (:func:`_pieces_note`), in place: the
    dropped samples' "step over the gaps" (:data:`STEPPED_OVER`) left out."""
    notes[:] = [n for n in notes if not n.endswith(STEPPED_OVER)]
    notes.append(_pieces_note(count, fs))


def _pieces_note(count: int, fs: float) -> str:
    """The note of a method run piece by piece between the gaps (:func:`gap_pieces`)."""
    return (f"run in {count} pieces between the gaps longer than {step_cap(fs):g} s: each "
            "after the first starts from the gyro bias at the end of the one before (its σ "
            "grown over the gap), its roll and pitch re-aligned from the accelerometer, its "
            "heading held across the gap")


def _quaternion_pieces(g: np.ndarray, a: np.ndarray, t: np.ndarray, fs: float, tau_s: float,
                       q0: np.ndarray, qs: QuaternionFilterSettings, b0: np.ndarray | None,
                       b0_sigma: np.ndarray | None, temp: np.ndarray | None,
                       acc0: np.ndarray | None, pieces: list[slice]) -> QuaternionFilterResult:
    """The quaternion filter of each gap-free piece (whole-recording arrays): the first from
    the recording's start (``q0``, ``b0``, ``b0_sigma``, ``acc0``), each after a gap from the
    bias at the previous piece's end, its σ grown over the gap (:func:`carried_sigma`; a piece
    that starts still adds its own alignment by inverse variance), its tilt re-aligned from the
    accelerometer (its first second's mean when still, else the accelerometer of its first
    ``tau_s`` in the gyro's frame, :func:`start_in_motion`) and its heading held: without, the
    filter integrated 0.05 s of a gap and took ≈ 6 s to come back from the rotation it missed
    (session 6, T6-6: 35° after a 0.5 s hole, 10.1° RMSE where 2.8° without it)."""
    n = len(t)
    out = QuaternionFilterResult(np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)),
                                 np.zeros(n, np.bool_), np.zeros(n, np.bool_))
    walk = bias_random_walk_rad_s(qs.bias_sigma_motion_dps, qs.bias_forgetting_s)
    for p in pieces:
        k = p.start
        if k:
            b0 = out.bias[k - 1].copy()
            b0_sigma = carried_sigma(out.bias_sigma[k - 1], float(t[k] - t[k - 1]), walk)
            gp = g[p] - b0
            start = still_start(gp, a[p], fs, 1.0)
            if start is not None:  # the carried bias and the still start's, combined
                w0, w1 = 1.0 / np.square(b0_sigma), 1.0 / np.square(start.sigma_rad_s)
                b0 = b0 + w1 * start.bias_rad_s / (w0 + w1)
                b0_sigma = 1.0 / np.sqrt(w0 + w1)
                acc0 = None
                q0 = initial_attitude(a[p], fs)
            else:
                acc0 = start_in_motion(gp, a[p], t[p], tau_s)
                q0 = tilt_quaternion(acc0)
            q0 = hold_heading(q0[None, :].copy(), yaw_rad(out.q[k - 1]))[0]
        r = run_quaternion_filter(g[p], a[p], t[p], q0, qs, b0=b0, b0_sigma=b0_sigma,
                                  temp=None if temp is None else temp[p], acc0=acc0)
        out.q[p], out.bias[p], out.bias_sigma[p] = r.q, r.bias, r.bias_sigma
        out.rest[p], out.turning[p] = r.rest, r.turning
    return out


def _vqf_pieces(g: np.ndarray, a: np.ndarray, t: np.ndarray, offline: bool, b: np.ndarray,
                pieces: list[slice], sigma_rows: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`vqf_run` (its four results, the bias less ``b``) of each gap-free piece, and
    VQF's own estimates (N×3: each piece's about the bias it started from, for its limit): each
    after a gap a fresh VQF on the gyro less ``b`` and the bias VQF had found at the previous
    piece's end, its heading held across the gap; without, VQF integrated 0.05 s of the gap
    and took ≈ 6 s to come back from the rotation it missed (session 6, T6-6: 10.7° RMSE where
    2.8° without). Online VQF starts as the quaternion filter does after a gap
    (:func:`_quaternion_pieces`): aligned to the accelerometer of the piece's first
    VQF_TAU_ACC_S in the gyro's frame (:func:`start_in_motion`), its bias σ the previous
    piece's grown over the gap (:func:`carried_sigma`, VQF's own random walk). A fresh VQF
    averaged its first samples from a level start and its σ restarted at 0.5 deg/s: simulated
    flights (60 s, --gaps 20, seeds 1–3) 3.62/3.75/3.68° of inclination RMSE against 2.92/2.25/
    2.14° gap-free (the quaternion filter 2.96/2.47/2.84°); now 2.96/2.48/2.80°. (Offline VQF
    looks both ways: a fresh one re-aligns well.)"""
    n = len(t)
    q, bq, rest, sig = np.empty((n, 4)), np.empty((n, 3)), np.zeros(n, bool), np.empty(n)
    inner = np.empty((n, 3))
    carried = np.zeros(3)
    walk = bias_random_walk_rad_s(VQF_BIAS_SIGMA_MOTION_DPS, VQF_BIAS_FORGETTING_S)
    for p in pieces:
        k = p.start
        if k:
            carried = bq[k - 1].copy()
        if p.stop - k < 2:  # VQF needs two samples for its period: the tilt, the bias held
            q[p], inner[p], sig[p] = tilt_quaternion(a[p]), 0.0, sig[k - 1]
            bq[p] = carried
            hold_heading(q[p], yaw_rad(q[k - 1]))
            continue
        acc0 = sigma0 = None
        if k and not offline:
            acc0 = start_in_motion(g[p] - (b + carried), a[p], t[p], VQF_TAU_ACC_S)
            sigma0 = float(carried_sigma(np.full(3, sig[k - 1]), float(t[k] - t[k - 1]),
                                         walk).max())
        q[p], inner[p], rest[p], sig[p] = vqf_run(g[p], a[p], t[p], offline=offline,
                                                   bias=b + carried, acc0=acc0,
                                                   bias_sigma_rad_s=sigma0)
        bq[p] = inner[p] + carried
        if k:
            hold_heading(q[p], yaw_rad(q[k - 1]))
    return q, bq, rest, sig if sigma_rows is None else sig[sigma_rows], inner


def _smooth_pieces(g: np.ndarray, a: np.ndarray, t: np.ndarray, fs: float,
                   settings: SmootherSettings, temp: np.ndarray | None, pieces: list[slice]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smoother of each gap-free piece alone (the rotation across a gap links nothing),
    its attitude, bias and σ (N×4, N×3, N×3): a piece after a gap starts from the bias at the
    previous piece's end, removed from its gyro, with that bias's σ grown over the gap
    (:func:`carried_sigma`) as its prior — a gyro bias does not change across a dropout, and a
    piece without a rest learnt none from a prior at zero (session 6, T6-6: 2.3° → 17.5° on the
    sample flight with one 0.5 s hole); its heading held across the gap (:func:`hold_heading`)."""
    n = len(t)
    q, bq, sigma = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
    qs = settings.bias
    walk = bias_random_walk_rad_s(qs.bias_sigma_motion_dps, qs.bias_forgetting_s)
    last = -1  # the last row whose bias is known (σ finite)
    for p in pieces:
        k = p.start
        gp, s_p, b_c = g[p], settings, None
        # a piece too short to estimate a bias (under 3 samples: σ infinite, nothing learnt;
        # PX4's sample_log_small has one sample before a 0.16 s gap) hands over nothing: the
        # next starts from the bias before it, its σ grown since (a flight with 60 dropouts
        # lost the board's 15 deg/s there: 15–40° over the next 12 s), or from its own prior
        # when there is none, as the first does (fuse merges pieces under
        # SMOOTH_PIECE_MIN_ROWS into a neighbour before they get here)
        if last >= 0:
            b_c = bq[last]
            s_c = carried_sigma(sigma[last], float(t[k] - t[last]), walk)
            gp = gp - b_c
            s_p = replace(settings, bias=replace(qs, bias_sigma_init_dps=math.degrees(
                float(s_c.max()))))
        q[p], bq[p], sigma[p] = smooth(gp, a[p], t[p], fs, s_p, with_sigma=True,
                                       temp=None if temp is None else temp[p])
        if b_c is not None:
            bq[p] += b_c
        if np.all(np.isfinite(sigma[p.stop - 1])):
            last = p.stop - 1
        if k:
            hold_heading(q[p], yaw_rad(q[k - 1]))
    return q, bq, sigma


UNCALIBRATED_BIAS_DPS = 20.0
"""The MPU-6050's zero-rate output tolerance, deg/s (datasheet: ±20 deg/s): the gyro bias of a
board nobody calibrated is anywhere within it."""


def quaternion_settings(data: ImuData, tau_s: float = METHOD_QUATERNION.tau_s,
                        gravity_mps2: float = mpu6050.G0, notes: list[str] | None = None
                        ) -> QuaternionFilterSettings:
    """The `quaternion` method's filter settings for ``data``'s samples: METHOD_QUATERNION at
    ``tau_s`` and ``gravity_mps2``, its tilt anchors and bias temperature bound as the
    calibration applied to them leaves them (:func:`imucal.filter_settings.after_calibration`;
    ``notes`` gets what it says). The live attitude takes its settings from the same module
    (:meth:`imucal.live.attitude.LiveAttitude.for_data`, ``for_calibration``), so that the two
    agree on calibrated samples too (docs/live-view.md)."""
    return filter_settings.quaternion_settings(CalibrationApplied.of(data), tau_s, gravity_mps2,
                                               [] if notes is None else notes)


def _after_tempcal(data: ImuData, qs: QuaternionFilterSettings, notes: list[str]
                   ) -> QuaternionFilterSettings:
    """``qs`` as the calibration applied to ``data`` leaves it
    (:func:`imucal.filter_settings.after_calibration`)."""
    return after_calibration(qs, CalibrationApplied.of(data), notes)


def _rest_bias(data: ImuData, notes: list[str], rest_sigma: np.ndarray
               ) -> tuple[np.ndarray | None, float, np.ndarray | None]:
    """The quaternion filter's and the smoother's starting bias and gravity: when the
    recording does not start still (they align themselves on a still start), the mean gyro of
    its first rest (:func:`first_rest`, anywhere in the recording), removed before they run
    (their own estimates then start near the truth), else None; the norm of the
    accelerometer's mean at that rest (the nominal g0 without one); the rest's mean gyro (None
    without a rest). Without a rest holding one rate (:func:`first_rest` ``strict``) the
    first that :func:`rest_mask` passes is taken, a slow turn maybe, and ``rest_sigma`` (3,
    zeros on entry) is set to its rate's spread, by which the bias σ is widened
    (:func:`_widen`; session 4 T8: a 1 deg/s turn taken for rest put z 0.86 deg/s off with a σ
    of 0.47).

    Both start from a prior of zero ± 0.5 deg/s unless the recording starts still, and judge
    what they see by it: their rest gate refuses a rest whose rate is far from the estimate,
    and a rate about the vertical that is the uncorrected bias (an uncalibrated MPU-6050's is
    up to ±20 deg/s) looks like a turn. So a recording that starts in motion gave 68° and 42°
    of inclination RMSE (the shipped flight without its first 10 s, docs/conventions.md §2's
    inclination error), and the smoother's backward pass, which starts at the recording's
    end, took the shipped flight's still start for a coordinated turn (6° off there). Their
    turn detector compares the accelerometer's norm with the gravity seen at rest, g0 until
    they have seen one: an uncalibrated accelerometer reads up to ≈ 1 m/s² more (the shipped
    flight's 10.85 m/s²), so until a rest every yaw rate above 5 deg/s was a turn (the
    smoother's backward pass left out the shipped flight's last 5 s: 3.0–4.0° there against
    1.4–2.7°)."""
    found = first_rest(data.gyro, data.accel, data.t, data.rate_hz, search_s=math.inf,
                       strict=True)
    quasi = found is None
    if quasi:  # no stretch holding one rate: the steadiest-looking one, its spread its σ
        found = first_rest(data.gyro, data.accel, data.t, data.rate_hz, search_s=math.inf)
    if found is None:
        return None, mpu6050.G0, None
    i, j = found
    g_rest = float(np.linalg.norm(data.accel[i:j].mean(axis=0)))
    b = data.gyro[i:j].mean(axis=0)
    if still_start(data.gyro, data.accel, data.rate_hz, 1.0) is not None:
        return None, g_rest, b
    if quasi:
        spread = data.gyro[i:j].std(axis=0)
        rest_sigma[:] = spread
        notes.append(f"no rest holding one rate: the gyro bias of the steadiest stretch (t = "
                     f"{data.t[i]:.1f} … {data.t[j - 1]:.1f} s, its rate moving by "
                     f"{np.round(np.degrees(spread), 3).tolist()} deg/s rms: a slow turn, maybe) "
                     f"removed before the filter, which estimates what is left: "
                     f"{np.round(np.degrees(b), 4).tolist()} deg/s; the bias σ includes that "
                     "spread")
        return b, g_rest, b
    notes.append(f"gyro bias of the first rest (t = {data.t[i]:.1f} … {data.t[j - 1]:.1f} s) "
                 f"removed before the filter, which estimates what is left: "
                 f"{np.round(np.degrees(b), 4).tolist()} deg/s")
    return b, g_rest, b


def _with_rest_bias(r: FuseResult, data: ImuData, b_rest: np.ndarray | None,
                    rest_seen: bool, rest_sigma: np.ndarray | None = None) -> FuseResult:
    """The result of a method run on the gyro less ``b_rest`` (:func:`_rest_bias`): the bias
    removed added back to its estimate. Without a rest (``rest_seen`` False: none found, nor
    by the method itself) the estimate is the method's own from motion, which starts at zero
    within a prior far narrower than the sensor's bias: a warning says so, and its σ is
    widened by the bias a board may have (:data:`UNCALIBRATED_BIAS_DPS`, or
    :data:`CALIBRATED_BIAS_LIMIT_DPS` after --calibration or for a flight log, whose flight stack
    calibrates its IMU; uniform within ±, σ = bound/√3)."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    if b_rest is not None:
        if r.bias is not None:
            r.bias += b_rest
        if r.bias_sigma is not None and rest_sigma is not None and np.any(rest_sigma):
            # the bias removed is uncertain by its stretch's spread (not a rest: _rest_bias)
            np.sqrt(np.square(r.bias_sigma) + np.square(rest_sigma), out=r.bias_sigma)
        return r
    if rest_seen:
        return r
    calibrated = CALIBRATION_APPLIED in data.notes
    flight_log = data.log_info is not None  # its flight stack calibrates the IMU (T10-4)
    bound = CALIBRATED_BIAS_LIMIT_DPS if calibrated or flight_log else UNCALIBRATED_BIAS_DPS
    if r.bias_sigma is not None:
        np.sqrt(np.square(r.bias_sigma) + math.radians(bound) ** 2 / 3.0, out=r.bias_sigma)
    if flight_log:
        what = "a flight log's IMU, calibrated by its flight stack, may still be up to"
        fix = "record ≥ 1 s still (on the ground before take-off)"
    else:
        what = "after --calibration a board's bias is still up to" if calibrated else \
            "an uncalibrated MPU-6050's is up to"
        fix = "calibrate the gyro (imucal calibrate, then --calibration cal.json) or record ≥ 1 s still"
    r.warnings.append(
        f"{r.method}: no rest in the recording to learn the gyro bias from (≥ 1 s still): its "
        f"bias estimate comes from motion alone, from zero, and {what} ±{bound:g} deg/s, so "
        f"roll and pitch may be far off{' (its σ says so)' if r.bias_sigma is not None else ''}"
        f"; {fix}")
    return r


def _quaternion_rows(g: np.ndarray, a: np.ndarray, t: np.ndarray, q0: np.ndarray,
                     qs: QuaternionFilterSettings, b0: np.ndarray | None,
                     b0_sigma: np.ndarray | None, temp: np.ndarray | None, rows: np.ndarray,
                     acc0: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The quaternion filter's attitude (N×4), its bias and σ at ``rows`` only, and whether it
    saw a rest, run a block at a time (:func:`filter_blocks`: the whole run's values)."""
    q = np.empty((len(t), 4))
    bias = np.empty((len(rows), 3))
    sigma = np.empty((len(rows), 3))
    rested = False
    for a0, z, r in filter_blocks(g, a, t, q0, qs, b0=b0, b0_sigma=b0_sigma, temp=temp,
                                  acc0=acc0):
        q[a0:z] = r.q
        i, j = np.searchsorted(rows, [a0, z])
        bias[i:j] = r.bias[rows[i:j] - a0]
        sigma[i:j] = r.bias_sigma[rows[i:j] - a0]
        rested = rested or bool(r.rest.any())
    return q, bias, sigma, rested


def gap_pieces(t: np.ndarray, cap_s: float) -> list[slice]:
    """The runs of samples between the gaps longer than ``cap_s`` (one slice when none)."""
    edges = [0, *gap_starts(t, cap_s).tolist(), len(t)]
    return [slice(a, z) for a, z in zip(edges[:-1], edges[1:], strict=True) if z > a]


SMOOTH_PIECE_MIN_ROWS = 2
"""A piece between two gaps with fewer samples than this is too short to smooth alone: its
smoother has no data for its covariance (NaN σ, carried into the next piece's prior: session
6, T6-18, an internal error on PX4's sample_log_small, whose first sample is followed by a
161 ms gap). Two, not more: a lossy link keeping 3 samples of every 20 is 3-sample pieces,
and merged (at 10) into one it stepped over every gap: the smoother 5.06° → 65.3° on such a
flight; smoothed apart, each re-aligned and handed its bias, 5.06° again. A 2-sample piece
(σ infinite: it hands nothing on) before a 15 s gap merged stepped over it: 2.93° → 5.85°."""


def merge_short_pieces(pieces: list[slice], min_rows: int) -> list[slice]:
    """``pieces`` (:func:`gap_pieces`) with each one shorter than ``min_rows`` samples merged
    into the piece before it (the first into the one after it), the method then stepping over
    the gap between them as it does without pieces (:func:`step_cap`); one piece when all are
    short."""
    out: list[slice] = []
    for p in pieces:
        if out and (p.stop - p.start < min_rows or out[-1].stop - out[-1].start < min_rows):
            out[-1] = slice(out[-1].start, p.stop)  # a short one joins its neighbour
        else:
            out.append(p)
    return out


def _calibration_check(data: ImuData, b: np.ndarray | None) -> list[str]:
    """:func:`calibrated_bias_warning` for the methods that remove no pre-flight bias: the
    first rest's bias ``b`` (when the data are calibrated and have a rest)."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    if CALIBRATION_APPLIED not in data.notes:
        return []
    w = None if b is None else calibrated_bias_warning(data, b)
    return [w] if w else []


# ------------------------------------------------------------------------------ evaluation
def reference_on(data: ImuData, t_ref: np.ndarray | None = None, q_ref: np.ndarray | None = None,
                 name: str = "the reference", messages: list[str] | None = None):
    """Ground truth at the data's samples: the session's own, or a reference CSV interpolated
    (slerp) onto the sample times (its clock chosen by :func:`reference_clock`, which says so
    in ``messages``). Returns N×4 with NaN rows where unknown, or None."""
    if t_ref is None:
        return data.truth_q
    t = data.t
    check_reference_time_unit(data, t_ref, name)
    t_ref = reference_clock(data, np.asarray(t_ref, float), name, messages)
    q_ref = np.asarray(q_ref, float)
    i = np.clip(np.searchsorted(t_ref, t) - 1, 0, len(t_ref) - 2)
    span = t_ref[i + 1] - t_ref[i]
    s = np.clip((t - t_ref[i]) / np.where(span > 0, span, 1), 0, 1)
    q = quat.slerp(q_ref[i], q_ref[i + 1], s)
    outside = (t < t_ref[0] - 1e-9) | (t > t_ref[-1] + 1e-9)
    q[outside] = np.nan
    return q


REFERENCE_CLOCK_MARGIN = 0.1
"""The input's own clock is taken for a reference CSV only when the reference's times cover at
least this fraction of the samples more on that clock than as seconds from the first sample."""

REFERENCE_CLOCK_SLACK_S = 0.1
"""An input whose own clock starts within this of 0 is read as starting at 0: the two readings
of a reference then differ by less than a slow attitude changes (no clock note)."""


def _within(t: np.ndarray, t_ref: np.ndarray) -> float:
    """The fraction of the times ``t`` inside the reference's time range."""
    return float(((t >= t_ref[0] - 1e-9) & (t <= t_ref[-1] + 1e-9)).mean()) if len(t) else 0.0


def reference_clock(data: ImuData, t_ref: np.ndarray, name: str,
                    messages: list[str] | None = None) -> np.ndarray:
    """A reference's t on the data's (seconds from the first sample, docs/conventions.md §3.2).

    The documented convention is the default: t is seconds from the input's first sample. Only
    for an input whose own clock does not start at 0 (a CSV, ``data.t0_s``; its t is re-zeroed)
    is the reference read on that clock instead, and only when it fits it clearly better: its
    times cover at least :data:`REFERENCE_CLOCK_MARGIN` more of the samples that way (a
    reference in seconds from the first sample that lies within the recording covers at least
    as much on the convention as on any shifted clock, so this needs times the convention
    cannot place). Both outcomes of a choice between overlapping readings are said in
    ``messages``: the own clock taken, or the convention kept when the own clock would cover
    as much (a tie: the fix named). Scoring a same-clock reference 10 s out of phase gave 41°
    where it was 2.2° (session 4, T9); guessing by overlap alone read a 0-based partial
    reference 5 s out of phase (34.3° instead of 2.9°, T19)."""
    t0 = float(data.t0_s)
    if abs(t0) < REFERENCE_CLOCK_SLACK_S or len(t_ref) < 2 or not data.n:
        return t_ref
    zeroed, own = _within(data.t, t_ref), _within(data.t + t0, t_ref)
    end = t0 + float(data.t[-1])
    note = messages.append if messages is not None else (lambda _m: None)
    if own >= zeroed + REFERENCE_CLOCK_MARGIN:
        note(f"{name}: its t is read on {data.name}'s own clock (t = {clock_text(t0)} … "
             f"{clock_text(end)} s, so {clock_text(t0)} s is taken off), not as seconds from "
             f"its first sample: the samples within its times are {100 * own:.1f} % that way, "
             f"{100 * zeroed:.1f} % as seconds from the first sample (docs/conventions.md "
             "§3.2); if its t is seconds from the first sample, drop its rows after t = "
             f"{clock_text(float(data.t[-1]))} s")
        return t_ref - t0
    if own > 0 and zeroed > 0 and own > zeroed - REFERENCE_CLOCK_MARGIN:
        note(f"{name}: its t is read as seconds from {data.name}'s first sample (the documented "
             f"convention, docs/conventions.md §3.2), though {data.name}'s own clock starts at "
             f"{clock_text(t0)} s and would fit it about as well ({100 * own:.1f} % of the samples "
             f"within its times against {100 * zeroed:.1f} %); if its t is on that clock, "
             f"subtract {clock_text(t0)} from it")
    return t_ref


def clock_text(t_s: float) -> str:
    """A time on an input's own clock for a message: to the µs, trailing zeros dropped, so
    that start, end and offset of a clock in Unix seconds (1.7e9) stay apart (T9-22:
    ``%g`` printed "1.7e+09 … 1.7e+09 s, so 1.7e+09 s is taken off")."""
    text = f"{t_s:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


REFERENCE_UNIT_RATIO = 100.0
"""A reference lasting this many times the session, at under 1/this of its rate, has t in
other units than seconds (milliseconds: 1000×)."""


def check_reference_time_unit(data: ImuData, t_ref: np.ndarray, name: str) -> None:
    """Refuse a reference (or attitude) CSV whose t is not in seconds: one in milliseconds
    lasts 1000× the session at a 1000th of its rate, covers it completely, and would score the
    whole session against its first milliseconds without a word. A long reference at its own
    full rate (motion capture around a short IMU recording) passes."""
    if data.n < 2 or len(t_ref) < 2:
        return
    span, ref_span = float(data.t[-1] - data.t[0]), float(t_ref[-1] - t_ref[0])
    ref_rate = (len(t_ref) - 1) / ref_span if ref_span > 0 else math.inf
    if span > 0 and ref_span > REFERENCE_UNIT_RATIO * span and \
            ref_rate * REFERENCE_UNIT_RATIO < data.rate_hz:
        raise ImucalError(
            f"{name}: its t spans {t_ref[0]:.6g} … {t_ref[-1]:.6g} at {ref_rate:.3g} rows "
            f"per unit, against the session's {data.t[0]:.6g} … {data.t[-1]:.6g} s at "
            f"{data.rate_hz:.4g} Hz: t must be in seconds — if it is in milliseconds, divide "
            "it by 1000 (microseconds: by 10⁶)")


REFERENCE_COVERAGE_WARN = 0.9
"""A reference that knows the attitude at fewer than this fraction of the session's samples is
scored with a warning: the RMSE is over the covered part only (a reference with marker
dropouts, as optical truth has, stays above it)."""


def reference_coverage_warning(data: ImuData, q_ref: np.ndarray, name: str,
                               unknown_rows: bool = False) -> str | None:
    """A warning naming the fraction of the session's samples the reference (N×4, NaN rows where
    unknown) covers, when below :data:`REFERENCE_COVERAGE_WARN` — or whenever it misses any
    with ``unknown_rows`` (a reference CSV with rows of unknown attitude, a tracker's
    dropouts); an ImucalError when it covers none (nothing to score: a time base in other
    units, or another session's file)."""
    ok = np.all(np.isfinite(q_ref), axis=1)
    frac = float(ok.mean()) if len(ok) else 0.0
    if frac >= REFERENCE_COVERAGE_WARN and not (unknown_rows and 0 < frac < 1):
        return None
    if not ok.any():
        own = f" or on the input's own clock (t = {clock_text(data.t0_s)} … " \
            f"{clock_text(data.t0_s + (data.t[-1] if data.n else 0.0))} s)" if data.t0_s else ""
        raise ImucalError(f"{name}: no sample of the session lies within its times; its t must "
                          "be seconds from the session's first sample (t = 0 … "
                          f"{data.t[-1] if data.n else 0.0:.1f} s){own}")
    idx = np.flatnonzero(ok)
    if unknown_rows:
        return (f"{name} knows the attitude at {100 * frac:.1f} % of the session's samples "
                f"(t = {data.t[idx[0]]:.1f} … {data.t[idx[-1]]:.1f} s of 0 … {data.t[-1]:.1f} s, "
                "less its unknown rows): the inclination RMSE is over those samples only")
    return (f"{name} covers {100 * frac:.1f} % of the session (t = {data.t[idx[0]]:.1f} … "
            f"{data.t[idx[-1]]:.1f} s of 0 … {data.t[-1]:.1f} s): the inclination RMSE is over "
            "that part only")


def attitude_on(data: ImuData, t_att: np.ndarray, q_att: np.ndarray, name: str) -> FuseResult:
    """An attitude computed elsewhere (an attitude CSV) on the data's samples (slerp); refused
    when its times do not cover the data's."""
    q = reference_on(data, t_att, q_att, name)
    if q is None or np.isnan(q).any():  # the spans and the fix named (session 6 T6-9)
        raise ImucalError(
            f"{name}: its times do not cover {data.shown}'s: it covers {float(t_att[0]):.1f} … "
            f"{float(t_att[-1]):.1f} s of 0 … {data.duration_s:.1f} s"
            + (" (with rows of no attitude)" if np.isnan(q_att).any() else "")
            + f"; write it with `imucal fuse {data.shown} -o {name}`")
    return FuseResult("attitude file", q, None)


def inclination_errors_deg(q: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    return np.degrees(quat.inclination_error(q, q_true))


def inclination_rmse_deg(q: np.ndarray, q_true: np.ndarray, mask: np.ndarray | None = None):
    """RMS of the inclination error (degrees) over the rows where the truth is known (and
    ``mask``), or None when there are none.

    The errors are made :data:`quaternion.BLOCK` rows at a time and their squares summed as
    numpy sums the whole (:func:`block_sum.pairwise_sum`), so the result is that of
    ``sqrt(mean(e²))`` over the whole arrays to the bit, without their N×4 copies and N×3
    temporaries (≈ 256 MB at 1.2 M samples; tester2-5 R5)."""
    ok = np.all(np.isfinite(q_true), axis=1)
    if mask is not None:
        ok &= mask
    m = int(np.count_nonzero(ok))
    if not m:
        return None
    rows = None if m == len(ok) else np.flatnonzero(ok)

    def squares(a: int, b: int) -> np.ndarray:
        r = slice(a, b) if rows is None else rows[a:b]
        e = inclination_errors_deg(q[r], q_true[r])
        return e * e

    return float(np.sqrt(block_sum.pairwise_sum(squares, m, quat.BLOCK) / m))


def inflight_drift(q: np.ndarray, gyro: np.ndarray, t: np.ndarray, window_s: float = 5.0,
                   max_points: int = 2000):
    """The thesis' in-flight gyro drift (§7): the gyro minus the body rates the estimated
    attitude implies (ω̂ = Log(q_{k−1}⁻¹ q_k)/dt, the exact form of γ̇, θ̇·cosγ …), averaged
    over ``window_s``; returns (t, drift N×3 rad/s) decimated to ≤ ``max_points``.

    Computed a chunk of whole windows at a time (every value is its row's or its window's own,
    so the result is that of the whole arrays at once, to the bit): the quaternion products'
    temporaries are a chunk's, not ≈ 300 B per sample (issue 19 item 5)."""
    dt = np.maximum(np.diff(t), 1e-9)
    tm = t[1:]
    rate = 1.0 / float(median(dt))
    w = max(1, int(round(window_s * rate)))
    n = len(dt)
    m = n // w
    if m == 0:
        return tm[:1], _drift_rows(q, gyro, dt, 0, n).mean(axis=0, keepdims=True)
    dd = np.empty((m, 3))
    per = max(2, (1 << 16) // w)
    a = 0
    while a < m:
        b = m if m - a < 2 * per else a + per  # never one window alone (numpy would drop the
        # length-1 axis, which may change its order of summation)
        dd[a:b] = _drift_rows(q, gyro, dt, a * w, b * w).reshape(b - a, w, 3).mean(axis=1)
        a = b
    tt = tm[: m * w].reshape(m, w).mean(axis=1)
    k = max(1, int(math.ceil(m / max_points)))
    return tt[::k], dd[::k]


def _drift_rows(q: np.ndarray, gyro: np.ndarray, dt: np.ndarray, a: int, b: int) -> np.ndarray:
    """Rows a … b−1 of the gyro minus the implied rates (row k: samples k and k+1)."""
    dq = quat.multiply(quat.conjugate(q[a:b]), q[a + 1:b + 1])
    return gyro[a + 1:b + 1] - quat.to_rotvec(dq) / dt[a:b, None]


# ------------------------------------------------------------------------------ sweeps
MAX_SWEEP_VALUES = 1000
"""A sweep runs the filter once per value: more than this is a typo (a step of 1e-9)."""


def parse_range(text: str) -> np.ndarray:
    """"start:stop:step" (inclusive stop) or a comma list; finite values, 1 to
    ``MAX_SWEEP_VALUES`` of them."""
    try:
        if ":" in text:
            a, b, c = (float(x) for x in text.split(":"))
            if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)) or c <= 0 \
                    or b < a:
                raise ValueError
            n = int(math.floor((b - a) / c + 1e-9)) + 1
            if n > MAX_SWEEP_VALUES:
                raise ImucalError(f"the range {text!r} has {n:,} values; at most "
                                  f"{MAX_SWEEP_VALUES} are swept (use a larger step)")
            return np.round(a + c * np.arange(n), 12)
        values = np.array([float(x) for x in text.split(",") if x.strip()])
        if not np.all(np.isfinite(values)):
            raise ValueError
    except ValueError:
        raise ImucalError(f"cannot read the range {text!r}: use start:stop:step (e.g. 0:1:0.05) "
                          "or a comma list of numbers") from None
    if len(values) == 0:
        raise ImucalError("the range is empty: give start:stop:step (e.g. 0:1:0.05) or a comma "
                          "list of numbers")
    if len(values) > MAX_SWEEP_VALUES:
        raise ImucalError(f"{len(values):,} values; at most {MAX_SWEEP_VALUES} are swept")
    return values


def quasi_static(data: ImuData, min_s: float = 0.5) -> np.ndarray:
    """Samples where the sensor is quasi-static (rest detector over 0.5 s windows: gyro within
    5 deg/s and accelerometer within 0.5 m/s² of the window means, both first averaged over
    50 ms so that motor vibration does not count as motion), in runs of ≥ ``min_s``."""
    if "numba" not in sys.modules:  # the same booleans vectorised, without numba or scipy
        return quasi_static_columns(lambda s, j: getattr(data, s)[:, j], data.n, data.rate_hz,
                                    min_s)
    from scipy.ndimage import uniform_filter1d  # the compiled kernels: numba already loaded

    w = max(1, int(round(0.05 * data.rate_hz)))
    # = rest_mask(averaged gyro, averaged accel, …), one sensor's average at a time: one
    # N×3 copy at the peak instead of two (issue 19 item 5)
    f = uniform_filter1d(data.gyro, w, axis=0, mode="nearest")
    steady = steady_samples(f, data.rate_hz, 0.5, math.radians(5.0))
    del f
    f = uniform_filter1d(data.accel, w, axis=0, mode="nearest")
    steady &= steady_samples(f, data.rate_hz, 0.5, 0.5)
    del f
    ok = rest_from_steady(steady, data.rate_hz, 0.5)
    del steady
    return _long_runs(ok, data.rate_hz, min_s)


def quasi_static_columns(column: Callable[[str, int], np.ndarray], n: int, rate_hz: float,
                         min_s: float = 0.5) -> np.ndarray:
    """:func:`quasi_static` by numpy (no numba or scipy: ≈ 170 MB and 1 s of imports for
    ``report -o x.csv``, issue 19 items 1 and 3; the same booleans, tests/test_attitude.py),
    of the columns ``column("gyro" | "accel", axis)`` (N float64 each) given one at a time:
    a session's counts converted a column at a time, 24 bytes per sample at the peak."""
    w = max(1, int(round(0.05 * rate_hz)))
    steady = steady_samples_numpy(lambda j: column("gyro", j), rate_hz, 0.5, math.radians(5.0),
                                  w)
    steady &= steady_samples_numpy(lambda j: column("accel", j), rate_hz, 0.5, 0.5, w)
    ok = rest_from_steady_numpy(steady, rate_hz, 0.5)
    del steady
    return _long_runs(ok, rate_hz, min_s)


def _long_runs(ok: np.ndarray, rate_hz: float, min_s: float) -> np.ndarray:
    """``ok`` in its runs of at least ``min_s``."""
    n = len(ok)
    m = max(1, int(round(min_s * rate_hz)))
    d = np.zeros(n + 1, np.int8)  # diff of [0, ok, 0]: the runs' starts (+1) and ends
    if n:  # (−1), one byte per sample instead of three int64 arrays (issue 19 item 5)
        d[0] = ok[0]
        np.subtract(ok[1:], ok[:-1], out=d[1:n], dtype=np.int8)
        d[n] = -int(ok[-1])
    out = np.zeros(n, bool)
    for s0, e0 in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        if e0 - s0 >= m:
            out[s0:e0] = True
    return out


def held_out(quasi: np.ndarray, rate_hz: float, guard_s: float = 1.0,
             score_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(held, scored): the accelerometer is held out from ``guard_s`` before each quasi-static
    interval to its end; the first ``score_s`` of each interval are scored."""
    held = np.zeros_like(quasi)
    scored = np.zeros_like(quasi)
    d = np.diff(np.concatenate([[0], quasi.astype(int), [0]]))
    g = int(round(guard_s * rate_hz))
    m = int(round(score_s * rate_hz))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        if a - g <= 0:
            continue
        held[a - g:b] = True
        scored[a:min(b, a + m)] = True
    return held, scored


def reference_free_score(data: ImuData, gain: float, held: np.ndarray,
                         scored: np.ndarray | None = None) -> float:
    """Complementary gain score without ground truth (degrees, lower is better).

    A cross-validation on the recording itself: the accelerometer is held out from a guard
    time before each quasi-static interval (the filter runs on the gyro alone there, gain 1),
    and the estimate at the interval's start is compared with the tilt of the low-passed
    accelerometer, which is a good reference only when the sensor is quasi-static. A gain too
    low carries the accelerometer's linear accelerations of the preceding motion into it; a
    gain too high lets the gyro drift."""
    scored = held if scored is None else scored
    from scipy.ndimage import uniform_filter1d

    from imucal.algo.attitude.tilt import tilt_angles

    b = initial_bias(data.gyro, data.accel, data.t, data.rate_hz)
    g = data.gyro - (b if b is not None else 0.0)
    gains = np.where(held, 1.0, gain)
    roll, pitch = complementary_masked(g, data.accel, data.t, gains, step_cap(data.rate_hz))
    w = max(3, int(round(0.25 * data.rate_hz)))
    r_a, p_a = tilt_angles(uniform_filter1d(data.accel, w, axis=0, mode="nearest"))
    if not scored.any():
        return float("nan")
    zero = np.zeros(int(scored.sum()))
    e = inclination_errors_deg(quat.from_euler(roll[scored], pitch[scored], zero),
                               quat.from_euler(r_a[scored], p_a[scored], zero))
    return float(np.sqrt(np.mean(e * e)))


@dataclass
class SweepResult:
    method: str
    parameter: str
    values: np.ndarray
    """Every value scored (grid and refinement), ascending."""
    scores: np.ndarray
    score_kind: str
    """"inclination_rmse_deg" (against truth) or "reference_free_deg"."""
    best: float
    equivalent_time_constant_s: np.ndarray | None
    """complementary: T = K·dt/(1 − K) of every value, s."""
    time_constants_s: np.ndarray | None = None
    """The time constant of every value (complementary T, compensation T, quaternion τ), s."""
    best_score: float = float("nan")
    best_time_constant_s: float = float("nan")
    refined: np.ndarray | None = None
    """True for the values the refinement added."""
    warnings: list[str] = field(default_factory=list)
    """What fuse warns for the method at the best value (the recording's: gaps, an attitude
    beyond its angle form; the fit's: no rest to learn the bias from), and a best value at the
    grid's edge."""


def _param_of_time_constant(method: str, tc: float, dt: float) -> float:
    return gain_for_time_constant(tc, dt) if method == "complementary" else tc


def _time_constant_of_param(method: str, v: float, dt: float) -> float:
    return equivalent_time_constant(v, dt) if method == "complementary" else v


def _refine(score, lo_s: float, hi_s: float, xatol_log: float = 0.005) -> None:
    """Brent's bounded minimisation of ``score`` (a function of the time constant, s) over
    log T in [lo_s, hi_s]; the points go into score's memo."""
    from scipy.optimize import minimize_scalar

    minimize_scalar(lambda u: score(math.exp(u)), bounds=(math.log(lo_s), math.log(hi_s)),
                    method="bounded", options={"xatol": xatol_log})


def sweep(data: ImuData, method: str, values: np.ndarray | None, q_true: np.ndarray | None,
          base: FuseSettings | None = None, refine: bool | None = None) -> SweepResult:
    """Score the method's parameter: complementary gain K, compensation time constant T,
    quaternion τ. ``values`` None: a log grid of the time constant
    (:data:`SWEEP_TIME_CONSTANTS_S`) refined around its minimum by Brent's method in log T,
    to 0.5 % of T, where the score is flat to far better than 1 % (``refine`` defaults to
    True then, to False for given values). ``base``: the method's other settings."""
    if method not in SWEEP_PARAMETERS:
        raise ImucalError("sweep works for complementary (gains), compensation (time "
                          "constants) and quaternion (tau)")
    field_name, param = SWEEP_PARAMETERS[method]
    base = base if base is not None else METHOD_DEFAULTS[method]
    if base.method != method:
        raise ImucalError(f"sweep {method}: the base settings are {base.method}'s")
    if isinstance(base, ComplementaryFuse) and base.time_constant_s is not None:
        base = replace(base, time_constant_s=None)
    dt = 1.0 / data.rate_hz
    if values is None:
        lo, hi, n = SWEEP_TIME_CONSTANTS_S[method]
        values = np.array([_param_of_time_constant(method, tc, dt)
                           for tc in np.geomspace(lo, hi, n)])
        refine = True if refine is None else refine
    values = np.asarray(values, float)
    grid_option = {"compensation": "--time-constants", "quaternion": "--taus"}.get(method)
    if grid_option is not None:  # named as the sweep's grid, not the single-run option
        for v in values:
            check_time_constant(float(v), grid_option)
    fit_warnings: dict[float, list[str]] = {}  # each fit's own (no rest, bias at its limit)
    if q_true is None:
        if method != "complementary":
            raise ImucalError("without ground truth (--reference, or a simulated session) only "
                              "the complementary gain has a reference-free score")
        held, scored = held_out(quasi_static(data), data.rate_hz)
        if scored.sum() < data.rate_hz:
            log = " (--reference log: the log's own attitude)" if data.log_info else ""
            raise ImucalError(f"{data.shown}: too few quasi-static intervals after motion "
                              f"for the reference-free score; give --reference{log}")

        def evaluate(v: float) -> float:
            return reference_free_score(data, v, held, scored)
        kind = "reference_free_deg"
    else:
        # plain Python while all the fits together stay within fuse's PLAIN_ROWS
        plain_rows = PLAIN_ROWS // (len(values) + 20)

        def evaluate(v: float) -> float:
            settings: Any = replace(cast(Any, base), **{field_name: v})
            fit = _fuse(data, settings, plain_rows)
            fit_warnings[v] = fit.warnings
            r = inclination_rmse_deg(fit.q, q_true)
            return float("nan") if r is None else r
        kind = "inclination_rmse_deg"
    memo: dict[float, float] = {}
    for v in values:
        memo[float(v)] = evaluate(float(v))
    grid = set(memo)
    scores = np.array([memo[float(v)] for v in values])
    if refine and np.isfinite(scores).any():
        tcs = np.array([_time_constant_of_param(method, v, dt) for v in values])
        order = np.argsort(tcs)
        i = int(np.nanargmin(scores[order]))
        finite = [j for j in order if math.isfinite(tcs[j]) and tcs[j] > 0]
        if len(finite) < 2:
            raise ImucalError("--refine needs at least two values with a finite time constant "
                              "to refine between; give more values or leave out --refine")
        k = finite.index(order[i]) if order[i] in finite else len(finite) - 1
        lo_tc, hi_tc = tcs[finite[max(k - 1, 0)]], tcs[finite[min(k + 1, len(finite) - 1)]]

        def score_tc(tc: float) -> float:
            v = _param_of_time_constant(method, tc, dt)
            if v not in memo:
                memo[v] = evaluate(v)
            return memo[v] if math.isfinite(memo[v]) else 1e9
        _refine(score_tc, lo_tc, hi_tc)
    vals = np.array(sorted(memo))
    score_arr = np.array([memo[v] for v in vals])
    i = int(np.nanargmin(score_arr))
    tcs = np.array([_time_constant_of_param(method, v, dt) for v in vals])
    etc = tcs if method == "complementary" else None
    warnings = [*fit_warnings.get(float(vals[i]), []), *input_warnings(data, base)]
    grid_vals = sorted(grid)
    if len(grid_vals) > 1 and float(vals[i]) in (grid_vals[0], grid_vals[-1]):
        edge = "first" if float(vals[i]) == grid_vals[0] else "last"
        warnings.append(f"the best value is the grid's {edge} ({vals[i]:g}): the optimum may lie "
                        f"beyond it; widen the grid ({grid_option or '--gains'})")
    return SweepResult(method, param, vals, score_arr, kind, float(vals[i]), etc, tcs,
                       float(score_arr[i]), float(tcs[i]),
                       np.array([v not in grid for v in vals]), warnings)
