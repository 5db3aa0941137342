"""A minimal Foxglove WebSocket client (subprotocol ``foxglove.sdk.v1``) that subscribes to
every channel of a live view and keeps what arrives, with the time it arrived: to check a live
view from a script or a test without the Foxglove app. Needs the ``websockets`` package.

Protocol (the Foxglove WebSocket protocol, v1): the server sends JSON ``serverInfo`` and
``advertise`` (channels with id, topic, encoding, schemaName); the client sends ``subscribe``
with its own subscription ids; data arrives as binary frames: opcode 0x01, u32 subscription id,
u64 log time (ns), then the message.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01


@dataclass
class Received:
    """The messages of one channel: log times (ns), arrival times (ns), payloads."""

    topic: str
    encoding: str
    schema_name: str
    log_time_ns: list[int] = field(default_factory=list)
    recv_time_ns: list[int] = field(default_factory=list)
    payloads: list[bytes] = field(default_factory=list)


class FoxgloveClient:
    """Connect to ``url``, wait up to ``timeout`` s for the channels in ``expect`` (topics) to
    be advertised, subscribe to every advertised channel, and read in a thread of its own.
    ``read=False`` subscribes and then never reads (a viewer that stalled);
    ``recv_buffer_bytes`` shrinks the socket's receive buffer (so that a stalled viewer's
    connection fills up, and the server's sends to it block, within a few messages)."""

    def __init__(self, url: str, expect: tuple[str, ...] = (), timeout: float = 10.0,
                 read: bool = True, recv_buffer_bytes: int | None = None) -> None:
        import socket
        from urllib.parse import urlparse

        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        sock = None
        if recv_buffer_bytes is not None:
            u = urlparse(url)
            sock = socket.socket(socket.AF_INET6 if ":" in (u.hostname or "") else
                                 socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer_bytes)
            sock.settimeout(timeout)
            sock.connect((u.hostname, u.port))
            sock.settimeout(None)
        self._cm = connect(url, sock=sock, subprotocols=[Subprotocol(SUBPROTOCOL)],
                           max_size=None, max_queue=None if read else 1, open_timeout=timeout,
                           close_timeout=1.0)
        self.ws = self._cm.__enter__()
        self.channels: dict[int, dict] = {}
        self.server_info: dict = {}
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                msg = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                self._control(json.loads(msg))
            topics = {c["topic"] for c in self.channels.values()}
            if topics and set(expect) <= topics:
                break
        missing = set(expect) - {c["topic"] for c in self.channels.values()}
        if missing:
            self._cm.__exit__(None, None, None)
            raise TimeoutError(f"channels not advertised within {timeout} s: {sorted(missing)}")
        self.received: dict[int, Received] = {}
        subs = []
        for i, (cid, c) in enumerate(sorted(self.channels.items()), start=1):
            subs.append({"id": i, "channelId": cid})
            self.received[i] = Received(c["topic"], c.get("encoding", ""), c.get("schemaName", ""))
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        self.subscribed_ns = time.time_ns()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if read:
            self._thread = threading.Thread(target=self._read, daemon=True)
            self._thread.start()

    def _control(self, obj: dict) -> None:
        if obj.get("op") == "serverInfo":
            self.server_info = obj
        elif obj.get("op") == "advertise":
            for c in obj.get("channels", []):
                self.channels[int(c["id"])] = c

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._stop.is_set():
            try:
                msg = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            now = time.time_ns()
            if isinstance(msg, str):
                self._control(json.loads(msg))
                continue
            if len(msg) < 13 or msg[0] != OP_MESSAGE_DATA:
                continue
            sub, log_time = struct.unpack_from("<IQ", msg, 1)
            r = self.received.get(sub)
            if r is not None:
                r.log_time_ns.append(log_time)
                r.recv_time_ns.append(now)
                r.payloads.append(bytes(msg[13:]))

    def topic(self, name: str) -> Received:
        for r in self.received.values():
            if r.topic == name:
                return r
        raise KeyError(name)

    def wait_closed(self, timeout: float) -> None:
        """Read until the server closes the connection (or ``timeout`` s)."""
        if self._thread is not None:
            self._thread.join(timeout)

    def close(self) -> None:
        self._stop.set()
        try:
            self._cm.__exit__(None, None, None)
        except Exception:  # noqa: BLE001 - already gone
            pass
        if self._thread is not None:
            self._thread.join(2.0)
