"""Reading a run of block-layout chunks at once (docs/session-format.md, "Load time").

A sound block-layout file written by imucal is a run of chunks of one block message each, every
chunk followed by its message index, all of them listed in a verified summary. Given those
chunks' places and sizes from the summary's chunk index, :func:`read_block_chunks` reads a run of
consecutive chunks with one ``pread``, checks every chunk record's and message index's header
against the index with a few numpy comparisons over the whole run, decompresses each chunk into
its own slot of a buffer it reuses (each slot placed so that the block's arrays are aligned),
checks each chunk's CRC, and then — with one structured view over the slots of all the run's
chunks of one channel and sample count — checks every message header and array length and copies
each field of every chunk into the output at once. The only Python work per chunk is the
decompression call and the CRC.

Anything that is not exactly as the summary says (damage, another writer's layout) makes it
return None, having only written output rows of chunks that checked out: the caller then reads the
file the general way, which judges and names the damage (the per-chunk twin is
:meth:`imucal.session.reader._BlockChannel.decode` with its ``copy``; tests keep both equal).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from imucal.session import records as mr
from imucal.session import schema as ss

_HEAD = mr.RECORD_HEADER_SIZE
_CHUNK_FIXED = _HEAD + 8 + 8 + 8 + 4 + 4
"""Bytes of a chunk record before its compression name: the record header, start and end time,
uncompressed size, CRC and the name's length."""
MESSAGE_INDEX_OF_ONE = _HEAD + 2 + 4 + 16
"""A message index record of one message (a block chunk's): header, channel id, the entries'
byte length and one (log time, offset) entry."""
SLOT_PHASE = 64 - (ss.MESSAGE_HEADER_SIZE + 4) % 64
"""Where a chunk's records start in its slot (mod 64): the block's CDR alignment origin (after
the message record's header and the 4-byte encapsulation header) then falls on a 64-byte line,
so every array is aligned to its element size."""


class IndexedChunk(NamedTuple):
    """One block chunk as the verified summary lists it, and where its samples go."""

    offset: int
    """The chunk record's offset in the file."""
    length: int
    """The chunk record's length, header included."""
    mi_length: int
    """The length of the message index record that follows it."""
    compression: str
    compressed: int
    uncompressed: int
    cid: int
    n: int
    """Samples in its block message (told by its uncompressed size)."""
    start: int
    """Its first output row."""


@dataclass(frozen=True)
class BlockKind:
    """What a block channel's chunks hold: its schema's fields and how they map to the output."""

    fields: tuple[tuple[str, str], ...]
    truth: bool
    offsets: bool
    """Times as a base plus offsets (revision 2), not whole (revision 1)."""


class Buffers:
    """A worker's memory, reused from run to run: the compressed records read, and the slots
    the chunks decompress into (one buffer per slot size)."""

    def __init__(self) -> None:
        self.raw = np.empty(0, np.uint8)
        self.slots: dict[int, np.ndarray] = {}

    def read(self, src: mr.PreadFile, pos: int, n: int) -> np.ndarray:
        if len(self.raw) < n:
            self.raw = np.empty(n, np.uint8)
        src.read_into(pos, n, self.raw)
        return self.raw[:n]

    def slot_buffer(self, stride: int, k: int) -> np.ndarray:
        """``k`` slots of ``stride`` bytes, the first starting at :data:`SLOT_PHASE` mod 64."""
        need = k * stride + 128
        buf = self.slots.get(stride)
        if buf is None or len(buf) < need:
            buf = self.slots[stride] = np.empty(need, np.uint8)
        skip = (SLOT_PHASE - buf.ctypes.data) % 64
        return buf[skip : skip + k * stride]


def slot_stride(uncompressed: int) -> int:
    """Bytes per slot: the chunk's records, rounded up to whole 64-byte lines."""
    return -(-uncompressed // 64) * 64


@functools.lru_cache(maxsize=64)
def chunk_dtype(fields: tuple[tuple[str, str], ...], n: int, stride: int) -> np.dtype:
    """A decompressed block chunk of ``n`` samples (one Message record) as one structured item
    of ``stride`` bytes: the record's header fields, the CDR header, each array's length word
    (``n_<name>``) and each field (docs/session-format.md, "The block layout")."""
    head = ss.MESSAGE_HEADER_SIZE
    names = ["opcode", "length", "channel_id", "sequence", "log_time", "encap"]
    formats: list = ["u1", "<u8", "<u2", "<u4", "<u8", "<u4"]
    offsets = [0, 1, 9, 11, 15, head]
    layout, _size = ss.block_layout(fields, n)
    for name, length_at, at, dtype in layout:
        if length_at >= 0:
            names.append("n_" + name)
            formats.append("<u4")
            offsets.append(head + length_at)
            formats.append((dtype, (n,)))
        else:
            formats.append(dtype)
        names.append(name)
        offsets.append(head + at)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": stride})


def _gather(raw: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """Bytes ``at[i] .. at[i] + width`` of ``raw`` for every i, as a (len(at), width) array."""
    return raw[at[:, None] + np.arange(width)]


_LZ4_FLG = 0x78
"""The FLG byte of the LZ4 frames imucal writes: version 1, independent blocks, block
checksums, the content size (:func:`records.compress`)."""
_LZ4_BD = 0x40
"""Their BD byte: blocks of at most 64 KB."""
_LZ4_ONE_BLOCK = 4 + 2 + 8 + 1 + 4 + 4 + 4
"""Bytes of such a frame besides its one block's data: magic, FLG and BD, content size, header
checksum, the block's size word and checksum, the end mark."""


@functools.lru_cache(maxsize=8)
def _head_dtype(clen: int) -> np.dtype:
    """A chunk record's header, its compression name ``clen`` bytes long, and the first 19
    bytes of its compressed records (an LZ4 frame's header and its first block's size)."""
    width = _CHUNK_FIXED + clen + 8
    return np.dtype({
        "names": ["op", "length", "size", "crc", "clen", "records", "magic", "flg", "bd",
                  "content", "word"],
        "formats": ["u1", "<u8", "<u8", "<u4", "<u4", "<u8", "<u4", "u1", "u1", "<u8", "<u4"],
        "offsets": [0, 1, 25, 33, 37, width - 8, width, width + 4, width + 5, width + 6,
                    width + 15],
        "itemsize": width + 19})


_TAIL = np.dtype({"names": ["end", "op", "length", "cid", "nbytes"],
                  "formats": ["<u4", "u1", "<u8", "<u2", "<u4"], "offsets": [0, 4, 5, 13, 15],
                  "itemsize": 19})
"""The last 4 bytes of a chunk record (an LZ4 frame's end mark) and the header of the message
index record after it."""


def read_block_chunks(src: mr.PreadFile, chunks: list[IndexedChunk], kinds: dict[int, BlockKind],
                      out: dict[int, dict[str, np.ndarray]], bufs: Buffers,
                      check_crc: bool = True) -> list[int] | None:
    """Read ``chunks`` (consecutive in the file, each followed by its message index, of one
    compression) into ``out`` (channel id → the output fields, rows ``start`` … ``start + n``
    of each chunk); returns each chunk's message sequence number, or None when any of them is
    not as the index says, or does not decompress, or fails its CRC (then the rows of this run
    are to be ignored)."""
    first, last = chunks[0], chunks[-1]
    comp = first.compression
    raw = bufs.read(src, first.offset, last.offset + last.length + last.mi_length - first.offset)
    info = np.array([(c.offset - first.offset, c.length, c.uncompressed, c.compressed, c.cid)
                     for c in chunks], np.int64)
    rel, length, size, csize, cid = info.T
    width = _CHUNK_FIXED + len(comp) + 8
    head = _gather(raw, rel, width + 19)
    h = head.view(_head_dtype(len(comp)))[:, 0]
    t = _gather(raw, rel + length - 4, 19).view(_TAIL)[:, 0]
    ok = (h["op"] == mr.OP_CHUNK) & (h["length"] == length - _HEAD) & (h["size"] == size)
    ok &= (h["clen"] == len(comp)) & (h["records"] == csize) & (t["op"] == mr.OP_MESSAGE_INDEX)
    ok &= (t["length"] == MESSAGE_INDEX_OF_ONE - _HEAD) & (t["cid"] == cid) & (t["nbytes"] == 16)
    if comp:
        ok &= np.all(head[:, _CHUNK_FIXED : width - 8] == np.frombuffer(comp.encode(), np.uint8),
                     axis=1)
    if not ok.all():
        return None
    decoder = mr.lz4_block_decoder() if comp == "lz4" else None
    if decoder is not None:  # one-block frames as imucal writes them: the decoder called directly
        word = h["word"]
        one = (h["magic"] == int.from_bytes(mr.LZ4_MAGIC, "little")) & (h["flg"] == _LZ4_FLG)
        one &= (h["bd"] == _LZ4_BD) & (h["content"] == size) & (size <= mr.LZ4_BLOCK_BYTES)
        one &= (word < mr.LZ4_STORED) & (word + _LZ4_ONE_BLOCK == csize) & (t["end"] == 0)
        if not one.all() or not _frame_headers_ok(head[:, width:], size):
            decoder = None
    crcs = h["crc"].tolist()
    words = h["word"].tolist()
    at = (rel + width).tolist()
    seqs: list[int] = [0] * len(chunks)
    base = raw.ctypes.data
    for run in _runs(chunks):
        c0 = chunks[run[0]]
        stride = slot_stride(c0.uncompressed)
        slots = bufs.slot_buffer(stride, len(run))
        to = slots.ctypes.data
        for j, i in enumerate(run):
            c = chunks[i]
            slot = slots[j * stride : j * stride + c.uncompressed]
            if decoder is not None:
                if decoder(base + at[i] + 19, to + j * stride, words[i], c.uncompressed) \
                        != c.uncompressed:
                    return None
            else:
                try:
                    got = mr.decompress_into(raw[at[i] : at[i] + c.compressed], comp,
                                             c.uncompressed, slot)
                except Exception:  # noqa: BLE001 - damage of any kind: the general path names it
                    return None
                if got.ctypes.data != slot.ctypes.data:
                    slot[:] = got
            if check_crc and crcs[i] and mr.crc32(slot) != crcs[i]:
                return None
        rec = slots.view(chunk_dtype(kinds[c0.cid].fields, c0.n, stride))
        if not _decode_run(rec, kinds[c0.cid], c0, len(run), out[c0.cid]):
            return None
        for j, seq in enumerate(rec["sequence"].tolist()):
            seqs[run[j]] = seq
    return seqs


def _frame_headers_ok(frames: np.ndarray, size: np.ndarray) -> bool:
    """Whether every LZ4 frame header (rows of ``frames``, from the magic) passes its checksum:
    those of one content size are the same bytes, so each size's is checked once."""
    for s in np.unique(size).tolist():
        rows = frames[size == s, :15]
        if not np.all(rows == rows[0]):
            return False
        try:
            mr.lz4_frame_check(rows[0].tobytes(), s)
        except ValueError:
            return False
    return True


def _runs(chunks: list[IndexedChunk]) -> list[list[int]]:
    """The chunks (indexes) in runs of one channel's chunks of one size whose output rows follow
    each other (another channel's chunks may lie between): each run is decompressed into one
    buffer of equal slots and decoded at once."""
    runs: list[list[int]] = []
    open_run: dict[int, list[int]] = {}
    for i, c in enumerate(chunks):
        run = open_run.get(c.cid)
        if run is not None:
            p = chunks[run[-1]]
            if (p.n, p.uncompressed) == (c.n, c.uncompressed) and p.start + p.n == c.start:
                run.append(i)
                continue
        run = open_run[c.cid] = [i]
        runs.append(run)
    return runs


def _decode_run(rec: np.ndarray, kind: BlockKind, c0: IndexedChunk, k: int,
                dest: dict[str, np.ndarray]) -> bool:
    """Check ``rec`` (``k`` chunks of one channel, ``c0.n`` samples each, their output rows
    consecutive from ``c0.start``) and copy every field into ``dest``; False when a record is
    not the block message the index says (nothing copied then)."""
    n = c0.n
    ok = (rec["opcode"] == mr.OP_MESSAGE) & (rec["length"] == c0.uncompressed - _HEAD)
    ok &= (rec["channel_id"] == c0.cid) & (rec["encap"] == ss.CDR_LE_HEADER)
    for name, dt in kind.fields:
        if dt[0] in "<>|=":
            ok &= rec["n_" + name] == n
    if not ok.all():
        return False
    a, b = c0.start, c0.start + k * n

    def rows(name: str, *shape: int) -> np.ndarray:
        return dest[name][a:b].reshape(k, n, *shape)

    rows("counter")[...] = rec["counter"]
    if kind.truth:
        q, omega = rows("q", 4), rows("omega", 3)
        for j, name in enumerate(("qw", "qx", "qy", "qz")):
            q[:, :, j] = rec[name]
        for j, name in enumerate(("wx", "wy", "wz")):
            omega[:, :, j] = rec[name]
        rows("log_time")[...] = rec["log_time"][:, None]
        return True
    if kind.offsets:  # revision 2: a base plus each sample's offset from it
        for name, base, off in (("device_time_us", "device_time_base_us", "device_time_offset_us"),
                                ("log_time", "log_time_base_ns", "log_time_offset_ns")):
            t = rows(name)
            t[...] = rec[off]
            t += rec[base][:, None]
    else:
        rows("device_time_us")[...] = rec["device_time_us"]
        rows("log_time")[...] = rec["log_time_ns"]
    raw = rows("raw", 7)
    for j, name in enumerate(ss.RAW_COLUMNS):
        raw[:, :, j] = rec[name]
    return True
