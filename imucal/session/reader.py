"""Read sessions from MCAP files.

The fast path never decodes message by message: it walks the file's top-level records, decompresses
each chunk whole and views runs of fixed-size Message records as numpy structured arrays, copying
their fields straight into the output arrays. In a file laid out as imucal writes it (every chunk
one channel's records, followed by its message index), each chunk's output rows are known before
it is read (:meth:`_Reader.plan`), so worker threads read, decompress, check and copy chunk after
chunk into memory they reuse, with no hand-off to the main thread (:meth:`_Reader.process_planned`);
any other layout goes through :meth:`_Reader.process_general`, where the main thread places every
run in file order. The tests keep both paths equal, and equal to ``read_session_reference``, the
slow obvious version (the ``mcap`` library's reader, one message at a time).

A file whose writer was killed (no summary, no footer, a chunk cut short) loads up to its last
complete record; the session is marked ``truncated``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import struct
import threading
import warnings
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from imucal.errors import ImucalError, ImucalWarning
from imucal.session import block_chunks as bc
from imucal.session import integrity
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import (
    HOST_STAMPED,
    Pose,
    SensorConfig,
    Session,
    Truth,
    counter_steps_forward,
    run_slices,
    unwrap_counter,
)

FieldSpec = dict[str, tuple[str, tuple[int, ...]]]
"""A fixed-size channel's fields: name → (numpy dtype string, per-record shape)."""
ChannelSpecs = dict[int, tuple[np.dtype, FieldSpec]]
"""Channel id → (its message record dtype, its fields), for the channels read as arrays."""

_SAMPLE_FIELDS: FieldSpec = {"raw": ("<i2", (7,)), "counter": ("<u4", ()), "device_time_us": ("<u8", ()),
                  "log_time": ("<u8", ())}
_ROS_IMU_FIELDS: FieldSpec = {"log_time": ("<u8", ())}
"""/imu/data duplicates /imu/raw in SI: only counted, never decoded (the raw counts are the data)."""
_TRUTH_FIELDS: FieldSpec = {"q": ("<f8", (4,)), "omega": ("<f8", (3,)), "counter": ("<u4", ()),
                 "log_time": ("<u8", ())}
_TRUTH_COUNTED: FieldSpec = {k: _TRUTH_FIELDS[k] for k in ("counter", "log_time")}
"""The ground truth's fields read when its values are not (``read_session(truth=False)``):
what puts its rows in order and counts its losses, 12 of its 68 B per sample."""


def _discard(n: int) -> dict[str, np.ndarray]:
    """Writable ``q`` (n×4) and ``omega`` (n×3) float64 arrays whose rows all share one row of
    memory: where the block-chunk workers write the ground truth's values when they are not
    kept (``read_session(truth=False)``), without memory for them."""
    return {name: np.lib.stride_tricks.as_strided(np.empty(k), (n, k), (0, 8))
            for name, k in (("q", 4), ("omega", 3))}


_HEAD = mr.RECORD_HEADER_SIZE
"""Opcode and length before every record's body."""
_MSG_HEAD = mr.MESSAGE_BODY_HEADER_SIZE
"""Channel id, sequence, log and publish time before a message's data."""

ChunkItem = tuple["int | None", Any]
"""(channel id, records) for a run of fixed-size messages, (None, record bytes) for another."""
ChunkNote = tuple[int, str, int, int]
"""(bytes lost, why, records kept, records the chunk held) of a damaged chunk whose sound
records were kept (from its LZ4 blocks that pass their own checksums)."""


class _Sink:
    """Collects one fixed-size channel's fields. With a capacity (from the summary, or an upper
    bound from the chunk sizes) the fields are copied once, straight from the decompressed
    chunk into the output arrays: :meth:`reserve` hands out the destination rows in file order
    (on the main thread) and :meth:`copy` fills them (on the worker thread that decompressed the
    chunk, while it is still in that core's cache). Past the capacity, or without one, the
    fields go into compact parts (:meth:`add`)."""

    def __init__(self, spec: FieldSpec, capacity: int | None):
        self.spec = spec
        self.n = 0
        self.messages = 0
        """Block messages kept (a block channel's; :class:`_BlockChannel`)."""
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        """The message sequence numbers of the first and last record kept (file order): with
        damage, the messages missing before the first and after the last (docs/session-format.md)."""
        self.parts: list[dict[str, np.ndarray]] = []
        """The compact parts (used once ``arrays`` is None)."""
        self.forward = False
        """Whether the rows' device counter is known to step only forward (checked group by
        group on the summary path's worker threads, :meth:`_Reader.process_indexed`): then
        the main thread need not check it again (:func:`_in_counter_order`)."""
        self.arrays: dict[str, np.ndarray] | None = None
        self._bytes: dict[str, np.ndarray] = {}
        """Each output array seen as one opaque item per row (see :func:`_row_bytes`)."""
        if capacity:
            self.arrays = {k: np.empty((capacity, *shape), dt) for k, (dt, shape) in spec.items()}
            self._bytes = {k: _row_bytes(a) for k, a in self.arrays.items()}

    def note(self, records: np.ndarray) -> None:
        """Remember the sequence numbers of a run of records taken (on the main thread)."""
        if len(records):
            seq = records["sequence"]
            if self.first_seq is None:
                self.first_seq = int(seq[0])
            self.last_seq = int(seq[-1])

    def reserve(self, k: int) -> int | None:
        """The first of ``k`` output rows for the next run of records, or None when the run
        does not fit the preallocated arrays (then it must be :meth:`add`-ed)."""
        if self.arrays is None or self.n + k > len(self.arrays["log_time"]):
            return None
        start = self.n
        self.n += k
        return start

    def copy(self, records: np.ndarray, start: int) -> None:
        """Copy a run of records' fields into the rows :meth:`reserve` returned. Each field is
        moved as one opaque item per record (a plain strided copy that releases the GIL)."""
        payload = records["payload"]
        stop = start + len(records)
        for f, dst in self._bytes.items():
            dst[start:stop] = _row_bytes(records[f] if f == "log_time" else payload[f])

    def add(self, records: np.ndarray) -> None:
        """Append a run of whole records (a view into a decompressed chunk), on the main thread."""
        self.note(records)
        start = self.reserve(len(records))
        if start is not None:
            self.copy(records, start)
            return
        if self.arrays is not None:
            # The capacity was too small: keep what we have as the first part, go on in parts.
            # (Rows reserved before are still being filled by the workers through _bytes.)
            self.parts = [{f: a[: self.n] for f, a in self.arrays.items()}]
            self.arrays = None
        self.parts.append(extract_fields(records, self.spec))
        self.n += len(records)

    def add_columns(self, block: _BlockChannel, columns: dict[str, np.ndarray], seq: int,
                    log_time: int) -> None:
        """Append one block message's samples (its decoded arrays, :func:`ss.decode_block`),
        on the main thread; ``seq`` is its sequence number, its first sample's index."""
        k = _samples_of(columns)
        self.messages += 1
        if not k:
            return
        if self.first_seq is None:
            self.first_seq = seq
        self.last_seq = seq + k - 1
        start = self.reserve(k)
        if start is not None:
            block.copy(columns, log_time, self.arrays or {}, start)
            return
        if self.arrays is not None:
            self.parts = [{f: a[: self.n] for f, a in self.arrays.items()}]
            self.arrays = None
        part = {f: np.empty((k, *shape), dt) for f, (dt, shape) in self.spec.items()}
        block.copy(columns, log_time, part, 0)
        self.parts.append(part)
        self.n += k

    def result(self) -> dict[str, np.ndarray]:
        if self.arrays is not None:
            return {f: a[: self.n] for f, a in self.arrays.items()}
        if not self.parts:
            return {f: np.empty((0, *shape), dt) for f, (dt, shape) in self.spec.items()}
        return {f: np.concatenate([p[f] for p in self.parts]) for f in self.spec}


def _row_bytes(a: np.ndarray) -> np.ndarray:
    """A 1-D view of ``a`` (1-D, or 2-D with contiguous rows, such as a record field of shape
    (7,)) with one opaque ``V`` item per row: copying it moves each row's bytes at once, where a
    copy of the (N, 7) int16 view moves 7 unaligned int16 per record."""
    if a.ndim == 1:
        return a.view(f"V{a.dtype.itemsize}")
    return a.view(f"V{a.shape[1] * a.dtype.itemsize}")[:, 0]


def _spans_forward(counter: np.ndarray, spans: list[tuple[int, int, int, bool]]) -> bool:
    """Whether ``counter`` steps only forward (:func:`counter_steps_forward`), given spans of
    its rows (channel, first row, end, whether they step only forward) that the workers checked:
    every span forward, the spans covering every row, and each step from one span into the
    next forward too."""
    spans = sorted(spans, key=lambda sp: sp[1])
    if not all(sp[3] for sp in spans) or not spans or spans[0][1] != 0 \
            or spans[-1][2] != len(counter) \
            or any(a[2] != b[1] for a, b in zip(spans[:-1], spans[1:], strict=True)):
        return False
    at = np.array([sp[1] for sp in spans[1:]], np.int64)
    steps = counter[at] - counter[at - 1] - np.uint32(1)  # uint32: modulo 2**32
    return bool(np.all(steps < np.uint32((1 << 31) - 1)))  # as counter_steps_forward


def _samples_of(columns: dict[str, np.ndarray]) -> int:
    """The samples of one block message's decoded arrays (:func:`ss.decode_block`): its
    counter's, or in revision 3 its counter offsets'."""
    return len(columns["counter"] if "counter" in columns else columns["counter_offset"])


class _BlockChannel:
    """A block-layout channel (docs/session-format.md, "The block layout"): one message per
    chunk holds a run of samples, each field an array; read into the same fields as the
    per-sample channel it stands for."""

    def __init__(self, schema: str) -> None:
        self.fields = ss.BLOCK_FIELDS[schema]
        self.topic, self.per_sample_topic = ss.BLOCK_OF[schema]
        self.truth = schema == ss.TRUTH_BLOCK_SCHEMA
        self.revision = ss.SAMPLE_BLOCK_REVISIONS.get(schema, 0)
        """The sample block's revision (0 for truth): 3 the times and counter as a base plus
        offsets and the counts row by row, 2 the times as a base plus offsets, 1 whole."""
        self.offsets = self.revision >= 2
        """Times as a base plus offsets (revisions 2 and 3), not whole (revision 1)."""
        self.spec = _TRUTH_FIELDS if self.truth else _SAMPLE_FIELDS
        """The fields it is read into: the per-sample channel's."""
        self.sink = _Sink(self.spec, None)
        self.sample_bytes = sum(np.dtype(dt).itemsize for _n, dt in self.fields
                                if ss.is_sequence(dt))

    def samples_in(self, chunk_size: int) -> int | None:
        """The samples of a chunk of ``chunk_size`` uncompressed bytes holding one block
        message (None if no block message has that size)."""
        return ss.block_samples(self.fields, chunk_size - ss.MESSAGE_HEADER_SIZE)

    def copy(self, columns: dict[str, np.ndarray], log_time: int, dest: dict[str, np.ndarray],
             start: int) -> None:
        """Copy a block's arrays into rows ``start``… of the output fields ``dest`` (each
        column once, straight into its place)."""
        if self.revision == 3:  # bases plus offsets; the counts row by row, as kept
            stop = start + _samples_of(columns)
            np.add(columns["counter_offset"], columns["counter_base"],
                   out=dest["counter"][start:stop], casting="unsafe")
            np.add(columns["device_time_offset_us"], columns["device_time_base_us"],
                   out=dest["device_time_us"][start:stop])
            np.add(columns["log_time_offset_ns"], columns["log_time_base_ns"],
                   out=dest["log_time"][start:stop])
            dest["raw"][start:stop] = columns["counts"]
            return
        stop = start + len(columns["counter"])
        dest["counter"][start:stop] = columns["counter"]
        if self.truth:
            if "q" in dest:
                for j, name in enumerate(("qw", "qx", "qy", "qz")):
                    dest["q"][start:stop, j] = columns[name]
                for j, name in enumerate(("wx", "wy", "wz")):
                    dest["omega"][start:stop, j] = columns[name]
            dest["log_time"][start:stop] = log_time
            return
        if self.offsets:  # revision 2: a base plus each sample's offset from it
            np.add(columns["device_time_offset_us"], columns["device_time_base_us"],
                   out=dest["device_time_us"][start:stop])
            np.add(columns["log_time_offset_ns"], columns["log_time_base_ns"],
                   out=dest["log_time"][start:stop])
        else:
            dest["device_time_us"][start:stop] = columns["device_time_us"]
            dest["log_time"][start:stop] = columns["log_time_ns"]
        raw = dest["raw"]
        for j, name in enumerate(ss.RAW_COLUMNS):
            raw[start:stop, j] = columns[name]

    def decode(self, record) -> tuple[dict[str, np.ndarray], int, int, int]:
        """(arrays, sequence, log time, channel id) of one whole block Message record
        (header and payload); ValueError when it is not one."""
        if len(record) < ss.MESSAGE_HEADER_SIZE:
            raise ValueError("block message is shorter than its header")
        op, length, cid, seq, log_time, _pub = struct.unpack_from("<BQHIQQ", record, 0)
        if op != mr.OP_MESSAGE or length != len(record) - _HEAD:
            raise ValueError("not a whole message record")
        payload = memoryview(record)[ss.MESSAGE_HEADER_SIZE:]
        columns = ss.decode_block(self.fields, payload)
        if columns is None or not _samples_of(columns):  # a block holds samples, never 0
            why = "it holds no samples" if columns is not None else \
                ss.block_problem(self.fields, payload) or "malformed"
            raise _BadBlock(f"the {self.topic} message of sequence {seq:,} is not laid out as "
                            f"its schema ({why})", len(record))
        return columns, seq, log_time, cid


class _ChunkJob:
    """One chunk on its way through a worker thread: decompressed, checked and parsed
    (``parsed`` is set), then, once the main thread has given each run its output rows
    (``targets``, ``ready`` is set), its fields copied there."""

    __slots__ = ("parsed", "ready", "items", "data", "note", "error", "targets")

    def __init__(self) -> None:
        self.parsed = threading.Event()
        self.ready = threading.Event()
        self.items: list[ChunkItem] | None = None
        self.data: Any = b""
        self.note: ChunkNote | None = None
        """(bytes lost, why, records kept, records held) of a damaged chunk whose sound blocks
        were kept."""
        self.error: BaseException | None = None
        self.targets: list[tuple[_Sink, int] | None] = []

    def release(self, targets: list[tuple[_Sink, int] | None]) -> None:
        self.targets = targets
        self.ready.set()


# Opcodes that may stand at the top level of a data section (the spec's order: header, then
# any of these, then DataEnd). Anything else there means the record is damaged.
_DATA_OPS = {mr.OP_SCHEMA, mr.OP_CHANNEL, mr.OP_MESSAGE, mr.OP_CHUNK, mr.OP_MESSAGE_INDEX,
             mr.OP_ATTACHMENT, mr.OP_METADATA, mr.OP_DATA_END}
_AFTER_CHUNKS = {mr.OP_CHUNK, mr.OP_MESSAGE_INDEX, mr.OP_DATA_END}


def _message_index_ok(head: bytes, length: int) -> bool:
    """A MessageIndex body is a channel id and a u32-length array of 16-byte entries."""
    if length < 6 or len(head) < 6:
        return False
    (n,) = struct.unpack_from("<I", head, 2)
    return n % 16 == 0 and 6 + n == length


_COMPRESSIONS = ("", "lz4", "zstd")
_MAX_CHUNK_BYTES = 1 << 32
_MAX_HEADER_BYTES = 1 << 16
"""A header record longer than this is damage (a header holds two short strings)."""
"""A chunk declaring more than this (4 GiB) uncompressed is damaged (imucal writes ~1 MB)."""


class _Reader:
    """Reads a session in three steps: (1) walk the data section's record headers, skipping a
    damaged record by scanning forward for the next valid chunk header; (2) add every chunk the
    summary indexes that the walk missed (the summary is trusted only as far as it checks out:
    its CRC, or each index entry against the chunk it points to); (3) decompress the chunks on
    worker threads, check each one's CRC, and copy the records of every undamaged chunk, in file
    order, into the output. A damaged chunk is skipped and named; never read as data."""

    def __init__(self, buf: mr.PreadFile, path: Path, check_blocks: bool = False,
                 restore_metadata: bool = False, truth: bool = True):
        self.buf = buf
        self.path = path
        self.truth = truth
        """Read the ground truth's values (False: only its counter and log times,
        :data:`_TRUTH_COUNTED`)."""
        self.check_blocks = check_blocks
        """Also check every LZ4 block's own checksum (the fast path decodes the blocks without
        it, the chunk's CRC being the check; other LZ4 readers refuse a chunk whose block
        checksum fails) and the data section's CRC: ``info`` and ``repair``, which say
        whether a file is sound."""
        self.restore_metadata = restore_metadata
        """Restore a metadata record that fails its checksum when exactly one content checks
        out (:func:`integrity.restore`): ``repair``."""
        self.bad_metadata: dict[str, tuple[int, dict[str, str]]] = {}
        """Name (as read) → (offset, values as read) of each metadata record that fails its own checksum and
        was not restored: left out of :attr:`metadata`."""
        self.restored: list[str] = []
        """What was restored in each damaged metadata record (:attr:`restore_metadata`)."""
        self.data_end: tuple[int, int] | None = None
        """(offset, data_section_crc) of the data-end record, when the walk reached it."""
        self.data_crc_note = ""
        """Why the data section fails its CRC ("" when it checks out, or was not checked)."""
        self.by_imucal = False
        """The header names imucal as the writer (which always writes ``imucal.config``)."""
        self.sealed_writer = False
        """The header says the writer seals every metadata record (:func:`integrity.seal`)."""
        self.unsealed: dict[str, tuple[int, dict[str, str]]] = {}
        """Metadata records without a checksum (name → offset, values): damaged ones when the
        file's writer seals its records (:meth:`judge_unsealed`)."""
        self.sealed_seen = False
        self.indexed_metadata: list[tuple[int, int, str]] = []
        """(offset, length, name) of each metadata record a verified summary's metadata index
        lists."""
        self.first_chunk: int | None = None
        """Offset of the first chunk (what lies before it is the header, schemas, channels and
        metadata)."""
        self.schemas: dict[int, mr.SchemaRecord] = {}
        self.channels: dict[int, mr.ChannelRecord] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.fixed: dict[int, tuple[np.dtype, _Sink]] = {}
        self.blocks: dict[int, _BlockChannel] = {}
        """The block-layout channels (docs/session-format.md, "The block layout")."""
        self._indexed_channels: dict[int, tuple[int, ...]] = {}
        self._index_rows: list[tuple[np.ndarray, str]] = []
        """Chunk index rows parsed at once (:meth:`chunk_indexes`) not yet in the two dicts
        above and below: they are put there when first looked at (a sound file read by its
        summary never looks: 1 ms of the main thread's time saved for 2,000 chunks)."""
        self.poses: list[Pose] = []
        self.capacity: dict[int, int] = {}
        self.compressions: set[str] = set()
        self.cut_at: int | None = None
        """Where the file is cut short (an incomplete record starts), if it is."""
        self.counts_verified = False
        """The summary's message counts are its own (CRC checked), not just bounded."""
        self.damaged: list[tuple[int, int, str]] = []
        """(offset, bytes lost, why) of each damaged record, skipped or (:attr:`kept`) partly or
        wholly recovered."""
        self.kept: dict[int, tuple[int, int]] = {}
        """(records kept, records held) of each damaged chunk (by offset) whose records were
        recovered: from its sound LZ4 blocks, or whole when only its record type was damaged."""
        self.retyped: set[int] = set()
        """Offsets of chunks whose record type byte is damaged but whose header checks out as a
        chunk's: read as chunks (their CRC checks their records)."""
        self.indexed_offsets: set[int] = set()
        """Where the summary's chunk index (verified or not) says a chunk starts."""
        self.unclosed = False
        self.summary_note = ""
        self.notes: list[str] = []
        self.chunk_sizes: list[int] = []
        self.footer_ok = False
        self._indexed_sizes: dict[int, tuple[str, int, int]] = {}
        self.summary_channels: list[bytes] = []
        """Channel records of a verified summary: they override damaged copies in the data."""
        self.index_table: list[np.ndarray] | None = []
        """A verified summary's chunk index entries as :data:`block_chunks.INDEX` rows, when
        every entry was parsed as one of imucal's layout (:func:`block_chunks.parse_chunk_indexes`;
        None when one was not): what :attr:`fast` reads the chunks by."""
        self.index_compression = ""
        """Their compression (one for all)."""
        self.walk_stopped = False
        """The last :meth:`walk` stopped where it was asked to."""
        self.fast = False
        """The chunks are read as the verified summary lists them (:meth:`indexed_tail`), not
        found by walking the file: any record not as listed raises :class:`_NotFast`."""

    # ------------------------------------------------------------------ 1: the data section
    def chunk_header_ok(self, pos: int, head: bytes, limit: int) -> int | None:
        """The record length if ``head`` (bytes from ``pos``) starts a plausible chunk record
        that ends by ``limit``; else None."""
        if len(head) < _CHUNK_NAME or head[0] != mr.OP_CHUNK:
            return None
        length, size, clen = _CHUNK_LEN.unpack_from(head, 1)
        if pos + _HEAD + length > limit or clen > 8 or size > _MAX_CHUNK_BYTES:
            return None
        if len(head) < _CHUNK_NAME + clen + 8:
            return None
        comp = head[_CHUNK_NAME : _CHUNK_NAME + clen]
        if comp not in (b"", b"lz4", b"zstd"):
            return None
        (records,) = mr._U64.unpack_from(head, _CHUNK_NAME + clen)
        if _CHUNK_NAME - _HEAD + clen + 8 + records != length:
            return None
        return length

    def resync(self, start: int, limit: int) -> int | None:
        """The offset of the next plausible chunk record at or after ``start``."""
        window = 1 << 20
        pos = start
        while pos < limit:
            block = self.buf.read(pos, min(window + 64, limit - pos))
            i = block.find(b"\x06")
            while 0 <= i < min(window, len(block)):
                if self.chunk_header_ok(pos + i, block[i : i + 64], limit) is not None:
                    return pos + i
                i = block.find(b"\x06", i + 1)
            pos += window
        return None

    def walk(self, limit: int, summary_start: int, stop_at: int | None = None
             ) -> list[tuple[int, int, int]]:
        """All sound top-level records of the data section, in order; only those before
        ``stop_at`` when a record starts there (:attr:`walk_stopped` then says so)."""
        self.walk_stopped = False
        items: list[tuple[int, int, int]] = []
        buf = self.buf
        pos = len(mr.MAGIC)
        if buf.size < pos + _HEAD:
            self.cut_at = pos
            return items
        op, length = mr._REC_HEAD.unpack_from(buf.read(pos, _HEAD), 0)
        allowed = _DATA_OPS
        after_header = pos + _HEAD + length
        if op == mr.OP_HEADER and length <= _MAX_HEADER_BYTES and pos + _HEAD + length > limit:
            self.cut_at = pos  # the file ends inside its header record
            return items
        if op != mr.OP_HEADER or length > _MAX_HEADER_BYTES:
            # A damaged header record (a flipped bit in its type or length) is damage, not a
            # file cut short: the data after it are read as after any damaged record.
            what = (f"damaged header record (record type 0x{op:02x}, not 0x{mr.OP_HEADER:02x})"
                    if op != mr.OP_HEADER else "damaged header record (impossible length)")
            nxt = pos + _HEAD + length
            if not (length <= _MAX_HEADER_BYTES and nxt + _HEAD <= limit
                    and buf.read(nxt, 1)[0] in _DATA_OPS):
                allowed = _AFTER_CHUNKS
                found = self.resync(pos + 1, limit)
                if found is None:
                    self.damaged.append((pos, limit - pos, what))
                    return items
                nxt = found
            self.damaged.append((pos, nxt - pos, what))
            after_header = nxt
        try:
            _profile, library = mr.parse_header(buf.read(pos + _HEAD, min(length, 4096)))
        except (ValueError, UnicodeDecodeError, struct.error):
            library = ""
        # imucal's own layout: schemas, channels and metadata, then only chunks. Anything else
        # in such a file is damage; after damage, only chunks are believed (a jump into the
        # middle of a damaged chunk must not yield its records as top-level messages).
        strict = library.startswith("imucal")
        self.by_imucal = strict
        self.sealed_writer = integrity.SEALED_WRITER in library
        if strict and allowed is _DATA_OPS:
            allowed = _DATA_OPS - {mr.OP_MESSAGE}  # imucal writes every message in a chunk
        pos = after_header
        while True:
            if pos == stop_at:
                self.walk_stopped = True
                return items
            if pos + _HEAD > limit:
                if pos < limit:
                    self.cut_at = pos
                elif summary_start == 0:
                    self.unclosed = True
                return items
            head = buf.read(pos, min(_HEAD + 64, limit - pos))
            op, length = mr._REC_HEAD.unpack_from(head, 0)
            bad = ""
            if op != mr.OP_CHUNK and self.chunk_header_ok(pos, bytes([mr.OP_CHUNK]) + head[1:],
                                                         limit) is not None:
                # A chunk whose record type byte is damaged (0x06 flipped to 0x04 reads as a
                # channel record): the rest of its header checks out as a chunk's, so it is
                # read as one, its CRC checking its records, and the damage is named.
                self.damaged.append((pos, 0, f"its record type is damaged (0x{op:02x}, not a "
                                     f"chunk's 0x{mr.OP_CHUNK:02x})"))
                self.retyped.add(pos)
                op = mr.OP_CHUNK
                allowed = _AFTER_CHUNKS if strict else allowed
                items.append((op, pos + _HEAD, length))
                pos += _HEAD + length
                continue
            if strict and op not in (mr.OP_METADATA, mr.OP_CHUNK) and allowed is not _AFTER_CHUNKS \
                    and pos + _HEAD + length <= limit and self.sealed_metadata(pos, op, length):
                op = mr.OP_METADATA  # its type byte was damaged; its own checksum checks out
                items.append((op, pos + _HEAD, length))
                pos += _HEAD + length
                continue
            if op != mr.OP_CHUNK and pos in self.indexed_offsets:
                bad = (f"damaged chunk header (record type 0x{op:02x} where the summary indexes "
                       "a chunk)")
            elif op not in allowed:
                bad = f"unexpected record type 0x{op:02x}"
            elif op == mr.OP_CHUNK:
                if self.chunk_header_ok(pos, head, limit) is None:
                    bad = "damaged chunk header"
            elif pos + _HEAD + length > limit:
                bad = "record runs past the end"
            elif op == mr.OP_DATA_END and length != 4:
                bad = "damaged data-end record"
            elif op == mr.OP_MESSAGE_INDEX and not _message_index_ok(buf.read(pos + _HEAD, 6),
                                                                     length):
                bad = "damaged message index"
            if op == mr.OP_CHUNK and strict:
                allowed = _AFTER_CHUNKS
            if bad:
                allowed = _AFTER_CHUNKS
                nxt = self.resync(pos + 1, limit)
                if nxt is None:
                    if op in _DATA_OPS and pos + _HEAD + length > limit and not summary_start:
                        self.cut_at = pos  # the usual crash: the last record is incomplete
                    else:
                        self.damaged.append((pos, limit - pos, bad))
                    return items
                self.damaged.append((pos, nxt - pos, bad))
                pos = nxt
                continue
            if op == mr.OP_DATA_END:
                self.data_end = (pos, mr._U32.unpack_from(buf.read(pos + _HEAD, 4))[0])
                if not self.footer_ok:
                    self.summary_note = ("the file ends after its data: the summary and footer "
                                         "are missing (cut short while closing)")
                return items
            items.append((op, pos + _HEAD, length))
            pos += _HEAD + length

    def sealed_metadata(self, pos: int, op: int, length: int) -> bool:
        """Whether the record at ``pos`` (of type ``op``, not metadata's) is a metadata record
        whose type byte is damaged: its body parses as one and its own checksum checks out
        (0x0c flipped to 0x04 reads as a channel record). Noted as restored."""
        if length > _MAX_METADATA_BYTES:
            return False
        got = integrity.sealed(self.buf.read(pos + _HEAD, length))
        if got is None:
            return False
        name = got[0]
        self.restored.append(f"its {name} metadata record's type byte is damaged (0x{op:02x}, "
                             f"not 0x{mr.OP_METADATA:02x}): read as the metadata record its "
                             "checksum says it is")
        return True

    # ------------------------------------------------------------------ 2: the summary
    @property
    def indexed_channels(self) -> dict[int, tuple[int, ...]]:
        """A verified summary's channel ids of the chunk at each offset (its message indexes)."""
        self._index_dicts()
        return self._indexed_channels

    @property
    def indexed_sizes(self) -> dict[int, tuple[str, int, int]]:
        """A verified summary's (compression, compressed size, uncompressed size) of the chunk
        at each offset: what a chunk whose own header is damaged is read by."""
        self._index_dicts()
        return self._indexed_sizes

    def _index_dicts(self) -> None:
        for rows, comp in self._index_rows:
            offs = rows["offset"].tolist()
            self._indexed_sizes.update(zip(offs, zip(itertools.repeat(comp),
                                                     rows["compressed"].tolist(),
                                                     rows["uncompressed"].tolist()), strict=True))
            self._indexed_channels.update(zip(offs, ((c,) for c in rows["cid"].tolist()),
                                              strict=True))
        self._index_rows = []

    def read_summary(self) -> tuple[int, list[tuple[int, int]]]:
        """(summary start or 0, chunk (offset, length) pairs the summary indexes). Statistics
        set the capacities only when the summary's CRC checks out (or is absent and the values
        are bounded by the file's size)."""
        foot = mr.parse_footer(self.buf)
        self.footer_ok = foot is not None
        if foot is None:
            return 0, []
        start, _offset_start, crc = foot
        if start == 0:
            return 0, []
        size = self.buf.size
        footer_pos = size - 8 - mr.FOOTER_SIZE
        if not len(mr.MAGIC) < start <= footer_pos:
            self.summary_note = "the footer is damaged"
            return 0, []
        verified = False
        # the summary and footer read at once: its records are parsed from memory
        summary = mr.BytesSource(self.buf.read(start, footer_pos + mr.FOOTER_SIZE - start),
                                 start)
        if crc:
            got = zlib.crc32(summary.read(start, footer_pos + mr.FOOTER_SIZE - 4 - start))
            if got != crc:
                self.summary_note = "the summary is damaged (CRC); read by scanning the data"
                return 0, []
            verified = True
        chunks: list[tuple[int, int]] = []
        try:
            pos = start
            while pos < footer_pos:
                if pos + _HEAD > footer_pos:
                    raise mr.Truncated(pos)
                op, length = mr._REC_HEAD.unpack_from(summary.read(pos, _HEAD))
                body = pos + _HEAD
                if body + length > footer_pos:
                    raise mr.Truncated(pos)
                if verified and op == mr.OP_CHUNK_INDEX:  # imucal's: a run of them at once
                    taken = self.chunk_indexes(summary, pos, footer_pos, start, chunks)
                    if taken:
                        pos += taken
                        continue
                pos = body + length
                if verified and op == mr.OP_SCHEMA:
                    self.on_schema(summary.read(body, length))
                elif verified and op == mr.OP_CHANNEL:
                    self.summary_channels.append(summary.read(body, length))
                elif op == mr.OP_STATISTICS:
                    counts = mr.parse_statistics(summary.read(body, length))
                    if verified or all(v <= size for v in counts.values()):
                        self.capacity = counts
                        self.counts_verified = verified
                elif verified and op == mr.OP_METADATA_INDEX:
                    c = mr.Cursor(summary.read(body, length))
                    at, ln = c.u64(), c.u64()
                    if len(mr.MAGIC) < at and at + ln <= start:
                        self.indexed_metadata.append((at, ln, c.str()))
                elif op == mr.OP_CHUNK_INDEX:
                    rec = summary.read(body, length)
                    off, ln = mr.parse_chunk_index(rec)
                    if len(mr.MAGIC) < off and off + ln <= start:
                        chunks.append((off, ln))
                        self.indexed_offsets.add(off)
                        if verified:
                            self.indexed_sizes[off] = mr.parse_chunk_index_sizes(rec)
                            self.indexed_channels[off] = mr.parse_chunk_index_channels(rec)
                            self.index_table = None
        except (mr.Truncated, struct.error, ValueError):
            self.summary_note = "the summary is damaged; read by scanning the data"
            self.capacity = {}
            self.indexed_offsets = set()
            return start, []
        return start, chunks

    def chunk_indexes(self, summary: mr.BytesSource, at: int, end: int, summary_start: int,
                      chunks: list[tuple[int, int]]) -> int:
        """Take the run of a verified summary's chunk index records from ``at`` that share
        imucal's layout at once (:func:`block_chunks.parse_chunk_indexes`), as the loop of
        :meth:`read_summary` takes each (the same chunks, sizes and channels); returns the
        bytes they take, 0 (nothing taken) when the record at ``at`` is not of that layout."""
        got = bc.parse_chunk_indexes(summary.data, at - summary.base, end - summary.base)
        if got is None:
            return 0
        rows, comp, taken = got
        off, ln = rows["offset"], rows["length"]
        rows = rows[(off > len(mr.MAGIC)) & (ln <= summary_start) & (off <= summary_start - ln)]
        offs, lns = rows["offset"].tolist(), rows["length"].tolist()
        chunks += zip(offs, lns, strict=True)
        self.indexed_offsets.update(offs)
        self._index_rows.append((rows, comp))  # indexed_sizes and _channels when looked at
        if self.index_table is not None:
            if self.index_table and comp != self.index_compression:
                self.index_table = None
            else:
                self.index_table.append(rows)
                self.index_compression = comp
        return taken

    # ------------------------------------------------------------------ 3: records
    def on_metadata(self, body: int, length: int) -> None:
        """A metadata record: kept when its own checksum checks out or it has none (a file
        written before the checksums, or by another tool); one that fails is left out and
        noted in :attr:`bad_metadata` — or, with :attr:`restore_metadata`, restored when exactly
        one content checks out."""
        raw = self.buf.read(body, length)
        try:
            name, values = mr.parse_metadata(raw)
            plain, ok = integrity.unseal(name, values, raw)
        except (struct.error, ValueError):  # UnicodeDecodeError too: a flipped bit of its text
            if not self.restore_metadata:
                raise
            name, plain, ok = "", {}, None
        if ok is not True and self.restore_metadata and (ok is False or not name):
            fixed = integrity.restore(bytes(raw))
            if fixed is not None:
                name, plain, what = fixed
                self.restored.append(f"its {name} metadata record failed its checksum and was "
                                     f"restored from it ({what})")
                ok = True
            elif not name:
                raise ValueError("malformed metadata")
        if ok is False:
            self.bad_metadata[name] = (body - _HEAD, plain)
            return
        if ok is None:
            self.unsealed[name] = (body - _HEAD, plain)
        else:
            self.sealed_seen = True
        self.metadata[name] = plain

    def judge_unsealed(self) -> None:
        """In a file whose writer seals every metadata record (its header says so, or another
        record carries a checksum), a record without one lost its checksum's key to damage: it
        is left out as one that fails its checksum."""
        if not (self.sealed_writer or self.sealed_seen):
            return
        for name, (at, values) in self.unsealed.items():
            if self.metadata.get(name) is values:
                del self.metadata[name]
                self.bad_metadata[name] = (at, values)

    def on_schema(self, body) -> None:
        s = mr.parse_schema(body)
        self.schemas[s.id] = s

    def on_channel(self, body) -> None:
        c = mr.parse_channel(body)
        self.channels[c.id] = c
        schema = self.schemas.get(c.schema_id)
        if schema is None or c.id in self.fixed:
            return
        if schema.name in ss.BLOCK_FIELDS and c.topic == ss.BLOCK_OF[schema.name][0]:
            if c.id in self.blocks:
                return
            self.check_cdr(c, schema)
            block = _BlockChannel(schema.name)
            if block.truth and not self.truth:  # its values not kept: only counted
                block.spec = _TRUTH_COUNTED
            block.sink = _Sink(block.spec, sum(self.chunk_sizes) // block.sample_bytes)
            self.blocks[c.id] = block
            return
        if schema.name == ss.SAMPLE_SCHEMA and c.topic == ss.SAMPLE_TOPIC:
            spec, dtype = _SAMPLE_FIELDS, ss.SAMPLE_RECORD
        elif schema.name == ss.TRUTH_SCHEMA and c.topic == ss.TRUTH_TOPIC:
            spec, dtype = _TRUTH_FIELDS if self.truth else _TRUTH_COUNTED, ss.TRUTH_RECORD
        elif schema.name == ss.ROS_IMU_SCHEMA and c.topic == ss.ROS_IMU_TOPIC:
            spec, dtype = _ROS_IMU_FIELDS, ss.ROS_IMU_RECORD
        else:
            return
        self.check_cdr(c, schema)
        self.fixed[c.id] = (dtype, _Sink(spec, self.capacity_for(c.id, dtype)))

    def check_cdr(self, c: mr.ChannelRecord, schema: mr.SchemaRecord) -> None:
        if schema.encoding != "ros2msg" or c.message_encoding != "cdr":
            raise ImucalError(
                f"{self.path}: channel {c.topic} has encoding {c.message_encoding!r} with a "
                f"{schema.encoding!r} schema, not cdr/ros2msg: it was not written by imucal"
            )

    def sink_of(self, cid: int) -> _Sink:
        """The output of a channel read as data (a fixed-size or a block channel)."""
        return self.blocks[cid].sink if cid in self.blocks else self.fixed[cid][1]

    def count_of(self, cid: int) -> int | None:
        """The samples (messages, for a per-sample channel) a verified summary says the
        channel holds, or None. A block channel's is the sum of its chunks' samples, each
        chunk's from its size in the summary's chunk index (one block message per chunk: as
        many chunks as the summary counts messages), else None."""
        if not self.counts_verified or cid not in self.capacity:
            return None
        if cid not in self.blocks:
            return self.capacity[cid]
        block = self.blocks[cid]
        sizes = [self.indexed_sizes[off][2] for off, ids in self.indexed_channels.items()
                 if ids == (cid,) and off in self.indexed_sizes]
        got = [block.samples_in(size) for size in sizes]
        if len(got) != self.capacity[cid] or any(n is None for n in got):
            return None
        return sum(n for n in got if n is not None)

    def capacity_for(self, cid: int, dtype: np.dtype) -> int | None:
        """Preallocation for a channel: the summary's count, bounded by what the chunks can
        hold (a damaged count never allocates more than the file could carry)."""
        bound = sum(self.chunk_sizes) // dtype.itemsize
        stat = self.capacity.get(cid)
        return bound if stat is None else min(stat, bound)

    def on_message_bytes(self, buf, body: int, length: int) -> None:
        """One message record handled alone (unchunked, or not in a run)."""
        cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", buf, body)
        data = buf[body + _MSG_HEAD : body + length]
        if cid in self.blocks:
            block = self.blocks[cid]
            columns, seq, t, _cid = block.decode(buf[body - _HEAD : body + length])
            block.sink.add_columns(block, columns, seq, t)
        elif cid in self.fixed:
            dtype, sink = self.fixed[cid]
            if length != dtype.itemsize - _HEAD and dtype == ss.ROS_IMU_RECORD:
                return  # another writer's /imu/data (another frame_id): not ours to read
            if length != dtype.itemsize - _HEAD:
                raise ImucalError(
                    f"{self.path}: a message on {self.channels[cid].topic} has "
                    f"{length - _MSG_HEAD} bytes, expected {dtype['payload'].itemsize}: "
                    "wrong schema"
                )
            sink.add(np.frombuffer(bytes(buf[body - _HEAD : body + length]), dtype))
        elif cid in self.channels and self.channels[cid].topic == ss.POSE_TOPIC:
            try:
                if self.channels[cid].message_encoding == "cdr":
                    d = ss.decode_pose(bytes(data))
                else:  # sessions written before poses were CDR (docs/session-format.md)
                    d = json.loads(bytes(data))
                self.poses.append(Pose(**{k: d[k] for k in
                                          ("pose", "start_counter", "stop_counter", "label",
                                           "expected_up") if k in d}, log_time_ns=log_time))
            except (ValueError, TypeError, KeyError, struct.error, UnicodeDecodeError):
                self.notes.append("a damaged pose annotation was skipped")

    def run_chunk(self, job: _ChunkJob, body: int, length: int, specs: ChannelSpecs) -> None:
        """A worker thread's part of one chunk: read, decompress, check and parse it (pread, the
        codecs, the CRC and numpy drop the GIL), then wait for the main thread to place its runs
        in the output and copy them there. ``job.items`` is None when the chunk defines schemas
        or channels and must be walked in order on the main thread."""
        self.run_group([(job, body, length)], specs)

    def run_group(self, group: list[tuple[_ChunkJob, int, int]], specs: ChannelSpecs) -> None:
        """:meth:`run_chunk` for consecutive chunks in one worker task: each is parsed (and its
        ``parsed`` set) before the first waits for its rows, so small chunks (a second each,
        docs/session-format.md) cost no thread hand-off apiece — each hand-off can wait for the
        GIL, which made 2048-sample chunks load 4x as long as 16384-sample ones."""
        for job, body, length in group:
            try:
                job.data, job.note = self.decompress_chunk(body, length, specs)
                job.items = parse_chunk_records(job.data, specs)
            except BaseException as exc:  # handed to the main thread, which judges it
                job.error = exc
            job.parsed.set()
        group[-1][0].ready.wait()  # the main thread releases the chunks in order (all of them
        for job, _body, _length in group:  # on an error), so the last one's release is all's
            if job.items is None or job.error is not None:
                continue
            for (_cid, run), target in zip(job.items, job.targets, strict=False):  # [] on error
                if target is not None:
                    target[0].copy(run, target[1])

    def decompress_chunk(self, body: int, length: int, specs: ChannelSpecs | None = None,
                         out: np.ndarray | None = None, raw: np.ndarray | None = None
                         ) -> tuple[Any, ChunkNote | None]:
        """(the chunk's records, None) once they decompress and pass the CRC check: a view of
        ``out`` (a buffer the worker reuses) when given and large enough, else their own bytes;
        the chunk record is read into ``raw`` (reused too) when given and large enough.
        A damaged LZ4 chunk of checksummed blocks gives (the messages of its sound blocks,
        (bytes lost, why, records kept, records held)) instead (:func:`salvage_records`, with
        ``specs``); any other damage raises ``_Corrupt``."""
        record = (self.buf.read_into(body, length, raw) if raw is not None and length <= len(raw)
                  else memoryview(self.buf.read(body, length)))
        ch = mr.parse_chunk(record)  # no copy of the data
        size = ch.uncompressed_size
        checksum_only = ""  # what the LZ4 library refuses while the chunk passes its CRC (a
        # block's own checksum, the framing): that is the damaged part, every record is sound
        try:
            try:
                if out is not None and size <= len(out):
                    data = mr.decompress_into(ch.data, ch.compression, size, out)
                    if self.check_blocks and ch.compression == "lz4":
                        checksum_only = _blocks_check_out(ch.data)
                else:
                    data = mr.decompress(ch.data, ch.compression, size)
            except mr.LZ4HeaderDamaged as exc:  # the blocks may all be sound
                raise _Corrupt(str(exc)) from None
            except RuntimeError as exc:
                if "Checksum_invalid" not in str(exc) or ch.compression != "lz4":
                    raise _Corrupt(f"chunk fails its CRC check (it does not decompress: {exc})"
                                   ) from None
                # the LZ4 library checked the blocks: decoded without their checksums, the
                # chunk's CRC says whether only a checksum is damaged
                try:
                    data = mr.decompress_into(ch.data, "lz4", size, np.empty(size, np.uint8))
                except ValueError:
                    data = b""
                if len(data) == size and _CHECK_CRC and (ch.crc or self.by_imucal) \
                        and mr.crc32(data) == ch.crc:
                    checksum_only = "an LZ4 block's own checksum is damaged"
                else:
                    raise _Corrupt("chunk fails its CRC check (an LZ4 block fails its "
                                   "checksum)") from None
            except ValueError as exc:  # data that do not decode cannot have the CRC either
                if ch.compression not in _COMPRESSIONS:
                    raise _Corrupt(str(exc)) from None
                raise _Corrupt(f"chunk fails its CRC check ({exc})") from None
            except Exception as exc:  # corrupt compressed data
                if "Checksum_invalid" in str(exc):  # the LZ4 library checked the blocks
                    raise _Corrupt("chunk fails its CRC check (an LZ4 block fails its "
                                   "checksum)") from None
                raise _Corrupt(f"chunk fails its CRC check (it does not decompress: {exc})"
                               ) from None
            if len(data) != size:
                raise _Corrupt("chunk fails its CRC check (it is shorter than it declares)")
            # MCAP's CRC 0 is "not computed", but imucal's writer always computes it: in a
            # session imucal wrote, 0 is a damaged field, checked like any (tester10's T10-3)
            if _CHECK_CRC and (ch.crc or self.by_imucal) and mr.crc32(data) != ch.crc:
                raise _Corrupt("chunk fails its CRC check")
        except _Corrupt as why:
            if ch.compression != "lz4" or specs is None:
                raise
            kept = salvage_records(*mr.lz4_salvage(ch.data, size), specs)
            if kept is None:
                raise
            data, k, total = kept
            self.compressions.add(ch.compression)
            lost = (length + _HEAD) * (total - k) // total
            # worded alike however a damaged block showed (its checksum, the CRC, the size);
            # a damaged frame header is named as such (its blocks may all be sound)
            words = str(why) if str(why).startswith("its LZ4 frame header") else \
                "it fails its CRC check"
            return data, (lost, words, k, total)
        self.compressions.add(ch.compression)
        if checksum_only:
            items = parse_chunk_records(data, specs or {}) or []
            n = sum(1 if cid is None else len(v) for cid, v in items)
            return data, (0, f"{checksum_only} (the chunk passes its CRC, so every record is "
                             "as written)", n, n)
        return data, None

    def headless_chunk(self, pos: int, length: int) -> list[ChunkItem]:
        """The messages of the sound LZ4 blocks of a chunk whose own header is damaged (the walk
        skipped it), found by the verified summary's chunk index: its compressed data end the
        record, and the blocks' checksums (there is no CRC to trust) say which bytes are sound.
        The walk has already named the damage."""
        _comp, csize, size = self.indexed_sizes[pos]
        end = pos + _HEAD + length
        if not 0 < csize <= length or size > _MAX_CHUNK_BYTES:
            return []
        frame = self.buf.read(end - csize, csize)
        kept = salvage_records(*mr.lz4_salvage(frame, size), self.specs())
        if kept is None:
            return []
        data, k, total = kept
        for i, (at, _lost, why) in enumerate(self.damaged):  # the walk's entry for this chunk
            if at == pos:
                self.damaged[i] = (at, (length + _HEAD) * (total - k) // total,
                                   f"{why}; read by the summary's chunk index")
                self.kept[pos] = (k, total)
        return parse_chunk_records(data, self.specs()) or []

    def note_damage(self, pos: int, lost: int, why: str,
                    kept: tuple[int, int] | None = None) -> None:
        """Record a damaged record at ``pos``, with (records kept, records held) when it is a
        chunk whose sound records were kept; one entry per record (the walk may have named a
        chunk's record type already)."""
        for i, (at, was_lost, was) in enumerate(self.damaged):
            if at == pos:
                self.damaged[i] = (at, max(lost, was_lost), f"{was}; {why}")
                break
        else:
            self.damaged.append((pos, lost, why))
        if kept is not None:
            self.kept[pos] = kept
        else:
            self.kept.pop(pos, None)

    def note_retyped(self, pos: int, n: int) -> None:
        """A chunk with a damaged record type whose records were all read (:attr:`retyped`)."""
        if pos in self.retyped and pos not in self.kept:
            self.kept[pos] = (n, n)

    def specs(self) -> ChannelSpecs:
        return {cid: (dtype, sink.spec) for cid, (dtype, sink) in self.fixed.items()}

    def apply(self, items: list[ChunkItem]) -> None:
        bad = _BadBlocks()
        for cid, value in items:
            if cid is None:
                with bad.skip():
                    self.on_message_bytes(value, _HEAD, len(value) - _HEAD)
            else:
                self.fixed[cid][1].add(value)
        bad.raise_if_any(len(items))

    def place(self, items: list[ChunkItem], targets: list[tuple[_Sink, int] | None]) -> None:
        """Give each run of fixed-size records its output rows, in file order, appending them to
        ``targets`` (the copy is left to the worker thread; if a later record fails here, the
        rows given so far are still filled); other messages, and runs past a sink's capacity,
        are handled here."""
        bad = _BadBlocks()
        for cid, value in items:
            target = None
            if cid is None:
                with bad.skip():
                    self.on_message_bytes(value, _HEAD, len(value) - _HEAD)
            else:
                sink = self.fixed[cid][1]
                start = sink.reserve(len(value))
                if start is None:
                    sink.add(value)
                else:
                    sink.note(value)
                    target = (sink, start)
            targets.append(target)
        bad.raise_if_any(len(items))

    def read(self) -> None:
        """Read the file: a sound block-layout file as its verified summary lists its chunks
        (:attr:`fast`); anything not as listed there — damage, another layout — is read again
        from the start the general way, by walking the file, which judges and names it."""
        if _FAST and _PLANNED and not (self.check_blocks or self.restore_metadata
                                       or self.damaged):
            try:
                self.read_once(fast=True)
                return
            except _NotFast:
                self.__init__(self.buf, self.path)  # type: ignore[misc]
        self.read_once(fast=False)

    def read_once(self, fast: bool) -> None:
        summary_start, indexed = self.read_summary()
        limit = self.buf.size
        if summary_start:
            limit = summary_start
        table = self.indexed_tail(summary_start) if fast else None
        if table is None:
            items = self.walk(limit, summary_start)
        else:  # the records before the first chunk only: the chunks are read by the summary
            items = self.walk(limit, summary_start, stop_at=int(table["offset"][0]))
            self.fast = self.walk_stopped and not (self.damaged or self.restored)
            if not self.fast:
                raise _NotFast
        seen = {body - _HEAD for op, body, _ in items if op == mr.OP_CHUNK}
        for off, ln in [] if self.fast else indexed:  # chunks the walk skipped as damaged but the index knows
            if off not in seen and ln > _HEAD:
                head = self.buf.read(off, min(_HEAD + 64, ln))
                if self.chunk_header_ok(off, head, off + ln) == ln - _HEAD:
                    items.append((mr.OP_CHUNK, off + _HEAD, ln - _HEAD))
                    self.damaged = [d for d in self.damaged if not d[0] <= off < d[0] + d[1]]
                elif self.indexed_sizes.get(off, ("",))[0] == "lz4":
                    items.append((_OP_HEADLESS_CHUNK, off + _HEAD, ln - _HEAD))
        walked = {body - _HEAD for op, body, _ in items if op == mr.OP_METADATA}
        for at, ln, _name in self.indexed_metadata:  # metadata the walk skipped (a damaged
            if at not in walked and ln > _HEAD:      # header before it): where the index says
                op = self.buf.read(at, 1)[0]
                if op == mr.OP_METADATA or self.sealed_metadata(at, op, ln - _HEAD):
                    items.append((mr.OP_METADATA, at + _HEAD, ln - _HEAD))
        items.sort(key=lambda it: it[1])
        self.chunk_sizes = (table["uncompressed"].tolist() if self.fast and table is not None else
                            [self.uncompressed_size(body) for op, body, _ in items
                             if op == mr.OP_CHUNK])
        if self.summary_channels:  # verified: these are sound, the data's copies may not be
            items = [it for it in items if it[0] not in (mr.OP_SCHEMA, mr.OP_CHANNEL)]
            for body in self.summary_channels:
                self.on_channel(body)
        self.first_chunk = next((body - _HEAD for op, body, _ in items
                                 if op in (mr.OP_CHUNK, _OP_HEADLESS_CHUNK)), None)
        if self.fast and table is not None:
            self.first_chunk = int(table["offset"][0])
            self.process_general(items)  # the records before the chunks
            self.process_indexed(table)
        else:
            self.process(items)
        self.judge_unsealed()
        if self.check_blocks:
            self.check_data_section()

    def check_data_section(self) -> None:
        """Check the data-end record's ``data_section_crc`` (0: not written, as in files written
        before it and by most other tools) against the bytes before it, when nothing else is
        found damaged (then it cannot check out anyway): it covers what no other check does — the
        header, schema and channel records, chunk headers and message indexes."""
        if self.data_end is None or not self.data_end[1] or self.damaged or self.bad_metadata \
                or self.restored or self.cut_at is not None:
            return
        at, want = self.data_end
        if integrity.data_section_crc(self.buf, at) != want:
            self.data_crc_note = (
                "the data section fails its CRC (data_section_crc) though every chunk and "
                "metadata record checks out: a record no other check covers is damaged (a "
                "message index, a chunk's header, a schema or channel record)")

    def indexed_tail(self, summary_start: int) -> np.ndarray | None:
        """The verified summary's chunk index entries (sorted by offset) when its chunks and
        their message indexes (one channel's per chunk) follow each other without a gap up to a
        data-end record just before the summary, as imucal writes a file — what the walk would
        find from the first chunk on, the records' own headers being checked as each chunk is
        read (:func:`block_chunks.read_block_chunks`, :meth:`check_indexed`); else None. The
        data-end record is read here."""
        if not self.index_table or not self.counts_verified \
                or self.index_compression not in _COMPRESSIONS:
            return None
        table = np.concatenate(self.index_table)
        table = table[np.argsort(table["offset"], kind="stable")]
        if np.isin(table["cid"], list(self.summary_fixed_channels())).any():
            return None  # per-sample channels: read by walking (no attempt to undo)
        if len(table) != len(self.indexed_offsets) \
                or np.any(table["uncompressed"] > _MAX_CHUNK_BYTES) \
                or np.any(table["mi_length"] > summary_start):
            return None
        pos = bc.tiling_end(table)
        end = mr.RECORD_HEADER_SIZE + 4
        if pos is None or pos + end != summary_start:
            return None
        op, length, crc = struct.unpack("<BQI", self.buf.read(pos, end))
        if op != mr.OP_DATA_END or length != 4:
            return None
        self.data_end = (pos, crc)
        return table

    def summary_fixed_channels(self) -> set[int]:
        """The ids of a verified summary's channels that are read as fixed-size records (the
        per-sample layout's, ``/imu/data``): chunks of theirs are not read by the summary."""
        ids = set()
        for body in self.summary_channels:
            try:
                c = mr.parse_channel(body)
            except (struct.error, ValueError):
                continue
            schema = self.schemas.get(c.schema_id)
            if schema is not None and (schema.name, c.topic) in _FIXED_CHANNELS:
                ids.add(c.id)
        return ids

    def check_indexed(self, row: np.ndarray) -> None:
        """Raise :class:`_NotFast` unless the chunk record of the index entry ``row`` and the
        message index after it have the headers the verified summary implies (what the walk
        would check)."""
        off, ln, mi_length = int(row["offset"]), int(row["length"]), int(row["mi_length"])
        comp = self.index_compression
        width = _CHUNK_NAME + len(comp) + 8
        head = self.buf.read(off, width)
        op, length, got_size, clen = _CHUNK_LEN_AT.unpack_from(head, 0)
        (records,) = mr._U64.unpack_from(head, width - 8)
        mop, mlength, cid, nbytes = struct.unpack("<BQHI", self.buf.read(off + ln, 15))
        if (op, length, got_size, clen, head[_CHUNK_NAME : width - 8], records) != (
                mr.OP_CHUNK, ln - _HEAD, int(row["uncompressed"]), len(comp), comp.encode(),
                int(row["compressed"])) \
                or (mop, mlength, cid) != (mr.OP_MESSAGE_INDEX, mi_length - _HEAD, int(row["cid"])) \
                or nbytes % 16 or 6 + nbytes != mlength:
            raise _NotFast

    def process_indexed(self, table: np.ndarray) -> None:
        """Read the chunks as the verified summary lists them (:attr:`fast`; ``table`` from
        :meth:`indexed_tail`): a block channel's chunk holds one block message, its samples
        told by its size, and worker threads read groups of consecutive block chunks straight
        into the output (:func:`block_chunks.read_block_chunks`); a chunk of another channel
        that is not read as data (poses) is read here, while they work. Raises
        :class:`_NotFast` for any other chunk, or one not as listed."""
        cid, size = table["cid"], table["uncompressed"]
        if any(c in self.fixed for c in np.unique(cid).tolist()):
            raise _NotFast
        block = np.isin(cid, list(self.blocks))
        n = np.zeros(len(table), np.int64)
        keys = np.unique((cid[block].astype(np.int64) << 33) | size[block])  # (size <= 2**32)
        for c, u in zip((keys >> 33).tolist(), (keys & ((1 << 33) - 1)).tolist(), strict=True):
            k = self.blocks[c].samples_in(u)
            if not k:
                raise _NotFast
            n[(cid == c) & (size == u)] = k
        if np.any(table["mi_length"][block] != bc.MESSAGE_INDEX_OF_ONE):
            raise _NotFast
        start = np.zeros(len(table), np.int64)
        out, total, counts = {}, {}, {}
        for c in np.unique(cid[block]).tolist():
            rows = np.flatnonzero(cid == c)
            start[rows[1:]] = np.cumsum(n[rows])[:-1]
            total[c], counts[c] = int(n[rows].sum()), rows
            out[c] = {f: np.empty((total[c], *shape), dt)
                      for f, (dt, shape) in self.blocks[c].sink.spec.items()}
        kinds = {c: bc.BlockKind(b.fields, b.truth, b.offsets, b.revision)
                 for c, b in self.blocks.items()}
        total_bytes = int(size[block].sum())
        work = bc.groups(table, block, n, start,
                         max(_FAST_GROUP_MIN, min(_FAST_GROUP_BYTES, total_bytes // 12)))
        for c in counts:  # the truth's values not kept: block_chunks writes them into one row
            if self.blocks[c].truth and "q" not in out[c]:
                out[c].update(_discard(total[c]))
        seqs = np.zeros(len(table), np.int64)
        expect = bc.Expected(table, self.index_compression)
        taken = itertools.count()
        stop = threading.Event()
        spans: list[tuple[int, int, int, bool]] = []  # (channel, first row, end, forward)

        def worker() -> bool:
            np.setbufsize(bc.UFUNC_BUFFER)  # this thread's ufuncs (a pool thread of this load)
            bufs = bc.Buffers(mapped)
            try:
                while not stop.is_set() and (g := next(taken)) < len(work):
                    idx, group = work[g]
                    got = bc.read_block_chunks(self.buf, group, self.index_compression, kinds,
                                               out, bufs, _CHECK_CRC, spans, expect,
                                               self.by_imucal)
                    if got is None:
                        stop.set()
                        return False
                    seqs[idx] = got
            finally:
                bufs.done()
            return True

        others: list[list[ChunkItem]] = []
        mapped = self.buf.leased_map() if _MAP and isinstance(self.buf, mr.PreadFile) else None
        with contextlib.ExitStack() as release, ThreadPoolExecutor(
                max_workers=_PLANNED_WORKERS) as pool:
            if mapped is not None:  # (after the pool's exit: the workers done with the map)
                release.callback(self.buf.release_map, mapped)
            futures = [pool.submit(worker) for _ in range(min(_PLANNED_WORKERS, len(work)))]
            try:
                for row in table[~block]:
                    self.check_indexed(row)
                    body, length = int(row["offset"]) + _HEAD, int(row["length"]) - _HEAD
                    try:
                        data, note = self.decompress_chunk(body, length, self.specs())
                    except _Corrupt:
                        raise _NotFast from None
                    items = parse_chunk_records(data, self.specs())
                    if note is not None or items is None or any(
                            c is not None or _channel_of(v) in self.blocks for c, v in items):
                        raise _NotFast
                    others.append(items)
                done = [f.result() for f in futures]
            finally:  # an error here, or Ctrl-C: the workers stop after their group
                stop.set()
        if not all(done):
            raise _NotFast
        for items in others:
            self.apply(items)
        for c, rows in counts.items():
            sink = self.blocks[c].sink
            sink.forward = _spans_forward(out[c]["counter"], [sp for sp in spans if sp[0] == c])
            sink.arrays, sink.parts, sink.n = {f: out[c][f] for f in sink.spec}, [], total[c]
            sink.messages += len(rows)
            sink.first_seq = int(seqs[rows[0]])
            sink.last_seq = int(seqs[rows[-1]]) + int(n[rows[-1]]) - 1
        self.compressions.add(self.index_compression)

    def uncompressed_size(self, body: int) -> int:
        return int(mr._U64.unpack_from(self.buf.read(body + 16, 8), 0)[0])

    def process(self, items: list[tuple[int, int, int]]) -> None:
        """Handle the top-level records in file order: those before the first chunk here, then
        the chunks by :meth:`process_planned` when the file is laid out as imucal writes it,
        else by :meth:`process_general`."""
        first = next((i for i, it in enumerate(items) if it[0] in (mr.OP_CHUNK,
                                                                    _OP_HEADLESS_CHUNK)),
                     len(items))
        self.process_general(items[:first])
        rest = items[first:]
        plan = self.plan(rest) if _PLANNED else None
        if plan is None or not self.process_planned(rest, plan):
            self.process_general(rest)

    # ------------------------------------------------------------------ 3a: the planned path
    def plan(self, rest: list[tuple[int, int, int]]) -> list[_Planned] | None:
        """Where each chunk's records go, from its message index records (read before any chunk
        is decompressed): a chunk whose only channel is a fixed-size one, with as many entries as
        its uncompressed size holds records, fills the next rows of that channel's output; a
        chunk whose message indexes name no fixed-size channel (poses) is handled whole. None
        (the general path) for any other layout: a chunk without message indexes, channels mixed
        in a chunk, a count that does not match, messages or channel records among the chunks."""
        chunks: list[tuple[int, int, int, dict[int, int]]] = []
        sizes = iter(self.chunk_sizes)
        for op, body, length in rest:
            if op == mr.OP_CHUNK:
                chunks.append((body, length, next(sizes, -1), {}))
            elif op == mr.OP_MESSAGE_INDEX:
                cid, nbytes = struct.unpack("<HI", self.buf.read(body, 6))
                if not chunks or cid in chunks[-1][3]:
                    return None
                chunks[-1][3][cid] = nbytes // 16
            elif op != mr.OP_METADATA:
                return None
        rows: dict[int, int] = {}
        plan = []
        for body, length, size, counts in chunks:
            fixed = [cid for cid in counts if cid in self.fixed or cid in self.blocks]
            if not counts or (fixed and len(counts) > 1):
                return None
            if not fixed:
                plan.append(_Planned(body, length, None, 0, 0, size))
                continue
            cid = fixed[0]
            if cid in self.blocks:  # one block message, its samples told by its size
                got = self.blocks[cid].samples_in(size)
                if counts[cid] != 1 or not got:
                    return None
                n = got
            else:
                n = counts[cid]
                if n == 0 or n * self.fixed[cid][0].itemsize != size:
                    return None
            plan.append(_Planned(body, length, cid, n, rows.get(cid, 0), size))
            rows[cid] = rows.get(cid, 0) + n
        return plan

    def process_planned(self, rest: list[tuple[int, int, int]], plan: list[_Planned]) -> bool:
        """Read the chunks as planned (:meth:`plan`): worker threads take the next chunk, read,
        decompress (into a buffer each reuses, so no fresh memory per chunk), CRC-check it,
        check that its records are the planned channel's, and copy their fields into the rows
        planned for them — no hand-off to the main thread per chunk. A damaged chunk leaves its
        rows empty (or partly filled from its sound blocks), and the rows are closed up at the
        end. Returns False, having changed nothing, when a chunk's records are not what its
        message index says (then the general path reads the file)."""
        total: dict[int, int] = {}
        for c in plan:
            if c.cid is not None:
                total[c.cid] = c.start + c.n
        out = {cid: {f: np.empty((n, *shape), dt) for f, (dt, shape) in
                     self.sink_of(cid).spec.items()} for cid, n in total.items()}
        dest = {cid: {f: _row_bytes(a) for f, a in arrays.items()} for cid, arrays in out.items()}
        checks = {cid: _RecordCheck(self.fixed[cid][0], cid) for cid in total
                  if cid in self.fixed}
        specs = self.specs()
        largest = max((c.size for c in plan if c.cid is not None), default=0)
        results: list[Any] = [None] * len(plan)
        taken = itertools.count()
        stop = threading.Event()

        read_size = max((c.length for c in plan if c.cid is not None), default=0)

        def work() -> None:
            try:
                chunks()
            except BaseException:  # a bug, not damage: the other workers stop at once
                stop.set()
                raise

        def chunks() -> None:
            buf, raw = np.empty(largest, np.uint8), np.empty(read_size, np.uint8)
            while not stop.is_set() and (i := next(taken)) < len(plan):
                c = plan[i]
                try:
                    data, note = self.decompress_chunk(
                        c.body, c.length, specs, *((buf, raw) if c.cid is not None else ()))
                except _Corrupt as why:
                    results[i] = (0, None, None, (c.length + _HEAD, str(why), -1, -1), 0)
                    continue
                if c.cid is None:
                    results[i] = bytes(data)
                    continue
                if c.cid in self.blocks:
                    results[i] = self.planned_block(c, data, out[c.cid])
                    if results[i] is False:
                        stop.set()
                        return
                    continue
                rec = np.frombuffer(data, self.fixed[c.cid][0])
                if len(rec) > c.n or (note is None and len(rec) != c.n) or not checks[c.cid](rec):
                    results[i] = False
                    stop.set()
                    return
                payload = rec["payload"]
                for f, dst in dest[c.cid].items():
                    dst[c.start : c.start + len(rec)] = _row_bytes(
                        rec[f] if f == "log_time" else payload[f])
                seq = rec["sequence"]
                results[i] = (len(rec), int(seq[0]), int(seq[-1]), note, 0) if len(rec) else \
                    (0, None, None, note, 0)

        with ThreadPoolExecutor(max_workers=_PLANNED_WORKERS) as pool:
            try:
                for future in [pool.submit(work) for _ in range(_PLANNED_WORKERS)]:
                    future.result()
            except BaseException:  # Ctrl-C here: the workers stop after their chunk, not at
                stop.set()         # the end of the file
                raise
        if stop.is_set():
            return False
        others = {}
        for i, c in enumerate(plan):  # chunks of other channels: nothing of a fixed one inside
            if c.cid is None and isinstance(results[i], bytes):
                items = parse_chunk_records(results[i], specs)
                if items is None or any(cid is not None or _channel_of(v) in self.blocks
                                        for cid, v in items):
                    return False
                others[i] = items
        kept: dict[int, list[tuple[int, int]]] = {cid: [] for cid in total}
        for i, c in enumerate(plan):
            r = results[i]
            if i in others:
                self.apply(others[i])
                self.note_retyped(c.body - _HEAD, len(others[i]))
                continue
            if isinstance(r, bytes):
                continue
            n, first, last, note, messages = r
            if note is not None:
                self.note_damage(c.body - _HEAD, note[0], note[1],
                                 None if note[2] < 0 else (note[2], note[3]))
            else:
                self.note_retyped(c.body - _HEAD, n if c.cid is not None else 0)
            if c.cid is None:
                continue
            kept[c.cid].append((c.start, n))
            sink = self.sink_of(c.cid)
            sink.messages += messages
            if n:
                sink.first_seq = first if sink.first_seq is None else sink.first_seq
                sink.last_seq = last
        for op, body, length in rest:
            if op == mr.OP_METADATA:
                try:
                    self.on_metadata(body, length)
                except (struct.error, ValueError, UnicodeDecodeError):
                    self.damaged.append((body - _HEAD, length + _HEAD, "malformed metadata"))
        for cid, runs in kept.items():
            sink = self.sink_of(cid)
            arrays = out[cid]
            if any(n < c_n for (_, n), c_n in zip(runs, [c.n for c in plan if c.cid == cid],
                                                 strict=True)):  # close up the damaged rows
                arrays = {f: np.concatenate([a[s : s + n] for s, n in runs])
                          for f, a in arrays.items()}
            sink.arrays, sink.parts = arrays, []
            sink.n = sum(n for _, n in runs)
        return True

    def planned_block(self, c: _Planned, data, dest: dict[str, np.ndarray]) -> Any:
        """A worker's part of one planned chunk of a block channel: its one block message
        decoded and copied into the planned rows of ``dest``; (samples, first and last sample
        index, None, 1 message), or False when it is not the block its plan says."""
        assert c.cid is not None
        block = self.blocks[c.cid]
        try:
            columns, seq, t, cid = block.decode(data)
        except ValueError:
            return False
        if cid != c.cid or _samples_of(columns) != c.n:
            return False
        block.copy(columns, t, dest, c.start)
        return (c.n, seq, seq + c.n - 1, None, 1)

    # ------------------------------------------------------------------ 3b: the general path
    def process_general(self, items: list[tuple[int, int, int]]) -> None:
        """Handle the top-level records in file order. Chunks go through the worker threads
        (:meth:`run_chunk`), up to ``_AHEAD`` ahead of the one the main thread is placing; the
        main thread only judges each chunk, places its runs and handles the small records."""
        buf = self.buf
        chunks = [(body, length) for op, body, length in items if op == mr.OP_CHUNK]
        jobs: dict[int, tuple[_ChunkJob, Future]] = {}
        copying: deque[Future] = deque()
        next_chunk = 0
        done_chunk = 0
        sizes = (self.chunk_sizes if len(self.chunk_sizes) == len(chunks)
                 else [_GROUP_BYTES] * len(chunks))
        group_ends: deque[int] = deque()
        """The chunk after each group submitted and not yet placed in full."""
        with ThreadPoolExecutor(max_workers=_WORKERS) as pool:
            try:
                for op, body, length in items:
                    pos = body - _HEAD
                    try:
                        if op == mr.OP_CHUNK:
                            while group_ends and group_ends[0] <= done_chunk:
                                group_ends.popleft()
                            while next_chunk < len(chunks) and len(group_ends) < _AHEAD:
                                group: list[tuple[_ChunkJob, int, int]] = []
                                group_bytes = 0
                                while next_chunk < len(chunks) and (
                                        not group or group_bytes < _GROUP_BYTES):
                                    b, n = chunks[next_chunk]
                                    group.append((_ChunkJob(), b, n))
                                    group_bytes += sizes[next_chunk]
                                    next_chunk += 1
                                group_ends.append(next_chunk)
                                future = pool.submit(self.run_group, group, self.specs())
                                for j, (job, _b, _n) in enumerate(group):
                                    jobs[next_chunk - len(group) + j] = (job, future)
                            job, future = jobs.pop(done_chunk)
                            done_chunk += 1
                            copying.append(future)
                            targets: list[tuple[_Sink, int] | None] = []
                            try:  # released whatever happens, Ctrl-C in the wait too: its
                                job.parsed.wait()  # worker waits for it (or hangs the exit)
                                if job.error is not None:
                                    raise job.error
                                if job.note is not None:
                                    self.note_damage(pos, job.note[0], job.note[1],
                                                     (job.note[2], job.note[3]))
                                chunk_items = job.items
                                if chunk_items is None:
                                    chunk_items = parse_chunk_records(job.data, self.specs(),
                                                                      self) or []
                                    self.apply(chunk_items)
                                else:
                                    self.place(chunk_items, targets)
                                if job.note is None:
                                    self.note_retyped(pos, sum(1 if cid is None else len(v)
                                                               for cid, v in chunk_items))
                            finally:
                                job.release(targets)
                        elif op == _OP_HEADLESS_CHUNK:
                            self.apply(self.headless_chunk(pos, length))
                        elif op == mr.OP_MESSAGE:
                            self.on_message_bytes(buf.read(pos, length + _HEAD), _HEAD, length)
                        elif op == mr.OP_SCHEMA:
                            self.on_schema(buf.read(body, length))
                        elif op == mr.OP_CHANNEL:
                            self.on_channel(buf.read(body, length))
                        elif op == mr.OP_METADATA:
                            self.on_metadata(body, length)
                    except _Corrupt as c:
                        self.note_damage(pos, length + _HEAD, str(c))
                    except _BadBlocks as b:  # only those messages are lost (finding R6-7):
                        records = len(job.data) if op == mr.OP_CHUNK else 0  # their share of
                        lost = ((length + _HEAD) * b.lost // records if records  # the record
                                else min(b.lost, length + _HEAD))
                        self.note_damage(pos, lost, b.why, (b.kept, b.held))
                    except _BadBlock as b:  # a block message outside any chunk
                        self.note_damage(pos, length + _HEAD, str(b))
                    except (struct.error, ValueError, UnicodeDecodeError, KeyError,
                            TypeError) as exc:
                        self.note_damage(pos, length + _HEAD,
                                         f"malformed ({type(exc).__name__})")
                    while copying and copying[0].done():  # outside the judging above: a
                        copying.popleft().result()        # failed copy is a bug, not damage
                for f in copying:
                    f.result()
            finally:  # on an error, no worker may stay waiting for its rows
                for job, future in jobs.values():
                    future.cancel()
                    job.release([])
                    job.release([])

    # ------------------------------------------------------------------ the verdict
    @property
    def missing_metadata(self) -> list[str]:
        """Metadata records a verified summary lists that were not read (nor found damaged)."""
        return [n for n in dict.fromkeys(n for _, _, n in self.indexed_metadata)
                if n not in self.metadata and n not in self.bad_metadata]

    @property
    def truncated(self) -> bool:
        return bool(self.cut_at is not None or self.damaged or self.unclosed
                    or self.summary_note or self.restored or self.data_crc_note
                    or self.bad_metadata or self.missing_metadata)

    @property
    def recovered(self) -> int:
        end = self.buf.size if self.cut_at is None else self.cut_at
        return max(0, end - sum(n for _, n, _ in self.damaged))

    @property
    def problem(self) -> str:
        parts = []
        damaged = sorted(self.damaged)
        skipped = [d for d in damaged if d[0] not in self.kept]
        saved = [d for d in damaged if d[0] in self.kept]
        if skipped:
            first = skipped[0]
            k = len(skipped)
            parts.append(f"{k} damaged record{'s' if k > 1 else ''} skipped (the record at byte "
                         f"{first[0]}: {first[2]})")
        if saved:  # worded by what was kept: all of a chunk's records may be
            first = saved[0]
            got = sum(self.kept[d[0]][0] for d in saved)
            held = sum(self.kept[d[0]][1] for d in saved)
            if len(saved) == 1:
                parts.append(f"1 damaged chunk, {got:,} of its {held:,} records recovered (the "
                             f"chunk at byte {first[0]}: {first[2]})")
            else:
                parts.append(f"{len(saved)} damaged chunks, {got:,} of their {held:,} records "
                             f"recovered (the first at byte {first[0]}: {first[2]})")
        if self.cut_at is not None:
            parts.append(f"the file is cut short at byte {self.cut_at}")
        elif self.unclosed:
            parts.append("the file has no summary or footer (the recording was not closed)")
        if self.summary_note and not (self.unclosed or self.cut_at is not None):
            parts.append(self.summary_note)
        for name in self.bad_metadata:
            parts.append(f"its {name} metadata record fails its checksum (left out)")
        for name in self.missing_metadata:
            parts.append(f"its {name} metadata record, which the summary lists, is damaged "
                         "(not read)")
        parts += self.restored
        if self.data_crc_note:
            parts.append(self.data_crc_note)
        return "; ".join(parts)


_CHUNK_NAME = mr.RECORD_HEADER_SIZE + 8 + 8 + 8 + 4 + 4
"""Where a chunk record's compression name starts: after the record header, start and end
time, uncompressed size, CRC and the name's length."""
_CHUNK_LEN = struct.Struct("<Q16xQ4xI")
_CHUNK_LEN_AT = struct.Struct("<BQ16xQ4xI")
"""From a chunk record's start: record type, length, uncompressed size, compression name length."""
"""From a chunk record's byte 1: record length, uncompressed size, compression name length."""
_MAX_METADATA_BYTES = 1 << 20
"""Larger than any metadata record imucal writes: a longer record is not tried as one."""
_CHECK_CRC = True
"""Always on; bench/bench_store.py turns it off to measure what the check costs."""
_WORKERS = 3
"""Worker threads: one more than the two cores imucal is made for, because a worker that has
decompressed its chunk waits (idle) for the main thread to give it its output rows; the third
keeps both cores decompressing meanwhile (best of interleaved loads of 4 M samples, busy
machine: 0.13–0.14 s with 3 workers, 0.18–0.20 s with 2, 0.17 s with 4)."""
_PLANNED_WORKERS = 3
"""Worker threads of the planned path (:meth:`_Reader.process_planned`), where no worker waits
for the main thread."""
_AHEAD = 4
"""Groups of chunks decompressed ahead of the one being placed (bounds the memory in flight)."""
_GROUP_BYTES = 1 << 19
"""A worker task takes consecutive chunks until they hold this many decompressed bytes (a
16384-sample chunk alone, or five of 2048): see :meth:`_Reader.run_group`."""


class _Corrupt(Exception):
    pass


class _BadBlock(ValueError):
    """A block message that is not laid out as its schema (:meth:`_BlockChannel.decode`): the
    message is lost, the rest of its chunk is read (finding R6-7)."""

    def __init__(self, why: str, size: int) -> None:
        super().__init__(why)
        self.size = size


class _BadBlocks(ValueError):
    """The block messages of a chunk that were not read (:class:`_BadBlock`), raised once the
    rest of the chunk was: ``lost`` bytes, ``why`` (the first's words), ``kept`` of ``held``
    messages read."""

    def __init__(self) -> None:
        super().__init__()
        self.bad: list[_BadBlock] = []
        self.lost = self.kept = self.held = 0
        self.why = ""

    @contextlib.contextmanager
    def skip(self) -> Iterator[None]:
        try:
            yield
        except _BadBlock as b:
            self.bad.append(b)

    def raise_if_any(self, held: int) -> None:
        if not self.bad:
            return
        self.lost = sum(b.size for b in self.bad)
        self.held, self.kept = held, held - len(self.bad)
        k = len(self.bad)
        self.why = (str(self.bad[0]) if k == 1 else
                    f"{k} block messages are not laid out as their schema; the first: "
                    f"{self.bad[0]}")
        self.args = (self.why,)
        raise self


class _NotFast(Exception):
    """A record is not as the verified summary lists it (:attr:`_Reader.fast`): the file is
    read again by walking it."""


_FIXED_CHANNELS = {(ss.SAMPLE_SCHEMA, ss.SAMPLE_TOPIC), (ss.TRUTH_SCHEMA, ss.TRUTH_TOPIC),
                   (ss.ROS_IMU_SCHEMA, ss.ROS_IMU_TOPIC)}
"""(schema, topic) of the channels read as fixed-size records (:meth:`_Reader.on_channel`)."""
_FAST = True
"""Read a sound block-layout file by its verified summary (:attr:`_Reader.fast`); tests turn
it off to compare with the walk and the per-chunk decoding."""
_FAST_GROUP_BYTES = 4 << 20
"""A worker reads consecutive block chunks until they hold this many decompressed bytes
(:func:`block_chunks.read_block_chunks`), or a twelfth of the file's for a smaller file (each
worker a few groups), but no less than :data:`_FAST_GROUP_MIN`. A group costs about 0.2 ms of
checks besides its chunks' own work: 1 MB groups cost 10-15 ms more CPU than 4 MB ones on the
bench's 4 M samples (docs/session-format.md, "Load time")."""
_FAST_GROUP_MIN = 256 << 10
_MAP = True
"""Read the chunks of the summary path from a memory map of the file under a read lease
(:meth:`records.PreadFile.leased_map`) where one is to be had, not by pread: 9 ms less CPU of
the bench's 4 M samples (the copy of 87 MB from the page cache); tests turn it off."""


_OP_HEADLESS_CHUNK = -1
"""An item of :meth:`_Reader.read`: a chunk with a damaged header, read by its chunk index."""
_PLANNED = True
"""Read files laid out as imucal writes them by :meth:`_Reader.process_planned`; tests turn it
off to compare with the general path (:meth:`_Reader.process_general`)."""


class _Planned(NamedTuple):
    """One chunk in :meth:`_Reader.plan`: its record, and the channel, count and first output
    row of its records (``cid`` None: a chunk of other messages, handled whole)."""

    body: int
    length: int
    cid: int | None
    n: int
    start: int
    size: int
    """The chunk's uncompressed size."""


class _RecordCheck:
    """Whether a run of records are all messages of one fixed-size channel, as the general path
    checks them (:func:`take_run`), in three comparisons per record: opcode with the length's
    low bytes, the length's high bytes with the channel id, and the CDR header."""

    def __init__(self, dtype: np.dtype, cid: int) -> None:
        length = dtype.itemsize - _HEAD
        assert dtype.fields is not None
        payload = dtype.fields["payload"][1]
        self.view = np.dtype({"names": ["a", "b", "e"], "formats": ["<u8", "<u4", "<u4"],
                              "offsets": [0, 7, payload], "itemsize": dtype.itemsize})
        self.a = (mr.OP_MESSAGE | length << 8) & (1 << 64) - 1
        self.b = (length >> 48) & 0xFFFF | cid << 16
        self.e = ss.CDR_LE_HEADER

    def __call__(self, records: np.ndarray) -> bool:
        v = records.view(self.view)
        return bool(np.all(v["a"] == self.a) and np.all(v["b"] == self.b)
                    and np.all(v["e"] == self.e))


def extract_fields(records: np.ndarray, spec: FieldSpec) -> dict[str, np.ndarray]:
    """Compact copies of a fixed channel's fields from a structured array of records."""
    payload = records["payload"]
    return {f: (records[f] if f == "log_time" else payload[f]).copy() for f in spec}


def take_run(data: bytes, pos: int, cid: int, dtype: np.dtype):
    """The longest run of same-channel fixed-size records from ``pos``, viewed with numpy:
    returns (its length in bytes, the records, a view into ``data``)."""
    n = (len(data) - pos) // dtype.itemsize
    rec = np.frombuffer(data, dtype, count=n, offset=pos)
    ok = (rec["opcode"] == mr.OP_MESSAGE) & (rec["length"] == dtype.itemsize - _HEAD)
    ok &= rec["channel_id"] == cid
    k = n if ok.all() else int(np.argmin(ok))
    run = rec[:k]
    if not np.all(run["payload"]["encap"] == ss.CDR_LE_HEADER):
        raise ImucalError("messages are not little-endian plain CDR: not written by imucal")
    return k * dtype.itemsize, run


def salvage_records(size: int, ranges: list[tuple[int, bytes]], specs: ChannelSpecs
                    ) -> tuple[bytes, int, int] | None:
    """The messages of a damaged chunk that lie wholly in its sound parts: ``ranges`` are
    (offset, bytes) of the decompressed chunk of ``size`` bytes known to be as written (its LZ4
    blocks that pass their checksums, :func:`imucal.session.records.lz4_salvage`). Only a
    chunk of one fixed-size channel's records, back to back from its start (as imucal writes
    them), can be framed without its lost bytes: every whole record at a multiple of the record
    size in the sound parts must be a message of that channel with the sequence number its place
    gives, or nothing is kept. Returns (the kept records, how many, how many the chunk held)."""
    merged: list[tuple[int, bytes]] = []
    for off, blob in ranges:  # adjacent sound blocks: the record across their border is whole
        if merged and merged[-1][0] + len(merged[-1][1]) == off:
            merged[-1] = (merged[-1][0], merged[-1][1] + blob)
        else:
            merged.append((off, blob))
    for cid, (dtype, _spec) in specs.items():
        it = dtype.itemsize
        if size % it:
            continue
        runs, places = [], []
        for off, blob in merged:
            k0, k1 = -(-off // it), (off + len(blob)) // it
            if k1 > k0:
                runs.append(np.frombuffer(blob, dtype, count=k1 - k0, offset=k0 * it - off))
                places.append(np.arange(k0, k1, dtype=np.int64))
        if not runs:
            continue
        rec, k = np.concatenate(runs), np.concatenate(places)
        ok = (rec["opcode"] == mr.OP_MESSAGE) & (rec["length"] == it - _HEAD)
        ok &= (rec["channel_id"] == cid) & (rec["payload"]["encap"] == ss.CDR_LE_HEADER)
        shift = (rec["sequence"].astype(np.int64) - k) % (1 << 32)
        if ok.all() and np.all(shift == shift[0]):
            return rec.tobytes(), len(rec), size // it
    return None


def parse_chunk_records(data: bytes, specs: ChannelSpecs, reader: _Reader | None = None,
                        ) -> list[ChunkItem] | None:
    """Split a decompressed chunk into items: (channel id, records) for runs of fixed-size
    messages of known channels (views into ``data``), (None, record bytes) for any other message.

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
                size, run = take_run(data, pos, cid, fixed[0])
                items.append((cid, run))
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


def _channel_of(record) -> int:
    """The channel id of a whole Message record."""
    return int(struct.unpack_from("<H", record, _HEAD)[0])


def _open_file(path: Path) -> tuple[mr.PreadFile, bool]:
    """The file, and whether its opening magic is damaged (the closing magic names it MCAP)."""
    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    if path.is_dir():
        raise ImucalError(f"{path}: is a directory, expected a session .mcap file")
    if not path.is_file():  # a FIFO would block the read, a device never end
        raise ImucalError(f"{path}: not a regular file (a pipe or a device), expected a "
                          "session .mcap file")
    size = path.stat().st_size
    if size == 0:
        raise ImucalError(f"{path}: the file is empty (0 bytes); record a session into it first")
    with open(path, "rb") as f:
        head = f.read(len(mr.MAGIC))
        tail = b""
        if head != mr.MAGIC and size >= 2 * len(mr.MAGIC):
            f.seek(size - len(mr.MAGIC))
            tail = f.read(len(mr.MAGIC))
        if head != mr.MAGIC and tail != mr.MAGIC:
            raise ImucalError(
                f"{path}: not an MCAP file (bad magic); give a session .mcap or a contract .csv"
            )
    return mr.PreadFile(path), head != mr.MAGIC


def _blocks_check_out(frame) -> str:
    """What the LZ4 library refuses in a frame whose data passed the chunk's CRC ("" when it
    decodes it, every block passing its own checksum): the damage is in a checksum or the
    framing only."""
    import lz4.frame

    try:
        lz4.frame.decompress(frame)
    except RuntimeError as exc:
        if "Checksum_invalid" in str(exc):
            return "an LZ4 block's own checksum is damaged"
        return f"its LZ4 framing is damaged (the LZ4 library refuses it: {exc})"
    return ""


def read_session(path: str | Path, *, warn: bool = True, verify: bool = True,
                 check_blocks: bool = False, restore_metadata: bool = False,
                 truth: bool = True) -> Session:
    """Load a session file. Raises ImucalError for files that are not imucal sessions.

    Every chunk's CRC is checked; a damaged chunk (or record) is skipped, never returned as
    data, and the rest of the file is read. A truncated file is loaded up to its last complete
    chunk. Either way the session is marked ``truncated`` with the reason, and a warning
    (``ImucalWarning``) is issued when ``warn``. ``verify`` is kept for callers of the old
    signature: checking is always on. ``check_blocks`` also checks each LZ4 block's own
    checksum, which the chunk's CRC makes redundant for imucal's reading but other readers
    need, and the data section's CRC (``info`` and ``repair``; about a quarter of the load's
    time more). Every metadata record's own checksum is checked on every read: a damaged
    configuration is refused (:func:`_config`), another damaged record left out with a warning;
    ``restore_metadata`` (``repair``) restores one whose checksum says what it was
    (:func:`integrity.restore`). ``truth=False``: a simulated session's ground truth is only
    counted, its values never decoded (``Session.truth`` None, ``truth_left_out`` True; 56 of
    its 68 B per sample off the read): what the truth tells of the file (its losses, its rows
    out of order) is found from its counter and log times as when it is read whole — but for
    rows repeated with the same counter and log time and other values, dropped as exact
    repeats rather than as a clash (damage no writer or copy tool makes)."""
    del verify
    path = Path(path)
    src, bad_magic = _open_file(path)
    try:
        reader = _Reader(src, path, check_blocks, restore_metadata, truth)
        if bad_magic:  # damage at the very start; the file ends as an MCAP file does
            reader.damaged.append((0, len(mr.MAGIC), "damaged magic bytes (the file's "
                                   "first 8 bytes are not MCAP's)"))
        reader.read()
        session = _assemble(reader, path, src.size)
    finally:
        src.close()
    if reader.notes and warn:
        warnings.warn(f"{path.name}: {'; '.join(reader.notes)}", ImucalWarning, stacklevel=2)
    if session.truncated and warn:
        warnings.warn(damage_message(path.name, truncation_reason(session), session.samples,
                                     session.recovered_bytes, session.file_bytes,
                                     session.lost_messages),
                      ImucalWarning, stacklevel=2)
    return session


def damage_message(name: str, reason: str, samples: int, recovered_bytes: int,
                   file_bytes: int, lost: dict[str, int] | None = None) -> str:
    """The one line that says a session is damaged or cut short, what was recovered, what was
    lost per channel (``lost``: topic → messages, :func:`describe_lost`), and the fix (every
    command's warning, ``info``'s and a ``batch`` failure's)."""
    lost_words = describe_lost(lost or {})
    if samples == 0:  # nothing for repair to write (it refuses): say so (session 9 T9-9)
        return (f"{name}: {reason}; no sample could be recovered ({recovered_bytes:,} of "
                f"{file_bytes:,} bytes readable, none of them samples)"
                f"{'; lost ' + lost_words if lost_words else ''}: there is nothing to repair — "
                "copy the file again from where it was recorded, or record again")
    return (f"{name}: {reason}; recovered {samples:,} samples ({recovered_bytes:,} of "
            f"{file_bytes:,} bytes){'; lost ' + lost_words if lost_words else ''}. "
            f"`imucal repair {name} -o FIXED.mcap` writes a complete file.")


LOST_WORDS = {ss.SAMPLE_TOPIC: "samples", ss.TRUTH_TOPIC: "ground-truth messages",
              ss.POSE_TOPIC: "pose annotations",
              ss.ROS_IMU_TOPIC: "sensor_msgs/Imu messages (/imu/data)"}
"""What a lost message of each channel is, for people."""


def describe_lost(lost: dict[str, int]) -> str:
    """"2,048 samples and 2,048 ground-truth messages" ("" when nothing was lost)."""
    parts = [f"{n:,} {LOST_WORDS.get(topic, f'messages on {topic}')}"
             for topic, n in lost.items() if n > 0]
    return " and ".join(parts) if len(parts) < 3 else ", ".join(parts[:-1]) + " and " + parts[-1]


def truncation_reason(session: Session) -> str:
    """Why the reader stopped early ("" for a complete file)."""
    if not session.truncated:
        return ""
    return session.truncation or "the file is truncated"


def _bad_range(values: dict[str, str]) -> str | None:
    """'KEY = 'VALUE', not one of …' for the first range in a configuration record's values
    that is not the chip's, or None when both are (or absent)."""
    from imucal import mpu6050

    for key, allowed in (("accel_range_g", mpu6050.ACCEL_RANGES),
                         ("gyro_range_dps", mpu6050.GYRO_RANGES)):
        if key in values and values[key].strip() not in {str(a) for a in allowed}:
            return f"{key} = {values[key]!r}, not one of {', '.join(map(str, allowed))}"
    return None


def _config(r: _Reader, path: Path) -> SensorConfig:
    """The sensor configuration; ranges that are not the chip's are a damaged record (the
    counts cannot be converted without them), not a default to fall back to."""
    from imucal import mpu6050

    if ss.CONFIG_METADATA in r.bad_metadata or (
            ss.CONFIG_METADATA not in r.metadata and r.bad_metadata):
        bad = _bad_range(r.bad_metadata.get(ss.CONFIG_METADATA, (0, {}))[1])
        detail = "" if bad is None else f" (it says {bad})"
        fix = ("no single flipped bit or overwritten setting explains the damage, so it cannot "
               "be restored: a backup copy of the recording is the fix" if r.restore_metadata
               else f"`imucal repair {path.name} -o FIXED.mcap` restores it when its checksum "
               "says what it was (a flipped bit, a range overwritten by another)")
        raise ImucalError(
            f"{path}: its configuration record ({ss.CONFIG_METADATA}) fails its checksum"
            f"{detail}: the metadata is damaged, so the ranges cannot be trusted and the counts "
            f"are not converted; {fix}")
    damaged_head = r.first_chunk is not None and any(at < r.first_chunk
                                                     for at, _n, _why in r.damaged)
    if ss.CONFIG_METADATA not in r.metadata and (r.by_imucal or damaged_head):
        why = ("the records before the first chunk are damaged" if damaged_head else
               "imucal writes it at the start of every session, so it is damaged")
        fix = ("" if r.restore_metadata else f"`imucal repair {path.name} -o FIXED.mcap` "
               "restores it if one flipped bit explains the damage, else ")
        raise ImucalError(
            f"{path}: its configuration record ({ss.CONFIG_METADATA}) is missing ({why}), so "
            f"the ranges are not known and the counts are not converted; {fix}a backup copy of "
            "the recording is the fix (the chip's ranges cannot be told from the counts)")
    if ss.CONFIG_METADATA not in r.metadata:
        # another tool's copy of imucal's messages without their metadata (e.g. `mcap filter`
        # without --include-metadata): the messages are raw counts, meaningless without the
        # ranges, so no default range is assumed (docs/session-format.md, "Metadata records")
        raise ImucalError(
            f"{path}: it holds imucal's raw-count messages but no configuration record "
            f"({ss.CONFIG_METADATA}; the file was written by another tool, which copied the "
            "messages without the metadata), so the ranges are not known and the counts are "
            "not converted; copy the metadata too (`mcap filter --include-metadata`, or "
            "`mcap merge` with the original) or read the original recording")
    values = r.metadata.get(ss.CONFIG_METADATA, {})
    cfg = SensorConfig.from_metadata(values)
    bad = _bad_range(values)
    if bad is not None:
        raise ImucalError(
            f"{path}: its configuration says {bad}: the metadata record is damaged, so the raw "
            "counts cannot be converted")
    dlpf = values.get("dlpf_cfg")
    known = {str(d) for d in (*mpu6050.DLPF_TABLE, UNKNOWN_DLPF)}
    if dlpf is not None and dlpf.strip() not in known:  # the counts convert without it: read on
        r.notes.append(
            f"its configuration says dlpf_cfg = {dlpf!r}, not one of 0–6 (DLPF_CFG; 7 is "
            "reserved): the metadata record is damaged, so the DLPF is taken as unknown "
            "(drift's stillness check then assumes DLPF 0, the widest)")
        cfg.dlpf_cfg = UNKNOWN_DLPF
    return cfg


UNKNOWN_DLPF = -1
"""``SensorConfig.dlpf_cfg`` when the DLPF setting is not known (an imported flight log's, or
a damaged metadata record's)."""


def _truth_params(r: _Reader) -> dict | None:
    if ss.TRUTH_METADATA not in r.metadata:
        return None
    out = {}
    for k, v in r.metadata[ss.TRUTH_METADATA].items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            r.notes.append(f"the truth value {k!r} is damaged (not JSON) and was left out")
    return out


def _assemble(r: _Reader, path: Path, size: int) -> Session:
    sample_ids = [cid for cid, (dt, _) in r.fixed.items() if dt == ss.SAMPLE_RECORD]
    sample_ids += [cid for cid, b in r.blocks.items() if not b.truth]
    if len(sample_ids) > 1:  # both layouts in one file (not imucal's): those with samples first
        sample_ids.sort(key=lambda cid: r.sink_of(cid).n == 0)
    if not sample_ids and r.truncated:
        raise ImucalError(
            f"{path}: {r.problem or 'the file is damaged'}, before any samples: nothing "
            "to recover (the recording stopped while its header was written)")
    if not sample_ids:
        topics = sorted({c.topic for c in r.channels.values()})
        if ss.SAMPLE_TOPIC in topics:
            c = next(c for c in r.channels.values() if c.topic == ss.SAMPLE_TOPIC)
            schema = r.schemas.get(c.schema_id)
            raise ImucalError(
                f"{path}: channel {ss.SAMPLE_TOPIC} has schema "
                f"{schema.name if schema else c.schema_id!r}, expected {ss.SAMPLE_SCHEMA}: "
                "not an imucal session"
            )
        raise ImucalError(
            f"{path}: no {ss.SAMPLE_TOPIC} channel (topics: {', '.join(topics) or 'none'}): "
            "not an imucal session; export other data to a contract CSV (t, ax..gz) instead"
        )
    host = r.metadata.get(ss.CONFIG_METADATA, {}).get("source") == HOST_STAMPED
    s, restarts, order_note = _channel_rows(r, sample_ids, "samples", "device_time_us",
                                            host_clock=host)
    truth = None
    truth_counter: np.ndarray | None = None
    truth_ids = [cid for cid, (dt, _) in r.fixed.items() if dt == ss.TRUTH_RECORD]
    truth_ids += [cid for cid, b in r.blocks.items() if b.truth]
    if len(truth_ids) > 1:
        truth_ids.sort(key=lambda cid: r.sink_of(cid).n == 0)
    if truth_ids:
        sc = s["counter"]
        pairs = {(int(sc[i - 1]), int(sc[i])) for i in restarts}
        t, truth_restarts, truth_note = _channel_rows(r, truth_ids, "ground-truth rows", None,
                                                      pairs)
        truth_counter = t["counter"]
        if len(t["counter"]) and r.truth:
            truth = Truth(counter=t["counter"], q=t["q"], omega=t["omega"],
                          restarts=truth_restarts)
        order_note = "; ".join(n for n in (order_note, truth_note) if n)
    if restarts:
        r.notes.append(restart_note(s["counter"], s["device_time_us"], s["log_time"], restarts))
    truth_params = _truth_params(r)
    config = _config(r, path)
    metadata = dict(r.metadata)
    lost_before, lost_after = _lost_at_edges(r, sample_ids[0], metadata, s["counter"])
    lost_messages = _lost_messages(r, metadata, s["counter"], truth_counter)
    channels = []
    for c in sorted(r.channels.values(), key=lambda c: c.id):
        schema = r.schemas.get(c.schema_id)
        count = None
        entry: dict[str, Any] = {}
        if c.id in r.blocks:
            count = r.blocks[c.id].sink.messages
            entry["samples"] = r.blocks[c.id].sink.n
        elif c.id in r.fixed:
            count = r.fixed[c.id][1].n
        elif c.topic == ss.POSE_TOPIC:
            count = len(r.poses)
        channels.append({"topic": c.topic, "schema": schema.name if schema else "",
                         "encoding": c.message_encoding, "messages": count, **entry})
    return Session(
        config=config,
        raw=s["raw"],
        counter=s["counter"],
        device_time_us=s["device_time_us"],
        log_time_ns=s["log_time"],
        truth=truth,
        truth_left_out=not r.truth and truth_counter is not None and len(truth_counter) > 0,
        truth_params=truth_params,
        poses=sorted(r.poses, key=lambda p: p.pose),
        metadata=metadata,
        channels=channels,
        path=path,
        truncated=r.truncated or bool(order_note),
        truncation="; ".join(n for n in ((r.problem or "the file is truncated")
                                         if r.truncated else "", order_note) if n),
        recovered_bytes=r.recovered if r.truncated else size,
        file_bytes=size,
        compression=",".join(sorted(r.compressions)),
        layout="blocks" if sample_ids[0] in r.blocks else "samples",
        lost_before=lost_before,
        lost_after=lost_after,
        lost_messages=lost_messages,
        notes=r.notes,
        restarts=restarts,
    )


def _channel_rows(r: _Reader, ids: list[int], what: str, clock: str | None,
                  pairs: set[tuple[int, int]] | None = None, host_clock: bool = False,
                  ) -> tuple[dict[str, np.ndarray], list[int], str]:
    """The rows of the sample (or ground-truth) channels ``ids`` (the first with rows first) in
    order (:func:`_in_counter_order`), the rows where the device restarted, and the damage found.
    A file holding both layouts' channels with rows (an ``mcap merge`` of an old and a new
    recording; finding R6-5) has both read, each put in order alone, then merged — by the host's
    log time into the device's runs, by the counter within each — a sample held in both kept
    once; that the file holds both is said in a note."""
    with_rows = [cid for cid in ids if r.sink_of(cid).n] or ids[:1]
    parts, notes = [], []
    for cid in with_rows:
        sink = r.sink_of(cid)
        cols, restarts, note = _in_counter_order(sink.result(), what, clock, pairs=pairs,
                                                 host_clock=host_clock,
                                                 known_forward=sink.forward)
        parts.append(cols)
        if note:
            notes.append(note if len(with_rows) == 1 else f"{_topic_of(r, cid)}: {note}")
    if len(parts) == 1:
        return cols, restarts, "; ".join(notes)
    counts = ", ".join(f"{_topic_of(r, cid)} {len(p['counter']):,}" for cid, p in
                       zip(with_rows, parts, strict=True))
    first = [int(p["log_time"][0]) if len(p["log_time"]) else 0 for p in parts]
    parts = [parts[j] for j in np.argsort(first, kind="stable")]  # the earlier recording first
    joined = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    cols, restarts, both = _in_counter_order(joined, what, clock, merged=True, pairs=pairs,
                                             host_clock=host_clock)
    r.notes.append(f"the file holds both layouts' {what} ({counts}; an `mcap merge` of two "
                   f"recordings?): both read and merged by counter, {len(cols['counter']):,} "
                   f"{what} in all" + (f"; {both}" if both else ""))
    return cols, restarts, "; ".join(notes)


def _topic_of(r: _Reader, cid: int) -> str:
    """The topic channel ``cid`` is on."""
    c = r.channels.get(cid)
    return c.topic if c is not None else str(cid)


def _in_counter_order(cols: dict[str, np.ndarray], what: str, clock: str | None = None,
                      merged: bool = False, pairs: set[tuple[int, int]] | None = None,
                      host_clock: bool = False, known_forward: bool = False,
                      ) -> tuple[dict[str, np.ndarray], list[int], str]:
    """The rows of ``cols`` (a channel's fields, ``counter`` and ``log_time`` among them) in
    device-counter order within each run of the device (between its restarts), the rows where
    each later run begins, and what was wrong ("" when nothing was: the counter only steps
    forward, or steps back only where the device restarted; the rows then returned as they are).

    A restart (a brown-out, a reset: :func:`_restart_rows`) is the counter AND the device clock
    (``clock``, the column of device times; the ground truth has none) stepping back while the
    host's log time goes on past every row before: the rows after it are the next run,
    kept whole. A counter that steps back or repeats otherwise is damage (chunks swapped or
    written twice by a copy tool, a ``cat``-joined file; finding R6-1): the rows are put back
    in order — by the host's log time into runs when that shows restarts, then each run by a
    stable sort on the unwrapped counter (:func:`unwrap_counter`: a step back is not a 2³²
    rollover) — a row that repeats another exactly (same counter, same values) is dropped, and
    rows that share a counter but differ are all dropped — which one is the sample cannot be
    told, and the rest of the recording is sound, so the counter's gap counts them as dropped
    rather than the whole file being refused (docs/session-format.md).

    ``merged``: the rows are two channels' (both layouts in one file, finding R6-5), each
    already in order: rows out of order are no damage, an exact repeat is a sample held in both
    (kept once), and a counter holding different values in the two is refused. ``pairs``: for
    the ground truth (no device clock, and in the block layout one log time per block), the
    (counter before, counter after) of the samples' restarts: a step back of the truth's
    counter is a restart when it is one of these and its log time is no earlier than any
    before. ``host_clock``: the device times are the host's (a text sketch's lines stamped on
    arrival), so a restart is the counter going back while the log time goes on.
    ``known_forward``: the counter is known to step only forward (the summary path's workers
    checked it, :func:`_spans_forward`), so the rows are returned as they are unchecked."""
    counter = cols["counter"]
    if known_forward or counter_steps_forward(counter):  # (known: the workers checked it)
        return cols, [], ""
    u = unwrap_counter(counter)
    log = cols["log_time"].astype(np.int64)
    dev = cols.get(clock) if clock and not host_clock else None
    starts = _restart_rows(u, dev, log, pairs, counter, host_clock, cols.get("raw"))
    if starts.size:
        forward = np.diff(u) > 0
        forward[starts - 1] = True
        if forward.all() and _log_goes_on(u, dev, log, starts, cols.get("raw")):  # only restarts: every run
            return cols, starts.tolist(), ""  # in order as it is (the host clock set back?)
    n = len(u)
    order, starts = _runs_by_host_time(u, counter, dev, log, pairs, host_clock)
    del u, log
    kept: list[np.ndarray] = []
    restarts: list[int] = []
    equal = clash = 0
    for sl in run_slices(n, starts):
        idx, n_equal, n_clash = _one_run(cols, order[sl])
        equal += n_equal
        clash += n_clash
        if len(idx):
            if kept:
                restarts.append(int(sum(len(k) for k in kept)))
            kept.append(idx)
    idx = np.concatenate(kept) if kept else np.zeros(0, np.int64)
    cols = {k: v[idx] for k, v in cols.items()}
    moved = int(np.count_nonzero(idx != np.sort(idx)))  # rows read in another order
    if merged:
        if clash:
            raise ImucalError(
                f"{clash:,} {what} of the two layouts share a counter with different values: "
                "the file joins two recordings that disagree; read each part alone (`mcap "
                "filter`) and analyse them apart")
        return cols, restarts, (f"{equal:,} {what} are in both layouts (each read once)"
                                if equal else "")
    parts = []
    if moved:
        parts.append(f"{moved:,} {what} out of counter order (put back in order)")
    if equal:
        parts.append(f"{equal:,} {what} repeated exactly (dropped)")
    if clash:
        parts.append(f"{clash:,} {what} sharing a counter with different values "
                     "(all dropped: which is the sample cannot be told)")
    if not parts:
        return cols, restarts, ""
    return cols, restarts, ("its device counter steps back or repeats (chunks swapped or "
                            "written twice): " + ", ".join(parts))


def _another_sample(u: np.ndarray, dev: np.ndarray, raw: np.ndarray | None, a: int,
                    i: int) -> bool:
    """Whether row ``i``'s counter is among rows ``a`` … ``i`` − 1 with another device time or
    other values (``raw``), and row ``i`` repeats no earlier row exactly: a sample of a new run
    of the device, not one read again (a chunk written twice)."""
    same = np.flatnonzero(u[:i] == u[i])
    if not same.size or _repeats_row(u, dev, raw, i, same):
        return False
    return bool(np.any(same >= a))


def _repeats_row(u: np.ndarray, dev: np.ndarray, raw: np.ndarray | None, i: int,
                 same: np.ndarray | None = None) -> bool:
    """Whether row ``i`` repeats an earlier row exactly (counter, device time and values)."""
    if same is None:
        same = np.flatnonzero(u[:i] == u[i])
    copy = dev[same] == dev[i]
    if raw is not None:
        copy &= np.all(raw[same] == raw[i], axis=-1)
    return bool(copy.any())


def _fresh_run(u: np.ndarray, i: int) -> bool:
    """Whether row ``i`` takes the counter back to where the recording began or before it (a
    device that restarts counts from 0 again), not to the middle of a run (a chunk moved)."""
    return bool(u[i] <= u[0] + CLOCK_STEP_ROWS)


def _log_jumps_ahead(u: np.ndarray, dev: np.ndarray, log: np.ndarray,
                     restarts: np.ndarray) -> bool:
    """Whether the log time jumps ahead by over :data:`STRETCH_LOG_JUMP_NS` more than the device
    clock anywhere the device's counter and clock go forward (a dropout's rows keep pace with
    the host's clock): a chunk moved. Not where the rows from there to a restart (candidate,
    ``restarts``) share one log time: one read holding the restart, stamped after it."""
    du = np.diff(u)
    dd = np.diff(dev.astype(np.int64)) * 1000  # ns
    dl = np.diff(log)
    jumps = np.flatnonzero((du >= 1) & (dd > 0) & (dl - dd > STRETCH_LOG_JUMP_NS)) + 1
    if not jumps.size:
        return False
    nxt = np.searchsorted(restarts, jumps)
    ok = nxt < restarts.size
    same = np.zeros(jumps.size, bool)
    same[ok] = log[restarts[nxt[ok]]] == log[jumps[ok]]
    return not bool(same.all())


CLOCK_STEP_ROWS = 16
"""A host clock set back (NTP) between two rows of one run is told from chunks out of order by
the device: its counter steps forward by at most this many samples there, and its clock by no
more than the counter's steps at twice the recording's median period (a chunk moved across a
restart jumps over the other run's rows)."""


def _log_goes_on(u: np.ndarray, dev: np.ndarray | None, log: np.ndarray,
                 starts: np.ndarray, raw: np.ndarray | None = None) -> bool:
    """Whether the host's log time goes forward wherever the device's rows do (rows of one run
    between restarts ``starts``, each stepping forward), or steps back only where the device
    shows consecutive samples (:data:`CLOCK_STEP_ROWS`): the host's clock set back, the rows in
    order — unless the row there repeats an earlier one exactly (a chunk written twice, which
    may go on from the counter and clock of another run). A step back elsewhere is a chunk
    moved (:func:`_runs_by_host_time` sorts it out)."""
    back = np.flatnonzero(np.diff(log) < 0) + 1
    back = back[~np.isin(back, starts)]
    if not back.size:
        return True
    if dev is None or not all(_fresh_run(u, int(i)) for i in starts.tolist()) or \
            _log_jumps_ahead(u, dev, log, starts):
        return False
    du = (u[back] - u[back - 1]).astype(np.float64)
    dd = dev[back].astype(np.float64) - dev[back - 1].astype(np.float64)
    run_start = np.isin(np.arange(1, len(u)), starts)
    step = np.diff(dev.astype(np.float64))[~run_start] / np.diff(u).astype(np.float64)[~run_start]
    period = float(np.median(step)) if step.size else 0.0
    if not bool(np.all((du >= 1) & (du <= CLOCK_STEP_ROWS) & (dd > 0)
                       & (dd <= 2.0 * period * du))):
        return False
    return not any(_repeats_row(u, dev, raw, int(b)) for b in back.tolist())


def _restart_rows(u: np.ndarray, dev: np.ndarray | None, log: np.ndarray,
                  pairs: set[tuple[int, int]] | None = None, counter: np.ndarray | None = None,
                  host_clock: bool = False, raw: np.ndarray | None = None) -> np.ndarray:
    """The rows (in the order given) where the device may have restarted: the unwrapped
    counter ``u`` does not step forward, nor does the device clock ``dev``, while the host's
    log time ``log`` (int64 ns) does. Chunks swapped or written twice step the log time back,
    or repeat it, with the counter (a chunk moved ahead of others makes a candidate that
    :func:`_runs_by_host_time` finds is none). Rows without a device clock (the ground truth):
    a step back whose (counter before, counter after) is one of the samples' restarts
    (``pairs``, of the raw ``counter``), its log time no earlier than the row's before;
    ``host_clock`` (the device times are the host's): the counter back, the log time on. With
    a device clock, a row whose log time stands or steps back (one read's stamp for a restart
    inside it; the host's clock set back at the restart) is a restart when its counter was given
    before in the run as another sample (another device time, or other values ``raw``)."""
    if u.size < 2 or (dev is None and not pairs and not host_clock):
        return np.zeros(0, np.int64)
    back = np.diff(u) <= 0
    if host_clock:
        return np.flatnonzero(back & (log[1:] > log[:-1])) + 1
    if dev is not None:
        back &= dev[1:] <= dev[:-1]
        on = log[1:] > log[:-1]
        rows = np.flatnonzero(back) + 1
        if bool(on[rows - 1].all()):
            return rows
        # the log time stood (one read's stamp for all its samples) or stepped back (the host's
        # clock set back, NTP) with the counter and the clock: a restart still when the device
        # gives a counter it gave before in this run as another sample — a chunk swapped or
        # written twice gives back a counter not yet seen, or the same sample again — unless
        # (a step back) the log time jumps ahead anywhere the device's samples run on: a chunk
        # of a later run moved before, whose rows may go on from this run's counter and clock
        stood = log[1:] == log[:-1]
        moved = _log_jumps_ahead(u, dev, log, rows)
        keep, run0 = [], 0
        for i in rows.tolist():
            if on[i - 1] or ((stood[i - 1] or not moved) and _fresh_run(u, i) and
                             _another_sample(u, dev, raw, run0, i)):
                keep.append(i)
                run0 = i
        return np.array(keep, np.int64)
    back &= log[1:] >= log[:-1]
    rows = np.flatnonzero(back) + 1
    assert counter is not None and pairs is not None
    return np.array([i for i in rows.tolist()
                     if (int(counter[i - 1]), int(counter[i])) in pairs], np.int64)


STRETCH_LOG_JUMP_NS = 1_000_000_000
"""A step of the host's log time this long (ns) between two rows also ends a stretch
(:func:`_runs_by_host_time`): splitting one more is harmless, its pieces found to go on."""


def _runs_by_host_time(u: np.ndarray, counter: np.ndarray, dev: np.ndarray | None,
                       log: np.ndarray, pairs: set[tuple[int, int]] | None,
                       host_clock: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The rows run by run of the device (each in file order) and where each run after the
    first begins in that order, for rows out of order: the file is cut into stretches — rows in
    a row whose counter, device clock and log time all go forward (a log step over
    :data:`STRETCH_LOG_JUMP_NS` also cuts), each a piece of one run, a chunk moved keeping its
    log times — and the stretches taken in order of their first log time: one that was logged
    after every row of the run so far and takes the counter (and the device clock) back to at
    most where the run reached begins a new run (without a device clock, the ground truth: its
    (counter before, counter after) is one of the samples' restarts, ``pairs``, and it was
    logged no earlier); any other stretch is more of the current run (a chunk swapped, or
    written twice, within it)."""
    n = len(u)
    cut = (np.diff(u) <= 0) | (log[1:] < log[:-1]) | (log[1:] - log[:-1] > STRETCH_LOG_JUMP_NS)
    if dev is not None:
        cut |= dev[1:] < dev[:-1]
    first = np.r_[0, np.flatnonzero(cut) + 1]
    last = np.r_[first[1:] - 1, n - 1]
    by_log = np.argsort(log[first], kind="stable")
    run_of = np.zeros(len(first), np.int64)
    k = 0
    hi_c = hi_d = hi_l = None
    prev_last = -1
    for j in by_log.tolist():
        a, b = int(first[j]), int(last[j])
        c0, c1 = int(u[a]), int(u[b])
        d0 = d1 = 0
        if dev is not None:
            d0, d1 = int(dev[a]), int(dev[b])
        l0, l1 = int(log[a]), int(log[b])
        if hi_c is None:
            hi_c, hi_d, hi_l = c1, d1, l1
        else:
            assert hi_d is not None and hi_l is not None
            if dev is not None or host_clock:
                new = l0 > hi_l and c0 <= hi_c and d0 <= hi_d
            else:
                new = bool(pairs) and l0 >= hi_l and c0 <= hi_c and \
                    (int(counter[prev_last]), int(counter[a])) in (pairs or set())
            if new:
                k += 1
                hi_c, hi_d, hi_l = c1, d1, l1
            else:
                hi_c, hi_d, hi_l = max(hi_c, c1), max(hi_d, d1), max(hi_l, l1)
        run_of[j] = k
        prev_last = b
    row_run = np.repeat(run_of, last - first + 1)
    order = np.argsort(row_run, kind="stable")  # run by run, each in file order
    return order, np.flatnonzero(np.diff(row_run[order]) > 0) + 1


def _one_run(cols: dict[str, np.ndarray], rows: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The rows ``rows`` (indices into ``cols``, one run of the device) in counter order, less
    exact repeats (the first of each kept) and rows sharing a counter with other values (all
    dropped); with the number of each."""
    u = unwrap_counter(cols["counter"][rows])
    order = np.argsort(u, kind="stable")
    rows, u = rows[order], u[order]
    equal = np.r_[False, u[1:] == u[:-1]]
    for v in cols.values():
        flat = v[rows].reshape(len(rows), -1)
        equal[1:] &= np.all(flat[1:] == flat[:-1], axis=1)
    keep = ~equal  # the first of each run of exact copies
    u_kept = u[keep]
    clash = np.zeros(u_kept.size, bool)
    rep = u_kept[1:] == u_kept[:-1]
    clash[1:] |= rep
    clash[:-1] |= rep
    return rows[keep][~clash], int(equal.sum()), int(clash.sum())


RESTARTS_NAMED = 3
"""The restarts a warning names one by one (``info`` lists them all)."""


def restart_note(counter: np.ndarray, device_time_us: np.ndarray, log_time_ns: np.ndarray,
                 restarts: list[int]) -> str:
    """The one line that says where the device restarted and what was done (every load's
    warning, ``info``'s note): "" without restarts."""
    if not restarts:
        return ""
    t0 = int(log_time_ns[0])
    where = []
    for i in restarts[:RESTARTS_NAMED]:
        where.append(f"sample {i:,} ({(int(log_time_ns[i]) - t0) * 1e-9:.1f} s in by the "
                     f"host's clock, {(int(log_time_ns[i]) - int(log_time_ns[i - 1])) * 1e-9:.3g}"
                     f" s after the sample before; counter {int(counter[i - 1]):,} → {int(counter[i]):,}, "
                     f"device clock {int(device_time_us[i - 1]) * 1e-6:.3f} → "
                     f"{int(device_time_us[i]) * 1e-6:.3f} s)")
    more = len(restarts) - RESTARTS_NAMED
    times = "once" if len(restarts) == 1 else f"{len(restarts)} times"
    return (f"the device restarted {times} mid-recording, at " + "; ".join(where)
            + (f" and {more} more (imucal info lists them)" if more > 0 else "")
            + ": every sample kept, each restart a segment boundary — the run after it timed "
            "on from the host's clock, the time between the runs a gap, not dropped samples "
            "(docs/session-format.md, \"A device that restarts\")")


def _lost_messages(r: _Reader, metadata: dict[str, dict[str, str]], counter: np.ndarray,
                   truth_counter: np.ndarray | None) -> dict[str, int]:
    """Messages lost to the damage, per topic of imucal's own channels (samples, truth, poses, /imu/data;
    in :data:`LOST_WORDS` order): the verified summary's count minus the messages read, or —
    without one — the messages missing from the kept sequence numbers (imucal's writer numbers
    a channel's messages from 0; after the last kept one nothing can be known); plus the
    ``lost_messages`` a repair of this file recorded (docs/session-format.md).

    Ground truth is one message per sample (the same counter): in a damaged file (or a repaired
    copy) at least as many truth messages are lost as recovered samples lack theirs
    (``truth_counter``: the truth read, None without a truth channel) — what a file cut before
    its last truth chunks lost, though nothing after the cut can be counted (finding T6-21)."""
    lost: dict[str, int] = {}
    rep = metadata.get(ss.REPAIR_METADATA, {})
    if "lost_messages" in rep:
        try:
            recorded = json.loads(rep["lost_messages"])
            if not isinstance(recorded, dict):
                raise ValueError
            for topic, n in recorded.items():
                lost[str(topic)] = lost.get(str(topic), 0) + max(0, int(n))
        except (ValueError, TypeError):
            r.notes.append(f"the {ss.REPAIR_METADATA} record's lost_messages is damaged: "
                           "ignored")
    if r.truncated:
        for cid, c in r.channels.items():
            # a block channel's losses are samples, named by the per-sample topic: the same
            # words and keys whatever the layout (docs/session-format.md, "The block layout")
            topic = r.blocks[cid].per_sample_topic if cid in r.blocks else c.topic
            if topic not in LOST_WORDS:
                continue
            if cid in r.fixed or cid in r.blocks:
                sink = r.sink_of(cid)
                n, first, last = sink.n, sink.first_seq, sink.last_seq
            elif c.topic == ss.POSE_TOPIC:
                n, first, last = len(r.poses), None, None
            else:
                continue
            count = r.count_of(cid)
            if count is not None:
                missing = max(0, count - n)
            elif first is not None and last is not None and last - first + 1 >= n:
                missing = first + (last - first + 1 - n)
            else:
                continue
            if missing:
                lost[topic] = lost.get(topic, 0) + missing
    if truth_counter is not None and (r.truncated or ss.REPAIR_METADATA in metadata):
        k = len(truth_counter)
        if k <= len(counter) and np.array_equal(counter[:k], truth_counter):
            without = len(counter) - k  # the usual cut: the truth stops before the samples
        else:
            without = len(counter) - int(np.count_nonzero(np.isin(counter, truth_counter)))
        if without > lost.get(ss.TRUTH_TOPIC, 0):
            lost[ss.TRUTH_TOPIC] = without
    if r.truncated:
        # /imu/data is one message per sample too, in chunks of its own: a cut that leaves
        # samples without theirs lost at least those (finding T7-3)
        for cid, c in r.channels.items():
            if c.topic == ss.ROS_IMU_TOPIC and cid in r.fixed:
                without = len(counter) - r.sink_of(cid).n
                if without > lost.get(ss.ROS_IMU_TOPIC, 0):
                    lost[ss.ROS_IMU_TOPIC] = without
    order = list(LOST_WORDS)
    return dict(sorted(lost.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order
                                                      else len(order), kv[0])))


def _lost_at_edges(r: _Reader, cid: int, metadata: dict[str, dict[str, str]],
                   counter: np.ndarray) -> tuple[int, int]:
    """Samples missing before the first sample read and after the last: the device counter
    cannot show them (it only jumps between samples), so they come from the damage itself —
    the sequence number of the first sound record (imucal's writer numbers a channel's
    messages from 0), or the first sample's ``counter`` less the first one written
    (:func:`_counted_before`) when that is more, and the summary's message count beyond the
    last one, when the summary is sound — and from a repaired file's ``imucal.repair`` record
    (what its repair left out)."""
    before = after = 0
    rep = metadata.get(ss.REPAIR_METADATA, {})
    try:
        before, after = (max(0, int(rep.get(k, "0"))) for k in ("lost_before", "lost_after"))
    except ValueError:
        r.notes.append(f"the {ss.REPAIR_METADATA} record is damaged: its counts were ignored")
        before = after = 0
    if not r.damaged:  # (the summary's count, a walk over every chunk, is not needed then)
        return before, after
    sink = r.sink_of(cid)
    count = r.count_of(cid)
    if sink.n == 0 and count:
        return before + count, after  # every sample was in the damaged chunks
    recorded = ss.COUNTER_METADATA in metadata
    if sink.first_seq is None or sink.last_seq is None:
        return before, after
    first, last = sink.first_seq, sink.last_seq
    if last - first + 1 < sink.n or (count is not None and last >= count):
        if not recorded:  # sequence numbers that do not count the messages: not used
            r.notes.append(f"the file has no {ss.COUNTER_METADATA} record (written before it, or "
                           "by another tool) and its messages' sequence numbers do not count "
                           "them: samples lost to the damage before the first sound one cannot "
                           "be counted (`dropped` holds the counter's gaps and what the summary "
                           "counts after the last)")
        return before, after
    if not recorded and first > 0:
        r.notes.append(f"the file has no {ss.COUNTER_METADATA} record (written before it, or by "
                       f"another tool): the {first:,} samples lost before the first sound one "
                       "are counted from the message sequence; the device's own dropouts among "
                       "them cannot be counted")
    before += max(first, _counted_before(metadata, counter))
    if count is not None:
        after += count - 1 - last
    return before, after


def _counted_before(metadata: dict[str, dict[str, str]], counter: np.ndarray) -> int:
    """The samples the device counted before the first one read: its counter less the first
    sample's the writer recorded (``imucal.counter``; 0 without the record, or a counter that
    does not go forward from it — a restart in between). With a lost first chunk this counts
    the device's own dropouts inside it, which the message sequence leaves out (R6-8)."""
    try:
        first = int(metadata.get(ss.COUNTER_METADATA, {}).get("first", ""))
    except ValueError:
        return 0
    if not len(counter):
        return 0
    step = (int(counter[0]) - first) % (1 << 32)
    return step if step < (1 << 31) else 0


def read_session_reference(path: str | Path) -> dict[str, np.ndarray]:
    """Slow, obvious reader: the ``mcap`` library's iterator and ``struct`` per message.

    Returns the sample channel's fields (raw, counter, device_time_us, log_time); for tests.
    Block messages (docs/session-format.md, "The block layout") are decoded by the
    ``mcap_ros2`` library from their schema, sample by sample."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    raws, counters, dev, logs = [], [], [], []
    fmt = struct.Struct("<IQI7h")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, message, msg in reader.iter_decoded_messages(
                topics=[ss.SAMPLE_TOPIC, ss.SAMPLE_BLOCK_TOPIC], log_time_order=False):
            if _channel.topic == ss.SAMPLE_TOPIC:
                _encap, t_us, counter, *raw = fmt.unpack(message.data)
                raws.append(raw)
                counters.append(counter)
                dev.append(t_us)
                logs.append(message.log_time)
                continue
            if hasattr(msg, "counts"):  # revision 3: bases + offsets, the counts row by row
                for i in range(len(msg.counter_offset)):
                    raws.append([int(v) for v in msg.counts[7 * i : 7 * i + 7]])
                    counters.append((int(msg.counter_base) + int(msg.counter_offset[i]))
                                    % (1 << 32))
                    dev.append(int(msg.device_time_base_us) + int(msg.device_time_offset_us[i]))
                    logs.append(int(msg.log_time_base_ns) + int(msg.log_time_offset_ns[i]))
                continue
            for i in range(len(msg.counter)):
                raws.append([getattr(msg, name)[i] for name in ss.RAW_COLUMNS])
                counters.append(msg.counter[i])
                if hasattr(msg, "device_time_base_us"):  # revision 2: base + offsets
                    dev.append(int(msg.device_time_base_us) + int(msg.device_time_offset_us[i]))
                    logs.append(int(msg.log_time_base_ns) + int(msg.log_time_offset_ns[i]))
                    continue
                dev.append(msg.device_time_us[i])
                logs.append(msg.log_time_ns[i])
    return {
        "raw": np.array(raws, dtype=np.int16).reshape(-1, 7),
        "counter": np.array(counters, dtype=np.uint32),
        "device_time_us": np.array(dev, dtype=np.uint64),
        "log_time": np.array(logs, dtype=np.uint64),
    }
