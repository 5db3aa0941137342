"""Settings of the live view (`--live`): where it listens and how much it may hold back."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from imucal.errors import ImucalError


@dataclass(frozen=True)
class LiveSettings:
    host: str = "127.0.0.1"
    """Address the Foxglove WebSocket server binds to; loopback unless the user says otherwise."""
    port: int = 8765
    """TCP port (0: any free port; the one taken is printed)."""
    queue_s: float = 2.0
    """Samples the view may have waiting, in seconds of data; beyond it the view skips chunks
    (counted as view drops), the recording never waits."""
    batch_s: float = 0.015
    """Shortest interval between the view's blocks while a viewer is subscribed: the first
    chunk offered after it wakes the view, which sends everything that has come since its
    last block as one, whatever the source's chunk size (a serial source at 1 kHz hands over a
    few samples at a time; the simulator's 10 ms chunks go two by two), s. Much of the view's
    CPU is spent per block, not per message; the latency grows by up to one interval."""
    attitude_hz: float = 50.0
    """Rate of the attitude (FrameTransform) messages, Hz."""
    state_hz: float = 20.0
    """Rate of the state messages (stillness, temperature, angles, guided progress), Hz."""
    status_hz: float = 4.0
    """Rate of the status messages (rate, drops, overflows, view drops), Hz."""
    backlog_messages: int = 4096
    """Messages the server keeps per viewer; a viewer that falls further behind loses its
    oldest messages (in the server, not in the recording)."""
    name: str = "imucal"

    def validate(self) -> None:
        if not self.host.strip():
            raise ImucalError("--live-host is empty: give an address such as 127.0.0.1")
        if not 0 <= self.port <= 65535:
            raise ImucalError(f"--live-port {self.port} is not a TCP port: use 1..65535 "
                              "(or 0 for any free port)")
        if not 0.001 <= self.batch_s <= 0.1:
            raise ImucalError(f"live view setting batch_s must be within 0.001..0.1 s, not "
                              f"{self.batch_s}")
        for name, v in (("queue_s", self.queue_s), ("attitude_hz", self.attitude_hz),
                        ("state_hz", self.state_hz), ("status_hz", self.status_hz)):
            if not v > 0:
                raise ImucalError(f"live view setting {name} must be positive, not {v}")
        if self.backlog_messages < 16:
            raise ImucalError("live view setting backlog_messages must be at least 16")

    @property
    def loopback(self) -> bool:
        """True when only this machine can connect."""
        if self.host.strip().lower() == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host.strip()).is_loopback
        except ValueError:
            return False


DEFAULT_LIVE = LiveSettings()

EXPOSURE = ("anyone who can reach {host}:{port} can watch the samples, attitude and status "
            "without a password (read only: the live view accepts no commands)")
"""What binding beyond loopback exposes (docs/live-view.md says the same)."""
