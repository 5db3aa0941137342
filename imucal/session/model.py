"""A recorded session as stored: raw MPU-6050 counts, device counter and timestamps, the sensor
configuration, pose annotations and (for simulated sessions) ground truth."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from imucal import mpu6050

HOST_STAMPED = "serial-text"
"""The source whose counter and timestamps are the host's (a text sketch's lines stamped as
they arrive): its instants are fitted under the earliest arrivals (docs/serial-protocol.md)."""


@dataclass
class SensorConfig:
    """How the sensor was set up for a recording (stored in the "imucal.config" metadata record)."""

    accel_range_g: int = 2
    gyro_range_dps: int = 250
    dlpf_cfg: int = 3
    smplrt_div: int = 9
    rate_hz: float = 100.0
    """Nominal sample rate, Hz (from the divider, or as the user stated it for text captures)."""
    i2c_address: int = mpu6050.DEFAULT_ADDRESS
    source: str = "unknown"
    """Where the samples came from: sim, serial, serial-text, i2c, csv."""
    firmware_version: str = ""
    host: str = ""
    start_time: str = ""
    """ISO 8601 time of the first sample (UTC)."""
    device: str = "MPU-6050"
    note: str = ""

    def to_metadata(self) -> dict[str, str]:
        out = {}
        for k, v in asdict(self).items():
            out[k] = hex(v) if k == "i2c_address" else str(v)
        return out

    @classmethod
    def from_metadata(cls, values: dict[str, str]) -> SensorConfig:
        cfg = cls()
        for f in fields(cls):
            if f.name not in values:
                continue
            raw = values[f.name]
            try:
                if f.name == "i2c_address":
                    setattr(cfg, f.name, int(raw, 0))
                elif f.type in ("int", int):
                    setattr(cfg, f.name, int(raw))
                elif f.type in ("float", float):
                    setattr(cfg, f.name, float(raw))
                else:
                    setattr(cfg, f.name, raw)
            except ValueError:
                pass  # keep the default; the raw string stays visible in `imucal info`
        return cfg

    @property
    def accel_scale(self) -> float:
        """m/s² per LSB."""
        return mpu6050.accel_scale(self.accel_range_g)

    @property
    def gyro_scale(self) -> float:
        """rad/s per LSB."""
        return mpu6050.gyro_scale(self.gyro_range_dps)


CAPTURE_METADATA = "imucal.capture"
"""Metadata record a capture adds when its samples carry no temperature (a text sketch printing
six values): ``{"temperature": "none"}`` (docs/session-format.md)."""
NO_TEMPERATURE = "none"


def without_temperature(metadata: dict[str, dict[str, str]]) -> bool:
    """Whether a session's samples carry no temperature: imported from a log without one
    (``imucal.import``) or captured from a sketch that prints none (``imucal.capture``); their
    temperature counts are then not a measurement (session 9 T9-19)."""
    return any(metadata.get(name, {}).get("temperature") == NO_TEMPERATURE
               for name in ("imucal.import", CAPTURE_METADATA))


@dataclass
class Truth:
    """Ground truth per sample (simulated sessions): counter, attitude q (N×4, scalar first,
    sensor→world), true body rate omega (N×3, rad/s, sensor frame)."""

    counter: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    restarts: list[int] = field(default_factory=list)
    """Rows where the device's counter starts again (as :attr:`Session.restarts`)."""


@dataclass
class Pose:
    """A pose annotation: samples ``start``..``stop`` (device counters, inclusive) were still."""

    pose: int
    start_counter: int
    stop_counter: int
    label: str = ""
    expected_up: list[float] | None = None
    log_time_ns: int | None = field(default=None, compare=False)
    """The host's log time of its message (not part of the annotation): which run of a device
    that restarted the counters are of (:meth:`Session.pose_rows`)."""

    def to_json(self) -> str:
        d = asdict(self)
        del d["log_time_ns"]
        if d["expected_up"] is None:
            del d["expected_up"]
        return json.dumps(d)


@dataclass
class Session:
    """The raw content of a session file."""

    config: SensorConfig
    raw: np.ndarray
    """N×7 int16: accel x y z, temperature, gyro x y z (register order), raw counts."""
    counter: np.ndarray
    """N uint32: the device's sample counter."""
    device_time_us: np.ndarray
    """N uint64: the device timestamp, µs."""
    log_time_ns: np.ndarray
    """N uint64: the host time at which the sample was logged, ns since the Unix epoch."""
    truth: Truth | None = None
    truth_left_out: bool = False
    """The file holds ground truth whose values were not read (``read_session(truth=False)``):
    :attr:`truth` is None though the session is simulated."""
    truth_params: dict | None = None
    poses: list[Pose] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: list[dict] = field(default_factory=list)
    path: Path | None = None
    truncated: bool = False
    truncation: str = ""
    """Why the reader stopped early, when ``truncated`` ("" for a complete file)."""
    recovered_bytes: int = 0
    file_bytes: int = 0
    compression: str = ""
    layout: str = "samples"
    """How the samples are stored: "samples" (a message per sample, /imu/raw) or "blocks"
    (a message per chunk holding each field as an array, /imu/raw_block)."""
    lost_before: int = 0
    """Samples known to be missing before the first one (a damaged first chunk, or what a
    repair left out there): the counter cannot show them."""
    lost_after: int = 0
    """Samples known to be missing after the last one (as ``lost_before``)."""
    lost_messages: dict[str, int] = field(default_factory=dict)
    """Messages lost to damage, per topic (samples, ground truth, pose annotations; only
    topics that lost any): the summary's count minus those read, or the gaps in the
    channel's sequence numbers, plus what a repair of this file recorded it left out."""
    notes: list[str] = field(default_factory=list)
    """What the reader found wrong besides lost data (a damaged metadata value it did not use,
    a damaged pose annotation it skipped): the reader warns them, ``imucal info`` prints them."""
    restarts: list[int] = field(default_factory=list)
    """The samples (indices, ascending) at which the device restarted mid-recording: its
    counter and its clock began again while the host's log time went on (a brown-out, a reset
    button). Each starts a run of its own; the runs are joined on the host's clock
    (docs/session-format.md, "A device that restarts")."""

    @property
    def samples(self) -> int:
        return int(self.raw.shape[0])

    def unwrapped_counter(self) -> np.ndarray:
        """The device counter as int64, unwrapped across 2³² rollovers, starting where it starts,
        and continued across the device's restarts (:attr:`restarts`): each later run's counter
        goes on from one past the run before's last, so a restart is no step back and counts no
        sample as dropped (:func:`continued_counter`)."""
        return continued_counter(self.counter, self.restarts)

    def runs(self) -> list[slice]:
        """The samples of each run between the device's restarts (one slice without any)."""
        return run_slices(self.samples, self.restarts)

    def pose_rows(self, pose: Pose, counter: np.ndarray | None = None) -> tuple[int, int]:
        """The rows [a, b) of a pose annotation's counters (``counter``: the
        :meth:`unwrapped_counter`, when at hand). After a restart of the device its counters
        repeat from run to run: the pose is taken in the last run holding its first counter
        that began no later than the pose's message was logged (capture writes it when the
        pose ends), else the first run holding it."""
        if not self.restarts:
            c = self.unwrapped_counter() if counter is None else counter
            return (int(np.searchsorted(c, pose.start_counter, side="left")),
                    int(np.searchsorted(c, pose.stop_counter, side="right")))
        found: list[tuple[int, int, int]] = []
        for run in self.runs():
            u = unwrap_counter(self.counter[run])
            if u.size and u[0] <= pose.start_counter <= u[-1]:
                found.append((int(self.log_time_ns[run.start]) if len(self.log_time_ns) else 0,
                              run.start + int(np.searchsorted(u, pose.start_counter, "left")),
                              run.start + int(np.searchsorted(u, pose.stop_counter, "right"))))
        if not found:
            return 0, 0
        logged = [f for f in found if pose.log_time_ns is not None and f[0] <= pose.log_time_ns]
        _, a, b = (logged or found)[-1 if logged else 0]
        return a, b

    @property
    def dropped(self) -> int:
        """Samples lost: gaps in the device counter, and those known to be missing before the
        first and after the last sample (``lost_before``, ``lost_after``)."""
        edges = self.lost_before + self.lost_after
        c = self.unwrapped_counter()
        if c.size < 2:
            return edges
        return int(c[-1] - c[0] + 1 - c.size) + edges


def unwrap_counter(counter: np.ndarray) -> np.ndarray:
    """uint32 device counter → int64, continuing across rollovers: each step is taken modulo
    2³² into [−2³¹, 2³¹), so a real rollover (from near 2³²−1 to near 0) steps forward and a
    counter that steps back by less than half the range (chunks out of order, finding R6-1)
    steps back — it is never read as a rollover and ~2³² dropped samples."""
    c = np.asarray(counter, dtype=np.int64)
    if c.size == 0:
        return c
    half = 1 << 31
    steps = (np.diff(c) + half) % (1 << 32) - half
    out = np.empty_like(c)
    out[0] = c[0]
    np.cumsum(steps, out=out[1:])
    out[1:] += c[0]
    return out


def counter_steps_forward(counter: np.ndarray) -> bool:
    """Whether every step of the uint32 device ``counter`` is forward — 1 to 2³¹ − 1 modulo
    2³², the steps :func:`unwrap_counter` makes positive — without unwrapping it (a load's check
    that its rows are in order: a pass over the counter, block by block through a small buffer,
    instead of an int64 copy and its cumulative sum)."""
    c = np.asarray(counter)
    if c.dtype != np.uint32:
        c = c.astype(np.uint32)
    n = c.size - 1
    if n < 1:
        return True
    limit = np.uint32((1 << 31) - 1)
    step = 1 << 16
    d = np.empty(min(step, n), np.uint32)
    for a in range(0, n, step):
        b = min(a + step, n)
        x = d[: b - a]
        np.subtract(c[a + 1 : b + 1], c[a:b], out=x)  # modulo 2³²
        x -= np.uint32(1)
        if not bool((x < limit).all()):
            return False
    return True


def run_slices(n: int, restarts: list[int] | np.ndarray) -> list[slice]:
    """The ``n`` rows split at ``restarts`` (ascending row indices where a run begins)."""
    edges = [0, *[int(i) for i in restarts if 0 < int(i) < n], n]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def continued_counter(counter: np.ndarray, restarts: list[int] | np.ndarray,
                      shifts: list[int] | None = None) -> np.ndarray:
    """:func:`unwrap_counter` of each run between ``restarts`` (row indices where the device's
    counter began again), each later run shifted to go on from one past the run before's last
    value: a restart is neither a step back nor dropped samples. ``shifts``: the runs' shifts
    to use instead (:func:`run_shifts` of the samples, for the ground truth's rows)."""
    if not len(restarts):
        return unwrap_counter(counter)
    out = np.empty(len(counter), np.int64)
    runs = run_slices(len(counter), restarts)
    if shifts is None:
        shifts = run_shifts(counter, restarts)
    for run, shift in zip(runs, shifts, strict=False):
        out[run] = unwrap_counter(counter[run]) + shift
    return out


def run_shifts(counter: np.ndarray, restarts: list[int] | np.ndarray) -> list[int]:
    """What :func:`continued_counter` adds to each run's unwrapped counter."""
    shifts, last = [], None
    for run in run_slices(len(counter), restarts):
        u = unwrap_counter(counter[run])
        shift = 0 if last is None else last + 1 - int(u[0])
        shifts.append(shift)
        last = int(u[-1]) + shift
    return shifts
