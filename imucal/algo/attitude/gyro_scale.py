"""Does the gyro turn the frame by what the accelerometer's tilt shows? A plausibility check of
the gyro's scale (a CSV in counts read with the wrong full-scale range is off by 2, 4 or 8).

The gyro, less its bias at a rest, scaled by ``s``, is integrated into a quasi-inertial frame I
(from the first sample of each gap-free piece); the accelerometer turned into I is averaged
over windows of ``window_s``, and the direction of each window's mean is compared with the one
``lag`` windows later. With the right scale gravity stays put in I — its direction moves only
by the bias's residual and by what linear accelerations do not average out — and every tilt
the vehicle makes that the gyro does not follow exactly moves it: the RMS of those angles,
:func:`tilt_misfit_deg`, is smallest near the gyro's true scale. :func:`gyro_scale_fit`
finds that minimum over a grid of scales (refined by golden section in log s) and says when
it is clear: the accelerometer shows the rotation (``s = 0``, no rotation, fits far worse),
the minimum is well inside the grid (a V, not a slope), and ``s = 1`` fits far worse than it.
A multirotor's accelerometer (its thrust along the body's z in flight) shows none of the tilt,
so its misfit falls towards ``s = 0`` and nothing is said."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np

from imucal.algo import quaternion as quat

GRID = (1 / 128, 1 / 64, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0,
        64.0, 128.0)
"""The scales the misfit is evaluated at before the refinement: the range ratios (2, 4, 8 and
their inverses), the unit slip deg/s ↔ rad/s (57.3, between 32 and 64; finding T8-8) and one
beyond, so that a minimum at either is seen inside the grid."""


REFINE_STEPS = 6
"""Golden-section steps between the best grid scale's neighbours (a factor 4 apart): the scale
to ±4 %, closer than the range ratios need."""


@dataclass(frozen=True)
class GyroScaleSettings:
    window_s: float = 1.0
    """Length of the windows the accelerometer in frame I is averaged over, s."""
    lag: int = 2
    """The windows compared are this many apart."""
    min_windows: int = 8
    """Fewer window pairs than this in the recording: no fit."""
    clear_ratio: float = 2.0
    """The misfit at s = 1 must be this many times the best one for a clear scale error."""
    shown_ratio: float = 3.0
    """The misfit without rotation (s = 0) must be this many times the best one: the
    accelerometer shows the rotation."""
    v_ratio: float = 1.5
    """The misfit at half and at twice the best scale must be this many times the best one."""


DEFAULT_GYRO_SCALE = GyroScaleSettings()


@dataclass(frozen=True)
class GyroScaleFit:
    scale: float
    """The factor the gyro (less its bias) is multiplied by to fit the accelerometer best."""
    misfit_deg: float
    """The RMS tilt misfit at that scale, degrees."""
    misfit_one_deg: float
    """The misfit at scale 1 (the gyro as it is), degrees."""
    misfit_still_deg: float
    """The misfit at scale 0 (the gyro taken for no rotation), degrees."""
    clear: bool
    """The fit's minimum is clear (:class:`GyroScaleSettings`'s ratios) and not at 1."""


SCAN_ROWS = 20_000
"""Pieces up to this many samples are integrated by :func:`integrated_blocks` unless numba is
loaded (the compiled strapdown then)."""
SCAN_BLOCK = 1 << 14
"""Rows per block of :func:`integrated_blocks`' scan (its temporaries: a few N×4 of a block)."""


def integrated_blocks(rate: np.ndarray, t: np.ndarray, block: int = SCAN_BLOCK
                      ) -> Iterator[tuple[int, int, np.ndarray]]:
    """The gyro's rate ``rate`` (N×3, rad/s) integrated from the identity, as
    :func:`~imucal.algo.attitude.gyro_integration.strapdown` does (q_k = q_{k−1} ⊗
    Exp(ω_k·dt_k)) but by numpy alone: each block's steps are multiplied by a prefix scan (the
    quaternion product is associative: log₂ of a block's length vectorised products instead of
    a loop per sample, which without numba took ≈ 0.5 s for a short log's 6000 samples), then
    by the attitude the block before ended at. Yields (s, e, the attitude's rows s … e−1);
    equal to strapdown's to rounding (tests/test_gyro_range.py)."""
    n = len(t)
    carry = np.array([1.0, 0.0, 0.0, 0.0])
    for s in range(0, n, block):
        e = min(n, s + block)
        dt = np.diff(t[max(s - 1, 0):e])
        if s == 0:
            dt = np.concatenate([[0.0], dt])
        q = quat.from_rotvec(rate[s:e] * dt[:, None])
        d = 1
        while d < len(q):
            q[d:] = quat.multiply(q[:-d], q[d:])
            d *= 2
        q = quat.normalize(quat.multiply(carry, q))
        carry = q[-1]
        yield s, e, q


class _ScaledRate:
    """``scale · (gyro − bias)`` (rad/s) computed a block at a time, where the integrators slice
    it (``rate[s:e]``): the same numbers as the whole product, element by element, without its
    two N×3 temporaries (48 B per sample, which put fuse over issue 19 item 5's 3× the decoded
    arrays)."""

    def __init__(self, gyro: np.ndarray, bias: np.ndarray, scale: float) -> None:
        self.gyro, self.bias, self.scale = gyro, bias, scale

    def __len__(self) -> int:
        return len(self.gyro)

    def __getitem__(self, rows: slice) -> np.ndarray:
        return self.scale * (self.gyro[rows] - self.bias)


def _integrate(rate: _ScaledRate, t: np.ndarray) -> Iterable[tuple[int, int, np.ndarray]]:
    """:func:`integrated_blocks`, or the compiled strapdown's blocks when numba is loaded
    already (another kernel ran) or the piece is longer than :data:`SCAN_ROWS`: the scan's
    log₂ passes cost more than the compiled loop, but less than loading numba (≈ 0.5–1 s,
    imucal/_numba.py) for a short log. Both only slice ``rate`` a block at a time."""
    if "numba" in sys.modules or len(t) > SCAN_ROWS:
        from imucal.algo.attitude.gyro_integration import strapdown_blocks

        return strapdown_blocks(cast(np.ndarray, rate), t, np.array([1.0, 0.0, 0.0, 0.0]))
    return integrated_blocks(cast(np.ndarray, rate), t)


def _rotate() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``quat.rotate``, or its compiled twin (:func:`imucal.algo.attitude.kernels.rotate`, the
    same formula to rounding: tests/test_attitude.py) where numba is loaded already: a third
    of a misfit's time was numpy's temporaries of the rotation."""
    if "numba" in sys.modules:
        from imucal.algo.attitude import kernels

        return cast(Callable[[np.ndarray, np.ndarray], np.ndarray], kernels.rotate)
    return quat.rotate


def _window_means(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, bias: np.ndarray,
                  scale: float, pieces: list[slice], w: int) -> list[np.ndarray]:
    """Per piece, the unit directions of the accelerometer's means in frame I over windows of
    ``w`` samples (M×3 each; the piece's last incomplete window left out)."""
    out = []
    for p in pieces:
        n = p.stop - p.start
        m = n // w
        if m < 2:
            continue
        g, a, tp = gyro[p][:m * w], accel[p][:m * w], t[p][:m * w]
        if scale == 0.0:  # blocks of whole windows: each window's sum as from all at once
            step = w * max(1, SCAN_BLOCK // w)
            rotated: Iterable[tuple[int, int, np.ndarray]] = (
                (s, min(m * w, s + step), a[s:s + step]) for s in range(0, m * w, step))
        else:
            rotate = _rotate()
            rotated = ((s, e, rotate(q, a[s:e])) for s, e, q
                       in _integrate(_ScaledRate(g, bias, scale), tp))
        sums = np.zeros((m, 3))
        for s, e, ai in rotated:
            idx = np.arange(s, e) // w
            for c in range(3):
                sums[:, c] += np.bincount(idx, weights=ai[:, c], minlength=m)[:m]
        norm = np.linalg.norm(sums, axis=1, keepdims=True)
        out.append(sums / np.where(norm > 0, norm, 1.0))
    return out


def tilt_misfit_deg(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                    bias: np.ndarray, scale: float, pieces: list[slice],
                    settings: GyroScaleSettings = DEFAULT_GYRO_SCALE) -> tuple[float, int]:
    """The RMS angle, degrees, between the accelerometer's window means in frame I of the gyro
    less ``bias`` (rad/s, 3) times ``scale``, ``settings.lag`` windows apart, over the gap-free
    ``pieces``; and how many window pairs it is over (0: NaN)."""
    w = max(1, int(round(settings.window_s * rate_hz)))
    total, count = 0.0, 0
    for d in _window_means(gyro, accel, t, np.asarray(bias, float), scale, pieces, w):
        if len(d) <= settings.lag:
            continue
        c = np.clip(np.sum(d[:-settings.lag] * d[settings.lag:], axis=1), -1.0, 1.0)
        a = np.degrees(np.arccos(c))
        total += float(np.sum(a * a))
        count += len(a)
    return (math.sqrt(total / count) if count else math.nan), count


def gyro_scale_fit(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                   bias: np.ndarray, pieces: list[slice],
                   settings: GyroScaleSettings = DEFAULT_GYRO_SCALE) -> GyroScaleFit | None:
    """The gyro's scale that best fits the accelerometer's tilt (:func:`tilt_misfit_deg` over
    :data:`GRID`, refined by golden section in log s between the best's neighbours), or None
    when the recording has fewer than ``settings.min_windows`` window pairs. When the gyro as
    it is fits clearly better than at half and at twice its scale (``settings.v_ratio``), the
    minimum is about 1 and that is the answer (scale 1, not clear), without the grid."""
    memo: dict[float, float] = {}

    def f(s: float) -> float:
        if s not in memo:
            memo[s] = tilt_misfit_deg(gyro, accel, t, rate_hz, bias, s, pieces, settings)[0]
        return memo[s]

    one, pairs = tilt_misfit_deg(gyro, accel, t, rate_hz, bias, 1.0, pieces, settings)
    if pairs < settings.min_windows or not math.isfinite(one):
        return None
    memo[1.0] = one
    if settings.v_ratio * one <= min(f(0.5), f(2.0)):  # a V about 1: the usual case, in 3
        return GyroScaleFit(1.0, one, one, f(0.0), False)  # integrations (far from the true
    # scale the misfit is no longer monotone: a gyro 4× too fast fitted worse at 0.5 and 2)
    scores = [f(s) for s in GRID]
    i = int(np.nanargmin(scores))
    best = GRID[i]
    if 0 < i < len(GRID) - 1:  # golden section in log s between the neighbours
        lo, hi = math.log(GRID[i - 1]), math.log(GRID[i + 1])
        r = (math.sqrt(5.0) - 1.0) / 2.0
        x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
        f1, f2 = f(math.exp(x1)), f(math.exp(x2))
        for _ in range(REFINE_STEPS):
            if f1 < f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - r * (hi - lo)
                f1 = f(math.exp(x1))
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + r * (hi - lo)
                f2 = f(math.exp(x2))
        best = min(memo, key=lambda s: memo[s])
    m = memo[best]
    still = f(0.0)
    interior = 0 < i < len(GRID) - 1 and f(best / 2) >= settings.v_ratio * m and \
        f(best * 2) >= settings.v_ratio * m
    clear = bool(interior and one >= settings.clear_ratio * m and still >= settings.shown_ratio * m)
    return GyroScaleFit(best, m, one, still, clear)


def accelerometer_shows_rotation(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray,
                                 rate_hz: float, bias: np.ndarray, pieces: list[slice],
                                 settings: GyroScaleSettings = DEFAULT_GYRO_SCALE
                                 ) -> bool | None:
    """Whether the accelerometer shows the tilts the gyro makes: its window means in frame I
    of the gyro less ``bias`` hold still (:func:`tilt_misfit_deg` at scale 1) at least
    ``settings.shown_ratio`` times better than in the sensor's own frame (scale 0). A
    multirotor's does not (in flight it reads its thrust along the body's z: 5° in either
    frame on the simulated drones, against 3–7° and 30–40° on the simulated flights). None
    when it cannot tell: fewer than ``settings.min_windows`` windows in the pieces (a lossy
    link keeping 3 samples of every 20 has no gap-free window at all)."""
    one, pairs = tilt_misfit_deg(gyro, accel, t, rate_hz, bias, 1.0, pieces, settings)
    if pairs < settings.min_windows:
        return None
    if not math.isfinite(one):
        return False
    still, _ = tilt_misfit_deg(gyro, accel, t, rate_hz, bias, 0.0, pieces, settings)
    return still >= settings.shown_ratio * one

