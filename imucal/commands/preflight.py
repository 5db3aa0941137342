"""`imucal calibrate --method preflight`: the gyro bias from a session standing still before
take-off (the thesis' pre-flight calibration); the rest of `calibrate` is in calibrate.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.markup import escape

from imucal.commands.common import (
    console,
    load_input,
    naming_input,
    print_json,
    print_log_source,
    warn,
    with_load_warnings,
    with_log_source,
)


def preflight_cmd(session: Path, output: Path | None, calibration: Path | None,
                  latitude: float | None, json_out: bool, accel_unit: str, gyro_unit: str,
                  accel_range: int, gyro_range: int, imu, topic) -> None:
    from imucal.analysis.preflight import preflight_calibration
    from imucal.io.calibration_file import read_calibration, write_calibration
    from imucal.io.output import atomic_output

    base = read_calibration(calibration) if calibration is not None else None
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration,
                      imu=imu, topic=topic, truth=False)  # never compared against truth
    with naming_input(data):
        res = preflight_calibration(data, base=base, latitude_deg=latitude)
    obj = with_log_source(res.to_json(), data)  # the file says which IMU of a log it is
    if output is not None:
        with atomic_output(output) as tmp:
            write_calibration(tmp, obj)
    for w in res.warnings:
        warn(w)
    if json_out:  # the warnings as the other calibrate path gives them (not in the file)
        print_json(with_load_warnings({**obj, "warnings": list(res.warnings)}, data))
        return
    for n in res.notes:
        console.print(f"  note: {escape(n)}")
    console.print(f"{escape(data.name)}: pre-flight gyro calibration over {res.seconds:.1f} s "
                  f"({res.still_fraction:.0%} still)")
    print_log_source(data)
    deg = np.degrees
    at = "" if res.temperature_c is None else f", {res.temperature_c:.1f} °C"
    console.print(f"  residual gyro bias at the end (take-off{at}), deg/s: " + ", ".join(
        f"{ax} {deg(v):+.4f} ± {deg(s):.4f}" for ax, v, s in zip(
            "xyz", res.residual_bias, res.sigma, strict=True)))
    console.print(f"  horizontal axes from the loop's integral correction, the vertical "
                  f"(up = {np.round(res.up, 3).tolist()}) from the mean, both taken to the end "
                  f"along the fitted temperature slope; Earth rate "
                  f"{res.earth_rate}")
    console.print(f"  new gyro bias: {np.round(deg(res.bias), 4).tolist()} deg/s")
    if output is not None:
        console.print(f"[green]wrote[/] {escape(str(output))}")
