"""The batch summary: key numbers of every file, grouped by board, and the outliers across boards.

A board's value of a parameter is the median over its sessions. Across boards, a value is an
outlier when its robust z-score ``0.6745·(x − median)/MAD`` exceeds :data:`OUTLIER_Z` in
magnitude (Iglewicz & Hoaglin's modified z-score; MAD: the median absolute deviation from the
median), judged only with at least :data:`MIN_BOARDS` boards. Median and MAD are not pulled by the
outliers themselves, as a mean and standard deviation would be. When at least half the boards
share one value the MAD is 0; then the score is Iglewicz & Hoaglin's fallback
``(x − median)/(1.253314·MeanAD)`` (MeanAD: the mean absolute deviation from the median), and when
that is 0 too (every board the same) there is no score and no outlier (docs/batch.md).

The spread has a floor: the parameter's own 1σ where the command gives one (a calibration's
``bias_sigma``; the boards' median of it), else :data:`AGREE_REL` of the values' size — a MAD
below that is the boards agreeing to the last digits (copies of one recording, a CSV round trip)
and counts as 0, so a distance is never measured in units of rounding noise (session 7, T7-6).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

OUTLIER_Z = 3.5
MIN_BOARDS = 3
G0 = 9.80665
DEG = 180.0 / math.pi

XYZ = ("x", "y", "z")


def _axes(prefix: str, path: tuple[str, ...]) -> list[tuple[str, tuple]]:
    return [(f"{prefix}_{a}", (*path, i)) for i, a in enumerate(XYZ)]


KEY_NUMBERS: dict[str, list[tuple[str, tuple]]] = {
    "calibrate": [*_axes("accel_bias", ("accel", "bias")),
                  *_axes("accel_scale", ("accel", "scale")),
                  ("accel_residual_rms", ("accel", "residual_rms")),
                  *_axes("gyro_bias", ("gyro", "bias")),
                  *_axes("gyro_scale", ("gyro", "scale"))],
    "drift": [*_axes("accel_mean", ("accel", "mean")),
              *_axes("accel_noise_density", ("accel", "noise_density")),
              *_axes("accel_bias_instability", ("accel", "bias_instability")),
              *_axes("gyro_mean", ("gyro", "mean")),
              *_axes("gyro_noise_density", ("gyro", "noise_density")),
              *_axes("gyro_bias_instability", ("gyro", "bias_instability")),
              *_axes("accel_random_walk", ("accel", "random_walk")),
              *_axes("gyro_random_walk", ("gyro", "random_walk"))],
    "fuse": [("inclination_rmse_deg", ("inclination_rmse_deg",)),
             *_axes("gyro_bias_estimate", ("gyro_bias_estimate",)),
             *_axes("inflight_drift_mean", ("inflight_drift", "mean"))],
    "tempcal": [*_axes("accel_residual_rms", ("temperature_model", "accel", "residual_rms")),
                *_axes("accel_spread_after", ("temperature_model", "accel", "spread_after")),
                *_axes("gyro_residual_rms", ("temperature_model", "gyro", "residual_rms")),
                *_axes("gyro_spread_after", ("temperature_model", "gyro", "spread_after"))],
}
"""Per command: parameter name → where it sits in the command's JSON (SI units)."""

UNITS = {"accel_bias": "m/s²", "accel_mean": "m/s²", "accel_residual_rms": "m/s²",
         "accel_spread_after": "m/s²", "accel_noise_density": "m/s²/√Hz",
         "accel_bias_instability": "m/s²", "accel_random_walk": "m/s³/√Hz",
         "gyro_random_walk": "rad/s²/√Hz", "gyro_bias": "rad/s", "gyro_mean": "rad/s",
         "gyro_noise_density": "rad/s/√Hz", "gyro_bias_instability": "rad/s",
         "gyro_residual_rms": "rad/s", "gyro_spread_after": "rad/s",
         "gyro_bias_estimate": "rad/s", "inflight_drift_mean": "rad/s",
         "inclination_rmse_deg": "deg", "accel_scale": "", "gyro_scale": ""}

DISPLAY: dict[str, list[tuple[str, str, float, str]]] = {
    "calibrate": [("acc bias x mg", "accel_bias_x", 1e3 / G0, "%.2f"),
                  ("y", "accel_bias_y", 1e3 / G0, "%.2f"),
                  ("z", "accel_bias_z", 1e3 / G0, "%.2f"),
                  ("acc scale err x %", "accel_scale_x", 100.0, "%.3f"),
                  ("y", "accel_scale_y", 100.0, "%.3f"),
                  ("z", "accel_scale_z", 100.0, "%.3f"),
                  ("resid mm/s²", "accel_residual_rms", 1e3, "%.2f"),
                  ("gyro bias x °/s", "gyro_bias_x", DEG, "%.4f"),
                  ("y", "gyro_bias_y", DEG, "%.4f"),
                  ("z", "gyro_bias_z", DEG, "%.4f")],
    "drift": [("gyro ND x °/s/√Hz", "gyro_noise_density_x", DEG, "%.5f"),
              ("y", "gyro_noise_density_y", DEG, "%.5f"),
              ("z", "gyro_noise_density_z", DEG, "%.5f"),
              ("acc ND x µg/√Hz", "accel_noise_density_x", 1e6 / G0, "%.1f"),
              ("y", "accel_noise_density_y", 1e6 / G0, "%.1f"),
              ("z", "accel_noise_density_z", 1e6 / G0, "%.1f"),
              ("gyro mean x °/s", "gyro_mean_x", DEG, "%.4f"),
              ("y", "gyro_mean_y", DEG, "%.4f"),
              ("z", "gyro_mean_z", DEG, "%.4f")],
    "fuse": [("incl. RMSE °", "inclination_rmse_deg", 1.0, "%.3f"),
             ("gyro bias x °/s", "gyro_bias_estimate_x", DEG, "%.4f"),
             ("y", "gyro_bias_estimate_y", DEG, "%.4f"),
             ("z", "gyro_bias_estimate_z", DEG, "%.4f")],
    "tempcal": [("gyro resid x °/s", "gyro_residual_rms_x", DEG, "%.4f"),
                ("y", "gyro_residual_rms_y", DEG, "%.4f"),
                ("z", "gyro_residual_rms_z", DEG, "%.4f"),
                ("acc resid x mg", "accel_residual_rms_x", 1e3 / G0, "%.3f"),
                ("y", "accel_residual_rms_y", 1e3 / G0, "%.3f"),
                ("z", "accel_residual_rms_z", 1e3 / G0, "%.3f")],
}


def _get(obj: Any, path: tuple) -> float | None:
    for p in path:
        try:
            obj = obj[p]
        except (KeyError, IndexError, TypeError):
            return None
    return float(obj) if isinstance(obj, (int, float)) and not isinstance(obj, bool) and \
        math.isfinite(obj) else None


def key_numbers(command: str, row: dict[str, Any]) -> dict[str, float]:
    """The key numbers of one file's row (SI; missing or null terms left out)."""
    if not row.get("ok"):
        return {}
    if command == "report":  # a 1σ row is not a value: it is the value's floor (sigmas)
        return {k: float(v) for k, v in (row.get("summary") or {}).items()
                if isinstance(v, float) and math.isfinite(v) and _report_sigma_key(k) is None}
    out = {}
    skip = not_estimated(command, row)
    for name, path in KEY_NUMBERS[command]:
        v = _get(row, path)
        if v is not None and name not in skip:
            out[name] = v
    return out


def not_estimated(command: str, row: dict[str, Any]) -> set[str]:
    """The key numbers a file's JSON holds at their default rather than measured: left out of
    its values (so of the statistics and outliers), as a null term is (docs/batch.md). A gyro
    matrix that was not fitted ("bias only": no ``gyro.matrix_sigma``) is the identity, its
    scale 1.0; the accelerometer's "bias only" model (``accel.model`` 3) holds its scale at 1."""
    if command != "calibrate":
        return set()
    skip: set[str] = set()
    gyro = row.get("gyro")
    if isinstance(gyro, dict) and gyro.get("matrix_sigma") is None:
        skip.update(n for n, _ in _axes("gyro_scale", ()))
    accel = row.get("accel")
    if isinstance(accel, dict) and accel.get("model") == 3:
        skip.update(n for n, _ in _axes("accel_scale", ()))
    return skip


MAD_SCALE = 0.6745
"""z = 0.6745·(x − median)/MAD: the MAD of a normal distribution is 0.6745 σ."""
MEAN_AD_SCALE = 1.253314
"""z = (x − median)/(1.253314·MeanAD) when the MAD is 0: the mean absolute deviation of a normal
distribution is σ/1.253314 (√(2/π) σ)."""


AGREE_REL = 1e-6
"""Boards whose values spread less than this fraction of their size (the median |x|) agree
exactly: the differences are rounding (a session and its CSV export, float sums), not boards."""

SIGMA_PATHS: dict[str, list[tuple[str, tuple]]] = {
    "calibrate": [*_axes("accel_bias", ("accel", "bias_sigma")),
                  *_axes("accel_scale", ("accel", "scale_sigma")),
                  *_axes("gyro_bias", ("gyro", "bias_sigma"))],
    "fuse": _axes("gyro_bias_estimate", ("gyro_bias", "final_sigma")),
}
"""Per command: parameter → where its 1σ sits in the command's JSON (same units), when it has
one: the floor of that parameter's spread across boards."""

DRIFT_CI_TERMS = {"noise_density": "white", "random_walk": "random_walk",
                  "bias_instability": "bias_instability"}
"""drift's key numbers with a 68 % interval in its JSON (``noise_terms[axis].terms[term].ci68``):
half the interval's width is the value's 1σ (finding T12-4)."""


def _drift_sigmas(row: dict[str, Any]) -> dict[str, float]:
    out = {}
    for sensor in ("accel", "gyro"):
        for key, term in DRIFT_CI_TERMS.items():
            for i, ax in enumerate(XYZ):
                ci = _get_obj(row, (sensor, "noise_terms", i, "terms", term, "ci68"))
                if isinstance(ci, list) and len(ci) == 2 and all(
                        isinstance(v, (int, float)) and math.isfinite(v) for v in ci):
                    half = (float(ci[1]) - float(ci[0])) / 2
                    if half > 0:
                        out[f"{sensor}_{key}_{ax}"] = half
    return out


def _get_obj(obj: Any, path: tuple) -> Any:
    for p in path:
        try:
            obj = obj[p]
        except (KeyError, IndexError, TypeError):
            return None
    return obj


SIGMA_SUFFIX = "_sigma"
"""A report summary's 1σ row is its value's name with this suffix (``noise.gyro_white_sigma.x``
beside ``noise.gyro_white.x``; imucal/report/session_report.py): the value's 1σ, not a value."""


def _report_sigma_key(key: str) -> str | None:
    """The value a report summary key (``table.name[.axis]``) is the 1σ of, or None."""
    table, _, rest = key.partition(".")
    name, dot, axis = rest.partition(".")
    if not name.endswith(SIGMA_SUFFIX):
        return None
    return f"{table}.{name[:-len(SIGMA_SUFFIX)]}{dot}{axis}"


def robust_score(values: np.ndarray, sigma: float | None = None
                 ) -> tuple[float, float, float | None, np.ndarray | None, str | None]:
    """(median, MAD, scale, modified z-scores, source of the scale) of ``values``: z =
    (x − median)/scale with scale MAD/0.6745 (``"mad"``) — unless that is below the floor:
    ``sigma`` (the parameter's own 1σ; ``"sigma"``) when given, else :data:`AGREE_REL` of the
    values' size, under which the boards agree exactly and the MAD counts as 0. A MAD of 0
    falls back to 1.253314 times the mean absolute deviation from the median (``"mean_ad"``,
    Iglewicz & Hoaglin); when that is 0 (or below the floor) too, every value is the same and
    scale, z and source are None: there is no spread to measure a distance in."""
    med = float(np.median(values))
    dev = values - med
    mad = float(np.median(np.abs(dev)))
    sig = sigma if sigma is not None and math.isfinite(sigma) and sigma > 0 else 0.0
    agree = AGREE_REL * float(np.median(np.abs(values)))
    if mad / MAD_SCALE > max(sig, agree):
        scale, source = mad / MAD_SCALE, "mad"
    elif sig > agree:
        scale, source = sig, "sigma"
    else:
        mean_ad = MEAN_AD_SCALE * float(np.mean(np.abs(dev)))
        if not mean_ad > agree:
            return med, mad, None, None, None
        scale, source = mean_ad, "mean_ad"
    return med, mad, scale, dev / scale, source


def robust_z(values: np.ndarray, sigma: float | None = None
             ) -> tuple[float, float, float | None, np.ndarray | None]:
    """(median, MAD, scale, modified z-scores) of ``values`` (:func:`robust_score` without the
    scale's source)."""
    return robust_score(values, sigma)[:4]


def sigmas(command: str, row: dict[str, Any]) -> dict[str, float]:
    """The 1σ of one file's key numbers where its JSON gives one (:data:`SIGMA_PATHS`; drift:
    half the width of each noise term's 68 % interval, :data:`DRIFT_CI_TERMS`; report: its
    summary's ``_sigma`` rows, :data:`SIGMA_SUFFIX`)."""
    if not row.get("ok"):
        return {}
    if command == "drift":
        return _drift_sigmas(row)
    out = {}
    if command == "report":
        for k, v in (row.get("summary") or {}).items():
            of = _report_sigma_key(k)
            if of is not None and isinstance(v, float) and math.isfinite(v) and v > 0:
                out[of] = float(v)
        return out
    for name, path in SIGMA_PATHS.get(command, []):
        v = _get(row, path)
        if v is not None and v > 0:
            out[name] = v
    return out


def summarise(command: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``values`` (file → key numbers), ``boards`` (each board's files and median values),
    ``outliers`` (board, parameter, value, median, MAD, robust_z) and ``parameters`` (name →
    unit) for a batch's rows."""
    values = {r["file"]: key_numbers(command, r) for r in rows}
    errors = {r["file"]: sigmas(command, r) for r in rows}
    own_sigma: dict[str, dict[str, float]] = {}  # board → parameter → its 1σ (not in the JSON)
    boards: dict[str, dict[str, Any]] = {}
    for r in rows:
        b = r["batch"]["board"]
        entry = boards.setdefault(b["id"], {"board": b["id"], "source": b["source"],
                                            "files": [], "failed": 0, "values": {}})
        entry["files"].append(r["file"])
        if not r["ok"]:
            entry["failed"] += 1
    for entry in boards.values():
        per: dict[str, list[float]] = {}
        for f in entry["files"]:
            for k, v in values[f].items():
                per.setdefault(k, []).append(v)
        entry["values"] = {k: float(np.median(v)) for k, v in per.items()}
        per_sigma: dict[str, list[float]] = {}
        for f in entry["files"]:
            for k, v in errors[f].items():
                per_sigma.setdefault(k, []).append(v)
        own_sigma[entry["board"]] = {k: float(np.median(v)) for k, v in per_sigma.items()}
    names = sorted({k for b in boards.values() for k in b["values"]},
                   key=lambda k: _order(command, k))
    outliers = []
    stats = {}
    for name in names:
        have = [(b["board"], b["values"][name]) for b in boards.values() if name in b["values"]]
        if len(have) < MIN_BOARDS:
            continue
        x = np.array([v for _, v in have])
        own = [own_sigma[b][name] for b, _ in have if name in own_sigma[b]]
        med, mad, scale, z, source = robust_score(x, float(np.median(own)) if own else None)
        stats[name] = {"median": med, "mad": mad, "boards": len(have), "z_scale": scale,
                       "z_from": source}
        if z is None:
            continue  # every board the same value: no score, no outlier
        assert scale is not None
        for (board, v), zi in zip(have, z, strict=True):
            z_from = source
            own_i = own_sigma[board].get(name)
            if own_i is not None and own_i > scale:
                # a board whose own 1σ is wider than the fleet's scale is not called abnormal
                # for a distance its own estimate cannot resolve (a random walk of a short
                # recording, ci68 0 … 1.6e-5 about 3.6e-6; finding T12-4): its distance in
                # its own 1σ
                zi, z_from = (v - med) / own_i, "sigma"
            if abs(zi) > OUTLIER_Z:
                outliers.append({"board": board, "parameter": name, "value": v, "median": med,
                                 "mad": mad, "robust_z": float(zi), "z_from": z_from})
    return {"values": values, "boards": list(boards.values()), "outliers": outliers,
            "statistics": stats,
            "parameters": {n: UNITS.get(n.rsplit("_", 1)[0] if n[-2:] in ("_x", "_y", "_z")
                                        else n, "") for n in names},
            "outlier_rule": f"|0.6745·(x − median)/MAD| > {OUTLIER_Z} across ≥ {MIN_BOARDS} "
                            "boards (each board: the median of its sessions; MAD below the "
                            "parameter's 1σ: (x − median)/1σ, a board's own 1σ when wider; "
                            "MAD 0 or below "
                            f"{AGREE_REL:g} of the values: (x − median)/(1.253314·MeanAD); "
                            "all equal: no outlier)"}


def format_z(z: float | None, z_from: str | None = None) -> str:
    """A robust z as the console and HTML summaries print it (``+5.2``; "—" for none), with
    what it is measured in when that is not the MAD (``z_from``): the parameter's own 1σ, or —
    half the boards or more agreeing exactly — their mean absolute deviation."""
    if z is None or not math.isfinite(z):
        return "—"
    return f"{z:+.1f}" + Z_FROM_WORDS.get(z_from or "mad", "")


Z_FROM_WORDS = {"mad": "",
                "sigma": " in units of the parameter's own 1σ (the boards spread less)",
                "mean_ad": " from the mean absolute deviation: half the boards or more "
                           "agree exactly"}


def _order(command: str, name: str) -> tuple[int, str]:
    known = [n for n, _ in KEY_NUMBERS.get(command, [])]
    return (known.index(name), name) if name in known else (len(known), name)


def failure_text(row: dict[str, Any]) -> str:
    """A failed row as one line: the file, then its error (the line the single-file command
    prints, which often names the file already), then what the command warned before it — a
    damaged or cut-short input's warning with the fix (`imucal repair`), the reason the
    analysis found too little is often that damage."""
    file, error = str(row["file"]), str(row["error"])
    named = error.startswith((f"{file}:", f"{Path(file).name}:"))
    line = error if named else f"{file}: {error}"
    before = [w for w in row.get("batch", {}).get("warnings", []) if w and w not in error]
    if before:
        line += " — warned before it: " + "; ".join(before)
    return line


def row_warnings(row: dict[str, Any]) -> list[str]:
    """What the single-file command warned of a file (a cut-short or damaged log, the logger's
    dropped data, no rest to fit on …): its row's ``batch.warnings``."""
    return [str(w) for w in row.get("batch", {}).get("warnings", []) if w]


def display_columns(command: str, doc: dict[str, Any]) -> list[tuple[str, str, float, str]]:
    """The table's columns: (label, parameter, scale, format)."""
    if command in DISPLAY:
        return DISPLAY[command]
    names = list(doc.get("parameters", {}))
    if command == "report":  # the drift table's rows (added later, T12-6) after the others:
        names.sort(key=lambda n: n.startswith("drift."))  # the table's columns as before
    return [(n, n, 1.0, "%.4g") for n in names[:8]]


def with_values(cols: list[tuple[str, str, float, str]], doc: dict[str, Any]
                ) -> list[tuple[str, str, float, str]]:
    """The display columns less each group (:func:`display_groups`: an x/y/z triple goes
    whole) no file has a value for: the gyro bias of a method that estimates none (fuse
    --method complementary) would be a column of "—" only. The console table's; the summary
    CSV keeps its columns (docs/batch.md). When no file has any, the first group stays (the
    table keeps a column of numbers: a failed file's "failed" goes there)."""
    have = {k for v in doc.get("values", {}).values() for k in v}
    groups = display_groups(cols)
    kept = [g for g in groups if any(c[1] in have for c in g)] or groups[:1]
    return [c for g in kept for c in g]


def display_groups(cols: list[tuple[str, str, float, str]]
                   ) -> list[list[tuple[str, str, float, str]]]:
    """The display columns with each x/y/z triple (parameters ending _x, _y, _z in a row)
    together, for a table that shows a triple in one cell."""
    groups: list[list[tuple[str, str, float, str]]] = []
    i = 0
    while i < len(cols):
        keys = [c[1] for c in cols[i:i + 3]]
        if len(keys) == 3 and keys[0].endswith(("_x", ".x")) and keys == [
                keys[0][:-1] + a for a in XYZ]:
            groups.append(cols[i:i + 3])
            i += 3
        else:
            groups.append([cols[i]])
            i += 1
    return groups


def write_summary_csv(path: str | Path, doc: dict[str, Any]) -> None:
    """One row per file: file, board, ok, error, then every key number (SI), the board's
    outlier flags (``outliers``: the parameters flagged for its board) and what the command
    warned of the file (``warnings``: its ``batch.warnings``, joined by "; ")."""
    names = list(doc["parameters"])
    flagged: dict[str, list[str]] = {}
    for o in doc["outliers"]:
        flagged.setdefault(o["board"], []).append(o["parameter"])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["file", "board", "ok", "error", *names, "outliers", "warnings"])
        for r in doc["results"]:
            board = r["batch"]["board"]["id"]
            vals = doc["values"].get(r["file"], {})
            w.writerow([r["file"], board, "true" if r["ok"] else "false", r["error"] or "",
                        *[repr(vals[n]) if n in vals else "" for n in names],
                        " ".join(flagged.get(board, [])), "; ".join(row_warnings(r))])
