"""The live view: a Foxglove WebSocket server (the ``foxglove-sdk`` package) fed from a capture
or a replay through a bounded queue.

The capture loop only hands each chunk to :meth:`LiveView.offer`, which puts references into
a queue bounded in samples and returns at once (no copy; it wakes the view's thread only once
``LiveSettings.batch_s`` has passed since the last block while a viewer is subscribed, 50 ms
while nobody is); that thread takes everything waiting as one block, encodes the block's
messages in one numpy pass, runs the live attitude filter on the block and talks to the server.
What a live view costs is mostly per wake-up (the thread's and the SDK's sending threads'), not
per message: bench/bench_live.py measures it. When that thread falls behind (a starved CPU),
``offer`` skips the chunk for the view and counts it (``view_dropped``); the recording never
waits for the view. A viewer that reads too slowly loses its own oldest messages in the
server's per-viewer buffer (``LiveSettings.backlog_messages``), again without touching the
recording. See docs/live-view.md.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.filter_settings import NONE_APPLIED
from imucal.live import messages as lm
from imucal.live.attitude import LiveAttitude
from imucal.live.calibration import LiveCalibration
from imucal.live.settings import DEFAULT_LIVE, LiveSettings
from imucal.session import schema as ss
from imucal.session.model import SensorConfig


@dataclass
class LiveReport:
    """What the view did: samples it published and samples it skipped."""

    published: int = 0
    view_dropped: int = 0
    url: str = ""


IDLE_TICK_S = 0.05
"""The view's shortest interval between blocks while nobody is subscribed (only the filter
runs)."""
STATUS_WAKE_S = 0.25
"""The view wakes at least this often even when no sample comes (the status goes on)."""


@dataclass
class _Item:
    raw: np.ndarray
    counter: np.ndarray
    device_time_us: np.ndarray
    time_ns: np.ndarray | int
    """The samples' times, or the host time of the last one (the others are placed back by
    the device clock when the view gets to them)."""
    truth_q: np.ndarray | None
    t_s: np.ndarray | None = None
    """The samples' instants for the attitude filter, s (a replay's: the recording's fitted
    timebase, as `fuse` takes them); None: the device clock."""
    temperature: bool = True
    """The samples carry a temperature (a text sketch's six values do not)."""

    def times(self) -> np.ndarray:
        if isinstance(self.time_ns, np.ndarray):
            return self.time_ns.astype(np.int64, copy=False)
        dev = np.asarray(self.device_time_us, np.int64)
        return self.time_ns - (dev[-1] - dev) * 1000


class _BoundedQueue:
    """Chunks waiting for the view, at most ``max_samples`` samples; ``put`` never blocks and
    wakes nobody (the view takes on its own tick)."""

    def __init__(self, max_samples: int) -> None:
        self.max_samples = max_samples
        self.items: list[_Item] = []
        self.queued = 0
        self.dropped = 0
        self.closed = False
        self.lock = threading.Lock()

    def put(self, item: _Item) -> bool:
        n = len(item.counter)
        with self.lock:
            if self.closed or self.queued + n > self.max_samples:
                self.dropped += n
                return False
            self.items.append(item)
            self.queued += n
        return True

    def take(self) -> list[_Item]:
        """Everything waiting (perhaps nothing)."""
        with self.lock:
            out, self.items = self.items, []
            self.queued = 0
            return out

    def count_dropped(self, n: int) -> None:
        with self.lock:
            self.dropped += n

    def close(self) -> None:
        with self.lock:
            self.closed = True


class LiveView:
    """Serve a live Foxglove view of one sensor configuration.

    ``mode`` is "capture" or "replay"; ``poses_planned`` the number of guided poses (if any);
    ``with_truth`` adds the simulator's true attitude (replays of simulated sessions);
    ``speed`` and ``total_samples`` describe a replay for its status messages;
    ``calibration``: the calibration applied to the SI samples and the attitude (the raw
    samples stay the counts); ``attitude_rate_hz``: the rate the attitude filter takes (a
    replay: the recording's fitted rate, as `fuse`; default the configured rate)."""

    def __init__(self, config: SensorConfig, settings: LiveSettings = DEFAULT_LIVE, *,
                 mode: str = "capture", poses_planned: int | None = None,
                 with_truth: bool = False, speed: float | None = None,
                 total_samples: int | None = None,
                 calibration: LiveCalibration | None = None,
                 attitude_rate_hz: float | None = None) -> None:
        settings.validate()
        try:
            import foxglove
            from foxglove import channels as fch
        except ImportError:
            raise ImucalError("--live needs the foxglove-sdk package: pip install foxglove-sdk"
                              ) from None
        self.settings = settings
        self.config = config
        self.mode = mode
        self.poses_planned = poses_planned
        self.speed = speed
        self.total_samples = total_samples
        rate = float(config.rate_hz) if config.rate_hz and config.rate_hz > 0 else 100.0
        self.calibration = calibration
        self.attitude = LiveAttitude.for_calibration(
            attitude_rate_hz if attitude_rate_hz else rate,
            NONE_APPLIED if calibration is None else calibration.applied)
        self.attitude.warm_up()  # compile before the first chunk waits for it
        self.queue = _BoundedQueue(max(256, int(settings.queue_s * rate)))
        self.instruction = ""
        self.published = 0
        self._stats: object = None
        """The capture's statistics object as last offered (read when a status goes out)."""
        self._last: tuple[int, float, int] | None = None
        """(host time ns, device time s, raw temperature) of the last sample taken."""
        self._ctx = foxglove.Context()
        self.subscribed = threading.Event()
        """Set once a viewer has subscribed to a channel (the view's thread polls the channels;
        no Python callback runs on the SDK's threads, so none can wait there for the GIL)."""
        try:
            self.server = foxglove.start_server(
                name=settings.name, host=settings.host, port=settings.port,
                context=self._ctx, message_backlog_size=settings.backlog_messages)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise ImucalError(f"cannot serve the live view on {settings.host}:{settings.port} "
                              f"({exc}); choose another --live-port or --live-host") from None
        self.port = int(self.server.port)
        meta = {"rate_hz": str(config.rate_hz), "accel_range_g": str(config.accel_range_g),
                "gyro_range_dps": str(config.gyro_range_dps), "source": config.source}
        # which calibration the SI samples and the attitude carry ("": none, the nominal
        # sensitivity); /imu/raw is the counts either way
        cal_meta = {**meta, "calibration": "" if calibration is None else
                    str(calibration.path)}
        self.raw_ch = foxglove.Channel(
            lm.RAW_TOPIC, message_encoding="cdr", context=self._ctx, metadata=meta,
            schema=foxglove.Schema(name=ss.SAMPLE_SCHEMA, encoding="ros2msg",
                                   data=ss.SAMPLE_MSGDEF.encode()))
        self.si_ch = foxglove.Channel(
            lm.SI_TOPIC, message_encoding="cdr", context=self._ctx, metadata=cal_meta,
            schema=foxglove.Schema(name=lm.SI_SCHEMA, encoding="ros2msg",
                                   data=lm.SI_MSGDEF.encode()))
        self.tf_ch = fch.FrameTransformChannel(lm.TF_TOPIC, context=self._ctx)
        self.truth_ch = fch.FrameTransformChannel(lm.TRUTH_TF_TOPIC, context=self._ctx) \
            if with_truth else None
        self.board_ch = fch.SceneUpdateChannel(lm.BOARD_TOPIC, context=self._ctx)
        self.state_ch = foxglove.Channel(lm.STATE_TOPIC, schema=lm.STATE_SCHEMA,
                                         context=self._ctx)
        self.status_ch = foxglove.Channel(lm.STATUS_TOPIC, schema=lm.STATUS_SCHEMA,
                                          context=self._ctx)
        self._channels = [c for c in (self.raw_ch, self.si_ch, self.tf_ch, self.truth_ch,
                                      self.board_ch, self.state_ch, self.status_ch)
                          if c is not None]
        # the SDK's own per-message call (Channel.log checks the encoding on every call)
        self._raw_log = self.raw_ch.base.log
        self._si_log = self.si_ch.base.log
        self._raw_size = ss.SAMPLE_PAYLOAD.itemsize
        self._si_size = lm.SI_PAYLOAD.itemsize
        self._q: np.ndarray | None = None
        self._next = {"tf": 0.0, "state": 0.0, "status": 0.0, "board": 0.0}
        self.error: str | None = None
        self._closing = threading.Event()
        self._wake = threading.Event()
        self._last_run = 0.0
        self._period = IDLE_TICK_S
        self._thread = threading.Thread(target=self._work, name="imucal-live", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ capture side
    @property
    def url(self) -> str:
        return f"ws://{self.settings.host}:{self.port}"

    @property
    def view_dropped(self) -> int:
        return self.queue.dropped

    def offer(self, chunk, stats, time_ns: np.ndarray | None = None,
              truth_q: np.ndarray | None = None, t_s: np.ndarray | None = None) -> None:
        """Hand a chunk (``raw``, ``counter``, ``device_time_us``) and the capture's statistics
        to the view; returns at once and never raises. ``time_ns``: the samples' times (default:
        now for the last sample, earlier ones by the device clock). The view keeps references:
        the caller must not change the arrays afterwards (sources hand over new ones).
        ``t_s``: the samples' instants for the attitude filter, s (default: the device
        clock); a chunk's ``temperature`` False: its samples carry none."""
        try:
            if len(chunk.counter) == 0:
                return
            self._stats = stats
            self.queue.put(_Item(chunk.raw, chunk.counter, chunk.device_time_us,
                                 time.time_ns() if time_ns is None else time_ns, truth_q, t_s,
                                 bool(getattr(chunk, "temperature", True))))
            now = time.monotonic()
            if now - self._last_run >= self._period:
                self._last_run = now
                self._wake.set()
        except Exception:  # noqa: BLE001 - the view must never break a recording
            self.queue.count_dropped(len(getattr(chunk, "counter", ())))

    def watched(self) -> bool:
        """A viewer is subscribed to at least one channel now."""
        return any(c.has_sinks() for c in self._channels)

    def wait_for_viewer(self, stop=lambda: False, grace_s: float = 0.5) -> bool:
        """Block until a viewer subscribes (then ``grace_s`` more, for the rest of its
        subscriptions) or ``stop()``; True when a viewer came."""
        while not self.subscribed.wait(0.05):
            if stop():
                return False
        time.sleep(grace_s)
        return True

    def say(self, text: str) -> None:
        """A guided-capture instruction, shown in the state messages."""
        self.instruction = str(text)

    def close(self, timeout_s: float = 3.0) -> LiveReport:
        """Send what is queued and a last status, and stop the server: within about
        ``timeout_s`` whatever the viewers do (the server never waits for a viewer; a stalled
        one loses what it had not read)."""
        self.queue.close()
        self._closing.set()
        self._wake.set()
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():  # the view's thread is stuck: leave it (a daemon)
            self.error = self.error or f"the view's thread did not finish within {timeout_s} s"
        else:
            try:  # the last state (a guided capture's last instruction) and status
                if self._last is not None and self.state_ch.has_sinks():
                    self._publish_state(self._last[0])
                if self.status_ch.has_sinks():
                    self._publish_status(time.time_ns(), final=True)
                    time.sleep(0.2)  # let the server send them before it closes the connections
            except Exception:  # noqa: BLE001
                pass
        stopper = threading.Thread(target=self.server.stop, name="imucal-live-stop",
                                   daemon=True)
        stopper.start()
        stopper.join(timeout_s)
        return LiveReport(self.published, self.queue.dropped, self.url)

    # ------------------------------------------------------------------ the view's thread
    def _work(self) -> None:
        """Publish everything waiting as one block, at most every ``batch_s`` while a viewer
        is subscribed and every IDLE_TICK_S while nobody is (then only the filter runs). The
        capture's offer wakes this thread once that time has passed, so that it runs while the
        capture loop goes back to wait for its source: a thread waking on a clock of its own
        would often find the capture loop holding the GIL, and the two would force each other
        off it (measured: more CPU in both). Without offers (a silent source), every
        STATUS_WAKE_S. Returns once closed and drained."""
        while True:
            if not self._wake.wait(STATUS_WAKE_S):
                self._last_run = time.monotonic()
            self._wake.clear()
            closing = self._closing.is_set()
            items = self.queue.take()
            try:
                if items:
                    self._publish(_merge(items))
                self._periodic()
            except Exception as exc:  # noqa: BLE001 - keep serving; the recording goes on
                self.error = f"{type(exc).__name__}: {exc}"
                self.queue.count_dropped(sum(len(it.counter) for it in items))
            watched = self.watched()
            if watched:
                self.subscribed.set()
            self._period = self.settings.batch_s if watched else IDLE_TICK_S
            if closing:
                return

    def _publish(self, it: _Item) -> None:
        cfg = self.config
        n = len(it.counter)
        t_ns = it.times()
        raw = it.raw
        if self.raw_ch.has_sinks():
            data = lm.raw_messages(raw, it.counter, it.device_time_us)
            s = self._raw_size
            log = self._raw_log
            for i, t in enumerate(t_ns.tolist()):
                log(data[i * s:(i + 1) * s], t)
        accel = raw[:, 0:3] * cfg.accel_scale
        gyro = raw[:, 4:7] * cfg.gyro_scale
        temp = mpu6050.temperature_c(raw[:, 3].astype(np.float64))
        if self.calibration is not None:  # fuse --calibration's correction, chunk by chunk
            accel, gyro = self.calibration.correct(accel, gyro,
                                                   temp if it.temperature else None)
        dev_s = np.asarray(it.device_time_us, np.float64) * 1e-6
        if self.si_ch.has_sinks():
            data = lm.si_messages(it.device_time_us, it.counter, accel, gyro, temp)
            s = self._si_size
            log = self._si_log
            for i, t in enumerate(t_ns.tolist()):
                log(data[i * s:(i + 1) * s], t)
        q, _ = self.attitude.update(gyro, accel, dev_s if it.t_s is None else it.t_s, temp)
        self.published += n
        t_last = int(t_ns[-1])
        self._last = (t_last, float(dev_s[-1]), int(raw[-1, 3]))
        if len(q):
            self._q = q[-1]
        if len(q) and t_last >= self._next["tf"] and self.tf_ch.has_sinks():
            period = 1e9 / self.settings.attitude_hz  # on a grid of periods, unless behind
            nxt = self._next["tf"] + period
            self._next["tf"] = nxt if nxt > t_last - period else t_last + period
            self.tf_ch.log(_transform(q[-1], t_last, lm.SENSOR_FRAME), log_time=t_last)
            if self.truth_ch is not None and it.truth_q is not None and len(it.truth_q) \
                    and np.all(np.isfinite(it.truth_q[-1])):
                self.truth_ch.log(_transform(it.truth_q[-1], t_last, lm.TRUTH_FRAME),
                                  log_time=t_last)

    def _periodic(self) -> None:
        if self._last is None:
            return
        t = self._last[0]
        now = time.monotonic()
        if now >= self._next["state"] and self.state_ch.has_sinks():
            self._next["state"] = now + 1.0 / self.settings.state_hz
            self._publish_state(t)
        if now >= self._next["status"] and self.status_ch.has_sinks():
            self._next["status"] = now + 1.0 / self.settings.status_hz
            self._publish_status(t)
        if now >= self._next["board"] and self.board_ch.has_sinks():
            self._next["board"] = now + 1.0  # again every second, for viewers that join later
            self.board_ch.log(_board(t), log_time=t)

    def _publish_state(self, t: int) -> None:
        st = self._stats
        assert self._last is not None
        _, dev_s, raw_temp = self._last
        instruction = self.instruction  # before the count: "Pose k recorded." comes after it
        msg: dict = {"device_time_s": dev_s,
                     "still": bool(getattr(st, "still", False)),
                     "temperature_c": round(float(mpu6050.temperature_c(float(raw_temp))), 3),
                     "filter_at_rest": self.attitude.at_rest,
                     "gyro_bias_dps": [round(math.degrees(b), 4) for b in self.attitude.bias],
                     "poses_recorded": int(getattr(st, "poses", 0)),
                     "poses_planned": self.poses_planned,
                     "instruction": instruction}
        q = self._q
        if q is not None:  # ZYX Euler angles (docs/conventions.md §2), for one quaternion
            w, x, y, z = (float(v) for v in q)
            msg.update(roll_deg=round(math.degrees(math.atan2(2 * (w * x + y * z),
                                                              1 - 2 * (x * x + y * y))), 3),
                       pitch_deg=round(math.degrees(math.asin(max(-1.0, min(1.0, 2 * (
                           w * y - z * x))))), 3),
                       yaw_deg=round(math.degrees(math.atan2(2 * (w * z + x * y),
                                                             1 - 2 * (y * y + z * z))), 3))
        self.state_ch.log(lm.json_bytes(msg), log_time=t)

    def _publish_status(self, t: int, final: bool = False) -> None:
        st = self._stats
        samples = int(getattr(st, "samples", 0))
        msg = {"mode": self.mode,
               "rate_hz": round(float(getattr(st, "rate_hz", 0.0)), 2),
               "samples": samples,
               "dropped": int(getattr(st, "dropped", 0)),
               "overflows": int(getattr(st, "overflows", 0)),
               "view_dropped": int(self.queue.dropped),
               "view_queued": int(self.queue.queued),
               "elapsed_s": round(float(getattr(st, "elapsed_s", 0.0)), 3),
               "device_s": round(float(getattr(st, "device_s", 0.0)), 3),
               "progress": (round(samples / self.total_samples, 4)
                            if self.total_samples else None),
               "speed": self.speed,
               "final": final,
               "calibration": None if self.calibration is None else
               str(self.calibration.path)}
        self.status_ch.log(lm.json_bytes(msg), log_time=t)


def _merge(items: list[_Item]) -> _Item:
    """The queued chunks as one."""
    if len(items) == 1:
        return items[0]
    truth = None if any(it.truth_q is None for it in items) else \
        np.concatenate([it.truth_q for it in items])
    t_s = None if any(it.t_s is None for it in items) else \
        np.concatenate([it.t_s for it in items])
    return _Item(np.concatenate([it.raw for it in items]),
                 np.concatenate([it.counter for it in items]),
                 np.concatenate([it.device_time_us for it in items]),
                 np.concatenate([it.times() for it in items]), truth, t_s,
                 all(it.temperature for it in items))


def _transform(q: np.ndarray, t_ns: int, child: str):
    """The attitude as a FrameTransform world → sensor frame (q rotates sensor vectors into the
    world frame, docs/conventions.md §2: the sensor frame's orientation in the world)."""
    from foxglove.messages import FrameTransform, Quaternion, Timestamp, Vector3

    return FrameTransform(timestamp=Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000),
                          parent_frame_id=lm.WORLD_FRAME, child_frame_id=child,
                          translation=Vector3(x=0.0, y=0.0, z=0.0),
                          rotation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                              w=float(q[0])))


def _board(t_ns: int):
    """A GY-521-sized board (x along its long side) drawn in the sensor frame, 10× enlarged."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        Timestamp,
        Vector3,
    )

    cube = CubePrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                                   orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                         size=Vector3(x=0.21, y=0.16, z=0.016),
                         color=Color(r=0.1, g=0.35, b=0.8, a=0.85))
    ent = SceneEntity(timestamp=Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000),
                      frame_id=lm.SENSOR_FRAME, id="board", frame_locked=True, cubes=[cube])
    return SceneUpdate(entities=[ent])


def prepare() -> None:
    """Before a capture opens its device: check the SDK is there and compile (or load) the live
    filter, so that starting the view later takes milliseconds."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise ImucalError("--live needs the foxglove-sdk package: pip install foxglove-sdk"
                          ) from None
    LiveAttitude(100.0).warm_up()
