"""Report sections from analysis results: each section appears when its data exist."""

from __future__ import annotations

import math

import numpy as np

from imucal.algo import quaternion as quat
from imucal.io.calibration_file import CALIBRATION_APPLIED
from imucal.mpu6050 import G0
from imucal.report import plots
from imucal.report.html_report import Report, Section


def _f(v, fmt="%.4g"):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt % v


def session_section(report: Report, data, info: dict | None = None, prefix: str = "",
                    calibration_warning: str | None = None) -> None:
    s = report.add(Section(f"{prefix}session", f"Session: {data.name}"))
    rows = [["samples", f"{data.n:,}"], ["duration", f"{data.duration_s:.2f} s"],
            ["rate", f"{data.rate_hz:.3f} Hz"], ["source", data.source],
            ["dropped samples", f"{data.dropped} in {len(data.gaps)} gap(s)"]]
    if len(data.restarts):
        rows.append(["device restarts", f"{len(data.restarts)} (each a segment boundary)"])
    if data.temp is not None:
        rows.append(["temperature", f"{np.min(data.temp):.2f} … {np.max(data.temp):.2f} °C"])
    cfg = data.config
    if cfg is not None:
        rows += [["ranges", f"±{cfg.accel_range_g} g, ±{cfg.gyro_range_dps} deg/s"],
                 ["DLPF / divider", f"{cfg.dlpf_cfg} / {cfg.smplrt_div}"],
                 ["firmware", cfg.firmware_version or "—"], ["host", cfg.host or "—"],
                 ["start", cfg.start_time or "—"]]
        if cfg.note:
            rows.append(["note", cfg.note])
    if info and info.get("truncated"):
        rows.append(["file", f"truncated: {info.get('truncation', '')}"])
    if CALIBRATION_APPLIED in data.notes:
        rows.append(["calibration", "applied (--calibration): the sections show the corrected "
                     "samples"])
    s.table(["", "value"], rows)
    if calibration_warning:
        s.text("warning: " + calibration_warning, "note")
    if len(data.gaps):
        s.heading("Gaps")
        s.table(["at t, s", "sample", "samples lost"],
                [[f"{data.t[i]:.3f}", int(i), int(m)] for i, m in data.gaps[:50]])
    if len(data.restarts):
        s.heading("Device restarts")
        s.table(["at t, s", "sample", "gap before, s (host clock)"],
                [[f"{data.t[i]:.3f}", int(i), f"{data.t[i] - data.t[i - 1]:.3f}"]
                 for i in data.restarts[:50]])
    for n in data.notes:
        s.text(n, "note")


def timeseries_section(report: Report, data, spans=None, prefix: str = "") -> None:
    s = report.add(Section(f"{prefix}timeseries", "Raw time series"))
    cuts = data.cuts()  # the gaps and the device's restarts
    gaps = [data.t[i] for i in cuts] if len(cuts) else None
    span_t = [(data.t[a], data.t[min(b, data.n) - 1]) for a, b in spans] if spans else None
    s.plot(plots.time_series(data.t, data.accel, data.gyro, span_t, gaps),
           "Min/max envelope per bucket (shaded) and bucket mean (line); shaded yellow: still "
           "intervals used for calibration; dotted: gaps from dropped samples"
           + (", and the device's restarts." if len(data.restarts) else "."))


def calibration_sections(report: Report, result, prefix: str = "") -> None:
    s = report.add(Section(f"{prefix}intervals", "Static intervals and pose norms"))
    s.text(f"{len(result.intervals)} still poses from {result.interval_source}"
           + (f" (threshold multiplier {result.multiplier:g})" if result.multiplier else ""))
    s.plot(plots.pose_norms(result.norms_before, result.norms_after, result.gravity),
           "Accelerometer norm of every pose's mean before and after calibration, against g.")
    c = report.add(Section(f"{prefix}calibration", "Calibration"))
    sig = result.accel_sigma

    def pm(v, sv, fmt):
        return fmt % v + ("" if sv is None else " ± " + fmt % sv)

    rows = [["bias, mg"] + [pm(result.accel_bias[i] / G0 * 1e3,
                                None if sig is None else sig[i] / G0 * 1e3, "%.2f")
                            for i in range(3)],
            ["scale error, %"] + [pm((result.accel_scale[i] - 1) * 100,
                                     None if sig is None else sig[3 + i] * 100, "%.3f")
                                  for i in range(3)],
            ["non-orthogonality α (yz, zy, zx), deg"] + [
                pm(math.degrees(result.accel_angles[i]),
                   None if sig is None else math.degrees(sig[6 + i]), "%.3f") for i in range(3)]]
    c.heading(f"Accelerometer ({result.method}-position, g = {result.gravity:.5f} m/s²)")
    c.table(["parameter", "x", "y", "z"], rows)
    c.text(f"g: {result.gravity_source}"  # session 8 T8-17: report takes them too
           .replace("give --gravity or --latitude", "report --gravity or --latitude") + ".",
           "note")
    if getattr(result, "model_reason", ""):
        c.text(f"Model: {result.model_reason}.", "note")
    c.text(f"|a| − g residual RMS: {result.residual_before * 1e3:.2f} mm/s² before, "
           f"{result.residual_after * 1e3:.2f} mm/s² after, over {result.samples_used:,} samples.")
    c.heading("Gyroscope")
    c.table(["parameter", "x", "y", "z"],
            [["bias, deg/s"] + [pm(math.degrees(result.gyro_bias[i]),
                                   math.degrees(result.gyro_bias_sigma[i]), "%.4f")
                                for i in range(3)],
             ["scale error, %"] + [f"{(v - 1) * 100:.3f}" for v in
                                   np.linalg.norm(np.linalg.inv(result.gyro_matrix), axis=1)]])
    c.text(f"{result.gyro_method}; Earth rate: {result.earth_rate}.", "note")
    for w in result.warnings:
        c.text("warning: " + w, "note")


_UNITS = {"accel": ("m/s²", 1e3 / G0, "mg"), "gyro": ("rad/s", 180 / math.pi, "deg/s")}


def no_drift_section(report: Report, why: str, prefix: str = "") -> None:
    """The drift section of a still recording drift refused: why, in its place."""
    s = report.add(Section(f"{prefix}allan", "Allan deviation and noise parameters"))
    s.text(f"Not computed: {why}")


def drift_sections(report: Report, result, data, prefix: str = "") -> None:
    s = report.add(Section(f"{prefix}allan", "Allan deviation and noise parameters"))
    svgs = []
    rows = []
    bounded = False
    for name in ("gyro", "accel"):
        sd = result.sensors[name]
        a = sd.allan
        taus = np.exp(np.linspace(np.log(a.tau[0]), np.log(a.tau[-1]), 80))
        models = [f.model(taus) if f.coefficients.any() else None for f in sd.fits]
        svgs.append(plots.allan(a.tau, a.adev, a.ci_low, a.ci_high, taus, models,
                                _UNITS[name][0], f"{name}: ADEV with 68 % confidence band, "
                                "fitted noise model dashed"))
        for term, label in (("white", "noise density"), ("bias_instability", "bias instability"),
                            ("random_walk", "random walk"), ("quantization", "quantisation")):
            vals = sd.term(term)
            rng = sd.ranges(term)
            # a term the curve does not resolve: its upper bound, as drift shows it (T8-4)
            cells = [_f(v, "%.3e") if v is not None or ub is None else f"≤ {ub:.3e}"
                     for v, ub in zip(vals, sd.upper_bounds(term), strict=True)]
            bounded |= any(c.startswith("≤") for c in cells)
            rows.append([f"{name} {label}"] + cells
                        + ["; ".join("—" if r is None else f"{r[0]:.3g}–{r[1]:.3g} s" for r in rng)])
        if any(v is not None for v in sd.term("gauss_markov")):  # a hump the fit shows
            rows.append([f"{name} Gauss–Markov σ (τc)"]
                        + [_f(v, "%.3e") + ("" if c is None else f" ({c:.3g} s)")
                           for v, c in zip(sd.term("gauss_markov"), sd.correlation_times(),
                                           strict=True)]
                        + ["; ".join("—" if r is None else f"{r[0]:.3g}–{r[1]:.3g} s"
                                     for r in sd.ranges("gauss_markov"))])
    s.plots(svgs)
    s.table(["parameter (SI units)", "x", "y", "z", "τ range used"], rows)
    if bounded:
        s.text("≤ : not resolved, an upper bound (the random walk's from the longest τ: "
               "record longer; the noise density's from the shortest, where the chosen model "
               "has another term, e.g. quantisation); — : the curve does not show the term.",
               "note")
    k = result.kalibr()
    upper = {n.split(":", 1)[0] for n in k["notes"] if ": an upper bound" in n}

    def kv(key: str) -> str:  # an upper bound marked as one, as Kalibr's imu.yaml does
        return ("≤ " if key in upper else "") + _f(k[key], "%.3e")

    s.text(f"Kalibr (worst axis): accelerometer {kv('accelerometer_noise_density')} "
           f"m/s²/√Hz, {kv('accelerometer_random_walk')} m/s³/√Hz; gyroscope "
           f"{kv('gyroscope_noise_density')} rad/s/√Hz, "
           f"{kv('gyroscope_random_walk')} rad/s²/√Hz; update rate "
           f"{k['update_rate']:.4g} Hz" + (" (≤ : an upper bound, not resolved: record "
                                             "longer)." if upper else "."))
    s.text("; ".join(result.fit_start_lines()) + ".")
    d = report.add(Section(f"{prefix}drift", "Drift over time and against temperature"))
    svgs = []
    for name in ("gyro", "accel"):
        sd = result.sensors[name]
        unit, scale, label = _UNITS[name]
        svgs.append(plots.drift_series(sd.series_t, sd.series, label, scale,
                                       f"{name}: clipped window estimates (C = "
                                       f"{result.settings.clip.window})"))
        if sd.temp_slope is not None and sd.series_temp is not None:
            svgs.append(plots.versus_temperature(sd.series_temp, sd.series, label, scale,
                                                 f"{name} against temperature"))
    d.plots(svgs)
    rows = [[f"{n} clipped mean"] + [f"{v * _UNITS[n][1]:.4f} {_UNITS[n][2]}"
                                     for v in result.sensors[n].clipped_mean] for n in ("gyro", "accel")]
    from imucal.report.numbers import trend_cell

    for n in ("gyro", "accel"):  # with the trend's 1σ (session 8 T8-13)
        sd = result.sensors[n]
        sig = [math.nan] * 3 if sd.trend_sigma_per_hour is None else sd.trend_sigma_per_hour
        rows.append([f"{n} trend per hour"] + [f"{trend_cell(v, e, _UNITS[n][1], '%.4f')} "
                                               f"{_UNITS[n][2]}"
                                               for v, e in zip(sd.trend_per_hour, sig,
                                                               strict=True)])
    d.table(["", "x", "y", "z"], rows)
    for w in result.warnings:
        d.text("warning: " + w, "note")


def tempcal_section(report: Report, result, prefix: str = "") -> None:
    """The temperature model (imucal.analysis.tempcal): bias against temperature with the fit,
    the residual after the correction, and the table of orders, residuals and spreads."""
    s = report.add(Section(f"{prefix}tempcal", "Temperature calibration"))
    lo, hi = result.valid_range_c
    s.text(f"Still recording through {result.span_c:.1f} °C ({lo:.2f} … {hi:.2f} °C, the valid "
           f"range; {result.rise_rate_c_per_min:+.2f} °C/min on average), "
           f"{result.gyro.bins.temp_c.size} bins of {result.settings.bin_width_c:g} °C. "
           f"Changes are relative to {result.reference_temperature_c:.2f} °C"
           + (", the temperature of the static calibration." if result.static is not None
              else "."))
    cur = result.curves()
    svgs = []
    for name in ("gyro", "accel"):
        c = cur[name]
        _, scale, label = _UNITS[name]
        svgs.append(plots.temperature_model(c["bin_temp_c"], c["bin_change"], c["grid_temp_c"],
                                            c["fit_change"], c["residual"], c["rejected"],
                                            label, scale, f"{name}: bias against temperature, "
                                            "fitted polynomial, and residual after correction"))
    s.plots(svgs)
    sp = result.spread()
    rows = []
    for name, fit in (("gyro", result.gyro), ("accel", result.accel)):
        _, scale, label = _UNITS[name]
        for i, ax in enumerate("xyz"):
            b, a = sp[name]["before"][i], sp[name]["after"][i]
            rows.append([f"{name} {ax}", fit.orders[i], f"{fit.residual_rms[i] * scale:.4f}",
                         f"{b * scale:.4f}", f"{a * scale:.4f}",
                         f"{(1 - a / b) * 100:.1f} %" if b > 0 else "—"])
    s.table(["axis", "order", "residual RMS", "spread before", "spread after", "reduction"],
            rows)
    s.text("Units: deg/s (gyro), mg (accelerometer). Spread: largest minus smallest bin value.",
           "note")
    if result.truth is not None:
        g = max(result.truth["gyro"]) * 180 / math.pi
        a = max(result.truth["accel"]) * 1e3 / G0
        s.text(f"Against the simulator's truth: the fitted change is within {g:.4f} deg/s "
               f"(gyro) and {a:.4f} mg (accelerometer) across the valid range.")
    for w in result.warnings:
        s.text("warning: " + w, "note")


def reference_rows(q: np.ndarray, q_true: np.ndarray, ok: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The reference's roll, pitch and unwrapped yaw (N×3, deg; identity where ``ok`` is
    False) and the inclination error of ``q`` against it (N, deg; NaN where not ``ok``),
    made :data:`quaternion.BLOCK` rows at a time (every value its row's, the yaw unwrapped
    across the blocks by :class:`quaternion.Unwrap`): the whole arrays' result to the bit,
    without their N×4 copies and temporaries (tester2-5 R5: +148 MB at 1.2 M samples)."""
    n = len(q_true)
    ref = np.empty((n, 3))
    err = np.empty(n)
    unwrap = quat.Unwrap()
    for a in range(0, n, quat.BLOCK):
        b = min(a + quat.BLOCK, n)
        qt = np.where(ok[a:b, None], q_true[a:b], [1, 0, 0, 0])
        r, p, y = quat.to_euler(qt)
        ref[a:b, 0], ref[a:b, 1], ref[a:b, 2] = r, p, unwrap.next(y)
        err[a:b] = quat.inclination_error(q[a:b], qt)
    np.degrees(ref, out=ref)
    np.degrees(err, out=err)
    err[~ok] = np.nan
    return ref, err


def attitude_section(report: Report, data, fused, q_true=None, rmse=None,
                     prefix: str = "", title: str = "Attitude") -> None:
    s = report.add(Section(f"{prefix}attitude", f"{title} ({fused.method})"))
    eul = np.stack(fused.euler_deg(), axis=1)
    ref = err = None
    if q_true is not None:
        ok = np.all(np.isfinite(q_true), axis=1)
        if ok.any():
            ref, err = reference_rows(fused.q, q_true, ok)
            # yaw of 6-axis filters has an arbitrary start: show it relative to the reference
            eul[:, 2] += ref[0, 2] - eul[0, 2]
    s.plot(plots.attitude(data.t, eul, ref, err, fused.method),  # names only what is drawn
           "Roll, pitch, yaw (deg)"
           + ("; dashed: reference; bottom: inclination error." if ref is not None else "."))
    if rmse is not None:
        s.text(f"Inclination RMSE against the reference: {rmse:.3f}°.")
    from imucal.analysis.fuse import ACCEL_YAW_NOTE  # not estimated (session 6 T6-10)

    s.text(ACCEL_YAW_NOTE.capitalize() + "." if fused.method == "accel" else
           "Yaw comes from the gyro alone (6 axes have no heading reference) and drifts.", "note")
    for w in getattr(fused, "warnings", None) or []:  # what fuse warns (session 4, T7)
        s.text("warning: " + w, "note")


def sweep_section(report: Report, res, prefix: str = "") -> None:
    s = report.add(Section(f"{prefix}sweep", f"Gain sweep ({res.method})"))
    ylabel = "inclination RMSE, deg" if res.score_kind == "inclination_rmse_deg" else \
        "reference-free score, deg"
    tcs = getattr(res, "time_constants_s", None)
    if tcs is not None:  # the time constant on a log axis (the complementary K = T/(T + dt))
        name = "T" if res.method != "quaternion" else "τ"
        label = f"best {name} = {res.best_time_constant_s:.3g} s" + (
            f" (K = {res.best:.5g})" if res.method == "complementary" else "")
        s.plot(plots.sweep_curve(tcs, res.scores, res.best, f"{name}, s (log)", ylabel,
                                 log_x=True, best_label=label))
    else:
        s.plot(plots.sweep_curve(res.values, res.scores, res.best, res.parameter, ylabel))
    rows = []
    for i, v in enumerate(res.values):
        row = [f"{v:g}", f"{res.scores[i]:.3f}"]
        if res.equivalent_time_constant_s is not None:
            e = res.equivalent_time_constant_s[i]
            row.append("∞" if not math.isfinite(e) else f"{e:.3g}")
        rows.append(row)
    header = [res.parameter, ylabel] + (["T = K·dt/(1−K), s"]
                                        if res.equivalent_time_constant_s is not None else [])
    s.table(header, rows)
    if res.method == "complementary" and tcs is not None:
        s.text(f"Best gain K = {res.best:.5g}, T = K·dt/(1 − K) = {res.best_time_constant_s:.3g} s "
               f"({res.best_score:.3f}°).")
    else:
        s.text(f"Best {res.parameter}: {res.best:.4g}.")
    for w in getattr(res, "warnings", None) or []:  # what sweep warns (session 4, T7)
        s.text("warning: " + w, "note")
