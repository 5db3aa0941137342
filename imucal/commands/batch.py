"""`imucal batch calibrate|drift|fuse|tempcal|report`: one command over many recordings on Dask.

Each batch subcommand takes the single-file command's own options (its signature, read from the
command's function: one definition of every option), minus those that name one output file,
plus where to run and what to write (docs/batch.md)."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from imucal.commands.common import console, err_console
from imucal.errors import ImucalError

batch_app = typer.Typer(
    name="batch", no_args_is_help=True, add_completion=False,
    help="Run calibrate, drift, fuse, tempcal or report over many recordings (globs and folders "
    "expand) on a local Dask cluster or an existing Dask scheduler; one table (or --json "
    "document, -o summary.csv / summary.html) with the outliers across boards flagged.")

Sessions = Annotated[list[str], typer.Argument(  # str: Typer would turn "" into "."
    help="Sessions, flight logs, CSVs, folders (searched recursively) or globs (quoted).",
    show_default=False)]
Workers = Annotated[int | None, typer.Option(
    "--workers", help="Local Dask worker processes (default: one per core; 0: run serially in "
    "this process).", rich_help_panel="Batch", show_default=False)]
Scheduler = Annotated[str | None, typer.Option(
    "--scheduler", help="An existing Dask scheduler, e.g. tcp://host:8786 (`dask scheduler` + "
    "`dask worker`; docs/batch.md).", rich_help_panel="Batch", show_default=False)]
SummaryOut = Annotated[Path | None, typer.Option(
    "-o", "--output", help="Write the summary: summary.csv (one row per file) or summary.html "
    "(distributions across boards, outliers named).", rich_help_panel="Batch",
    show_default=False)]
BatchJson = Annotated[bool, typer.Option(
    "--json", help="Print one JSON document {results: [...], failed: N, ...} on stdout.",
    rich_help_panel="Batch")]
ReportDir = Annotated[Path, typer.Option(
    "--report-dir", help="report: the folder for each file's own report (NAME.html and "
    "NAME.summary.csv).", rich_help_panel="Batch")]

BatchForce = Annotated[bool, typer.Option(
    "--force", help="Replace an existing -o (and, for report, a --report-dir file) that imucal "
    "did not write (a recording is never replaced).", rich_help_panel="Batch")]

_BATCH_PARAMS = ("sessions", "workers", "scheduler", "summary_output", "batch_json",
                 "report_dir", "force")


def _batch_command(command: str):
    """The batch subcommand for ``command``: its options are the single-file command's."""
    from imucal.batch.tasks import PER_FILE_OUTPUTS, command_function

    single = command_function(command)
    sig = inspect.signature(single, eval_str=True)
    skip = {"session", "json_out", "force", *PER_FILE_OUTPUTS[command]}
    kw = inspect.Parameter.KEYWORD_ONLY
    params = [inspect.Parameter("sessions", kw, annotation=Sessions)]
    params += [p.replace(kind=kw) for name, p in sig.parameters.items() if name not in skip]
    params += [inspect.Parameter("workers", kw, annotation=Workers, default=None),
               inspect.Parameter("scheduler", kw, annotation=Scheduler, default=None),
               inspect.Parameter("summary_output", kw, annotation=SummaryOut, default=None),
               inspect.Parameter("batch_json", kw, annotation=BatchJson, default=False),
               inspect.Parameter("force", kw, annotation=BatchForce, default=False)]
    if command == "report":
        params.append(inspect.Parameter("report_dir", kw, annotation=ReportDir,
                                        default=Path("reports")))

    def run(**kwargs: Any) -> None:
        batch = {k: kwargs.pop(k) for k in _BATCH_PARAMS if k in kwargs}
        _run(command, kwargs, **batch)

    run.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    first = " ".join(inspect.cleandoc(single.__doc__ or "").split("\n\n")[0].split())
    run.__doc__ = (f"`imucal {command}` on every file: {first}\n\nOne Dask task per file; "
                   "each row is exactly what the single-file command prints with --json. Exit "
                   "code 1 when any file failed.")
    run.__name__ = f"batch_{command}"
    return run


def _run(command: str, options: dict[str, Any], sessions: list[str], workers: int | None,
         scheduler: str | None, summary_output: Path | None, batch_json: bool,
         report_dir: Path | None = None, force: bool = False) -> None:
    from imucal.batch.runner import (
        BatchSettings,
        expand_inputs,
        report_paths,
        report_summary_path,
    )
    from imucal.batch.summary import summarise
    from imucal.io.output import (
        BATCH_SUMMARY,
        HTML_REPORT,
        REPORT_SUMMARY,
        check_output_folders,
        check_outputs,
        same_file,
    )

    settings = BatchSettings(workers=workers, scheduler_address=scheduler)
    if summary_output is not None and summary_output.suffix.lower() not in (".csv", ".html",
                                                                            ".htm"):
        raise ImucalError("-o must end in .csv or .html")
    skipped: list[tuple[Path, str]] = []  # a folder's own earlier outputs (T12-5)
    files = expand_inputs(sessions, skipped)
    summary_kind = BATCH_SUMMARY if summary_output is not None and \
        summary_output.suffix.lower() == ".csv" else HTML_REPORT
    ref = options.get("reference")
    if ref is not None and str(ref) != "log" and len(files) > 1:  # session 9 T9-16
        raise ImucalError(f"--reference {ref} is one recording's reference, and batch gives its "
                          f"options to every file ({len(files)} here): score each file alone "
                          f"(`imucal {command} FILE --reference {ref}`), or give --reference log "
                          "(each flight log's own attitude)")
    inputs = [*files, *(v for v in options.values() if isinstance(v, Path))]
    reports = None
    if command == "report":
        assert report_dir is not None
        reports = report_paths(files, report_dir)
        # every file this run writes: -o and, per board, NAME.html and its NAME.summary.csv
        # (T12-18: -o REPORT_DIR/NAME.summary.csv had replaced that board's own summary)
        per_board = {q: kind for p in reports
                     for q, kind in ((p, HTML_REPORT), (report_summary_path(p), REPORT_SUMMARY))}
        check_outputs({"-o": summary_output, **{f"--report-dir {p.name}": p for p in per_board}},
                      inputs, folders=False, force=force,
                      writes={"-o": summary_kind, **{f"--report-dir {p.name}": kind
                                                     for p, kind in per_board.items()}})
        # the report folder is made below
        # an -o inside --report-dir (docs/batch.md: -o reports/index.html) is in the folder
        # about to be made: only --report-dir's own folder must exist
        inside = summary_output is not None and same_file(summary_output.parent, report_dir)
        check_output_folders({"-o": None if inside else summary_output,
                              "--report-dir": report_dir})
        report_dir.mkdir(exist_ok=True)  # the folder itself, inside one that exists
        options = {**options, "force": force}  # each file's report and its summary CSV
    else:
        check_outputs({"-o": summary_output}, inputs, force=force,
                      writes={"-o": summary_kind})
    notes = [skipped_note(skipped)] if skipped else []
    if notes and not batch_json:
        err_console.print(f"note: {escape(notes[0])}", soft_wrap=True)
    doc = _with_progress(command, files, options, settings, reports, quiet=batch_json)
    doc.update(summarise(command, doc["results"]))
    doc["skipped"] = [{"file": str(p), "kind": why} for p, why in skipped]
    doc["notes"] = notes
    if summary_output is not None:
        _write_summary(summary_output, command, doc)
    if batch_json:
        from imucal.commands.common import print_json

        print_json(doc)
    else:
        _print(command, doc)
        if summary_output is not None:
            console.print(f"[green]wrote[/] {escape(str(summary_output))}")
    if doc["failed"]:
        raise typer.Exit(1)


def skipped_note(skipped: list[tuple[Path, str]]) -> str:
    """The note naming the files a folder's expansion left out (not recordings imucal reads:
    its own outputs), grouped by what they are."""
    kinds: dict[str, list[str]] = {}
    for p, why in skipped:
        kinds.setdefault(why, []).append(str(p))
    parts = [f"{why}: {', '.join(names[:3])}" + (f" and {len(names) - 3} more"
                                                  if len(names) > 3 else "")
             for why, names in kinds.items()]
    return (f"skipped {len(skipped)} file(s) of the folders that imucal wrote and are not "
            f"recordings ({'; '.join(parts)}); name a file to take it anyway")


def _with_progress(command: str, files: list[Path], options: dict[str, Any], settings,
                   reports, quiet: bool) -> dict[str, Any]:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from imucal.batch.runner import run_batch

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=err_console, disable=quiet,
                  transient=False) as prog:
        task = prog.add_task(f"batch {command}", total=len(files))

        def done(row: dict[str, Any]) -> None:
            prog.advance(task)
            if not row["ok"]:
                prog.console.print(f"[red]failed:[/] {escape(_failure(row))}", soft_wrap=True)

        return run_batch(command, files, options, settings, reports, done)


def _named(file: str, warning: str) -> str:
    """A file's warning with the file's name in front, unless it names it already."""
    name = Path(file).name
    return warning if warning.startswith((f"{file}:", f"{name}:")) else f"{name}: {warning}"


def _failure(row: dict[str, Any]) -> str:
    from imucal.batch.summary import failure_text

    return failure_text(row)


def _write_summary(path: Path, command: str, doc: dict[str, Any]) -> None:
    from imucal.batch.summary import write_summary_csv
    from imucal.io.output import atomic_output

    with atomic_output(path) as tmp:
        if path.suffix.lower() == ".csv":
            write_summary_csv(tmp, doc)
        else:
            from imucal.report.batch_report import write_batch_html

            write_batch_html(tmp, command, doc, base=path.parent)


def _print(command: str, doc: dict[str, Any]) -> None:
    from imucal.batch.summary import display_columns, display_groups, format_z, row_warnings, with_values

    cols = with_values(display_columns(command, doc), doc)  # no column of "—" only
    title = (f"batch {command}: {len(doc['results'])} files, {len(doc['boards'])} boards, "
             f"{doc['failed']} failed")
    t, _least = _table(title, doc, [[c] for c in cols])
    natural = console.measure(t, options=console.options.update_width(1 << 16)).maximum
    if natural > console.width:
        # too wide for the terminal: each x/y/z triple in one cell, an axis a line, and the
        # names folded, so every number stays whole; the last columns go if that is not
        # enough (every parameter at full precision: --json, -o summary.csv)
        groups = display_groups(cols)
        shown = len(groups)
        t, least = _table(title, doc, groups)
        while shown > 1 and least > console.width:
            shown -= 1
            t, least = _table(title, doc, groups[:shown])
        left = sum(len(g) for g in groups[shown:])
        t.caption = ("x / y / z one per line (a narrow terminal)"
                     + (f"; {left} more column{'s' if left > 1 else ''} and" if left else
                        ";") + " every parameter at full precision: --json or -o summary.csv")
        t.caption_justify = "left"
    console.print(t)
    for row in doc["results"]:
        if not row["ok"]:
            console.print(f"  [red]failed:[/] {escape(_failure(row))}", soft_wrap=True)
        else:
            for w in row_warnings(row):
                console.print(f"  [yellow]warning:[/] {escape(_named(row['file'], w))}",
                              soft_wrap=True)
    for o in doc["outliers"]:
        console.print(f"  [bold red]outlier:[/] {escape(o['board'])} {escape(o['parameter'])} = "
                      f"{o['value']:.6g} (median of the boards {o['median']:.6g}, robust z "
                      f"{format_z(o['robust_z'], o.get('z_from'))})")
    if not doc["outliers"] and len(doc["boards"]) >= 3:
        console.print("  no outliers across the boards (robust z within ±3.5)")


_NAME_MIN = 8
"""The narrowest the board and file columns fold to."""
_NUMBER_MIN = 8
"""A column of numbers in the narrow table is as wide as its widest number, at least this."""
_WARNINGS_WIDTH = 5
"""The column counting each file's warnings."""


def shown_names(files: list[str]) -> dict[str, str]:
    """Each file as the table's file column shows it: its name, or as many of its path's last
    parts as tell it from the others (fleet/a/flight.mcap and fleet/b/flight.mcap show as
    a/flight.mcap and b/flight.mcap, not flight.mcap twice)."""
    parts = {f: Path(f).parts or (f,) for f in files}
    k = dict.fromkeys(files, 1)
    while True:
        shown = {f: str(Path(*parts[f][-k[f]:])) for f in files}
        seen: dict[str, list[str]] = {}
        for f in dict.fromkeys(files):
            seen.setdefault(shown[f], []).append(f)
        grow = [f for same in seen.values() if len(same) > 1 for f in same
                if k[f] < len(parts[f])]
        if not grow:
            return shown
        for f in grow:
            k[f] += 1


def _table(title: str, doc: dict[str, Any], groups: list[list[tuple[str, str, float, str]]]
           ) -> tuple[Table, int]:
    """The summary table, a column per group of display columns (one, or an x/y/z triple shown
    one axis a line), and the least width it fits in with every number whole."""
    from rich.text import Text

    from imucal.batch.summary import row_warnings

    flagged = {(o["board"], o["parameter"]) for o in doc["outliers"]}
    shown = shown_names([str(r["file"]) for r in doc["results"]])
    rows = []
    for row in doc["results"]:
        board = row["batch"]["board"]["id"]
        warned = str(len(row_warnings(row)) or "")
        if not row["ok"]:
            rows.append([escape(board), escape(shown[str(row["file"])]), warned,
                         "[red]failed[/]", *[""] * (len(groups) - 1)])
            continue
        cells = []
        for group in groups:
            lines = []
            for _label, key, scale, fmt in group:
                v = doc["values"].get(row["file"], {}).get(key)
                off = 1.0 if "_scale_" in key else 0.0  # scale factors shown as errors, %
                cell = "—" if v is None else fmt % ((v - off) * scale)
                lines.append(f"[bold red]{cell} ![/]" if (board, key) in flagged else cell)
            cells.append("\n".join(lines))
        rows.append([escape(board), escape(shown[str(row["file"])]), warned, *cells])
    t = Table(title=title, title_justify="left")
    t.add_column("board", overflow="fold", min_width=_NAME_MIN)
    t.add_column("file", overflow="fold", min_width=_NAME_MIN)
    t.add_column("warn-\nings", justify="right", width=_WARNINGS_WIDTH)  # how many; the text:
    # below the table, --json's batch.warnings, the summary's warnings column
    least = 1 + 2 * (_NAME_MIN + 3) + _WARNINGS_WIDTH + 3  # a column: its text, 2 of
    # padding, 1 of border
    for k, group in enumerate(groups):
        label = group[0][0]
        if len(group) > 1:
            label = (label[:-2] if label.endswith((".x", "_x")) else
                     label.replace(" x ", " ", 1)) + " x/y/z"
        widest = max([_NUMBER_MIN] + [Text.from_markup(line).cell_len for r in rows
                                      for line in r[3 + k].split("\n")])
        t.add_column(label, justify="right", width=widest,  # numbers never cut; the name
                     overflow="fold")  # folds
        least += widest + 3
    for r in rows:
        t.add_row(*r)
    return t, least


def register(app) -> None:
    for command in ("calibrate", "drift", "fuse", "tempcal", "report"):
        batch_app.command(command)(_batch_command(command))
    app.add_typer(batch_app, name="batch")

