"""NaN and ±infinity in number options: refused as a usage error (one line, exit code 2) by
every command before it reads anything, and by the library settings themselves — never a
result holding a NaN (a calibration with a null gyro bias) or an internal error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from conftest import run_in_process

from imucal.analysis.calibrate_settings import CalibrationSettings
from imucal.cli import build_app
from imucal.errors import ImucalError
from imucal.sim.simulator import SimSettings, WarmupSettings

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "sample_logs" / "multi_position.mcap"

POSITIONAL = {"simulate": ["static"],
              "capture": ["--source", "sim"]}
"""Arguments a command needs before its options (the others take the session)."""


def run_cli(capsys, args: list[str]) -> tuple[int, str]:
    code, _, err = run_in_process(capsys, *args)
    return code, err


def float_options() -> list[tuple[str, str]]:
    """(command, flag) for every option of every command (and of every batch subcommand,
    as "batch NAME") that takes a float."""
    import typer

    group = typer.main.get_command(build_app())
    commands = []
    for name, command in group.commands.items():  # type: ignore[attr-defined]
        subs = getattr(command, "commands", None)
        if subs:
            commands += [(f"{name} {sub}", c) for sub, c in subs.items()]
        else:
            commands.append((name, command))
    found = []
    for name, command in commands:
        for param in command.params:
            desc = getattr(param, "type_descriptor", None)
            flags = [o for o in param.opts if o.startswith("--")]
            if desc is not None and desc.annotation is float and flags and \
                    not getattr(param, "multiple", False):
                found.append((name, flags[0]))
    return found


OPTIONS = float_options()


def test_the_commands_have_float_options():
    commands = {c for c, _ in OPTIONS}
    assert {"calibrate", "drift", "fuse", "simulate", "tempcal", "batch fuse"} <= commands
    assert ("calibrate", "--heading") in OPTIONS and ("simulate", "--scale-tempco") in OPTIONS


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
@pytest.mark.parametrize(("command", "flag"), OPTIONS)
def test_every_float_option_refuses_non_finite(capsys, tmp_path, command, flag, value):
    words = command.split()
    if words[0] == "batch":
        positional = [str(ROOT / "sample_logs")]
    else:
        positional = POSITIONAL.get(command, [str(SESSION)])
    args = [*words, *positional, f"{flag}={value}"]
    if command in ("simulate", "capture", "export", "report", "demo", "repair", "import"):
        args += ["-o", str(tmp_path / "out.x")]
    code, err = run_cli(capsys, args)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert lines[-1].startswith("imucal: error:") and flag in lines[-1], err
    assert "finite" in lines[-1] and "internal" not in err and "Traceback" not in err
    assert not (tmp_path / "out.x").exists()


def test_a_finite_heading_still_calibrates(capsys):
    code, err = run_cli(capsys, ["calibrate", str(SESSION), "--latitude", "50",
                                 "--heading", "30", "--json"])
    assert code == 0, err


@pytest.mark.parametrize("kw", [{"heading_deg": math.nan}, {"heading_deg": math.inf},
                                {"window_s": math.inf}, {"init_s": math.inf},
                                {"min_still_s": math.inf}, {"window_s": math.nan}])
def test_calibration_settings_refuse_non_finite(kw):
    with pytest.raises(ImucalError, match="finite|positive"):
        CalibrationSettings(**kw)


@pytest.mark.parametrize("value", [math.nan, math.inf, -50.0, 1e300])
def test_warmup_scale_tempco_is_bounded(value):
    with pytest.raises(ImucalError, match="scale-tempco"):
        WarmupSettings(scale_tempco_ppm_per_c=value)
    WarmupSettings(scale_tempco_ppm_per_c=100.0)


@pytest.mark.parametrize("name", ["temp_c", "jitter_us", "warmup_tau_s", "height_m",
                                  "latitude_deg"])
def test_sim_settings_refuse_non_finite(name):
    with pytest.raises(ImucalError):
        SimSettings(**{name: math.nan})
