"""What a file is by its first bytes, whatever its name (docs/flight-logs.md, "how it is
recognised"): a flight log's, a ROS bag's or an MCAP's magic, text (a CSV), or a compressed
archive, which no reader takes. The suffix decides only when the content names no format (a log
whose header is damaged, an empty file): a ``.ulg`` that opens with DataFlash's FMT record is
read as DataFlash, a CSV saved as ``.bin`` as a CSV, a ROS 1 bag saved as ``.dat`` as a bag."""

from __future__ import annotations

from pathlib import Path

from imucal.errors import ImucalError

ULOG_MAGIC = b"ULog\x01\x12\x35"
"""PX4 ULog's file magic (imucal.logs.ulog.MAGIC is this one)."""
DATAFLASH_MAGIC = b"\xa3\x95\x80"
"""ArduPilot DataFlash: the log opens with an FMT record (head A3 95, type 0x80)."""
MCAP_MAGIC = b"\x89MCAP0\r\n"
"""MCAP's opening magic (imucal.session.records.MAGIC is this one)."""
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
"""A ROS 1 bag's version line (format 2.0, the only one rosbags reads)."""
SQLITE_MAGIC = b"SQLite format 3\x00"
"""SQLite 3's database header: a ROS 2 bag's ``.db3`` storage."""
_MAGICS = (ULOG_MAGIC, DATAFLASH_MAGIC, MCAP_MAGIC, ROSBAG1_MAGIC, SQLITE_MAGIC)
BAG_STORAGE_SUFFIX = {"rosbag1": ".bag", "sqlite": ".db3", "mcap": ".mcap"}
"""The suffix rosbags needs to open each bag storage (it chooses its reader by the name)."""

_HEAD_BYTES = 4096
"""Bytes read to judge a file: magics are at its start; text is judged on this much."""

COMPRESSED: tuple[tuple[bytes, str, str], ...] = (
    (b"\x1f\x8b", "gzip", "gunzip -k {name}"),
    (b"PK\x03\x04", "zip", "unzip {name}"),
    (b"PK\x05\x06", "zip", "unzip {name}"),
    (b"\xfd7zXZ\x00", "xz", "unxz -k {name}"),
    (b"\x28\xb5\x2f\xfd", "zstd", "unzstd {name}"),
    (b"7z\xbc\xaf\x27\x1c", "7-Zip", "7z x {name}"),
)
"""(magic, format, the command that unpacks it) of the archives a log is often shipped in."""

_TEXT_CONTROLS = frozenset(range(0x20)) - {0x09, 0x0A, 0x0C, 0x0D} | {0x7F}
"""Bytes no text file holds (C0 controls but tab, newline, form feed, carriage return; DEL).
4 KiB of a binary log hold some with certainty (a NUL within its first record)."""


def head(path: str | Path, size: int = _HEAD_BYTES) -> bytes | None:
    """The file's first ``size`` bytes, None when it cannot be read as a file."""
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError:
        return None


def _bzip2(b: bytes) -> bool:
    # "BZh" + block size 1-9 + a block's or the end-of-stream's magic: printable at first, so
    # told apart from text by all 10 bytes
    return (len(b) >= 10 and b[:3] == b"BZh" and b[3:4] in b"123456789" and
            b[4:10] in (b"1AY&SY", b"\x17rE8P\x90"))


def compression(b: bytes) -> tuple[str, str] | None:
    """(format, unpacking command with ``{name}``) when ``b`` opens a compressed archive."""
    for magic, fmt, command in COMPRESSED:
        if b.startswith(magic):
            return fmt, command
    if _bzip2(b):
        return "bzip2", "bunzip2 -k {name}"
    return None


def is_text(b: bytes) -> bool:
    """Whether ``b`` (a file's first bytes, not empty) is text: no byte a binary format holds
    and text does not (:data:`_TEXT_CONTROLS`); any encoding that keeps ASCII as ASCII."""
    return bool(b) and not _TEXT_CONTROLS.intersection(b) and compression(b) is None


def content_kind(path: str | Path) -> str | None:
    """"ulog", "dataflash", "mcap", "rosbag1" (a ROS 1 bag), "sqlite" (a ROS 2 bag's .db3),
    "text", "compressed" by the file's first bytes; None when they name none of them (empty,
    unreadable, a damaged header, another binary format, or too short to hold a whole magic
    that they begin)."""
    b = head(path)
    if not b:
        return None
    if any(len(b) < len(m) and m.startswith(b) for m in _MAGICS):
        return None  # a file cut inside a magic: its suffix decides (and its reader says cut)
    for magic, kind in ((ULOG_MAGIC, "ulog"), (DATAFLASH_MAGIC, "dataflash"),
                        (MCAP_MAGIC, "mcap"), (ROSBAG1_MAGIC, "rosbag1"),
                        (SQLITE_MAGIC, "sqlite")):
        if b.startswith(magic):
            return kind
    if compression(b) is not None:
        return "compressed"
    if is_text(b):
        return "text"
    return None


def refuse_compressed(path: str | Path) -> None:
    """Refuse a compressed file (a log, session or CSV inside gzip, zip, xz, zstd, bzip2,
    7-Zip): every reader would take its bytes for a damaged log or a malformed CSV. The error names the
    archive format and the command that unpacks it."""
    b = head(path, 16)
    found = compression(b) if b else None
    if found is None:
        return
    fmt, command = found
    name = Path(path).name
    raise ImucalError(f"{path}: the file is {fmt}-compressed, and imucal does not read "
                      f"archives: unpack it first ({command.format(name=name)}) and give the "
                      "unpacked file")


def is_matlab(b: bytes) -> bool:
    """A MATLAB MAT-file (level 5 or 7.3): its 116-byte text header opens 'MATLAB 5.0 MAT-file'
    (7.3: 'MATLAB 7.3 MAT-file', HDF5 after it)."""
    return b.startswith(b"MATLAB ") and b"MAT-file" in b[:24]


def refuse_foreign(path: str | Path) -> None:
    """Refuse a file of a format no reader takes but its magic names (a MATLAB MAT-file, as
    data sets such as BROAD ship): read as a CSV it would be "a byte that is not UTF-8 text
    … fix or remove that line", no fix for it (session 10 T10-6b)."""
    b = head(path, 64)
    if b and is_matlab(b):
        raise ImucalError(f"{path}: a MATLAB MAT-file, which imucal does not read: write its "
                          "IMU samples to a CSV with the columns t, ax, ay, az, gx, gy, gz "
                          "(docs/conventions.md §3.1; in Python scipy.io.loadmat, then "
                          "numpy.savetxt) and give that")
