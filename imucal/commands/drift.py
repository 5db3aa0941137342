"""`imucal drift`: drift statistics and noise parameters of a still recording."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from imucal.algo.clipped_stats import Basic
from imucal.analysis.drift_settings import DEFAULT_DRIFT, TauSpacing
from imucal.commands.common import (
    ACCEL_RANGE,
    ACCEL_UNIT,
    GYRO_RANGE,
    GYRO_UNIT,
    AccelRange,
    AccelUnit,
    CalibrationPath,
    GyroRange,
    GyroUnit,
    ImuInstance,
    InputPath,
    JsonFlag,
    LogTopic,
    OutputForce,
    console,
    duration_text,
    load_input,
    naming_input,
    print_json,
    print_log_source,
    warn,
    with_load_warnings,
)
from imucal.mpu6050 import G0


def drift_cmd(
    session: InputPath,
    calibration: CalibrationPath = None,
    window: Annotated[int, typer.Option(help="C: samples per window of the clipped drift "
                                        "estimate (thesis: 100).")] = 100,
    clip: Annotated[float, typer.Option(help="k: clip each window's samples to basic ± k·σ.")]
    = 1.0,
    basic: Annotated[Basic, typer.Option(help="The value clipping centres on: mean (the window's "
                                       "mean), median, or running (the previous window's "
                                       "estimate).")] = Basic(DEFAULT_DRIFT.clip.basic),
    tau: Annotated[TauSpacing, typer.Option(help="Allan τ spacing: octave (1, 2, 4, … samples) or log "
                                     "(10 per decade).")] = TauSpacing(DEFAULT_DRIFT.tau_spacing),
    dlpf: Annotated[int | None, typer.Option(
        "--dlpf", help="DLPF_CFG 0..6 of an input that does not record it (a CSV from an "
        "MPU-6050): the noise fit starts at 1/its bandwidth, as for a session.",
        show_default=False)] = None,
    bandwidth_hz: Annotated[float | None, typer.Option(
        "--bandwidth-hz", help="The samples' low-pass bandwidth (Hz) of an input that does "
        "not record its DLPF (a CSV, a flight log): the noise fit starts at 1/bandwidth. "
        "Without it (or --dlpf) the start is found from the Allan curve's low-pass peak.",
        show_default=False)] = None,
    kalibr: Annotated[Path | None, typer.Option(
        "--kalibr", help="Write Kalibr's imu.yaml (worst axis per sensor, update_rate).",
        show_default=False)] = None,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
    force: OutputForce = False,
) -> None:
    """How much the gyro and accelerometer drift, and how noisy they are.

    The drift estimate is the thesis' windowed mean with outlier clipping; the noise terms
    (white-noise density, bias instability, random walk, quantisation) come from the
    overlapping Allan deviation, with confidence intervals. Record the sensor still, after it
    has warmed up; an hour or more shows the random walk."""
    from imucal.algo.clipped_stats import ClipSettings
    from imucal.analysis.drift_settings import DriftSettings
    from imucal.api import drift
    from imucal.io.kalibr import write_kalibr_yaml
    from imucal.io.output import KALIBR, atomic_output, check_outputs
    from imucal.logs.common import log_source

    check_outputs({"--kalibr": kalibr}, {"": session, "--calibration": calibration},
                  writes={"--kalibr": KALIBR}, force=force, json=json_out)
    settings = DriftSettings(clip=ClipSettings(window, clip, basic.value), tau_spacing=tau.value,
                             bandwidth_hz=bandwidth_hz, dlpf_cfg=dlpf)
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration,
                      imu=imu, topic=topic, truth=False)
    with naming_input(data):
        result = drift(data, settings)
    for w in result.warnings:
        warn(w)
    obj = result.to_json()
    if kalibr is not None:
        note = f"from {data.name}" + ("" if (src := log_source(data)) is None else f" ({src})")
        if result.dlpf_cfg is not None:
            note += f"; DLPF_CFG {result.dlpf_cfg} (check its bandwidth against update_rate)"
        else:
            note += "; noise fit " + ", ".join(f"{name} {result.sensors[name].fit_start.short()}"
                                               for name in ("accel", "gyro"))
        with atomic_output(kalibr) as tmp:
            write_kalibr_yaml(tmp, result.kalibr(), topic=data.ros_topic, note=note)
    if json_out:
        print_json(with_load_warnings(obj, data))
        return
    _print(result, data)
    if kalibr is not None:
        console.print(f"[green]wrote[/] {escape(str(kalibr))}")


def _fmt(v, scale: float, fmt: str) -> str:
    return "—" if v is None else fmt % (v * scale)


def _print(r, data) -> None:
    console.print(f"{escape(str(r.source))}: {r.samples:,} samples, {duration_text(r.duration_s)} at "
                  f"{r.rate_hz:.2f} Hz, {r.dropped} dropped in {r.segments} segment(s)")
    print_log_source(data)
    rows = {
        "gyro": [("mean (bias), deg/s", "mean", 180 / math.pi, "%.4f"),
                 ("clipped mean, deg/s", "clipped_mean", 180 / math.pi, "%.4f"),
                 ("drift trend, deg/s per h", "trend_per_hour", 180 / math.pi, "%.4f"),
                 ("noise density, deg/s/√Hz", "white", 180 / math.pi, "%.5f"),
                 ("bias instability, deg/h", "bias_instability", 180 / math.pi * 3600, "%.2f"),
                 ("random walk, deg/s²/√Hz", "random_walk", 180 / math.pi, "%.2e")],
        "accel": [("mean (g+bias), mg", "mean", 1e3 / G0, "%.2f"),
                  ("clipped mean, mg", "clipped_mean", 1e3 / G0, "%.2f"),
                  ("drift trend, mg per h", "trend_per_hour", 1e3 / G0, "%.3f"),
                  ("noise density, µg/√Hz", "white", 1e6 / G0, "%.1f"),
                  ("bias instability, µg", "bias_instability", 1e6 / G0, "%.1f"),
                  ("random walk, m/s³/√Hz", "random_walk", 1.0, "%.2e")],
    }
    for name in ("gyro", "accel"):
        s = r.sensors[name]
        t = Table(title="gyroscope" if name == "gyro" else "accelerometer", title_justify="left")
        t.add_column("")
        for ax in "xyz":
            t.add_column(ax, justify="right")
        for label, key, scale, fmt in rows[name]:
            if key in ("white", "bias_instability", "random_walk"):
                cells = [_term_cell(f.terms[key], scale, fmt) for f in s.fits]
            elif key == "trend_per_hour":  # with its 1σ (session 8 T8-13)
                from imucal.report.numbers import trend_cell

                cells = [trend_cell(v, e, scale, fmt) for v, e in
                         zip(s.trend_per_hour, _sigmas(s.trend_sigma_per_hour), strict=True)]
            else:
                cells = [_fmt(v, scale, fmt) for v in getattr(s, key).tolist()]
            t.add_row(label, *cells)
        for key, label in (("quantization", QUANT_LABEL[name]), ("rate_ramp", RAMP_LABEL[name])):
            if any(key in f.chosen for f in s.fits):  # the model kept it on some axis (T9-3)
                scale = 180 / math.pi if name == "gyro" else 1.0
                t.add_row(label, *[_term_cell(f.terms[key], scale, "%.2e") for f in s.fits])
        if any(v is not None for v in s.term("gauss_markov")):
            scale, fmt = rows[name][4][2], rows[name][4][3]
            unit = "deg/h" if name == "gyro" else "µg"
            t.add_row(f"Gauss–Markov bias σ, {unit} (τc)",
                      *[_term_cell(f.terms["gauss_markov"], scale, fmt)
                        + ("" if f.terms["gauss_markov"].value is None else
                           f" ({f.terms['gauss_markov'].correlation_time_s:.3g} s)")
                        for f in s.fits])
        if s.temp_slope is not None:
            t.add_row("per °C (R²)", *[f"{v * rows[name][0][2]:.4f} ({r2:.2f})"
                                       for v, r2 in zip(s.temp_slope, s.temp_r2, strict=True)])
        console.print(t)
    console.print("  — : the curve does not show that term (e.g. no flat bias-instability "
                  "floor); ≤ : not resolved, an upper bound (the random walk's from the longest "
                  "τ: record longer; the noise density's from the shortest, where the chosen "
                  "model has another term, e.g. quantisation); ± : the 68 % interval from the "
                  "Allan curve's degrees of "
                  "freedom (the trend's: its 1σ from the white noise and the random walk; a "
                  "trend within 2σ of 0 is no evidence of drift)")
    for w in result_notes(r):
        console.print(f"  {escape(str(w))}")


QUANT_LABEL = {"gyro": "quantisation, deg", "accel": "quantisation, m/s"}
RAMP_LABEL = {"gyro": "rate ramp, deg/s²", "accel": "rate ramp, m/s³"}
"""Table rows of the quantisation and rate-ramp terms, shown when the noise model keeps them
(docs/conventions.md §3.4)."""


def result_notes(r) -> list[str]:
    """Which terms the noise model kept, per sensor and axis, and where its fit starts."""
    out = []
    for name in ("gyro", "accel"):
        chosen = ["+".join(f.chosen) for f in r.sensors[name].fits]
        out.append(f"{name} noise model (by BIC, per axis x/y/z): " + " | ".join(chosen))
    return out + r.fit_start_lines()


def _sigmas(sigma) -> list[float]:
    return [math.nan] * 3 if sigma is None else [float(x) for x in sigma]


def _term_cell(term, scale: float, fmt: str) -> str:
    if term.value is None:
        return "—" if term.upper_bound is None else "≤ " + fmt % (term.upper_bound * scale)
    cell = fmt % (term.value * scale)
    if term.ci is not None:
        half = (term.ci[1] - term.ci[0]) / 2
        cell += " ± " + fmt % (half * scale)
    return cell


def register(app) -> None:
    app.command("drift")(drift_cmd)
