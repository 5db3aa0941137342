"""The layout of an imucal session: topics, ROS 2 message definitions and their CDR byte layout.

Every fixed-size message has a numpy dtype for its CDR payload and one for the whole MCAP
Message record (opcode, length, channel, sequence, times, payload), so that a decompressed chunk
can be viewed as an array of records without decoding message by message.
See docs/session-format.md.
"""

from __future__ import annotations

import numpy as np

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
POSE_SCHEMA = "imucal_msgs/Pose"
POSE_JSONSCHEMA = """\
{"type": "object", "title": "imucal pose annotation",
 "properties": {
   "pose": {"type": "integer", "description": "pose number, from 0"},
   "start_counter": {"type": "integer", "description": "first sample (device counter)"},
   "stop_counter": {"type": "integer", "description": "last sample (device counter), inclusive"},
   "label": {"type": "string", "description": "e.g. 'z up' for six-position poses"},
   "expected_up": {"type": "array", "items": {"type": "number"},
                   "description": "unit vector of the world up axis in the sensor frame, if known"}
 }}
"""

CONFIG_METADATA = "imucal.config"
"""Metadata record with the sensor configuration (string values; see docs)."""
TRUTH_METADATA = "imucal.truth"
"""Metadata record with the simulator's true errors and noise parameters (JSON values)."""

MESSAGE_HEADER = [
    ("opcode", "u1"),
    ("length", "<u8"),
    ("channel_id", "<u2"),
    ("sequence", "<u4"),
    ("log_time", "<u8"),
    ("publish_time", "<u8"),
]
MESSAGE_HEADER_SIZE = 1 + 8 + 2 + 4 + 8 + 8


def record_dtype(payload: np.dtype) -> np.dtype:
    """The packed dtype of a whole MCAP Message record carrying ``payload``."""
    return np.dtype(MESSAGE_HEADER + [("payload", payload)])


SAMPLE_RECORD = record_dtype(SAMPLE_PAYLOAD)
TRUTH_RECORD = record_dtype(TRUTH_PAYLOAD)

FIXED_SCHEMAS = {SAMPLE_SCHEMA: SAMPLE_PAYLOAD, TRUTH_SCHEMA: TRUTH_PAYLOAD}
"""Schemas whose messages have a fixed size and are read as arrays."""
