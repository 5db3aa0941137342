"""Damage to a flight log's definitions (tester3 F6–F8): a ULog format definition or a
DataFlash FMT record with a flipped bit loses the records it describes. The source it held is
named as lost, with what is read instead; a file left without IMU data says it is damaged
(docs/flight-logs.md, "Damaged logs"). The damaged files are made in tmp_path from the shared
logs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import SHARED_DATA, assert_one_line_error, run_here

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
    proc = run_here("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages" in lost[0], out["log"]["warnings"]
    assert "no gyro_rad[3] field" in lost[0] and "reading sensor_accel+sensor_gyro[0]" in lost[0]
    assert lost[0] in proc.stderr
    # the other sources stay readable, by name too
    out = json.loads(run_here("info", path, "--topic", "sensor_accel", "--imu", "1",
                             "--json").stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[1]" and out["samples"] == 6
    assert_one_line_error(run_here("fuse", path, "--topic", "sensor_combined", check=False),
                          "--topic sensor_combined", "cannot be read", "gyro_rad[3]",
                          "sensor_accel+sensor_gyro[0]")


@needs_data
def test_a_damaged_field_type_names_the_source_lost(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "defflip.ulg", _type_flip)
    proc = run_here("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "PX4 ULog:sensor_accel+sensor_gyro[0]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and "sensor_combined (1298 messages)" in lost[0], out["log"]["warnings"]
    assert "unknown type 'gloat'" in lost[0] and "field gyro_rad" in lost[0]
    assert "reading sensor_accel+sensor_gyro[0] instead, 6 samples at 1.0 Hz" in lost[0]


@needs_data
def test_a_ulog_that_lost_sync_is_reported_damaged_not_misconfigured(tmp_path):
    path = _edited(tmp_path, "sample_log_small.ulg", "lostsync.ulg", lambda b: b.pop(32076))
    proc = run_here("info", path, "--json", check=False)
    # since session 11 read on from the next valid message after the damage (pyulog's own
    # resync read no data: it was refused as damaged): every sample, the damage warned
    assert proc.returncode == 0 and json.loads(proc.stdout)["samples"] == 1298
    assert "lostsync.ulg: the ULog is corrupt in places (its message sequence breaks at byte " \
        "32079 of 921630, in the definitions" in proc.stderr
    assert "record again" not in proc.stderr
    # a whole log that holds no IMU topic keeps its own advice (a cut one: T6-15)
    from test_logs import _df_file

    plain = tmp_path / "plain.bin"
    _df_file(plain, {"ATT": (0x82, "QfffHH", "TimeUS,Roll,Pitch,Yaw,ErrRP,ErrYaw")},
             [("ATT", [1000 * k, 0.0, 0.0, 0.0, 0, 0]) for k in range(5)])
    assert_one_line_error(run_here("info", plain, check=False), "no IMU data", "it holds: ATT",
                          "record again")


@needs_data
def test_a_damaged_imu_fmt_record_is_named_in_the_source_choice(tmp_path):
    path = _edited(tmp_path, "test.BIN", "fmtflip.BIN", _imu_fmt_flip)
    proc = run_here("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "ArduPilot DataFlash:IMU2[1]"
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and lost[0].startswith("IMU[0] (45 records, the first at byte "), lost
    assert "'QgfffffIIfBBHH'" in lost[0] and "damaged FMT record" in lost[0]
    assert "reading IMU2[1] instead" in lost[0] and "another sensor than IMU[0]" in lost[0]
    assert lost[0] in proc.stderr
    proc = run_here("drift", path, "--imu", "0", "--window", "4", check=False)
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


def _fmt_of(b: bytes, name: bytes) -> int:
    """Where the FMT record of ``name`` starts."""
    i = b.find(b"\xa3\x95\x80")
    while b[i + 5 : i + 9].rstrip(b"\0") != name:
        i = b.find(b"\xa3\x95\x80", i + 89)
    return i


@needs_data
@pytest.mark.parametrize("bit", range(8))
def test_a_damaged_fmt_type_byte_names_the_type_and_falls_back(tmp_path, bit):
    """Leftover: IMU's FMT type byte flipped (133 becomes another type's id, PARM's 129 at bit
    2, or an unused one) stopped pymavlink at the first IMU record ("unknown msg type"): the
    error was "IMU[0] holds no samples" or "no IMU source", with IMU2 never offered. Now the
    FMT record is recognised (one bit from the type its records carry, whose length they chain
    with), IMU[0] is named lost and not read as data, and the rest of the log is read."""
    def edit(b: bytearray) -> None:
        b[_fmt_of(b, b"IMU") + 3] ^= 1 << bit

    path = _edited(tmp_path, "test.BIN", "type.BIN", edit)
    proc = run_here("info", path, "--json")
    out = json.loads(proc.stdout)
    assert out["source"] == "ArduPilot DataFlash:IMU2[1]", proc.stderr
    lost = [w for w in out["log"]["warnings"] if "cannot be read" in w]
    assert len(lost) == 1 and lost[0].startswith("IMU[0] (45 records, the first at byte "), lost
    assert f"declares type {133 ^ (1 << bit)}" in lost[0] and "one bit from 133" in lost[0]
    assert "reading IMU2[1] instead" in lost[0] and "another sensor than IMU[0]" in lost[0]
    if bit == 2:
        assert "(declared by PARM's FMT record too)" in lost[0]
    from imucal.logs.common import SourceSelection
    from imucal.logs.dataflash import read_dataflash

    sel = SourceSelection(imu=1)
    good, d = read_dataflash(FLIGHT / "test.BIN", sel), read_dataflash(path, sel)
    assert d.attitude_topic == good.attitude_topic == "ATT"  # the rest reads as before
    assert np.array_equal(d.attitude_q, good.attitude_q) and np.array_equal(d.gyro, good.gyro)
    assert d.metadata["param.AHRS_TRIM_X"] == good.metadata["param.AHRS_TRIM_X"]
    assert_one_line_error(run_here("drift", path, "--imu", "0", "--window", "4", check=False),
                          "--imu 0", "IMU[0] (45 records", "one bit from 133")


@needs_data
def test_a_damaged_fmt_type_byte_of_another_type_is_named_and_the_imu_read(tmp_path):
    """GPSB's FMT type byte flipped to IMU's id (133; the log holds no GPSB record): the two
    FMT records of type 133 are told apart by the length its records chain with; the IMU is
    read as intact, and GPSB's FMT record named damaged."""
    from imucal.logs import read_log

    def edit(b: bytearray) -> None:
        b[_fmt_of(b, b"GPSB") + 3] ^= 1  # 132 -> 133

    d = read_log(_edited(tmp_path, "test.BIN", "gpsb.BIN", edit))
    good = read_log(FLIGHT / "test.BIN")
    assert d.source == good.source and np.array_equal(d.gyro, good.gyro)
    text = " | ".join(d.log_info["warnings"])
    assert "GPSB cannot be read: its type id 133 is declared by two FMT records " \
        "(GPSB's at byte 356 and IMU's at byte 712): GPSB's is the damaged one" in text, text


@needs_data
def test_a_damaged_fmt_length_of_another_type_no_longer_swallows_imu_records(tmp_path):
    """Leftover (found by a sweep of the FMT type and length bytes): PM's FMT length flipped
    (31 -> 159) made pymavlink step over the records after PM's, an IMU sample among them:
    IMU[0] read 44 of its 45 samples without a word. The length that disagrees with the
    format, where the format's length is the one the records chain with, is named and the
    records after it read as written."""
    from imucal.logs import read_log

    def edit(b: bytearray) -> None:
        b[_fmt_of(b, b"PM") + 4] ^= 0x80

    d = read_log(_edited(tmp_path, "test.BIN", "pm.BIN", edit))
    good = read_log(FLIGHT / "test.BIN")
    assert d.source == good.source and np.array_equal(d.gyro, good.gyro)
    text = " | ".join(d.log_info["warnings"])
    assert "the log is damaged: PM (1 record, the first at byte " in text and \
        "gives a length of 159 bytes, its format 'QHHIIII' and its records 31" in text, text


def _empty(b: bytearray) -> None:
    del b[:]


@needs_data
@pytest.mark.parametrize(("src", "edit", "needles"), [
    ("sample_log_small.ulg", _empty, ("the file is empty (0 bytes)", "copy the .ulg")),
    ("test.BIN", _empty, ("the file is empty (0 bytes)", "copy the .bin")),
    ("sample_log_small.ulg", lambda b: b.__delitem__(slice(7, None)),
     ("cut short inside its 16-byte ULog header (7 bytes)", "copy the .ulg")),
])
def test_an_empty_log_is_called_empty_whatever_its_format(tmp_path, src, edit, needles):
    """Leftover: an empty ULog said "damaged before its first data" where an empty .bin said
    "empty"."""
    path = _edited(tmp_path, src, "e" + Path(src).suffix, edit)
    proc = run_here("info", path, check=False)
    assert_one_line_error(proc, *needles)
    assert proc.returncode == 2 and "damaged before its first data" not in proc.stderr


def _ulog_data_messages(raw: bytes, topics: tuple[str, ...]) -> list[tuple[int, str]]:
    """(offset, topic[instance]) of every data message of ``topics``."""
    pos, subs, out = 16, {}, []
    while pos + 3 <= len(raw):
        size, kind = struct.unpack_from("<HB", raw, pos)
        if kind == ord("A"):
            subs[struct.unpack_from("<H", raw, pos + 4)[0]] = \
                f"{raw[pos + 6 : pos + 3 + size].decode()}[{raw[pos + 3]}]"
        elif kind == ord("D"):
            name = subs.get(struct.unpack_from("<H", raw, pos + 3)[0], "")
            if name.split("[")[0] in topics:
                out.append((pos, name))
        pos += 3 + size
    return out


@needs_data
@FLIP_SETTINGS
@given(data=st.data())
def test_a_damaged_data_message_type_byte_names_its_topic(intact, tmp_path, data):
    """Leftover: a flipped bit in a data message's type byte made pyulog skip the message
    without a word (an unknown type is skipped as a newer one; 'D' flipped to 'L' reads as a
    logging message), or, as type 0, gave the generic "pyulog skipped the damaged bytes". The
    message is now named by its topic (its id and size are a subscription's), every time."""
    raw, good = intact["sample_log_small.ulg"]
    messages = _ulog_data_messages(raw, ("sensor_combined", "sensor_accel", "sensor_gyro",
                                         "vehicle_attitude"))
    pos, topic = data.draw(st.sampled_from(messages))
    kind = data.draw(st.sampled_from([0x44 ^ (1 << k) for k in range(8)] + [0x00]))
    b = bytearray(raw)
    b[pos + 2] = kind
    d = read_flipped(bytes(b), [], tmp_path / "type.ulg", good)
    assert d is not None
    new = [w for w in d.log_info["warnings"] if w not in good.log_info["warnings"]]
    assert any(f"data message of {topic}" in w and f"{pos}" in w for w in new), new


@needs_data
@pytest.mark.parametrize("k", range(len("timestamp_sample")))
def test_flips_in_sensor_accel_timestamp_sample_name_are_exact_or_warned(intact, tmp_path, k):
    """Leftover: 'timestamp_sample' -> 'timestamp[sample' (pyulog reads '[' as an array) left
    sensor_accel timed by its log time: the selected IMU's temperature, interpolated from it,
    moved by 1.3e-4 °C without a word. Every single-bit flip of the name is exact or warned."""
    raw, good = intact["sample_log_small.ulg"]
    at = raw.find(b"timestamp_sample", raw.find(b"sensor_accel:")) + k
    for bit in range(8):
        read_flipped(raw, [(at, bit)], tmp_path / "ts.ulg", good)
