"""Kalibr's IMU noise file (imu.yaml): continuous-time densities and the update rate.

Kalibr cannot read ``null``: every value is a number. Where the Allan curve does not resolve a
term, the caller passes a conservative upper bound (from the longest τ) and a note, which is
written as a comment beside the value."""

from __future__ import annotations

import math
from pathlib import Path

from imucal.errors import ImucalError

DEFAULT_TOPIC = "/imu/data"
"""The sensor_msgs/msg/Imu channel of sessions written with --ros-imu (docs/session-format.md)."""
KEYS = ("accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
        "gyroscope_random_walk")


def write_kalibr_yaml(path: str | Path, values: dict, topic: str | None = None,
                      note: str = "") -> None:
    """values: accelerometer_/gyroscope_ noise_density and random_walk, update_rate, and
    optionally ``notes`` (lines naming the values that are upper bounds).

    ``topic``: the sensor_msgs/msg/Imu topic holding the samples (ImuData.ros_topic); when the
    input has none, the file names /imu/data and says how to get that channel (Kalibr cannot
    read /imu/raw, the raw counts)."""
    for k in KEYS:
        v = values.get(k)
        if v is None or not math.isfinite(v):
            raise ImucalError(f"no value for Kalibr's {k}: the still recording does not show it "
                              "and gives no bound; record longer (an hour or more)")
    notes = list(values.get("notes") or [])

    def line(key: str, unit: str) -> str:
        bound = any(n.startswith(key + ":") for n in notes)
        tail = "   # upper bound, not resolved (see above)" if bound else ""
        return f"{key}: {values[key]:.6e}   # [ {unit} ]{tail}"

    lines = [
        "# IMU noise parameters for Kalibr, written by imucal (worst axis of each sensor).",
        "# Continuous-time values (the units are on each line).",
        "# Kalibr converts with the update rate, assuming the sensor bandwidth matches it.",
    ]
    if note:
        lines.append(f"# {note}")
    lines += [f"# {n}" for n in notes]
    if topic is None:
        lines.append(f"# The input has no sensor_msgs/Imu topic: record with --ros-imu, or "
                     f"`imucal import LOG --ros-imu`, to get {DEFAULT_TOPIC}.")
        topic = DEFAULT_TOPIC
    lines += [
        "",
        "# Accelerometers",
        line("accelerometer_noise_density", "m / s^2 / sqrt(Hz)"),
        line("accelerometer_random_walk", "m / s^3 / sqrt(Hz)"),
        "",
        "# Gyroscopes",
        line("gyroscope_noise_density", "rad / s / sqrt(Hz)"),
        line("gyroscope_random_walk", "rad / s^2 / sqrt(Hz)"),
        "",
        f"rostopic: {topic}",
        f"update_rate: {values['update_rate']:.6g}   # Hz",
        "",
    ]
    Path(path).write_text("\n".join(lines), encoding="utf-8")
