"""`imucal fuse` / `imucal sweep` as library calls: attitude from a recording by one of the
methods, its accuracy against ground truth, and the in-flight gyro drift."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np

from imucal import mpu6050
from imucal._numba import plain_below
from imucal.algo import quaternion as quat
from imucal.algo.attitude.compensation import compensation, compensation_euler
from imucal.algo.attitude.complementary import (
    complementary,
    complementary_masked,
    equivalent_time_constant,
    step_cap,
)
from imucal.algo.attitude.gyro_integration import euler_kinematics, strapdown
from imucal.algo.attitude.offline_bias import (
    initial_bias,
    rest_from_steady,
    steady_samples,
    still_start,
)
from imucal.algo.attitude.quaternion_filter import (
    QuaternionFilterSettings,
    filter_blocks,
    run_quaternion_filter,
)
from imucal.algo.attitude.smoother import SmootherSettings, smooth
from imucal.algo.attitude.tilt import initial_attitude, tilt_quaternion
from imucal.algo.attitude.vqf_wrapper import vqf_attitude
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
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

YAW_NOTE = ("yaw comes from the gyro alone (6 axes have no heading reference) and drifts; "
            "roll and pitch are referenced to gravity")


@dataclass
class FuseResult:
    method: str
    q: np.ndarray
    bias: np.ndarray | None
    """Gyro bias estimate (N×3 or 3), rad/s, when the method estimates one (the gyro
    method's constant one: a read-only N×3 view of its 3 values)."""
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


CALIBRATED_BIAS_LIMIT_DPS = 5.0
"""The largest still gyro bias a calibrated MPU-6050 plausibly shows, deg/s: its bias moves by
about 1 deg/s from one power-up to the next and by at most ≈ 0.3 deg/s per °C away from the
calibration's temperature (datasheet: ZRO variation ±20 deg/s over −40…85 °C), so 5 deg/s
allows a board ≈ 10 °C off; an uncalibrated board's own bias is up to ±20 deg/s (datasheet
initial ZRO tolerance), so another board's calibration typically leaves ≈ 10 deg/s or more."""


def calibrated_bias_warning(data: ImuData, bias: np.ndarray) -> str | None:
    """A warning when ``data`` has a calibration applied (``--calibration``) and its still
    gyro bias ``bias`` (rad/s) is still beyond :data:`CALIBRATED_BIAS_LIMIT_DPS` on some
    axis: the calibration is probably another board's (or an old one)."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    worst = float(np.degrees(np.abs(bias)).max())
    if CALIBRATION_APPLIED not in data.notes or worst <= CALIBRATED_BIAS_LIMIT_DPS:
        return None
    return (f"after --calibration the still gyro bias is still {worst:.1f} deg/s (a calibrated "
            f"MPU-6050 keeps within ≈ {CALIBRATED_BIAS_LIMIT_DPS:g} deg/s): the calibration "
            "file is probably another board's, or this board's from long ago; calibrate this "
            "board (imucal calibrate) and give that file")


def _bias0(data: ImuData, initial: bool, notes: list[str],
           warnings: list[str] | None = None) -> np.ndarray:
    if not initial:
        return np.zeros(3)
    b = initial_bias(data.gyro, data.accel, data.t, data.rate_hz)
    if b is None:
        notes.append("the recording does not start still: no pre-flight gyro bias removed")
        return np.zeros(3)
    notes.append(f"pre-flight gyro bias removed: {np.round(np.degrees(b), 4).tolist()} deg/s")
    w = calibrated_bias_warning(data, b)
    if w and warnings is not None:
        warnings.append(w)
    return b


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


def _alignment_bias(data: ImuData, notes: list[str], seconds: float = 1.0):
    """The first ``seconds``' mean gyro and its 1σ (rad/s) when they are still (the filter
    starts from them), else (None, None)."""
    start = still_start(data.gyro, data.accel, data.rate_hz, seconds)
    if start is None:
        return None, None
    notes.append(f"initial alignment over the first {seconds:g} s (still)")
    return start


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
        b = _bias0(data, s.initial_bias, notes, warnings)
        q0 = initial_attitude(a, fs)
        # g − b a block at a time, the constant bias a read-only view (issue 19 item 5)
        q = euler_kinematics(g, t, q0, bias=b) if s.kinematics == "euler" else \
            strapdown(g, t, q0, bias=b)
        return FuseResult("gyro", q, np.broadcast_to(b, (len(t), 3)), notes, warnings=warnings)
    b = _bias0(data, s.initial_bias, notes, warnings)
    k = s.gain_at(fs)
    if s.time_constant_s is not None:
        notes.append(f"T = {s.time_constant_s:g} s is K = {k:.6g} at {fs:g} Hz")
    return FuseResult("complementary", complementary(g, a, t, k, bias=b,
                                                     max_dt=step_cap(fs)), None, notes,
                      warnings=warnings)


def gap_starts(t: np.ndarray, cap_s: float) -> np.ndarray:
    """The indices k of the samples that follow a gap longer than ``cap_s`` (t[k] − t[k−1] >
    cap_s), ascending; the time stamps are looked at a block at a time (no recording-sized
    temporary)."""
    found = []
    for s in range(0, max(len(t) - 1, 0), 1 << 20):
        found.append(np.flatnonzero(np.diff(t[s:s + (1 << 20) + 1]) > cap_s) + s + 1)
    return np.concatenate(found) if found else np.zeros(0, np.int64)


def gap_warning(data: ImuData) -> str | None:
    """A warning when the samples have a gap longer than :func:`step_cap` (a dropout, a
    paused log): the rotation across it is not measured. None without such gaps."""
    t, cap = data.t, step_cap(data.rate_hz)
    starts = gap_starts(t, cap)
    if not len(starts):
        return None
    gaps = t[starts] - t[starts - 1]
    j = int(np.argmax(gaps))
    return (f"{len(starts):,} gap(s) in the samples longer than {cap:g} s, the longest "
            f"{gaps[j]:.3g} s after t = {t[starts[j] - 1]:.1f} s: the rotation across a gap is "
            "not measured, so the attitude after it is uncertain (the gyro method extrapolates "
            "the last rate; the filters return to the accelerometer's tilt within their time "
            "constant)")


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
    for w in (gap_warning(data), euler_form_warning(data, s)):
        if w is not None:
            result.warnings.append(w)
    if data.rate_hz < mpu6050.MIN_RATE_HZ:
        result.warnings.append(
            f"the samples come at {data.rate_hz:.3g} Hz, below the slowest an MPU-6050 runs "
            f"({mpu6050.MIN_RATE_HZ:.1f} Hz): a source logged this slowly (a flight log's "
            "decimated topic) misses most of the motion, so the attitude is a rough sketch; "
            "pick the log's full-rate IMU source (`imucal info` lists them)")
    return result


def _fuse(data: ImuData, s: FuseSettings, plain_rows: int,
          bias_rows: np.ndarray | None = None) -> FuseResult:
    """:func:`fuse`, the simple methods as plain Python up to ``plain_rows`` samples."""
    if not isinstance(s, FUSE_TYPES):
        raise ImucalError(f"fuse settings must be one of {', '.join(t.__name__ for t in FUSE_TYPES)}"
                          f", not {type(s).__name__}")
    g, a, t, fs = data.gyro, data.accel, data.t, data.rate_hz
    if len(data.gaps) and s.method in ("vqf", "vqf-offline", "smoother", "compensation"):
        notes = [f"{data.dropped} dropped samples: the filters step over the gaps"]
    else:
        notes = []
    if isinstance(s, (AccelFuse, GyroFuse, ComplementaryFuse)):
        with plain_below(plain_rows):
            return _simple(data, s, notes)
    warnings: list[str] = []
    if isinstance(s, CompensationFuse):
        b = _bias0(data, s.initial_bias, notes, warnings)
        if s.form == "vector":  # gyro − b a block at a time (memory, issue 19 item 5)
            q = compensation(g, a, t, fs, s.order, s.time_constant_s, bias=b)
        else:
            q = compensation_euler(g, a, t, fs, s.order, s.time_constant_s, bias=b)
        return FuseResult("compensation", q, None, notes, warnings=warnings)
    if isinstance(s, QuaternionFuse):
        b0, b0_sigma = _alignment_bias(data, notes)
        q0, qs = initial_attitude(a, fs), QuaternionFilterSettings(tau_s=s.tau_s)
        if bias_rows is None:
            r = run_quaternion_filter(g, a, t, q0, qs, b0=b0, b0_sigma=b0_sigma, temp=data.temp)
            return FuseResult("quaternion", r.q, r.bias, notes, r.bias_sigma,
                              _calibration_check(data))
        q, bq, sigma = _quaternion_rows(g, a, t, q0, qs, b0, b0_sigma, data.temp, bias_rows)
        return FuseResult("quaternion", q, bq, notes, sigma, _calibration_check(data),
                          bias_rows=bias_rows)
    if isinstance(s, VqfFuse):
        b = _bias0(data, s.initial_bias, notes, warnings)
        q, bq = vqf_attitude(g, a, t, offline=s.offline, bias=b)  # (no N×3 g − b)
        warnings += _at_limit_warnings(s.method, bq, math.radians(VQF_BIAS_CLIP_DPS))
        if bias_rows is not None:
            return FuseResult(s.method, q, bq[bias_rows] + b, notes, warnings=warnings,
                              bias_rows=bias_rows)
        return FuseResult(s.method, q, np.add(bq, b, out=bq), notes, warnings=warnings)
    settings = SmootherSettings(tau_s=s.tau_s)
    pieces = gap_pieces(t, step_cap(fs))
    if len(pieces) == 1:
        q, bq, sigma = smooth(g, a, t, fs, settings, with_sigma=True, temp=data.temp)
    else:  # each gap-free piece alone: the rotation across a gap links nothing
        parts = [smooth(g[p], a[p], t[p], fs, settings, with_sigma=True,
                        temp=None if data.temp is None else data.temp[p]) for p in pieces]
        q, bq, sigma = (np.concatenate([part[i] for part in parts]) for i in range(3))
        notes.append(f"smoothed in {len(pieces)} pieces between the gaps longer than "
                     f"{step_cap(fs):g} s")
    if bias_rows is not None:
        bq, sigma = bq[bias_rows], sigma[bias_rows]
    return FuseResult("smoother", q, bq, notes, sigma, _calibration_check(data),
                      bias_rows=bias_rows)


def _quaternion_rows(g: np.ndarray, a: np.ndarray, t: np.ndarray, q0: np.ndarray,
                     qs: QuaternionFilterSettings, b0: np.ndarray | None,
                     b0_sigma: np.ndarray | None, temp: np.ndarray | None, rows: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quaternion filter's attitude (N×4), and its bias and σ at ``rows`` only, run a
    block at a time (:func:`filter_blocks`: the whole run's values)."""
    q = np.empty((len(t), 4))
    bias = np.empty((len(rows), 3))
    sigma = np.empty((len(rows), 3))
    for a0, z, r in filter_blocks(g, a, t, q0, qs, b0=b0, b0_sigma=b0_sigma, temp=temp):
        q[a0:z] = r.q
        i, j = np.searchsorted(rows, [a0, z])
        bias[i:j] = r.bias[rows[i:j] - a0]
        sigma[i:j] = r.bias_sigma[rows[i:j] - a0]
    return q, bias, sigma


def gap_pieces(t: np.ndarray, cap_s: float) -> list[slice]:
    """The runs of samples between the gaps longer than ``cap_s`` (one slice when none)."""
    edges = [0, *gap_starts(t, cap_s).tolist(), len(t)]
    return [slice(a, z) for a, z in zip(edges[:-1], edges[1:], strict=True) if z > a]


def _calibration_check(data: ImuData) -> list[str]:
    """:func:`calibrated_bias_warning` for the methods that remove no pre-flight bias: the
    still start's bias (when the data are calibrated and start still)."""
    from imucal.io.calibration_file import CALIBRATION_APPLIED

    if CALIBRATION_APPLIED not in data.notes:
        return []
    b = initial_bias(data.gyro, data.accel, data.t, data.rate_hz)
    w = None if b is None else calibrated_bias_warning(data, b)
    return [w] if w else []


# ------------------------------------------------------------------------------ evaluation
def reference_on(data: ImuData, t_ref: np.ndarray | None = None, q_ref: np.ndarray | None = None,
                 name: str = "the reference"):
    """Ground truth at the data's samples: the session's own, or a reference CSV interpolated
    (slerp) onto the sample times. Returns N×4 with NaN rows where unknown, or None."""
    if t_ref is None:
        return data.truth_q
    t = data.t
    check_reference_time_unit(data, t_ref, name)
    q_ref = np.asarray(q_ref, float)
    i = np.clip(np.searchsorted(t_ref, t) - 1, 0, len(t_ref) - 2)
    span = t_ref[i + 1] - t_ref[i]
    s = np.clip((t - t_ref[i]) / np.where(span > 0, span, 1), 0, 1)
    q = quat.slerp(q_ref[i], q_ref[i + 1], s)
    outside = (t < t_ref[0] - 1e-9) | (t > t_ref[-1] + 1e-9)
    q[outside] = np.nan
    return q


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


def reference_coverage_warning(data: ImuData, q_ref: np.ndarray, name: str) -> str | None:
    """A warning naming the fraction of the session's samples the reference (N×4, NaN rows where
    unknown) covers, when below :data:`REFERENCE_COVERAGE_WARN`; an ImucalError when it covers
    none (nothing to score: a time base in other units, or another session's file)."""
    ok = np.all(np.isfinite(q_ref), axis=1)
    frac = float(ok.mean()) if len(ok) else 0.0
    if frac >= REFERENCE_COVERAGE_WARN:
        return None
    if not ok.any():
        raise ImucalError(f"{name}: no sample of the session lies within its times; its t must "
                          "be seconds from the session's first sample (t = 0 … "
                          f"{data.t[-1] if data.n else 0.0:.1f} s)")
    idx = np.flatnonzero(ok)
    return (f"{name} covers {100 * frac:.1f} % of the session (t = {data.t[idx[0]]:.1f} … "
            f"{data.t[idx[-1]]:.1f} s of 0 … {data.t[-1]:.1f} s): the inclination RMSE is over "
            "that part only")


def attitude_on(data: ImuData, t_att: np.ndarray, q_att: np.ndarray, name: str) -> FuseResult:
    """An attitude computed elsewhere (an attitude CSV) on the data's samples (slerp); refused
    when its times do not cover the data's."""
    q = reference_on(data, t_att, q_att, name)
    if q is None or np.isnan(q).any():
        raise ImucalError(f"{name}: its times do not cover the session's")
    return FuseResult("attitude file", q, None)


def inclination_errors_deg(q: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    return np.degrees(quat.inclination_error(q, q_true))


def inclination_rmse_deg(q: np.ndarray, q_true: np.ndarray, mask: np.ndarray | None = None):
    ok = np.all(np.isfinite(q_true), axis=1)
    if mask is not None:
        ok &= mask
    if not ok.any():
        return None
    e = inclination_errors_deg(q[ok], q_true[ok])
    return float(np.sqrt(np.mean(e * e)))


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
    rate = 1.0 / float(np.median(dt))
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
    from scipy.ndimage import uniform_filter1d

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
    m = max(1, int(round(min_s * data.rate_hz)))
    d = np.zeros(data.n + 1, np.int8)  # diff of [0, ok, 0]: the runs' starts (+1) and ends
    if data.n:  # (−1), one byte per sample instead of three int64 arrays (issue 19 item 5)
        d[0] = ok[0]
        np.subtract(ok[1:], ok[:-1], out=d[1:data.n], dtype=np.int8)
        d[data.n] = -int(ok[-1])
    out = np.zeros(data.n, bool)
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
    if q_true is None:
        if method != "complementary":
            raise ImucalError("without ground truth (--reference, or a simulated session) only "
                              "the complementary gain has a reference-free score")
        held, scored = held_out(quasi_static(data), data.rate_hz)
        if scored.sum() < data.rate_hz:
            log = " (--reference log: the log's own attitude)" if data.log_info else ""
            raise ImucalError("too few quasi-static intervals after motion for the "
                              f"reference-free score; give --reference{log}")

        def evaluate(v: float) -> float:
            return reference_free_score(data, v, held, scored)
        kind = "reference_free_deg"
    else:
        # plain Python while all the fits together stay within fuse's PLAIN_ROWS
        plain_rows = PLAIN_ROWS // (len(values) + 20)

        def evaluate(v: float) -> float:
            settings: Any = replace(cast(Any, base), **{field_name: v})
            r = inclination_rmse_deg(_fuse(data, settings, plain_rows).q, q_true)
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
    return SweepResult(method, param, vals, score_arr, kind, float(vals[i]), etc, tcs,
                       float(score_arr[i]), float(tcs[i]),
                       np.array([v not in grid for v in vals]))
