"""Where the smoother stands against offline VQF on BROAD, trial by trial, and what decides it
(issue 13: smoother ≤ offline VQF in inclination RMSE on every trial).

The smoother's vertical is a blend, (1 − w)·zero-phase + w·forward–backward, w chosen for the
recording by ``smoother.blend_weight`` (at most ``weight_fb_max`` = 0.3). Its zero-phase
estimate is offline VQF's scheme (the gyro integrated less a bias trajectory, the
accelerometer turned into that frame and low-passed there forwards and backwards by the same
Butterworth, τ = 3 s): run with offline VQF's own bias it gives offline VQF's inclination (the
column ``zp(vqf b)``; ``tests/test_smoother_blend.py`` holds it to that). So at w = 0 the
smoother differs from offline VQF only by its bias trajectory (the drift smoother's), and at
w > 0 by the blend too. Per trial this prints

  * ``w``: the weight chosen; ``smoother`` and its ratio to ``vqf-off`` (offline VQF);
  * ``w=0``, ``w=1``: the smoother's zero-phase and forward–backward estimates alone;
  * ``zp(vqf b)``: the zero-phase estimate with offline VQF's bias;
  * ``D meas``: the mean squared angle between the two estimates' verticals (rad²), and
    ``D unit``, ``D raw``: the same of the two linear filters (two-way Butterworth, and the
    mean of the causal one run forwards and backwards) applied to the accelerometer's
    components across the mean vertical in the gyro's frame — of its unit directions (what
    ``blend_weight``'s spectra are taken of) and of the raw vector over its mean norm (what
    both estimates low-pass);
  * the inclination error's RMS by band, zero-phase / forward–backward: below 0.2 Hz (around
    the low-pass's corner, 0.075 Hz, where the two filters differ), 0.2–2 Hz and above;
  * then the same RMSEs against the optical truth moved in time by the offset (a fraction of
    a sample, linear interpolation of its vertical) that minimises offline VQF's RMSE: the
    estimates and BROAD's truth are ≈ 0.7 samples (2.4 ms at 285.7 Hz) apart on 9 of the 10
    trials, which at the trials' rotation rates is most of every method's RMSE — the scoring's
    own error, common to all methods, that the blend weight is also judged by (a benchmark
    figure only: nothing here is used by the smoother). The gyro itself lags the optical
    rate (the truth's central difference) by 1.2–1.3 samples on every trial (``gyro lag``,
    the sub-sample shift that matches them best, ``bench_attitude.truth_lag_samples``); the
    strapdown step to sample k takes that sample's rate, half a sample early for a rate
    sampled at k, so the attitude lags by ≈ 0.7;
  * then where the smoother's loss or gain against offline VQF arises: its mean squared
    inclination error less offline VQF's, split into what the bias trajectory makes (``bias``:
    the zero-phase estimate with the drift smoother's bias less the same with offline VQF's
    bias, i.e. the smoother at w = 0 less offline VQF's scheme), what the blend makes
    (``blend``: the smoother less its own w = 0), and the rest (``scheme``: zero-phase with
    VQF's bias less offline VQF itself, 0 to rounding), each over the samples turning
    (|gyro − bias| > 0.3 rad/s, ``moving``) and the rest of the movement samples (``slow``),
    in 1e-4 deg² of the trial's mean square (an RMSE of 0.5° moves by 0.001° per 10 of them),
    and the 10 s segment that contributes most to each.

    python bench/bench_smoother_blend.py
"""

from __future__ import annotations

import math
import sys
from functools import partial
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_attitude import trials, truth_lag_samples  # noqa: E402

import imucal.algo.attitude.smoother as sm  # noqa: E402
import imucal.analysis.fuse as fuse_mod  # noqa: E402
from imucal.algo import quaternion as quat  # noqa: E402
from imucal.algo.attitude import kernels  # noqa: E402
from imucal.algo.attitude.gyro_integration import strapdown  # noqa: E402
from imucal.analysis.fuse import (  # noqa: E402
    fuse,
    inclination_errors_deg,
    inclination_rmse_deg,
)
from imucal.analysis.fuse_settings import fuse_settings  # noqa: E402

BANDS_HZ = ((0.0, 0.2), (0.2, 2.0), (2.0, math.inf))


def _smoother(d, weight: float | None):
    """fuse's smoother on ``d`` with the blend weight fixed (None: chosen), and the weight."""
    seen: list[float] = []
    own = sm.blend_weight

    def record(*a, **k):
        w = own(*a, **k)
        seen.append(w)
        return w

    settings = sm.SmootherSettings if weight is None else partial(sm.SmootherSettings,
                                                                  weight_fb=weight)
    with mock.patch.object(sm, "blend_weight", record), \
            mock.patch.object(fuse_mod, "SmootherSettings", settings):
        r = fuse(d, fuse_settings("smoother"))
    return r, (seen[0] if seen else weight)


def _linear_disagreement(x: np.ndarray, rate_hz: float, tau_s: float) -> float:
    """Mean squared difference of the two-way Butterworth and the mean of its causal pass run
    forwards and backwards, applied to x (N×2), each started steady at its start's mean."""
    from scipy import signal

    sos = sm.butter_sos(rate_hz, tau_s)
    zi = signal.sosfilt_zi(sos)[:, :, None]
    n0 = max(1, int(math.ceil(tau_s * rate_hz)))
    f = signal.sosfilt(sos, x, axis=0, zi=zi * x[:n0].mean(axis=0))[0]
    b = signal.sosfilt(sos, x[::-1], axis=0, zi=zi * x[::-1][:n0].mean(axis=0))[0][::-1]
    zp = signal.sosfilt(sos, f[::-1], axis=0, zi=zi * f[-1])[0][::-1]
    return float(np.mean(np.sum((zp - 0.5 * (f + b)) ** 2, axis=1)))


def _band_rms_deg(up: np.ndarray, up_true: np.ndarray, ok: np.ndarray, rate_hz: float
                  ) -> list[float]:
    """RMS (deg) of the vertical's error (up − up_true, 0 where the truth is missing) in each
    of :data:`BANDS_HZ`, from its Welch spectrum (60 s segments)."""
    from scipy import signal

    e = np.where(ok[:, None], up - up_true, 0.0)
    f, p = signal.welch(e, fs=rate_hz, nperseg=min(len(e), int(60 * rate_hz)), axis=0)
    p = p.sum(axis=1) * (f[1] - f[0])
    return [math.degrees(math.sqrt(float(p[(f >= a) & (f < b)].sum()))) for a, b in BANDS_HZ]


def _up_true(q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The truth's vertical in the sensor frame (N×3, (0, 0, 1) where unknown) and where it is
    known (N)."""
    ok = np.all(np.isfinite(q_true), axis=1)
    up = quat.rotate_inverse(np.where(ok[:, None], q_true, [1.0, 0.0, 0.0, 0.0]),
                             np.tile([0.0, 0.0, 1.0], (len(q_true), 1)))
    return up, ok


def _shifted_rmse_deg(up: np.ndarray, up_true: np.ndarray, ok: np.ndarray, shift: float
                      ) -> float:
    """Inclination RMSE (deg) of the verticals ``up`` against the truth's at sample i + shift
    (linear interpolation between its samples, renormalised), over ``ok`` where both
    neighbours are known."""
    j = math.floor(shift)
    fr = shift - j
    n = len(up)
    i = np.arange(max(0, -j), min(n, n - j - 1))
    sel = ok[i] & ok[i + j] & ok[i + j + 1]
    i = i[sel]
    u_t = (1.0 - fr) * up_true[i + j] + fr * up_true[i + j + 1]
    u_t /= np.linalg.norm(u_t, axis=1, keepdims=True)
    u = up[i]
    ang = np.arctan2(np.linalg.norm(np.cross(u, u_t), axis=1), np.sum(u * u_t, axis=1))
    return math.degrees(math.sqrt(float(np.mean(ang ** 2))))


SEGMENT_S = 10.0
"""Segment length of :func:`_decomposition`'s largest contribution, s."""


def _decomposition(d, q_true: np.ndarray, mask: np.ndarray, q_s: np.ndarray, q_0: np.ndarray,
                   bias_0: np.ndarray, q_zv: np.ndarray, q_v: np.ndarray) -> str:
    """The smoother's (``q_s``) mean squared inclination error less offline VQF's (``q_v``)
    split into bias (``q_0`` − ``q_zv``), blend (``q_s`` − ``q_0``) and scheme (``q_zv`` −
    ``q_v``) parts, each over the moving and the slow movement samples, in 1e-4 deg², and the
    SEGMENT_S segment contributing most to the bias and to the blend part (its start, s)."""
    ok = mask & np.all(np.isfinite(q_true), axis=1)
    m = max(1, int(np.count_nonzero(ok)))

    def sq(q: np.ndarray) -> np.ndarray:
        e = np.zeros(len(ok))
        e[ok] = inclination_errors_deg(q[ok], q_true[ok]) ** 2
        return e

    e_s, e_0, e_zv, e_v = sq(q_s), sq(q_0), sq(q_zv), sq(q_v)
    moving = np.linalg.norm(d.gyro - bias_0, axis=1) > 0.3
    parts = {"bias": e_0 - e_zv, "blend": e_s - e_0, "scheme": e_zv - e_v}
    seg = max(1, int(SEGMENT_S * d.rate_hz))
    cells = []
    for name, x in parts.items():
        cell = (f"{name} {1e4 * x.sum() / m:+7.2f} ({1e4 * x[moving].sum() / m:+7.2f} moving, "
                f"{1e4 * x[~moving].sum() / m:+6.2f} slow)")
        if name != "scheme":
            sums = np.add.reduceat(x, np.arange(0, len(x), seg)) / m
            k = int(np.argmax(np.abs(sums)))
            cell += f" most at {k * SEGMENT_S:4.0f} s: {1e4 * sums[k]:+6.2f}"
        cells.append(cell)
    return (f"{d.name[:26]:26s} total {1e4 * (e_s - e_v).sum() / m:+7.2f}  "
            + "  ".join(cells) + f"  moving {100 * np.mean(moving[ok]):3.0f} %")


def main() -> None:
    tau = sm.DEFAULT_SMOOTHER.tau_s
    head = (f"{'trial':26s} {'w':>5s} {'smoother':>8s} {'ratio':>7s} {'w=0':>7s} {'w=1':>7s} "
            f"{'zp(vqf b)':>9s} {'vqf-off':>7s} {'D meas':>8s} {'D unit':>8s} {'D raw':>8s}   "
            "error RMS zero-phase/fwd-bwd, deg: <0.2 Hz, 0.2-2 Hz, >2 Hz")
    print("BROAD, inclination RMSE (deg) over the movement samples")
    print(head)
    ratios, means = [], {"smoother": [], "vqf": []}
    aligned, where = [], []
    for d, q_true, mask in trials():
        r_s, w = _smoother(d, None)
        r_0, _ = _smoother(d, 0.0)
        r_1, _ = _smoother(d, 1.0)
        r_v = fuse(d, fuse_settings("vqf-offline"))
        zp_v = sm.zero_phase(d.gyro, d.accel, d.t, d.rate_hz, r_v.bias, tau)
        rm = {k: inclination_rmse_deg(q, q_true, mask)
              for k, q in (("s", r_s.q), ("0", r_0.q), ("1", r_1.q), ("v", r_v.q), ("zv", zp_v))}
        u0, u1 = kernels.up_in_sensor(r_0.q), kernels.up_in_sensor(r_1.q)
        d_meas = float(np.mean(np.sum((u0 - u1) ** 2, axis=1)))
        q_i = strapdown(d.gyro, d.t, np.array([1.0, 0.0, 0.0, 0.0]), bias=r_0.bias)
        a_i = kernels.rotate(q_i, d.accel)
        del q_i
        m = a_i.mean(axis=0)
        m /= np.linalg.norm(m)
        e1 = np.cross(m, [1.0, 0.0, 0.0] if abs(m[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        across = np.stack([e1, np.cross(m, e1)]).T
        x_unit = (a_i / np.linalg.norm(a_i, axis=1, keepdims=True)) @ across
        x_raw = a_i @ across / float(np.linalg.norm(a_i.mean(axis=0)))
        del a_i
        d_unit = _linear_disagreement(x_unit, d.rate_hz, tau)
        d_raw = _linear_disagreement(x_raw, d.rate_hz, tau)
        up_true, known = _up_true(q_true)
        ok = mask & known
        b0 = _band_rms_deg(u0, up_true, ok, d.rate_hz)
        b1 = _band_rms_deg(u1, up_true, ok, d.rate_hz)
        ratio = rm["s"] / rm["v"]
        ratios.append(ratio)
        means["smoother"].append(rm["s"])
        means["vqf"].append(rm["v"])
        bands = "  ".join(f"{x:.3f}/{y:.3f}" for x, y in zip(b0, b1, strict=True))
        print(f"{d.name[:26]:26s} {w:5.3f} {rm['s']:8.4f} {ratio:7.4f} {rm['0']:7.4f} "
              f"{rm['1']:7.4f} {rm['zv']:9.4f} {rm['v']:7.4f} {d_meas:8.2e} {d_unit:8.2e} "
              f"{d_raw:8.2e}   {bands}", flush=True)
        where.append(_decomposition(d, q_true, mask, r_s.q, r_0.q, r_0.bias, zp_v, r_v.q))
        ups = {"s": kernels.up_in_sensor(r_s.q), "0": u0, "1": u1,
               "v": kernels.up_in_sensor(r_v.q)}
        grid = np.round(np.arange(-2.0, 2.001, 0.1), 1)
        shift = float(grid[int(np.argmin([_shifted_rmse_deg(ups["v"], up_true, ok, float(x))
                                          for x in grid]))])
        aligned.append((d.name, shift, {k: _shifted_rmse_deg(u, up_true, ok, shift)
                                        for k, u in ups.items()},
                        truth_lag_samples(d.gyro, q_true, d.rate_hz)))
    print(f"mean: smoother {np.mean(means['smoother']):.4f}, offline VQF "
          f"{np.mean(means['vqf']):.4f}; smoother ≤ offline VQF on "
          f"{sum(x <= 1.0 for x in ratios)}/{len(ratios)} trials")
    print("\nagainst the truth moved by the offset (samples) that minimises offline VQF's RMSE")
    print(f"{'trial':26s} {'offset':>6s} {'smoother':>8s} {'ratio':>7s} {'w=0':>7s} {'w=1':>7s} "
          f"{'vqf-off':>7s} {'gyro lag':>8s}")
    for name, shift, rm, lag in aligned:
        print(f"{name[:26]:26s} {shift:+6.1f} {rm['s']:8.4f} {rm['s'] / rm['v']:7.4f} "
              f"{rm['0']:7.4f} {rm['1']:7.4f} {rm['v']:7.4f} {lag:+8.1f}")
    sm_a = [rm["s"] for _, _, rm, _ in aligned]
    vo_a = [rm["v"] for _, _, rm, _ in aligned]
    print(f"mean: smoother {np.mean(sm_a):.4f}, offline VQF {np.mean(vo_a):.4f}; smoother ≤ "
          f"offline VQF on {sum(a <= b for a, b in zip(sm_a, vo_a, strict=True))}/{len(sm_a)}")
    print("\nwhere it arises: smoother's mean square less offline VQF's (1e-4 deg²), = bias "
          "(w=0 less zp(vqf b)) + blend (smoother less w=0) + scheme (zp(vqf b) less vqf-off)")
    for line in where:
        print(line)


if __name__ == "__main__":
    main()
