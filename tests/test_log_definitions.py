"""Damage to a flight log's definitions (tester3 F6–F8): a ULog format definition or a
DataFlash FMT record with a flipped bit loses the records it describes. The source it held is
named as lost, with what is read instead; a file left without IMU data says it is damaged
(docs/flight-logs.md, "Damaged logs"). The damaged files are made in tmp_path from the shared
logs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import SHARED_DATA, assert_one_line_error, run_cli

FLIGHT = SHARED_DATA / "flight_logs"
needs_data = pytest.mark.skipif(not (FLIGHT / "test.BIN").exists(),
                                reason="shared flight logs not present")


def _edited(tmp_path: Path, src: str, name: str, edit) -> Path:
    b = bytearray((FLIGHT / src).read_bytes())
    edit(b)
    out = tmp_path / name
    out.write_bytes(bytes(b))
    return out


def _name_flip(b: bytearray) -> None:
    i = b.find(b"sensor_combined:")
    b[b.find(b"gyro_rad", i)] ^= 0x20  # 'gyro_rad' -> 'Gyro_rad' in the format definition


def _type_flip(b: bytearray) -> None:
    i = b.find(b"sensor_combined:")
    b[b.rfind(b"float[3]", i, b.find(b"gyro_rad", i))] ^= 0x01  # 'float[3]' -> 'gloat[3]'


def _imu_fmt_flip(b: bytearray) -> None:
    b[b.find(b"IMU\x00") + 5] ^= 1  # IMU's format 'Qffffff…' -> 'Qgfffff…'


@needs_data
def test_a_damaged_field_name_skips_the_topic_and_names_it(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "nameflip.ulg", _name_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages" in lost[0], out["log"]["warnings"]
    assert "no gyro_rad[3] field" in lost[0] and "reading sensor_accel+sensor_gyro[0]" in lost[0]
    assert lost[0] in proc.stderr
    # the other sources stay readable, by name too
    out = json.loads(run_cli("info", path, "--topic", "sensor_accel", "--imu", "1",
                             "--json").stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[1]" and out["samples"] == 6
    assert_one_line_error(run_cli("fuse", path, "--topic", "sensor_combined", check=False),
                          "--topic sensor_combined", "cannot be read", "gyro_rad[3]",
                          "sensor_accel+sensor_gyro[0]")


@needs_data
def test_a_damaged_field_type_names_the_source_lost(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "defflip.ulg", _type_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages)" in lost[0], out["log"]["warnings"]
    assert "unknown type 'gloat'" in lost[0] and "field gyro_rad" in lost[0]
    assert "reading sensor_accel+sensor_gyro[0] instead, 6 samples at 1.0 Hz" in lost[0]


@needs_data
def test_a_ulog_that_lost_sync_is_reported_damaged_not_misconfigured(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "lostsync.ulg", lambda b: b.pop(32076))
    proc = run_cli("info", path, check=False)
    assert_one_line_error(proc, "lostsync.ulg", "damaged", "breaks at byte 32079 of 921630",
                          "in the definitions", "could not be attributed")
    assert proc.returncode == 2 and "record again" not in proc.stderr
    # a log that holds no IMU topic keeps its own advice
    head = tmp_path / "head.ulg"
    head.write_bytes((FLIGHT / "sample_log_small.ulg").read_bytes()[:3000])
    assert_one_line_error(run_cli("info", head, check=False), "no IMU data", "record again")


@needs_data
def test_a_damaged_imu_fmt_record_is_named_in_the_source_choice(tmp_path):
    path = _edited(tmp_path, "test.BIN", "fmtflip.BIN", _imu_fmt_flip)
    proc = run_cli("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "ArduPilot DataFlash:IMU2[1]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and lost[0].startswith("IMU[0] (45 records, the first at byte "), lost
    assert "'QgfffffIIfBBHH'" in lost[0] and "damaged FMT record" in lost[0]
    assert "reading IMU2[1] instead" in lost[0] and "another sensor than IMU[0]" in lost[0]
    assert lost[0] in proc.stderr
    proc = run_cli("drift", path, "--imu", "0", "--window", "4", check=False)
    assert_one_line_error(proc, "--imu 0", "cannot be read", "IMU[0] (45 records",
                          "IMU2[1] (45 samples")
    assert proc.returncode == 2



def _fmt_char(b: bytearray) -> None:
    b[b.find(b"IMU\x00") + 5] ^= 0x20  # 'f' -> 'F': a format character pymavlink refuses


def _fmt_name(b: bytearray) -> None:
    b[b.find(b"IMU\x00")] ^= 0x02  # 'IMU' -> 'KMU'


def _fmt_temperature(b: bytearray) -> None:
    b[b.find(b",T,", b.find(b"IMU\x00")) + 1] ^= 0x02  # column 'T' -> 'V'


def _ulog_timestamp(b: bytearray) -> None:
    i = b.find(b"sensor_combined:")
    b[b.find(b"timestamp", i)] ^= 0x20  # pyulog gives up at the first sensor_combined data


def _ulog_subscription(b: bytearray) -> None:
    b[b.find(b"\x00sensor_combined\x13") + 15] ^= 0x02  # 'sensor_combined' -> '…combinef'


def _ulog_temperature(b: bytearray) -> None:
    b[b.find(b"temperature", b.find(b"sensor_accel:"))] ^= 0x20


def _ulog_undecodable(b: bytearray) -> None:  # 't' -> 0xf4: pyulog drops the byte
    b[b.find(b"timestamp_sample", b.find(b"sensor_accel:"))] ^= 0x80


@needs_data
@pytest.mark.parametrize(("src", "edit", "source", "needles"), [
    ("test.BIN", _fmt_char, "IMU2[1]",
     ["IMU[0] (45 records", "format 'QFfffffIIfBBHH'", "is not understood", "reading IMU2[1]"]),
    ("test.BIN", _fmt_name, "IMU2[1]",
     ["IMU[0] (45 records", "names it 'KMU', one bit from IMU", "another sensor than IMU[0]"]),
    ("test.BIN", _fmt_temperature, "IMU[0]",
     ["IMU[0]: no T field", "('V', one bit from it, instead)", "without its temperature"]),
    ("sample_log_small.ulg", _ulog_subscription, "sensor_accel+sensor_gyro[0]",
     ["sensor_combined (1298 messages)", "its subscription names it 'sensor_combinef'"]),
    ("sample_log_small.ulg", _ulog_temperature, "sensor_combined",
     ["sensor_accel[0]: no temperature field ('Temperature' instead, a damaged spelling"]),
    ("sample_log_small.ulg", _ulog_undecodable, "sensor_combined",
     ["sensor_accel[0]: no timestamp_sample field ('imestamp_sample' instead"]),
])
def test_damaged_definitions_are_named(tmp_path, src, edit, source, needles):
    from imucal.logs import read_log

    d = read_log(_edited(tmp_path, src, "x" + Path(src).suffix, edit))
    assert d.source.endswith(":" + source)
    text = " | ".join(d.log_info["warnings"])
    for n in needles:
        assert n in text, text
    if edit is _fmt_temperature:
        assert d.temp is None and read_log(FLIGHT / src).temp is not None
    if edit is _ulog_temperature:  # the selected IMU's temperature came from sensor_accel
        assert d.temp is None and read_log(FLIGHT / src).temp is not None


@needs_data
def test_a_log_pyulog_gave_up_on_names_what_it_could_not_read(tmp_path):
    from imucal.errors import ImucalError
    from imucal.logs import read_log

    with pytest.raises(ImucalError) as exc:
        read_log(_edited(tmp_path, "sample_log_small.ulg", "ts.ulg", _ulog_timestamp))
    msg = str(exc.value)
    assert "\n" not in msg and "the file is damaged" in msg and "record again" not in msg
    assert "sensor_combined (1 messages) cannot be read: no timestamp field" in msg
    assert "sensor_accel[0] (6 messages)" in msg and "pyulog read none" in msg


@needs_data
def test_a_log_pyulog_stopped_reading_early_is_reported_read_in_part(tmp_path):
    """pyulog gives up without a word (no file_corruption) at a definition without its
    timestamp: the samples before it were all the data, silently, before."""
    from imucal.logs import read_log

    def edit(b: bytearray) -> None:
        b[b.find(b"timestamp", b.find(b"sensor_accel:"))] ^= 0x01

    d = read_log(_edited(tmp_path, "sample_log_small.ulg", "part.ulg", edit))
    assert d.source.endswith(":sensor_combined") and 0 < d.t.size < 1298
    text = " | ".join(d.log_info["warnings"])
    assert f"read only in part: pyulog stopped at damage and read sensor_combined[0] " \
           f"{d.t.size} of 1298" in text, text
    for name in FLIGHT.glob("*.ulg"):  # and an intact log is not called read in part
        assert not any("in part" in w for w in read_log(name).log_info["warnings"]), name


@needs_data
def test_an_att_type_letter_of_the_same_size_falls_back_to_ahr2(tmp_path):
    """ATT's Roll as 'C' instead of 'c' (unsigned: −1° reads 654.35°) decodes, but into angles
    no attitude has: the reference is AHR2's, with a warning (it was ATT's, silently)."""
    from imucal.logs import read_log

    def edit(b: bytearray) -> None:
        i = b.find(b"ATT\x00")
        assert b[i + 4:i + 7] == b"Qcc" and b[i + 20:i + 40].startswith(b"TimeUS,DesRoll,Roll")
        b[i + 6] ^= 0x20  # Roll 'c' -> 'C'

    d = read_log(_edited(tmp_path, "test.BIN", "att.BIN", edit))
    assert read_log(FLIGHT / "test.BIN").log_info["attitude"] == "ATT"
    assert d.log_info["attitude"] == "AHR2"
    text = " | ".join(d.log_info["warnings"])
    assert "ATT (24 records" in text and "Roll values are beyond ±180°" in text, text


# ------------------------------------------------------------------ bit flips, as properties
import struct  # noqa: E402

import numpy as np  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

IMU_TOPICS = (b"sensor_combined", b"sensor_accel", b"sensor_gyro", b"vehicle_attitude",
              b"sensor_selection")
FLIPS = {"ulog": 0, "dataflash": 0, "errors": 0, "changed": 0}


def ulog_definitions(raw: bytes) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Spans of the format definitions ('F' messages) of the topics imucal reads, and of every
    other definition and subscription ('F', 'A') of a ULog."""
    ours, other = [], []
    pos = 16
    while pos + 3 <= len(raw):
        size, kind = struct.unpack_from("<HB", raw, pos)
        end = pos + 3 + size
        if kind == ord("F"):
            name = raw[pos + 3: end].split(b":")[0]
            (ours if name in IMU_TOPICS else other).append((pos, end))
        elif kind == ord("A"):
            (ours if raw[pos + 6: end] in IMU_TOPICS else other).append((pos, end))
        elif kind == ord("D"):
            break  # the definitions come first
        pos = end
    return ours, other


def dataflash_fmts(raw: bytes) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Spans of the FMT records (89 bytes: A3 95 80, type, length, name[4], format[16],
    columns[64]) of the types imucal reads, and of the others."""
    ours, other = [], []
    wanted = (b"IMU", b"IMU2", b"IMU3", b"ACC", b"GYR", b"ATT", b"AHR2", b"PARM", b"MSG")
    i = raw.find(b"\xa3\x95\x80")
    while i >= 0:
        name = raw[i + 5: i + 9].rstrip(b"\0")
        (ours if name in wanted else other).append((i, i + 89))
        i = raw.find(b"\xa3\x95\x80", i + 89)
    return ours, other


def _same(a, b) -> bool:
    """The same samples from the same source (NaN where NaN)."""
    def eq(x, y):
        if x is None or y is None:
            return x is None and y is None
        return x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
    return a.source == b.source and all(eq(getattr(a, k), getattr(b, k)) for k in
                                        ("t", "accel", "gyro", "temp", "log_reference_q"))


def read_flipped(raw: bytes, flips: list[tuple[int, int]], path: Path, intact):
    """A log with bits flipped: a one-line ImucalError, or valid data — the intact log's, or
    other data with a warning that says so."""
    from imucal.errors import ImucalError
    from imucal.logs import read_log

    b = bytearray(raw)
    for pos, bit in flips:
        b[pos] ^= 1 << bit
    path.write_bytes(bytes(b))
    try:
        d = read_log(path)
    except ImucalError as exc:
        FLIPS["errors"] += 1
        assert str(exc) and "\n" not in str(exc)
        return None
    assert d.t.size > 0 and np.all(np.diff(d.t) > 0)
    assert np.isfinite(d.accel).all() and np.isfinite(d.gyro).all()
    if not _same(d, intact):
        FLIPS["changed"] += 1
        new = set(d.log_info["warnings"]) - set(intact.log_info["warnings"])
        assert new, f"data changed without a warning of it: {d.source}"
    return d


@st.composite
def flips_in_spans(draw, spans: tuple[list[tuple[int, int]], list[tuple[int, int]]]):
    """1–2 bit flips, three in four in the definitions of what imucal reads."""
    ours, other = spans
    out = []
    for _ in range(draw(st.integers(1, 2))):
        a, b = draw(st.sampled_from(ours if draw(st.integers(0, 3)) or not other else other))
        out.append((draw(st.integers(a, b - 1)), draw(st.integers(0, 7))))
    return out


FLIP_SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                         suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                HealthCheck.too_slow])


@pytest.fixture(scope="module")
def intact():
    from imucal.logs import read_log

    return {n: ((FLIGHT / n).read_bytes(), read_log(FLIGHT / n))
            for n in ("sample_log_small.ulg", "test.BIN")}


@needs_data
@FLIP_SETTINGS
@given(data=st.data())
def test_flipped_bits_in_ulog_definitions_never_pass_silently(intact, tmp_path, data):
    raw, good = intact["sample_log_small.ulg"]
    flips = data.draw(flips_in_spans(ulog_definitions(raw)))
    FLIPS["ulog"] += len(flips)
    read_flipped(raw, flips, tmp_path / "flip.ulg", good)


@needs_data
@FLIP_SETTINGS
@given(data=st.data())
def test_flipped_bits_in_dataflash_fmt_records_never_pass_silently(intact, tmp_path, data):
    raw, good = intact["test.BIN"]
    flips = data.draw(flips_in_spans(dataflash_fmts(raw)))
    FLIPS["dataflash"] += len(flips)
    read_flipped(raw, flips, tmp_path / "flip.BIN", good)


def test_flip_counts_reported(capsys):
    """Runs last in this module: how many flips the properties injected, and what came of them."""
    with capsys.disabled():
        print(f"\ndefinition flips: {FLIPS['ulog']} in ULog, {FLIPS['dataflash']} in DataFlash; "
              f"{FLIPS['errors']} one-line errors, {FLIPS['changed']} changed reads (warned)")
