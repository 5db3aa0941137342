"""The `smoother` method: an offline estimator that uses the whole recording.

Two zero-lag estimates of the vertical, blended (the weight of the second chosen for the
recording, :func:`blend_weight`):

  * zero-phase: the gyro is integrated with the offline bias trajectory into a quasi-inertial
    frame I; the accelerometer, rotated into I, is low-passed forward and backward
    (second-order Butterworth at √2/(2πτ), started at the mean of the first τ), and
    the low-passed vector is turned to vertical at every sample. Linear accelerations average out
    in I; the two-way filter has no lag.
  * forward–backward: the causal quaternion filter run forward, and backward in time, with the
    same bias trajectory; their verticals averaged, so each pass's low-pass lag cancels the
    other's (by inverse variance, :func:`pass_weights`: a pass that starts in motion counts
    once its low-pass has forgotten its start).

The offline bias trajectory: the quaternion filter run forward, and backward in time (each
starting from an alignment when its end of the recording is still) finds the rests (its rest
detector and gate) and the coordinated turns; the bias is then the drift smoother's
(:mod:`imucal.algo.attitude.drift_smoother`): a Kalman smoother of the tilt drift of the
gyro-integrated frame and of the rests over the whole recording, with the bias' temperature
coefficient as a state when there is a temperature — so the heading is integrated with the
bias that the data before and after each instant support. Without it (``drift=None``) the
two passes' Kalman bias estimates combined with inverse-variance weights (a pass that starts
in motion, from the prior zero ± σ_init, learns nothing until its low-pass has settled,
QuaternionFilterSettings.turn_settle_s).

Coordinated turns (as the quaternion filter detects them, forward or backward) are left out of
both estimates' accelerometer.

The output keeps the heading of the zero-phase estimate (yaw from 6 axes drifts) and turns its
vertical onto the blend by the smallest rotation.

Tried against offline VQF on BROAD, not kept (issue 13, negative results; per trial in
bench/bench_smoother_blend.py's terms, inclination RMSE over the movement samples, smoother
5/10 trials ≤ offline VQF, mean 0.5377° against 0.5437°). The zero-phase low-pass is the
fixed-interval (RTS) smoother of an integrated random walk seen in white noise at the same
corner (reproduced to 4 decimals on every trial), so these were tried as its noise model:
a measurement variance from the local residual (0.5–2 s windows: mean 0.559–1.11°, 0–2/10
trials); process noise from the rotation, g²σ²|ω̇|² or g²σ²|ω|⁴ (σ = 0.003: mean 0.543°, 5–6/10,
trials 09 and 21 lose; σ = 0.01: 3/10); the linear acceleration as the second derivative of
a bounded position (a 5-state model, its four noise parameters by maximum likelihood:
degenerate fits, mean 0.86°, 2/10); a steeper two-way Butterworth (order 3, 4, 6: mean
0.544–0.549°, 1–4/10); the drift smoother's scale matrix applied (a half of it: 02 0.324°,
24 0.638°); the bias from the rests' means interpolated (01, 02 win, 24, 26 lose); the drift
smoother's rate random walk a quarter (01, 02, 21 win at w = 0, 24 and 32 lose; 6/10 with
the blend); blend_weight's gyro_scale_sigma 0.02 (06 and 09 at w = 0, still 5/10; the
simulated flight seed 0 0.97 → 1.00 of offline VQF); the weight chosen per 20 s stretch
(6/10, mean 0.5368°, trial 21 0.9522° → 0.9427°, but against the truth moved by its lag
21 0.4076° → 0.4090° and the mean unchanged, +41 % CPU). At w = 0 the smoother is offline
VQF's scheme with another bias, and the trials it loses by the bias (01, 02, 21, 09) lose by
0.0001–0.0005°: any bias within the rests' 0.1–0.3 mrad/s moves them by that much either
way.

Tried next, not kept (issue 13; raw RMSE at w = 0 unless said, offline VQF 01 0.37128°,
02 0.31187°, 06 0.75191°, 09 0.83951°, 21 0.95205°):

  * any weight on the rotated accelerometer's samples in the low-pass. Each was worse on
    every trial:
      - unit directions (weight 1/|a|): 06 0.917°, 15 5.49°, 21 7.65°;
      - weight |a|: 15 3.22°;
      - an RTS of the same model (it gives the two-way Butterworth to 4 decimals when its
        variance is constant) with a measurement variance from the specific force's
        disturbance: 3·(|a| − g)² averaged over a two-sided 0.3–3 s window, over
        σ_n² = (0.02–0.1 rad)², normalised to the record's harmonic mean. 10 0.28–1.15°,
        21 1.39–14.7°;
      - gating where |a| − g exceeds 1–4 m/s² within ±0.25 s, interpolated across as the
        turns are: 0.39–50.5°, and at 4 m/s² trial 02 unchanged (nothing gated).
    Frame I is inertial up to its drift, so the unweighted integral of the specific force in
    it is g·T + Δv: the linear acceleration cancels as a bounded velocity only in the plain
    low-pass, and a weight breaks that;
  * the corner chosen per record:
      - by blend_weight's error model, E(τ) = ∫F²S_x − 2F·S_v + S_v: the choice runs to the
        grid's ends (1 or 10 s) on 7/10 trials; with S_n measured from |a| − g (×2,
        isotropic) and S_v = S_x − S_n instead, at the ends on 8/10 (01 and 02 at
        3.4–3.8 s, where ≤ 1.5 s is best);
      - by maximum likelihood of the integrated random walk in white noise: 0.5 or 10 s on
        every trial, because the linear acceleration is not white.
    The truth's best τ on a 1.5–6 s grid: ≤ 1.5 s (01, 02), 2 s (06), 3 s (09),
    3.5–4 s (15, 21, 24, 26, 32) and ≥ 6 s (10);
  * the drift smoother's rate random walk by maximum likelihood, over 0.25–4× the sensor
    model's: it picks ×1 on 5/10, ×0.5 or ×2 on the rest. The RMSE wants ×0.25 on 01, 02
    and 21 and ×4 on 24, 26 and 32, so 01, 02, 09 and 21 still lose. More drift-smoother
    iterations (3 or 4) or more EM steps (6): 5/10;
  * blend_weight's spectra:
      - of the raw vector over its mean norm: both estimates filter it that way
        (bench_smoother_blend's D raw = D meas; D unit is up to 16× more). w = 0 on 06 and
        09, but also on 15 (0.5100 → 0.5608): 4/10;
      - with the linear acceleration's spectrum measured from |a| − g (×2, isotropic) and
        S_v = S_x − S_n: w mostly comes out 0 or 1, 3–5/10;
  * a two-sample coning correction in the strapdown (α_k + α_{k−1} × α_k/12): every trial
    moves by ≤ 0.0008°. 21 (0.9514°) and 06 (0.75188°) win; 01 (0.37154°) and 09
    (0.83965°) lose;
  * the gyro's scale and cross-axis errors, with a lever arm, fitted by band-limited
    (0.05–2 Hz) least squares in frame I with ridge priors of 0.01 and 0.1 m. Gains on 01
    (0.333°) and 02 (0.304°); 06–32 worse, up to 4.5°: the linear acceleration of a
    hand-held rotation correlates with the rotation. Even S taken from the optical rate
    itself (an oracle) gains on 01, 09, 24 and 26 (26: 0.452°) and loses on 02, 06, 10, 15,
    21 and 32;
  * the zero-phase estimate smoothed again in the frame of its own attitude (an "iterated"
    pass, 2 or 3 times). This is not a re-linearisation: it makes the filter
    1 − (1 − F)^k, a higher corner. 01 (0.3646°, 0.3598°), 02 (0.3066°, 0.3027°) and 06
    (0.7510°, 0.7507°) win; 09, 10, 15, 21 (0.978°, 0.994°), 24, 26 and 32 lose;
  * the accelerometer shifted ±0.5 or ±1 sample against the gyro: the best shift ranges
    from −1 to +1 across trials. This is a timing effect, left alone.

What is left is about what the data can resolve. A block bootstrap over 10 s segments gives
these smoother-minus-offline-VQF differences:

  * inside a 95 % interval that includes zero: 01 (+0.0002°), 09 (+0.0009°; at w = 0,
    +0.0001°) and 21 (+0.0001°);
  * outside it: 02 (+0.0005°, interval 0.0001–0.0010°) and 06 (+0.0011°, from the blend).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal._memory import release
from imucal.algo import iir
from imucal.algo import quaternion as quat
from imucal.algo.attitude import kernels
from imucal.algo.attitude.drift_smoother import (
    DEFAULT_DRIFT,
    BiasTrajectory,
    DriftSmootherSettings,
    Rows,
    drift_trajectory,
)
from imucal.algo.attitude.gyro_integration import strapdown, strapdown_blocks
from imucal.algo.attitude.offline_bias import StillStart, still_start, still_start_reads
from imucal.algo.attitude.quaternion_filter import (
    QuaternionFilterSettings,
    filter_blocks,
    run_quaternion_filter,
    turn_mask,
)
from imucal.algo.attitude.tilt import initial_attitude


@dataclass(frozen=True)
class SmootherSettings:
    tau_s: float = 3.0
    """Accelerometer low-pass time constant of both estimates, s."""
    weight_fb: float | None = None
    """Weight of the forward–backward estimate in the average (the rest: zero-phase); None:
    chosen for the recording by :func:`blend_weight`, at most weight_fb_max."""
    weight_fb_max: float = 0.3
    """The largest weight blend_weight may choose: its error model leaves out what an
    uncalibrated sensor adds (a flight with ±20 deg/s offsets asked for 0.9 where 0 was
    best); 0.3 is the fixed weight used before, from BROAD and three simulated flights."""
    gyro_scale_sigma: float = 0.01
    """Uncertainty of the gyro's scale and cross-axis terms (fraction) that blend_weight
    assumes: it turns rotation into drift of frame I."""
    bias: QuaternionFilterSettings = QuaternionFilterSettings(turn_horizontal=True)
    """The filter run both ways for the rests and turns (and, with drift=None, the bias); its
    bias prior, drift and temperature coefficient bound are the drift smoother's too (the
    bound's uniform σ, bound/√3, as the filter's own prior: drift_smoother's docstring). Its
    turns need the accelerometer's excess horizontal (``turn_horizontal``, as the
    `quaternion` method's do): without it flight seed 27's climb while yawing (80.7–85.8 s)
    was taken for a coordinated turn and its accelerometer left out, inclination RMSE 1.038°
    against offline VQF's 0.415° (0.361° with it)."""
    drift: DriftSmootherSettings | None = DEFAULT_DRIFT
    """The drift smoother of the bias; None: the two passes' Kalman estimates combined."""


DEFAULT_SMOOTHER = SmootherSettings()


def _unit_mean(a: np.ndarray, b: np.ndarray, w: float | np.ndarray) -> np.ndarray:
    """((1 − w)·a + w·b) normalised row by row (N×3), computed in a's memory: a and b (both
    the caller's temporaries) are overwritten (no N×3 temporaries; issue 19 item 5)."""
    w = np.asarray(w, float)
    if w.ndim:
        w = w[:, None]
    np.multiply(1 - w, a, out=a)
    np.multiply(w, b, out=b)
    np.add(a, b, out=a)
    return np.divide(a, np.linalg.norm(a, axis=1, keepdims=True), out=a)


def _reverse(gyro: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gyro and times for a pass backward in time: in reversed time the step that ends at
    sample k starts at k+1, whose reading covers it, and turns the other way."""
    g_next = np.vstack([gyro[1:], gyro[-1:]])
    # contiguous times: the filter would copy a reversed view (memory, issue 19 item 5)
    return -g_next[::-1], np.ascontiguousarray((t[-1] - t)[::-1])


def _reversed_rows(x: np.ndarray | Rows, n: int | None = None) -> Rows:
    """Rows a … z−1 of :func:`_reverse`'s gyro (``x`` N×3: −x[N−1], then −x[N−j] at row j),
    made on demand for :func:`filter_blocks` instead of held (24 B per sample); ``x`` may be
    a function of (a, z) giving its rows (``n`` its length)."""
    if callable(x):
        assert n is not None
        get: Rows = x
    else:
        arr = x
        n = len(arr)

        def get(a: int, z: int) -> np.ndarray:
            return arr[a:z]
    m = n  # a plain int for the closure (n is int | None to the type checker)

    def rows(a: int, z: int) -> np.ndarray:
        out = np.empty((z - a, 3))
        lo = max(a, 1)
        if z > lo:
            np.negative(get(m - z + 1, m - lo + 1)[::-1], out=out[lo - a:])
        if a == 0:
            np.negative(get(m - 1, m)[0], out=out[0])
        return out
    return rows


class _BiasArrays:
    """A bias and its σ held as arrays (N×3), with :class:`BiasTrajectory`'s row methods."""

    def __init__(self, bias: np.ndarray, sigma: np.ndarray) -> None:
        self.bias, self.sigma = bias, sigma

    def __len__(self) -> int:
        return len(self.bias)

    def rows(self, a: int, z: int) -> np.ndarray:
        return self.bias[a:z]

    def at(self, idx: np.ndarray) -> np.ndarray:
        return self.bias[idx]

    def sigma_rows(self, a: int, z: int) -> np.ndarray:
        return self.sigma[a:z]

    def sigma_at(self, idx: np.ndarray) -> np.ndarray:
        return self.sigma[idx]


BiasSource = BiasTrajectory | _BiasArrays
""":func:`_offline_bias`'s bias: node values interpolated on demand, or arrays."""


def _still_start_reversed(gyro: np.ndarray, accel: np.ndarray, rate_hz: float
                          ) -> StillStart | None:
    """:func:`still_start` of :func:`_reverse`'s gyro and the reversed accelerometer, from the
    rows it reads only (:func:`still_start_reads`)."""
    m = still_start_reads(len(gyro), rate_hz)
    if m < len(gyro):
        return still_start(_reversed_rows(gyro)(0, m), accel[::-1], rate_hz)
    return still_start(_reverse(gyro, np.zeros(len(gyro)))[0], accel[::-1], rate_hz)


def offline_bias(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                 s: SmootherSettings = DEFAULT_SMOOTHER, temp: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bias trajectory (N×3) and its 1σ (N×3), rad/s, and the turns to leave out (N, either
    pass): the drift smoother's (``s.drift``) or the forward and backward Kalman bias
    estimates combined by inverse variance."""
    bias, sigma, turns, _ = _offline_bias(gyro, accel, t, rate_hz, s, temp)
    src = _source(bias, sigma)
    n = len(t)
    return (np.array(src.rows(0, n)), np.array(src.sigma_rows(0, n)), turns)


def _source(bias: np.ndarray | BiasTrajectory, sigma: np.ndarray | None) -> BiasSource:
    """:func:`_offline_bias`'s bias and σ as a :data:`BiasSource`."""
    if isinstance(bias, BiasTrajectory):
        return bias
    assert sigma is not None
    return _BiasArrays(np.asarray(bias, float), np.asarray(sigma, float))


def _offline_bias(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                  s: SmootherSettings, temp: np.ndarray | None
                  ) -> tuple[np.ndarray | BiasTrajectory, np.ndarray | None, np.ndarray,
                             np.ndarray]:
    """:func:`offline_bias` and the gyro's scale error S (3×3) the drift smoother found: the
    bias and σ as arrays (N×3), or the drift smoother's as a :class:`BiasTrajectory` (σ
    None: the trajectory's)."""
    drift = s.drift is not None and len(t) >= 3
    bias, sigma, turns, rest, b0 = _two_passes(gyro, accel, t, rate_hz, s, temp,
                                               combine=not drift)
    if not drift:
        assert bias is not None and sigma is not None
        return bias, sigma, turns, np.zeros((3, 3))
    assert s.drift is not None
    qs = s.bias
    release()  # the passes' freed heap back to the system (imucal._memory)
    if b0 is not None:
        guess = b0
    else:
        assert bias is not None
        guess = np.median(bias, axis=0)
    del bias, sigma  # not held while the drift smoother runs (memory, issue 19 item 5)
    tr = drift_trajectory(gyro, accel, t, rate_hz, guess, rest, turns, s.tau_s,
                          np.full(3, math.radians(qs.bias_sigma_init_dps)),
                          math.radians(qs.bias_tempco_dps_per_c) / math.sqrt(3.0), temp, s.drift)
    return tr, None, turns, tr.scale


def _two_passes(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                s: SmootherSettings, temp: np.ndarray | None, combine: bool = True
                ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray, np.ndarray,
                           np.ndarray | None]:
    """The quaternion filter forward and backward: their bias estimates combined by inverse
    variance (N×3) and its 1σ (N×3), the turns (N), the rests of either pass (N), and the
    still start's bias (3, None when the recording starts in motion). ``combine`` False:
    the combination (and its σ) only when the recording starts in motion (None, None else:
    the drift smoother then starts from the still start's bias; 48 B per sample).

    Memory (issue 19 item 5): both passes run a block at a time (:func:`filter_blocks`) and
    keep only what is used — not their attitudes; the backward pass's inputs are views or made
    a block at a time, and its bias and σ go into the combination block by block, computed in
    place with the operations, row by row, of
    bias = (wf·b_f + wb·b_b)/(wf + wb), wf = 1/σ_f², wb = 1/σ_b², σ = 1/√(wf + wb)."""
    n = len(t)
    if n < 3:
        return (np.zeros((n, 3)), np.full((n, 3), np.inf), np.zeros(n, bool),
                np.zeros(n, bool), None)
    st = still_start(gyro, accel, rate_hz)
    b0, s0 = (None, None) if st is None else (st.bias_rad_s, st.sigma_rad_s)
    combine = combine or b0 is None
    f_bias = wf = None
    if combine:
        f_bias, wf = np.empty((n, 3)), np.empty((n, 3))
    f_rest, f_turn = np.empty(n, bool), np.empty(n, bool)
    for a, z, r in filter_blocks(gyro, accel, t, initial_attitude(accel, rate_hz), s.bias, b0,
                                 s0, temp=temp):
        if f_bias is not None and wf is not None:
            f_bias[a:z], wf[a:z] = r.bias, r.bias_sigma
        f_rest[a:z], f_turn[a:z] = r.rest, r.turning
    if f_bias is not None and wf is not None:
        np.square(wf, out=wf)
        np.divide(1.0, wf, out=wf)
        np.multiply(wf, f_bias, out=f_bias)
    tr = np.ascontiguousarray((t[-1] - t)[::-1])
    ar = accel[::-1]
    st = _still_start_reversed(gyro, accel, rate_hz)
    b1, s1 = (None, None) if st is None else (st.bias_rad_s, st.sigma_rad_s)
    b_rest, b_turn = np.empty(n, bool), np.empty(n, bool)
    last: tuple[np.ndarray, np.ndarray] | None = None
    # the backward pass's bias at reversed sample j belongs to the step that ends at k = N−1−j,
    # whose reading is sample k+1: shift back by one (row k takes j = N−2−k; the last row
    # j = 0), and turn the sign
    for a, z, r in filter_blocks(_reversed_rows(gyro), ar, tr, initial_attitude(ar, rate_hz),
                                 s.bias, b1, s1,
                                 temp=None if temp is None else np.asarray(temp)[::-1]):
        b_rest[a:z], b_turn[a:z] = r.rest, r.turning
        if f_bias is None or wf is None:
            continue
        if a == 0:
            last = (-r.bias[0], r.bias_sigma[0].copy())
        zz = min(z, n - 1)
        if zz > a:
            rows = slice(n - 1 - zz, n - 1 - a)
            _combine(f_bias[rows], wf[rows], np.negative(r.bias[:zz - a][::-1]),
                     r.bias_sigma[:zz - a][::-1].copy())
    if f_bias is not None and wf is not None:
        assert last is not None
        _combine(f_bias[-1:], wf[-1:], last[0][None, :], last[1][None, :])
    turns = turn_mask(f_turn, t, s.bias) | turn_mask(b_turn, tr, s.bias)[::-1]
    rest = f_rest | b_rest[::-1]
    return f_bias, wf, turns, rest, b0


def _combine(f: np.ndarray, wf: np.ndarray, bb: np.ndarray, wb: np.ndarray) -> None:
    """Rows of :func:`_two_passes`' combination: ``f`` holds wf·b_f and ``wf`` 1/σ_f² (in
    place: the combined bias and its σ), ``bb`` b_b, ``wb`` σ_b (both overwritten)."""
    np.square(wb, out=wb)
    np.divide(1.0, wb, out=wb)
    np.multiply(wb, bb, out=bb)
    np.add(f, bb, out=f)
    np.add(wf, wb, out=wf)
    np.divide(f, wf, out=f)
    np.sqrt(wf, out=wf)
    np.divide(1.0, wf, out=wf)


def zero_phase(gyro, accel, t, rate_hz, bias, tau_s: float,
               leave_out: np.ndarray | None = None, up: np.ndarray | None = None,
               w: float = 0.0) -> np.ndarray:
    """The zero-phase estimate (module docstring); needs regular sampling for the filter.
    ``leave_out`` (N): samples whose accelerometer is replaced, in frame I, by the
    interpolation between its neighbours (coordinated turns). ``bias``: 3, N×3, or a
    function of (a, z) giving its rows. ``up`` (N×3, overwritten): a vertical to blend in
    with weight ``w`` (:func:`smooth`'s forward–backward one), row by row.

    Memory (issue 19 item 5): frame I is integrated a block at a time (twice: for the
    rotated accelerometer, then to turn its vertical), the rotated accelerometer low-passed
    forward as it is made and backward in place, in the first three columns of the result,
    whose rows are then written a block at a time: one N×4 (the result) instead of frame I,
    the rotated accelerometer and the result (every value its row's own, the filter's state
    carried: :func:`zero_phase_whole`'s values to the bit)."""
    n = len(t)
    t = np.ascontiguousarray(t, float)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q = np.empty((n, 4))
    lp = q[:, :3]
    interp = leave_out is not None and bool(leave_out.any()) and not bool(leave_out.all())
    if interp or n <= 12:
        a_i = np.empty((n, 3))
        for s, e, qb in strapdown_blocks(gyro, t, q0, bias):
            a_i[s:e] = kernels.rotate(qb, accel[s:e])
        if interp:
            assert leave_out is not None
            keep = ~leave_out
            tk = t[keep]
            for c in range(3):
                lp[:, c] = np.interp(t, tk, a_i[keep, c])
            del keep, tk
        else:
            lp[:] = a_i
        del a_i
        lowpass_two_way(lp, rate_hz, tau_s, out=lp)
    else:
        sos = butter_sos(rate_hz, tau_s)
        n0 = max(1, int(math.ceil(tau_s * rate_hz)))
        m0 = min(n, n0)  # the start: the mean of the first n0 rows, row-major
        x0 = np.concatenate([kernels.rotate(qb, accel[s:e]) for s, e, qb
                             in strapdown_blocks(gyro[:m0], t[:m0], q0, bias)])
        zi0 = iir.sos_initial_state(sos)[:, :, None]
        zi = zi0 * x0.mean(axis=0)
        del x0
        for s, e, qb in strapdown_blocks(gyro, t, q0, bias):
            _, zi = iir.sosfilt(sos, kernels.rotate(qb, accel[s:e]), zi, out=lp[s:e])
        _backward_pass(sos, zi0, lp)
    for s, e, qb in strapdown_blocks(gyro, t, q0, bias):
        q[s:e] = kernels.align_vertical(qb, np.array(lp[s:e]))
        if up is not None:
            q[s:e] = kernels.turn_vertical(q[s:e], _unit_mean(kernels.up_in_sensor(q[s:e]),
                                                              up[s:e], w))
    return q


def zero_phase_whole(gyro, accel, t, rate_hz, bias, tau_s: float,
                     leave_out: np.ndarray | None = None) -> np.ndarray:
    """:func:`zero_phase` from frame I (N×4) and the rotated accelerometer (N×3) held whole:
    its plain version, kept for the test that they agree."""
    q_i = strapdown(gyro, t, np.array([1.0, 0.0, 0.0, 0.0]), bias=bias)  # no N×3 gyro − bias
    a_i = kernels.rotate(q_i, accel)
    if leave_out is not None and leave_out.any() and not leave_out.all():
        keep = ~leave_out
        a_i = np.stack([np.interp(t, t[keep], a_i[keep, c]) for c in range(3)], axis=1)
        del keep
    lp = np.ascontiguousarray(lowpass_two_way(a_i, rate_hz, tau_s, out=a_i))
    del a_i
    for a in range(0, len(q_i), quat.BLOCK):
        q_i[a:a + quat.BLOCK] = kernels.align_vertical(q_i[a:a + quat.BLOCK],
                                                        lp[a:a + quat.BLOCK])
    return q_i


def lowpass_two_way(x: np.ndarray, rate_hz: float, tau_s: float,
                    out: np.ndarray | None = None) -> np.ndarray:
    """x (N×3) low-passed forward and backward: second-order Butterworth at √2/(2πτ), started
    at the mean of the first τ (:func:`_filtfilt`, a block at a time: :func:`_filtfilt_blocks`,
    into ``out``, which may be x itself; None: a new column-major N×3); x itself when too
    short."""
    if len(x) <= 12:
        return x
    return _filtfilt_blocks(butter_sos(rate_hz, tau_s), x, max(1, int(math.ceil(tau_s * rate_hz))),
                            out)


def butter_sos(rate_hz: float, tau_s: float) -> np.ndarray:
    """:func:`lowpass_two_way`'s filter: second-order Butterworth at √2/(2πτ) (at most 0.45
    of the rate), as second-order sections: ``scipy.signal.butter(2, fc, fs=rate_hz,
    output="sos")`` to the bit, without importing scipy.signal (:mod:`imucal.algo.iir`)."""
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau_s)
    return iir.butter2_sos(min(fc, 0.45 * rate_hz), rate_hz)


def _filtfilt(sos: np.ndarray, x: np.ndarray, n0: int) -> np.ndarray:
    """Forward then backward low-pass of x (N×3) without padding: the forward pass starts
    steady at the mean of the first n0 samples (one sample, vibrating, would be seen for
    seconds: 0.82° RMSE over a vibrating still start against 0.04° this way), the backward
    pass steady at the forward pass's last output. (The whole-array version of
    :func:`_filtfilt_blocks`, kept for the test that they agree; by ``scipy.signal``'s
    sosfilt, so that test also holds :mod:`imucal.algo.iir`'s kernels to scipy's.)"""
    from scipy import signal

    zi = signal.sosfilt_zi(sos)[:, :, None]
    y, _ = signal.sosfilt(sos, x, axis=0, zi=zi * x[:n0].mean(axis=0))
    y, _ = signal.sosfilt(sos, y[::-1], axis=0, zi=zi * y[-1])
    return y[::-1]


def _filtfilt_blocks(sos: np.ndarray, x: np.ndarray, n0: int, out: np.ndarray | None = None,
                     block: int = 1 << 16) -> np.ndarray:
    """:func:`_filtfilt` a block of rows at a time, the filter's state carried from block to
    block (forward from the first, backward from the last): the same values to the bit, into
    ``out`` (N×3; x itself allowed; None: a new one laid out column-major, as sosfilt's output
    is), with a block's temporaries instead of ≈ 72 B per sample (issue 19 item 5)."""
    n = len(x)
    zi0 = iir.sos_initial_state(sos)[:, :, None]
    # the start's mean over the first n0 rows laid out row-major whatever x's layout (a copy of
    # those rows only when x is column-major): the layout decides the order the mean adds in
    zi = zi0 * np.ascontiguousarray(x[:n0]).mean(axis=0)
    if out is None:
        out = np.empty((x.shape[1], n)).T
    for a in range(0, n, block):
        _, zi = iir.sosfilt(sos, x[a:a + block], zi, out=out[a:a + block])
    _backward_pass(sos, zi0, out, block)
    return out


def _backward_pass(sos: np.ndarray, zi0: np.ndarray, out: np.ndarray, block: int = 1 << 16
                   ) -> None:
    """:func:`_filtfilt_blocks`' backward pass over ``out`` (the forward pass's output), in
    place, a block at a time from the last, steady at its last row (each block's rows
    reversed, a view: filtered in place)."""
    zi = zi0 * out[-1]
    for z in range(len(out), 0, -block):
        a = max(0, z - block)
        rows = out[a:z][::-1]
        _, zi = iir.sosfilt(sos, rows, zi, out=rows)


def pass_weights(t: np.ndarray, still_first: bool, still_last: bool, tau_s: float,
                 a: int = 0, z: int | None = None) -> np.ndarray:
    """The backward pass's weight against the forward one at every sample (N), by inverse
    variance: a pass that starts from an alignment at rest is as good from its first sample
    on; one that starts in motion (its first attitude from an accelerometer that carries the
    motion) has an error that its low-pass forgets as exp(−t/τ) (the Butterworth's envelope),
    so its variance is taken as σ²·(1 + R·exp(−2t/τ)) with R = 10⁴ (its start 100× worse
    than a converged pass), against σ² for a converged one. ``a``, ``z``: those samples'
    weights only (every one its own)."""
    def var(ts: np.ndarray, still: bool) -> np.ndarray:
        if still:
            return np.ones_like(ts, dtype=float)
        return 1.0 + 1e4 * np.exp(-2.0 * np.maximum(ts, 0.0) / tau_s)

    tt = t[a:z]
    vf, vb = var(tt - t[0], still_first), var(t[-1] - tt, still_last)
    return np.broadcast_to(vf / (vf + vb), tt.shape).astype(float)


def forward_backward(gyro, accel, t, rate_hz, bias, tau_s: float) -> np.ndarray:
    """Average vertical of the quaternion filter run forward and backward in time, weighted
    by :func:`pass_weights`: the attitude (N×4). :func:`forward_backward_vertical` is its
    vertical (all :func:`smooth` uses of it) without the attitudes."""
    qs = QuaternionFilterSettings(tau_s=tau_s)
    rev = slice(None, None, -1)
    gr, tr = _reverse(gyro, t)
    still_last = still_start(gr, accel[rev], rate_hz) is not None
    br = _reverse(bias, t)[0]
    qb = run_quaternion_filter(gr, accel[rev], tr, initial_attitude(accel[rev], rate_hz), qs,
                               bias=br).q
    del br, gr, tr
    up_b = kernels.up_in_sensor(qb)[rev]
    del qb
    qf = run_quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz), qs,
                               bias=bias).q
    wb = pass_weights(t, still_start(gyro, accel, rate_hz) is not None, still_last, tau_s)
    u = _unit_mean(kernels.up_in_sensor(qf), up_b, wb)
    del up_b, wb
    return kernels.turn_vertical(qf, u)


def forward_backward_vertical(gyro, accel, t, rate_hz, bias: np.ndarray | Rows,
                              tau_s: float) -> np.ndarray:
    """``up_in_sensor(forward_backward(…))`` (N×3), both passes a block at a time
    (:func:`filter_blocks`, their inputs views or made a block at a time): the backward pass
    kept only as its vertical, the forward pass's blocks blended with it and turned at once —
    every value is its row's own, so these are forward_backward's to the bit with one N×3
    array instead of the two passes' attitudes and reversed inputs (issue 19 item 5).
    ``bias``: N×3, or a function of (a, z) giving its rows."""
    n = len(t)
    qs = QuaternionFilterSettings(tau_s=tau_s)
    ar = accel[::-1]
    still_last = _still_start_reversed(gyro, accel, rate_hz) is not None
    up = np.empty((n, 3))
    tr = np.ascontiguousarray((t[-1] - t)[::-1])
    for a, z, r in filter_blocks(_reversed_rows(gyro), ar, tr, initial_attitude(ar, rate_hz),
                                 qs, bias=_reversed_rows(bias, n)):
        up[n - z:n - a] = kernels.up_in_sensor(r.q)[::-1]  # reversed row j is sample N−1−j
    del tr
    still_first = still_start(gyro, accel, rate_hz) is not None
    for a, z, r in filter_blocks(gyro, accel, t, initial_attitude(accel, rate_hz), qs,
                                 bias=bias):  # the weights a block at a time (8 B per sample)
        u = _unit_mean(kernels.up_in_sensor(r.q), up[a:z],
                       pass_weights(t, still_first, still_last, tau_s, a, z))
        up[a:z] = kernels.up_in_sensor(kernels.turn_vertical(r.q, u))
    return up


def bias_power(sigma_rows: Rows, n: int) -> float | None:
    """The mean of |σ|² over the rows whose σ is finite (:func:`blend_weight`'s bias error;
    0 without a finite σ), from ``sigma_rows(a, z)`` a block at a time: each row's |σ|² its
    own, their mean over the one array of them, as the whole array gave it."""
    parts, finite = [], False
    for a in range(0, n, quat.BLOCK):
        blk = sigma_rows(a, min(n, a + quat.BLOCK))
        fin = np.isfinite(blk)
        finite = finite or bool(fin.any())
        parts.append(np.sum(np.square(blk[fin.all(axis=1)]), axis=1))
    return float(np.mean(np.concatenate(parts))) if finite else 0.0


def blend_weight(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                 bias: np.ndarray | Rows, tau_s: float, gyro_scale_sigma: float,
                 bias_sigma: np.ndarray | None = None, bias_time_s: float = 100.0,
                 bias_sq: float | None = None) -> float:
    """The weight w of the forward–backward estimate that minimises the expected tilt error.

    In frame I both estimates are linear filters of the accelerometer's direction x (its two
    components across the mean vertical): the zero-phase one |H|² = 1/(1+Ω⁴), the
    forward–backward one Re H = (1−Ω²)/(1+Ω⁴) (H the Butterworth low-pass, Ω = ω/ω_c); the
    blend F = (1 − wΩ²)/(1+Ω⁴). x = v + n: v the drift of frame I (gyro errors), n the linear
    acceleration over g. The error power ∫|1−F|²S_v + |F|²S_n is quadratic in w; with
    S_v + S_n = S_x (measured, Welch) its minimum is
        w = ∫Ω²(S_x − (1+Ω⁴)S_v)/(1+Ω⁴)² / ∫Ω⁴S_x/(1+Ω⁴)²,
    clipped to [0, 1]. S_v is modelled as the rotation's angle spectrum times the gyro's scale
    uncertainty σ_k²: S_ω/ω² · σ_k², ω the rate in frame I about its horizontal axes (a scale
    error of the rotation about the vertical turns frame I about the vertical, which tilts
    nothing: counting a flight's yaw turns as drift made the weight depend on whatever tilt
    drift a wrong bias added) (a sensor that turns a lot drifts in frame I by its scale
    error; one that translates little gains from the forward-backward estimate's steeper
    rejection of linear acceleration near ω_c, one that turns loses by its slower rejection
    of the drift below it). ``bias``: N×3 (or 3), or a function of (a, z) giving its rows;
    the bias error from ``bias_sigma`` (N×3), or ``bias_sq`` (its :func:`bias_power`)."""
    n = len(t)
    if n < 64 or tau_s <= 0:
        return 0.0
    if bias_sigma is not None:
        bias_sq = bias_power(lambda a, z: bias_sigma[a:z], len(bias_sigma))
    # frame I a block at a time, twice (memory, issue 19 item 5: no N×4; every row its own)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    u = np.empty((n, 3))  # the accelerometer's direction in frame I (C-contiguous, as it was)
    for a, z, qb in strapdown_blocks(gyro, t, q0, bias):
        a_i = kernels.rotate(qb, accel[a:z])
        u[a:z] = np.divide(a_i, np.maximum(np.linalg.norm(a_i, axis=1, keepdims=True), 1e-9),
                           out=a_i)
    del a_i
    across = _across_vertical(u)
    if across is None:
        return 0.0
    m, x = across
    del u
    r = _decimation(rate_hz, tau_s, n)
    fs_d = rate_hz / r
    x = _decimate(x, r)
    seg = min(len(x), int(60.0 * fs_d))
    f, px = iir.welch(x, fs_d, seg)
    del x
    _, pg = iir.welch(_horizontal_rate_decimated(gyro, t, bias, m, r), fs_d, seg)
    return _weight(f, px, pg, tau_s, gyro_scale_sigma, bias_sq, bias_time_s)


def _horizontal_rate_decimated(gyro: np.ndarray, t: np.ndarray, bias: np.ndarray | Rows,
                               m: np.ndarray, r: int) -> np.ndarray:
    """:func:`_decimate` of the rate in frame I less its part about the vertical m (it turns
    frame I, no tilt), for :func:`blend_weight`. Made a column at a time, one strapdown pass
    (a block at a time) per column, each column decimated alone into the decimated array's
    column: one N-long column and the decimation's two beside it at a time, not the N×3 rate
    and them (memory, issue 19 item 5: this was the smoother's peak, 144 of the 190 bytes a
    sample at 1 h of 1 kHz); every value is the one the whole N×3 rate gave, to the bit."""
    n = len(t)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])

    def rates(cols):  # yields (a, z, the horizontal rate's rows a … z−1 in the columns cols)
        for a, z, qb in strapdown_blocks(gyro, t, q0, bias):
            w_i = kernels.rotate(qb, gyro[a:z] - (bias(a, z) if callable(bias)
                                                  else bias[a:z] if np.ndim(bias) == 2
                                                  else bias))
            p_m = np.einsum("nj,j->n", w_i, m)
            for c in cols:
                w_i[:, c] -= p_m * m[c]
            yield a, z, w_i

    if r <= 1:  # not decimated: the rate itself (_decimate returns it as it is)
        w_h = np.empty((n, 3))
        for a, z, w_i in rates(range(3)):
            w_h[a:z] = w_i
        return w_h
    out = np.empty((3, len(range(0, n, r)))).T  # _decimate's layout (column-major)
    col = np.empty((n, 1))
    for c in range(3):
        for a, z, w_i in rates((c,)):
            col[a:z, 0] = w_i[:, c]
        out[:, c] = _decimate(col, r)[:, 0]
    return out


def blend_weight_whole(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                       bias: np.ndarray, tau_s: float, gyro_scale_sigma: float,
                       bias_sigma: np.ndarray | None = None, bias_time_s: float = 100.0
                       ) -> float:
    """:func:`blend_weight` from frame I (N×4) held whole and :func:`decimate_whole`: its
    plain version, kept for the test that they agree."""
    n = len(t)
    if n < 64 or tau_s <= 0:
        return 0.0
    q_i = strapdown(gyro, t, np.array([1.0, 0.0, 0.0, 0.0]), bias=bias)  # no N×3 gyro − bias
    a_i = kernels.rotate(q_i, accel)
    # in a_i's memory (rotate's output, C-contiguous, the quotient's layout): issue 19 item 5
    u = np.divide(a_i, np.maximum(np.linalg.norm(a_i, axis=1, keepdims=True), 1e-9), out=a_i)
    across = _across_vertical(u)
    if across is None:
        return 0.0
    m, x = across
    del u, a_i
    r = _decimation(rate_hz, tau_s, n)
    fs_d = rate_hz / r
    x = decimate_whole(x, r)
    seg = min(len(x), int(60.0 * fs_d))
    f, px = iir.welch(x, fs_d, seg)
    del x
    w_i = np.empty((n, 3))  # the rate in frame I, a block at a time; about its vertical m
    for a in range(0, n, quat.BLOCK):
        rows = slice(a, a + quat.BLOCK)
        w_i[rows] = kernels.rotate(q_i[rows], gyro[rows] - (bias[rows] if np.ndim(bias) == 2
                                                             else bias))
    del q_i
    p_m = np.einsum("nj,j->n", w_i, m)
    w_h = w_i  # less its part about the vertical m, in place: it turns frame I, no tilt
    for c in range(3):
        w_h[:, c] -= p_m * m[c]
    del p_m
    _, pg = iir.welch(decimate_whole(w_h, r), fs_d, seg)
    sb2 = None
    if bias_sigma is not None:  # the bias error's power, the whole array's mean of |σ|²
        sb2 = float(np.mean(np.sum(np.square(bias_sigma[np.isfinite(bias_sigma).all(axis=1)]),
                                   axis=1))) if np.isfinite(bias_sigma).any() else 0.0
    return _weight(f, px, pg, tau_s, gyro_scale_sigma, sb2, bias_time_s)


def _across_vertical(u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(m, x) of :func:`blend_weight`: m the mean vertical of the directions u (N×3) in frame
    I, x (N×2) their components across it; None when u has no mean direction."""
    m = u.mean(axis=0)
    if not np.linalg.norm(m) > 0:
        return None
    m = m / np.linalg.norm(m)
    e1 = np.cross(m, [1.0, 0.0, 0.0] if abs(m[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(m, e1)
    # einsum, not BLAS (its threads stall on a loaded machine: 0.09–0.4 s per product at 1 M)
    return m, np.einsum("nj,kj->nk", u, np.stack([e1, e2]))


def _decimation(rate_hz: float, tau_s: float, n: int) -> int:
    """Rows per decimated row for :func:`blend_weight`'s spectra. They only matter up to a few
    tens of ω_c (above it every term of the integrals falls as Ω⁻² or faster): taken at
    fs_d ≈ 100 f_c after an anti-alias low-pass (:func:`_decimate`, its response at f_c
    1 − 4·10⁻⁴; BROAD's 100 Hz: 13× fewer samples for Welch, its 60 s resolution kept)."""
    return max(1, min(int(rate_hz // (100.0 * math.sqrt(2.0) / (2.0 * math.pi * tau_s))),
                      n // 256))


def _weight(f: np.ndarray, px: np.ndarray, pg: np.ndarray, tau_s: float,
            gyro_scale_sigma: float, bias_sq: float | None, bias_time_s: float) -> float:
    """:func:`blend_weight`'s w from the Welch spectra (frequencies f, Hz) of x (px) and of the
    horizontal rate in frame I (pg), and the bias error's power ``bias_sq`` (None: none)."""
    w = 2.0 * math.pi * f[1:]
    sx = px[1:].sum(axis=1)
    sv = gyro_scale_sigma ** 2 * pg[1:].sum(axis=1) / w ** 2
    if bias_sq is not None:  # the bias error, Gauss–Markov over bias_time_s, integrated
        sv = sv + 2.0 * bias_sq * bias_time_s / (1.0 + (w * bias_time_s) ** 2) / w ** 2 / (
            2 * math.pi)
    om2 = (w * tau_s / math.sqrt(2.0)) ** 2  # Ω², ω_c = √2/τ
    d = (1.0 + om2 ** 2) ** 2
    den = float(np.sum(om2 ** 2 * sx / d))
    if not den > 0:
        return 0.0
    return float(np.clip(np.sum(om2 * (sx - (1.0 + om2 ** 2) * sv) / d) / den, 0.0, 1.0))




def _decimate(x: np.ndarray, r: int, passes: int = 4) -> np.ndarray:
    """x (N×C) low-passed by ``passes`` centred moving means of r rows (sidelobes below
    0.22⁴ ≈ 2·10⁻³: vibration folded into the low frequencies stays out) and every r-th row
    kept. Memory (issue 19 item 5): a column at a time, each pass's running sum made a chunk
    at a time without the padded copy, its means written over it: two N-long columns besides
    x instead of three N×C (each sum and mean the one :func:`decimate_whole` forms, to the
    bit)."""
    if r <= 1:
        return x
    h = r // 2
    # laid out column-major: not C-contiguous, as the strided rows of decimate_whole are not
    # (the PSD's segment means, iir.welch, add in another order for a C-contiguous input)
    out = np.empty((x.shape[1], len(range(0, len(x), r)))).T
    for c in range(x.shape[1]):
        y = x[:, c]
        for _ in range(passes):
            y = _moving_mean(y, r, h)
        out[:, c] = y[::r]
    return out


def _moving_mean(y: np.ndarray, r: int, h: int, chunk: int = 1 << 16) -> np.ndarray:
    """One pass of :func:`decimate_whole` on a column: the centred mean of r values, the ends
    held (the cumulative sum of y padded by h copies of its first value and r − 1 − h of its
    last, continued chunk by chunk; the means written over the sums as they are read)."""
    n = len(y)
    c = np.empty(n + r)
    c[0] = 0.0
    pos = 1
    pieces = [np.full(h, y[0])] + [y[a:a + chunk] for a in range(0, n, chunk)] \
        + [np.full(r - 1 - h, y[-1])]
    for p in pieces:
        k = len(p)
        if not k:
            continue
        if pos == 1:  # the first sum is the first value itself, as cumsum's is
            np.cumsum(p, out=c[1:1 + k])
        else:  # continued from the last sum: the same additions in the same order
            c[pos:pos + k] = np.cumsum(np.concatenate(([c[pos - 1]], p)))[1:]
        pos += k
    for a in range(0, n, chunk):  # each mean reads sums not yet overwritten
        b = min(n, a + chunk)
        c[a:b] = (c[a + r:b + r] - c[a:b]) / r
    return c[:n]


def decimate_whole(x: np.ndarray, r: int, passes: int = 4) -> np.ndarray:
    """x (N×C) low-passed by ``passes`` centred moving means of r rows (sidelobes below
    0.22⁴ ≈ 2·10⁻³: vibration folded into the low frequencies stays out) and every r-th row
    kept: :func:`_decimate` on the whole array at once (its plain version, kept for the test
    that they agree)."""
    if r <= 1:
        return x
    y = x
    h = r // 2
    for _ in range(passes):  # centred, the ends held (the length kept: Welch's segments too)
        c = np.zeros((len(y) + r, y.shape[1]))
        np.cumsum(np.pad(y, ((h, r - 1 - h), (0, 0)), mode="edge"), axis=0, out=c[1:])
        y = (c[r:] - c[:-r]) / r
    return y[::r]


def smooth(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
           settings: SmootherSettings = DEFAULT_SMOOTHER,
           with_sigma: bool = False, temp: np.ndarray | None = None,
           bias_rows: np.ndarray | None = None):
    """Offline attitude (N×4) and the gyro bias trajectory used (N×3, rad/s); with
    ``with_sigma`` also the bias' 1σ (N×3, rad/s). ``temp`` (N, °C): the sensor's
    temperature (its changes open the bias estimate). ``bias_rows`` (sample indices): the
    bias and σ at those rows only (the same values). Memory (issue 19 item 5): the drift
    smoother's bias and σ are made from its node values where they are used, a block at a
    time (:class:`BiasTrajectory`), not held as N×3 arrays."""
    gyro = np.asarray(gyro, float)
    accel = np.asarray(accel, float)
    t = np.asarray(t, float)
    n = len(t)
    b_out, s_out, turns, scale = _offline_bias(gyro, accel, t, rate_hz, settings, temp)
    src = _source(b_out, s_out)
    del b_out, s_out
    # each phase's freed heap back to the system before the next (imucal._memory)
    release()
    w = settings.weight_fb
    if w is None:
        w = min(settings.weight_fb_max, blend_weight(
            gyro, accel, t, rate_hz, src.rows, settings.tau_s, settings.gyro_scale_sigma,
            None, settings.bias.bias_forgetting_s, bias_sq=bias_power(src.sigma_rows, n)))
    # the forward–backward estimate's vertical before the zero-phase attitude, which is
    # then not held while the filter runs both ways (memory, issue 19 item 5)
    up_fb = None
    release()
    if w > 0:
        up_fb = forward_backward_vertical(gyro, accel, t, rate_hz, src.rows, settings.tau_s)
        release()
    # up_fb blended into the zero-phase attitude's rows as they are made
    q = zero_phase(gyro, accel, t, rate_hz, src.rows, settings.tau_s, turns, up_fb, w)
    del up_fb
    if bias_rows is not None:
        bias, sigma = src.at(bias_rows), src.sigma_at(bias_rows)
    else:
        bias, sigma = np.array(src.rows(0, n)), np.array(src.sigma_rows(0, n))
    return (q, bias, sigma) if with_sigma else (q, bias)
