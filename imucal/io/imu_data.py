"""IMU data in SI units, as every analysis command receives it (from a session or a CSV)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imucal import mpu6050
from imucal.algo.timebase import DeviceClock, Timebase, device_clock_rate, fit_runs, fit_timebase
from imucal.session.model import (
    HOST_STAMPED,
    SensorConfig,
    Session,
    continued_counter,
    run_shifts,
    unwrap_counter,
    without_temperature,
)
from imucal.session.schema import ROS_IMU_TOPIC


@dataclass
class PoseSpan:
    """A still pose, as sample indices [start, stop)."""

    pose: int
    start: int
    stop: int
    label: str = ""
    expected_up: list[float] | None = None


@dataclass(frozen=True)
class DeadStretch:
    """A stretch of samples the loader left out because the sensor stopped measuring there
    (all six axes repeating one sample's values: imucal.io.load.dead_stretches; a captured
    session's, a flight log's), as its warning names it."""

    samples: int
    """How many samples were left out."""
    duration_s: float
    at: str
    """Where it was: "gap" (inside the recording), "start" or "end"."""
    row: int
    """The row of the data as loaded that follows it (the data's ``n`` at the end)."""
    where: str
    """Where it lay, as the warning words it (``from t = 30.001 s (sample 2,999) to …``)."""
    warning: str
    poses: tuple[tuple[str, int, int], ...] = ()
    """The annotated poses it took samples of: (name, samples lost, the pose's samples)."""


@dataclass
class ImuData:
    """Samples in SI units, sensor frame.

    ``t`` s from the first sample; ``accel`` N×3 m/s²; ``gyro`` N×3 rad/s; ``temp`` °C or None.
    ``gaps`` is G×2: (index i, samples missing between i−1 and i). ``truth_q`` (N×4, scalar first,
    sensor→world) when the data has ground truth.
    """

    t: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    temp: np.ndarray | None
    rate_hz: float
    source: str
    name: str
    gaps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    lost_before: int = 0
    """Samples known to be missing before the first (and ``lost_after``: after the last), which
    no gap can show: a session's damaged first or last chunk, or what its repair left out."""
    lost_after: int = 0
    config: SensorConfig | None = None
    truth_q: np.ndarray | None = None
    truth_omega: np.ndarray | None = None
    truth_params: dict | None = None
    poses: list[PoseSpan] = field(default_factory=list)
    saturated: np.ndarray | None = None
    """N×6 bool: the raw count sat at an int16 limit (sessions only)."""
    notes: list[str] = field(default_factory=list)
    ros_topic: str | None = None
    """The ROS topic that carries these samples as sensor_msgs/msg/Imu in SI, if the file has one
    (a session written with --ros-imu, a ROS 2 bag): what Kalibr's imu.yaml names."""
    log_reference_q: np.ndarray | None = None
    """N×4: a flight log's own attitude estimate (PX4 vehicle_attitude, ArduPilot ATT/AHR2) on
    the samples, converted to sensor → ENU (docs/conventions.md §2); ``--reference log``."""
    log_info: dict | None = None
    """What a flight log / bag held and which source was read (imucal.logs.common.LogInfo)."""
    frame_note: str | None = None
    """How the samples were brought into the sensor frame when they were not recorded in it: a
    session imported from a flight log keeps the log's conversion (``imucal.import`` ``frame``);
    a flight log read directly has it in ``log_info``."""
    import_metadata: dict | None = None
    """A session imported from a flight log: what the import recorded of the log (its format,
    source, parameters; the session's ``imucal.import`` metadata), else None."""
    load_warnings: list[str] = field(default_factory=list)
    """What is wrong with the input, one line each: damage the loader found in a session file
    (truncation, skipped chunks, how many samples were recovered) or a flight log, and a
    calibration applied outside its temperatures; commands print them once on stderr and in
    --json "warnings"."""
    path: str = ""
    """The input as the user named it (the path given on the command line): what errors about
    it name (``name`` is its file name, what the outputs record)."""
    t0_s: float = 0.0
    """The input's own clock at its first sample, s: a CSV's first t (``t`` is re-zeroed), so a
    reference CSV on the same clock is read on it (docs/conventions.md §3.2); 0 otherwise."""
    gyro_read_unit: str | None = None
    """The ``--gyro-unit`` a CSV's gyro was read in (rads, dps, counts); None for any other
    input (a slip of deg/s for rad/s: analysis/gyro_range_check.py)."""
    gyro_read_range_dps: int | None = None
    """The full-scale range (±deg/s, ``--gyro-range``) a CSV's gyro in counts was read with;
    None for any other input (what a wrong one looks like: analysis/gyro_range_check.py)."""
    device_clock: DeviceClock | None = None
    """How fast the device's clock (the one ``t`` is on) runs against the host's, from a
    session's host arrival stamps over the whole recording (:func:`session_device_clock`);
    None without them (a CSV, a flight log, a text capture or I2C, whose times are the host's)."""
    restarts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """The samples (indices) at which the device restarted mid-recording (a session's
    ``restarts``): each begins a segment, after a gap in ``t`` timed by the host's clock, and
    counts no dropped sample (docs/session-format.md, "A device that restarts")."""
    dead_stretches: list[DeadStretch] = field(default_factory=list)
    """The stretches the loader left out because the sensor stopped measuring there (each also
    a warning in ``load_warnings`` or the log's warnings): their samples are counted as dropped
    (gaps, ``lost_before`` / ``lost_after``); what calibrate names a lost pose by."""
    gyro_matrix_sigma: np.ndarray | None = None
    """The 1σ of each entry of the gyro matrix of the calibration applied to these samples
    (3×3, the calibration file's ``gyro.matrix_sigma``; zeros for a calibration with the
    simulator's true errors); None when none was applied or it gives none (a bias-only
    fit): what the quaternion filter's tilt anchors take for the gyro's remaining scale and
    cross-axis errors (imucal/filter_settings.py ``after_calibration``)."""

    @property
    def shown(self) -> str:
        """How errors name the input: the path as given, else its name."""
        return self.path or self.name

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def metadata(self) -> dict[str, Any]:
        """What is known about the recording besides its samples: name, source, rate, the
        sensor configuration, dropped samples, notes; the simulator's truth parameters and a
        flight log's description when present."""
        from dataclasses import asdict

        return {"name": self.name, "source": self.source, "rate_hz": self.rate_hz,
                "samples": self.n, "duration_s": self.duration_s, "dropped": self.dropped,
                "config": None if self.config is None else asdict(self.config),
                "poses": len(self.poses), "has_truth": self.truth_q is not None,
                "truth_params": self.truth_params, "log": self.log_info,
                "notes": list(self.notes)}

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n > 1 else 0.0

    @property
    def dropped(self) -> int:
        inside = int(self.gaps[:, 1].sum()) if len(self.gaps) else 0
        return inside + self.lost_before + self.lost_after

    def segments(self) -> list[slice]:
        """Contiguous runs of samples (no dropped samples inside, no restart of the device), in
        order."""
        cuts = [0, *self.cuts().tolist(), self.n]
        return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]

    def cuts(self) -> np.ndarray:
        """The samples (ascending indices) that begin a segment after the first: those after a
        gap, and those at which the device restarted."""
        gaps = self.gaps[:, 0] if len(self.gaps) else np.zeros(0, np.int64)
        if not len(self.restarts):
            return gaps.astype(np.int64)
        return np.union1d(gaps, self.restarts).astype(np.int64)


def gaps_from_counter(counter: np.ndarray) -> np.ndarray:
    """(index, missing) for every jump of an unwrapped counter by more than one."""
    d = np.diff(counter)
    idx = np.flatnonzero(d > 1)
    return np.stack([idx + 1, d[idx] - 1], axis=-1).astype(np.int64)


def from_session(session: Session, name: str = "", timebase: Timebase | None = None,
                 gyro: bool = True) -> ImuData:
    """Convert raw counts to SI at the configured nominal sensitivities. ``timebase``: the
    session's :func:`fit_timebase`, when fitted already (the data's ``t`` is its ``t``).
    ``gyro`` False: the gyro not decoded, a read-only N×3 view of one NaN in its place (no
    memory), for a caller that reads the accelerometer alone (``report -o x.csv`` trying the
    accelerometer's part of a calibration, issue 19 item 1)."""
    cfg = session.config
    counter = session.unwrapped_counter()
    tb = session_timebase(session, counter) if timebase is None else timebase
    rate = timebase_rate_hz(tb, cfg.rate_hz)
    notes = []
    if tb.note:
        notes.append(tb.note)
    elif not tb.fitted and session.samples > 1:
        notes.append("device timestamps are irregular; using them as they are")
    truth = session.truth
    truth_q: np.ndarray | None = None
    truth_omega: np.ndarray | None = None
    if truth is not None and session.samples and len(truth.counter) == len(session.counter) \
            and np.array_equal(truth.counter, session.counter):
        # truth for every sample, in order: the session's own arrays, not a copy (item 5).
        # Equal raw counters unwrap alike, so this is the test below without unwrapping the
        # truth's counter into a session-sized int64 array (the load's peak, issue 19 item 5)
        tc = None
        truth_q = truth.q.astype(np.float64, copy=False)
        truth_omega = truth.omega.astype(np.float64, copy=False)
    elif truth is not None and session.samples and session.restarts:
        # the truth's runs on the samples' continued counter (Session.unwrapped_counter)
        tc = continued_counter(truth.counter, truth.restarts,
                               run_shifts(session.counter, session.restarts))
    else:
        tc = _unwrap_like(truth.counter, counter) \
            if truth is not None and session.samples else None
    if truth_q is not None:
        pass
    elif truth is not None and tc is not None and len(tc) == len(counter) \
            and np.array_equal(tc, counter):
        truth_q = truth.q.astype(np.float64, copy=False)
        truth_omega = truth.omega.astype(np.float64, copy=False)
    elif truth is not None and tc is not None:
        pos = np.searchsorted(tc, counter)
        pos = np.clip(pos, 0, len(tc) - 1)
        ok = tc[pos] == counter
        del tc
        if ok.all():  # the usual case: gathered straight into the result, no temporaries
            truth_q = np.take(truth.q, pos, axis=0)
            truth_omega = np.take(truth.omega, pos, axis=0)
        else:
            truth_q = np.full((session.samples, 4), np.nan)
            truth_omega = np.full((session.samples, 3), np.nan)
            truth_q[ok] = truth.q[pos[ok]]
            truth_omega[ok] = truth.omega[pos[ok]]
        del pos, ok
    poses = []
    for p in session.poses:
        a, b = session.pose_rows(p, counter)
        if b > a:
            poses.append(PoseSpan(p.pose, a, b, p.label, p.expected_up))
    gaps = gaps_from_counter(counter)
    del counter  # everything that needs the counter is done: the samples are decoded without
    # it (and its temporaries) beside them, the load's peak (issue 19 item 5)
    raw = session.raw
    if gyro:
        accel, gyro_values, temp = sample_values(raw, cfg)
    else:
        accel = raw[:, 0:3] * cfg.accel_scale  # = sample_values'
        gyro_values = np.broadcast_to(np.float64(np.nan), (len(raw), 3))
        temp = temperature_values(raw)
    temp_c: np.ndarray | None = temp
    if without_temperature(session.metadata):
        temp_c = None  # a log or a sketch without temperature (imucal/logs/import_session.py)
    saturated = np.empty((len(raw), 6), bool)  # column by column: bool temporaries only
    for j, k in enumerate((0, 1, 2, 4, 5, 6)):
        np.equal(raw[:, k], 32767, out=saturated[:, j])
        saturated[:, j] |= raw[:, k] == -32768
    return ImuData(
        t=tb.t,
        accel=accel,
        gyro=gyro_values,
        temp=temp_c,
        rate_hz=float(rate),
        source=cfg.source,
        name=name or (session.path.name if session.path else ""),
        gaps=gaps,
        lost_before=session.lost_before,
        lost_after=session.lost_after,
        config=cfg,
        truth_q=truth_q,
        truth_omega=truth_omega,
        truth_params=session.truth_params,
        poses=poses,
        saturated=saturated,
        notes=notes,
        load_warnings=[tb.note] if tb.note else [],  # (a stuck clock: said on every load)
        frame_note=session.metadata.get("imucal.import", {}).get("frame"),
        import_metadata=session.metadata.get("imucal.import") or None,
        ros_topic=ROS_IMU_TOPIC if any(c.get("topic") == ROS_IMU_TOPIC and c.get("messages")
                                       for c in session.channels) else None,
        restarts=np.asarray(session.restarts, np.int64),
        device_clock=session_device_clock(session, tb.t, tb.residual_rms_s if tb.fitted
                                          else 0.0),
    )


DEVICE_CLOCKED = ("serial", "sim")
"""Sources whose device times are the device's own clock (an Arduino's ``micros()``, the
simulated board's) while the log times are the host's arrival stamps: what
:func:`session_device_clock` compares. A text capture's (``serial-text``) and I2C's device
times are the host's."""


def session_device_clock(session: Session, t: np.ndarray,
                         residual_rms_s: float = 0.0) -> DeviceClock | None:
    """:func:`device_clock_rate` of a session's time base ``t`` (s, on its device clock, its
    fit's residuals ``residual_rms_s`` rms) against its host log times; over the longest run
    when the device restarted. None unless its source is one of :data:`DEVICE_CLOCKED` and
    its log times are at hand."""
    if session.config.source not in DEVICE_CLOCKED or \
            len(session.log_time_ns) != session.samples or len(t) != session.samples:
        return None
    run = max(session.runs(), key=lambda r: r.stop - r.start, default=slice(0, 0))
    return device_clock_rate(t[run], session.log_time_ns[run],
                             time_base_residual_s=residual_rms_s)


def timebase_rate_hz(tb: Timebase, nominal_hz):
    """The sample rate of a fitted time base, Hz (1 / its period), ``nominal_hz`` when the fit
    gives no finite period: the rate ``from_session`` gives fuse and the live replay's attitude
    takes (imucal/live/replay.py), one expression for both."""
    return 1.0 / tb.period_s if tb.period_s and np.isfinite(tb.period_s) else nominal_hz


def session_timebase(session: Session, counter: np.ndarray | None = None) -> Timebase:
    """The sample instants of a session: :func:`fit_timebase` of its counter (``counter``: its
    :meth:`~Session.unwrapped_counter`, when at hand) and device times, each run between the
    device's restarts fitted alone and joined on the host's clock (:func:`fit_runs`)."""
    if counter is None:
        counter = session.unwrapped_counter()
    host = session.config.source == HOST_STAMPED
    nominal = session.config.rate_hz
    if not session.restarts:
        return fit_timebase(counter, session.device_time_us, host_stamped=host,
                            nominal_rate_hz=nominal)
    return fit_runs(counter, session.device_time_us, session.log_time_ns, session.restarts,
                    host_stamped=host, nominal_rate_hz=nominal)


def sample_values(raw: np.ndarray, cfg: SensorConfig
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """accel (m/s², N×3), gyro (rad/s, N×3) and temperature (°C, N) of rows of a session's raw
    counts at the configuration's nominal sensitivities, as :func:`from_session` gives them:
    every value is its own count's, so the rows of a block are the whole array's to the bit
    (``imucal export`` converts a block at a time)."""
    accel = raw[:, 0:3] * cfg.accel_scale
    return accel, gyro_values(raw, cfg), temperature_values(raw)


def gyro_values(raw: np.ndarray, cfg: SensorConfig) -> np.ndarray:
    """The gyro (rad/s, N×3) of :func:`sample_values`, alone: what a caller of
    ``from_session(…, gyro=False)`` decodes when it needs the gyro after all
    (``dataclasses.replace(data, gyro=gyro_values(raw, cfg))`` is ``from_session``'s data)."""
    return raw[:, 4:7] * cfg.gyro_scale


def temperature_values(raw: np.ndarray) -> np.ndarray:
    """The temperatures (°C, N) of :func:`sample_values`, alone."""
    temp = raw[:, 3].astype(np.float64)  # in place: no second N-sample temporary
    temp /= mpu6050.TEMP_SENSITIVITY
    temp += mpu6050.TEMP_OFFSET_C  # = mpu6050.temperature_c, the same operations
    return temp


def _unwrap_like(truth_counter: np.ndarray, counter: np.ndarray) -> np.ndarray:
    """The truth channel's counter on the same unwrapped scale as the sample counter."""
    tc = unwrap_counter(truth_counter)
    if tc.size and counter.size and tc[0] + (1 << 31) < counter[0]:
        tc += ((counter[0] - tc[0]) >> 32) << 32  # truth began before a rollover the samples saw
    return tc


def clock_text(t_s: float) -> str:
    """A time on an input's own clock for a message: to the µs, trailing zeros dropped, so
    that start, end and offset of a clock in Unix seconds (1.7e9) stay apart (T9-22:
    ``%g`` printed "1.7e+09 … 1.7e+09 s, so 1.7e+09 s is taken off")."""
    text = f"{t_s:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def time_base_note(data: ImuData) -> str | None:
    """The note of a command writing ``t`` for an input whose own clock does not start at 0 (a
    CSV's, ``t0_s``): the written ``t`` counts from the first sample, and what to add back for
    the input's clock (docs/conventions.md §3.1, T12-14); None when there is nothing to add."""
    if not data.t0_s:
        return None
    return (f"t is written from the first sample (every output's t counts from it); the input's "
            f"own clock read t₀ = {clock_text(data.t0_s)} s there: add it to t for that time base")
