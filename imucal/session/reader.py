"""Read sessions from MCAP files.

The fast path never decodes message by message: it walks the file's top-level records, decompresses
each chunk whole and views runs of fixed-size Message records as numpy structured arrays, copying
their fields straight into the output arrays (preallocated from the summary's statistics when the
file has one). ``read_session_reference`` is the slow obvious version (the ``mcap`` library's
reader, one message at a time) that the tests keep equal to it.

A file whose writer was killed (no summary, no footer, a chunk cut short) loads up to its last
complete record; the session is marked ``truncated``.
"""

from __future__ import annotations

import json
import struct
import warnings
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from imucal.errors import ImucalError, ImucalWarning
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import Pose, SensorConfig, Session, Truth

_SAMPLE_FIELDS = {"raw": ("<i2", (7,)), "counter": ("<u4", ()), "device_time_us": ("<u8", ()),
                  "log_time": ("<u8", ())}
_ROS_IMU_FIELDS = {"log_time": ("<u8", ())}
"""/imu/data duplicates /imu/raw in SI: only counted, never decoded (the raw counts are the data)."""
_TRUTH_FIELDS = {"q": ("<f8", (4,)), "omega": ("<f8", (3,)), "counter": ("<u4", ()),
                 "log_time": ("<u8", ())}
_HEAD = mr.RECORD_HEADER_SIZE
"""Opcode and length before every record's body."""
_MSG_HEAD = mr.MESSAGE_BODY_HEADER_SIZE
"""Channel id, sequence, log and publish time before a message's data."""

ChunkItem = tuple["int | None", Any]
"""(channel id, fields) for a run of fixed-size messages, (None, record bytes) for another."""


class _Sink:
    """Collects one fixed-size channel's fields, into preallocated arrays when the count is known."""

    def __init__(self, spec: dict, capacity: int | None):
        self.spec = spec
        self.n = 0
        self.parts: list[dict[str, np.ndarray]] | None = None
        if capacity is not None:
            self.arrays = {k: np.empty((capacity, *shape), dt) for k, (dt, shape) in spec.items()}
        else:
            self.arrays = None
            self.parts = []

    def add(self, fields: dict[str, np.ndarray]) -> None:
        """Append compact field arrays (as :func:`extract_fields` makes them)."""
        k = len(fields["log_time"])
        if self.arrays is not None and self.n + k > len(self.arrays["log_time"]):
            # The summary undercounted: keep what we have as the first part and go on in parts.
            self.parts = [{f: a[: self.n] for f, a in self.arrays.items()}]
            self.arrays = None
        if self.arrays is not None:
            for f, a in self.arrays.items():
                a[self.n : self.n + k] = fields[f]
        else:
            self.parts.append(fields)
        self.n += k

    def result(self) -> dict[str, np.ndarray]:
        if self.arrays is not None:
            return {f: a[: self.n] for f, a in self.arrays.items()}
        if not self.parts:
            return {f: np.empty((0, *shape), dt) for f, (dt, shape) in self.spec.items()}
        return {f: np.concatenate([p[f] for p in self.parts]) for f in self.spec}


class _Reader:
    def __init__(self, buf, path: Path, verify: bool = False):
        self.buf = buf
        self.path = path
        self.schemas: dict[int, mr.SchemaRecord] = {}
        self.channels: dict[int, mr.ChannelRecord] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.fixed: dict[int, tuple[np.dtype, _Sink]] = {}
        self.poses: list[Pose] = []
        self.capacity: dict[int, int] = {}
        self.compressions: set[str] = set()
        self.truncated = False
        self.recovered = buf.size
        self.problem = ""
        self.verify = verify

    # -- summary: only the statistics, to preallocate
    def read_capacity(self) -> None:
        foot = mr.parse_footer(self.buf)
        if foot is None or foot[0] == 0:
            return
        try:
            for op, body, length in mr.iter_records(self.buf, foot[0], self.buf.size - 8):
                if op == mr.OP_STATISTICS:
                    self.capacity = mr.parse_statistics(self.buf.read(body, length))
                    return
                if op == mr.OP_FOOTER:
                    return
        except (mr.Truncated, struct.error, ValueError):
            self.capacity = {}

    def on_schema(self, body) -> None:
        s = mr.parse_schema(body)
        self.schemas[s.id] = s

    def on_channel(self, body) -> None:
        c = mr.parse_channel(body)
        self.channels[c.id] = c
        schema = self.schemas.get(c.schema_id)
        if schema is None or c.id in self.fixed:
            return
        if schema.name == ss.SAMPLE_SCHEMA and c.topic == ss.SAMPLE_TOPIC:
            spec, dtype = _SAMPLE_FIELDS, ss.SAMPLE_RECORD
        elif schema.name == ss.TRUTH_SCHEMA and c.topic == ss.TRUTH_TOPIC:
            spec, dtype = _TRUTH_FIELDS, ss.TRUTH_RECORD
        elif schema.name == ss.ROS_IMU_SCHEMA and c.topic == ss.ROS_IMU_TOPIC:
            spec, dtype = _ROS_IMU_FIELDS, ss.ROS_IMU_RECORD
        else:
            return
        if schema.encoding != "ros2msg" or c.message_encoding != "cdr":
            raise ImucalError(
                f"{self.path.name}: channel {c.topic} has encoding {c.message_encoding!r} with a "
                f"{schema.encoding!r} schema, not cdr/ros2msg: it was not written by imucal"
            )
        self.fixed[c.id] = (dtype, _Sink(spec, self.capacity.get(c.id)))

    def on_message_bytes(self, buf, body: int, length: int) -> None:
        """One message record handled alone (unchunked, or not in a run)."""
        cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", buf, body)
        data = buf[body + _MSG_HEAD : body + length]
        if cid in self.fixed:
            dtype, sink = self.fixed[cid]
            if length != dtype.itemsize - _HEAD and dtype == ss.ROS_IMU_RECORD:
                return  # another writer's /imu/data (another frame_id): not ours to read
            if length != dtype.itemsize - _HEAD:
                raise ImucalError(
                    f"{self.path.name}: a message on {self.channels[cid].topic} has "
                    f"{length - _MSG_HEAD} bytes, expected {dtype['payload'].itemsize}: "
                    "wrong schema"
                )
            rec = np.frombuffer(bytes(buf[body - _HEAD : body + length]), dtype)
            sink.add(extract_fields(rec, sink.spec))
        elif cid in self.channels and self.channels[cid].topic == ss.POSE_TOPIC:
            if self.channels[cid].message_encoding == "cdr":
                d = ss.decode_pose(bytes(data))
            else:  # sessions written before poses were CDR (docs/session-format.md)
                d = json.loads(bytes(data))
            self.poses.append(Pose(**{k: d[k] for k in
                                      ("pose", "start_counter", "stop_counter", "label",
                                       "expected_up") if k in d}))

    def prepare_chunk(self, body: int, length: int, specs: dict,
                      ) -> tuple[list[ChunkItem] | None, bytes]:
        """Read, decompress and parse one chunk on a worker thread (pread, the codecs and
        numpy's copies drop the GIL). Returns its items (None when the chunk defines schemas
        or channels and must be walked in order on the main thread) and its bytes."""
        data = self.decompress_chunk(body, length)
        return parse_chunk_records(data, specs), data

    def decompress_chunk(self, body: int, length: int) -> bytes:
        ch = mr.parse_chunk(self.buf.read(body, length))
        self.compressions.add(ch.compression)
        try:
            data = mr.decompress(ch.data, ch.compression, ch.uncompressed_size)
        except ValueError as exc:
            raise ImucalError(f"{self.path.name}: {exc}") from None
        except Exception as exc:  # corrupt compressed data
            raise _Corrupt(f"chunk does not decompress ({exc})") from None
        if len(data) != ch.uncompressed_size:
            raise _Corrupt("chunk is shorter than it declares")
        if self.verify and ch.crc and zlib.crc32(data) != ch.crc:
            raise _Corrupt("chunk fails its CRC check")
        return data

    def specs(self) -> dict:
        return {cid: (dtype, sink.spec) for cid, (dtype, sink) in self.fixed.items()}

    def apply(self, items: list[ChunkItem]) -> None:
        for cid, value in items:
            if cid is None:
                self.on_message_bytes(value, _HEAD, len(value) - _HEAD)
            else:
                self.fixed[cid][1].add(value)

    def top_level(self) -> list[tuple[int, int, int]]:
        """All complete top-level records up to DataEnd/Footer; notes truncation."""
        items = []
        try:
            for op, body, length in mr.iter_records(self.buf, len(mr.MAGIC)):
                if op in (mr.OP_DATA_END, mr.OP_FOOTER):
                    return items
                items.append((op, body, length))
            self.truncated = True
            self.problem = "the file has no summary or footer (the recording was not closed)"
        except mr.Truncated as t:
            self.truncated, self.recovered = True, t.offset
            self.problem = f"the file is cut short at byte {t.offset}"
        return items

    def read(self) -> None:
        self.read_capacity()
        buf = self.buf
        records = self.top_level()
        chunks = [(body, length) for op, body, length in records if op == mr.OP_CHUNK]
        pending: dict[int, Future] = {}
        next_chunk = 0
        done_chunk = 0
        with ThreadPoolExecutor(max_workers=_WORKERS) as pool:
            for op, body, length in records:
                pos = body - _HEAD
                try:
                    if op == mr.OP_CHUNK:
                        while next_chunk < len(chunks) and next_chunk < done_chunk + _AHEAD:
                            b, n = chunks[next_chunk]
                            pending[next_chunk] = pool.submit(self.prepare_chunk, b, n,
                                                              self.specs())
                            next_chunk += 1
                        chunk_items, data = pending.pop(done_chunk).result()
                        done_chunk += 1
                        if chunk_items is None:
                            chunk_items = parse_chunk_records(data, self.specs(), self)
                        self.apply(chunk_items or [])
                    elif op == mr.OP_MESSAGE:
                        self.on_message_bytes(buf.read(pos, length + _HEAD), _HEAD, length)
                    elif op == mr.OP_SCHEMA:
                        self.on_schema(buf.read(body, length))
                    elif op == mr.OP_CHANNEL:
                        self.on_channel(buf.read(body, length))
                    elif op == mr.OP_METADATA:
                        name, values = mr.parse_metadata(buf.read(body, length))
                        self.metadata[name] = values
                except _Corrupt as c:
                    self.truncated, self.recovered = True, pos
                    self.problem = f"the record at byte {pos} is damaged: {c}"
                    break
                except (struct.error, ValueError, UnicodeDecodeError, KeyError, TypeError) as exc:
                    self.truncated, self.recovered = True, pos
                    self.problem = f"the record at byte {pos} is malformed ({type(exc).__name__})"
                    break
            for f in pending.values():
                f.cancel()


_WORKERS = 2
_AHEAD = 4
"""Chunks decompressed ahead of the one being copied out (bounds the memory in flight)."""


class _Corrupt(Exception):
    pass


def extract_fields(records: np.ndarray, spec: dict) -> dict[str, np.ndarray]:
    """Compact copies of a fixed channel's fields from a structured array of records."""
    payload = records["payload"]
    return {f: (records[f] if f == "log_time" else payload[f]).copy() for f in spec}


def take_run(data: bytes, pos: int, cid: int, dtype: np.dtype, spec: dict):
    """The longest run of same-channel fixed-size records from ``pos``, viewed with numpy:
    returns (its length in bytes, its fields)."""
    n = (len(data) - pos) // dtype.itemsize
    rec = np.frombuffer(data, dtype, count=n, offset=pos)
    ok = (rec["opcode"] == mr.OP_MESSAGE) & (rec["length"] == dtype.itemsize - _HEAD)
    ok &= rec["channel_id"] == cid
    k = n if ok.all() else int(np.argmin(ok))
    run = rec[:k]
    if run["payload"]["encap"][0] != ss.CDR_LE_HEADER:
        raise ImucalError("messages are not little-endian plain CDR: not written by imucal")
    return k * dtype.itemsize, extract_fields(run, spec)


def parse_chunk_records(data: bytes, specs: dict, reader: _Reader | None = None,
                        ) -> list[ChunkItem] | None:
    """Split a decompressed chunk into items: (channel id, fields) for runs of fixed-size
    messages of known channels, (None, record bytes) for any other message.

    A schema or channel record inside the chunk changes how the rest must be read: without a
    ``reader`` to register it with, returns None; with one, registers it and goes on."""
    items: list[ChunkItem] = []
    pos, end = 0, len(data)
    while pos < end:
        if pos + _HEAD > end:
            raise _Corrupt("chunk ends inside a record")
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + _HEAD
        if body + length > end:
            raise _Corrupt("chunk ends inside a record")
        if op == mr.OP_MESSAGE:
            cid = struct.unpack_from("<H", data, body)[0]
            fixed = specs.get(cid)
            if fixed is not None and length == fixed[0].itemsize - _HEAD:
                size, fields = take_run(data, pos, cid, *fixed)
                items.append((cid, fields))
                pos += size
                continue
            items.append((None, data[pos : body + length]))
        elif op in (mr.OP_SCHEMA, mr.OP_CHANNEL):
            if reader is None:
                return None
            if op == mr.OP_SCHEMA:
                reader.on_schema(data[body : body + length])
            else:
                reader.on_channel(data[body : body + length])
                specs = reader.specs()
        pos = body + length
    return items


def _open_file(path: Path) -> mr.PreadFile:
    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    if path.is_dir():
        raise ImucalError(f"{path}: is a directory, expected a session .mcap file")
    size = path.stat().st_size
    if size == 0:
        raise ImucalError(f"{path}: the file is empty (0 bytes); record a session into it first")
    with open(path, "rb") as f:
        head = f.read(len(mr.MAGIC))
        if head != mr.MAGIC:
            raise ImucalError(
                f"{path}: not an MCAP file (bad magic); give a session .mcap or a contract .csv"
            )
    return mr.PreadFile(path)


def read_session(path: str | Path, *, warn: bool = True, verify: bool = False) -> Session:
    """Load a session file. Raises ImucalError for files that are not imucal sessions; loads a
    truncated file up to its last complete chunk, warning (``ImucalWarning``) when ``warn``.
    ``verify`` checks every chunk's CRC (a damaged chunk then ends the readable part)."""
    path = Path(path)
    src = _open_file(path)
    try:
        reader = _Reader(src, path, verify)
        reader.read()
        session = _assemble(reader, path, src.size)
    finally:
        src.close()
    if session.truncated and warn:
        warnings.warn(
            f"{path.name}: {truncation_reason(session)}; recovered {session.samples} samples "
            f"({session.recovered_bytes} of {session.file_bytes} bytes). "
            f"`imucal repair {path.name} -o FIXED.mcap` writes a complete file.",
            ImucalWarning,
            stacklevel=2,
        )
    return session


def truncation_reason(session: Session) -> str:
    """Why the reader stopped early ("" for a complete file)."""
    if not session.truncated:
        return ""
    return session.truncation or "the file is truncated"


def _assemble(r: _Reader, path: Path, size: int) -> Session:
    sample_ids = [cid for cid, (dt, _) in r.fixed.items() if dt == ss.SAMPLE_RECORD]
    if not sample_ids:
        topics = sorted({c.topic for c in r.channels.values()})
        if ss.SAMPLE_TOPIC in topics:
            c = next(c for c in r.channels.values() if c.topic == ss.SAMPLE_TOPIC)
            schema = r.schemas.get(c.schema_id)
            raise ImucalError(
                f"{path.name}: channel {ss.SAMPLE_TOPIC} has schema "
                f"{schema.name if schema else c.schema_id!r}, expected {ss.SAMPLE_SCHEMA}: "
                "not an imucal session"
            )
        raise ImucalError(
            f"{path.name}: no {ss.SAMPLE_TOPIC} channel (topics: {', '.join(topics) or 'none'}): "
            "not an imucal session; export other data to a contract CSV (t, ax..gz) instead"
        )
    s = r.fixed[sample_ids[0]][1].result()
    truth = None
    truth_ids = [cid for cid, (dt, _) in r.fixed.items() if dt == ss.TRUTH_RECORD]
    if truth_ids:
        t = r.fixed[truth_ids[0]][1].result()
        if len(t["counter"]):
            truth = Truth(counter=t["counter"], q=t["q"], omega=t["omega"])
    truth_params = None
    if ss.TRUTH_METADATA in r.metadata:
        truth_params = {k: json.loads(v) for k, v in r.metadata[ss.TRUTH_METADATA].items()}
    metadata = dict(r.metadata)
    channels = []
    for c in sorted(r.channels.values(), key=lambda c: c.id):
        schema = r.schemas.get(c.schema_id)
        count = None
        if c.id in r.fixed:
            count = r.fixed[c.id][1].n
        elif c.topic == ss.POSE_TOPIC:
            count = len(r.poses)
        channels.append({"topic": c.topic, "schema": schema.name if schema else "",
                         "encoding": c.message_encoding, "messages": count})
    return Session(
        config=SensorConfig.from_metadata(r.metadata.get(ss.CONFIG_METADATA, {})),
        raw=s["raw"],
        counter=s["counter"],
        device_time_us=s["device_time_us"],
        log_time_ns=s["log_time"],
        truth=truth,
        truth_params=truth_params,
        poses=sorted(r.poses, key=lambda p: p.pose),
        metadata=metadata,
        channels=channels,
        path=path,
        truncated=r.truncated,
        truncation=r.problem if r.truncated else "",
        recovered_bytes=r.recovered if r.truncated else size,
        file_bytes=size,
        compression=",".join(sorted(r.compressions)),
    )


def read_session_reference(path: str | Path) -> dict[str, np.ndarray]:
    """Slow, obvious reader: the ``mcap`` library's iterator and ``struct`` per message.

    Returns the sample channel's fields (raw, counter, device_time_us, log_time); for tests."""
    from mcap.reader import make_reader

    raws, counters, dev, logs = [], [], [], []
    fmt = struct.Struct("<IQI7h")
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=[ss.SAMPLE_TOPIC]):
            del channel
            _encap, t_us, counter, *raw = fmt.unpack(message.data)
            raws.append(raw)
            counters.append(counter)
            dev.append(t_us)
            logs.append(message.log_time)
    return {
        "raw": np.array(raws, dtype=np.int16).reshape(-1, 7),
        "counter": np.array(counters, dtype=np.uint32),
        "device_time_us": np.array(dev, dtype=np.uint64),
        "log_time": np.array(logs, dtype=np.uint64),
    }
