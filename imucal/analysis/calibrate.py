"""`imucal calibrate` as a library call: still intervals → accelerometer (six- or multi-position)
→ gyro bias (clipped statistics, Earth rate) → gyro scale/misalignment from rotations.

Works on :class:`~imucal.io.imu_data.ImuData` (SI units, sensor frame); the numerics live in
:mod:`imucal.algo`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imucal import mpu6050
from imucal._numba import plain_below
from imucal.algo import gravity as grav
from imucal.algo import multi_position as mp
from imucal.algo import six_position as sp
from imucal.algo import static_intervals as si
from imucal.algo.gyro_calibration import (
    GSensitivity,
    GyroBias,
    RestReadings,
    apply_matrix,
    closed_turns,
    fit_gyro_rotations,
    gyro_bias,
    move_samples,
    turn_angle_rad,
)
from imucal.algo.timebase import DeviceClock
from imucal.analysis.calibrate_settings import DEFAULT_CALIBRATION as DEFAULT_CALIBRATION
from imucal.analysis.calibrate_settings import DEFAULT_WINDOW_S
from imucal.analysis.calibrate_settings import METHODS as METHODS
from imucal.analysis.calibrate_settings import CalibrationSettings as CalibrationSettings
from imucal.errors import ImucalError
from imucal.io import calibration_file
from imucal.io.calibration_file import Calibration, CalibrationDetails, StillIntervalRecord
from imucal.io.imu_data import ImuData

MIN_INIT_S = 2.0
"""Shortest still start the detector threshold may come from, s."""
BLOCK_S = 0.25
"""Block length for the long-run noise of pose means, s (several DLPF correlation times)."""
MIN_ROTATIONS = 8
"""Moves between poses needed to fit the gyro's nine matrix entries (each gives two equations)."""
DEFAULT_LATITUDE_FOR_GRAVITY = 45.0
REST_GAIN = 0.85
"""The gyro's rotation fit takes each move's rest readings off (:class:`RestReadings`) when
its residual is under this share of the fit with the capture's one bias, else that bias.
Simulated multi-position captures (a warming, wandering bias) lower it to 0.34–0.98 of the
one bias' and their matrix' RMS error from 2.8 to 2.1e-4 (50 seeds); hand-held ones, whose
short holds with tremor make noisy rest readings, to no less than 0.90, and there the rest
readings' smaller residual is no better matrix (7.9 → 8.2e-3 if taken): they keep the one
bias (bench/bench_calibration.py --only gyro-coverage)."""


@dataclass
class StillInterval:
    start: int
    stop: int
    """Exclusive."""
    accel_mean: np.ndarray
    label: str = ""

    @property
    def samples(self) -> int:
        return self.stop - self.start


@dataclass
class CalibrationResult:
    method: str
    gravity: float
    gravity_source: str
    intervals: list[StillInterval]
    interval_source: str
    multiplier: float | None
    accel_bias: np.ndarray
    accel_matrix: np.ndarray
    accel_scale: np.ndarray
    accel_angles: np.ndarray
    accel_sigma: np.ndarray | None
    residual_before: float
    residual_after: float
    norms_before: np.ndarray
    norms_after: np.ndarray
    gyro_bias: np.ndarray
    gyro_bias_sigma: np.ndarray
    gyro_matrix: np.ndarray
    gyro_matrix_sigma: np.ndarray | None
    gyro_method: str
    earth_rate: str
    gyro_residual: float | None
    cost: float | None
    samples_used: int
    temperature: dict | None
    warnings: list[str]
    source: str
    multi_fit: mp.MultiPositionFit | None = None
    accel_model: int = 9
    """Accelerometer parameters fitted: 3, 6 or 9 (six-position: 9 + the mounting rotation)."""
    model_reason: str = ""
    model_advice: list[str] = field(default_factory=list)
    model_candidates: dict = field(default_factory=dict)
    init_still_s: float | None = None
    """Still start the detector threshold came from, s (None: annotations or --threshold)."""
    reference_temperature_c: float | None = None
    """Temperature at which the biases hold (the poses' weighted mean), °C."""
    gyro_reason: str = ""
    gyro_g_sensitivity: GSensitivity | None = None
    """The gyro's g-sensitivity, when the poses show one (gyro bias = its intercept)."""
    gyro_closed_turns: list[dict] | None = None
    """``gyro.closed_turns`` (docs/conventions.md §3.3): the full turns the fit used."""
    device_clock: DeviceClock | None = None
    """The recording's device clock against the host's (``gyro.device_clock``): the rotations
    are integrated on the device clock, so the matrix' scale takes its rate error in."""

    def calibration(self) -> Calibration:
        """The result as the calibration file holds it (:mod:`imucal.io.calibration_file`)."""
        details = CalibrationDetails(
            gravity_source=self.gravity_source,
            accel_residual_rms_mps2=self.residual_after,
            accel_residual_rms_before_mps2=self.residual_before,
            accel_sigma=self.accel_sigma,
            accel_scale=self.accel_scale,
            accel_angles_rad=self.accel_angles,
            accel_method=self.method,
            accel_cost=self.cost,
            gyro_bias_sigma_rads=self.gyro_bias_sigma,
            gyro_matrix_sigma=self.gyro_matrix_sigma,
            gyro_method=self.gyro_method,
            earth_rate_removed=self.earth_rate,
            gyro_rotation_residual_rms_rads=self.gyro_residual,
            samples=self.samples_used,
            interval_source=self.interval_source,
            threshold_multiplier=self.multiplier,
            intervals=tuple(StillIntervalRecord(iv.start, iv.stop, iv.label, iv.accel_mean)
                            for iv in self.intervals),
            temperature_c=self.temperature,
            warnings=tuple(self.warnings),
            source=self.source,
            accel_model=self.accel_model if self.method != "six" else None,
            accel_model_name=mp.MODEL_NAMES.get(self.accel_model, "") if self.method != "six"
            else "six-position closed form",
            accel_model_reason=self.model_reason,
            accel_model_advice=tuple(self.model_advice),
            accel_model_candidates=self.model_candidates or None,
            accel_between_pose_sigma_mps2=None if self.multi_fit is None
            else self.multi_fit.between_pose_sigma,
            gyro_reason=self.gyro_reason,
            gyro_g_sensitivity=_g_sensitivity_json(self.gyro_g_sensitivity),
            gyro_closed_turns=self.gyro_closed_turns,
            gyro_device_clock=device_clock_json(self.device_clock,
                                                self.gyro_matrix_sigma is not None),
            initial_still_s=self.init_still_s,
        )
        return Calibration(self.accel_bias, self.accel_matrix, self.gyro_bias, self.gyro_matrix,
                           self.gravity, details,
                           reference_temperature_c=self.reference_temperature_c)

    def to_json(self) -> dict:
        """The calibration file object (docs/conventions.md §3.3) with imucal's extra keys."""
        return calibration_file.to_json(self.calibration())


def device_clock_json(clock: DeviceClock | None, scaled: bool = True) -> dict | None:
    """``gyro.device_clock`` (docs/conventions.md §3.3): the device clock's rate error against
    the host's, its 1σ, the host time it was measured over, and the relative error, ppm, that
    rate puts in the matrix' scale against true (host) seconds: every turn integrates
    1 + ε too long on a clock ε fast, so the fit's scale is 1/(1 + ε) of the sensor's
    (``scaled`` False: no scale was fitted, the matrix is the identity, and that figure null)."""
    if clock is None:
        return None
    eps = clock.rate_error_ppm * 1e-6
    return {"rate_error_ppm": clock.rate_error_ppm,
            "rate_error_sigma_ppm": clock.rate_error_sigma_ppm,
            "baseline_s": clock.baseline_s,
            "scale_error_ppm": -eps / (1.0 + eps) * 1e6 if scaled else None,
            "reference": "host arrival stamps (the session's log times)"}


def _g_sensitivity_json(gs: GSensitivity | None) -> dict | None:
    """``gyro.g_sensitivity`` of the calibration file (docs/conventions.md §3.3)."""
    if gs is None:
        return None
    return {"model": "still gyro = bias + matrix @ a (a: calibrated accelerometer, m/s^2); "
                     "not applied by the calibration model",
            "matrix": gs.matrix.tolist(), "matrix_sigma": gs.sigma.tolist(),
            "unit": "rad/s per m/s^2",
            "p_value": gs.p_value.tolist(), "accepted": gs.accepted.tolist(),
            "residual_rms": gs.residual_rms.tolist()}


def resolve_gravity(settings: CalibrationSettings) -> tuple[float, str]:
    """Local gravity (m/s²) and where it came from."""
    if settings.gravity_mps2 is not None:
        return settings.gravity_mps2, "given"
    if settings.latitude_deg is not None:
        g = grav.normal_gravity(settings.latitude_deg, settings.height_m)
        return g, (f"normal gravity at {settings.latitude_deg:g}° latitude, "
                   f"{settings.height_m:g} m")
    g = grav.normal_gravity(DEFAULT_LATITUDE_FOR_GRAVITY, 0.0)
    return g, "default: normal gravity at 45° latitude (give --gravity or --latitude)"


def _odd(n: float) -> int:
    k = max(11, int(round(n)))
    return k if k % 2 else k + 1


def _moves_after(samples: int, rate_hz: float) -> str:
    """When the still start ends, in words ("after 1.3 s"; "within its first 0.05 s")."""
    if samples / rate_hz >= 0.05:
        return f"after {samples / rate_hz:.1f} s"
    return "within its first 0.05 s"


def _intervals_from_annotations(data: ImuData) -> list[StillInterval]:
    return [StillInterval(p.start, p.stop, data.accel[p.start:p.stop].mean(axis=0), p.label)
            for p in data.poses if p.stop - p.start >= 2]


def _split_at_gaps(data: ImuData, ivs: list[si.Interval]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    cuts = data.cuts()  # the gaps and the device's restarts
    for iv in ivs:
        a, b = iv.start, iv.end  # end: the first non-still centre → exclusive stop
        inner = cuts[(cuts > a) & (cuts < b)]
        edges = [a, *inner.tolist(), b]
        out.extend((x, y) for x, y in zip(edges[:-1], edges[1:], strict=True))
    return out


def _block(data: ImuData) -> int:
    return max(1, int(round(BLOCK_S * data.rate_hz)))


def _stats(data: ImuData, ivs: list[StillInterval], n: int | None = None) -> mp.PoseStats:
    return mp.pose_stats([data.accel[iv.start:(iv.stop if n is None else iv.start + n)]
                          for iv in ivs], _block(data))


def _search_model(poses: int) -> int:
    return 9 if poses >= 12 else (6 if poses >= 7 else 3)


def _accel_fit(data: ImuData, ivs: list[StillInterval], g: float, start, use: str,
               n: int | None = None, model: int = 9,
               between_poses: bool = True) -> mp.MultiPositionFit:
    if use == "samples":
        return mp.fit(_pose_samples(data, ivs, n), g, start=start, model=model)
    return mp.fit_pose_stats(_stats(data, ivs, n), g, start=start, model=model,
                             between_poses=between_poses)


def _pose_samples(data: ImuData, ivs: list[StillInterval], n: int | None) -> np.ndarray:
    return np.concatenate([data.accel[iv.start:(iv.stop if n is None else iv.start + n)]
                           for iv in ivs])


def _residual_norms(data: ImuData, ivs: list[StillInterval], g: float,
                    bias: np.ndarray | None = None, matrix: np.ndarray | None = None,
                    ) -> np.ndarray:
    """‖a‖ − g (or ‖M (a − b)‖ − g) of every pose sample, the poses' samples in order: the
    values of the concatenated samples (each row's own), computed a pose at a time without
    the recording-sized copies and temporaries (issue 19 item 5)."""
    out = np.empty(sum(iv.stop - iv.start for iv in ivs))
    k = 0
    for iv in ivs:
        x = data.accel[iv.start:iv.stop]
        if bias is not None and matrix is not None:
            x = apply_matrix(matrix, x - bias)
        out[k:k + len(x)] = _norms(x)
        k += len(x)
    out -= g
    return out


def _six_means(ivs: list[StillInterval]) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    means = np.array([iv.accel_mean for iv in ivs])
    groups, _ = sp.identify_poses(means)
    chosen = {lab: max(idx, key=lambda i: ivs[i].samples) for lab, idx in groups.items()}
    return {lab: ivs[i].accel_mean for lab, i in chosen.items()}, chosen


@dataclass
class Detection:
    intervals: list[StillInterval]
    multiplier: float | None
    source: str
    init_still_s: float | None = None
    note: str = ""


def detect_intervals(data: ImuData, settings: CalibrationSettings, g: float) -> Detection:
    """Still intervals: annotations when present, else the variance detector (threshold a
    multiple of the still start's variance norm), each interval grown back to its hold's ends;
    the multiplier finding the most poses, then the lowest per-sample residual, is kept."""
    if settings.use_annotations and data.poses:
        ivs = _intervals_from_annotations(data)
        if ivs:
            return Detection(ivs, None, "pose annotations")
    rate = data.rate_hz
    window = _odd(settings.window_s * rate)
    if window >= data.n and settings.window_s == DEFAULT_WINDOW_S:
        raise ImucalError(
            f"{data.n:,} samples over {max(data.t[-1] - data.t[0], 0.0):.3g} s are too short to "
            "calibrate: record at least 6 poses held still for 2 s or more, each axis once up "
            "and once down")
    if window >= data.n:
        raise ImucalError(
            f"--window {settings.window_s:g} s is longer than the recording "
            f"({data.n / rate:.1f} s): the still detector's window must fit inside a hold "
            f"(default {DEFAULT_WINDOW_S:g} s)")
    vnorm = si.variance_norm(data.accel, window)
    min_len = max(2, int(round(settings.min_still_s * rate)))
    if settings.samples_per_pose:
        min_len = max(min_len, settings.samples_per_pose)

    def intervals_at(threshold: float) -> list[StillInterval]:
        found = si.extend(data.accel, si.detect(vnorm, threshold, window), window // 2)
        spans = _split_at_gaps(data, found)
        return [StillInterval(a, b, data.accel[a:b].mean(axis=0)) for a, b in spans
                if b - a > min_len]

    if settings.threshold_m2_per_s4 is not None:
        return Detection(intervals_at(settings.threshold_m2_per_s4), None,
                         f"detector (threshold {settings.threshold_m2_per_s4:g})")
    n_init = int(round(settings.init_s * rate))
    note = ""
    start_len = si.still_start(vnorm, window)
    if start_len < n_init + 1 or n_init + 1 > data.n:
        used = min(start_len, data.n) - 1
        if used < MIN_INIT_S * rate and start_len >= data.n:  # still to its end: too short
            raise ImucalError(
                f"the recording is only {data.n / rate:.1f} s long, and the detector needs a "
                f"still start of at least {MIN_INIT_S:g} s to learn the noise (then the poses): "
                "record longer, starting still, or set --threshold")
        if used < MIN_INIT_S * rate:
            raise ImucalError(
                f"the recording does not start still: the sensor moves "
                f"{_moves_after(used, rate)}, and the detector needs a still start of at least "
                f"{MIN_INIT_S:g} s to learn the noise; keep the sensor still for the first few "
                "seconds, or set --threshold")
        note = (f"initial still period {used / rate:.1f} s (the sensor moved then; --init "
                f"{settings.init_s:g} s asked for more)")
        n_init = used
    base = si.initial_variance_norm(data.accel, n_init)
    if not base > 0:
        raise ImucalError("the initial still period has no noise at all (constant values?); "
                          "set --threshold")
    best = None
    most = 0
    for k in settings.multipliers:
        ivs = intervals_at(k * base)
        if len(ivs) < 4:
            continue
        try:
            fitres = _accel_fit(data, ivs, g, None, settings.use, settings.samples_per_pose,
                                model=_search_model(len(ivs)), between_poses=False)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.isfinite(fitres.residual_rms):
            continue
        most = max(most, len(ivs))
        if settings.selection == "summed":
            score: tuple = (fitres.cost,)
        elif settings.selection == "per-sample":
            score = (fitres.residual_rms,)
        else:
            score = (-len(ivs), fitres.residual_rms)
        if best is None or score < best[0]:
            best = (score, k, ivs)
    if best is None:
        raise ImucalError(
            f"found fewer than 4 still poses at every threshold (the still start of "
            f"{n_init / rate:.1f} s set it): record at least 6 poses held still for 2 s or more, "
            "each axis once up and once down, or set --threshold / --window")
    return Detection(best[2], best[1], "detector", n_init / rate, note)


def _gyro_part(data: ImuData, ivs: list[StillInterval], ups: list[np.ndarray],
               settings: CalibrationSettings, warnings: list[str], g: float | None = None):
    dtemp = None
    if data.temp is not None:
        tm = np.array([float(np.mean(data.temp[iv.start:iv.stop])) for iv in ivs])
        if np.all(np.isfinite(tm)) and np.ptp(tm) > 0.05:  # above the sensor's 1/340 °C steps
            w = np.array([iv.stop - iv.start for iv in ivs], float)
            dtemp = tm - w @ tm / w.sum()
    gb = gyro_bias([data.gyro[iv.start:iv.stop] for iv in ivs], ups, settings.latitude_deg,
                   settings.heading_deg, settings.clip, dtemp,
                   np.array([0.5 * (data.t[iv.start] + data.t[iv.stop - 1]) for iv in ivs]),
                   gravity_mps2=g)
    if settings.heading_deg is not None and len(ivs) > 1:
        warnings.append("--heading applies the horizontal Earth rate to every pose: right only "
                        "if no pose was turned about the vertical")
    out: dict[str, Any] = dict(matrix=np.eye(3), sigma=None, method="bias only (still intervals)",
               residual=None, reason="")
    if not settings.gyro_rotations:
        out["reason"] = "rotations not used (gyro_rotations off)"
        return gb, out
    trans, u0, u1 = _transitions(data, ivs, ups)
    if len(trans) < MIN_ROTATIONS:
        out["reason"] = (f"{len(trans)} rotations between poses; scale and misalignment need "
                         f"{MIN_ROTATIONS} or more moves from one still pose to the next")
        return gb, out
    turns = closed_turns(data.gyro, data.t, gb.bias, trans, u0, u1)
    rest: RestReadings | None = _rest_readings(ivs, gb, trans)
    fits = [fit_gyro_rotations(data.gyro, data.t, gb.bias, trans, u0, u1, turns=turns,
                               turn_closure_rad=math.radians(settings.turn_closure_deg),
                               rest=r) for r in (rest, None)]
    # what the moves are taken off: each move's rest readings when they leave the rotations
    # clearly closer than the capture's one bias (REST_GAIN), else that bias — short holds
    # with a hand's tremor give noisy rest readings, whose smaller residual is no better fit
    gf = fits[0] if fits[0].residual_rms < REST_GAIN * fits[1].residual_rms else fits[1]
    if gf is fits[1]:
        rest = None
    if gf.residual_rms < gf.residual_rms_start and _plausible(gf.matrix) \
            and np.all(np.isfinite(gf.sigma)) and gf.sigma.max() < 0.02:
        n_turns = int((turns > 0).sum())
        with_turns = (f" ({n_turns} of them closed full turns)" if n_turns else "")
        out.update(matrix=gf.matrix, sigma=gf.sigma, residual=gf.residual_rms,
                   method=f"bias + scale/misalignment from {gf.transitions} rotations",
                   reason=f"{gf.transitions} rotations{with_turns} determine all nine entries "
                          f"(largest 1σ {gf.sigma.max():.2g}; each move less "
                          + ("the still readings around it)" if rest is not None
                             else "the capture's one bias)"))
        if n_turns and gf.turn_closure_rad is not None:
            k = np.flatnonzero(turns > 0)
            sig = gf.turn_closure_sigma_rad
            out["closed_turns"] = [
                _closed_turn_json(data, np.stack([gb.bias, gb.bias]) if rest is None
                                  else rest.mean[rest.pose[i]], gf.matrix, trans[i], u0[i],
                                  int(turns[i]),
                                  float(c), None if sig is None else float(sig[j]),
                                  settings.turn_closure_deg)
                for j, (i, c) in enumerate(zip(k, gf.turn_closure_rad, strict=True))]
    else:
        out["reason"] = (f"the {gf.transitions} rotations between poses do not determine a "
                         "plausible scale/misalignment; kept the bias only")
        warnings.append("the rotations between poses did not give a plausible gyro "
                        "scale/misalignment; kept the bias only")
    return gb, out


def _rest_readings(ivs: list[StillInterval], gb: GyroBias,
                   trans: list[tuple[int, int]]) -> RestReadings:
    """The rotation fit's view of the still poses (:class:`RestReadings`): the gyro's rest
    reading of the pose before and after each move (``trans`` from :func:`_transitions`)."""
    assert gb.rest is not None
    stop = {iv.stop - 1: i for i, iv in enumerate(ivs)}
    pose = np.array([[stop[a], stop[a] + 1] for a, _ in trans], np.int64).reshape(-1, 2)
    return RestReadings(pose, gb.rest)


def _closed_turn_json(data: ImuData, rest: np.ndarray, m: np.ndarray, move: tuple[int, int],
                      up: np.ndarray, turns: int, closure_rad: float,
                      closure_sigma_rad: float | None, assumed_deg: float) -> dict:
    """One entry of ``gyro.closed_turns``: the corrected gyro's angle about the vertical over
    the turn (signed, the right-hand rule about up; ``rest``: the gyro's rest readings before
    and after it, taken off as the fit does) and how far it is from the k·360° turned
    (negative: short), with the 1σ of that figure that M's uncertainty gives."""
    a, b = move
    rates, t, _, _ = move_samples(data.gyro, data.t, rest[None], [move])
    angle = math.degrees(turn_angle_rad(apply_matrix(m, rates), t, up))
    sign = 1.0 if angle >= 0 else -1.0
    return {"start": int(a), "end": int(b), "turns": turns, "up": [float(x) for x in up],
            "angle_deg": angle, "closure_deg": sign * math.degrees(closure_rad),
            "closure_sigma_deg": None if closure_sigma_rad is None
            else math.degrees(closure_sigma_rad),
            "assumed_return_deg": assumed_deg}


def _ref_temperature(data: ImuData, ivs: list[StillInterval]) -> tuple[dict | None, float | None]:
    if data.temp is None:
        return None, None
    tt = np.concatenate([data.temp[iv.start:iv.stop] for iv in ivs])
    # pose-mean temperatures weighted like the pose means (by samples): where the biases hold
    tm = np.array([data.temp[iv.start:iv.stop].mean() for iv in ivs])
    w = np.array([iv.samples for iv in ivs], float)
    ref = float(w @ tm / w.sum())
    return {"mean": float(tt.mean()), "min": float(tt.min()), "max": float(tt.max())}, ref


PLAIN_ROWS = 20_000
"""Kernels called on at most this many samples (a still interval's clipped means, the moves'
gyro integration) run as plain Python / their vectorised twin, not numba: for a sample log that
takes milliseconds where numba's import and cache load take 0.5–1 s (issue 19 item 3;
``imucal/_numba.py``)."""


def calibrate(data: ImuData, settings: CalibrationSettings = DEFAULT_CALIBRATION,
              ) -> CalibrationResult:
    """Calibrate accelerometer and gyro from a session with still poses (SI units in)."""
    return _calibrate_or_refuse(data, settings, False)


class _AccelPartPassed(Exception):
    """:func:`accel_part_refusal`: the accelerometer's part passed (the gyro's is next)."""


def accel_part_refusal(data: ImuData, settings: CalibrationSettings = DEFAULT_CALIBRATION,
                       ) -> tuple[bool, str | None]:
    """What :func:`calibrate` makes of ``data`` before it reads the gyro (its still
    intervals, the accelerometer's fit and checks): (False, its refusal, the error's words)
    when it refuses there — as ``calibrate(data)`` then does, whatever the gyro holds — or
    (True, None) when that part passes (the whole calibration decides then). ``data.gyro``
    is not read: ``report -o x.csv`` of a recording that moves tries a calibration on the
    accelerometer alone first, without decoding the gyro (issue 19 item 1)."""
    try:
        _calibrate_or_refuse(data, settings, True)
    except _AccelPartPassed:
        return True, None
    except ImucalError as exc:
        return False, str(exc)
    raise AssertionError("the accelerometer's part ends in _AccelPartPassed")


def _calibrate_or_refuse(data: ImuData, settings: CalibrationSettings,
                         accel_only: bool) -> CalibrationResult:
    with plain_below(PLAIN_ROWS):
        try:
            return _calibrate(data, settings, accel_only)
        except ImucalError as exc:
            lost = dead_poses_cause(data, settings) \
                if any(words in str(exc) for words in _POSES_LACKING) else None
            if lost is not None:
                raise ImucalError(f"{exc} — {lost}") from None
            if not (settings.samples_per_pose and _POSE_COUNT_ERROR in str(exc)):
                raise
            cause = _samples_per_pose_cause(data, settings)
            if cause is None:
                raise
            raise ImucalError(f"{cause} (with it: {exc})") from None


_POSE_COUNT_ERROR = "still pose"
"""The words of every refusal for too few (or missing) still poses, which --samples-per-pose
may have caused (:func:`_samples_per_pose_cause`)."""


_POSES_LACKING = (_POSE_COUNT_ERROR, "not diverse enough")
"""The words of every refusal for poses too few, missing or too alike, which the sensor's dead
stretches may have caused (:func:`dead_poses_cause`)."""


def _annotated(data: ImuData, settings: CalibrationSettings) -> bool:
    """Whether calibrate takes the poses from the recording's annotations (not the detector:
    :func:`detect_intervals`)."""
    return settings.use_annotations and bool(data.poses)


def dead_pose_warnings(data: ImuData, settings: CalibrationSettings, found: int) -> list[str]:
    """What the loader's dead stretches (:attr:`ImuData.dead_stretches`: the sensor stopped
    measuring, its samples left out) took of the poses, one warning each (``found``: the still
    poses found): an annotated pose that lost all its samples (not among the poses: record it
    again) or part of them (the rest used); without annotations, a stretch in which a pose
    held then is lost or cut short (the detector cannot see a pose in samples that are not
    there)."""
    out = []
    for d in data.dead_stretches:
        if _annotated(data, settings):
            for name, lost, total in d.poses:
                if lost >= total:
                    out.append(f"{name} lost all its {total:,} samples to the sensor's dead "
                               f"stretch {d.where} (the sensor stopped measuring; left out): it "
                               "is not among the poses — record it again")
                else:
                    out.append(f"{name} lost {lost:,} of its {total:,} samples to the sensor's "
                               f"dead stretch {d.where} (the sensor stopped measuring; left "
                               f"out): its other {total - lost:,} are used")
        else:
            out.append(f"the {d.samples:,} samples {d.where} were left out (the sensor stopped "
                       "measuring there): a pose held then is lost to them, or cut short — the "
                       f"{found} still pose(s) found lie outside them")
    return out


def dead_poses_cause(data: ImuData, settings: CalibrationSettings) -> str | None:
    """The cause a refusal for too few (or missing) poses adds when dead stretches took poses
    (:func:`dead_pose_warnings`): which, and to record them again; None when none did."""
    stretches = data.dead_stretches
    if not stretches:
        return None
    if _annotated(data, settings):
        hit = [(name, lost, total, d) for d in stretches for name, lost, total in d.poses]
        if not hit:
            return None
        names = "; ".join(f"{name} ({'all' if lost >= total else f'{lost:,} of'} its "
                          f"{total:,} samples, {d.where})" for name, lost, total, d in hit)
        return (f"the sensor stopped measuring during {names}: those samples are left out, "
                f"record {'that pose' if len(hit) == 1 else 'those poses'} again")
    where = "; ".join(f"{d.samples:,} samples {d.where}" for d in stretches)
    return (f"the sensor stopped measuring for {sum(d.duration_s for d in stretches):.1f} s "
            f"({where}; left out): any pose held then is lost — record it again")


def _samples_per_pose_cause(data: ImuData, settings: CalibrationSettings) -> str | None:
    """When the still intervals found without --samples-per-pose N include some shorter than N
    (which it leaves out, as imu_tk does): how many, and the longest, for the refusal."""
    from dataclasses import replace

    n = settings.samples_per_pose
    if not n:
        return None
    try:
        g, _ = resolve_gravity(settings)
        ivs = detect_intervals(data, replace(settings, samples_per_pose=None), g).intervals
    except ImucalError:
        return None
    short = [iv.samples for iv in ivs if iv.samples < n]
    if not short:
        return None
    lengths = [iv.samples for iv in ivs]
    return (f"--samples-per-pose {n} left out {len(short)} of the {len(ivs)} still intervals "
            f"found (those shorter than {n:,} samples; they hold {min(lengths):,} to "
            f"{max(lengths):,}): --samples-per-pose {min(lengths)} or less keeps them all, or "
            "leave it out")


def _calibrate(data: ImuData, settings: CalibrationSettings, accel_only: bool = False,
               ) -> CalibrationResult:
    """:func:`calibrate`; ``accel_only``: :class:`_AccelPartPassed` raised where the gyro's
    part would start (the first read of ``data.gyro``)."""
    g, g_source = resolve_gravity(settings)
    warnings: list[str] = []
    det = detect_intervals(data, settings, g)
    ivs, mult, iv_source = det.intervals, det.multiplier, det.source
    if det.note:
        warnings.append(det.note)
    warnings.extend(dead_pose_warnings(data, settings, len(ivs)))
    from imucal.io.load import repeat_warning

    repeated = None if accel_only else repeat_warning(data)  # (reads the gyro)
    if repeated:
        warnings.append(repeated)
    if settings.samples_per_pose:
        ivs = [StillInterval(iv.start, iv.start + settings.samples_per_pose,
                             data.accel[iv.start:iv.start + settings.samples_per_pose].mean(0),
                             iv.label) for iv in ivs if iv.samples >= settings.samples_per_pose]
    _check_saturation(data, ivs)
    from imucal.analysis.saturation import hidden_clipping_warning

    clipped = None if accel_only else hidden_clipping_warning(data)  # (reads the gyro)
    if clipped is not None:
        warnings.append(clipped)
    six_means, chosen = _six_means(ivs)
    have_six = len(six_means) == 6
    method = settings.method
    if method == "auto":
        # exactly the six axis poses also determine the 6-parameter model (bias + scale per
        # axis: the closed form's diagonal), so --model 6 takes the closed form too
        method = ("six" if (have_six and len(ivs) == 6 and settings.model in ("auto", "6"))
                  else "multi")
    if method == "multi" and len(ivs) < 4:
        raise ImucalError(_too_few(len(ivs), six_means, settings.min_poses))

    r0 = _residual_norms(data, ivs, g)
    norms_before = np.array([np.linalg.norm(iv.accel_mean) for iv in ivs])
    residual_before = float(np.sqrt(np.mean(r0 * r0)))
    fit = None
    sigma = None
    cost = None
    model_reason = ""
    advice: list[str] = []
    candidates: dict = {}
    accel_model = 9
    gyro_ivs = ivs  # every still pose, in time order: the gyro's bias and rotations
    if method == "six":
        if not have_six:
            missing = [o for o in sp.ORIENTATIONS if o not in six_means]
            raise ImucalError(
                f"six-position calibration needs every axis once up and once down; missing: "
                f"{', '.join(missing)} ({len(ivs)} still poses found). Record those poses, or use "
                "--method multi")
        res = sp.six_position(six_means, g)
        bias, matrix = res.bias, res.matrix
        scale = res.scale
        tri_scale, angles = mp.triangular_from_matrix(matrix)
        ivs = [ivs[chosen[o]] for o in sp.ORIENTATIONS]
        for o, iv in zip(sp.ORIENTATIONS, ivs, strict=True):
            iv.label = iv.label or o
        tilt = max(_tilt_deg(iv.accel_mean) for iv in ivs)
        if float(np.degrees(np.abs(angles)).max()) > settings.max_angle_deg:
            raise ImucalError(
                f"six-position's closed form gives a non-orthogonality of "
                f"{float(np.degrees(np.abs(angles)).max()):.1f}°: it needs each axis pointing "
                f"straight up and down, and a pose was {tilt:.0f}° off its axis — use --method "
                "multi (the default), which fits poses of any orientation")
        model_reason = "six-position closed form (every axis once up and once down)"
        r0 = _residual_norms(data, ivs, g)
        residual_before = float(np.sqrt(np.mean(r0 * r0)))
        norms_before = np.array([np.linalg.norm(iv.accel_mean) for iv in ivs])
    else:
        start = None
        if settings.start in ("six", "auto") and have_six:
            r6 = sp.six_position(six_means, g)
            s6, a6 = mp.triangular_from_matrix(r6.matrix)
            if float(np.degrees(np.abs(a6)).max()) < settings.max_angle_deg:
                start = (r6.bias, s6, a6)
        elif settings.start == "six":
            raise ImucalError("--start six needs all six axis-up/axis-down poses")
        fit, accel_model, model_reason, advice, candidates = _multi(
            data, ivs, g, start, settings)
        bias, matrix, scale, angles = fit.bias, fit.matrix, fit.scale, fit.angles
        sigma = fit.sigma
        cost = fit.cost
    _sanity(bias, scale, angles, settings, accel_model)
    r1 = _residual_norms(data, ivs, g, bias, matrix)
    residual_after = float(np.sqrt(np.mean(r1 * r1)))
    norms_after = np.array([np.linalg.norm((iv.accel_mean - bias) @ matrix.T) for iv in ivs])

    temperature, t_ref = _ref_temperature(data, ivs)
    if temperature is not None and temperature["max"] - temperature["min"] > 2.0:
        warnings.append(f"temperature changed by {temperature['max'] - temperature['min']:.1f} "
                        f"°C across the poses: the biases hold at {t_ref:.1f} °C (the poses' "
                        "mean) and their 1σ includes the drift seen between poses; let the "
                        "sensor warm up first for a steadier result")

    ups_g = [(iv.accel_mean - bias) @ matrix.T for iv in gyro_ivs]
    up_dirs = [u / np.linalg.norm(u) for u in ups_g]
    if accel_only:
        raise _AccelPartPassed
    gb, gyro = _gyro_part(data, gyro_ivs, up_dirs, settings, warnings, g)
    if len(gyro_ivs) > len(ivs):  # six-position: the closed form took six of the poses
        gyro["reason"] = (f"the gyro from all {len(gyro_ivs)} still poses (the "
                          f"accelerometer's closed form took the six axis poses); "
                          f"{gyro['reason']}")
    return CalibrationResult(
        method=method, gravity=g, gravity_source=g_source, intervals=ivs,
        interval_source=iv_source, multiplier=mult, accel_bias=bias, accel_matrix=matrix,
        accel_scale=scale, accel_angles=angles, accel_sigma=sigma,
        residual_before=residual_before, residual_after=residual_after,
        norms_before=norms_before, norms_after=norms_after, gyro_bias=gb.bias,
        gyro_bias_sigma=gb.sigma, gyro_matrix=gyro["matrix"], gyro_matrix_sigma=gyro["sigma"],
        gyro_method=gyro["method"], earth_rate=gb.earth_rate_removed,
        gyro_residual=gyro["residual"], cost=cost, samples_used=int(len(r1)),
        temperature=temperature, warnings=warnings, source=data.name, multi_fit=fit,
        accel_model=accel_model, model_reason=model_reason, model_advice=advice,
        model_candidates=candidates, init_still_s=det.init_still_s,
        reference_temperature_c=t_ref, gyro_reason=gyro["reason"],
        gyro_g_sensitivity=gb.g_sensitivity, gyro_closed_turns=gyro.get("closed_turns"),
        device_clock=data.device_clock,
    )


def _norms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", x, x))


def _tilt_deg(mean: np.ndarray) -> float:
    u = np.abs(np.asarray(mean, float)) / np.linalg.norm(mean)
    return float(np.degrees(np.arccos(np.clip(u.max(), -1, 1))))


def _multi(data: ImuData, ivs: list[StillInterval], g: float, start,
           settings: CalibrationSettings):
    """The multi-position fit with the accelerometer model chosen by the data (or given)."""
    n = len(ivs)
    if settings.use == "samples":
        m = 9 if settings.model == "auto" else int(settings.model)
        f = _accel_fit(data, ivs, g, start, "samples", model=m)
        return f, m, f"{mp.MODEL_NAMES[m]} fitted to every still sample", [], {}
    stats = _stats(data, ivs)
    models: tuple[int, ...] = mp.MODELS if settings.model == "auto" else (int(settings.model),)
    if settings.model == "9" and n < settings.min_poses:
        raise ImucalError(f"found {n} still poses; the full 9-parameter model needs at least "
                          f"{settings.min_poses} ({settings.min_poses - n} more, --min-poses) in "
                          "diverse orientations — record more poses, or use --model auto")
    if settings.model == "auto" and n < settings.min_poses:
        models = (3, 6)
    dtemp, span = _pose_dtemp(data, ivs)
    try:
        choice = mp.select_model(stats, g, start=start, models=models)
    except ValueError as exc:
        raise ImucalError(_undetermined(n, settings.model, str(exc), stats, g, start,
                                        six=len(_six_means(ivs)[0]) == 6)) from None
    if dtemp is not None:  # the temperature changed: a bias slope too, if BIC wants it
        try:
            warm = mp.select_model(stats, g, start=start, models=models, dtemp=dtemp)
        except ValueError:
            warm = None  # too few poses for the slope: the drift widens σ instead
        if warm is not None and (warm.candidates[warm.model].bic
                                 < choice.candidates[choice.model].bic):
            choice = warm
    wander = np.zeros((9, 9))
    if ACCEL_BIAS_WANDER:
        # the bias' random walk during the capture, shared by neighbouring poses (T9-11)
        t_mid = np.array([0.5 * (data.t[iv.start] + data.t[iv.stop - 1]) for iv in ivs])
        wander, _ = mp.bias_wander(choice.fit, stats, g, t_mid - float(data.t[0]),
                                   dtemp if choice.fit.temp_coef is not None else None)
        choice.fit.cov = choice.fit.cov + wander
    if dtemp is not None and choice.fit.temp_coef is None:
        # the drift is not modelled: widen the biases' 1σ by what a bias slope within the
        # datasheet's bound could leave over the poses' temperatures
        extra = (np.array(ACCEL_TEMPCO_BOUND_MG_PER_C) * 1e-3 * mpu6050.G0
                 * float(np.sqrt(np.mean(dtemp**2))))
        cov = choice.fit.cov.copy()
        # an unmodelled drift reads as a wander too: the larger of the two, not both
        ii = [0, 1, 2]
        cov[ii, ii] += np.maximum(extra**2 - wander[ii, ii], 0.0)
        choice.fit.cov = cov
        choice.reason += (f"; the temperature changed by {span:.1f} °C across the poses and "
                          "too few poses determine a bias slope: the biases' 1σ is widened by "
                          "the datasheet's bound on it")
    if choice.fit.temp_coef is not None:
        choice.reason += (f"; with a bias temperature slope (3 parameters: the temperature "
                          f"changed by {span:.1f} °C across the poses)")
    ups = stats.mean / np.linalg.norm(stats.mean, axis=1, keepdims=True)
    missing = mp.missing_directions(ups)
    if missing and choice.model < 6 or len(missing) > 1:
        raise ImucalError(
            f"the {n} poses are not diverse enough to separate bias and scale: no pose had "
            f"{', '.join(missing)} pointing up (within 60°) — add poses with those axes up "
            f"({choice.reason})")
    cands = {str(c.model): {"bic": None if not np.isfinite(c.bic) else c.bic,
                            "identifiable": bool(c.identifiable), "not_determined": c.weak,
                            "loose": c.loose, "why": c.why}
             for c in choice.candidates.values()}
    if 9 not in models and settings.model == "auto":
        cands["9"] = {"bic": None, "identifiable": False, "not_determined": [], "loose": [],
                      "why": f"{n} poses; the full model needs at least {settings.min_poses}"}
        choice.reason += (f"; 9: not tried ({n} poses, the full model needs "
                          f"{settings.min_poses}, --min-poses)")
        if not choice.advice and choice.model == 6:
            choice.advice = [f"add {settings.min_poses - n} or more poses, some with two axes "
                             "tilted about 45°"]
    reason = ("chosen by the data: " if settings.model == "auto" else "as asked (--model): ") \
        + choice.reason
    if choice.advice:
        reason += " — to determine the full model, " + "; ".join(choice.advice)
    return choice.fit, choice.model, reason, choice.advice, cands


ACCEL_BIAS_WANDER = True
"""Whether the accelerometer's 1σ includes the bias' random walk during the capture
(:func:`imucal.algo.multi_position.bias_wander`); False gives the fit's covariance alone."""
ACCEL_TEMPCO_BOUND_MG_PER_C = (0.5, 0.5, 0.86)
"""Bound on the accelerometer bias' temperature slope per axis (MPU-6050 datasheet zero-g
change over temperature), mg/°C."""
TEMP_SPAN_C = 1.0
"""Temperature change across the poses above which a bias temperature slope is fitted, °C."""


def _pose_dtemp(data: ImuData, ivs: list[StillInterval]) -> tuple[np.ndarray | None, float]:
    """T − T_ref of each pose (T_ref the poses' sample-weighted mean, where the biases then
    hold) when the temperature changed by more than TEMP_SPAN_C across them."""
    if data.temp is None:
        return None, 0.0
    tm = np.array([float(np.mean(data.temp[iv.start:iv.stop])) for iv in ivs])
    if not np.all(np.isfinite(tm)) or np.ptp(tm) <= TEMP_SPAN_C:
        return None, float(np.ptp(tm)) if np.all(np.isfinite(tm)) else 0.0
    w = np.array([iv.samples for iv in ivs], float)
    return tm - w @ tm / w.sum(), float(np.ptp(tm))


def _undetermined(n: int, model: str, why: str, stats: mp.PoseStats, g: float, start,
                  six: bool = False) -> str:
    """The refusal when the poses do not determine the (smallest) model: what to record
    (``six``: the poses include every axis once up and once down)."""
    ups = stats.mean / np.linalg.norm(stats.mean, axis=1, keepdims=True)
    spread = float(np.degrees(np.arccos(np.clip(ups @ ups.mean(axis=0) /
                                                np.linalg.norm(ups.mean(axis=0)), -1, 1))).max())
    what = "a bias-only fit" if model in ("auto", "3") else f"the {model}-parameter model"
    advice = ""
    if model not in ("auto", "3"):
        try:
            f = mp.fit_pose_stats(stats, g, start=start, model=int(model))
            advice = "; ".join(mp.advice_for(mp.weak_parameters(f)))
        except (np.linalg.LinAlgError, ValueError):
            advice = ""
    if six and n == 6:
        return (f"the {n} still poses do not determine {what} by least squares ({why}): they "
                "are exactly the six axis up/down poses, which the six-position closed form "
                "solves — use --method six (or auto), or record at least one more still pose "
                "tilted between axes for --method multi")
    return (f"the {n} still poses do not determine {what} ({why}; the poses span only "
            f"{spread:.0f}° around their mean direction): "
            + (advice + ", or use --model auto" if advice else
               "record at least 6 poses held still, each axis once pointing up and once down "
               "(and a few tilted between axes for the full model)"))


def _too_few(n: int, six_means: dict, full_model_poses: int) -> str:
    """The refusal for fewer than 4 poses; the pose counts are the ones the fits ask for (one
    more than each model's parameters; the full model's is --min-poses)."""
    have = ", ".join(sorted(six_means)) or "none"
    return (f"found {n} still pose(s); a calibration needs at least 4 (a bias + scale fit 7, "
            f"the full model {full_model_poses}, --min-poses), in different orientations "
            f"(axis up/down poses present: {have}):"
            " record at least 6 poses held still for 2 s or more, each axis once up and once "
            "down")


def _check_saturation(data: ImuData, ivs: list[StillInterval]) -> None:
    if data.saturated is None:
        return
    for k, iv in enumerate(ivs):
        sat = data.saturated[iv.start:iv.stop, :3]
        if sat.any():
            axis = "xyz"[int(np.argmax(sat.any(axis=0)))]
            rng = data.config.accel_range_g if data.config else "?"
            raise ImucalError(f"pose {k + 1} (t = {data.t[iv.start]:.1f} s) has saturated "
                              f"accelerometer samples on {axis} at the ±{rng} g limit; record "
                              "with a wider --accel-range")


def _sanity(bias, scale, angles, settings: CalibrationSettings, model: int = 9) -> None:
    if np.abs(bias).max() > mpu6050.G0:
        raise ImucalError(f"the fitted accelerometer bias {np.abs(bias).max():.2f} m/s² exceeds "
                          "1 g: wrong units or range? check --accel-unit / --accel-range")
    if np.any(scale < 0.8) or np.any(scale > 1.2):
        raise ImucalError(f"a fitted scale factor is {scale[np.argmax(np.abs(scale - 1))]:.3f}, "
                          "outside 0.8–1.2: wrong units or range? check --accel-unit / "
                          "--accel-range")
    worst = float(np.degrees(np.abs(angles)).max())
    if worst > settings.max_angle_deg:
        raise ImucalError(f"a fitted non-orthogonality angle is {worst:.1f}°, beyond "
                          f"{settings.max_angle_deg:g}° (a real MPU-6050 has under 2°): the poses "
                          "determine the fit but not plausibly — check that the data are one "
                          "sensor's in one unit, or use --model 6")


def _plausible(m: np.ndarray) -> bool:
    s = np.linalg.norm(np.linalg.inv(m), axis=1)
    return bool(np.all(np.abs(s - 1) < 0.2) and np.abs(m - np.diag(np.diag(m))).max() < 0.1)


def _transitions(data: ImuData, ivs: list[StillInterval], ups: list[np.ndarray]):
    trans, u0, u1 = [], [], []
    cuts = data.cuts()  # the gaps and the device's restarts
    for k in range(len(ivs) - 1):
        a = ivs[k].stop - 1
        b = ivs[k + 1].start
        if b <= a or ((cuts > a) & (cuts <= b)).any():
            continue
        if data.t[b] - data.t[a] > 60.0:
            continue
        trans.append((a, b))
        u0.append(ups[k])
        u1.append(ups[k + 1])
    return trans, np.array(u0), np.array(u1)


def i2cdevlib_offsets(result: CalibrationResult) -> dict:
    """MPU-6050 offset registers, as changes to the offsets the recording was made with (its
    biases were measured after them; docs/conventions.md §3.3): accelerometer deltas in ±16 g
    units (2048 LSB/g, even so bit 0 — reserved — is kept), gyro deltas in ±1000 deg/s units
    (32.8 LSB per deg/s). The Arduino lines add them to the chip's current offsets, right both
    for a recording made with offsets a sketch set (i2cdevlib's examples set some) and for one
    with the registers at their reset values (an imucal-firmware capture). ``gyro_offset`` is
    ``gyro_offset_delta`` under its earlier name (the absolute value when the gyro offsets were
    0 during the recording)."""
    acc = [-2 * int(round(b / mpu6050.G0 * 2048 / 2)) for b in result.accel_bias]
    gyr = [-int(round(math.degrees(b) * 32.8)) for b in result.gyro_bias]
    lines = [f"mpu.set{ax}AccelOffset(mpu.get{ax}AccelOffset() + ({d}));"
             for ax, d in zip("XYZ", acc, strict=True)]
    lines += [f"mpu.set{ax}GyroOffset(mpu.get{ax}GyroOffset() + ({d}));"
              for ax, d in zip("XYZ", gyr, strict=True)]
    return {"accel_offset_delta": acc, "gyro_offset_delta": gyr, "gyro_offset": gyr,
            "arduino": lines,
            "units": {"accel_offset_delta": "LSB (2048 per g)",
                      "gyro_offset_delta": "LSB (32.8 per deg/s)",
                      "gyro_offset": "LSB (32.8 per deg/s)"}}
