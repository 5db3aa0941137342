"""Low-level MCAP record encoding and decoding (https://mcap.dev/spec), just what sessions need.

Small records (header, schema, channel, metadata, summary) are packed and parsed with
``struct``; chunks carry the bulk of the data and are built and read as whole byte blocks.
"""

from __future__ import annotations

import builtins
import os
import struct
import threading
import zlib as _zlib
from collections.abc import Iterator
from dataclasses import dataclass

from imucal.io.file_magic import MCAP_MAGIC

MAGIC = MCAP_MAGIC
"""MCAP's opening (and closing) magic: imucal.io.file_magic.MCAP_MAGIC, which input detection
reads without importing the session package."""

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
RECORD_HEADER_SIZE = 1 + 8
"""Bytes before every record's body: opcode (u8) and body length (u64)."""
MESSAGE_BODY_HEADER_SIZE = 2 + 4 + 8 + 8
"""Bytes of a Message body before its data: channel id, sequence, log time, publish time."""
_REC_HEAD = struct.Struct("<BQ")
FOOTER_SIZE = 1 + 8 + 8 + 8 + 4


# ----------------------------------------------------------------------------- encoding
def record(opcode: int, body: bytes) -> bytes:
    """One record: opcode, u64 length, body."""
    return _REC_HEAD.pack(opcode, len(body)) + body


def pstr(value: str) -> bytes:
    """A u32-length-prefixed UTF-8 string."""
    raw = value.encode("utf-8")
    return _U32.pack(len(raw)) + raw


def pbytes32(value: bytes) -> bytes:
    return _U32.pack(len(value)) + value


def string_map(values: dict[str, str]) -> bytes:
    """A map<string,string>: u32 byte length, then key/value strings."""
    body = b"".join(pstr(k) + pstr(v) for k, v in values.items())
    return _U32.pack(len(body)) + body


def id_map(values: dict[int, int]) -> bytes:
    """A map<u16,u64> (channel id to count or offset)."""
    body = b"".join(_U16.pack(k) + _U64.pack(v) for k, v in values.items())
    return _U32.pack(len(body)) + body


def header(profile: str, library: str) -> bytes:
    return record(OP_HEADER, pstr(profile) + pstr(library))


def schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, _U16.pack(schema_id) + pstr(name) + pstr(encoding) + pbytes32(data))


def channel(channel_id: int, schema_id: int, topic: str, encoding: str) -> bytes:
    body = _U16.pack(channel_id) + _U16.pack(schema_id) + pstr(topic) + pstr(encoding)
    return record(OP_CHANNEL, body + string_map({}))


def metadata(name: str, values: dict[str, str]) -> bytes:
    return record(OP_METADATA, pstr(name) + string_map(values))


def chunk(start_ns: int, end_ns: int, raw_size: int, crc: int, compression: str, data: bytes):
    """The chunk record for already-compressed ``data`` of ``raw_size`` uncompressed bytes."""
    head = struct.pack("<QQQI", start_ns, end_ns, raw_size, crc) + pstr(compression)
    body_len = len(head) + 8 + len(data)
    return _REC_HEAD.pack(OP_CHUNK, body_len) + head + _U64.pack(len(data)), data


def chunk_index(start_ns, end_ns, offset, length, compression, compressed, uncompressed,
                message_index_offsets: dict[int, int] | None = None,
                message_index_length: int = 0) -> bytes:
    body = (
        struct.pack("<QQQQ", start_ns, end_ns, offset, length)
        + id_map(message_index_offsets or {})
        + _U64.pack(message_index_length)
        + pstr(compression)
        + struct.pack("<QQ", compressed, uncompressed)
    )
    return record(OP_CHUNK_INDEX, body)


def message_index(channel_id: int, log_times, offsets) -> bytes:
    """A MessageIndex record: (log_time, offset in the uncompressed chunk) of each of a
    channel's messages in the chunk just written. Indexed readers (rosbags, ros2 bag) find a
    chunk's channels from these records."""
    import numpy as np

    pairs = np.empty(len(offsets), dtype=[("t", "<u8"), ("o", "<u8")])
    pairs["t"] = log_times
    pairs["o"] = offsets
    if pairs.size > 1 and np.any(np.diff(pairs["t"].astype(np.int64)) < 0):
        pairs = pairs[np.argsort(pairs["t"], kind="stable")]  # the specification: by log time
    body = _U16.pack(channel_id) + _U32.pack(pairs.nbytes) + pairs.tobytes()
    return record(OP_MESSAGE_INDEX, body)


def statistics(message_count, schema_count, channel_count, metadata_count, chunk_count,
               start_ns, end_ns, per_channel: dict[int, int]) -> bytes:
    body = struct.pack(
        "<QHIIIIQQ", message_count, schema_count, channel_count, 0, metadata_count, chunk_count,
        start_ns, end_ns,
    )
    return record(OP_STATISTICS, body + id_map(per_channel))


def metadata_index(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(length) + pstr(name))


def summary_offset(group_opcode: int, start: int, length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", group_opcode, start, length))


def data_end(crc: int = 0) -> bytes:
    return record(OP_DATA_END, _U32.pack(crc))


def footer(summary_start: int, summary_offset_start: int, crc: int = 0) -> bytes:
    return record(OP_FOOTER, struct.pack("<QQI", summary_start, summary_offset_start, crc))


# ----------------------------------------------------------------------------- checksums
def _crc32_impl():
    """CRC-32 (the IEEE/zlib polynomial MCAP uses): fastcrc's carry-less-multiply version runs
    at ~10 GB/s where zlib's runs at 1–2 GB/s, which keeps checking every chunk on every read
    within a few per cent of the load time (bench/bench_store.py); zlib if it is missing."""
    try:
        from fastcrc import crc32 as fast
    except ImportError:  # pragma: no cover - fastcrc is a dependency
        import zlib

        return zlib.crc32
    return fast.iso_hdlc


crc32 = _crc32_impl()
"""CRC-32 of a bytes-like object (equal to ``zlib.crc32``)."""


def crc32_update(data, crc: int) -> int:
    """The running CRC-32 ``crc`` (of the bytes before) continued over ``data``: equal to
    ``zlib.crc32(data, crc)``, so a file's CRC is computed as it is written or read."""
    if crc32 is _zlib.crc32:  # pragma: no cover - fastcrc is a dependency
        return _zlib.crc32(data, crc)
    return crc32(data, initial=crc)


# ----------------------------------------------------------------------------- compression
ZSTD_LEVEL = 1
"""zstd level of written chunks: higher levels are 2–10× slower to write and, on these
fixed-size records, no smaller (bench/bench_store.py measures them)."""


BLOCK_ZSTD_LEVEL = 3
"""zstd level of the block layout's chunks (``--compression zstd``; LZ4 is the default): on
revision 2's columns level 3 takes the sample logs to 0.61–0.65x their decoded arrays where level
1 leaves 0.62–0.66x, and decompresses as fast (docs/session-format.md, "The block layout")."""


def compress(data, compression: str, level: int | None = None):
    """Compress a chunk's records (bytes or any contiguous buffer, such as a numpy array);
    ``level`` is zstd's (default :data:`ZSTD_LEVEL`)."""
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame

        # Independent blocks: 2.5–5 % smaller than linked ones on these records, at the same
        # speed both ways, and each can be decoded alone; with its checksum (xxHash-32 of the
        # compressed block, 4 bytes per 64 KB) a damaged chunk loses one block, not the chunk
        # (docs/session-format.md, "Layout and robustness"). Every LZ4 frame decoder reads them.
        return lz4.frame.compress(data, compression_level=0, block_linked=False,
                                  block_checksum=True, store_size=True)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=ZSTD_LEVEL if level is None else level
                                        ).compress(data)
    raise ValueError(f"unknown compression {compression!r}")


def decompress(data, compression: str, size: int) -> bytes:
    """Decompress a chunk's records; ``size`` is the uncompressed size the chunk declares."""
    if compression == "":
        return bytes(data)
    if compression == "lz4":
        import lz4.frame

        lz4_frame_check(data, size)
        return lz4.frame.decompress(data)
    if compression == "zstd":
        return _zstd_decompressor().decompress(data, max_output_size=size)
    raise ValueError(f"unsupported chunk compression {compression!r}")


_ZSTD = threading.local()
"""Each thread's zstd decompressor (a context is not to be shared between threads)."""


def _zstd_decompressor():
    """This thread's zstd decompressor, made once: a fresh one per chunk cost about a tenth
    of the block layout's decompression time (its context allocated and set up each time;
    every decompress resets the context, so one that met damage decodes the next chunk)."""
    d = getattr(_ZSTD, "d", None)
    if d is None:
        import zstandard

        d = _ZSTD.d = zstandard.ZstdDecompressor()
    return d


# ----------------------------------------------------------------------------- LZ4 blocks
LZ4_MAGIC = b"\x04\x22\x4d\x18"
LZ4_BLOCK_BYTES = 1 << 16
"""Decompressed bytes of every block but the last in the frames imucal writes (the frame
format's smallest block size; block maximum size code 4 in the BD byte)."""
_LZ4_FLG_INDEPENDENT = 0x20
_LZ4_FLG_BLOCK_CHECKSUM = 0x10
_LZ4_FLG_CONTENT_SIZE = 0x08
_LZ4_FLG_CONTENT_CHECKSUM = 0x04
LZ4_STORED = 0x80000000
"""The high bit of a block's size word: the block is stored uncompressed."""


def _lz4_block_decoder():
    """The LZ4 library's ``LZ4_decompress_safe`` (the block decoder every LZ4 frame decoder
    runs), from the ``lz4`` package's own extension, called through ctypes: it decodes straight
    into memory the caller reuses, without holding the GIL. None if the extension does not
    export it (then :func:`decompress_into` decodes each block with ``lz4.block.decompress``)."""
    try:
        import ctypes

        import lz4.block._block as ext

        f = ctypes.CDLL(ext.__file__).LZ4_decompress_safe
    except (ImportError, OSError, AttributeError):  # pragma: no cover - depends on the build
        return None
    f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    f.restype = ctypes.c_int
    return f


def lz4_block_decoder_by_pointers():
    """The LZ4 library's ``LZ4_decompress_safe`` as :func:`lz4_block_decoder`, but without
    argument types: called with two ``ctypes.c_void_p`` (source, destination) and two ints,
    which ctypes passes as they are — a reader that reuses its pointer objects (setting their
    ``value`` per call) saves the conversion of every argument, about half the call's 2.6 µs on
    this project's 2-core machine. None without the decoder."""
    if lz4_block_decoder() is None:  # pragma: no cover - depends on the build
        return None
    import ctypes

    import lz4.block._block as ext

    f = ctypes.CDLL(ext.__file__)["LZ4_decompress_safe"]  # a function object of its own
    f.restype = ctypes.c_int
    return f


_LZ4_DECODE: object = None
"""The block decoder once looked up (False: none), see :func:`_lz4_block_decoder`."""


def lz4_block_decoder():
    """The LZ4 library's block decoder (:func:`_lz4_block_decoder`), looked up once; None
    without one."""
    global _LZ4_DECODE
    if _LZ4_DECODE is None:
        _LZ4_DECODE = _lz4_block_decoder() or False
    return _LZ4_DECODE or None


def lz4_frame_layout(frame) -> tuple[int, int] | None:
    """(where the first block starts, FLG byte) of an LZ4 frame, or None if its header is not
    one of the frame format's."""
    if len(frame) < 7 or bytes(frame[:4]) != LZ4_MAGIC:
        return None
    flg = frame[4]
    if flg >> 6 != 1 or flg & 0x03:
        return None
    return 7 + (8 if flg & _LZ4_FLG_CONTENT_SIZE else 0), flg


def decompress_into(data, compression: str, size: int, out):
    """Decompress a chunk's records into ``out`` (a uint8 numpy array of at least ``size``
    bytes that the caller reuses, so no fresh memory is faulted in per chunk) and return the
    ``size`` bytes as a view of it; equal to :func:`decompress`, which it falls back to for
    other codecs and LZ4 frames of linked blocks. Raises ValueError when the data do not
    decode to exactly ``size`` bytes (the block checksums are left to the chunk's CRC)."""
    import numpy as np

    if compression == "":
        if len(data) != size:
            raise ValueError("chunk is shorter than it declares")
        return np.frombuffer(data, np.uint8)
    if compression == "lz4":
        lz4_frame_check(data, size)
    layout = lz4_frame_layout(data) if compression == "lz4" else None
    if layout is None or not layout[1] & _LZ4_FLG_INDEPENDENT:
        whole = decompress(data, compression, size)
        if len(whole) != size:
            raise ValueError("chunk is shorter than it declares")
        return np.frombuffer(whole, np.uint8)
    decode = lz4_block_decoder()
    pos, flg = layout
    src = np.frombuffer(data, np.uint8)
    base, dst = src.ctypes.data, out.ctypes.data
    tail = 4 if flg & _LZ4_FLG_BLOCK_CHECKSUM else 0
    end, o = len(src), 0
    got: int
    while True:
        if pos + 4 > end:
            raise ValueError("LZ4 frame ends inside a block")
        (word,) = _U32.unpack_from(data, pos)
        pos += 4
        if word == 0:
            break
        n = word & ~LZ4_STORED
        if pos + n + tail > end or n > LZ4_BLOCK_BYTES:
            raise ValueError("LZ4 block runs past the frame")
        room = min(size - o, LZ4_BLOCK_BYTES)
        if word & LZ4_STORED:
            if n > room:
                raise ValueError("LZ4 frame decodes to more than the chunk declares")
            out[o : o + n] = src[pos : pos + n]
            got = n
        elif decode is not None:
            got = decode(base + pos, dst + o, n, room)
        else:
            import lz4.block

            try:
                block = lz4.block.decompress(src[pos : pos + n], uncompressed_size=room)
            except lz4.block.LZ4BlockError:
                got = -1
            else:
                got = len(block)
                out[o : o + got] = np.frombuffer(block, np.uint8)
        if got < 0 or (got < LZ4_BLOCK_BYTES and o + got < size):
            raise ValueError("LZ4 block does not decode")
        o += got
        pos += n + tail
    if o != size:
        raise ValueError("chunk is shorter than it declares")
    return out[:size]


class LZ4HeaderDamaged(ValueError):
    """An LZ4 frame's header (its flags, block size or content size) fails its own checksum
    or declares another size than the chunk: the blocks may still be sound."""


_LZ4_HEADERS_OK: set[bytes] = set()
"""Frame headers already checked (imucal's chunks share a few): a set lookup per chunk, not a
call into the LZ4 library."""


def lz4_frame_check(frame, size: int) -> None:
    """Raise :class:`LZ4HeaderDamaged` unless ``frame`` starts with an LZ4 frame header that
    passes its checksum and declares (if it does) ``size`` bytes: imucal's block decoder never
    reads the header, but every other LZ4 reader (the mcap library's, Foxglove's) refuses a
    frame whose header fails its checksum, so a flipped bit there is damage to report even when
    every block is sound (docs/session-format.md, "Layout and robustness")."""
    if len(frame) < 7 or bytes(frame[:4]) != LZ4_MAGIC:
        raise LZ4HeaderDamaged("its LZ4 frame header is damaged (not an LZ4 frame's magic)")
    flg = frame[4]
    pos = 7 + (8 if flg & _LZ4_FLG_CONTENT_SIZE else 0)
    head = bytes(frame[4:pos])
    if flg & _LZ4_FLG_CONTENT_SIZE and int.from_bytes(head[2:10], "little") != size:
        raise LZ4HeaderDamaged("its LZ4 frame header is damaged: it declares "
                               f"{int.from_bytes(head[2:10], 'little'):,} bytes, the chunk "
                               f"{size:,}")
    if head in _LZ4_HEADERS_OK:
        return
    import lz4.frame

    try:
        lz4.frame.get_frame_info(bytes(frame[:pos]))  # checks the header's checksum
    except RuntimeError:
        raise LZ4HeaderDamaged("its LZ4 frame header fails its checksum") from None
    if len(_LZ4_HEADERS_OK) > 256:
        _LZ4_HEADERS_OK.clear()
    _LZ4_HEADERS_OK.add(head)


_LZ4_ONE_BLOCK_HEAD: dict[int, bytes] = {}


def _lz4_block_alone(frame, pos: int, n: int, tail: int) -> bytes | None:
    """The block at ``pos`` (its size word) decoded on its own and checked against its
    checksum, as a frame of that one block (so the LZ4 library checks it); None if it fails."""
    import lz4.frame

    head = _LZ4_ONE_BLOCK_HEAD.get(tail)
    if head is None:
        head = _LZ4_ONE_BLOCK_HEAD[tail] = lz4.frame.compress(
            b"", block_linked=False, block_checksum=bool(tail), store_size=False,
            content_checksum=False)[:7]
    try:
        return lz4.frame.decompress(head + bytes(frame[pos : pos + 4 + n + tail])
                                    + b"\0\0\0\0")
    except RuntimeError:
        return None


def lz4_salvage(frame, size: int) -> tuple[int, list[tuple[int, bytes]]]:
    """The intact part of a damaged LZ4 frame of independent, checksummed blocks (as imucal
    writes them): (offset in the decompressed chunk of ``size`` bytes, bytes) of every block
    that passes its own checksum and whose place is known, in order. Every block but the last
    holds :data:`LZ4_BLOCK_BYTES`, so block i starts at i × 64 KB: i is counted from the frame's
    start while the chain of size words holds; past a block whose size word is damaged, the next
    block that checks out is found by scanning, and the blocks from there to the end mark are
    counted back from the last. Frames without block checksums (written before, or by other
    tools) give nothing: there a damaged block cannot be told from a sound one. Returns the
    decompressed size too: the frame's own content size when its header checks out (the
    chunk's ``size`` may be the damaged field), else ``size``."""
    import lz4.frame
    import numpy as np

    layout = lz4_frame_layout(frame)
    try:
        info = lz4.frame.get_frame_info(bytes(frame[:32]))  # checks the header's checksum
    except RuntimeError:
        layout = None
    else:
        size = info["content_size"] or size
    flg = layout[1] if layout else 0x78  # a damaged header: imucal's own frame layout
    pos = layout[0] if layout else 15
    if not flg & _LZ4_FLG_BLOCK_CHECKSUM or not flg & _LZ4_FLG_INDEPENDENT:
        return size, []
    src = np.frombuffer(frame, np.uint8)
    end, tail = len(src), 4
    blocks = -(-size // LZ4_BLOCK_BYTES)

    def word(q: int) -> int:
        return int.from_bytes(bytes(src[q : q + 4]), "little") if 0 <= q <= end - 4 else -1

    def sized(q: int) -> int:
        """The block's compressed size if its size word is plausible, else −1."""
        w = word(q)
        n = w & ~LZ4_STORED
        return n if w > 0 and n <= LZ4_BLOCK_BYTES and q + 4 + n + tail <= end else -1

    def block_at(q: int) -> bytes | None:
        n = sized(q)
        return None if n < 0 else _lz4_block_alone(src, q, n, tail)

    def is_end(q: int) -> bool:
        return word(q) == 0 and end - q - 4 == (4 if flg & _LZ4_FLG_CONTENT_CHECKSUM else 0)

    head: list[bytes | None] = []  # blocks from the start (None: damaged)
    back: list[bytes | None] = []  # blocks after a break in the chain, up to the end mark
    broken = False
    while not is_end(pos):
        block = block_at(pos)
        n = sized(pos)
        if block is None and not (n >= 0 and (is_end(pos + 8 + n)
                                              or block_at(pos + 8 + n) is not None)):
            # the size word is damaged too: scan for the next block that checks out
            back, broken = [], True
            pos = _lz4_resync(src, pos + 1, block_at, is_end)
            if pos < 0:
                back = []
                break
            continue
        (back if broken else head).append(block)
        pos += 8 + n
    if len(head) + len(back) > blocks:  # the blocks do not add up: place only the first
        back = []
    placed = list(enumerate(head)) + list(enumerate(back, start=blocks - len(back)))
    out = []
    for i, block in placed:
        at = i * LZ4_BLOCK_BYTES
        if block is not None and len(block) == min(LZ4_BLOCK_BYTES, size - at):
            out.append((at, block))
    return size, out


def _lz4_resync(src, start: int, block_at, is_end) -> int:
    """The first position from ``start`` where a block that checks out (or the end mark)
    begins, or −1. Only positions whose size word is plausible are tried."""
    import numpy as np

    end = len(src)
    if end - start < 8:
        return -1
    a = src[start:].astype(np.uint32)
    w = a[:-3] | a[1:-2] << 8 | a[2:-1] << 16 | a[3:] << 24
    n = w & np.uint32(~LZ4_STORED & 0xFFFFFFFF)
    q = np.arange(start, start + len(w))
    ok = ((n > 0) & (n <= LZ4_BLOCK_BYTES) & (q + 8 + n <= end)) | (w == 0)
    for c in np.flatnonzero(ok):
        p = int(q[c])
        if is_end(p) or block_at(p) is not None:
            return p
    return -1


# ----------------------------------------------------------------------------- decoding
class Cursor:
    """Reads little-endian fields from a bytes-like object, from a position."""

    __slots__ = ("buf", "pos")

    def __init__(self, buf, pos: int = 0):
        self.buf = buf
        self.pos = pos

    def u16(self) -> int:
        (v,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return v

    def u32(self) -> int:
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def u64(self) -> int:
        (v,) = _U64.unpack_from(self.buf, self.pos)
        self.pos += 8
        return v

    def raw(self, n: int):
        if self.pos + n > len(self.buf):
            raise ValueError("field runs past the end of its record")
        v = self.buf[self.pos : self.pos + n]
        self.pos += n
        return v

    def str(self) -> str:
        return bytes(self.raw(self.u32())).decode("utf-8")

    def bytes32(self) -> bytes:
        return bytes(self.raw(self.u32()))

    def bytes64(self):
        return self.raw(self.u64())

    def string_map(self) -> dict[builtins.str, builtins.str]:
        end = self.pos + 4 + self.u32()
        out = {}
        while self.pos < end:
            k = self.str()
            out[k] = self.str()
        return out

    def id_map(self) -> dict[int, int]:
        end = self.pos + 4 + self.u32()
        out = {}
        while self.pos < end:
            k = self.u16()
            out[k] = self.u64()
        return out


@dataclass
class SchemaRecord:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelRecord:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass
class ChunkHeader:
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    data: memoryview


def parse_schema(body) -> SchemaRecord:
    c = Cursor(body)
    return SchemaRecord(c.u16(), c.str(), c.str(), c.bytes32())


def parse_channel(body) -> ChannelRecord:
    c = Cursor(body)
    return ChannelRecord(c.u16(), c.u16(), c.str(), c.str())


def parse_metadata(body) -> tuple[str, dict[str, str]]:
    c = Cursor(body)
    return c.str(), c.string_map()


def parse_chunk(body) -> ChunkHeader:
    c = Cursor(body)
    start, end, size, crc = c.u64(), c.u64(), c.u64(), c.u32()
    compression = c.str()
    data = c.bytes64()
    return ChunkHeader(start, end, size, crc, compression, data)


def parse_statistics(body) -> dict[int, int]:
    """Per-channel message counts of a Statistics record."""
    c = Cursor(body, 8 + 2 + 4 * 4 + 16)
    return c.id_map()


class PreadFile:
    """Random access to a file by ``os.pread``: only what is asked for is read, into memory
    that is freed when dropped (a memory map would keep the whole file resident)."""

    def __init__(self, path):
        self._fd = os.open(path, os.O_RDONLY)
        self.size = os.fstat(self._fd).st_size

    def read(self, pos: int, n: int) -> bytes:
        data = os.pread(self._fd, n, pos)
        if len(data) != n:
            raise Truncated(pos)
        return data

    def read_into(self, pos: int, n: int, out) -> memoryview:
        """``read`` into ``out`` (a writable buffer of at least ``n`` bytes the caller reuses:
        no fresh memory per read); returns the ``n`` bytes as a view of it."""
        view = memoryview(out).cast("B")[:n]
        got = os.preadv(self._fd, [view], pos)
        if got != n:
            raise Truncated(pos)
        return view

    def leased_map(self):
        """A read-only memory map of the whole file, taken under a read lease (Linux's
        ``F_SETLEASE``), or None where there is none to take: the file open for writing in
        another process (a recording), not this user's, a file system without leases, another
        OS. While the lease is held no other process can open the file for writing or truncate
        it — such an open or truncate waits until :meth:`release_map` (at most the kernel's
        ``lease-break-time``, 45 s) — so no mapped page can vanish under the reader (which
        would end it with SIGBUS instead of an error a read reports). The lease's break is
        signalled by SIGURG, ignored unless handled (the default, SIGIO, would end the
        process). The map saves the copy a ``pread`` makes (docs/session-format.md, "Load
        time")."""
        import fcntl
        import mmap
        import signal

        if not hasattr(fcntl, "F_SETLEASE") or not hasattr(fcntl, "F_SETSIG"):
            return None  # pragma: no cover - not Linux
        try:
            fcntl.fcntl(self._fd, fcntl.F_SETSIG, signal.SIGURG)
            fcntl.fcntl(self._fd, fcntl.F_SETLEASE, fcntl.F_RDLCK)
        except OSError:
            return None
        try:
            if os.fstat(self._fd).st_size != self.size:  # changed since it was opened
                raise OSError
            return mmap.mmap(self._fd, self.size, prot=mmap.PROT_READ)
        except (OSError, ValueError):
            self._unlease()
            return None

    def release_map(self, mapped) -> None:
        """Close a map of :meth:`leased_map` and release its lease (a map still viewed — by a
        traceback's frames — is left to be freed with them, no longer read)."""
        try:
            mapped.close()
        except BufferError:
            pass
        self._unlease()

    def _unlease(self) -> None:
        import fcntl

        try:
            fcntl.fcntl(self._fd, fcntl.F_SETLEASE, fcntl.F_UNLCK)
        except OSError:  # pragma: no cover - the lease was taken on this descriptor
            pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __len__(self) -> int:
        return self.size


class BytesSource:
    """Bytes read from a file at ``base``, read like a :class:`PreadFile` by file offset (the
    summary, read at once and parsed from memory)."""

    def __init__(self, data: bytes, base: int) -> None:
        self.data = data
        self.base = base
        self.size = base + len(data)

    def read(self, pos: int, n: int) -> bytes:
        at = pos - self.base
        if at < 0 or at + n > len(self.data):
            raise Truncated(pos)
        return self.data[at : at + n]


def parse_header(body) -> tuple[str, str]:
    """(profile, library) of a Header record."""
    c = Cursor(body)
    return c.str(), c.str()


def parse_chunk_index(body) -> tuple[int, int]:
    """(chunk record offset, chunk record length) of a ChunkIndex record."""
    _start, _end, offset, length = struct.unpack_from("<QQQQ", body, 0)
    return offset, length


def parse_chunk_index_sizes(body) -> tuple[str, int, int]:
    """(compression, compressed size, uncompressed size) of a ChunkIndex record."""
    c = Cursor(body, 32)
    c.raw(c.u32())  # the message index offsets
    c.u64()  # the message index length
    compression = c.str()
    return compression, c.u64(), c.u64()


def parse_footer(src: PreadFile) -> tuple[int, int, int] | None:
    """(summary_start, summary_offset_start, summary_crc) if the file ends with a valid footer
    and magic."""
    n = src.size
    if n < len(MAGIC) * 2 + FOOTER_SIZE:
        return None
    tail = src.read(n - 8 - FOOTER_SIZE, FOOTER_SIZE + 8)
    if tail[-8:] != MAGIC:
        return None
    op, length = _REC_HEAD.unpack_from(tail, 0)
    if op != OP_FOOTER or length != FOOTER_SIZE - 9:
        return None
    start, offset_start, crc = struct.unpack_from("<QQI", tail, 9)
    return start, offset_start, crc


def iter_records(src: PreadFile | BytesSource, pos: int, end: int | None = None
                 ) -> Iterator[tuple[int, int, int]]:
    """Walk a file's records from ``pos``: yields (opcode, body_start, body_length).

    Stops at ``end`` (default: end of file). A record that does not fit raises ``Truncated``
    carrying the offset where the incomplete record starts.
    """
    end = src.size if end is None else end
    while pos < end:
        if pos + 9 > end:
            raise Truncated(pos)
        op, length = _REC_HEAD.unpack_from(src.read(pos, 9), 0)
        body = pos + 9
        if body + length > end:
            raise Truncated(pos)
        yield op, body, length
        pos = body + length


class Truncated(Exception):
    """A record is cut short; ``offset`` is where it starts."""

    def __init__(self, offset: int):
        super().__init__(offset)
        self.offset = offset


def parse_chunk_index_channels(body) -> tuple[int, ...]:
    """The channel ids of a ChunkIndex record's message index offsets (the chunk's channels)."""
    c = Cursor(body, 32)
    return tuple(c.id_map())

