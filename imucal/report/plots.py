"""Plots as inline SVG strings (matplotlib, Agg; text kept as text so the file stays small and
the browser's own fonts render it offline)."""

from __future__ import annotations

import io
import math

import numpy as np


def _share_mathtext_cache() -> None:
    """matplotlib's cache of parsed mathtext, shared by every renderer of this process.

    matplotlib caches a parsed expression per ``MathTextParser`` (an ``lru_cache`` on its
    ``_parse_cached`` method, keyed on the instance too), and every renderer makes a parser of
    its own (``RendererBase.__init__`` → ``TextToPath``): each ``savefig`` makes three, so the
    log axes' tick labels (``$\\mathdefault{10^{-2}}$`` …) of every Allan plot were parsed by
    pyparsing again, ≈ 25 ms each, a quarter of a still recording's report. The parse depends
    on the parser only through its output type ('path' for SVG; its fonts and grammar are the
    class's), so the parses are cached once per output type and the same expression at the
    same dpi, font and flags is the same result object matplotlib's own cache returns.
    Where matplotlib has no such method (another version) nothing changes."""
    import functools

    from matplotlib.mathtext import MathTextParser

    method = MathTextParser.__dict__.get("_parse_cached")
    inner = getattr(method, "__wrapped__", None)
    if inner is None or getattr(method, "_imucal_shared", False):
        return

    @functools.lru_cache(512)
    def shared(output_type: str, parser: MathTextParser, *args):
        return inner(parser, *args)

    first: dict[str, MathTextParser] = {}

    def parse_cached(self, *args):
        output_type = getattr(self, "_output_type", None)
        if not isinstance(output_type, str):
            return inner(self, *args)
        return shared(output_type, first.setdefault(output_type, self), *args)

    parse_cached._imucal_shared = True  # type: ignore[attr-defined]
    setattr(MathTextParser, "_parse_cached", parse_cached)  # noqa: B010 (not in its stubs)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _share_mathtext_cache()
    plt.rcParams.update({"svg.fonttype": "none", "font.size": 9, "axes.grid": True,
                         "grid.alpha": 0.3, "figure.dpi": 100, "font.family": "sans-serif"})
    return plt


def to_svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    _plt().close(fig)
    s = buf.getvalue()
    return s[s.index("<svg"):]


def envelope(t: np.ndarray, y: np.ndarray, max_buckets: int = 1500):
    """Min/max/mean envelope of y (N or N×d) in ≤ ``max_buckets`` buckets: a 10-hour 1 kHz log
    draws quickly and its spikes stay visible."""
    n = len(t)
    if n <= 2 * max_buckets:
        return t, y, y, y
    k = int(math.ceil(n / max_buckets))
    m = n // k
    yy = y[: m * k].reshape(m, k, *y.shape[1:])
    tt = t[: m * k].reshape(m, k).mean(axis=1)
    return tt, yy.min(axis=1), yy.max(axis=1), yy.mean(axis=1)


COLORS = ("#d62728", "#2ca02c", "#1f77b4")


def time_series(t, accel, gyro, spans=None, gaps=None) -> str:
    """Six axes against time (m/s², deg/s) with min/max envelopes; still intervals shaded."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.2), sharex=True)
    for ax, y, unit, name in ((axes[0], accel, "m/s²", "accelerometer"),
                              (axes[1], gyro, "deg/s", "gyroscope")):
        tt, lo, hi, mean = envelope(t, y)
        if y is gyro:  # to deg/s after bucketing: no N-sample copy of the gyro (issue 19 item 5)
            lo, hi, mean = np.degrees(lo), np.degrees(hi), np.degrees(mean)
        for c in range(3):
            ax.fill_between(tt, lo[:, c], hi[:, c], color=COLORS[c], alpha=0.25, lw=0)
            ax.plot(tt, mean[:, c], color=COLORS[c], lw=0.8, label="xyz"[c])
        ax.set_ylabel(f"{name}, {unit}")
        if spans:
            for a, b in spans:
                ax.axvspan(a, b, color="#ffbf00", alpha=0.15, lw=0)
        if gaps is not None:
            for g in gaps:
                ax.axvline(g, color="k", lw=0.6, ls=":")
        ax.legend(loc="upper right", ncol=3, fontsize=8)
    axes[1].set_xlabel("time, s")
    return to_svg(fig)


def pose_norms(before, after, g) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 3))
    k = np.arange(1, len(before) + 1)
    ax.plot(k, before, "o", color="#999999", label="before calibration")
    ax.plot(k, after, "o", color="#1f77b4", label="after calibration")
    ax.axhline(g, color="k", lw=0.8, label=f"g = {g:.5f}")
    ax.set_xlabel("pose")
    ax.set_ylabel("|a| of pose mean, m/s²")
    ax.legend(fontsize=8)
    return to_svg(fig)


def allan(tau, adev, lo, hi, model_taus, models, unit: str, title: str) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.2, 4))
    for c in range(adev.shape[1]):
        ax.loglog(tau, adev[:, c], "o-", ms=3, color=COLORS[c], label="xyz"[c])
        ax.fill_between(tau, lo[:, c], hi[:, c], color=COLORS[c], alpha=0.15, lw=0)
        if models is not None and models[c] is not None:
            ax.loglog(model_taus, models[c], "--", color=COLORS[c], lw=0.8)
    ax.set_xlabel("τ, s")
    ax.set_ylabel(f"Allan deviation, {unit}")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    return to_svg(fig)


def drift_series(t_s, values, unit: str, scale: float, title: str) -> str:
    return _about_mean(np.asarray(t_s) / 60.0, np.asarray(values), "time, min", unit, scale,
                       title, lw=0.8)


def versus_temperature(temp, values, unit: str, scale: float, title: str) -> str:
    return _about_mean(temp, values, "temperature, °C", unit, scale, title, fmt=".", ms=2)


def _about_mean(x, v, x_label: str, unit: str, scale: float, title: str,
                fmt: str | None = None, **style) -> str:
    """Each axis' window estimates ``v`` (N×3) less their mean, times ``scale``, against
    ``x``: :func:`drift_series` (lines over time) and :func:`versus_temperature` (dots)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.2, 3.2))
    for c in range(v.shape[1]):
        ax.plot(x, (v[:, c] - v[:, c].mean()) * scale, *(() if fmt is None else (fmt,)),
                color=COLORS[c], label="xyz"[c], **style)
    ax.set_xlabel(x_label)
    ax.set_ylabel(f"window estimate − mean, {unit}")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    return to_svg(fig)


def attitude(t, euler_deg, ref_deg=None, err_deg=None, label="estimate") -> str:
    plt = _plt()
    rows = 4 if err_deg is not None else 3
    fig, axes = plt.subplots(rows, 1, figsize=(10, 1.9 * rows), sharex=True)
    names = ("roll", "pitch", "yaw")
    for i in range(3):
        tt, lo, hi, mean = envelope(t, euler_deg[:, i:i + 1])
        axes[i].plot(tt, mean[:, 0], color=COLORS[2], lw=0.9, label=label)
        if ref_deg is not None:
            tr, _, _, mr = envelope(t, ref_deg[:, i:i + 1])
            axes[i].plot(tr, mr[:, 0], color="k", lw=0.7, ls="--", label="reference")
        axes[i].set_ylabel(f"{names[i]}, deg")
        axes[i].legend(loc="upper right", fontsize=7, ncol=2)
    if err_deg is not None:
        tt, lo, hi, mean = envelope(t, err_deg[:, None])
        axes[3].fill_between(tt, lo[:, 0], hi[:, 0], color="#d62728", alpha=0.3, lw=0)
        axes[3].plot(tt, mean[:, 0], color="#d62728", lw=0.8)
        axes[3].set_ylabel("inclination error, deg")
    axes[-1].set_xlabel("time, s")
    return to_svg(fig)


def sweep_curve(values, scores, best, xlabel: str, ylabel: str, log_x: bool = False,
                best_label: str | None = None) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.2, 3.4))
    values = np.asarray(values, float)
    ok = np.isfinite(values) & (values > 0) if log_x else np.isfinite(values)
    ax.plot(values[ok], np.asarray(scores)[ok], "o-", ms=3)
    i = int(np.nanargmin(scores))
    ax.plot([values[i]], [scores[i]], "*", ms=14, color="#d62728",
            label=best_label or f"best {best:g}")
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    return to_svg(fig)


def temperature_model(bin_t, bin_change, grid_t, fit_change, residual, rejected, unit: str,
                      scale: float, title: str) -> str:
    """Bias change against temperature (bins as dots, the fitted polynomial as a line; rejected
    bins as crosses) above the residual after the correction."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.2, 4.6), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    for c in range(bin_change.shape[1]):
        ok = ~rejected[:, c]
        ax.plot(bin_t[ok], bin_change[ok, c] * scale, ".", ms=3, color=COLORS[c],
                label=f"{'xyz'[c]} bins")
        if (~ok).any():
            ax.plot(bin_t[~ok], bin_change[~ok, c] * scale, "x", ms=4, color=COLORS[c])
        ax.plot(grid_t, fit_change[:, c] * scale, "-", lw=1.0, color=COLORS[c])
        ax2.plot(bin_t[ok], residual[ok, c] * scale, ".-", ms=2, lw=0.6, color=COLORS[c])
    ax.set_ylabel(f"bias change, {unit}")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, ncol=3)
    ax2.set_xlabel("temperature, °C")
    ax2.set_ylabel(f"after correction, {unit}", fontsize=8)
    return to_svg(fig)
