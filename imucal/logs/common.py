"""What the flight-log readers share: the list of IMU sources a log holds, choosing one, the
FRD → sensor frame conversion, the log's attitude as a reference, and the step to ImuData.

Frames (docs/conventions.md §2): PX4 and ArduPilot log in the FRD body frame (flat and level the
accelerometer reads (0, 0, −g)); imucal's sensor frame reads +g on z, so vectors convert as
(x, −y, −z). Their attitude rotates body FRD into NED; imucal's rotates sensor into ENU, so
q_imucal = q(NED→ENU) ⊗ q(FRD→NED) ⊗ q(sensor→FRD).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from imucal.algo import quaternion as quat
from imucal.algo.median import median
from imucal.errors import ImucalError

FRD_TO_SENSOR = np.array([1.0, -1.0, -1.0])
"""Per-axis signs taking FRD body-frame vectors into imucal's sensor frame."""
FRD_FRAME_NOTE = ("FRD body frame converted to imucal's sensor frame as (x, −y, −z) "
                  "(docs/conventions.md §2)")
_H = math.sqrt(0.5)
Q_SENSOR_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])
"""π about x: (x, y, z)_sensor → (x, −y, −z)_FRD (its own inverse)."""
Q_NED_TO_ENU = np.array([0.0, _H, _H, 0.0])
"""π about (1, 1, 0)/√2: (n, e, d) → (e, n, −d)."""

ROS_BAG_FORMATS = ("ros1 bag", "ros2 bag")
"""The formats a ROS bag reads as (:func:`imucal.logs.rosbag.bag_format`): its samples are the
ROS topic's, sorted by stamp where the bag recorded them out of order."""

GAP_FACTOR = 1.5
"""A step longer than this many median sample periods is a gap (samples missing)."""


@dataclass(frozen=True)
class SourceSelection:
    """Which IMU stream of a log to read: ``imu`` an instance number (0, 1, 2 …), ``topic`` a
    topic / message name (``sensor_combined``, ``sensor_accel``, ``IMU``, ``ACC``, ``ISBH``,
    ``/imu/data`` …). None picks the highest-rate source with both accelerometer and gyro."""

    imu: int | None = None
    topic: str | None = None


DEFAULT_SELECTION = SourceSelection()


@dataclass
class Source:
    """One IMU stream a log holds (as ``imucal info`` lists it)."""

    topic: str
    """The family: sensor_combined, sensor_accel, sensor_accel_fifo, IMU, ACC, ISBH, a ROS topic."""
    instance: int | None
    """Instance (PX4 multi_id, ArduPilot IMU number, ROS: order of the Imu topics); None for a
    stream that is not one physical sensor (PX4 sensor_combined: the selected IMU)."""
    samples: int
    rate_hz: float
    accel: bool
    gyro: bool
    temperature: bool
    duration_s: float
    gaps: int
    names: tuple[str, ...] = ()
    """The logged topics / messages read for it (e.g. sensor_accel + sensor_gyro, IMU2)."""
    device_id: str = ""

    @property
    def label(self) -> str:
        inst = "" if self.instance is None else f"[{self.instance}]"
        return f"{'+'.join(self.names) or self.topic}{inst}"

    def matches(self, sel: SourceSelection) -> bool:
        if sel.imu is not None and self.instance != sel.imu:
            return False
        if sel.topic is not None:
            t = sel.topic.strip()
            return t == self.topic or t in self.names
        return True

    def to_json(self) -> dict:
        return {"topic": self.topic, "instance": self.instance, "names": list(self.names),
                "samples": self.samples,
                # unknown (fewer than 2 samples): null, not 0 (docs/conventions.md §3.7)
                "rate_hz": self.rate_hz if math.isfinite(self.rate_hz) and self.rate_hz > 0
                else None, "accel": self.accel,
                "gyro": self.gyro, "temperature": self.temperature,
                "duration_s": self.duration_s, "gaps": self.gaps, "device_id": self.device_id}


@dataclass
class LogImu:
    """One source of a log read out: times on the log's own clock, values in imucal's frame."""

    t_s: np.ndarray
    """s on the log's time base (PX4/ArduPilot: since boot; ROS: since the Unix epoch)."""
    accel: np.ndarray
    gyro: np.ndarray
    temp: np.ndarray | None
    source: Source
    sources: list[Source]
    format: str
    frame: str
    time_base: str
    attitude_t_s: np.ndarray | None = None
    attitude_q: np.ndarray | None = None
    """N×4, sensor → ENU (converted), or None when the log has no attitude estimate."""
    attitude_topic: str = ""
    metadata: dict[str, str] = field(default_factory=dict)
    """Board, software, sensor ids, logged rates, relevant parameters (strings)."""
    notes: list[str] = field(default_factory=list)
    """How the samples were made (conversions, interpolations)."""
    warnings: list[str] = field(default_factory=list)
    """Damage: corrupt or truncated parts, dropouts (printed as warnings by the commands)."""
    t_base_ns: int = 0
    """The log clock at t_s = 0, ns (ROS bags: the first stamp, so that t_s keeps µs resolution)."""
    topics: list[str] = field(default_factory=list)
    """Every topic / message type the log holds (for `info` and for errors)."""
    dead: list = field(default_factory=list)
    """The dead stretches :func:`to_imu_data` left out (imucal.io.imu_data.DeadStretch)."""


@dataclass(frozen=True)
class LostSource:
    """An IMU source the log holds but that cannot be read: its definition (a ULog format, a
    DataFlash FMT record) is damaged, so its records do not decode or lack the IMU's fields."""

    label: str
    """As a Source's label would read (``sensor_combined``, ``IMU[0]``, ``ACC`` …)."""
    topic: str
    """The family --topic names (sensor_combined, sensor_accel, IMU, ACC …)."""
    instance: int | None
    """The instance --imu names; None when unknown (a damaged definition hides it)."""
    reason: str
    """What is wrong, e.g. ``no gyro_rad[3] field in its format definition (damaged
    definition?)``."""
    held: str = ""
    """What it holds as far as known (``1298 samples at 200.0 Hz``, ``45 records``)."""

    def matches(self, sel: SourceSelection) -> bool:
        if sel.imu is not None and self.instance is not None and self.instance != sel.imu:
            return False
        if sel.topic is not None:
            return sel.topic.strip() in (self.topic, self.label.split("[")[0])
        return True

    def named(self) -> str:
        return f"{self.label} ({self.held})" if self.held else self.label

    def describe(self) -> str:
        return f"{self.named()} cannot be read: {self.reason}"


def _name_bytes(name: str) -> bytes:
    """A name's bytes (pymavlink writes a byte it cannot decode as a ``\\xNN`` escape)."""
    if "\\x" in name:
        try:
            return name.encode("latin-1").decode("unicode_escape").encode("latin-1")
        except (UnicodeError, ValueError):
            pass
    return name.encode("latin-1", "replace")


def one_bit_apart(a: str, b: str) -> bool:
    """Two names that differ in exactly one bit (NUL-padded to the longer: a flipped bit in a
    fixed-width name field); such a name in a definition is a damaged name."""
    x, y = _name_bytes(a), _name_bytes(b)
    n = max(len(x), len(y))
    diff = [p ^ q for p, q in zip(x.ljust(n, b"\0"), y.ljust(n, b"\0"), strict=True) if p != q]
    return len(diff) == 1 and diff[0] & (diff[0] - 1) == 0


def near_name(want: str, names) -> str | None:
    """The first of ``names`` that is a damaged spelling of ``want``: one bit from it, or it
    without one character (pyulog drops a byte that does not decode: 't' with its top bit
    set), or None."""
    return next((n for n in names if one_bit_apart(want, n) or (
        len(n) == len(want) - 1 and any(want[:i] + want[i + 1:] == n
                                        for i in range(len(want))))), None)


def _damage_listing(lost: list[LostSource]) -> str:
    """The lost sources, those lost for the same reason together."""
    by: dict[str, list[LostSource]] = {}
    for x in lost:
        by.setdefault(x.reason, []).append(x)
    return "; ".join(f"{', '.join(x.named() for x in group)} cannot be read: {reason}"
                     for reason, group in by.items())


def choose(sources: list[Source], sel: SourceSelection, file: str, topics: list[str],
           lost: list[LostSource] | None = None, damage: str = "") -> Source:
    """The source ``sel`` names, else the highest-rate one with both accelerometer and gyro
    (physical instances before a combined stream at the same rate). ``lost`` are the sources
    the log holds but that cannot be read, and ``damage`` what the reader found wrong with the
    file (both word the errors: a damaged file is not a logger configuration to change)."""
    lost = lost or []
    full = [s for s in sources if s.accel and s.gyro and s.samples > 0]
    if not full:
        if lost or damage:
            what = "; ".join(x for x in (damage, _damage_listing(lost)) if x)
            raise ImucalError(f"{file}: the file is damaged ({what}): no IMU source with "
                              "accelerometer and gyro could be read from it; use an undamaged "
                              "copy of the log")
        listing = ", ".join(topics[:40]) + (" …" if len(topics) > 40 else "")
        raise ImucalError(f"{file}: no IMU data with both accelerometer and gyro (it holds: "
                          f"{listing or 'nothing'}); log the IMU topics and record again")
    if sel.imu is None and sel.topic is None:
        return _first_best(full)
    pick = [s for s in full if s.matches(sel)]
    if not pick:
        avail = "; ".join(f"{s.label} ({s.samples} samples, {s.rate_hz:.1f} Hz)" for s in full)
        what = " ".join(x for x in (sel.topic and f"--topic {sel.topic}",
                                    sel.imu is not None and f"--imu {sel.imu}") if x)
        hit = [x for x in lost if x.matches(sel)]
        if hit:
            raise ImucalError(f"{file}: {what} names a source that cannot be read: "
                              f"{_damage_listing(hit)}; the readable ones: {avail}")
        raise ImucalError(f"{file}: no IMU source matches {what}; it has: {avail}")
    return _first_best(pick)


SPAN_TIE = (0.01, 10)
"""Sources of the top rate whose spans fall short of the longest by at most 1 % of it or 10
sample periods (damage at an end of a short log) are tied."""


def _first_best(full: list[Source]) -> Source:
    """The highest-rate source (to 0.1 Hz); among those, the ones that span the recording (at
    most :data:`SPAN_TIE` less than the longest: an IMU that failed early is not one); among those,
    a physical instance before a combined stream, then the lowest instance, then the first
    listed. Not the sample count: damage that costs one instance a sample must not switch the
    read to another sensor (session 10, T10-2: IMU 44, IMU2 45 samples)."""
    top = max(round(s.rate_hz, 1) for s in full)
    best = [s for s in full if round(s.rate_hz, 1) == top]
    span = max(s.duration_s for s in best)
    short = max(SPAN_TIE[0] * span, SPAN_TIE[1] / top if top > 0 else 0.0)
    best = [s for s in best if s.duration_s >= span - short]
    return min(best, key=lambda s: (s.instance is None, s.instance or 0))


def cut_in_definitions(file: str, size: int, defines: list[str] | None = None) -> ImucalError:
    """A log that ends inside its format definitions, before any data (a copy that stopped
    early: not a logging configuration to change; session 6 T6-15); ``defines``: the IMU
    sources whose formats it did define."""
    what = f"; it defines the format of {', '.join(defines)}" if defines else ""
    return ImucalError(f"{file}: the file is cut short at byte {size} inside its format "
                       f"definitions (before any data{what}): no IMU data to read; copy the "
                       "whole log again")


def lost_warning(lost: list[LostSource], src: Source, sel: SourceSelection) -> str | None:
    """The warning for the sources skipped as unreadable: which were lost and why, and which
    source is read instead (None when nothing was lost)."""
    if not lost:
        return None
    default = sel.imu is None and sel.topic is None
    other = [x.label for x in lost if x.instance is not None and src.instance is not None
             and x.instance != src.instance]
    also = f" — another sensor than {', '.join(other)}" if default and other else ""
    how = "instead" if default else "(as selected)"
    return (f"{_damage_listing(lost)}; reading {src.label} {how}, {src.samples} samples at "
            f"{src.rate_hz:.1f} Hz{also}")


def gap_counter(n: int, gaps: np.ndarray) -> np.ndarray:
    """Sample numbers (int64) with the gaps' missing samples skipped: what a device counter
    would have read (the counter an import stores, imucal/logs/import_session.py)."""
    c = np.arange(n, dtype=np.int64)
    if len(gaps):
        step = np.zeros(n, np.int64)
        step[gaps[:, 0]] = gaps[:, 1]
        c += np.cumsum(step)
    return c


def rate_and_gaps(t_s: np.ndarray) -> tuple[float, np.ndarray]:
    """Rate (Hz) and the gaps, G×2 (index i, samples missing between i−1 and i): steps longer
    than GAP_FACTOR median periods are gaps of round(step / median) − 1 (at least 1) samples.
    The rate is that of the sample clock: 1 / the least-squares slope of the times against
    :func:`gap_counter` (imucal.algo.timebase.fit_timebase), the same figure a session imported
    from the log reports, rather than 1 / the median step (which a log whose steps jitter about
    the nominal period, e.g. PX4 at 4.0 and 4.8 ms, overstates). Stamps out of sequence
    (:func:`out_of_sequence`, which the reader drops) are left out first: the gaps' indices are
    then those of the rows kept."""
    from imucal.algo.timebase import fit_timebase

    if t_s.size < 2:
        return 0.0, np.zeros((0, 2), np.int64)
    if not bool(np.all(np.diff(t_s) > 0)):  # the stamps the reader keeps (out_of_sequence):
        t_s = t_s[~out_of_sequence(t_s)]  # a damaged stamp's jump is no sample clock's
        if t_s.size < 2:
            return 0.0, np.zeros((0, 2), np.int64)
    dt = np.diff(t_s)
    period = float(median(dt))
    if not period > 0:
        return 0.0, np.zeros((0, 2), np.int64)
    idx = np.flatnonzero(dt > GAP_FACTOR * period)
    missing = np.maximum(np.rint(dt[idx] / period).astype(np.int64) - 1, 1)
    gaps = np.stack([idx + 1, missing], axis=-1).astype(np.int64)
    slope = fit_timebase(gap_counter(t_s.size, gaps), np.asarray(t_s, float) * 1e6).period_s
    return 1.0 / (slope if np.isfinite(slope) and slope > 0 else period), gaps


def describe_stream(t_s: np.ndarray) -> tuple[float, float, int]:
    """(rate_hz, duration_s, gap count) of a stream's timestamps."""
    rate, gaps = rate_and_gaps(t_s)
    dur = float(t_s[-1] - t_s[0]) if t_s.size > 1 else 0.0
    return rate, dur, int(len(gaps))


def frd_to_sensor(v: np.ndarray) -> np.ndarray:
    """FRD body-frame vectors (…×3) in imucal's sensor frame."""
    return np.asarray(v, float) * FRD_TO_SENSOR


def frd_ned_to_sensor_enu(q_frd_ned: np.ndarray) -> np.ndarray:
    """A flight controller's attitude (scalar first, body FRD → NED) as imucal's (sensor →
    ENU): q(NED→ENU) ⊗ q ⊗ q(sensor→FRD)."""
    q = quat.normalize(np.asarray(q_frd_ned, float))
    return quat.multiply(quat.multiply(np.broadcast_to(Q_NED_TO_ENU, q.shape), q),
                         np.broadcast_to(Q_SENSOR_TO_FRD, q.shape))


def is_frd_log(data) -> bool:
    """ImuData read from an FRD flight log (PX4, ArduPilot), converted to the sensor frame."""
    return data.log_info is not None and data.log_info.get("frame") == FRD_FRAME_NOTE


def log_source(data) -> str | None:
    """The flight-log source ImuData was read from, worded as `info`'s ``source`` row and
    `import`'s summary word it (``<format>:<label>``: ``PX4 ULog:sensor_combined``,
    ``ArduPilot DataFlash:IMU2[1]``, ``PX4 ULog:sensor_accel+sensor_gyro[0]``): which of the
    log's sources, and which instance, a command's figures are of (docs/flight-logs.md). None
    for a session or a CSV, which hold one stream."""
    return str(data.source) if data is not None and data.log_info is not None else None


def converted_from_frd(data) -> bool:
    """ImuData whose samples were FRD (a PX4/ArduPilot log, or a session imported from one)
    and were converted to the sensor frame: what ``export --frame log`` can convert back."""
    return is_frd_log(data) or getattr(data, "frame_note", None) == FRD_FRAME_NOTE


class FrdCorrection(TypedDict):
    """One sensor's correction in the FRD frame (corrected = matrix @ (measured − bias))."""

    bias: list[float]
    matrix: list[list[float]]


class _FrdCalibrationBase(TypedDict):
    frame: str
    model: str


class FrdCalibration(_FrdCalibrationBase, total=False):
    """The calibration file's ``log_frame`` object (docs/conventions.md): accel and gyro only
    when the calibration has them."""

    accel: FrdCorrection
    gyro: FrdCorrection


def _correction_in_frd(cal: dict, sensor: str) -> FrdCorrection | None:
    """cal[sensor]'s {bias, matrix} with M = diag(1, −1, −1): b_FRD = M·b, C_FRD = M·C·M."""
    if sensor not in cal or "bias" not in cal[sensor]:
        return None
    m = FRD_TO_SENSOR
    b = np.asarray(cal[sensor]["bias"], float)
    c = np.asarray(cal[sensor].get("matrix", np.eye(3)), float)
    return {"bias": (m * b).tolist(), "matrix": (m[:, None] * c * m[None, :]).tolist()}


def calibration_in_frd(cal: dict) -> FrdCalibration:
    """A calibration file's accel/gyro {bias, matrix} (sensor frame, corrected = C·(m − b)) in
    the FRD frame a flight controller uses: with M = diag(1, −1, −1), b_FRD = M·b and
    C_FRD = M·C·M (the same correction, written for FRD readings)."""
    out: FrdCalibration = {"frame": "FRD (x forward, y right, z down)",
                           "model": "corrected = matrix @ (measured - bias)"}
    accel, gyro = _correction_in_frd(cal, "accel"), _correction_in_frd(cal, "gyro")
    if accel is not None:
        out["accel"] = accel
    if gyro is not None:
        out["gyro"] = gyro
    return out


def euler_deg_to_q(roll_deg, pitch_deg, yaw_deg) -> np.ndarray:
    """ZYX Euler angles in degrees (ArduPilot ATT: body FRD relative to NED) → quaternion."""
    return quat.from_euler(np.radians(roll_deg), np.radians(pitch_deg), np.radians(yaw_deg))


def attitude_on(t: np.ndarray, t_ref: np.ndarray | None, q_ref: np.ndarray,
                max_gap_s: float = 0.5) -> np.ndarray:
    """The reference attitude slerped onto times ``t``; NaN outside it and where its own
    samples are more than ``max_gap_s`` apart."""
    out = np.full((t.size, 4), np.nan)
    if t_ref is None or len(t_ref) < 2:
        return out
    order = np.argsort(t_ref, kind="stable")
    t_ref, q_ref = t_ref[order], q_ref[order]
    i = np.clip(np.searchsorted(t_ref, t) - 1, 0, len(t_ref) - 2)
    span = t_ref[i + 1] - t_ref[i]
    s = np.clip((t - t_ref[i]) / np.where(span > 0, span, 1), 0, 1)
    q0, q1 = q_ref[i], q_ref[i + 1]
    q1 = np.where((np.sum(q0 * q1, axis=1) < 0)[:, None], -q1, q1)  # the short way round
    q = quat.slerp(q0, q1, s)
    ok = (t >= t_ref[0]) & (t <= t_ref[-1]) & (span <= max_gap_s)
    out[ok] = q[ok]
    return out


EDGE_JUMP_PERIODS = 1000
EDGE_JUMP_S = 1.0
"""A first or last sample alone beyond a step of more than this many median periods (and
seconds) is a corrupt time stamp, not a recording that resumed for one sample."""


def out_of_sequence(t: np.ndarray) -> np.ndarray:
    """The samples whose time stamps break the log's sequence (True = drop), so that the rest
    increases strictly. At each step back (a time equal to or before the previous one) the
    shorter side is dropped: the samples before the step that lie after it (a stamp that jumped
    ahead and the next sample came back) or those from the step on that lie before the previous
    stamp (a stamp set back, or repeated); on a tie the later ones. A jump ahead that the next
    samples do not come back from is a real gap and is kept. A first or last sample alone beyond
    ``EDGE_JUMP_PERIODS`` median periods (and ``EDGE_JUMP_S``) is dropped too: there is no next
    sample to come back, and one sample is not a recording that resumed."""
    n = t.size
    bad = np.zeros(n, bool)
    if n < 2:
        return bad
    for s in (np.flatnonzero(np.diff(t) <= 0) + 1).tolist():  # few, and only in damaged logs
        if bad[s]:
            continue
        kept_before = np.flatnonzero(~bad[:s])
        if not kept_before.size:
            continue
        p = int(kept_before[-1])
        if t[p] < t[s]:
            continue  # an earlier drop resolved it
        ahead = t[kept_before] >= t[s]
        back = kept_before[kept_before.size - int(np.argmin(ahead[::-1])):] if not ahead.all() \
            else kept_before
        rest = t[s:] <= t[p]
        fwd = int(np.argmin(rest)) if not rest.all() else n - s
        if back.size < fwd:
            bad[back] = True
        else:
            bad[s:s + fwd] = True
    k = np.flatnonzero(~bad)
    if k.size >= 3:
        d = np.diff(t[k])
        jump = max(EDGE_JUMP_S, EDGE_JUMP_PERIODS * float(median(d)))
        if d[0] > jump:
            bad[k[0]] = True
        if d[-1] > jump:
            bad[k[-1]] = True
    return bad


def clean_aux(t: np.ndarray, v: np.ndarray, name: str, kind: str, out: list[str],
              ) -> tuple[np.ndarray, np.ndarray]:
    """A stream interpolated onto the IMU samples (a gyro topic onto the accelerometer's
    instants, a temperature onto another topic's samples) without its samples whose values no
    IMU measures or whose time stamps are out of sequence (one corrupt stamp would otherwise
    stretch the interpolation over the whole log); ``out`` is told how many were skipped."""
    from imucal.io.load import LOG_GYRO_LIMIT_DPS, beyond_limits, impossible_log_samples

    t = np.asarray(t, float)
    v = np.asarray(v, float)
    if kind == "gyro":
        bad = beyond_limits(v, np.radians(LOG_GYRO_LIMIT_DPS))
    else:
        bad = impossible_log_samples(np.zeros((t.size, 3)), np.zeros((t.size, 3)), v)["temp"]
    if placeholder_temperature(v) and kind != "gyro":
        return t, v  # all 0.0 / NaN: the source's own test says "no temperature"
    bad_t = np.zeros(t.size, bool)
    bad_t[~bad] = out_of_sequence(t[~bad])
    if bad.any() or bad_t.any():
        out.append(f"{name}: {int(bad.sum())} {kind} sample(s) with values no IMU measures and "
                   f"{int(bad_t.sum())} with a time stamp out of sequence skipped; the {kind} "
                   "is interpolated across them")
        keep = ~(bad | bad_t)
        t, v = t[keep], v[keep]
    return t, v


def placeholder_temperature(temp: np.ndarray | None) -> bool:
    """A temperature that is exactly 0.0 °C (or NaN) on every sample is a field the driver
    never filled (PX4 logs 0 for sensors without a temperature): no temperature."""
    if temp is None or not temp.size:
        return False
    v = np.asarray(temp, float)
    return bool(np.all(np.isnan(v)) or (np.all(v == 0.0)))


def _first(t: np.ndarray, mask: np.ndarray, t_base_ns: int, stamp_bad: bool = False) -> str:
    """Where the first dropped sample is: its number in the source and its log time (for a
    corrupt stamp, that of the sample before it)."""
    i = int(np.flatnonzero(mask)[0])
    if stamp_bad and i > 0:
        return (f"first: sample {i + 1} of {t.size}, after log time "
                f"{t_base_ns * 1e-9 + float(t[i - 1]):.6f} s")
    return f"first: sample {i + 1} of {t.size}, log time {t_base_ns * 1e-9 + float(t[i]):.6f} s"


def _clean(log: LogImu, t: np.ndarray) -> np.ndarray:
    """Drop the samples no IMU produced (values beyond any IMU's range, non-finite, impossible
    temperatures) and those whose time stamps break the sequence, each named in a warning; the
    dropped samples become gaps. Returns the kept times; log's arrays are cut to match."""
    from imucal.io.load import (
        LOG_ACCEL_LIMIT_G,
        LOG_GYRO_LIMIT_DPS,
        LOG_TEMP_LIMITS_C,
        impossible_log_samples,
    )

    label = log.source.label
    if log.temp is not None and placeholder_temperature(log.temp):
        what = "NaN" if np.isnan(log.temp[0]) else "exactly 0.0 °C"
        log.notes.append(f"{label}: the temperature is {what} on every sample (a placeholder "
                         "the driver never filled): taken as no temperature")
        log.temp = None
        log.source.temperature = False
    masks = impossible_log_samples(log.accel, log.gyro, log.temp)
    value_bad = np.zeros(t.size, bool)
    for m in masks.values():
        value_bad |= m
    if value_bad.any():
        words = {"accel": f"accelerometer non-finite or beyond ±{LOG_ACCEL_LIMIT_G:g} g",
                 "gyro": f"gyro non-finite or beyond ±{LOG_GYRO_LIMIT_DPS:g} deg/s",
                 "accel0": "accelerometer exactly 0 on three axes amid samples that are not "
                           "(a zeroed record)",
                 "gyro0": "gyro exactly 0 on three axes amid samples that are not",
                 "temp": "temperature non-finite or outside "
                         f"{LOG_TEMP_LIMITS_C[0]:g}…{LOG_TEMP_LIMITS_C[1]:g} °C"}
        parts = ", ".join(f"{int(m.sum())} {words[k]}" for k, m in masks.items() if m.any())
        log.warnings.append(
            f"{label}: {int(value_bad.sum())} sample(s) with values no IMU measures dropped "
            f"({parts}; {_first(t, value_bad, log.t_base_ns)}): corrupt records (the log format "
            "carries no checksum); counted as gaps")
    keep = ~value_bad
    time_bad = np.zeros(t.size, bool)
    time_bad[keep] = out_of_sequence(t[keep])
    if time_bad.any():
        log.warnings.append(
            f"{label}: {int(time_bad.sum())} sample(s) with a time stamp out of sequence "
            "dropped (repeated, going back, or jumping ahead with the next sample coming back; "
            f"{_first(t, time_bad, log.t_base_ns, True)}): corrupt time stamps; counted as gaps")
    keep &= ~time_bad
    if not keep.all():
        t, log.accel, log.gyro = t[keep], log.accel[keep], log.gyro[keep]
        if log.temp is not None:
            log.temp = log.temp[keep]
    return _drop_dead(log, t, np.flatnonzero(keep), keep.size)


def _drop_dead(log: LogImu, t: np.ndarray, numbers: np.ndarray, n_read: int) -> np.ndarray:
    """The samples kept without the sensor's dead stretches (all six axes repeating one
    sample's values: imucal.io.load.dead_stretches), left out as a captured session's are —
    the same test, words and counting (imucal.io.load.left_out_dead: a gap inside the log,
    lost at an end, in ``log.dead``) — each a warning naming its log time and its sample number
    in the source (``numbers``: the samples' own among the ``n_read`` read). Returns the kept
    times; log's arrays are cut to match."""
    from imucal.io.load import dead_stretches, left_out_dead

    found = dead_stretches(log.accel, log.gyro, t)
    if not found:
        return t
    log_t = t + log.t_base_ns * 1e-9

    def at(k: int) -> str:
        return f"log time {log_t[k]:.3f} s (sample {int(numbers[k]) + 1:,} of {n_read:,})"

    keep, dead = left_out_dead(found, lambda i: np.r_[log.accel[i], log.gyro[i]], t,
                               log.source.label, at)
    log.warnings.extend(d.warning for d in dead)
    log.dead.extend(dead)
    t, log.accel, log.gyro = t[keep], log.accel[keep], log.gyro[keep]
    if log.temp is not None:
        log.temp = log.temp[keep]
    return t


def _dead_gaps_exact(gaps: np.ndarray, dead: list) -> np.ndarray:
    """``gaps`` (from the log's times) with the gap a dead stretch left counted as the samples
    it left out, which are known exactly, where the times' estimate is that count within the
    log's jitter (a step of PX4's 4.0 / 4.8 ms makes 401 samples read 405); a longer step
    there (the logger lost samples too) is left to the times."""
    for d in dead:
        hit = np.flatnonzero(gaps[:, 0] == d.row) if d.at == "gap" else np.zeros(0, np.int64)
        if len(hit) and abs(int(gaps[hit[0], 1]) - d.samples) <= max(2, 0.05 * d.samples):
            gaps = gaps.copy()
            gaps[hit[0], 1] = d.samples
    return gaps


def to_imu_data(log: LogImu, name: str, shown: str = ""):
    """ImuData (t from the first sample; the log time of t = 0 in log_info) for the analyses.
    Samples no IMU produced and time stamps out of sequence are dropped with a warning
    (:func:`_clean`); the source's figures are those of the samples kept."""
    from imucal.io.imu_data import ImuData

    t = np.asarray(log.t_s, float)
    if log.format in ROS_BAG_FORMATS:  # messages may arrive out of stamp order: not damage
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(t.size)):
            log.notes.append("samples were out of time order in the bag; sorted")
            t, log.accel, log.gyro = t[order], log.accel[order], log.gyro[order]
            if log.temp is not None:
                log.temp = log.temp[order]
    n_read = t.size
    t = _clean(log, t)
    if t.size == 0:
        raise ImucalError(f"{shown or name}: the source {log.source.label} holds no samples")
    if t.size != n_read:
        rate_s, dur_s, gaps_s = describe_stream(t)
        log.source.samples, log.source.rate_hz = int(t.size), rate_s
        log.source.duration_s, log.source.gaps = dur_s, gaps_s
    from imucal.io.rate_change import rate_change_text

    changed = rate_change_text(t, log.t_base_ns * 1e-9, clock="log time ")
    if changed:  # read at one rate, the rest would be gaps (docs/conventions.md §3.1)
        log.warnings.append(
            f"{log.source.label}: the sample rate changes mid-way ({changed}): read at one "
            "rate, the rest counts as dropped samples and the filters integrate it at the wrong "
            "period — imucal export it and split the CSV at those times, or resample it to one "
            "rate")
    rate, gaps = rate_and_gaps(t)
    gaps = _dead_gaps_exact(gaps, log.dead)
    ref = None
    if log.attitude_q is not None:
        ref = attitude_on(t, log.attitude_t_s, log.attitude_q)
    info = {
        "format": log.format,
        "source": log.source.to_json(),
        "sources": [s.to_json() for s in log.sources],
        "frame": log.frame,
        "time_base": log.time_base,
        "t0_log_s": log.t_base_ns * 1e-9 + float(t[0]),
        "t0_log_ns": int(log.t_base_ns + round(float(t[0]) * 1e9)),
        "attitude": log.attitude_topic or None,
        "metadata": log.metadata,
        "topics": log.topics,
        "warnings": list(log.warnings),
        "notes": list(log.notes),
    }
    lost_before = log.dead[0].samples if log.dead and log.dead[0].at == "start" else 0
    lost_after = log.dead[-1].samples if log.dead and log.dead[-1].at == "end" else 0
    return ImuData(
        t=t - t[0], accel=log.accel, gyro=log.gyro, temp=log.temp, rate_hz=float(rate),
        source=f"{log.format}:{log.source.label}", name=name, gaps=gaps,
        lost_before=lost_before, lost_after=lost_after, dead_stretches=list(log.dead),
        notes=list(log.warnings) + list(log.notes), log_reference_q=ref, log_info=info,
        ros_topic=log.source.topic if log.format in ROS_BAG_FORMATS else None,
    )


def parameter_text(value: float) -> str:
    """A log parameter as text: an integral value as an integer (an id such as ArduPilot's
    INS_ACC_ID = 1246730 is not 1.24673e+06), others in %g."""
    v = float(value)
    if math.isfinite(v) and v == int(v) and abs(v) < 2 ** 53:
        return str(int(v))
    return f"{v:g}"


BOOT_UID = re.compile(r"^(?P<board>\S+(?: \S+)*?) (?P<uid>[0-9A-Fa-f]{8}(?: [0-9A-Fa-f]{8}){2,3})$")
"""ArduPilot's boot message naming the board and its MCU's unique id (three or four 32-bit
words in hex, e.g. ``PX4v4 00360029 30365103 31323731``; ChibiOS boards:
``CubeOrange 00340030 3138510F 38383735``)."""


def boot_uid(messages: list[str]) -> tuple[str, str] | None:
    """(board, MCU UID) from the first boot message that names them, else None."""
    for m in messages:
        found = BOOT_UID.match(m.strip())
        if found is not None:
            return found["board"], found["uid"].upper()
    return None
