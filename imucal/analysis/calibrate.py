"""`imucal calibrate` as a library call: still intervals → accelerometer (six- or multi-position)
→ gyro bias (clipped statistics, Earth rate) → gyro scale/misalignment from rotations.

Works on :class:`~imucal.io.imu_data.ImuData` (SI units, sensor frame); the numerics live in
:mod:`imucal.algo`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
from imucal.algo import gravity as grav
from imucal.algo import multi_position as mp
from imucal.algo import six_position as sp
from imucal.algo import static_intervals as si
from imucal.algo.gyro_calibration import fit_gyro_rotations, gyro_bias
from imucal.analysis.calibrate_settings import DEFAULT_CALIBRATION as DEFAULT_CALIBRATION
from imucal.analysis.calibrate_settings import METHODS as METHODS
from imucal.analysis.calibrate_settings import CalibrationSettings as CalibrationSettings
from imucal.errors import ImucalError
from imucal.io import calibration_file
from imucal.io.calibration_file import Calibration, CalibrationDetails, StillIntervalRecord
from imucal.io.imu_data import ImuData

MIN_ROTATIONS = 8
"""Moves between poses needed to fit the gyro's nine matrix entries (each gives two equations)."""
DEFAULT_LATITUDE_FOR_GRAVITY = 45.0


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
        )
        return Calibration(self.accel_bias, self.accel_matrix, self.gyro_bias, self.gyro_matrix,
                           self.gravity, details)

    def to_json(self) -> dict:
        """The calibration file object (docs/conventions.md §3.3) with imucal's extra keys."""
        return calibration_file.to_json(self.calibration())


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


def _intervals_from_annotations(data: ImuData) -> list[StillInterval]:
    return [StillInterval(p.start, p.stop, data.accel[p.start:p.stop].mean(axis=0), p.label)
            for p in data.poses if p.stop - p.start >= 2]


def _split_at_gaps(data: ImuData, ivs: list[si.Interval]) -> list[tuple[int, int]]:
    out = []
    cuts = data.gaps[:, 0] if len(data.gaps) else np.zeros(0, int)
    for iv in ivs:
        a, b = iv.start, iv.end  # end: the first non-still centre → exclusive stop
        inner = cuts[(cuts > a) & (cuts < b)]
        edges = [a, *inner.tolist(), b]
        out.extend((x, y) for x, y in zip(edges[:-1], edges[1:], strict=True))
    return out


def _accel_fit(data: ImuData, ivs: list[StillInterval], g: float, start, use: str,
               n: int | None = None) -> mp.MultiPositionFit:
    if use == "samples":
        return mp.fit(_pose_samples(data, ivs, n), g, start=start)
    return mp.fit_poses([data.accel[iv.start:(iv.stop if n is None else iv.start + n)]
                         for iv in ivs], g, start=start)


def _pose_samples(data: ImuData, ivs: list[StillInterval], n: int | None) -> np.ndarray:
    return np.concatenate([data.accel[iv.start:(iv.stop if n is None else iv.start + n)]
                           for iv in ivs])


def _six_means(ivs: list[StillInterval]) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    means = np.array([iv.accel_mean for iv in ivs])
    groups, _ = sp.identify_poses(means)
    chosen = {lab: max(idx, key=lambda i: ivs[i].samples) for lab, idx in groups.items()}
    return {lab: ivs[i].accel_mean for lab, i in chosen.items()}, chosen


def detect_intervals(data: ImuData, settings: CalibrationSettings, g: float,
                     ) -> tuple[list[StillInterval], float | None, str]:
    """Still intervals: annotations when present, else the variance detector with the best
    threshold multiplier (lowest per-sample residual of a multi-position fit)."""
    if settings.use_annotations and data.poses:
        ivs = _intervals_from_annotations(data)
        if ivs:
            return ivs, None, "pose annotations"
    rate = data.rate_hz
    window = _odd(settings.window_s * rate)
    vnorm = si.variance_norm(data.accel, window)
    min_len = max(2, int(round(settings.min_still_s * rate)))
    if settings.samples_per_pose:
        min_len = max(min_len, settings.samples_per_pose)

    def intervals_at(threshold: float) -> list[StillInterval]:
        spans = _split_at_gaps(data, si.detect(vnorm, threshold, window))
        return [StillInterval(a, b, data.accel[a:b].mean(axis=0)) for a, b in spans
                if b - a > min_len]

    if settings.threshold_m2_per_s4 is not None:
        return (intervals_at(settings.threshold_m2_per_s4), None,
                f"detector (threshold {settings.threshold_m2_per_s4:g})")
    n_init = int(round(settings.init_s * rate))
    if n_init + 1 > data.n:
        raise ImucalError(f"the recording is shorter than the initial still period "
                          f"({settings.init_s:g} s); lower --init or set --threshold")
    base = si.initial_variance_norm(data.accel, n_init)
    if not base > 0:
        raise ImucalError("the initial still period has no noise at all (constant values?); "
                          "set --threshold")
    best = None
    for k in settings.multipliers:
        ivs = intervals_at(k * base)
        if len(ivs) < 6:
            continue
        try:
            fitres = _accel_fit(data, ivs, g, None, settings.use, settings.samples_per_pose)
        except (np.linalg.LinAlgError, ValueError):
            continue
        score = fitres.cost if settings.selection == "summed" else fitres.residual_rms
        if best is None or score < best[0]:
            best = (score, k, ivs)
    if best is None:
        raise ImucalError(
            "found fewer than 6 still poses at every threshold; the first "
            f"{settings.init_s:g} s must be still (set --init), or set --threshold / --window")
    return best[2], best[1], "detector"


def calibrate(data: ImuData, settings: CalibrationSettings = DEFAULT_CALIBRATION,
              ) -> CalibrationResult:
    """Calibrate accelerometer and gyro from a session with still poses (SI units in)."""
    g, g_source = resolve_gravity(settings)
    warnings: list[str] = []
    ivs, mult, iv_source = detect_intervals(data, settings, g)
    if settings.samples_per_pose:
        ivs = [StillInterval(iv.start, iv.start + settings.samples_per_pose,
                             data.accel[iv.start:iv.start + settings.samples_per_pose].mean(0),
                             iv.label) for iv in ivs if iv.samples >= settings.samples_per_pose]
    _check_saturation(data, ivs)
    six_means, chosen = _six_means(ivs)
    have_six = len(six_means) == 6
    method = settings.method
    if method == "auto":
        method = "multi" if len(ivs) >= settings.min_poses else "six"
        if method == "six" and not have_six:
            raise ImucalError(_too_few(len(ivs), settings.min_poses, six_means))
    if method == "multi" and len(ivs) < settings.min_poses:
        raise ImucalError(_too_few(len(ivs), settings.min_poses, six_means))

    samples = _pose_samples(data, ivs, None)
    norms_before = np.array([np.linalg.norm(iv.accel_mean) for iv in ivs])
    r0 = np.linalg.norm(samples, axis=1) - g
    residual_before = float(np.sqrt(np.mean(r0 * r0)))
    fit = None
    sigma = None
    cost = None
    if method == "six":
        if not have_six:
            missing = [o for o in sp.ORIENTATIONS if o not in six_means]
            raise ImucalError(
                f"six-position calibration needs every axis once up and once down; missing: "
                f"{', '.join(missing)} ({len(ivs)} still poses found). Record those poses, or use "
                "--method multi with 12 or more poses")
        res = sp.six_position(six_means, g)
        bias, matrix = res.bias, res.matrix
        scale = res.scale
        tri_scale, angles = mp.triangular_from_matrix(matrix)
        ivs = [ivs[chosen[o]] for o in sp.ORIENTATIONS]
        for o, iv in zip(sp.ORIENTATIONS, ivs, strict=True):
            iv.label = iv.label or o
        samples = _pose_samples(data, ivs, None)
        r0 = np.linalg.norm(samples, axis=1) - g
        residual_before = float(np.sqrt(np.mean(r0 * r0)))
        norms_before = np.array([np.linalg.norm(iv.accel_mean) for iv in ivs])
    else:
        start = None
        if settings.start in ("six", "auto") and have_six:
            r6 = sp.six_position(six_means, g)
            s6, a6 = mp.triangular_from_matrix(r6.matrix)
            start = (r6.bias, s6, a6)
        elif settings.start == "six":
            raise ImucalError("--start six needs all six axis-up/axis-down poses")
        fit = _accel_fit(data, ivs, g, start, settings.use)
        ups = np.array([(iv.accel_mean - fit.bias) @ fit.matrix.T for iv in ivs])
        missing = mp.missing_directions(ups)
        if fit.normal_condition > 1e8 or len(missing) > 1:
            raise ImucalError(
                "the poses are not diverse enough to separate bias, scale and non-orthogonality "
                f"(normal-matrix condition {fit.normal_condition:.1e}); no pose had "
                f"{', '.join(missing) or 'some directions'} pointing up — add poses with "
                "those axes up")
        bias, matrix, scale, angles = fit.bias, fit.matrix, fit.scale, fit.angles
        sigma = fit.sigma
        cost = fit.cost
    _sanity(bias, scale, angles, settings)
    cal_samples = (samples - bias) @ matrix.T
    r1 = np.linalg.norm(cal_samples, axis=1) - g
    residual_after = float(np.sqrt(np.mean(r1 * r1)))
    norms_after = np.array([np.linalg.norm((iv.accel_mean - bias) @ matrix.T) for iv in ivs])

    temperature = None
    if data.temp is not None:
        tt = np.concatenate([data.temp[iv.start:iv.stop] for iv in ivs])
        temperature = {"mean": float(tt.mean()), "min": float(tt.min()), "max": float(tt.max())}
        if tt.max() - tt.min() > 2.0:
            warnings.append(f"temperature changed by {tt.max() - tt.min():.1f} °C across the poses: "
                            "biases drift with temperature; let the sensor warm up first")

    # gyro
    ups = [(iv.accel_mean - bias) @ matrix.T for iv in ivs]
    ups = [u / np.linalg.norm(u) for u in ups]
    gb = gyro_bias([data.gyro[iv.start:iv.stop] for iv in ivs], ups, settings.latitude_deg,
                   settings.heading_deg, settings.clip)
    gyro_matrix = np.eye(3)
    gyro_sigma = None
    gyro_method = "bias only (still intervals)"
    gyro_resid = None
    if settings.heading_deg is not None and len(ivs) > 1:
        warnings.append("--heading applies the horizontal Earth rate to every pose: right only "
                        "if no pose was turned about the vertical")
    if settings.gyro_rotations and len(ivs) > MIN_ROTATIONS:
        trans, u0, u1 = _transitions(data, ivs, ups)
        if len(trans) >= MIN_ROTATIONS:
            gf = fit_gyro_rotations(data.gyro, data.t, gb.bias, trans, u0, u1)
            if gf.residual_rms < gf.residual_rms_start and _plausible(gf.matrix):
                gyro_matrix, gyro_sigma = gf.matrix, gf.sigma
                gyro_method = f"bias + scale/misalignment from {gf.transitions} rotations"
                gyro_resid = gf.residual_rms
            else:
                warnings.append("the rotations between poses did not give a plausible gyro "
                                "scale/misalignment; kept the bias only")
    return CalibrationResult(
        method=method, gravity=g, gravity_source=g_source, intervals=ivs,
        interval_source=iv_source, multiplier=mult, accel_bias=bias, accel_matrix=matrix,
        accel_scale=scale, accel_angles=angles, accel_sigma=sigma,
        residual_before=residual_before, residual_after=residual_after,
        norms_before=norms_before, norms_after=norms_after, gyro_bias=gb.bias,
        gyro_bias_sigma=gb.sigma, gyro_matrix=gyro_matrix, gyro_matrix_sigma=gyro_sigma,
        gyro_method=gyro_method, earth_rate=gb.earth_rate_removed, gyro_residual=gyro_resid,
        cost=cost, samples_used=int(len(samples)), temperature=temperature, warnings=warnings,
        source=data.name, multi_fit=fit,
    )


def _too_few(n: int, need: int, six_means: dict) -> str:
    have = ", ".join(sorted(six_means)) or "none"
    return (f"found {n} still pose(s); multi-position calibration needs at least {need} "
            f"({need - n} more), and six-position needs all six axis-up/down poses "
            f"(present: {have})")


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


def _sanity(bias, scale, angles, settings: CalibrationSettings) -> None:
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
                          f"{settings.max_angle_deg:g}°: the poses were probably not still or "
                          "the data are not one sensor's")


def _plausible(m: np.ndarray) -> bool:
    s = np.linalg.norm(np.linalg.inv(m), axis=1)
    return bool(np.all(np.abs(s - 1) < 0.2) and np.abs(m - np.diag(np.diag(m))).max() < 0.1)


def _transitions(data: ImuData, ivs: list[StillInterval], ups: list[np.ndarray]):
    trans, u0, u1 = [], [], []
    cuts = data.gaps[:, 0] if len(data.gaps) else np.zeros(0, int)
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
    """MPU-6050 offset registers: accelerometer deltas in ±16 g units (2048 LSB/g, even so bit 0
    — reserved — is kept), gyro offsets in ±1000 deg/s units (32.8 LSB per deg/s)."""
    acc = [-2 * int(round(b / mpu6050.G0 * 2048 / 2)) for b in result.accel_bias]
    gyr = [-int(round(math.degrees(b) * 32.8)) for b in result.gyro_bias]
    lines = [f"mpu.set{ax}AccelOffset(mpu.get{ax}AccelOffset() + ({d}));"
             for ax, d in zip("XYZ", acc, strict=True)]
    lines += [f"mpu.set{ax}GyroOffset({d});" for ax, d in zip("XYZ", gyr, strict=True)]
    return {"accel_offset_delta": acc, "gyro_offset": gyr, "arduino": lines}
