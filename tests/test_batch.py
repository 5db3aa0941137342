"""`imucal batch` (imucal/batch/, docs/batch.md): on Dask the rows equal the single-file
commands' JSON to the last digit; corrupt files are error rows; outliers across boards."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("distributed")


ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""How a single-file run matches a batch row to the last digit (imucal/batch/tasks.py)."""


def _cli(*args: str, cwd: Path, timeout: float = 600,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """A fresh `python -m imucal` process: for a cluster, and for the single-file runs a row is
    compared with (their BLAS threads set by the environment at start-up). Serial batch runs
    and refusals run in-process (conftest.run_here)."""
    return subprocess.run([sys.executable, "-m", "imucal", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ, **(env or {})))


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> Path:
    """A dozen small simulated calibration captures (12 poses × 300 samples): boards 1..6,
    boards 1 and 2 twice (another run of the same unit), and one with a scale error far off."""
    from imucal.sim.simulator import SimSettings, simulate

    d = tmp_path_factory.mktemp("batch")
    for i in range(1, 11):
        simulate(SimSettings(scenario="multi-position", seed=i, poses=12,
                             samples_per_pose=300)).write(d / f"board{i:02d}.mcap")
    for i in (1, 2):  # the same unit, another run: grouped with its first session
        simulate(SimSettings(scenario="multi-position", seed=i, poses=12,
                             samples_per_pose=300)).write(d / f"board{i:02d}-again.mcap")
    return d


@pytest.fixture(scope="module")
def serial_doc(sessions) -> dict:
    r = run_here("batch", "calibrate", str(sessions), "--latitude", "50", "--workers", "0",
                 "--json", check=False)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _unstamped(obj):
    """The JSON without its creation time stamps (the calibration file's "created")."""
    if isinstance(obj, dict):
        return {k: _unstamped(v) for k, v in obj.items() if k != "created"}
    if isinstance(obj, list):
        return [_unstamped(v) for v in obj]
    return obj


def _strip(row: dict) -> dict:
    from imucal.batch.tasks import command_json

    return _unstamped(command_json(row))


def test_serial_rows_are_the_single_file_json(sessions, serial_doc):
    """Each row's command part is exactly `imucal calibrate FILE --latitude 50 --json`."""
    rows = {Path(r["file"]).name: r for r in serial_doc["results"]}
    assert len(rows) == 12 and serial_doc["failed"] == 0
    for name in ("board03.mcap", "board01-again.mcap"):
        r = _cli("calibrate", str(sessions / name), "--latitude", "50", "--json", cwd=sessions,
                 env=ONE_BLAS_THREAD)
        assert r.returncode == 0, r.stderr
        assert _strip(rows[name]) == _unstamped(json.loads(r.stdout))


def test_local_cluster_equals_serial(sessions, serial_doc):
    r = _cli("batch", "calibrate", str(sessions / "*.mcap"), "--latitude", "50", "--workers",
             "2", "--json", cwd=sessions)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["cluster"] == {"kind": "local", "workers": 2}
    assert [Path(x["file"]).name for x in doc["results"]] == \
        sorted(p.name for p in sessions.glob("*.mcap"))
    serial = {Path(x["file"]).name: _strip(x) for x in serial_doc["results"]}
    for x in doc["results"]:
        assert _strip(x) == serial[Path(x["file"]).name]  # to the last digit
    assert len({x["batch"]["worker"] for x in doc["results"]}) == 2  # both workers did work
    boards = {b["board"]: b for b in doc["boards"]}
    assert len(boards) == 10
    assert sorted(Path(f).name for f in boards["sim:seed 1"]["files"]) == \
        ["board01-again.mcap", "board01.mcap"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_external_scheduler_equals_serial(sessions, serial_doc, tmp_path):
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], cwd=tmp_path, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([str(dask), "worker", addr,
                                       "--nthreads", "1", "--no-dashboard"], cwd=tmp_path,
                                      env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        from distributed import Client

        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(addr, timeout="5s") as c:
                    if c.nthreads():
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, "the test's Dask scheduler did not start"
            time.sleep(1)
        files = sorted(sessions.glob("board0[1-4].mcap"))
        r = _cli("batch", "calibrate", *map(str, files), "--latitude", "50", "--scheduler",
                 addr, "--json", cwd=sessions)
        assert r.returncode == 0, r.stderr
        doc = json.loads(r.stdout)
        assert doc["cluster"]["kind"] == "scheduler" and doc["cluster"]["workers"] == 1
        serial = {Path(x["file"]).name: _strip(x) for x in serial_doc["results"]}
        assert len(doc["results"]) == 4
        for x in doc["results"]:
            assert _strip(x) == serial[Path(x["file"]).name]
        from imucal.batch.malloc import is_glibc, malloc_state

        if is_glibc():  # `dask worker` sets MALLOC_TRIM_THRESHOLD_; the task undid it
            with Client(addr, timeout="5s") as c:
                env = c.run(lambda: __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_"))
                assert list(env.values()) == ["65536"]
                assert list(c.run(malloc_state).values()) == ["restored"]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_corrupt_files_are_error_rows_and_exit_1(sessions, tmp_path):
    good = sessions / "board05.mcap"
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(b"not an mcap file at all")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:3000])  # cut short in its first chunk
    csv = tmp_path / "empty.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n")
    out = tmp_path / "summary.csv"
    r = run_here("batch", "calibrate", str(good), str(bad), str(cut), str(csv), "--workers", "0",
                 "--json", "-o", str(out), check=False)
    assert r.returncode == 1, r.stderr
    doc = json.loads(r.stdout)
    assert doc["failed"] == 3
    rows = {Path(x["file"]).name: x for x in doc["results"]}
    assert rows["board05.mcap"]["ok"] and rows["board05.mcap"]["error"] is None
    for name in ("garbage.mcap", "cut.mcap", "empty.csv"):
        x = rows[name]
        assert not x["ok"] and x["error"] and "\n" not in x["error"]
        assert "internal error" not in x["error"]
        single = run_here("calibrate", str(tmp_path / name), check=False)
        assert single.returncode == 2
        assert single.stderr.strip() == f"imucal: error: {x['error']}"  # the same one line
    lines = out.read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("file,board,ok,error,accel_bias_x")


def test_summary_flags_the_odd_board_robustly():
    """Nine boards near the same bias and one 20σ away: only that one is flagged, and the median
    and MAD are not pulled by it (a mean/σ rule would be)."""
    from imucal.batch.summary import robust_z, summarise

    rng = np.random.default_rng(3)
    bias = rng.normal(0.05, 0.01, 10)
    bias[7] = 0.25
    rows = [{"file": f"f{i}.mcap", "ok": True, "error": None,
             "batch": {"board": {"id": f"b{i}", "source": "test"}},
             "accel": {"bias": [float(bias[i]), 0.0, 0.0], "scale": [1.0, 1.0, 1.0]},
             "gyro": {"bias": [0.0, 0.0, 0.0]}} for i in range(10)]
    doc = summarise("calibrate", rows)
    flagged = [(o["board"], o["parameter"]) for o in doc["outliers"]]
    assert flagged == [("b7", "accel_bias_x")]
    med, mad, scale, z = robust_z(bias)
    assert med == pytest.approx(np.median(bias)) and abs(z[7]) > 3.5
    assert scale == pytest.approx(mad / 0.6745) and doc["statistics"]["accel_bias_x"]["z_from"] == "mad"
    others = np.delete(bias, 7)
    assert abs(med - np.median(others)) < 0.01  # not pulled to the outlier


def _bias_rows(values: list[float]) -> list[dict]:
    return [{"file": f"f{i}.mcap", "ok": True, "error": None,
             "batch": {"board": {"id": f"b{i}", "source": "test"}},
             "accel": {"bias": [v, 0.0, 0.0], "scale": [1.0, 1.0, 1.0]},
             "gyro": {"bias": [0.0, 0.0, 0.0]}} for i, v in enumerate(values)]


def test_mad_zero_falls_back_to_the_mean_absolute_deviation():
    """Half the boards or more on one value: the MAD is 0 and the score is Iglewicz & Hoaglin's
    (x − median)/(1.253314·MeanAD) — finite, and by hand; session 5 T1 printed ±1e308."""
    from imucal.batch.summary import robust_z, summarise

    x = np.array([5.02716, 5.02716, 2.55806])  # the finding's three boards
    med, mad, scale, z = robust_z(x)
    mean_ad = (5.02716 - 2.55806) / 3
    assert mad == 0 and med == 5.02716 and scale == pytest.approx(1.253314 * mean_ad)
    assert z[2] == pytest.approx(-2.4691 / (1.253314 * mean_ad)) and z[2] == pytest.approx(-2.393, abs=1e-3)
    assert summarise("calibrate", _bias_rows(list(x)))["outliers"] == []  # |z| 2.4 < 3.5
    # five boards on one value and one far off: the fallback still flags it, with a finite z
    doc = summarise("calibrate", _bias_rows([0.0] * 5 + [1.0]))
    (o,) = [o for o in doc["outliers"] if o["parameter"] == "accel_bias_x"]
    assert o["board"] == "b5" and o["z_from"] == "mean_ad" and o["mad"] == 0
    assert o["robust_z"] == pytest.approx(1.0 / (1.253314 * 1 / 6))  # 4.787
    st = doc["statistics"]["accel_bias_x"]
    assert st["z_from"] == "mean_ad" and st["z_scale"] == pytest.approx(1.253314 / 6)
    # every board the same: no score, no outlier (null in --json)
    med, mad, scale, z = robust_z(np.array([1.5, 1.5, 1.5]))
    assert (med, mad, scale, z) == (1.5, 0.0, None, None)
    st = summarise("calibrate", _bias_rows([1.5, 1.5, 1.5]))["statistics"]["accel_bias_x"]
    assert st["z_scale"] is None and st["z_from"] is None


def test_batch_with_boards_of_one_value_flags_none_and_prints_no_huge_z(tmp_path):
    """Session 5 T1's batch: two boards with one value (an export and its copy) and a third
    board — before, MAD 0 made the third an outlier on every parameter with z ±1e308 printed as
    a 309-digit number; Iglewicz & Hoaglin's fallback gives it z 3/1.253314 = 2.39, no outlier.
    And a session named .csv is read as a session (the loader sniffs it), so it is its
    session's board, not a board of its own."""
    src = ROOT / "sample_logs" / "static.mcap"
    (tmp_path / "a.mcap").write_bytes(src.read_bytes())
    (tmp_path / "wrongext.csv").write_bytes(src.read_bytes())
    out = tmp_path / "exports"
    out.mkdir()
    run_here("export", str(src), "-o", str(out / "c.csv"))
    (out / "d.csv").write_bytes((out / "c.csv").read_bytes())
    files = [str(tmp_path / "a.mcap"), str(tmp_path / "wrongext.csv"), str(out / "c.csv"),
             str(out / "d.csv")]
    r = run_here("batch", "drift", *files, "--workers", "0", "--json")
    doc = json.loads(r.stdout)
    boards = {Path(row["file"]).name: row["batch"]["board"]["id"] for row in doc["results"]}
    assert boards["wrongext.csv"] == boards["a.mcap"] == "sim:seed 3", boards
    assert len(doc["boards"]) == 3
    assert doc["outliers"] == [], doc["outliers"]
    zero = {k: st for k, st in doc["statistics"].items() if st["mad"] == 0}
    # a MAD of 0: the mean absolute deviation — or, for drift's noise terms, which have a 68 %
    # interval, their own 1σ (docs/batch.md; finding T12-4)
    with_ci = ("_noise_density_", "_random_walk_", "_bias_instability_")
    assert zero and all(st["z_from"] in ("mean_ad", None) for k, st in zero.items()
                        if not any(w in k for w in with_ci))
    assert all(st["z_from"] == "sigma" for k, st in zero.items() if "_noise_density_" in k)
    human = run_here("batch", "drift", *files, "--workers", "0")
    assert "outlier:" not in human.stdout and "0000000000" not in human.stdout
    assert "no outliers across the boards" in human.stdout


def test_the_printed_z_is_formatted_like_the_others():
    from imucal.batch.summary import format_z

    assert format_z(4.787) == "+4.8" and format_z(-2.393) == "-2.4" and format_z(None) == "—"


def test_batch_report_writes_each_report_and_the_html_summary(sessions, tmp_path):
    files = [str(sessions / f"board0{i}.mcap") for i in (1, 2, 3)]
    out = tmp_path / "summary.html"
    r = run_here("batch", "report", *files, "--report-dir", str(tmp_path / "reports"),
                 "--workers", "0", "-o", str(out), check=False)
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    for i in (1, 2, 3):
        rep = tmp_path / "reports" / f"board0{i}.html"
        assert rep.exists() and f'href="reports/board0{i}.html"' in page
    assert page.count("<svg") >= 10  # a distribution per parameter


def test_an_output_that_is_an_input_is_refused(tmp_path):
    data = tmp_path / "rec.csv"
    data.write_text("t,ax,ay,az,gx,gy,gz\n")
    r = run_here("batch", "calibrate", str(tmp_path), "--workers", "0", "-o", str(data),
                 check=False)
    assert r.returncode == 2 and "destroy the input" in r.stderr
    assert data.read_text() == "t,ax,ay,az,gx,gy,gz\n"


def _dies_once(command: str, path: str, options: dict, report_path: str | None) -> dict:
    """The batch task, but its worker process dies the first time it meets the file."""
    marker = Path(path).with_suffix(".died")
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    from imucal.batch.tasks import run_file

    return run_file(command, path, options, report_path)


def _always_dies(command: str, path: str, options: dict, report_path: str | None) -> dict:
    os._exit(1)


def test_a_dead_worker_is_retried_elsewhere_never_dropped(sessions, tmp_path):
    import cloudpickle

    from imucal.batch.runner import ALLOWED_FAILURES, BatchSettings, run_batch

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/
    f = tmp_path / "board04.mcap"
    f.write_bytes((sessions / "board04.mcap").read_bytes())
    doc = run_batch("calibrate", [f, tmp_path / "none.mcap"], {"latitude": 50.0},
                    BatchSettings(workers=2), task=_dies_once)
    row = doc["results"][0]
    assert row["ok"] and doc["failed"] == 1  # none.mcap: an error row of its own
    died = int(f.with_suffix(".died").read_text())
    assert row["batch"]["worker"] != died  # run again, by a live worker
    serial = run_batch("calibrate", [f], {"latitude": 50.0}, BatchSettings(workers=0))
    assert _strip(row) == _strip(serial["results"][0])
    assert "no such file" in doc["results"][1]["error"]

    doc = run_batch("calibrate", [f], {}, BatchSettings(workers=1), task=_always_dies)
    row = doc["results"][0]
    assert doc["failed"] == 1 and not row["ok"]
    # the row says how often the file was retried (not a digit that happens to be in Dask's text)
    assert "KilledWorker" in row["error"]
    assert f"after {ALLOWED_FAILURES} retries on other workers" in row["error"]


@pytest.mark.parametrize("command, scenario, args", [
    ("drift", "static", ["--window", "50"]),
    ("fuse", "flight", ["--method", "quaternion", "--tau", "2"]),
])
def test_other_commands_rows_are_their_json(tmp_path, command, scenario, args):
    """`batch drift` / `batch fuse` pass the command's own options and give its JSON."""
    from imucal.sim.simulator import SimSettings, simulate

    files = []
    for seed in (1, 2, 3):
        p = tmp_path / f"{scenario}{seed}.mcap"
        simulate(SimSettings(scenario=scenario, seed=seed, duration_s=20.0)).write(p)
        files.append(p)
    r = run_here("batch", command, str(tmp_path), *args, "--workers", "0", "--json",
                 check=False)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["failed"] == 0 and len(doc["results"]) == 3 and len(doc["boards"]) == 3
    single = _cli(command, str(files[1]), *args, "--json", cwd=tmp_path, env=ONE_BLAS_THREAD)
    assert single.returncode == 0, single.stderr
    assert _strip(doc["results"][1]) == _unstamped(json.loads(single.stdout))
    key = "gyro_noise_density_x" if command == "drift" else "inclination_rmse_deg"
    assert all(key in doc["values"][str(f)] for f in files)


def test_an_empty_input_is_not_the_current_folder(tmp_path, monkeypatch):
    """`imucal batch calibrate ""` once scanned the current folder recursively."""
    (tmp_path / "junk.csv").write_text("not,a,recording\n")
    monkeypatch.chdir(tmp_path)
    r = run_here("batch", "calibrate", "", "--workers", "0", check=False)
    assert r.returncode == 2, r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "empty string" in lines[0] and "Traceback" not in r.stderr


TEST_BIN = ROOT.parent / "shared" / "data" / "flight_logs" / "test.BIN"


@pytest.mark.skipif(not TEST_BIN.exists(), reason="../shared/data not present")
def test_an_ardupilot_board_is_its_mcu_uid(tmp_path):
    """Session 4 T6: an ArduPilot board is the MCU unique id of its boot message (pymavlink
    reads it from the log's MSG records), not its IMU type ids (the same on every board of one
    model, and printed 1.24673e+06); the parameters are integers as the log holds them; two
    boards of one model (the UID one digit apart) are two boards; without a UID the file."""
    from pymavlink import DFReader

    from imucal.batch.identity import board_identity
    from imucal.io.load import load_imu

    log = DFReader.DFReader_binary(str(TEST_BIN))
    texts, ins_acc_id = [], None
    while (m := log.recv_match(type=["MSG", "PARM"])) is not None:
        if m.get_type() == "MSG":
            texts.append(m.Message)
        elif m.Name == "INS_ACC_ID":
            ins_acc_id = m.Value
    uid_text = next(x for x in texts if x.startswith("PX4v4 "))  # "PX4v4 <3 words of hex>"
    uid = uid_text.split(" ", 1)[1]
    ident = board_identity(TEST_BIN)
    assert ident["id"] == f"ArduPilot DataFlash:PX4v4 board_uid {uid.upper()}"
    assert ident["source"] == "ArduPilot DataFlash boot message"
    meta = load_imu(TEST_BIN).log_info["metadata"]
    assert meta["param.INS_ACC_ID"] == str(int(ins_acc_id)) and "e+" not in meta["param.INS_ACC_ID"]

    raw = TEST_BIN.read_bytes()
    words = uid.encode()
    other = words[:-1] + (b"0" if words[-1:] != b"0" else b"1")
    twin = tmp_path / "twin.BIN"
    twin.write_bytes(raw.replace(words, other))
    assert board_identity(twin)["id"] != ident["id"]
    nouid = tmp_path / "nouid.BIN"
    nouid.write_bytes(raw.replace(words, b"x" * len(words)))
    assert board_identity(nouid) == {"id": "file:nouid.BIN", "source": "file name"}


def test_batch_fuse_keeps_each_files_warnings_in_the_table_and_the_summaries(tmp_path,
                                                                             monkeypatch):
    """A newcomer's `batch fuse flight_logs --reference log`: the truncated AHR2 of test.BIN and
    sample_log_small.ulg's dropped logger data were only in --json's batch.warnings. The table
    counts them, each is printed under it, and the CSV/HTML summaries carry their text."""
    logs = ROOT.parent / "shared" / "data" / "flight_logs"
    files = [logs / "test.BIN", logs / "sample_log_small.ulg"]
    if not all(f.exists() for f in files):
        pytest.skip("shared flight logs not present")
    monkeypatch.setenv("COLUMNS", "200")
    args = ("batch", "fuse", *map(str, files), "--reference", "log", "--workers", "0")
    doc = json.loads(run_here(*args, "--json").stdout)
    warned = {Path(r["file"]).name: r["batch"]["warnings"] for r in doc["results"]}
    assert any("AHR2: the last record is cut short" in w for w in warned["test.BIN"])
    assert any("the logger dropped data" in w for w in warned["sample_log_small.ulg"])

    csv_path, html_path = tmp_path / "summary.csv", tmp_path / "summary.html"
    proc = run_here(*args, "-o", str(csv_path))
    table = [ln for ln in proc.stdout.splitlines() if "│" in ln]
    for name, ws in warned.items():
        row = next(ln for ln in table if name in ln)
        assert row.split("│")[3].strip() == str(len(ws)), row  # board │ file │ warnings
        for w in ws:
            assert any(w in ln for ln in proc.stdout.splitlines()
                       if ln.strip().startswith("warning:")), (w, proc.stdout)

    import csv

    with open(csv_path, newline="") as f:
        rows = {Path(r["file"]).name: r for r in csv.DictReader(f)}
    for name, ws in warned.items():
        assert rows[name]["warnings"] == "; ".join(ws)

    run_here(*args, "-o", str(html_path))
    page = html_path.read_text()
    assert "<th>warnings</th>" in page
    assert "AHR2: the last record is cut short (file truncated)" in page
    assert "the logger dropped data 1 time(s)" in page


def test_batch_fuse_table_leaves_out_a_bias_column_no_file_has(tmp_path, monkeypatch):
    """`batch fuse --method accel` (no gyro bias estimate) showed a gyro-bias x/y/z column of
    "—" only; it is left out of the console table, while a method with one keeps it with the
    numbers of --json — complementary's being the pre-flight bias it subtracted
    (docs/conventions.md §3.5) — and the summary CSV's columns are those of the parameters
    (docs/batch.md), whatever the table shows."""
    import csv

    flight = ROOT / "sample_logs" / "flight.mcap"
    monkeypatch.setenv("COLUMNS", "200")
    for method, has_bias in (("accel", False), ("complementary", True), ("quaternion", True)):
        args = ("batch", "fuse", str(flight), "--method", method, "--workers", "0")
        doc = json.loads(run_here(*args, "--json").stdout)
        out = tmp_path / f"{method}.csv"
        proc = run_here(*args, "-o", str(out))
        header = "\n".join(ln for ln in proc.stdout.splitlines() if "┃" in ln)
        row = next(ln for ln in proc.stdout.splitlines() if "flight.mcap" in ln and "│" in ln)
        rmse = doc["results"][0]["inclination_rmse_deg"]
        assert f"{rmse:.3f}" in row.split("│")[4], row
        assert ("bias" in header) is has_bias, header
        assert ("—" in row) is False, row
        with open(out, newline="") as f:
            names = next(csv.reader(f))
        assert names == ["file", "board", "ok", "error", *doc["parameters"], "outliers",
                         "warnings"]
        assert ("gyro_bias_estimate_x" in names) is has_bias
        if has_bias:
            b = doc["results"][0]["gyro_bias_estimate"]
            cells = [c.strip() for c in row.split("│")[5:8]]
            assert cells == [f"{math.degrees(v):.4f}" for v in b], (cells, b)


def test_an_unestimated_gyro_scale_is_not_a_value_of_the_statistics(tmp_path):
    """Session 5 T12: six-position boards fit no gyro matrix ("bias only"; the file keeps the
    identity), so their gyro scale is not a value; before, their 1.0s made the one measured
    scale (the simulator's truth) the outlier. A fleet of three six-position and three
    multi-position boards: the gyro-scale statistics are the three measured boards', each near
    its simulated truth, and no board is flagged on a gyro scale."""
    from imucal.sim.simulator import SimSettings, simulate

    truth = {}
    for seed in (5, 6, 7):
        simulate(SimSettings(scenario="six-position", seed=seed, samples_per_pose=300)).write(
            tmp_path / f"six{seed}.mcap")
    for seed in (2, 3, 4):
        sim = simulate(SimSettings(scenario="multi-position", seed=seed, poses=14,
                                   samples_per_pose=300))
        sim.write(tmp_path / f"multi{seed}.mcap")
        truth[f"multi{seed}.mcap"] = np.diag(np.array(sim.truth_params()["gyro_T"]))
    r = run_here("batch", "calibrate", str(tmp_path), "--workers", "0", "--json")
    doc = json.loads(r.stdout)
    rows = {Path(row["file"]).name: row for row in doc["results"]}
    assert all(row["ok"] for row in rows.values()), [row["error"] for row in rows.values()]
    for name, row in rows.items():
        values = doc["values"][row["file"]]
        if name.startswith("six"):
            assert row["gyro"]["method"].startswith("bias only")
            assert row["gyro"]["scale"] == [1.0, 1.0, 1.0]  # the file keeps its identity
            assert not any(k.startswith("gyro_scale") for k in values), values
            assert "accel_scale_x" in values and "gyro_bias_x" in values  # these are measured
        else:
            scale = [values[f"gyro_scale_{a}"] for a in "xyz"]
            np.testing.assert_allclose(scale, truth[name], atol=2e-3)
    st = doc["statistics"]["gyro_scale_x"]
    assert st["boards"] == 3 and st["median"] != 1.0
    assert doc["statistics"]["gyro_bias_x"]["boards"] == 6
    assert not [o for o in doc["outliers"] if o["parameter"].startswith("gyro_scale")], \
        doc["outliers"]
    human = run_here("batch", "calibrate", str(tmp_path), "--workers", "0")
    flagged = [ln for ln in human.stdout.splitlines() if "outlier:" in ln]
    assert not [ln for ln in flagged if "gyro_scale" in ln], flagged


def test_the_bias_only_accelerometer_model_has_no_scale_value():
    """accel.model 3 ("bias only") holds the scale at 1 (σ 0): not a measured value."""
    from imucal.batch.summary import key_numbers

    row = {"ok": True, "accel": {"bias": [0.1, 0.2, 0.3], "scale": [1.0, 1.0, 1.0],
                                 "residual_rms": 0.04, "model": 3},
           "gyro": {"bias": [0.0, 0.0, 0.0], "scale": [1.01, 0.99, 1.0],
                    "matrix_sigma": [[1e-4] * 3] * 3}}
    v = key_numbers("calibrate", row)
    assert "accel_scale_x" not in v and v["accel_bias_z"] == 0.3 and v["gyro_scale_x"] == 1.01
    row["accel"]["model"] = 6
    row["gyro"]["matrix_sigma"] = None
    v = key_numbers("calibrate", row)
    assert v["accel_scale_x"] == 1.0 and "gyro_scale_x" not in v


def test_a_report_summary_leaves_terms_its_accelerometer_model_did_not_estimate_empty(tmp_path):
    """T12's pattern in `batch report`: the report's summary gave the 6-parameter model's
    angles as 0 and the bias-only model's scale as 1 — defaults a batch then took for
    measurements. Now NaN (left out by the batch), while the 9-parameter model's are numbers."""
    import dataclasses

    from imucal.analysis.calibrate import calibrate
    from imucal.analysis.calibrate_settings import DEFAULT_CALIBRATION
    from imucal.analysis.report_plan import ReportContent
    from imucal.batch.summary import key_numbers
    from imucal.batch.tasks import read_summary
    from imucal.io.load import load_imu
    from imucal.report.session_report import summary_rows, write_summary
    from imucal.sim.simulator import SimSettings, simulate

    path = tmp_path / "mp.mcap"
    simulate(SimSettings(scenario="multi-position", seed=4, poses=24,
                         samples_per_pose=200)).write(path)
    data = load_imu(path)
    got = {}
    for model in ("3", "6", "9"):
        cal = calibrate(data, dataclasses.replace(DEFAULT_CALIBRATION, method="multi",
                                                  model=model))
        assert cal.accel_model == int(model)
        out = tmp_path / f"s{model}.csv"
        write_summary(out, summary_rows(ReportContent(data=data, raw=data, calibration=cal)))
        got[model] = key_numbers("report", {"ok": True, "summary": read_summary(str(out))})
    scale = [f"calibration.accel_scale.{a}" for a in "xyz"]
    angles = [f"calibration.{n}" for n in ("alpha_yz", "alpha_zy", "alpha_zx")]
    assert not any(k in got["3"] for k in scale + angles)
    assert all(k in got["6"] for k in scale) and not any(k in got["6"] for k in angles)
    assert all(k in got["9"] for k in scale + angles)
    assert all(abs(got["9"][k]) > 0 for k in angles)  # estimated: not the default 0
    assert all(f"calibration.accel_bias.{a}" in got[m] for m in got for a in "xyz")


def _calib_rows(values: list[float], sigma: float | None = None) -> list[dict]:
    rows = _bias_rows(values)
    for r in rows:
        r["accel"]["bias_sigma"] = None if sigma is None else [sigma] * 3
    return rows


def test_boards_agreeing_to_rounding_are_not_a_spread():
    """Session 7 T7-6: a recording batched as a session and as its CSV (two boards whose values
    differ by 1e-12 — a CSV round trip) and one other board: the MAD was ~1e-12 and the third
    board's robust z +8.8e9. Below 1e-6 of the values the boards agree exactly, the MAD counts
    as 0, and the score is the mean-absolute-deviation fallback, by hand."""
    from imucal.batch.summary import format_z, robust_score, summarise

    x = np.array([-0.49796411969218707, -0.4979641196959368, -0.4489882890137798])
    med, mad, scale, z, source = robust_score(x)
    assert 0 < mad < 1e-11  # the finding's MAD
    mean_ad = float(np.mean(np.abs(x - med)))
    assert source == "mean_ad" and scale == pytest.approx(1.253314 * mean_ad)
    assert abs(z[2]) == pytest.approx(3 / 1.253314, rel=1e-6)  # 2.39: not an outlier
    assert summarise("calibrate", _bias_rows(list(x)))["outliers"] == []
    # five boards equal to the last digits and one 0.1 off: flagged, z 0.1/(1.253314·0.1/6)
    vals = [0.5 + k * 1e-13 for k in range(5)] + [0.6]
    (o,) = [o for o in summarise("calibrate", _bias_rows(vals))["outliers"]
            if o["parameter"] == "accel_bias_x"]
    assert o["board"] == "b5" and o["z_from"] == "mean_ad"
    assert o["robust_z"] == pytest.approx(6 / 1.253314, rel=1e-6)
    assert format_z(o["robust_z"], o["z_from"]).startswith("+4.8 ")
    assert "agree exactly" in format_z(o["robust_z"], o["z_from"])


def test_the_spread_floor_is_the_parameters_own_sigma():
    """Boards whose biases spread 1e-7 m/s² while each is known to 1σ = 0.01 m/s²: a board
    0.03 off is 3σ (no outlier; the MAD alone made it z ≈ 2e5), one 0.05 off 5σ (flagged, its
    z in units of the 1σ)."""
    from imucal.batch.summary import format_z, summarise

    base = [0.05, 0.0500001, 0.0499999, 0.05]
    doc = summarise("calibrate", _calib_rows(base + [0.08], sigma=0.01))
    assert [o for o in doc["outliers"] if o["parameter"] == "accel_bias_x"] == []
    st = doc["statistics"]["accel_bias_x"]
    assert st["z_from"] == "sigma" and st["z_scale"] == pytest.approx(0.01)
    (o,) = [o for o in summarise("calibrate", _calib_rows(base + [0.1], sigma=0.01))["outliers"]
            if o["parameter"] == "accel_bias_x"]
    assert o["z_from"] == "sigma" and o["robust_z"] == pytest.approx(5.0)
    assert "1σ" in format_z(o["robust_z"], o["z_from"])
    # a spread wider than the 1σ is measured by the MAD, as before
    rng = np.random.default_rng(5)
    wide = list(rng.normal(0.05, 0.02, 9)) + [0.3]
    doc = summarise("calibrate", _calib_rows(wide, sigma=0.001))
    assert doc["statistics"]["accel_bias_x"]["z_from"] == "mad"
    assert [o["board"] for o in doc["outliers"] if o["parameter"] == "accel_bias_x"] == ["b9"]


def test_a_cluster_without_workers_ends_the_batch_with_error_rows(sessions, tmp_path):
    """No live worker (a nanny that could not restart its worker on a loaded machine, a
    scheduler whose workers all left): the files still waiting become error rows after
    ``no_worker_timeout_s`` — the batch never waits forever, and says how to run them."""
    from distributed import LocalCluster

    from imucal.batch.runner import BatchSettings, run_batch

    f = tmp_path / "board04.mcap"
    f.write_bytes((sessions / "board04.mcap").read_bytes())
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None,
                      silence_logs=50) as cluster:
        t0 = time.monotonic()
        doc = run_batch("calibrate", [f, f], {}, BatchSettings(
            scheduler_address=cluster.scheduler_address, no_worker_timeout_s=2.0))
        took = time.monotonic() - t0
    assert 2.0 <= took < 30.0
    assert doc["failed"] == 2 and [r["file"] for r in doc["results"]] == [str(f), str(f)]
    for row in doc["results"]:
        assert not row["ok"]
        assert row["error"].startswith("no live worker on the cluster for 2 s")
        assert "--workers 0" in row["error"]
    from imucal.errors import ImucalError

    with pytest.raises(ImucalError, match="no-worker timeout"):
        BatchSettings(no_worker_timeout_s=0.0)
