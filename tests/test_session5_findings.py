"""Session 5's user findings (docs: /work is not cited; each test names its finding):
info --json of a cut CSV, per-command rate wording, fuse's reference wording, the --live
compile notice, info's sources table at 80 columns, stdout of a long simulate, simulate's
and capture's sample counts, and the small ones (refusal before imports, note order, --help)."""

from __future__ import annotations

import json

from conftest import run_here


def _rows(n: int) -> list[str]:
    # values that move, as a sensor's do (one value throughout is warned as not measuring: T10-7)
    return [f"{k * 0.01:.6f},0.1,0.2,{9.8 + (k * 7919 % 13) * 1e-4:.6f},0.001,0.002,"
            f"{0.003 + (k * 104729 % 11) * 1e-5:.6f},25.0211765\n" for k in range(n)]


def test_info_json_of_a_cut_csv_says_it_was_cut(tmp_path):
    """T2: `info --json` of a CSV ending inside a row said nothing ("truncated": false, stderr
    empty) while fuse warned: now the same warning on stderr, "truncated": true, "truncation"
    and "warnings" as for a flight log (docs/conventions.md §3.7); a whole CSV: false, "", []."""
    header = "t,ax,ay,az,gx,gy,gz,temp\n"
    cut = tmp_path / "cut.csv"
    cut.write_text(header + "".join(_rows(300)) + "3.000000,0.1,0.2,9.8,0.0")
    r = run_here("info", str(cut), "--json")
    out = json.loads(r.stdout)
    assert out["samples"] == 300 and out["truncated"] is True
    assert out["truncation"].startswith("cut.csv: the file ends inside a line")
    assert out["warnings"] == [out["truncation"]]
    assert "warning: cut.csv: the file ends inside a line" in r.stderr
    fused = json.loads(run_here("fuse", str(cut), "--json").stdout)
    assert fused["warnings"][0] == out["truncation"]  # the same words as fuse's
    human = run_here("info", str(cut))
    assert "warning: cut.csv: the file ends inside a line" in human.stderr
    whole = tmp_path / "whole.csv"
    whole.write_text(header + "".join(_rows(300)))
    r = run_here("info", str(whole), "--json")
    out = json.loads(r.stdout)
    assert (out["truncated"], out["truncation"], out["warnings"]) == (False, "", [])
    assert "warning" not in r.stderr


def test_fuse_words_what_it_scored_against(tmp_path):
    """N2: fuse printed "against ground truth" for --reference log (the log's own EKF) and a
    reference CSV; --json did not say. Now the human line names it as sweep's title does, and
    --json's "reference" is "truth" | "log" | the CSV's path | null. The CSV exported from the
    session's truth scores the same RMSE as the session's own truth. N8: the notes come under
    the header line."""
    from conftest import ROOT, SHARED_DATA

    flight = ROOT / "sample_logs" / "flight.mcap"
    own = run_here("fuse", flight)
    lines = own.stdout.splitlines()
    assert lines[0].startswith("flight.mcap: complementary, ")
    assert lines[1].startswith("  note: pre-flight gyro bias removed")
    assert "  inclination RMSE against ground truth: " in own.stdout
    truth = json.loads(run_here("fuse", flight, "--json").stdout)
    assert truth["reference"] == "truth" and truth["inclination_rmse_deg"] > 0

    csv, ref = tmp_path / "f.csv", tmp_path / "fref.csv"
    run_here("export", flight, "-o", csv, "--reference", ref)
    scored = json.loads(run_here("fuse", csv, "--reference", ref, "--json").stdout)
    assert scored["reference"] == str(ref)
    assert abs(scored["inclination_rmse_deg"] - truth["inclination_rmse_deg"]) < 0.01
    human = run_here("fuse", csv, "--reference", ref).stdout
    assert "inclination RMSE against fref.csv: " in human and "ground truth" not in human
    unscored = json.loads(run_here("fuse", csv, "--json").stdout)
    assert unscored["reference"] is None and unscored["inclination_rmse_deg"] is None

    ulog = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    log = json.loads(run_here("fuse", ulog, "--reference", "log", "--json").stdout)
    assert log["reference"] == "log" and log["inclination_rmse_deg"] is not None
    human = run_here("fuse", ulog, "--reference", "log").stdout
    assert ("inclination RMSE against sample_log_small.ulg's own attitude estimate: "
            in human) and "ground truth" not in human


KERNEL_MODULE = '''
from imucal._numba import njit

@njit(cache=True)
def _twice(x):
    return _add(x, x)

@njit(cache=True)
def _add(a, b):
    return a + b
'''

PROBE = '''
import sys
sys.path.insert(0, sys.argv[1])
from imucal._numba import on_compile
import probe_kernels
seen = []
with on_compile(lambda: seen.append(1)):
    assert probe_kernels._twice(2.0) == 4.0
    assert probe_kernels._twice(3.0) == 6.0   # compiled already in this process
print(len(seen))
'''


def test_on_compile_fires_once_when_numba_compiles_never_on_a_cache_hit(tmp_path):
    """N4: the live view's "compiling …" came from a 2 s timer, so a busy machine loading the
    filter from numba's cache was told it compiled. on_compile hears numba's own compile event:
    a kernel (and the one it calls) not in the cache → once; the same kernels in a second
    process, loaded from the cache → never. Fresh processes: the cache across them is the
    point."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    (tmp_path / "probe_kernels.py").write_text(KERNEL_MODULE)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("IMUCAL_JIT", None)

    def probe() -> str:
        return subprocess.run([sys.executable, "-c", PROBE, str(tmp_path)], env=env,
                              capture_output=True, text=True, check=True).stdout.strip()

    assert probe() == "1"  # compiled: the notice once, for both kernels
    assert probe() == "0"  # loaded from numba's cache: no notice


def test_live_prints_compiling_only_when_it_compiles(monkeypatch, capsys):
    """N4: a prepare() that takes 2.5 s without compiling (a busy machine loading the cache)
    prints nothing; one during which numba compiles prints the notice once."""
    import time

    import numpy as np

    from imucal._numba import njit
    from imucal.commands import _live
    from imucal.live import server

    monkeypatch.setattr(server, "prepare", lambda: time.sleep(2.5))
    _live.settings("127.0.0.1", 0)
    assert "compiling" not in capsys.readouterr().out

    @njit(cache=False)
    def fresh(x):  # never compiled before: numba compiles it
        return x * 3.0

    def compiling_prepare() -> None:
        assert fresh(np.float64(2.0)) == 6.0
        assert fresh(np.float64(3.0)) == 9.0

    monkeypatch.setattr(server, "prepare", compiling_prepare)
    _live.settings("127.0.0.1", 0)
    out = capsys.readouterr().out
    assert out.count("compiling the live view's attitude filter") == 1


def test_a_long_simulate_writes_only_its_result_line_to_stdout(tmp_path, monkeypatch):
    """N6: a simulation long enough for the progress display began stdout with "\\n" when stdout
    was not a terminal (Rich's display stopping). Progress goes to stderr, and only on a
    terminal: here (neither is one) stdout is the one result line, stderr empty. The threshold
    lowered so that 5 s of samples take the progress path a 2000 s simulation takes."""
    from imucal.commands import simulate

    monkeypatch.setattr(simulate, "PROGRESS_SAMPLES", 0)
    r = run_here("simulate", "static", "--duration", "5", "-o", tmp_path / "s.mcap")
    assert r.stdout.startswith("wrote ") and r.stdout.count("\n") == 1, repr(r.stdout[:80])
    assert r.stderr == ""


def test_info_of_a_flight_log_never_cuts_the_topic(monkeypatch):
    """N5: at 80 columns info's IMU sources table printed the topic as "sensor…" (the value
    --topic needs). Now each topic is whole and no cell or header is cut ("…"); the less
    important columns are left out first (duration, then temperature, …), and the table says
    which; at 200 columns all eight are there."""
    from conftest import SHARED_DATA

    ulog = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    topics = {s["names"][0] if len(s["names"]) == 1 else "+".join(s["names"])
              for s in json.loads(run_here("info", ulog, "--json").stdout)["log"]["sources"]}
    assert "sensor_combined" in topics and len(max(topics, key=len)) > 20
    for width in (80, 60, 200):
        monkeypatch.setenv("COLUMNS", str(width))
        out = run_here("info", ulog).stdout
        table = out[out.index("IMU sources"):]
        lines = table.splitlines()
        assert "…" not in table, table
        assert all(len(line) <= width for line in lines), table
        for topic in topics:
            assert f"│ {topic} " in table
        assert "│ sensor_combined ◀" in table
        header = next(line for line in lines if line.startswith("┃ topic"))
        if width == 200:
            assert all(c in header for c in ("duration, s", "temperature", "device"))
            assert "left out" not in table
        else:
            assert "duration, s" not in header and "left out at this width: duration, s" in table


def test_simulate_refuses_before_importing_the_simulator(tmp_path):
    """N8: simulate's refusal of an existing -o or a missing folder cost 1.1 s of CPU (the
    simulator's scipy.signal imported first). Now the check comes first: neither refusal loads
    scipy. A fresh process: what it imports is the point."""
    import subprocess
    import sys

    existing = tmp_path / "x.mcap"
    existing.write_bytes(b"not mine")
    code = ("import sys\nfrom imucal.cli import main\n"
            "for out in sys.argv[1:]:\n"
            "    sys.argv = ['imucal', 'simulate', 'static', '-o', out]\n"
            "    try:\n        main()\n    except SystemExit as e:\n"
            "        print('rc', e.code, file=sys.stderr)\n"
            "print('scipy' in sys.modules, file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, str(existing),
                           str(tmp_path / "nodir" / "y.mcap")],
                          capture_output=True, text=True, timeout=120, check=True)
    lines = proc.stderr.strip().splitlines()
    assert "already exists" in lines[0] and lines[1] == "rc 2", proc.stderr
    assert "nodir does not exist" in lines[2] and lines[3] == "rc 2", proc.stderr
    assert lines[-1] == "False", proc.stderr
    assert existing.read_bytes() == b"not mine"


def test_help_says_info_takes_flight_logs(monkeypatch):
    """N8: `imucal --help` said info summarises "a session or CSV"; it takes flight logs too."""
    monkeypatch.setenv("COLUMNS", "100")
    out = run_here("--help").stdout
    line = next(line for line in out.splitlines() if "│ info " in line)
    assert "session, flight log or CSV" in line


def test_duration_counts_what_the_readme_says(tmp_path):
    """N7 (the README's words): --duration is the device's own time; the count is the duration
    × the chip's actual rate (nominal × (1 + its oscillator's error, drawn within ±1 %)):
    simulate the samples whose whole period lies inside it, capture those time-stamped less
    than the duration after the first on the board's clock (its own error within ±0.1 %)."""
    import math

    import numpy as np

    from imucal.session.reader import read_session

    for seed in (0, 1, 2):
        sim = tmp_path / f"s{seed}.mcap"
        run_here("simulate", "static", "--duration", "5", "--seed", str(seed), "-o", sim)
        s = read_session(sim)
        err = s.truth_params["sample_clock_error"]
        assert abs(err) <= 0.01
        assert s.samples == math.floor(5 * 100.0 * (1 + err) + 1e-9)
        assert 495 <= s.samples <= 505
    cap = tmp_path / "c.mcap"
    run_here("capture", "--source", "sim", "--scenario", "static", "--duration", "5",
             "--speed", "100", "-o", cap)
    c = read_session(cap)
    dev_s = (c.device_time_us.astype(np.int64) - int(c.device_time_us[0])) * 1e-6
    period = float(np.median(np.diff(dev_s)))
    # every sample time-stamped before 5 s, and the next one would not be
    assert dev_s[-1] < 5.0 <= dev_s[-1] + period + 1e-4 and 495 <= c.samples <= 505
