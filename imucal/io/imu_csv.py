"""The contract CSV (docs/conventions.md §3): read with unit options, write in SI units."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData
from imucal.io.rate_change import rate_change_text

if TYPE_CHECKING:
    import pandas as pd

    from imucal.session.model import SensorConfig

REQUIRED = ("t", "ax", "ay", "az", "gx", "gy", "gz")
FRD_SUFFIX = "_frd"
"""The axis columns of a CSV in a flight log's FRD body frame (``export --frame log``) carry
this suffix, so that no reader of the contract CSV takes them for sensor-frame values
(docs/conventions.md §3.1)."""
FRD_REQUIRED = ("t", *(c + FRD_SUFFIX for c in REQUIRED[1:]))
_FRD_SIGNS = np.array([1.0, -1.0, -1.0])
"""FRD ↔ sensor frame, per axis (its own inverse; imucal.logs.common.FRD_TO_SENSOR)."""
FRD_CSV_NOTE = ("FRD columns (ax_frd … gz_frd) converted to imucal's sensor frame as "
                "(x, −y, −z) (docs/conventions.md §2)")


class AccelUnit(str, Enum):
    """Accelerometer unit of a contract CSV (docs/conventions.md §3.1)."""

    MPS2 = "mps2"
    G = "g"
    COUNTS = "counts"


class GyroUnit(str, Enum):
    """Gyro unit of a contract CSV (docs/conventions.md §3.1)."""

    RADS = "rads"
    DPS = "dps"
    COUNTS = "counts"


ACCEL_UNITS = tuple(u.value for u in AccelUnit)
GYRO_UNITS = tuple(u.value for u in GyroUnit)


@dataclass(frozen=True)
class CsvUnits:
    """How to read a contract CSV's values (docs/conventions.md §3). Units are given by name
    (``"g"``) or as :class:`AccelUnit` / :class:`GyroUnit`."""

    accel_unit: str = "mps2"
    gyro_unit: str = "rads"
    accel_range: int = 2
    """g; used with accel_unit 'counts'."""
    gyro_range: int = 250
    """deg/s; used with gyro_unit 'counts'."""

    def __post_init__(self) -> None:  # enum members → their names, so that lookups are plain
        object.__setattr__(self, "accel_unit", getattr(self.accel_unit, "value", self.accel_unit))
        object.__setattr__(self, "gyro_unit", getattr(self.gyro_unit, "value", self.gyro_unit))

    def check(self) -> None:
        if self.accel_unit not in ACCEL_UNITS:
            raise ImucalError(
                f"--accel-unit {self.accel_unit!r} is not known; use one of {', '.join(ACCEL_UNITS)}")
        if self.gyro_unit not in GYRO_UNITS:
            raise ImucalError(
                f"--gyro-unit {self.gyro_unit!r} is not known; use one of {', '.join(GYRO_UNITS)}")
        if self.accel_range not in mpu6050.ACCEL_RANGES:
            raise ImucalError(f"--accel-range must be one of {mpu6050.ACCEL_RANGES} (g)")
        if self.gyro_range not in mpu6050.GYRO_RANGES:
            raise ImucalError(f"--gyro-range must be one of {mpu6050.GYRO_RANGES} (deg/s)")

    def accel_factor(self) -> float:
        """m/s² per unit of the file."""
        return {"mps2": 1.0, "g": mpu6050.G0,
                "counts": mpu6050.accel_scale(self.accel_range)}[self.accel_unit]

    def gyro_factor(self) -> float:
        """rad/s per unit of the file."""
        return {"rads": 1.0, "dps": math.pi / 180.0,
                "counts": mpu6050.gyro_scale(self.gyro_range)}[self.gyro_unit]


def _read_table(path: Path, required: tuple[str, ...], what: str,
                units: CsvUnits | None = None, checked: bool = False
                ) -> tuple[pd.DataFrame, dict, str | None]:
    """The table, its columns by lower-case name (a name carrying a unit the contract reads
    there, ``ax [m/s^2]``, by its name: :func:`_header_names`; ``units``: the unit options it
    must agree with, None for a file without them), and the warning when the file's last
    line was dropped as cut short (:func:`_cut_last_line`)."""
    import pandas as pd

    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    from imucal.io.output import check_input_file

    check_input_file(path)
    if path.stat().st_size == 0:
        raise ImucalError(f"{path}: the file is empty; expected a header row ({', '.join(required)})")
    if not checked:
        check_csv_text(path)  # before anything splits a line of it (T11-8)
    _check_separator(path, required)
    import warnings

    try:
        # index_col=False: when every data row has one field more than the header, pandas
        # would otherwise take the first column as the row index and shift every column one
        # to the left (t <- ax, ...). An empty last field (each row ending in a comma) is then
        # dropped; a field more *with a value* is a loss of data pandas only warns about.
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", pd.errors.ParserWarning)
            df = pd.read_csv(path, sep=",", skipinitialspace=True, comment="#",
                             index_col=False)
    except pd.errors.EmptyDataError:
        raise ImucalError(f"{path}: no header row; expected columns {', '.join(required)}") from None
    except UnicodeDecodeError as exc:
        raise ImucalError(_undecodable(path, exc)) from None
    except pd.errors.ParserError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        long_row = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", first)
        if long_row:  # pandas' tokenizer words it for its own developers
            want, line, saw = long_row.groups()
            raise ImucalError(f"{path}: line {line} has {saw} fields, expected {want} (one "
                              "per header column); fix or remove that row") from None
        raise ImucalError(f"{path}: not a readable CSV ({first})") from None
    header = _raw_rows(path, 0)
    if any(issubclass(w.category, pd.errors.ParserWarning) for w in caught):
        raise ImucalError(_extra_fields(path, 0 if header is None else len(header[1])))
    names = [] if header is None else _header_names(path, header[1], required, units)
    for i, name in enumerate(names):
        if name and name in names[:i]:
            raise ImucalError(f"{path}: column {name} appears twice in the header (names "
                              "are read in any case); remove or rename one of them")
    cols = dict(zip(_header_names(path, [str(c) for c in df.columns], required, units),
                    df.columns, strict=True))
    missing = [c for c in required if c not in cols]
    if missing and any(_UNIT_IN_NAME.match(c) for c in cols):
        raise ImucalError(
            f"{path}: {what} CSV lacks column(s) {', '.join(missing)} (has: {_names(cols)}): "
            f"the column names carry units; name them {', '.join(required)}"
            + (" (the units by --accel-unit/--gyro-unit)" if units is not None else ""))
    if missing:
        raise ImucalError(
            f"{path}: {what} CSV lacks column(s) {', '.join(missing)} "
            f"(has: {_names(cols) or 'none'}); the header must name {', '.join(required)}"
        )
    cut = _cut_last_line(path) if len(df) else None
    if cut is not None:  # a file cut while being written: its last row is not whole
        df = df.iloc[:-1]
    if len(df) == 0:
        raise ImucalError(f"{path}: the CSV has a header but no data rows"
                          + (f" ({cut})" if cut else ""))
    _check_short_rows(df, cols, required, path)
    return df, cols, cut


def quoted(text: str, limit: int = 40) -> str:
    """``text`` as an error quotes it: its first ``limit`` characters, control bytes escaped
    (``'\\x00\\x00…'``), so that no value of a file floods the one line (T11-8)."""
    shown = repr(text[:limit])
    return shown[:-1] + "…" + shown[-1] if len(text) > limit else shown


def _names(cols) -> str:
    """A header's names for an error: each as it is, or :func:`quoted` when it is long or holds
    control characters; the first 12."""
    names = [c if len(c) <= 40 and c.isprintable() else quoted(c) for c in map(str, cols)]
    more = len(names) - 12
    return ", ".join(names[:12]) + (f", … ({more} more)" if more > 0 else "")


LINE_LIMIT = 1 << 16
"""The longest line a CSV of samples holds, bytes: a row of hundreds of columns is a few kB; a
longer line is damage or no CSV, refused before pandas splits it (it costs ≈ 150× the line's
size in memory and time: 4 MB, 26 s and 0.6 GB; T11-8)."""
_TEXT_HEAD = 1 << 16
"""How much of a file's start :func:`check_csv_text` looks at for its encoding."""
_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))
"""Byte-order marks of the text encodings other than UTF-8 a CSV is saved in (PowerShell 5's
``>``, Excel's "Unicode Text"): (mark, encoding; iconv reads the mark)."""


def check_csv_text(path: Path) -> None:
    """Refuse, from the file's first bytes and its line lengths, what is no UTF-8 text CSV —
    before a line of it is split or quoted (session 11 T11-8): UTF-16/32 text (its byte-order
    mark, or a NUL beside every ASCII byte), with the conversion; a file of NUL bytes (what a
    FAT card leaves of a file whose data were never written); a first line that holds NUL or
    bytes that are not UTF-8 (binary); a line longer than :data:`LINE_LIMIT`."""
    with open(path, "rb") as f:
        head = f.read(_TEXT_HEAD)
    conv = "iconv -f {enc} -t UTF-8 {name} > {stem}-utf8.csv"
    for mark, enc in _BOMS:
        if head.startswith(mark):
            raise ImucalError(
                f"{path}: {enc} text (it starts with {enc}'s byte-order mark "
                f"{mark.hex(' ').upper()}), and imucal reads UTF-8 CSV: convert it first ("
                + conv.format(enc=enc, name=path.name, stem=path.stem) + ")")
    even, odd = head[0:4096:2], head[1:4096:2]
    if len(head) >= 8 and head.strip(b"\x00"):
        for zeros, text, iconv in ((odd, even, "UTF-16LE"), (even, odd, "UTF-16BE")):
            if not zeros.strip(b"\x00") and text.isascii() and b"\x00" not in text:
                raise ImucalError(
                    f"{path}: UTF-16 text without a byte-order mark (a NUL byte beside every "
                    "character), and imucal reads UTF-8 CSV: convert it first ("
                    + conv.format(enc=iconv, name=path.name, stem=path.stem) + ")")
    if not head.strip(b"\x00"):
        size, begins = path.stat().st_size, _first_not_nul(path)
        if begins is None:
            raise ImucalError(
                f"{path}: the file is all NUL bytes (0x00), {size:,} of them: a file whose "
                "length was written but whose data never were (a logger's crash or power loss "
                "on a FAT card leaves it so): nothing to read; copy it from the logger again, "
                "or record again")
        raise ImucalError(
            f"{path}: the file starts with {begins:,} NUL bytes (0x00), its text from byte "
            f"{begins:,} of {size:,}: a start never written (a logger's crash or power loss), "
            f"or no CSV; if the rest is the CSV, strip them (tr -d '\\000' < {path.name} > "
            f"{path.stem}-text.csv) and give that")
    first = head.split(b"\n", 1)[0]
    if b"\x00" in first:
        at = first.index(b"\x00")
        raise ImucalError(
            f"{path}: line 1 holds a NUL byte (0x00 at byte {at}): a binary "
            "file, or a copy damaged there, not a CSV of samples (header t,ax,ay,az,gx,gy,gz)")
    if b"\n" in head or len(head) < _TEXT_HEAD:
        try:
            first.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ImucalError(
                f"{path}: line 1 holds a byte that is not UTF-8 text (0x{first[exc.start]:02x} at "
                f"byte {exc.start}): a binary file, or a copy damaged there, not a CSV of "
                "samples (imucal reads UTF-8 CSV)") from None
    _check_line_lengths(path)


def _first_not_nul(path: Path) -> int | None:
    """The offset of the file's first byte that is not NUL, None when there is none."""
    pos = 0
    with open(path, "rb") as f:
        while block := f.read(16 << 20):
            found = np.flatnonzero(np.frombuffer(block, np.uint8))
            if found.size:
                return pos + int(found[0])
            pos += len(block)
    return None


def _check_line_lengths(path: Path) -> None:
    """Refuse a line longer than :data:`LINE_LIMIT` (a pass over the file's newlines with
    numpy, a block at a time: ≈ 0.1 s of CPU per 100 MB)."""
    prev, pos, line = -1, 0, 1
    with open(path, "rb") as f:
        while block := f.read(16 << 20):
            nl = np.flatnonzero(np.frombuffer(block, np.uint8) == 10) + pos
            ends = np.concatenate(([prev], nl))
            long = np.flatnonzero(np.diff(ends) - 1 > LINE_LIMIT)
            if long.size:
                _long_line(path, int(ends[long[0]]) + 1, line + int(long[0]))
            if pos + len(block) - (int(ends[-1]) + 1) > LINE_LIMIT:
                _long_line(path, int(ends[-1]) + 1, line + int(nl.size))
            line += int(nl.size)
            prev = int(ends[-1])
            pos += len(block)


def _long_line(path: Path, start: int, line: int) -> None:
    with open(path, "rb") as f:
        f.seek(start)
        text = f.read(64).decode("utf-8", "replace")
    raise ImucalError(
        f"{path}: line {line} is longer than {LINE_LIMIT:,} bytes (it starts "
        f"{quoted(text)}); no row of IMU samples is: a copy damaged there, or not a CSV of "
        "samples; fix or remove that line")


SEPARATORS = ((";", "semicolons"), ("\t", "tabs"))
"""Column separators other than the contract's comma that a header is checked for
(:func:`_check_separator`); a header of words separated by spaces is the third."""


def _check_separator(path: Path, required: tuple[str, ...]) -> None:
    """Refuse a file whose header holds no comma but another separator (semicolons — with
    decimal commas, as a spreadsheet in many locales exports —, tabs, spaces): the contract CSV
    is comma-separated with decimal points (docs/conventions.md §3.1), and read with commas such
    a file is one column, reported as every column missing."""
    header = _raw_rows(path, 0)
    if header is None or len(header[1]) > 1:
        return
    line = header[1][0].lstrip("\ufeff").strip()
    fix = f"imucal reads comma-separated CSV with decimal points (header {','.join(required)})"
    for sep, name in SEPARATORS:
        if sep in line:
            how = ("export it that way" if sep == ";" else
                   "replace the tabs with commas (tr '\\t' , < in.tsv > out.csv) or export it "
                   "that way")
            raise ImucalError(f"{path}: the columns are separated by {name}; {fix}: {how}")
    if len(line.split()) > 1:
        raise ImucalError(f"{path}: the columns are separated by spaces; {fix}: replace each "
                          "run of spaces with one comma (sed -E 's/^ +//; s/ +/,/g' in.txt > "
                          "out.csv) or export it that way")


_UNIT_IN_NAME = re.compile(r"^(?P<name>[^\[\](){}]*?)\s*[\[({]\s*(?P<unit>[^\[\](){}]*?)\s*"
                           r"[\])}]$")
"""A column name carrying a unit: ``ax [m/s^2]``, ``t (s)``, ``temp {°C}``."""
_ACCEL_UNIT_NAMES = {"m/s^2": "mps2", "m/s²": "mps2", "m/s2": "mps2", "m/s/s": "mps2",
                     "m s^-2": "mps2", "m s-2": "mps2", "mps2": "mps2", "g": "g",
                     "counts": "counts", "count": "counts", "lsb": "counts", "raw": "counts"}
_GYRO_UNIT_NAMES = {"rad/s": "rads", "rad s^-1": "rads", "rad s-1": "rads", "rads": "rads",
                    "deg/s": "dps", "°/s": "dps", "dps": "dps", "degrees/s": "dps",
                    "counts": "counts", "count": "counts", "lsb": "counts", "raw": "counts"}
_SECONDS = ("s", "sec", "secs", "second", "seconds")
_CELSIUS = ("c", "°c", "degc", "deg c", "celsius")
"""The units a contract column's name may carry, by the unit option's value they mean (accel,
gyro) or the one unit the column is read in (t: s, temp: °C), as written in lower case."""


def _header_names(path: Path, names: list[str], required: tuple[str, ...],
                  units: CsvUnits | None) -> list[str]:
    """The header's names as the contract reads them (stripped, lower case); a contract
    column's name carrying a unit (``ax [m/s^2]``) by its bare name when the unit is the one
    the column is read in (t: s, temp: °C, accel/gyro: ``units``' --accel-unit/--gyro-unit),
    and refused in one line when it is another or one imucal does not know there. Other
    columns (ignored by the reader) are kept as they are."""
    out = []
    known = set(required) | ({"temp"} if units is not None else set())
    for raw in names:
        name = raw.strip().lower().lstrip("\ufeff")
        m = _UNIT_IN_NAME.match(name)
        if m is None or m["name"] not in known:
            out.append(name)
            continue
        base, unit = m["name"], m["unit"]
        _check_name_unit(path, raw.strip(), base, unit, required, units)
        out.append(base)
    return out


def _check_name_unit(path: Path, raw: str, base: str, unit: str, required: tuple[str, ...],
                     units: CsvUnits | None) -> None:
    """Refuse a contract column whose name carries a unit other than the one it is read in."""
    bare = ", ".join(required)
    axis = base.removesuffix(FRD_SUFFIX)
    if base == "t":
        if unit in _SECONDS:
            return
        raise ImucalError(f"{path}: column {raw!r}: t is read in seconds; convert it to "
                          "seconds and name it t (or 't [s]')")
    if base == "temp":
        if unit in _CELSIUS:
            return
        raise ImucalError(f"{path}: column {raw!r}: temp is read in °C (it has no unit "
                          "option); convert it to °C and name it temp (or 'temp [°C]')")
    sensor = {"a": "accel", "g": "gyro"}.get(axis[0]) if axis in REQUIRED[1:] else None
    if sensor is None:
        raise ImucalError(f"{path}: the column names carry units ({raw!r}); name them {bare}")
    table = _ACCEL_UNIT_NAMES if sensor == "accel" else _GYRO_UNIT_NAMES
    meant = table.get(unit)
    given = units.accel_unit if units is not None and sensor == "accel" else (
        units.gyro_unit if units is not None else None)
    if meant is None or given is None:
        choices = ACCEL_UNITS if sensor == "accel" else GYRO_UNITS
        raise ImucalError(f"{path}: the column names carry units imucal does not read "
                          f"({raw!r}); name them {bare} and give the unit with --{sensor}-unit "
                          f"{'|'.join(choices)}")
    if meant != given:
        raise ImucalError(f"{path}: column {raw!r} is in {unit}, but --{sensor}-unit is "
                          f"{given}: give --{sensor}-unit {meant} (the header's units are "
                          "checked, not applied)")


TAIL_BYTES = 1 << 16
"""How much of a CSV's end is read to find its last line (a line longer than this is not a
row of samples)."""


CUT_SHORT = "the file ends inside a line"
"""The words of :func:`_cut_last_line`'s warning, by which :func:`truncation_warnings` tells
it from a CSV's other load warnings (a temperature outside the operating range)."""


def truncation_warnings(warnings: list[str]) -> list[str]:
    """Of a CSV's load warnings, the one saying the file was cut short (``imucal info``'s
    ``truncated``, docs/conventions.md §3.7), as a list (empty or one)."""
    return [w for w in warnings if CUT_SHORT in w]


def _cut_last_line(path: Path) -> str | None:
    """A warning when the file's last line has no newline and holds a row (not blank, not a
    comment): a file cut while being written (a logger killed, a copy interrupted) ends
    inside a row, whose last number may be cut short ("25.0211765" → "2") and would be read
    as a value; None when the file ends with a newline."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(max(0, size - TAIL_BYTES))
        tail = f.read()
    if not tail or tail.endswith((b"\n", b"\r")):
        return None
    last = tail.rsplit(b"\n", 1)[-1].decode("utf-8", errors="replace")
    if not last.split("#", 1)[0].strip():
        return None
    shown = last if len(last) <= 60 else last[:57] + "…"
    return (f"{path.name}: {CUT_SHORT} (no newline after {shown!r}): cut short "
            "while being written? That last row was dropped; if it is whole, end the file with "
            "a newline")


def _extra_fields(path: Path, n_header: int) -> str:
    """The error for data rows with more fields than the header, a value in the extra one
    (pandas drops an empty one: a row ending in a comma), naming the first such line."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        seen_header = False
        for lineno, line in enumerate(f, start=1):
            content = line.split("#", 1)[0]
            if not content.strip():
                continue
            if not seen_header:
                seen_header = True
                continue
            fields = content.rstrip("\r\n").split(",")
            if len(fields) > n_header and any(x.strip() for x in fields[n_header:]):
                return (f"{path}: line {lineno} has {len(fields)} fields, the header "
                        f"{n_header}: a column without a name in the header (a row counter?) "
                        "or a decimal comma? Name every column in the header and write "
                        "decimal points")
    return (f"{path}: the data rows have more fields than the header ({n_header}); name "
            "every column in the header")


def _undecodable(path: Path, exc: UnicodeDecodeError) -> str:
    """The error for a byte that is not UTF-8, naming its line (pandas names a position in
    its own buffer): the file decoded a block at a time until the byte."""
    import codecs

    dec = codecs.getincrementaldecoder("utf-8")()
    line, offset = 1, 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            try:
                dec.decode(block)
            except UnicodeDecodeError as e:
                # e.object: the block after what the decoder held back from the one before
                # (a partial sequence, no newline in it)
                data = bytes(e.object)
                line += data.count(b"\n", 0, e.start)
                at = offset - (len(data) - len(block)) + e.start
                return (f"{path.name}: line {line} holds a byte that is not UTF-8 text "
                        f"(0x{data[e.start:e.start + 1].hex()} at byte {at}): a binary file, or "
                        "a copy damaged there; fix or remove that line (imucal reads UTF-8 CSV)")
            line += block.count(b"\n")
            offset += len(block)
    return f"{path.name}: not a readable CSV ({exc.reason})"


def _raw_rows(path: Path, row: int) -> tuple[int, list[str]] | None:
    """(line number, fields) of the ``row``-th non-blank, non-comment line (0: the header), as
    pandas counts them; None past the end. Read only on the way to an error or for the header."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        k = -1
        for lineno, line in enumerate(f, start=1):
            content = line.split("#", 1)[0]
            if not content.strip():
                continue
            k += 1
            if k == row:
                return lineno, content.rstrip("\r\n").split(",")
    return None


def _check_short_rows(df: pd.DataFrame, cols: dict, required: tuple[str, ...],
                      path: Path) -> None:
    """A row with too few fields leaves the last columns empty: say so (rather than let the
    empty values, or a time column that then jumps, be reported as something else). The fast
    path is one vectorised NaN test; the file is re-read only when a row has an empty value."""
    last = max(list(df.columns).index(cols[c]) for c in required)
    empty = df.iloc[:, last].isna().to_numpy()
    if not empty.any():
        return
    for i in np.flatnonzero(empty)[:1000]:
        raw = _raw_rows(path, int(i) + 1)
        if raw is not None and len(raw[1]) <= last:
            raise ImucalError(f"{path}: line {raw[0]} has {len(raw[1])} field(s), expected "
                              f"{len(df.columns)} (one per header column); fix or remove that "
                              "row")


def _numeric(df: pd.DataFrame, cols: dict, name: str, path: Path,
             missing_ok: bool = False) -> np.ndarray:
    """Column ``name`` as float64; a cell that is not a finite number refused with its line.
    ``missing_ok``: an empty or NaN cell is NaN instead (a reference's unknown rows)."""
    import pandas as pd

    col = df[cols[name]]
    values = pd.to_numeric(col, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if missing_ok and bad.any():
        raw = col[bad]
        missing = raw.isna().to_numpy() | raw.astype(str).str.strip().str.lower().isin(
            ("nan", "")).to_numpy()
        bad[np.flatnonzero(bad)[missing]] = False
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raw = col.iloc[i]
        kind = "is empty or NaN" if pd.isna(raw) or str(raw).strip().lower() in ("nan", "") \
            else f"is not a number ({str(raw)[:20]!r})"
        raise ImucalError(
            f"{path}: line {i + 2}, column {name} {kind}; fix or remove that row "
            f"({int(bad.sum())} bad value(s) in {name})"
        )
    return values


RESTART_PERIODS = 10
"""A step of t back by more than this many sample periods (the median step forward), followed
by as many rows that go forward again, is a clock that restarted (a logger or board reset:
``millis()`` back to 0), not rows out of order: sorting would interleave the two runs into one
recording at twice the rate (finding T11-5)."""


def restart_text(t: np.ndarray, d: np.ndarray, i: int, at: str) -> str | None:
    """The refusal of the step back before row ``i`` (``d``: t's steps) when it is a restart
    (:data:`RESTART_PERIODS`), naming the place as ``at`` ("line 6002", "row 6000"), else
    None."""
    forward = d[d > 0]
    if d[i - 1] >= 0 or not forward.size:
        return None
    period = float(np.median(forward))
    after = d[i:i + RESTART_PERIODS]
    if -d[i - 1] <= RESTART_PERIODS * period or len(after) < RESTART_PERIODS \
            or not (after > 0).all():
        return None
    runs = int(np.count_nonzero(d < -RESTART_PERIODS * period)) + 1
    more = "" if runs == 2 else f" ({runs} runs in all: the first restart shown)"
    return (f"t restarts at {at} ({t[i - 1]:.6g} s then {t[i]:.6g} s, {-d[i - 1]:.6g} s back, "
            f"{-d[i - 1] / period:,.0f} sample periods: the logger or the board restarted and "
            f"its clock began again){more}: split the samples at {at} and give each part on its "
            "own, or add the first run's end to the later t — sorting the rows would "
            "interleave the two runs into one recording")


def check_time(t: np.ndarray, path: Path) -> None:
    d = np.diff(t)
    if d.size and (d <= 0).any():
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        restart = restart_text(t, d, i, f"line {i + 2}")
        if restart is not None:
            raise ImucalError(f"{path}: {restart}")
        raise ImucalError(
            f"{path}: time goes {'backwards' if d[i - 1] < 0 else 'nowhere'} at line {i + 2} "
            f"(t = {t[i - 1]:.6g} then {t[i]:.6g}); t must increase strictly — sort the rows or "
            "remove duplicates"
        )


def _sample_instants(t: np.ndarray, path: Path, df: pd.DataFrame
                     ) -> tuple[np.ndarray, str | None]:
    """``t``, checked as :func:`check_time` does, and None — except for stamps whose
    resolution is the sample period (``millis()`` at 1 kHz on a chip running a little fast:
    now and then two rows share a stamp, :func:`imucal.algo.timebase.quantised_timebase`),
    which are refused naming that, or, when the stamps are those of evenly spaced samples
    (within a band 1.5 quanta wide about a straight line against the row number, the clock
    fallen three quanta or more behind them, no gap), replaced by that line's instants, with
    the warning saying so (docs/conventions.md §3.1)."""
    d = np.diff(t)
    if not d.size or (d > 0).all():
        return t, None
    from imucal.algo.timebase import COARSER, FEW, GAP, quantised_timebase

    if (d < 0).any() or _duplicated_rows(df, d):
        check_time(t, path)
        return t, None  # (not reached: check_time refuses a step that is not positive)
    _stopped_clock(t, d, path)  # (rows written twice are said as such, above)
    qt = quantised_timebase(t)
    if qt is None:  # repeats of rows that differ, but not of a clock near the stamps' step
        check_rate_changes(t, path)  # (a logger switched to 500 Hz: that is the cause)
        _coarse_stamps(t, path)
    assert qt is not None  # (_coarse_stamps refuses)
    line = qt.first_repeat + 3  # the second of the two rows (the header is line 1)
    where = f"t repeats at line {line} ({t[qt.first_repeat]:.6g} twice)"
    q = float(f"{qt.quantum_s:.3g}")  # (a decimal step's binary error off)
    res = _duration(q)
    if qt.t is None and qt.why_not != COARSER:
        check_rate_changes(t, path)  # (a logger switched to 500 Hz: that is the cause)
    if qt.why_not == COARSER:
        raise ImucalError(
            f"{path}: {where}: its resolution ({res}) is coarser than the sample period "
            f"(≈ {_duration(qt.period_s)}); write t with more decimals (or log micros())")
    if qt.t is None:
        i = qt.why_at
        why = {GAP: lambda: f"a step of {_duration(t[i] - t[i - 1])} at line {i + 2}, samples "
                            "missing that such stamps cannot count",
               FEW: lambda: f"the clock drifts only {abs(qt.behind_quanta)} × {res} "
                            f"{'behind' if qt.behind_quanta >= 0 else 'ahead of'} the stamps "
                            "over the file, too few repeats to place the rows"}.get(
            qt.why_not, lambda: f"the stamps stray {_duration(qt.band_s)} from every straight "
                                f"line against the row number, most at line {i + 2}: "
                                + _stray_cause(qt.periods_s))()
        raise ImucalError(
            f"{path}: {where}: its resolution ({res}) is the sample period; log micros() or "
            f"more decimals (the rows cannot be read as evenly spaced samples: {why})")
    if qt.pieces:  # the clock's rate changed: a line on each stretch
        rates = " then ".join(f"{1.0 / p:.6g} Hz" for _, p in qt.pieces)
        joins = ", ".join(str(a + 2) for a, _ in qt.pieces[1:])
        return qt.t, (
            f"{path.name}: t repeats at {qt.repeats} line(s) (first line {line}: "
            f"{t[qt.first_repeat]:.6g} twice): its resolution ({res}) is the sample period and "
            f"the clock's rate changes (at line {joins}), so the rows were read as evenly "
            f"spaced samples on {len(qt.pieces)} stretches, their instants a straight-line fit "
            f"of t against the row number on each ({rates}, each within "
            f"{_duration(qt.residual_max_s)} of its stamp); log micros() or more decimals")
    return qt.t, (
        f"{path.name}: t repeats at {qt.repeats} line(s) (first line {line}: "
        f"{t[qt.first_repeat]:.6g} twice): its resolution ({res}) is the sample period, so "
        f"the rows were read as evenly spaced samples, their instants a straight-line fit of t "
        f"against the row number ({1.0 / qt.period_s:.6g} Hz, each within "
        f"{_duration(qt.residual_max_s)} of its stamp); log micros() or more decimals")


def _stray_cause(periods: tuple[float, float] | None) -> str:
    """Why quantised stamps fit no straight line: the clock's rate changed (the steps per row
    of the first and the last third differ), or a dropped sample."""
    if periods is None:
        return "a dropped sample (or a clock rate that drifts)?"
    a, b = periods
    return (f"the clock's rate changes, {_duration(a)} per row over the first third of the "
            f"rows and {_duration(b)} over the last ({(b / a - 1) * 100:+.2g} %), and no two "
            "straight lines hold it")


STOPPED_ROWS = 10
"""Rows in a row sharing one t at the end of a file: a clock that stopped (a saturated stamp),
not a coarse one — such a clock at the sample period repeats a stamp once now and then."""


def _stopped_clock(t: np.ndarray, d: np.ndarray, path: Path) -> None:
    """Refuse a t that never advances (every row the same: a stuck or saturated logger clock),
    or stops advancing for its last :data:`STOPPED_ROWS` rows or more, in one line naming
    that (finding T8-20: the first was an internal error, the second read as a coarse clock)."""
    if not (d == 0).all():
        moving = np.flatnonzero(d != 0)
        last = int(moving[-1]) + 1 if moving.size else 0  # the first row of the final run
        if len(t) - last < STOPPED_ROWS or (d[moving] < 0).any():
            return
        raise ImucalError(
            f"{path}: t stops advancing at line {last + 2}: it is {t[last]:.6g} on the last "
            f"{len(t) - last:,} rows (the clock stopped, or its stamp saturated); t must "
            "increase from row to row — cut the file there, or log micros() or the sample "
            "number")
    raise ImucalError(
        f"{path}: t is {t[0]:.6g} on every row (the clock did not advance, or its stamp "
        "saturated): t must increase from row to row — log micros() or the sample number")


def _coarse_stamps(t: np.ndarray, path: Path) -> None:
    """Refuse a t that repeats on rows that differ (no duplicates), when its steps are not
    those of a clock near the stamps' resolution (:func:`imucal.algo.timebase.quantised_timebase`
    returned None: steps of several sizes beside the repeats), in one line naming that:
    samples read in bursts and stamped once per burst, or stamps too coarse for them."""
    d = np.diff(t)
    i = int(np.flatnonzero(d == 0)[0]) + 1
    raise ImucalError(
        f"{path}: t repeats at line {i + 2} ({t[i]:.6g} twice) on rows that differ (no "
        f"duplicates), on {int((d == 0).sum())} rows, beside steps of "
        f"{_duration(float(np.min(d[d > 0])))} to {_duration(float(np.max(d)))}: several "
        "samples share a stamp (read in a burst and stamped once?); t must give each sample "
        "its own instant (stamp each sample, e.g. micros(), or more decimals)")


def _duplicated_rows(df: pd.DataFrame, d: np.ndarray) -> bool:
    """Every row that repeats its predecessor's t repeats all its fields too: rows written
    twice (a logger's retry), whatever t's resolution — not samples sharing a stamp."""
    import pandas as pd

    same = np.flatnonzero(d == 0)
    a, b = df.iloc[same].to_numpy(), df.iloc[same + 1].to_numpy()
    return bool(((a == b) | (pd.isna(a) & pd.isna(b))).all())


def _duration(seconds: float) -> str:
    """``1 ms``, ``10 ms``, ``250 µs``, ``2 s``."""
    if seconds >= 1.0:
        return f"{seconds:.4g} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.4g} ms"
    return f"{seconds * 1e6:.4g} µs"


def gaps_from_time(t: np.ndarray) -> tuple[np.ndarray, float]:
    """(gaps G×2, rate Hz) for timestamps with possible dropouts: an interval longer than 1.5
    median periods is a gap of round(dt/period) − 1 samples."""
    d = np.diff(t)
    if d.size == 0:
        return np.zeros((0, 2), np.int64), float("nan")
    period = float(np.median(d))
    idx = np.flatnonzero(d > 1.5 * period)
    missing = np.rint(d[idx] / period).astype(np.int64) - 1
    gaps = np.stack([idx + 1, missing], axis=-1).astype(np.int64)
    regular = np.ones(d.size, bool)
    regular[idx] = False
    rate = 1.0 / float(np.mean(d[regular])) if regular.any() else 1.0 / period
    return gaps, rate


DEFAULT_CSV_UNITS = CsvUnits()
"""SI units: m/s² and rad/s (the ranges matter only for counts)."""


def read_imu_csv(path: str | Path, units: CsvUnits | None = None) -> ImuData:
    """Read a contract CSV (columns by name, any case and order) into SI units."""
    path = Path(path)
    units = units or DEFAULT_CSV_UNITS
    units.check()
    checked = path.is_file() and path.stat().st_size > 0
    if checked:  # before the header is split (T11-8)
        check_csv_text(path)
    frd = _frd_header(path)
    suffix = FRD_SUFFIX if frd else ""
    df, cols, cut = _read_table(path, FRD_REQUIRED if frd else REQUIRED, "IMU", units,
                                checked=checked)
    t = _numeric(df, cols, "t", path)
    t, stepped = _sample_instants(t, path, df)
    check_rate_changes(t, path)
    fa, fg = units.accel_factor(), units.gyro_factor()
    accel = np.stack([_numeric(df, cols, c + suffix, path) for c in ("ax", "ay", "az")],
                     axis=-1)
    gyro = np.stack([_numeric(df, cols, c + suffix, path) for c in ("gx", "gy", "gz")],
                    axis=-1)
    if units.accel_unit == "counts":
        check_counts(accel, ("ax", "ay", "az"), suffix, path)
    if units.gyro_unit == "counts":
        check_counts(gyro, ("gx", "gy", "gz"), suffix, path)
    coarse = coarse_values_warning(
        path, [(accel, ("ax", "ay", "az"), units.accel_unit),
               (gyro, ("gx", "gy", "gz"), units.gyro_unit)], suffix)
    accel *= fa
    gyro *= fg
    if frd:
        accel *= _FRD_SIGNS
        gyro *= _FRD_SIGNS
    has_temp = "temp" in cols and df[cols["temp"]].notna().any()  # an empty column: no temp
    temp, temp_note, held = _temperature(df, cols, t, path) if has_temp else (None, None, None)
    warned = [w for w in (cut, stepped, held, coarse) if w]
    if temp is not None:
        hot = check_temperature(temp, path)
        if hot:
            warned.append(hot)
    gaps, rate = gaps_from_time(t)
    check_rate(rate, path)
    return ImuData(t=t - t[0], accel=accel, gyro=gyro, temp=temp, rate_hz=rate, source="csv",
                   name=path.name, gaps=gaps,
                   notes=[n for n in (FRD_CSV_NOTE if frd else None, temp_note) if n],
                   frame_note=_frd_frame_note() if frd else None,
                   t0_s=float(t[0]) if len(t) else 0.0, load_warnings=warned,
                   gyro_read_range_dps=units.gyro_range if units.gyro_unit == "counts"
                   else None, gyro_read_unit=units.gyro_unit)


UNIT_WORDS = {"mps2": "m/s²", "g": "g", "rads": "rad/s", "dps": "deg/s"}
COARSE_SHARE = 0.1
"""A print whose rounding (a step q adds q²/12 of white variance) is more than this share of
the values' sample-to-sample variance is warned: the noise density it inflates by 5 % or more."""
COARSE_WINDOW = 100
"""Rows per window of :func:`_noise_variance` (the quietest windows' noise, not the motion's)."""


def _print_step(v: np.ndarray) -> float | None:
    """The coarsest power of ten (10⁰ … 10⁻⁶, in the file's unit) that every finite value of
    ``v`` is a multiple of: the decimals the logger printed (None: finer, or no values)."""
    v = v[np.isfinite(v)]
    if v.size < 2 * COARSE_WINDOW or not np.any(v):
        return None
    def on(x: np.ndarray, q: float) -> bool:
        r = x / q
        return bool(np.all(np.abs(r - np.round(r)) < 1e-3))

    head = v[:4096]  # a grid the first rows are not on is none: the whole column is read only
    for k in range(0, 7):  # for the grids they are on
        q = 10.0 ** -k
        if on(head, q) and on(v, q):
            return q
    return None


def _noise_variance(v: np.ndarray) -> float:
    """The values' sample-to-sample noise variance: half the variance of the first differences
    per window of :data:`COARSE_WINDOW` rows, the median over the windows (a recording's motion
    raises some windows', not the median of a still or partly still one)."""
    d = np.diff(v)
    n = d.size // COARSE_WINDOW
    if n < 1:
        return float(np.var(d) / 2)
    per = d[:n * COARSE_WINDOW].reshape(n, COARSE_WINDOW)
    return float(np.median(np.var(per, axis=1)) / 2)


def coarse_values_warning(path: Path, sensors: list[tuple[np.ndarray, tuple[str, ...], str]],
                          suffix: str = "") -> str | None:
    """The warning for axes printed with too few decimals (session 9 T9-2): their values all on
    a decimal grid q (an Arduino's ``Serial.print(x, 2)`` in g: 0.01 g) whose rounding noise,
    q²/12, is more than :data:`COARSE_SHARE` of their sample-to-sample variance — the noise
    figures then measure the print as well as the sensor (the rounding adds its variance to the
    white noise). ``sensors``: (N×3 values in the file's unit, column names, unit name); raw
    counts are the chip's own steps and not judged. None when no axis is coarse."""
    parts = []
    for values, names, unit in sensors:
        if unit not in UNIT_WORDS:
            continue
        found = []
        for j, name in enumerate(names):
            v = np.asarray(values[:, j], float)
            q = _print_step(v)
            if q is None:
                continue
            total = _noise_variance(v[np.isfinite(v)])
            rounding = q * q / 12.0
            if total <= 0 or rounding <= COARSE_SHARE * total:
                continue
            sensor = max(total - rounding, 0.0)
            found.append((name + suffix, q, math.sqrt(sensor), math.sqrt(total / sensor) - 1
                          if sensor > 0 else math.inf))
        if not found:
            continue
        word = UNIT_WORDS[unit]
        steps = sorted({q for _, q, _, _ in found})
        step = " / ".join(f"{q:g} {word}" for q in steps)
        noise = max(n for _, _, n, _ in found)
        more = max(m for _, _, _, m in found)
        parts.append(f"{', '.join(n for n, _, _, _ in found)} are printed to {step} (every "
                     f"value a multiple of it), coarse against their noise (≈ {noise:.2g} "
                     f"{word} rms from sample to sample): the rounding adds {steps[-1]:g}/√12 "
                     f"= {steps[-1] / math.sqrt(12):.2g} {word} rms of white noise, and the "
                     "noise figures include it ("
                     + ("most of them" if not math.isfinite(more) else f"≈ +{100 * more:.0f} %")
                     + ")")
    if not parts:
        return None
    return (f"{path.name}: " + "; ".join(parts) + ": print 2–3 more decimals (Arduino "
            "Serial.print(x, 5)) or the raw counts")


SPARSE_TEMP_SPREAD = 2.0
"""A ``temp`` filled on a regular share of the rows (a sensor reporting °C at 1 Hz into a 200 Hz
log, or at 100 Hz on every other row) is interpolated onto the samples when its filled rows
are spread regularly: every second row or sparser (the median of their spacing in rows) and no
interval between them over this many times their median interval, which is at most
``SPARSE_TEMP_MAX_S`` (docs/conventions.md §3.1)."""
SPARSE_TEMP_MAX_S = 10.0
SPARSE_TEMP_END_MAX_S = 60.0
"""Before the first and after the last reading of such a column its value is held (as a PX4
log's temperature is); an end without a reading longer than ``SPARSE_TEMP_SPREAD`` intervals
is held with a warning up to this long, s (a sensor's first reading some seconds in), and
refused beyond it, naming it."""
SPARSE_TEMP_HOLD_C = 0.5
"""...and only while the temperature would not move more than this there, °C: the slope of its
nearest ``SPARSE_TEMP_SLOPE_READINGS`` readings times the end's length (a warm-up's first
seconds are refused, not held flat)."""
SPARSE_TEMP_SLOPE_READINGS = 10


def _temperature(df: pd.DataFrame, cols: dict, t: np.ndarray, path: Path
                 ) -> tuple[np.ndarray, str | None, str | None]:
    """The ``temp`` column, a note when it was filled on a regular share of the rows and
    interpolated linearly onto the others (as a PX4 log's temperature is, session 6 T6-11),
    and a warning when it was held over a long end without a reading (findings R6-6); a
    column with a few empty cells among filled ones is refused as any column is (fix those
    rows)."""
    values = _numeric(df, cols, "temp", path, missing_ok=True)
    filled = np.flatnonzero(np.isfinite(values))
    n = values.size
    sparse = filled.size >= 2 and float(np.median(np.diff(filled))) >= 2
    if filled.size == n or (not sparse and 2 * filled.size >= n):
        return _numeric(df, cols, "temp", path), None, None  # full, or the rows to fix named
    empty = f"{path}: temp is empty on {n - filled.size} of {n} rows"
    fix = "fill it, or drop the temp column"
    if filled.size < 2:
        raise ImucalError(f"{empty}: {fix}")
    tf = t[filled]
    if not sparse:  # filled on neighbouring rows (a stretch), not one every few rows
        raise ImucalError(f"{empty}: its readings are on neighbouring rows (within t = "
                          f"{tf[0]:.6g} … {tf[-1]:.6g} s), not one every few rows over the "
                          f"file; {fix}")
    steps = np.diff(tf)
    step = float(np.median(steps))
    wide, narrow = int(np.argmax(steps)), int(np.argmin(steps))
    # the interval furthest from the median, either way (a hole, or readings bunched)
    j = wide if steps[wide] * steps[narrow] >= step * step else narrow
    if not (step / SPARSE_TEMP_SPREAD <= float(steps[j]) <= SPARSE_TEMP_SPREAD * step):
        raise ImucalError(
            f"{empty}, at irregular times: its readings come every {_duration(step)} "
            f"typically, but {_duration(float(steps[j]))} apart at t = {tf[j]:.6g} … "
            f"{tf[j + 1]:.6g} s; {fix}")
    if not step <= SPARSE_TEMP_MAX_S:
        raise ImucalError(f"{empty}: its readings come every {_duration(step)}, further apart "
                          f"than the {SPARSE_TEMP_MAX_S:g} s it is interpolated over; {fix}")
    head, tail = float(tf[0] - t[0]), float(t[-1] - tf[-1])
    bare = [f"the {which} {_duration(v)}" for which, v in (("first", head), ("last", tail))
            if v > SPARSE_TEMP_SPREAD * step]
    said = (f"no reading in {' and '.join(bare)} (its readings every {_duration(step)} "
            "lie between)")
    if max(head, tail) > SPARSE_TEMP_END_MAX_S:
        raise ImucalError(f"{empty}: {said}, longer than the {SPARSE_TEMP_END_MAX_S:g} s it "
                          f"is held; cut those rows, {fix}")
    m = min(SPARSE_TEMP_SLOPE_READINGS, filled.size)
    for which, bare_s, part in (("first", head, slice(0, m)), ("last", tail, slice(-m, None))):
        if bare_s <= SPARSE_TEMP_SPREAD * step:
            continue
        slope = float(np.polyfit(tf[part], values[filled[part]], 1)[0]) if m >= 2 else 0.0
        if abs(slope) * bare_s > SPARSE_TEMP_HOLD_C:
            raise ImucalError(
                f"{empty}: {said}, and it moves {slope:+.2g} °C/s at its {which} readings: "
                f"held there it would be {abs(slope) * bare_s:.2g} °C off; cut those rows, "
                f"{fix}")
    held = None
    if bare:
        held = (f"{path.name}: temp has {said}: held at its first and last reading there "
                f"(it moves under {SPARSE_TEMP_HOLD_C:g} °C over them at its readings' slope)")
    return np.interp(t, tf, values[filled]), (
        f"temp filled on {filled.size} of {n} rows (every {_duration(step)}), interpolated "
        "linearly onto the samples"), held


COUNT_SPAN = (-32768, 32767)
"""An MPU-6050 count: an int16 (its output registers, docs/session-format.md). A CSV value
given as counts outside it was never one: the column is in another unit, or the counts are
unsigned (offset binary, 32768 at zero, as imu_tk's Xsens files), which read as int16 counts
would put every rest at ±1 g + 32768 counts — no --accel-range makes that 1 g."""


def check_counts(raw: np.ndarray, names: tuple[str, ...], suffix: str, path: Path) -> None:
    """Refuse (ImucalError) a sensor's columns (N×3, as read, ``--…-unit counts``) holding a
    value outside :data:`COUNT_SPAN`, naming its line and column and the likely cause: every
    value within 0 … 65535 and the columns' median within 16384 of 32768 — unsigned
    (offset-binary) counts — or another unit."""
    lo, hi = COUNT_SPAN
    out = (raw < lo) | (raw > hi)
    if not out.any():
        return
    i, j = (int(k[0]) for k in np.nonzero(out))
    said = (f"{path}: line {i + 2}, column {names[j]}{suffix} is {raw[i, j]:.6g}, not an "
            f"MPU-6050 count (an int16, {lo} … {hi})")
    if float(np.min(raw)) >= 0 and float(np.max(raw)) <= 2 * hi + 1 \
            and abs(float(np.median(raw)) - 32768) <= 16384:
        raise ImucalError(f"{said}: counts near 32768 at rest: unsigned/offset-binary counts? "
                          "subtract 32768 from every count of that file")
    raise ImucalError(f"{said}: are these columns in counts? Give the unit they are in "
                      "(--accel-unit/--gyro-unit), or convert them to int16 counts")


TEMP_REPORTED_C = (mpu6050.temperature_c(-32768), mpu6050.temperature_c(32767))
"""What an MPU-6050 can report at all, °C: its TEMP_OUT register is an int16 read as
raw / 340 + 36.53 (docs/conventions.md §1), so −59.85 … +132.9 °C. A CSV ``temp`` beyond it was
never measured by the chip: the column is in another unit (the raw register, °F, kelvin), and
read as °C it would move every temperature model (a bias slope per "°C" 340× too small, a
tempcal valid over temperatures the board never saw). Refused (:func:`check_temperature`)."""


def check_temperature(temp: np.ndarray, path: Path) -> str | None:
    """Refuse a ``temp`` column (read as °C, docs/conventions.md §3.1) with a value the chip
    cannot report (:data:`TEMP_REPORTED_C`), naming the unit it is likely in and the
    conversion; the warning (or None) when it leaves the chip's operating range
    (:data:`mpu6050.OPERATING_TEMPERATURE_C`, −40 … +85 °C), where the datasheet's figures no
    longer hold and °F (77 °F at room temperature) is the likely cause."""
    lo, hi = float(np.min(temp)), float(np.max(temp))
    low, high = TEMP_REPORTED_C
    if lo < low or hi > high:
        peak = lo if lo < low else hi
        raise ImucalError(
            f"{path}: temp reaches {peak:.6g} °C, which no MPU-6050 reports (its TEMP_OUT "
            f"register spans {low:.4g} … {high:+.4g} °C): {_temp_unit_hint(temp)}; the temp "
            "column must be in °C — convert it (or leave it out)")
    op_lo, op_hi = mpu6050.OPERATING_TEMPERATURE_C
    if lo >= op_lo and hi <= op_hi:
        return None
    peak = lo if lo < op_lo else hi
    said = (f"{path.name}: temp reaches {peak:.4g} °C, outside the MPU-6050's operating range "
            f"({op_lo:g} … {op_hi:+g} °C)")
    if _fits_operating((temp - 32.0) / 1.8):
        return f"{said}: is it in °F? °C = (°F − 32) / 1.8; imucal reads temp in °C"
    return f"{said}: the chip's datasheet figures do not hold there — is temp in °C?"


def _fits_operating(temp_c: np.ndarray) -> bool:
    op_lo, op_hi = mpu6050.OPERATING_TEMPERATURE_C
    return bool(op_lo <= float(np.min(temp_c)) and float(np.max(temp_c)) <= op_hi)


def _temp_unit_hint(temp: np.ndarray) -> str:
    """The unit a ``temp`` column not in °C is likely in: the one whose conversion puts every
    value in the chip's operating range (the raw register only for whole numbers, as it
    is read: to 0.01, a count printed after a float conversion), else a question."""
    whole = bool(np.all(np.abs(temp - np.round(temp)) <= 0.01))  # (a count through a float)
    if whole and _fits_operating(mpu6050.temperature_c(temp)):
        return (f"is it the raw TEMP_OUT register? °C = raw/{mpu6050.TEMP_SENSITIVITY:g} "
                f"+ {mpu6050.TEMP_OFFSET_C:g}")
    if _fits_operating(temp - 273.15):
        return "is it in kelvin? °C = K − 273.15"
    if _fits_operating((temp - 32.0) / 1.8):
        return "is it in °F? °C = (°F − 32) / 1.8"
    return "is it in another unit?"


def _frd_frame_note() -> str:
    from imucal.logs.common import FRD_FRAME_NOTE

    return FRD_FRAME_NOTE


def _frd_header(path: Path) -> bool:
    """The CSV names the FRD axis columns and not the sensor-frame ones. Both (``ax … gz``
    and ``ax_frd … gz_frd``): refused (ImucalError) as a duplicated column is — which of the
    two is the recording cannot be told, and they need not agree."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    header = _raw_rows(path, 0)
    names = set() if header is None else {bare_name(f) for f in header[1]}
    frd = sorted(set(FRD_REQUIRED[1:]) & names, key=FRD_REQUIRED.index)
    sensor = sorted(set(REQUIRED[1:]) & names, key=REQUIRED.index)
    if frd and sensor:
        raise ImucalError(
            f"{path}: the header names both sensor-frame columns ({', '.join(sensor)}) and "
            f"FRD ones ({', '.join(frd)}): which is the recording cannot be told; keep one "
            "set — the sensor frame's ax … gz, or a flight log's FRD ax_frd … gz_frd "
            "(docs/conventions.md §3.1)")
    return set(FRD_REQUIRED) <= names


def header_fields(header: str) -> list[str]:
    """A header line's names as :func:`bare_name` gives them, split at commas — or, in a line
    without one, at the separator :func:`_check_separator` names (semicolons, tabs, spaces):
    what a CSV of samples is recognised by (imucal.io.output.csv_table_kind), whether or not
    the reader takes it."""
    line = header.lstrip("\ufeff")
    if "," not in line:
        sep = next((s for s, _ in SEPARATORS if s in line), None)
        return [bare_name(f) for f in (line.split(sep) if sep else line.split())]
    return [bare_name(f) for f in line.split(",")]


def bare_name(name: str) -> str:
    """A header name, lower case, without a unit it carries (``ax_frd [g]`` → ``ax_frd``):
    to tell the FRD columns apart and to know a CSV of samples (the unit is checked when the
    table is read)."""
    name = name.strip().lower().lstrip("\ufeff")
    m = _UNIT_IN_NAME.match(name)
    return m["name"] if m else name


def check_rate_changes(t: np.ndarray, path: Path) -> None:
    """Refuse a CSV whose sample rate changes mid-way (:func:`imucal.algo.timebase.rate_changes`):
    read with one rate, its slower part counts as a dropped sample at every step and the
    fixed-rate filters integrate it at the faster part's period (half its angle at 200 → 100
    Hz). The error names the times of the changes, in the file's own t."""
    said = rate_change_text(t, clock="t = ")
    if said is None:
        return
    raise ImucalError(
        f"{path}: the sample rate changes mid-way ({said}): imucal "
        "reads one rate per file, so the rest would count as dropped samples and be integrated "
        "at the wrong period — split the file at those times, or resample it to one rate")


MAX_CSV_RATE_HZ = 8000.0
"""The fastest an MPU-6050 samples (its gyro output rate with DLPF_CFG 0): a CSV's rows closer
than this in t are not its samples in seconds (finding T8-21)."""


def check_rate(rate_hz: float, path: Path) -> None:
    """Refuse a sample rate below what an MPU-6050 can run at (:data:`mpu6050.MIN_RATE_HZ`):
    a t column in milliseconds (or microseconds) reads as 1000× (10⁶×) too slow, and every
    figure after it (noise densities, filter gains, drift per hour) would be wrong — or above
    it (:data:`MAX_CSV_RATE_HZ`): t divided by 1000 once too often reads 1000× too fast."""
    if math.isfinite(rate_hz) and rate_hz > MAX_CSV_RATE_HZ:
        raise ImucalError(
            f"{path}: the rows are {_duration(1.0 / rate_hz)} apart in t, a rate of "
            f"{rate_hz:.4g} Hz, above the MPU-6050's fastest ({MAX_CSV_RATE_HZ:g} Hz, its "
            "gyro with DLPF_CFG 0): t must be in seconds — if it was divided by 1000 once too "
            "often (milliseconds taken for microseconds), multiply it by 1000")
    if math.isfinite(rate_hz) and rate_hz < mpu6050.MIN_RATE_HZ:
        period = 1.0 / rate_hz
        raise ImucalError(
            f"{path}: the rows are {period:.4g} apart in t, a rate of {rate_hz:.3g} Hz, "
            f"below the MPU-6050's slowest ({mpu6050.MIN_RATE_HZ:.1f} Hz): t must be in "
            "seconds — if it is in milliseconds, divide it by 1000 (microseconds: by 10⁶)")


def read_reference_csv(path: str | Path, what: str = "reference",
                       ) -> tuple[np.ndarray, np.ndarray]:
    """A reference (ground-truth) CSV: t (s) and q N×4 (scalar first, sensor→world); other
    columns are ignored. ``what`` names the kind of file in errors."""
    path = Path(path)
    df, cols, cut = _read_table(path, ("t", "qw", "qx", "qy", "qz"), what)
    if cut:
        import warnings

        from imucal.errors import ImucalWarning

        warnings.warn(cut, ImucalWarning, stacklevel=2)
    t = _numeric(df, cols, "t", path)
    check_time(t, path)
    unknown_ok = what == "reference"
    q = np.stack([_numeric(df, cols, c, path, missing_ok=unknown_ok)
                  for c in ("qw", "qx", "qy", "qz")], axis=-1)
    unknown = np.isnan(q).any(axis=1)
    if unknown.any():  # markers lost: the attitude is unknown there (docs/conventions.md §3.2)
        import warnings

        from imucal.errors import ImucalWarning

        q[unknown] = np.nan
        if unknown.all():
            raise ImucalError(f"{path}: no row has a quaternion (every qw, qx, qy, qz is empty "
                              "or NaN): nothing to score against")
        lines = np.flatnonzero(unknown) + 2
        warnings.warn(
            f"{path.name}: {int(unknown.sum())} row(s) without a quaternion (empty or NaN; line"
            f"{'s' if len(lines) > 1 else ''} {', '.join(map(str, lines[:5]))}"
            f"{' …' if len(lines) > 5 else ''}) are read as unknown there, as a tracker's "
            "dropouts: the samples between them and their neighbours are not scored",
            ImucalWarning, stacklevel=2)
    norm = np.linalg.norm(q, axis=-1)
    off = np.abs(norm - 1) > 0.01  # NaN rows compare False
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise ImucalError(f"{path}: line {i + 2}: quaternion norm {norm[i]:.4g}, expected 1")
    return t, q / norm[:, None]


def write_imu_csv(path: str | Path, data: ImuData, frame: str = "sensor") -> None:
    """Write t, ax, ay, az, gx, gy, gz, temp in SI units (no temp column when unknown).

    ``frame="frd"``: ``data`` is in a flight log's FRD body frame, and the axis columns are
    named ax_frd … gz_frd (docs/conventions.md §3.1)."""
    if frame not in ("sensor", "frd"):
        raise ValueError(f"frame {frame!r}")
    suffix = FRD_SUFFIX if frame == "frd" else ""
    cols = {"t": data.t}
    for i, c in enumerate(("ax", "ay", "az")):
        cols[c + suffix] = data.accel[:, i]
    for i, c in enumerate(("gx", "gy", "gz")):
        cols[c + suffix] = data.gyro[:, i]
    if data.temp is not None:
        cols["temp"] = data.temp
    _write(path, cols)


def write_session_csv(path: str | Path, t: np.ndarray, raw: np.ndarray, config: SensorConfig,
                      temp: bool = True) -> None:
    """:func:`write_imu_csv` of a session's samples at the nominal sensitivities (what
    ``from_session`` gives), from the raw counts (N×7 int16): every value is its count's, so
    the text of each of the 65 536 counts of a sensor is made once (by the loader's own
    conversion, :func:`imucal.io.imu_data.sample_values`) and a sample's is looked up — the
    same bytes without the N×7 float64 arrays, and without numba (``imucal export``; issue 19
    item 1). ``temp`` False: no temp column (a log imported without temperature)."""
    from imucal.io.csv_cells import CountTable, count_table, write_count_columns
    from imucal.io.csv_format import BLOCK_ROWS
    from imucal.io.imu_data import sample_values

    names = ["t", "ax", "ay", "az", "gx", "gy", "gz"] + (["temp"] if temp else [])
    every = np.repeat(np.arange(-32768, 32768, dtype=np.int16)[:, None], 7, axis=1)
    accel, gyro, tc = sample_values(every, config)
    del every
    made: list[tuple[np.ndarray, bool, CountTable]] = []

    def table(values: np.ndarray, last: bool) -> CountTable:  # one per sensor (its axes share
        for v, lst, tab in made:                               # the sensitivity)
            if lst == last and np.array_equal(v, values):
                return tab
        made.append((values, last, count_table(values, last)))
        return made[-1][2]

    columns = [(i, table(accel[:, i], False)) for i in range(3)]
    columns += [(4 + i, table(gyro[:, i], i == 2 and not temp)) for i in range(3)]
    if temp:
        columns.append((3, table(tc, True)))
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        write_count_columns(f, t, raw, columns, BLOCK_ROWS)


def write_reference_csv(path: str | Path, t: np.ndarray, q: np.ndarray) -> None:
    _write(path, {"t": t, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]})


def _write(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    """t as %.6f, the rest as %.9g, non-finite values empty (docs/conventions.md §3), by the
    block formatter; :func:`_write_reference` is the plain version it must equal byte for byte."""
    from imucal.io.csv_format import write_columns

    write_columns(path, cols, blank=True)


def _write_reference(path: str | Path, cols: dict[str, np.ndarray]) -> None:
    import pandas as pd

    fmt = {c: "%.9g" for c in cols}
    fmt["t"] = "%.6f"
    out = pd.DataFrame({c: _fmt(v, fmt[c]) for c, v in cols.items()})
    out.to_csv(path, index=False)


def _fmt(values: np.ndarray, fmt: str) -> np.ndarray:
    out = np.char.mod(fmt, values)
    out[~np.isfinite(values)] = ""
    return out
