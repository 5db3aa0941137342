"""Replaying a recorded session into the live view at real speed (or ``speed`` × real time), on
the device clock, through the same channels as a capture (docs/live-view.md)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
from imucal.device.capture import CaptureStats, still
from imucal.errors import ImucalError
from imucal.session.model import Session


@dataclass
class _Slice:
    raw: np.ndarray
    counter: np.ndarray
    device_time_us: np.ndarray
    temperature: bool = True


def attitude_clock(session: Session):
    """The sample instants (s) and the rate (Hz) the live attitude of a replay takes: the
    recording's fitted time base (:func:`imucal.io.imu_data.session_timebase`) and its rate,
    as `imucal fuse` takes them for the same recording (``from_session``), so that the
    replayed attitude is fuse's sample for sample (docs/live-view.md); the configured rate
    when the fit gives none."""
    from imucal.io.imu_data import session_timebase, timebase_rate_hz

    tb = session_timebase(session)
    return tb.t, float(timebase_rate_hz(tb, float(session.config.rate_hz or 0.0)))


MAX_GAP_S = 1.0
"""The longest pause a replay makes between two samples, s (a longer gap in the device clock,
a reset or a glitch, plays as this; a step back plays at once)."""


def schedule_s(device_time_us: np.ndarray) -> np.ndarray:
    """When each sample falls due, s from the first at 1× speed: the device clock's steps, each
    clipped to 0..MAX_GAP_S, so that the schedule never goes back and never stalls for hours."""
    steps = np.diff(np.asarray(device_time_us, np.int64), prepend=int(device_time_us[0]))
    return np.cumsum(np.clip(steps, 0, int(MAX_GAP_S * 1e6))) * 1e-6


def replay(session: Session, view, speed: float = 1.0, stop: Callable[[], bool] = lambda: False,
           chunk_s: float = 0.01,
           on_update: Callable[[CaptureStats], None] | None = None,
           attitude_t_s: np.ndarray | None = None) -> CaptureStats:
    """Send ``session``'s samples to ``view`` (a :class:`~imucal.live.server.LiveView`) as they
    fall due on the device clock divided by ``speed`` (:func:`schedule_s`), about every
    ``chunk_s`` seconds. The messages carry the recording's own times (its first host time plus
    the device clock), so the plots show the recording's time axis. ``attitude_t_s``: the
    samples' instants for the live attitude (:func:`attitude_clock`; None: its own, which it
    computes). Returns the statistics as a capture's."""
    if not speed > 0 or not np.isfinite(speed):
        raise ImucalError(f"--speed must be a positive number (× real time), not {speed}")
    n = session.samples
    if n == 0:
        raise ImucalError(f"{session.path} holds no samples: nothing to replay")
    cfg = session.config
    t_att = attitude_clock(session)[0] if attitude_t_s is None else attitude_t_s
    dev = session.device_time_us.astype(np.int64)
    if session.restarts:  # the device clock begins again: the runs joined on the host's
        dev = np.round(t_att * 1e6).astype(np.int64)  # (docs/session-format.md)
    time_ns = int(session.log_time_ns[0]) + (dev - dev[0]) * 1000
    t_dev = schedule_s(dev)
    device_s = (dev - dev[0]) * 1e-6
    counter = session.unwrapped_counter()
    steps = np.diff(counter, prepend=counter[0] - 1)
    dropped = np.cumsum(np.maximum(steps - 1, 0))
    truth_q = None
    if session.truth is not None:
        from imucal.io.imu_data import from_session

        truth_q = from_session(session).truth_q
    pose_ends = np.sort([p.stop_counter for p in session.poses])
    from imucal.session.model import without_temperature

    temperature = not without_temperature(session.metadata)
    window = max(10, int(cfg.rate_hz or 100))
    st = CaptureStats()
    t0 = time.monotonic()
    i = 0
    try:
        while i < n:
            if stop():
                st.ended_by = "stopped"
                break
            elapsed = time.monotonic() - t0
            j = int(np.searchsorted(t_dev, elapsed * speed, side="right"))
            if j <= i:
                due = t0 + t_dev[i] / speed
                time.sleep(max(0.0, min(chunk_s, due - time.monotonic())))
                continue
            st.samples = j
            st.dropped = int(dropped[j - 1])
            st.device_s = float(device_s[j - 1])
            st.elapsed_s = elapsed
            st.rate_hz = j / elapsed if elapsed > 0.2 else 0.0
            st.temperature_c = float(mpu6050.temperature_c(float(session.raw[j - 1, 3])))
            recent = session.raw[max(0, j - window):j]
            st.still = len(recent) >= window // 2 and still(recent, cfg)
            st.poses = int(np.searchsorted(pose_ends, int(session.counter[j - 1]), side="right"))
            view.offer(_Slice(session.raw[i:j], session.counter[i:j],
                              session.device_time_us[i:j], temperature), st,
                       time_ns=time_ns[i:j], truth_q=None if truth_q is None else truth_q[i:j],
                       t_s=t_att[i:j])
            if on_update is not None:
                on_update(st)
            i = j
        else:
            st.ended_by = "done"
    except KeyboardInterrupt:
        st.ended_by = "interrupted"
    return st
