"""The batch summary page (`imucal batch … -o summary.html`): per-parameter distributions across
boards as inline SVG, the outliers named, every file's row, and links to each board's own report
when `batch report` wrote them. Renders only: the numbers come from imucal/batch/summary.py."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from imucal.batch.summary import failure_text, format_z, row_warnings
from imucal.report.html_report import Report, Section, esc
from imucal.report.plots import _plt, to_svg


def distribution(name: str, unit: str, boards: list[str], values: list[float],
                 median: float | None, scale: float | None, flagged: set[str],
                 z_limit: float) -> str:
    """One parameter across boards: a dot per board (outliers red and named), the median and
    the band of robust |z| ≤ ``z_limit`` (``scale``: z = (x − median)/scale; None: no band)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 1.9))
    x = np.asarray(values, float)
    rng = np.random.default_rng(0)  # a fixed jitter: the page is the same for the same batch
    y = rng.uniform(-0.3, 0.3, x.size)
    bad = np.array([b in flagged for b in boards], bool)
    ax.scatter(x[~bad], y[~bad], s=18, color="#1f77b4", zorder=3)
    ax.scatter(x[bad], y[bad], s=28, color="#d62728", zorder=4)
    for xi, yi, b in zip(x[bad], y[bad], np.asarray(boards, object)[bad], strict=True):
        ax.annotate(str(b), (xi, yi), xytext=(3, 4), textcoords="offset points", fontsize=7,
                    color="#d62728")
    if median is not None:
        ax.axvline(median, color="#444", lw=1)
        if scale:
            half = z_limit * scale
            ax.axvspan(median - half, median + half, color="#2ca02c", alpha=0.12, lw=0)
    ax.set_ylim(-1, 1)
    ax.set_yticks([])
    ax.set_title(f"{name}" + (f", {unit}" if unit else ""), fontsize=9)
    return to_svg(fig)


def build(command: str, doc: dict[str, Any], base: Path | None = None) -> Report:
    """The page for a batch document (runner + summary); links relative to ``base``."""
    n = len(doc["results"])
    rep = Report(f"imucal batch {command}: {n} files, {len(doc['boards'])} boards",
                 f"{doc['failed']} failed; outliers: {doc['outlier_rule']}")
    flagged: dict[str, set[str]] = {}
    for o in doc["outliers"]:
        flagged.setdefault(o["parameter"], set()).add(o["board"])
    s = rep.add(Section("outliers", "Outliers"))
    if doc["outliers"]:
        s.table(["board", "parameter", "value", "median of boards", "MAD", "robust z"],
                [[o["board"], o["parameter"], f"{o['value']:.6g}", f"{o['median']:.6g}",
                  f"{o['mad']:.3g}", format_z(o["robust_z"], o.get("z_from"))] for o in doc["outliers"]])
    else:
        s.text("No board is an outlier." if len(doc["boards"]) >= 3 else
               "Fewer than three boards: no outliers are judged.")
    s = rep.add(Section("distributions", "Distributions across boards"))
    s.text("Each dot is a board (the median of its sessions); the line is the median of the "
           "boards, the green band robust |z| ≤ 3.5.", "note")
    svgs = []
    for name, unit in doc["parameters"].items():
        have = [(b["board"], b["values"][name]) for b in doc["boards"] if name in b["values"]]
        if not have:
            continue
        st = doc["statistics"].get(name, {})
        svgs.append(distribution(name, unit, [b for b, _ in have], [v for _, v in have],
                                 st.get("median"), st.get("z_scale"), flagged.get(name, set()),
                                 3.5))
    if svgs:
        s.plots(svgs)
    s = rep.add(Section("files", "Files"))
    names = list(doc["parameters"])[:12]
    rows = []
    for r in doc["results"]:
        board = r["batch"]["board"]["id"]
        vals = doc["values"].get(r["file"], {})
        # a failed row's status carries its warnings already (failure_text)
        warned = "; ".join(row_warnings(r)) if r["ok"] else ""
        rows.append([r["file"], board, "ok" if r["ok"] else f"failed: {failure_text(r)}",
                     *[f"{vals[k]:.6g}" if k in vals else "" for k in names], warned])
    s.table(["file", "board", "status", *names, "warnings"], rows)
    reports = [(r["batch"]["board"]["id"], r["file"], r["report"]) for r in doc["results"]
               if r["ok"] and r.get("report")]
    if reports:
        s = rep.add(Section("reports", "Each board's report"))
        items = "".join(
            f'<li>{esc(b)}: <a href="{esc(_rel(p, base))}">{esc(Path(f).name)}</a></li>'
            for b, f, p in reports)
        s.body.append(f"<ul>{items}</ul>")
    return rep


def _rel(path: str, base: Path | None) -> str:
    if base is None:
        return Path(path).as_posix()
    return Path(os.path.relpath(os.path.abspath(path), os.path.abspath(base))).as_posix()


def write_batch_html(path: str | Path, command: str, doc: dict[str, Any],
                     base: Path | None = None) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(build(command, doc, base).render())
