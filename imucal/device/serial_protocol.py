"""The binary serial protocol between the imucal firmware and the host (docs/serial-protocol.md).

Frame: A5 5A | type u8 | length u8 | payload | CRC-16/CCITT-FALSE (LE) over type, length and
payload. Types:
  0x01 SAMPLE  counter u32, t_us u32, 7 × int16 (accel xyz, temperature, gyro xyz) — 22 bytes
  0x02 CONFIG  version (8 chars), accel_range_g u8, gyro_range_dps u16, dlpf u8, smplrt_div u8,
               address u8, who_am_i u8, baud u32 — the configuration the firmware applied
  0x03 STATUS  fifo_overflows u32, samples_lost u32, flags u8
Host → firmware: ASCII lines ``HELLO``, ``CFG <accel_g> <gyro_dps> <dlpf> <div> <addr>``,
``START``, ``STOP``.

``FrameDecoder`` is the fast decoder (numpy fast path over runs of sample frames, compiled
CRC); ``decode_reference`` the slow obvious byte-by-byte one. A test keeps them equal, also on
corrupted streams; neither ever emits a frame whose CRC fails.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit

SYNC = b"\xa5\x5a"
T_SAMPLE, T_CONFIG, T_STATUS = 0x01, 0x02, 0x03
SAMPLE_LEN = 22
CONFIG_LEN = 20
STATUS_LEN = 9
LENGTHS = {T_SAMPLE: SAMPLE_LEN, T_CONFIG: CONFIG_LEN, T_STATUS: STATUS_LEN}
SAMPLE_FRAME = 2 + 2 + SAMPLE_LEN + 2  # 28 bytes
FRAME_DTYPE = np.dtype([("sync", "<u2"), ("type", "u1"), ("length", "u1"), ("counter", "<u4"),
                        ("t_us", "<u4"), ("raw", "<i2", (7,)), ("crc", "<u2")])
assert FRAME_DTYPE.itemsize == SAMPLE_FRAME
_SYNC_U16 = 0x5AA5  # A5 5A read as little-endian u16


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), as the firmware computes it."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def _table() -> np.ndarray:
    t = np.zeros(256, np.uint16)
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
        t[i] = c
    return t


_CRC_TABLE = _table()


@njit(cache=True, nogil=True)
def _crc_frames(buf, starts, length, table, out):
    """CRC of ``length`` bytes from each start (frame minus sync and CRC)."""
    for k in range(starts.shape[0]):
        c = 0xFFFF
        s = starts[k]
        for i in range(s, s + length):
            c = ((c << 8) & 0xFFFF) ^ table[((c >> 8) ^ buf[i]) & 0xFF]
        out[k] = c


def encode(ftype: int, payload: bytes) -> bytes:
    body = bytes([ftype, len(payload)]) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


def encode_sample(counter: int, t_us: int, raw) -> bytes:
    return encode(T_SAMPLE, struct.pack("<II7h", counter & 0xFFFFFFFF, t_us & 0xFFFFFFFF,
                                        *[int(v) for v in raw]))


def encode_samples(counter: np.ndarray, t_us: np.ndarray, raw: np.ndarray) -> bytes:
    """Many sample frames at once (numpy), for emulators and benchmarks."""
    n = len(counter)
    f = np.zeros(n, FRAME_DTYPE)
    f["sync"] = _SYNC_U16
    f["type"] = T_SAMPLE
    f["length"] = SAMPLE_LEN
    f["counter"] = counter
    f["t_us"] = t_us
    f["raw"] = raw
    buf = np.frombuffer(f.tobytes(), np.uint8)
    crc = np.empty(n, np.uint16)
    _crc_frames(buf, np.arange(n, dtype=np.int64) * SAMPLE_FRAME + 2, 2 + SAMPLE_LEN,
                _CRC_TABLE, crc)
    f["crc"] = crc
    return f.tobytes()


@dataclass
class ConfigReply:
    version: str
    accel_range_g: int
    gyro_range_dps: int
    dlpf: int
    smplrt_div: int
    address: int
    who_am_i: int
    baud: int
    i2c_10khz: int = 0
    """The sensor's I2C clock in units of 10 kHz (0 from firmware before imucal02: 400 kHz)."""

    def encode(self) -> bytes:
        return encode(T_CONFIG, struct.pack("<8sBHBBBBIB", self.version.encode()[:8].ljust(8),
                                            self.accel_range_g, self.gyro_range_dps, self.dlpf,
                                            self.smplrt_div, self.address, self.who_am_i,
                                            self.baud, self.i2c_10khz))

    @classmethod
    def decode(cls, payload: bytes) -> ConfigReply:
        v, a, g, d, s, addr, who, baud = struct.unpack("<8sBHBBBBI", payload[:19])
        i2c = payload[19] if len(payload) > 19 else 0
        return cls(v.rstrip(b"\x00 ").decode("ascii", "replace"), a, g, d, s, addr, who, baud,
                   i2c)


@dataclass
class Status:
    fifo_overflows: int
    samples_lost: int
    flags: int

    def encode(self) -> bytes:
        return encode(T_STATUS, struct.pack("<IIB", self.fifo_overflows, self.samples_lost,
                                            self.flags))

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        return cls(*struct.unpack("<IIB", payload[:9]))


@dataclass
class Decoded:
    """Decoder output for one feed: samples as arrays, and the other frames in order."""

    counter: np.ndarray
    t_us: np.ndarray
    raw: np.ndarray
    other: list[tuple[int, bytes]]


class FrameDecoder:
    """Incremental decoder: feed bytes as they arrive, get whole frames out. Garbage, bit flips,
    dropped and duplicated bytes: bytes are skipped until a sync pattern starts a frame whose
    length is right for its type and whose CRC checks, so no corrupt sample is ever emitted and
    the stream resynchronises at the next good frame."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.frames = 0
        self.crc_errors = 0
        self.skipped_bytes = 0

    def feed(self, data: bytes) -> Decoded:
        self.buf += data
        buf = np.frombuffer(bytes(self.buf), np.uint8)
        n = len(buf)
        parts_c, parts_t, parts_r, other = [], [], [], []
        pos = 0
        while pos + 4 <= n:
            if not (buf[pos] == 0xA5 and buf[pos + 1] == 0x5A):
                nxt = _find_sync(buf, pos + 1)
                self.skipped_bytes += (nxt if nxt >= 0 else n - 1) - pos
                if nxt < 0:
                    pos = n - 1
                    break
                pos = nxt
                continue
            ftype, length = int(buf[pos + 2]), int(buf[pos + 3])
            if LENGTHS.get(ftype) != length:
                self.skipped_bytes += 1
                pos += 1
                continue
            size = 4 + length + 2
            if pos + size > n:
                break  # wait for the rest
            if ftype == T_SAMPLE:
                k = (n - pos) // SAMPLE_FRAME
                f = np.frombuffer(buf[pos: pos + k * SAMPLE_FRAME].tobytes(), FRAME_DTYPE)
                ok = (f["sync"] == _SYNC_U16) & (f["type"] == T_SAMPLE) & (
                    f["length"] == SAMPLE_LEN)
                run = k if ok.all() else int(np.argmin(ok))
                f = f[:run]
                crc = np.empty(run, np.uint16)
                _crc_frames(buf, pos + 2 + np.arange(run, dtype=np.int64) * SAMPLE_FRAME,
                            2 + SAMPLE_LEN, _CRC_TABLE, crc)
                good = crc == f["crc"]
                if good.all():
                    parts_c.append(f["counter"].copy())
                    parts_t.append(f["t_us"].copy())
                    parts_r.append(f["raw"].copy())
                    self.frames += run
                    pos += run * SAMPLE_FRAME
                    continue
                bad = int(np.argmin(good))
                if bad:
                    parts_c.append(f["counter"][:bad].copy())
                    parts_t.append(f["t_us"][:bad].copy())
                    parts_r.append(f["raw"][:bad].copy())
                    self.frames += bad
                    pos += bad * SAMPLE_FRAME
                self.crc_errors += 1
                self.skipped_bytes += 1
                pos += 1  # a CRC failure: resynchronise from the next byte
                continue
            body = bytes(buf[pos + 2: pos + 4 + length])
            (crc,) = struct.unpack_from("<H", buf.data, pos + 4 + length)
            if crc16(body) != crc:
                self.crc_errors += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            other.append((ftype, body[2:]))
            self.frames += 1
            pos += size
        del self.buf[:pos]
        return _decoded(parts_c, parts_t, parts_r, other)


@njit(cache=True, nogil=True)
def _find_sync(buf, start):
    for i in range(start, buf.shape[0] - 1):
        if buf[i] == 0xA5 and buf[i + 1] == 0x5A:
            return i
    return -1


def _decoded(pc, pt, pr, other) -> Decoded:
    if pc:
        return Decoded(np.concatenate(pc), np.concatenate(pt), np.concatenate(pr), other)
    return Decoded(np.zeros(0, np.uint32), np.zeros(0, np.uint32), np.zeros((0, 7), np.int16),
                   other)


def decode_reference(data: bytes) -> tuple[list[tuple[int, int, tuple]], list[tuple[int, bytes]]]:
    """Slow obvious decoder of a whole stream: (samples [(counter, t_us, raw)], other frames)."""
    samples, other = [], []
    pos, n = 0, len(data)
    while pos + 4 <= n:
        if data[pos:pos + 2] != SYNC:
            pos += 1
            continue
        ftype, length = data[pos + 2], data[pos + 3]
        if LENGTHS.get(ftype) != length:
            pos += 1
            continue
        if pos + 6 + length > n:
            break
        body = data[pos + 2: pos + 4 + length]
        (crc,) = struct.unpack_from("<H", data, pos + 4 + length)
        if crc16(body) != crc:
            pos += 1
            continue
        payload = body[2:]
        if ftype == T_SAMPLE:
            c, t, *raw = struct.unpack("<II7h", payload)
            samples.append((c, t, tuple(raw)))
        else:
            other.append((ftype, payload))
        pos += 6 + length
    return samples, other


def parse_text_line(line: str, max_fields: int = 7) -> tuple[int, ...] | None:
    """6 or 7 integers separated by commas, tabs or spaces, optionally after a label such as
    ``a/g:`` (i2cdevlib's MPU6050_raw example): ax ay az gx gy gz [temp] (``max_fields`` 8: a
    sample number may come first). None if not a sample."""
    s = line.strip()
    if not s:
        return None
    if ":" in s:
        s = s.split(":", 1)[1]
    parts = s.replace(",", " ").replace("\t", " ").split()
    if not 6 <= len(parts) <= max_fields:
        return None
    try:
        vals = tuple(int(p) for p in parts)
    except ValueError:
        return None
    first = 1 if len(vals) == 8 else 0  # a sample number: any u32
    if first and not 0 <= vals[0] < (1 << 32):
        return None
    if len(vals) == 7 and max_fields == 8 and 0 <= vals[0] < (1 << 32):
        first = 1 if any(v < -32768 or v > 32767 for v in vals[:1]) else 0
    if any(v < -32768 or v > 32767 for v in vals[first:]):
        return None
    return vals
