"""ArduPilot DataFlash (.bin) → IMU samples, read with pymavlink's DataFlash reader.

pymavlink indexes the file (the FMT records and where every record of each type starts); the
records of the types imucal needs are then decoded all at once with numpy (every record of a
type has the same layout), instead of one Python object per record.

Sources (docs/flight-logs.md): ``IMU`` (instances by its ``I`` field, or the older ``IMU2`` /
``IMU3`` messages; GyrX..Z rad/s, AccX..Z m/s², ``T`` °C), the raw ``ACC`` + ``GYR`` (logged with
INS_RAW_LOG_OPT; older logs ``ACC1..3`` / ``GYR1..3``; ``SampleUS`` the sample time), and the
batch sampler ``ISBH`` + ``ISBD`` (int16 samples ÷ ``mul``, ``smp_rate`` Hz from ``SampleUS``).
All FRD; ``TimeUS`` µs since boot. ``ATT`` (the EKF that flew) or else ``AHR2`` is the attitude.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from imucal.algo import quaternion as quat
from imucal.errors import ImucalError
from imucal.logs.common import (
    FRD_FRAME_NOTE,
    LogImu,
    LostSource,
    Source,
    SourceSelection,
    boot_uid,
    choose,
    clean_aux,
    cut_in_definitions,
    describe_stream,
    euler_deg_to_q,
    frd_ned_to_sensor_enu,
    frd_to_sensor,
    lost_warning,
    near_name,
    one_bit_apart,
    parameter_text,
)

HEAD = b"\xa3\x95"
_DTYPES = {"a": ("<i2", (32,)), "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4",
           "I": "<u4", "f": "<f4", "d": "<f8", "n": "S4", "N": "S16", "Z": "S64", "c": "<i2",
           "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4", "M": "u1", "q": "<i8", "Q": "<u8",
           "g": "<f2"}
_SCALE = {"c": 0.01, "C": 0.01, "e": 0.01, "E": 0.01, "L": 1e-7}
PARAMETERS = ("INS_RAW_LOG_OPT", "INS_LOG_BAT_OPT", "INS_LOG_BAT_MASK", "INS_LOG_BAT_CNT",
              "INS_GYRO_FILTER", "INS_ACCEL_FILTER", "INS_FAST_SAMPLE", "INS_GYRO_RATE",
              "SCHED_LOOP_RATE", "AHRS_ORIENTATION", "AHRS_EKF_TYPE", "INS_ACCOFFS_X",
              "INS_ACCOFFS_Y", "INS_ACCOFFS_Z", "INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z",
              "INS_ACC_ID", "INS_GYR_ID", "INS_ACC2_ID", "INS_GYR2_ID", "INS_ACC3_ID",
              "INS_GYR3_ID", "LOG_BITMASK", "FORMAT_VERSION", "AHRS_TRIM_X", "AHRS_TRIM_Y",
              "INS_ACCSCAL_X", "INS_ACCSCAL_Y", "INS_ACCSCAL_Z", "INS_ACC2SCAL_X",
              "INS_ACC2SCAL_Y", "INS_ACC2SCAL_Z", "INS_ACC3SCAL_X", "INS_ACC3SCAL_Y",
              "INS_ACC3SCAL_Z", "INS_TCAL1_ENABLE", "INS_TCAL2_ENABLE", "INS_TCAL3_ENABLE")

FORMAT = "ArduPilot DataFlash"
"""The format's name in a source's words (``ArduPilot DataFlash:IMU2[1]``) and in `info`."""



def _untrimmed(q_vehicle: np.ndarray, trim_x_rad: float, trim_y_rad: float) -> np.ndarray:
    """The autopilot board's attitude from the vehicle's that ATT / AHR2 log (sensor → ENU,
    docs/conventions.md §2): ArduPilot's AHRS reports the board turned by its trim,
    R_vehicle = R_board · R_trimᵀ with R_trim = from_euler(AHRS_TRIM_X, AHRS_TRIM_Y, 0), so
    R_board = R_vehicle · R_trim (in the FRD body frame; in the sensor frame the trim's
    roll and pitch, about x and y, change sign with y and z: M·R·M, M = diag(1, −1, −1))."""
    t = quat.from_euler(np.array(trim_x_rad), np.array(trim_y_rad), np.array(0.0))
    t_sensor = np.array([t[0], t[1], -t[2], -t[3]])  # M·R_trim·M as a quaternion
    return quat.multiply(q_vehicle, np.broadcast_to(t_sensor, q_vehicle.shape))

DEFINITION_TYPES = {"FMT", "FMTU", "UNIT", "MULT"}
"""Records that define the log's formats and units (written before the data)."""
STARTUP_TYPES = DEFINITION_TYPES | {"PARM", "MSG", "VER"}
"""Records ArduPilot writes at the start of every log, before its first data record: the
definitions, the parameter block (every parameter, one PARM record each) and the start-up
messages. A log holding nothing else stopped in its start-up block: a copy cut short, whatever
LOG_BITMASK logs (every configuration logs data after it)."""


def cut_in_startup(name: str, size: int, recs: _Records, declared: list[str]) -> ImucalError:
    """A log that ends in its start-up block, after the definitions and before any data (the
    parameter block a copy stopped in: not a logging configuration to change; session 8
    T8-5)."""
    held = []
    for n in ("PARM", "MSG", "VER"):
        ofs = recs.offsets(n)
        k = 0 if not ofs.size else \
            int(np.count_nonzero(ofs + int(recs.r.formats[recs.r.name_to_id[n]].len) <= size))
        if k:
            held.append(f"{k:,} {n} record{'s' * (k != 1)}")
    what = ", ".join(held) or "the start of its parameter block"
    defines = (f"; its FMT records declare {', '.join(declared[:6])}" if declared else "")
    return ImucalError(f"{name}: the file is cut short at byte {size} inside its start-up "
                       f"block (its format definitions and {what}, before any data "
                       f"record{defines}): no IMU data to read; copy the whole log from the "
                       "vehicle again")


def looks_like_dataflash(path: Path) -> bool:
    """A DataFlash log starts with an FMT record (A3 95 80)."""
    try:
        with open(path, "rb") as f:
            return f.read(3) == HEAD + b"\x80"
    except OSError:
        return False


class _Records:
    """Every record of the needed types, as numpy structured arrays (scaled fields as float)."""

    def __init__(self, reader, notes: list[str], warns: list[str]):
        self.r = reader
        self.buf = np.frombuffer(reader.data_map, np.uint8)
        self.notes = notes
        self.warns = warns
        self._cache: dict[str, dict[str, np.ndarray] | None] = {}
        self.failed: dict[str, tuple[int, int, str]] = {}
        """Types whose records could not be decoded: name → (records, first offset, why)."""
        self.cut = ""
        """The type of the record the file ends inside ("?" unknown), set by check_end."""
        self.damaged_fmts: dict[str, str] = {}
        """Types whose FMT record's type id is damaged (another type's, or not the one their
        records carry): name → why. Their records are never decoded as data."""

    @property
    def names(self) -> list[str]:
        return sorted(n for n, i in self.r.name_to_id.items() if self.r.counts[i])

    def check_end(self) -> None:
        """Warn once when the file ends inside a record: the last indexed record runs past
        the end, or bytes after it (not zero / erased-flash padding) are a record cut short."""
        last_end, last_name = 0, ""
        for name, mtype in self.r.name_to_id.items():
            if self.r.counts[mtype] and len(self.r.offsets[mtype]):
                end = int(max(self.r.offsets[mtype])) + int(self.r.formats[mtype].len)
                if end > last_end:
                    last_end, last_name = end, name
        size = int(self.buf.size)
        if last_end > size:
            self.cut = last_name
            self.warns.append(f"{last_name}: the last record is cut short (file truncated); "
                              "dropped")
        elif 0 < last_end < size:
            tail = self.buf[last_end:]
            if np.any((tail != 0) & (tail != 0xFF)):
                self.cut = "?"
                self.warns.append(f"the file ends inside a record, cut short (file "
                                  f"truncated): the {size - last_end} byte(s) after the last "
                                  "whole record were dropped")

    def offsets(self, name: str) -> np.ndarray:
        mtype = self.r.name_to_id.get(name)
        return np.asarray(self.r.offsets[mtype] if mtype is not None else [], np.int64)

    def get(self, name: str) -> dict[str, np.ndarray] | None:
        if name in self._cache:
            return self._cache[name]
        out = self._decode(name)
        self._cache[name] = out
        return out

    def _fail(self, name: str, ofs: np.ndarray, why: str) -> None:
        self.failed[name] = (int(ofs.size), int(ofs.min()) if ofs.size else -1, why)

    def held(self, name: str) -> str:
        """How many records of a type, and where the first is (for the damage warnings)."""
        if name in self.failed:
            n, first, _ = self.failed[name]
        else:
            ofs = self.offsets(name)
            n, first = int(ofs.size), int(ofs.min()) if ofs.size else -1
        return f"{n} record{'s' * (n != 1)}, the first at byte {first}"

    def _decode(self, name: str) -> dict[str, np.ndarray] | None:
        mtype = self.r.name_to_id.get(name)
        if mtype is None or not self.r.counts[mtype]:
            return None
        fmt = self.r.formats[mtype]
        ofs = self.offsets(name)
        if name in self.damaged_fmts:
            self._fail(name, ofs, self.damaged_fmts[name])
            return None
        try:
            dtype = np.dtype([(c, _DTYPES[f]) for c, f in zip(fmt.columns, fmt.format,
                                                               strict=True)])
        except (KeyError, ValueError, TypeError):
            self._fail(name, ofs, f"its FMT record's format {fmt.format!r} (columns "
                                  f"{','.join(fmt.columns)!r}) is not understood")
            return None
        if dtype.itemsize != fmt.len - 3:
            self._fail(name, ofs, f"its FMT record gives a length of {fmt.len} bytes, its "
                                  f"format {fmt.format!r} makes {dtype.itemsize + 3}")
            return None
        whole = ofs + fmt.len <= self.buf.size
        if not whole.all():
            if self.cut != name:  # else check_end has said so
                self.warns.append(f"{name}: the last record is cut short (file truncated); "
                                  "dropped")
            ofs = ofs[whole]
        rows = np.empty((ofs.size, dtype.itemsize), np.uint8)
        body = ofs + 3
        for j in range(dtype.itemsize):  # column by column: no n × itemsize index array
            rows[:, j] = self.buf[body + j]
        rec = rows.view(dtype).reshape(-1)
        out = {}
        for c, f in zip(fmt.columns, fmt.format, strict=True):
            v = rec[c]
            out[c] = v * _SCALE[f] if f in _SCALE else v
        out["_offset"] = ofs
        return out


def _vec(d: dict, prefix: str) -> np.ndarray:
    return np.stack([d[f"{prefix}X"], d[f"{prefix}Y"], d[f"{prefix}Z"]], axis=-1).astype(float)


def _pair(ta, a, tg, g):
    order = np.argsort(tg, kind="stable")
    tg, g = tg[order], g[order]
    inside = (ta >= tg[0]) & (ta <= tg[-1])
    ta, a = ta[inside], a[inside]
    return ta, a, np.stack([np.interp(ta, tg, g[:, i]) for i in range(3)], axis=-1), inside


def unusable(d: dict, numeric: tuple[str, ...], times: tuple[str, ...] = ()) -> str | None:
    """Why records decoded from a damaged FMT record cannot be used: a field imucal reads is
    missing (its name damaged) or is not a number (its type letter damaged); None if usable.
    ``times``: one of these is the sample time."""
    if times and not any(c in d for c in times):
        return f"no {' or '.join(times)} field in its FMT record"
    for c in (*numeric, *(c for c in times if c in d)):
        if c not in d:
            return f"no {c} field in its FMT record"
        if not np.issubdtype(d[c].dtype, np.number):
            return f"its FMT record gives {c} a text type, not a number"
        if d[c].dtype == np.float16:  # 'g', one bit from 'c' (the same size): no ArduPilot
            return f"its FMT record gives {c} the half-float type 'g', which ArduPilot " \
                   "never logs it as"
    return None


ANGLE_LIMITS_DEG = {"Roll": 180.0, "Pitch": 90.0, "Yaw": 360.0}
"""|angle| no attitude reaches (ZYX Euler angles; ArduPilot's yaw is 0…360)."""


def beyond_angles(d: dict) -> str | None:
    """Euler angles beyond any attitude's (a damaged FMT type letter of the same size: 'c'
    read as 'C', unsigned, turns −1° into 654.35°; a yaw 'C' read as 'c' turns 350° into
    −305.36°), or None."""
    for c, lim in ANGLE_LIMITS_DEG.items():
        v = np.asarray(d[c], float)
        low = 0.0 if c == "Yaw" else -lim  # ArduPilot logs yaw wrapped to 0…360
        n = int(np.sum((v < low - 0.5) | (v > lim + 0.5)))
        if n:
            span = "0…360" if c == "Yaw" else f"±{lim:g}"
            return f"{n} of its {v.size} {c} values are beyond {span}°, which no attitude reaches"
    return None


SOURCE_TYPES = {"IMU": ("IMU", 0), "IMU2": ("IMU", 1), "IMU3": ("IMU", 2), "ACC": ("ACC", 0),
                "ACC1": ("ACC", 0), "ACC2": ("ACC", 1), "ACC3": ("ACC", 2), "GYR": ("ACC", 0),
                "GYR1": ("ACC", 0), "GYR2": ("ACC", 1), "GYR3": ("ACC", 2),
                "ISBH": ("ISBH", None), "ISBD": ("ISBH", None)}
"""The message types of each IMU source (--topic) and their instance (--imu) when the type is
one instance; a type with an ``I`` field holds every instance."""
_IMU_FIELDS = ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")
NAMED_BY = {"IMU": ("GyrX", "AccX"), "IMU2": ("GyrX", "AccX"), "IMU3": ("GyrX", "AccX"),
            "ACC": ("AccX",), "ACC1": ("AccX",), "ACC2": ("AccX",), "ACC3": ("AccX",),
            "GYR": ("GyrX",), "GYR1": ("GyrX",), "GYR2": ("GyrX",), "GYR3": ("GyrX",),
            "ISBH": ("smp_rate",), "ISBD": ("seqno",), "ATT": ("Roll", "Pitch", "Yaw"),
            "AHR2": ("Roll", "Pitch", "Yaw"), "PARM": ("Name", "Value"), "MSG": ("Message",)}
"""The types imucal reads, and fields that tell one of them under a damaged name (IMT, one
bit from IMU, is another message: it has no GyrX)."""


def _lost(recs: _Records, name: str, reason: str, inst: int | None = None) -> LostSource:
    topic, one = SOURCE_TYPES[name]
    mtype = recs.r.name_to_id.get(name)
    if inst is None and mtype is not None and "I" not in recs.r.formats[mtype].columns:
        inst = one
    return LostSource(f"{name}[{inst}]" if inst is not None else name, topic, inst,
                      f"{reason} (damaged FMT record?)", recs.held(name))


def _instances(recs: _Records, base: str) -> list[tuple[int, str, dict]]:
    """(instance, message name, records) for IMU-like messages: one message with an ``I``
    field, or the numbered ones (IMU, IMU2, IMU3 / ACC1, ACC2 …)."""
    out = []
    d = recs.get(base)
    if d is not None and "I" in d:
        for i in np.unique(d["I"]):
            m = d["I"] == i
            out.append((int(i), base, {k: v[m] for k, v in d.items()}))
        return out
    if d is not None:
        out.append((0, base, d))
    for k in (1, 2, 3):
        nm = f"{base}{k}" if base != "IMU" else f"IMU{k + 1}"
        dd = recs.get(nm)
        if dd is not None:
            out.append((k - 1 if base != "IMU" else k, nm, dd))
    return out


def _batches(recs: _Records, lost: list[LostSource],
             ) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
    """ISBH/ISBD batch-sampler data: (sensor type 0 accel / 1 gyro, instance) → (t_s, N×3);
    ``lost`` is told when their records are unusable."""
    h, d = recs.get("ISBH"), recs.get("ISBD")
    if h is None or d is None:
        return {}
    for nm, rec, need in (("ISBH", h, ("N", "type", "instance", "mul", "smp_cnt", "smp_rate",
                                       "SampleUS")),
                          ("ISBD", d, ("N", "seqno", "x", "y", "z"))):
        why = unusable(rec, need)
        if why is not None:
            lost.append(_lost(recs, nm, why))
            return {}
    k = np.searchsorted(h["_offset"], d["_offset"]) - 1  # the header each data record follows
    ok = (k >= 0) & (h["N"][np.clip(k, 0, None)] == d["N"])
    if not ok.all():
        recs.warns.append(f"{int((~ok).sum())} ISBD records without their ISBH header skipped")
    k, x, y, z, seq = k[ok], d["x"][ok], d["y"][ok], d["z"][ok], d["seqno"][ok].astype(np.int64)
    idx = seq[:, None] * 32 + np.arange(32)[None, :]
    valid = idx < h["smp_cnt"][k][:, None]
    mul = h["mul"][k].astype(float)[:, None]
    rate = h["smp_rate"][k].astype(float)[:, None]
    t = (h["SampleUS"][k].astype(float)[:, None] + idx * 1e6 / np.where(rate > 0, rate, np.nan))
    v = np.stack([x / mul, y / mul, z / mul], axis=-1)
    out = {}
    kind = np.broadcast_to(h["type"][k][:, None], valid.shape)
    inst = np.broadcast_to(h["instance"][k][:, None], valid.shape)
    for key in set(zip(kind[valid].tolist(), inst[valid].tolist(), strict=True)):
        m = valid & (kind == key[0]) & (inst == key[1]) & np.isfinite(t)
        tt, vv = t[m] * 1e-6, v[m]
        order = np.argsort(tt, kind="stable")
        out[(int(key[0]), int(key[1]))] = (tt[order], vv[order])
    return out


@contextlib.contextmanager
def _captured_output():
    """What pymavlink prints while indexing (its C indexer writes to the file descriptors
    directly, one line per damaged byte), kept off the terminal and returned as text."""
    text = io.StringIO()
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield text
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            text.write(tmp.read().decode("latin-1"))


@contextlib.contextmanager
def _tolerant_formats():
    """pymavlink refuses a whole log when one FMT record names a format character it does not
    know (one flipped bit does it): while it indexes, such a format is given to it with the
    unknown characters as ``B``, so that every other type stays readable. The format keeps
    its damaged text, which :class:`_Records` cannot decode and names in a warning."""
    from pymavlink import DFReader

    base = DFReader.DFFormat
    if getattr(base, "imucal_tolerant", False):  # already (a read in another thread)
        yield
        return

    class Tolerant(base):
        imucal_tolerant = True

        def __init__(self, type, name, flen, format, columns, oldfmt=None):  # noqa: A002
            try:
                super().__init__(type, name, flen, format, columns, oldfmt)
            except Exception:  # noqa: BLE001 - pymavlink raises a bare Exception
                known = DFReader.FORMAT_TO_STRUCT
                super().__init__(type, name, flen,
                                 "".join(c if c in known else "B" for c in format), columns,
                                 oldfmt)
                self.format = format

    DFReader.DFFormat = Tolerant
    try:
        yield
    finally:
        DFReader.DFFormat = base


def _first_at(chatter: str, what: str) -> str:
    """' at byte N' for the first of pymavlink's messages ``what … at N`` (or '')."""
    import re

    m = re.search(re.escape(what) + r"[^\n]*? at (\d+)", chatter)
    return f" at byte {m.group(1)}" if m else ""


_FMT_LEN = 89
"""An FMT record: A3 95 80, type, length, name[4], format[16], columns[64]."""


def _fmt_records(data: bytes) -> list[tuple[int, int, int, str]]:
    """(offset, type id, record length, name) of every FMT record of a DataFlash log, found by
    their header and checked as text (a name, format letters and column names)."""
    out = []
    i = data.find(HEAD + b"\x80")
    while 0 <= i <= len(data) - _FMT_LEN:
        name, fmt = data[i + 5 : i + 9].rstrip(b"\0"), data[i + 9 : i + 25].rstrip(b"\0")
        if name and fmt and name.isascii() and name.isalnum() and fmt.isascii() and \
                fmt.isalpha() and data[i + 4] > 3:
            out.append((i, data[i + 3], data[i + 4], name.decode("ascii")))
            i = data.find(HEAD + b"\x80", i + _FMT_LEN)
        else:
            i = data.find(HEAD + b"\x80", i + 1)
    return out


def _record_chains(data: bytes, mtype: int, length: int, most: int = 64) -> bool:
    """Whether the records of type ``mtype`` are ``length`` bytes long: most of the first
    ``most`` are followed by a record header (the log's records are back to back, so a record
    of another length breaks the chain)."""
    hits = tries = 0
    i = data.find(HEAD + bytes([mtype]))
    while i >= 0 and tries < most:
        tries += 1
        hits += data[i + length : i + length + 2] == HEAD
        i = data.find(HEAD + bytes([mtype]), i + 1)
    return tries > 0 and hits * 2 > tries


def _damaged_fmt_type(data: bytes, chatter: str) -> tuple[int, int, str] | None:
    """A FMT record whose type byte is damaged (pymavlink stopped at a record of a type no FMT
    record declares): (its offset, the type its records carry, why), when exactly one FMT
    record declares a type one bit from that one and has the length its records chain with;
    else None."""
    import re

    m = re.search(r"unknown msg type 0x[0-9a-f]{2} \((\d+)\) at (\d+)", chatter)
    if m is None:
        return None
    carried = int(m.group(1))
    fmts = _fmt_records(data)
    declared: dict[int, list[tuple[int, str]]] = {}
    for at, t, _n, nm in fmts:
        declared.setdefault(t, []).append((at, nm))
    if carried in declared:
        return None
    fits = [(at, t, n, nm) for at, t, n, nm in fmts
            if bin(t ^ carried).count("1") == 1 and _record_chains(data, carried, n)]
    if len({nm for *_, nm in fits}) != 1:
        return None
    at, t, n, nm = fits[0]
    others = sorted({o for _a, o in declared[t] if o != nm})
    also = f" (declared by {', '.join(others)}'s FMT record too)" if others else ""
    return at, carried, (f"its FMT record (at byte {at}) declares type {t}{also}, one bit from "
                         f"{carried}, the type its records carry")


def _damaged_fmt_length(reader, data) -> tuple[int, int, str, str] | None:
    """A FMT record whose length byte is damaged: pymavlink steps over that type's records by
    the length, so a wrong one swallows the records after each of them (a flipped bit in PM's
    made one IMU sample vanish without a word). (its offset, the length its format makes,
    its name, why) when the length disagrees with the format and the type's records chain with
    the format's length; else None (the format is the damaged one, or nothing is)."""
    import struct

    for mtype, fmt in sorted(reader.formats.items()):
        if mtype == 0x80 or not reader.counts[mtype]:
            continue
        try:
            size = struct.calcsize(fmt.msg_struct) + 3
        except struct.error:
            continue
        if size == fmt.len or not _record_chains(data, mtype, size):
            continue  # (when both chain, too few records tell: the format's is ArduPilot's)
        at = next((a for a, t, n, nm in _fmt_records(data) if t == mtype and n == fmt.len
                   and nm == fmt.name), None)
        if at is None or not 3 < size < 256:
            continue
        return at, size, fmt.name, (f"its FMT record (at byte {at}) gives a length of "
                                    f"{fmt.len} bytes, its format {fmt.format!r} and its records "
                                    f"{size}")
    return None


class _PatchedMap(bytes):
    """The log's bytes with a damaged FMT type byte set back, given to pymavlink in place of
    its memory map (:func:`_read_with`)."""

    def close(self) -> None:
        pass


def _read_with(path: Path, data: bytes | None):
    """pymavlink's reader of ``path`` (of ``data`` instead of the file's bytes, when given),
    and what it printed."""
    from pymavlink import DFReader

    shim = None
    if data is not None:
        import mmap
        import types

        shim = types.SimpleNamespace(MAP_PRIVATE=mmap.MAP_PRIVATE, PROT_READ=mmap.PROT_READ,
                                     ACCESS_READ=mmap.ACCESS_READ,
                                     mmap=lambda *_a, **_k: _PatchedMap(data))
    saved = DFReader.mmap
    try:
        with _captured_output() as chatter, _tolerant_formats():
            if shim is not None:
                DFReader.mmap = shim
            reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    finally:
        DFReader.mmap = saved
    return reader, chatter.getvalue()


def _type_collisions(reader) -> dict[str, str]:
    """Types that two FMT records declare under two names (one of them is damaged; pymavlink
    reads the type's records by the later): name → why, for the name whose length the type's
    records do not chain with (the damaged record), or for both when that does not tell."""
    data = reader.data_map
    by_type: dict[int, list[tuple[int, int, str]]] = {}
    for at, t, n, nm in _fmt_records(data):
        if nm not in {x for *_r, x in by_type.get(t, [])}:
            by_type.setdefault(t, []).append((at, n, nm))
    out = {}
    for t, decl in by_type.items():
        if len(decl) < 2:
            continue
        words = " and ".join(f"{nm}'s at byte {at}" for at, _n, nm in decl)
        sound = [nm for _at, n, nm in decl if _record_chains(data, t, n)]
        for _at, _n, nm in decl:
            if len(sound) != 1 or nm not in sound:
                out[nm] = (f"its type id {t} is declared by two FMT records ({words})"
                           + (f": {nm}'s is the damaged one (the type's records have "
                              f"{sound[0]}'s length)" if len(sound) == 1 else
                              ": one of them is damaged"))
    return out


def read_dataflash(path: Path, sel: SourceSelection) -> LogImu:
    """The selected IMU source of an ArduPilot DataFlash log (see the module docstring)."""
    name = str(path)  # the log as the user named it, for the errors
    if path.is_file() and path.stat().st_size == 0:
        raise ImucalError(f"{name}: the file is empty (0 bytes): the log was not written or "
                          "copied; copy the .bin from the flight controller's SD card again")
    retyped: dict[str, str] = {}
    patched: bytearray | None = None
    reader = None
    try:
        reader, text = _read_with(path, None)
        for _ in range(3):  # a damaged FMT type byte stops pymavlink at that type's records;
            # a damaged length misplaces the records after that type's
            data = bytes(patched) if patched is not None else reader.data_map
            found = _damaged_fmt_type(data, text) if "unknown msg type" in text else None
            if found is not None:
                at, value, why = found
                field = 3
            elif (wrong := _damaged_fmt_length(reader, data)) is not None:
                at, value, _nm, why = wrong
                field = 4
            else:
                break
            fmt_name = data[at + 5 : at + 9].rstrip(b"\0").decode("ascii")
            patched = bytearray(data)
            patched[at + field] = value  # so that pymavlink reads on; the records stay unused
            retyped[fmt_name] = why
            with contextlib.suppress(Exception):
                reader.filehandle.close()
            reader, text = _read_with(path, bytes(patched))
    except Exception as exc:  # noqa: BLE001 - pymavlink raises bare exceptions on damage
        if reader is not None:  # a failure after the log was opened leaves no file open
            with contextlib.suppress(Exception):
                reader.filehandle.close()
        raise ImucalError(f"{name}: not a readable DataFlash log ({type(exc).__name__}: {exc})"
                          ) from None
    notes: list[str] = []
    warns: list[str] = []
    bad = text.count("bad header")
    damage = []
    if bad:
        damage.append(f"{bad} bytes without a record header skipped (the first"
                      f"{_first_at(text, 'bad header')})")
        warns.append(f"the log is damaged in places: {damage[-1]} (samples there are "
                     "missing, counted as gaps)")
    if "unknown msg type" in text:
        size = path.stat().st_size
        damage.append(f"reading stopped{_first_at(text, 'unknown msg type')} of {size}, at a "
                      "record of a type no FMT record declares (a damaged FMT record or "
                      "record header): the rest of the log is not read")
        warns.append(f"the log is damaged: {damage[-1]}")
    try:
        recs = _Records(reader, notes, warns)
        collided = _type_collisions(reader)
        recs.damaged_fmts = {**collided, **retyped}
        for nm, why in recs.damaged_fmts.items():  # those imucal reads say so where read
            if nm not in NAMED_BY:  # (a collided name's records are the other type's)
                held = "" if nm in collided else f" ({recs.held(nm)})"
                warns.append(f"the log is damaged: {nm}{held} cannot be read: {why} (damaged "
                             "FMT record?)")
        recs.check_end()
        return _read(recs, name, sel, notes, warns, "; ".join(damage))
    finally:
        with contextlib.suppress(Exception):
            reader.filehandle.close()


def _read(recs: _Records, name: str, sel: SourceSelection, notes: list[str],
          warns: list[str], damage: str = "") -> LogImu:
    sources: list[Source] = []
    streams: dict[int, tuple] = {}

    def add(src, t, a, g, temp):
        sources.append(src)
        streams[id(src)] = (t, a, g, temp)

    lost: list[LostSource] = []
    present = recs.names
    for want, fields in NAMED_BY.items():
        if want in present:
            continue
        for mtype, fmt in sorted(recs.r.formats.items()):
            if not recs.r.counts[mtype] or fmt.name in NAMED_BY or \
                    not one_bit_apart(want, fmt.name) or not set(fields) <= set(fmt.columns):
                continue
            named = f"its FMT record names it {fmt.name!r}, one bit from {want} (damaged FMT " \
                    "record?)"
            ofs = recs.r.offsets[mtype]
            held = f"{len(ofs)} record{'s' * (len(ofs) != 1)}, the first at byte {min(ofs)}"
            if want in SOURCE_TYPES:
                topic, inst0 = SOURCE_TYPES[want]
                inst0 = None if "I" in fmt.columns else inst0
                lost.append(LostSource(want if inst0 is None else f"{want}[{inst0}]", topic,
                                       inst0, named, held))
            else:
                warns.append(f"{want} ({held}) cannot be read: {named}")
            break
    for inst, nm, d in _instances(recs, "IMU"):
        why = unusable(d, _IMU_FIELDS, ("TimeUS",))
        if why is not None:
            lost.append(_lost(recs, nm, why, inst))
            continue
        t = d["TimeUS"] * 1e-6
        temp = d["T"].astype(float) if "T" in d and unusable(d, ("T",)) is None else None
        if temp is None and (why := unusable(d, ("T",))) is not None and \
                ("T" in d or near_name("T", d)):
            near = f" ({near_name('T', d)!r}, one bit from it, instead)" if "T" not in d else ""
            warns.append(f"{nm}[{inst}]: {why}{near} (damaged FMT record?): read without its "
                         "temperature")
        rate, dur, gaps = describe_stream(t)
        add(Source("IMU", inst, t.size, rate, True, True, temp is not None, dur, gaps, (nm,)),
            t, _vec(d, "Acc"), _vec(d, "Gyr"), temp)
    accs = {i: (nm, d) for i, nm, d in _instances(recs, "ACC")}
    gyrs = {i: (nm, d) for i, nm, d in _instances(recs, "GYR")}
    for inst in sorted(set(accs) & set(gyrs)):
        (na, da), (ng, dg) = accs[inst], gyrs[inst]
        bad = [(n_, w) for n_, w in ((na, unusable(da, _IMU_FIELDS[3:], ("SampleUS", "TimeUS"))),
                                     (ng, unusable(dg, _IMU_FIELDS[:3], ("SampleUS", "TimeUS"))))
               if w is not None]
        if bad:
            lost.extend(_lost(recs, n_, w, inst) for n_, w in bad)
            continue
        for n_, d_ in ((na, da), (ng, dg)):
            if "SampleUS" not in d_ and (alike := near_name("SampleUS", d_)) is not None:
                warns.append(f"{n_}[{inst}]: no SampleUS field ({alike!r}, one bit from it, "
                             "instead) in its FMT record (damaged FMT record?): its samples are "
                             "timed by TimeUS, when they were logged")
        ta = (da["SampleUS"] if "SampleUS" in da else da["TimeUS"]) * 1e-6
        tg = (dg["SampleUS"] if "SampleUS" in dg else dg["TimeUS"]) * 1e-6
        t, a, g, _ = _pair(ta, _vec(da, "Acc"), *clean_aux(tg, _vec(dg, "Gyr"), ng, "gyro", warns))
        rate, dur, gaps = describe_stream(t)
        add(Source("ACC", inst, t.size, rate, True, True, False, dur, gaps, (na, ng)),
            t, a, g, None)
    batches = _batches(recs, lost)
    for nm, (_n, _first, why) in sorted(recs.failed.items()):  # types that did not decode
        if nm in SOURCE_TYPES:
            lost.append(_lost(recs, nm, why))
    for (kind, inst), (ta, a) in sorted(batches.items()):
        if kind != 0 or (1, inst) not in batches:
            continue
        tg, g = batches[(1, inst)]
        t, a2, g2, _ = _pair(ta, a, *clean_aux(tg, g, f"ISBD gyro[{inst}]", "gyro", warns))
        rate, dur, gaps = describe_stream(t)
        add(Source("ISBH", inst, t.size, rate, True, True, False, dur, gaps, ("ISBH", "ISBD")),
            t, a2, g2, None)

    topics = recs.names
    if not any(s.accel and s.gyro and s.samples for s in sources) and not (lost or damage):
        declared = [n for n in SOURCE_TYPES if n in recs.r.name_to_id]
        if set(recs.names) <= DEFINITION_TYPES:  # nothing but definitions: a copy cut short
            raise cut_in_definitions(name, int(recs.buf.size), declared)
        if set(recs.names) <= STARTUP_TYPES:  # cut inside the parameter block (T8-5)
            raise cut_in_startup(name, int(recs.buf.size), recs, declared)
        if recs.cut and not declared:  # cut inside a record before any IMU format
            raise ImucalError(
                f"{name}: the file is cut short at byte {int(recs.buf.size)}, before any IMU "
                f"record or its FMT record (it holds: {', '.join(recs.names[:20])}): copy the "
                "whole log again; if the copy is whole, log the IMU (LOG_BITMASK) and record "
                "again")
        if recs.cut and declared:  # not a logging configuration to change (session 4, T12)
            raise ImucalError(
                f"{name}: the file is cut short at byte {int(recs.buf.size)}, before its first "
                f"{declared[0]} record (its FMT records declare {', '.join(declared[:6])}): no "
                "IMU data to read; copy the whole log from the vehicle again")
    src = choose(sources, sel, name, topics, lost, damage)
    if (w := lost_warning(lost, src, sel)) is not None:
        warns.append(w)
    t, a, g, temp = streams[id(src)]
    if temp is None:  # the raw streams carry no temperature: that of the same IMU instance
        imu = next((s for s in sources if s.topic == "IMU" and s.instance == src.instance
                    and s.temperature), None)
        if imu is not None:
            ti, _, _, tempi = streams[id(imu)]
            tt, vv = clean_aux(ti, tempi, imu.label, "temperature", notes)
            if tt.size:
                temp = np.interp(t, tt, vv)
                src.temperature = True
                notes.append(f"temperature from {imu.label}, interpolated onto the samples")
    meta = {"format": FORMAT, "source": src.label}
    msg = recs.get("MSG")
    if msg is not None and "Message" in msg and msg["Message"].dtype.kind == "S" and \
            len(msg["Message"]):
        texts = [m.split(b"\0")[0].decode("latin-1") for m in msg["Message"][:8]]
        meta["firmware"] = next((x for x in texts if x.startswith(("Ardu", "APM"))), texts[0])
        board = [x for x in texts if x and not x.startswith(("Ardu", "APM"))]
        if board:
            meta["messages"] = " | ".join(board[:4])
        uid = boot_uid(texts)
        if uid is not None:  # the board's own identity (docs/batch.md)
            meta["board"], meta["board_uid"] = uid
    parm = recs.get("PARM")
    last: dict[str, float] = {}
    if parm is not None and "Name" in parm and parm["Name"].dtype.kind == "S" and \
            unusable(parm, ("Value",)) is None:
        names = [n.split(b"\0")[0].decode("latin-1") for n in parm["Name"]]
        values = [float(v) for v in parm["Value"].tolist()]
        last = {k: v for k, v in zip(names, values, strict=True) if math.isfinite(v)}
        for p in PARAMETERS:
            if p in last:
                meta[f"param.{p}"] = parameter_text(last[p])
        # INS_TCALn_ENABLE 1 in any PARM record: ArduPilot corrected those samples itself
        active = sorted({int(n[8]) for n, v in zip(names, values, strict=True)
                         if n in ("INS_TCAL1_ENABLE", "INS_TCAL2_ENABLE", "INS_TCAL3_ENABLE")
                         and v == 1})
        if active:
            meta["ins_tcal_active"] = ",".join(map(str, active))
    elif parm is not None:
        warns.append(f"PARM ({recs.held('PARM')}) cannot be read: no Name text and Value "
                     "number in its FMT record (damaged FMT record?): the log's parameters "
                     "(AHRS_TRIM_X/Y among them) are not read")
    tus = [r["TimeUS"] for n in ("IMU", "ATT", "GPS", "BARO") if (r := recs.get(n)) is not None
           and unusable(r, (), ("TimeUS",)) is None and len(r["TimeUS"])]
    if tus:
        span = (max(int(x.max()) for x in tus) - min(int(x.min()) for x in tus)) * 1e-6
        meta["log_duration_s"] = f"{span:.3f}"
    for s in sources:
        meta[f"rate_hz.{s.label}"] = f"{s.rate_hz:.3f}"
    att_t = att_q = None
    att_topic = ""
    att = recs.get("ATT")
    ahr = recs.get("AHR2")
    euler = ("Roll", "Pitch", "Yaw")
    att_why = (unusable(att, euler, ("TimeUS",)) or beyond_angles(att)) if att is not None \
        else None
    ahr_why = None
    if ahr is not None:
        ahr_why = unusable(ahr, ("Q1", "Q2", "Q3", "Q4"), ("TimeUS",))
        if ahr_why is not None and unusable(ahr, euler, ("TimeUS",)) is None:
            ahr_why = beyond_angles(ahr)
    if att is not None and att_why is None:
        att_t = att["TimeUS"] * 1e-6
        att_q = frd_ned_to_sensor_enu(euler_deg_to_q(att["Roll"], att["Pitch"], att["Yaw"]))
        att_topic = "ATT"
    elif ahr is not None and ahr_why is None:
        att_t = ahr["TimeUS"] * 1e-6
        if unusable(ahr, ("Q1", "Q2", "Q3", "Q4")) is None:
            q = np.stack([ahr["Q1"], ahr["Q2"], ahr["Q3"], ahr["Q4"]], axis=-1).astype(float)
        else:
            q = euler_deg_to_q(ahr["Roll"], ahr["Pitch"], ahr["Yaw"])
        att_q = frd_ned_to_sensor_enu(q)
        att_topic = "AHR2"
    for nm, att_bad in (("ATT", att_why), ("AHR2", ahr_why)):
        if att_bad is not None:
            warns.append(f"{nm} ({recs.held(nm)}) cannot be read: {att_bad} (damaged FMT "
                         "record?)"
                         + (f"; the attitude reference is {att_topic}'s" if att_topic else
                            ": the log's attitude reference is not read"))
    for nm, (_n, _first, why) in sorted(recs.failed.items()):
        if nm not in SOURCE_TYPES:
            warns.append(f"{nm} ({recs.held(nm)}) cannot be read: {why} (damaged FMT "
                         "record?)" + (f"; the attitude reference is {att_topic}'s"
                                       if nm in ("ATT", "AHR2") and att_topic else ""))
    trim = (last.get("AHRS_TRIM_X", 0.0), last.get("AHRS_TRIM_Y", 0.0))
    if att_q is not None and any(trim):
        att_q = _untrimmed(att_q, *trim)
        notes.append(f"{att_topic}: AHRS_TRIM_X/Y ({math.degrees(trim[0]):.2f}°, "
                     f"{math.degrees(trim[1]):.2f}°) taken out: the reference is the board's "
                     "attitude, as the IMU sees it")
    return LogImu(t_s=t, accel=frd_to_sensor(a), gyro=frd_to_sensor(g), temp=temp, source=src,
                  sources=sources, format=FORMAT, frame=FRD_FRAME_NOTE,
                  time_base="ArduPilot TimeUS, µs since boot", attitude_t_s=att_t,
                  attitude_q=att_q, attitude_topic=att_topic, metadata=meta, notes=notes, warnings=warns,
                  topics=topics)
