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

import functools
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


def unseal(name: str, values: dict[str, str], raw: bytes | None = None
           ) -> tuple[dict[str, str], bool | None]:
    """(the values without the checksum, True when the checksum checks out, False when it does
    not, None when the record has none: written before the checksums, or by another tool).

    A key that differs from :data:`METADATA_CRC_KEY` in a few letters is the checksum's key
    damaged, not a record without one. With ``raw`` (the record's body as read), a sealed
    record must also be exactly the encoding of its values: a damaged length that the parse
    happens to read past (the map's, shortened) is damage too, though the values check out."""
    plain = {k: v for k, v in values.items() if k != METADATA_CRC_KEY}
    if METADATA_CRC_KEY not in values:
        if any(_near_key(k) for k in values):
            return plain, False
        return plain, None
    try:
        stored = int(values[METADATA_CRC_KEY])
    except ValueError:
        return plain, False
    if raw is not None and bytes(raw) != mr.pstr(name) + mr.string_map(values):
        return plain, False
    return plain, stored == metadata_crc(name, plain)


def sealed(body) -> tuple[str, dict[str, str]] | None:
    """(name, values without the checksum) of a metadata record's body that parses as one and
    carries a checksum that checks out; None for any other (damaged, unsealed, not metadata)."""
    try:
        name, values = mr.parse_metadata(body)
    except Exception:  # damage that does not parse (any way) is not a sealed record
        return None
    if METADATA_CRC_KEY not in values:
        return None
    plain, ok = unseal(name, values, body)
    return (name, plain) if ok else None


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


class _Candidates:
    """The contents of a damaged metadata record that check out against their own checksum,
    each with what was changed to get it (the first way found)."""

    def __init__(self) -> None:
        self.found: dict[tuple[str, tuple[tuple[str, str], ...]], str] = {}

    def consider(self, cand: bytes, what: str) -> None:
        got = sealed(cand)
        if got is not None:
            self.found.setdefault((got[0], tuple(got[1].items())), what)

    def the_one(self) -> tuple[str, dict[str, str], str] | None:
        """(name, values, what was changed) when exactly one content checks out, else None."""
        if len(self.found) != 1:
            return None
        ((name, items), what), = self.found.items()
        return name, dict(items), what


def restore(body: bytes) -> tuple[str, dict[str, str], str] | None:
    """The one content of a damaged metadata record (its body ``body``) that checks out against
    its own checksum: (name, values without the checksum, what was changed), or None when none
    or more than one does. Tried: every single flipped bit of the body (the checksum's digits,
    its key and the lengths too), and every valid value of each key of :data:`RESTORABLE` (and of
    two such keys at once). A CRC-32 tells every single-bit error in a record this short apart,
    so a unique match is the record as written.

    A flip inside a string's bytes is found without trying each one: the CRC is linear, so the
    flip that turns the damaged content's CRC into the stored one is looked up among the CRC
    differences of every bit position (:func:`_bit_deltas`); only the few positions where the
    record's structure lies (its length fields, the checksum's own entry) are tried one by one,
    as :func:`restore_reference` tries every bit (the tests keep the two equal)."""
    found = _Candidates()
    consider = found.consider

    def flip(i: int, bit: int) -> bytes:
        work = bytearray(body)
        work[i] ^= 1 << bit
        return bytes(work)

    _substitute(body, consider)
    layout = _layout(body)
    if layout is None:  # a length field is damaged: every bit whose flip gives a valid layout
        for i in range(len(body)):
            for bit in range(8):
                cand = flip(i, bit)
                if _fits(cand):
                    consider(cand, f"a flipped bit at byte {i} of the record")
    else:
        lengths, strings, entry = layout
        for i in lengths:  # a length field flipped into another valid layout
            for bit in range(8):
                cand = flip(i, bit)
                if _fits(cand):
                    consider(cand, f"a flipped bit at byte {i} of the record")
        if entry is not None:
            key_at, value_at, entry_end = entry
            for i in [*range(key_at, key_at + len(METADATA_CRC_KEY)), *range(value_at, entry_end)]:
                for bit in range(8):  # the checksum's own key and digits
                    consider(flip(i, bit), f"a flipped bit at byte {i} of the record")
            try:
                stored = int(body[value_at:entry_end])
            except ValueError:
                stored = None
            if stored is not None:
                content = _canonical(body, key_at - 4, entry_end)
                deltas = _bit_deltas(len(content))
                want = mr.crc32(content) ^ stored
                for i in strings:
                    if i >= key_at - 4:
                        continue
                    for bit in range(8):
                        if deltas[len(content) - 1 - i][bit] == want:
                            consider(flip(i, bit), f"a flipped bit at byte {i} of the record")
    return found.the_one()


def restore_reference(body: bytes) -> tuple[str, dict[str, str], str] | None:
    """:func:`restore` the plain way: every single flipped bit of the body parsed and checked
    (thousands of parses for a 2 KB record: seconds), and the same substitutions."""
    found = _Candidates()
    consider = found.consider

    _substitute(body, consider)
    work = bytearray(body)
    for i in range(len(work)):
        for bit in range(8):
            work[i] ^= 1 << bit
            consider(bytes(work), f"a flipped bit at byte {i} of the record")
            work[i] ^= 1 << bit
    return found.the_one()


def _substitute(body: bytes, consider) -> None:
    parsed = _parse(body)
    if parsed is None:
        return
    name, values = parsed
    for changed, what in _substitutions(name, values):
        consider(mr.pstr(name) + mr.string_map(changed), what)


def _layout(body: bytes) -> tuple[list[int], list[int], tuple[int, int, int] | None] | None:
    """The structure of a metadata record's body, without decoding its text: (the offsets of
    every byte of its length fields, of every byte of its strings, and — when its last entry's
    key is as long as :data:`METADATA_CRC_KEY` — (that key's offset, its value's offset, the
    value's end)); None when the lengths do not add up to the body."""
    n = len(body)
    lengths: list[int] = []
    strings: list[int] = []

    def field(at: int) -> int | None:
        if at + 4 > n:
            return None
        lengths.extend(range(at, at + 4))
        return int.from_bytes(body[at : at + 4], "little")

    def string(at: int) -> int | None:
        size = field(at)
        if size is None or at + 4 + size > n:
            return None
        strings.extend(range(at + 4, at + 4 + size))
        return at + 4 + size

    pos = string(0)
    if pos is None:
        return None
    map_size = field(pos)
    if map_size is None or pos + 4 + map_size != n:
        return None
    pos += 4
    entry = None
    while pos < n:
        key_at = pos + 4
        after_key = string(pos)
        if after_key is None:
            return None
        value_at = after_key + 4
        after_value = string(after_key)
        if after_value is None:
            return None
        entry = (key_at, value_at, after_value) if after_key - key_at == len(METADATA_CRC_KEY) \
            else None
        pos = after_value
    return lengths, strings, entry


def _fits(body: bytes) -> bool:
    """Whether a metadata record's lengths add up to its body (:func:`_layout`'s test alone)."""
    n = len(body)
    if n < 8:
        return False
    pos = 4 + int.from_bytes(body[:4], "little")
    if pos + 4 > n or pos + 4 + int.from_bytes(body[pos : pos + 4], "little") != n:
        return False
    pos += 4
    while pos < n:
        for _ in range(2):  # a key, then its value
            if pos + 4 > n:
                return False
            pos += 4 + int.from_bytes(body[pos : pos + 4], "little")
            if pos > n:
                return False
    return True


def _canonical(body: bytes, entry_at: int, entry_end: int) -> bytes:
    """What the checksum covers: the body without its last entry (``entry_at``–``entry_end``),
    the map's length shortened by it."""
    name_end = 4 + int.from_bytes(body[:4], "little")
    map_size = int.from_bytes(body[name_end : name_end + 4], "little") - (entry_end - entry_at)
    return body[:name_end] + map_size.to_bytes(4, "little") + body[name_end + 4 : entry_at]


@functools.cache
def _crc_table() -> tuple[int, ...]:
    """CRC-32's byte table (reflected, 0xEDB88320), made when repair first needs it (not on
    every session load)."""
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


def _bit_deltas(n: int) -> list[list[int]]:
    """``d[k][bit]``: how much the CRC-32 of an ``n``-byte message changes when that bit of the
    byte ``k`` places before its last one flips (the same for every message of that length, the
    CRC being linear: the register effect of the flipped bit, run through ``k`` more bytes)."""
    table = _crc_table()
    row = [table[1 << bit] for bit in range(8)]
    out = [row]
    for _ in range(n - 1):
        row = [table[r & 0xFF] ^ (r >> 8) for r in row]
        out.append(row)
    return out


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
