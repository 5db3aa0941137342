"""Reports as a person sees them: the demo end to end, the HTML rendered in headless Chromium
(screenshot not blank, every section's heading and plot there, no network requests), the CSV
tables, and escaping of user text."""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, run_here

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
IN_CI = bool(os.environ.get("IMUCAL_CI"))
needs_browser = pytest.mark.skipif(not CHROMIUM and not IN_CI,
                                   reason="chromium not installed (CI installs it)")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--disable-features=OptimizationHints,MediaRouter"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, run_here("demo", "-o", out)


def test_demo_writes_everything(demo):  # its time: bench/bench_startup.py (not a timed test)
    out, proc = demo
    for name in ("report.html", "flight_report.csv", "summary.csv", "cal.json", "imu.yaml",
                 "calibration.mcap", "warm-up.mcap", "still.mcap", "flight.mcap"):
        assert (out / name).exists(), name
    assert "report.html" in proc.stdout and "finished" in proc.stdout
    # its progress bar only on a terminal's stderr: not a line of stdout (session 5, N6)
    assert proc.stdout.startswith("imucal demo finished"), proc.stdout[:200]
    assert "━" not in proc.stdout + proc.stderr
    html = (out / "report.html").read_text()
    assert len(html.encode()) < 5e6
    cal = json.loads((out / "cal.json").read_text())
    assert cal["format"] == "imucal-calibration/2"
    assert cal["reference_temperature_c"] == cal["temperature_c"]["mean"]
    assert cal["temperature_model"]["valid_range_c"][1] - cal["temperature_model"][
        "valid_range_c"][0] > 30  # the warm-up's model extends the multi-position calibration
    header = (out / "flight_report.csv").read_text().splitlines()[0]
    assert header == "t,ax,ay,az,gx,gy,gz,temp,roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz"
    summary = (out / "summary.csv").read_text()
    assert "accel_bias" in summary and "gyro_white" in summary and "best_gain" in summary
    assert "gyro_spread_after" in summary


SECTIONS = ["Session: calibration.mcap", "Raw time series", "Static intervals and pose norms",
            "Calibration", "Session: warm-up.mcap", "Temperature calibration",
            "Allan deviation and noise parameters",
            "Drift over time and against temperature", "Attitude (complementary)",
            "Attitude (smoother)", "Gain sweep (complementary)"]


def test_html_is_self_contained(demo):
    html = (demo[0] / "report.html").read_text()
    for s in SECTIONS:
        assert f"<h2>{s}</h2>" in html, s
    assert html.count("<svg") >= 14  # 4 time series, norms, 2 temperature models, 2 Allan,
    # 2 drift, 2 attitude, sweep
    # nothing to fetch: no external URLs in src/href/url(), no scripts, a CSP that forbids it
    assert not re.search(r"""(src|href)\s*=\s*["'](?!#|data:)""", html)
    assert "url(http" not in html and "<script" not in html.lower()
    assert "default-src 'none'" in html


@needs_browser
def test_browser_renders_every_section(demo, tmp_path):
    report = demo[0] / "report.html"
    shot = tmp_path / "shot.png"
    netlog = tmp_path / "net.json"
    common = [CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    subprocess.run([*common, "--window-size=1200,12000", f"--screenshot={shot}",
                    f"--log-net-log={netlog}", report.as_uri()], capture_output=True,
                   timeout=120, check=True)
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape[0] >= 10000 and img.std() > 10  # not blank
    # every horizontal band of the page with content has ink (plots drawn, not empty boxes)
    bands = img[:9000].reshape(30, 300, -1).std(axis=(1, 2))
    assert (bands > 5).sum() >= 25
    dom = subprocess.run([*common, "--dump-dom", report.as_uri()], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    for s in SECTIONS:
        assert f"<h2>{s}</h2>" in dom, s
    assert dom.count("<svg") >= 11
    log = netlog.read_text(errors="replace")
    urls = set(re.findall(r'"url":"([^"]+)"', log))
    # the browser's own services (component updater …) talk to Google's hosts whatever the page
    # is; the page's CSP (default-src 'none') would block it from doing so anyway
    browser_own = ("googleapis.com", "google.com", "gvt1.com", "gstatic.com")
    external = [u for u in urls if u.startswith(("http:", "https:", "ws:", "wss:"))
                and not re.match(r"^[a-z]+://([^/]*\.)?(" + "|".join(map(re.escape, browser_own))
                                 + r")(:|/|$)", u)]
    assert not external, external


def test_report_command_per_session(tmp_path):
    logs = ROOT / "sample_logs"
    for name, expect in (("multi_position", "Calibration"),
                         ("static", "Allan deviation and noise parameters"),
                         ("flight", "Gain sweep (complementary)")):
        out = tmp_path / f"{name}.html"
        run_here("report", logs / f"{name}.mcap", "-o", out, "--summary", tmp_path / "s.csv")
        html = out.read_text()
        assert f"<h2>{expect}</h2>" in html and "<h2>Raw time series</h2>" in html
    csv = tmp_path / "flight.csv"
    run_here("report", logs / "flight.mcap", "-o", csv, "--method", "quaternion")
    assert csv.read_text().splitlines()[0].endswith("roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz")


def test_user_text_is_escaped(tmp_path):
    evil = tmp_path / "<script>alert(1)<!--.csv"
    rows = "\n".join(f"{i * 0.01:.2f},0,0,9.81,0,0,0" for i in range(500))
    evil.write_text("t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    out = tmp_path / "r.html"
    run_here("report", evil, "-o", out)
    html = out.read_text()
    assert "<script>alert" not in html and "&lt;script&gt;alert(1)&lt;!--" in html


def test_report_shows_an_attitude_csv_from_fuse(tmp_path, flight_session):
    """fuse -o writes the attitude CSV, report --attitude reads it back (one module owns the
    format): the report's per-sample quaternions are the fused ones."""
    from imucal.io.attitude_csv import read_attitude_csv
    from imucal.io.imu_csv import read_reference_csv

    att = tmp_path / "att.csv"
    run_here("fuse", flight_session, "--method", "complementary", "-o", att)
    out = tmp_path / "r.csv"
    run_here("report", flight_session, "--attitude", att, "-o", out)
    _, q_att = read_attitude_csv(att)
    _, q_rep = read_reference_csv(out)
    assert np.allclose(q_rep, q_att, atol=1e-6)  # t is written to the µs: slerp between
    short = tmp_path / "short.csv"
    short.write_text("\n".join(att.read_text().splitlines()[:50]) + "\n")
    proc = run_here("report", flight_session, "--attitude", short, "-o", out, check=False)
    assert proc.returncode == 2 and "do not cover" in proc.stderr
    # the spans and the fix (session 6 T6-9): 49 rows
    t_short = read_attitude_csv(short)[0][-1]
    assert f"covers 0.0 … {t_short:.1f} s of 0 … 30.0 s; write it with `imucal fuse " \
        f"{flight_session} -o {short}`" in proc.stderr, proc.stderr


def test_report_attitude_of_another_recording_is_warned(tmp_path, flight_session,
                                                        multi_session):
    """Session 6 T6-9: report --attitude showed another recording's attitude as this one's
    without a word. The reference's gravity-at-rest check (docs/conventions.md §3.2) runs on
    it, warned beyond 4°: its own attitude passes (its vertical agrees with the accelerometer's
    within 2.5° at rest); a multi-position recording's is warned, by the angle between the two
    recordings' true verticals at this one's rests (simulator truth). (Two recordings resting
    in the same pose cannot be told apart this way.) Without a reference the caption names
    only what is drawn."""
    import imucal
    from imucal.algo import quaternion as quat
    from imucal.analysis.fuse import quasi_static, reference_on

    att = tmp_path / "other_att.csv"
    run_here("fuse", multi_session, "--method", "quaternion", "-o", att)
    own = tmp_path / "own_att.csv"
    run_here("fuse", flight_session, "--method", "complementary", "-o", own)
    out = tmp_path / "r.csv"
    proc = run_here("report", flight_session, "--attitude", own, "-o", out)
    assert "vertical disagrees" not in proc.stderr, proc.stderr
    proc = run_here("report", flight_session, "--attitude", att, "-o", out)
    m = re.search(r"other_att\.csv: its vertical disagrees with the accelerometer's gravity by "
                  r"(\d+)° at rest .*: an attitude of another recording", proc.stderr)
    assert m, proc.stderr
    a, b = imucal.load(flight_session), imucal.load(multi_session)
    rest = quasi_static(a)
    up = [quat.rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
          for q in (a.truth_q, reference_on(a, b.t, b.truth_q))]
    true_deg = np.degrees(np.median(np.arccos(np.clip(np.sum(up[0] * up[1], 1), -1, 1))[rest]))
    assert true_deg > 20 and abs(int(m.group(1)) - true_deg) < 3.0, (m.group(1), true_deg)
    csv = tmp_path / "no_truth.csv"
    run_here("export", flight_session, "-o", csv)
    html = tmp_path / "r.html"
    run_here("report", csv, "--attitude", own, "-o", html)
    text = html.read_text()
    assert "Roll, pitch, yaw (deg)." in text and "dashed: reference" not in text


def test_report_decodes_the_session_once(tmp_path, monkeypatch, multi_session):
    from typer.testing import CliRunner

    import imucal.analysis.info
    import imucal.io.load
    from imucal.cli import app
    from imucal.session import reader

    calls = []

    def counting(*args, **kw):
        calls.append(args[0])
        return reader.read_session(*args, **kw)

    monkeypatch.setattr(imucal.io.load, "read_session", counting)
    monkeypatch.setattr(imucal.analysis.info, "read_session", counting)
    out = tmp_path / "r.csv"
    result = CliRunner().invoke(app, ["report", str(multi_session), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert len(calls) == 1 and out.exists()


@pytest.mark.parametrize("name", ["static", "flight", "multi_position"])
def test_table_only_writes_the_same_table(tmp_path, name):
    """report -o x.csv without --summary analyses only what the per-sample table shows (no
    drift, temperature model or sweep): the same bytes as the table of the whole analysis."""
    from imucal.analysis.report_plan import analyse
    from imucal.io.load import load_imu
    from imucal.report.session_report import write_csv

    raw = load_imu(ROOT / "sample_logs" / f"{name}.mcap")
    whole = analyse(raw, q_true=raw.truth_q)
    table = analyse(raw, q_true=raw.truth_q, table_only=True)
    assert table.drift is None and table.tempcal is None and table.sweep is None
    # (a multi-position capture turns between its poses: 42 % of its 1 s windows move, as drift
    # warns, so no drift section; its calibration decides)
    assert (whole.drift is not None) == (name == "static")  # what the table did without
    assert bool(whole.fused) == (name == "flight") and bool(table.fused) == bool(whole.fused)
    write_csv(tmp_path / "whole.csv", whole)
    write_csv(tmp_path / "table.csv", table)
    assert (tmp_path / "table.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()


def test_report_carries_fuse_and_sweep_caveats(tmp_path):
    """Session 4, T7: the HTML and the summary CSV left out what fuse and sweep warn for the same
    method on the same data — on the shipped flight the complementary filter's small-angle form
    (14.2 % of the samples beyond 30°) and the sweep's best value at the grid's edge."""
    import csv as csvlib

    out, summary = tmp_path / "flight.html", tmp_path / "flight.summary.csv"
    run_here("report", ROOT / "sample_logs" / "flight.mcap", "-o", out, "--summary", summary)
    small = "14.2 % of the samples have roll or pitch beyond 30°"
    edge = "the best value is the grid&#x27;s first"
    html = out.read_text()
    assert html.count(small) >= 2 and edge in html  # under the attitude and the sweep
    rows = list(csvlib.DictReader(summary.open()))
    att = [r for r in rows if r["table"] == "attitude"]
    assert att and all(small in r["note"] for r in att), att
    sw = [r for r in rows if r["table"] == "sweep"]
    assert sw and all(small in r["note"] and "grid's first" in r["note"] for r in sw)
    assert not any(r["note"] for r in rows if r["table"] not in ("attitude", "sweep"))


def test_still_table_from_counts_is_the_whole_analysis_table(tmp_path, sim_dir, monkeypatch,
                                                              flight_session):
    """report -o x.csv of a session is written a block at a time (commands/report.
    _table_of_counts, issue 19 item 1): the bytes of the table of the whole analysis
    (analyse(table_only=True) of the loaded data), uncalibrated, with a calibration, and with
    a temperature model applied per sample — a still one from its counts (count tables), one
    that moves with its attitude block by block (report_table.table_blocks)."""
    from conftest import make_session

    import imucal.report.session_report as sr
    from imucal.analysis.report_plan import analyse
    from imucal.io.calibration_file import read_calibration
    from imucal.io.load import load_imu

    warm = make_session(sim_dir, "warm_report", scenario="warm-up", seed=4, duration_s=300.0)
    tcal = tmp_path / "t.json"
    run_here("tempcal", warm, "-o", tcal)
    cal = tmp_path / "c.json"
    cal.write_text(json.dumps({
        "format": "imucal-calibration/1", "model": "corrected = matrix @ (measured - bias)",
        "gravity": 9.81, "accel": {"bias": [0.2, -0.3, 0.5], "matrix": [
            [1.01, 0.0, 0.0], [0.004, 0.99, 0.0], [-0.003, 0.002, 1.02]]},
        "gyro": {"bias": [0.01, -0.02, 0.03], "matrix": [
            [0.98, 0.01, -0.02], [0.005, 1.01, 0.0], [0.0, -0.01, 1.0]]}}))
    streamed, moved = [], []
    monkeypatch.setattr(sr, "write_csv_of_counts",
                        lambda *a, _w=sr.write_csv_of_counts: streamed.append(1) or _w(*a))
    monkeypatch.setattr(sr, "write_table",
                        lambda *a, _w=sr.write_table: moved.append(a[5]) or _w(*a))
    for session, still in ((warm, True), (ROOT / "sample_logs" / "static.mcap", True),
                           (flight_session, False)):
        raw = load_imu(session)
        for c in (None, cal, tcal):
            out, expected = tmp_path / "r.csv", tmp_path / "whole.csv"
            out.unlink(missing_ok=True)
            before, before_moved = len(streamed), len(moved)
            run_here("report", session, "-o", out, *(["--calibration", c] if c else []))
            assert len(streamed) - before == int(still), (session, c)
            assert moved[before_moved:] == ([] if still else [True]), (session, c)
            content = analyse(raw, calibration=read_calibration(c) if c else None,
                              table_only=True)
            assert bool(content.fused) == (not still)
            sr.write_csv(expected, content)
            assert out.read_bytes() == expected.read_bytes(), (session, c)


@pytest.mark.parametrize("block,jit", [(7, ""), (1000, ""), (4369, ""), (613, "always")])
def test_moving_table_in_blocks_equals_the_whole_analysis(tmp_path, flight_session, monkeypatch,
                                                          block, jit):
    """The table of a recording that moves, a block of rows at a time (report_table.
    table_blocks: the complementary filter's state, the yaw's sum and its unwrap carried
    from block to block, the rows converted and calibrated per block), is the whole-array
    analysis' table (analyse(table_only=True), csv_columns) to the byte, with block edges
    that fall in the middle of manoeuvres, from the counts and from the decoded arrays,
    uncalibrated and calibrated; by the kernels' plain twins (no numba), and compiled
    (IMUCAL_JIT=always)."""
    import imucal.report.session_report as sr
    from imucal.analysis.report_plan import analyse
    from imucal.analysis.report_table import counts_rows, data_rows
    from imucal.io.calibration_file import read_calibration
    from imucal.io.load import load_session_counts, session_data

    if jit:
        monkeypatch.setenv("IMUCAL_JIT", jit)
    cal_path = tmp_path / "c.json"
    cal_path.write_text(json.dumps({
        "format": "imucal-calibration/1", "model": "corrected = matrix @ (measured - bias)",
        "gravity": 9.81, "accel": {"bias": [0.2, -0.3, 0.5], "matrix": [
            [1.01, 0.0, 0.0], [0.004, 0.99, 0.0], [-0.003, 0.002, 1.02]]},
        "gyro": {"bias": [0.01, -0.02, 0.03], "matrix": [
            [0.98, 0.01, -0.02], [0.005, 1.01, 0.0], [0.0, -0.01, 1.0]]}}))
    counts = load_session_counts(flight_session, keep_session=True)
    assert counts is not None
    raw = session_data(counts)
    edges = np.arange(block, raw.n, block)
    turning = np.linalg.norm(raw.gyro[edges], axis=1) > np.radians(20.0)
    assert turning.sum() >= min(3, len(edges)) // 2, "block edges in the middle of manoeuvres"
    for cal in (None, read_calibration(cal_path)):
        whole = analyse(raw, calibration=cal, table_only=True)
        assert whole.fused and whole.fused[0][0].method == "complementary"
        expected = tmp_path / "whole.csv"
        sr.write_csv(expected, whole)
        for name, rows in (("counts", counts_rows(counts, cal)), ("data", data_rows(raw, cal))):
            out = tmp_path / f"{name}.csv"
            sr.write_table(out, raw.t, rows, raw.rate_hz, True, True, block_rows=block)
            assert out.read_bytes() == expected.read_bytes(), (name, cal is not None)


def test_accel_part_decides_as_the_whole_calibration(flight_session):
    """report -o x.csv of a recording that moves tries the calibration analyse tries on the
    accelerometer alone first (calibrate.accel_part_refusal, the gyro not decoded): a
    recording it refuses there is refused with the same words by the whole calibration, and
    one that passes there (poses) is the one the whole calibration decides on."""
    from imucal.analysis.report_plan import try_calibrate, try_calibrate_accel
    from imucal.io.load import load_session_counts, session_data

    for path, refused in ((flight_session, True), (ROOT / "sample_logs" / "flight.mcap", True),
                          (ROOT / "sample_logs" / "multi_position.mcap", False),
                          (ROOT / "sample_logs" / "six_position.mcap", False)):
        counts = load_session_counts(path, keep_session=True)
        assert counts is not None
        probe = session_data(counts, gyro=False)
        assert np.isnan(probe.gyro).all() and probe.gyro.strides == (0, 0)  # nothing decoded
        passed, why = try_calibrate_accel(probe)
        found, note = try_calibrate(session_data(counts))
        assert passed == (not refused) and (found is None) == refused, path
        assert why == (note if refused else None), path


def test_report_decides_still_as_drift_does(tmp_path):
    """A vehicle vibrating on the ground (sample_appended_multiple.ulg: ≈ 19 Hz, gyro σ up to
    5.5 deg/s, 34 deg/s peak to peak) is quasi-static for the attitude's rest detector, which
    averages 50 ms first, but 78 % of its 1 s windows are above drift's noise floor: the report
    shows its attitude, not Allan/drift sections stamped "sensor moved"; a still recording
    (static.mcap, a still flight log) keeps them."""
    from imucal.analysis import report_plan as plan
    from imucal.analysis.drift import motion_warning
    from imucal.analysis.fuse import quasi_static
    from imucal.io.load import load_imu, load_session_counts
    from imucal.logs.common import SourceSelection

    logs = SHARED_DATA / "flight_logs"
    for path, still in ((logs / "sample_appended_multiple.ulg", False),
                        (logs / "sample_log_small.ulg", True),
                        (ROOT / "sample_logs" / "static.mcap", True)):
        raw = load_imu(path)
        assert quasi_static(raw, min_s=1.0).mean() >= plan.STILL_FRACTION  # the detector alone
        assert (motion_warning(raw) is None) == still
        assert (plan.still_fraction(raw, 1.0) >= plan.STILL_FRACTION) == still
        out = tmp_path / f"{path.stem}.html"
        run_here("report", path, "-o", out)
        html = out.read_text()
        assert ("<h2>Allan deviation and noise parameters</h2>" in html) == still, path
        assert ("<h2>Attitude (complementary)</h2>" in html) == (not still), path
        assert "sensor moved" not in html
    # report -o x.csv decides from a session's counts as from its data
    multi = ROOT / "sample_logs" / "multi_position.mcap"
    raw = load_imu(multi)
    counts = load_session_counts(multi, SourceSelection())
    assert counts is not None
    decided = plan.still_fraction(raw, float(quasi_static(raw, min_s=1.0).mean()))
    assert decided < plan.STILL_FRACTION <= quasi_static(raw, min_s=1.0).mean()
    assert plan.still_fraction_of_counts(counts) == decided


def test_report_accel_attitude_says_yaw_is_not_estimated(tmp_path, flight_session):
    """Session 6 T6-10 in the report: the accelerometer method's yaw is 0, not gyro-drifted."""
    html = tmp_path / "r.html"
    run_here("report", flight_session, "--method", "accel", "-o", html)
    text = html.read_text()
    assert "Yaw is not estimated (0): the accelerometer gives roll and pitch only." in text
    assert "Yaw comes from the gyro alone" not in text


@pytest.mark.parametrize("method", ["smoother", "quaternion", "vqf-offline"])
def test_report_own_attitude_of_the_sample_flight_is_not_warned(tmp_path, method):
    """Session 8 T8-14: `report sample_logs/flight.mcap --attitude` of the attitude `fuse`
    had just written from it warned 'an attitude of another recording?' (smoother 5°,
    quaternion 6°, vqf-offline 5°): the rests' 1 g check used 1 g itself, while the sample
    flight's uncalibrated accelerometer reads 1.106 g at rest on the ground — 89 % of the
    ground rests were left out and the hovers (specific force tilted off the vertical by the
    thrust) decided; its own truth read 4.6° off. On the recording's own 1 g the truth reads
    2.5° off the accelerometer and these attitudes under 2.5° (conventions §3.5)."""
    from imucal.analysis.fuse import attitude_on, quasi_static, reference_on
    from imucal.analysis.reference_check import vertical_disagreement
    from imucal.io.attitude_csv import read_attitude_csv
    from imucal.io.load import load_imu

    flight = ROOT / "sample_logs" / "flight.mcap"
    d = load_imu(flight)
    rest = quasi_static(d)
    found = vertical_disagreement(d.accel, reference_on(d), rest)
    assert found is not None and 2.0 < found[0] < 2.8, found  # 4.62° against 1 g itself
    att = tmp_path / "att.csv"
    run_here("fuse", flight, "--method", method, "-o", att)
    found = vertical_disagreement(d.accel, attitude_on(d, *read_attitude_csv(att), "a").q, rest)
    assert found is not None and found[0] < 2.5, found
    proc = run_here("report", flight, "--attitude", att, "-o", tmp_path / "r.csv")
    assert "vertical disagrees" not in proc.stderr, proc.stderr


def test_report_calibrates_with_the_local_gravity_given(tmp_path, multi_session):
    """Session 8 T8-17: report's calibration section always used the 45° default g
    (9.80620 m/s²), 0.11 % off the calibration `imucal calibrate --gravity 9.81744` makes.
    report --gravity/--latitude/--height: its summary's scale factors are calibrate's with the
    same g, and the default's in g's ratio (a scale is inversely proportional to g); the HTML
    names g and its source; a bad value is refused before the input is read."""
    import csv

    def scales(path):
        rows = list(csv.DictReader(path.open()))
        return np.array([float(r["value"]) for r in rows if r["name"] == "accel_scale"])

    from imucal.algo.gravity import normal_gravity

    got = {}
    for args in ((), ("--gravity", "9.81744"), ("--latitude", "50.45", "--height", "120")):
        summary = tmp_path / "s.csv"
        run_here("report", multi_session, "-o", tmp_path / "r.html", "--summary", summary,
                 *args, "--force")
        got[args[:1]] = scales(summary)
        assert len(got[args[:1]]) == 3
    html = (tmp_path / "r.html").read_text()
    assert "g: normal gravity at 50.45° latitude, 120 m" in html
    g_lat = normal_gravity(50.45, 120.0)
    g0 = normal_gravity(45.0, 0.0)
    # the file's scale is the reading per true value: inversely proportional to g
    assert np.allclose(got[()] / got[("--gravity",)], 9.81744 / g0, rtol=1e-6, atol=0)
    assert np.allclose(got[()] / got[("--latitude",)], g_lat / g0, rtol=1e-6, atol=0)
    cal = json.loads(run_here("calibrate", multi_session, "--gravity", "9.81744",
                              "--json").stdout)
    assert np.allclose(got[("--gravity",)], cal["accel"]["scale"], rtol=1e-9, atol=0)
    proc = run_here("report", multi_session, "-o", tmp_path / "x.html", "--gravity", "981",
                    check=False)
    assert proc.returncode == 2 and "--gravity 981" in proc.stderr
    proc = run_here("report", multi_session, "-o", tmp_path / "x.html", "--height", "100",
                    check=False)
    assert proc.returncode == 2 and "--height goes with --latitude" in proc.stderr
