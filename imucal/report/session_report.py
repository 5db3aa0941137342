"""The report of a session (HTML or CSV) from the results :mod:`imucal.analysis.report_plan`
decided on and computed; this module only renders them."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from imucal.analysis.report_plan import ReportContent
from imucal.report import builder
from imucal.report.html_report import Report

if TYPE_CHECKING:
    from imucal.analysis.report_table import SampleRows
    from imucal.io.calibration_file import Calibration
    from imucal.io.load import SessionCounts


def add_sections(report: Report, c: ReportContent, prefix: str = "") -> None:
    builder.session_section(report, c.data, c.info, prefix, c.calibration_warning)
    spans = [(iv.start, iv.stop) for iv in c.calibration.intervals] if c.calibration else None
    builder.timeseries_section(report, c.raw, spans, prefix)
    if c.calibration is not None:
        builder.calibration_sections(report, c.calibration, prefix)
    if c.tempcal is not None:
        builder.tempcal_section(report, c.tempcal, prefix)
    if c.drift is not None:
        builder.drift_sections(report, c.drift, c.data, prefix)
    elif c.drift_note:  # still, but drift refused it: said in the section's place (T8-1)
        builder.no_drift_section(report, c.drift_note, prefix)
    for i, (fused, rmse) in enumerate(c.fused):
        builder.attitude_section(report, c.data, fused, c.q_true, rmse, f"{prefix}{i}")
    if c.sweep is not None:
        builder.sweep_section(report, c.sweep, prefix)


def write_html(path: str | Path, report: Report) -> None:
    Path(path).write_text(report.render(), encoding="utf-8")


def csv_columns(c: ReportContent) -> dict[str, np.ndarray]:
    """The per-sample table's columns: t, ax … gz, temp (calibrated when a calibration was
    applied), and roll_deg … qz when attitude was computed."""
    d = c.data
    cols = {"t": d.t}
    for i, k in enumerate(("ax", "ay", "az")):
        cols[k] = d.accel[:, i]
    for i, k in enumerate(("gx", "gy", "gz")):
        cols[k] = d.gyro[:, i]
    if d.temp is not None:
        cols["temp"] = d.temp
    if c.fused:
        fused = c.fused[0][0]
        r, p, y = fused.euler_deg()
        cols.update(roll_deg=r, pitch_deg=p, yaw_deg=y, qw=fused.q[:, 0], qx=fused.q[:, 1],
                    qy=fused.q[:, 2], qz=fused.q[:, 3])
    return cols


def write_csv(path: str | Path, c: ReportContent) -> None:
    """The per-sample table (:func:`csv_columns`): t as %.6f, the rest as %.9g (NaN as nan), by
    the block formatter; :func:`write_csv_reference` is the plain version it must equal."""
    from imucal.io.csv_format import write_columns

    write_columns(path, csv_columns(c), blank=False)


def write_csv_of_counts(path: str | Path, counts: SessionCounts,
                        cal: Calibration | None = None) -> None:
    """:func:`write_csv` of a still session's table (the samples, no attitude), a block at a
    time from its counts: converted (:func:`imucal.io.imu_data.sample_values`) and calibrated
    per block, the same bytes without the whole recording's float arrays (issue 19 item 1).
    Uncalibrated, each value is its count's: the text of every count made once
    (:func:`imucal.io.imu_csv.write_session_csv`, as ``imucal export``)."""
    if cal is None:
        from imucal.io.imu_csv import write_session_csv

        write_session_csv(path, counts.t, counts.raw, counts.config, counts.temperature)
        return
    from imucal.io.csv_format import write_blocks
    from imucal.io.imu_data import sample_values

    names = ["t", "ax", "ay", "az", "gx", "gy", "gz"] + (["temp"] if counts.temperature else [])

    def fill(s: int, e: int, block: np.ndarray) -> None:  # = apply_calibration's, per row
        accel, gyro, temp = sample_values(counts.raw[s:e], counts.config)
        model_temp = temp if cal.temperature is not None and counts.temperature else None
        block[:, 0] = counts.t[s:e]
        block[:, 1:4] = cal.apply_accel(accel, model_temp)
        block[:, 4:7] = cal.apply_gyro(gyro, model_temp)
        if counts.temperature:
            block[:, 7] = temp

    write_blocks(path, names, len(counts.t), fill, blank=False)


TABLE_BLOCK_VALUES = 1 << 16
"""Values per block of :func:`write_table`: the vectorised formatter's temporaries are ≈ 190 B
per value (:mod:`imucal.io.csv_cells`), ≈ 12 MB a block, not the 47 MB of 16 384 rows of the 15
columns of a table with attitude (issue 19 item 1)."""


def write_table(path: str | Path, t: np.ndarray, rows: SampleRows, rate_hz: float,
                temperature: bool, attitude: bool, block_rows: int | None = None) -> None:
    """:func:`write_csv` of a session's table a block of rows at a time
    (:func:`imucal.analysis.report_table.table_blocks`: the samples ``rows`` gives, and with
    ``attitude`` fuse's default method's), the same bytes without the recording's attitude
    or Euler arrays (issue 19 item 1). ``block_rows``: rows per block (by default those of
    :data:`TABLE_BLOCK_VALUES` values)."""
    from imucal.analysis.report_table import table_blocks, table_columns
    from imucal.io.csv_format import write_blocks

    names = table_columns(temperature, attitude)
    block = max(1024, TABLE_BLOCK_VALUES // len(names)) if block_rows is None else \
        int(block_rows)
    blocks = table_blocks(t, rows, rate_hz, temperature, attitude, block)

    def fill(s: int, e: int, out: np.ndarray) -> None:
        s0, e0, values = next(blocks)
        assert (s0, e0) == (s, e), ((s0, e0), (s, e))  # the same blocks, in order
        out[:] = values

    write_blocks(path, names, len(t), fill, blank=False, block_rows=block)


def write_csv_reference(path: str | Path, c: ReportContent) -> None:
    import pandas as pd

    pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", v)
                  for k, v in csv_columns(c).items()}).to_csv(path, index=False)


SUMMARY_COLUMNS = ("source", "table", "name", "axis", "value", "unit", "note")
"""The report's --summary CSV. ``note`` (the last column, added after the first six) holds the
caveats the HTML report prints under a table — the sensor moved during a drift recording, a
calibration's, temperature model's, attitude method's (fuse's) or gain sweep's warnings — on each
row they qualify; empty otherwise."""


def summary_rows(c: ReportContent, source: str = "") -> list[list]:
    """The summary table's rows (:data:`SUMMARY_COLUMNS`)."""
    rows = _summary_rows(c, source)
    notes = {table: "; ".join(result.warnings) for table, result in
             (("calibration", c.calibration), ("tempcal", c.tempcal), ("noise", c.drift),
              ("drift", c.drift), ("sweep", c.sweep))
             if result is not None and result.warnings}
    attitude = {f"{fused.method}_inclination_rmse": "; ".join(fused.warnings)
                for fused, _ in c.fused if fused.warnings}  # each method's row its own
    bounds = _noise_bounds(c)
    return [[*r, attitude.get(r[2], "") if r[1] == "attitude" else
             "; ".join(n for n in (notes.get(r[1], ""), bounds.get((r[2], r[3]), "")) if n)]
            for r in rows]


def _noise_bounds(c: ReportContent) -> dict[tuple[str, str], str]:
    """(name, axis) → the note of a noise term the Allan curve does not resolve: its upper
    bound (the value cell stays empty: not a measurement; finding T8-4)."""
    out: dict[tuple[str, str], str] = {}
    if c.drift is None:
        return out
    for sensor in ("accel", "gyro"):
        sd = c.drift.sensors[sensor]
        for term in ("white", "random_walk", "bias_instability"):
            for ax, ub in zip("xyz", sd.upper_bounds(term), strict=True):
                if ub is None:
                    continue
                out[(f"{sensor}_{term}", ax)] = (  # white: left out for another term (T9-3)
                    f"not resolved (the chosen noise model leaves it out: another term "
                    f"describes the short τ): at most {ub:.3g}" if term == "white" else
                    f"not resolved (the recording is too short): at most {ub:.3g}; record "
                    "longer")
    return out


def _summary_rows(c: ReportContent, source: str = "") -> list[list]:
    rows = []
    cal = c.calibration
    if cal is not None:
        # a term the accelerometer model held at its default rather than estimating (the
        # bias-only model's scale 1, the 3- and 6-parameter models' angles 0) is NaN: not a
        # measurement (a batch leaves it out of its statistics, docs/batch.md)
        model = cal.accel_model if cal.method != "six" else None
        scale = cal.accel_scale if model != 3 else np.full(3, np.nan)
        angles = cal.accel_angles if model not in (3, 6) else np.full(3, np.nan)
        sig = cal.accel_sigma  # the 1σ the HTML prints after "±" (calibrate --json's)
        nan3 = np.full(3, np.nan)
        bias_sig = None if sig is None else sig[0:3]
        scale_sig = None if sig is None else (sig[3:6] if model != 3 else nan3)
        angle_sig = None if sig is None else (sig[6:9] if model not in (3, 6) else nan3)
        # the gyro's scale (calibrate --json's gyro.scale: the rows of matrix⁻¹), NaN when the
        # matrix was not fitted (bias only: the identity; the batch's not-estimated rule)
        gscale = np.linalg.norm(np.linalg.inv(cal.gyro_matrix), axis=1) \
            if cal.gyro_matrix_sigma is not None else nan3
        for i, ax in enumerate("xyz"):
            rows.append([source, "calibration", "accel_bias", ax, cal.accel_bias[i], "m/s²"])
            if bias_sig is not None:
                rows.append([source, "calibration", "accel_bias_sigma", ax, bias_sig[i], "m/s²"])
            rows.append([source, "calibration", "accel_scale", ax, scale[i], ""])
            if scale_sig is not None:
                rows.append([source, "calibration", "accel_scale_sigma", ax, scale_sig[i], ""])
            rows.append([source, "calibration", "gyro_bias", ax, cal.gyro_bias[i], "rad/s"])
            rows.append([source, "calibration", "gyro_bias_sigma", ax, cal.gyro_bias_sigma[i],
                         "rad/s"])
            rows.append([source, "calibration", "gyro_scale", ax, gscale[i], ""])
        for i, name in enumerate(("alpha_yz", "alpha_zy", "alpha_zx")):
            rows.append([source, "calibration", name, "", math.degrees(angles[i]), "deg"])
            if angle_sig is not None:
                rows.append([source, "calibration", f"{name}_sigma", "",
                             math.degrees(angle_sig[i]), "deg"])
        rows.append([source, "calibration", "residual_rms_before", "", cal.residual_before,
                     "m/s²"])
        rows.append([source, "calibration", "residual_rms_after", "", cal.residual_after, "m/s²"])
    if c.tempcal is not None:
        sp = c.tempcal.spread()
        for sensor, fit, unit in (("accel", c.tempcal.accel, "m/s²"),
                                  ("gyro", c.tempcal.gyro, "rad/s")):
            for i, ax in enumerate("xyz"):
                rows.append([source, "tempcal", f"{sensor}_order", ax, fit.orders[i], ""])
                rows.append([source, "tempcal", f"{sensor}_residual_rms", ax,
                             fit.residual_rms[i], unit])
                rows.append([source, "tempcal", f"{sensor}_spread_before", ax,
                             sp[sensor]["before"][i], unit])
                rows.append([source, "tempcal", f"{sensor}_spread_after", ax,
                             sp[sensor]["after"][i], unit])
                b, a = sp[sensor]["before"][i], sp[sensor]["after"][i]
                rows.append([source, "tempcal", f"{sensor}_spread_reduction", ax,
                             1 - a / b if b > 0 else "", ""])  # the HTML's "reduction"
    if c.drift is not None:
        rows += _noise_rows(c, source)
        rows += _drift_rows(c, source)
    for fused, rmse in c.fused:
        rows.append([source, "attitude", f"{fused.method}_inclination_rmse", "",
                     "" if rmse is None else rmse, "deg"])
    if c.sweep is not None:
        sw = c.sweep
        for i, (v, s) in enumerate(zip(sw.values, sw.scores, strict=True)):
            rows.append([source, "sweep", f"{sw.method}_{sw.parameter}={v:g}", "", s, "deg"])
            if sw.equivalent_time_constant_s is not None:  # the HTML's T = K·dt/(1−K) column
                rows.append([source, "sweep", f"{sw.method}_{sw.parameter}={v:g}_time_constant",
                             "", float(sw.equivalent_time_constant_s[i]), "s"])
        rows.append([source, "sweep", f"{sw.method}_best_{sw.parameter}", "", sw.best, ""])
        if math.isfinite(sw.best_score):
            rows.append([source, "sweep", f"{sw.method}_best_score", "", sw.best_score, "deg"])
        if math.isfinite(sw.best_time_constant_s):
            rows.append([source, "sweep", f"{sw.method}_best_time_constant", "",
                         sw.best_time_constant_s, "s"])
    return rows


NOISE_TERMS = ("white", "random_walk", "bias_instability", "quantization", "gauss_markov")
"""The noise table's terms, in the summary's order (the first three its rows of old; the
quantisation and Gauss–Markov rows, which the HTML shows too, after them: finding T12-6)."""


def _noise_units(sensor: str) -> dict[str, str]:
    from imucal.analysis.drift import TERM_UNITS, UNITS

    u, ud, ur = UNITS[sensor]
    return {"white": ud, "random_walk": ur, "bias_instability": u,
            "quantization": TERM_UNITS[sensor][0], "gauss_markov": u}


def _noise_rows(c: ReportContent, source: str) -> list[list]:
    """Every noise term the HTML table shows, per axis, each with its 1σ (``NAME_sigma``: half
    the width of drift's 68 % interval, ``noise_terms[axis].terms[term].ci68``) where drift
    gives the interval; a term the curve does not show has an empty value (no 1σ row). The
    Gauss–Markov term only when a hump was fitted on some axis (as the HTML), with its
    correlation time ``NAME_tau_c`` (s)."""
    assert c.drift is not None
    rows: list[list] = []
    for sensor in ("accel", "gyro"):
        sd = c.drift.sensors[sensor]
        units = _noise_units(sensor)
        for term in NOISE_TERMS:
            vals = sd.term(term)
            if term == "gauss_markov" and all(v is None for v in vals):
                continue
            name = f"{sensor}_{term}"
            for ax, v, f in zip("xyz", vals, sd.fits, strict=True):
                rows.append([source, "noise", name, ax, "" if v is None else v, units[term]])
                ci = f.terms[term].ci
                if v is not None and ci is not None:
                    rows.append([source, "noise", f"{name}_sigma", ax, (ci[1] - ci[0]) / 2,
                                 units[term]])
            if term == "gauss_markov":
                for ax, tc in zip("xyz", sd.correlation_times(), strict=True):
                    rows.append([source, "noise", f"{name}_tau_c", ax, "" if tc is None else tc,
                                 "s"])
    return rows


def _drift_rows(c: ReportContent, source: str) -> list[list]:
    """The HTML's drift table ("Drift over time and against temperature"): each sensor's
    clipped mean with its 1σ (drift --json's ``clipped_mean``, ``clipped_mean_sigma``) and
    trend per hour with its 1σ (``drift_trend_per_hour``, ``drift_trend_sigma_per_hour``; a 1σ
    not determined is an empty value)."""
    from imucal.analysis.drift import UNITS

    assert c.drift is not None
    rows: list[list] = []
    for sensor in ("accel", "gyro"):
        sd = c.drift.sensors[sensor]
        u = UNITS[sensor][0]
        trend_sig = np.full(3, np.nan) if sd.trend_sigma_per_hour is None else \
            sd.trend_sigma_per_hour
        for ax, m, ms in zip("xyz", sd.clipped_mean, sd.clipped_sigma, strict=True):
            rows.append([source, "drift", f"{sensor}_clipped_mean", ax, float(m), u])
            rows.append([source, "drift", f"{sensor}_clipped_mean_sigma", ax, float(ms), u])
        for ax, v, e in zip("xyz", sd.trend_per_hour, trend_sig, strict=True):
            rows.append([source, "drift", f"{sensor}_trend_per_hour", ax, float(v), f"{u}/h"])
            rows.append([source, "drift", f"{sensor}_trend_per_hour_sigma", ax,
                         float(e) if math.isfinite(e) else "", f"{u}/h"])
    return rows


def write_summary(path: str | Path, rows: list[list]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(SUMMARY_COLUMNS)
        w.writerows(rows)
