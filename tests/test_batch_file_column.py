"""The batch table's file column tells files of one name apart: fleet/a/flight.mcap and
fleet/b/flight.mcap showed as flight.mcap twice (session 10, T10-6 c; docs/batch.md)."""

from __future__ import annotations

import io

from rich.console import Console

from imucal.commands.batch import _table, shown_names


def test_files_of_one_name_show_the_parts_that_tell_them_apart():
    assert shown_names(["fleet/a/flight.mcap", "fleet/b/flight.mcap", "fleet/c/other.mcap"]) \
        == {"fleet/a/flight.mcap": "a/flight.mcap", "fleet/b/flight.mcap": "b/flight.mcap",
            "fleet/c/other.mcap": "other.mcap"}
    assert shown_names(["/r/a/x/f.mcap", "/r/b/x/f.mcap"]) == {
        "/r/a/x/f.mcap": "a/x/f.mcap", "/r/b/x/f.mcap": "b/x/f.mcap"}
    assert shown_names(["f.mcap", "./f.mcap"]) == {"f.mcap": "f.mcap", "./f.mcap": "f.mcap"}


def test_the_table_rows_can_be_told_apart():
    files = ["fleet/a/flight.mcap", "fleet/b/flight.mcap"]
    doc = {"outliers": [], "values": {f: {"v": 1.0} for f in files},
           "results": [{"file": f, "ok": True, "error": None,
                        "batch": {"board": {"id": f"file:{i}"}, "warnings": []}}
                       for i, f in enumerate(files)]}
    t, _ = _table("t", doc, [[("v", "v", 1.0, "%.1f")]])
    out = io.StringIO()
    Console(file=out, width=120).print(t)
    text = out.getvalue()
    assert "a/flight.mcap" in text and "b/flight.mcap" in text, text
