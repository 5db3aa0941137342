"""Checks of what the chunk CRCs do not cover (docs/session-format.md, "Checksums").

* Every metadata record imucal writes carries the CRC-32 of its own content under the key
  :data:`METADATA_CRC_KEY`, so a changed configuration (``gyro_range_dps`` "500" → "250"
  halves every gyro reading) is found on every read, also in a file whose writer died.
* The data-end record carries the MCAP ``data_section_crc`` of a file closed cleanly: the
  CRC-32 of every byte before it (the magic, header, schemas, channels, metadata, chunks and
  message indexes), as the MCAP specification and the ``mcap`` library define it. It is checked
  by ``imucal info`` and ``imucal repair`` (:func:`data_section_crc`), not on every load: it
  reads the whole data section again (the message indexes, 16 B per sample, are otherwise never
  read), while the chunk CRCs and the metadata checksums already cover the data a load returns.
"""

from __future__ import annotations

from collections.abc import Iterator

from imucal import mpu6050
from imucal.session import records as mr
from imucal.session import schema as ss

METADATA_CRC_KEY = "metadata_crc32"
"""The key of a metadata record's own checksum: the CRC-32 (decimal, so also a JSON value, as
every ``imucal.truth`` value is) of the record's body as MCAP encodes it — the name, then the
string map of the other keys in their order — without this key. Written last in the map."""


SEALED_WRITER = "metadata-crc32"
"""Said in the header record's library string by a writer that seals every metadata record
("imucal 0.1.0; metadata-crc32"): a record of its without a checksum is damaged (its key
overwritten), not old. The reader also takes a file with any sealed record for such a file."""


def metadata_crc(name: str, values: dict[str, str]) -> int:
    """CRC-32 of a metadata record's content (``values`` without :data:`METADATA_CRC_KEY`)."""
    return mr.crc32(mr.pstr(name) + mr.string_map(values))


def seal(name: str, values: dict[str, str]) -> dict[str, str]:
    """``values`` with their checksum as the last key (any checksum they carried is replaced)."""
    plain = {k: v for k, v in values.items() if k != METADATA_CRC_KEY}
    return {**plain, METADATA_CRC_KEY: str(metadata_crc(name, plain))}


def unseal(name: str, values: dict[str, str]) -> tuple[dict[str, str], bool | None]:
    """(the values without the checksum, True when the checksum checks out, False when it does
    not, None when the record has none: written before the checksums, or by another tool).

    A key that differs from :data:`METADATA_CRC_KEY` in a few letters is the checksum's key
    damaged, not a record without one."""
    plain = {k: v for k, v in values.items() if k != METADATA_CRC_KEY}
    if METADATA_CRC_KEY not in values:
        if any(_near_key(k) for k in values):
            return plain, False
        return plain, None
    try:
        stored = int(values[METADATA_CRC_KEY])
    except ValueError:
        return plain, False
    return plain, stored == metadata_crc(name, plain)


def _near_key(key: str) -> bool:
    if len(key) != len(METADATA_CRC_KEY):
        return False
    return sum(a != b for a, b in zip(key, METADATA_CRC_KEY, strict=True)) <= 4


RESTORABLE: dict[str, dict[str, tuple[str, ...]]] = {
    ss.CONFIG_METADATA: {
        "accel_range_g": tuple(str(g) for g in mpu6050.ACCEL_RANGES),
        "gyro_range_dps": tuple(str(d) for d in mpu6050.GYRO_RANGES),
        "dlpf_cfg": tuple(str(d) for d in (*mpu6050.DLPF_TABLE, -1)),
    },
}
"""Per record name, the keys whose every valid value :func:`restore` tries: a range overwritten
by another valid one is damage no single flipped bit explains (both are caught by the checksum,
and with a CRC-32 only the content as written checks out)."""


def restore(body: bytes) -> tuple[str, dict[str, str], str] | None:
    """The one content of a damaged metadata record (its body ``body``) that checks out against
    its own checksum: (name, values without the checksum, what was changed), or None when none
    or more than one does. Tried: every single flipped bit of the body (the checksum's digits and
    the lengths too), and every valid value of each key of :data:`RESTORABLE` (and of two such
    keys at once). A CRC-32 tells every single-bit error in a record this short apart, so a
    unique match is the record as written."""
    found: dict[tuple[str, tuple[tuple[str, str], ...]], str] = {}
    parsed = _parse(body)
    if parsed is not None:
        name, values = parsed
        for changed, what in _substitutions(name, values):
            plain, ok = unseal(name, changed)
            if ok:
                found.setdefault((name, tuple(plain.items())), what)
    work = bytearray(body)
    for i in range(len(work)):
        for bit in range(8):
            work[i] ^= 1 << bit
            cand = _parse(bytes(work))
            work[i] ^= 1 << bit
            if cand is None:
                continue
            name, values = cand
            if METADATA_CRC_KEY not in values:
                continue
            plain, ok = unseal(name, values)
            if ok:
                found.setdefault((name, tuple(plain.items())), f"a flipped bit at byte {i} of "
                                 "the record")
    if len(found) != 1:
        return None
    ((name, items), what), = found.items()
    return name, dict(items), what


def _parse(body: bytes) -> tuple[str, dict[str, str]] | None:
    try:
        c = mr.Cursor(body)
        name, values = c.str(), c.string_map()
    except Exception:  # damage that does not parse (any way) is no candidate
        return None
    if c.pos != len(body):
        return None
    return name, values


def _substitutions(name: str, values: dict[str, str]) -> Iterator[tuple[dict[str, str], str]]:
    keys = [k for k in RESTORABLE.get(name, {}) if k in values]
    for i, k in enumerate(keys):
        for v in RESTORABLE[name][k]:
            if v != values[k]:
                yield {**values, k: v}, f"{k} {values[k]!r} → {v!r}"
        for k2 in keys[i + 1:]:
            for v in RESTORABLE[name][k]:
                for v2 in RESTORABLE[name][k2]:
                    if v != values[k] and v2 != values[k2]:
                        yield ({**values, k: v, k2: v2},
                               f"{k} {values[k]!r} → {v!r}, {k2} {values[k2]!r} → {v2!r}")


def data_section_crc(src: mr.PreadFile, end: int, block: int = 1 << 23) -> int:
    """CRC-32 of the file's first ``end`` bytes (the data section, up to its data-end record),
    read in blocks."""
    crc = 0
    pos = 0
    while pos < end:
        n = min(block, end - pos)
        crc = mr.crc32_update(src.read(pos, n), crc)
        pos += n
    return crc
