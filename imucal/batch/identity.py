"""Which board a recording came from, so a batch groups several sessions of one board.

From the most specific to the least (the first that the file holds wins):

1. a session's ``imucal.config`` ``device_id`` / ``serial`` / ``board_id`` (a firmware or capture
   that records one; docs/session-format.md "Metadata records");
2. a flight log's ids — read directly, or kept by ``imucal import`` in ``imucal.import``: PX4's
   ``sys_uuid`` (the autopilot) with the IMU's ``device_id``; ArduPilot's MCU unique id from its
   boot message (``PX4v4 00360029 30365103 31323731``; without one the file name, since its
   IMU ids are the sensor type's, shared by every board of one model) (docs/flight-logs.md);
3. a simulated session's unit: the simulator's seed is the unit (the same seed simulates the same
   board, imucal/sim/simulator.py);
4. otherwise the file itself (each file its own board).

Reading the identity costs little: for an MCAP session only its metadata records are read
(they sit at the start of the file), not its samples.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

CONFIG_KEYS = ("device_id", "serial", "board_id")
LOG_BOARD_KEYS = ("sys_uuid", "board_id", "sysid_sw_type", "ver_hw")


def board_identity(path: str | Path, options: dict[str, Any] | None = None) -> dict[str, str]:
    """``{"id": …, "source": …}`` for the recording at ``path`` (``options``: the command's,
    for a flight log's --imu/--topic)."""
    from imucal.io.load import input_kind, is_session_file
    from imucal.logs.common import SourceSelection

    path = Path(path)
    options = options or {}
    try:
        # what the loader reads the file as (by its content, as the command does), not its
        # name: an MCAP session named .csv is that session's board (session 5 T1)
        kind = input_kind(path, SourceSelection(imu=options.get("imu"),
                                                topic=options.get("topic")))
        if path.is_file() and (kind == "session" or is_session_file(path)):
            found = _from_mcap(path)
            if found is not None:
                return found
        if kind != "csv":
            found = _from_log(path, options)
            if found is not None:
                return found
    except Exception:  # noqa: BLE001 - an identity we cannot read is the file's own
        pass
    return {"id": f"file:{path.name}", "source": "file name"}


def _from_mcap(path: Path) -> dict[str, str] | None:
    from mcap.reader import make_reader

    meta: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            meta[m.name] = dict(m.metadata)
    if not meta.get("imucal.config") and not meta.get("imucal.import"):
        return None  # a ROS 2 bag in MCAP: read as a log
    cfg = meta.get("imucal.config", {})
    for key in CONFIG_KEYS:
        if cfg.get(key):
            return {"id": f"{key}:{cfg[key]}", "source": f"imucal.config {key}"}
    imp = meta.get("imucal.import", {})
    found = _log_ids(imp, imp.get("format", "log"))
    if found is not None:
        return found
    truth = meta.get("imucal.truth", {})
    if "seed" in truth:
        return {"id": f"sim:seed {json.loads(truth['seed'])}", "source": "simulator seed"}
    return None


def _from_log(path: Path, options: dict[str, Any]) -> dict[str, str] | None:
    from imucal.io.load import load_imu
    from imucal.logs.common import SourceSelection

    data = load_imu(path, selection=SourceSelection(imu=options.get("imu"),
                                                    topic=options.get("topic")))
    info = data.log_info
    if info is None:
        return None
    meta = dict(info.get("metadata") or {})
    dev = (info.get("source") or {}).get("device_id")
    if dev and "device_id" not in meta:
        meta["device_id"] = dev
    return _log_ids(meta, str(info.get("format", "log")))


def _log_ids(meta: dict[str, Any], fmt: str) -> dict[str, str] | None:
    if "DataFlash" in fmt:
        # ArduPilot: the MCU's unique id in the boot message; its IMU ids (INS_ACC_ID, …)
        # name the sensor type and bus, the same on every board of one model (session 4 T6)
        uid = meta.get("board_uid")
        if not uid:
            return None
        name = f"{meta['board']} " if meta.get("board") else ""
        return {"id": f"{fmt}:{name}board_uid {uid}", "source": f"{fmt} boot message"}
    board = next((f"{k} {meta[k]}" for k in LOG_BOARD_KEYS if meta.get(k)), "")
    dev = meta.get("device_id") or ""
    if not board and not dev:
        return None
    parts = [p for p in (board, f"device_id {dev}" if dev else "") if p]
    return {"id": f"{fmt}:" + ", ".join(parts), "source": f"{fmt} metadata"}
