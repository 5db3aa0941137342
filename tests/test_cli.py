"""The command line as a user meets it: help, outputs, JSON contracts, one-line errors."""

import json

import numpy as np
import pytest
from conftest import ROOT, assert_one_line_error, run_cli, run_here

from imucal import __version__
from imucal.io.load import load_imu

CONTRACT_INFO_KEYS = {"samples", "duration_s", "rate_hz", "dropped", "source"}


def test_version_and_help():
    # `python -m imucal` itself, in a fresh process as a user starts it; the rest in-process
    assert run_cli("--version").stdout.strip() == f"imucal {__version__}"
    top = run_here("--help").stdout
    for cmd in ("simulate", "info", "export", "repair"):
        assert cmd in top
        sub = run_here(cmd, "--help").stdout
        assert "Usage" in sub and len(sub) > 300


def test_simulate_info_export(tmp_path):
    out = tmp_path / "six.mcap"
    proc = run_here("simulate", "six-position", "-o", out, "--seed", "2", "--samples-per-pose", "200")
    assert "6 pose annotation(s)" in proc.stdout
    info = json.loads(run_here("info", out, "--json").stdout)
    assert CONTRACT_INFO_KEYS <= info.keys()
    assert info["source"] == "sim" and info["has_truth"] and info["poses"] == 6
    assert info["dropped"] == 0 and not info["truncated"]
    assert abs(info["rate_hz"] - 100) < 1.5 and info["config"]["dlpf_cfg"] == 3
    assert info["samples"] > 6 * 200
    human = run_here("info", out).stdout
    assert "six.mcap" in human and "ground truth" in human
    csv, ref = tmp_path / "six.csv", tmp_path / "ref.csv"
    run_here("export", out, "-o", csv, "--reference", ref)
    assert csv.read_text().splitlines()[0] == "t,ax,ay,az,gx,gy,gz,temp"
    assert ref.read_text().splitlines()[0] == "t,qw,qx,qy,qz"
    d = load_imu(csv)
    assert d.n == info["samples"]
    assert np.linalg.norm(d.accel[:50].mean(axis=0)) == pytest.approx(9.81, rel=0.1)
    info_csv = json.loads(run_here("info", csv, "--json").stdout)
    assert info_csv["samples"] == info["samples"] and info_csv["source"] == "csv"


def test_info_reports_gaps(gappy_session):
    info = json.loads(run_here("info", gappy_session, "--json").stdout)
    assert info["dropped"] > 0 and info["gap_count"] == len(info["gaps"]) >= 1


def test_truncated_file_info_and_repair(tmp_path, flight_session):
    cut = tmp_path / "cut.mcap"
    data = flight_session.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    proc = run_here("info", cut, "--json")
    info = json.loads(proc.stdout)  # stdout stays pure JSON; the warning goes to stderr
    assert info["truncated"] and 0 < info["recovered_bytes"] < info["file_bytes"]
    assert "cut short" in proc.stderr and "imucal repair" in proc.stderr  # as every command words it
    fixed = tmp_path / "fixed.mcap"
    proc = run_here("repair", cut, "-o", fixed)
    assert "Recovered" in proc.stdout
    info2 = json.loads(run_here("info", fixed, "--json").stdout)
    assert not info2["truncated"] and info2["samples"] == info["samples"]
    assert_one_line_error(run_here("repair", cut, "-o", cut, check=False), "input")


@pytest.mark.parametrize(
    "content, name, needle",
    [
        (b"", "empty.mcap", "empty"),
        (b"hello", "junk.mcap", "not an MCAP"),
        (b"t,ax,ay\n0,1,2\n", "few.csv", "lacks column"),
        (b"t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n0,0,0,1,0,0,0\n", "dup.csv", "nowhere at line 3"),
        (b"t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n1,0,0,NaN,0,0,0\n", "nan.csv", "NaN"),
    ],
)
def test_bad_input_gives_one_line_and_nonzero_exit(tmp_path, content, name, needle):
    p = tmp_path / name
    p.write_bytes(content)
    for cmd in (["info", p], ["info", p, "--json"], ["export", p, "-o", tmp_path / "o.csv"]):
        proc = run_here(*cmd, check=False)
        assert_one_line_error(proc, needle)
        assert proc.stdout == ""


def test_usage_errors(tmp_path):
    assert_one_line_error(run_here("info", tmp_path / "missing.mcap", check=False), "no such file")
    # the scenario is a choice Typer knows: the error names the bad value and the choices
    assert_one_line_error(run_here("simulate", "orbit", "-o", tmp_path / "x.mcap", check=False),
                          "SCENARIO orbit: not a scenario; choose one of static, six-position, "
                          "multi-position")
    assert_one_line_error(run_here("simulate", "static", "-o", tmp_path / "x.mcap", "--rate", "5000",
                                  check=False), "rate")
    proc = run_here("export", tmp_path / "missing.mcap", check=False)  # no -o: Click's usage error
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_a_bad_choice_is_worded_as_the_projects_errors_not_the_validators(tmp_path):
    """A value that is not one of an option's choices: the flag, the value and the choices in
    one plain line (not pydantic's "Value error, 'bogus' is not one of 'gyro', …"), exit 2."""
    proc = run_here("fuse", tmp_path / "x.mcap", "--method", "bogus", check=False)
    assert_one_line_error(proc, "--method bogus: not a method; choose one of gyro, accel, "
                          "complementary, compensation, quaternion, vqf, vqf-offline, smoother")
    assert proc.returncode == 2 and "Value error" not in proc.stderr and "'" not in proc.stderr
    assert_one_line_error(run_here("fuse", tmp_path / "x.mcap", "--form", "bad", check=False),
                          "--form bad: not a form; choose one of vector, euler")


def test_an_option_without_its_value_points_at_the_commands_help():
    """The option parser's errors carry no command context; the hint still names the command
    whose help lists the option, not the top-level help."""
    proc = run_here("report", "--summary", check=False)
    assert_one_line_error(proc, "'--summary' requires an argument", "`imucal report --help`")
    assert proc.returncode == 2


def test_export_reference_needs_truth(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")
    assert_one_line_error(run_here("export", p, "-o", tmp_path / "b.csv", "--reference",
                                  tmp_path / "r.csv", check=False), "no ground truth")


def test_export_reference_log_is_refused(tmp_path, monkeypatch):
    # fuse/report's `--reference log` means the log's own attitude; export's --reference is an
    # output file, and a file literally named ./log was written before
    from conftest import SHARED_DATA

    monkeypatch.chdir(tmp_path)
    log = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    assert_one_line_error(run_here("export", log, "-o", "a.csv", "--reference", "log",
                                  check=False), "give a file name such as ref.csv")
    assert not (tmp_path / "log").exists() and not (tmp_path / "a.csv").exists()
    # what the help says: a flight log's own attitude is written to a named file
    monkeypatch.setenv("COLUMNS", "300")
    assert "flight log's own attitude" in run_here("export", "--help").stdout
    proc = run_here("export", log, "-o", "a.csv", "--reference", "ref.csv")
    assert "reference attitudes" in proc.stdout
    q = np.loadtxt(tmp_path / "ref.csv", delimiter=",", skiprows=1)
    assert q.shape[1] == 5 and np.allclose(np.linalg.norm(q[:, 1:], axis=1), 1, atol=1e-3)


def test_csv_unit_options_through_cli(tmp_path):
    p = tmp_path / "counts.csv"
    p.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,4096,131,0,0\n0.01,0,0,4096,131,0,0\n")
    out = tmp_path / "si.csv"
    # default units: values taken as SI, and 4096 m/s² is no MPU-6050's reading (issue 18)
    assert_one_line_error(run_here("export", p, "-o", out, check=False), "--accel-unit")
    assert not out.exists()
    run_here("export", p, "-o", out, "--accel-unit", "counts", "--accel-range", "8",
            "--gyro-unit", "counts", "--gyro-range", "250")
    d = load_imu(out)
    assert d.accel[0, 2] == pytest.approx(9.80665, rel=1e-8)  # 9 digits in the CSV
    assert np.degrees(d.gyro[0, 0]) == pytest.approx(1.0, rel=1e-8)
    assert "temp" not in out.read_text().splitlines()[0]


def test_help_reads_as_a_person_sees_it():
    """Flags are shown as flags (no `<bool>`), choices are listed, and no command's help keeps
    the source's line breaks inside a paragraph (which cut sentences in the middle)."""
    from imucal.cli import app

    top = run_here("--help").stdout
    assert "<bool>" not in top and "--version" in top
    cal = run_here("calibrate", "--help").stdout
    assert "<bool>" not in cal and "--json" in cal and "--no-annotations" in cal
    assert "<auto|six|multi|" in cal and "<mps2|g|counts>" in cal
    fuse = run_here("fuse", "--help").stdout
    assert "<gyro|accel|" in fuse  # the method choices (folded at the terminal's width)
    for info in app.registered_commands:
        for paragraph in (info.help or "").split("\n\n"):
            assert "\n" not in paragraph, (info.name, paragraph)


def test_info_on_a_session_with_no_samples_agrees_with_json(tmp_path):
    """A session cut short before its first sample: the same report (samples 0) in both forms,
    not an internal error in one and exit 0 in the other."""
    cut = tmp_path / "x.mcap"
    cut.write_bytes((ROOT / "sample_logs" / "flight.mcap").read_bytes()[:5000])
    proc = run_here("info", cut, check=False)
    assert proc.returncode == 0 and "internal error" not in proc.stderr, proc.stderr
    assert "0 samples in 0 gap(s)" in proc.stdout
    info = json.loads(run_here("info", cut, "--json").stdout)
    assert info["samples"] == 0 and info["gap_count"] == 0 and info["truncated"]


@pytest.mark.parametrize(("args", "needle"), [
    (["--time-constant", "inf"], "--time-constant inf: give a finite number"),
    (["--time-constant", "1e300"], "--time-constant must be a finite time"),
    (["--method", "compensation", "--time-constant", "nan"], "--time-constant"),
    (["--method", "quaternion", "--tau", "inf"], "--tau inf: give a finite number"),
    (["--gain", "0.9", "--time-constant", "0.4"], "give --gain or --time-constant, not both"),
])
def test_fuse_refuses_hostile_time_constants_and_both_gain_forms(args, needle):
    proc = run_here("fuse", ROOT / "sample_logs" / "flight.mcap", *args, check=False)
    assert_one_line_error(proc, needle)
    assert proc.returncode == 2 and "internal error" not in proc.stderr


def test_fuse_time_constant_alone_sets_the_gain():
    out = json.loads(run_here("fuse", ROOT / "sample_logs" / "flight.mcap", "--time-constant",
                             "0.4", "--json").stdout)
    rate = out["rate_hz"]
    assert out["parameters"]["effective_gain"] == pytest.approx(0.4 / (0.4 + 1 / rate))


def test_preflight_refuses_bad_latitude_and_model(tmp_path):
    ground = tmp_path / "ground.mcap"
    run_here("simulate", "preflight", "-o", ground, "--duration", "30")
    out = tmp_path / "pf.json"
    for args, needle in ((["--latitude", "nan"], "--latitude nan: give a finite number"),
                         (["--latitude", "100"], "--latitude must be between -90 and 90"),
                         (["--model", "9"], "--model 9 is for --method multi")):
        proc = run_here("calibrate", ground, "--method", "preflight", *args, "-o", out,
                       check=False)
        assert_one_line_error(proc, needle)
        assert proc.returncode == 2 and not out.exists()


def test_calibration_writer_refuses_non_finite(tmp_path):
    from imucal.errors import ImucalError
    from imucal.io.calibration_file import write_calibration

    path = tmp_path / "c.json"
    with pytest.raises(ImucalError, match=r"accel\.bias\[1\]"):
        write_calibration(path, {"accel": {"bias": [0.0, float("nan"), 0.0]}})
    assert not path.exists()


@pytest.mark.parametrize("model", ["3", "9"])
def test_six_method_refuses_another_model(model):
    proc = run_here("calibrate", ROOT / "sample_logs" / "six_position.mcap", "--method", "six",
                   "--model", model, check=False)
    assert_one_line_error(proc, f"--model {model} is for --method multi")


def test_model_6_on_exactly_six_axis_poses_uses_the_closed_form():
    """Six axis up/down poses determine bias + scale exactly: --model 6 gives the same
    accelerometer bias and scale as --model auto (the six-position closed form)."""
    six = ROOT / "sample_logs" / "six_position.mcap"
    auto = json.loads(run_here("calibrate", six, "--json").stdout)
    m6 = json.loads(run_here("calibrate", six, "--model", "6", "--json").stdout)
    assert np.allclose(m6["accel"]["bias"], auto["accel"]["bias"])
    assert np.allclose(m6["accel"]["scale"], auto["accel"]["scale"])


@pytest.fixture(scope="module")
def warm_session(tmp_path_factory):
    path = tmp_path_factory.mktemp("warm") / "warm.mcap"
    run_here("simulate", "warm-up", "--seed", "1", "--duration", "600", "-o", path)
    return path


@pytest.mark.parametrize(("args", "needle"), [
    (["--reference-temperature", "nan"], "--reference-temperature nan: give a finite number"),
    (["--reference-temperature", "1e6"], "--reference-temperature must be a temperature within"),
    (["--reference-temperature", "60"], "outside the fitted range"),
    (["--bin-width", "1e300"], "--bin-width must be within"),
    (["--min-span", "1e9"], "--min-span must be within"),
    (["--px4-accel-id", "99999999999999999999", "--px4", "p.params"], "--px4-accel-id must be"),
    (["--px4-gyro-id", "-5", "--px4", "p.params"], "--px4-gyro-id must be"),
])
def test_tempcal_refuses_hostile_options(tmp_path, warm_session, args, needle):
    args = [str(tmp_path / a) if a == "p.params" else a for a in args]
    out = tmp_path / "t.json"
    proc = run_here("tempcal", warm_session, *args, "-o", out, check=False)
    assert_one_line_error(proc, needle)
    assert proc.returncode == 2 and not out.exists() and not (tmp_path / "p.params").exists()


def test_tempcal_writes_a_high_px4_device_id_as_its_int32_pattern(tmp_path, warm_session):
    """PX4 device IDs are uint32 held in int32 parameters: 3000000000 is stored as the same
    32 bits, 3000000000 − 2**32."""
    params = tmp_path / "p.params"
    run_here("tempcal", warm_session, "--px4-accel-id", "3000000000", "--px4-gyro-id", "5",
            "--px4", params)
    ids = {f[2]: int(f[3]) for f in (ln.split("\t") for ln in params.read_text().splitlines())
           if len(f) > 3 and f[2].endswith("_ID")}
    assert ids == {"TC_A0_ID": 3000000000 - 2**32, "TC_G0_ID": 5}


def test_tempcal_tclr_refuses_a_non_dataflash_file_in_one_line():
    ulg = ROOT.parent / "shared" / "data" / "flight_logs" / "sample_log_small.ulg"
    if not ulg.exists():
        pytest.skip("shared flight logs not present")
    proc = run_here("tempcal", ulg, "--tclr", check=False)
    assert_one_line_error(proc, "not an ArduPilot DataFlash log")


def test_drift_bounds_the_window_in_its_settings():
    proc = run_here("drift", ROOT / "sample_logs" / "static.mcap", "--window", "1000000000",
                   check=False)
    assert_one_line_error(proc, "--window must be within 2..1,000,000 samples")
    assert "record at least" not in proc.stderr


def test_multi_model_6_on_the_six_axis_poses_gives_advice_the_file_does_not_already_meet():
    proc = run_here("calibrate", ROOT / "sample_logs" / "six_position.mcap", "--method", "multi",
                   "--model", "6", check=False)
    assert_one_line_error(proc, "exactly the six axis up/down poses", "--method six")
    assert "each axis once pointing up and once down" not in proc.stderr


def test_a_command_loads_only_its_own_module():
    """A run registers only the invoked command's module (issue 19 item 3: the others' imports
    cost start-up time); the table it goes by lists exactly the commands the modules register,
    and help at the top still lists every command."""
    import subprocess
    import sys

    from imucal.cli import COMMANDS, app, modules_for

    registered = ({c.name for c in app.registered_commands}
                  | {g.name for g in app.registered_groups})
    assert registered == set(COMMANDS)
    assert modules_for(["info", "x.mcap", "--json"]) == ("info",)
    assert modules_for(["sweep", "--help"]) == ("fuse",)
    assert len(modules_for(["--help"])) == len(modules_for(["nosuch"])) == len(set(COMMANDS.values()))
    top = run_here("--help").stdout
    assert all(name in top for name in COMMANDS)
    code = ("import sys; sys.argv = ['imucal', 'info', sys.argv[1], '--json']\n"
            "from imucal.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m.startswith('imucal.commands.')),"
            " file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, str(ROOT / "sample_logs" / "flight.mcap")],
                          capture_output=True, text=True, timeout=300, check=True)
    assert json.loads(proc.stdout)["samples"] > 0
    assert proc.stderr.strip().splitlines()[-1] == "['imucal.commands.common', 'imucal.commands.info']"


def _inputs_named(tmp_path):
    """Bad inputs of each kind in tmp_path/sub: (file, its bytes)."""
    from imucal.session.model import SensorConfig
    from imucal.session.writer import SessionWriter

    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "bad.csv").write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,x,0,0,0\n")
    noise = np.random.default_rng(0).normal(0, 0.01, (200, 2))  # a sensor's values move (one
    (sub / "rec.csv").write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(  # value throughout is
        f"{i / 100:.2f},0,0,{9.8 + a:.6f},{g:.6f},0,0\n"  # warned as not measuring, T10-7)
        for i, (a, g) in enumerate(noise)))
    (sub / "cal.json").write_text("{not json")
    (sub / "e.ulg").write_bytes(b"")
    empty = sub / "none.mcap"
    SessionWriter(empty, SensorConfig()).close()
    return sub


@pytest.mark.parametrize(("args", "named"), [
    (("drift", "{sub}/bad.csv"), "{sub}/bad.csv: line 3, column az"),
    (("info", "{sub}/e.ulg"), "{sub}/e.ulg: the file is empty (0 bytes)"),
    (("export", "{sub}/none.mcap", "-o", "out.csv"), "{sub}/none.mcap: the session holds no"),
    (("fuse", "{sub}/rec.csv", "--calibration", "{sub}/cal.json"), "{sub}/cal.json: not valid"),
    (("import", "{sub}/rec.csv", "-o", "x.mcap"), "{sub}/rec.csv is not a flight log"),
    (("repair", "{sub}/rec.csv", "-o", "x.mcap"), "{sub}/rec.csv is a CSV"),
    (("drift", "{sub}/rec.csv", "--window", "100"), "{sub}/rec.csv: 200 samples is too short"),
])
@pytest.mark.parametrize("form", ["relative", "absolute"])
def test_errors_name_an_input_as_the_user_gave_it(tmp_path, monkeypatch, args, named, form):
    """Leftover: errors named inputs by their full path in some places (a missing file, a
    directory) and by their file name in others (a damaged CSV, session, log or calibration
    file), so an error about one of two `bad.csv` in different folders did not say which. Every
    error names the input as it was given: relative stays relative, absolute absolute."""
    sub = _inputs_named(tmp_path)
    monkeypatch.chdir(tmp_path)
    given = "sub" if form == "relative" else str(sub)
    proc = run_here(*(a.format(sub=given) for a in args), check=False)
    assert_one_line_error(proc)
    assert proc.stderr.startswith(f"imucal: error: {named.format(sub=given)}"), proc.stderr
