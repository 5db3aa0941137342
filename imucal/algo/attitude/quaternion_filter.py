"""The `quaternion` method: a quaternion complementary filter with a Kalman estimate of the gyro
bias, correct at any attitude (no Euler angles inside).

Structure (inspired by the published structure of VQF, Laidig & Seel 2023; written anew):
  1. strapdown: q_g ← q_g ⊗ exp((ω − b)·dt), the gyro-only attitude in a quasi-inertial frame;
  2. the accelerometer is rotated into that frame, a_I = q_g·a·q_g*, and low-passed there
     (second-order Butterworth, time constant ``tau_s``): linear accelerations, which average out
     in an inertial frame but not in the sensor frame, are filtered away rather than followed;
  3. the inclination correction q_c (a rotation about horizontal axes) turns the low-passed a_I
     to vertical, fully, at every step; the output is q = q_c ⊗ q_g. q_c's own rotation about
     the world vertical (the twist of its swing–twist split) is held at its start's: each
     step turns about a horizontal axis, but a product of turns about changing horizontal
     axes turns about the vertical too (the correction path's holonomy), a heading the
     accelerometer cannot have seen — with the whole bias known, up to 1.8° of a simulated
     drone flight's yaw (0.2° of a flight's) on top of the gyro's own; held, the heading is
     the gyro integration's and the inclination is unchanged (a turn about the world
     vertical on the left leaves the vertical seen in the sensor frame as it was);
  4. gyro bias: a Kalman filter whose state is (b, c), the bias b + c·θ with θ = T − T₀ the
     sensor's low-passed temperature less its start (rad/s, rad/s/°C; covariance P, 6×6; c's
     prior uniform within the datasheet's bound ``bias_tempco_dps_per_c``; without a
     temperature θ = 0 and it is the three-state filter of b). A warming sensor's bias moves
     with its temperature in one direction: a random walk in T (P opened by tempco²·|ΔT|)
     would forget what each observation of the bias said, while c keeps it, so the rest
     before take-off and every tilt that observes an axis pin the slope down —
       * prediction: P(b) grows by the bias drift allowed, never beyond its initial value: with
         a temperature the gyro's own wander beyond b + c·θ
         (``bias_random_walk_dps_per_sqrt_s``), without one anything the sensor's warming may
         do (``bias_forgetting_s``, as VQF's); c does not drift;
       * every measurement below is of the bias now, H·(b + c·θ): its matrix for (b, c) is
         [H, θ·H];
       * in motion the correction of step 3 is the measurement: a bias error δb makes the
         estimate turn by R·δb per second, which the correction takes back, so
         −c/dt ≈ lp(R)·b_true (R the attitude's rotation matrix, lp the same low-pass as step 2,
         whose lag the correction has); only its horizontal (world x, y) part is observed, the
         vertical part is a weak pseudo-measurement towards zero (``bias_vertical_forgetting``);
         each innovation is clipped to ``bias_clip_dps``;
       * at rest the low-passed gyro is a direct measurement of b, its variance the gyro's
         noise density measured there (:func:`rest_noise_factor`: from the short less the
         long average of the rest detector, whose band leaves out the rotor tones that
         average out, where the per-sample variance white over 0.1 s made a drone's idling
         rest worth a tenth of what it holds): a rest averages the gyro as an alignment does,
         for as long as the drift allowed lets it, and with b + c·θ it sees the bias follow
         the warming (VQF instead gives the rest update a variance that makes it settle at a
         fixed σ, 0.03 deg/s: with an alignment better than that, the still start before
         take-off taught nothing and its 1 s mean was kept). Rest needs the gyro and the
         accelerometer steady: their short averages (``rest_short_tau_s``, which removes motor
         vibration above a few hertz) within thresholds of their long averages for
         ``rest_s``, and the low-passed gyro consistent with the bias estimate (a χ² gate on
         the innovation with the bias's covariance). A slow turn or a hover that is still
         turning is steady, but its rate is far from the bias and fails the gate: the filter
         abstains instead of learning the turn rate as bias.
       * tilt anchors (the `quaternion` method's, :data:`METHOD_QUATERNION`;
         ``level_acc_mps2``): where the accelerometer has been steady for ``level_s`` with
         its norm at gravity (a hover, a pause: turning about the vertical at most), its
         long average in frame I is the vertical without the low-pass's wander. From one
         anchor to the next, frame I turns gravity's direction by ∫R·(b − b̂) dt: an update
         of the bias along the axes the tilts in between made horizontal (the body's z too
         when it tilted), worth what two directions to 1.5 mrad allow, less what the
         sensor's errors the filter does not model make of them: the gyro's scale and
         cross-axis errors × the rotation in between (E·∫R·ω dt) and the accelerometer's
         direction error turned with the sensor's heading and pose — the datasheet's,
         or a calibration's residual when one was applied (without them a flight's
         sustained turns were taken as bias: raw simulated flights ended 5–9σ off,
         finding T9-12) — gated by χ². The
         correction's rate above is a sample's worth of the same thing buried in the
         wander (on a simulated flight a 10 s window's mean misses by 1–3 mrad/s, where two
         hovers 12 s apart measure the drift to ≈ 0.1 mrad/s). Anchors are compared only in
         the same pose and at the same vibration (an accelerometer's errors tilt its
         direction by where gravity falls and by rectified vibration). The bias along
         the vertical is left to these updates, correlations included: making it abstain
         in flight (a consider update that leaves the bias and its coefficient along the
         vertical seen in the sensor frame as they were; or the correlations between that
         part and the rest of the state dropped before an update; or held unless the
         update's own information about it is a fraction of its variance) was tried on
         the simulated flights (seeds 0–5 and 12–51): yaw ≤ VQF's on 31–37 of 46, the
         summed yaw 87.0–98.0° against 37/46 and 86.8° with none of them — what the
         anchors say of the vertical, mostly through the correlations that the tilts
         between them built, is worth more than its noise.
     The bias σ over time is √diag of the bias's covariance, [I, θI]·P·[I, θI]ᵀ.
  5. coordinated turns are left out: a turn banked φ reads g/cos φ along the body z axis, so the
     accelerometer alone would call it level. While the accelerometer's norm averaged over
     ``disturbance_tau_s`` exceeds the gravity seen when still by ``disturbance_mps2`` and the
     rate about the vertical exceeds ``turn_rate_dps`` (a miscalibrated accelerometer's norm
     changes with tilt, not with turning about the vertical), for ``disturbance_min_s``, the
     low-pass is set back to its state when the norm left g, and it, the correction and the
     motion bias updates pause while the gyro carries the attitude — for at most
     ``disturbance_max_s``, after which the accelerometer is trusted again. Back-and-forth
     motion does not trigger it (its norm keeps coming back to g; it averages out in frame I),
     nor, with ``turn_horizontal`` (the `quaternion` method's), an excess that is vertical
     (a climb while yawing): until confirmed, the norm's excess must be horizontal.
     What the bias learnt since the norm left g is taken back with the low-pass (it came from
     the turn's accelerometer), and so is what it learnt one to two lookbacks
     (2·``disturbance_tau_s``) before, as the norm's average lags the roll-in; a condition back
     within ``turn_rejoin_s`` of the last one's end (an onset that dips before it is confirmed)
     keeps the first one's bias; until the turn is confirmed or the condition ends the estimate
     reported (and its σ) is the one from before it (what it learnt meanwhile is kept only if no
     turn is confirmed); after the turn the motion updates wait ``turn_settle_s`` (the
     correction then is the drift the gyro accumulated over the turn coming back through the
     low-pass, not a rate). So do they after a start without an alignment at rest (a recording,
     or the smoother's backward pass, that starts in motion): the low-pass is forgetting a start
     taken from an accelerometer that carries the motion, and learning that as bias gave the
     backward pass up to 29 mrad/s of error near the flight's end.
The attitude at sample k includes that sample's gyro and accelerometer readings.

The compiled loop :func:`_run` (started by :func:`_init_state`, its whole state in one array)
runs over the whole recording here and chunk by chunk in imucal.live.attitude; it has a plain
Python twin, :func:`filter_reference`, written with the numpy quaternion helpers; a test keeps
them equal.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat
from imucal.algo.quaternion_kernels import q_exp as _exp
from imucal.algo.quaternion_kernels import q_mul as _mul
from imucal.algo.quaternion_kernels import q_rotate as _rot
from imucal.algo.timebase import step_cap
from imucal.errors import ImucalError
from imucal.mpu6050 import G0


@dataclass(frozen=True)
class QuaternionFilterSettings:
    tau_s: float = 3.0
    """Accelerometer low-pass time constant in the quasi-inertial frame, s (the gain)."""
    rest_s: float = 1.5
    """Time the sensor must stay steady before it counts as at rest, s."""
    rest_gyro_dps: float = 2.0
    """Deviation of the short-averaged gyro from its long average allowed at rest, deg/s."""
    rest_acc_mps2: float = 0.5
    """Deviation of the short-averaged accelerometer from its long average allowed, m/s²."""
    rest_filter_tau_s: float = 0.5
    """Time constant of the long averages of the rest detector, s."""
    rest_short_tau_s: float = 0.05
    """Time constant of the short averages (vibration pre-filter) of the rest detector, s."""
    rest_gate: float = 4.0
    """Rest is accepted only when the low-passed gyro is within this many σ (Mahalanobis, with
    the bias covariance P plus bias_sigma_rest_dps²) of the bias estimate."""
    bias_sigma_init_dps: float = 0.5
    """Prior σ of the bias when the filter starts without an initial alignment, deg/s."""
    bias_sigma_motion_dps: float = 0.1
    """Steady-state σ the bias reaches from motion updates alone, deg/s."""
    bias_sigma_rest_dps: float = 0.03
    """σ of the rest rate about the bias the rest gate allows besides P, deg/s."""
    bias_forgetting_s: float = 100.0
    """Time over which the bias may drift by bias_sigma_motion_dps (process noise without a
    temperature; it also sets the motion updates' variance), s."""
    bias_random_walk_dps_per_sqrt_s: float = 0.003
    """With a temperature, the bias's drift beyond b + c·θ (a random walk: its process noise
    instead of bias_forgetting_s's), deg/s/√s. A warming sensor's bias moves with θ, which c
    carries; what is left is the gyro's own in-run wander (the simulator's rate random walk
    is 2e-5 rad/s²/√Hz ≈ 0.0011 deg/s/√s; 0.003 allows for a real unit's bias instability).
    bias_forgetting_s's 0.01 deg/s/√s let b wander 0.06 deg/s in 30 s, so a rest at two
    temperatures could not tell c·Δθ from wander and c was not learnt (the z bias of drone
    seeds 1, 4, 9 ran 5–6.5 mrad/s off through the warm-up). The simulator's own 0.0011 does not
    help the yaw on its flights (seeds 0–51: ≤ VQF's on 41/52 against 42/52, seed 25 lost;
    summed 99.8° against 98.7°)."""
    bias_vertical_forgetting: float = 1e-4
    """Weight of the pseudo-measurement pulling the unobservable (world-vertical) part of the
    bias to zero, relative to a motion measurement."""
    bias_tempco_dps_per_c: float = 0.16
    """Bound of the bias's temperature coefficient (the datasheet's: ZRO ±20 deg/s over
    −40…85 °C), deg/s/°C: with a temperature the bias is b + c·(T − T₀), c a Kalman state per
    axis whose prior is uniform within ± this (σ = bound/√3); T the low-passed temperature, T₀
    its start (0: c left out)."""
    bias_tempco_tempcal_dps_per_c: float = 0.016
    """The same bound when a temperature model (``imucal tempcal``) has already corrected the
    samples (fuse: the calibration's model applied within its valid range; used in place of
    bias_tempco_dps_per_c): what is left is the fit's error and the unit's tempco
    repeatability, taken as a tenth of the datasheet's bound. With the datasheet's bound there,
    c took up the noise of the rests as a slope and carried it through the flight: simulated
    drones (seeds 0–51, 1.5 g) after a tempcal whose slopes are off by up to 0.01 deg/s/°C, median
    yaw drift 3.58 → 2.01° (VQF 53.7°); any bound from 0.005 to 0.03 gives the same within 4 %."""
    temperature_tau_s: float = 1.0
    """Time constant of the temperature's low-pass for that, s: only against its reading's
    noise, which is small (a count is 1/340 °C: 0.008 mrad/s at the bound), while every second
    of lag costs c·dT/dt (a drone's IMU warming 0.02 °C/s, c at 2 mrad/s/°C: 0.04 mrad/s per
    second of lag; 10 s, as before, left drone seeds 1 and 4 0.35–0.5 mrad/s further off)."""
    bias_clip_dps: float = 2.0
    """Largest bias innovation one motion update may use, deg/s."""
    level_acc_mps2: float = 0.0
    """Quasi-static tilt anchors (0: none): where the accelerometer has been steady (its short
    average within this of its long average, m/s², and the long average's norm within
    level_norm_mps2 of the gravity seen when still) for level_s — a hover, a pause, whatever
    turns only about the vertical — its long average is the vertical, free of the low-pass's
    wander (simulated flights' hovers: within 0.07° of the truth). Between two such anchors
    the gyro's frame I turned gravity's direction by ∫R·(b − b̂) dt, R the strapdown's
    rotation: the tilts in between (up to 60° in a flight) make the bias's components along
    the tilted axes, the body's vertical too, observable from the two anchors' directions,
    one Kalman update per anchor (its variance 2·level_tilt_sigma_rad² plus the gyro's angle
    random walk over the interval, measured at rest; a χ² gate, level_gate σ, abstains)."""
    level_norm_mps2: float = 0.1
    """See level_acc_mps2."""
    level_s: float = 2.0
    """See level_acc_mps2, s."""
    level_tilt_sigma_rad: float = 0.00065
    """1σ of an anchor's direction per horizontal axis, rad: the simulated flights' hovers'
    measured 1σ (flight seeds 0–19, 188 hovers: 0.62–0.65 mrad per axis; median 0.6 mrad,
    largest 1.2 mrad off; 0.39–0.52 mrad were an anchor the mean over its whole steady run,
    median 2.7 s). It was 1.5 mrad, a bound on the largest; with the gyro matrix's residual
    a calibration's own (``ImuData.gyro_matrix_sigma``), the measured 1σ wins the yaw: flight
    seeds 0–51 (the bench's calibration, exact: matrix 1σ 0), yaw ≤ VQF's on 43/52 against
    41/52 at 1.5 mrad, summed 93.5° against 99.6° (VQF 156.4°); seeds 20–51, which the
    measurement did not use, 26/32 against 25/32 (57.0° against 62.7° before either change);
    42–43/52 anywhere from 0.5 to 1.0 mrad. Seeds 2 and 6, where the whole bias's z did not
    drift in flight (VQF holds its start there, and wins), lose more (0.55 → 0.83°, 1.03 →
    1.15°): the anchors' vertical information is what moves the estimate there (without
    anchors it stays within 0.16 mrad/s), and more weight moves it further; it is what
    follows the drift everywhere else. Raw flights' final bias stays within 2σ (the σ
    holds the datasheet's errors then, tests/test_quaternion_bias_coverage.py)."""
    level_max_s: float = 60.0
    """Longest interval between two anchors that is used, s."""
    level_gyro_noise_dps_per_sqrt_hz: float = 0.005
    """The gyro's rate noise density for the anchors' angle random walk, deg/s/√Hz (the
    datasheet's; the rest detector's measure of it in flight holds the manoeuvres)."""
    level_vibration_ratio: float = 1.5
    """Two anchors are compared only when their vibration (the accelerometer's rms about its
    short average) is within this ratio: the accelerometer's mean direction moves by up to
    1.5 mrad when the motors start (a simulated flight's still start against its hovers),
    a tilt that is not the gyro's drift."""
    level_pose_deg: float = 10.0
    """Two anchors are compared only when the accelerometer points within this angle in the
    sensor frame at both, deg: its calibration's errors (offsets, scale, misalignment) tilt
    its direction by an amount that depends on where gravity falls in the sensor, and cancel
    only between anchors in the same pose (a multirotor's hovers, level each time)."""
    level_gate: float = 4.0
    """An anchor's update is used only when its innovation is within this many σ
    (Mahalanobis, 2 degrees of freedom, with the bias's covariance)."""
    level_gyro_scale_sigma: float = 0.03 / math.sqrt(3.0)
    """1σ of each of the gyro's scale errors the filter does not model, as a fraction (the
    datasheet's ±3 % sensitivity tolerance, uniform): between two anchors they turn frame I
    by E·∫R·ω dt, a tilt that is not the bias, added to the anchor's measurement variance
    along its principal axes. A sustained rate (a flight's circuit turning one way) makes it
    large: without it the anchors of simulated flights (raw, seeds 1–12) took 1–3 % × the
    turn's rate as bias, the final estimate up to 8.9σ off (finding T9-12); with it and
    level_accel_tilt_sigma_rad, within 2σ on 35 of 36 axes, largest 2.7σ."""
    level_gyro_cross_axis_sigma: float = 0.02 / math.sqrt(3.0)
    """The same for each cross-axis error (the datasheet's ±2 %)."""
    level_accel_tilt_sigma_rad: float = 0.031
    """1σ of the accelerometer's direction error per axis perpendicular to gravity, rad,
    the same at two anchors in the same pose but turned with the sensor: what the heading
    turned between them (R₂ − R₁, the strapdown's rotations) makes of it is added to the
    anchor's measurement variance, and the pose's own change (≤ level_pose_deg) too, at the
    same σ per radian. Uncalibrated, the datasheet's offsets (±50 mg on x, y, uniform:
    0.029 rad) and cross-axis (±2 %: 0.012) make 0.031 rad; fuse takes
    level_accel_tilt_calibrated_sigma_rad after a calibration."""
    level_accel_tilt_calibrated_sigma_rad: float = 0.001
    """The same after a calibration, rad: the fit's own error (a simulated multi-position
    calibration's offsets ≈ 1 mm/s², angles ≈ 0.015°: 0.1–0.3 mrad) and what the offsets move
    with the temperature since (the datasheet's ±0.5 mg/°C, uniform, over 3 °C: 0.9 mrad);
    fuse uses it when the data say a calibration was applied."""
    level_gyro_scale_calibrated_sigma: float = 0.0015
    """level_gyro_scale_sigma and level_gyro_cross_axis_sigma after a calibration: a
    multi-position calibration's gyro matrix 1σ (``gyro.matrix_sigma`` of simulated sessions:
    0.0001–0.0015, the larger taken), used when the calibration gives none (fuse takes its
    own ``gyro.matrix_sigma`` when it has one, :func:`calibrated_anchors`). On the
    benchmark's exactly calibrated flights (matrix σ 0) this fixed value cost flight seed
    9's yaw 2.02° → 2.49° (VQF 2.49°)."""
    bias_estimation: bool = True
    """False: the bias stays at its initial value."""
    butterworth: bool = True
    """Low-pass: a second-order Butterworth at f_c = √2/(2πτ) (regular sampling), else two
    first-order stages."""
    disturbance_mps2: float = 0.15
    """|lp(a)| − g_still beyond which the accelerometer is left out while turning, m/s² (0:
    never)."""
    turn_rate_dps: float = 5.0
    """Rate about the vertical (averaged like the norm) that makes it a turn, deg/s."""
    disturbance_tau_s: float = 0.5
    """Time constant of the accelerometer average whose norm is checked, s."""
    turn_horizontal: bool = False
    """Until a turn is confirmed, it also needs the averaged accelerometer's horizontal part
    (in the world frame) to make the norm's excess: √(g_still² + |a_h|²) − g_still above the
    same threshold. A coordinated turn's excess is centripetal, horizontal; a climb's or a
    braked descent's is vertical (the simulated flight's vertical accelerations, above g for
    seconds at 0.1 Hz while yawing, were taken for a 4.1 s turn: flight seed 27, inclination
    1.07× VQF's, 1.00× with this). The world frame is the attitude the gyro carried from where
    the condition began: by the filter's own, which the low-pass leans into the turn
    meanwhile, the horizontal part shrank and a drone's 14 s turn fell apart into pieces too
    short to confirm."""
    disturbance_min_s: float = 3.0
    """The norm must stay off for this long before the accelerometer is left out (and what
    the low-pass took in since it left is taken back), s."""
    disturbance_max_s: float = 60.0
    """Longest time the accelerometer is left out in one stretch, s."""
    disturbance_grace_s: float = 0.0
    """Dips of the turn condition shorter than this do not end a turn, s (0: any dip does; on
    BROAD's hand-held translations a grace of 0.3 s already lets their norm swings add up to
    false turns)."""
    turn_rejoin_s: float = 3.0
    """A turn condition that comes back within this long after the last one ended keeps the
    bias as it was before the first (what the bias learnt in between is taken back too if
    the turn is then confirmed): a coordinated turn's onset often dips below the threshold
    before the turn is confirmed, and the bias learnt from its accelerometer until the dip
    was kept (a drone's x bias 1.1 mrad/s off after one turn), s (0: every one anew)."""
    turn_settle_s: float = 6.0
    """After a turn that was left out, the motion updates of the bias wait this long (the
    low-pass, held through the turn, is still taking in where the gyro carried the attitude:
    its correction is the drift accumulated over the turn, not a rate), s; two of the default
    tau_s, the low-pass's settling time. The same wait follows a start without an alignment
    at rest (no ``b0_sigma``)."""
    gravity_mps2: float = G0


DEFAULT_QUATERNION = QuaternionFilterSettings()
METHOD_QUATERNION = QuaternionFilterSettings(level_acc_mps2=0.1, turn_horizontal=True)
"""The `quaternion` method's settings (imucal fuse, the live attitude): the defaults with the
tilt anchors and the turn's horizontal test on (DEFAULT_QUATERNION has them off; the
smoother's passes take the horizontal test, SmootherSettings.bias, but no anchors). On the
simulated flights (seeds 0–5 and 12–51, not the held-out 6–11): yaw ≤ VQF's on 37/46 against
32/46 without, the summed yaw 86.9° against 98.7° (VQF 134.7°); the drones unchanged (their
turning hovers are not steady enough to anchor).

Where it loses to VQF (flight seeds 0–51, as measured when this was written: 2, 3, 6, 12,
24, 32, 38, 46, 48, 50; with the calibration's own gyro matrix σ and the anchors' measured
1σ, level_tilt_sigma_rad: 2, 3, 6, 23, 24, 32, 38, 48, 50 — 43/52), the whole
bias's z drifted little in flight: VQF holds its start estimate (the slope of its in-flight
change on that drift 0.09 over the 48 seeds where its estimate did not run off by 2 mrad/s
or more, this filter's 0.31 over all 52), which wins where the drift is small — wins by
|drift|: below 0.15 mrad/s 4/8, 0.15–0.4 8/10, 0.4–0.8 12/15, above 18/19. The yaw is the
world-vertical bias error integrated (seeds 2, 3, 6 at 120 s: 0.60, 0.31, 1.03° against the
yaw error's 0.58, 0.34, 1.05°), and the error is made in flight: started from the whole bias
exactly, the filter loses all 10 still (yaw ≤ VQF's 40/52); what it learns of z in flight
scatters by 0.25 mrad/s about 0.35 × the drift, where the drifts of 2, 3, 6 are 0.00–0.09
mrad/s. Known exactly, the bias's
temperature part alone (the simulator's truth) gives 1.21, 1.03, 0.38° there against
VQF's 0.23, 0.32, 0.32°: on 2 and 3 the gyro's rate random walk cancelled the warm-up's
trend, which six axes do not see in level flight (bench_attitude.py prints the drift per
case).

Tried for those seeds and not kept (flight seeds 0–51, the bench's calibration, VQF in the
same process; before either change above: yaw ≤ VQF's 40/52, summed 103.0°):

  - a held hypothesis for the z bias (unmoved since the last rest, H0) against the
    filter's own (H1), the bias used the two averaged by their posterior weights (the
    Savage–Dickey ratio on a clone state of the z bias at the rest): prior 0.2, 0.5, 0.8,
    0.95, 0.99 → 40, 40, 36, 35, 36/52, summed 105.2°, 108.4°, 111.7°, 113.4°, 113.9°;
    with the two changes above, prior 0.2, 0.5, 0.8 → 41, 41, 39/52 (96.4°, 102.0°,
    108.4°; 43/52 and 93.5° without it). Seed 2 goes 0.55 → 0.35° (0.5) and 0.23° (0.95,
    VQF's), seed 6 1.03 → 0.78° and 0.56°, but the drifting seeds lose more;
  - a bank of filters with the bias random walk 0.0011, 0.003, 0.008 deg/s/√s, weighted
    by their anchors' innovation likelihoods, the attitude their weighted quaternion mean:
    39/52, 104.2° (the likelihood picks 0.0011, the simulator's own: its share of the
    weight at the end 0.71–0.92); with a 30 s fading memory 39/52, 103.6°; 0.0003, 0.003,
    0.012: 39/52, 104.5°; 0.003, 0.012: 40/52, 103.0°;
  - one bias_random_walk_dps_per_sqrt_s of 0.0011, 0.002, 0.005, 0.008, 0.012: 39, 39, 41,
    41, 40/52, summed 104.5°, 103.9°, 101.0°, 98.7°, 97.5°;
  - bias_tempco_dps_per_c 0.05, 0.3: 39, 39/52, 109.0°, 94.5°.

An oracle that picks per seed the best of those thirteen variants reaches 44/52; seeds 3, 6,
24, 32, 35, 38, 48 and 50 lose under every one. Holding the bias, the evidence does not say
where to hold: the seeds where nothing drifted (2, 3, 6, 38: 0.00–0.09 mrad/s) are those
where holding wins, and even the whole bias known exactly at take-off and held loses to
VQF on 2 and 6 (0.30°, 0.44° against 0.23°, 0.32°) — VQF's estimate's noise going the
drift's way — while every step towards holding costs the seeds that drift."""

def calibrated_anchors(s: QuaternionFilterSettings,
                       gyro_matrix_sigma: np.ndarray | None = None) -> QuaternionFilterSettings:
    """``s`` with the tilt anchors' sensor errors (the accelerometer's direction, the gyro's
    scale and cross-axis) at what a calibration leaves (its ``…_calibrated_…`` settings);
    the gyro's from the calibration's own matrix 1σ when it gives one (``gyro_matrix_sigma``,
    3×3: the RMS of its diagonal for the scale errors, of the rest for the cross-axis)."""
    from dataclasses import replace

    scale = cross = s.level_gyro_scale_calibrated_sigma
    if gyro_matrix_sigma is not None:
        sg = np.asarray(gyro_matrix_sigma, float).reshape(3, 3)
        off = ~np.eye(3, dtype=bool)
        scale = float(np.sqrt(np.mean(np.diag(sg) ** 2)))
        cross = float(np.sqrt(np.mean(sg[off] ** 2)))
    return replace(s, level_accel_tilt_sigma_rad=s.level_accel_tilt_calibrated_sigma_rad,
                   level_gyro_scale_sigma=scale, level_gyro_cross_axis_sigma=cross)


# indices into the coefficient array the compiled loop takes (QuaternionCoefficients.as_array)
_B0, _B1, _B2, _A1, _A2 = 0, 1, 2, 3, 4
_TAU, _REST_MIN, _REST_TAU, _REST_SHORT, _REST_GYR, _REST_ACC = 5, 6, 7, 8, 9, 10
_P0, _V, _W_MOTION, _W_VERT, _REST_CORR, _CLIP, _GATE2, _DIST, _G, _ESTIMATE = range(11, 21)
_GATE_VAR, _DIST_MAX, _DIST_TAU, _DIST_MIN, _TURN, _GRACE, _SETTLE = 21, 22, 23, 24, 25, 26, 27
_PC = 28
_STEP_CAP = 29
_REJOIN = 30
_TURN_H = 31
_LV_ACC, _LV_NORM, _LV_MIN, _LV_SIG2, _LV_MAX, _LV_GATE2, _LV_ARW2, _LV_VIBR = range(32, 40)
_LV_POSE = 40
_LV_SCALE2, _LV_CROSS2, _LV_ACC_TILT2 = 41, 42, 43
_N_COEF = 44


@dataclass(frozen=True)
class QuaternionCoefficients:
    """What the per-sample loop needs that is the same at every sample, derived once from the
    settings and the nominal sample period (SI units: s, rad/s, (rad/s)², m/s²)."""

    biquad: tuple[float, float, float, float, float]
    """(b0, b1, b2, a1, a2) of the Butterworth low-pass; zeros: two first-order stages."""
    tau_s: float
    rest_min_s: float
    rest_tau_s: float
    rest_short_tau_s: float
    rest_gyro_rad_s: float
    rest_acc_mps2: float
    bias_p0: float
    """Initial (and largest) bias variance, (rad/s)²."""
    bias_v_per_s: float
    """Bias process noise, (rad/s)² per second."""
    w_motion: float
    w_vertical: float
    rest_noise_factor_s: float
    """Measurement variances of the motion and vertical updates, (rad/s)²; the rest update's is
    the variance of the gyro's noise measured at rest (the short less the long average) times
    rest_noise_factor_s / dt (:func:`rest_noise_factor`)."""
    bias_clip_rad_s: float
    rest_gate2: float
    rest_gate_var: float
    """Variance of the rest rate about the bias allowed besides P (σ_rest²), (rad/s)²."""
    disturbance_mps2: float
    turn_rate_rad_s: float
    disturbance_tau_s: float
    disturbance_min_s: float
    disturbance_max_s: float
    disturbance_grace_s: float
    turn_settle_s: float
    gravity_mps2: float
    estimate_bias: bool
    tempco_p0: float = 0.0
    """Prior variance of the temperature coefficient states, (rad/s/°C)²."""
    turn_rejoin_s: float = 0.0
    step_cap_s: float = math.inf
    """The longest interval a sample's rate is integrated over, s (timebase.step_cap: across
    a gap the rest of the interval is unmeasured rotation, not the sample's rate)."""
    turn_horizontal: bool = False
    level_acc_mps2: float = 0.0
    level_norm_mps2: float = 0.1
    level_s: float = 2.0
    level_tilt_var_rad2: float = 0.0
    level_max_s: float = 60.0
    level_gate2: float = 16.0
    level_arw2: float = 0.0
    """The gyro's noise density squared, (rad/s)²/Hz."""
    level_vibration_ratio: float = 1.5
    level_pose_cos: float = 1.0
    level_gyro_scale_var: float = 0.0
    """Variance of each of the gyro's scale errors (the diagonal of its matrix's error)."""
    level_gyro_cross_var: float = 0.0
    """Variance of each of its cross-axis errors (the off-diagonal entries)."""
    level_accel_tilt_var_rad2: float = 0.0
    """Variance of the accelerometer's direction error per axis ⊥ gravity, rad²."""

    @classmethod
    def from_settings(cls, s: QuaternionFilterSettings, t: np.ndarray,
                      temperature: bool = False) -> QuaternionCoefficients:
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
        v_step = math.radians(s.bias_sigma_motion_dps) ** 2 * dt / s.bias_forgetting_s
        v_per_s = math.radians(s.bias_random_walk_dps_per_sqrt_s) ** 2 if temperature \
            else v_step / dt
        p_motion = math.radians(s.bias_sigma_motion_dps) ** 2
        p_rest = math.radians(s.bias_sigma_rest_dps) ** 2
        # W such that the steady state of P ← (P + V)·W/(P + V + W) is p: W = p²/V + p
        w_motion = p_motion ** 2 / v_step + p_motion
        return cls(
            biquad=_butter(s.tau_s, t) if s.butterworth else (0.0,) * 5,
            tau_s=s.tau_s, rest_min_s=s.rest_s, rest_tau_s=s.rest_filter_tau_s,
            rest_short_tau_s=s.rest_short_tau_s, rest_gyro_rad_s=math.radians(s.rest_gyro_dps),
            rest_acc_mps2=s.rest_acc_mps2, bias_p0=math.radians(s.bias_sigma_init_dps) ** 2,
            bias_v_per_s=v_per_s, w_motion=w_motion,
            w_vertical=w_motion / max(s.bias_vertical_forgetting, 1e-10),
            rest_noise_factor_s=rest_noise_factor(s),
 bias_clip_rad_s=math.radians(s.bias_clip_dps),
            rest_gate2=s.rest_gate ** 2, rest_gate_var=p_rest,
            disturbance_mps2=s.disturbance_mps2, turn_rate_rad_s=math.radians(s.turn_rate_dps),
            disturbance_tau_s=s.disturbance_tau_s,
            disturbance_min_s=s.disturbance_min_s, disturbance_max_s=s.disturbance_max_s,
            disturbance_grace_s=s.disturbance_grace_s, turn_settle_s=s.turn_settle_s,
            turn_rejoin_s=max(s.turn_rejoin_s, 0.0),
            gravity_mps2=s.gravity_mps2,
            estimate_bias=s.bias_estimation,
            tempco_p0=math.radians(max(s.bias_tempco_dps_per_c, 0.0)) ** 2 / 3.0,
            step_cap_s=step_cap(1.0 / dt) if dt > 0 else math.inf,
            turn_horizontal=s.turn_horizontal,
            level_acc_mps2=max(s.level_acc_mps2, 0.0), level_norm_mps2=s.level_norm_mps2,
            level_s=s.level_s, level_tilt_var_rad2=s.level_tilt_sigma_rad ** 2,
            level_max_s=s.level_max_s, level_gate2=s.level_gate ** 2,
            level_arw2=math.radians(s.level_gyro_noise_dps_per_sqrt_hz) ** 2,
            level_vibration_ratio=s.level_vibration_ratio,
            level_pose_cos=math.cos(math.radians(s.level_pose_deg)),
            level_gyro_scale_var=s.level_gyro_scale_sigma ** 2,
            level_gyro_cross_var=s.level_gyro_cross_axis_sigma ** 2,
            level_accel_tilt_var_rad2=s.level_accel_tilt_sigma_rad ** 2)

    def as_array(self) -> np.ndarray:
        a = np.zeros(_N_COEF)
        a[_B0:_A2 + 1] = self.biquad
        a[_TAU], a[_REST_MIN], a[_REST_TAU] = self.tau_s, self.rest_min_s, self.rest_tau_s
        a[_REST_SHORT], a[_REST_GYR] = self.rest_short_tau_s, self.rest_gyro_rad_s
        a[_REST_ACC], a[_P0], a[_V] = self.rest_acc_mps2, self.bias_p0, self.bias_v_per_s
        a[_W_MOTION], a[_W_VERT], a[_REST_CORR] = self.w_motion, self.w_vertical, \
            self.rest_noise_factor_s
        a[_CLIP], a[_GATE2], a[_DIST] = self.bias_clip_rad_s, self.rest_gate2, self.disturbance_mps2
        a[_DIST_MAX] = self.disturbance_max_s
        a[_DIST_TAU], a[_DIST_MIN] = self.disturbance_tau_s, self.disturbance_min_s
        a[_TURN], a[_GRACE] = self.turn_rate_rad_s, self.disturbance_grace_s
        a[_SETTLE] = self.turn_settle_s
        a[_G], a[_ESTIMATE] = self.gravity_mps2, 1.0 if self.estimate_bias else 0.0
        a[_GATE_VAR] = self.rest_gate_var
        a[_PC] = self.tempco_p0
        a[_STEP_CAP] = self.step_cap_s
        a[_REJOIN] = self.turn_rejoin_s
        a[_TURN_H] = 1.0 if self.turn_horizontal else 0.0
        a[_LV_ACC], a[_LV_NORM], a[_LV_MIN] = self.level_acc_mps2, self.level_norm_mps2, \
            self.level_s
        a[_LV_SIG2], a[_LV_MAX], a[_LV_GATE2] = self.level_tilt_var_rad2, self.level_max_s, \
            self.level_gate2
        a[_LV_ARW2], a[_LV_VIBR] = self.level_arw2, self.level_vibration_ratio
        a[_LV_POSE] = self.level_pose_cos
        a[_LV_SCALE2], a[_LV_CROSS2] = self.level_gyro_scale_var, self.level_gyro_cross_var
        a[_LV_ACC_TILT2] = self.level_accel_tilt_var_rad2
        return a


def rest_noise_factor(s: QuaternionFilterSettings) -> float:
    """S/Var, s: the gyro's noise density S ((rad/s)²/Hz, two-sided: a T-second mean of white
    noise has the variance S/T) from the variance of the difference of the rest detector's
    short and long averages (first-order low-passes with time constants a < b), which sees
    the noise between about 1/(2πb) and 1/(2πa) Hz: Var = S·(b − a)²/(2ab(a + b)) for white
    noise. Vibration aliased above that band (a rotor's tones) averages out in a rest and is
    not counted; noise below it is taken at the band's level."""
    a, b = s.rest_short_tau_s, s.rest_filter_tau_s
    if not 0 < a < b:
        raise ImucalError(f"the rest detector's short average ({a:g} s) must be shorter than "
                          f"its long average ({b:g} s), both positive")
    return 2.0 * a * b * (a + b) / (b - a) ** 2


@dataclass
class QuaternionFilterResult:
    q: np.ndarray
    """Attitude, N×4."""
    bias: np.ndarray
    """Gyro bias estimate, N×3, rad/s."""
    bias_sigma: np.ndarray
    """1σ of the bias estimate, N×3, rad/s (√diag of its covariance)."""
    rest: np.ndarray
    """Rest flags (rest updates of the bias), N."""
    turning: np.ndarray
    """Samples where the turn condition holds (accelerometer norm above g while turning about
    the vertical; left out once it has held for disturbance_min_s), N."""


@njit(cache=True, nogil=True)
def _inv3(m, out):
    """``out`` ← the inverse of the symmetric positive definite 3×3 matrix m."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 1], m[1, 2], m[2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * c00 + b * c01 + c * c02
    out[0, 0], out[0, 1], out[0, 2] = c00 / det, c01 / det, c02 / det
    out[1, 0], out[1, 1], out[1, 2] = c01 / det, (a * f - c * c) / det, (b * c - a * e) / det
    out[2, 0], out[2, 1], out[2, 2] = c02 / det, (b * c - a * e) / det, (a * d - b * b) / det


@njit(cache=True, nogil=True)
def _gate_d2(P, gate_var, rg, b, S, Si):
    """(rg − b)ᵀ·(P + gate_var·I)⁻¹·(rg − b), the rest gate's χ² (S, Si: scratch 3×3); apart
    from :func:`_run` so that each compiles faster (numba's passes grow faster than the code)."""
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i, j]
        S[i, i] += gate_var
    _inv3(S, Si)
    d2 = 0.0
    for i in range(3):
        for j in range(3):
            d2 += (rg[i] - b[i]) * Si[i, j] * (rg[j] - b[j])
    return d2


@njit(cache=True, nogil=True)
def _kalman_update(P, H, th, e, w, x, S, Si, PHt, K, ns):
    """In place, for the state x = (b, c) (6) whose bias is b + c·th: with the measurement
    matrix H (3×3, of the bias) it is H6 = [H, th·H]; K = P·H6ᵀ·(H6·P·H6ᵀ + diag w)⁻¹,
    x += K·e, P ← sym(P − K·H6·P) (S, Si: scratch 3×3; PHt, K: scratch 6×3). ``ns`` 3: only
    b's rows, exact when th = 0 and b and c are uncorrelated (then K's rows for c are 0)."""
    if ns == 3:  # th = 0: H6 = [H, 0]
        for i in range(3):
            for j in range(3):
                PHt[i, j] = P[i, 0] * H[j, 0] + P[i, 1] * H[j, 1] + P[i, 2] * H[j, 2]
        for i in range(3):
            for j in range(3):
                S[i, j] = H[i, 0] * PHt[0, j] + H[i, 1] * PHt[1, j] + H[i, 2] * PHt[2, j]
            S[i, i] += w[i]
    else:
        for i in range(6):
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += (P[i, m] + th * P[i, 3 + m]) * H[j, m]
                PHt[i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += H[i, m] * (PHt[m, j] + th * PHt[3 + m, j])
                S[i, j] = acc
            S[i, i] += w[i]
    _inv3(S, Si)
    for i in range(ns):
        for j in range(3):
            K[i, j] = PHt[i, 0] * Si[0, j] + PHt[i, 1] * Si[1, j] + PHt[i, 2] * Si[2, j]
    for i in range(ns):
        x[i] += K[i, 0] * e[0] + K[i, 1] * e[1] + K[i, 2] * e[2]
    for i in range(ns):  # K·H6·P = K·PHtᵀ (P symmetric)
        for j in range(i, ns):
            v = 0.5 * (P[i, j] + P[j, i]) - 0.5 * (
                K[i, 0] * PHt[j, 0] + K[i, 1] * PHt[j, 1] + K[i, 2] * PHt[j, 2]
                + K[j, 0] * PHt[i, 0] + K[j, 1] * PHt[i, 1] + K[j, 2] * PHt[i, 2])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True, nogil=True)
def _bias_cov(P, th, Pb):
    """Pb (3×3) ← the covariance of the bias b + c·th from the state's P (6×6)."""
    for i in range(3):
        for j in range(3):
            Pb[i, j] = P[i, j] + th * (P[i, 3 + j] + P[3 + i, j]) + th * th * P[3 + i, 3 + j]


@njit(cache=True, nogil=True)
def _anchor_update(la, gx, gy, gz, qw, qx, qy, qz, pose, coef, P, x, H, e, w, S, Si, PHt, K,
                   ns):
    """The tilt anchor's Kalman update, in place (x, P; ``la``: the anchor's state, _NLA values
    from _LA_HAVE): the new anchor's gravity (gx, gy, gz; unit, frame I) against the last's,
    g₁ × g₂ = the frame's turn ∫R·(b − b̂) dt perpendicular to gravity, its two components in
    a basis u₁, u₂ ⊥ g₂ (H = uᵢᵀ·∫R dt / T, of the bias at the interval's mean θ; the
    measurement per second, clipped to bias_clip), variance (2·σ_tilt² + S·T)/T² (S: the
    gyro's noise density level_gyro_noise_dps_per_sqrt_hz², its angle random walk over T) —
    used only within the χ² gate. Returns whether it was used."""
    tt = la[17]
    # u1 ⊥ g: from the axis least along g
    ax, ay, az = (1.0, 0.0, 0.0) if abs(gx) < 0.6 else (0.0, 1.0, 0.0)
    u1x, u1y, u1z = ay * gz - az * gy, az * gx - ax * gz, ax * gy - ay * gx
    nu = math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
    u1x, u1y, u1z = u1x / nu, u1y / nu, u1z / nu
    u2x, u2y, u2z = gy * u1z - gz * u1y, gz * u1x - gx * u1z, gx * u1y - gy * u1x
    # what the gyro's matrix errors E (unmodelled; scale and cross-axis, independent) turned
    # frame I by since the last anchor, Σ E_il·∫R[:, i]·ω_l dt: its covariance C (2×2 in
    # u₁, u₂), whose principal axes become the basis (the rest of the noise is isotropic)
    c00 = 0.0
    c01 = 0.0
    c11 = 0.0
    for i in range(3):
        for q in range(3):
            o = _LA_SM - _LA_HAVE + 9 * i + 3 * q
            v1 = u1x * la[o] + u1y * la[o + 1] + u1z * la[o + 2]
            v2 = u2x * la[o] + u2y * la[o + 1] + u2z * la[o + 2]
            s2 = coef[_LV_SCALE2] if i == q else coef[_LV_CROSS2]
            c00 += s2 * v1 * v1
            c01 += s2 * v1 * v2
            c11 += s2 * v2 * v2
    # the accelerometer's direction error δn (sensor frame, ⊥ n₁, σ² per axis) as the sensor
    # turned: (R₂ − R₁)·δn, R₁ the strapdown's at the last anchor (q_g there), R₂ now
    va = coef[_LV_ACC_TILT2]
    o = _LA_Q - _LA_HAVE
    n1x, n1y, n1z = la[21], la[22], la[23]
    a2x, a2y, a2z = _rot(qw, -qx, -qy, -qz, u1x, u1y, u1z)
    a1x, a1y, a1z = _rot(la[o], -la[o + 1], -la[o + 2], -la[o + 3], u1x, u1y, u1z)
    d1x, d1y, d1z = a2x - a1x, a2y - a1y, a2z - a1z
    a2x, a2y, a2z = _rot(qw, -qx, -qy, -qz, u2x, u2y, u2z)
    a1x, a1y, a1z = _rot(la[o], -la[o + 1], -la[o + 2], -la[o + 3], u2x, u2y, u2z)
    d2x, d2y, d2z = a2x - a1x, a2y - a1y, a2z - a1z
    m1 = d1x * n1x + d1y * n1y + d1z * n1z
    m2 = d2x * n1x + d2y * n1y + d2z * n1z
    c00 += va * (d1x * d1x + d1y * d1y + d1z * d1z - m1 * m1)
    c01 += va * (d1x * d2x + d1y * d2y + d1z * d2z - m1 * m2)
    c11 += va * (d2x * d2x + d2y * d2y + d2z * d2z - m2 * m2)
    # and the pose's own change: |δn₂ − δn₁| ≈ σ per axis × the angle, 2(1 − cos)
    cpose = 1.0 if pose > 1.0 else pose
    c00 += va * 2.0 * (1.0 - cpose)
    c11 += va * 2.0 * (1.0 - cpose)
    phi = 0.5 * math.atan2(2.0 * c01, c00 - c11)
    cp, sp = math.cos(phi), math.sin(phi)
    lam0 = c00 * cp * cp + 2.0 * c01 * cp * sp + c11 * sp * sp
    lam1 = c00 * sp * sp - 2.0 * c01 * cp * sp + c11 * cp * cp
    u1x, u1y, u1z, u2x, u2y, u2z = cp * u1x + sp * u2x, cp * u1y + sp * u2y, \
        cp * u1z + sp * u2z, cp * u2x - sp * u1x, cp * u2y - sp * u1y, cp * u2z - sp * u1z
    # g1 × g2
    cx = la[2] * gz - la[3] * gy
    cy = la[3] * gx - la[1] * gz
    cz = la[1] * gy - la[2] * gx
    th = la[16] / tt
    bx = x[0] + x[3] * th
    by = x[1] + x[4] * th
    bz = x[2] + x[5] * th
    for r in range(2):
        ux, uy, uz = (u1x, u1y, u1z) if r == 0 else (u2x, u2y, u2z)
        for j in range(3):
            H[r, j] = (ux * la[4 + j] + uy * la[7 + j] + uz * la[10 + j]) / tt
        pred = H[r, 0] * bx + H[r, 1] * by + H[r, 2] * bz \
            - (ux * la[13] + uy * la[14] + uz * la[15]) / tt
        e[r] = (ux * cx + uy * cy + uz * cz) / tt - pred
    for j in range(3):
        H[2, j] = 0.0
    e[2] = 0.0
    clip = coef[_CLIP]
    for r in range(2):
        ei = -clip if -clip > e[r] else e[r]
        e[r] = clip if clip < ei else ei
    w[0] = (2.0 * coef[_LV_SIG2] + coef[_LV_ARW2] * tt + max(lam0, 0.0)) / (tt * tt)
    w[1] = (2.0 * coef[_LV_SIG2] + coef[_LV_ARW2] * tt + max(lam1, 0.0)) / (tt * tt)
    w[2] = 1.0
    # the gate: eᵀ(H6·P·H6ᵀ + W)⁻¹e over the two rows
    Pb = np.empty((3, 3))
    _bias_cov(P, th, Pb)
    s00 = w[0]
    s01 = 0.0
    s11 = w[1]
    for i in range(3):
        for j in range(3):
            s00 += H[0, i] * Pb[i, j] * H[0, j]
            s01 += H[0, i] * Pb[i, j] * H[1, j]
            s11 += H[1, i] * Pb[i, j] * H[1, j]
    det = s00 * s11 - s01 * s01
    d2 = (e[0] * e[0] * s11 - 2.0 * e[0] * e[1] * s01 + e[1] * e[1] * s00) / det
    if d2 > coef[_LV_GATE2]:
        return False
    _kalman_update(P, H, th, e, w, x, S, Si, PHt, K, ns)
    return True


N_LP = 14
"""Low-pass channels of the filter: the accelerometer in frame I (3), R (9) and R·b (2)."""
# the state, one array, so that the loop can run over a whole recording (run_quaternion_filter)
# or chunk by chunk (imucal.live.attitude) with the same code: strapdown q_g, correction q_c,
# the bias state x = (b, c) (the bias b + c·(T − T₀)), its covariance P (6×6, row-major), the
# two low-pass stages s1, s2 and output y, their snapshots at a turn's start, the rest and turn
# detectors' averages (long/short gyro and accelerometer, the disturbance average), then the
# scalars (rest, steady, disturbance and calm times, vertical rate, gravity seen when still,
# time of the last sample), the turn's snapshot of x and P, the settle time, the gyro's
# variance about its long average
_QG, _QC, _BS, _PS = 0, 4, 8, 14  # _BS: the state x = (b, c), 6; _PS: its P, 6×6
_S1, _S2, _Y, _SN1, _SN2, _SNY = 50, 64, 78, 92, 106, 120
_RG, _RS, _RA, _RSA, _RD = 134, 137, 140, 143, 146
_REST_T, _STEADY_T, _DIST_T, _CALM_T, _WZ, _GREF, _TPREV = range(149, 156)
_SNB, _SNP, _SETTLE_T, _RV = 156, 162, 198, 199  # snapshots of x (6) and P (36)
_LBA, _LBB, _LB_CLK = 202, 244, 286  # the bias 1-2 lookbacks before: x (6) and P (36) each
_TW = 287  # q_c's rotation about the world vertical at the start (w, z of its twist), held
_QCS = 289  # q_c where the turn condition began (turn_horizontal)
# the tilt anchor (level_acc_mps2): whether there is one, its gravity in frame I (3), since it
# ∫R dt (9), ∫R·b̂ dt (3), ∫θ dt, the time; the tight steady detector's time; the vibration
# power (|a − short average|², averaged like the long average) now and at the anchor; the
# accelerometer's direction in the sensor frame at the anchor (3); ∫R[:, i]·ω_l dt since it
# (27, i the column of R, l the rate's axis: what the gyro's matrix errors turned frame I by);
# the strapdown's attitude q_g at the anchor (4)
_LA_HAVE, _LA_G, _LA_M, _LA_MB, _LA_TH, _LA_T, _LA_RUN = 293, 294, 297, 306, 309, 310, 311
_LA_VIB, _LA_VIB0, _LA_POSE = 312, 313, 314
_LA_SM = 317  # since the anchor ∫R[:, i]·ω_l dt (27: i the column, l the rate's axis)
_LA_Q = 344  # the strapdown's q_g at the anchor (4)
_NLA = 55
STATE_SIZE = 348


@njit(cache=True, nogil=True)
def _twist(w, z):
    """(w, z) of the twist of the quaternion (w, ·, ·, z) about the world vertical (its
    swing–twist split q = twist ⊗ swing, the swing about a horizontal axis); (1, 0) where it
    is undefined (a half turn about a horizontal axis)."""
    n = math.sqrt(w * w + z * z)
    if n < 1e-12:
        return 1.0, 0.0
    return w / n, z / n


@njit(cache=True, nogil=True)
def _hold_twist(cw, cx, cy, cz, tw, tz):
    """q_c with its twist about the world vertical set back to (tw, tz): (tw, tz) ⊗ its
    twist* ⊗ q_c. Left-multiplying by a rotation about the world vertical leaves the vertical
    seen in the sensor frame as it was (the inclination to the bit of rounding), so only
    the heading the corrections' composition turned is taken back: each correction turns
    about a horizontal axis, but a product of such turns about changing axes turns about
    the vertical too (the holonomy of the correction path), a heading the accelerometer
    cannot have seen."""
    aw, az = _twist(cw, cz)
    rw, rz = tw * aw + tz * az, tz * aw - tw * az  # (tw, tz) ⊗ (aw, −az), about z alone
    return _mul(rw, 0.0, 0.0, rz, cw, cx, cy, cz)


@njit(cache=True, nogil=True)
def _init_state(gyr0, acc0, coef, q0, b0, p0, aligned, state):
    """The filter's start, into ``state`` (STATE_SIZE): q_g = 1, q_c = q0, x = (b0, 0),
    P = diag(p0, the temperature coefficients' prior), the
    low-passes steady at the first sample (accelerometer, R of q0, R·b0), the detectors at the
    first sample, gravity as configured, no sample before. ``aligned``: the start is an
    alignment at rest; if not (q0 and acc0 from an accelerometer that carries the motion), the
    motion updates of the bias wait turn_settle_s, as after a turn (the low-pass is still
    forgetting its start: its correction is that, not a rate)."""
    for i in range(STATE_SIZE):
        state[i] = 0.0
    state[_QG] = 1.0
    for i in range(4):
        state[_QC + i] = q0[i]
    for i in range(3):
        state[_BS + i] = b0[i]
        state[_PS + 7 * i] = p0[i]
        state[_PS + 7 * (3 + i)] = coef[_PC]
    x0 = np.empty(N_LP)
    x0[0], x0[1], x0[2] = acc0[0], acc0[1], acc0[2]
    for j in range(3):  # the columns of R: the unit vectors rotated
        ex = 1.0 if j == 0 else 0.0
        ey = 1.0 if j == 1 else 0.0
        ez = 1.0 if j == 2 else 0.0
        r0, r1, r2 = _rot(q0[0], q0[1], q0[2], q0[3], ex, ey, ez)
        x0[3 + j], x0[6 + j], x0[9 + j] = r0, r1, r2
    for i in range(2):
        x0[12 + i] = x0[3 + 3 * i] * b0[0] + x0[4 + 3 * i] * b0[1] + x0[5 + 3 * i] * b0[2]
    bq0, bq2, bqa2 = coef[_B0], coef[_B2], coef[_A2]
    for i in range(N_LP):
        if bq0 > 0.0:
            state[_S1 + i] = (1.0 - bq0) * x0[i]
            state[_S2 + i] = (bq2 - bqa2) * x0[i]
        else:
            state[_S1 + i] = x0[i]
            state[_S2 + i] = x0[i]
        state[_Y + i] = x0[i]
        state[_SN1 + i] = state[_S1 + i]
        state[_SN2 + i] = state[_S2 + i]
        state[_SNY + i] = x0[i]
    for i in range(3):
        state[_RG + i] = gyr0[i]
        state[_RS + i] = gyr0[i]
        state[_RA + i] = acc0[i]
        state[_RSA + i] = acc0[i]
        state[_RD + i] = acc0[i]
    state[_GREF] = coef[_G]
    state[_TPREV] = np.nan
    state[_CALM_T] = np.inf  # no turn condition before the start
    for i in range(6):
        state[_SNB + i] = state[_BS + i]
    for i in range(36):
        state[_SNP + i] = state[_PS + i]
    for i in range(42):
        state[_LBA + i] = state[_BS + i]
        state[_LBB + i] = state[_BS + i]
    state[_SETTLE_T] = np.inf if aligned else 0.0
    tw, tz = _twist(q0[0], q0[3])
    state[_TW], state[_TW + 1] = tw, tz
    for i in range(3):  # the largest deviation the rest detector accepts, until measured
        state[_RV + i] = coef[_REST_GYR] ** 2 / 3.0



@njit(cache=True, nogil=True)
def _run(gyr, acc, t, theta, fixed_bias, use_fixed, coef, dt0, state, out_q, out_b, out_p,
         out_rest, out_turn):
    """The per-sample loop, over one chunk (or the whole recording), in place on ``state``
    (from :func:`_init_state`). Inputs gyr, acc (N×3), t (N), theta (N: the low-passed
    temperature less its start, °C, the temperature coefficients' factor: :func:`temperature_offset`);
    ``fixed_bias`` (N×3, used instead of the estimate when ``use_fixed``); coefficients
    ``coef`` (QuaternionCoefficients.as_array); ``dt0``: the interval before the first sample
    when none came before (t[1] − t[0]); outputs out_q (N×4), out_b, out_p (N×3, bias and its
    variance), out_rest, out_turn (N)."""
    n = gyr.shape[0]
    bq0, bq1, bq2, bqa1, bqa2 = coef[_B0], coef[_B1], coef[_B2], coef[_A1], \
        coef[_A2]
    tau, dist = coef[_TAU], coef[_DIST]
    estimate = coef[_ESTIMATE] > 0.0 and not use_fixed
    m = N_LP
    gw, gx, gy, gz = state[_QG], state[_QG + 1], state[_QG + 2], state[_QG + 3]
    cw, cx, cy, cz = state[_QC], state[_QC + 1], state[_QC + 2], state[_QC + 3]
    b = np.empty(3)  # the bias now, b + c·θ, and its covariance (for the rest gate)
    Pb = np.empty((3, 3))
    x = np.empty(6)
    P = np.empty((6, 6))
    coupled = False  # b and c correlated (once θ ≠ 0): the update needs c's rows too
    for i in range(6):
        x[i] = state[_BS + i]
        for j in range(6):
            P[i, j] = state[_PS + 6 * i + j]
            if (i < 3) != (j < 3) and P[i, j] != 0.0:
                coupled = True
    s1 = np.empty(m)
    s2 = np.empty(m)
    y = np.empty(m)
    snap1 = np.empty(m)
    snap2 = np.empty(m)
    snapy = np.empty(m)
    rg = np.empty(3)
    rs = np.empty(3)
    ra = np.empty(3)
    rsa = np.empty(3)
    rd = np.empty(3)
    rest_time = state[_REST_T]
    steady_time = state[_STEADY_T]
    dist_time = state[_DIST_T]
    calm_time = state[_CALM_T]
    wz = state[_WZ]
    g_ref = state[_GREF]
    t_prev = state[_TPREV]
    snapb = np.empty(6)
    snapp = np.empty(36)
    settle_time = state[_SETTLE_T]
    rv = np.empty(3)
    # the state's arrays copied out by loops (a slice copy costs numba ~0.5 s of compile)
    for i in range(m):
        s1[i] = state[_S1 + i]
        s2[i] = state[_S2 + i]
        y[i] = state[_Y + i]
        snap1[i] = state[_SN1 + i]
        snap2[i] = state[_SN2 + i]
        snapy[i] = state[_SNY + i]
    for i in range(6):
        snapb[i] = state[_SNB + i]
    for i in range(3):
        rg[i] = state[_RG + i]
        rs[i] = state[_RS + i]
        ra[i] = state[_RA + i]
        rsa[i] = state[_RSA + i]
        rd[i] = state[_RD + i]
        rv[i] = state[_RV + i]
    for i in range(36):
        snapp[i] = state[_SNP + i]
    lba = np.empty(42)  # the bias (x then P) one to two lookbacks ago, and one
    lbb = np.empty(42)
    for i in range(42):
        lba[i] = state[_LBA + i]
        lbb[i] = state[_LBB + i]
    lb_clk = state[_LB_CLK]
    t0w, t0z = state[_TW], state[_TW + 1]
    qcs = np.empty(4)
    for i in range(4):
        qcs[i] = state[_QCS + i]
    level = coef[_LV_ACC] > 0.0 and estimate
    la = np.empty(_NLA)
    for i in range(_NLA):
        la[i] = state[_LA_HAVE + i]

    lookback = 2.0 * coef[_DIST_TAU]
    xin = np.empty(m)
    H = np.empty((3, 3))  # H, e, w: set whole by each update before use
    e = np.empty(3)
    w = np.empty(3)
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    PHt = np.empty((6, 3))
    K = np.empty((6, 3))
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
        elif math.isnan(t_prev):
            dt = dt0
        else:
            dt = t[0] - t_prev
        th = theta[k]
        if th != 0.0:
            coupled = True
        if use_fixed:
            b[0], b[1], b[2] = fixed_bias[k, 0], fixed_bias[k, 1], fixed_bias[k, 2]
        else:
            b[0], b[1], b[2] = x[0] + x[3] * th, x[1] + x[4] * th, x[2] + x[5] * th
        # --- rest detection
        al = dt / (coef[_REST_TAU] + dt) if coef[_REST_TAU] > 0 else 1.0
        als = dt / (coef[_REST_SHORT] + dt) if coef[_REST_SHORT] > 0 else 1.0
        ald = dt / (coef[_DIST_TAU] + dt) if coef[_DIST_TAU] > 0 else 1.0
        dg = 0.0
        da = 0.0
        for i in range(3):
            rd[i] += ald * (acc[k, i] - rd[i])
            rg[i] += al * (gyr[k, i] - rg[i])
            rs[i] += als * (gyr[k, i] - rs[i])
            ra[i] += al * (acc[k, i] - ra[i])
            rsa[i] += als * (acc[k, i] - rsa[i])
            dg += (rs[i] - rg[i]) ** 2
            da += (rsa[i] - ra[i]) ** 2
        steady = dg < coef[_REST_GYR] ** 2 and da < coef[_REST_ACC] ** 2
        anchor = False  # a tilt anchor at this sample (level_acc_mps2)
        if level:
            nra = math.sqrt(ra[0] * ra[0] + ra[1] * ra[1] + ra[2] * ra[2])
            run0 = la[18]
            vib = 0.0
            for i in range(3):
                vib += (acc[k, i] - rsa[i]) ** 2
            la[19] += al * (vib - la[19])
            if da < coef[_LV_ACC] ** 2 and abs(nra - g_ref) < coef[_LV_NORM]:
                la[18] = run0 + dt
            else:
                la[18] = 0.0
            anchor = run0 < coef[_LV_MIN] <= la[18]
        steady_time = steady_time + dt if steady else 0.0
        # the gyro's noise between the short and long averages, measured while steady: their
        # mean since it became steady, then averaged like the long average
        av = dt / steady_time if steady_time > 0.0 else 1.0
        av = al if al > av else av
        for i in range(3):
            rv[i] += av * ((rs[i] - rg[i]) ** 2 - rv[i])
        turn2 = (rg[0] - b[0]) ** 2 + (rg[1] - b[1]) ** 2 + (rg[2] - b[2]) ** 2
        if steady_time >= coef[_REST_MIN] and turn2 < coef[_TURN] ** 2:
            # still, not turning (whatever the rest gate says): gravity's norm
            g_ref = math.sqrt(ra[0] * ra[0] + ra[1] * ra[1] + ra[2] * ra[2])
        if steady and estimate:  # χ² gate: the rest rate must be the bias, not a slow turn
            _bias_cov(P, th, Pb)
            d2 = _gate_d2(Pb, coef[_GATE_VAR], rg, b, S, Si)
            steady = d2 < coef[_GATE2]
        rest_time = rest_time + dt if steady else 0.0
        at_rest = rest_time >= coef[_REST_MIN]
        out_rest[k] = at_rest
        # --- a turn: the averaged norm above gravity seen when still, and turning about the
        # vertical (the rate in the world frame by the current attitude)
        nrd = math.sqrt(rd[0] * rd[0] + rd[1] * rd[1] + rd[2] * rd[2])
        ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
        _, _, vz = _rot(ow, ox, oy, oz, gyr[k, 0] - b[0], gyr[k, 1] - b[1], gyr[k, 2] - b[2])
        wz += ald * (vz - wz)
        h = 0.5 if dist_time > 0.0 else 1.0  # hysteresis: half the thresholds to stay
        off_g = dist > 0 and nrd - g_ref > h * dist and abs(wz) > h * coef[_TURN]
        if off_g and coef[_TURN_H] > 0.0 and dist_time < coef[_DIST_MIN]:
            # until confirmed, the excess horizontal (centripetal), by the attitude the gyro
            # carried from where the condition began (the low-pass leans into a turn)
            if dist_time == 0.0:
                qcs[0], qcs[1], qcs[2], qcs[3] = cw, cx, cy, cz
            pw, px, py, pz = _mul(qcs[0], qcs[1], qcs[2], qcs[3], gw, gx, gy, gz)
            hx, hy, _ = _rot(pw, px, py, pz, rd[0], rd[1], rd[2])
            off_g = math.sqrt(g_ref * g_ref + hx * hx + hy * hy) - g_ref > h * dist
        out_turn[k] = off_g
        if off_g and dist_time == 0.0:  # the low-pass and bias as they were when it left g
            for i in range(m):
                snap1[i] = s1[i]
                snap2[i] = s2[i]
                snapy[i] = y[i]
            if calm_time >= coef[_REJOIN]:  # the bias's: unless the last one just ended,
                for i in range(6):  # from one to two lookbacks before (the average's lag)
                    snapb[i] = lba[i]
                    for j in range(6):
                        snapp[6 * i + j] = lba[6 + 6 * i + j]
        elif dist_time == 0.0:  # no turn pending: the lookbacks move on
            if lb_clk >= lookback:
                for i in range(42):
                    lba[i] = lbb[i]
                for i in range(6):
                    lbb[i] = x[i]
                    for j in range(6):
                        lbb[6 + 6 * i + j] = P[i, j]
                lb_clk = 0.0
            lb_clk += dt
        was = coef[_DIST_MIN] <= dist_time <= coef[_DIST_MIN] + coef[_DIST_MAX]
        calm_time = 0.0 if off_g else calm_time + dt
        # a turn stays one turn through dips shorter than disturbance_grace_s
        if off_g or (dist_time > 0.0 and calm_time < coef[_GRACE]):
            dist_time += dt
        else:
            dist_time = 0.0
        disturbed = coef[_DIST_MIN] <= dist_time <= coef[_DIST_MIN] + coef[_DIST_MAX]
        if disturbed and not was:  # confirmed: take back what the low-pass (and the bias
            for i in range(m):  # from the turn's correction) took in since
                s1[i] = snap1[i]
                s2[i] = snap2[i]
                y[i] = snapy[i]
            if estimate:
                for i in range(6):
                    x[i] = snapb[i]
                    for j in range(6):
                        P[i, j] = snapp[6 * i + j]
                b[0], b[1], b[2] = x[0] + x[3] * th, x[1] + x[4] * th, x[2] + x[5] * th

        if was and not disturbed:
            settle_time = 0.0
        else:
            settle_time += dt
        # --- strapdown step: the sample's rate over the interval that ends at it
        ds = dt if dt < coef[_STEP_CAP] else coef[_STEP_CAP]
        dw, dx, dy, dz = _exp((gyr[k, 0] - b[0]) * ds, (gyr[k, 1] - b[1]) * ds,
                              (gyr[k, 2] - b[2]) * ds)
        gw, gx, gy, gz = _mul(gw, gx, gy, gz, dw, dx, dy, dz)
        nrm = math.sqrt(gw * gw + gx * gx + gy * gy + gz * gz)
        gw, gx, gy, gz = gw / nrm, gx / nrm, gy / nrm, gz / nrm
        if level and la[0] > 0.0:  # since the anchor: ∫R dt, ∫R·b̂ dt, ∫θ dt, the time
            if dt > coef[_STEP_CAP] or la[17] + dt > coef[_LV_MAX]:
                la[0] = 0.0  # across a gap, or too long ago: no anchor
            else:
                for j in range(3):
                    r0, r1, r2 = _rot(gw, gx, gy, gz, 1.0 if j == 0 else 0.0,
                                      1.0 if j == 1 else 0.0, 1.0 if j == 2 else 0.0)
                    la[4 + j] += r0 * ds
                    la[7 + j] += r1 * ds
                    la[10 + j] += r2 * ds
                    for qa in range(3):  # the gyro's matrix errors' turn, per entry
                        wq = (gyr[k, qa] - b[qa]) * ds
                        la[_LA_SM - _LA_HAVE + 9 * j + 3 * qa] += r0 * wq
                        la[_LA_SM - _LA_HAVE + 9 * j + 3 * qa + 1] += r1 * wq
                        la[_LA_SM - _LA_HAVE + 9 * j + 3 * qa + 2] += r2 * wq
                r0, r1, r2 = _rot(gw, gx, gy, gz, b[0], b[1], b[2])
                la[13] += r0 * ds
                la[14] += r1 * ds
                la[15] += r2 * ds
                la[16] += th * ds
                la[17] += ds
        # --- accelerometer into frame I, low-pass there; the correction c (world x, y)
        c0 = 0.0
        c1 = 0.0
        corrected = False
        sx, sy, sz = acc[k, 0], acc[k, 1], acc[k, 2]
        if tau > 0:
            if not disturbed:  # the low-pass takes in the sample
                xin[0], xin[1], xin[2] = _rot(gw, gx, gy, gz, sx, sy, sz)
                ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
                for j in range(3):  # the columns of R: the unit vectors rotated
                    ux = 1.0 if j == 0 else 0.0
                    uy = 1.0 if j == 1 else 0.0
                    uz = 1.0 if j == 2 else 0.0
                    r0, r1, r2 = _rot(ow, ox, oy, oz, ux, uy, uz)
                    xin[3 + j], xin[6 + j], xin[9 + j] = r0, r1, r2
                for i in range(2):
                    xin[12 + i] = xin[3 + 3 * i] * b[0] + xin[4 + 3 * i] * b[1] \
                        + xin[5 + 3 * i] * b[2]
                if bq0 > 0.0:  # second-order Butterworth, direct form II transposed
                    for i in range(m):
                        y[i] = bq0 * xin[i] + s1[i]
                        s1[i] = bq1 * xin[i] - bqa1 * y[i] + s2[i]
                        s2[i] = bq2 * xin[i] - bqa2 * y[i]
                else:  # two first-order stages (critically damped), for irregular sampling
                    a1 = dt / (0.5 * tau + dt)
                    for i in range(m):
                        s1[i] += a1 * (xin[i] - s1[i])
                        s2[i] += a1 * (s1[i] - s2[i])
                        y[i] = s2[i]
            # --- inclination correction: turn q_c·lp to vertical
            ex, ey, ez = _rot(cw, cx, cy, cz, y[0], y[1], y[2])
            ne = math.sqrt(ex * ex + ey * ey + ez * ez)
            if ne > 0:
                ex, ey, ez = ex / ne, ey / ne, ez / ne
                qw_ = (ez + 1.0) * 0.5  # max(…, 0.0) written out: faster to compile
                qw_ = math.sqrt(0.0 if 0.0 > qw_ else qw_)
                if qw_ > 1e-6:
                    hx, hy = 0.5 * ey / qw_, -0.5 * ex / qw_  # rotation taking e to z
                    c0, c1 = 2.0 * hx, 2.0 * hy
                    # a held low-pass says nothing of the bias, nor one settling after a turn
                    corrected = not disturbed and settle_time >= coef[_SETTLE]
                    cw, cx, cy, cz = _mul(qw_, hx, hy, 0.0, cw, cx, cy, cz)
                    cw, cx, cy, cz = _hold_twist(cw, cx, cy, cz, t0w, t0z)
                    nrm = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
                    cw, cx, cy, cz = cw / nrm, cx / nrm, cy / nrm, cz / nrm
        # --- bias: Kalman prediction and update
        if estimate and dt > 0:
            for i in range(3):  # the bias drifts; its temperature coefficient does not
                if P[i, i] < coef[_P0]:
                    P[i, i] += coef[_V] * dt
            update = False
            if anchor:  # a tilt anchor: against the last one, then the new one
                ax_, ay_, az_ = _rot(gw, gx, gy, gz, ra[0], ra[1], ra[2])
                na = math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
                ax_, ay_, az_ = ax_ / na, ay_ / na, az_ / na
                v0, v1 = la[20], la[19]  # the same vibration at both (an offset of the mean
                r2 = coef[_LV_VIBR] ** 2  # direction with it: the motors starting, 1.5 mrad)
                pose = (ra[0] * la[21] + ra[1] * la[22] + ra[2] * la[23]) / nra
                if la[0] > 0.0 and la[17] > 0.0 and v1 <= r2 * v0 and v0 <= r2 * v1 \
                        and pose > coef[_LV_POSE]:  # and the same pose (level_pose_deg)
                    if _anchor_update(la, ax_, ay_, az_, gw, gx, gy, gz, pose, coef, P, x,
                                      H, e, w, S, Si,
                                      PHt, K, 6 if coupled else 3):
                        b[0], b[1], b[2] = x[0] + x[3] * th, x[1] + x[4] * th, \
                            x[2] + x[5] * th
                la[0] = 1.0
                la[20] = la[19]
                for i in range(3):
                    la[21 + i] = ra[i] / nra
                la[1], la[2], la[3] = ax_, ay_, az_
                la[_LA_Q - _LA_HAVE], la[_LA_Q - _LA_HAVE + 1] = gw, gx
                la[_LA_Q - _LA_HAVE + 2], la[_LA_Q - _LA_HAVE + 3] = gy, gz
                for i in range(4, 18):
                    la[i] = 0.0
                for i in range(_LA_SM - _LA_HAVE, _LA_Q - _LA_HAVE):
                    la[i] = 0.0
            if at_rest:
                for i in range(3):
                    for j in range(3):
                        H[i, j] = 1.0 if i == j else 0.0
                    e[i] = rg[i] - b[i]
                    # the gyro's noise density measured there over dt (1e-16: never zero)
                    w[i] = (1e-16 if 1e-16 > rv[i] else rv[i]) * coef[_REST_CORR] / dt
                update = True
            elif corrected:
                for i in range(3):
                    for j in range(3):
                        H[i, j] = y[3 + 3 * i + j]
                hb0 = H[0, 0] * b[0] + H[0, 1] * b[1] + H[0, 2] * b[2]
                hb1 = H[1, 0] * b[0] + H[1, 1] * b[1] + H[1, 2] * b[2]
                hb2 = H[2, 0] * b[0] + H[2, 1] * b[1] + H[2, 2] * b[2]
                e[0] = -c0 / dt + y[12] - hb0
                e[1] = -c1 / dt + y[13] - hb1
                e[2] = -hb2
                w[0], w[1], w[2] = coef[_W_MOTION], coef[_W_MOTION], coef[_W_VERT]
                clip = coef[_CLIP]
                for i in range(3):  # min(max(e, −clip), clip) written out
                    ei = -clip if -clip > e[i] else e[i]
                    e[i] = clip if clip < ei else ei
                update = True
            if update:  # K = P·H6ᵀ·(H6·P·H6ᵀ + W)⁻¹, x += K·e, P −= K·H6·P
                _kalman_update(P, H, th, e, w, x, S, Si, PHt, K, 6 if coupled else 3)
                b[0], b[1], b[2] = x[0] + x[3] * th, x[1] + x[4] * th, x[2] + x[5] * th
        ow, ox, oy, oz = _mul(cw, cx, cy, cz, gw, gx, gy, gz)
        out_q[k, 0], out_q[k, 1], out_q[k, 2], out_q[k, 3] = ow, ox, oy, oz
        if estimate and 0.0 < dist_time < coef[_DIST_MIN]:  # a turn pending: as before it
            for i in range(3):
                out_b[k, i] = snapb[i] + snapb[3 + i] * th
                out_p[k, i] = snapp[7 * i] + 2.0 * th * snapp[6 * i + 3 + i] \
                    + th * th * snapp[7 * (3 + i)]
        elif estimate:  # from P after this sample's prediction (Pb may be from before it)
            for i in range(3):
                out_b[k, i] = b[i]
                out_p[k, i] = P[i, i] + 2.0 * th * P[i, 3 + i] + th * th * P[3 + i, 3 + i]
        else:
            for i in range(3):
                out_b[k, i] = b[i]
                out_p[k, i] = P[i, i]
    state[_QG], state[_QG + 1], state[_QG + 2], state[_QG + 3] = gw, gx, gy, gz
    state[_QC], state[_QC + 1], state[_QC + 2], state[_QC + 3] = cw, cx, cy, cz
    for i in range(6):
        state[_BS + i] = x[i]
        state[_SNB + i] = snapb[i]
        for j in range(6):
            state[_PS + 6 * i + j] = P[i, j]
    for i in range(m):
        state[_S1 + i] = s1[i]
        state[_S2 + i] = s2[i]
        state[_Y + i] = y[i]
        state[_SN1 + i] = snap1[i]
        state[_SN2 + i] = snap2[i]
        state[_SNY + i] = snapy[i]
    for i in range(3):
        state[_RG + i] = rg[i]
        state[_RS + i] = rs[i]
        state[_RA + i] = ra[i]
        state[_RSA + i] = rsa[i]
        state[_RD + i] = rd[i]
        state[_RV + i] = rv[i]
    state[_REST_T] = rest_time
    state[_STEADY_T] = steady_time
    state[_DIST_T] = dist_time
    state[_CALM_T] = calm_time
    state[_WZ] = wz
    state[_GREF] = g_ref
    for i in range(36):
        state[_SNP + i] = snapp[i]
    state[_SETTLE_T] = settle_time
    for i in range(42):
        state[_LBA + i] = lba[i]
        state[_LBB + i] = lbb[i]
    state[_LB_CLK] = lb_clk
    for i in range(4):
        state[_QCS + i] = qcs[i]
    for i in range(_NLA):
        state[_LA_HAVE + i] = la[i]
    if n > 0:
        state[_TPREV] = t[n - 1]


def anchor_reference(anc: dict, g2: np.ndarray, c: QuaternionCoefficients, x: np.ndarray,
                     P: np.ndarray, q2: np.ndarray | None = None, pose: float = 1.0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_anchor_update` written with numpy: the state (x, P) after the anchor ``anc``
    (its gravity "g", the sums "M", "MB", "TH", "T", "SM" (∫R[:, i]·ω_l dt, [i, l]) since,
    its strapdown attitude "q" and accelerometer direction "pose") met the new one's gravity
    ``g2`` at the strapdown attitude ``q2`` (default: the anchor's), the cosine of the pose
    change ``pose`` (as it was when the χ² gate refuses it)."""
    g1, tt = anc["g"], anc["T"]
    a = np.array([1.0, 0.0, 0.0]) if abs(g2[0]) < 0.6 else np.array([0.0, 1.0, 0.0])
    u1 = np.cross(a, g2)
    u1 = u1 / np.linalg.norm(u1)
    U = np.stack([u1, np.cross(g2, u1)])
    # the gyro's matrix errors' turn and the accelerometer's direction error turned with the
    # sensor: their covariance in U, whose principal axes become the basis
    sm = anc.get("SM", np.zeros((3, 3, 3)))
    var_e = np.where(np.eye(3, dtype=bool), c.level_gyro_scale_var, c.level_gyro_cross_var)
    V = np.einsum("rk,ilk->ril", U, sm)  # u_r · ∫R[:, i]·ω_l dt
    C = np.einsum("ril,sil,il->rs", V, V, var_e)
    q1 = anc.get("q", np.array([1.0, 0.0, 0.0, 0.0]))
    D = quat.to_matrix(q2 if q2 is not None else q1).T @ U.T - quat.to_matrix(q1).T @ U.T
    n1 = anc.get("pose", np.array([0.0, 0.0, 1.0]))
    Pp = np.eye(3) - np.outer(n1, n1)
    C = C + c.level_accel_tilt_var_rad2 * (D.T @ Pp @ D + 2.0 * (1.0 - min(pose, 1.0)) * np.eye(2))
    phi = 0.5 * math.atan2(2.0 * C[0, 1], C[0, 0] - C[1, 1])
    cp, sp = math.cos(phi), math.sin(phi)
    U = np.stack([cp * U[0] + sp * U[1], cp * U[1] - sp * U[0]])
    lam = np.array([C[0, 0] * cp * cp + 2 * C[0, 1] * cp * sp + C[1, 1] * sp * sp,
                    C[0, 0] * sp * sp - 2 * C[0, 1] * cp * sp + C[1, 1] * cp * cp])
    th = anc["TH"] / tt
    H = U @ anc["M"] / tt
    e = U @ np.cross(g1, g2) / tt - (H @ (x[:3] + x[3:] * th) - U @ anc["MB"] / tt)
    e = np.clip(e, -c.bias_clip_rad_s, c.bias_clip_rad_s)
    W = np.diag(2.0 * c.level_tilt_var_rad2 + c.level_arw2 * tt + np.maximum(lam, 0.0)) / tt ** 2
    H6 = np.hstack([H, th * H])
    S = H6 @ P @ H6.T + W
    if e @ np.linalg.solve(S, e) > c.level_gate2:
        return x, P
    K = P @ H6.T @ np.linalg.inv(S)
    P = P - K @ H6 @ P
    return x + K @ e, 0.5 * (P + P.T)


def filter_reference(gyr: np.ndarray, acc: np.ndarray, t: np.ndarray, coef: QuaternionCoefficients,
                     q0: np.ndarray, b0: np.ndarray, p0: np.ndarray,
                     fixed_bias: np.ndarray | None = None,
                     theta: np.ndarray | None = None,
                     aligned: bool = True) -> QuaternionFilterResult:
    """The plain Python version of :func:`_run` over a whole recording (same steps, numpy
    quaternion helpers and matrices; slow — for the test that keeps the two equal), started
    as run_quaternion_filter starts it (the low-pass and detectors at :func:`start_accel`)."""
    n = len(t)
    acc0 = start_accel(acc, t)
    c = coef
    bq = np.array(c.biquad)
    estimate = c.estimate_bias and fixed_bias is None
    q_g = np.array([1.0, 0.0, 0.0, 0.0])
    q_c = np.asarray(q0, float).copy()

    def twist_of(q: np.ndarray) -> np.ndarray:  # about the world vertical: q = twist ⊗ swing
        tw = np.array([q[0], 0.0, 0.0, q[3]])
        n = float(np.linalg.norm(tw))
        return tw / n if n >= 1e-12 else np.array([1.0, 0.0, 0.0, 0.0])

    twist0 = twist_of(q_c)
    x = np.concatenate([np.asarray(b0, float), np.zeros(3)])  # (b, c): bias b + c·θ
    P = np.diag(np.concatenate([np.asarray(p0, float), np.full(3, c.tempco_p0)]))
    th_all = np.zeros(n) if theta is None else np.asarray(theta, float)

    def h6(th: float) -> np.ndarray:
        return np.hstack([np.eye(3), th * np.eye(3)])

    b = x[:3].copy()

    def lp_input(a_i: np.ndarray, q: np.ndarray, bias: np.ndarray) -> np.ndarray:
        R = quat.to_matrix(q)
        return np.concatenate([a_i, R.ravel(), (R @ bias)[:2]])

    x0 = lp_input(acc0, q_c, b)
    s1, s2 = ((1 - bq[0]) * x0, (bq[2] - bq[4]) * x0) if bq[0] > 0 else (x0.copy(), x0.copy())
    rg, rs, ra, rsa = gyr[0].copy(), gyr[0].copy(), acc0.copy(), acc0.copy()
    rd = acc0.copy()
    rv = np.full(3, c.rest_gyro_rad_s ** 2 / 3.0)
    rest_time = 0.0
    steady_time = 0.0
    dist_time = 0.0
    calm_time = math.inf
    wz = 0.0
    g_ref = c.gravity_mps2
    y = x0.copy()
    snap = (s1.copy(), s2.copy(), y.copy())
    q_cs = q_c.copy()  # q_c where the turn condition began (turn_horizontal)
    snap_bias = (x.copy(), P.copy())
    lb_a, lb_b = (x.copy(), P.copy()), (x.copy(), P.copy())  # one to two lookbacks ago, one
    lb_clk = 0.0
    settle_time = math.inf if aligned else 0.0
    level = c.level_acc_mps2 > 0 and estimate
    lv_run = 0.0  # the tilt anchors (level_acc_mps2): the steady time, vibration power, anchor
    vib = 0.0
    anc: dict | None = None
    out = QuaternionFilterResult(np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)),
                                 np.zeros(n, bool), np.zeros(n, bool))
    for k in range(n):
        dt = t[k] - t[k - 1] if k > 0 else (t[1] - t[0] if n > 1 else 0.0)
        th = th_all[k]
        if fixed_bias is not None:
            b = fixed_bias[k].copy()
        else:
            b = x[:3] + x[3:] * th
        Pb = h6(th) @ P @ h6(th).T
        al = dt / (c.rest_tau_s + dt) if c.rest_tau_s > 0 else 1.0
        als = dt / (c.rest_short_tau_s + dt) if c.rest_short_tau_s > 0 else 1.0
        ald = dt / (c.disturbance_tau_s + dt) if c.disturbance_tau_s > 0 else 1.0
        rd = rd + ald * (acc[k] - rd)
        rg = rg + al * (gyr[k] - rg)
        rs = rs + als * (gyr[k] - rs)
        ra = ra + al * (acc[k] - ra)
        rsa = rsa + als * (acc[k] - rsa)
        steady = (np.sum((rs - rg) ** 2) < c.rest_gyro_rad_s ** 2
                  and np.sum((rsa - ra) ** 2) < c.rest_acc_mps2 ** 2)
        anchor = False
        if level:  # the tilt anchors' steady detector and vibration power
            run0 = lv_run
            vib = vib + al * (float(np.sum((acc[k] - rsa) ** 2)) - vib)
            lv_run = lv_run + dt if (np.sum((rsa - ra) ** 2) < c.level_acc_mps2 ** 2 and abs(
                np.linalg.norm(ra) - g_ref) < c.level_norm_mps2) else 0.0
            anchor = run0 < c.level_s <= lv_run
        steady_time = steady_time + dt if steady else 0.0
        av = max(al, dt / steady_time) if steady_time > 0 else 1.0
        rv = rv + av * ((rs - rg) ** 2 - rv)
        if steady_time >= c.rest_min_s and np.linalg.norm(rg - b) < c.turn_rate_rad_s:
            g_ref = float(np.linalg.norm(ra))
        if steady and estimate:
            d = rg - b
            steady = d @ np.linalg.solve(Pb + c.rest_gate_var * np.eye(3), d) < c.rest_gate2
        rest_time = rest_time + dt if steady else 0.0
        at_rest = rest_time >= c.rest_min_s
        out.rest[k] = at_rest
        wz += ald * (quat.rotate(quat.multiply(q_c, q_g), gyr[k] - b)[2] - wz)
        h = 0.5 if dist_time > 0.0 else 1.0
        off_g = (c.disturbance_mps2 > 0 and np.linalg.norm(rd) - g_ref > h * c.disturbance_mps2
                 and abs(wz) > h * c.turn_rate_rad_s)
        if off_g and c.turn_horizontal and dist_time < c.disturbance_min_s:
            if dist_time == 0.0:  # until confirmed: horizontal, by the gyro since it began
                q_cs = q_c.copy()
            rh = quat.rotate(quat.multiply(q_cs, q_g), rd)[:2]
            off_g = math.sqrt(g_ref ** 2 + float(rh @ rh)) - g_ref > h * c.disturbance_mps2
        out.turning[k] = off_g
        if off_g and dist_time == 0.0:
            snap = (s1.copy(), s2.copy(), y.copy())
            if calm_time >= c.turn_rejoin_s:
                snap_bias = (lb_a[0].copy(), lb_a[1].copy())
        elif dist_time == 0.0:
            if lb_clk >= 2.0 * c.disturbance_tau_s:
                lb_a, lb_b = lb_b, (x.copy(), P.copy())
                lb_clk = 0.0
            lb_clk += dt
        window = (c.disturbance_min_s, c.disturbance_min_s + c.disturbance_max_s)
        was = window[0] <= dist_time <= window[1]
        calm_time = 0.0 if off_g else calm_time + dt
        dist_time = dist_time + dt if off_g or (dist_time > 0 and calm_time <
                                                 c.disturbance_grace_s) else 0.0
        disturbed = window[0] <= dist_time <= window[1]
        if disturbed and not was:
            s1, s2, y = snap[0].copy(), snap[1].copy(), snap[2].copy()
            if estimate:
                x, P = snap_bias[0].copy(), snap_bias[1].copy()
                b = x[:3] + x[3:] * th
        settle_time = 0.0 if was and not disturbed else settle_time + dt
        ds = min(dt, c.step_cap_s)
        q_g = quat.normalize(quat.multiply(q_g, quat.from_rotvec((gyr[k] - b) * ds)))
        if level and anc is not None:  # since the anchor: ∫R dt, ∫R·b̂ dt, ∫θ dt, the time
            if dt > c.step_cap_s or anc["T"] + dt > c.level_max_s:
                anc = None
            else:
                R_g = quat.to_matrix(q_g)
                anc["M"] = anc["M"] + R_g * ds
                anc["SM"] = anc["SM"] + np.einsum("ki,l->ilk", R_g, (gyr[k] - b) * ds)
                anc["MB"] = anc["MB"] + R_g @ b * ds
                anc["TH"] += th * ds
                anc["T"] += ds
        corr = None
        if c.tau_s > 0:
            if not disturbed:
                xin = lp_input(quat.rotate(q_g, acc[k]), quat.multiply(q_c, q_g), b)
                if bq[0] > 0:
                    y = bq[0] * xin + s1
                    s1 = bq[1] * xin - bq[3] * y + s2
                    s2 = bq[2] * xin - bq[4] * y
                else:
                    a1 = dt / (0.5 * c.tau_s + dt)
                    s1 = s1 + a1 * (xin - s1)
                    s2 = s2 + a1 * (s1 - s2)
                    y = s2.copy()
            v = quat.rotate(q_c, y[:3])
            if np.linalg.norm(v) > 0:
                v = v / np.linalg.norm(v)
                half = math.sqrt(max((v[2] + 1.0) * 0.5, 0.0))
                if half > 1e-6:
                    corr = np.array([v[1] / half, -v[0] / half])  # 2·(x, y) of the rotation
                    q_c = quat.multiply(np.array([half, corr[0] / 2, corr[1] / 2, 0.0]), q_c)
                    q_c = quat.normalize(quat.multiply(quat.multiply(
                        twist0, quat.conjugate(twist_of(q_c))), q_c))  # its start's twist
        if estimate and dt > 0:
            grow = np.concatenate([np.diag(P)[:3] < c.bias_p0, np.zeros(3, bool)])
            P = P + np.diag(np.where(grow, c.bias_v_per_s * dt, 0.0))
            update: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (H, W, e)
            if anchor:
                g2 = quat.rotate(q_g, ra)
                g2 = g2 / np.linalg.norm(g2)
                r2 = c.level_vibration_ratio ** 2
                pose = ra / np.linalg.norm(ra)
                if anc is not None and anc["T"] > 0 and vib <= r2 * anc["vib"] \
                        and anc["vib"] <= r2 * vib and pose @ anc["pose"] > c.level_pose_cos:
                    x, P = anchor_reference(anc, g2, c, x, P, q_g, float(pose @ anc["pose"]))
                    b = x[:3] + x[3:] * th
                anc = {"g": g2, "M": np.zeros((3, 3)), "MB": np.zeros(3), "TH": 0.0, "T": 0.0,
                       "vib": vib, "pose": pose, "SM": np.zeros((3, 3, 3)), "q": q_g.copy()}
            if at_rest:
                update = np.eye(3), np.maximum(rv, 1e-16) * c.rest_noise_factor_s / dt, rg - b
            elif corr is not None and not disturbed and settle_time >= c.turn_settle_s:
                Hm = y[3:12].reshape(3, 3)
                em = np.concatenate([-corr / dt + y[12:14], [0.0]]) - Hm @ b
                update = (Hm, np.array([c.w_motion, c.w_motion, c.w_vertical]),
                          np.clip(em, -c.bias_clip_rad_s, c.bias_clip_rad_s))
            if update is not None:
                H, W, e = update
                H = H @ h6(th)
                K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.diag(W))
                x = x + K @ e
                P = P - K @ H @ P
                P = 0.5 * (P + P.T)
                b = x[:3] + x[3:] * th
        out.q[k] = quat.multiply(q_c, q_g)
        pending = estimate and 0.0 < dist_time < c.disturbance_min_s
        xs, ps = snap_bias if pending else (x, P)
        out.bias[k] = xs[:3] + xs[3:] * th if estimate else b
        out.bias_sigma[k] = np.diag(h6(th) @ ps @ h6(th).T) if estimate else np.diag(P)[:3]
    out.bias_sigma = np.sqrt(np.maximum(out.bias_sigma, 0.0))
    return out


def _butter(tau: float, t: np.ndarray) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the Butterworth low-pass for the median sample period
    (``scipy.signal.butter(2, fc, fs=1/dt)`` to the bit: :mod:`imucal.algo.iir`)."""
    from imucal.algo import iir

    if tau <= 0 or len(t) < 3:
        return (0.0,) * 5
    dt = float(np.median(np.diff(t)))
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau)
    if not 0 < fc * dt < 0.5:
        return (0.0,) * 5
    b, a = iir.butter2_ba(fc, 1.0 / dt)
    return (float(b[0]), float(b[1]), float(b[2]), float(a[1]), float(a[2]))


def uses_temperature(temp: np.ndarray | None,
                     settings: QuaternionFilterSettings = DEFAULT_QUATERNION) -> bool:
    """Whether the filter models the bias with the temperature (b + c·θ): a finite
    temperature at every sample and the coefficients not left out."""
    return temp is not None and settings.bias_tempco_dps_per_c > 0 and len(temp) > 1 \
        and bool(np.all(np.isfinite(temp)))


def temperature_offset(temp: np.ndarray | None, t: np.ndarray,
                       settings: QuaternionFilterSettings = DEFAULT_QUATERNION) -> np.ndarray:
    """θ, the factor of the bias's temperature coefficients (°C, N): the causally low-passed
    temperature less its value at the start; zeros without a (finite) temperature or with
    the coefficients left out."""
    n = len(t)
    if temp is None or settings.bias_tempco_dps_per_c <= 0 or n < 2 \
            or not np.all(np.isfinite(temp)):
        return np.zeros(n)
    from scipy import signal

    dt = float(np.median(np.diff(t)))
    al = dt / (settings.temperature_tau_s + dt)
    temp = np.asarray(temp, float)
    lp, _ = signal.lfilter([al], [1.0, al - 1.0], temp, zi=[(1.0 - al) * temp[0]])
    return lp - temp[0]


@njit(cache=True, nogil=True)
def temperature_offset_chunk(temp, temp_al, use, tstate, out):
    """:func:`temperature_offset` sample by sample, for a stream fed in chunks: ``out`` (N) ←
    θ on the temperature's low-pass (coefficient ``temp_al``), whose state ``tstate``
    ([low-pass, started, start]: zeros at the start) carries over between calls; a non-finite
    temperature leaves the low-pass as it was. ``use`` False: zeros."""
    t_lp = tstate[0]
    t_on = tstate[1] > 0.0
    t0 = tstate[2]
    for k in range(temp.shape[0]):
        if use and math.isfinite(temp[k]):
            if not t_on:
                t_lp = temp[k]
                t0 = temp[k]
                t_on = True
            t_lp = temp_al * temp[k] + (1.0 - temp_al) * t_lp
        out[k] = t_lp - t0 if t_on else 0.0
    tstate[0] = t_lp
    tstate[1] = 1.0 if t_on else 0.0
    tstate[2] = t0


def start_accel(accel: np.ndarray, t: np.ndarray, seconds: float = 0.5) -> np.ndarray:
    """The accelerometer the filter's low-pass and detectors start from: the mean over the
    first ``seconds`` (a single sample carries the motors' vibration, which the low-pass
    would show for seconds)."""
    n = max(1, int(np.searchsorted(t, t[0] + seconds)))
    return np.ascontiguousarray(accel[:n], float).mean(axis=0)  # (a view: summed as a copy)


def initial_variance(settings: QuaternionFilterSettings, b0_sigma: np.ndarray | None):
    """The starting bias variances: the alignment's σ² when given, else the prior's."""
    if b0_sigma is None:
        return np.full(3, math.radians(settings.bias_sigma_init_dps) ** 2)
    return np.asarray(b0_sigma, float) ** 2 * np.ones(3)


def run_quaternion_filter(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
                          settings: QuaternionFilterSettings = DEFAULT_QUATERNION,
                          b0: np.ndarray | None = None, b0_sigma: np.ndarray | None = None,
                          bias: np.ndarray | None = None,
                          temp: np.ndarray | None = None,
                          acc0: np.ndarray | None = None) -> QuaternionFilterResult:
    """Attitude, bias and its σ, rest flags. ``q0``: start attitude; ``b0`` and ``b0_sigma``
    (rad/s): the initial bias and its 1σ (default: zero and the settings' prior σ, a start
    in motion: the motion updates then wait turn_settle_s); ``bias``
    (N×3): a known bias trajectory to use instead of estimating it; ``temp`` (N, °C): the
    sensor's temperature, the factor of the bias's temperature coefficients
    (:func:`temperature_offset`); ``acc0`` (3, m/s², sensor frame at the first sample): the
    accelerometer the low-pass and detectors start from (default :func:`start_accel`)."""
    n = len(t)
    out = QuaternionFilterResult(np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)),
                                 np.zeros(n, np.bool_), np.zeros(n, np.bool_))
    if n == 0:
        return out
    t = np.ascontiguousarray(t, float)
    gyro = np.ascontiguousarray(gyro, float)
    accel = np.ascontiguousarray(accel, float)
    coef, state, theta = _start(gyro, accel, t, q0, settings, b0, b0_sigma, temp,
                                acc0=acc0)
    assert theta is not None
    _run(gyro, accel, t, theta,
         np.zeros((1, 3)) if bias is None else np.ascontiguousarray(bias, float),
         bias is not None, coef, t[1] - t[0] if n > 1 else 0.0, state,
         out.q, out.bias, out.bias_sigma, out.rest, out.turning)
    np.maximum(out.bias_sigma, 0.0, out=out.bias_sigma)  # in place: no N×3 temporary (item 5)
    np.sqrt(out.bias_sigma, out=out.bias_sigma)
    return out


def _start(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
           settings: QuaternionFilterSettings, b0: np.ndarray | None,
           b0_sigma: np.ndarray | None, temp: np.ndarray | None,
           acc0: np.ndarray | None = None, whole_theta: bool = True
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`run_quaternion_filter`'s coefficients, starting state and θ (N; None unless
    ``whole_theta``) for :func:`_run` (``t`` contiguous, N ≥ 1)."""
    theta = temperature_offset(temp, t, settings) if whole_theta else None
    coef = QuaternionCoefficients.from_settings(settings, t, uses_temperature(temp, settings)
                                                ).as_array()
    state = np.empty(STATE_SIZE)
    _init_state(np.ascontiguousarray(gyro[0], float),
                start_accel(accel, t) if acc0 is None else np.asarray(acc0, float), coef,
                np.asarray(q0, float),
                np.zeros(3) if b0 is None else np.asarray(b0, float),
                initial_variance(settings, b0_sigma), b0_sigma is not None, state)
    return coef, state, theta


BLOCK = 1 << 16
"""Samples per call of the kernel in :func:`filter_blocks`."""


Rows = np.ndarray | Callable[[int, int], np.ndarray]
"""An N×3 input of :func:`filter_blocks`: an array (any layout), or a function giving rows
a … z−1 of one that is not held (a reversed, negated gyro)."""


def _rows(x: Rows, a: int, z: int) -> np.ndarray:
    return x(a, z) if callable(x) else np.ascontiguousarray(x[a:z], float)


def filter_blocks(gyro: Rows, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
                  settings: QuaternionFilterSettings = DEFAULT_QUATERNION,
                  b0: np.ndarray | None = None, b0_sigma: np.ndarray | None = None,
                  bias: Rows | None = None, temp: np.ndarray | None = None,
                  acc0: np.ndarray | None = None,
                  block: int = BLOCK) -> Iterator[tuple[int, int, QuaternionFilterResult]]:
    """:func:`run_quaternion_filter` a block of ``block`` samples at a time: yields (a, z, the
    result's rows a … z−1). The kernel's state carries from block to block (as the live
    filter's does), so the rows are the whole run's to the bit; a caller keeps what it needs
    of each block instead of the five N-long outputs (≈ 90 B per sample; issue 19 item 5).
    The yielded arrays are reused by the next block: copy what is kept. ``gyro``, ``accel``,
    ``bias`` and ``temp`` may be views of any layout (a reversed one: each block is made
    contiguous alone); ``gyro`` and ``bias`` also functions of (a, z) giving those rows."""
    n = len(t)
    if n == 0:
        return
    t = np.ascontiguousarray(t, float)
    coef, state, _ = _start(_rows(gyro, 0, 1), accel, t, q0, settings, b0, b0_sigma, temp,
                            acc0=acc0, whole_theta=False)
    # θ a block at a time: temperature_offset's low-pass by its streaming twin (the same
    # recursion, to the bit), under temperature_offset's conditions
    use_t = not (temp is None or settings.bias_tempco_dps_per_c <= 0 or n < 2
                 or not np.all(np.isfinite(temp)))
    if use_t:
        dt = float(np.median(np.diff(t)))
        temp_al = dt / (settings.temperature_tau_s + dt)
    t_state = np.zeros(3)
    m = min(block, n)
    theta = np.zeros(m)
    buf = QuaternionFilterResult(np.empty((m, 4)), np.empty((m, 3)), np.empty((m, 3)),
                                 np.zeros(m, np.bool_), np.zeros(m, np.bool_))
    no_bias = np.zeros((1, 3))
    dt0 = t[1] - t[0] if n > 1 else 0.0
    for a in range(0, n, block):
        z = min(n, a + block)
        k = z - a
        r = QuaternionFilterResult(buf.q[:k], buf.bias[:k], buf.bias_sigma[:k], buf.rest[:k],
                                   buf.turning[:k])
        if use_t:
            assert temp is not None
            temperature_offset_chunk(np.ascontiguousarray(temp[a:z], float), temp_al, True,
                                     t_state, theta[:k])
        _run(_rows(gyro, a, z), np.ascontiguousarray(accel[a:z], float), t[a:z], theta[:k],
             no_bias if bias is None else _rows(bias, a, z),
             bias is not None, coef, dt0, state, r.q, r.bias, r.bias_sigma, r.rest, r.turning)
        np.maximum(r.bias_sigma, 0.0, out=r.bias_sigma)
        np.sqrt(r.bias_sigma, out=r.bias_sigma)
        yield a, z, r


def quaternion_filter(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
                      settings: QuaternionFilterSettings = DEFAULT_QUATERNION,
                      b0: np.ndarray | None = None, bias: np.ndarray | None = None,
                      b0_sigma: np.ndarray | None = None):
    """Attitude (N×4), gyro bias (N×3, rad/s), rest flags (N) — :func:`run_quaternion_filter`
    without the σ."""
    r = run_quaternion_filter(gyro, accel, t, q0, settings, b0, b0_sigma, bias)
    return r.q, r.bias, r.rest


def turn_mask(turning: np.ndarray, t: np.ndarray,
              settings: QuaternionFilterSettings = DEFAULT_QUATERNION) -> np.ndarray:
    """The samples an offline method should leave out: each stretch where the turn condition
    held for at least disturbance_min_s, whole (from where it began)."""
    d = np.diff(np.concatenate([[0], np.asarray(turning, int), [0]]))
    out = np.zeros(len(t), bool)
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        if t[b - 1] - t[a] >= settings.disturbance_min_s:
            out[a:b] = True
    return out
