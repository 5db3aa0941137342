"""`imucal info`: what a recording holds."""

from __future__ import annotations

from rich.markup import escape
from rich.table import Table

from imucal.commands.common import (
    ACCEL_RANGE,
    ACCEL_UNIT,
    GYRO_RANGE,
    GYRO_UNIT,
    AccelRange,
    AccelUnit,
    GyroRange,
    GyroUnit,
    ImuInstance,
    InputPath,
    JsonFlag,
    LogTopic,
    console,
    print_json,
    warn,
)


def info_cmd(
    session: InputPath,
    json_out: JsonFlag = False,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
) -> None:
    """Summarise a session, flight log or CSV: samples, rate, gaps, configuration, truth.

    Shows the sample count, duration and measured rate, the dropped samples and where the gaps
    are, the sensor configuration, channels, ground truth, and whether the file was cut short."""
    from imucal.analysis.info import describe
    from imucal.io.imu_csv import CsvUnits
    from imucal.logs.common import SourceSelection

    info = describe(session, CsvUnits(accel_unit, gyro_unit, accel_range, gyro_range),
                    SourceSelection(imu=imu, topic=topic))
    if info.get("log") is not None:
        for note in info["log"]["warnings"]:
            warn(f"{session.name}: {note}")
    elif info.get("format") == "contract CSV":
        for note in info["warnings"]:  # a CSV cut short (already prefixed with its name)
            warn(note)
    elif info.get("truncated"):
        from imucal.session.reader import damage_message

        warn(damage_message(session.name, info["truncation"], info["samples"],
                            info["recovered_bytes"], info["file_bytes"],
                            info.get("lost_messages")))
    if info.get("clipping_warning"):
        warn(info["clipping_warning"])
    if info.get("log") is None:
        for note in info.get("notes") or []:  # a session's damaged metadata values
            warn(f"{session.name}: {note}")
    if json_out:
        print_json(info)
        return
    t = Table(title=escape(session.name), show_header=False, title_justify="left")
    t.add_column(style="bold")
    t.add_column()
    rate = f"{info['rate_hz']:.3f} Hz" if info["rate_hz"] else "-"
    if info.get("nominal_rate_hz"):
        rate += f" (nominal {info['nominal_rate_hz']:g} Hz)"
    rows = [
        ("format", info["format"]),
        ("source", info["source"]),
        ("samples", f"{info['samples']:,}"),
        ("duration", f"{info['duration_s']:.3f} s"),
        ("rate", rate),
        ("dropped", f"{info['dropped']} samples in {info['gap_count']} gap(s)"),
    ]
    if info.get("lost_before"):
        rows.append(("", f"  before the first sample: {info['lost_before']} lost"))
    for g in info["gaps"][:5]:
        rows.append(("", f"  at t = {g['t']:.3f} s (sample {g['index']}): {g['missing']} lost"))
    if info.get("lost_after"):
        rows.append(("", f"  after the last sample: {info['lost_after']} lost"))
    if info.get("restart_count"):
        k = info["restart_count"]
        rows.append(("restarts", f"the device restarted {'once' if k == 1 else f'{k} times'}: "
                     "each a segment boundary, timed on from the host's clock"))
        for r in info["restarts"][:5]:
            rows.append(("", f"  at t = {r['t']:.3f} s (sample {r['index']}), "
                         f"{r['gap_s']:.3f} s after the sample before"))
    if info.get("temperature_c"):
        tc = info["temperature_c"]
        rows.append(("temperature", f"{tc['min']:.2f} … {tc['max']:.2f} °C"))
    if info["saturated_samples"]:
        rows.append(("saturated", f"{info['saturated_samples']} samples at a range limit"))
    if info.get("repeated_samples"):
        rows.append(("repeated", f"{info['repeated_samples']:,} samples repeat the one before "
                                 "on all six axes (quantised noise gives "
                                 f"{info['repeated_samples_expected']:,.0f})"))
    if info.get("possibly_clipped"):
        rows.append(("clipping", "may have clipped before the low-pass (see the warning)"))
    cfg = info.get("config")
    if cfg:
        rows += [
            ("ranges", f"±{cfg['accel_range_g']} g, ±{cfg['gyro_range_dps']} deg/s"),
            ("DLPF / divider", f"DLPF_CFG {_known(cfg['dlpf_cfg'])}, "
             f"SMPLRT_DIV {_known(cfg['smplrt_div'])}"),
            ("device", f"{cfg['device']} at I2C {hex(cfg['i2c_address'])}"),
            ("firmware", cfg["firmware_version"] or "-"),
            ("host / start", f"{cfg['host'] or '-'} / {cfg['start_time'] or '-'}"),
        ]
    if info["channels"]:
        rows.append(("channels", ", ".join(
            f"{c['topic']} ({c['messages']:,} messages, {c['samples']:,} samples)"
            if "samples" in c else f"{c['topic']} ({c['messages']})"
            for c in info["channels"])))
    rows.append(("ground truth", "yes" if info["has_truth"] else "no"))
    rows.append(("pose annotations", str(info["poses"])))
    imported = info.get("imported")
    if imported:
        rows.append(("imported from", f"{imported.get('file', '')} ({imported.get('source', '')})"))
        rows.append(("frame", imported.get("frame", "")))
        rows.append(("quantisation", imported.get("quantisation", "")))
    log = info.get("log")
    if log is not None:
        rows.insert(2, ("frame", log["frame"]))
        rows.insert(3, ("time base", f"{log['time_base']}; t = 0 at {log['t0_log_s']:.6f} s"))
        if info.get("mean_rate_hz"):
            rows.append(("mean rate", f"{info['mean_rate_hz']:.3f} Hz (samples / duration)"))
        rows.append(("attitude", log["attitude"] or "none in the log"))
        if "log_duration_s" in log["metadata"]:
            rows.append(("log length", f"{float(log['metadata']['log_duration_s']):.1f} s"))
        for key in ("sys_name", "ver_hw", "ver_sw", "firmware", "messages"):
            if key in log["metadata"]:
                rows.append((key, log["metadata"][key]))
        rows += [("note", n) for n in log["notes"]]
    if info["format"].startswith("imucal"):
        state = "truncated" if info["truncated"] else "complete"
        layout = " (block layout)" if info.get("layout") == "blocks" else ""
        rows.append(("file", f"{info['file_bytes']:,} bytes{layout}, "
                     f"{info['compression'] or 'no'} compression, {state}"))
        repaired = info.get("repaired")
        if repaired:
            rows.append(("repaired", f"from {repaired.get('file', '?')}: "
                         f"{repaired.get('problem', '')}; {repaired.get('dropped', '?')} "
                         "samples missing"))
        if info.get("lost_messages"):
            from imucal.session.reader import describe_lost

            rows.append(("lost to damage", describe_lost(info["lost_messages"])
                         + (" (before the repair)" if repaired and not info["truncated"]
                            else "")))
        if info.get("source") == "serial-text":
            rows.append(("verified", "no: text lines carry no CRC; only their form and range "
                         "were checked"))
    rows += [("note", n) for n in info.get("csv_notes") or []]  # a CSV's (FRD, sparse temp)
    for k, v in rows:  # every value as text: paths and metadata are never markup
        t.add_row(k, escape(str(v)), style="red" if k == "file" and info["truncated"] else None)
    console.print(t)
    if log is not None:
        _print_sources(log)


def _known(setting: int) -> str:
    """A register setting, or "unknown" (-1: an imported log's, a damaged record's)."""
    return "unknown" if setting < 0 else str(setting)


SOURCE_COLUMNS = ("topic", "instance", "samples", "rate, Hz", "duration, s", "gaps",
                  "temperature", "device")
DROPPED_FIRST = ("duration, s", "temperature", "device", "gaps")
"""The sources table's columns left out, in this order, while it is wider than the terminal:
the topic (what --topic takes) and the values --imu and the choice between sources need are
never cut (session 5, N5: at 80 columns the topic read "sensor…")."""


def _source_rows(log: dict) -> list[dict]:
    """The sources table's cells, a dict (column → text) per source."""
    chosen = log["source"]
    rows = []
    for s in log["sources"]:
        mark = " ◀" if s == chosen else ""
        rows.append(dict(zip(SOURCE_COLUMNS, (
            "+".join(s["names"]) + mark, "-" if s["instance"] is None else str(s["instance"]),
            str(s["samples"]), "-" if s["rate_hz"] is None else f"{s['rate_hz']:.1f}",
            f"{s['duration_s']:.2f}", str(s["gaps"]), "yes" if s["temperature"] else "no",
            s["device_id"] or "-"), strict=True)))
    return rows


def _print_sources(log: dict) -> None:
    rows = _source_rows(log)
    columns = list(SOURCE_COLUMNS)
    for col in DROPPED_FIRST:
        if _drawn_width(columns, rows) <= console.width:
            break
        columns.remove(col)
    # narrower still: the other columns fold, the topic not
    console.print(_sources_table(columns, rows, fold=_drawn_width(columns, rows) > console.width))
    if len(columns) < len(SOURCE_COLUMNS):
        left = [c for c in SOURCE_COLUMNS if c not in columns]
        console.print(f"(left out at this width: {'; '.join(left)}; `--json` has them)",
                      soft_wrap=False)


def _drawn_width(columns: list[str], rows: list[dict]) -> int:
    """The width :func:`_sources_table` of whole cells draws at, counted: each column as wide
    as its widest value or header (in terminal cells; ``min_width`` counts characters), a
    space either side, and the box's n + 1 lines. :func:`_narrowest` of the drawn table gives
    the same (tests/test_info_table.py), at ≈ 6 ms a drawing, four of them in an ``info`` of a
    flight log (issue 19 item 3: info ≤ 0.4 s)."""
    from rich.cells import cell_len

    return sum(max(max(len(v), cell_len(v)) for v in [c, *(r[c] for r in rows)]) + 3
               for c in columns) + 1


def _narrowest(t: Table) -> int:
    """The width of a table of whole (no_wrap) cells: its longest line drawn without a width
    limit (Rich's measurement undercounts what it then draws)."""
    import io

    from rich.console import Console

    drawn = io.StringIO()
    Console(file=drawn, width=1 << 16, color_system=None).print(t, crop=False)
    return max(map(len, drawn.getvalue().splitlines()), default=0)


def _sources_table(columns: list[str], rows: list[dict], fold: bool = False) -> Table:
    """The IMU sources, the columns given: no value or header cut or folded (no_wrap; each
    column as wide as its widest); ``fold``: the columns but the topic folded, never cut."""
    t = Table(title="IMU sources (--topic / --imu select one; ◀ read)", title_justify="left")
    for col in columns:
        whole = col == "topic" or not fold
        t.add_column(col, justify="left" if col in ("topic", "device") else "right",
                     no_wrap=whole, overflow="fold",
                     min_width=max([len(r[col]) for r in rows] + [len(col)]) if whole else 1)
    for r in rows:
        t.add_row(*(escape(r[c]) for c in columns))
    return t


def register(app) -> None:
    app.command("info")(info_cmd)
