"""`imucal fuse` and `imucal sweep`: attitude from the logs, and gain sweeps."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from imucal.analysis.fuse_settings import (
    DEFAULT_FUSE,
    CompensationFuse,
    ComplementaryFuse,
    Form,
    FuseMethod,
    GyroFuse,
    Kinematics,
    QuaternionFuse,
    SmootherFuse,
    SweepMethod,
)
from imucal.commands.common import (
    ACCEL_RANGE,
    ACCEL_UNIT,
    GYRO_RANGE,
    GYRO_UNIT,
    LOG_REFERENCE,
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
    load_input,
    load_reference,
    print_json,
    print_log_source,
    warn,
    with_load_warnings,
)
from imucal.errors import ImucalError

Method = Annotated[FuseMethod, typer.Option(
    help="gyro (rate integration only: drifts), accel (tilt only), complementary (the "
    "thesis' Arduino filter, --gain), compensation (the thesis' mutual-compensation scheme, "
    "--order, --time-constant), quaternion (complementary quaternion filter with bias "
    "estimation), vqf / vqf-offline (VQF, Laidig & Seel), smoother (offline, uses the whole "
    "recording: the most accurate on the sample flight and BROAD, not on every recording).")]
Reference = Annotated[Path | None, typer.Option(
    "--reference", help="Ground truth CSV (t, qw, qx, qy, qz) to score against, or `log`: a "
    "flight log's own attitude (PX4 vehicle_attitude, ArduPilot ATT/AHR2); simulated sessions "
    "carry their own.", show_default=False)]


_SETTINGS_OF_OPTION = {"gain": "gain", "order": "order", "time_constant": "time_constant_s",
                      "form": "form", "tau": "tau_s", "kinematics": "kinematics"}
"""fuse's method options → the settings field each sets."""


def _refuse_inapplicable(method: str, **options) -> None:
    """An option of another method (one given: not None) is an error, not silently ignored
    (``fuse --method vqf --gain 0.9`` would otherwise report VQF's attitude as if K = 0.9 had
    been used)."""
    from imucal.analysis.fuse_settings import inapplicable_parameters

    given = {_SETTINGS_OF_OPTION[n]: n for n, v in options.items() if v is not None}
    for field_name in inapplicable_parameters(method, set(given)):
        flag = "--" + given[field_name].replace("_", "-")
        raise ImucalError(f"{flag} does not apply to --method {method}; drop {flag} (`imucal "
                          "fuse --help` says which method each option is for)")


def _parameters_json(settings, rate_hz: float) -> dict:
    """fuse --json's "parameters" (docs/conventions.md §3.5): the settings of the method that
    ran, only its own (an option of another method is refused), its time constants in s both
    under their option's name (``time_constant``, ``tau``: kept for the scripts that read them)
    and under a name that carries the unit (``time_constant_s``, ``tau_s``)."""
    if isinstance(settings, ComplementaryFuse):
        tc = settings.time_constant_s
        return {"gain": settings.gain if tc is None else None, "time_constant": tc,
                "time_constant_s": tc, "effective_gain": settings.gain_at(rate_hz)}
    if isinstance(settings, CompensationFuse):
        return {"order": settings.order, "time_constant": settings.time_constant_s,
                "time_constant_s": settings.time_constant_s, "form": settings.form}
    if isinstance(settings, (QuaternionFuse, SmootherFuse)):
        return {"tau": settings.tau_s, "tau_s": settings.tau_s}
    if isinstance(settings, GyroFuse):
        return {"kinematics": settings.kinematics}
    return {}  # accel, vqf, vqf-offline: no options


def fuse_cmd(
    session: InputPath,
    method: Method = FuseMethod(DEFAULT_FUSE.method),
    gain: Annotated[float | None, typer.Option(
        help="complementary: K in angle = K·(angle + ω·dt) + (1 − K)·angle_acc (default 0.95).",
        show_default=False)] = None,
    order: Annotated[int | None, typer.Option(help="compensation: order of F(p), 1 or 3 "
                                              "(default 3).", show_default=False)] = None,
    time_constant: Annotated[float | None, typer.Option(
        help="compensation: T of F(p), s (default 5). complementary: T instead of --gain, "
        "K = T/(T + dt) at the recording's rate (the thesis' K = 0.95 at 20 ms is T ≈ 0.38 s).",
        show_default=False)] = None,
    form: Annotated[Form | None, typer.Option(
        help="compensation: vector (valid at any attitude; the default) or euler (the thesis' "
        "roll/pitch form).", show_default=False)] = None,
    tau: Annotated[float | None, typer.Option(help="quaternion, smoother: accelerometer "
                                              "low-pass time constant, s (default 3).",
                                              show_default=False)] = None,
    kinematics: Annotated[Kinematics | None, typer.Option(
        help="gyro: quaternion (the default) or euler (the thesis' Euler-angle equations).",
        show_default=False)] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Attitude CSV: t, "
                                                "roll_deg, pitch_deg, yaw_deg, qw, qx, qy, qz.",
                                                show_default=False)] = None,
    reference: Reference = None,
    calibration: CalibrationPath = None,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
    force: OutputForce = False,
) -> None:
    """Reconstruct attitude (roll, pitch, yaw) from a recording.

    Roll and pitch are referenced to gravity; yaw comes from the gyro alone and drifts (6 axes
    have no heading reference). With ground truth (a simulated session, or --reference) the
    inclination RMSE is reported. The in-flight gyro drift (gyro minus the rates the attitude
    implies) is reported too (not for --method accel, which reads no gyro and estimates no
    yaw)."""
    from imucal.analysis.fuse import inclination_rmse_deg, inflight_drift, yaw_note
    from imucal.analysis.fuse_settings import fuse_settings
    from imucal.api import fuse
    from imucal.io.attitude_csv import write_attitude_csv
    from imucal.io.output import ATTITUDE_CSV, atomic_output, check_outputs

    check_outputs({"-o": output},
                  {"": session, "--reference": reference, "--calibration": calibration},
                  writes={"-o": ATTITUDE_CSV}, force=force, json=json_out)
    _refuse_inapplicable(method.value, gain=gain, order=order, time_constant=time_constant,
                         form=form, tau=tau, kinematics=kinematics)
    settings = fuse_settings(method.value, gain=gain, order=order, time_constant_s=time_constant,
                             form=None if form is None else form.value, tau_s=tau,
                             kinematics=None if kinematics is None else kinematics.value)
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration,
                      imu=imu, topic=topic)
    data.saturated = None  # N×6 bool that no attitude method reads (6 B per sample at the peak)
    rows = _bias_rows(data.n)  # only what --json shows of the bias (issue 19 item 5)
    result = fuse(data, settings, bias_rows=rows)
    q_true = load_reference(data, reference)
    rmse = inclination_rmse_deg(result.q, q_true) if q_true is not None else None
    if output is not None:
        with atomic_output(output) as tmp:
            write_attitude_csv(tmp, data.t, result.q)
        from imucal.io.imu_data import time_base_note

        if note := time_base_note(data):  # a CSV on its own clock (T12-14)
            result.notes.append(note)
    # the accelerometer method reads no gyro: the gyro minus its rates is no drift (T6-10)
    drift = None if result.method == "accel" else inflight_drift(result.q, data.gyro, data.t)
    dr = None if drift is None else drift[1]
    roll, pitch, yaw = result.final_euler_deg()  # not the whole arrays (issue 19 item 5)
    obj = {
        "method": result.method,
        "samples": data.n,
        "duration_s": data.duration_s,
        "rate_hz": data.rate_hz,
        "parameters": _parameters_json(settings, data.rate_hz),
        "inclination_rmse_deg": rmse,
        "reference": _reference_kind(reference, q_true),
        "final_attitude_deg": {"roll": roll, "pitch": pitch, "yaw": yaw},
        "gyro_bias_estimate": None if result.bias is None else
        np.asarray(result.bias)[-1].tolist(),
        "gyro_bias": _bias_json(data.t, result.bias, result.bias_sigma, result.bias_rows),
        "inflight_drift": None if drift is None else
        {"units": "rad/s", "t_s": drift[0].tolist(), "drift": drift[1].tolist(),
         "mean": drift[1].mean(axis=0).tolist()},
        "yaw_note": yaw_note(result.method),
        "notes": result.notes,
        "warnings": list(result.warnings),
    }
    for w in result.warnings:
        warn(w)
    if json_out:
        print_json(with_load_warnings(obj, data))
        return
    console.print(f"{escape(data.name)}: {result.method}, {data.n:,} samples over {data.duration_s:.1f} s")
    print_log_source(data)
    for n in result.notes:  # under the header line they are about (session 5, N8)
        console.print(f"  note: {escape(str(n))}")
    if rmse is not None:
        console.print(f"  inclination RMSE {escape(_against(data.name, reference))}: "
                      f"[bold]{rmse:.3f}°[/]")
    if result.method in PRE_FLIGHT_BIAS_METHODS:
        # its estimate (--json's gyro_bias_estimate) is the pre-flight one it subtracted (the
        # note above), constant, or none (null): it learns none of its own
        if result.bias is None:
            console.print("  gyro bias estimate: none (no pre-flight rest to take it from; "
                          "this method learns none of its own)")
        else:
            console.print("  gyro bias estimate: the pre-flight one it removed, constant: "
                          f"{np.round(np.degrees(np.asarray(result.bias)[-1]), 4).tolist()} "
                          "deg/s")
    elif result.bias is not None:
        b = np.degrees(np.atleast_2d(result.bias)[-1])
        sd = None if result.bias_sigma is None else np.degrees(result.bias_sigma[-1])
        sig = "" if sd is None else (
            f" ± {np.round(sd, 4).tolist()} (1σ)" if np.all(np.isfinite(sd)) else
            " (not learnt: σ unbounded)")
        console.print(escape(f"  gyro bias estimate at the end: {np.round(b, 4).tolist()}{sig}"
                             " deg/s"))
    span_s = float(data.t[-1] - data.t[0]) if data.n else 0.0
    if dr is not None and span_s < INFLIGHT_MIN_S:
        console.print(f"  in-flight gyro drift: not computed ({span_s:.3g} s of data; it is a "
                      f"mean over ≥ {INFLIGHT_MIN_S:g} s)")
    elif dr is not None:
        # the gyro method integrates the gyro less its pre-flight bias: the figure is that
        # bias by construction, and says so (T6-10)
        console.print(f"  in-flight gyro drift (mean): "
                      f"{escape(str(np.round(np.degrees(dr.mean(axis=0)), 4).tolist()))} deg/s"
                      + (" (by construction the pre-flight bias it removed, 0 without one: "
                         "it integrates the gyro less that bias)" if result.method == "gyro"
                         else ""))
    # a permanent property of 6-axis fusion: a note, not a warning (docs/conventions.md §3)
    console.print(f"  note: {escape(yaw_note(result.method))}")
    if output is not None:
        console.print(f"[green]wrote[/] {escape(str(output))}")


INFLIGHT_MIN_S = 1.0
"""The in-flight gyro drift is a mean of the gyro minus the implied rates: below this much data
it is printed as not computed (--json still carries what was computed)."""
PRE_FLIGHT_BIAS_METHODS = ("gyro", "complementary", "compensation")
"""The methods that learn no gyro bias of their own: their estimate is the pre-flight bias they
subtracted (docs/conventions.md §3.5)."""


def _reference_kind(reference: Path | None, q_true) -> str | None:
    """What fuse --json's ``"reference"`` says the RMSE was scored against
    (docs/conventions.md §3.5): "truth" (a simulated session's own), "log" (the flight log's
    own estimate, --reference log), the reference CSV's path as given, None when unscored."""
    if q_true is None:
        return None
    if reference is None:
        return "truth"
    return LOG_REFERENCE if str(reference) == LOG_REFERENCE else str(reference)


def _against(name: str, reference: Path | None) -> str:
    """The words for what a score is against (fuse's RMSE line, sweep's title): only a
    simulated session's truth is "ground truth"; a log's estimate and a CSV are named."""
    if reference is None:
        return "against ground truth"
    if str(reference) == LOG_REFERENCE:
        return f"against {name}'s own attitude estimate"
    return f"against {reference.name}"


def _bias_rows(n: int, max_points: int = 200) -> np.ndarray:
    """The samples at which --json gives the bias and its σ: evenly spread, the first and the
    last sample included, at most ``max_points`` (the last appended to a ceil(n/max)-step
    grid made max + 1, session 4 T3)."""
    rows = np.linspace(0, n - 1, min(n, max_points)).round().astype(int)  # non-decreasing
    # np.unique of it, without the import of numpy.ma np.unique makes (≈ 14 ms, issue 19 item 3)
    return rows[np.concatenate([[True], rows[1:] != rows[:-1]])] if len(rows) else rows


def _bias_json(t: np.ndarray, bias, sigma, rows: np.ndarray | None = None) -> dict | None:
    """The bias estimate and its σ over time at :func:`_bias_rows`, SI units; ``rows``: the
    rows ``bias`` and ``sigma`` are already given at (None: every sample)."""
    if bias is None or np.ndim(bias) != 2:
        return None
    idx = _bias_rows(len(t))
    at = slice(None) if rows is not None else idx
    return {"units": "rad/s", "t_s": t[idx].tolist(), "estimate": np.asarray(bias)[at].tolist(),
            "sigma": None if sigma is None else np.asarray(sigma)[at].tolist(),
            "final": np.asarray(bias)[-1].tolist(),
            "final_sigma": None if sigma is None else np.asarray(sigma)[-1].tolist()}


def sweep_cmd(
    session: InputPath,
    method: Annotated[SweepMethod, typer.Option(help="complementary (gain K), compensation (T) "
                                                "or quaternion (τ).")] = SweepMethod.COMPLEMENTARY,
    gains: Annotated[str | None, typer.Option(
        help="complementary gains K to try instead of the default: start:stop:step or a comma "
        "list (default: a log grid of T = K·dt/(1 − K), 0.01…100 s, refined around the "
        "minimum).", show_default=False)] = None,
    time_constants: Annotated[str | None, typer.Option(
        help="compensation T values, s (default: a log grid 0.1…100 s, refined).",
        show_default=False)] = None,
    taus: Annotated[str | None, typer.Option(
        help="quaternion τ values, s (default: a log grid 0.1…30 s, refined).",
        show_default=False)] = None,
    refine: Annotated[bool | None, typer.Option(
        "--refine/--no-refine", help="Refine around the grid's minimum (Brent's method in log "
        "T); default: on for the default grid, off for given values.",
        show_default=False)] = None,
    order: Annotated[int, typer.Option(help="compensation: order of F(p).")] = 3,
    reference: Reference = None,
    calibration: CalibrationPath = None,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
) -> None:
    """Find a filter's best gain: the inclination RMSE over a grid of the filter's time
    constant (log-spaced, so a result transfers between sample rates), then refined around
    the minimum; prints the complementary gain both as K and as T = K·dt/(1 − K).

    Without ground truth the complementary gain gets a reference-free score: the
    accelerometer is held out in quasi-static intervals and the estimate there is compared
    with the accelerometer's tilt."""
    from imucal.analysis.fuse import parse_range, sweep

    name = method.value
    grids = {"complementary": ("--gains", gains), "compensation": ("--time-constants",
             time_constants), "quaternion": ("--taus", taus)}
    for other, (flag, given) in grids.items():
        if other != name and given is not None:
            raise ImucalError(f"{flag} is the {other} grid; --method {name} sweeps "
                              f"{grids[name][0]} (drop {flag}, or give --method {other})")
    if order != 3 and name != "compensation":
        raise ImucalError(f"--order is for --method compensation; drop it for --method {name}")

    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration,
                      imu=imu, topic=topic)
    data.saturated = None  # (as fuse's: the sweep reads no saturation flags)
    text = grids[name][1]
    values = None if text is None else parse_range(text)
    q_true = load_reference(data, reference)
    res = sweep(data, name, values, q_true,
                CompensationFuse(order=order) if name == "compensation" else None, refine)
    tcs = res.time_constants_s if res.time_constants_s is not None else np.full(len(res.values),
                                                                                    np.nan)
    finite = [None if not math.isfinite(v) else v for v in tcs]
    refined = res.refined if res.refined is not None else np.zeros(len(res.values), bool)
    obj = {"method": name, "gains": res.values.tolist(),
           "inclination_rmse_deg": res.scores.tolist(), "best_gain": res.best,
           "parameter": res.parameter, "score": res.score_kind,
           "time_constants_s": finite, "best_time_constant_s": res.best_time_constant_s
           if math.isfinite(res.best_time_constant_s) else None,
           "best_score_deg": res.best_score, "refined": refined.tolist(),
           "warnings": list(res.warnings)}
    if res.equivalent_time_constant_s is not None:
        obj["equivalent_time_constant_s"] = finite
    for w in res.warnings:  # on stderr in --json mode too, as fuse does
        warn(w)
    if json_out:
        print_json(with_load_warnings(obj, data))
        return
    against = "reference-free score" if q_true is None else _against(data.name, reference)
    t = Table(title=f"{escape(data.name)}: {name} sweep ({against})", title_justify="left")
    t.add_column(res.parameter, justify="right")
    if res.equivalent_time_constant_s is not None:
        t.add_column("T = K·dt/(1−K), s", justify="right")
    t.add_column("inclination RMSE, deg" if q_true is not None else "score, deg", justify="right")
    for i, v in enumerate(res.values):
        row = [f"{v:.6g}"]
        if res.equivalent_time_constant_s is not None:
            e = res.equivalent_time_constant_s[i]
            row.append("∞" if not math.isfinite(e) else f"{e:.4g}")
        mark = " ◀ best" if v == res.best else (" (refined)" if refined[i] else "")
        row.append(f"{res.scores[i]:.3f}{mark}")
        t.add_row(*row)
    console.print(t)
    print_log_source(data)
    if name == "complementary":
        tc = res.best_time_constant_s
        keep = (f"use --time-constant {tc:.3g} to keep it at another rate"
                if math.isfinite(tc) and tc > 0 else f"fuse with --gain {res.best:g}")
        console.print(f"best: K = {res.best:.6g} (T = {tc:.4g} s at {data.rate_hz:g} Hz), "
                      f"{res.best_score:.3f}°; {keep}")
    else:
        console.print(f"best: {res.parameter} = {res.best:.4g} s, {res.best_score:.3f}°")


def register(app) -> None:
    app.command("fuse")(fuse_cmd)
    app.command("sweep")(sweep_cmd)
