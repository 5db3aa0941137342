"""The layout of an imucal session: topics, ROS 2 message definitions and their CDR byte layout.

Every fixed-size message has a numpy dtype for its CDR payload and one for the whole MCAP
Message record (opcode, length, channel, sequence, times, payload), so that a decompressed chunk
can be viewed as an array of records without decoding message by message.
See docs/session-format.md.
"""

from __future__ import annotations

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
