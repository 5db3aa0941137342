"""One session → the results a report shows, and the report itself (HTML or CSV)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imucal.report import builder
from imucal.report.html_report import Report


@dataclass
class ReportContent:
    data: object
    raw: object
    info: dict | None = None
    calibration: object | None = None
    calibration_note: str | None = None
    drift: object | None = None
    fused: list = field(default_factory=list)
    """[(FuseResult, rmse or None)]"""
    q_true: np.ndarray | None = None
    sweep: object | None = None


def analyse(raw, *, info=None, calibration=None, attitude=None, method: str | None = None,
            q_true=None, progress=None) -> ReportContent:
    """Run what the session supports: calibration when it holds still poses, drift and noise
    when it is still, attitude (and a gain sweep against truth) when it moves."""
    from imucal.analysis.drift import drift
    from imucal.analysis.fuse import (
        fuse,
        inclination_rmse_deg,
        quasi_static,
        sweep,
    )
    from imucal.analysis.fuse_settings import DEFAULT_FUSE, fuse_settings
    from imucal.errors import ImucalError
    from imucal.io.calibration_file import apply_calibration

    def step(msg):
        if progress is not None:
            progress(msg)

    data = apply_calibration(raw, calibration) if calibration is not None else raw
    content = ReportContent(data=data, raw=raw, info=info, q_true=q_true)
    still = float(quasi_static(raw, min_s=1.0).mean()) if raw.n > 10 else 0.0
    if raw.poses or 0.2 < still < 0.97:
        step("calibrating")
        content.calibration, content.calibration_note = builder.try_calibrate(raw)
    if still >= 0.97 and raw.n >= 1000:
        step("drift and Allan deviation")
        try:
            content.drift = drift(data)
        except ImucalError:
            content.drift = None  # e.g. a flight log whose gaps leave no whole window

    moving = still < 0.97 and content.calibration is None
    if attitude is not None:
        content.fused.append((attitude, inclination_rmse_deg(attitude.q, q_true)
                              if q_true is not None else None))
    elif method is not None or moving or (q_true is not None and raw.log_info is not None):
        step("attitude")
        r = fuse(data, fuse_settings(method) if method is not None else DEFAULT_FUSE)
        content.fused.append((r, inclination_rmse_deg(r.q, q_true) if q_true is not None
                              else None))
    if content.fused and q_true is not None and content.fused[0][0].method in (
            "complementary", "compensation", "quaternion"):
        step("gain sweep")
        content.sweep = sweep(data, content.fused[0][0].method, None, q_true)
    return content


def add_sections(report: Report, c: ReportContent, prefix: str = "") -> None:
    builder.session_section(report, c.data, c.info, prefix)
    spans = [(iv.start, iv.stop) for iv in c.calibration.intervals] if c.calibration else None
    builder.timeseries_section(report, c.raw, spans, prefix)
    if c.calibration is not None:
        builder.calibration_sections(report, c.calibration, prefix)
    if c.drift is not None:
        builder.drift_sections(report, c.drift, c.data, prefix)
    for i, (fused, rmse) in enumerate(c.fused):
        builder.attitude_section(report, c.data, fused, c.q_true, rmse, f"{prefix}{i}")
    if c.sweep is not None:
        builder.sweep_section(report, c.sweep, prefix)


def write_html(path: str | Path, report: Report) -> None:
    Path(path).write_text(report.render(), encoding="utf-8")


def write_csv(path: str | Path, c: ReportContent) -> None:
    """Per-sample table: t, ax … gz, temp (calibrated when a calibration was applied), and
    roll_deg … qz when attitude was computed."""
    import pandas as pd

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
    pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", v) for k, v in cols.items()}
                 ).to_csv(path, index=False)


def summary_rows(c: ReportContent, source: str = "") -> list[list]:
    rows = []
    cal = c.calibration
    if cal is not None:
        for i, ax in enumerate("xyz"):
            rows.append([source, "calibration", "accel_bias", ax, cal.accel_bias[i], "m/s²"])
            rows.append([source, "calibration", "accel_scale", ax, cal.accel_scale[i], ""])
            rows.append([source, "calibration", "gyro_bias", ax, cal.gyro_bias[i], "rad/s"])
        for i, name in enumerate(("alpha_yz", "alpha_zy", "alpha_zx")):
            rows.append([source, "calibration", name, "", math.degrees(cal.accel_angles[i]), "deg"])
        rows.append([source, "calibration", "residual_rms_after", "", cal.residual_after, "m/s²"])
    if c.drift is not None:
        for sensor, units in (("accel", ("m/s²/√Hz", "m/s³/√Hz", "m/s²")),
                              ("gyro", ("rad/s/√Hz", "rad/s²/√Hz", "rad/s"))):
            sd = c.drift.sensors[sensor]
            for term, unit in zip(("white", "random_walk", "bias_instability"), units,
                                  strict=True):
                for ax, v in zip("xyz", sd.term(term), strict=True):
                    rows.append([source, "noise", f"{sensor}_{term}", ax,
                                 "" if v is None else v, unit])
    for fused, rmse in c.fused:
        rows.append([source, "attitude", f"{fused.method}_inclination_rmse", "",
                     "" if rmse is None else rmse, "deg"])
    if c.sweep is not None:
        for v, s in zip(c.sweep.values, c.sweep.scores, strict=True):
            rows.append([source, "sweep", f"{c.sweep.method}_{c.sweep.parameter}={v:g}", "", s,
                         "deg"])
        rows.append([source, "sweep", f"{c.sweep.method}_best_{c.sweep.parameter}", "",
                     c.sweep.best, ""])
    return rows


def write_summary(path: str | Path, rows: list[list]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "table", "name", "axis", "value", "unit"])
        w.writerows(rows)
