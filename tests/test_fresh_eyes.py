"""The fresh-eyes tester's findings that were left open (wording, consistency of options and
outputs across commands): each reproduced as a user runs the CLI."""

import json

import pytest
from conftest import ROOT, assert_one_line_error, make_session, run_here, run_in_process

MULTI = ROOT / "sample_logs" / "multi_position.mcap"
STATIC = ROOT / "sample_logs" / "static.mcap"


def test_calibrate_window_longer_than_the_still_start_is_worded_as_such():
    """`--window 1e9` used to say "the sensor moves after 0.0 s"."""
    proc = run_here("calibrate", MULTI, "--no-annotations", "--window", "1e9", check=False)
    assert_one_line_error(proc, "--window 1e+09 s is not shorter than the still start",
                          "--init 10 s")
    assert "moves after" not in proc.stderr and proc.returncode == 2


def test_calibrate_window_longer_than_the_recording_names_the_recording():
    proc = run_here("calibrate", MULTI, "--no-annotations", "--threshold", "1", "--window",
                   "1e9", check=False)
    assert_one_line_error(proc, "--window 1e+09 s is longer than the recording (223.1 s)")


def test_drift_window_too_long_for_the_recording_suggests_a_window_that_fits():
    proc = run_here("drift", STATIC, "--window", "900000", check=False)
    assert_one_line_error(proc, "17,927 samples is too short", "--window of at most 1,792")


def _flipped(tmp_path, byte: int):
    raw = bytearray(STATIC.read_bytes())
    raw[byte] ^= 0x01
    path = tmp_path / f"flip{byte}.mcap"
    path.write_bytes(bytes(raw))
    return path


@pytest.mark.parametrize(("byte", "needle"), [
    (8, "damaged header record (record type 0x00, not 0x01)"),
    (12, "damaged header record (impossible length)"),
    (3, "damaged magic bytes"),
])
def test_a_flipped_bit_in_the_header_or_magic_is_named_as_damage_with_repair(tmp_path, byte,
                                                                           needle):
    """A flip at byte 8 (the header record's type) used to read "the file is cut short at byte
    8; recovered … (8 of 1256218 bytes)", and one in the magic "not an MCAP file"."""
    path = _flipped(tmp_path, byte)
    proc = run_here("info", path, "--json")
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "cut short" not in lines[0] and f"imucal repair {path.name}" in lines[0]
    info = json.loads(proc.stdout)
    assert info["samples"] == 17927 and info["recovered_bytes"] > info["file_bytes"] - 4000
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", path, "-o", fixed)
    again = run_here("info", fixed, "--json")
    assert json.loads(again.stdout)["samples"] == 17927 and "imucal repair" not in again.stderr
    # the damaged session is still a recording: no analysis output replaces it
    assert_one_line_error(run_here("export", STATIC, "-o", path, check=False), "session")


def test_too_few_poses_names_the_same_full_model_count_as_the_model_choice(tmp_path):
    """It said "the full model 10" where the model choice and --model 9 say "needs 12"."""
    three = make_session(tmp_path, "three", scenario="multi-position", poses=3, seed=1)
    proc = run_here("calibrate", three, check=False)
    assert_one_line_error(proc, "found 3 still pose(s)", "the full model 12, --min-poses")
    proc = run_here("calibrate", three, "--min-poses", "14", check=False)
    assert_one_line_error(proc, "the full model 14, --min-poses")
    eight = make_session(tmp_path, "eight", scenario="multi-position", poses=8, seed=1)
    out = run_here("calibrate", eight, "--json")
    assert "the full model needs 12" in json.loads(out.stdout)["accel"]["model_reason"]
    assert_one_line_error(run_here("calibrate", eight, "--model", "9", check=False),
                          "the full 9-parameter model needs at least 12")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_warns_in_the_style_of_every_other_command(tmp_path):
    """replay's damage warning came from the warnings machinery as "imucal: warning: …", every
    other command's as "warning: …"."""
    path = _flipped(tmp_path, 8)
    replay = run_here("replay", path, "--live", "--no-wait", "--speed", "1e6", "--live-port",
                     str(_free_port()))
    info = run_here("info", path)
    for proc in (replay, info):
        lines = [ln for ln in proc.stderr.splitlines() if "imucal repair" in ln]
        assert len(lines) == 1 and lines[0].startswith(f"warning: {path.name}: 1 damaged"), \
            proc.stderr


def test_a_damaged_files_batch_failure_carries_its_error_and_the_damage(tmp_path):
    """A cut-short session that calibrate refuses: the batch's failure line said only the
    analysis' error; now that error exactly as the single command prints it, and the damage
    warning (with `imucal repair`) it printed before."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(STATIC.read_bytes()[:600_000])
    single = run_here("calibrate", cut, check=False)
    error = [ln for ln in single.stderr.splitlines() if ln.startswith("imucal: error: ")]
    assert len(error) == 1 and "cut short" in single.stderr
    batch = run_here("batch", "calibrate", cut, "--workers", "0", check=False)
    assert batch.returncode == 1
    lines = [ln.strip() for ln in batch.stderr.splitlines() + batch.stdout.splitlines()
             if ln.strip().startswith("failed:")]
    assert lines, batch.stderr
    for line in lines:
        assert error[0].removeprefix("imucal: error: ") in line
        assert "cut short" in line and "imucal repair cut.mcap" in line
    doc = json.loads(run_here("batch", "calibrate", cut, "--workers", "0", "--json",
                             check=False).stdout)
    assert doc["results"][0]["error"] == error[0].removeprefix("imucal: error: ")
    assert any("cut short" in w for w in doc["results"][0]["batch"]["warnings"])


@pytest.mark.parametrize("command", ["calibrate", "drift"])
def test_the_batch_table_is_whole_at_80_columns(monkeypatch, command):
    """At 80 columns the table cut every number ("-2…", "0.0…"); now each x/y/z triple is one
    cell, an axis a line, and every number is printed whole."""
    monkeypatch.setenv("COLUMNS", "80")
    files = [ROOT / "sample_logs" / n for n in ("multi_position.mcap", "six_position.mcap")]
    proc = run_here("batch", command, *files, "--workers", "0")
    table = [ln for ln in proc.stdout.splitlines() if ln[:1] in "┏┃┡│└"]
    assert table and all(len(ln) <= 80 for ln in table), proc.stdout
    assert "…" not in proc.stdout
    doc = json.loads(run_here("batch", command, *files, "--workers", "0", "--json").stdout)
    from imucal.batch.summary import display_columns

    cells = {c.strip(" │!") for ln in table for c in ln.split("│")}
    for values in doc["values"].values():
        for _label, key, scale, fmt in display_columns(command, doc):
            if key in values:
                off = 1.0 if "_scale_" in key else 0.0
                assert fmt % ((values[key] - off) * scale) in cells, (key, proc.stdout)


FLIGHT_LOGS = ROOT.parent / "shared" / "data" / "flight_logs"


def test_export_frame_log_names_its_frame_and_works_for_an_imported_session(tmp_path):
    """`export --frame log` wrote the sensor-frame header (t, ax, …) over FRD values, and an
    imported session refused --frame log."""
    import numpy as np

    ulg = FLIGHT_LOGS / "sample_log_small.ulg"
    if not ulg.exists():
        pytest.skip("shared flight logs not present")
    direct, sensor = tmp_path / "direct.csv", tmp_path / "sensor.csv"
    run_here("export", ulg, "--frame", "log", "-o", direct)
    run_here("export", ulg, "-o", sensor)
    assert direct.read_text().splitlines()[0] == "t,ax_frd,ay_frd,az_frd,gx_frd,gy_frd,gz_frd,temp"
    assert sensor.read_text().splitlines()[0] == "t,ax,ay,az,gx,gy,gz,temp"  # the contract
    frd = np.loadtxt(direct, delimiter=",", skiprows=1)
    sen = np.loadtxt(sensor, delimiter=",", skiprows=1)
    assert np.array_equal(frd[:, 1:7], sen[:, 1:7] * [1, -1, -1, 1, -1, -1])
    assert frd[:, 3].mean() < -9  # FRD, flat: (0, 0, −g)
    session = tmp_path / "imported.mcap"
    run_here("import", ulg, "-o", session)
    imported = tmp_path / "imported.csv"
    run_here("export", session, "--frame", "log", "-o", imported)
    imp = np.loadtxt(imported, delimiter=",", skiprows=1)
    assert imported.read_text().splitlines()[0] == direct.read_text().splitlines()[0]
    # the session holds ±2 g / ±250 deg/s counts: equal within the import's rounding
    assert np.abs(imp[:, 1:4] - frd[:, 1:4]).max() < 3.1e-4
    assert np.abs(imp[:, 4:7] - frd[:, 4:7]).max() < 6.7e-5
    # read back, the FRD CSV is the sensor frame again, to the digit
    back, session_csv = tmp_path / "back.csv", tmp_path / "session.csv"
    run_here("export", imported, "-o", back)
    run_here("export", session, "-o", session_csv)
    assert back.read_bytes() == session_csv.read_bytes()
    proc = run_here("export", STATIC, "--frame", "log", "-o", tmp_path / "x.csv", check=False)
    assert_one_line_error(proc, "recorded in imucal's sensor frame", "drop --frame log")


@pytest.mark.parametrize(("args", "needle"), [
    (("--source", "sim", "--address", "0x69"),
     "--address does not apply to --source sim: it is for --source serial --format binary or "
     "--source i2c"),
    (("--source", "sim", "--port", "/dev/ttyUSB0"), "--port does not apply to --source sim"),
    (("--source", "i2c", "--baud", "115200"), "--baud does not apply to --source i2c"),
    (("--source", "i2c", "--format", "text"), "--format does not apply to --source i2c"),
    (("--source", "serial", "--port", "/dev/null", "--format", "text", "--dlpf", "1"),
     "--dlpf does not apply to --source serial --format text"),
    (("--source", "serial", "--port", "/dev/null", "--scenario", "flight"),
     "--scenario does not apply to --source serial"),
    (("--source", "sim", "--poses", "8"),
     "--poses does not apply to a capture without --guided: it is for --guided multi-position"),
    (("--source", "sim", "--guided", "six-position", "--target-span", "5"),
     "--target-span does not apply to --guided six-position"),
])
def test_capture_refuses_options_its_source_does_not_take(tmp_path, args, needle):
    out = tmp_path / "c.mcap"
    proc = run_here("capture", *args, "--duration", "0.2", "-o", out, check=False)
    assert_one_line_error(proc, needle)
    assert proc.returncode == 2 and not out.exists()


def test_capture_takes_the_options_of_its_source(tmp_path):
    out = tmp_path / "c.mcap"
    run_here("capture", "--source", "sim", "--scenario", "flight", "--rate", "200", "--dlpf",
            "2", "--accel-range", "8", "--speed", "20", "--duration", "0.5", "-o", out)
    assert json.loads(run_here("info", out, "--json").stdout)["config"]["accel_range_g"] == 8


SIM_CEILING = ("and 1000 Hz (the simulator's ceiling: it computes 1000 samples/s at any "
               "DLPF_CFG)")


@pytest.mark.parametrize(("rate", "dlpf", "needle", "chip_needle"), [
    ("0.1", "3", "between 3.906 (1 kHz / 256) " + SIM_CEILING,
     "between 3.906 (1 kHz / 256) and 1000 Hz (the MPU-6050's rates with DLPF_CFG 3"),
    # session 5, T3: the simulator's refusal named DLPF_CFG 0 / 8 kHz, which it then refused
    ("2000", "3", SIM_CEILING,
     "and 1000 Hz (the MPU-6050's rates with DLPF_CFG 3; DLPF_CFG 0 allows up to 8000 Hz)"),
    ("9000", "0", SIM_CEILING, "and 8000 Hz (the MPU-6050's rates with DLPF_CFG 0)"),
    ("nan", "3", "--rate nan: give a finite number", None),  # the error boundary's check
])
def test_capture_and_simulate_refuse_the_same_rates_in_the_same_words(tmp_path, rate, dlpf,
                                                                     needle, chip_needle):
    """capture accepted 0.1–8000 Hz whatever the DLPF, simulate 4–1000 Hz. The simulator
    (simulate, capture --source sim) words its own ceiling; a real sensor's source the chip's
    range at its DLPF."""
    cap = run_here("capture", "--source", "sim", "--rate", rate, "--dlpf", dlpf, "--duration",
                  "0.2", "-o", tmp_path / "c.mcap", check=False)
    sim = run_here("simulate", "static", "--rate", rate, "--dlpf", dlpf, "--duration", "1", "-o",
                  tmp_path / "s.mcap", check=False)
    assert_one_line_error(cap, needle)
    assert_one_line_error(sim, needle)
    assert cap.stderr == sim.stderr
    assert "8000" not in sim.stderr
    if chip_needle is not None:
        chip = run_here("capture", "--source", "i2c", "--bus", "99", "--rate", rate, "--dlpf",
                       dlpf, "-o", tmp_path / "i.mcap", check=False)
        assert_one_line_error(chip, chip_needle)


def test_the_simulator_s_own_limit_is_one_message_for_both(tmp_path):
    cap = run_here("capture", "--source", "sim", "--rate", "2000", "--dlpf", "0", "--duration",
                  "0.2", "-o", tmp_path / "c.mcap", check=False)
    sim = run_here("simulate", "static", "--rate", "2000", "--dlpf", "0", "--duration", "1",
                  "-o", tmp_path / "s.mcap", check=False)
    assert_one_line_error(cap, SIM_CEILING)
    assert cap.stderr == sim.stderr
    # the slowest rate the chip runs at is taken by both
    run_here("simulate", "static", "--rate", "3.90625", "--duration", "10", "-o",
            tmp_path / "slow.mcap")


@pytest.mark.parametrize("args", [
    ("demo", "-o", "{T}/a/b"),
    ("simulate", "static", "--duration", "1", "-o", "{T}/a/b/x.mcap"),
    ("capture", "--source", "sim", "--duration", "0.2", "-o", "{T}/a/b/x.mcap"),
    ("export", str(STATIC), "-o", "{T}/a/b/x.csv"),
    ("batch", "report", str(STATIC), "--workers", "0", "--report-dir", "{T}/a/b"),
])
def test_no_command_creates_missing_output_folders(tmp_path, args):
    """`demo -o a/b` (and simulate, capture, batch --report-dir) made the missing folders,
    where every analysis command refuses them: now all refuse, in the same words."""
    args = [a.replace("{T}", str(tmp_path)) for a in args]
    proc = run_here(*args, check=False)
    assert_one_line_error(proc, f"the folder {tmp_path / 'a'}", "does not exist",
                          "create it first")
    assert not (tmp_path / "a").exists()


def test_demo_and_report_dir_make_their_own_folder_inside_an_existing_one(tmp_path):
    (tmp_path / "a").mkdir()
    run_here("batch", "report", STATIC, "--workers", "0", "--report-dir", tmp_path / "a" / "r")
    assert (tmp_path / "a" / "r" / "static.html").is_file()


def test_report_summary_csv_carries_the_sensor_moved_caveat(tmp_path):
    """The HTML report says "the sensor moved … drift and noise figures assume a still
    recording" under the noise table; the --summary CSV had the numbers without it."""
    import csv

    import numpy as np

    still = tmp_path / "still.csv"
    run_here("export", STATIC, "-o", still)
    rows = np.loadtxt(still, delimiter=",", skiprows=1)
    bump = (rows[:, 0] > 90) & (rows[:, 0] < 92)  # 2 s of 0.2 rad/s wobble in 180 s
    rows[bump, 4] += 0.2 * np.sin(2 * np.pi * 2 * rows[bump, 0])
    moved = tmp_path / "moved.csv"
    np.savetxt(moved, rows, delimiter=",", fmt="%.9g", header=still.read_text().split("\n")[0],
               comments="")
    for path, expect in ((moved, True), (STATIC, False)):
        summary = tmp_path / f"{path.stem}.summary.csv"
        run_here("report", path, "-o", tmp_path / f"{path.stem}.html", "--summary", summary)
        with open(summary, newline="") as f:
            table = list(csv.reader(f))
        assert table[0] == ["source", "table", "name", "axis", "value", "unit", "note"]
        noise = [r for r in table[1:] if r[1] == "noise"]
        assert noise and all(len(r) == 7 for r in table)
        html = (tmp_path / f"{path.stem}.html").read_text()
        if expect:
            assert all(r[6].startswith("the sensor moved (e.g. at t = 9") for r in noise), noise
            assert "the sensor moved" in html
        else:
            # (but a term the curve does not resolve: its upper bound, finding T8-4)
            assert all(r[6] == "" or r[6].startswith("not resolved") for r in noise)
            assert "the sensor moved" not in html


# ----------------------------------------------------------------------------- Ctrl-C
def _main(capsys, *args) -> tuple[int, str, str]:
    """`imucal ARGS` in this process, through the real error boundary."""
    return run_in_process(capsys, *args)


def test_ctrl_c_in_a_command_is_one_interrupted_line_with_exit_130(capsys, monkeypatch,
                                                                   tmp_path):
    """Typer turned Ctrl-C into a silent exit 130: the boundary's "interrupted" line was
    never printed."""
    import imucal.io.load

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(imucal.io.load, "read_session", interrupted)  # while loading
    out = tmp_path / "x.csv"
    code, stdout, err = _main(capsys, "export", STATIC, "-o", out)
    assert code == 130 and stdout == ""
    assert err == ("imucal: interrupted; no output is left half-written: each one is renamed "
                   "into place only when complete\n")
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("duration", [None, "30"])
def test_ctrl_c_in_a_capture_keeps_the_file_and_says_so(capsys, monkeypatch, tmp_path,
                                                        duration):
    """Ctrl-C is the stop button of an open-ended capture (exit 0, "stopped (Ctrl-C)"); one
    that cuts short a --duration ends at the boundary: exit 130, the partial capture named."""
    from imucal.device.sources import SimSource
    from imucal.session.reader import read_session

    real = SimSource.read
    calls = {"n": 0}

    def read(self, timeout=0.1):
        calls["n"] += 1
        if calls["n"] > 40:
            raise KeyboardInterrupt
        return real(self, timeout)

    monkeypatch.setattr(SimSource, "read", read)
    out = tmp_path / "c.mcap"
    args = ["--duration", duration] if duration else []
    code, stdout, err = _main(capsys, "capture", "--source", "sim", "--speed", "50", *args,
                              "-o", out)
    s = read_session(out)
    assert not s.truncated and s.samples > 0
    if duration is None:
        assert code == 0 and "stopped (Ctrl-C)" in stdout and err == "", err
    else:
        assert code == 130 and f"{s.samples:,} samples" in stdout
        assert err == (f"imucal: interrupted; the capture so far is saved in {out} "
                       f"({s.samples:,} samples, {err.split(', ')[1].split(' of')[0]} of 30 s), "
                       "a complete file\n"), err


def test_ctrl_c_while_a_session_loads_does_not_hang_the_reader(monkeypatch):
    """Ctrl-C while the reader's main thread waited for a chunk left that chunk's worker
    waiting for its rows, and the exit hung in the thread pool's shutdown for ever."""
    import threading

    from imucal.session import reader

    class Interrupting(threading.Event):
        waits = 0

        def wait(self, timeout=None):
            if threading.current_thread() is runner:
                Interrupting.waits += 1
                if Interrupting.waits == 3:
                    raise KeyboardInterrupt
            return super().wait(timeout)

    real_init = reader._ChunkJob.__init__

    def init(self):
        real_init(self)
        self.parsed = Interrupting()

    monkeypatch.setattr(reader._ChunkJob, "__init__", init)
    monkeypatch.setattr(reader, "_GROUP_BYTES", 1)  # a chunk per worker task, as 1 kHz has
    monkeypatch.setattr(reader, "_PLANNED", False)  # the general path (others' layouts)
    outcome: list[BaseException | None] = []

    def load():
        try:
            reader.read_session(ROOT / "sample_logs" / "flight.mcap", warn=False)
            outcome.append(None)
        except BaseException as exc:  # noqa: BLE001 - what the load ended with
            outcome.append(exc)

    runner = threading.Thread(target=load, daemon=True)
    runner.start()
    runner.join(timeout=30)
    assert not runner.is_alive(), "the load hangs after Ctrl-C"
    assert len(outcome) == 1 and isinstance(outcome[0], KeyboardInterrupt)


def test_the_batch_report_table_fits_80_columns_with_its_long_names(monkeypatch, tmp_path):
    """batch report's columns are the report's summary names (noise.accel_white.x …): they
    fold at 80 columns, the numbers stay whole."""
    monkeypatch.setenv("COLUMNS", "80")
    files = [ROOT / "sample_logs" / n for n in ("static.mcap", "flight.mcap")]
    proc = run_here("batch", "report", *files, "--workers", "0", "--report-dir",
                   tmp_path / "r")
    table = [ln for ln in proc.stdout.splitlines() if ln[:1] in "┏┃┡│└"]
    assert table and all(len(ln) <= 80 for ln in table), proc.stdout
    assert "…" not in proc.stdout
    # static.mcap's accel x white density (truth 0.004062; 0.004056 before T9-15's refit)
    assert any("0.004073" in ln for ln in table) and any("5.027" in ln for ln in table)
