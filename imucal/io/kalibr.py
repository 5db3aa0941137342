"""Kalibr's IMU noise file (imu.yaml): continuous-time densities and the update rate."""

from __future__ import annotations

from pathlib import Path


def write_kalibr_yaml(path: str | Path, values: dict, topic: str = "/imu/raw",
                      note: str = "") -> None:
    """values: accelerometer_/gyroscope_ noise_density and random_walk, update_rate."""

    def num(v):
        return "null" if v is None else f"{v:.6e}"

    lines = [
        "# IMU noise parameters for Kalibr, written by imucal (worst axis of each sensor).",
        "# Continuous-time values (the units are on each line).",
        "# Kalibr converts with the update rate, assuming the sensor bandwidth matches it.",
    ]
    if note:
        lines.append(f"# {note}")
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
