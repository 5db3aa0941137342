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

import ctypes
import functools
import mmap
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import counter_steps_forward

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


INDEX = np.dtype([("offset", "<i8"), ("length", "<i8"), ("cid", "<i8"), ("mi_offset", "<i8"),
                  ("mi_length", "<i8"), ("compressed", "<i8"), ("uncompressed", "<i8")])
"""A verified summary's chunk index entries, one row per chunk: the chunk record's offset and
length (header included), its one channel, the offset and length of its message index records,
and its compressed and uncompressed sizes."""


def parse_chunk_indexes(data: bytes, at: int, end: int) -> tuple[np.ndarray, str, int] | None:
    """The run of ChunkIndex records starting at ``data[at]`` (and ending by ``end``) that
    share one layout — one channel's message index, one compression, as imucal writes every
    chunk — parsed at once: (their rows as :data:`INDEX`, the compression, the bytes they take),
    or None when the record at ``at`` is not of that layout (then it is parsed alone,
    :func:`records.parse_chunk_index`). The values are those the record-by-record parse gives."""
    if end - at < 67:
        return None
    op, length = mr._REC_HEAD.unpack_from(data, at)
    (maplen,), (clen,) = mr._U32.unpack_from(data, at + 41), mr._U32.unpack_from(data, at + 63)
    if op != mr.OP_CHUNK_INDEX or maplen != 10 or clen > 8 or length != 74 + clen:
        return None
    size = _HEAD + length
    k = (end - at) // size
    rows = np.frombuffer(data, np.dtype({
        "names": ["op", "length", "offset", "rlen", "maplen", "cid", "mioff", "milen", "clen",
                  "comp", "csize", "usize"],
        "formats": ["u1", "<u8", "<u8", "<u8", "<u4", "<u2", "<u8", "<u8", "<u4", ("u1", clen),
                    "<u8", "<u8"],
        "offsets": [0, 1, 25, 33, 41, 45, 47, 55, 63, 67, 67 + clen, 75 + clen],
        "itemsize": size}), k, at)
    comp = data[at + 67 : at + 67 + clen]
    ok = (rows["op"] == mr.OP_CHUNK_INDEX) & (rows["length"] == length)
    ok &= (rows["maplen"] == 10) & (rows["clen"] == clen)
    if clen:
        ok &= np.all(rows["comp"] == np.frombuffer(comp, np.uint8), axis=1)
    m = k if ok.all() else int(np.argmin(ok))
    if m == 0:
        return None
    rows = rows[:m]
    out = np.empty(m, INDEX)
    for name, field in (("offset", "offset"), ("length", "rlen"), ("cid", "cid"),
                        ("mi_offset", "mioff"), ("mi_length", "milen"), ("compressed", "csize"),
                        ("uncompressed", "usize")):
        v = rows[field]
        if v.dtype.itemsize == 8 and np.any(v >= np.uint64(1 << 63)):
            return None  # not an offset or size of any file: parsed alone, found out of bounds
        out[name] = v
    try:
        name = comp.decode("utf-8")
    except UnicodeDecodeError:
        return None
    return out, name, m * size


def tiling_end(table: np.ndarray) -> int | None:
    """Where the data-end record must start when the chunks of ``table`` (sorted by offset)
    follow each other without a gap, each chunk's message index records right after it (and
    only one channel's, as :func:`parse_chunk_indexes` takes them): as imucal writes a file;
    else None."""
    off, ln, mi_off, mi_len = (table[f] for f in ("offset", "length", "mi_offset", "mi_length"))
    end = off + ln + mi_len
    if not len(table) or not (np.all(mi_off == off + ln) and np.all(off[1:] == end[:-1])
                              and np.all(mi_len >= MESSAGE_INDEX_OF_ONE - 16)):
        return None
    return int(end[-1])


class Group(NamedTuple):
    """Consecutive block chunks read together: each one's :data:`INDEX` row, samples and first
    output row."""

    rows: np.ndarray
    n: np.ndarray
    start: np.ndarray
    at: int = 0
    """The first chunk's row in the table the group was taken from (:class:`Expected`)."""


def groups(table: np.ndarray, block: np.ndarray, n: np.ndarray, start: np.ndarray,
           group_bytes: int) -> list[tuple[np.ndarray, Group]]:
    """The block chunks (``block``: a mask over ``table``) in groups of consecutive ones (no
    other chunk between) of about ``group_bytes`` decompressed: (their indexes in ``table``,
    the :class:`Group`) each."""
    b = np.flatnonzero(block)
    if not b.size:
        return []
    csum = np.cumsum(table["uncompressed"][b])
    breaks = np.union1d(np.flatnonzero(np.diff(b) != 1) + 1,
                        np.flatnonzero(np.diff(csum // group_bytes) != 0) + 1)
    edges = zip(b[np.r_[0, breaks]].tolist(), (b[np.r_[breaks - 1, len(b) - 1]] + 1).tolist(),
                strict=True)  # each group consecutive rows: views of the table, not copies
    return [(np.arange(i, j), Group(table[i:j], n[i:j], start[i:j], i)) for i, j in edges]


@dataclass(frozen=True)
class BlockKind:
    """What a block channel's chunks hold: its schema's fields and how they map to the output."""

    fields: tuple[tuple[str, str], ...]
    truth: bool
    offsets: bool
    """Times as a base plus offsets (revisions 2 and 3), not whole (revision 1)."""
    revision: int = 0
    """The sample block's revision (0 for truth): in 3 the counter too is a base plus offsets
    and the counts are stored row by row, so each chunk's go to the output in one copy."""


class Buffers:
    """A worker's memory, reused from run to run: the compressed records read (or, with a
    memory map of the file, a view of them), and the slots the chunks decompress into (one
    buffer per slot size)."""

    def __init__(self, mapped=None) -> None:
        self.mapped = mapped
        """The file's map (:meth:`records.PreadFile.leased_map`), or None: read by pread."""
        self.viewed: tuple[int, int] | None = None
        self.raw = np.empty(0, np.uint8)
        self.slots: dict[int, np.ndarray] = {}
        self.decoder = mr.lz4_block_decoder_by_pointers()
        self.source, self.dest = ctypes.c_void_p(), ctypes.c_void_p()
        """The decoder's pointer arguments, set per call."""

    def read(self, src: mr.PreadFile, pos: int, n: int) -> np.ndarray:
        if self.mapped is not None:
            self.done()
            self.viewed = (pos, n)
            return np.frombuffer(self.mapped, np.uint8, n, pos)
        if len(self.raw) < n:
            self.raw = np.empty(n, np.uint8)
        src.read_into(pos, n, self.raw)
        return self.raw[:n]

    def done(self) -> None:
        """Drop the pages of the map last viewed from this process's memory (the page cache
        keeps them): the map's resident pages stay those of the groups being read, as the
        pread buffers' would."""
        if self.viewed is not None:
            pos, n = self.viewed
            at = pos - pos % mmap.PAGESIZE
            self.mapped.madvise(mmap.MADV_DONTNEED, at, pos + n - at)
            self.viewed = None

    def slot_buffer(self, stride: int, k: int) -> np.ndarray:
        """``k`` slots of ``stride`` bytes, the first starting at :data:`SLOT_PHASE` mod 64."""
        need = k * stride + 128
        buf = self.slots.get(stride)
        if buf is None or len(buf) < need:
            buf = self.slots[stride] = np.empty(need, np.uint8)
        skip = (SLOT_PHASE - buf.ctypes.data) % 64
        return buf[skip : skip + k * stride]


UFUNC_BUFFER = 2048
"""Elements of numpy's ufunc buffers on a worker thread (``np.setbufsize``; numpy's default
is 8192). Each time is its base plus uint32 offsets cast to uint64 through these buffers: at
8192 elements two 64 KB buffers overflow the core's L1 cache, at 2048 (a 1 kHz chunk's row)
they fit, and the three base-plus-offset sums of 4 M samples take 13 ms of CPU instead of 18
(docs/session-format.md, "Load time")."""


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
    for (name, length_at, at, dtype), (_name, dt) in zip(layout, fields, strict=True):
        if length_at >= 0:
            names.append("n_" + name)
            formats.append("<u4")
            offsets.append(head + length_at)
            w = ss.sequence_width(dt)
            formats.append((dtype, (n, w) if dt[0] == "(" else (n,)))
        else:
            formats.append(dtype)
        names.append(name)
        offsets.append(head + at)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": stride})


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


class Expected:
    """The bytes of every chunk record's header and of the message index record after it, as
    they are when they are what a table of verified chunk index entries says (imucal's layout:
    :func:`read_block_chunks`), made for a whole table at once (once per load, a few numpy
    calls): a group's bytes are then compared with its rows of these in a few calls, where a
    field-by-field check took about thirty (0.1-0.2 ms per group). ``head`` holds each record's
    opcode, length, uncompressed size, the compression name's length and the name, and the
    compressed size (the times and the CRC are not checked); ``tail`` the message index
    record's opcode, length, channel and entries' byte length; ``lz4`` a one-block LZ4 frame's
    magic, FLG, BD and content size (the header checksum apart: :func:`_frame_headers_ok`) and
    its block's size word (the frame less its 27 other bytes), where ``one`` says such a frame
    can be the chunk's (its records fit one 64 KB block, its size word fits 31 bits)."""

    def __init__(self, table: np.ndarray, compression: str) -> None:
        clen = len(compression)
        width = _CHUNK_FIXED + clen + 8
        k = len(table)
        length, size, csize = table["length"], table["uncompressed"], table["compressed"]
        word = csize - _LZ4_ONE_BLOCK
        self.one = (size <= mr.LZ4_BLOCK_BYTES) & (word >= 0) & (word < mr.LZ4_STORED)
        self.valid = length >= _HEAD
        self.word = np.where(self.one, word, 0)
        dtype = _head_dtype(clen)
        e = np.zeros(k, dtype)
        e["op"], e["length"] = mr.OP_CHUNK, np.where(self.valid, length - _HEAD, 0)
        e["size"], e["clen"], e["records"] = size, clen, csize
        e["magic"], e["flg"], e["bd"] = int.from_bytes(mr.LZ4_MAGIC, "little"), _LZ4_FLG, _LZ4_BD
        e["content"], e["word"] = size, self.word
        b = e.view(np.uint8).reshape(k, dtype.itemsize)
        b[:, _CHUNK_FIXED : width - 8] = np.frombuffer(compression.encode(), np.uint8)
        self.positions = np.r_[0:9, 25:33, 37:width, width : width + 19, 33:37]
        """The bytes of a chunk record :attr:`head`, :attr:`lz4` and its CRC are taken from."""
        self.must = 9 + 8 + width - 37
        self.head = b[:, self.positions[: self.must]]
        self.lz4 = b[:, width : width + 19]
        t = np.zeros(k, _TAIL)
        t["op"], t["length"] = mr.OP_MESSAGE_INDEX, MESSAGE_INDEX_OF_ONE - _HEAD
        t["cid"], t["nbytes"] = table["cid"], 16
        self.tail = t.view(np.uint8).reshape(k, _TAIL.itemsize)[:, 4:]
        self.compression = compression


_TAIL_POSITIONS = np.r_[4:19, 0:4]
"""A chunk's bytes from its last 4 (the LZ4 end mark) through the message index record's
header, in the order :class:`Expected` compares them: the message index's 15, then the mark."""


def read_block_chunks(src: mr.PreadFile, group: Group, compression: str,
                      kinds: dict[int, BlockKind], out: dict[int, dict[str, np.ndarray]],
                      bufs: Buffers, check_crc: bool = True,
                      spans: list[tuple[int, int, int, bool]] | None = None,
                      expect: Expected | None = None, by_imucal: bool = False
                      ) -> list[int] | None:
    """Read the chunks of ``group`` (consecutive in the file, each followed by its message
    index, of one ``compression``) into ``out`` (channel id → the output fields, each chunk's
    ``n`` rows from its ``start``); returns each chunk's message sequence number, or None when
    any of them is not as the index says, or does not decompress, or fails its CRC (then the
    rows of this group are to be ignored). ``spans`` gets, per channel, (its id, the group's
    first row, the row after its last, whether the device counter steps only forward in
    them: :func:`model.counter_steps_forward`, checked here on the worker thread).
    ``expect``: the table's :class:`Expected` (``group.at`` the group's first row in it), made
    here for the group without one. ``by_imucal``: the file's header names imucal, whose writer
    always computes the CRC, so a CRC of 0 (MCAP's "not computed") is checked too."""
    t = group.rows
    if expect is None or expect.compression != compression:
        expect, a, b = Expected(t, compression), 0, len(t)
    else:
        a, b = group.at, group.at + len(t)
    first = int(t["offset"][0])
    raw = bufs.read(src, first, int(t["mi_offset"][-1] + t["mi_length"][-1]) - first)
    rel, length, size, csize, cid = (t["offset"] - first, t["length"], t["uncompressed"],
                                     t["compressed"], t["cid"])
    width = _CHUNK_FIXED + len(compression) + 8
    m = expect.must
    head = raw[rel[:, None] + expect.positions]
    tail = raw[(rel + length - 4)[:, None] + _TAIL_POSITIONS]
    if not (expect.valid[a:b].all() and np.array_equal(head[:, :m], expect.head[a:b])
            and np.array_equal(tail[:, :15], expect.tail[a:b])):
        return None
    decoder = bufs.decoder if compression == "lz4" else None
    if decoder is not None:  # one-block frames as imucal writes them: the decoder called directly
        frames, want = head[:, m : m + 19], expect.lz4[a:b]
        if not (expect.one[a:b].all() and np.array_equal(frames[:, :14], want[:, :14])
                and np.array_equal(frames[:, 15:], want[:, 15:]) and not tail[:, 15:].any()
                and _frame_headers_ok(frames, size)):
            decoder = None
    crcs = np.ascontiguousarray(head[:, m + 19 :]).view("<u4")[:, 0].tolist()
    words, at = expect.word[a:b].tolist(), (rel + width).tolist()
    sizes, packed = size.tolist(), csize.tolist()
    seqs: list[int] = [0] * len(t)
    done: dict[int, list[tuple[int, int, bool]]] = {}  # channel -> (first row, end, forward)
    base = raw.ctypes.data
    source, dest = bufs.source, bufs.dest
    for run in _runs(cid, group.n, size, group.start):
        i0 = run[0]
        stride = slot_stride(sizes[i0])
        slots = bufs.slot_buffer(stride, len(run))
        to = slots.ctypes.data
        for j, i in enumerate(run):
            slot = slots[j * stride : j * stride + sizes[i]]
            if decoder is not None:
                source.value, dest.value = base + at[i] + 19, to + j * stride
                if decoder(source, dest, words[i], sizes[i]) != sizes[i]:
                    return None
            else:
                try:
                    got = mr.decompress_into(raw[at[i] : at[i] + packed[i]], compression,
                                             sizes[i], slot)
                except Exception:  # noqa: BLE001 - damage of any kind: the general path names it
                    return None
                if got.ctypes.data != slot.ctypes.data:
                    slot[:] = got
            if check_crc and (crcs[i] or by_imucal) and mr.crc32(slot) != crcs[i]:
                return None
        c0 = int(cid[i0])
        n0, start0 = int(group.n[i0]), int(group.start[i0])
        rec = slots.view(chunk_dtype(kinds[c0].fields, n0, stride))
        forward = _decode_run(rec, kinds[c0], c0, n0, sizes[i0], start0, out[c0])
        if forward is None:
            return None
        done.setdefault(c0, []).append((start0, start0 + len(run) * n0, forward))
        for j, seq in enumerate(rec["sequence"].tolist()):
            seqs[run[j]] = seq
    if spans is not None:
        for c, runs in done.items():
            spans.append((c, *_runs_forward(runs, out[c]["counter"])))
    return seqs


def _runs_forward(runs: list[tuple[int, int, bool]], counter: np.ndarray
                  ) -> tuple[int, int, bool]:
    """(first row, end, whether the device counter steps only forward in them) of one
    channel's decoded runs of a group ((first row, end, whether it steps only forward within
    the run) each): forward when every run is and so is each step from one run into the next,
    its rows following each other; not forward when they leave rows between them (the main
    thread's :func:`reader._spans_forward` then reads no span as covering them)."""
    runs = sorted(runs)
    lo, hi = runs[0][0], runs[-1][1]
    forward = all(r[2] for r in runs) and all(a[1] == b[0] for a, b in zip(runs[:-1], runs[1:],
                                                                           strict=True))
    if forward and len(runs) > 1:
        at = np.array([r[0] for r in runs[1:]], np.int64)
        forward = bool(np.all(counter[at] - counter[at - 1] - np.uint32(1) < _FORWARD))
    return lo, hi, forward


_FORWARD = np.uint32((1 << 31) - 1)
"""A forward step of the uint32 counter less one, modulo 2³², is below this
(:func:`model.counter_steps_forward`)."""


_HEADER_CHECKSUMS: dict[int, int] = {}
"""The header checksum byte of the LZ4 frame of each content size met (the header's other
bytes being imucal's): checked once by the LZ4 library (:func:`records.lz4_frame_check`)."""


def _frame_headers_ok(frames: np.ndarray, size: np.ndarray) -> bool:
    """Whether every LZ4 frame header (rows of ``frames``, from the magic; FLG, BD and the
    content size already checked) passes its checksum: the same bytes for one content size,
    so each size's is checked once."""
    hc = frames[:, 14]
    for s in set(size.tolist()):
        want = _HEADER_CHECKSUMS.get(s)
        if want is None:
            head = frames[int(np.argmax(size == s)), :15].tobytes()
            try:
                mr.lz4_frame_check(head, s)
            except ValueError:
                return False
            want = _HEADER_CHECKSUMS[s] = head[14]
        if not np.all(hc[size == s] == want):
            return False
    return True


def _runs(cid: np.ndarray, n: np.ndarray, size: np.ndarray, start: np.ndarray
          ) -> list[list[int]]:
    """The chunks (indexes) in runs of one channel's chunks of one size whose output rows follow
    each other (another channel's chunks may lie between): each run is decompressed into one
    buffer of equal slots and decoded at once."""
    runs: list[list[int]] = []
    last: dict[int, tuple[list[int], int, int, int]] = {}  # channel -> (run, n, size, next row)
    for i, (c, k, b, a) in enumerate(zip(cid.tolist(), n.tolist(), size.tolist(), start.tolist(),
                                         strict=True)):
        run = last.get(c)
        if run is not None and run[1:] == (k, b, a):
            run[0].append(i)
        else:
            runs.append([i])
            run = (runs[-1], k, b, a)
        last[c] = (run[0], k, b, a + k)
    return runs


def _decode_run(rec: np.ndarray, kind: BlockKind, cid: int, n: int, size: int, start: int,
                dest: dict[str, np.ndarray]) -> bool | None:
    """Check ``rec`` (chunks of channel ``cid``, ``size`` bytes and ``n`` samples each, their
    output rows consecutive from ``start``) and copy every field into ``dest``; None when a
    record is not the block message the index says (nothing copied then), else whether the
    device counter of these rows steps only forward (:func:`model.counter_steps_forward`)."""
    k = len(rec)
    ok = (rec["opcode"] == mr.OP_MESSAGE) & (rec["length"] == size - _HEAD)
    ok &= (rec["channel_id"] == cid) & (rec["encap"] == ss.CDR_LE_HEADER)
    for name, dt in kind.fields:
        if ss.is_sequence(dt):
            ok &= rec["n_" + name] == n * ss.sequence_width(dt)
    if not ok.all():
        return None
    a, b = start, start + k * n

    def rows(name: str, *shape: int) -> np.ndarray:
        return dest[name][a:b].reshape(k, n, *shape)

    if kind.revision == 3:  # bases plus offsets, and the counts of each chunk in one copy
        counter = rows("counter")
        np.add(rec["counter_offset"], rec["counter_base"][:, None], out=counter,
               casting="unsafe")  # uint32: modulo 2**32
        forward = _offsets_forward(rec["counter_offset"], counter)  # (the offsets in cache)
        for name, base, off in (("device_time_us", "device_time_base_us", "device_time_offset_us"),
                                ("log_time", "log_time_base_ns", "log_time_offset_ns")):
            np.add(rec[off], rec[base][:, None], out=rows(name))
        rows("raw", 7)[...] = rec["counts"]
        return forward
    rows("counter")[...] = rec["counter"]
    if kind.truth:
        q, omega = rows("q", 4), rows("omega", 3)
        for j, name in enumerate(("qw", "qx", "qy", "qz")):
            q[:, :, j] = rec[name]
        for j, name in enumerate(("wx", "wy", "wz")):
            omega[:, :, j] = rec[name]
        rows("log_time")[...] = rec["log_time"][:, None]
        return counter_steps_forward(dest["counter"][a:b])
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
    return counter_steps_forward(dest["counter"][a:b])


def _offsets_forward(offsets: np.ndarray, counter: np.ndarray) -> bool:
    """Whether the counter of a run of revision-3 chunks (``counter``: its k × n rows, each
    chunk's base plus its uint16 ``offsets``) steps only forward, as
    :func:`model.counter_steps_forward` of its rows says, from the offsets (2 bytes a sample,
    in the slots just decoded, instead of passes over the 4-byte counter): a step within a
    chunk is the offsets' difference (under 2¹⁶ either way, so forward — 1 to 2³¹ − 1 modulo
    2³² — exactly when the offset grows), and the steps from one chunk into the next are those
    of the counter itself."""
    if offsets.shape[1] > 1 and bool(np.less_equal(offsets[:, 1:], offsets[:, :-1]).any()):
        return False
    steps = counter[1:, 0] - counter[:-1, -1] - np.uint32(1)  # uint32: modulo 2**32
    return bool(np.all(steps < _FORWARD))
