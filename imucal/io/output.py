"""Output safety: the one place every command's outputs go through.

Two promises (docs/conventions.md §3, "never overwrite or lose recorded data"):

* :func:`check_outputs` refuses, before anything is read or written, an output that is one of
  the command's inputs — the same path, another spelling of it (``./f.mcap``, ``a/../f.mcap``),
  a symbolic link to it or a hard link of it (compared by device and inode) — or two outputs
  that are the same file.
* :func:`atomic_output` writes to a temporary file beside the target and renames it into place
  only when the writing finished: an interrupted or failed write leaves the old file as it was.

A recording is never written over: a session or flight log (:func:`recording_kind`), and a CSV
of IMU samples or of attitudes (:func:`csv_table_kind`) unless the command writes that kind of
CSV and imucal wrote the file (re-running an export). Any other existing file is replaced only
when imucal wrote it (:func:`imucal_wrote`: a calibration file's ``format``, a parameter or Kalibr
file's header comment, a report's title, a summary CSV's header) or with --force: a vehicle's
parameter dump, a Kalibr camera chain or another tool's JSON is not lost to a typo. Inputs and
outputs that are not regular files (a FIFO, a socket, /dev/zero) are refused too
(:func:`check_input_file`); /dev/null and the process's own standard output stay writable.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import uuid
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from imucal.errors import ImucalError, is_closed_pipe


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file a path leads to (following links), or None if none."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file: same inode (hard links, symlinks, any spelling), or —
    when neither exists yet — the same normalised absolute path."""
    ia, ib = _identity(Path(a)), _identity(Path(b))
    if ia is not None and ib is not None:
        return ia == ib
    if ia is None and ib is None:
        return os.path.normpath(os.path.abspath(a)) == os.path.normpath(os.path.abspath(b))
    return False


ROS_BAG_KIND = {"rosbag1": "a ROS 1 bag", "sqlite": "a ROS 2 bag's database (SQLite)"}
"""The ROS bag files by their content (imucal.io.file_magic.content_kind; a ROS 2 bag in MCAP
is an MCAP session)."""


def recording_kind(path: str | Path) -> str | None:
    """What recording the file at ``path`` is, by its content (the readers' own checks), or
    None: the recordings an analysis output must never replace."""
    from imucal.io.load import is_session_file
    from imucal.logs import dataflash, ulog

    path = Path(path)
    for kind, check in (("an MCAP session", is_session_file), ("a PX4 ULog", ulog.is_ulog),
                        ("an ArduPilot DataFlash log", dataflash.looks_like_dataflash)):
        if check(path):
            return kind
    from imucal.io.file_magic import content_kind

    return ROS_BAG_KIND.get(content_kind(path) or "")


SAMPLES_CSV = "samples"
"""A CSV of IMU samples: the contract's columns t, ax … gz (or their FRD names), docs/conventions.md
§3.1 — what `imucal export -o` and `imucal report -o table.csv` write."""
ATTITUDE_CSV = "attitude"
"""A CSV of attitudes: t, qw, qx, qy, qz — a reference (ground truth, §3.2) or an attitude CSV
(§3.5) — what `imucal export --reference` and `imucal fuse -o` write."""
CALIBRATION = "calibration"
"""A calibration file (docs/conventions.md §3.3): what `calibrate -o`, `tempcal -o` write."""
KALIBR = "kalibr"
"""A Kalibr IMU noise file: what `drift --kalibr` writes."""
ARDUPILOT_PARAMS = "ardupilot"
PX4_PARAMS = "px4"
"""The parameter files of `tempcal --ardupilot` / `--px4`."""
HTML_REPORT = "html"
"""An HTML report: `report -o X.html`, `batch … -o summary.html`, `demo`."""
REPORT_SUMMARY = "summary"
"""A report's `--summary` CSV."""
BATCH_SUMMARY = "batch-summary"
"""A batch's `-o summary.csv`."""
OWN_OTHER = "imucal"
"""A file whose header comment names imucal but not which file it is (an older version's):
any output may replace it, as before kinds were told apart."""
SESSION = "session"
"""An MCAP session: what `simulate`, `import`, `repair`, `capture` write (with --force, over a
session only)."""
_CSV_KIND_WORDS = {SAMPLES_CSV: "a CSV of IMU samples (t, ax … gz)",
                   ATTITUDE_CSV: "a CSV of attitudes (t, qw … qz: a reference or attitude CSV)"}
_KIND_WORDS = {**_CSV_KIND_WORDS,
               CALIBRATION: "a calibration file (imucal-calibration JSON)",
               KALIBR: "a Kalibr IMU noise file (YAML)",
               ARDUPILOT_PARAMS: "an ArduPilot parameter file",
               PX4_PARAMS: "a PX4 parameter file",
               HTML_REPORT: "an HTML report",
               REPORT_SUMMARY: "a report's summary CSV",
               BATCH_SUMMARY: "a batch summary CSV",
               SESSION: "an MCAP session", OWN_OTHER: "a file"}
"""What each kind of output is, in the refusals' words (the part before " (" when short)."""
_SNIFF_BYTES = 1 << 16
_SNIFF_ROWS = 20
_FIXED6 = re.compile(r"-?[0-9]+\.[0-9]{6}")


def _head(path: str | Path) -> bytes | None:
    """The first :data:`_SNIFF_BYTES` of the file at ``path`` (None when it cannot be read):
    what :func:`csv_table_kind` and :func:`imucal_wrote` judge a file by."""
    try:
        with open(path, "rb") as f:
            return f.read(_SNIFF_BYTES)
    except OSError:
        return None


def csv_table_kind(path: str | Path) -> tuple[str, bool] | None:
    """(:data:`SAMPLES_CSV` or :data:`ATTITUDE_CSV`, whether imucal wrote it) for a file whose
    header row names IMU samples or attitudes, by its content (any name); None for any other
    file. imucal's CSV writers (docs/conventions.md §3) write the header exactly as the column
    names and every row as t in ``%.6f`` and the rest in ``%.9g`` (empty or nan where not
    finite): a file whose first rows are all in that form is one imucal wrote. Reads 64 KiB."""
    from imucal.io.imu_csv import FRD_REQUIRED, REQUIRED, header_fields

    head = _head(path)
    if head is None:
        return None
    text = head.decode("utf-8", errors="replace")  # a character the read cut is not a reason
    lines = text.split("\n")  # to leave a recording unprotected
    if len(head) == _SNIFF_BYTES:
        lines = lines[:-1]  # the last one may be cut by the read
    rows = [ln.rstrip("\r") for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        return None
    header = rows[0].lstrip("\ufeff")
    names = [f.strip().lower() for f in header.split(",")]
    read_as = set(header_fields(header))  # (units in the names, another separator: a
    if set(REQUIRED) <= read_as or set(FRD_REQUIRED) <= read_as:  # recording all the same)
        kind = SAMPLES_CSV
    elif {"t", "qw", "qx", "qy", "qz"} <= read_as:
        kind = ATTITUDE_CSV
    else:
        return None
    return kind, _written_by_imucal(header, names, rows[1:1 + _SNIFF_ROWS])


def _written_by_imucal(header: str, names: list[str], rows: list[str]) -> bool:
    if not rows or header != ",".join(names) or len(set(names)) != len(names):
        return False
    for row in rows:
        fields = row.split(",")
        if len(fields) != len(names):
            return False
        for name, v in zip(names, fields, strict=True):
            if name == "t":
                if not _FIXED6.fullmatch(v):
                    return False
                continue
            if v == "":
                continue
            try:
                if f"{float(v):.9g}" != v:
                    return False
            except ValueError:
                return False
    return True


_OWN_JSON = re.compile(rb'\A\s*\{\s*"format"\s*:\s*"imucal-')
"""A calibration file (docs/conventions.md §3.3) as imucal writes it: ``"format": "imucal-…"``
first (else the file is parsed for its ``format``)."""
_OWN_HTML = re.compile(rb"<title>imucal[ :]")
"""An HTML report of ``imucal report``, ``imucal batch … -o summary.html`` or ``imucal demo``."""
_OWN_CSV_HEADERS = (b"source,table,name,axis,value,unit,note\n",  # report --summary
                    b"source,table,name,axis,value,unit,note\r\n",
                    b"file,board,ok,error,")  # batch -o summary.csv
_OWN_COMMENT_LINES = 8
"""How many leading comment lines may hold the ``imucal`` that marks a parameter or Kalibr file
(PX4's format puts QGroundControl's own "# Onboard parameters …" line first)."""


def imucal_wrote(path: str | Path) -> bool:
    """Whether the existing file at ``path`` is one imucal's writers make, by its content (any
    name): a calibration file (``"format": "imucal-…"`` first), a file whose leading ``#``
    comment lines name imucal (``tempcal --ardupilot`` / ``--px4``, ``drift --kalibr``), an HTML
    report (``<title>imucal …``), a report's ``--summary`` or a batch's summary CSV (their
    header). CSVs of samples and attitudes are :func:`csv_table_kind`'s. Reads 64 KiB."""
    return own_kind(path) is not None


def own_kind(path: str | Path) -> str | None:
    """Which of imucal's outputs (other than its CSVs of samples and attitudes,
    :func:`csv_table_kind`, and sessions, :func:`recording_kind`) the file at ``path`` is, by
    its content (any name): :data:`CALIBRATION`, :data:`KALIBR`, :data:`ARDUPILOT_PARAMS`,
    :data:`PX4_PARAMS`, :data:`HTML_REPORT`, :data:`REPORT_SUMMARY`, :data:`BATCH_SUMMARY`;
    None for any other file. Reads 64 KiB."""
    head = _head(path)
    if head is None:
        return None
    if _OWN_JSON.match(head):
        return CALIBRATION
    if head.startswith(_OWN_CSV_HEADERS[:2]):
        return REPORT_SUMMARY
    if head.startswith(_OWN_CSV_HEADERS[2]):
        return BATCH_SUMMARY
    if head.lstrip()[:1] == b"{":  # a calibration file with its keys in another order
        return CALIBRATION if _json_format(path).startswith("imucal-") else None
    if head.lstrip()[:1] == b"<":
        return HTML_REPORT if _OWN_HTML.search(head[:4096]) is not None else None
    for line in head.split(b"\n")[:_OWN_COMMENT_LINES]:
        if not line.startswith(b"#"):
            break
        if b"imucal" in line:
            return (KALIBR if b"Kalibr" in line else PX4_PARAMS if b"PX4" in line else
                    ARDUPILOT_PARAMS if b"ArduPilot" in line else OWN_OTHER)
    return None


def own_non_recording(path: str | Path) -> str | None:
    """What the file at ``path`` is when it is an output imucal wrote that no command reads as
    a recording, by its content (any name): a report's ``--summary`` or a batch's summary CSV
    (their header row), or an attitude CSV imucal wrote (``fuse -o``, ``export --reference``:
    t, qw … qz in imucal's form, :func:`csv_table_kind`); else None. A batch leaves such files
    out of a folder's expansion (docs/batch.md; finding T12-5). Reads 64 KiB."""
    head = _head(path)
    if head is None:
        return None
    if head.startswith(_OWN_CSV_HEADERS[:2]):
        return "a report's --summary CSV"
    if head.startswith(_OWN_CSV_HEADERS[2]):
        return "a batch summary CSV"
    kind = csv_table_kind(path)
    if kind == (ATTITUDE_CSV, True):
        return "an attitude CSV imucal wrote"
    return None


def _json_format(path: str | Path) -> str:
    """The ``format`` of a JSON object file (a calibration file is small: up to 16 MiB read),
    or ""."""
    import json

    try:
        if os.path.getsize(path) > 1 << 24:
            return ""
        with open(path, "rb") as f:
            obj = json.loads(f.read())
    except (OSError, ValueError):
        return ""
    fmt = obj.get("format") if isinstance(obj, dict) else None
    return fmt if isinstance(fmt, str) else ""


def check_input_file(path: str | Path) -> None:
    """Refuse an input that exists but is neither a regular file nor a folder (a ROS 2 bag is
    one): a FIFO would block the reader until something writes to it, and a device such as
    /dev/zero never ends. A missing input is left to the reader (it names what it expected).
    A compressed file is refused too, its format and the command that unpacks it named
    (:func:`imucal.io.file_magic.refuse_compressed`)."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return
    if stat.S_ISDIR(mode):
        return
    if stat.S_ISREG(mode):
        from imucal.io.file_magic import refuse_compressed, refuse_foreign

        refuse_compressed(path)
        refuse_foreign(path)
        return
    raise ImucalError(f"{path}: {_special_kind(mode)}, not a regular file: imucal reads a "
                      "recording from a file (copy it into one first)")


def _special_kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    return "a special file"


def is_own_stdout(path: str | Path) -> bool:
    """Whether ``path`` is this process's standard output (``-o /dev/stdout``, or the file or
    pipe it goes to): then nothing else may be printed there."""
    try:
        st, own = os.stat(path), os.fstat(1)
    except (OSError, ValueError):
        return False
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _writable_special(path: Path, mode: int) -> bool:
    """/dev/null, a terminal, and this process's own standard output or error (e.g. -o
    /dev/stdout into a pipe) may be written in place; any other FIFO or device may not."""
    if stat.S_ISCHR(mode):
        return True
    st = os.stat(path)
    for fd in (1, 2):
        try:
            own = os.fstat(fd)
        except OSError:
            continue
        if (own.st_dev, own.st_ino) == (st.st_dev, st.st_ino):
            return True
    return False


def check_outputs(outputs: Mapping[str, str | Path | None],
                  inputs: Iterable[str | Path | None] | Mapping[str, str | Path | None], *,
                  folders: bool = True, sessions: bool = False,
                  writes: Mapping[str, str] | None = None, force: bool = False,
                  json: bool = False, in_place: tuple[str, str] | None = None) -> None:
    """Refuse outputs that are inputs, or that are each other (``outputs``: option name → path;
    ``None`` entries are skipped), inputs and outputs that are not regular files (an output may
    be /dev/null or the process's standard output), an output that would replace a recording (a
    session or a flight log) unless ``sessions`` (a command that writes sessions: it refuses any
    existing file unless --force, :func:`refuse_existing`), an output that is a CSV of IMU
    samples or attitudes (:func:`csv_table_kind`) unless ``writes`` (option name →
    :data:`SAMPLES_CSV` / :data:`ATTITUDE_CSV`) says the option writes that kind and imucal
    wrote the file, any other non-empty file imucal did not write (:func:`imucal_wrote`)
    unless ``force`` (the command's --force), and — with ``folders`` — outputs whose folder
    does not exist
    (:func:`check_output_folders`). ``json``: the command prints its --json object on the
    standard output, so an output that is the standard output (``-o /dev/stdout``, or the file
    stdout is redirected to) is refused: the two would share one stream (docs/conventions.md
    §3: --json prints exactly one JSON object and nothing else; tester10's T10-9). Called
    before any input is read, so the error is the only thing printed. Raises ImucalError
    naming the problem and the fix.

    ``inputs`` is a list of paths, or option name → path (the refusal then names the option).
    Every output is checked against every input — one loop for every command (session 12
    T12-11: tempcal's --px4/--ardupilot were not checked against its --calibration). The one
    exception is ``in_place`` (output option, input option): that output may be that input
    (``tempcal --calibration cal.json -o cal.json`` adds the model in place, docs/conventions.md
    §3.1); any other output naming it is refused as usual."""
    named = list(inputs.items()) if isinstance(inputs, Mapping) else \
        [("", p) for p in inputs]
    ins_named = [(opt, Path(p)) for opt, p in named if p is not None]
    ins = [p for _, p in ins_named]
    outs = [(name, Path(p)) for name, p in outputs.items() if p is not None]
    for name, out in outs if json else []:
        if is_own_stdout(out):
            raise ImucalError(f"{name} {out} and --json would both write to the standard "
                              f"output: give {name} a file name, or drop --json (nothing was "
                              "written)")
    for inp in ins:
        check_input_file(inp)
    for name, out in outs:
        try:
            mode = os.stat(out).st_mode
        except (OSError, ValueError):
            continue
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) and not _writable_special(out, mode):
            raise ImucalError(f"{name} {out} is {_special_kind(mode)}, not a regular file: "
                              "imucal writes outputs to files (or /dev/stdout); choose a file "
                              "name (nothing was written)")
    for name, out in outs:
        for opt, inp in ins_named:
            if (name, opt) == in_place or not same_file(out, inp):
                continue
            how = "is" if os.path.abspath(out) == os.path.abspath(inp) else \
                "is the same file as"
            what = f"{opt} {inp}" if opt else str(inp)
            raise ImucalError(
                f"{name} {out} {how} the input {what}: writing it would destroy the input; "
                "choose another output name (nothing was written)")
    for i, (name, out) in enumerate(outs):
        for other_name, other in outs[i + 1:]:
            if same_file(out, other):
                raise ImucalError(
                    f"{name} {out} and {other_name} {other} are the same file; give them "
                    "different names (nothing was written)")
    for name, out in [] if sessions else outs:
        check_replaceable(name, out, (writes or {}).get(name), force)
    if folders:
        check_output_folders(outputs)


def check_replaceable(name: str, out: Path, writes_kind: str | None, force: bool,
                      fix: str | None = None) -> None:
    """Refuse to replace the existing file ``out`` (output ``name``) when it is a recording (a
    session, a flight log, a CSV of samples or attitudes imucal did not write), one of imucal's
    outputs of another kind than ``writes_kind`` (what ``name`` writes: :data:`SAMPLES_CSV`,
    :data:`ATTITUDE_CSV`, :data:`CALIBRATION`, :data:`KALIBR`, :data:`HTML_REPORT` …; None: a
    CSV of samples or attitudes is of another kind, any other file imucal wrote may be
    replaced), with or without ``force`` — the same kind replaces, another kind is refused
    (docs/conventions.md §3.1; session 12 T12-1: `fuse -o cal.json` wrote an attitude CSV over
    a calibration file) — or, unless ``force``, any other non-empty file imucal did not write.
    ``fix`` is the refusal's advice (``check_outputs``' options: another name; the demo:
    another folder)."""
    other = fix or "choose another output name"
    kind = recording_kind(out) if out.is_file() else None
    if kind is not None:
        raise ImucalError(f"{name} {out} is {kind}, a recording: imucal never writes over "
                          f"one; {other} (nothing was written)")
    table = csv_table_kind(out) if out.is_file() else None
    if table is None:
        own = own_kind(out) if out.is_file() and not is_own_stdout(out) else None
        if own not in (None, OWN_OTHER) and writes_kind is not None and own != writes_kind:
            raise ImucalError(
                f"{name} {out} is {_KIND_WORDS[own]}, and {name} writes "
                f"{_KIND_WORDS[writes_kind].split(' (')[0]}: {other} (an output replaces only a "
                "file of its own kind; nothing was written)")
        _refuse_foreign(name, out, force, fix or "choose another name")
        return
    what, ours = table
    if not ours:
        raise ImucalError(
            f"{name} {out} is {_CSV_KIND_WORDS[what]} that imucal did not write, a "
            f"recording: imucal never writes over one; {other} (nothing was written)")
    if writes_kind != what:
        written = ("another kind of file" if writes_kind is None else
                   _KIND_WORDS[writes_kind].split(" (")[0])
        raise ImucalError(
            f"{name} {out} is {_CSV_KIND_WORDS[what]}, and {name} writes {written}: {other} "
            "(an output replaces only a file of its own kind; nothing was written)")


def _refuse_foreign(name: str, out: Path, force: bool, fix: str) -> None:
    """Refuse to replace a non-empty regular file imucal did not write, unless ``force``."""
    if force or not out.is_file() or is_own_stdout(out):
        return
    try:
        size = out.stat().st_size
    except OSError:
        return
    if size == 0 or imucal_wrote(out):  # an empty file holds nothing to lose
        return
    raise ImucalError(f"{name} {out} already exists ({size:,} bytes) and imucal did not write "
                      f"it; {fix}, or add --force to replace it (nothing was written)")


CALIBRATION_SUFFIXES = (".json",)
"""What a calibration file's name ends in (it is JSON, docs/conventions.md §3.3)."""


def check_calibration_suffix(name: str, path: str | Path | None) -> None:
    """Refuse a calibration output not named .json, as ``report -o`` refuses a name that is not
    .html or .csv: ``calibrate -o notes.txt`` is a typo more often than a wish. A device or this
    process's standard output (``-o /dev/stdout``) is written as it is."""
    if path is None or Path(path).suffix.lower() in CALIBRATION_SUFFIXES:
        return
    if _is_special(Path(path)) or is_own_stdout(path) or str(path).startswith("/dev/"):
        return
    raise ImucalError(f"{name} {path}: a calibration file is JSON; give a name ending in .json "
                      "(nothing was written)")


def check_output_folders(outputs: Mapping[str, str | Path | None]) -> None:
    """Refuse, before any input is read, an output whose folder does not exist (``outputs``:
    option name → path; ``None`` skipped): the error is then the only thing printed."""
    for name, p in outputs.items():
        if p is None or _is_special(Path(p)):
            continue
        parent = Path(p).parent
        if not parent.is_dir():
            what = "is not a folder" if parent.exists() else "does not exist"
            raise ImucalError(f"{name} {p}: the folder {parent} {what}; create it first or "
                              "choose another path (nothing was written)")
        if not os.access(parent, os.W_OK | os.X_OK):  # a read-only file system, no permission
            why = "is on a read-only file system" if _read_only(parent) else \
                "may not be written to (permission denied)"
            raise ImucalError(f"{name} {p}: the folder {parent} {why}; choose another path "
                              "(nothing was written)")


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):
        return False


def refuse_existing(name: str, path: str | Path, force: bool, what: str = "session") -> None:
    """Refuse an existing output unless ``force`` (then :func:`atomic_output` replaces it only
    when the new file is complete: the old one stays until then). With ``force``, a session
    replaces a session or a file imucal did not write, never a recording of another kind (a
    flight log, a CSV of samples or attitudes) nor another of imucal's outputs (a calibration
    file, a report: :func:`check_replaceable`)."""
    path = Path(path)
    if not path.exists() or _is_special(path):
        return
    if not force:
        raise ImucalError(f"{name} {path} already exists ({path.stat().st_size:,} bytes); choose "
                          f"another name, or add --force to replace the {what}")
    if path.is_file() and recording_kind(path) != "an MCAP session":
        check_replaceable(name, path, SESSION, force)


class _Group:
    """The outputs :func:`all_or_none` holds back: (temporary, target, replace, name, what),
    each complete and synced, renamed into place together at the block's end."""

    def __init__(self) -> None:
        self.pending: list[tuple[Path, Path, bool, str, str]] = []


_GROUP: list[_Group] = []
"""The :func:`all_or_none` block this process is in (innermost last)."""


@contextlib.contextmanager
def all_or_none() -> Iterator[None]:
    """Every :func:`atomic_output` inside the block is renamed into place only when the block
    ends without an error, all together: a command with several outputs that fails writing
    one (a read-only folder, a full disk, a bad value found late) leaves none of them — the
    old files as they were (session 12 T12-15: `tempcal -o cal.json --px4 ro/tc.params` had
    written cal.json, `report -o r.html --summary ro/s.csv` r.html, and said only the error).
    The renames themselves cannot fail but for a change under the command's feet (a folder
    removed meanwhile): then the error names what was written."""
    group = _Group()
    _GROUP.append(group)
    try:
        yield
    except BaseException:
        _GROUP.remove(group)
        for tmp, *_ in group.pending:
            with contextlib.suppress(OSError):
                tmp.unlink()
            _WRITING.discard(tmp)
        raise
    _GROUP.remove(group)
    done: list[Path] = []
    for i, (tmp, path, replace, name, what) in enumerate(group.pending):
        try:
            try:
                if replace:
                    os.replace(tmp, path)
                else:
                    _link_into_place(tmp, path, name, what)
            except OSError as exc:
                raise ImucalError(describe_os_error(exc, path)) from None
        except ImucalError as exc:
            for later, *_ in group.pending[i:]:
                with contextlib.suppress(OSError):
                    later.unlink()
            wrote = ", ".join(map(str, done))
            raise ImucalError(f"{exc} ({wrote} {'was' if len(done) == 1 else 'were'} written; "
                              "the rest was not)" if done else str(exc)) from None
        finally:
            _WRITING.discard(tmp)
        done.append(path)


_WRITING: set[Path] = set()
"""The temporaries :func:`atomic_output` has open in this process (a worker thread's too)."""


def remove_temporaries() -> None:
    """Remove every temporary :func:`atomic_output` has open in this process: what a signal's
    handler does when the ``with`` blocks holding them cannot clean up themselves (a batch's
    Dask worker, whose tasks run in threads the signal never reaches; the error boundary, after
    an interruption). The targets are untouched."""
    for tmp in list(_WRITING):
        with contextlib.suppress(OSError):
            tmp.unlink()
        _WRITING.discard(tmp)


def temporary_name(path: Path) -> Path:
    """A hidden, unique name beside ``path`` that keeps its suffix (writers that choose a
    format or compression by the suffix behave the same)."""
    return path.with_name(f".{path.stem}.{uuid.uuid4().hex[:8]}.part{path.suffix}")


def _is_special(path: Path) -> bool:
    """An existing output that is not a regular file (/dev/null, /dev/stdout, a FIFO) is
    written in place: renaming over a device would replace the device."""
    try:
        return not stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


@contextlib.contextmanager
def atomic_output(path: str | Path, replace: bool = True, name: str = "-o",
                  what: str = "session") -> Iterator[Path]:
    """Yield the path to write to; on success it becomes ``path`` (synced, renamed into place),
    on any error it is removed and ``path`` is untouched. OS errors (a missing folder, no
    permission, a full disk) become an ImucalError naming ``path``. ``replace`` False (a
    recording written without --force, :func:`refuse_existing` passed at the start): a file
    that appeared at ``path`` meanwhile — another run's recording — is never replaced
    (:func:`_link_into_place`); this one is refused then, naming ``name`` and ``what``."""
    path = Path(path)
    if path.is_symlink() and not _is_special(path):  # replace the file the link leads to,
        path = Path(os.path.realpath(path))  # and keep the link (/dev/stdout is opened as is)
    if path.is_dir():
        raise ImucalError(f"{path} is a directory; give a file name for the output")
    if _is_special(path):
        try:
            yield path
        except OSError as exc:
            if is_closed_pipe(exc):  # the reader stopped (`| head`): the CLI ends quietly
                raise
            raise ImucalError(describe_os_error(exc, path)) from None
        return
    tmp = temporary_name(path)
    _WRITING.add(tmp)
    try:
        yield tmp
        if not tmp.exists():  # the writer wrote nothing
            tmp.touch()
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if _GROUP:  # renamed with the block's other outputs, at its end (all_or_none)
            _GROUP[-1].pending.append((tmp, path, replace, name, what))
            return
        if replace:
            os.replace(tmp, path)
        else:
            _link_into_place(tmp, path, name, what)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise ImucalError(describe_os_error(exc, path)) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    finally:
        if not any(tmp == t for g in _GROUP for t, *_ in g.pending):
            _WRITING.discard(tmp)  # (a held-back one stays listed until renamed)


def _link_into_place(tmp: Path, path: Path, name: str, what: str) -> None:
    """``tmp`` becomes ``path`` unless a file is there: a hard link (which fails when ``path``
    exists, atomically, unlike a rename), then ``tmp`` removed. Two runs writing one -o both
    passed the check at their start (session 8 T8-19: two `simulate -o race.mcap` both said
    "wrote", and the later rename replaced the other's recording): the later one is refused,
    its file removed, the first one's kept. Where hard links are not supported (FAT, some
    network shares) the check is made just before the rename."""
    import errno

    try:
        os.link(tmp, path)
    except FileExistsError:
        _refuse_appeared(tmp, path, name, what)
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK,
                             errno.EXDEV, errno.ENOSYS):
            raise
        if path.exists() or path.is_symlink():
            _refuse_appeared(tmp, path, name, what)
        os.replace(tmp, path)
        return
    tmp.unlink()


def _refuse_appeared(tmp: Path, path: Path, name: str, what: str) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink()
    try:
        size = f" ({path.stat().st_size:,} bytes)"
    except OSError:
        size = ""
    raise ImucalError(f"{name} {path} appeared while this ran{size} — another run wrote it? "
                      f"It is kept and this {what} is not written: run again with another name, "
                      f"or add --force to replace the {what}")


def describe_os_error(exc: OSError, path: str | Path | None = None) -> str:
    """An OS error on a path, as a user reads it: which file, what is wrong, the usual fix."""
    import errno

    where = path if path is not None else exc.filename
    if isinstance(where, bytes):
        where = where.decode(errors="replace")
    reason = {
        errno.ENOENT: "no such file or folder (create the folder first, or choose another path)",
        errno.EACCES: "permission denied (choose a place you may write to)",
        errno.EPERM: "operation not permitted (choose a place you may write to)",
        errno.EROFS: "the file system is read-only (write somewhere else)",
        errno.ENOSPC: "no space left on the device (free space, or write somewhere else)",
        errno.EDQUOT: "disk quota exceeded (free space, or write somewhere else)",
        errno.EFBIG: "file too large: past this process's file-size limit or the largest file "
                     "of the file system (raise the limit, `ulimit -f`, or write to another "
                     "file system)",
        errno.EISDIR: "is a directory (give a file name)",
        errno.ENOTDIR: "a part of the path is not a folder",
        errno.ENAMETOOLONG: "the name is too long",
    }.get(exc.errno if exc.errno is not None else -1, exc.strerror or str(exc))
    return f"{where}: {reason}" if where else reason
