"""What the live view publishes: topics, schemas and the encoders that turn a chunk of samples
into one message per sample (docs/live-view.md lists the channels).

The raw samples go out exactly as the session stores them (the ``/imu/raw`` CDR schema of
imucal/session/schema.py); the SI samples in a CDR schema of their own; state and status as JSON.
Encoding is vectorised: a chunk becomes one numpy structured array whose rows are the messages.
"""

from __future__ import annotations

import json

import numpy as np

from imucal.session import schema as ss

RAW_TOPIC = ss.SAMPLE_TOPIC
SI_TOPIC = "/imu/si"
TF_TOPIC = "/tf"
TRUTH_TF_TOPIC = "/imucal/truth_tf"
BOARD_TOPIC = "/imucal/board"
STATE_TOPIC = "/imucal/state"
STATUS_TOPIC = "/imucal/status"

WORLD_FRAME = "world"
SENSOR_FRAME = "imu"
TRUTH_FRAME = "imu_truth"

SI_SCHEMA = "imucal_msgs/msg/ImuSI"
SI_MSGDEF = """\
# One MPU-6050 sample in SI units at the nominal sensitivity of the configured ranges
# (imucal docs/conventions.md section 1), or corrected by the calibration the command was
# given (--calibration; the channel's metadata "calibration" names it): m/s^2, rad/s,
# degrees Celsius; sensor frame.
uint64 device_time_us
uint32 counter
float64 accel_x
float64 accel_y
float64 accel_z
float64 gyro_x
float64 gyro_y
float64 gyro_z
float64 temperature_c
"""
# XCDR1 alignment counted after the 4-byte header: the float64s start at 16, after 4 pad bytes.
SI_PAYLOAD = np.dtype([("encap", "<u4"), ("device_time_us", "<u8"), ("counter", "<u4"),
                       ("pad", "<u4"), ("accel", "<f8", (3,)), ("gyro", "<f8", (3,)),
                       ("temperature_c", "<f8")])

STATE_SCHEMA = {
    "type": "object", "title": "imucal.LiveState",
    "properties": {
        "device_time_s": {"type": "number", "description": "device clock of the last sample, s"},
        "still": {"type": "boolean",
                  "description": "the capture's stillness detector (last second)"},
        "temperature_c": {"type": "number"},
        "roll_deg": {"type": "number"}, "pitch_deg": {"type": "number"},
        "yaw_deg": {"type": "number", "description": "from 6 axes: drifts"},
        "filter_at_rest": {"type": "boolean",
                           "description": "the live quaternion filter's rest detector"},
        "gyro_bias_dps": {"type": "array", "items": {"type": "number"}},
        "poses_recorded": {"type": "integer"},
        "poses_planned": {"type": ["integer", "null"]},
        "instruction": {"type": "string", "description": "guided capture: what to do now"},
    },
}
STATUS_SCHEMA = {
    "type": "object", "title": "imucal.LiveStatus",
    "properties": {
        "mode": {"type": "string", "description": "capture or replay"},
        "rate_hz": {"type": "number", "description": "samples per second arriving"},
        "samples": {"type": "integer", "description": "samples recorded (replay: sent)"},
        "dropped": {"type": "integer", "description": "samples the device lost (counter gaps)"},
        "overflows": {"type": "integer", "description": "FIFO overflows the device reported"},
        "view_dropped": {"type": "integer",
                         "description": "samples the live view skipped (never the recording)"},
        "view_queued": {"type": "integer", "description": "samples waiting for the view"},
        "elapsed_s": {"type": "number"},
        "device_s": {"type": "number", "description": "recorded time on the device clock"},
        "progress": {"type": ["number", "null"], "description": "replay: fraction sent"},
        "speed": {"type": ["number", "null"], "description": "replay: x real time"},
        "final": {"type": "boolean", "description": "the last status: the view is closing"},
        "calibration": {"type": ["string", "null"],
                        "description": "the calibration file the SI samples and the attitude "
                        "are corrected by (--calibration); null: the nominal sensitivity"},
    },
}


def raw_messages(raw: np.ndarray, counter: np.ndarray, device_time_us: np.ndarray) -> bytes:
    """The chunk's ``/imu/raw`` CDR messages back to back (each SAMPLE_PAYLOAD.itemsize bytes),
    byte for byte what the session file stores."""
    p = np.empty(len(raw), ss.SAMPLE_PAYLOAD)
    p["encap"] = ss.CDR_LE_HEADER
    p["device_time_us"] = device_time_us
    p["counter"] = counter
    p["raw"] = raw
    return p.tobytes()


def si_messages(device_time_us: np.ndarray, counter: np.ndarray, accel: np.ndarray,
                gyro: np.ndarray, temperature_c: np.ndarray) -> bytes:
    """The chunk's ``/imu/si`` CDR messages back to back (each SI_PAYLOAD.itemsize bytes)."""
    p = np.zeros(len(counter), SI_PAYLOAD)
    p["encap"] = ss.CDR_LE_HEADER
    p["device_time_us"] = device_time_us
    p["counter"] = counter
    p["accel"] = accel
    p["gyro"] = gyro
    p["temperature_c"] = temperature_c
    return p.tobytes()


def json_bytes(obj: dict) -> bytes:
    return json.dumps(obj, allow_nan=False).encode()
