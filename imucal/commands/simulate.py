"""`imucal simulate`: make a session with known truth, no hardware needed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from imucal.commands.common import (
    CompressionOption,
    LayoutOption,
    RosImuFlag,
    err_console,
    progress_shown,
    status_console,
    warn,
)
from imucal.session.compression import Layout, mcap_compression
from imucal.sim.scenarios import Scenario


def _gm_number(value: str) -> float:
    """One of --gyro-gm's / --accel-gm's two numbers: the comma form ("0.05,20", as the help
    once showed <float,float>) gets the way to write it (tester10's T10-6a)."""
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{value!r} is not a number: give σ and the correlation time as two "
                         "numbers separated by a space (e.g. 0.1 0.2), not joined by a comma"
                         ) from None

def simulate_cmd(
    scenario: Annotated[Scenario, typer.Argument(
        help="static (a long still recording for drift/Allan), six-position (axis up/down "
        "poses), multi-position (N poses of random orientation with hand moves between them), "
        "flight (smooth ±60° roll/pitch manoeuvres with linear acceleration and motor "
        "vibration), drone (a multirotor: idling on the ground, then hovers that keep turning, "
        "long coordinated turns, rotor vibration of 0.5–3 g at 80–250 Hz aliased by the DLPF, "
        "a warming sensor), preflight (a multirotor standing on the ground, motors idling), "
        "warm-up (still while the temperature rises, for `imucal tempcal`) or hand-held (a 36 s "
        "still start, then 10 poses held by hand for 2–4 s with tremor: a first calibration "
        "without a jig).",
        show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Session file to write (.mcap).",
                                         show_default=False)],
    seed: Annotated[int, typer.Option(help="Random seed: the same seed gives the same sensor "
                                           "errors, motion and noise.")] = 0,
    rate: Annotated[float | None, typer.Option(
        help="Sample rate, Hz (1000/(1+SMPLRT_DIV)), every scenario: default 100; flight, "
        "drone and preflight 200.")] = None,
    duration: Annotated[float | None, typer.Option(
        help="Length, s: static (default 600), flight (default 120), drone (default 180), "
        "preflight (default 120), warm-up (default 2700). Refused for six-position, "
        "multi-position and hand-held: their length is --poses × --samples-per-pose.")] = None,
    poses: Annotated[int | None, typer.Option(help="multi-position (default 26), hand-held "
                                              "(default 10): number of poses.")] = None,
    samples_per_pose: Annotated[int | None, typer.Option(
        help="six-position, multi-position (default 4000, as the thesis used), hand-held "
        "(default: held 2–4 s): samples held in each pose.")] = None,
    dlpf: Annotated[int, typer.Option(help="DLPF_CFG 0..6 (3 = 44 Hz bandwidth).")] = 3,
    accel_range: Annotated[int | None, typer.Option(
        help="Accelerometer range, g: 2, 4, 8, 16 (default 2; flight 8; drone and preflight "
        "16).")] = None,
    gyro_range: Annotated[int | None, typer.Option(
        help="Gyro range, deg/s: 250, 500, 1000, 2000 (default 250; flight, drone and "
        "preflight 500).")] = None,
    latitude: Annotated[float, typer.Option(
        help="Latitude, deg: sets local gravity and the Earth-rate the gyro senses.")] = 50.45,
    gaps: Annotated[int, typer.Option(help="Every scenario: dropouts to inject (1–50 samples "
                                      "each, at random places; overlapping ones merge, "
                                      "and a warning says how many are left); "
                                      "refused for a recording under 200 samples.")] = 0,
    vibration_g: Annotated[float | None, typer.Option(
        help="drone, preflight: rotor vibration amplitude at full throttle, g (default: drawn "
        "within 0.5–3).", show_default=False)] = None,
    motor_hz: Annotated[float | None, typer.Option(
        help="drone, preflight: rotor vibration frequency, Hz (default: drawn within 80–250).",
        show_default=False)] = None,
    ideal: Annotated[bool, typer.Option("--ideal", help="A sensor without offset, scale or "
                                        "cross-axis errors (noise stays).")] = False,
    temp_from: Annotated[float, typer.Option(help="warm-up: starting temperature, °C.")] = 12.0,
    temp_to: Annotated[float, typer.Option(help="warm-up: final temperature, °C.")] = 48.0,
    run: Annotated[int, typer.Option(help="warm-up: another run of the same unit (same seed): "
                                     "fresh noise, same errors and bias(T).")] = 0,
    scale_tempco: Annotated[float, typer.Option(
        help="warm-up: half-width of the scale factors' temperature coefficient, ppm/°C.")]
    = 0.0,
    gyro_gm: Annotated[tuple[float, float] | None, typer.Option(
        help="A first-order Gauss–Markov bias on each gyro axis: its σ (deg/s) and "
        "correlation time (s), e.g. --gyro-gm 0.1 0.2 (default: none).",
        show_default=False, metavar="SIGMA TAU", parser=_gm_number)] = None,
    accel_gm: Annotated[tuple[float, float] | None, typer.Option(
        help="The same on each accelerometer axis: σ (mg) and correlation time (s).",
        show_default=False, metavar="SIGMA TAU", parser=_gm_number)] = None,
    device_clock_ppm: Annotated[float | None, typer.Option(
        help="Every scenario: how fast the board's clock (the device timestamps) runs against "
        "the host's, ppm (an Arduino's ceramic resonator: up to ±5000; default drawn within "
        "±1000, 0 with --ideal).", show_default=False)] = None,
    compression: CompressionOption = None,
    layout: LayoutOption = Layout.BLOCKS,
    ros_imu: RosImuFlag = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing file at -o (the old file stays until the new "
        "one is complete).")] = False,
) -> None:
    """Simulate an MPU-6050 recording, with its ground truth, into a session file.

    The sensor gets errors drawn within datasheet tolerances, datasheet noise shaped by the
    DLPF, bias random walk, temperature drift, the Earth's rotation and local gravity. Truth
    (attitude, rates, the true errors and noise parameters) is stored in the session for tests
    and evaluation."""
    from imucal.io.output import atomic_output, check_output_folders, refuse_existing

    refuse_existing("-o", output, force)
    check_output_folders({"-o": output})  # before simulating; -o never creates folders
    # the simulator (scipy.signal: ≈ 1 s of CPU) only once -o is known to be writable: a
    # refusal is the one line, at once (session 5, N8)
    from imucal.sim.simulator import SimSettings, WarmupSettings, simulate

    scenario_name = Scenario(scenario).value
    from dataclasses import replace

    from imucal.mpu6050 import G0
    from imucal.sim.sensor_model import DEFAULT_NOISE

    noise = DEFAULT_NOISE
    from imucal.errors import ImucalError

    for opt, given, to_si, field in (("--gyro-gm", gyro_gm, math.radians, "gyro"),
                                     ("--accel-gm", accel_gm, lambda mg: mg * 1e-3 * G0, "accel")):
        if given is None:
            continue
        try:  # the library's message gives σ in the unit the option takes; the option names it
            noise = replace(noise, **{f"{field}_gm_sigma": to_si(given[0]),
                                      f"{field}_gm_tau_s": given[1]})
        except ImucalError as e:
            raise ImucalError(f"{opt} {given[0]:g} {given[1]:g}: {e}") from None

    settings = SimSettings(
        scenario=scenario_name, seed=seed, rate_hz=rate, duration_s=duration, poses=poses,
        samples_per_pose=samples_per_pose, dlpf_cfg=dlpf, accel_range_g=accel_range,
        gyro_range_dps=gyro_range, latitude_deg=latitude, gaps=gaps, errors=not ideal,
        vibration_g=vibration_g, motor_hz=motor_hz, noise=noise,
        device_clock_error_ppm=device_clock_ppm,
        warmup=WarmupSettings(start_c=temp_from, end_c=temp_to, run=run,
                              scale_tempco_ppm_per_c=scale_tempco),
    )
    sim = simulate(settings)
    if sim.gaps_placed() < gaps:  # said, not silent (session 5, T8)
        warn(f"--gaps {gaps}: {sim.gaps_placed()} gap(s) in the recording, the others overlapped "
             "and merged into them (a longer recording spreads them)")
    with Progress(TextColumn("[bold]simulating[/] {task.description}"), BarColumn(),
                  TimeRemainingColumn(), console=err_console, transient=True,
                  disable=sim.n_out < PROGRESS_SAMPLES or not progress_shown()) as progress:
        task = progress.add_task(scenario_name, total=sim.n_out)
        with atomic_output(output, replace=force) as tmp:  # another run's -o kept (T8-19)
            n = sim.write(tmp, compression=mcap_compression(compression),
                          progress=lambda k: progress.update(task, completed=k), ros_imu=ros_imu,
                          layout=Layout(layout).value)
    cfg = sim.config
    status_console(output).print(
        f"[green]wrote[/] {escape(str(output))}: {scenario_name}, {n} samples"
        f"{f' ({sim.n_out - n} dropped)' if n < sim.n_out else ''}, "
        f"{(sim.n_out - 1) / sim.true_rate:.1f} s at {cfg.rate_hz:g} Hz (±{cfg.accel_range_g} g, "
        f"±{cfg.gyro_range_dps} deg/s, DLPF {cfg.dlpf_cfg}), "
        f"{len(sim.pose_annotations())} pose annotation(s), ground truth included"
    )
    clipped = sim.adc_clipping_note()
    if clipped is not None:  # what --accel-range/--gyro-range made of the motion (T6-7)
        status_console(output).print(f"note: {escape(clipped)}")


PROGRESS_SAMPLES = 200_000
"""A simulation this long or longer shows its progress (on a terminal's stderr)."""


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
