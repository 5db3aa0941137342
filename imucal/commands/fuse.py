"""`imucal fuse` and `imucal sweep`: attitude from the logs, and gain sweeps."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from imucal.analysis.fuse_settings import SWEEP_GRIDS
from imucal.commands.common import (
    AccelRange,
    AccelUnit,
    CalibrationPath,
    GyroRange,
    GyroUnit,
    InputPath,
    JsonFlag,
    console,
    load_input,
    load_reference,
    print_json,
    warn,
)

Method = Annotated[str, typer.Option(
    help="gyro (rate integration only: drifts), accel (tilt only), complementary (the "
    "thesis' Arduino filter, --gain), compensation (the thesis' mutual-compensation scheme, "
    "--order, --time-constant), quaternion (complementary quaternion filter with bias "
    "estimation), vqf / vqf-offline (VQF, Laidig & Seel), smoother (offline, uses the whole "
    "recording: the most accurate).")]
Reference = Annotated[Path | None, typer.Option(
    "--reference", help="Ground truth CSV (t, qw, qx, qy, qz) to score against; simulated "
    "sessions carry their own.", show_default=False)]


def fuse_cmd(
    session: InputPath,
    method: Method = "complementary",
    gain: Annotated[float, typer.Option(help="complementary: K in angle = K·(angle + ω·dt) + "
                                        "(1 − K)·angle_acc.")] = 0.95,
    order: Annotated[int, typer.Option(help="compensation: order of F(p), 1 or 3.")] = 3,
    time_constant: Annotated[float, typer.Option(help="compensation: T of F(p), s.")] = 5.0,
    form: Annotated[str, typer.Option(help="compensation: vector (valid at any attitude) or "
                                      "euler (the thesis' roll/pitch form).")] = "vector",
    tau: Annotated[float, typer.Option(help="quaternion, smoother: accelerometer low-pass time "
                                       "constant, s.")] = 3.0,
    kinematics: Annotated[str, typer.Option(help="gyro: quaternion or euler (the thesis' "
                                            "Euler-angle equations).")] = "quaternion",
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Attitude CSV: t, "
                                                "roll_deg, pitch_deg, yaw_deg, qw, qx, qy, qz.",
                                                show_default=False)] = None,
    reference: Reference = None,
    calibration: CalibrationPath = None,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = "mps2",
    gyro_unit: GyroUnit = "rads",
    accel_range: AccelRange = 2,
    gyro_range: GyroRange = 250,
) -> None:
    """Reconstruct attitude (roll, pitch, yaw) from a recording.

    Roll and pitch are referenced to gravity; yaw comes from the gyro alone and drifts (6 axes
    have no heading reference). With ground truth (a simulated session, or --reference) the
    inclination RMSE is reported. The in-flight gyro drift (gyro minus the rates the attitude
    implies) is reported too."""
    from imucal.analysis.fuse import (
        YAW_NOTE,
        fuse,
        inclination_rmse_deg,
        inflight_drift,
    )
    from imucal.analysis.fuse_settings import fuse_settings
    from imucal.io.attitude_csv import write_attitude_csv
    from imucal.io.output import atomic_output, check_outputs

    check_outputs({"-o": output}, [session, reference, calibration])
    settings = fuse_settings(method, gain=gain, order=order, time_constant_s=time_constant,
                             form=form, tau_s=tau, kinematics=kinematics)
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration)
    result = fuse(data, settings)
    q_true = load_reference(data, reference)
    rmse = inclination_rmse_deg(result.q, q_true) if q_true is not None else None
    if output is not None:
        with atomic_output(output) as tmp:
            write_attitude_csv(tmp, data.t, result.q)
    td, dr = inflight_drift(result.q, data.gyro, data.t)
    roll, pitch, yaw = result.euler_deg()
    obj = {
        "method": result.method,
        "samples": data.n,
        "duration_s": data.duration_s,
        "rate_hz": data.rate_hz,
        "parameters": {"gain": gain, "order": order, "time_constant": time_constant,
                       "form": form, "tau": tau, "kinematics": kinematics},
        "inclination_rmse_deg": rmse,
        "final_attitude_deg": {"roll": float(roll[-1]), "pitch": float(pitch[-1]),
                               "yaw": float(yaw[-1])},
        "gyro_bias_estimate": None if result.bias is None else
        np.asarray(result.bias)[-1].tolist(),
        "inflight_drift": {"t_s": td.tolist(), "drift": dr.tolist(),
                           "mean": dr.mean(axis=0).tolist()},
        "yaw_note": YAW_NOTE,
        "notes": result.notes,
    }
    if json_out:
        print_json(obj)
        return
    for n in result.notes:
        console.print(f"  note: {n}")
    console.print(f"{data.name}: {method}, {data.n:,} samples over {data.duration_s:.1f} s")
    if rmse is not None:
        console.print(f"  inclination RMSE against ground truth: [bold]{rmse:.3f}°[/]")
    console.print(f"  in-flight gyro drift (mean): "
                  f"{np.round(np.degrees(dr.mean(axis=0)), 4).tolist()} deg/s")
    warn(YAW_NOTE)
    if output is not None:
        console.print(f"[green]wrote[/] {output}")


def sweep_cmd(
    session: InputPath,
    method: Annotated[str, typer.Option(help="complementary (sweeps --gains), compensation "
                                        "(--time-constants) or quaternion (--taus).")]
    = "complementary",
    gains: Annotated[str, typer.Option(help="complementary gains K: start:stop:step or a "
                                       "comma list.")] = SWEEP_GRIDS["complementary"],
    time_constants: Annotated[str, typer.Option(help="compensation T values, s.")]
    = SWEEP_GRIDS["compensation"],
    taus: Annotated[str, typer.Option(help="quaternion τ values, s.")] = SWEEP_GRIDS["quaternion"],
    order: Annotated[int, typer.Option(help="compensation: order of F(p).")] = 3,
    reference: Reference = None,
    calibration: CalibrationPath = None,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = "mps2",
    gyro_unit: GyroUnit = "rads",
    accel_range: AccelRange = 2,
    gyro_range: GyroRange = 250,
) -> None:
    """Try a filter's gain over a range and report the inclination RMSE of each value and the
    best one (with the complementary gain's equivalent time constant T = K·dt/(1 − K)).

    Without ground truth the complementary gain gets a reference-free score: the
    accelerometer is held out in quasi-static intervals and the estimate there is compared
    with the accelerometer's tilt."""
    from imucal.analysis.fuse import parse_range, sweep
    from imucal.analysis.fuse_settings import CompensationFuse

    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration)
    values = parse_range({"complementary": gains, "compensation": time_constants,
                          "quaternion": taus}.get(method, gains))
    q_true = load_reference(data, reference)
    res = sweep(data, method, values, q_true,
                CompensationFuse(order=order) if method == "compensation" else None)
    obj = {"method": method, "gains": res.values.tolist(),
           "inclination_rmse_deg": res.scores.tolist(), "best_gain": res.best,
           "parameter": res.parameter, "score": res.score_kind}
    if res.equivalent_time_constant_s is not None:
        obj["equivalent_time_constant_s"] = [None if not math.isfinite(v) else v
                                             for v in res.equivalent_time_constant_s]
    if json_out:
        print_json(obj)
        return
    against = "against ground truth" if q_true is not None else "reference-free score"
    t = Table(title=f"{data.name}: {method} sweep ({against})", title_justify="left")
    t.add_column(res.parameter, justify="right")
    if res.equivalent_time_constant_s is not None:
        t.add_column("T = K·dt/(1−K), s", justify="right")
    t.add_column("inclination RMSE, deg" if q_true is not None else "score, deg", justify="right")
    for i, v in enumerate(res.values):
        row = [f"{v:g}"]
        if res.equivalent_time_constant_s is not None:
            e = res.equivalent_time_constant_s[i]
            row.append("∞" if not math.isfinite(e) else f"{e:.3g}")
        mark = " ◀ best" if v == res.best else ""
        row.append(f"{res.scores[i]:.3f}{mark}")
        t.add_row(*row)
    console.print(t)


def register(app) -> None:
    app.command("fuse")(fuse_cmd)
    app.command("sweep")(sweep_cmd)
