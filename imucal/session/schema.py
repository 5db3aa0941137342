"""The layout of an imucal session: topics, ROS 2 message definitions and their CDR byte layout.

Every fixed-size message has a numpy dtype for its CDR payload and one for the whole MCAP
Message record (opcode, length, channel, sequence, times, payload), so that a decompressed chunk
can be viewed as an array of records without decoding message by message.
See docs/session-format.md.
"""

from __future__ import annotations

import functools
import struct

import numpy as np

from imucal.session import records as mr

PROFILE = "ros2"
"""MCAP profile: ros2msg schemas with CDR-encoded messages, readable by Foxglove and ROS 2 tools."""

CDR_LE_HEADER = 0x0100
"""The 4-byte CDR encapsulation header (00 01 00 00: plain CDR, little-endian) read as <u4."""

SAMPLE_TOPIC = "/imu/raw"
SAMPLE_SCHEMA = "imucal_msgs/msg/Mpu6050Raw"
SAMPLE_MSGDEF = """\
# One MPU-6050 sample exactly as the device produced it.
# Raw counts at the configured full-scale ranges (metadata record "imucal.config").
uint64 device_time_us
uint32 counter
int16 accel_x
int16 accel_y
int16 accel_z
int16 temperature
int16 gyro_x
int16 gyro_y
int16 gyro_z
"""
# CDR (XCDR1) aligns each primitive to its size, counted from the end of the 4-byte header.
SAMPLE_PAYLOAD = np.dtype(
    [
        ("encap", "<u4"),
        ("device_time_us", "<u8"),
        ("counter", "<u4"),
        ("raw", "<i2", (7,)),  # accel x y z, temperature, gyro x y z: the register order
    ]
)

TRUTH_TOPIC = "/imucal/truth"
TRUTH_SCHEMA = "imucal_msgs/msg/Truth"
TRUTH_MSGDEF = """\
# Simulator ground truth at the instant of the raw sample with the same counter.
# Attitude quaternion (scalar first) rotating sensor-frame vectors into the world frame (ENU).
float64 qw
float64 qx
float64 qy
float64 qz
# True angular rate of the sensor in its own frame, rad/s (includes the Earth's rotation).
float64 wx
float64 wy
float64 wz
uint32 counter
"""
TRUTH_PAYLOAD = np.dtype(
    [("encap", "<u4"), ("q", "<f8", (4,)), ("omega", "<f8", (3,)), ("counter", "<u4")]
)

POSE_TOPIC = "/imucal/poses"
POSE_SCHEMA = "imucal_msgs/msg/Pose"
POSE_MSGDEF = """\
# A still pose: the samples start_counter..stop_counter (device counters, inclusive) were still.
int64 start_counter
int64 stop_counter
# Pose number, from 0.
int32 pose
# e.g. 'z up' for six-position poses; may be empty.
string label
# Unit vector of the world up axis in the sensor frame when known, else empty.
float64[] expected_up
"""
LEGACY_POSE_SCHEMA = "imucal_msgs/Pose"
"""Sessions written before imucal wrote poses as CDR carry them as JSON under this jsonschema
(ROS 2 readers cannot open that); the reader still reads them."""


def encode_pose(start_counter: int, stop_counter: int, pose: int, label: str,
                expected_up: list[float] | None) -> bytes:
    """The CDR payload (with its encapsulation header) of one ``imucal_msgs/msg/Pose``."""
    text = label.encode("utf-8") + b"\0"
    out = bytearray(struct.pack("<IqqiI", CDR_LE_HEADER, start_counter, stop_counter, pose,
                                len(text)))
    out += text
    up = [] if expected_up is None else [float(v) for v in expected_up]
    out += b"\0" * (-(len(out) - 4) % 4) + struct.pack("<I", len(up))
    if up:
        out += b"\0" * (-(len(out) - 4) % 8) + struct.pack(f"<{len(up)}d", *up)
    return bytes(out)


def decode_pose(data: bytes) -> dict:
    """Inverse of :func:`encode_pose` (little-endian CDR only)."""
    encap, start, stop, pose, n = struct.unpack_from("<IqqiI", data, 0)
    if encap != CDR_LE_HEADER:
        raise ValueError("pose message is not little-endian plain CDR")
    pos = 28
    label = bytes(data[pos : pos + n - 1]).decode("utf-8")
    pos += n
    pos += -(pos - 4) % 4
    (k,) = struct.unpack_from("<I", data, pos)
    pos += 4
    d = {"pose": pose, "start_counter": start, "stop_counter": stop, "label": label}
    if k:
        pos += -(pos - 4) % 8
        d["expected_up"] = list(struct.unpack_from(f"<{k}d", data, pos))
    return d


ROS_IMU_TOPIC = "/imu/data"
ROS_IMU_SCHEMA = "sensor_msgs/msg/Imu"
ROS_IMU_FRAME_ID = "imu"
"""header.frame_id of every /imu/data message: the sensor frame (docs/conventions.md §2)."""
_SEP = "=" * 80
ROS_IMU_MSGDEF = f"""\
# This is a message to hold data from an IMU (Inertial Measurement Unit)
std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance # Row major about x, y, z axes
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance # Row major about x, y, z axes
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance # Row major x, y z
{_SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
{_SEP}
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
{_SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
"""The standard ROS 2 message with its dependencies, as ``ros2 bag record`` stores it."""
ROS_IMU_PAYLOAD = np.dtype(
    [
        ("encap", "<u4"),
        ("sec", "<i4"),
        ("nanosec", "<u4"),
        ("frame_id_len", "<u4"),
        ("frame_id", "S4"),  # "imu\0": the next float64 then falls on an 8-byte boundary
        ("orientation", "<f8", (4,)),  # x y z w
        ("orientation_covariance", "<f8", (9,)),
        ("angular_velocity", "<f8", (3,)),
        ("angular_velocity_covariance", "<f8", (9,)),
        ("linear_acceleration", "<f8", (3,)),
        ("linear_acceleration_covariance", "<f8", (9,)),
    ]
)

CONFIG_METADATA = "imucal.config"
"""Metadata record with the sensor configuration (string values; see docs)."""
TRUTH_METADATA = "imucal.truth"
"""Metadata record with the simulator's true errors and noise parameters (JSON values)."""
REPAIR_METADATA = "imucal.repair"
"""Metadata record `imucal repair` adds: what the input lost (docs/session-format.md)."""
COUNTER_METADATA = "imucal.counter"
"""Metadata record the writer adds before its first chunk: ``first``, the device counter of
the first sample (what a lost first chunk held, dropouts included: docs/session-format.md)."""

MESSAGE_HEADER = [
    ("opcode", "u1"),
    ("length", "<u8"),
    ("channel_id", "<u2"),
    ("sequence", "<u4"),
    ("log_time", "<u8"),
    ("publish_time", "<u8"),
]
MESSAGE_HEADER_SIZE = mr.RECORD_HEADER_SIZE + mr.MESSAGE_BODY_HEADER_SIZE
"""Bytes of a whole Message record before its payload (the size of ``MESSAGE_HEADER``)."""


def record_dtype(payload: np.dtype) -> np.dtype:
    """The packed dtype of a whole MCAP Message record carrying ``payload``."""
    return np.dtype(MESSAGE_HEADER + [("payload", payload)])


SAMPLE_RECORD = record_dtype(SAMPLE_PAYLOAD)
TRUTH_RECORD = record_dtype(TRUTH_PAYLOAD)
ROS_IMU_RECORD = record_dtype(ROS_IMU_PAYLOAD)

FIXED_SCHEMAS = {SAMPLE_SCHEMA: SAMPLE_PAYLOAD, TRUTH_SCHEMA: TRUTH_PAYLOAD}
"""Schemas whose messages have a fixed size and are read as arrays."""


# ----------------------------------------------------------------------------- the block layout
# One message holds a run of consecutive samples, each field an array (docs/session-format.md,
# "The block layout"): a chunk then compresses each field's values side by side, which is what
# takes a session below the size of its decoded arrays.
SAMPLE_BLOCK_TOPIC = "/imu/raw_block"
_BLOCK_COUNTS_MSGDEF = "uint32[] counter\n" + "".join(
    f"int16[] {name}\n" for name in ("accel_x", "accel_y", "accel_z", "temperature", "gyro_x",
                                      "gyro_y", "gyro_z"))
"""The last lines of both sample block revisions' definitions: the counter and the counts."""
SAMPLE_BLOCK_SCHEMA = "imucal_msgs/msg/Mpu6050RawBlock"
SAMPLE_BLOCK_MSGDEF = """\
# Consecutive MPU-6050 samples exactly as the device produced them, one array element per
# sample: element i of every array belongs to the same sample, in the order they were read.
# Each field means what the same field of imucal_msgs/msg/Mpu6050Raw means; raw counts at the
# configured full-scale ranges (metadata record "imucal.config").
uint64[] device_time_us
# The host's time of reception of each sample, ns since the Unix epoch (the MCAP log_time of
# this message is its first sample's).
uint64[] log_time_ns
""" + _BLOCK_COUNTS_MSGDEF
SAMPLE_BLOCK_FIELDS: tuple[tuple[str, str], ...] = (
    ("device_time_us", "<u8"), ("log_time_ns", "<u8"), ("counter", "<u4"),
    ("accel_x", "<i2"), ("accel_y", "<i2"), ("accel_z", "<i2"), ("temperature", "<i2"),
    ("gyro_x", "<i2"), ("gyro_y", "<i2"), ("gyro_z", "<i2"),
)
"""The sequences of :data:`SAMPLE_BLOCK_MSGDEF`, in order: the 8-byte ones first, so CDR pads
only between the int16 arrays of an odd number of samples."""
RAW_COLUMNS = ("accel_x", "accel_y", "accel_z", "temperature", "gyro_x", "gyro_y", "gyro_z")
"""The block's arrays that make up a session's N×7 ``raw`` counts, in its column order."""

SAMPLE_BLOCK2_SCHEMA = "imucal_msgs/msg/Mpu6050RawBlock2"
SAMPLE_BLOCK2_MSGDEF = """\
# Consecutive MPU-6050 samples exactly as the device produced them, one array element per
# sample: element i of every array belongs to the same sample, in the order they were read.
# Each field means what the same field of imucal_msgs/msg/Mpu6050Raw means; raw counts at the
# configured full-scale ranges (metadata record "imucal.config"). Revision 2 of
# Mpu6050RawBlock: each time is a base plus an offset from it.
# Sample i's device time, us: device_time_base_us + device_time_offset_us[i] (the first
# sample's offset is 0; a block ends before a sample whose offset would not fit or be negative).
uint64 device_time_base_us
# Sample i's host time of reception, ns since the Unix epoch: log_time_base_ns +
# log_time_offset_ns[i] (the MCAP log_time of this message is log_time_base_ns).
uint64 log_time_base_ns
uint32[] device_time_offset_us
uint32[] log_time_offset_ns
""" + _BLOCK_COUNTS_MSGDEF
SAMPLE_BLOCK2_FIELDS: tuple[tuple[str, str], ...] = (
    ("device_time_base_us", "u8"), ("log_time_base_ns", "u8"),
    ("device_time_offset_us", "<u4"), ("log_time_offset_ns", "<u4"), ("counter", "<u4"),
    ("accel_x", "<i2"), ("accel_y", "<i2"), ("accel_z", "<i2"), ("temperature", "<i2"),
    ("gyro_x", "<i2"), ("gyro_y", "<i2"), ("gyro_z", "<i2"),
)
"""The fields of :data:`SAMPLE_BLOCK2_MSGDEF`, in order: a dtype without a byte-order mark
(``u8``) is a scalar, the others sequences (:func:`block_layout`)."""
OFFSET_LIMIT = 0xFFFFFFFF
"""The largest time offset a revision-2 block holds (uint32)."""

SAMPLE_BLOCK3_SCHEMA = "imucal_msgs/msg/Mpu6050RawBlock3"
SAMPLE_BLOCK3_MSGDEF = """\
# Consecutive MPU-6050 samples exactly as the device produced them, in the order they were
# read; each value means what the same field of imucal_msgs/msg/Mpu6050Raw means; raw counts at
# the configured full-scale ranges (metadata record "imucal.config"). Revision 3 of
# Mpu6050RawBlock: each time and the counter are a base plus an offset from it, and the counts
# are stored sample by sample (row-major), as a reader keeps them.
# Sample i's device time, us: device_time_base_us + device_time_offset_us[i] (the first
# sample's offset is 0; a block ends before a sample whose offset would not fit or be negative).
uint64 device_time_base_us
# Sample i's host time of reception, ns since the Unix epoch: log_time_base_ns +
# log_time_offset_ns[i] (the MCAP log_time of this message is log_time_base_ns).
uint64 log_time_base_ns
# Sample i's device counter: (counter_base + counter_offset[i]) modulo 2^32 (the first
# sample's offset is 0; a block ends before a sample whose offset, modulo 2^32, exceeds 65535).
uint32 counter_base
uint32[] device_time_offset_us
uint32[] log_time_offset_ns
uint16[] counter_offset
# 7 values per sample, sample after sample: accel_x, accel_y, accel_z, temperature, gyro_x,
# gyro_y, gyro_z of sample 0, then those of sample 1, ... (7 x the samples in all).
int16[] counts
"""
SAMPLE_BLOCK3_FIELDS: tuple[tuple[str, str], ...] = (
    ("device_time_base_us", "u8"), ("log_time_base_ns", "u8"), ("counter_base", "u4"),
    ("device_time_offset_us", "<u4"), ("log_time_offset_ns", "<u4"), ("counter_offset", "<u2"),
    ("counts", "(7,)<i2"),
)
"""The fields of :data:`SAMPLE_BLOCK3_MSGDEF`, in order: a dtype without a byte-order mark is a
scalar, the others sequences; ``(7,)<i2`` is a sequence of 7 int16 per sample (its CDR length is
7 x the samples), the rows of a session's N x 7 ``raw`` (:func:`block_layout`)."""
COUNTER_OFFSET_LIMIT = 0xFFFF
"""The largest counter offset a revision-3 block holds (uint16)."""

TRUTH_BLOCK_TOPIC = "/imucal/truth_block"
TRUTH_BLOCK_SCHEMA = "imucal_msgs/msg/TruthBlock"
TRUTH_BLOCK_MSGDEF = """\
# Simulator ground truth of consecutive raw samples, one array element per sample; each field
# means what the same field of imucal_msgs/msg/Truth means.
# Attitude quaternion (scalar first) rotating sensor-frame vectors into the world frame (ENU).
float64[] qw
float64[] qx
float64[] qy
float64[] qz
# True angular rate of the sensor in its own frame, rad/s (includes the Earth's rotation).
float64[] wx
float64[] wy
float64[] wz
# The raw sample (device counter) each element belongs to.
uint32[] counter
"""
TRUTH_BLOCK_FIELDS: tuple[tuple[str, str], ...] = (
    ("qw", "<f8"), ("qx", "<f8"), ("qy", "<f8"), ("qz", "<f8"),
    ("wx", "<f8"), ("wy", "<f8"), ("wz", "<f8"), ("counter", "<u4"),
)

BLOCK_FIELDS = {SAMPLE_BLOCK3_SCHEMA: SAMPLE_BLOCK3_FIELDS,
                SAMPLE_BLOCK2_SCHEMA: SAMPLE_BLOCK2_FIELDS, SAMPLE_BLOCK_SCHEMA: SAMPLE_BLOCK_FIELDS,
                TRUTH_BLOCK_SCHEMA: TRUTH_BLOCK_FIELDS}
"""Block schemas → their fields (name, numpy dtype), in order. imucal writes revision 3 of the
sample block and reads all three (docs/session-format.md, "The block layout")."""
SAMPLE_BLOCK_REVISIONS = {SAMPLE_BLOCK_SCHEMA: 1, SAMPLE_BLOCK2_SCHEMA: 2, SAMPLE_BLOCK3_SCHEMA: 3}
"""Each sample block schema's revision."""
BLOCK_OF = {SAMPLE_BLOCK3_SCHEMA: (SAMPLE_BLOCK_TOPIC, SAMPLE_TOPIC),
            SAMPLE_BLOCK2_SCHEMA: (SAMPLE_BLOCK_TOPIC, SAMPLE_TOPIC),
            SAMPLE_BLOCK_SCHEMA: (SAMPLE_BLOCK_TOPIC, SAMPLE_TOPIC),
            TRUTH_BLOCK_SCHEMA: (TRUTH_BLOCK_TOPIC, TRUTH_TOPIC)}
"""Block schema → (its topic, the topic of the per-sample layout it stands for)."""


@functools.lru_cache(maxsize=64)
def is_sequence(dt: str) -> bool:
    """Whether a block field's dtype string is a sequence (one or more elements per sample:
    ``<u4``, ``(7,)<i2``), not a scalar (``u8``, without a byte-order mark)."""
    return dt[0] in "<>|=("


@functools.lru_cache(maxsize=64)
def sequence_width(dt: str) -> int:
    """Elements per sample of a sequence field (7 for ``(7,)<i2``, else 1; cached: numpy parses
    the shape of such a string with ``ast.literal_eval``, 60 µs a time)."""
    return int(np.prod(np.dtype(dt).shape, dtype=np.int64)) if dt[0] == "(" else 1


@functools.lru_cache(maxsize=4096)
def block_layout(fields: tuple[tuple[str, str], ...], n: int
                 ) -> tuple[tuple[tuple[str, int, int, np.dtype], ...], int]:
    """Where a block message of ``n`` samples keeps each field: ([(name, offset of its u32
    length, offset of its first element, element dtype)], payload size), offsets counted from
    the payload's start (the 4-byte CDR encapsulation header). CDR (XCDR1) aligns a sequence's
    length to 4 and its elements to their size, both counted from the end of that header. A
    scalar (a dtype without a byte-order mark, little-endian like the rest) has no length:
    its length offset is -1 and it holds one element. A sequence of ``w`` elements per sample
    (``(w,)<i2``) holds ``w * n`` (:func:`sequence_width`)."""
    out = []
    pos = 0  # from the end of the encapsulation header
    for name, dt in fields:
        dtype = np.dtype(dt).base.newbyteorder("<")
        if not is_sequence(dt):  # a scalar
            pos += -pos % dtype.itemsize
            out.append((name, -1, 4 + pos, dtype))
            pos += dtype.itemsize
            continue
        pos += -pos % 4
        length_at = pos
        pos += 4
        pos += -pos % dtype.itemsize
        out.append((name, 4 + length_at, 4 + pos, dtype))
        pos += n * sequence_width(dt) * dtype.itemsize
    return tuple(out), 4 + pos



@functools.lru_cache(maxsize=4096)
def block_samples(fields: tuple[tuple[str, str], ...], payload_size: int) -> int | None:
    """The number of samples of a block message whose payload has ``payload_size`` bytes
    (None when no number gives that size): the size grows by a fixed amount per sample, give or
    take the padding, so it names its count."""
    per = sum(np.dtype(dt).itemsize for _n, dt in fields if is_sequence(dt))
    base = block_layout(fields, 0)[1]
    guess = (payload_size - base) // per
    for n in (guess, guess - 1, guess + 1):
        if n >= 0 and block_layout(fields, n)[1] == payload_size:
            return int(n)
    return None


def encode_block(fields: tuple[tuple[str, str], ...], columns: dict[str, np.ndarray]) -> bytes:
    """The CDR payload (with its encapsulation header) of one block message holding
    ``columns`` (name → array, every one of the same length: 1-D, or n × w for a field of
    ``w`` elements per sample)."""
    n = len(columns[next(name for name, dt in fields if is_sequence(dt))])
    layout, size = block_layout(fields, n)
    buf = np.zeros(size, np.uint8)
    buf[:4].view("<u4")[0] = CDR_LE_HEADER
    for (name, length_at, at, dtype), (_name, dt) in zip(layout, fields, strict=True):
        if length_at < 0:
            buf[at : at + dtype.itemsize].view(dtype)[0] = columns[name]
            continue
        k = n * sequence_width(dt)
        buf[length_at : length_at + 4].view("<u4")[0] = k
        buf[at : at + k * dtype.itemsize].view(dtype)[:] = np.asarray(columns[name]).reshape(-1)
    return buf.tobytes()


def decode_block(fields: tuple[tuple[str, str], ...], payload) -> dict[str, np.ndarray] | None:
    """The arrays of one block message's CDR payload (views into it; n × w for a field of
    ``w`` elements per sample), or None when it is not one laid out as :func:`encode_block`
    writes it: little-endian plain CDR, every sequence as long as the first (times its width),
    the size exactly theirs."""
    if len(payload) < 8:
        return None
    first = _first_length_at(fields)
    if len(payload) < first + 4:
        return None
    (encap,), (n,) = struct.unpack_from("<I", payload, 0), struct.unpack_from("<I", payload, first)
    layout, size = block_layout(fields, n)
    if encap != CDR_LE_HEADER or size != len(payload):
        return None
    out = {}
    for (name, length_at, at, dtype), (_name, dt) in zip(layout, fields, strict=True):
        if length_at < 0:
            out[name] = np.frombuffer(payload, dtype, 1, at)
            continue
        w = sequence_width(dt)
        if struct.unpack_from("<I", payload, length_at)[0] != n * w:
            return None
        a = np.frombuffer(payload, dtype, n * w, at)
        out[name] = a.reshape(n, w) if w > 1 else a
    return out


def block_problem(fields: tuple[tuple[str, str], ...], payload) -> str:
    """What keeps a block message's CDR payload from being one laid out as :func:`encode_block`
    writes it, in words ("" when nothing does; :func:`decode_block` then decodes it): its
    arrays are walked by the lengths they declare, each aligned as CDR aligns it, so an array
    of another length than the first is named ("accel_x has 2,047 elements, device_time_us
    2,048"; a field of ``w`` elements per sample is named by its samples, its length / w)."""
    if len(payload) < 8:
        return f"{len(payload)} bytes, shorter than a block message's header"
    (encap,) = struct.unpack_from("<I", payload, 0)
    if encap != CDR_LE_HEADER:
        return f"not little-endian plain CDR (encapsulation header 0x{encap:08x})"
    first_name, n = "", -1
    pos = 0  # from the end of the encapsulation header, as block_layout counts
    for name, dt in fields:
        dtype = np.dtype(dt).base
        if not is_sequence(dt):
            pos += -pos % dtype.itemsize + dtype.itemsize
            continue
        pos += -pos % 4
        if 4 + pos + 4 > len(payload):
            return (f"{len(payload):,} bytes: it ends before the length of {name}"
                    + (f" (the arrays before hold {n:,} elements each)" if n >= 0 else ""))
        (k,) = struct.unpack_from("<I", payload, 4 + pos)
        w = sequence_width(dt)
        if n < 0:
            first_name, n = name, k
        elif k != n * w:
            what = f"{k:,} elements" + ("" if w == 1 else
                                        f" ({w} per sample, {n * w:,} for {n:,} samples)")
            return f"{name} has {what}, {first_name} {n:,}"
        pos += 4
        pos += -pos % dtype.itemsize + k * dtype.itemsize
    size = block_layout(fields, n)[1]
    if size != len(payload):
        return (f"{len(payload):,} bytes, where a block of {n:,} samples (the arrays' length) "
                f"takes {size:,}")
    return ""


@functools.lru_cache(maxsize=16)
def _first_length_at(fields: tuple[tuple[str, str], ...]) -> int:
    """Where a block message's first sequence keeps its length (its sample count)."""
    return next(length_at for _n, length_at, _a, _d in block_layout(fields, 0)[0]
                if length_at >= 0)
