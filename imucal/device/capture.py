"""Recording a source into a session: flushed at least every second, stopped cleanly by
Ctrl-C/SIGTERM or the device vanishing, with live statistics and guided pose capture."""

from __future__ import annotations

import contextlib
import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imucal import mpu6050
from imucal.device.sources import Chunk, DeviceGone
from imucal.session.model import Pose
from imucal.session.writer import SessionWriter

SOURCE_SETTINGS: dict[str, frozenset[str]] = {
    "serial binary": frozenset({"port", "baud", "fmt", "rate", "accel_range", "gyro_range",
                                "dlpf", "address"}),
    "serial text": frozenset({"port", "baud", "fmt", "rate", "accel_range", "gyro_range"}),
    "i2c": frozenset({"bus", "address", "rate", "accel_range", "gyro_range", "dlpf"}),
    "sim": frozenset({"scenario", "speed", "rate", "accel_range", "gyro_range", "dlpf"}),
}
"""What each source is configured by (capture's parameter names): the imucal firmware takes
the chip's ranges, DLPF, rate and I2C address; a text sketch configures the chip itself (the
ranges only convert its counts); Linux I2C has a bus and an address; the simulator a scenario
and a speed. A setting given for a source that does not take it is refused, not ignored."""

GUIDED_SETTINGS: dict[str | None, frozenset[str]] = {
    None: frozenset(),
    "six-position": frozenset({"samples_per_pose"}),
    "multi-position": frozenset({"poses", "samples_per_pose"}),
    "warm-up": frozenset({"target_span"}),
}
"""The settings of each guided capture (None: an unguided one)."""


def inapplicable_settings(source: str, given: set[str], guided: str | None = None
                          ) -> list[tuple[str, list[str], list[str]]]:
    """The settings in ``given`` that ``source`` ("serial binary", "serial text", "i2c",
    "sim") or the ``guided`` capture does not take, each with the sources and the guided
    captures that do take it."""
    own = SOURCE_SETTINGS[source] | GUIDED_SETTINGS[guided]
    out = []
    for name in sorted(given):
        if name in own:
            continue
        sources = [k for k, v in SOURCE_SETTINGS.items() if name in v]
        guides = [k for k, v in GUIDED_SETTINGS.items() if k and name in v]
        if sources or guides:
            out.append((name, sources, guides))
    return out


@dataclass
class CaptureStats:
    samples: int = 0
    dropped: int = 0
    overflows: int = 0
    elapsed_s: float = 0.0
    rate_hz: float = 0.0
    temperature_c: float | None = None
    still: bool = False
    device_s: float = 0.0
    """Recorded time on the device's clock (what --duration counts)."""
    ended_by: str = ""
    events: list[str] = field(default_factory=list)
    poses: int = 0
    restarts: int = 0
    """Times the device restarted mid-capture (its counter and clock began again)."""
    write_error: OSError | None = None
    """Writing the file failed (a full disk, session 12 T12-3): the recording ended there, its
    file left without its summary (:class:`WriteFailed`); ``ended_by`` is "write failed"."""
    flushed_samples: int = 0
    flushed_device_s: float = 0.0
    """Samples (and their device time) in the file at its last flush to disk: what a file
    left unclosed holds at least."""


class DiskFull(Exception):
    """The disk has no room for the next second of the recording: it ends, closed complete
    in the room held for it (``ended_by`` "disk full")."""


class WriteFailed(Exception):
    """An OS error writing the session (:attr:`CaptureStats.write_error`)."""

    def __init__(self, error: OSError) -> None:
        super().__init__(str(error))
        self.error = error


SEEN_SAMPLES = 256
"""Samples whose (counter, device time) the recorder remembers: a link repeats a recent frame,
never one this old."""
_PAIR = np.dtype([("counter", "<i8"), ("dev", "<i8")])


class Recorder:
    """Writes chunks to the session, counts gaps from the device counter, keeps the last
    second for stillness and the rate."""

    def __init__(self, path: Path, config, flush_s: float = 1.0, chunk_samples: int = 4096,
                 ros_imu: bool = False,
                 observer: Callable[[Chunk, CaptureStats], None] | None = None):
        self.observer = observer
        """Called with each chunk once it is written (the live view: it must return at once)."""
        self.writer = SessionWriter(path, config, chunk_samples=chunk_samples, ros_imu=ros_imu)
        self.config = config
        self.flush_s = flush_s
        self.last_flush = time.monotonic()
        self.stats = CaptureStats()
        self.last_counter: int | None = None
        self.t0 = time.monotonic()
        self.recent: deque[np.ndarray] = deque()
        self.recent_n = 0
        self.window = max(10, int(config.rate_hz or 100))
        self.arrivals: deque[tuple[float, int]] = deque()
        self.first_dev: int | None = None
        self.last_dev: int | None = None
        self.device_before_s = 0.0
        """Device time recorded in the runs before the device's last restart."""
        self.no_temperature = False
        """The session is marked as carrying no temperature (a text sketch printing none)."""
        self.last_reserved_at = 0
        self.room_held = False
        """Room past the file's end is held (:meth:`_keep_room`)."""
        self.seen: np.ndarray = np.zeros(0, _PAIR)
        """The last :data:`SEEN_SAMPLES` samples' (counter, device time): a frame the link
        repeats is one of these; a restarted device's is not."""

    def add(self, ch: Chunk) -> Chunk | None:
        """Record a chunk; returns the samples written (a frame the link duplicated dropped),
        None when none were."""
        n = len(ch.raw)
        if ch.events:
            self.stats.events.extend(ch.events)
            self.stats.overflows += sum("overflow" in e.lower() for e in ch.events)
        if n == 0:
            return None
        ch, restarts = self._forward_only(ch)
        n = len(ch.raw)
        if n == 0:
            return None
        c = ch.counter.astype(np.int64)
        steps = np.diff(c, prepend=c[0] if self.last_counter is None else self.last_counter)
        steps %= 1 << 32
        if self.last_counter is None:
            steps[0] = 1
        steps[restarts] = 1  # a restart drops nothing: the new run counts from its start
        self.stats.dropped += int(np.sum(np.maximum(steps - 1, 0)))
        self.last_counter = int(c[-1])
        if not ch.temperature and not self.no_temperature:  # (T9-19) marked once, at once
            from imucal.session.model import CAPTURE_METADATA, NO_TEMPERATURE

            with _writing():
                self.writer.add_metadata(CAPTURE_METADATA, {"temperature": NO_TEMPERATURE})
            self.no_temperature = True
        self._keep_room(ch.raw.nbytes)  # before the samples are written: DiskFull drops them
        with _writing():
            self.writer.write_samples(ch.raw, ch.counter, ch.device_time_us, ch.log_time_ns)
        self.stats.samples += n
        if self.first_dev is None:
            self.first_dev = int(ch.device_time_us[0])
        for i in restarts:  # --duration counts the device time of every run
            self.device_before_s += (int(ch.device_time_us[i - 1]) if i else
                                     int(self.last_dev or 0)) * 1e-6 - self.first_dev * 1e-6
            self.first_dev = int(ch.device_time_us[i])
        self.last_dev = int(ch.device_time_us[-1])
        self.stats.device_s = self.device_before_s + (self.last_dev - self.first_dev) * 1e-6
        now = time.monotonic()
        self.arrivals.append((now, n))
        while self.arrivals and now - self.arrivals[0][0] > 2.0:
            self.arrivals.popleft()
        span = now - self.arrivals[0][0]
        if span > 0.2:
            self.stats.rate_hz = sum(k for _, k in list(self.arrivals)[1:]) / span
        self.stats.temperature_c = float(mpu6050.temperature_c(float(ch.raw[-1, 3])))
        self.recent.append(ch.raw)
        self.recent_n += n
        while self.recent_n - len(self.recent[0]) >= self.window:
            self.recent_n -= len(self.recent.popleft())
        self.stats.still = self.is_still()
        if now - self.last_flush >= self.flush_s:
            with _writing():
                self.writer.flush(sync=True)
            self.stats.flushed_samples = self.stats.samples
            self.stats.flushed_device_s = self.stats.device_s
            self.last_flush = now
        self.stats.elapsed_s = now - self.t0
        if self.observer is not None:
            self.observer(ch, self.stats)
        return ch

    def _forward_only(self, ch: Chunk) -> tuple[Chunk, list[int]]:
        """Drop samples whose counter does not move forward (a frame the link duplicated),
        except where the device restarted (a brown-out, its reset button): its counter and its
        clock both step back to a sample not seen before — those are kept, a new run
        (docs/session-format.md, "A device that restarts"). Returns the chunk and the rows
        of it at which a run begins."""
        c = ch.counter.astype(np.int64)
        prev = self.last_counter
        first = c[0] if prev is None else prev
        steps = np.diff(c, prepend=first) % (1 << 32)
        if prev is None:
            steps[0] = 1
        if np.all((steps > 0) & (steps < (1 << 31))):  # the usual case: all move forward
            self._remember(ch)
            return ch, []
        told = set(ch.restarts)  # the source saw the device restart there (a text sketch)
        dev = ch.device_time_us.astype(np.int64)
        seen = {(int(a), int(b)) for a, b in zip(self.seen["counter"], self.seen["dev"],
                                                 strict=True)}
        prev_dev = self.last_dev
        keep = np.ones(len(c), bool)
        starts: list[int] = []
        for i in range(len(c)):  # a duplicate is in this chunk: sort it out sample by sample
            if prev is not None and not 0 < (c[i] - prev) % (1 << 32) < (1 << 31):
                if i in told or (prev_dev is not None and dev[i] < prev_dev and
                                 (int(c[i]), int(dev[i])) not in seen):
                    starts.append(i)  # the device restarted
                    self.stats.restarts += 1
                    self.stats.events.append(
                        f"the device restarted (its counter went back from {prev:,} to "
                        f"{int(c[i]):,}, its clock from {(prev_dev or 0) * 1e-6:.3f} to "
                        f"{dev[i] * 1e-6:.3f} s): the samples after it are kept as a new run")
                else:
                    keep[i] = False
                    continue
            prev, prev_dev = c[i], dev[i]
            seen.add((int(c[i]), int(dev[i])))
        if not keep.all():
            self.stats.events.append("duplicated frames from the link were dropped")
            kept_rows = np.cumsum(keep) - 1
            starts = [int(kept_rows[i]) for i in starts]
            ch = Chunk(ch.raw[keep], ch.counter[keep], ch.device_time_us[keep],
                       ch.log_time_ns[keep], ch.events, temperature=ch.temperature)
        self._remember(ch)
        return ch, starts

    def _remember(self, ch: Chunk) -> None:
        """Keep the last :data:`SEEN_SAMPLES` samples' (counter, device time)."""
        k = min(len(ch.counter), SEEN_SAMPLES)
        new = np.empty(k, _PAIR)
        new["counter"] = ch.counter[-k:] if k else []
        new["dev"] = ch.device_time_us[-k:] if k else []
        self.seen = np.concatenate([self.seen, new])[-SEEN_SAMPLES:]

    def last(self, n: int) -> np.ndarray:
        if not self.recent:
            return np.zeros((0, 7), np.int16)
        return np.concatenate(list(self.recent))[-n:]

    def is_still(self) -> bool:
        """The last second is still (:func:`still`)."""
        r = self.last(self.window)
        if len(r) < self.window // 2:
            return False
        return still(r, self.config)

    def _keep_room(self, incoming: int) -> None:
        """Before each chunk from the source (``incoming`` bytes of raw samples) is written:
        hold room past the file's end for twice what was written since the last time, twice
        the samples buffered and coming, and twice the summary (SessionWriter.reserve); when
        the disk has not that room, end the recording here, while the room held last time
        still takes the buffered samples and the summary: the file is closed complete
        (:class:`DiskFull`; session 12 T12-3)."""
        size = self.writer.written_bytes
        need = 2 * (max(size - self.last_reserved_at, 0) + self.writer.pending_bytes()
                    + 2 * incoming + self.writer.summary_bytes()) + (32 << 10)
        self.last_reserved_at = size
        held = self.writer.reserve(need)
        if held is False and self.room_held:
            raise DiskFull()
        self.room_held = self.room_held or held is True

    def pose(self, pose: Pose) -> None:
        with _writing():
            self.writer.write_pose(pose, time.time_ns())
        self.stats.poses += 1

    def close(self) -> None:
        """Close the file with its summary; when writing fails (now or before: a full disk)
        leave it as it is, unclosed (``imucal repair`` completes it), and say so in the
        statistics."""
        if self.stats.write_error is None:
            try:
                self.writer.flush(sync=True)  # the samples first, then the summary
                self.stats.flushed_samples = self.stats.samples
                self.stats.flushed_device_s = self.stats.device_s
                self.writer.close()
                return
            except OSError as exc:
                self.failed(exc)
        with contextlib.suppress(OSError):  # its buffer, which did not fit either
            self.writer.abort()

    def failed(self, exc: OSError) -> None:
        self.stats.write_error = exc
        self.stats.ended_by = "write failed"


def write_failure(path: Path, stats: CaptureStats) -> str:
    """The one line for a capture whose file could not be written on (``stats.write_error``,
    a full disk): the file, what was recorded and what it holds, and the way to a complete
    file (docs/conventions.md §3: a capture cut short names its saved file)."""
    import errno

    from imucal.io.output import describe_os_error

    exc = stats.write_error
    if exc is None:  # the room held took the summary (Recorder._keep_room)
        return (f"{path}: the disk is full: the capture stopped after {stats.samples:,} samples "
                f"({stats.device_s:.1f} s), and the file is closed, complete; free space or "
                "record somewhere else to go on")
    reason = describe_os_error(exc, path).split(": ", 1)[-1].split(" (")[0]
    repair = f"run `imucal repair {path} -o FIXED.mcap`"
    fix = {errno.ENOSPC: f"free space or {repair} (FIXED.mcap on a disk with room)",
           errno.EDQUOT: f"free space or {repair} (FIXED.mcap on a disk with room)",
           errno.EFBIG: f"raise the file-size limit (`ulimit -f`) and {repair} (FIXED.mcap "
                        "on another file system if it is the file system's limit)",
           }.get(exc.errno if exc.errno is not None else -1, repair)
    return (f"{path}: {reason} after {stats.samples:,} samples ({stats.device_s:.1f} s) were "
            f"recorded; the file holds them up to its last flush to disk (at least "
            f"{stats.flushed_samples:,} samples, {stats.flushed_device_s:.1f} s) but has no "
            f"summary: {fix} for a complete file")


def keep_beside(recorded: Path, output: Path) -> Path:
    """A ``--force`` capture cut short (Ctrl-C, SIGTERM) is not the complete recording that was
    to replace ``output`` (session 12 T12-8): ``output`` is kept and the cut-short file
    ``recorded`` (complete and valid, only shorter) moves beside it to ``NAME.interrupted.mcap``
    — or ``NAME.interrupted-2.mcap``, ``-3`` … — never over a file already there (a hard link,
    which fails on an existing name atomically, then the old name removed; where links are not
    supported, a rename to a name checked free). Returns the new name."""
    import errno

    for k in range(1, 1000):
        mark = "interrupted" if k == 1 else f"interrupted-{k}"
        beside = output.with_name(f"{output.stem}.{mark}{output.suffix}")
        try:
            os.link(recorded, beside)
        except FileExistsError:
            continue
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK,
                                 errno.EXDEV, errno.ENOSYS):
                raise
            if beside.exists() or beside.is_symlink():
                continue
            os.rename(recorded, beside)
            return beside
        recorded.unlink()
        return beside
    return recorded  # a thousand cut-short captures beside it: this one stays where it is


@contextlib.contextmanager
def _writing() -> Iterator[None]:
    """The session's writes: an OS error (a full disk) is :class:`WriteFailed`, so the
    recording ends there, told apart from the device's errors."""
    try:
        yield
    except OSError as exc:
        raise WriteFailed(exc) from exc


def still(raw: np.ndarray, config) -> bool:
    """Raw samples (N×7) are still: ‖σ‖ of the accelerometer below 0.25 m/s² and of the gyro
    below 2 deg/s (the MPU-6050's noise at its widest DLPF is about 0.16 m/s² and 0.4 deg/s)."""
    a = raw[:, 0:3] * config.accel_scale
    g = raw[:, 4:7] * config.gyro_scale
    return bool(np.linalg.norm(a.std(axis=0)) < 0.25 and
                np.linalg.norm(g.std(axis=0)) < np.radians(2.0))


def record(source, path: Path, duration: float | None = None,
           stop: Callable[[], bool] = lambda: False,
           on_update: Callable[[CaptureStats], None] | None = None,
           flush_s: float = 1.0, ros_imu: bool = False,
           observer: Callable[[Chunk, CaptureStats], None] | None = None) -> CaptureStats:
    """Record until ``duration`` (s), ``stop()`` or the device ends; the file is always closed
    valid. Returns the statistics (``ended_by`` says why it stopped). ``ros_imu`` also writes
    the standard sensor_msgs/msg/Imu channel /imu/data (docs/session-format.md). ``observer``
    sees each chunk after it is written (Recorder.observer)."""
    rec = Recorder(path, source.config, flush_s, ros_imu=ros_imu, observer=observer)
    try:
        while True:
            if stop():
                rec.stats.ended_by = "stopped"
                break
            if duration is not None and rec.stats.device_s >= duration:
                rec.stats.ended_by = "duration"
                break
            try:
                ch = source.read(0.1)
            except DeviceGone as exc:
                rec.stats.ended_by = f"device gone: {exc}"
                break
            reached = False
            if ch is not None and duration is not None:
                ch, reached = within_duration(ch, rec.first_dev, duration)
            if ch is not None:
                rec.add(ch)
            else:
                rec.stats.elapsed_s = time.monotonic() - rec.t0
            if on_update is not None:
                on_update(rec.stats)
            if reached:
                rec.stats.ended_by = "duration"
                break
    except KeyboardInterrupt:
        rec.stats.ended_by = "interrupted"
    except WriteFailed as exc:
        rec.failed(exc.error)
    except DiskFull:
        rec.stats.ended_by = "disk full"
    finally:
        _finish(source, rec, duration)
    return rec.stats


def within_duration(ch: Chunk, first_dev_us: int | None, duration_s: float,
                    ) -> tuple[Chunk, bool]:
    """The part of a chunk inside the recording's first ``duration_s`` seconds on the device's
    clock (samples at device time t − t₀ < duration_s, t₀ the first sample's: exactly
    duration × rate samples, whatever --speed or the size of the chunk the source returned),
    and whether a sample at or past the end was seen (the recording is complete)."""
    if len(ch.raw) == 0:
        return ch, False
    t0 = int(ch.device_time_us[0]) if first_dev_us is None else first_dev_us
    inside = (ch.device_time_us.astype(np.int64) - t0) < duration_s * 1e6
    if inside.all():
        return ch, False
    k = int(np.argmin(inside))  # device time only grows: the first sample past the end
    return Chunk(ch.raw[:k], ch.counter[:k], ch.device_time_us[:k], ch.log_time_ns[:k],
                 ch.events, temperature=ch.temperature), True


def _finish(source, rec: Recorder, duration: float | None = None) -> None:
    """However a recording ends (:func:`record`, :func:`guided`): what the source held back
    to judge against the next sample (text lines) recorded — with a ``duration``, only its
    part inside it (:func:`within_duration`: the line held back when the duration was
    reached came after it, and taken it stood past the end, after the lines cut there, a
    dropped sample; finding T8-6) — the source closed and the file closed valid."""
    tail = getattr(source, "flush", None)
    ch = tail() if tail is not None else None
    if ch is not None and duration is not None:
        ch, _ = within_duration(ch, rec.first_dev, duration)
    if ch is not None and rec.stats.write_error is None and rec.stats.ended_by != "disk full":
        try:
            rec.add(ch)
        except WriteFailed as exc:
            rec.failed(exc.error)
        except DiskFull:
            rec.stats.ended_by = "disk full"
    source.close()
    rec.close()


SIX = [("z up", (0, 0, 1)), ("z down", (0, 0, -1)), ("x up", (1, 0, 0)), ("x down", (-1, 0, 0)),
       ("y up", (0, 1, 0)), ("y down", (0, -1, 0))]


SIM_HOLD_MARGIN_S = 3.0
"""How much longer than the guide's pose the simulated sensor holds each pose (as a person
holds on a little past what was asked): the guide first sees a second still after a turn."""


def sim_guided_poses(scenario: str, guided: str | None, poses: int, samples_per_pose: int,
                     rate_hz: float) -> dict[str, int]:
    """``capture --source sim --guided six-position|multi-position``: the simulator's pose
    settings that follow the guide — its poses, each held ``samples_per_pose`` plus
    :data:`SIM_HOLD_MARGIN_S` (the simulator's own holds are its ``samples_per_pose`` + 0.4 s,
    shorter than the guide's wait for stillness and its pose together). {} for any other
    capture, or a scenario that is not the guide's."""
    if guided not in ("six-position", "multi-position") or scenario != guided:
        return {}
    out = {"samples_per_pose": samples_per_pose + int(np.ceil(SIM_HOLD_MARGIN_S * rate_hz))}
    if guided == "multi-position":
        out["poses"] = poses
    return out


POSE_MOVED_ACCEL_MPS2 = 0.35
POSE_MOVED_GYRO_DPS = 3.0
"""A pose's whole span is refused as moved when ‖σ‖ of its accelerometer or gyro exceeds these
(besides every second of it being still, :func:`still`)."""


class PoseHold:
    """The samples since the sensor was last seen moving, for one guided pose (session 8,
    T8-11: the whole span a pose annotates is checked, not its last second).

    Windows of ``window`` samples (one second) ending every quarter window are judged by
    :func:`still`; one that is not restarts the hold after its last sample. Only samples up to
    the last judged window's end count as held, so every sample of the hold lies in windows
    judged still. The samples before the hold that the next windows reach back to are kept.
    Judging stops once ``target`` samples are held: the samples after them are the next
    pose's (:meth:`rest`; a source may return many seconds at once)."""

    def __init__(self, config, window: int, target: int):
        self.config = config
        self.window = window
        self.target = target
        self.stride = max(1, window // 4)
        self.raw = np.zeros((0, 7), np.int16)
        self.counter = np.zeros(0, np.int64)
        self.start = 0
        """Row of :attr:`raw` where the hold begins."""
        self.judged = 0
        """Row at which the last judged window ended (0: none yet)."""
        self.broken: np.ndarray | None = None
        """Set by :meth:`add` when motion broke a hold of at least one window: that hold's
        mean specific force, m/s² (what the pose was, for the caller to judge)."""

    def __len__(self) -> int:
        return max(0, self.judged - self.start)

    def restart(self) -> None:
        """Begin again with nothing kept (the device restarted: its counter began again)."""
        self.raw, self.counter = self.raw[:0], self.counter[:0]
        self.start = self.judged = 0

    def add(self, raw: np.ndarray, counter: np.ndarray) -> None:
        self.broken = None
        self.raw = np.concatenate([self.raw, raw])
        self.counter = np.concatenate([self.counter, counter.astype(np.int64)])
        w, n = self.window, len(self.raw)
        e = max(self.judged + self.stride, w)
        while e <= n and len(self) < self.target:
            if not still(self.raw[e - w:e], self.config):
                if self.judged - self.start >= w:
                    self.broken = self.raw[self.start:self.judged, 0:3].mean(axis=0) * \
                        self.config.accel_scale
                self.start = e
            self.judged = e
            e += self.stride
        cut = max(0, min(self.start, self.judged + self.stride - w))
        if cut:
            self.raw, self.counter = self.raw[cut:], self.counter[cut:]
            self.start -= cut
            self.judged -= cut

    def take(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The hold's first ``n`` samples and their counters."""
        return self.raw[self.start:self.start + n], self.counter[self.start:self.start + n]

    def rest(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The samples after the hold's first ``n`` (recorded already: the next pose's)."""
        return self.raw[self.start + n:], self.counter[self.start + n:]


def guided(source, path: Path, mode: str, poses: int, samples_per_pose: int,
           say: Callable[[str], None], stop: Callable[[], bool] = lambda: False,
           still_timeout_s: float = 120.0, repeat_deg: float = 20.0,
           ros_imu: bool = False,
           observer: Callable[[Chunk, CaptureStats], None] | None = None) -> CaptureStats:
    """Guided pose capture: tell the user how to place the sensor, wait until it has held
    still for ``samples_per_pose`` samples (every second of them still, :class:`PoseHold`),
    check that whole span (its spread, and that it is the pose asked for and a new
    orientation), and annotate exactly those samples. ``say`` shows instructions (the
    console, or a test script). Ends ("timeout waiting for stillness") when no second was
    still for ``still_timeout_s``."""
    from imucal.algo.six_position import orientation_of

    rec = Recorder(path, source.config, ros_imu=ros_imu, observer=observer)
    plan = SIX if mode == "six-position" else [(f"pose {i + 1}", None) for i in range(poses)]
    ups: list[np.ndarray] = []
    k = 0
    carry: tuple[np.ndarray, np.ndarray] | None = None
    try:
        say("Hold still for the initial still period.")
        carry = _collect(source, rec, int(5 * source.config.rate_hz), stop)
        while k < len(plan):
            label, expect = plan[k]
            if expect is not None:
                say(f"Pose {k + 1}/{len(plan)}: place the sensor with its {label} "
                    f"(the {label.split()[0]} axis pointing {label.split()[1]}), then keep it "
                    "still.")
            else:
                say(f"Pose {k + 1}/{len(plan)}: turn the sensor to a new orientation, different "
                    "from the last ones, and keep it still.")
            hold = PoseHold(rec.config, rec.window, samples_per_pose)
            if carry is not None:  # recorded after the last pose's span (a big chunk's rest)
                hold.add(*carry)
                carry = None
            def broke(mean: np.ndarray, label=label, expect=expect) -> None:
                # motion after a second still in the pose asked for (not on the way to it)
                up = mean / max(float(np.linalg.norm(mean)), 1e-9)
                if (orientation_of(mean) == label if expect is not None else
                        all(np.degrees(np.arccos(np.clip(u @ up, -1, 1))) >= repeat_deg
                            for u in ups)):
                    say("The sensor moved during the pose: hold it still; the pose's "
                        f"{samples_per_pose} samples start again.")

            outcome = _hold_pose(source, rec, hold, samples_per_pose, still_timeout_s, stop,
                                 broke)
            if outcome != "held":
                rec.stats.ended_by = outcome
                break
            block, counters = hold.take(samples_per_pose)
            carry = hold.rest(samples_per_pose)
            a = block[:, 0:3] * rec.config.accel_scale
            g = block[:, 4:7] * rec.config.gyro_scale
            if np.linalg.norm(a.std(axis=0)) > POSE_MOVED_ACCEL_MPS2 or \
                    np.linalg.norm(g.std(axis=0)) > np.radians(POSE_MOVED_GYRO_DPS):
                say("The sensor moved during the pose: hold it still; repeating this pose.")
                continue
            up = a.mean(axis=0) / np.linalg.norm(a.mean(axis=0))
            if expect is not None and orientation_of(a.mean(axis=0)) != label:
                got_label = orientation_of(a.mean(axis=0)) or "tilted"
                say(f"Expected {label}, but the sensor is {got_label}: repeating this pose.")
                continue
            close = [j for j, u in enumerate(ups)
                     if np.degrees(np.arccos(np.clip(u @ up, -1, 1))) < repeat_deg]
            if expect is None and close:
                say(f"This orientation repeats pose {close[0] + 1} (within {repeat_deg:g}°): "
                    "choose a different one; repeating this pose.")
                continue
            rec.pose(Pose(k, int(counters[0]), int(counters[-1]), label,
                          list(expect) if expect is not None else None))
            ups.append(up)
            say(f"Pose {k + 1} recorded.")
            k += 1
        else:
            rec.stats.ended_by = "done"
            say("All poses recorded.")
    except DeviceGone as exc:
        rec.stats.ended_by = f"device gone: {exc}"
    except KeyboardInterrupt:
        rec.stats.ended_by = "interrupted"
    except WriteFailed as exc:
        rec.failed(exc.error)
    except DiskFull:
        rec.stats.ended_by = "disk full"
    finally:
        _finish(source, rec)
    return rec.stats


def _hold_pose(source, rec: Recorder, hold: PoseHold, n: int, timeout_s: float, stop,
               broke: Callable[[np.ndarray], None]) -> str:
    """Record until ``hold`` holds ``n`` still samples ("held"), ``stop()`` ("stopped") or no
    second was still for ``timeout_s``. ``broke`` is told each hold that motion broke (its
    mean specific force): the sensor turned on its way to the pose, or moved in it."""
    last_still = time.monotonic()
    while len(hold) < n:
        if stop():
            return "stopped"
        restarts = rec.stats.restarts
        ch = source.read(0.1)
        written = rec.add(ch) if ch is not None else None
        if written is not None:
            if rec.stats.restarts != restarts:
                hold.restart()  # a new run's counters: the pose begins in it
            hold.add(written.raw, written.counter)
            if hold.broken is not None:
                broke(hold.broken)
        now = time.monotonic()
        if len(hold) >= hold.window:
            last_still = now
        elif now - last_still > timeout_s:
            return "timeout waiting for stillness"
    return "held"


def _collect(source, rec: Recorder, n: int, stop) -> tuple[np.ndarray, np.ndarray] | None:
    """Record ``n`` samples (or until ``stop()``); returns the samples (and counters) recorded
    past the ``n``th, None when there were none."""
    got = 0
    while got < n and not stop():
        ch = source.read(0.1)
        written = rec.add(ch) if ch is not None else None
        if written is not None:
            got += len(written.raw)
            if got > n:
                k = got - n
                return written.raw[-k:], written.counter[-k:]
    return None


@dataclass(frozen=True)
class WarmupCaptureSettings:
    """``capture --guided warm-up``: record still until the temperature has spanned
    ``target_span_c`` or stalls (changed by less than ``stall_c_per_min`` over ``stall_s``)."""

    target_span_c: float = 30.0
    stall_c_per_min: float = 0.1
    stall_s: float = 300.0
    rate_window_s: float = 60.0


DEFAULT_WARMUP_CAPTURE = WarmupCaptureSettings()


class WarmupTracker:
    """Temperature, its rise rate and the span gathered, from the capture statistics (each
    update: the device time and the latest temperature)."""

    def __init__(self, settings: WarmupCaptureSettings = DEFAULT_WARMUP_CAPTURE):
        self.settings = settings
        self.history: deque[tuple[float, float]] = deque()
        self.t_min: float | None = None
        self.t_max: float | None = None
        self.rate_c_per_min = 0.0
        self.reason = ""

    @property
    def span_c(self) -> float:
        return 0.0 if self.t_min is None or self.t_max is None else self.t_max - self.t_min

    def _at(self, t: float) -> float:
        """Mean temperature over the 5 s up to device time t (the sensor's noise averaged)."""
        v = [c for s, c in self.history if t - 5.0 <= s <= t]
        return sum(v) / len(v) if v else self.history[0][1]

    def update(self, stats: CaptureStats) -> bool:
        """True when the warm-up capture should stop (``reason`` says why)."""
        if stats.temperature_c is None:
            return False
        s, now = self.settings, stats.device_s
        self.history.append((now, stats.temperature_c))
        while self.history and now - self.history[0][0] > max(s.stall_s, s.rate_window_s) + 5:
            self.history.popleft()
        cur = self._at(now)
        self.t_min = cur if self.t_min is None else min(self.t_min, cur)
        self.t_max = cur if self.t_max is None else max(self.t_max, cur)
        back = min(s.rate_window_s, now - self.history[0][0])
        if back > 1.0:
            self.rate_c_per_min = (cur - self._at(now - back)) / back * 60.0
        if self.span_c >= s.target_span_c:
            self.reason = f"temperature span {self.span_c:.1f} °C reached"
            return True
        if now - self.history[0][0] >= s.stall_s and \
                abs(cur - self._at(now - s.stall_s)) < s.stall_c_per_min * s.stall_s / 60.0:
            self.reason = (f"temperature stalled at {cur:.1f} °C after a span of "
                           f"{self.span_c:.1f} °C")
            return True
        return False


def warm_up(source, path: Path, settings: WarmupCaptureSettings = DEFAULT_WARMUP_CAPTURE,
            duration: float | None = None, stop: Callable[[], bool] = lambda: False,
            on_update: Callable[[CaptureStats, WarmupTracker], None] | None = None,
            ros_imu: bool = False,
            observer: Callable[[Chunk, CaptureStats], None] | None = None,
            ) -> tuple[CaptureStats, WarmupTracker]:
    """A still capture for ``imucal tempcal`` that stops when the temperature span reaches the
    target or the temperature stalls (or at ``duration`` / ``stop()``)."""
    tracker = WarmupTracker(settings)
    state = {"done": False}

    def update(stats: CaptureStats) -> None:
        state["done"] = state["done"] or tracker.update(stats)
        if on_update is not None:
            on_update(stats, tracker)

    stats = record(source, path, duration, lambda: state["done"] or stop(), on_update=update,
                   ros_imu=ros_imu, observer=observer)
    if state["done"] and stats.write_error is None and stats.ended_by != "disk full":
        stats.ended_by = tracker.reason
    return stats, tracker
