"""A device that restarts mid-recording (a brown-out, its reset button): its counter and its clock
begin again at 0 while the host's log time goes on. The reader keeps every sample, the restart is
a segment boundary (the later run timed on from the host's clock, no dropped samples), warned in
one line, listed by ``info``, kept by ``repair``; chunks swapped around a restart are still put
back in order (docs/session-format.md, "A device that restarts")."""

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import make_session, run_here
from fakes import TextPort, chunk_spans
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imucal.device.capture import Recorder
from imucal.device.sources import Chunk, SerialTextSource
from imucal.io.load import load_imu, load_imu_and_session, load_session_counts
from imucal.session.model import SensorConfig, Truth
from imucal.session.reader import read_session, read_session_reference
from imucal.session.writer import _SAMPLE_COLUMNS, SessionWriter, _block_length, write_session

T0 = 1_700_000_000_000_000_000
RATE = 100.0


def restarted(n: int, starts: list[int], off_s: list[float], boot_us: int = 5):
    """Counters, device times (µs) and host log times (ns) of a 100 Hz recording whose device
    restarted at rows ``starts``, each after ``off_s`` seconds off (the host's clock goes on)."""
    run = np.zeros(n, int)
    for s in starts:
        run[s:] += 1
    edges = [0, *starts, n]
    k = np.concatenate([np.arange(b - a) for a, b in zip(edges[:-1], edges[1:], strict=True)])
    counter = k.astype(np.uint32)
    dev = (k * 10_000 + boot_us).astype(np.uint64)
    extra = np.concatenate([[0.0], np.cumsum(off_s)])[run]
    log = (T0 + np.arange(n) * 10_000_000 + (extra * 1e9).astype(np.int64)).astype(np.uint64)
    return counter, dev, log


def write(path: Path, counter, dev, log, layout: str, chunk_samples: int = 400,
          truth: bool = False) -> np.ndarray:
    rng = np.random.default_rng(1)
    raw = rng.integers(-100, 100, (len(counter), 7)).astype(np.int16)
    raw[:, 2] += 16384
    w = SessionWriter(path, SensorConfig(source="serial", rate_hz=RATE), layout=layout,
                      chunk_samples=chunk_samples, with_truth=truth)
    w.write_samples(raw, counter, dev, log)
    if truth:
        q = np.zeros((len(counter), 4))
        q[:, 0] = np.arange(len(counter))  # each truth row names its sample
        w.write_truth(counter, q, np.zeros((len(counter), 3)), log)
    w.close()
    return raw


def read_warned(path: Path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = read_session(path)
    return s, [str(w.message) for w in caught]


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_the_leads_reproduction_keeps_every_sample(tmp_path, layout):
    # 6,000 samples at 100 Hz, the board restarting at sample 3,500 after 2 s off: before, 1,000
    # samples loaded with a damage warning (R6-1's reorder), and before that ~2³² dropped
    counter, dev, log = restarted(6000, [3500], [2.0])
    path = tmp_path / "r.mcap"
    raw = write(path, counter, dev, log, layout, chunk_samples=4096)
    s, warned = read_warned(path)
    assert s.samples == 6000 and s.restarts == [3500] and not s.truncated
    assert np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.dropped == 0
    assert len(warned) == 1 and "\n" not in warned[0]
    assert "restarted once" in warned[0] and "sample 3,500" in warned[0]
    assert "every sample kept" in warned[0] and "steps back or repeats" not in warned[0]
    data = load_imu(path)
    assert data.n == 6000 and data.dropped == 0 and np.all(np.diff(data.t) > 0)
    assert data.t[3499] == pytest.approx(34.99, abs=1e-9)
    assert data.t[3500] - data.t[3499] == pytest.approx(2.01, abs=1e-6)  # the host's gap
    assert data.rate_hz == pytest.approx(RATE, rel=1e-9)
    assert [(g.start, g.stop) for g in data.segments()] == [(0, 3500), (3500, 6000)]
    counts = load_session_counts(path)
    assert counts is not None and np.array_equal(counts.t, data.t)  # export's time base


def test_several_restarts_and_one_in_the_first_chunk(tmp_path):
    starts = [30, 1000, 1001, 2500]  # the first within the first chunk; a run of one sample
    counter, dev, log = restarted(4000, starts, [0.7, 1.2, 0.4, 3.0])
    path = tmp_path / "many.mcap"
    raw = write(path, counter, dev, log, "blocks")
    s, warned = read_warned(path)
    assert s.restarts == starts and np.array_equal(s.raw, raw) and s.dropped == 0
    assert len(warned) == 1 and "restarted 4 times" in warned[0] and "1 more" in warned[0]
    data = load_imu(path)
    gaps = np.diff(data.t)[np.array(starts) - 1]
    # each gap the host's: off time plus one period (a run of one sample has no period of its
    # own: the run before's)
    assert gaps == pytest.approx([0.71, 1.21, 0.41, 3.01], abs=1e-6)
    assert np.all(np.diff(data.t) > 0) and data.dropped == 0
    info = json.loads(run_here("info", path, "--json").stdout)
    assert info["restart_count"] == 4 and info["dropped"] == 0 and info["samples"] == 4000
    assert [r["index"] for r in info["restarts"]] == starts
    assert [r["gap_s"] for r in info["restarts"]] == pytest.approx([0.71, 1.21, 0.41, 3.01],
                                                                   abs=1e-6)
    assert "gap_count" in info and info["gap_count"] == 0  # the old keys kept
    text = run_here("info", path).stdout
    assert "restarted 4 times" in text and "sample 2500" in text


def test_dropped_samples_inside_a_run_still_count(tmp_path):
    counter, dev, log = restarted(3000, [1500], [1.0])
    keep = np.ones(3000, bool)
    keep[[100, 101, 2000]] = False  # two lost in the first run, one in the second
    path = tmp_path / "lossy.mcap"
    write(path, counter[keep], dev[keep], log[keep], "blocks")
    data = load_imu(path)
    assert data.dropped == 3 and data.restarts.tolist() == [1498]
    assert [(int(i), int(m)) for i, m in data.gaps] == [(100, 2), (1998, 1)]
    assert len(data.segments()) == 4


@pytest.mark.parametrize("layout", ["blocks", "samples"])
@pytest.mark.parametrize("swap", [(1, 2), (3, 4), (4, 6)], ids=["before", "across", "after"])
def test_a_restart_with_swapped_chunks(tmp_path, layout, swap):
    # 400-sample chunks, the device restarting at row 1400 (inside chunk 3): chunks swapped
    # before it, across it and after it are put back in order, the restart kept
    counter, dev, log = restarted(3000, [1400], [1.5])
    path = tmp_path / "w.mcap"
    raw = write(path, counter, dev, log, layout, truth=True)
    head, spans, tail = chunk_spans(path.read_bytes())
    assert len(spans) > 12  # the samples' chunks first (8 or 9), then the truth's
    a, b = swap
    spans[a], spans[b] = spans[b], spans[a]
    bad = tmp_path / "swapped.mcap"
    bad.write_bytes(head + b"".join(spans) + tail)
    s, warned = read_warned(bad)
    assert np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.restarts == [1400] and s.dropped == 0
    assert s.truth is not None and s.truth.restarts == [1400]
    assert np.array_equal(s.truth.q[:, 0], np.arange(3000))
    assert any("restarted once" in w for w in warned)
    assert any("out of counter order" in w for w in warned) == s.truncated
    data = load_imu(bad)
    assert np.all(np.diff(data.t) > 0) and data.dropped == 0
    assert np.array_equal(data.truth_q[:, 0], np.arange(3000))  # each sample its own truth


def test_a_duplicated_chunk_after_a_restart_is_dropped(tmp_path):
    counter, dev, log = restarted(3000, [1400], [1.5])
    path = tmp_path / "w.mcap"
    raw = write(path, counter, dev, log, "blocks")
    head, spans, tail = chunk_spans(path.read_bytes())
    spans = [*spans[:5], spans[1], *spans[5:]]  # run 1's second chunk again, inside run 2
    bad = tmp_path / "dup.mcap"
    bad.write_bytes(head + b"".join(spans) + tail)
    s, warned = read_warned(bad)
    assert np.array_equal(s.raw, raw) and s.restarts == [1400] and s.truncated
    assert any("repeated exactly (dropped)" in w for w in warned)


@pytest.mark.parametrize("layout", ["blocks", "samples"])
def test_repair_keeps_the_restart(tmp_path, layout):
    counter, dev, log = restarted(3000, [1400, 2100], [1.5, 0.25])
    path = tmp_path / "w.mcap"
    raw = write(path, counter, dev, log, "blocks", truth=True)
    out = tmp_path / "fixed.mcap"
    run_here("repair", path, "-o", out, "--layout", layout)
    s, warned = read_warned(out)
    assert s.restarts == [1400, 2100] and np.array_equal(s.raw, raw)
    assert np.array_equal(s.log_time_ns, log) and s.truth is not None
    assert s.truth.restarts == [1400, 2100]
    assert np.array_equal(s.truth.q[:, 0], np.arange(3000))
    assert np.array_equal(load_imu(out).t, load_imu(path).t)


def splice(src: Path, out: Path, gap_out: Path, cuts: list[tuple[float, float]]) -> list[int]:
    """A simulated session whose device was off for ``off`` s at each ``at`` s of ``cuts``:
    ``out`` with a restart after each (counter from 0, device clock from 1.5 s at boot), and
    ``gap_out`` the same samples with the off time as dropped samples."""
    s = read_session(src)
    n, rate = s.samples, s.config.rate_hz
    keep = np.ones(n, bool)
    run = np.zeros(n, int)
    for j, (at, off) in enumerate(cuts):
        k = int(at * rate)
        keep[k:k + int(off * rate)] = False
        run[k + int(off * rate):] = j + 1
    idx = np.searchsorted(s.counter, s.truth.counter)
    tk = keep[idx]
    truth = Truth(s.truth.counter[tk], s.truth.q[tk], s.truth.omega[tk])
    gap = replace(s, raw=s.raw[keep], counter=s.counter[keep], log_time_ns=s.log_time_ns[keep],
                  device_time_us=s.device_time_us[keep], truth=truth)
    write_session(gap_out, gap)
    counter, dev = s.counter.astype(np.int64), s.device_time_us.astype(np.int64)
    for j in range(1, len(cuts) + 1):
        first = int(np.argmax(run == j))
        counter[first:] -= counter[first]
        dev[first:] += 1_500_000 - dev[first]
    restarts = (np.flatnonzero(np.diff(run[keep]) > 0) + 1).tolist()
    truth_restarts = (np.flatnonzero(np.diff(run[idx][tk]) > 0) + 1).tolist()
    poses = [replace(p, start_counter=int(counter[p.start_counter]),
                     stop_counter=int(counter[p.stop_counter]),
                     log_time_ns=int(s.log_time_ns[p.stop_counter])) for p in s.poses
             if keep[p.start_counter] and keep[p.stop_counter]]
    r = replace(gap, counter=counter[keep].astype(np.uint32), poses=poses,
                device_time_us=dev[keep].astype(np.uint64), restarts=restarts,
                truth=Truth(counter[idx][tk].astype(np.uint32), truth.q, truth.omega,
                            restarts=truth_restarts))
    write_session(out, r)
    return restarts


def test_downstream_commands_see_a_restart_as_a_gap(sim_dir, tmp_path):
    # a simulated flight whose board was off 1.5 s at 12 s: every command gives what it gives
    # for the same samples with the off time as a gap of dropped samples — but none dropped
    src = make_session(sim_dir, "restart_flight", scenario="flight", seed=3, duration_s=25.0)
    rs, gap = tmp_path / "rs.mcap", tmp_path / "gap.mcap"
    assert splice(src, rs, gap, [(12.0, 1.5)]) == [2400]
    a, b = load_imu(rs), load_imu(gap)
    assert a.n == b.n and a.dropped == 0 and b.dropped == 300
    assert np.allclose(a.t, b.t, atol=2e-3) and np.all(np.diff(a.t) > 0)
    assert np.array_equal(a.truth_q, b.truth_q)
    assert [(g.start, g.stop) for g in a.segments()] == [(g.start, g.stop) for g in b.segments()]
    for method in ("quaternion", "smoother"):
        fa = json.loads(run_here("fuse", rs, "--method", method, "--json").stdout)
        fb = json.loads(run_here("fuse", gap, "--method", method, "--json").stdout)
        assert fa["inclination_rmse_deg"] == pytest.approx(fb["inclination_rmse_deg"], rel=1e-3)
        assert any("run in 2 pieces" in n for n in fa["notes"])  # not integrated across it
        assert any("restarted once" in w for w in fa["warnings"])
        assert not any("dropped samples" in n for n in fa["notes"])
    csv = tmp_path / "rs.csv"
    run_here("export", rs, "-o", csv)
    t = np.loadtxt(csv, delimiter=",", skiprows=1, usecols=0)
    assert len(t) == a.n and np.all(np.diff(t) > 0)


def test_drift_and_calibrate_across_a_restart(sim_dir, tmp_path):
    src = make_session(sim_dir, "restart_static", scenario="static", seed=2, duration_s=60.0,
                       rate_hz=100.0)
    rs, gap = tmp_path / "rs.mcap", tmp_path / "gap.mcap"
    splice(src, rs, gap, [(20.0, 2.0), (40.0, 1.0)])
    da = json.loads(run_here("drift", rs, "--json").stdout)
    db = json.loads(run_here("drift", gap, "--json").stdout)
    assert da["dropped"] == 0 and db["dropped"] == 300 and da["segments"] == db["segments"] == 3
    for sensor in ("gyro", "accel"):
        for x, y in zip(da[sensor]["noise_density"], db[sensor]["noise_density"], strict=True):
            assert x == pytest.approx(y, rel=1e-4)
    src = make_session(sim_dir, "restart_multi", scenario="multi-position", seed=3, poses=14,
                       samples_per_pose=300)
    rs, gap = tmp_path / "mrs.mcap", tmp_path / "mgap.mcap"
    s = read_session(src)
    mid = s.poses[7].start_counter / s.config.rate_hz - 0.5  # between two poses
    splice(src, rs, gap, [(mid, 0.3)])
    assert len(read_session(rs).poses) == len(read_session(gap).poses)
    ca = json.loads(run_here("calibrate", rs, "--json", "-o", tmp_path / "a.json").stdout)
    cb = json.loads(run_here("calibrate", gap, "--json", "-o", tmp_path / "b.json").stdout)
    assert ca["accel"]["bias"] == pytest.approx(cb["accel"]["bias"], abs=1e-6)
    assert ca["gyro"]["bias"] == pytest.approx(cb["gyro"]["bias"], abs=1e-6)


def test_blocks_end_where_an_offset_would_step_back(tmp_path):
    # the block layout keeps device and log times as a base plus uint32 offsets: a block must
    # end before a time steps back below its base (the device clock at a restart; the host's
    # clock set back); revision 3 keeps the counter as a base plus uint16 offsets (modulo 2³²),
    # so a block ends where the counter steps back or jumps by more than 65,535
    n = 3000
    counter = np.arange(n, dtype=np.uint32)
    dev = (np.arange(n) * 10_000 + 5).astype(np.uint64)
    log = (T0 + np.arange(n) * 10_000_000).astype(np.uint64)
    counter[1000:] -= 1000  # the counter alone back
    dev[1700:] -= dev[1700] - 3  # the device clock back
    log[2300:] -= np.uint64(5_000_000_000)  # the host's clock set back 5 s
    path = tmp_path / "b.mcap"
    raw = write(path, counter, dev, log, "blocks", chunk_samples=4096)
    ref = read_session_reference(path)
    assert np.array_equal(ref["raw"], raw) and np.array_equal(ref["counter"], counter)
    assert np.array_equal(ref["device_time_us"], dev) and np.array_equal(ref["log_time"], log)
    rows = np.zeros(n, _SAMPLE_COLUMNS)
    rows["counter"], rows["device_time_us"], rows["log_time"] = counter, dev, log
    # the counter back at 1000: revision 3 keeps it as a base plus uint16 offsets, so the block
    # ends there; revision 2 kept it whole (no cut)
    assert _block_length(rows[900:1300]) == 100
    assert _block_length(rows[900:1300], revision=2) == 400
    jump = rows[:300].copy()
    jump["counter"][299] = 65_535  # 65,535 after the first (dropped samples): still fits
    assert _block_length(jump) == 300
    jump["counter"][299] = 65_536  # 65,536 after the first: a new block
    assert _block_length(jump) == 299
    wrap = rows[:300].copy()
    wrap["counter"] += np.uint32((1 << 32) - 100)  # the counter wraps 100 samples in: no cut
    assert _block_length(wrap) == 300
    assert _block_length(rows[1600:1900]) == 100  # the device clock back at 1700
    assert _block_length(rows[2200:2400]) == 100  # the host's clock back at 2300


class _Source:
    config = SensorConfig(source="serial", rate_hz=RATE)


def test_capture_keeps_a_restarted_devices_samples(tmp_path):
    # the recorder used to drop every sample whose counter did not move forward as a frame the
    # link duplicated: a restarted device's first 3,500 samples were lost
    counter, dev, log = restarted(6000, [3500], [2.0], boot_us=1_500_000)
    rng = np.random.default_rng(2)
    raw = rng.integers(-50, 50, (6000, 7)).astype(np.int16)
    raw[:, 2] += 16384
    path = tmp_path / "cap.mcap"
    rec = Recorder(path, _Source.config)
    order = list(range(0, 6000, 50))
    for a in order:
        rows = list(range(a, a + 50))
        if a == 2000:
            rows = [*rows[:10], rows[9], *rows[10:]]  # the link repeats a frame
        rows = np.array(rows)
        rec.add(Chunk(raw[rows], counter[rows], dev[rows], log[rows]))
    rec.close()
    assert rec.stats.samples == 6000 and rec.stats.dropped == 0 and rec.stats.restarts == 1
    assert rec.stats.device_s == pytest.approx(34.99 + 24.99, abs=1e-6)
    assert any("restarted" in e for e in rec.stats.events)
    assert any("duplicated frames" in e for e in rec.stats.events)
    s = read_session(path, warn=False)
    assert s.samples == 6000 and s.restarts == [3500] and np.array_equal(s.raw, raw)
    data, _ = load_imu_and_session(path)
    assert data.dropped == 0 and np.all(np.diff(data.t) > 0)


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_restarts_with_chunks_in_any_order(tmp_path_factory, data):
    # the chunks of a recording with one or two restarts permuted, one maybe written twice: the
    # samples come back as written, the restarts where they were
    layout = data.draw(st.sampled_from(["blocks", "samples"]), label="layout")
    starts = sorted(data.draw(st.sets(st.integers(1, 2399), min_size=1, max_size=2),
                              label="restarts"))
    counter, dev, log = restarted(2400, starts, [0.5 + i for i in range(len(starts))])
    d = tmp_path_factory.mktemp("any")
    path = d / "w.mcap"
    raw = write(path, counter, dev, log, layout)
    head, spans, tail = chunk_spans(path.read_bytes())
    order = data.draw(st.permutations(range(len(spans))), label="order")
    spans = [spans[i] for i in order]
    if data.draw(st.booleans(), label="repeat"):
        i = data.draw(st.integers(0, len(spans) - 1), label="which")
        spans.insert(data.draw(st.integers(0, len(spans)), label="where"), spans[i])
    bad = d / "bad.mcap"
    bad.write_bytes(head + b"".join(spans) + tail)
    s, warned = read_warned(bad)
    assert np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.restarts == starts and s.dropped == 0
    assert sum("restarted" in w for w in warned) == 1


def merged(paths: list[Path], out: Path) -> None:
    """The messages, schemas, channels and metadata of the session files ``paths`` in one file
    written by the ``mcap`` library (as ``mcap merge`` does)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(out, "wb") as f:
        w = Writer(f)
        w.start("ros2", "merge")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        names: set[str] = set()
        for p in paths:
            with open(p, "rb") as g:
                r = make_reader(g)
                for m in r.iter_metadata():
                    if m.name not in names:
                        names.add(m.name)
                        w.add_metadata(m.name, dict(m.metadata))
            with open(p, "rb") as g:
                for schema, channel, msg in make_reader(g).iter_messages(log_time_order=False):
                    if schema is not None and schema.name not in schemas:
                        schemas[schema.name] = w.register_schema(schema.name, schema.encoding,
                                                                 schema.data)
                    if channel.topic not in channels:
                        channels[channel.topic] = w.register_channel(
                            channel.topic, channel.message_encoding,
                            schemas[schema.name] if schema is not None else 0)
                    w.add_message(channels[channel.topic], msg.log_time, msg.data,
                                  msg.publish_time, msg.sequence)
        w.finish()


def test_both_layouts_in_one_file_are_both_read(tmp_path):
    # finding R6-5: an /imu/raw part and an /imu/raw_block part were read from one channel only,
    # half the samples silently gone ("dropped 0")
    n = 4000
    counter = np.arange(n, dtype=np.uint32)
    dev = (np.arange(n) * 10_000 + 5).astype(np.uint64)
    log = (T0 + np.arange(n) * 10_000_000).astype(np.uint64)
    rng = np.random.default_rng(3)
    raw = rng.integers(-500, 500, (n, 7)).astype(np.int16)

    def part(name: str, rows: slice, layout: str, values: np.ndarray = raw) -> Path:
        p = tmp_path / name
        w = SessionWriter(p, SensorConfig(source="serial", rate_hz=RATE), layout=layout)
        w.write_samples(values[rows], counter[rows], dev[rows], log[rows])
        w.close()
        return p

    old, new = part("old.mcap", slice(0, 2000), "samples"), part("new.mcap", slice(2000, n),
                                                                   "blocks")
    half = tmp_path / "half.mcap"
    merged([old, new], half)
    s, warned = read_warned(half)
    assert s.samples == n and np.array_equal(s.raw, raw) and np.array_equal(s.counter, counter)
    assert s.dropped == 0 and not s.truncated and not s.restarts
    assert any("both layouts' samples" in w and "/imu/raw 2,000" in w for w in warned)
    # the same samples in both layouts: each read once
    both = tmp_path / "both.mcap"
    merged([part("all_s.mcap", slice(0, n), "samples"), part("all_b.mcap", slice(0, n),
                                                             "blocks")], both)
    s, warned = read_warned(both)
    assert s.samples == n and np.array_equal(s.raw, raw)
    assert any("4,000 samples are in both layouts (each read once)" in w for w in warned)
    # two parts that disagree on a sample are refused in one line
    other = raw.copy()
    other[100, 0] += 1
    clash = tmp_path / "clash.mcap"
    merged([part("a.mcap", slice(0, n), "samples"), part("b.mcap", slice(0, n), "blocks",
                                                          other)], clash)
    proc = run_here("info", clash, check=False)
    assert proc.returncode == 2 and "disagree" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # an old and a new recording, each from counter 0 (the new one logged later): a restart
    later = tmp_path / "later.mcap"
    w = SessionWriter(later, SensorConfig(source="serial", rate_hz=RATE), layout="blocks")
    w.write_samples(raw[:1000], counter[:1000], dev[:1000], log[:1000] + np.uint64(60 * 10**9))
    w.close()
    two = tmp_path / "two.mcap"
    merged([part("first.mcap", slice(0, 2000), "samples"), later], two)
    s, warned = read_warned(two)
    assert s.samples == 3000 and s.restarts == [2000] and s.dropped == 0
    data = load_imu(two)
    assert data.t[2000] - data.t[1999] == pytest.approx(40.01, abs=1e-6)


def test_a_lost_first_chunk_counts_its_own_dropouts(tmp_path):
    # finding R6-8: the first block chunk lost in a recording with device dropouts: `dropped`
    # left out the dropouts inside it (the sequence counts the samples written before the first
    # sound one, the counter counts what the device took): now the writer's imucal.counter
    # record gives the counter's start
    n = 5000
    keep = np.ones(n, bool)
    keep[[50, 51, 52, 300]] = False  # 4 dropouts in the first chunk
    keep[[3000, 3001]] = False  # 2 later
    counter = np.arange(n, dtype=np.uint32)[keep]
    dev = (np.arange(n) * 10_000 + 5).astype(np.uint64)[keep]
    log = (T0 + np.arange(n) * 10_000_000).astype(np.uint64)[keep]
    path = tmp_path / "d.mcap"
    write(path, counter, dev, log, "blocks")
    assert read_session(path).metadata["imucal.counter"]["first"] == "0"
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    first = chunks[0]
    data = bytearray(path.read_bytes())
    data[first.chunk_start_offset + first.chunk_length // 2] ^= 0x20
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    s, _ = read_warned(bad)
    lost = len(counter) - s.samples
    assert lost > 300 and s.dropped == 6 + lost  # every sample the device took, none written
    assert s.lost_before == int(s.counter[0])
    fixed = tmp_path / "fixed.mcap"
    run_here("repair", bad, "-o", fixed)
    c = read_session(fixed, warn=False)
    assert c.dropped == s.dropped and c.lost_before == s.lost_before


def _record_text(lines: list[str], path: Path):
    """A text sketch's ``lines`` recorded as capture records them: (source, recorder)."""
    src = SerialTextSource(TextPort("".join(lines).encode()), 115200, 2, 250, 100.0)
    rec = Recorder(path, src.config)
    while src.ser.in_waiting:
        ch = src.read(0.0)
        if ch is not None:
            rec.add(ch)
    tail = src.flush()
    if tail is not None:
        rec.add(tail)
    rec.close()
    return src, rec


def test_a_text_sketch_that_restarts_keeps_its_lines(tmp_path):
    # an Arduino sketch printing its own sample number first, reset mid-capture: the number
    # begins again; the source refused every line after it (a sequence going back), now the
    # lines are a new run — a single garbled number (not followed by its successor) is still
    # refused
    rng = np.random.default_rng(4)
    raw = rng.integers(-300, 300, (500, 7))
    raw[:, 2] += 16384
    seqs = [*range(300), *range(200)]
    lines = [f"{q}\t" + "\t".join(str(int(v)) for v in (*r[0:3], *r[4:7], 2000)) + "\r\n"
             for q, r in zip(seqs, raw, strict=True)]
    lines.insert(150, "7\t" + lines[150].split("\t", 1)[1])  # one garbled sample number
    path = tmp_path / "text.mcap"
    src, rec = _record_text(lines, path)
    assert rec.stats.samples == 500 and rec.stats.restarts == 1
    assert src.bad_lines == 1  # the garbled one
    s = read_session(path, warn=False)
    assert s.samples == 500 and s.restarts == [300] and s.dropped == 0
    assert s.counter.tolist() == seqs and np.array_equal(s.raw[:, [0, 1, 2, 4, 5, 6]],
                                                         raw[:, [0, 1, 2, 4, 5, 6]])
    data = load_imu(path)
    assert np.all(np.diff(data.t) > 0) and data.dropped == 0


def test_replay_plays_a_restart_on_the_joined_clock(tmp_path):
    # the live replay's time axis and schedule: the device clock begins again at a restart, so
    # the replay takes the runs joined on the host's clock (a 0.2 s gap, then on)
    from imucal.live.replay import replay

    counter, dev, log = restarted(300, [200], [0.2])
    path = tmp_path / "r.mcap"
    write(path, counter, dev, log, "blocks")
    s = read_session(path, warn=False)
    got: list[np.ndarray] = []
    filter_t: list[np.ndarray] = []

    class View:
        def offer(self, part, st, time_ns, truth_q=None, t_s=None) -> None:
            got.append(np.asarray(time_ns))
            filter_t.append(np.asarray(t_s))

    st = replay(s, View(), speed=100.0)
    t = (np.concatenate(got) - int(log[0])) * 1e-9
    assert st.samples == 300 and st.dropped == 0 and np.all(np.diff(t) > 0)
    assert t == pytest.approx(load_imu(path).t, abs=1e-6)
    # the live attitude runs on fuse's time base across the restart too (live/replay.py)
    assert np.concatenate(filter_t) == pytest.approx(load_imu(path).t, abs=1e-6)


@pytest.mark.parametrize("jump", [2, 80, 8000])
def test_a_text_sketchs_sample_number_garbled_ahead_is_one_bad_line(tmp_path, jump):
    """Finding T7-11: one garbled high digit of the sample number (seq + 8000, the lines around
    it right) was taken as 8000 lost samples and every later line refused. A number that jumps
    ahead and is followed by the old numbering is a corrupt line; a jump the next line continues
    from is lines lost."""
    rng = np.random.default_rng(11)
    raw = rng.integers(-2000, 2000, (600, 7)).astype(np.int16)
    seqs = list(range(600))
    lost = set(range(400, 430))  # 30 lines really lost later on
    lines = [f"{q}\t" + "\t".join(str(int(v)) for v in (*r[0:3], *r[4:7], 2000)) + "\r\n"
             for q, r in zip(seqs, raw, strict=True) if q not in lost]
    lines[200] = f"{200 + jump}\t" + lines[200].split("\t", 1)[1]  # sample 200's number garbled
    path = tmp_path / "text.mcap"
    src, rec = _record_text(lines, path)
    s = read_session(path, warn=False)
    kept = [q for q in seqs if q not in lost and q != 200]
    assert s.counter.tolist() == kept  # the garbled line alone refused, every later one kept
    assert s.dropped == 31 and src.bad_lines == 1 and not s.restarts


@pytest.mark.parametrize("first", [32_500, -400])
def test_a_text_sketchs_16_bit_sample_number_wraps_and_counts_on(tmp_path, first):
    # an Arduino sketch numbering its lines with an `int` (16 bits on an AVR) runs 32767 →
    # −32768 after 5.5 min at 100 Hz, and −1 → 0 later: the source took the first for a restart
    # and the negative numbers crashed the capture (OverflowError); both wraps count on
    rng = np.random.default_rng(5)
    n = 1000
    raw = rng.integers(-300, 300, (n, 6))
    raw[:, 2] += 16384
    seqs = (np.arange(n) + first + 32768) % 65536 - 32768
    lines = [f"{q}\t" + "\t".join(str(int(v)) for v in r) + "\r\n"
             for q, r in zip(seqs.tolist(), raw, strict=True)]
    path = tmp_path / "wrap.mcap"
    src, rec = _record_text(lines, path)
    s = read_session(path, warn=False)
    assert s.samples == n and s.dropped == 0 and not s.restarts and src.bad_lines == 0
    assert np.array_equal(np.diff(s.counter.astype(np.int64)), np.ones(n - 1))
    assert np.array_equal(s.raw[:, [0, 1, 2, 4, 5, 6]], raw)
