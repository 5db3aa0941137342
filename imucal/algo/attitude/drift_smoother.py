"""Gyro bias over a whole recording from the tilt drift it causes: a linear Kalman filter and
Rauch–Tung–Striebel smoother over the drift of the gyro-integrated frame.

Integrate the gyro less a bias guess b̂(t) into a quasi-inertial frame I (q_i; R_i the sensor →
I rotation). A rate error δω turns frame I against the inertial frame at R_i·δω, so the
vertical seen in frame I drifts: v(t) ≈ v₀ + θ(t) × v₀ with θ̇ = R_i(t)·δω(t). The
accelerometer rotated into frame I and low-passed forward and backward (linear accelerations
average out there, as in the smoother's zero-phase estimate) measures the horizontal part of
v(t) at nodes ``step_s`` apart; at rest the gyro measures the bias directly. Coordinated turns
(and ``turn_margin_s`` around them) are left out of the low-pass by normalised convolution,
so a hover of a few seconds between two turns still measures the tilt the turn before it
integrated, its σ² the recording's over the fraction of its low-pass that is clear of turns
(interpolating across a turn and keeping 2τ clear of it, as before, left no node between turns
3–6 s apart: a drone's z bias went unobserved for minutes). A stretch whose accelerometer
holds one value for 2 s or more (a hover between manoeuvres: :func:`quasi_static_runs`) is a
node of its own measuring the tilt by its mean direction, σ from its batch means with a 1 mrad
floor (an accelerometer's residual bias) scaled by EM: the low-pass keeps some of a
manoeuvre's linear acceleration (a simulated flight's grid nodes 5–15 mrad off, its hovers'
means 0.3), so the tilt a rate error integrates from one hover to the next is seen: the
level sensor's vertical axis shows its bias only by the tilt it integrates while a manoeuvre
tilts it, a few milliradians between hovers. As R_i changes with
the sensor's attitude, a bias error on any sensor axis shows in the horizontal drift sooner or
later, including the part that is vertical at times and turns the heading. The state

    x = (θ (3), c (3), k (3), S (9)),   δω(t) = c(t) + k·(T(t) − T₀) + S·ω(t),

θ the frame's drift, c the bias (a random walk), k its temperature coefficient (constant; with
a temperature only), S the gyro's scale and cross-axis errors (constant), is estimated from the
whole recording, forward and backward. Priors and process noise are the sensor's: the bias
prior without an alignment and the temperature coefficient bound of
:class:`QuaternionFilterSettings` (the smoother passes the uniform's σ within it, bound/√3,
as the quaternion filter's prior is), the gyro's rate random walk (without a temperature the
thermal drift is not modelled: the rests still put the bias where they are) and its angle
random walk in θ (the datasheet's noise density, or the rests' when larger), the datasheet's
scale and cross-axis tolerances (but S's z row off the diagonal held at zero:
``gyro_z_cross_axis_sigma``). S is there because while the sensor turns S·ω tilts frame I
like a bias: without it BROAD's hand-held rotations moved the bias by 6 mrad/s between two
rests that agree. It is a nuisance, not applied to the attitude (applied, it cost inclination
on the simulated flights, whose gyro is calibrated, and on BROAD's fast trials). The
accelerometer's measurement σ is the recording's: maximum likelihood, by EM on the smoothed
residuals, which are taken as Student-t (``accel_dof``: a node's σ² over a weight that EM
estimates with σ), because a manoeuvre's linear acceleration that the low-pass keeps is not
Gaussian: a few nodes 10× off (a drone's 15–42 mrad against its hovers' 1–6) widened every
node's σ under a Gaussian, and the hovers' tilt then weighed too little against the rests to
hold the temperature coefficient (drone seed 2: its vertical one fitted +30 where it is −31
mdeg/s/°C, 16.8° of yaw; weighed, 13.2°). The linearisation is refined by integrating again with the new bias
(``iterations``).

Right or abstains: a direction of the constants (k, S) that the recording does not determine
(in prior-whitened coordinates its posterior variance above half the prior's: the data weigh
less than the datasheet bound) keeps the prior's value, zero, and c is conditioned on that
(the Gaussian posterior given the constants). A warming sensor's vertical axis in level
flight is so held where its rests put it rather than moved by noise; the σ reported stays the
posterior's, so it says that the axis is not known. A rest that the rest of the recording
contradicts (``rest_gate``: its leave-one-out distance) is dropped and the smoother run
without it: the quaternion filter's backward pass, starting in motion with its wide prior,
takes a hover yawing at 2 deg/s for a rest (simulated flight seed 49, 111.9–114.2 s, 36.5
mrad/s off), which held against the still start's rest bent the bias by a temperature
coefficient 25× the datasheet's bound (z 35 mrad/s off at the end, yaw drift 114.3°; 0.54°
without it; its distance 27.9 against the still start's 26.0 with both, 1.3 once it is gone).

Tried for the simulated flights' heading and not kept (issue 13; yaw drift, flight seeds 0–19
tuned on and 20–51 held out; before: 13/20 and 22/32 at or below offline VQF's, summed 39.1°
and 57.3°, the quaternion filter 36.5° and 57.0°). After a calibration, the priors from what
it leaves, as the quaternion filter's tilt anchors take them: S's from the calibration's
matrix 1σ (none for the bench's exact one), the accelerometer's direction error as three
constant states (1σ 1 mrad, H = ph·R_i at each node), the quasi-static nodes' EM scale free
down to 0.1 (their σ with the floor, 1.0–1.6 mrad, is 2–3× their residuals) and the
temperature coefficient's σ the bound/√3: flights 14/20, 32.0° and 26/32, 46.7° — but the
simulated drones (seeds 0–11, 1.5 g) 71.0° → 94.1° (seeds 4, 5: 4.2° → 8.0°, 4.0° → 17.1°).
The flights' gain is S gone; the drones (mean rates of 2–4 deg/s) lose it, though S is fitted
there at 1–1.5 % where the truth is exact: S stands in for something the model lacks, open
(not the gyro's own: its 2 s means less the body-frame truth and the whole bias regress on
the rate with every term within 0.4 % on drone seeds 0, 4, 5 and flight seeds 12, 31, the
largest antisymmetric, as a delay's would be; so frame I's or the accelerometer's side).
S at 0.5 % with the other three: drones 76.4°, flights 12/20, 38.0°; S the datasheet's with
the other three: drones 71.3°, flights 13/20, 38.8°; S's diagonal only, 1 % (drones 0–5):
56.3° against 44.1°. On flights 0–19 alone (with S the datasheet's unless said): the
quasi-static floor at the anchors' 0.65 mrad 14/20, 36.9° (held out 20/32, 56.3°); the scale
free below 1 alone 14/20, 36.3°; never abstaining on the constants (abstain_ratio 1.01)
13/20, 37.6°; abstaining sooner, so that S keeps zero where it is weakly determined
(abstain_ratio 0.2, the rest as kept) 13/20, 39.9°; a rate constant in frame I as three
more states (the Earth's, 7.3e-5 rad/s) on top of the calibrated priors 12/20, 34.6° against
32.5° without.

Kept (issue 13, smooth12): the hovers at 0.3 mrad (``quasi_static_floor_rad``, was 1 mrad),
the angle random walk in θ's process noise (``angle_random_walk_rad_per_sqrt_s``), S's z-row
cross-axis terms not estimated (``gyro_z_cross_axis_sigma``) and the temperature
coefficient's prior σ = bound/√3 (smoother._offline_bias). Why: the quaternion filter knew
the flight's z-bias change (end − start) better than this smoother on 36/52 seeds (sign test
p = 0.008; mean error 0.44 against 0.57 mrad/s) though it is causal. The flight's heading is
its z bias (∫ the vertical bias error reproduces every seed's yaw within 0.1–0.3°), and that
is the still start's plus k_z·ΔT (0.5 °C of warming; c's random walk is 0.22 mrad/s over the
flight): k_z's posterior σ was 1.1–2.6 mrad/s/°C against the prior's 2.79 and the drawn
coefficients' RMS 1.6, its error RMS 1.36 (x 0.51, y 0.56). The hovers measure the vertical
to 0.30 mrad (median; 90 %: 0.61) against the truth but were weighed at ≥ 1 mrad; frame I
integrated with the whole true bias wanders 1.4–3.4 mrad between the first and last hover,
which Q did not hold; and while a manoeuvre tilts the z axis, the only time its bias is seen,
S_zx·ω_x + S_zy·ω_y (prior 2 %) is confounded with it. Figures (smoother yaw ≤ offline
VQF's, summed yaw; flights 0–19 tuned, 20–51 held out, 52–83 fresh simulations used only at
the end; drones seeds 0–11 at 1.5 g; inclination ≤ offline VQF's on every flight throughout,
each seed's within ±0.004°): before 13/20 39.1°, 22/32 57.3°, 23/32 50.5°, drones 71.0°;
kept 13/20 36.9°, 25/32 48.7°, 24/32 50.4°, drones 69.9°; BROAD 5/10 trials, mean 0.5376°
(0.5378° before), the same trials. With the datasheet's random walk only (not the rests'):
25/32 48.6°, 25/32 48.7°, drones 70.0°, but the synthetic hovering test's gyro (3.5e-4
rad/s/√Hz) then trusts the hovers beyond what frame I holds (its seed 2 0.28° against 0.18°
without hovers). The losses left (0, 2, 3, 6, 7, 10, 12; 22, 24, 27, 32, 36, 40, 48) are within
the smoother's own heading σ (∫σ_z dt, 2.3–5.0°; before, every losing seed within 1.21σ):
offline VQF's yaw on the seeds it wins is 0.27σ, on the others 0.84σ — they are the seeds
where it happens to be right, and per seed ≤ offline VQF is not reachable with what the
recording holds about k_z; the smoother told the true k is (44/52).

Tried with them and not kept (same figures: 0–19, 20–51, 52–83 where run, drones):

  * the floor at 0.3 mrad alone: 13/20 36.7°, 20/32 52.3°, 22/32 48.6°, 71.0°; with the
    angle random walk: 13/20 36.7°, 19/32 52.9°, 71.1°; the random walk alone (1 mrad floor):
    13/20 39.2°, 22/32 57.1°, 71.1° (the floor hides it); twice the datasheet's: 12/20 41.4°;
  * the floor at the quaternion filter's anchors' 0.65 mrad with the rest kept: 13/20 38.5°,
    25/32 56.4°;
  * the tempco σ bound/√3 alone: 13/20 38.9°, 23/32 68.0° (z abstains on 37/52 then), 71.3°;
    and never abstaining (abstain_ratio 1.01): 13/20 37.4°, 25/32 60.0°, 73.6°; the kept set
    without the /√3: 11/20 39.8°, 22/32 49.3°, 69.8°;
  * the kept set and never abstaining: 12/20 36.7°, 26/32 49.2°, 24/32 46.2°, 70.9°; without
    S's z row held: 14/20 35.2°, 21/32 51.2°, 23/32 46.7°, 73.7°; then S's diagonal at
    0.5 %: 13/20 34.2°, 22/32 50.4°, 71.8°; then no S at all: 11/20 32.9°, 25/32 44.3°, but
    drones 91.7° (the quaternion filter's z trend matched, 23/52, with the flights' S gone);
  * S's z row held alone: 12/20 41.5°, 24/32 53.4°, 23/32 46.3°, 69.8°; no S alone: 12/20
    36.6°, 23/32 53.2°, 77.2°; S's diagonal at 0.5 % alone: 15/20 36.1°, 20/32 54.6°, 75.4°;
    S's cross-axis at 0.5 % alone: 14/20 40.0°;
  * the quaternion filter's bias random walk (5.2e-5 rad/s/√s): 12/20 39.6°; with the floor
    and the angle random walk 11/20 39.1°; 1e-4: 10/20 43.3°;
  * Gaussian node residuals (accel_dof None): 14/20 40.4°; no quasi-static nodes: 10/20
    43.8°; no grid nodes where there are hovers: 13/20 41.0° (with the floor and the random
    walk 11/20 39.0°).
The per-seed count moves by 2–3 between variants whose summed yaw differs by under a degree:
seeds 20–51 were looked at for about fifteen variants before the choice, 52–83 only for the
last six.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat
from imucal.algo.attitude import kernels
from imucal.algo.attitude.gyro_integration import _strapdown, strapdown
from imucal.algo.quaternion_kernels import q_normalize
from imucal.errors import ImucalError


@dataclass(frozen=True)
class DriftSmootherSettings:
    step_s: float | None = None
    """Interval of the accelerometer measurements, s; None: 3·tau_s, where the forward–backward
    low-pass's response has decayed (e⁻³), so that the low-passed linear accelerations at two
    nodes are nearly independent, as the filter assumes."""
    theta_sigma0_rad: float = 0.2
    """Prior σ of frame I's tilt against the low-passed accelerometer's mean direction, rad
    (loose: that mean is only the linearisation point)."""
    iterations: int = 2
    """Smoother runs, each integrating the gyro with the bias of the one before."""
    em_iterations: int = 3
    """EM updates of the accelerometer's measurement σ per run."""
    accel_sigma0_rad: float = 0.02
    """Starting value of that σ, rad (EM moves it to the recording's)."""
    accel_dof: float | None = 4.0
    """Degrees of freedom ν of the Student-t the accelerometer's node residuals are taken to
    follow (a Gaussian scale mixture: each node's σ² the recording's over a weight u_j, EM's
    E-step u_j = (ν + 2)/(ν + r_j²), r_j its residual over that σ, both axes), so that the few
    nodes a manoeuvre leaves its linear acceleration in (a drone's: 15–42 mrad where its hovers
    give 1–6) are weighed down instead of widening every node's σ; None: Gaussian (every
    u_j = 1). ν = 4: heavy tails with a finite variance, the usual robust choice."""
    rate_random_walk: float = 2.0e-5
    """The gyro's bias random walk besides the temperature, rad/s/√s (the MPU-6050 model of
    imucal.sim.sensor_model)."""
    angle_random_walk_rad_per_sqrt_s: float = math.radians(0.005)
    """The gyro's white noise density (rad/s/√Hz, the MPU-6050 datasheet's 0.005 deg/s/√Hz):
    integrated, it turns frame I by a random walk of the angle, which the tilt between two
    nodes holds besides what the bias integrates (θ's process noise, N²·Δt per axis). Over a
    simulated flight's 120 s about 1 mrad; frame I integrated with the whole true bias moves
    1.4–3.4 mrad between its first and last hover, which the 0.3 mrad hovers
    (quasi_static_floor_rad) see. The rests' own density is taken when it is larger (a
    noisier gyro: tests/test_drift_smoother.py's 3e-4 rad/s/√Hz). 0: none."""
    rest_block_s: float = 0.5
    """Block length of the batch means that weigh a rest's mean rate (:func:`_mean_variance`):
    long against the rest detector's and the DLPF's correlation, short enough for a few blocks
    in a node's rest."""
    rest_min_s: float = 1.0
    """Rest samples a node needs within its interval for a rest measurement, s."""
    rest_gate: float | None = 5.0
    """A rest whose mean rate the rest of the recording contradicts by more than this many σ
    (its leave-one-out Mahalanobis distance, 3 axes: :func:`_worst_rest`) is dropped, the
    worst first, and the smoother run again without it; None: every rest kept."""
    abstain_ratio: float = 0.5
    """A constant (k, S) direction whose posterior variance exceeds this fraction of its
    prior's (prior-whitened) keeps the prior's value: the data weigh less than the prior."""
    turn_margin_s: float = 1.0
    """Samples within this long of a coordinated turn (as detected) are left out of the
    accelerometer's low-pass too: the detector's edges lag the bank's roll-in and roll-out."""
    scale: bool = True
    """Estimate the gyro's scale and cross-axis errors too (a 3×3 matrix S, constant): while
    the sensor turns, (I + S)·ω turns frame I like a bias would."""
    gyro_scale_sigma: float = 0.03
    """Prior σ of the scale errors (S's diagonal): the MPU-6050 datasheet's ±3 % sensitivity
    tolerance."""
    gyro_cross_axis_sigma: float = 0.02
    """Prior σ of the cross-axis terms (S off the diagonal): the datasheet's ±2 %."""
    gyro_z_cross_axis_sigma: float = 1.0e-4
    """Prior σ of S's z row off the diagonal (the x and y rates read on the sensor's z axis),
    ≈ 0: those terms are not estimated. While a manoeuvre tilts the z axis — the only time
    its bias shows in the tilt — S_zx·ω_x + S_zy·ω_y (2 % of a 1 rad/s roll: 20 mrad/s) is
    confounded with the z bias (a flight's 1 mrad/s), and fitting them left the z bias's
    temperature coefficient to the prior; the simulated flights' heading (issue 13) gains,
    the drones keep what S does for them (module docstring)."""
    quasi_static_acc_mps2: float | None = 0.1
    """A stretch whose accelerometer holds one value — its 0.1 s means within this of their
    1 s window's mean, m/s² (vibration averaged out; a linear acceleration changing by more
    within a second left out) — for at least ``quasi_static_min_s``, clear of turns, is a
    node of its own measuring its mean direction in frame I (:func:`quasi_static_runs`): a
    hover between manoeuvres measures the tilt to a fraction of a milliradian where the
    low-pass at the grid's nodes keeps the manoeuvres' linear accelerations (a simulated
    flight: 0.3 mrad against 5-15 mrad), so the tilt a rate error integrated between two
    hovers is seen. None: no such nodes."""
    quasi_static_min_s: float = 2.0
    """The shortest such stretch, s: four batch blocks of ``rest_block_s`` for the variance
    of its mean (:func:`_mean_variance`)."""
    quasi_static_floor_rad: float = 3.0e-4
    """Added in quadrature to such a node's σ (each axis), rad: what a hover's mean direction
    misses the vertical by beyond its batch means — on the simulated flights (their
    calibration exact) 0.30 mrad median, 0.61 mrad at the 90th percentile, against the
    truth in frame I integrated with the whole true bias; the nodes' own scale above it is
    the recording's, by EM (at least 1). It was 1 mrad, a calibrated accelerometer's residual
    bias (≈ 1 mg): but that error is fixed in the sensor frame and turns with the heading in
    frame I, which a floor independent from node to node does not model either way, and at
    1 mrad the hovers weighed ≈ 10× less than they measure (EM's scale 0.70–0.80, held at 1;
    with 0.3 mrad and the angle random walk 0.75–0.95)."""

    def __post_init__(self) -> None:
        if self.step_s is not None and not self.step_s > 0:
            raise ImucalError(f"drift smoother step_s {self.step_s!r}: must be positive")
        if self.iterations < 1 or self.em_iterations < 1:
            raise ImucalError("drift smoother iterations and em_iterations must be at least 1")
        if self.accel_dof is not None and not self.accel_dof > 0:
            raise ImucalError(f"drift smoother accel_dof {self.accel_dof!r}: must be positive "
                              "(or None for Gaussian residuals)")


DEFAULT_DRIFT = DriftSmootherSettings()


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@njit(cache=True, nogil=True)
def _drift_sums(q, dt, weights, nodes, out):
    """``out`` ((J−1)×W×3×3) ← for each step between nodes (``nodes``, J sample indices,
    increasing) and each weight column w: Σ R(q_k)·dt_k·weights[k, w] over the step's samples
    (R the rotation matrix of q, normalised; :func:`drift_sums_reference` is the plain
    version)."""
    n_w = weights.shape[1]
    for j in range(nodes.shape[0] - 1):
        for w in range(n_w):
            for a in range(3):
                for b in range(3):
                    out[j, w, a, b] = 0.0
        for k in range(nodes[j], nodes[j + 1]):
            qw, qx, qy, qz = q_normalize(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
            r00 = 1 - 2 * (qy * qy + qz * qz)
            r01 = 2 * (qx * qy - qw * qz)
            r02 = 2 * (qx * qz + qw * qy)
            r10 = 2 * (qx * qy + qw * qz)
            r11 = 1 - 2 * (qx * qx + qz * qz)
            r12 = 2 * (qy * qz - qw * qx)
            r20 = 2 * (qx * qz - qw * qy)
            r21 = 2 * (qy * qz + qw * qx)
            r22 = 1 - 2 * (qx * qx + qy * qy)
            for w in range(n_w):
                f = dt[k] * weights[k, w]
                out[j, w, 0, 0] += r00 * f
                out[j, w, 0, 1] += r01 * f
                out[j, w, 0, 2] += r02 * f
                out[j, w, 1, 0] += r10 * f
                out[j, w, 1, 1] += r11 * f
                out[j, w, 1, 2] += r12 * f
                out[j, w, 2, 0] += r20 * f
                out[j, w, 2, 1] += r21 * f
                out[j, w, 2, 2] += r22 * f


def drift_sums(q: np.ndarray, dt: np.ndarray, weights: np.ndarray, nodes: np.ndarray
               ) -> np.ndarray:
    """Σ R(q_k)·dt_k·weights[k, w] over each step between nodes ((J−1)×W×3×3), compiled."""
    out = np.empty((len(nodes) - 1, weights.shape[1], 3, 3))
    _drift_sums(np.ascontiguousarray(q, float), np.ascontiguousarray(dt, float),
                np.ascontiguousarray(weights, float), np.ascontiguousarray(nodes, np.int64), out)
    return out


def drift_sums_reference(q: np.ndarray, dt: np.ndarray, weights: np.ndarray,
                         nodes: np.ndarray) -> np.ndarray:
    """The plain version of :func:`drift_sums` (numpy: rotation matrices, reduceat)."""
    r = quat.to_matrix(q) * dt[:, None, None]
    x = r[:, None] * weights[:, :, None, None]
    out = np.add.reduceat(x, nodes[:-1], axis=0)
    out[-1] = x[nodes[-2]:nodes[-1]].sum(axis=0)
    return out


def rts(F: np.ndarray, Q: np.ndarray, x0: np.ndarray, P0: np.ndarray,
        meas: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]]
        ) -> tuple[np.ndarray, np.ndarray]:
    """Kalman filter and Rauch–Tung–Striebel smoother of x_{j+1} = F_j·x_j + w_j (w_j ~ N(0,
    Q_j); F, Q: (J−1)×n×n), x_0 ~ N(x0, P0), and at node j the measurements ``meas[j]``: (H,
    y, R) with y = H·x + v, v ~ N(0, R). Returns the smoothed means (J×n) and covariances
    (J×n×n)."""
    J, n = len(meas), len(x0)
    xf, Pf = np.empty((J, n)), np.empty((J, n, n))
    xp, Pp = np.empty((J, n)), np.empty((J, n, n))
    x, P = np.array(x0, float), np.array(P0, float)
    for j in range(J):
        if j:
            x = F[j - 1] @ x
            P = F[j - 1] @ P @ F[j - 1].T + Q[j - 1]
        xp[j], Pp[j] = x, P
        for H, y, R in meas[j]:
            K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
            x = x + K @ (y - H @ x)
            P = P - K @ H @ P
            P = 0.5 * (P + P.T)
        xf[j], Pf[j] = x, P
    xs, Ps = xf.copy(), Pf.copy()
    for j in range(J - 2, -1, -1):
        C = np.linalg.solve(Pp[j + 1], F[j] @ Pf[j]).T
        xs[j] = xf[j] + C @ (xs[j + 1] - xp[j + 1])
        Ps[j] = Pf[j] + C @ (Ps[j + 1] - Pp[j + 1]) @ C.T
    return xs, Ps


def pack_measurements(meas: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]], n: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rts`'s measurements as arrays for :func:`rts_compiled`: at node j the rows of
    all its measurements stacked, H (J×M×n), y (J×M), R (J×M×M, block diagonal) and their
    number m (J), M the most at any node."""
    J = len(meas)
    m = np.array([sum(len(y) for _, y, _ in mj) for mj in meas], np.int64)
    M = max(1, int(m.max()) if J else 1)
    H, y, R = np.zeros((J, M, n)), np.zeros((J, M)), np.zeros((J, M, M))
    for j, mj in enumerate(meas):
        r = 0
        for Hk, yk, Rk in mj:
            k = len(yk)
            H[j, r:r + k], y[j, r:r + k], R[j, r:r + k, r:r + k] = Hk, yk, Rk
            r += k
    return H, y, R, m


@njit(cache=True, nogil=True)
def _rts(F, Q, x0, P0, H, y, R, m, xs, Ps):
    """:func:`rts` compiled, each node's measurements as one stacked update (the same
    posterior: their noises are independent); xs (J×n), Ps (J×n×n) filled."""
    J, n = xs.shape
    xp = np.empty((J, n))
    Pp = np.empty((J, n, n))
    x = x0.copy()
    P = P0.copy()
    for j in range(J):
        if j:
            x = F[j - 1] @ x
            P = F[j - 1] @ P @ F[j - 1].T + Q[j - 1]
        xp[j] = x
        Pp[j] = P
        k = m[j]
        if k:
            Hj = np.ascontiguousarray(H[j, :k])
            HP = Hj @ P
            S = HP @ Hj.T + R[j, :k, :k]
            K = np.linalg.solve(S, HP).T
            x = x + K @ (y[j, :k] - Hj @ x)
            P = P - K @ HP
            P = 0.5 * (P + P.T)
        xs[j] = x
        Ps[j] = P
    for j in range(J - 2, -1, -1):
        C = np.linalg.solve(Pp[j + 1], F[j] @ Ps[j]).T
        xs[j] = xs[j] + C @ (xs[j + 1] - xp[j + 1])
        Ps[j] = Ps[j] + C @ (Ps[j + 1] - Pp[j + 1]) @ C.T


def rts_compiled(F: np.ndarray, Q: np.ndarray, x0: np.ndarray, P0: np.ndarray,
                 meas: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rts` (its plain reference) as a compiled kernel (:func:`_rts`)."""
    J, n = len(meas), len(x0)
    H, y, R, m = pack_measurements(meas, n)
    xs, Ps = np.empty((J, n)), np.empty((J, n, n))
    f = np.ascontiguousarray
    _rts(f(F, float), f(Q, float), f(x0, float), f(P0, float), H, y, R, m, xs, Ps)
    return xs, Ps


def _mean_variance(g: np.ndarray, rate_hz: float, block_s: float) -> np.ndarray:
    """The variance of the mean of the rows of g (n×3, a rest's rates) by batch means: the
    variance of the means of consecutive blocks of ``block_s`` over their number, so that
    correlated noise (a rotor's tones aliased by the DLPF, the filter's own correlation) counts
    as much as it moves the mean, and white noise only by its density; with fewer than four
    blocks the per-sample variance over samples white over 0.1 s (as before)."""
    n = len(g)
    k = max(1, int(round(block_s * rate_hz)))
    nb = n // k
    if nb >= 4:
        bm = g[:nb * k].reshape(nb, k, g.shape[1]).mean(axis=1)
        v = bm.var(axis=0, ddof=1) / nb
    else:
        v = g.var(axis=0) / max(1.0, n / max(1.0, 0.1 * rate_hz))
    return np.maximum(v, 1e-12)


def dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """Whether ``mask`` (N, bool) is set within ±``r`` samples: ``scipy.ndimage.binary_dilation(
    mask, np.ones(2r + 1))``, by a running count (≈ 40 B per sample) instead of the dilation,
    whose memory grows with r (+1.1 GB for a 2 min recording at 1 kHz with r = 6000; issue 19
    item 5)."""
    n = len(mask)
    c = np.zeros(n + 1, np.int64)
    np.cumsum(mask, out=c[1:])
    k = np.arange(n)
    return c[np.minimum(k + r + 1, n)] - c[np.maximum(k - r, 0)] > 0


_BLOCK = 1 << 16
"""Rows per block of the N-long steps done a block at a time (issue 19 item 5)."""


def _lowpass_i(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
               bias: np.ndarray | None, tau_s: float, leave_out: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Frame I (q_i, N×4) of the gyro less ``bias`` (None: the gyro as it is, without an N×3
    copy) and the accelerometer's direction in it, low-passed forward and backward (N×3,
    unit), the samples ``leave_out`` left out."""
    from imucal.algo.attitude.smoother import lowpass_two_way

    q_i = strapdown(gyro if bias is None else gyro - bias, t, np.array([1.0, 0.0, 0.0, 0.0]))
    n = len(q_i)
    # rotated a block at a time into a column-major N×3, which the low-pass then overwrites
    # in place: the layout the filter's own output had, so u.mean adds in the order it did,
    # and no second N×3 beside it (issue 19 item 5)
    a_i = np.empty((3, n)).T
    for a in range(0, n, _BLOCK):
        a_i[a:a + _BLOCK] = kernels.rotate(q_i[a:a + _BLOCK], accel[a:a + _BLOCK])
    if leave_out.any() and not leave_out.all():
        # normalised convolution: the low-pass of the samples clear of turns only (their
        # weight, the low-pass of their indicator, drops out of the direction), so neither a
        # turn's accelerometer nor a single sample at its edge, interpolated across it, is
        # smeared into the samples around it
        a_i[leave_out] = 0.0
    lp = lowpass_two_way(a_i, rate_hz, tau_s, out=a_i)
    if lp is not a_i:  # too short to filter (x itself): row-major, as rotate's output was
        lp = np.ascontiguousarray(lp)
        return q_i, lp / np.maximum(np.linalg.norm(lp, axis=1, keepdims=True), 1e-12)
    for a in range(0, n, _BLOCK):  # the norm's square a block at a time, not an N×3
        blk = lp[a:a + _BLOCK]
        blk /= np.maximum(np.linalg.norm(blk, axis=1, keepdims=True), 1e-12)
    return q_i, lp


@njit(cache=True, nogil=True)
def _box_sums(x, size, k, s, a, z, out):
    """The running sum of ``size`` values of x about each row (the ends held: row j reads
    x[clip(j − size//2 + i)], i < size), s at row k (k ≤ a) given: ``out[j − a]`` ← its mean
    at rows a … z−1, stepping s as scipy's ``uniform_filter1d`` does (the difference of the
    value entering and the one leaving, added), so each mean is its to the bit; returns s at
    row z − 1. :func:`box_sums_reference` is the plain version."""
    n = x.shape[0]
    h = size // 2
    if k >= a:
        out[k - a] = s / size
    for j in range(k + 1, z):
        j2 = min(max(j + size - 1 - h, 0), n - 1)
        j1 = min(max(j - 1 - h, 0), n - 1)
        s += x[j2] - x[j1]
        if j >= a:
            out[j - a] = s / size
    return s


def box_sums_reference(x: np.ndarray, size: int, k: int, s: float, a: int, z: int,
                       out: np.ndarray) -> float:
    """The plain version of :func:`_box_sums` (the same loop, in Python)."""
    n = len(x)
    h = size // 2
    if k >= a:
        out[k - a] = s / size
    for j in range(k + 1, z):
        s += float(x[min(max(j + size - 1 - h, 0), n - 1)] - x[min(max(j - 1 - h, 0), n - 1)])
        if j >= a:
            out[j - a] = s / size
    return s


class TemperatureOffset:
    """ΔT = T̄ − T̄[0], T̄ the temperature's centred mean over ``size`` samples (the ends held:
    ``uniform_filter1d(temp, size, mode="nearest")``, to the bit), made for rows on demand
    from its running sum kept every :data:`_BLOCK` rows: 8 B per sample less than the N-long
    ΔT (issue 19 item 5)."""

    def __init__(self, temp: np.ndarray, size: int) -> None:
        self.x = np.ascontiguousarray(temp, float)
        self.size = int(size)
        n = len(self.x)
        s = 0.0
        for i in range(self.size):  # the first window's sum, as uniform_filter1d adds it
            s += float(self.x[min(max(i - self.size // 2, 0), n - 1)])
        self.marks = [s]
        """The running sum at rows 0, _BLOCK, 2·_BLOCK, …"""
        buf = np.empty(1)
        for k in range(_BLOCK, n, _BLOCK):
            s = float(_box_sums(self.x, self.size, k - _BLOCK, s, k, k + 1, buf))
            self.marks.append(s)
        self.t0 = self.marks[0] / self.size
        self._last = (0, self.marks[0])

    def __len__(self) -> int:
        return len(self.x)

    def rows(self, a: int, z: int) -> np.ndarray:
        """ΔT at rows a … z−1 (z at most N, as a slice)."""
        z = min(z, len(self.x))
        out = np.empty(max(0, z - a))
        if z <= a:
            return out
        k = (a // _BLOCK) * _BLOCK
        s = self.marks[a // _BLOCK]
        if k < self._last[0] <= a:  # from where the last call ended (the next block)
            k, s = self._last
        s = float(_box_sums(self.x, self.size, k, s, a, z, out))
        self._last = (z - 1, s)
        out -= self.t0
        return out

    def at(self, idx: np.ndarray) -> np.ndarray:
        """ΔT at the rows ``idx``."""
        idx = np.asarray(idx, np.int64)
        out = np.empty(len(idx))
        blocks = idx // _BLOCK
        for b in np.unique(blocks).tolist():
            sel = blocks == b
            a = int(b) * _BLOCK
            z = min(len(self.x), int(idx[sel].max()) + 1)
            out[sel] = self.rows(a, z)[idx[sel] - a]
        return out


class BiasTrajectory:
    """The drift smoother's bias and its σ as the node values they are interpolated from,
    made into rows on demand (:meth:`rows`, :meth:`at`, :meth:`sigma_at`): the N×3 bias
    and σ are not held while the smoother uses them (48 B per sample; issue 19 item 5). Every
    row is computed with the operations, in the order, :func:`drift_bias` uses for the whole
    arrays: the guess, each run's correction interpolated at the row's time, then the
    temperature term; so the rows are its arrays' to the bit."""

    def __init__(self, t: np.ndarray, guess: np.ndarray, d_temp: TemperatureOffset | None
                 ) -> None:
        self.t = t
        self.guess = guess
        """The first linearisation (3, or N×3)."""
        self.d_temp = d_temp
        """ΔT (N) when the temperature coefficient is estimated, else None."""
        self.tn: np.ndarray = np.zeros(0)
        self.runs: list[np.ndarray] = []
        """Each run's correction of c at the nodes (J×3)."""
        self.k: np.ndarray | None = None
        """The temperature coefficient found (3), once a run has found one."""
        self.sigma_nodes: np.ndarray | None = None
        """The last run's variance of c at the nodes (J×3)."""
        self.sigma_k: np.ndarray | None = None
        """The last run's variance of the temperature coefficient (3), with a temperature."""
        self.scale = np.zeros((3, 3))

    def __len__(self) -> int:
        return len(self.t)

    def _bias(self, idx: slice | np.ndarray) -> np.ndarray:
        tt = self.t[idx]
        out = np.empty((len(tt), 3))
        out[:] = self.guess if self.guess.ndim == 1 else self.guess[idx]
        for run in self.runs:
            for c in range(3):
                out[:, c] += np.interp(tt, self.tn, run[:, c])
        if self.k is not None and self.d_temp is not None:
            dt = self._d_temp(idx)
            for c in range(3):
                out[:, c] += dt * self.k[c]
        return out

    def _d_temp(self, idx: slice | np.ndarray) -> np.ndarray:
        assert self.d_temp is not None
        if isinstance(idx, slice):
            a, z, _ = idx.indices(len(self.t))
            return self.d_temp.rows(a, z)
        return self.d_temp.at(idx)

    def rows(self, a: int, z: int) -> np.ndarray:
        """The bias at samples a … z−1 (rad/s)."""
        return self._bias(slice(a, z))

    def at(self, idx: np.ndarray) -> np.ndarray:
        """The bias at the samples ``idx`` (rad/s)."""
        return self._bias(np.asarray(idx))

    def _sigma(self, idx: slice | np.ndarray) -> np.ndarray:
        assert self.sigma_nodes is not None
        tt = self.t[idx]
        out = np.empty((len(tt), 3))
        dt = self._d_temp(idx) if self.sigma_k is not None and self.d_temp is not None else None
        for c in range(3):
            out[:, c] = np.interp(tt, self.tn, self.sigma_nodes[:, c])
            if dt is not None and self.sigma_k is not None:
                out[:, c] += dt ** 2 * self.sigma_k[c]
        np.sqrt(out, out=out)
        return out

    def sigma_rows(self, a: int, z: int) -> np.ndarray:
        """The bias' 1σ at samples a … z−1 (rad/s)."""
        return self._sigma(slice(a, z))

    def sigma_at(self, idx: np.ndarray) -> np.ndarray:
        """The bias' 1σ at the samples ``idx`` (rad/s)."""
        return self._sigma(np.asarray(idx))


def drift_bias(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
               b_guess: np.ndarray, rest: np.ndarray, leave_out: np.ndarray, tau_s: float,
               c_sigma0: np.ndarray, tempco_sigma: float,
               temp: np.ndarray | None = None, s: DriftSmootherSettings = DEFAULT_DRIFT
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bias trajectory (N×3) and its 1σ (N×3), rad/s, and the gyro's scale error S (3×3: the
    rate is (I − S)·(gyro − b); zeros unless ``s.scale``) (module docstring). ``b_guess`` (3
    or N×3): the first linearisation; ``rest`` (N): samples whose gyro reads the bias;
    ``leave_out`` (N): samples whose accelerometer is not used (coordinated turns);
    ``tau_s``: the accelerometer's low-pass; ``c_sigma0`` (3): prior σ of the bias about the
    guess, rad/s; ``tempco_sigma``: prior σ of the temperature coefficient, rad/s/°C;
    ``temp`` (N, °C): the sensor's temperature. (:func:`drift_trajectory`'s rows, all of
    them.)"""
    n = len(t)
    if n < 3:
        b = np.array(np.broadcast_to(np.asarray(b_guess, float), (n, 3)))
        return b, np.tile(np.asarray(c_sigma0, float), (n, 1)), np.zeros((3, 3))
    tr = drift_trajectory(gyro, accel, t, rate_hz, b_guess, rest, leave_out, tau_s, c_sigma0,
                          tempco_sigma, temp, s)
    return tr.rows(0, n), tr.sigma_rows(0, n), tr.scale


def drift_trajectory(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                     b_guess: np.ndarray, rest: np.ndarray, leave_out: np.ndarray,
                     tau_s: float, c_sigma0: np.ndarray, tempco_sigma: float,
                     temp: np.ndarray | None = None, s: DriftSmootherSettings = DEFAULT_DRIFT,
                     whole: bool = False) -> BiasTrajectory:
    """:func:`drift_bias` (N ≥ 3) as a :class:`BiasTrajectory`. Memory (issue 19 item 5):
    each run integrates the rate, rotates and low-passes the accelerometer and sums the drift
    a block of nodes at a time (:func:`_pass_blocks`), the rate and frame I made block by
    block and not held: one N×3 (the low-passed direction) besides the inputs. ``whole``:
    the whole-array version of each run (:func:`_pass_whole`, as it was), kept for the test
    that they agree."""
    n = len(t)
    c_sigma0 = np.asarray(c_sigma0, float)
    rest = np.asarray(rest, bool)
    leave_out = np.asarray(leave_out, bool)
    use_t = temp is not None and bool(np.all(np.isfinite(temp))) and tempco_sigma > 0 \
        and float(np.ptp(temp)) > 0
    d_temp: TemperatureOffset | None = None
    if use_t:  # ΔT of the temperature's 5 s mean, made for rows as they are used
        assert temp is not None
        d_temp = TemperatureOffset(temp, max(1, int(5 * rate_hz)))
    rw = s.rate_random_walk ** 2
    # the constant parameters p: k (3, with a temperature), then the scale matrix S (9, row-major)
    prior_p = ([tempco_sigma] * 3 if use_t else []) + (
        [s.gyro_scale_sigma if i == j else s.gyro_z_cross_axis_sigma if i == 2
         else s.gyro_cross_axis_sigma for i in range(3) for j in range(3)] if s.scale else [])
    n_p = len(prior_p)
    ns = 6 + n_p
    i_k = 6 if use_t else None
    i_s = 6 + (3 if use_t else 0) if s.scale else None
    step = 3.0 * tau_s if s.step_s is None else s.step_s
    m = max(1, int(round(step * rate_hz)))
    if s.turn_margin_s > 0 and leave_out.any():
        r = max(1, int(round(s.turn_margin_s * rate_hz)))
        clean = ~dilate(leave_out, r)
    else:
        clean = ~leave_out
    nodes = np.arange(0, n, m)
    # a stretch between turns that no node of the grid measures gets one at its middle: the
    # tilt after a turn against the one before it is what observes the bias the turn integrated
    d = np.diff(np.concatenate([[0], clean.astype(int), [0]]))
    for a, z in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        if not np.any((nodes >= a) & (nodes < z)):
            nodes = np.append(nodes, (a + z - 1) // 2)
    nodes = np.unique(np.append(nodes, n - 1))
    # rest measurements: the samples at rest nearer to a node than to its neighbours, of
    # the rests at least rest_min_s long (_rest_runs)
    mid = (nodes[:-1] + nodes[1:] + 1) // 2
    lo, hi = np.concatenate([[0], mid]), np.concatenate([mid, [n]])
    m_rest = max(3, int(math.ceil(s.rest_min_s * rate_hz)))
    runs = _rest_runs(rest, m_rest)
    rest_parts: dict[int, tuple[int, int, list[tuple[int, int]]]] = {}
    for j, (a, z) in enumerate(zip(lo, hi, strict=True)):
        parts = _parts_in(runs, int(a), int(z))
        if sum(e - b for b, e in parts) >= m_rest:
            rest_parts[j] = (int(a), int(z), parts)
    # quasi-static stretches: a node each, measuring the stretch's mean direction; two or
    # more, as the tilt between them is what measures the drift (one alone only fixes frame
    # I's starting tilt, which θ's loose prior leaves to all the nodes)
    qs_runs = quasi_static_runs(accel, rate_hz, clean, s)
    if len(qs_runs) < 2:
        qs_runs = []
    grid = nodes
    if qs_runs:
        nodes = np.unique(np.append(grid, [(a + z - 1) // 2 for a, z in qs_runs]))
        at = np.searchsorted(nodes, grid)
        rest_parts = {int(at[j]): p for j, p in rest_parts.items()}
    J = len(nodes)
    tn = t[nodes]
    qs_nodes = np.searchsorted(nodes, [(a + z - 1) // 2 for a, z in qs_runs]).astype(int)
    qs_starts = np.array([a for a, _ in qs_runs], np.int64)
    rest_nodes = sorted(rest_parts)
    # the angle random walk: the datasheet's, or the rests' own when they say more (a rest's
    # batch-means variance of its mean times its length is the rate noise's density², the
    # median over the rests; a gyro noisier than the datasheet's would otherwise have the
    # hovers, at quasi_static_floor_rad, trusted beyond what frame I holds between them)
    arw2 = s.angle_random_walk_rad_per_sqrt_s ** 2
    if arw2 > 0 and rest_parts:
        dens = []
        for _a, _z, parts in rest_parts.values():
            sel = np.concatenate([np.arange(b, e) for b, e in parts])
            dens.append(float(np.mean(_mean_variance(gyro[sel], rate_hz, s.rest_block_s)))
                        * len(sel) / rate_hz)
        arw2 = max(arw2, float(np.median(dens)))
    # the low-pass of the samples clear of turns (normalised convolution, _lowpass_i): a node
    # measures where at least half its low-pass is such samples, its σ² the recording's over
    # that fraction
    if clean.all():
        cover = np.ones(J)
    else:
        from imucal.algo.attitude.smoother import lowpass_two_way

        cover = lowpass_two_way(clean.astype(float)[:, None], rate_hz, tau_s)[nodes, 0]
    acc_ok = clean[nodes] & (cover >= 0.5) & np.isin(nodes, grid)
    acc_var = 1.0 / np.maximum(cover, 0.5)
    # the linearisation: c's trajectory and the constants so far (each run estimates the
    # corrections to them, with the priors kept on the totals: the guess and zero)
    traj = BiasTrajectory(t, np.asarray(b_guess, float), d_temp if i_k is not None else None)
    traj.tn = tn
    p_lin = np.zeros(n_p)
    scale = np.zeros((3, 3))
    sig_a = s.accel_sigma0_rad
    u_acc = np.ones(J)  # the nodes' Student-t weights (accel_dof), kept from run to run

    def w_rows(a: int, z: int) -> np.ndarray:
        """The rate with the bias and scale found: (gyro − b) − (gyro − b)·Sᵀ, rows a … z−1
        (each row its own: the whole array's to the bit)."""
        w = gyro[a:z] - traj.rows(a, z)
        w -= np.einsum("nj,ij->ni", w, scale)  # not BLAS: its threads stall under load
        return w

    # memory (issue 19 item 5): what is N-long is made a block at a time, freed as soon as it
    # is used, computed in place, and summed node block by node block; every sum adds in the
    # order it did
    for _ in range(s.iterations):
        u, sums, q_starts = (_pass_whole if whole else _pass_blocks)(
            w_rows, accel, t, rate_hz, tau_s, ~clean, d_temp if i_k is not None else None,
            i_s is not None, nodes, qs_starts)
        v0 = u.mean(axis=0)
        v0 /= np.linalg.norm(v0)
        e1 = np.cross(v0, [1.0, 0.0, 0.0] if abs(v0[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        ph = np.stack([e1, np.cross(v0, e1)])
        h_theta = -ph @ _skew(v0)  # y = ph·(θ × v0) = −ph·[v0]×·θ
        y_acc = u[nodes] @ ph.T
        del u
        qs_meas = [_quasi_static_measurement(w_rows, accel, t, rate_hz, a, z, q0, ph, s)
                   for (a, z), q0 in zip(qs_runs, q_starts, strict=True)]
        u_qs = np.ones(len(qs_runs))  # their Student-t weights and scale (EM, below)
        scale_qs = 1.0
        # θ between nodes: ∫R_i dt·c, ∫R_i·ΔT dt·k, ∫R_i[:, i]·ω_j dt·S_ij (sums, above)
        mc = sums[:, 0]
        F = np.tile(np.eye(ns), (J - 1, 1, 1))
        F[:, 0:3, 3:6] = mc
        if i_k is not None:
            F[:, 0:3, i_k:i_k + 3] = sums[:, 1]
        if i_s is not None:
            w0 = 2 if i_k is not None else 1
            for col in range(3):
                for row in range(3):
                    F[:, 0:3, i_s + 3 * row + col] = sums[:, w0 + col, :, row]
        # the random walk of c over a step, and what it adds to θ (its integral)
        qh = rw * np.diff(tn)
        Q = np.zeros((J - 1, ns, ns))
        Q[:, 3:6, 3:6] = qh[:, None, None] * np.eye(3)
        Q[:, 0:3, 0:3] = qh[:, None, None] * (mc @ mc.transpose(0, 2, 1)) / 3.0
        Q[:, 0:3, 0:3] += (arw2 * np.diff(tn))[:, None, None] * np.eye(3)
        Q[:, 0:3, 3:6] = qh[:, None, None] * mc / 2.0
        Q[:, 3:6, 0:3] = Q[:, 0:3, 3:6].transpose(0, 2, 1)
        P0 = np.zeros((ns, ns))
        P0[0:3, 0:3] = s.theta_sigma0_rad ** 2 * np.eye(3)
        P0[3:6, 3:6] = np.diag(np.square(c_sigma0))
        P0[6:, 6:] = np.diag(np.square(prior_p))
        rest_meas: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for jr in rest_nodes:
            a_r, z_r, parts = rest_parts[jr]  # the node's interval, and its rests there
            sel = np.concatenate([np.arange(b, e) for b, e in parts])
            g = w_rows(a_r, z_r)[sel - a_r]
            H = np.zeros((3, ns))
            H[:, 3:6] = np.eye(3)
            if i_k is not None:
                assert d_temp is not None
                H[:, i_k:i_k + 3] = d_temp.rows(a_r, z_r)[sel - a_r].mean() * np.eye(3)
            rest_meas[jr] = (H, g.mean(axis=0), np.diag(_mean_variance(g, rate_hz,
                                                                      s.rest_block_s)))
        h_acc = np.zeros((2, ns))
        h_acc[:, 0:3] = h_theta
        x0 = np.zeros(ns)
        x0[6:] = -p_lin
        while True:  # rests that the rest of the recording contradicts are dropped
            for _em in range(s.em_iterations):
                meas: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
                for j in range(J):
                    at_j = [(h_acc, y_acc[j], sig_a ** 2 * acc_var[j] / u_acc[j] * np.eye(2))] \
                        if acc_ok[j] else []
                    if j in rest_meas:
                        at_j.append(rest_meas[j])
                    meas.append(at_j)
                for i, (js, (ys, rs)) in enumerate(zip(qs_nodes.tolist(), qs_meas, strict=True)):
                    meas[js].append((h_acc, ys, np.diag(rs * scale_qs / u_qs[i])))
                xs, Ps = rts_compiled(F, Q, x0, P0, meas)
                ok = np.flatnonzero(acc_ok)
                if len(ok) >= 3:  # EM: σ² = E[|y − Hx|²]/2 over the smoothed distribution
                    e = y_acc[ok] - xs[ok, 0:3] @ h_theta.T
                    tr = np.einsum("ij,njk,ik->n", h_theta, Ps[ok, 0:3, 0:3], h_theta)
                    r2 = (np.sum(e * e, axis=1) + tr) / acc_var[ok]
                    if s.accel_dof is not None:  # E-step of the scale mixture, then σ² given it
                        u_acc[ok] = (s.accel_dof + 2.0) / (s.accel_dof + r2 / sig_a ** 2)
                    sig_a = math.sqrt(max(float(np.mean(u_acc[ok] * r2)) / 2.0, 1e-10))
                if qs_meas:  # the quasi-static nodes' own scale (at least 1) and weights, as above
                    r2q = np.empty(len(qs_meas))
                    for i, (js, (ys, rs)) in enumerate(zip(qs_nodes.tolist(), qs_meas,
                                                           strict=True)):
                        e = ys - h_theta @ xs[js, 0:3]
                        tr2 = np.einsum("ij,jk,ik->i", h_theta, Ps[js, 0:3, 0:3], h_theta)
                        r2q[i] = float(np.sum((e * e + tr2) / rs))
                    if s.accel_dof is not None:
                        u_qs = (s.accel_dof + 2.0) / (s.accel_dof + r2q / scale_qs)
                    scale_qs = max(1.0, float(np.mean(u_qs * r2q)) / 2.0)
            worst = _worst_rest(rest_nodes, rest_meas, xs, Ps, s.rest_gate)
            if worst is None:
                break
            rest_nodes.remove(worst)
            del rest_parts[worst], rest_meas[worst]
        if n_p:
            # abstain where the recording does not determine p (module docstring): in prior-
            # whitened coordinates, directions whose posterior variance is above half the prior's
            d = np.asarray(prior_p)
            p_tot = p_lin + xs[-1, 6:]  # constants: the same smoothed value at every node
            lam, V = np.linalg.eigh(Ps[-1, 6:, 6:] / np.outer(d, d))
            kept = d * (V @ np.where(lam > s.abstain_ratio, 0.0, V.T @ (p_tot / d)))
            dp = kept - p_tot
            for j in range(J):
                xs[j, 3:6] += Ps[j, 3:6, 6:] @ np.linalg.solve(Ps[j, 6:, 6:], dp)
            p_lin = kept
        # c's trajectory: the node values, interpolated when rows are asked for (the same
        # sums, column by column, no N×3)
        traj.runs.append(xs[:, 3:6].copy())
        if i_k is not None:
            traj.k = p_lin[0:3].copy()
        if i_s is not None:
            j_s = i_s - 6
            scale = p_lin[j_s:j_s + 9].reshape(3, 3)
    # the σ of the last run (the only one returned)
    traj.sigma_nodes = np.stack([Ps[:, 3 + c, 3 + c] for c in range(3)], axis=1)
    if i_k is not None:
        traj.sigma_k = np.diagonal(Ps[-1, 6:9, 6:9]).copy()
    traj.scale = scale
    return traj


def _worst_rest(nodes: list[int], meas: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]],
                xs: np.ndarray, Ps: np.ndarray, gate: float | None) -> int | None:
    """The rest node (of ``nodes``, its measurement (H, y, R) in ``meas``) that the rest of the
    recording contradicts most, when by more than ``gate`` σ; None when none does (or without
    a gate). Each rest's leave-one-out statistic from the smoothed state (xs, Ps, which hold
    it): the residual e = y − H·x_s over its covariance R − H·P_s·Hᵀ is the residual of the
    prediction without it over that prediction's, eᵀ(R − H·P_s·Hᵀ)⁻¹e = rᵀS⁻¹r (S = H·P₋·Hᵀ
    + R, P₋ the posterior without the rest), as a Mahalanobis distance."""
    if gate is None:
        return None
    worst, d_max = None, gate
    for j in nodes:
        H, y, R = meas[j]
        e = y - H @ xs[j]
        C = R - H @ Ps[j] @ H.T
        C = 0.5 * (C + C.T) + 1e-6 * np.diag(np.diag(R))  # rounding: R − HPHᵀ ≥ 0 in exact
        d = math.sqrt(max(float(e @ np.linalg.solve(C, e)), 0.0))
        if d > d_max:
            worst, d_max = j, d
    return worst


Rows = Callable[[int, int], np.ndarray]
"""Rows a … z−1 of an N×3 array, made on demand."""


def _rest_runs(rest: np.ndarray, m: int) -> list[tuple[int, int]]:
    """The runs [a, z) of ``rest`` at least ``m`` samples long: a shorter one is the
    detector flickering at a motion's edge (BROAD trial 26: pieces of 0.1 s at 44.2 and
    45.7 s, after its rest, whose rates of 4-14 mrad/s in its last second put a node's rest
    mean 0.5 mrad/s off, 16σ), not a rest."""
    return [(a, z) for a, z in _runs(rest) if z - a >= m]


def _parts_in(runs: list[tuple[int, int]], lo: int, hi: int) -> list[tuple[int, int]]:
    """The parts [a, z) of ``runs`` (sorted, disjoint) within [lo, hi), in order."""
    return [(max(a, lo), min(z, hi)) for a, z in runs if a < hi and z > lo]


def quasi_static_runs(accel: np.ndarray, rate_hz: float, clean: np.ndarray,
                      s: DriftSmootherSettings) -> list[tuple[int, int]]:
    """The stretches [a, z) of at least ``s.quasi_static_min_s`` whose accelerometer holds one
    value (:attr:`DriftSmootherSettings.quasi_static_acc_mps2`: its 0.1 s means within it of
    their 1 s window's mean, every sample of the window so) and that are ``clean`` (clear of
    turns); none without that setting."""
    from imucal.algo.attitude.offline_bias import rest_from_steady_numpy, steady_samples_numpy

    if s.quasi_static_acc_mps2 is None or len(accel) < 3:
        return []
    steady = steady_samples_numpy(accel, rate_hz, 1.0, s.quasi_static_acc_mps2,
                                  smooth_w=max(1, int(round(0.1 * rate_hz))))
    steady = rest_from_steady_numpy(steady, rate_hz, 1.0)
    steady &= clean
    m = s.quasi_static_min_s * rate_hz
    return [(a, z) for a, z in _runs(steady) if z - a >= m]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs [a, z) of True in ``mask``."""
    edges = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    starts = ([0] if len(mask) and mask[0] else []) + [int(e) for e in edges if mask[e]]
    ends = [int(e) for e in edges if not mask[e]] + ([len(mask)] if len(mask) and mask[-1]
                                                      else [])
    return list(zip(starts, ends, strict=True))


def _quasi_static_measurement(w_rows: Rows, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                              a: int, z: int, q_a: np.ndarray, ph: np.ndarray,
                              s: DriftSmootherSettings) -> tuple[np.ndarray, np.ndarray]:
    """A quasi-static stretch [a, z) as a measurement of frame I's tilt: the accelerometer's
    mean direction in frame I across the vertical (``ph``'s two axes; y, 2) and the variance
    of that mean (2; :func:`_mean_variance`'s batch means, then
    :attr:`DriftSmootherSettings.quasi_static_floor_rad` squared added). Frame I from its
    attitude at row a (``q_a``, the run's own) integrated over the stretch a block of
    :data:`_BLOCK` rows at a time, each row the one the run made (the same kernel from the
    same attitude): the same values whichever way the run was made."""
    t = np.ascontiguousarray(t, float)
    k = max(1, int(round(s.rest_block_s * rate_hz)))
    n = z - a
    total = np.zeros(3)
    sq = np.zeros((3, 3))
    blocks = np.empty((n // k, 3))
    q_prev = np.asarray(q_a, float)
    for c0 in range(a, z, _BLOCK - _BLOCK % k):
        c1 = min(z, c0 + _BLOCK - _BLOCK % k)
        lo = max(c0 - 1, a)
        qb = np.empty((c1 - lo, 4))
        _strapdown(np.ascontiguousarray(w_rows(lo, c1), float), t[lo:c1], q_prev, qb)
        q_prev = qb[-1].copy()
        x = kernels.rotate(qb[c0 - lo:], accel[c0:c1])
        total += x.sum(axis=0)
        sq += np.einsum("ni,nj->ij", x, x)
        i0, nf = (c0 - a) // k, min(n // k, (c1 - a) // k) - (c0 - a) // k
        if nf > 0:
            blocks[i0:i0 + nf] = x[:nf * k].reshape(nf, k, 3).mean(axis=1)
    mean = total / n
    g = float(np.linalg.norm(mean))
    y = ph @ mean / g
    if len(blocks) >= 4:
        var = np.var(blocks @ ph.T, axis=0, ddof=1) / len(blocks) / g ** 2
    else:  # as _mean_variance: the per-sample variance over samples white over 0.1 s
        cov = sq / n - np.outer(mean, mean)
        var = np.einsum("ij,jk,ik->i", ph, cov, ph) / g ** 2 / max(
            1.0, n / max(1.0, 0.1 * rate_hz))
    return y, np.maximum(var, 1e-12) + s.quasi_static_floor_rad ** 2


def _pass_whole(w_rows: Rows, accel: np.ndarray, t: np.ndarray, rate_hz: float, tau_s: float,
                leave_out: np.ndarray, d_temp: TemperatureOffset | None, scale: bool,
                nodes: np.ndarray, starts: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One run's accelerometer direction in frame I, low-passed (:func:`_lowpass_i`, N×3
    column-major), its drift sums (:func:`_block_drift_sums`) and frame I at the rows
    ``starts`` (K×4), from the whole rate ``w_rows(0, N)`` and frame I at once: the plain
    version of :func:`_pass_blocks`."""
    w_b = w_rows(0, len(t))
    q_i, u = _lowpass_i(w_b, accel, t, rate_hz, None, tau_s, leave_out)
    q_s = q_i[np.zeros(0, np.int64) if starts is None else starts].copy()
    return u, _block_drift_sums(q_i, t, w_b, None if d_temp is None else d_temp.rows(0, len(t)),
                                scale, nodes), q_s


def _pass_blocks(w_rows: Rows, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                 tau_s: float, leave_out: np.ndarray, d_temp: TemperatureOffset | None,
                 scale: bool, nodes: np.ndarray, starts: np.ndarray | None = None,
                 block: int = 65536) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_pass_whole` a block of nodes at a time (:func:`_block_drift_sums`' blocks):
    the rate (``w_rows``), frame I (the strapdown kernel from the attitude the block before
    ended at), the rotated accelerometer and its drift sums made for the block, the
    accelerometer low-passed forward as it goes (the filter's state carried, as
    :func:`smoother._filtfilt_blocks` does), then backward in place: the same values to the
    bit, with one N×3 (the result) instead of the rate, frame I and the rotated
    accelerometer (80 B per sample; issue 19 item 5)."""
    from imucal.algo import iir
    from imucal.algo.attitude.smoother import _backward_pass, butter_sos

    n = len(t)
    if n <= 12:  # too short to filter (lowpass_two_way): as it was
        return _pass_whole(w_rows, accel, t, rate_hz, tau_s, leave_out, d_temp, scale, nodes,
                           starts)
    starts = np.zeros(0, np.int64) if starts is None else np.asarray(starts, np.int64)
    q_s = np.empty((len(starts), 4))
    t = np.ascontiguousarray(t, float)
    zero = bool(leave_out.any() and not leave_out.all())
    sos = butter_sos(rate_hz, tau_s)
    zi0 = iir.sos_initial_state(sos)[:, :, None]
    q_start = np.array([1.0, 0.0, 0.0, 0.0])
    # the forward pass starts at the mean of the first n0 rotated rows (row-major)
    m0 = min(n, max(1, int(math.ceil(tau_s * rate_hz))))
    q0 = np.empty((m0, 4))
    _strapdown(np.ascontiguousarray(w_rows(0, m0), float), t[:m0], q_start, q0)
    x0 = kernels.rotate(q0, accel[:m0])
    if zero:
        x0[leave_out[:m0]] = 0.0
    zi = zi0 * x0.mean(axis=0)
    del q0, x0
    n_w = 1 + (d_temp is not None) + 3 * scale
    sums = np.empty((len(nodes) - 1, n_w, 3, 3))
    nodes = np.asarray(nodes, np.int64)
    out = np.empty((3, n)).T  # column-major, as the low-pass's output was
    q_prev = q_start
    j0, a = 0, 0
    while a < n:
        if j0 < len(nodes) - 1:
            j1 = j0 + 1
            while j1 < len(nodes) - 1 and nodes[j1 + 1] - nodes[j0] <= block:
                j1 += 1
            z = int(nodes[j1])
        else:  # the last node's row
            z = n
        lo = max(a - 1, 0)  # from the last row of the block before
        w = np.ascontiguousarray(w_rows(lo, z), float)
        qb = np.empty((z - lo, 4))
        _strapdown(w, t[lo:z], q_prev, qb)
        q_prev = qb[-1].copy()
        q, w = qb[a - lo:], w[a - lo:]
        here = (starts >= a) & (starts < z)
        q_s[here] = q[starts[here] - a]
        x = kernels.rotate(q, accel[a:z])
        if zero:
            x[leave_out[a:z]] = 0.0
        _, zi = iir.sosfilt(sos, x, zi, out=out[a:z])
        if j0 < len(nodes) - 1:
            cols = [np.ones(z - a)] + ([d_temp.rows(a, z)] if d_temp is not None else []) \
                + ([w[:, 0], w[:, 1], w[:, 2]] if scale else [])
            _drift_sums(q, np.ascontiguousarray(t[a + 1:z + 1] - t[a:z], float),
                        np.ascontiguousarray(np.stack(cols, axis=1), float),
                        nodes[j0:j1 + 1] - a, sums[j0:j1])
            j0 = j1
        a = z
    _backward_pass(sos, zi0, out, _BLOCK)  # backward, in place (smoother._filtfilt_blocks)
    for a in range(0, n, _BLOCK):  # the direction: _lowpass_i's norm, a block at a time
        blk = out[a:a + _BLOCK]
        blk /= np.maximum(np.linalg.norm(blk, axis=1, keepdims=True), 1e-12)
    return out, sums, q_s


def _block_drift_sums(q: np.ndarray, t: np.ndarray, w_b: np.ndarray,
                      d_temp: np.ndarray | None, scale: bool, nodes: np.ndarray,
                      block: int = 65536) -> np.ndarray:
    """:func:`drift_sums` of the weight columns 1, ΔT (``d_temp``, when given) and the rate's
    three axes (``w_b``, with ``scale``), built a block of about ``block`` samples at a time
    (the N×W stack cost 40 B per sample; issue 19 item 5): each step's sum is the kernel's
    own, over the same samples in the same order. The time steps dt_k = t_{k+1} − t_k (sample
    k's reading turns the step k → k+1) are formed a block at a time too: a step's samples end
    before the last node, so every t_{k+1} is there."""
    n_w = 1 + (d_temp is not None) + 3 * scale
    out = np.empty((len(nodes) - 1, n_w, 3, 3))
    nodes = np.asarray(nodes, np.int64)
    j0 = 0
    while j0 < len(nodes) - 1:
        j1 = j0 + 1
        while j1 < len(nodes) - 1 and nodes[j1 + 1] - nodes[j0] <= block:
            j1 += 1
        a, z = int(nodes[j0]), int(nodes[j1])
        cols = [np.ones(z - a)] + ([d_temp[a:z]] if d_temp is not None else []) \
            + ([w_b[a:z, 0], w_b[a:z, 1], w_b[a:z, 2]] if scale else [])
        dt = np.ascontiguousarray(t[a + 1:z + 1] - t[a:z], float)
        _drift_sums(np.ascontiguousarray(q[a:z], float), dt,
                    np.ascontiguousarray(np.stack(cols, axis=1), float), nodes[j0:j1 + 1] - a,
                    out[j0:j1])
        j0 = j1
    return out
