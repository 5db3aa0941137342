"""`imucal tempcal`: bias against temperature from a still warm-up, into the calibration file and
ArduPilot / PX4 parameter files."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from imucal.commands.common import (
    ACCEL_UNIT,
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
    print_json,
    print_log_source,
    warn,
    with_load_warnings,
)
from imucal.errors import ImucalError

G0 = 9.80665


def tempcal_cmd(
    session: InputPath,
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="Write the calibration file (JSON, format imucal-calibration/2) "
        "with the temperature model.", show_default=False)] = None,
    order: Annotated[int | None, typer.Option(
        help="Polynomial order 1..5 for every axis (default: chosen by the data; at most 3 "
        "with --ardupilot/--px4).", show_default=False)] = None,
    calibration: Annotated[Path | None, typer.Option(
        "--calibration", help="A multi-position calibration (`imucal calibrate -o`) to extend: "
        "the file written holds it plus the temperature model relative to the temperature it "
        "was made at.", show_default=False)] = None,
    ardupilot: Annotated[Path | None, typer.Option(
        help="Also write ArduPilot parameters (INS_TCALn_*, .parm).", show_default=False)] = None,
    ardupilot_imu: Annotated[int, typer.Option(help="ArduPilot IMU number (INS_TCALn), 1..3.")]
    = 1,
    px4: Annotated[Path | None, typer.Option(
        help="Also write PX4 thermal calibration parameters (TC_A0_*, TC_G0_*; QGC .params).",
        show_default=False)] = None,
    px4_instance: Annotated[int, typer.Option(help="PX4 sensor instance (TC_A<n>), 0..3.")] = 0,
    px4_accel_id: Annotated[int | None, typer.Option(
        help="PX4 accelerometer device ID for TC_A0_ID (default: from a PX4 log's "
        "sensor_accel device_id).",
        show_default=False)] = None,
    px4_gyro_id: Annotated[int | None, typer.Option(
        help="PX4 gyro device ID for TC_G0_ID (default: from a PX4 log, the CAL_GYROn_ID "
        "beside the accelerometer's CAL_ACCn_ID).",
        show_default=False)] = None,
    reference_temperature: Annotated[float | None, typer.Option(
        help="Without --calibration: the temperature the correction is relative to, °C "
        "(default: the middle of the range).", show_default=False)] = None,
    tclr: Annotated[bool, typer.Option(
        "--tclr", help="ArduPilot log: fit its TCLR learning records (the 0.5 °C bins ArduPilot "
        "logs while learning, INS_TCALn_ENABLE = 2; --imu picks the instance I) instead of "
        "the IMU samples.")] = False,
    bin_width: Annotated[float, typer.Option(help="Temperature bin width, °C.")] = 0.5,
    min_span: Annotated[float, typer.Option(help="Smallest temperature span accepted, °C.")]
    = 10.0,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = 2,
    gyro_range: GyroRange = 250,
    imu: ImuInstance = None,
    topic: LogTopic = None,
    force: OutputForce = False,
) -> None:
    """Fit the gyro and accelerometer bias against temperature from a still recording through
    a temperature change (a cold start warming up, self-heating, or a heated board).

    Samples are binned by temperature (a slow warm-up is not weighted by time), each bin's
    robust mean is fitted with a polynomial per axis (outlier bins rejected; order chosen by
    leave-one-out error unless --order), with its residual and valid range. Every command
    that takes --calibration then corrects each sample from its temperature. Flight logs with
    temperature (PX4 sensor_accel, ArduPilot IMU.T) are valid inputs."""
    from imucal.analysis.tempcal import (
        EXPORT_MAX_ORDER,
        TempcalSettings,
        check_export_order,
        px4_device_ids,
        tempcal,
    )
    from imucal.io.calibration_file import (
        read_calibration,
        read_calibration_json,
        write_calibration,
    )

    exporting = ardupilot is not None or px4 is not None
    if exporting and order is not None and order > EXPORT_MAX_ORDER:
        raise ImucalError(f"ArduPilot and PX4 take a cubic at most: give --order "
                          f"{EXPORT_MAX_ORDER} or less with --ardupilot/--px4")
    if ardupilot_imu not in (1, 2, 3):
        raise ImucalError("--ardupilot-imu must be 1, 2 or 3")
    if not 0 <= px4_instance <= 3:
        raise ImucalError("--px4-instance must be 0..3")
    _export_options_apply(ardupilot, ardupilot_imu, px4,
                          {"--px4-instance": px4_instance if px4_instance != 0 else None,
                           "--px4-accel-id": px4_accel_id, "--px4-gyro-id": px4_gyro_id})
    from imucal.io.px4_params import px4_device_id_param

    for value, flag in ((px4_accel_id, "--px4-accel-id"), (px4_gyro_id, "--px4-gyro-id")):
        if value is not None:
            px4_device_id_param(value, flag)  # refused before the fit, not after
    from imucal.io.output import (
        ARDUPILOT_PARAMS,
        CALIBRATION,
        PX4_PARAMS,
        atomic_output,
        check_calibration_suffix,
        check_outputs,
    )

    # -o may name the --calibration file it extends (read first, replaced atomically: imucal
    # wrote it, so no --force is needed); no other output may (T12-11)
    check_outputs({"-o": output, "--ardupilot": ardupilot, "--px4": px4},
                  {"": session, "--calibration": calibration},
                  writes={"-o": CALIBRATION, "--ardupilot": ARDUPILOT_PARAMS,
                          "--px4": PX4_PARAMS}, force=force, json=json_out,
                  in_place=("-o", "--calibration"))
    check_calibration_suffix("-o", output)
    from imucal.io.calibration_file import (
        GYRO_BIAS_PART,
        MODEL_PART,
        calibration_loss,
        parts_at,
    )

    # what -o holds that this file would not carry (T12-12): calibrate's accelerometer part and
    # gyro matrix, unless --calibration brings them (the gyro bias is the fit's at T_ref)
    replaced = calibration_loss(
        "-o", output, {MODEL_PART, GYRO_BIAS_PART} | parts_at(calibration)[0],
        "tempcal writes the temperature model on " + (
            "the static part of --calibration" if calibration is not None else
            "an identity static part without --calibration"),
        f"add --calibration {output} to add the model to it", force)
    settings = TempcalSettings(order=order, max_order=EXPORT_MAX_ORDER if exporting else 5,
                               bin_width_c=bin_width, min_span_c=min_span,
                               reference_temperature_c=reference_temperature)
    static = static_json = None
    if calibration is not None:
        static, static_json = read_calibration(calibration), read_calibration_json(calibration)
        if reference_temperature is not None:
            raise ImucalError("--reference-temperature is the input calibration's temperature "
                              "with --calibration; drop one")
    if tclr:
        from imucal.analysis.tempcal import tempcal_from_bins
        from imucal.logs.dataflash import FORMAT as DATAFLASH
        from imucal.logs.tclr import read_tclr

        inst, a, g, early_tclr = read_tclr(session, imu)
        result = tempcal_from_bins((a.temp_c, a.value, a.count), (g.temp_c, g.value, g.count),
                                   f"{session.name} TCLR I={inst}", settings, static,
                                   static_json, shown=f"{session} TCLR I={inst}")
        log_accel_id = log_gyro_id = None
        data = None  # the TCLR records are the input: no samples loaded
        log_imu: int | None = inst
        tclr_source: str | None = f"{DATAFLASH}:TCLR[{inst}]"
        if early_tclr:
            from imucal.logs.tclr import EARLY_LAYOUT, EARLY_MIN_SAMPLES

            result.warnings.append(
                f"TCLR records in the early layout ({EARLY_LAYOUT}): no sample counts, each "
                f"counted as the {EARLY_MIN_SAMPLES} that firmware averaged at least"
                + ("; --ardupilot is written about (TMIN + TMAX)/2, as that firmware corrects "
                   "(current firmware corrects about 35 °C: learn again with it to use it there)"
                   if ardupilot is not None else ""))
    else:
        early_tclr = False
        data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, imu=imu,
                          topic=topic, truth=False)
        result = tempcal(data, settings, static, static_json)
        tclr_source = None
        log_accel_id, log_gyro_id = px4_device_ids(data)
        log_imu = _ardupilot_instance(data)
    px4_accel_id = log_accel_id if px4_accel_id is None else px4_accel_id
    px4_gyro_id = log_gyro_id if px4_gyro_id is None else px4_gyro_id
    if ardupilot is not None and log_imu is not None and log_imu + 1 != ardupilot_imu:
        result.warnings.append(f"the samples are ArduPilot's IMU {log_imu + 1} (instance "
                               f"{log_imu}) but --ardupilot-imu {ardupilot_imu} writes "
                               f"INS_TCAL{ardupilot_imu}: give --ardupilot-imu {log_imu + 1} "
                               "unless that is meant")
    if calibration is not None and static_json is not None and "temperature_model" in static_json:
        result.warnings.append(f"{calibration.name} already had a temperature model: replaced")
    obj = result.to_json()
    if exporting:
        check_export_order(result.accel.orders + result.gyro.orders)
        exported = result.export_correction()  # in the board frame (refused if it cannot be)
    from imucal.io.output import all_or_none

    with all_or_none():  # -o, --ardupilot, --px4 renamed into place together, or none (T12-15)
        if output is not None:
            with atomic_output(output) as tmp:
                write_calibration(tmp, obj)
        if ardupilot is not None:
            from imucal.io.ardupilot_params import write_ardupilot_params

            with atomic_output(ardupilot) as tmp:
                write_ardupilot_params(tmp, exported, ardupilot_imu,
                                       with_caltemp=static is not None, source=result.source,
                                       reference_c=0.5 * sum(exported.valid_range_c)
                                       if early_tclr else None)
        if px4 is not None:
            from imucal.io.px4_params import write_px4_params

            with atomic_output(px4) as tmp:
                write_px4_params(tmp, exported, px4_instance, px4_accel_id, px4_gyro_id,
                                 source=result.source)
    if replaced is not None:  # --force: said, with the way to keep it
        warn(replaced)
    for w in result.warnings:
        warn(w)
    if json_out:
        if result.truth is not None:
            from imucal.io.calibration_file import TEMPERATURE_UNITS

            obj["truth_max_error"] = {**result.truth, "units": TEMPERATURE_UNITS}
        # "warnings": what stderr said (the input's, then the fit's; the file keeps the fit's)
        out = with_load_warnings({**obj, "warnings": list(result.warnings)}, data)
        if tclr_source is not None:  # the log's learning records, not an IMU's samples
            out["log_source"] = tclr_source
        print_json(out)
        return
    _print(result, data, tclr_source)
    written = [str(p) for p in (output, ardupilot, px4) if p is not None]
    if written:
        console.print(f"[green]wrote[/] {', '.join(written)}")


def _print(r, data, tclr_source: str | None = None) -> None:
    lo, hi = r.valid_range_c
    rate = "" if math.isnan(r.rise_rate_c_per_min) else \
        f"{r.rise_rate_c_per_min:+.2f} °C/min on average, "
    console.print(f"{r.source}: {r.span_c:.1f} °C span ({lo:.2f} … {hi:.2f} °C valid), "
                  f"{rate}{r.samples_used:,} still "
                  f"samples in {r.gyro.bins.temp_c.size} bins of {r.settings.bin_width_c:g} °C; "
                  f"correction relative to {r.reference_temperature_c:.2f} °C"
                  + (" (the input calibration's temperature)" if r.static is not None else ""))
    if tclr_source is not None:
        console.print(escape(f"  source: {tclr_source} (the log's temperature-learning records "
                             "of that IMU, not its samples)"))
    print_log_source(data)
    sp = r.spread()
    t = Table(title="bias against temperature", title_justify="left")
    for c in ("", "order", "residual RMS", "spread before", "spread after", "reduction"):
        t.add_column(c, justify="right" if c else "left")
    for name, fit, scale, unit in (("gyro", r.gyro, 180 / math.pi, "deg/s"),
                                   ("accel", r.accel, 1e3 / G0, "mg")):
        for i, ax in enumerate("xyz"):
            b, a = sp[name]["before"][i], sp[name]["after"][i]
            t.add_row(f"{name} {ax}", str(fit.orders[i]),
                      f"{fit.residual_rms[i] * scale:.4f} {unit}", f"{b * scale:.4f} {unit}",
                      f"{a * scale:.4f} {unit}", f"{(1 - a / b) * 100 if b > 0 else 0:.1f} %")
    console.print(t)
    if r.truth is not None:
        g = max(r.truth["gyro"]) * 180 / math.pi
        a = max(r.truth["accel"]) * 1e3 / G0
        console.print(f"  against the simulator's truth: largest error of the fitted change "
                      f"{g:.4f} deg/s (gyro), {a:.4f} mg (accel)")


def _ardupilot_instance(data) -> int | None:
    """The 0-based IMU instance of an ArduPilot log's samples, else None."""
    info = (data.log_info if data is not None else None) or {}
    if info.get("format") != "ArduPilot DataFlash":
        return None
    inst = (info.get("source") or {}).get("instance")
    return int(inst) if inst is not None else None


def register(app) -> None:
    app.command("tempcal")(tempcal_cmd)


def _export_options_apply(ardupilot: Path | None, ardupilot_imu: int, px4: Path | None,
                          px4_given: dict[str, int | None]) -> None:
    """An option of the parameter file that is not written does nothing: refused (README: an
    option that does not apply is refused, not ignored). An option at its default (1, 0)
    cannot be told from one not given, and changes nothing."""
    if ardupilot is None and ardupilot_imu != 1:
        raise ImucalError(f"--ardupilot-imu {ardupilot_imu} numbers the INS_TCALn parameters "
                          "of --ardupilot FILE.parm, which is not written; give --ardupilot or "
                          "omit --ardupilot-imu")
    given = [f"{flag} {v}" for flag, v in px4_given.items() if v is not None]
    if px4 is None and given:
        raise ImucalError(f"{', '.join(given)}: for the thermal parameters of --px4 "
                          "FILE.params, which is not written; give --px4 or omit "
                          f"{'them' if len(given) > 1 else 'it'}")
