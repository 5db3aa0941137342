"""PX4 ULog (.ulg) → IMU samples, read with pyulog.

Sources (docs/flight-logs.md): ``sensor_combined`` (the selected IMU at full logging rate:
``gyro_rad``, ``accelerometer_m_s2``; the gyro's ``timestamp`` is the sample time),
``sensor_accel`` + ``sensor_gyro`` per instance (``timestamp_sample``, ``temperature``; the gyro
interpolated onto the accelerometer's instants), and the raw FIFO topics ``sensor_accel_fifo`` +
``sensor_gyro_fifo`` (int16 ``x/y/z[32]`` × ``scale``, ``samples`` per message ``dt`` µs apart,
``timestamp_sample`` taken as the newest sample). All are FRD; timestamps µs since boot.
``vehicle_attitude`` (q: FRD → NED, EKF2) is the log's attitude reference.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
from pathlib import Path

import numpy as np

from imucal._numba import njit
from imucal.errors import ImucalError
from imucal.io.file_magic import ULOG_MAGIC
from imucal.logs.common import (
    FRD_FRAME_NOTE,
    LogImu,
    LostSource,
    Source,
    SourceSelection,
    choose,
    clean_aux,
    cut_in_definitions,
    describe_stream,
    frd_ned_to_sensor_enu,
    frd_to_sensor,
    lost_warning,
    near_name,
    parameter_text,
    placeholder_temperature,
)

MAGIC = ULOG_MAGIC
TOPICS = ["sensor_combined", "sensor_accel", "sensor_gyro", "sensor_accel_fifo",
          "sensor_gyro_fifo", "vehicle_attitude", "sensor_selection"]
"""The topics imucal parses (pyulog skips every other topic's data)."""
RELATIVE_TIMESTAMP_INVALID = 2147483647
"""sensor_combined.accelerometer_timestamp_relative when the accelerometer value is invalid."""
PARAMETERS = ("IMU_GYRO_RATEMAX", "IMU_INTEG_RATE", "IMU_GYRO_CUTOFF", "IMU_ACCEL_CUTOFF",
              "IMU_GYRO_DNF_EN", "SDLOG_PROFILE", "SENS_BOARD_ROT", "SENS_BOARD_X_OFF",
              "SENS_BOARD_Y_OFF", "SENS_BOARD_Z_OFF", "CAL_ACC0_ID", "CAL_GYRO0_ID",
              "CAL_ACC1_ID", "CAL_GYRO1_ID", "CAL_ACC2_ID", "CAL_GYRO2_ID", "TC_A_ENABLE",
              "TC_G_ENABLE")
"""Parameters recorded with an import (what shaped the samples)."""


def is_ulog(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(7) == MAGIC
    except OSError:
        return False


def _vec(d: dict, base: str) -> np.ndarray:
    return np.stack([d[f"{base}[{i}]"] for i in range(3)], axis=-1).astype(np.float64)


def _xyz(d: dict) -> np.ndarray:
    return np.stack([d["x"], d["y"], d["z"]], axis=-1).astype(np.float64)


def _arr(base: str, n: int) -> tuple[str, tuple[tuple[str, ...], ...]]:
    return f"{base}[{n}]", (tuple(f"{base}[{i}]" for i in range(n)),)


_STAMP = ("timestamp_sample", (("timestamp_sample",), ("timestamp",)))
_FIFO = (("timestamp_sample", (("timestamp_sample",),)), ("samples", (("samples",),)),
         ("dt", (("dt",),)), ("scale", (("scale",),)), ("x[…]", (("x[0]",),)),
         ("y[…]", (("y[0]",),)), ("z[…]", (("z[0]",),)))
NEEDS: dict[str, tuple[tuple[str, tuple[tuple[str, ...], ...]], ...]] = {
    "sensor_combined": (("timestamp", (("timestamp",),)), _arr("gyro_rad", 3),
                        _arr("accelerometer_m_s2", 3)),
    "sensor_accel": (_STAMP, ("x", (("x",),)), ("y", (("y",),)), ("z", (("z",),))),
    "sensor_gyro": (_STAMP, ("x", (("x",),)), ("y", (("y",),)), ("z", (("z",),))),
    "sensor_accel_fifo": _FIFO,
    "sensor_gyro_fifo": _FIFO,
    "vehicle_attitude": (_STAMP, _arr("q", 4)),
}
"""The fields imucal reads of each topic: (the name as its definition gives it, the data
columns of which one set must be there). A topic whose data lack one has a damaged format
definition and is no IMU source (or no attitude)."""
FAMILY = {"sensor_combined": "sensor_combined", "sensor_accel": "sensor_accel",
          "sensor_gyro": "sensor_accel", "sensor_accel_fifo": "sensor_accel_fifo",
          "sensor_gyro_fifo": "sensor_accel_fifo"}
"""The source (--topic) each IMU topic belongs to."""
OPTIONAL = {"sensor_combined": ("accelerometer_timestamp_relative",),
            "sensor_accel": ("timestamp_sample", "temperature", "device_id"),
            "sensor_gyro": ("timestamp_sample",), "sensor_accel_fifo": ("device_id",),
            "sensor_selection": ("accel_device_id",), "vehicle_attitude": ("timestamp_sample",)}
"""Fields imucal reads when a topic has them (it does without them otherwise): one missing with
a field one bit from its name in its place is a damaged definition, and warned."""
MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")
"""The ULog message types (docs: the ULog file format); any other byte is lost sync."""


def missing_field(d: dict, topic: str) -> str | None:
    """The first field imucal needs that the topic's data lack (as its definition would name
    it: ``gyro_rad[3]``), or None."""
    for shown, options in NEEDS.get(topic, ()):
        if not any(all(f in d for f in opt) for opt in options):
            return shown
    return None


def bad_definition(ulog, topic: str) -> str | None:
    """What is wrong with a topic's format definition, that pyulog could not decode its data
    (None: nothing found)."""
    known = set(getattr(ulog, "_UNPACK_TYPES", {})) or {
        "int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
        "uint64_t", "float", "double", "bool", "char"}
    fmt = ulog.message_formats.get(topic)
    if fmt is None:
        return "the log has no format definition for it (damaged definition?)"
    for ftype, _n, fname in fmt.fields:
        if ftype not in known and ftype not in ulog.message_formats:
            return (f"its format definition names an unknown type {ftype!r} (field {fname}; "
                    "damaged definition?)")
    if "timestamp" not in [f[2] for f in fmt.fields]:
        near = near_name("timestamp", [f[2] for f in fmt.fields])
        return ("its format definition has no timestamp field" +
                (f" ({near!r}, one bit from it, instead)" if near else "") +
                ", which pyulog needs to read it (damaged definition?)")
    return None


class Scan:
    """A walk over a damaged ULog's messages (only when pyulog reports corruption): where the
    message sequence first breaks, and how many data messages each subscription has."""

    def __init__(self, data: bytes | mmap.mmap, starts: list[int]):
        self.size = len(data)
        self.break_at: int | None = None
        self.before_data = True
        self.subs: dict[int, tuple[str, int]] = {}
        self.counts: dict[int, int] = {}
        self.retyped: list[tuple[int, int, tuple[str, int] | None]] = []
        """(offset, type byte, topic and instance) of each data message whose type byte alone
        is damaged (:meth:`_data_message`; the messages after it chain on): pyulog skips a
        message of a type it does not know without a word."""
        self.sizes: dict[int, int] = {}
        """The size of each subscription's data messages (the first one's)."""
        self.break_topic: tuple[str, int, int] | None = None
        """(topic, instance, type byte) when the message where the sequence breaks is, by its
        id and size, a data message of a subscription (its type byte damaged)."""
        self.spans: list[tuple[int, int]] = []
        """(start, end) of each stretch of damaged bytes: from where the message sequence breaks
        to where a chain of sound messages resumes (or the section ends) — what pyulog must
        skip to read on from the next valid message (:func:`_past_damage`)."""
        self.straddling: list[tuple[int, int]] = []
        """(offset, message id) of each data message that ends where the message sequence
        breaks, in every section: the damage begins in it or right after it. Its header and
        size are sound, so pyulog reads it as a sample, with the damaged bytes as values."""
        bounds = sorted({x for x in starts if x < self.size}) + [self.size]
        counts, sizes = self.counts, self.sizes
        for start, end in zip(bounds[:-1], bounds[1:], strict=True):
            pos = start
            last = -1  # the offset of the last whole data message
            while pos + 3 <= end:
                size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
                if kind == 0x44 and size >= 2 and pos + 3 + size <= end:
                    # a whole data message, the bulk of a log: what the branches below do
                    # with it, without their tests (one walk over a small log is ≈ 45 ms)
                    self.before_data = False
                    mid = data[pos + 3] | data[pos + 4] << 8
                    counts[mid] = counts.get(mid, 0) + 1
                    if mid not in sizes:
                        sizes[mid] = size
                    last = pos
                    pos += 3 + size
                    continue
                if (kind not in MESSAGE_TYPES or kind in (0x4C, 0x46)
                        and self._not_a(data, pos, kind)) and \
                        (sub := self._data_message(data, pos, kind, size)) is not None and \
                        self._chains(data, pos + 3 + size, end):
                    self.retyped.append((pos, kind, sub))
                    pos += 3 + size
                    continue
                if kind not in MESSAGE_TYPES or size == 0:
                    if self.break_at is None:
                        self.break_at = pos
                        mid = data[pos + 3] | data[pos + 4] << 8 if pos + 5 <= end else -1
                        if mid in self.subs and self.sizes.get(mid, size) == size and \
                                2 <= size <= 10000 and self._chains(data, pos + 3 + size, end):
                            self.break_topic = (*self.subs[mid], kind)
                    self._note_straddling(data, last, pos)
                    self._later_breaks(data, pos, end)
                    break
                body = pos + 3
                if body + size > end:
                    break  # cut short (or a section its logger never finished)
                if kind == 0x41 and size > 3:  # 'A': multi_id u8, msg_id u16, name
                    mid = data[body + 1] | data[body + 2] << 8
                    name = data[body + 3: body + size].decode("latin-1")
                    self.subs[mid] = (name, data[body])
                elif kind == 0x44 and size >= 2:  # 'D': msg_id u16, payload
                    self.before_data = False
                    mid = data[body] | data[body + 1] << 8
                    self.counts[mid] = self.counts.get(mid, 0) + 1
                    self.sizes.setdefault(mid, size)
                elif kind == 0x4C:
                    self.before_data = False
                pos = body + size

    def _later_breaks(self, data, pos: int, end: int) -> None:
        """The data messages that end at the breaks after the one at ``pos`` in a section
        (:attr:`straddling`), walking on from where a chain of sound messages resumes (as
        pyulog resyncs). Only these are collected: the counts stop at the section's first
        break."""
        while True:
            broken = pos
            pos += 1
            while pos + 3 <= end and not (data[pos + 2] in MESSAGE_TYPES and
                                          (data[pos] | data[pos + 1] << 8) and
                                          self._chains(data, pos, end)):
                pos += 1
            self.spans.append((broken, pos if pos + 3 <= end else end))
            last = -1
            while pos + 3 <= end:
                size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
                if kind not in MESSAGE_TYPES and self._data_message(data, pos, kind, size) \
                        and self._chains(data, pos + 3 + size, end):
                    pos += 3 + size  # a damaged type byte alone, skipped as in the first walk
                    continue
                if kind not in MESSAGE_TYPES or size == 0:
                    break
                if pos + 3 + size > end:
                    return
                if kind == 0x44 and size >= 2:
                    last = pos
                pos += 3 + size
            if pos + 3 > end:
                return
            self._note_straddling(data, last, pos)

    def _note_straddling(self, data, last: int, pos: int) -> None:
        """Note the data message at ``last`` (-1: none) in :attr:`straddling` when it ends at
        ``pos``, where the message sequence breaks."""
        if last >= 0 and last + 3 + (data[last] | data[last + 1] << 8) == pos:
            self.straddling.append((last, data[last + 3] | data[last + 4] << 8))

    def _data_message(self, data, pos: int, kind: int, size: int) -> tuple[str, int] | None:
        """The subscription of a data message whose type byte is damaged (one bit from 'D'):
        its id is a subscription's and its size that of the subscription's data messages (or,
        before the first of them, below pyulog's 10000); None when it is not one."""
        if bin(kind ^ 0x44).count("1") != 1 or not 2 <= size <= 10000:
            return None
        mid = data[pos + 3] | data[pos + 4] << 8
        if mid not in self.subs or self.sizes.get(mid, size) != size:
            return None
        return self.subs[mid]

    def _not_a(self, data, pos: int, kind: int) -> bool:
        """A data message whose type byte was flipped into another known type's (logging 'L'
        or format 'F', one bit from 'D'), told by what it holds: after the data have begun, a
        logging message's level is an ASCII digit '0'…'7' and its message text, as a format
        definition's "name:fields" is text, so a data message of a subscribed id read as one
        is not."""
        if self.before_data or kind not in (0x4C, 0x46):
            return False
        size, body = data[pos] | data[pos + 1] << 8, pos + 3
        if size < 2:
            return False
        if kind == 0x4C:  # level, u64 timestamp, text (without control characters)
            text = bytes(data[body + 9 : body + size])
            return not 0x30 <= data[body] <= 0x37 or any(c < 32 and c not in (9, 10, 13)
                                                         for c in text)
        text = bytes(data[body : body + size])
        return b":" not in text or any(c < 32 or c > 126 for c in text)

    @staticmethod
    def _chains(data, pos: int, end: int, count: int = 8) -> bool:
        """Whether ``count`` sound messages (a known type, a size that fits) follow from
        ``pos``, or the section ends there."""
        for _ in range(count):
            if pos == end:
                return True
            if pos + 3 > end:
                return False
            size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
            if kind not in MESSAGE_TYPES or size == 0 or pos + 3 + size > end:
                return False
            pos += 3 + size
        return True

    def retyped_words(self) -> str:
        """The messages with a damaged type byte, for the warning ("" if none)."""
        if not self.retyped:
            return ""
        data_topics = sorted({f"{sub[0]}[{sub[1]}]" for _p, _k, sub in self.retyped if sub})
        pos, kind, sub = self.retyped[0]
        n = len(self.retyped)
        first = f"a data message of {sub[0]}[{sub[1]}], by its id and size" if sub else \
            "a message"
        topics = f"; data messages lost: {', '.join(data_topics)}" if data_topics else ""
        what = (f"'{chr(kind)}', which its contents are not" if kind in MESSAGE_TYPES else
                "not one of ULog's")
        return (f"{n} message{'s' * (n != 1)} with a damaged type byte (the first at byte "
                f"{pos}: {first}, type 0x{kind:02x}, {what}){topics}")

    def where(self) -> str:
        if self.break_at is None:
            return ""
        part = ("in the data" if not self.before_data else
                "at the start of the data, before its first data message" if self.subs else
                "in the definitions, before any data")
        what = ""
        if self.break_topic is not None:
            topic, inst, kind = self.break_topic
            what = (f", at a data message of {topic}[{inst}] (by its id and size) whose type "
                    f"byte is damaged (0x{kind:02x})")
        return f"its message sequence breaks at byte {self.break_at} of {self.size}, {part}{what}"


def _t_sample(d: dict) -> np.ndarray:
    return (d["timestamp_sample"] if "timestamp_sample" in d else d["timestamp"]) * 1e-6


def _interp3(t: np.ndarray, tp: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, tp, v[:, i]) for i in range(3)], axis=-1)


def _unroll_fifo(d: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(t_s, N×3 SI values, device ids or None when the topic has none) of every sample of a
    *_fifo topic."""
    n = d["samples"].astype(np.int64)
    k_max = max(int(n.max()) if n.size else 0, 1)
    have = [k for k in range(k_max) if f"x[{k}]" in d]
    if not have:
        raise ImucalError("a FIFO topic without x[0..]: unknown layout")
    k_max = min(k_max, len(have))
    vals = np.stack([np.stack([d[f"{a}[{k}]"] for k in range(k_max)], axis=1)
                     for a in "xyz"], axis=-1).astype(np.float64)  # M×K×3
    vals *= d["scale"].astype(np.float64)[:, None, None]
    k = np.arange(k_max)
    valid = k[None, :] < n[:, None]
    t_last = d["timestamp_sample"].astype(np.float64)
    t = (t_last[:, None] - (n[:, None] - 1 - k[None, :]) * d["dt"].astype(np.float64)[:, None])
    dev = np.broadcast_to(d["device_id"][:, None], valid.shape) if "device_id" in d else None
    return t[valid] * 1e-6, vals[valid], (dev[valid] if dev is not None else None)


def _pair(accel: tuple, gyro: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer instants, with the gyro interpolated onto them (inside the gyro's span)."""
    ta, a = accel
    tg, g = gyro
    order = np.argsort(tg, kind="stable")
    tg, g = tg[order], g[order]
    inside = (ta >= tg[0]) & (ta <= tg[-1])
    ta, a = ta[inside], a[inside]
    return ta, a, _interp3(ta, tg, g)


def message_walk_end_reference(buf: np.ndarray, start: int) -> int:
    """Where a walk over the ULog messages from ``start`` ends: every message is a u16 payload
    size, a u8 type and the payload, so a complete file ends exactly at its size and a file cut
    inside a message ends beyond it (plain Python; :func:`message_walk_end` is compiled)."""
    pos, n = start, buf.size
    while pos + 3 <= n:
        pos += 3 + int(buf[pos]) + (int(buf[pos + 1]) << 8)
    return pos if pos >= n else n + 1  # a partial 1–2 byte header is cut short too


@njit(cache=True)
def message_walk_end(buf: np.ndarray, start: int) -> int:
    pos, n = start, buf.size
    while pos + 3 <= n:
        pos += 3 + np.int64(buf[pos]) + (np.int64(buf[pos + 1]) << 8)
    return pos if pos >= n else n + 1


SMALL_LOG_BYTES = 8 << 20
"""Below this the walk runs in plain Python (a few ms per MB, less than pyulog's own parse and
than loading numba to compile it: issue 19 item 3); above it, compiled."""


def _walk_end_bytes(data: bytes, start: int) -> int:
    """:func:`message_walk_end_reference` over ``bytes`` (indexing bytes is the fast plain way)."""
    pos, n = start, len(data)
    while pos + 3 <= n:
        pos += 3 + data[pos] + (data[pos + 1] << 8)
    return pos if pos >= n else n + 1


def appended_offsets(head: bytes) -> list[int]:
    """The appended-data offsets of a ULog's flag-bits message (the first after the 16-byte
    header: compat[8], incompat[8] — bit 0 of incompat[0] "data appended" — offsets u64[3])."""
    if len(head) < 16 + 3 + 40 or head[18] != ord("B") or not head[19 + 8] & 1:
        return []
    return [o for o in struct.unpack_from("<3Q", head, 19 + 16) if o]


def cut_short(path: Path) -> bool:
    """A ULog has no end marker: it was cut short when its last message is incomplete. A log
    with appended data (a section written after the first, at the offsets its flag bits name)
    was cut short when an offset lies at or beyond its end, or when the walk from the last
    offset ends beyond it (the first section may end in a message its logger never finished:
    the appended data starts at the offset regardless)."""
    size = path.stat().st_size
    if size <= 16:
        return False
    with open(path, "rb") as f:
        offsets = appended_offsets(f.read(64))
    if any(o >= size for o in offsets):
        return True
    start = max(offsets, default=16)
    if size <= SMALL_LOG_BYTES:
        data = path.read_bytes()
        return _walk_end_bytes(data, start) > len(data)
    buf = np.fromfile(path, np.uint8)
    return message_walk_end(buf, start) > buf.size


def _logged_topics(path: Path) -> list[str]:
    """Every topic with data (a full parse: only for the message of a log without IMU data)."""
    from pyulog import ULog

    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            return sorted({d.name for d in ULog(str(path)).data_list})
    except Exception:  # noqa: BLE001
        return []


def _any_imu(data: dict) -> bool:
    """Whether pyulog read data of a topic pair that makes an IMU source."""
    have = {t for t, _ in data}
    return "sensor_combined" in have or {"sensor_accel", "sensor_gyro"} <= have or \
        {"sensor_accel_fifo", "sensor_gyro_fifo"} <= have


def _scan(path: Path) -> Scan:
    """:class:`Scan` of a ULog's sections (the first from the header, then each appended)."""
    with open(path, "rb") as f:
        starts = [16, *appended_offsets(f.read(64))]
        if path.stat().st_size <= 16:
            return Scan(b"", [0])
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
            return Scan(m, starts)


FILLER_TYPE = 0x7E
"""The type of the messages :func:`_past_damage` writes over damaged bytes: no ULog type
(MESSAGE_TYPES), so pyulog skips each by its size as a message type newer than it knows,
without calling it corruption."""
FILLER_MAX = 10000
"""pyulog takes a message longer than this for corruption: the largest filler message body."""


def _fill(buf: bytearray, start: int, end: int) -> bool:
    """Write filler messages (:data:`FILLER_TYPE`, zero bodies of 1…10000 bytes) over
    ``buf[start:end]``; False (nothing written) when fewer than 4 bytes, too few for one."""
    if end - start < 4:
        return False
    pos = start
    while pos < end:
        size = min(end - pos - 3, FILLER_MAX)
        rest = end - pos - 3 - size
        if 0 < rest < 4:  # leave the last filler a body of at least one byte
            size -= 4 - rest
        buf[pos:pos + 3 + size] = struct.pack("<HB", size, FILLER_TYPE) + bytes(size)
        pos += 3 + size
    return True


def _past_damage(path: Path, scan: Scan, ulog):
    """pyulog's reading of the log with its damaged bytes (:attr:`Scan.spans`) written over by
    messages it skips, so that it reads on from the next valid message after each damage,
    where on the file itself it resyncs byte by byte and may lock onto a false message boundary
    and read nothing more (a zeroed first data message: no data at all; session 11). The
    offsets stay as they are (appended data). None when no span could be filled, or when the
    reading holds fewer data messages of some topic than ``ulog``'s (which is then kept)."""
    from pyulog import ULog

    buf = bytearray(path.read_bytes())
    if not any([_fill(buf, a, b) for a, b in scan.spans]):
        return None
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            again = ULog(io.BytesIO(bytes(buf)), message_name_filter_list=TOPICS)
        except Exception:  # noqa: BLE001 - pyulog raises bare exceptions on damage
            return None

    def counts(u) -> dict:
        return {(d.name, d.multi_id): len(d.data["timestamp"]) if "timestamp" in d.data
                else len(next(iter(d.data.values()), ())) for d in u.data_list}

    before, after = counts(ulog), counts(again)
    if any(after.get(k, 0) < n for k, n in before.items()) or after == before:
        return None
    return again


def _drop_straddling(path: Path, ulog, scan: Scan) -> int:
    """Drop from pyulog's data each message that ends where the message sequence breaks
    (:attr:`Scan.straddling`): its header is sound, so pyulog read it, but the damage that
    breaks the sequence begins inside it (a zeroed block read as accel (0, 0, 0)) or right
    after it; found by its time stamp, read from the file as pyulog reads it. The count of
    messages dropped (docs/flight-logs.md "Damaged logs")."""
    by_id = {d.msg_id: d for d in ulog.data_list}
    dropped = 0
    with open(path, "rb") as f:
        for off, mid in scan.straddling:
            d = by_id.get(mid)
            if d is None or "timestamp" not in d.data:
                continue
            t_off = 0
            for field in d.field_data:
                if field.field_name == "timestamp":
                    break
                t_off += ulog._UNPACK_TYPES[field.type_str][1]
            f.seek(off + 5 + t_off)
            raw = f.read(8)
            if len(raw) < 8:
                continue
            rows = np.flatnonzero(d.data["timestamp"] == struct.unpack("<Q", raw)[0])
            if 0 < rows.size <= 2:
                for k in d.data:
                    d.data[k] = np.delete(d.data[k], rows)
                dropped += 1
    return dropped


def read_ulog(path: Path, sel: SourceSelection) -> LogImu:
    """The selected IMU source of a ULog (see the module docstring)."""
    from pyulog import ULog

    name = str(path)  # the log as the user named it, for the errors
    size = path.stat().st_size if path.is_file() else -1
    if size == 0:  # as every reader words an empty file (docs/flight-logs.md)
        raise ImucalError(f"{name}: the file is empty (0 bytes): the log was not written or "
                          "copied; copy the .ulg from the flight controller's SD card again")
    if 0 < size < 16:
        raise ImucalError(f"{name}: the file is cut short inside its 16-byte ULog header "
                          f"({size} bytes): the log was not written or copied in full; copy the "
                          ".ulg from the flight controller's SD card again")
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stdout(stderr), contextlib.redirect_stderr(stderr):
            ulog = ULog(str(path), message_name_filter_list=TOPICS)
    except Exception as exc:  # noqa: BLE001 - pyulog raises bare exceptions on damage
        walked = _scan(path)
        if not walked.subs and walked.before_data and cut_short(path):
            raise cut_in_definitions(name, size) from None
        raise ImucalError(f"{name}: not a readable ULog ({type(exc).__name__}: {exc}); the file "
                          "is damaged before its first data") from None
    notes: list[str] = []
    warns: list[str] = []
    corrupt = ulog.file_corruption  # said of the file, also when read on past its damage
    data: dict[tuple[str, int], dict] = {(d.name, d.multi_id): d.data for d in ulog.data_list}
    scan: Scan | None = None
    if corrupt:  # read on from the next valid message after each damage (_past_damage)
        scan = _scan(path)
        if scan.spans and (again := _past_damage(path, scan, ulog)) is not None:
            ulog = again
            data = {(d.name, d.multi_id): d.data for d in ulog.data_list}
    lost: list[LostSource] = []

    def lose(topic: str, inst: int, reason: str, held: str) -> None:
        """A topic of an IMU source (or the attitude) that the log holds but cannot be read."""
        if topic == "vehicle_attitude":
            warns.append(f"vehicle_attitude ({held}) cannot be read: {reason}: the log's "
                         "attitude reference is not read")
        elif topic == "sensor_combined":
            lost.append(LostSource(topic, topic, None, reason, held))
        elif topic in FAMILY:
            lost.append(LostSource(f"{topic}[{inst}]", FAMILY[topic], inst, reason, held))

    def unreadable(d: dict, topic: str, inst: int) -> bool:
        miss = missing_field(d, topic)
        if miss is not None:
            n = len(next(iter(d.values()), ()))
            held = f"{n} messages"
            if "timestamp" in d and n > 1:
                held = f"{n} messages at {describe_stream(d['timestamp'] * 1e-6)[0]:.1f} Hz"
            lose(topic, inst, f"no {miss} field in its format definition (damaged definition?)",
                 held)
        return miss is not None

    for (topic, inst), d in sorted(data.items()):
        bases = {k.split("[")[0] for k in d} | set(d)  # a flip to "[" splits a name
        for f in OPTIONAL.get(topic, ()):
            if f not in d and (near := near_name(f, bases)) is not None:
                warns.append(f"{topic}[{inst}]: no {f} field ({near!r} instead, a damaged "
                             "spelling of it) in its format definition (damaged definition?): "
                             "read without it")
    for topic in ("sensor_combined", "vehicle_attitude", "sensor_selection"):
        insts = sorted(i for t, i in data if t == topic)
        if insts and insts[0] != 0:  # PX4 logs these once, as instance 0
            data[(topic, 0)] = data[(topic, insts[0])]
    damage = ""
    if corrupt or not _any_imu(data) or path.stat().st_size <= SMALL_LOG_BYTES or \
            any(missing_field(d, t) for (t, _), d in data.items() if t in FAMILY):
        if scan is None:
            scan = _scan(path)  # what the log holds that pyulog could not read
        short = []
        for mid, (topic, inst) in sorted(scan.subs.items()):
            n, got = scan.counts.get(mid, 0), len(next(iter(data.get((topic, inst), {}).values()),
                                                       ()))
            if topic in NEEDS and 0 < got < n:
                short.append(f"{topic}[{inst}] {got} of {n}")
        if short and not corrupt:  # pyulog gives up silently at some damage
            warns.append(f"the ULog was read only in part: pyulog stopped at damage and read "
                         f"{', '.join(short[:4])}{' …' if len(short) > 4 else ''} data "
                         "messages; the rest of the log is not read")
        lost_ids = len(set(getattr(ulog, "_missing_message_ids", ()) or ()) - set(scan.subs))
        damage = ", and ".join(x for x in (
            scan.where(),
            lost_ids and f"the data of {lost_ids} logged message id(s) could not be attributed "
                         "to a topic (their subscriptions lie in the damaged part)")
            if x)
        if scan.retyped:  # pyulog skips them silently, or calls a type 0 corruption
            warns.append(f"the ULog is damaged in places: {scan.retyped_words()}: pyulog "
                         f"skipped {'them' if len(scan.retyped) > 1 else 'it'} and read on "
                         "(samples there are missing, counted as gaps)")
        dropped = _drop_straddling(path, ulog, scan) if corrupt else 0
        if corrupt and (scan.break_at is not None or not scan.retyped):
            held = (f"; {dropped} data message{'s' * (dropped != 1)} that end{'s' * (dropped == 1)}"
                    " where the damage begins (read with damaged bytes as values) dropped too"
                    if dropped else "")
            warns.append("the ULog is corrupt in places" + (f" ({damage})" if damage else "")
                         + f": pyulog skipped the damaged bytes and read on{held} (samples "
                         "there are missing, counted as gaps)")
        for mid, (topic, inst) in sorted(scan.subs.items()):
            n = scan.counts.get(mid, 0)
            want = topic if topic in NEEDS else near_name(topic, NEEDS)
            if want is None or not n or (want, inst) in data:
                continue
            if want != topic:
                lose(want, inst, f"its subscription names it {topic!r}, one bit from it "
                                 "(damaged subscription?)", f"{n} messages")
            elif (problem := bad_definition(ulog, topic)) is not None:
                lose(topic, inst, f"none of its data messages could be decoded: {problem}",
                     f"{n} messages")
            else:
                lose(topic, inst, "pyulog read none of the data messages: it gave up or lost "
                                  "them at damage elsewhere in the log, or their size does not "
                                  "match its format definition", f"{n} messages")
    if not corrupt and cut_short(path):
        warns.append("the file is cut short (the recording did not end cleanly): read up to "
                     "its last complete message")
    topics = sorted(ulog.message_formats)
    sources: list[Source] = []
    streams: dict[int, tuple] = {}

    def add(src: Source, t: np.ndarray, a: np.ndarray, g: np.ndarray, temp) -> None:
        sources.append(src)
        streams[id(src)] = (t, a, g, temp)

    if ("sensor_combined", 0) in data and not unreadable(data[("sensor_combined", 0)],
                                                         "sensor_combined", 0):
        d = data[("sensor_combined", 0)]
        t = d["timestamp"] * 1e-6
        ok = np.ones(t.size, bool)
        if "accelerometer_timestamp_relative" in d:
            ok = d["accelerometer_timestamp_relative"] != RELATIVE_TIMESTAMP_INVALID
        rate, dur, gaps = describe_stream(t[ok])
        add(Source("sensor_combined", None, int(ok.sum()), rate, True, True, False, dur, gaps,
                   ("sensor_combined",)),
            t[ok], _vec(d, "accelerometer_m_s2")[ok], _vec(d, "gyro_rad")[ok], None)
        if not ok.all():
            notes.append(f"{int((~ok).sum())} sensor_combined samples without a valid "
                         "accelerometer value skipped")
    temps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for (topic, inst), d in sorted(data.items()):
        if topic != "sensor_accel" or ("sensor_gyro", inst) not in data:
            continue
        dg = data[("sensor_gyro", inst)]
        if unreadable(d, "sensor_accel", inst) | unreadable(dg, "sensor_gyro", inst):
            continue
        ta = _t_sample(d)
        t, a, g = _pair((ta, _xyz(d)), clean_aux(_t_sample(dg), _xyz(dg),
                                                 f"sensor_gyro[{inst}]", "gyro", warns))
        temp = None
        if "temperature" in d:
            keep = (ta >= t[0]) & (ta <= t[-1]) if t.size else np.zeros(ta.size, bool)
            temp = np.asarray(d["temperature"], float)[keep]
            if placeholder_temperature(temp):
                what = "NaN" if np.isnan(temp[0]) else "exactly 0.0 °C"
                notes.append(f"sensor_accel[{inst}]: the temperature is {what} on every sample "
                             "(a placeholder the driver never filled): taken as no temperature")
                temp = None
            elif "device_id" in d and d["device_id"].size:
                tt = clean_aux(ta, d["temperature"], f"sensor_accel[{inst}]", "temperature",
                               notes)
                if tt[0].size:
                    temps[str(int(d["device_id"][0]))] = tt
        rate, dur, gaps = describe_stream(t)
        dev = str(int(d["device_id"][0])) if "device_id" in d and d["device_id"].size else ""
        add(Source("sensor_accel", inst, t.size, rate, True, True, temp is not None, dur, gaps,
                   ("sensor_accel", "sensor_gyro"), dev), t, a, g, temp)
    for (topic, inst), d in sorted(data.items()):
        if topic != "sensor_accel_fifo" or ("sensor_gyro_fifo", inst) not in data:
            continue
        if unreadable(d, "sensor_accel_fifo", inst) | \
                unreadable(data[("sensor_gyro_fifo", inst)], "sensor_gyro_fifo", inst):
            continue
        try:
            ta, a, dev_a = _unroll_fifo(d)
            tg, g, _ = _unroll_fifo(data[("sensor_gyro_fifo", inst)])
        except (KeyError, ImucalError) as exc:
            notes.append(f"sensor_*_fifo instance {inst} skipped: {exc}")
            continue
        t, a, g = _pair((ta, a), clean_aux(tg, g, f"sensor_gyro_fifo[{inst}]", "gyro", warns))
        temp = None
        dev = str(int(dev_a[0])) if dev_a is not None and dev_a.size else ""
        if dev in temps:  # the FIFO topics carry no temperature: the same sensor's sensor_accel
            temp = np.interp(t, *temps[dev])
        rate, dur, gaps = describe_stream(t)
        add(Source("sensor_accel_fifo", inst, t.size, rate, True, True, temp is not None, dur,
                   gaps, ("sensor_accel_fifo", "sensor_gyro_fifo"), dev), t, a, g, temp)

    if not any(s.accel and s.gyro and s.samples for s in sources) and not (lost or damage):
        scan = _scan(path)
        if not scan.subs and scan.before_data:  # no subscription, no data: a copy cut short
            raise cut_in_definitions(name, size, [x for x in FAMILY if x in ulog.message_formats])
        if cut_short(path):  # not a logging configuration to change (session 4, T12)
            subs = sorted({topic for topic, _ in scan.subs.values() if topic in FAMILY})
            defined = [x for x in FAMILY if x in ulog.message_formats]
            if subs or defined:
                why = f"it subscribes to {', '.join(subs)}" if subs else \
                    f"it defines the format of {', '.join(defined)}"
                raise ImucalError(
                    f"{name}: the file is cut short at byte {path.stat().st_size}, before the "
                    f"first {(subs or defined)[0]} sample ({why}): no IMU data to read; copy the "
                    "whole log from the vehicle again")
        topics = _logged_topics(path) or topics  # for the error: what the log does hold
    src = choose(sources, sel, name, topics, lost, damage)
    if (w := lost_warning(lost, src, sel)) is not None:
        warns.append(w)
    t, a, g, temp = streams[id(src)]
    if src.topic == "sensor_combined" and ("sensor_selection", 0) in data:
        sd = data[("sensor_selection", 0)]
        dev = str(int(sd["accel_device_id"][-1])) if "accel_device_id" in sd else ""
        if dev in temps:
            temp = np.interp(t, *temps[dev])
            src.temperature = True
            notes.append(f"temperature from sensor_accel of the selected IMU (device {dev}), "
                         "interpolated onto the samples")
    meta = {"format": "PX4 ULog", "source": src.label}
    info = ulog.msg_info_dict
    for key in ("sys_name", "ver_hw", "ver_hw_subtype", "ver_sw", "ver_sw_release", "sys_uuid",
                "sys_os_name", "time_ref_utc"):
        if key in info:
            meta[key] = str(info[key])
    params = ulog.initial_parameters
    for p in PARAMETERS:
        if p in params:
            meta[f"param.{p}"] = parameter_text(params[p]) if isinstance(params[p], float) \
                else str(params[p])
    if src.device_id:
        meta["device_id"] = src.device_id
    for s in sources:
        meta[f"rate_hz.{s.label}"] = f"{s.rate_hz:.3f}"
    att_t = att_q = None
    att_topic = ""
    if ("vehicle_attitude", 0) in data and not unreadable(data[("vehicle_attitude", 0)],
                                                          "vehicle_attitude", 0):
        d = data[("vehicle_attitude", 0)]
        q = np.stack([d[f"q[{i}]"] for i in range(4)], axis=-1).astype(np.float64)
        ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        if ok.any():
            att_t, att_q = _t_sample(d)[ok], frd_ned_to_sensor_enu(q[ok])
            att_topic = "vehicle_attitude"
    if ulog.dropouts:
        lost_ms = sum(x.duration for x in ulog.dropouts)
        warns.append(f"the logger dropped data {len(ulog.dropouts)} time(s) ({lost_ms} ms)")
    return LogImu(t_s=t, accel=frd_to_sensor(a), gyro=frd_to_sensor(g), temp=temp, source=src,
                  sources=sources, format="PX4 ULog", frame=FRD_FRAME_NOTE,
                  time_base="PX4 timestamp, µs since boot", attitude_t_s=att_t,
                  attitude_q=att_q, attitude_topic=att_topic, metadata=meta, notes=notes, warnings=warns,
                  topics=topics)
