"""Kalibr's IMU noise file (imu.yaml): continuous-time densities and the update rate."""

from __future__ import annotations

from pathlib import Path

DEFAULT_TOPIC = "/imu/data"
"""The sensor_msgs/msg/Imu channel of sessions written with --ros-imu (docs/session-format.md)."""


def write_kalibr_yaml(path: str | Path, values: dict, topic: str | None = None,
                      note: str = "") -> None:
    """values: accelerometer_/gyroscope_ noise_density and random_walk, update_rate.

    ``topic``: the sensor_msgs/msg/Imu topic holding the samples (ImuData.ros_topic); when the
    input has none, the file names /imu/data and says how to get that channel (Kalibr cannot
    read /imu/raw, the raw counts)."""

    def num(v):
        return "null" if v is None else f"{v:.6e}"

    lines = [
        "# IMU noise parameters for Kalibr, written by imucal (worst axis of each sensor).",
        "# Continuous-time values (the units are on each line).",
        "# Kalibr converts with the update rate, assuming the sensor bandwidth matches it.",
    ]
    if note:
        lines.append(f"# {note}")
    if topic is None:
        lines.append(f"# The input has no sensor_msgs/Imu topic: record with --ros-imu, or "
                     f"`imucal import LOG --ros-imu`, to get {DEFAULT_TOPIC}.")
        topic = DEFAULT_TOPIC
    lines += [
        "",
        "# Accelerometers",
        f"accelerometer_noise_density: {num(values['accelerometer_noise_density'])}   "
        "# [ m / s^2 / sqrt(Hz) ]",
        f"accelerometer_random_walk: {num(values['accelerometer_random_walk'])}   "
        "# [ m / s^3 / sqrt(Hz) ]",
        "",
        "# Gyroscopes",
        f"gyroscope_noise_density: {num(values['gyroscope_noise_density'])}   "
        "# [ rad / s / sqrt(Hz) ]",
        f"gyroscope_random_walk: {num(values['gyroscope_random_walk'])}   "
        "# [ rad / s^2 / sqrt(Hz) ]",
        "",
        f"rostopic: {topic}",
        f"update_rate: {values['update_rate']:.6g}   # Hz",
        "",
    ]
    Path(path).write_text("\n".join(lines))
