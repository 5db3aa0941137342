"""ASCII fallbacks for the console text: what imucal prints for a character the console's
encoding cannot hold (an ISO-8859-1 locale, ``PYTHONIOENCODING=cp1252``), so a run that worked
ends as one (docs/conventions.md §3). The commands' Rich consoles substitute them before laying
a table out (imucal/commands/common.py), the streams' error handler for anything else
(imucal/cli.py). Files imucal writes are UTF-8 regardless of the locale."""

from __future__ import annotations

FALLBACKS: dict[str, str] = {
    "\u221a": "sqrt ", "\u2212": "-", "\u2026": "...", "\u00b2": "^2", "\u00b3": "^3",
    "\u00b0": " deg", "\u00b1": "+/-", "\u00b7": "*", "\u00d7": "x", "\u2192": "->",
    "\u2190": "<-", "\u2194": "<->", "\u2013": "-", "\u2014": "-", "\u2018": "'",
    "\u2019": "'", "\u201c": '"', "\u201d": '"', "\u2264": "<=", "\u2265": ">=",
    "\u2248": "~", "\u2260": "!=", "\u221e": "inf", "\u2080": "0", "\u2081": "1",
    "\u2082": "2", "\u2083": "3", "\u207b": "-", "\u00b9": "^1", "\u2070": "^0",
    "\u2074": "^4", "\u2075": "^5", "\u2076": "^6", "\u03b1": "alpha", "\u03b2": "beta",
    "\u03b3": "gamma", "\u03b4": "delta", "\u0394": "Delta", "\u03b5": "eps",
    "\u03b8": "theta", "\u03bb": "lambda", "\u03bc": "u", "\u00b5": "u", "\u03c0": "pi",
    "\u03c3": "sigma", "\u03a3": "Sigma", "\u03c4": "tau", "\u03c6": "phi", "\u03c8": "psi",
    "\u03c9": "omega", "\u2713": "ok", "\u2717": "x", "\u2500": "-",
    "\u2502": "|", "\u00e9": "e",
}
"""Per character: a Latin-1 or cp1252 console reads "m/s^2/sqrt Hz" for "m/s²/√Hz"."""


def degrade(text: str, encoding: str) -> str:
    """``text`` with each character ``encoding`` cannot hold replaced by its fallback ("?" for
    one without); unchanged when the encoding holds it all (UTF-8 always does)."""
    try:
        text.encode(encoding)
        return text
    except UnicodeEncodeError:
        pass
    except LookupError:
        return text
    out = []
    for ch in text:
        try:
            ch.encode(encoding)
            out.append(ch)
        except UnicodeEncodeError:
            out.append(FALLBACKS.get(ch, "?"))
    return "".join(out)
