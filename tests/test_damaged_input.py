"""Regressions for damaged input and output paths: every analysis command names the damage once
on stderr (and in --json "warnings"); errors are one line; nothing is replaced unasked."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, assert_one_line_error, run_here

SAMPLES = ROOT / "sample_logs"


def _truncated(tmp_path):
    path = tmp_path / "b3.mcap"
    path.write_bytes((SAMPLES / "multi_position.mcap").read_bytes()[:1_500_000])  # ~16 k of 22 k samples
    return path


def _crc_damaged(tmp_path):
    raw = bytearray((SAMPLES / "flight.mcap").read_bytes())
    raw[314647] ^= 0x10  # inside a chunk: it fails its CRC
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(raw))
    return path


def _damage_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "imucal repair" in ln]


def test_truncated_session_warned_by_calibrate(tmp_path):
    path = _truncated(tmp_path)
    proc = run_here("calibrate", path, "--json")
    lines = _damage_lines(proc.stderr)
    assert len(lines) == 1 and "cut short" in lines[0] and "recovered" in lines[0], proc.stderr
    warnings = json.loads(proc.stdout)["warnings"]
    assert any("cut short" in w and "imucal repair" in w for w in warnings), warnings


def test_crc_damaged_session_warned_by_every_analysis_command(tmp_path):
    path = _crc_damaged(tmp_path)
    for args in (("fuse", path, "--json"), ("export", path, "-o", tmp_path / "x.csv"),
                 ("drift", path, "--json"), ("report", path, "-o", tmp_path / "r.html")):
        proc = run_here(*args)
        lines = _damage_lines(proc.stderr)
        assert len(lines) == 1, (args, proc.stderr)
        assert "damaged" in lines[0] and "recovered" in lines[0], lines[0]
    drift = run_here("drift", path, "--json")
    assert any("damaged" in w for w in json.loads(drift.stdout)["warnings"])


FLIGHT = ROOT.parent / "shared" / "data" / "flight_logs"


def test_import_refuses_an_existing_session_unless_force(tmp_path):
    out = tmp_path / "small.mcap"
    out.write_bytes(b"keep me")
    assert_one_line_error(run_here("import", FLIGHT / "test.BIN", "-o", out, check=False),
                          "already exists", "--force")
    assert out.read_bytes() == b"keep me"
    run_here("import", FLIGHT / "test.BIN", "-o", out, "--force")
    assert out.read_bytes()[:8] != b"keep me" and out.stat().st_size > 1000


def test_output_path_and_option_errors_come_before_load_warnings(tmp_path):
    # test.BIN ends in a cut-short AHR2 record: loading it warns; the error must be alone
    proc = run_here("import", FLIGHT / "test.BIN", "-o", tmp_path / "nodir" / "x.mcap",
                   check=False)
    assert_one_line_error(proc, "nodir", "does not exist", "create it")
    assert proc.returncode == 2
    proc = run_here("export", FLIGHT / "sample_log_small.ulg", "--frame", "bogus", "-o",
                   tmp_path / "x.csv", check=False)
    assert_one_line_error(proc, "--frame", "sensor or log")
    assert proc.returncode == 2 and not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("args", [
    ("fuse", "-o", "att.csv"), ("calibrate", "-o", "cal.json"), ("drift", "--kalibr", "imu.yaml"),
    ("tempcal", "-o", "cal.json"), ("report", "-o", "r.html")])
def test_missing_output_folder_is_refused_before_the_input_is_read(tmp_path, args):
    # test.BIN warns when it is read (a cut-short record): the folder error must be the only line
    command, option, name = args
    out = tmp_path / "nodir" / name
    proc = run_here(command, FLIGHT / "test.BIN", option, out, check=False)
    assert_one_line_error(proc, f"{option} {out}", "does not exist", "create it")
    assert proc.returncode == 2 and not out.parent.exists()


def test_fuse_and_sweep_json_carry_the_input_warnings(tmp_path):
    path = _crc_damaged(tmp_path)
    for args in (("fuse", path, "--json"), ("sweep", path, "--json")):
        warnings = json.loads(run_here(*args).stdout)["warnings"]
        assert "damaged" in warnings[0] and "imucal repair" in warnings[0], warnings  # first
        assert "lost 2,048 ground-truth messages" in warnings[0]  # the chunk held truth
        # which the session's own truth then says (load_reference's coverage warning)
        assert any("ground truth covers 65.9 %" in w for w in warnings[1:]), warnings
    # a flight log's damage too: what stderr said, --json says
    proc = run_here("fuse", FLIGHT / "test.BIN", "--json")
    warnings = json.loads(proc.stdout)["warnings"]
    assert warnings[0].startswith("test.BIN: ") and all(w in proc.stderr for w in warnings)


@pytest.mark.parametrize("args", [
    ("export", SAMPLES / "flight.mcap", "-o"), ("fuse", SAMPLES / "flight.mcap", "-o"),
    ("calibrate", SAMPLES / "multi_position.mcap", "-o"),
    ("drift", SAMPLES / "static.mcap", "--kalibr"), ("report", SAMPLES / "static.mcap", "--summary")])
def test_no_analysis_output_replaces_a_recording(tmp_path, args):
    command, source, option = args
    ros1 = tmp_path / "r.bag"
    ros1.write_bytes(b"#ROSBAG V2.0\n" + bytes(64))  # a ROS 1 bag's header
    for recording in (SAMPLES / "static.mcap", FLIGHT / "test.BIN",
                      FLIGHT / "sample_log_small.ulg", ros1):
        target = tmp_path / f"kept{recording.suffix}"
        target.write_bytes(recording.read_bytes())
        before = target.read_bytes()
        extra = ("-o", tmp_path / "r.html") if command == "report" else ()
        proc = run_here(command, source, option, target, *extra, check=False)
        assert_one_line_error(proc, f"{option} {target}", "a recording", "another output name")
        assert proc.returncode == 2 and target.read_bytes() == before


def test_session_writers_refuse_an_existing_file_unless_force(tmp_path):
    kept = tmp_path / "kept.mcap"
    kept.write_bytes((SAMPLES / "static.mcap").read_bytes())
    before = kept.read_bytes()
    cut = _truncated(tmp_path)
    for args in (("repair", cut, "-o", kept),
                 ("simulate", "static", "--duration", "2", "-o", kept)):
        proc = run_here(*args, check=False)
        assert_one_line_error(proc, "already exists", "--force")
        assert proc.returncode == 2 and kept.read_bytes() == before
    run_here("repair", cut, "-o", kept, "--force")
    assert kept.read_bytes() != before and kept.read_bytes()[:8] == before[:8]
    replaced = kept.read_bytes()
    run_here("simulate", "static", "--duration", "2", "-o", kept, "--force")
    assert kept.read_bytes() not in (before, replaced)


def test_in_place_output_through_a_symlink_replaces_the_file_it_leads_to(tmp_path):
    from imucal.io.output import atomic_output

    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    with atomic_output(link) as tmp:
        tmp.write_text("new")
    assert link.is_symlink() and real.read_text() == "new" and link.read_text() == "new"


def _csv(tmp_path, name: str, header: str, rows: list[str]):
    path = tmp_path / name
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def _rows(n: int) -> list[str]:
    return [f"{i * 0.01:.2f},0.01,-0.02,9.81,0.001,0.002,-0.001" for i in range(n)]


def test_csv_short_row_is_named_not_a_time_error(tmp_path):
    from imucal.errors import ImucalError
    from imucal.io.imu_csv import read_imu_csv

    rows = _rows(1000)
    rows.insert(800, "1,2,3")  # line 802: the header is line 1
    path = _csv(tmp_path, "short.csv", "t,ax,ay,az,gx,gy,gz", rows)
    with pytest.raises(ImucalError, match=r"line 802 has 3 field\(s\), expected 7"):
        read_imu_csv(path)
    proc = run_here("drift", path, check=False)
    assert_one_line_error(proc, "line 802 has 3 field(s), expected 7")
    # an empty value (all fields there) is still reported as the empty column it is
    rows = _rows(1000)
    rows[10] = "0.10,0.01,-0.02,9.81,0.001,0.002,"
    with pytest.raises(ImucalError, match=r"line 12, column gz is empty"):
        read_imu_csv(_csv(tmp_path, "empty.csv", "t,ax,ay,az,gx,gy,gz", rows))


def test_csv_long_row_and_semicolons_are_named(tmp_path):
    rows = _rows(400)
    rows[300] += ",7"  # line 302
    proc = run_here("info", _csv(tmp_path, "long.csv", "t,ax,ay,az,gx,gy,gz", rows), check=False)
    assert_one_line_error(proc, "long.csv: line 302 has 8 fields, expected 7", "fix or remove")
    semi = [r.replace(",", ";") for r in _rows(100)]
    proc = run_here("info", _csv(tmp_path, "semi.csv", "t;ax;ay;az;gx;gy;gz", semi), check=False)
    assert_one_line_error(proc, "semi.csv", "semicolons", "comma-separated")


def test_rows_ending_in_a_comma_are_read_unshifted(tmp_path):
    """Every row one (empty) field longer than the header: pandas would take the first column
    as the row index and shift the rest (t <- ax, ...): read as the file means it (T11); a
    field more with a value (an unnamed counter, a decimal comma) is refused naming its line."""
    import numpy as np

    from imucal.io.imu_csv import read_imu_csv, read_reference_csv

    rows = _rows(400)
    plain = read_imu_csv(_csv(tmp_path, "plain.csv", "t,ax,ay,az,gx,gy,gz", rows))
    trail = read_imu_csv(_csv(tmp_path, "trail.csv", "t,ax,ay,az,gx,gy,gz",
                              [r + "," for r in rows]))
    np.testing.assert_array_equal(trail.t, plain.t)
    np.testing.assert_array_equal(trail.accel, plain.accel)
    np.testing.assert_array_equal(trail.gyro, plain.gyro)
    assert trail.t[1] == 0.01 and trail.accel[0, 2] == 9.81
    ref = [f"{i * 0.01:.2f},0.5,0.5,0.5,0.5," for i in range(400)]
    t, q = read_reference_csv(_csv(tmp_path, "reftrail.csv", "t,qw,qx,qy,qz", ref))
    assert t[1] == 0.01 and np.allclose(q, 0.5)
    counter = [f"{i},{r}" for i, r in enumerate(rows)]
    proc = run_here("fuse", _csv(tmp_path, "counter.csv", "t,ax,ay,az,gx,gy,gz", counter),
                    check=False)
    assert_one_line_error(proc, "counter.csv: line 2 has 8 fields, the header 7",
                          "Name every column")
    comma = [r.replace("-0.02", "-0,02") for r in rows]  # ay written with a decimal comma
    proc = run_here("info", _csv(tmp_path, "comma.csv", "t,ax,ay,az,gx,gy,gz", comma),
                    check=False)
    assert_one_line_error(proc, "comma.csv: line 2 has 8 fields", "decimal comma")


def test_sweep_names_its_grid_option_and_the_log_reference(tmp_path):
    proc = run_here("sweep", SAMPLES / "flight.mcap", "--method", "quaternion", "--taus", "0",
                   check=False)
    assert_one_line_error(proc, "--taus must be a finite time", "got 0")
    proc = run_here("sweep", FLIGHT / "sample_log_small.ulg", check=False)  # it warns first
    last = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 2 and "reference-free score" in last and "--reference log" in last


def test_refine_with_one_value_and_impossible_warm_up_temperatures_are_refused(tmp_path):
    proc = run_here("sweep", SAMPLES / "flight.mcap", "--gains", "0.9", "--refine", check=False)
    assert_one_line_error(proc, "--refine needs at least two values")
    proc = run_here("simulate", "warm-up", "--temp-from", "-100", "-o", tmp_path / "w.mcap",
                   check=False)
    assert_one_line_error(proc, "-100 °C", "-40 … 85 °C", "--temp-from")
    assert not (tmp_path / "w.mcap").exists()


def test_calibrate_refuses_a_height_off_the_ground():
    proc = run_here("calibrate", SAMPLES / "multi_position.mcap", "--latitude", "50",
                   "--height", "1e7", check=False)
    assert_one_line_error(proc, "--height 1e+07 m", "metres")


def test_simulate_reports_the_recording_span_and_the_dropped_samples(tmp_path):
    proc = run_here("simulate", "static", "--duration", "5", "--gaps", "40", "-o",
                   tmp_path / "g.mcap")
    info = json.loads(run_here("info", tmp_path / "g.mcap", "--json").stdout)
    assert f"{info['samples']} samples ({info['dropped']} dropped), 5.0 s" in proc.stdout
    assert info["dropped"] > 0 and info["duration_s"] == pytest.approx(5.0, abs=0.05)


def test_csv_duplicate_column_in_any_case_is_refused(tmp_path):
    from imucal.errors import ImucalError
    from imucal.io.imu_csv import read_imu_csv

    rows = [r + ",5.0" for r in _rows(100)]
    for header in ("t,ax,ay,az,gx,gy,gz,AX", "t,ax,ay,az,gx,gy,gz,ax"):
        with pytest.raises(ImucalError, match="column ax appears twice"):
            read_imu_csv(_csv(tmp_path, "dup.csv", header, rows))
    data = read_imu_csv(_csv(tmp_path, "ok.csv", "t,ax,ay,az,gx,gy,gz,note", rows))
    assert data.accel[0, 0] == 0.01


def test_dataflash_cut_inside_a_record_is_truncated(tmp_path):
    cut = tmp_path / "cut.BIN"
    cut.write_bytes((FLIGHT / "test.BIN").read_bytes()[:19660])  # 1 byte of the next record
    info = json.loads(run_here("info", cut, "--json").stdout)
    assert info["truncated"] is True and "cut short" in info["truncation"]
    proc = run_here("export", cut, "-o", tmp_path / "c.csv")
    assert "cut short" in proc.stderr
    whole = tmp_path / "whole.BIN"  # cut at a record boundary: nothing is cut short
    whole.write_bytes((FLIGHT / "test.BIN").read_bytes()[:19659])
    info = json.loads(run_here("info", whole, "--json").stdout)
    assert info["truncated"] is False, info["truncation"]


def test_empty_dataflash_says_empty(tmp_path):
    empty = tmp_path / "empty.BIN"
    empty.write_bytes(b"")
    proc = run_here("info", empty, check=False)
    assert_one_line_error(proc, "the file is empty", "copy the .bin")
    assert "mmap" not in proc.stderr and proc.returncode == 2


def test_demo_refuses_paths_it_would_damage(tmp_path):
    from imucal.commands.report import DEMO_MARKER, check_demo_folder
    from imucal.errors import ImucalError

    assert_one_line_error(run_here("demo", "-o", "", check=False), "-o is empty", "-o imucal-demo")
    existing = tmp_path / "f.mcap"
    existing.write_bytes(b"a recording")
    assert_one_line_error(run_here("demo", "-o", existing, check=False), "not a folder")
    assert existing.read_bytes() == b"a recording"
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "imu.yaml").write_text("mine")
    (busy / "cal.json").write_text("{}")
    assert_one_line_error(run_here("demo", "-o", busy, check=False), "holds other files",
                          "--force")
    assert (busy / "imu.yaml").read_text() == "mine" and (busy / "cal.json").read_text() == "{}"
    assert not (busy / "calibration.mcap").exists()
    assert check_demo_folder(str(busy), force=True) == busy
    (busy / DEMO_MARKER).write_text("")  # an earlier demo's folder may be written again
    assert check_demo_folder(str(busy), force=False) == busy
    assert check_demo_folder(str(tmp_path / "new"), force=False) == tmp_path / "new"
    with pytest.raises(ImucalError, match="is empty"):
        check_demo_folder("  ", force=True)


@pytest.mark.parametrize(("args", "words"), [
    (["--height", "5000"], ("--height 5000 m needs --latitude", "normal-gravity")),
    (["--latitude", "50", "--gravity", "9.81", "--height", "100"],
     ("--height 100 m needs --latitude and no --gravity", "g itself")),
    (["--heading", "30"], ("--heading 30 needs --latitude", "Earth rate")),
])
def test_calibrate_refuses_height_and_heading_it_would_not_use(args, words):
    """Finding T8-2: --height without --latitude (or with --gravity) and --heading without
    --latitude changed nothing (the heading's warning even said it was applied): refused."""
    proc = run_here("calibrate", SAMPLES / "multi_position.mcap", *args, check=False)
    assert_one_line_error(proc, *words)
    assert "warning" not in proc.stderr


def test_demo_into_an_earlier_demos_folder_keeps_what_the_demo_did_not_write(tmp_path):
    """Session 8, T8-9: the marker of an earlier demo let `imucal demo` replace, without
    --force, an imported flight-log session the user had put at still.mcap and their own
    summary.csv. Each file the demo would replace is now checked: a recording never (not even
    with --force), a file imucal did not write only with --force; the demo's own simulations
    and outputs still are."""
    import hashlib

    from conftest import SHARED_DATA

    from imucal.commands.report import DEMO_MARKER, check_demo_files
    from imucal.errors import ImucalError
    from imucal.sim.simulator import SimSettings, simulate

    folder = tmp_path / "imucal-demo"
    folder.mkdir()
    (folder / DEMO_MARKER).write_text("written by `imucal demo`\n")
    still = folder / "still.mcap"
    run_here("import", SHARED_DATA / "flight_logs" / "sample_log_small.ulg", "-o", still)
    notes = folder / "summary.csv"
    notes.write_text("my own notes, not imucal\n")
    before = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in (still, notes)}
    for extra in ((), ("--force",)):
        proc = run_here("demo", "-o", folder, *extra, check=False)
        assert proc.returncode == 2
        assert_one_line_error(proc, "still.mcap is a recording (source import:PX4 ULog)",
                              "never writes over a recording", "another folder")
        assert {p.name: hashlib.md5(p.read_bytes()).hexdigest()
                for p in (still, notes)} == before
        assert not (folder / "calibration.mcap").exists()  # refused before anything is written
    # a simulation of another scenario is not the demo's still recording either
    simulate(SimSettings(scenario="flight", seed=1, duration_s=2.0)).write(still)
    with pytest.raises(ImucalError, match="still.mcap is a simulated flight session"):
        check_demo_files(folder, force=True)
    # the demo's own kind of session (any seed) is replaced; the notes only with --force
    simulate(SimSettings(scenario="static", seed=3, duration_s=2.0)).write(still)
    with pytest.raises(ImucalError, match=r"summary.csv already exists \(25 bytes\) and imucal "
                       "did not write it.*--force"):
        check_demo_files(folder, force=False)
    check_demo_files(folder, force=True)
    notes.write_text("source,table,name,axis,value,unit,note\n")  # a summary imucal wrote
    check_demo_files(folder, force=False)
    # a CSV of samples imucal did not write is a recording: never replaced
    (folder / "flight_report.csv").write_text("t,ax,ay,az,gx,gy,gz\n0.01,0,0,9.8,0,0,0\n")
    with pytest.raises(ImucalError, match="flight_report.csv is a CSV of IMU samples .* that "
                       "imucal did not write"):
        check_demo_files(folder, force=True)
