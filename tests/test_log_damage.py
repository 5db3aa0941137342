"""Damage inside flight-log records: ULog and DataFlash carry no checksum, so a flipped bit is a
value or a time stamp no IMU produced. The damaged files are made in tmp_path from the shared
logs (docs/flight-logs.md, "Damaged logs")."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, run_here

FLIGHT = SHARED_DATA / "flight_logs"
needs_data = pytest.mark.skipif(not (FLIGHT / "test.BIN").exists(),
                                reason="shared flight logs not present")

_ULOG_SIZES = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2,
               "int32_t": 4, "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8,
               "double": 8}


def _dataflash_imu_records(path: Path) -> tuple[list[int], dict[str, int]]:
    """File offsets of the IMU records of instance 0 (in order), and each field's byte offset
    inside a record (after the 3-byte header)."""
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(path))
    fmt = r.formats[r.name_to_id["IMU"]]
    sizes = {"Q": 8, "f": 4, "I": 4, "B": 1, "H": 2}
    pos, field = 3, {}
    for c, f in zip(fmt.columns, fmt.format, strict=True):
        field[c] = pos
        pos += sizes[f]
    raw = path.read_bytes()
    ofs = sorted(int(o) for o in r.offsets[r.name_to_id["IMU"]])
    # test.BIN logs instance 0 as IMU and instance 1 as IMU2: these are instance 0's
    assert all(raw[o + 2] == r.name_to_id["IMU"] for o in ofs) and len(ofs) == 45
    return ofs, field


def _ulog_field_offsets(path: Path, topic: str, field: str, multi_id: int | None = None,
                        ) -> list[int]:
    """File offsets of ``field`` (e.g. accelerometer_m_s2[2]) in every data message of topic
    (of one instance when multi_id is given)."""
    from pyulog import ULog

    fmt = ULog(str(path), message_name_filter_list=[topic]).message_formats[topic]
    base, _, idx = field.partition("[")
    off = 0
    for ftype, n, name in fmt.fields:
        if name == base:
            off += _ULOG_SIZES[ftype] * (int(idx[:-1]) if idx else 0)
            break
        off += _ULOG_SIZES[ftype] * max(n, 1)
    raw = path.read_bytes()
    pos, ids, out = 16, set(), []
    while pos + 3 <= len(raw):
        size, kind, body = raw[pos] | raw[pos + 1] << 8, raw[pos + 2], pos + 3
        if kind == ord("A") and raw[body + 3: body + size].decode() == topic and \
                multi_id in (None, raw[body]):
            ids.add(struct.unpack_from("<H", raw, body + 1)[0])
        elif kind == ord("D") and struct.unpack_from("<H", raw, body)[0] in ids:
            out.append(body + 2 + off)
        pos = body + size
    return out


def _damaged_bin(tmp_path: Path, name: str, edit) -> tuple[Path, list[int], dict[str, int]]:
    src = FLIGHT / "test.BIN"
    ofs, field = _dataflash_imu_records(src)
    b = bytearray(src.read_bytes())
    edit(b, ofs, field)
    out = tmp_path / name
    out.write_bytes(bytes(b))
    return out, ofs, field


def _flip_top_byte(b: bytearray, at: int) -> None:
    b[at + 3] ^= 0x20  # the float's top byte: exponent + 64, 9.8 → 1.8e20


# ------------------------------------------------------------------ impossible values
@needs_data
def test_a_flipped_bit_in_a_dataflash_accel_is_dropped_and_named(tmp_path):
    from imucal.logs import read_log

    path, ofs, field = _damaged_bin(
        tmp_path, "flip.BIN", lambda b, o, f: _flip_top_byte(b, o[9] + f["AccZ"]))
    clean = read_log(FLIGHT / "test.BIN")
    bad = read_log(path)
    assert bad.n == clean.n - 1 == 44
    assert np.array_equal(bad.accel, np.delete(clean.accel, 9, axis=0))
    assert np.array_equal(bad.t, np.delete(clean.t, 9))
    assert bad.dropped == clean.dropped + 1  # the dropped sample is a gap
    warn = " ".join(bad.log_info["warnings"])
    assert "IMU[0]: 1 sample(s) with values no IMU measures dropped" in warn
    assert "sample 10 of 45" in warn and "320 g" in warn
    assert bad.log_info["source"]["samples"] == 44
    proc = run_here("export", path, "-o", tmp_path / "x.csv")
    assert "no IMU measures" in proc.stderr
    az = np.genfromtxt(tmp_path / "x.csv", delimiter=",", names=True)["az"]
    assert az.size == 44 and np.abs(az).max() < 20
    res = json.loads(run_here("import", path, "-o", tmp_path / "s.mcap", "--json").stdout)
    assert res["samples"] == 44 and res["accel_range_g"] == 2  # not ±16 g for one bad value
    from imucal.session.reader import read_session

    meta = read_session(tmp_path / "s.mcap").metadata["imucal.import"]
    assert "1 sample(s) with values no IMU measures dropped" in meta["warnings"]


@needs_data
def test_non_finite_values_and_temperatures_are_dropped(tmp_path):
    from imucal.logs import read_log

    def edit(b, o, f):
        struct.pack_into("<f", b, o[3] + f["GyrY"], float("nan"))
        struct.pack_into("<f", b, o[20] + f["T"], 4.4e20)  # T's top byte flipped, about
        struct.pack_into("<f", b, o[30] + f["AccX"], float("-inf"))

    path, _, _ = _damaged_bin(tmp_path, "nan.BIN", edit)
    clean = read_log(FLIGHT / "test.BIN")
    bad = read_log(path)  # was an error for the whole log: now the rest is read
    assert bad.n == clean.n - 3
    assert np.array_equal(bad.gyro, np.delete(clean.gyro, [3, 20, 30], axis=0))
    assert np.array_equal(bad.temp, np.delete(clean.temp, [3, 20, 30]))
    assert read_log(path, _sel(1)).n == clean.n  # IMU2 is untouched
    warns = " ".join(bad.log_info["warnings"])
    assert "3 sample(s) with values no IMU measures" in warns and "sample 4 of 45" in warns
    assert "gyro non-finite" in warns and "temperature non-finite or outside" in warns
    assert "accelerometer non-finite" in warns


def _sel(i: int):
    from imucal.logs import SourceSelection

    return SourceSelection(imu=i)


@needs_data
def test_a_flipped_bit_in_a_ulog_accel_is_dropped_and_named(tmp_path):
    from imucal.logs import read_log

    src = FLIGHT / "sample_log_small.ulg"
    at = _ulog_field_offsets(src, "sensor_combined", "accelerometer_m_s2[2]")
    b = bytearray(src.read_bytes())
    _flip_top_byte(b, at[9])
    assert abs(struct.unpack_from("<f", b, at[9])[0]) > 1e19
    (tmp_path / "flip.ulg").write_bytes(bytes(b))
    clean, bad = read_log(src), read_log(tmp_path / "flip.ulg")
    assert clean.n == 1298 and bad.n == 1297
    assert np.array_equal(bad.accel, np.delete(clean.accel, 9, axis=0))
    assert bad.dropped == clean.dropped + 1
    assert any("sensor_combined: 1 sample(s) with values no IMU measures" in w and
               "sample 10 of 1298" in w for w in bad.log_info["warnings"])


def test_the_log_limits_are_far_beyond_any_imu_and_the_csv_check_is_the_same():
    from imucal.io import load
    from imucal.mpu6050 import G0

    a = np.array([[0, 0, 9.8], [0, 0, 32 * G0], [0, 0, 400 * G0], [np.nan, 0, 0]])
    g = np.zeros((4, 3))
    g[1] = np.radians(4000)
    m = load.impossible_log_samples(a, g, np.array([45.0, -40.0, 85.0, 250.0]))
    assert m["accel"].tolist() == [False, False, True, True]
    assert not m["gyro"].any() and m["temp"].tolist() == [False, False, False, True]
    assert load.LOG_ACCEL_LIMIT_G >= 10 * 32 and load.LOG_GYRO_LIMIT_DPS >= 10 * 4000
    assert load.beyond_limits(a, load.ACCEL_LIMIT_G * G0).tolist() == [False, False, True, True]


# ------------------------------------------------------------------ time stamps
def test_out_of_sequence_drops_the_isolated_stamp_and_keeps_real_gaps():
    from imucal.logs.common import out_of_sequence

    t = np.arange(20) * 0.02
    cases = {
        "repeated": (lambda x: x.__setitem__(10, x[9]), [10]),
        "earlier": (lambda x: x.__setitem__(10, x[9] - 0.005), [10]),
        "far back": (lambda x: x.__setitem__(10, x[10] - 60), [10]),
        "ahead, back": (lambda x: x.__setitem__(10, x[10] + 3600), [10]),
        "two ahead": (lambda x: x.__setitem__(slice(10, 12), x[10:12] + 3600), [10, 11]),
        "last ahead": (lambda x: x.__setitem__(19, x[19] + 3600), [19]),
        "first back": (lambda x: x.__setitem__(0, x[0] - 3600), [0]),
        "real gap": (lambda x: x.__setitem__(slice(10, None), x[10:] + 3600), []),
    }
    for name, (edit, want) in cases.items():
        x = t.copy()
        edit(x)
        bad = out_of_sequence(x)
        assert np.flatnonzero(bad).tolist() == want, name
        assert (np.diff(x[~bad]) > 0).all(), name


@needs_data
@pytest.mark.parametrize("case", ["equal", "earlier", "hour later", "minute earlier"])
def test_bad_dataflash_time_stamps_are_dropped_and_named(tmp_path, case):
    from imucal.logs import read_log

    def edit(b, o, f):
        at = o[10] + f["TimeUS"]  # sample 11
        prev = struct.unpack_from("<Q", b, o[9] + f["TimeUS"])[0]
        own = struct.unpack_from("<Q", b, at)[0]
        new = {"equal": prev, "earlier": prev - 5000, "hour later": own + 3600 * 10**6,
               "minute earlier": own - 60 * 10**6}[case]
        struct.pack_into("<Q", b, at, new)

    path, _, _ = _damaged_bin(tmp_path, "t.BIN", edit)
    clean, bad = read_log(FLIGHT / "test.BIN"), read_log(path)
    assert bad.n == clean.n - 1
    assert bad.duration_s == pytest.approx(clean.duration_s)  # never inflated
    assert np.array_equal(bad.t, np.delete(clean.t, 10))
    assert bad.dropped == clean.dropped + 1
    assert any("1 sample(s) with a time stamp out of sequence dropped" in w and
               "sample 11 of 45" in w for w in bad.log_info["warnings"])
    info = json.loads(run_here("info", path, "--json").stdout)
    assert info["samples"] == 44 and info["duration_s"] < 1.0


# ------------------------------------------------------------------ placeholder temperature
@needs_data
def test_a_constant_zero_temperature_is_no_temperature(tmp_path):
    from imucal.logs import SourceSelection, read_log

    path = FLIGHT / "sample_logging_tagged_and_default_params.ulg"
    for sel in (SourceSelection(), SourceSelection(topic="sensor_accel")):
        data = read_log(path, sel)
        assert data.temp is None and not data.log_info["source"]["temperature"]
        assert any("exactly 0.0 °C on every sample" in n for n in data.log_info["notes"])
    run_here("export", path, "-o", tmp_path / "x.csv")
    header = (tmp_path / "x.csv").read_text().splitlines()[0]
    assert "temp" not in header
    warm = read_log(FLIGHT / "sample_log_small.ulg")  # a real temperature stays
    assert warm.temp is not None and 39 < warm.temp.mean() < 41


# ------------------------------------------------------------------ truncation
@needs_data
def test_a_cut_ulog_with_appended_data_is_reported_cut(tmp_path):
    from pyulog import ULog

    from imucal.logs import read_log
    from imucal.logs.ulog import appended_offsets

    src = FLIGHT / "sample_appended_multiple.ulg"
    raw = src.read_bytes()
    assert appended_offsets(raw[:64]) == ULog(str(src), parse_header_only=True)._appended_offsets
    assert len(appended_offsets(raw[:64])) == 3
    whole = read_log(src)
    assert not any("cut short" in w for w in whole.log_info["warnings"])
    for frac in (0.5, 0.7, 0.99):
        cut = tmp_path / f"cut{int(frac * 100)}.ulg"
        cut.write_bytes(raw[: int(len(raw) * frac)])
        data = read_log(cut)
        assert data.n <= whole.n and (data.n < whole.n or frac > 0.9)
        assert any("cut short" in w for w in data.log_info["warnings"]), frac
    proc = run_here("info", tmp_path / "cut50.ulg", "--json")
    out = json.loads(proc.stdout)
    assert out["truncated"] and 0 < out["samples"] < 2373 and "cut short" in proc.stderr
    at_offset = tmp_path / "at.ulg"  # cut exactly where the appended data should start
    at_offset.write_bytes(raw[: appended_offsets(raw[:64])[0]])
    assert any("cut short" in w for w in read_log(at_offset).log_info["warnings"])


# ------------------------------------------------------------------ import's argument
def test_import_help_names_what_it_takes():
    import os
    import subprocess
    import sys

    env = dict(os.environ, COLUMNS="400")  # one line per help text: no wrapping inside words
    text = subprocess.run([sys.executable, "-m", "imucal", "import", "--help"],
                          capture_output=True, text=True, env=env, check=True).stdout
    assert ".ulg" in text and ".bin" in text and "ROS 2 bag" in text
    assert "contract CSV" not in text and "A session .mcap" not in text
    assert "need no import" in text


# ------------------------------------------------------------------ import keeps the timing
@needs_data
@pytest.mark.parametrize("name", ["sample_appended_multiple.ulg", "test.BIN",
                                  "sample_log_small.ulg",
                                  "sample_logging_tagged_and_default_params.ulg"])
def test_import_keeps_the_logs_timing(tmp_path, name):
    from imucal.io.load import load_imu
    from imucal.logs import read_log
    from imucal.logs.common import gap_counter
    from imucal.logs.import_session import import_log
    from imucal.session.reader import read_session

    log = read_log(FLIGHT / name)
    out = tmp_path / "s.mcap"
    import_log(log, out)
    sess = load_imu(out)
    assert sess.n == log.n and sess.dropped == log.dropped
    assert np.array_equal(sess.gaps, log.gaps)
    period = 1.0 / log.rate_hz
    assert abs(sess.duration_s - log.duration_s) < period
    assert sess.rate_hz == pytest.approx(log.rate_hz, rel=1e-9)
    s = read_session(out)  # the stored clock is the log's own, to the µs
    assert np.abs((s.device_time_us - s.device_time_us[0]) * 1e-6 - log.t).max() <= 0.5e-6
    assert np.array_equal(s.counter, gap_counter(log.n, log.gaps))
    if name == "sample_appended_multiple.ulg":  # steps of 4.0 and 4.7-4.9 ms: no grid fits
        assert log.n == 2373 and log.dropped == 4 and len(log.gaps) == 2
        assert np.abs(sess.t - log.t).max() < 1e-6  # the session keeps the log's stamps
        assert log.rate_hz == pytest.approx((log.n + log.dropped - 1) / log.duration_s,
                                            rel=2e-3)  # the clock's, not the 250 Hz median
    if name == "test.BIN":  # 50 Hz with ms jitter: the session's times are the fitted grid
        assert log.rate_hz == pytest.approx(50.2, abs=0.05)
        assert np.abs(sess.t - log.t).max() < 0.25 * period


# ------------------------------------------------------------------ interpolated streams
@needs_data
def test_a_corrupt_temperature_or_gyro_is_not_interpolated_across_the_log(tmp_path):
    from imucal.logs import SourceSelection, read_log

    src = FLIGHT / "sample_log_small.ulg"
    clean = read_log(src)
    b = bytearray(src.read_bytes())
    for inst in (0, 1, 2):
        at = _ulog_field_offsets(src, "sensor_accel", "temperature", inst)
        _flip_top_byte(b, at[2])  # the 3rd 1 Hz temperature of each instance: 40 °C → 7e20 °C
        at = _ulog_field_offsets(src, "sensor_gyro", "x", inst)
        struct.pack_into("<f", b, at[3], 3e20)  # (a flip of a small value makes it smaller)
    (tmp_path / "t.ulg").write_bytes(bytes(b))
    bad = read_log(tmp_path / "t.ulg")
    # sensor_combined's temperature comes from the selected IMU's sensor_accel at 1 Hz: the
    # corrupt one is skipped and interpolated across, not spread over ~200 samples
    assert bad.n == clean.n == 1298
    assert np.abs(bad.temp - clean.temp).max() < 0.5
    assert any("1 temperature sample(s) with values no IMU measures" in n
               for n in bad.log_info["notes"])
    for inst in (0, 1, 2):  # the 1 Hz sensor_accel + sensor_gyro sources
        one = read_log(tmp_path / "t.ulg", SourceSelection(topic="sensor_accel", imu=inst))
        assert np.isfinite(one.gyro).all() and np.abs(one.gyro).max() < 10
        assert one.n == 5 and np.isfinite(one.temp).all()  # its own bad temperature: dropped
        assert any(f"sensor_gyro[{inst}]: 1 gyro sample(s)" in w
                   for w in one.log_info["warnings"])


@needs_data
def test_a_log_with_one_imu_sample_is_refused_by_every_command(tmp_path):
    """Session 4, T10: 4096 bytes zeroed after the first IMU record leave test.BIN one sample
    per IMU: fuse and sweep stopped on an internal error (NaN rate), calibrate on a division
    by zero, export and report wrote it, info said "rate_hz": 0.0. Now every command refuses
    it as it refuses a one-row CSV, naming the damage."""
    raw = bytearray((FLIGHT / "test.BIN").read_bytes())
    raw[5313:5313 + 4096] = bytes(4096)
    log = tmp_path / "one.BIN"
    log.write_bytes(bytes(raw))
    for args in (["fuse"], ["fuse", "--method", "smoother"], ["calibrate"], ["sweep"],
                 ["drift"], ["info", "--json"], ["export", "-o", str(tmp_path / "o.csv")],
                 ["report", "-o", str(tmp_path / "o.html")]):
        r = run_here(args[0], str(log), *args[1:], check=False)
        assert r.returncode == 2, (args, r.stderr)
        assert "one.BIN: 1 sample(s): at least 2 are needed" in r.stderr, (args, r.stderr)
        assert "internal error" not in r.stderr
        assert "4094 bytes without a record header skipped" in r.stderr, (args, r.stderr)
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "o.html").exists()


def test_an_unknown_source_rate_is_null_in_json():
    """docs/conventions.md §3.7: a rate that is not known (a flight-log source with fewer
    than two samples) is null in info's JSON, never 0.0."""
    from imucal.logs.common import Source, describe_stream

    rate, _, _ = describe_stream(np.array([81.79]))
    assert rate == 0.0  # what the stream's figures hold internally
    src = Source(topic="IMU", instance=0, names=("IMU",), samples=1, rate_hz=rate,
                    accel=True, gyro=True, temperature=True, duration_s=0.0, gaps=0)
    assert src.to_json()["rate_hz"] is None
    src.samples, src.rate_hz = 2, 400.0
    assert src.to_json()["rate_hz"] == 400.0
