"""`imucal calibrate`: accelerometer and gyro calibration from still poses."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from imucal import mpu6050
from imucal.analysis.calibrate_settings import (
    DEFAULT_CALIBRATION,
    AccelModel,
    CalibrationExport,
    CalibrationMethod,
    MultiplierSelection,
    PoseFit,
    StartValues,
)
from imucal.commands.common import (
    ACCEL_RANGE,
    ACCEL_UNIT,
    GYRO_RANGE,
    GYRO_UNIT,
    AccelRange,
    AccelUnit,
    GyroRange,
    GyroUnit,
    ImuInstance,
    InputPath,
    JsonFlag,
    LogTopic,
    OutputForce,
    console,
    load_input,
    naming_input,
    print_json,
    print_log_source,
    warn,
    with_load_warnings,
    with_log_source,
)
from imucal.errors import ImucalError


def calibrate_cmd(
    session: InputPath,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the calibration "
                                                "file (JSON) here.", show_default=False)] = None,
    method: Annotated[CalibrationMethod, typer.Option(
        help="auto: six-position for exactly the six axis up/down poses, else "
        "multi-position; six: axis up/down closed form; multi: nonlinear least squares on "
        "‖C·(l − b)‖ = g; preflight: the gyro bias only, from a session standing still before "
        "take-off (motors idling allowed), by the thesis' pre-flight loop.")]
    = CalibrationMethod(DEFAULT_CALIBRATION.method),
    model: Annotated[AccelModel, typer.Option(
        help="multi: the accelerometer model — auto (the one the poses support, chosen by "
        "parameter uncertainties, BIC and the residual against the noise floor), 3 (bias), 6 "
        "(bias + scale) or 9 (bias + scale + non-orthogonality).")]
    = AccelModel(DEFAULT_CALIBRATION.model),
    gravity: Annotated[float | None, typer.Option(help="Local gravity, m/s².")] = None,
    latitude: Annotated[float | None, typer.Option(
        help="Latitude, deg: local gravity from the normal-gravity formula, and the vertical "
        "part of the Earth's rotation (Ω·sin B along the up axis of each pose) is removed from "
        "the gyro bias.")] = None,
    height: Annotated[float, typer.Option(help="Height above the ellipsoid, m (with "
                                          "--latitude).")] = 0.0,
    heading: Annotated[float | None, typer.Option(
        help="Heading of the sensor x axis, deg clockwise from north: also removes the "
        "horizontal Earth rate Ω·cos B (right only if no pose was turned about the "
        "vertical, e.g. a single still recording).")] = None,
    use: Annotated[PoseFit, typer.Option(
        help="multi: fit pose means weighted by their sample counts (means: unbiased), or "
        "every still sample (samples: the thesis' form, biased by the noise by ≈ σ²/g).")]
    = PoseFit(DEFAULT_CALIBRATION.use),
    start: Annotated[StartValues, typer.Option(help="multi start values.")] = StartValues(
        DEFAULT_CALIBRATION.start),
    window: Annotated[float, typer.Option(help="Still detector window, s (each interval is "
                                          "then grown back to its hold's ends).")]
    = DEFAULT_CALIBRATION.window_s,
    init: Annotated[float, typer.Option(help="Initial still period, s, that sets the detector "
                                        "threshold (shorter when the sensor moved earlier; at "
                                        "least 2 s).")] = 10.0,
    threshold: Annotated[float | None, typer.Option(
        help="Absolute detector threshold (norm of the accelerometer variance, (m/s²)²), "
        "instead of multiples of the initial period's.")] = None,
    min_still: Annotated[float, typer.Option(help="Shortest still interval, s.")] = 1.0,
    min_poses: Annotated[int, typer.Option(help="Poses the full 9-parameter model needs.")]
    = DEFAULT_CALIBRATION.min_poses,
    selection: Annotated[MultiplierSelection, typer.Option(
        help="Threshold multiplier choice: most-poses (the most poses, then the lowest "
        "residual per sample), per-sample (lowest residual per sample) or summed (lowest total "
        "cost, as imu_tk).")] = MultiplierSelection(DEFAULT_CALIBRATION.selection),
    samples_per_pose: Annotated[int | None, typer.Option(
        help="Use only the first N samples of each still interval, and leave out intervals "
        "shorter than N (as imu_tk does; it uses 100).")] = None,
    turn_closure: Annotated[float, typer.Option(
        help="How well a full 360° turn about the vertical (the Ferraris protocol's) returns "
        "to its start heading, deg (1σ): the weight of such turns in the gyro scale fit.")]
    = DEFAULT_CALIBRATION.turn_closure_deg,
    no_annotations: Annotated[bool, typer.Option(
        "--no-annotations", help="Ignore pose annotations; detect still intervals.")] = False,
    export: Annotated[CalibrationExport | None, typer.Option(
        help="Also print the calibration for another tool: i2cdevlib (MPU-6050 offset "
        "register changes and the setXAccelOffset(getXAccelOffset() + …) lines for an "
        "Arduino sketch, added to the offsets the recording was made with).")] = None,
    calibration: Annotated[Path | None, typer.Option(
        "--calibration", help="--method preflight: the calibration whose gyro bias the "
        "pre-flight estimate replaces (the rest of it is kept and applied first).",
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
    """Calibrate the accelerometer (bias, scale, non-orthogonality) and the gyro (bias; scale
    and misalignment when the session has moves between poses).

    Still poses come from the session's pose annotations (guided captures) or are detected
    with a sliding-window variance detector. Prints a table with 1σ for every parameter; -o
    writes the calibration file that every analysis command takes with --calibration."""
    from imucal.analysis.calibrate import CalibrationSettings, i2cdevlib_offsets
    from imucal.api import calibrate
    from imucal.io.calibration_file import write_calibration
    from imucal.io.output import CALIBRATION, atomic_output, check_calibration_suffix, check_outputs

    check_outputs({"-o": output}, {"": session, "--calibration": calibration}, writes={"-o": CALIBRATION},
                  force=force, json=json_out)
    check_calibration_suffix("-o", output)
    if method is CalibrationMethod.PREFLIGHT:
        from imucal.commands.preflight import preflight_cmd

        if model is not AccelModel.AUTO:
            raise ImucalError(f"--model {model.value} is for --method multi: preflight "
                              "calibrates the gyro bias only (drop --model)")
        # every other option of the pose methods is refused too, not ignored (finding T8-3)
        d = DEFAULT_CALIBRATION
        given = [flag for flag, value, default in (
            ("--gravity", gravity, None), ("--height", height, 0.0), ("--heading", heading, None),
            ("--use", use, PoseFit(d.use)), ("--start", start, StartValues(d.start)),
            ("--window", window, d.window_s), ("--init", init, d.init_s),
            ("--threshold", threshold, None), ("--min-still", min_still, d.min_still_s),
            ("--min-poses", min_poses, d.min_poses),
            ("--selection", selection, MultiplierSelection(d.selection)),
            ("--samples-per-pose", samples_per_pose, None),
            ("--turn-closure", turn_closure, d.turn_closure_deg),
            ("--no-annotations", no_annotations, False),
            ("--export", export, None)) if value != default]
        if given:
            one = len(given) == 1
            raise ImucalError(
                f"{', '.join(given)} {'is' if one else 'are'} for the pose methods (auto, six, "
                "multi): --method preflight estimates the gyro bias alone, from a session "
                f"standing still (its options: --latitude, --calibration, -o, --json); drop "
                f"{'it' if one else 'them'}")

        from imucal.io.calibration_file import GYRO_BIAS_PART, calibration_loss, parts_at

        # what -o holds that the pre-flight file would not carry (T12-12 addendum; T8-18)
        replaced = calibration_loss(
            "-o", output, {GYRO_BIAS_PART} | parts_at(calibration)[0],
            "the pre-flight writes the gyro bias " + (
                "on the rest of --calibration" if calibration is not None else
                "alone without --calibration"),
            f"build on it with --calibration {output} -o NEW.json", force)
        preflight_cmd(session, output, calibration, latitude, json_out, accel_unit, gyro_unit,
                      accel_range, gyro_range, imu, topic)
        if replaced is not None:  # --force: said, with the way to keep it
            warn(replaced)
        return
    if calibration is not None:
        raise ImucalError("--calibration is for --method preflight (the calibration whose gyro "
                          "bias it replaces)")
    from imucal.io.calibration_file import MODEL_PART, describe_parts, parts_at

    held, held_obj = parts_at(output)  # "a temperature model (tempcal's, valid 12–48 °C)"
    held_model = describe_parts({MODEL_PART}, held_obj) if MODEL_PART in held else None
    if held_model is not None and not force:  # a warm-up's fit, lost without a word (T8-18)
        raise ImucalError(
            f"-o {output} holds {held_model} that the new calibration would "
            "not carry (calibrate writes the static part; tempcal adds the model): write it "
            f"elsewhere, or add --force and then run `imucal tempcal WARM-UP.mcap --calibration "
            f"{output} -o {output}` again (nothing was written)")
    settings = CalibrationSettings(
        method=method.value, model=model.value, use=use.value, start=start.value,
        gravity_mps2=gravity,
        latitude_deg=latitude, height_m=height, heading_deg=heading, window_s=window, init_s=init,
        threshold_m2_per_s4=threshold, min_still_s=min_still, min_poses=min_poses,
        selection=selection.value, samples_per_pose=samples_per_pose,
        use_annotations=not no_annotations, turn_closure_deg=turn_closure,
    )
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range,
                      imu=imu, topic=topic, truth=False)
    with naming_input(data):  # every error names the input (docs/conventions.md §3)
        result = calibrate(data, settings)
    obj = result.to_json()
    from imucal.logs.common import calibration_in_frd, is_frd_log

    obj = with_log_source(obj, data)  # the file says which IMU of a log it calibrates
    if is_frd_log(data):  # for the flight controller: the same calibration for FRD readings
        obj["log_frame"] = calibration_in_frd(obj)
    if export is CalibrationExport.I2CDEVLIB:
        obj["i2cdevlib"] = i2cdevlib_offsets(result)
    if output is not None:
        with atomic_output(output) as tmp:
            write_calibration(tmp, obj)
    if held_model is not None:  # --force: said, with the way back
        warn(f"{output} held {held_model}: replaced by the static "
             f"calibration alone; `imucal tempcal WARM-UP.mcap --calibration {output} -o "
             f"{output}` fits it again")
    for w in result.warnings:
        warn(w)
    if json_out:
        print_json(with_load_warnings(obj, data))
        return
    _print_table(result, obj, data)
    if output is not None:
        console.print(f"[green]wrote[/] {escape(str(output))}")


def gyro_scale_sigma(matrix: np.ndarray, matrix_sigma) -> np.ndarray | None:
    """1σ of the gyro's per-axis scale (the norm of each row of matrix⁻¹, the file's
    ``gyro.scale``) from the matrix entries' 1σ (``gyro.matrix_sigma``), propagated linearly
    entry by entry (their covariances are not in the file; session 9 T9-10). None without
    them."""
    if matrix_sigma is None:
        return None
    sig = np.asarray(matrix_sigma, float).reshape(3, 3)
    m = np.asarray(matrix, float)

    def scale(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.linalg.inv(x), axis=1)

    base = scale(m)
    var = np.zeros(3)
    for j in range(3):
        for k in range(3):
            h = max(1e-7, 1e-3 * sig[j, k])
            d = m.copy()
            d[j, k] += h
            var += ((scale(d) - base) / h * sig[j, k]) ** 2
    return np.sqrt(var)


def _pm(v: float, s: float | None, fmt: str) -> str:
    return (fmt % v) + ("" if s is None or not np.isfinite(s) else (" ± " + fmt % s))


def _print_table(r, obj: dict, data) -> None:
    g0 = mpu6050.G0
    name = obj["accel"]["model_name"]
    t = Table(title=f"{escape(str(r.source))}: {r.method}-position calibration, {name}, "
              f"{len(r.intervals)} poses ({r.interval_source}), g = {r.gravity:.5f} m/s²",
              title_justify="left")
    t.add_column("accelerometer")
    for ax in "xyz":
        t.add_column(ax, justify="right")
    s = r.accel_sigma
    t.add_row("bias, mg", *[_pm(r.accel_bias[i] / g0 * 1e3, None if s is None else
                                s[i] / g0 * 1e3, "%.2f") for i in range(3)])
    t.add_row("scale error, %", *[_pm((r.accel_scale[i] - 1) * 100, None if s is None else
                                      s[3 + i] * 100, "%.3f") for i in range(3)])
    t.add_row("α yz / zy / zx, deg", *[
        _pm(math.degrees(r.accel_angles[i]), None if s is None else math.degrees(s[6 + i]),
            "%.3f") for i in range(3)])
    console.print(t)
    print_log_source(data)
    console.print(f"  |a| − g residual RMS: {r.residual_before * 1e3:.2f} mm/s² before → "
                  f"{r.residual_after * 1e3:.2f} mm/s² after ({r.samples_used:,} samples)")
    console.print(f"  model: {r.model_reason}")
    if r.reference_temperature_c is not None:
        console.print(f"  biases hold at {r.reference_temperature_c:.1f} °C (the poses' mean "
                      "temperature)")
    if r.init_still_s is not None:
        console.print(f"  detector threshold from the first {r.init_still_s:.1f} s (still)")
    gt = Table(title="gyroscope", title_justify="left")
    gt.add_column("")
    for ax in "xyz":
        gt.add_column(ax, justify="right")
    gt.add_row("bias, deg/s", *[_pm(math.degrees(r.gyro_bias[i]),
                                    math.degrees(r.gyro_bias_sigma[i]), "%.4f") for i in range(3)])
    gs = np.asarray(obj["gyro"]["scale"])
    fitted = "scale" in obj["gyro"]["calibrated"]
    gsig = gyro_scale_sigma(np.asarray(obj["gyro"]["matrix"]), obj["gyro"].get("matrix_sigma"))
    gt.add_row("scale error, %", *[_pm((v - 1) * 100, None if gsig is None else gsig[i] * 100,
                                       "%.3f") if fitted else "not calibrated"
                                   for i, v in enumerate(gs)])
    console.print(gt)
    er = {"none": "not removed (give --latitude)", "vertical": "vertical part removed",
          "full": "removed (vertical and horizontal)"}[r.earth_rate]
    kept = "" if fitted else " — scale and misalignment not calibrated (the matrix is the identity)"
    console.print(f"  gyro: {r.gyro_method}{kept}; Earth rate {er}"
                  + (f" ({r.gyro_reason})" if r.gyro_reason else ""))
    g_sens = obj["gyro"].get("g_sensitivity")
    if g_sens is not None:  # rad/s per m/s² → deg/s per g, the datasheets' unit
        per_g = np.degrees(np.abs(np.asarray(g_sens["matrix"]))).max(axis=1) * r.gravity
        console.print("  gyro g-sensitivity (still readings depend on orientation; bias = "
                      "the reading at zero g, 1σ from what G·a leaves): largest "
                      + ", ".join(f"{ax} {v:.3f}" for ax, v in zip("xyz", per_g, strict=True))
                      + " deg/s per g (gyro.g_sensitivity; not applied by the file's model)")
    clock = obj["gyro"].get("device_clock")
    if clock is not None:
        effect = ("" if clock["scale_error_ppm"] is None else
                  f": the gyro scale, fitted on that clock, is {clock['scale_error_ppm']:+.0f} "
                  "ppm off true seconds (right for recordings on this board's clock)")
        console.print(f"  device clock {clock['rate_error_ppm']:+.1f} ± "
                      f"{clock['rate_error_sigma_ppm']:.2g} ppm against the host's over "
                      f"{clock['baseline_s']:.0f} s{effect} (gyro.device_clock)")
    for turn in obj["gyro"].get("closed_turns") or []:
        console.print(f"  full turn at samples {turn['start']}–{turn['end']}: "
                      f"{turn['angle_deg']:+.2f}° ({turn['closure_deg']:+.2f}° from "
                      f"{360 * turn['turns']}°, 1σ {turn['closure_sigma_deg']:.2f}° "
                      f"+ {turn['assumed_return_deg']:g}° return)")
    if "i2cdevlib" in obj:
        console.print("  i2cdevlib (paste into setup(), after mpu.initialize() and after any "
                      "offsets the recording was made with: these lines add to them):")
        for line in obj["i2cdevlib"]["arduino"]:
            console.print(f"    {line}")


def register(app) -> None:
    app.command("calibrate")(calibrate_cmd)
