"""`simulate`'s options name the scenarios they apply to, and one a scenario does not take is
refused in one line, not ignored (session 5, T8)."""

import json
import typing

import pytest
from conftest import assert_one_line_error, run_here

from imucal.commands.simulate import simulate_cmd
from imucal.sim.simulator import _DEFAULTS, POSE_SCENARIOS


def option_help(name: str) -> str:
    hints = typing.get_type_hints(simulate_cmd, include_extras=True)
    return " ".join(hints[name].__metadata__[0].help.split())


@pytest.mark.parametrize("scenario", POSE_SCENARIOS)
def test_duration_is_refused_for_the_pose_scenarios(tmp_path, scenario):
    out = tmp_path / "p.mcap"
    proc = run_here("simulate", scenario, "-o", out, "--duration", "20", check=False)
    assert_one_line_error(proc, f"--duration does not apply to {scenario}", "--samples-per-pose")
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (("static", "--poses", "3"), "--poses does not apply to static"),
    (("six-position", "--poses", "3"), "--poses does not apply to six-position"),
    (("flight", "--samples-per-pose", "100"), "--samples-per-pose does not apply to flight"),
    (("static", "--vibration-g", "1"), "--vibration-g does not apply to static"),
    (("warm-up", "--motor-hz", "100"), "--motor-hz does not apply to warm-up"),
    (("static", "--temp-to", "40"), "--temp-to does not apply to static (only to warm-up)"),
    (("flight", "--run", "1", "--scale-tempco", "50"),
     "--scale-tempco and --run do not apply to flight"),
])
def test_options_a_scenario_does_not_take_are_refused(tmp_path, args, needle):
    out = tmp_path / "x.mcap"
    proc = run_here("simulate", args[0], "-o", out, "--duration", "1", *args[1:], check=False) \
        if args[0] not in POSE_SCENARIOS else \
        run_here("simulate", *args, "-o", out, "--samples-per-pose", "50", check=False)
    assert_one_line_error(proc, needle)
    assert not out.exists()


def test_gaps_that_cannot_be_placed_are_refused_and_those_that_can_are_injected(tmp_path):
    short = tmp_path / "short.mcap"
    proc = run_here("simulate", "static", "-o", short, "--duration", "1", "--gaps", "50",
                    check=False)
    assert_one_line_error(proc, "--gaps 50", "at least 200")
    assert not short.exists()
    ok = tmp_path / "ok.mcap"
    run_here("simulate", "static", "-o", ok, "--duration", "5", "--gaps", "3")
    info = json.loads(run_here("info", ok, "--json").stdout)
    assert info["dropped"] > 0 and 1 <= info["gap_count"] <= 3


def test_each_options_help_names_the_scenarios_it_applies_to_with_their_defaults():
    """Checked against the simulator's own table of defaults, so a scenario added or changed
    there fails here until the help says it."""
    duration, rate = option_help("duration"), option_help("rate")
    arange, grange = option_help("accel_range"), option_help("gyro_range")
    for scenario, (hz, dur, g, dps) in _DEFAULTS.items():
        if dur is None:
            assert scenario in POSE_SCENARIOS and scenario in duration.split("Refused for")[1]
        else:
            assert f"{scenario} (default {dur:g})" in duration, scenario
        for text, value, default in ((rate, hz, 100), (arange, g, 2), (grange, dps, 250)):
            # "default 100; flight, drone and preflight 200": each clause names its value
            clauses = [c.strip(" ().") for c in text.split("default ", 1)[1].split(";")]
            assert clauses[0] == f"{default:g}", text
            named = [c for c in clauses[1:] if scenario in c.split()[:-1]
                     or f"{scenario}," in c]
            if value != default:
                assert len(named) == 1 and named[0].endswith(f" {value:g}"), (scenario, text)
            else:
                assert not named, (scenario, text)
    for scenario in POSE_SCENARIOS:
        assert scenario in option_help("samples_per_pose")
    assert "six-position" not in option_help("poses")


def test_gaps_that_merged_are_said_and_counted_as_info_counts_them(tmp_path):
    """40 gaps of 1–50 samples in a 5 s recording overlap: fewer are in it than asked, and the
    command says how many (the count info reads from the written session); none merged: no
    word."""
    crowded = tmp_path / "crowded.mcap"
    proc = run_here("simulate", "static", "-o", crowded, "--duration", "5", "--gaps", "40")
    info = json.loads(run_here("info", crowded, "--json").stdout)
    assert 1 <= info["gap_count"] < 40
    assert f"warning: --gaps 40: {info['gap_count']} gap(s) in the recording" in \
        " ".join(proc.stderr.split()), proc.stderr
    spread = tmp_path / "spread.mcap"
    proc = run_here("simulate", "static", "-o", spread, "--duration", "60", "--gaps", "3")
    assert json.loads(run_here("info", spread, "--json").stdout)["gap_count"] == 3
    assert "warning" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("args, needle", [
    (("--gyro-gm", "-0.1", "1"), "--gyro-gm -0.1 1: the gyro Gauss–Markov bias needs σ ≥ 0 "
     "deg/s and, when σ > 0, a correlation time > 0 s (got σ -0.1 deg/s, τc 1 s)"),
    (("--accel-gm", "2", "0"), "--accel-gm 2 0: the accel Gauss–Markov bias needs σ ≥ 0 mg "
     "and, when σ > 0, a correlation time > 0 s (got σ 2 mg, τc 0 s)"),
    (("--accel-gm", "-0.35", "5"), "(got σ -0.35 mg, τc 5 s)"),
])
def test_a_gauss_markov_sigma_is_echoed_as_given_with_its_unit(tmp_path, args, needle):
    """Session 7 T7-7: σ given in deg/s (mg) was echoed in rad/s (m/s²), without a unit:
    "(got σ -0.00174533, τc 1 s)"."""
    out = tmp_path / "x.mcap"
    proc = run_here("simulate", "static", "-o", out, "--duration", "1", *args, check=False)
    assert_one_line_error(proc, needle)
    assert not out.exists()


@pytest.mark.parametrize("option", ["--gyro-gm", "--accel-gm"])
def test_a_gauss_markov_pair_joined_by_a_comma_gets_how_to_write_it(tmp_path, option):
    """tester10's T10-6a: the help showed `<float,float>...`, and `--gyro-gm 0.05,20` got
    "Input should be a valid number, unable to parse string as a number"."""
    out = tmp_path / "x.mcap"
    proc = run_here("simulate", "static", "-o", out, option, "0.05,20", "--duration", "1",
                    check=False)
    assert_one_line_error(proc, f"Invalid value for '{option}': '0.05,20' is not a number: "
                          "give σ and the correlation time as two numbers separated by a space "
                          "(e.g. 0.1 0.2), not joined by a comma")
    assert "Value error" not in proc.stderr and not out.exists()
    helped = run_here("simulate", "--help")
    assert "<float,float>" not in helped.stdout
    assert helped.stdout.count("SIGMA TAU") == 2, helped.stdout


@pytest.mark.parametrize("option", ["--gyro-gm", "--accel-gm"])
@pytest.mark.parametrize("tail", [["{o}", "0.05,20"], ["{o}=0.05,20"]])
def test_a_joined_pair_last_on_the_line_gets_how_to_write_it_too(tmp_path, option, tail):
    """The joined pair as the line's last word left click one value short: "Option
    '--gyro-gm' requires 2 arguments." (session 10's closing note); it gets the words it gets
    elsewhere on the line. One value short is still said so."""
    out = tmp_path / "x.mcap"
    proc = run_here("simulate", "static", "-o", out, "--duration", "1",
                    *(t.format(o=option) for t in tail), check=False)
    assert_one_line_error(proc, f"Invalid value for '{option}': '0.05,20' is not a number: "
                          "give σ and the correlation time as two numbers separated by a space "
                          "(e.g. 0.1 0.2), not joined by a comma", "`imucal simulate --help`")
    assert "requires 2 arguments" not in proc.stderr and not out.exists()
    short = run_here("simulate", "static", "-o", out, "--duration", "1", option, "0.05",
                     check=False)
    assert_one_line_error(short, f"Option '{option}' requires 2 arguments")


@pytest.mark.parametrize("duration", ["0.01", "1e-9", "0.015", "0.02"])
def test_a_duration_under_two_samples_is_refused(tmp_path, duration):
    """Session 9 T9-8: it wrote a 0- or 1-sample session "of −0.0 s" with exit 0, which every
    command then refuses."""
    out = tmp_path / "short.mcap"
    proc = run_here("simulate", "static", "-o", out, "--duration", duration, check=False)
    assert_one_line_error(proc, f"--duration {float(duration):g} s holds",
                          "a recording needs at least 2", "give --duration 0.0204 or more")
    assert not out.exists()


def test_the_duration_the_refusal_names_is_enough(tmp_path):
    out = tmp_path / "two.mcap"
    run_here("simulate", "static", "-o", out, "--duration", "0.0204")
    info = json.loads(run_here("info", out, "--json").stdout)
    assert info["samples"] == 2 and info["rate_hz"] is not None
