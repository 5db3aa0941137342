"""ROS 2 bags (a bag directory, or one .mcap / .db3 file) → IMU samples, read with rosbags.

Every ``sensor_msgs/msg/Imu`` topic is a source (instances in topic order). ROS body frames are
FLU (REP 103: x forward, y left, z up), which reads +g on z flat like imucal's sensor frame, so the
vectors are taken as they are. Time is ``header.stamp`` (the log time where stamps are zero, or
the same on every message).
An orientation the IMU reports (``orientation_covariance[0] != −1``, REP 145: sensor → ENU) is
the log's attitude reference.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypedDict

import numpy as np

from imucal.errors import ImucalError
from imucal.logs.common import LogImu, Source, SourceSelection, choose, describe_stream

IMU_TYPE = "sensor_msgs/msg/Imu"


def storage_kind(path: Path) -> str | None:
    """A bag file's storage by its content ("rosbag1", "sqlite", "mcap": the keys of
    imucal.io.file_magic.BAG_STORAGE_SUFFIX), else by its suffix (a damaged header: the reader
    then names the damage); None for a folder or a file that is neither."""
    from imucal.io.file_magic import BAG_STORAGE_SUFFIX, content_kind

    if not path.is_file():
        return None
    content = content_kind(path)
    if content in BAG_STORAGE_SUFFIX:
        return content
    by_suffix = {suffix: kind for kind, suffix in BAG_STORAGE_SUFFIX.items()}
    return by_suffix.get(path.suffix.lower())


def bag_format(path: Path) -> str:
    """The format a bag is reported as (`info`'s ``format``, the ``<format>:`` of a source):
    "ros1 bag" for a ROS 1 bag, by its content (a ``#ROSBAG V2.0`` file, under any name), else
    "ros2 bag" (a bag folder, a .db3, an MCAP). Until session 11 every bag read "ros2 bag"."""
    return "ros1 bag" if storage_kind(path) == "rosbag1" else "ros2 bag"


def bag_path(path: Path) -> Path:
    """What rosbags opens: the bag directory (a .db3 file's folder, when it holds the bag's
    metadata.yaml), or the file."""
    if storage_kind(path) == "sqlite" and path.suffix.lower() == ".db3" and \
            (path.parent / "metadata.yaml").exists():
        return path.parent
    lone = lone_storage(path)
    return lone if lone is not None else path


def lone_storage(path: Path) -> Path | None:
    """The one .mcap or .db3 bag file of a bag folder that has no metadata.yaml (rosbag2
    writes it when the recording closes: a ``ros2 bag record`` killed leaves the folder
    without it; T11-1), None for anything else."""
    if not path.is_dir() or (path / "metadata.yaml").exists():
        return None
    files = [p for p in path.iterdir() if p.suffix.lower() in (".mcap", ".db3") and p.is_file()]
    if len(files) != 1 or storage_kind(files[0]) not in ("mcap", "sqlite"):
        return None
    if storage_kind(files[0]) == "mcap":
        from imucal.session import schema as ss

        topics = mcap_imu_topics(files[0]) or mcap_stream_topics(files[0]) or {}
        if IMU_TYPE not in topics.values() or ss.SAMPLE_TOPIC in topics or \
                ss.SAMPLE_BLOCK_TOPIC in topics:
            return None
    return files[0]


@contextmanager
def openable(path: Path) -> Iterator[Path]:
    """``path`` under the name rosbags opens it by: it picks its reader by the suffix (ROS 1
    for ``.bag``, else ROS 2 by ``.db3`` / ``.mcap``), so a bag saved under another name (a
    ROS 1 bag as ``.dat``, an MCAP as ``.bag``) is opened through a link named as its content
    is (a copy where no link can be made), in a folder removed afterwards."""
    import os
    import shutil
    import tempfile

    from imucal.io.file_magic import BAG_STORAGE_SUFFIX

    kind = storage_kind(path)
    suffix = BAG_STORAGE_SUFFIX.get(kind or "")
    if suffix is None or path.suffix == suffix:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="imucal-bag-") as tmp:
        named = Path(tmp) / (path.stem + suffix)
        try:
            os.symlink(path.resolve(), named)
        except OSError:
            shutil.copyfile(path, named)
        yield named


def is_bag_dir(path: Path) -> bool:
    """A bag folder: its metadata.yaml, or (a recording killed before it was written) one bag
    file (:func:`lone_storage`)."""
    return path.is_dir() and ((path / "metadata.yaml").exists() or
                              lone_storage(path) is not None)


_TAIL = 1 + 8 + 20 + 8
"""An MCAP file's footer record (opcode, length, summary start, summary offset start, CRC)
and its closing magic."""
_RECORD_LIMIT = 4 << 30
"""The mcap library's default record_size_limit (a longer record: an error)."""


def mcap_imu_topics(path: Path) -> dict[str, str] | None:
    """topic → schema name of an MCAP file's channels from its summary (None: no summary, or
    one that cannot be read: a damaged or unindexed file, which the session reader judges).
    Read as the mcap library's ``make_reader(f).get_summary()`` reads it — the footer's fields
    before the closing magic, then the records from its summary start to the footer, each
    record's fields parsed from its start and its declared length skipped past them — by
    imucal's own record parser (Schema and Channel records; the others skipped): importing the
    library and parsing every summary record cost ≈ 25 ms of each command on a session
    (issue 19 item 3). :func:`mcap_imu_topics_reference` is the library's, kept for the test
    that they agree (tests/test_logs.py, damaged footers and summaries too)."""
    found = _summary_records(path)
    if found is None:
        return None
    schemas, channels = found
    return {topic: schemas.get(sid, "") for topic, sid, _enc in channels.values()}


def _summary_records(path: Path) -> tuple[dict[int, str], dict[int, tuple[str, int, str]]
                                          ] | None:
    """(schema id → name, channel id → (topic, schema id, message encoding)) of an MCAP
    file's summary (:func:`mcap_imu_topics`), None when it has none that can be read."""
    import struct

    from imucal.session import records as mr

    try:
        with open(path, "rb") as f:
            size = f.seek(0, 2)
            if size < _TAIL:
                return None
            f.seek(size - _TAIL)
            tail = f.read(_TAIL)
            op, length, start = struct.unpack_from("<BQQ", tail)
            if op != mr.OP_FOOTER or length > _RECORD_LIMIT or start == 0:
                return None
            f.seek(start)
            data = f.read()
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, int, str]] = {}
        pos = 0
        while True:
            op, length = struct.unpack_from("<BQ", data, pos)
            if length > _RECORD_LIMIT:
                return None
            cur = mr.Cursor(data, pos + 9)
            if op == mr.OP_FOOTER:
                return schemas, channels
            if op == mr.OP_SCHEMA:
                sid, name = cur.u16(), cur.str()
                cur.str(), cur.bytes32()
                schemas[sid] = name
            elif op == mr.OP_CHANNEL:
                cid, sid, topic = cur.u16(), cur.u16(), cur.str()
                enc = cur.str()
                cur.string_map()
                channels[cid] = (topic, sid, enc)
            pos = max(pos + 9 + length, cur.pos)
            if pos + 9 > len(data):
                return None
    except (OSError, ValueError, struct.error):  # UnicodeDecodeError is a ValueError
        return None


def mcap_imu_topics_reference(path: Path) -> dict[str, str] | None:
    """:func:`mcap_imu_topics` by the mcap library (what it was; its plain version)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - a damaged or unindexed file: let the session reader judge
        return None
    if summary is None:
        return None
    return {c.topic: (summary.schemas[c.schema_id].name if c.schema_id in summary.schemas
                      else "") for c in summary.channels.values()}


def _layout(frame_len: int) -> np.dtype:
    """The CDR (little-endian) layout of a sensor_msgs/msg/Imu whose frame_id has
    ``frame_len`` bytes (with its NUL)."""
    pad = -(12 + frame_len) % 8
    return np.dtype([("encap", "<u4"), ("sec", "<i4"), ("nanosec", "<u4"), ("n", "<u4"),
                     ("frame", f"V{frame_len + pad}"), ("orientation", "<f8", (4,)),
                     ("orientation_covariance", "<f8", (9,)), ("angular_velocity", "<f8", (3,)),
                     ("angular_velocity_covariance", "<f8", (9,)),
                     ("linear_acceleration", "<f8", (3,)),
                     ("linear_acceleration_covariance", "<f8", (9,))])


class _ImuMessages(TypedDict):
    """One Imu topic's messages, decoded (:func:`_decode`)."""

    stamp: np.ndarray
    """header.stamp, ns (int64)."""
    q: np.ndarray
    """orientation, N×4, x y z w."""
    qcov: np.ndarray
    """orientation_covariance[0] (−1: no orientation)."""
    gyro: np.ndarray
    accel: np.ndarray
    frame: str
    """header.frame_id (of the last message)."""


def _decode(reader, con, raws: list[bytes], log_ns: np.ndarray) -> _ImuMessages:
    """stamp (ns), orientation (x y z w), its covariance[0], gyro, accel, frame_id of the
    messages: with numpy when they are plain little-endian CDR of one size, else one by one."""
    cdr = getattr(con.ext, "serialization_format", None) == "cdr"  # ROS 1 bags are not CDR
    if cdr and raws and all(len(r) == len(raws[0]) for r in raws) and raws[0][:2] == b"\x00\x01":
        n = int.from_bytes(raws[0][12:16], "little")
        dt = _layout(n)
        if dt.itemsize == len(raws[0]):
            rec = np.frombuffer(b"".join(raws), dt)
            return {"stamp": rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nanosec"],
                    "q": rec["orientation"].copy(), "qcov": rec["orientation_covariance"][:, 0],
                    "gyro": rec["angular_velocity"].copy(),
                    "accel": rec["linear_acceleration"].copy(),
                    "frame": raws[0][16 : 16 + n - 1].decode("utf-8", "replace")}
    rows = []
    frame = ""
    for raw in raws:
        m = reader.deserialize(raw, con.msgtype)
        frame = m.header.frame_id
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        rows.append([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                     o.x, o.y, o.z, o.w, m.orientation_covariance[0], w.x, w.y, w.z, a.x, a.y, a.z])
    arr = np.array(rows, dtype=np.float64).reshape(-1, 12)
    stamp = np.array([r[0] for r in rows], dtype=np.int64)
    return {"stamp": stamp, "q": arr[:, 1:5], "qcov": arr[:, 5], "gyro": arr[:, 6:9],
            "accel": arr[:, 9:12], "frame": frame}


class McapStream:
    """What an MCAP file without its summary (a recording cut short: a ``ros2 bag record``
    killed by a crash or power loss) holds, walked record by record from its start: its
    schemas, channels and messages up to the last complete one — the complete chunks, and the
    complete records of a chunk cut short (its start, decompressed as far as it goes)."""

    def __init__(self) -> None:
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int, str]] = {}
        """channel id → (topic, schema id, message encoding)."""
        self.messages: dict[int, tuple[list[bytes], list[int]]] = {}
        """channel id → (message bodies, log times in ns)."""
        self.end = 8
        """The byte after the last complete record read."""
        self.ended = False
        """Whether the walk reached the data section's end (DataEnd, Footer): not cut short."""
        self.bad_chunks: list[int] = []
        """The offsets of complete chunks that failed their CRC or did not decompress: their
        messages skipped."""
        self.broken_chunks: list[int] = []
        """The offsets of chunks whose records stop parsing before their end (damage in a chunk
        without a CRC): the rest of each skipped, and the message before the damage dropped."""
        self.dropped = 0
        """Messages dropped as the one the damage may begin in (:attr:`broken_chunks`)."""

        self.sizes: dict[int, int] = {}
        """The record length of each channel's first message (an Imu message's is fixed)."""
        self.last: tuple[int, int] | None = None
        """(channel, end in its records) of the last message the walk took."""

    def topics(self) -> dict[str, str]:
        return {topic: self.schemas.get(sid, "") for topic, sid, _enc in self.channels.values()}

    def count(self) -> int:
        return sum(len(m[0]) for m in self.messages.values())


def _walk_records(data, stream: McapStream, first_message: bool, chunk: bool = False,
                  start: int = 0) -> tuple[int, bool]:
    """Schema, Channel and Message records of ``data`` (a chunk's records, or the file from
    byte 8) into ``stream``: (the end of the last complete record, whether to stop: a message
    seen when ``first_message``, or the data section's end). In a ``chunk`` only those three
    kinds may stand, a message's channel declared before it: any other record is damage, where
    the walk stops."""
    import struct

    from imucal.session import records as mr

    pos = start
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if length > _RECORD_LIMIT or body + length > len(data):
            break
        if chunk and (op not in (mr.OP_SCHEMA, mr.OP_CHANNEL, mr.OP_MESSAGE) or
                      op == mr.OP_MESSAGE and (length < 22 or
                                               data[body] | data[body + 1] << 8
                                               not in stream.channels)):
            break
        cur = mr.Cursor(data, body)
        if op == mr.OP_SCHEMA:
            sid, sname = cur.u16(), cur.str()
            stream.schemas[sid] = sname
        elif op == mr.OP_CHANNEL:
            cid, sid, topic, enc = cur.u16(), cur.u16(), cur.str(), cur.str()
            stream.channels[cid] = (topic, sid, enc)
        elif op == mr.OP_MESSAGE:
            cid, _seq, log_ns = cur.u16(), cur.u32(), cur.u64()
            cur.u64()  # publish time
            if cid in stream.channels and \
                    stream.schemas.get(stream.channels[cid][1]) == IMU_TYPE:  # Imu's only
                raws, times = stream.messages.setdefault(cid, ([], []))
                raws.append(bytes(data[cur.pos:body + length]))
                times.append(log_ns)
                stream.last = (cid, pos + 9 + length)
                stream.sizes.setdefault(cid, length)
            if first_message:
                return body + length, True
        elif op in (mr.OP_DATA_END, mr.OP_FOOTER):
            return body + length, True
        pos = body + length
    return pos, False


def _resync(data, pos: int, stream: McapStream) -> int | None:
    """Where a chunk's records resume after damage at ``pos``: the first Message record after
    it of a declared channel, of that channel's message length, that the next record chains on
    from (a record of a chunk's kinds that fits, or the chunk's end); None when there is none."""
    import struct

    candidates = np.flatnonzero(np.frombuffer(data, np.uint8)[pos + 1:] == 0x05) + pos + 1
    for p in candidates.tolist():
        if p + 11 > len(data):
            return None
        length = struct.unpack_from("<Q", data, p + 1)[0]
        cid = data[p + 9] | data[p + 10] << 8
        if cid not in stream.channels or stream.sizes.get(cid, length) != length or \
                length < 22 or p + 9 + length > len(data):
            continue
        q = p + 9 + length
        if q == len(data):
            return p
        if q + 9 <= len(data) and data[q] in (0x03, 0x04, 0x05) and \
                q + 9 + struct.unpack_from("<Q", data, q + 1)[0] <= len(data):
            return p
    return None


def mcap_stream(path: Path, first_message: bool = False) -> McapStream:
    """:class:`McapStream` of an MCAP file (``first_message``: only as far as the first
    message, what tells a ROS bag from an imucal session by its channels)."""
    import struct
    import zlib

    from imucal.session import records as mr

    stream = McapStream()
    if not first_message and (summary := _summary_records(path)) is not None:
        # the summary's schemas and channels: the messages of a chunk read even when the one
        # that declared their channel (the first, as the mcap library writes) is damaged
        stream.schemas, stream.channels = summary
    with open(path, "rb") as f:
        data = f.read(8)
        pos = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = struct.unpack("<BQ", head)
            if length > _RECORD_LIMIT:
                break
            if op != mr.OP_CHUNK:
                data = head + f.read(length)
                end, stop = _walk_records(data, stream, first_message)
                if end < len(data):  # cut inside this record
                    break
                stream.end = pos = pos + len(data)
                if stop:
                    stream.ended = op in (mr.OP_DATA_END, mr.OP_FOOTER)
                    break
                continue
            body = f.read(length)
            cut = len(body) < length
            try:
                cur = mr.Cursor(body, 0)
                cur.u64(), cur.u64()  # message start and end times
                size, crc, compression = cur.u64(), cur.u32(), cur.str()
                n = cur.u64()
                records = body[cur.pos:cur.pos + n]
                if cut:
                    records = _partial(records, compression)
                else:
                    records = mr.decompress(records, compression, size)
                    if len(records) != size or crc and zlib.crc32(records) != crc:
                        raise ValueError("chunk CRC")
            except (ValueError, struct.error, ImportError, RuntimeError):  # lz4: RuntimeError
                if cut:
                    break
                stream.bad_chunks.append(pos)
                pos += 9 + length
                continue
            at, damaged = 0, False
            while True:
                stream.last = None
                end, stop = _walk_records(records, stream, first_message, True, at)
                if cut or stop or end >= len(records):
                    break
                damaged = True  # inside the chunk (no CRC to tell): read on past it
                if stream.last is not None and stream.last[1] == end:  # it may begin in it
                    raws, times = stream.messages[stream.last[0]]
                    raws.pop()
                    times.pop()
                    stream.dropped += 1
                resumed = _resync(records, end, stream)
                if resumed is None:
                    break
                at = resumed
            if cut:
                break
            if damaged:
                stream.broken_chunks.append(pos)
            stream.end = pos = pos + 9 + length
            if stop:
                break
    return stream


def _partial(data: bytes, compression: str) -> bytes:
    """The start of a chunk's records from its first bytes (a chunk cut short), decompressed
    as far as they go."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompressobj().decompress(data)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.LZ4FrameDecompressor().decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def mcap_library(path: Path) -> str:
    """The writer an MCAP file's Header record names (``imucal 0.x; …``, ``rosbags-0.11.9``),
    "" when it cannot be read."""
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(8 + 9 + 1024)
        op, length = struct.unpack_from("<BQ", head, 8)
        if op != 0x01:
            return ""
        n = struct.unpack_from("<I", head, 17)[0]
        m = struct.unpack_from("<I", head, 21 + n)[0]
        return head[25 + n:25 + n + m].decode("utf-8", "replace")
    except (OSError, struct.error):
        return ""


def mcap_stream_topics(path: Path) -> dict[str, str] | None:
    """topic → schema name of the channels an MCAP file without a summary declares before its
    first message (None: none can be read)."""
    try:
        topics = mcap_stream(path, first_message=True).topics()
    except (OSError, ValueError):
        return None
    return topics or None


class _StreamDecoder:
    """What :func:`_decode` asks of rosbags' reader and connection, for the messages of an MCAP
    without its summary (rosbags opens none): CDR, deserialised by the ROS 2 typestore."""

    def __init__(self, msgtype: str) -> None:
        from types import SimpleNamespace

        from rosbags.typesys import Stores, get_typestore

        self._store = get_typestore(Stores.ROS2_HUMBLE)
        self.msgtype = msgtype
        self.ext = SimpleNamespace(serialization_format="cdr")

    def deserialize(self, raw: bytes, msgtype: str):
        return self._store.deserialize_cdr(raw, msgtype)


def _read_mcap(path: Path, bag: Path, sel: SourceSelection, summary: bool) -> LogImu:
    """A ROS 2 bag's MCAP file walked record by record (:func:`mcap_stream`): one without its
    summary (cut short: the recorder killed), which rosbags does not open, and any other, so
    that a damaged chunk costs its own messages, named in a warning, not the whole bag (rosbags
    refuses a bag at a chunk that fails its CRC, and reads a chunk damaged where there is no
    CRC to tell as far as it parses, without a word; T11-1, T11-11). Its Imu messages up to
    the last complete one (docs/flight-logs.md, "Damaged logs")."""
    name = str(path)
    stream = mcap_stream(bag)
    imu = sorted((topic, cid) for cid, (topic, sid, enc) in stream.channels.items()
                 if stream.schemas.get(sid) == IMU_TYPE and enc == "cdr")
    topics = sorted({topic for topic, _sid, _enc in stream.channels.values()})
    notes: list[str] = []
    size = bag.stat().st_size
    read = sum(len(stream.messages.get(cid, ((), ()))[0]) for _t, cid in imu)
    warns = []
    if not summary and not stream.ended:
        warns.append(f"the bag's MCAP file has no summary at its end (the recording did not end "
                     f"cleanly: cut short at byte {size:,}): read the {read:,} complete Imu "
                     f"message{'s' * (read != 1)} before the cut")
    elif not summary:  # the data section ends whole: the summary alone is damaged or missing
        warns.append(f"the bag's MCAP file has no readable summary (damaged, or never "
                     f"written): read its {read:,} Imu messages from the data section")
    elif not stream.ended:  # a summary, and yet the walk did not reach the data's end
        warns.append(f"the bag's MCAP file is damaged at byte {stream.end:,} of {size:,} (its "
                     f"records stop parsing there): read the {read:,} Imu messages before it; "
                     "the rest is lost to the damage (counted as gaps)")
    if stream.bad_chunks:
        k = len(stream.bad_chunks)
        warns.append(f"{k} chunk{'s' * (k != 1)} of the bag failed {'their' if k > 1 else 'its'}"
                     f" CRC or did not decompress (the first at byte {stream.bad_chunks[0]:,}): "
                     f"{'their' if k > 1 else 'its'} messages skipped (counted as gaps), the "
                     "other chunks read")
    if stream.broken_chunks:
        k = len(stream.broken_chunks)
        warns.append(f"{k} chunk{'s' * (k != 1)} of the bag {'are' if k > 1 else 'is'} damaged"
                     f" (records that stop parsing, the first in the chunk at byte "
                     f"{stream.broken_chunks[0]:,}; no CRC to tell): the messages in the damaged "
                     f"bytes skipped (read on after them), and {stream.dropped} message"
                     f"{'s' * (stream.dropped != 1)} the damage may begin in dropped (counted "
                     "as gaps)")
    sources, streams = [], {}
    by_topic: dict[str, list[int]] = {}
    for topic, cid in imu:
        by_topic.setdefault(topic, []).append(cid)
    for inst, (topic, cids) in enumerate(by_topic.items()):
        raws: list[bytes] = []
        log_ns: list[int] = []
        for cid in cids:
            r, t = stream.messages.get(cid, ([], []))
            raws += r
            log_ns += t
        if not raws:
            sources.append(Source(topic, inst, 0, 0.0, True, True, False, 0.0, 0, (topic,)))
            continue
        codec = _StreamDecoder(IMU_TYPE)
        d = _decode(codec, codec, raws, np.array(log_ns, np.int64))
        src, streamed = _source_of(topic, inst, d, log_ns, notes)
        sources.append(src)
        streams[id(src)] = streamed
    if not streams:
        held = f"channels {', '.join(topics)}" if topics else "no channel before the cut"
        if summary and stream.ended and not (stream.bad_chunks or stream.broken_chunks):
            return _read_bag(path, bag, sel)  # no Imu topic: rosbags' words for what it holds
        raise ImucalError(
            f"{name}: the ROS 2 MCAP bag is cut short at byte {size:,} (no summary: the "
            f"recording did not end cleanly) and holds no complete sensor_msgs/msg/Imu "
            f"message before it ({held}): copy the bag again (whole), or record again"
            if not summary else
            f"{name}: the ROS 2 MCAP bag is damaged and holds no readable sensor_msgs/msg/Imu "
            f"message ({held}; {' '.join(warns)}): use an undamaged copy of the bag")
    return _log_imu(name, sel, topics, sources, streams, notes, warns, bag_format(bag))


def _single_mcap(bag: Path) -> Path | None:
    """The MCAP file of a bag that is one: the file itself, or a bag folder's only storage
    file when that is an MCAP (a split bag, several files, is left to rosbags)."""
    if storage_kind(bag) == "mcap":
        return bag
    if bag.is_dir():
        files = [p for p in bag.iterdir() if p.suffix.lower() in (".mcap", ".db3")]
        if len(files) == 1 and storage_kind(files[0]) == "mcap":
            return files[0]
    return None


def read_bag(path: Path, sel: SourceSelection) -> LogImu:
    """The selected sensor_msgs/msg/Imu topic of a ROS 2 (or ROS 1) bag."""
    bag = bag_path(path)
    single = _single_mcap(bag)
    if single is not None:  # walked record by record: its damage named (T11-1, T11-11)
        log = _read_mcap(path, single, sel, summary=mcap_imu_topics(single) is not None)
    else:
        log = _read_bag(path, bag, sel)
    if path.is_dir() and bag != path:
        log.notes.insert(0, f"{path.name} has no metadata.yaml (the recorder did not close the "
                            f"bag): read its bag file {bag.name}")
    return log


def _read_bag(path: Path, bag: Path, sel: SourceSelection) -> LogImu:
    """A bag rosbags opens (:func:`read_bag`)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    name = str(path)  # the log as the user named it, for the errors
    notes: list[str] = []
    warns: list[str] = []
    opened = bag
    try:
        with openable(bag) as opened, \
                AnyReader([opened], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            topics = sorted({c.topic for c in reader.connections})
            imu = sorted((c for c in reader.connections if c.msgtype == IMU_TYPE),
                         key=lambda c: c.topic)
            by_topic: dict[str, list] = {}
            for c in imu:
                by_topic.setdefault(c.topic, []).append(c)
            sources, streams = [], {}
            wanted = sel.topic
            for inst, (topic, cons) in enumerate(by_topic.items()):
                count = sum(c.msgcount for c in cons)
                if wanted is not None and topic != wanted:
                    sources.append(Source(topic, inst, count, 0.0, True, True, False, 0.0, 0,
                                          (topic,)))
                    continue
                raws, log_ns = [], []
                for _con, t_ns, raw in reader.messages(connections=cons):
                    raws.append(bytes(raw))
                    log_ns.append(t_ns)
                d = _decode(reader, cons[0], raws, np.array(log_ns, np.int64))
                src, streamed = _source_of(topic, inst, d, log_ns, notes)
                sources.append(src)
                streams[id(src)] = streamed
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        said = _as_named(str(exc), opened, bag)
        raise ImucalError(f"{name}: not a readable {_what(bag)} ({type(exc).__name__}: {said})"
                          f"{_bag_fix(bag, said)}") from None
    except Exception as exc:  # noqa: BLE001 - rosbags' storage errors have no common base
        raise ImucalError(f"{name}: the bag cannot be read ({type(exc).__name__}: "
                          f"{_as_named(str(exc), opened, bag)})") from None
    return _log_imu(name, sel, topics, sources, streams, notes, warns, bag_format(bag))


def _source_of(topic: str, inst: int, d: _ImuMessages, log_ns: list[int], notes: list[str]
               ) -> tuple[Source, tuple]:
    """One Imu topic's Source and its stream (t from its first stamp, the messages, that
    stamp in ns): ``header.stamp``, or the bag's log times where the stamps are all zero or
    all the same (a note says so)."""
    stamp = d["stamp"]
    zero = stamp == 0
    if stamp.size and zero.all():
        stamp = np.array(log_ns, np.int64)
        notes.append(f"{topic}: header stamps are zero; using the bag's log times")
    elif zero.any():  # a driver that stamps 0 until its clock syncs: no stamp (T11-7)
        k, first = int(zero.sum()), int(np.flatnonzero(zero)[0])
        stamp = np.where(zero, np.array(log_ns, np.int64), stamp)
        notes.append(f"{topic}: header.stamp is 0 on {k:,} of {stamp.size:,} messages (the "
                     f"first: message {first + 1:,}), a message without a stamp: the bag's log "
                     f"time used for {'them' if k > 1 else 'it'}")
    elif stamp.size > 1 and (stamp == stamp[0]).all():
        # a driver that fills the header once: no more time than a zero stamp
        notes.append(f"{topic}: header.stamp is {int(stamp[0]) // 1_000_000_000}."
                     f"{int(stamp[0]) % 1_000_000_000:09d} s on every message (the "
                     "driver does not stamp its samples); using the bag's log times")
        stamp = np.array(log_ns, np.int64)
    base = int(stamp.min()) if stamp.size else 0
    t = (stamp - base) * 1e-9
    rate, dur, gaps = describe_stream(np.sort(t))
    src = Source(topic, inst, int(t.size), rate, True, True, False, dur, gaps, (topic,))
    if d["frame"]:
        src.device_id = d["frame"]
    return src, (t, d, base)


def _log_imu(name: str, sel: SourceSelection, topics: list[str], sources: list[Source],
             streams: dict[int, tuple], notes: list[str], warns: list[str], fmt: str) -> LogImu:
    """The selected source of a bag's Imu topics as the LogImu the analyses take."""
    src = choose([s for s in sources if id(s) in streams] or sources, sel, name, topics)
    if id(src) not in streams:
        raise ImucalError(f"{name}: no sensor_msgs/msg/Imu topic {sel.topic!r}")
    t, d, base = streams[id(src)]
    att_t: np.ndarray | None = None
    att_q: np.ndarray | None = None
    has_q = (d["qcov"] != -1) & (np.linalg.norm(d["q"], axis=1) > 0.5)
    if has_q.any():
        att_t = t[has_q]
        att_q = d["q"][has_q][:, [3, 0, 1, 2]]  # x y z w → w x y z
    meta = {"format": "ROS bag", "source": src.label, "frame_id": d["frame"]}
    return LogImu(t_s=t, accel=d["accel"], gyro=d["gyro"], temp=None, source=src,
                  sources=sources, format=fmt,
                  frame=f"sensor_msgs/Imu frame {d['frame'] or '(none)'} taken as the sensor "
                  "frame (ROS bodies are FLU: +g on z when level, no conversion)",
                  time_base="header.stamp (ns since the Unix epoch)", attitude_t_s=att_t,
                  attitude_q=att_q, attitude_topic=src.topic + ".orientation" if att_q is not None
                  else "", metadata=meta, notes=notes, warnings=warns, topics=topics,
                  t_base_ns=base)


def _as_named(message: str, opened: Path, path: Path) -> str:
    """The reader's words with the link it opened (:func:`openable`) named as the user's file."""
    return message.replace(str(opened), str(path)) if opened != path else message


def _what(path: Path) -> str:
    """The bag as its content names it, for the refusal of one the reader cannot read."""
    return {"rosbag1": "ROS 1 bag", "sqlite": "ROS 2 SQLite bag",
            "mcap": "ROS 2 MCAP bag"}.get(storage_kind(path) or "", "ROS bag")


SQLITE_DAMAGE = ("database disk image is malformed", "file is not a database",
                 "database or disk is full", "unable to open database")
"""SQLite's words for a damaged .db3 (a ROS 2 bag's storage)."""


def _bag_fix(path: Path, message: str) -> str:
    """The fix to name for a bag the reader refused: a damaged ROS 2 SQLite file is recovered
    by SQLite itself (its readable rows copied into a new file, which then takes its place), a
    ROS 1 bag cut short by ``rosbag reindex``; else an undamaged copy (session 4, T16)."""
    if any(w in message for w in SQLITE_DAMAGE):
        dbs = sorted(path.glob("*.db3")) if path.is_dir() else [path]
        db = dbs[0].name if dbs else "BAG.db3"
        stem = Path(db).stem
        # SQLite's .dump copies the rows it can read and ends "ROLLBACK; -- due to errors"
        # on damage, which the sed commits instead (a bag cut to half: 2964 of 5999
        # messages back; 8 KiB zeroed: 5975); .recover fails on these in SQLite 3.40
        return (f"; its SQLite file is damaged: copy out the rows it can read with `sqlite3 "
                f"{db} .dump | sed 's/^ROLLBACK; -- due to errors/COMMIT;/' | sqlite3 "
                f"{stem}.recovered.db3`, then put {stem}.recovered.db3 in place of {db} (keep "
                "the damaged one elsewhere) and read the bag again")
    if storage_kind(path) == "rosbag1":
        return "; if the bag was cut short, `rosbag reindex` it (ROS 1), or use an undamaged copy"
    return "; use an undamaged copy of the bag"

