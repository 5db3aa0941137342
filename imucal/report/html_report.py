"""The HTML report: sections of headings, tables and inline SVG plots in one file that opens
offline (no scripts, fonts or images fetched). User-supplied text is escaped."""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from datetime import datetime, timezone

from imucal import __version__

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:0;color:#222;
background:#fafafa}
main{max-width:1100px;margin:0 auto;padding:16px 24px 48px;background:#fff}
h1{font-size:1.5em;margin:.4em 0}h2{font-size:1.2em;margin:1.6em 0 .4em;border-bottom:1px solid
#ddd;padding-bottom:.2em}h3{font-size:1em;margin:1em 0 .3em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:.9em}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:right}th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
.plot svg{max-width:100%;height:auto}.note{color:#666;font-size:.85em}
.row{display:flex;flex-wrap:wrap;gap:12px}.row>div{flex:1 1 480px}
nav a{margin-right:12px;font-size:.9em}
@media print{body{background:#fff}main{max-width:none;padding:0}nav{display:none}
section{break-inside:avoid-page}}
"""


def esc(text) -> str:
    return html.escape(str(text), quote=True)


@dataclass
class Section:
    id: str
    title: str
    body: list[str] = field(default_factory=list)

    def text(self, s: str, cls: str = "") -> Section:
        self.body.append(f'<p class="{cls}">{esc(s)}</p>' if cls else f"<p>{esc(s)}</p>")
        return self

    def heading(self, s: str) -> Section:
        self.body.append(f"<h3>{esc(s)}</h3>")
        return self

    def table(self, header: list[str], rows: list[list]) -> Section:
        h = "".join(f"<th>{esc(c)}</th>" for c in header)
        r = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>"
                    for row in rows)
        self.body.append(f"<table><thead><tr>{h}</tr></thead><tbody>{r}</tbody></table>")
        return self

    def plot(self, svg: str, caption: str = "") -> Section:
        cap = f'<p class="note">{esc(caption)}</p>' if caption else ""
        self.body.append(f'<div class="plot">{svg}{cap}</div>')
        return self

    def plots(self, svgs: list[str]) -> Section:
        self.body.append('<div class="row">' + "".join(
            f'<div class="plot">{s}</div>' for s in svgs) + "</div>")
        return self


@dataclass
class Report:
    title: str
    subtitle: str = ""
    sections: list[Section] = field(default_factory=list)

    def add(self, section: Section) -> Section:
        self.sections.append(section)
        return section

    def render(self) -> str:
        nav = " ".join(f'<a href="#{esc(s.id)}">{esc(s.title)}</a>' for s in self.sections)
        body = "\n".join(
            f'<section id="{esc(s.id)}"><h2>{esc(s.title)}</h2>{"".join(s.body)}</section>'
            for s in self.sections)
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "style-src 'unsafe-inline'; img-src data:\">"
            f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body><main>"
            f"<h1>{esc(self.title)}</h1><p class=\"note\">{esc(self.subtitle)} — imucal "
            f"{esc(__version__)}, {stamp}</p><nav>{nav}</nav>{body}</main></body></html>\n"
        )
