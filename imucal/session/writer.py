"""Write sessions as MCAP files: fixed-size records built as numpy arrays, one channel per chunk.

The writer can be fed incrementally (live capture) and flushed at any time; everything flushed
survives a crash, because every chunk is complete on disk before the next one starts, and the
configuration is written at the start of the file.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from imucal import __version__
from imucal.session import integrity
from imucal.session import records as mr
from imucal.session import schema as ss
from imucal.session.model import HOST_STAMPED, Pose, SensorConfig

SAMPLE_CHANNEL = 1
TRUTH_CHANNEL = 2
POSE_CHANNEL = 3
ROS_IMU_CHANNEL = 4
DEFAULT_CHUNK_SAMPLES = 16384
"""The most samples in one chunk, and the size of every LZ4 chunk: a flipped bit in one costs
the messages of one 64 KB LZ4 block (about 1070 samples), not the chunk, because every block
carries its own checksum and the reader keeps the messages of the sound ones
(docs/session-format.md, "Layout and robustness"); the reader's cost per chunk is then paid
for 16384 samples at once."""
DEFAULT_CHUNK_S = 1.0
"""Uncompressed and zstd chunks, which have no checksum of their own smaller than the chunk,
hold about this much recording at the nominal rate (as a capture's one-second flushes make
them), but at least :data:`MIN_CHUNK_SAMPLES`: a flipped bit fails one chunk's CRC, so it costs
a chunk, not the recording."""
MIN_CHUNK_SAMPLES = 2048
"""Each chunk costs the reader a few numpy calls and GIL hand-offs between its threads: loading
bench/bench_store.py's 4 M samples at 1 kHz took 4.6x as long in 1000-sample chunks as in
16384-sample ones, and in 2048-sample ones 4x, 2.2-2.6x since the reader hands consecutive small
chunks to one worker task (best of interleaved loads, load average 2), so a chunk is never
shorter than this. Raising it trades damage for load time."""


def chunk_samples_for(rate_hz: float, compression: str = "lz4", layout: str = "samples") -> int:
    """Samples per chunk: :data:`DEFAULT_CHUNK_SAMPLES` for per-sample LZ4 chunks (damage
    costs a 64 KB block); else — the block layout, whatever its codec, and other codecs — about
    :data:`DEFAULT_CHUNK_S` at the nominal rate, between :data:`MIN_CHUNK_SAMPLES` and
    :data:`DEFAULT_CHUNK_SAMPLES` (damage costs the chunk)."""
    if compression == "lz4" and layout != "blocks":
        return DEFAULT_CHUNK_SAMPLES
    try:
        n = round(float(rate_hz) * DEFAULT_CHUNK_S)
    except (TypeError, ValueError, OverflowError):
        return DEFAULT_CHUNK_SAMPLES
    return int(min(DEFAULT_CHUNK_SAMPLES, max(MIN_CHUNK_SAMPLES, n)))


DEFAULT_COMPRESSION = "lz4"
"""The per-sample layout's codec (its LZ4 blocks, each checked alone, bound what damage costs)."""
LAYOUTS = ("samples", "blocks")
"""How samples are stored: one message per sample (``samples``: /imu/raw, /imucal/truth) or
one message per chunk holding each field as an array (``blocks``: /imu/raw_block,
/imucal/truth_block); docs/session-format.md, "The block layout"."""
DEFAULT_LAYOUT = "blocks"
BLOCK_COMPRESSION = "lz4"
"""The block layout's codec: LZ4 decodes at about 3 GB/s where zstd decodes at 0.9, for a file of
0.68x the decoded arrays on bench/bench_store.py's static session (0.72–0.76x on moving and
100–200 Hz data, where zstd-1 keeps 0.62–0.66x): docs/session-format.md, "The block layout"."""

_SAMPLE_COLUMNS = np.dtype([("device_time_us", "<u8"), ("log_time", "<u8"), ("counter", "<u4"),
                            ("raw", "<i2", (7,))])
"""A block's samples while they wait for their chunk (one row per sample)."""
_TRUTH_COLUMNS = np.dtype([("q", "<f8", (4,)), ("omega", "<f8", (3,)), ("counter", "<u4"),
                           ("log_time", "<u8")])


SAMPLE_BLOCK_REVISION = 3
"""The sample block the writer writes: 3 (``Mpu6050RawBlock3``, times and counter as a base
plus offsets, the counts row by row); 2 (``Mpu6050RawBlock2``, times as a base plus uint32
offsets, each count its own array) and 1 (``Mpu6050RawBlock``, whole uint64 times) only for the
tests that keep the reader reading the files written before (docs/session-format.md, "The block
layout")."""
_SAMPLE_BLOCK_SCHEMAS = {3: (ss.SAMPLE_BLOCK3_SCHEMA, ss.SAMPLE_BLOCK3_MSGDEF),
                         2: (ss.SAMPLE_BLOCK2_SCHEMA, ss.SAMPLE_BLOCK2_MSGDEF),
                         1: (ss.SAMPLE_BLOCK_SCHEMA, ss.SAMPLE_BLOCK_MSGDEF)}


def _block_length(rows: np.ndarray, revision: int = 3) -> int:
    """How many of ``rows`` (samples waiting, at least one) one revision-2 or -3 block holds:
    up to the first sample whose device time or log time is before the first sample's, or more
    than :data:`~imucal.session.schema.OFFSET_LIMIT` (µs, ns) after it, and in revision 3 also
    whose counter, less the first sample's (modulo 2³²), exceeds
    :data:`~imucal.session.schema.COUNTER_OFFSET_LIMIT` (docs/session-format.md, "The block
    layout")."""
    bad = np.zeros(len(rows), bool)
    for name in ("device_time_us", "log_time"):
        t = rows[name]
        bad |= (t < t[0]) | (t - t[0] > ss.OFFSET_LIMIT)
    if revision >= 3:
        c = rows["counter"]
        bad |= (c - c[0]) > ss.COUNTER_OFFSET_LIMIT  # uint32: modulo 2**32
    return int(np.argmax(bad)) if bad.any() else len(rows)


def _rows(dtype: np.dtype, s: slice, **fields: np.ndarray) -> np.ndarray:
    """Rows ``s`` of the given arrays as one array of ``dtype`` (a block's samples waiting)."""
    rows = np.empty(s.stop - s.start, dtype)
    for name, values in fields.items():
        rows[name] = values[s]
    return rows


def default_compression(layout: str) -> str:
    """The codec a layout is written with unless another is asked for."""
    return BLOCK_COMPRESSION if layout == "blocks" else DEFAULT_COMPRESSION


class SessionWriter:
    """Writes one session file.

    ``layout`` is "blocks" (the default: one message per chunk, each field an array, a file
    about half the decoded arrays) or "samples" (one message per sample, as sessions were
    written before); docs/session-format.md. ``compression`` is "lz4", "zstd" or "" (none); by
    default lz4 for both layouts (:data:`BLOCK_COMPRESSION`, :data:`DEFAULT_COMPRESSION`).
    ``chunk_samples`` bounds a chunk; by default (:func:`chunk_samples_for`) a per-sample LZ4
    chunk holds 16384 samples of 64 KB blocks that each carry a checksum, so damage costs a
    block (about 1070 samples), and other chunks about a second at the configuration's
    nominal rate (damage costs the chunk).
    ``ros_imu`` also writes every sample as a standard ``sensor_msgs/msg/Imu`` in SI on
    ``/imu/data`` (nominal sensitivities, sensor frame), for ROS tools (docs/session-format.md).
    Use as a context manager, or call :meth:`close`.

    The file is held under an exclusive lock (``flock``) while it is written, so two writers
    never interleave in one file; ``exclusive`` also refuses a file that already exists (a
    capture never replaces a recording). The summary carries its CRC in the footer, so a reader
    can tell a damaged summary from a sound one.
    """

    def __init__(
        self,
        path: str | Path,
        config: SensorConfig,
        *,
        truth_params: dict | None = None,
        with_truth: bool = False,
        ros_imu: bool = False,
        compression: str | None = None,
        chunk_samples: int | None = None,
        exclusive: bool = False,
        layout: str | None = None,
    ) -> None:
        self.layout = DEFAULT_LAYOUT if layout is None else layout
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown session layout {layout!r}")
        if compression is None:
            compression = default_compression(self.layout)
        self.blocks = self.layout == "blocks"
        self.path = Path(path)
        self.compression = compression
        self.chunk_samples = int(chunk_samples_for(config.rate_hz, compression, self.layout)
                                 if chunk_samples is None else chunk_samples)
        self._scales = (config.accel_scale, config.gyro_scale)  # a bad config fails before
        self._f, self._regular = _open_locked(self.path, exclusive)  # the file is touched
        self._pos = 0
        self._data_crc: int | None = 0
        """Running CRC-32 of the data section (every byte before the data-end record, the MCAP
        ``data_section_crc``), None once it is written."""
        self._crc: int | None = None
        """Running CRC-32 of the summary section while it is written."""
        self._chunk_indexes: list[bytes] = []
        self._metadata_index: list[bytes] = []
        self._first_counter_written = False
        self._counts: dict[int, int] = {}
        self._samples_written: dict[int, int] = {}
        """Samples written per block channel: a block message's sequence number is its first
        sample's index (docs/session-format.md)."""
        self._times: list[int | None] = [None, None]
        self._pending: dict[int, list[np.ndarray]] = {SAMPLE_CHANNEL: [], TRUTH_CHANNEL: [],
                                                      ROS_IMU_CHANNEL: []}
        self._pending_n = {SAMPLE_CHANNEL: 0, TRUTH_CHANNEL: 0, ROS_IMU_CHANNEL: 0}
        self._pending_poses: list[bytes] = []
        self._pose_times: list[int] = []
        self._closed = False
        self._reserved = False

        self._revision = SAMPLE_BLOCK_REVISION
        sample = ((*_SAMPLE_BLOCK_SCHEMAS[self._revision], ss.SAMPLE_BLOCK_TOPIC)
                  if self.blocks else (ss.SAMPLE_SCHEMA, ss.SAMPLE_MSGDEF, ss.SAMPLE_TOPIC))
        truth = ((ss.TRUTH_BLOCK_SCHEMA, ss.TRUTH_BLOCK_MSGDEF, ss.TRUTH_BLOCK_TOPIC)
                 if self.blocks else (ss.TRUTH_SCHEMA, ss.TRUTH_MSGDEF, ss.TRUTH_TOPIC))
        self._schemas = [
            mr.schema(1, sample[0], "ros2msg", sample[1].encode()),
            mr.schema(3, ss.POSE_SCHEMA, "ros2msg", ss.POSE_MSGDEF.encode()),
        ]
        self._channels = [
            mr.channel(SAMPLE_CHANNEL, 1, sample[2], "cdr"),
            mr.channel(POSE_CHANNEL, 3, ss.POSE_TOPIC, "cdr"),
        ]
        if with_truth:
            self._schemas.append(mr.schema(2, truth[0], "ros2msg", truth[1].encode()))
            self._channels.append(mr.channel(TRUTH_CHANNEL, 2, truth[2], "cdr"))
        self._with_truth = with_truth
        if ros_imu:
            self._schemas.append(mr.schema(4, ss.ROS_IMU_SCHEMA, "ros2msg",
                                           ss.ROS_IMU_MSGDEF.encode()))
            self._channels.append(mr.channel(ROS_IMU_CHANNEL, 4, ss.ROS_IMU_TOPIC, "cdr"))
        self._ros_imu = ros_imu
        self._ros_samples: list[tuple[np.ndarray, ...]] = []
        """With ``ros_imu``: (raw, counter, device time, log time) of every sample written, for
        /imu/data at :meth:`close` (its stamps are the whole recording's fitted instants)."""
        self._host_stamped = config.source == HOST_STAMPED

        self._write(mr.MAGIC + mr.header(ss.PROFILE,
                                         f"imucal {__version__}; {integrity.SEALED_WRITER}"))
        for rec in self._schemas + self._channels:
            self._write(rec)
        self._write_metadata(ss.CONFIG_METADATA, config.to_metadata())
        if truth_params is not None:
            values = {k: json.dumps(v) for k, v in truth_params.items()}
            self._write_metadata(ss.TRUTH_METADATA, values)
        self._f.flush()

    # ------------------------------------------------------------------ public API
    def write_samples(
        self,
        raw: np.ndarray,
        counter: np.ndarray,
        device_time_us: np.ndarray,
        log_time_ns: np.ndarray,
    ) -> None:
        """Append samples: ``raw`` N×7 int16 (accel xyz, temperature, gyro xyz counts),
        device ``counter`` (uint32), device time (µs), host log time (ns since the epoch)."""
        if not self._first_counter_written and len(counter):
            self._write_first_counter(int(counter[0]))
            self._first_counter_written = True
        for s in self._pieces(SAMPLE_CHANNEL, len(raw)):
            if self.blocks:
                self._queue(SAMPLE_CHANNEL, _rows(_SAMPLE_COLUMNS, s, device_time_us=device_time_us,
                                                  log_time=log_time_ns, counter=counter, raw=raw))
                continue
            rec = np.empty(s.stop - s.start, ss.SAMPLE_RECORD)
            self._fill_header(rec, SAMPLE_CHANNEL, log_time_ns[s])
            p = rec["payload"]
            p["encap"] = ss.CDR_LE_HEADER
            p["device_time_us"] = device_time_us[s]
            p["counter"] = counter[s]
            p["raw"] = raw[s]
            self._queue(SAMPLE_CHANNEL, rec)
        if self._ros_imu and len(raw):
            self._ros_samples.append((np.array(raw, np.int16), np.array(counter, np.uint32),
                                      np.array(device_time_us, np.uint64),
                                      np.array(log_time_ns, np.uint64)))

    def _write_ros_imu(self) -> None:
        """/imu/data for every sample written, at the end of the recording: its stamps are the
        sample instants fitted over the whole recording (:func:`ros_imu_stamps`), its MCAP log
        times the samples' (the arrival)."""
        parts, self._ros_samples = self._ros_samples, []
        if not parts:
            return
        raw, counter, dev, log = (np.concatenate([p[i] for p in parts]) for i in range(4))
        del parts
        stamps = ros_imu_stamps(counter, dev, log, self._host_stamped)
        for s in self._pieces(ROS_IMU_CHANNEL, len(raw)):
            self._queue(ROS_IMU_CHANNEL, self._ros_imu_records(raw[s], log[s], stamps[s]))

    def _ros_imu_records(self, raw: np.ndarray, log_time_ns: np.ndarray,
                         stamp_ns: np.ndarray) -> np.ndarray:
        """/imu/data: the samples in SI at the nominal sensitivities, ``header.stamp`` the
        fitted instant ``stamp_ns``, the MCAP log time the arrival; orientation unknown
        (covariance[0] = −1, REP 145), other covariances unknown (0)."""
        rec = np.zeros(len(raw), ss.ROS_IMU_RECORD)
        self._fill_header(rec, ROS_IMU_CHANNEL, log_time_ns)
        p = rec["payload"]
        p["encap"] = ss.CDR_LE_HEADER
        t = np.asarray(stamp_ns, dtype=np.uint64)
        p["sec"] = (t // 1_000_000_000).astype(np.int64)
        p["nanosec"] = t % 1_000_000_000
        p["frame_id_len"] = len(ss.ROS_IMU_FRAME_ID) + 1
        p["frame_id"] = ss.ROS_IMU_FRAME_ID.encode()
        p["orientation"][:, 3] = 1.0
        p["orientation_covariance"][:, 0] = -1.0
        a_scale, g_scale = self._scales
        p["angular_velocity"] = raw[:, 4:7] * g_scale
        p["linear_acceleration"] = raw[:, 0:3] * a_scale
        return rec

    def write_truth(
        self, counter: np.ndarray, q: np.ndarray, omega: np.ndarray, log_time_ns: np.ndarray
    ) -> None:
        """Append ground truth: attitude ``q`` (N×4, scalar first), body rate ``omega`` (N×3)."""
        if not self._with_truth:
            raise RuntimeError("SessionWriter was created without with_truth=True")
        for s in self._pieces(TRUTH_CHANNEL, len(q)):
            if self.blocks:
                self._queue(TRUTH_CHANNEL, _rows(_TRUTH_COLUMNS, s, q=q, omega=omega,
                                                 counter=counter, log_time=log_time_ns))
                continue
            rec = np.empty(s.stop - s.start, ss.TRUTH_RECORD)
            self._fill_header(rec, TRUTH_CHANNEL, log_time_ns[s])
            p = rec["payload"]
            p["encap"] = ss.CDR_LE_HEADER
            p["q"] = q[s]
            p["omega"] = omega[s]
            p["counter"] = counter[s]
            self._queue(TRUTH_CHANNEL, rec)

    def write_pose(self, pose: Pose, log_time_ns: int) -> None:
        """Append a pose annotation (a CDR imucal_msgs/msg/Pose message on the pose channel)."""
        data = ss.encode_pose(pose.start_counter, pose.stop_counter, pose.pose, pose.label,
                              pose.expected_up)
        seq = self._counts.get(POSE_CHANNEL, 0)
        head = struct.pack("<BQHIQQ", mr.OP_MESSAGE, mr.MESSAGE_BODY_HEADER_SIZE + len(data),
                           POSE_CHANNEL, seq, log_time_ns, log_time_ns)
        self._pending_poses.append(head + data)
        self._pose_times.append(int(log_time_ns))
        self._counts[POSE_CHANNEL] = seq + 1

    def _write_first_counter(self, counter: int) -> None:
        """The ``imucal.counter`` record, before the first chunk: the first sample's device
        counter, what tells a lost first chunk's dropouts (docs/session-format.md)."""
        self._write_metadata(ss.COUNTER_METADATA, {"first": str(counter)})

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a metadata record (string → string), e.g. where imported samples came from."""
        self._write_metadata(name, {str(k): str(v) for k, v in values.items()})

    def flush(self, sync: bool = False) -> None:
        """Write everything buffered as complete chunks, and hand it to the OS (``sync``: to disk)."""
        for ch in (SAMPLE_CHANNEL, TRUTH_CHANNEL, ROS_IMU_CHANNEL):
            self._emit(ch, force=True)
        if self._pending_poses:
            data = b"".join(self._pending_poses)
            sizes = np.array([len(r) for r in self._pending_poses], np.int64)
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            self._write_chunk(data, min(self._pose_times), max(self._pose_times), POSE_CHANNEL,
                              np.array(self._pose_times, np.uint64), offsets)
            self._pending_poses.clear()
            self._pose_times.clear()
        self._f.flush()
        if sync and self._regular:  # a pipe has nothing to sync (and refuses fsync)
            os.fsync(self._f.fileno())

    def reserve(self, nbytes: int) -> bool | None:
        """Hold ``nbytes`` of disk space past the end of what is written (Linux ``fallocate``
        with FALLOC_FL_KEEP_SIZE: the file's size is unchanged, its writes use the space, and
        :meth:`close` gives back what is left), so that a recording that finds the disk full
        can still write its summary (a capture, session 12 T12-3). True: held; False: the disk
        has not that room (ENOSPC, EDQUOT); None: not possible here (a pipe, a file system or
        system without it, a writer that writes /imu/data at the close)."""
        import errno

        if not self._regular or self._ros_imu or self._closed:
            return None
        fallocate = _fallocate()
        if fallocate is None:
            return None
        import ctypes

        self._f.flush()
        if fallocate(self._f.fileno(), _FALLOC_FL_KEEP_SIZE, self._pos, int(nbytes)) == 0:
            self._reserved = True
            return True
        err = ctypes.get_errno()
        return False if err in (errno.ENOSPC, errno.EDQUOT) else None

    @property
    def written_bytes(self) -> int:
        """Bytes written to the file so far (its size once flushed)."""
        return self._pos

    def pending_bytes(self) -> int:
        """Bytes of the records buffered for the next chunks (before compression)."""
        return sum(int(a.nbytes) for recs in self._pending.values() for a in recs)

    def summary_bytes(self) -> int:
        """About how many bytes :meth:`close` writes after what is flushed (a bound)."""
        return (sum(len(r) for r in self._schemas + self._channels)
                + sum(len(r) for r in self._chunk_indexes + self._metadata_index)
                + 128 * (len(self._chunk_indexes) + 8) + 4096)

    def close(self) -> None:
        """Flush, then write the summary section and footer that make the file indexed."""
        if self._closed:
            return
        self._write_ros_imu()
        self.flush()
        data_crc, self._data_crc = self._data_crc or 0, None
        self._write(mr.data_end(data_crc))  # the CRC of everything before it (the MCAP spec)
        summary_start = self._pos
        self._crc = 0
        groups: list[tuple[int, list[bytes]]] = [
            (mr.OP_SCHEMA, self._schemas),
            (mr.OP_CHANNEL, self._channels),
            (mr.OP_STATISTICS, [self._statistics()]),
            (mr.OP_CHUNK_INDEX, self._chunk_indexes),
            (mr.OP_METADATA_INDEX, self._metadata_index),
        ]
        offsets = []
        for op, recs in groups:
            if not recs:
                continue
            start = self._pos
            for r in recs:
                self._write(r)
            offsets.append(mr.summary_offset(op, start, self._pos - start))
        offset_start = self._pos
        for r in offsets:
            self._write(r)
        # the footer's CRC covers the summary, the summary offsets and the footer up to it
        head = mr.footer(summary_start, offset_start, 0)[:-4]
        crc = zlib.crc32(head, self._crc)
        self._crc = None
        self._write(mr.footer(summary_start, offset_start, crc) + mr.MAGIC)
        if self._reserved:  # the space held past the end (:meth:`reserve`) given back
            self._f.flush()
            os.ftruncate(self._f.fileno(), self._pos)
        self._f.close()
        self._closed = True

    def abort(self) -> None:
        """Close the file without a summary (as a crash would leave it); for tests and repair."""
        if not self._closed:
            self._f.close()
            self._closed = True

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _write(self, data: bytes) -> None:
        self._f.write(data)
        self._pos += len(data)
        if self._data_crc is not None:
            self._data_crc = mr.crc32_update(data, self._data_crc)
        if self._crc is not None:
            self._crc = zlib.crc32(data, self._crc)

    def _write_metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record, sealed with its own checksum (:func:`integrity.seal`)."""
        rec = mr.metadata(name, integrity.seal(name, values))
        self._metadata_index.append(mr.metadata_index(self._pos, len(rec), name))
        self._write(rec)

    def _fill_header(self, rec: np.ndarray, channel: int, log_time_ns: np.ndarray) -> None:
        seq0 = self._counts.get(channel, 0)
        n = len(rec)
        rec["opcode"] = mr.OP_MESSAGE
        rec["length"] = rec.dtype.itemsize - mr.RECORD_HEADER_SIZE
        rec["channel_id"] = channel
        rec["sequence"] = np.arange(seq0, seq0 + n, dtype=np.uint64).astype(np.uint32)
        rec["log_time"] = log_time_ns
        rec["publish_time"] = log_time_ns
        self._counts[channel] = seq0 + n

    def _pieces(self, channel: int, n: int) -> Iterator[slice]:
        """Slices of ``n`` new records cut where the channel's chunks end: the records are built
        a chunk at a time, in memory the allocator reuses, instead of all at once (a million
        samples at once meant 61 MB of fresh pages, and 300 MB with ``ros_imu``)."""
        start, size = 0, self.chunk_samples - self._pending_n[channel]
        while start < n:
            yield slice(start, min(n, start + size))
            start += size
            size = self.chunk_samples

    def _queue(self, channel: int, rec: np.ndarray) -> None:
        self._pending[channel].append(rec)
        self._pending_n[channel] += len(rec)
        if self._pending_n[channel] >= self.chunk_samples:
            self._emit(channel, force=False)

    def _emit(self, channel: int, force: bool) -> None:
        pending = self._pending[channel]
        if not pending:
            return
        rec = pending[0] if len(pending) == 1 else np.concatenate(pending)
        pending.clear()
        n = len(rec)
        if rec.dtype == _SAMPLE_COLUMNS and self._revision >= 2:
            # blocks end where a time offset would not fit
            i = 0
            while i < n:
                part = rec[i : i + self.chunk_samples]
                k = _block_length(part, self._revision)
                if k == len(part) < self.chunk_samples and not force:
                    break  # the block may go on: wait for more samples
                self._write_block(channel, part[:k])
                i += k
            rest = rec[i:]
            self._pending_n[channel] = len(rest)
            if len(rest):
                pending.append(rest)
            return
        full = n - n % self.chunk_samples if not force else n
        for i in range(0, full, self.chunk_samples):
            part = rec[i : i + self.chunk_samples]
            if rec.dtype in (_SAMPLE_COLUMNS, _TRUTH_COLUMNS):
                self._write_block(channel, part)
                continue
            lt = part["log_time"]
            self._write_chunk(part.view(np.uint8), int(lt.min()), int(lt.max()), channel, lt,
                              np.arange(len(part), dtype=np.uint64) * rec.dtype.itemsize)
        rest = rec[full:]
        self._pending_n[channel] = len(rest)
        if len(rest):
            pending.append(rest)

    def _write_block(self, channel: int, rows: np.ndarray) -> None:
        """One block message of ``rows`` (one per sample) in a chunk of its own; its log time
        is its first sample's, its sequence number its first sample's index on the channel."""
        if rows.dtype == _SAMPLE_COLUMNS and self._revision == 1:
            fields = ss.SAMPLE_BLOCK_FIELDS
            columns = {"device_time_us": rows["device_time_us"], "log_time_ns": rows["log_time"],
                       "counter": rows["counter"]}
            raw = rows["raw"]
            columns.update({name: raw[:, j] for j, name in enumerate(ss.RAW_COLUMNS)})
        elif rows.dtype == _SAMPLE_COLUMNS and self._revision == 3:
            fields = ss.SAMPLE_BLOCK3_FIELDS
            dev, log, counter = rows["device_time_us"], rows["log_time"], rows["counter"]
            columns = {"device_time_base_us": dev[0], "log_time_base_ns": log[0],
                       "counter_base": counter[0], "device_time_offset_us": dev - dev[0],
                       "log_time_offset_ns": log - log[0],
                       "counter_offset": counter - counter[0],  # uint32: modulo 2**32
                       "counts": rows["raw"]}
        elif rows.dtype == _SAMPLE_COLUMNS:
            fields = ss.SAMPLE_BLOCK2_FIELDS
            dev, log = rows["device_time_us"], rows["log_time"]
            columns = {"device_time_base_us": dev[0], "log_time_base_ns": log[0],
                       "device_time_offset_us": dev - dev[0],
                       "log_time_offset_ns": log - log[0], "counter": rows["counter"]}
            raw = rows["raw"]
            columns.update({name: raw[:, j] for j, name in enumerate(ss.RAW_COLUMNS)})
        else:
            fields = ss.TRUTH_BLOCK_FIELDS
            q, omega = rows["q"], rows["omega"]
            columns = {"qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
                       "wx": omega[:, 0], "wy": omega[:, 1], "wz": omega[:, 2],
                       "counter": rows["counter"]}
        payload = ss.encode_block(fields, columns)
        t = int(rows["log_time"][0])
        first = self._samples_written.get(channel, 0)
        self._samples_written[channel] = first + len(rows)
        seq = self._counts.get(channel, 0)
        self._counts[channel] = seq + 1
        head = struct.pack("<BQHIQQ", mr.OP_MESSAGE, mr.MESSAGE_BODY_HEADER_SIZE + len(payload),
                           channel, first & 0xFFFFFFFF, t, t)
        self._write_chunk(head + payload, t, t, channel, np.array([t], np.uint64),
                          np.zeros(1, np.uint64))

    def _write_chunk(self, data: bytes | np.ndarray, start_ns: int, end_ns: int, channel: int,
                     log_times: np.ndarray, offsets: np.ndarray) -> None:
        """One chunk of one channel's records, then its MessageIndex record (each message's
        log time and offset in the chunk), as indexed readers such as rosbags expect."""
        comp = mr.compress(data, self.compression,
                           mr.BLOCK_ZSTD_LEVEL if self.blocks else None)
        head, _ = mr.chunk(start_ns, end_ns, len(data), mr.crc32(data), self.compression, comp)
        offset = self._pos
        self._write(head)
        self._write(comp)
        chunk_length = self._pos - offset
        index_at = self._pos
        self._write(mr.message_index(channel, log_times, offsets))
        self._chunk_indexes.append(
            mr.chunk_index(start_ns, end_ns, offset, chunk_length, self.compression,
                           len(comp), len(data), {channel: index_at}, self._pos - index_at)
        )
        t0, t1 = self._times
        self._times = [start_ns if t0 is None else min(t0, start_ns),
                       end_ns if t1 is None else max(t1, end_ns)]

    def _statistics(self) -> bytes:
        t0, t1 = self._times
        return mr.statistics(
            sum(self._counts.values()), len(self._schemas), len(self._channels),
            len(self._metadata_index), len(self._chunk_indexes), t0 or 0, t1 or 0,
            {k: v for k, v in sorted(self._counts.items())},
        )


def ros_imu_stamps(counter: np.ndarray, device_time_us: np.ndarray, log_time_ns: np.ndarray,
                   host_stamped: bool = False) -> np.ndarray:
    """The ``header.stamp`` (ns since the epoch, int64) of each sample's /imu/data message
    (docs/session-format.md): the instant imucal fits for its analyses and ``export``'s ``t``
    (the counter against the device clock, each run between the device's restarts on its own:
    ``imucal.io.imu_data.session_timebase``), put on the host's clock under the arrival stamps
    ``log_time_ns`` (:func:`~imucal.algo.timebase.host_instants_ns`, run by run)."""
    from imucal.algo.timebase import fit_runs, host_instants_ns
    from imucal.session.model import continued_counter, run_slices, unwrap_counter
    from imucal.session.reader import _restart_rows

    log = np.asarray(log_time_ns)
    u = unwrap_counter(counter)
    restarts = _restart_rows(u, None if host_stamped else
                             np.asarray(device_time_us).astype(np.int64),
                             log.astype(np.int64), host_clock=host_stamped)
    tb = fit_runs(continued_counter(counter, restarts), device_time_us, log, restarts,
                  host_stamped=host_stamped)
    out = np.empty(len(log), np.int64)
    for run in run_slices(len(log), restarts):
        out[run] = host_instants_ns(tb.t[run], log[run])
    return out


_FALLOC_FL_KEEP_SIZE = 1
_FALLOCATE: list = []


def _fallocate():
    """libc's ``fallocate`` (Linux), through ctypes, or None."""
    if not _FALLOCATE:
        try:
            import ctypes

            f = ctypes.CDLL(None, use_errno=True).fallocate
            f.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong]
            f.restype = ctypes.c_int
        except (OSError, AttributeError):
            f = None
        _FALLOCATE.append(f)
    return _FALLOCATE[0]


def _open_locked(path: Path, exclusive: bool):
    """(the file, whether it is a regular file): ``path`` opened for writing under an exclusive
    ``flock``, truncated only once the lock is held (so a second writer cannot destroy what the
    first one is writing). A pipe (``-o /dev/stdout | …``) or /dev/null is written as a stream:
    the writer never seeks; a terminal is refused (a session is binary)."""
    import fcntl
    import stat

    from imucal.errors import ImucalError

    try:
        mode = os.stat(path).st_mode
    except OSError:
        mode = None
    if mode is not None and not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        try:
            fd = os.open(path, os.O_WRONLY)
        except OSError as exc:
            raise ImucalError(f"{path}: cannot be written ({exc.strerror}); give a file name "
                              "for the session") from None
        if os.isatty(fd):
            os.close(fd)
            raise ImucalError(f"{path} is a terminal: a session is binary MCAP; redirect it to "
                              "a file (`> session.mcap`) or a pipe (`| mcap info -`), or give a "
                              "file name (nothing was written)")
        return os.fdopen(fd, "wb"), False
    flags = os.O_WRONLY | os.O_CREAT | (os.O_EXCL if exclusive else 0)
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        raise ImucalError(f"{path} already exists; choose another name (a recording is never "
                          "replaced)") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise ImucalError(f"{path} is being written by another imucal process; wait for it "
                          "or choose another name") from None
    os.ftruncate(fd, 0)
    return os.fdopen(fd, "wb"), True


def write_session(path: str | Path, session, compression: str | None = None,
                  ros_imu: bool = False, extra_metadata: dict[str, dict[str, str]] | None = None,
                  layout: str | None = None) -> None:
    """Write a whole :class:`~imucal.session.model.Session` (e.g. one recovered by the reader);
    ``extra_metadata`` adds metadata records (name → string map), e.g. a flight log's source;
    ``layout`` and ``compression`` as :class:`SessionWriter`'s."""
    truth = session.truth
    with SessionWriter(path, session.config, truth_params=session.truth_params,
                       with_truth=truth is not None, ros_imu=ros_imu,
                       compression=compression, layout=layout) as w:
        for name, values in (extra_metadata or {}).items():
            w.add_metadata(name, values)
        t_first = int(session.log_time_ns[0]) if session.samples else 0
        for p in session.poses:
            # at its own log time when known (which run of a device that restarted it is of)
            w.write_pose(p, t_first if p.log_time_ns is None or not session.restarts
                         else p.log_time_ns)
        for i in range(0, session.samples, 1 << 20):
            s = slice(i, i + (1 << 20))
            w.write_samples(session.raw[s], session.counter[s], session.device_time_us[s],
                            session.log_time_ns[s])
        if truth is not None and len(truth.counter):
            # truth log times follow the samples with the same counter
            if session.restarts:  # the counters repeat from run to run: on the continued one
                from imucal.session.model import continued_counter, run_shifts

                pos = np.searchsorted(session.unwrapped_counter(), continued_counter(
                    truth.counter, truth.restarts, run_shifts(session.counter, session.restarts)))
            else:
                pos = np.searchsorted(session.counter, truth.counter)
            pos = np.clip(pos, 0, max(session.samples - 1, 0))
            lt = session.log_time_ns[pos] if session.samples else np.zeros(len(truth.counter),
                                                                           np.uint64)
            w.write_truth(truth.counter, truth.q, truth.omega, lt)
