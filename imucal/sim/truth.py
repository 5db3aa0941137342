"""A simulated session seen through a calibration made from its own true errors: what the attitude
tests and bench/bench_attitude.py score a filter's gyro-bias estimate against, and what a fitted
gyro matrix is held to (:func:`gyro_matrix_truth`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from imucal.errors import ImucalError

if TYPE_CHECKING:
    from imucal.io.imu_data import ImuData
    from imucal.sim.simulator import Simulation


def calibrated_with_truth(path: str | Path, offset_dps: float = 0.3
                          ) -> tuple[ImuData, np.ndarray]:
    """The session at ``path`` calibrated with its true errors but the gyro bias left
    ``offset_dps`` (deg/s) off on every axis (a realistic residual), and the residual bias'
    truth over time (N×3, rad/s, sensor frame): the drawn temperature coefficient at the
    sensor's temperature (5 s mean) minus the offset, through the gyro matrix. The gyro
    matrix is the true one, so the data say its 1σ is zero (``ImuData.gyro_matrix_sigma``)."""
    from scipy.ndimage import uniform_filter1d

    from imucal.io.calibration_file import Calibration, apply_calibration
    from imucal.io.load import load_imu

    d0 = load_imu(path)
    tp = d0.truth_params
    if tp is None:
        raise ImucalError(f"{path}: holds no simulator truth (a simulated session is needed)")
    off = np.radians(offset_dps) * np.ones(3)
    m = np.array(tp["gyro_calibration"]["matrix"])
    d = apply_calibration(d0, Calibration(
        np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
        np.array(tp["gyro_bias"]) + off, m, 9.81,
        gyro_matrix_sigma=np.zeros((3, 3))))  # the true matrix: exact
    temp = uniform_filter1d(d0.temp, max(1, int(5 * d0.rate_hz)), mode="nearest")
    truth = (np.array(tp["gyro_tempco"])[None] * (temp - tp["temp_ref_c"])[:, None] - off) @ m.T
    return d, truth


def with_slow_turn(d: ImuData, truth: np.ndarray, rate_dps: float, seconds: float
                   ) -> tuple[ImuData, np.ndarray]:
    """``d`` (a simulated session with its truth, :func:`calibrated_with_truth`, that starts
    still) with a yaw turn about the vertical put before its still start: the rate falls
    linearly from ``rate_dps`` to 0 over ``seconds`` into the still start, the sensor held in
    its starting attitude (no centripetal acceleration), the accelerometer and the gyro's noise
    those of the still start repeated; and the bias truth before the original's. The attitude
    truth is the turn's, then the original's (the turn ends where it starts). What a rest
    finder must not take for a rest (tests/test_preflight_rest.py, bench/bench_attitude.py)."""
    import dataclasses

    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.offline_bias import first_rest

    if d.truth_q is None:
        raise ImucalError(f"{d.shown}: holds no attitude truth (a simulated session is needed)")
    fs = d.rate_hz
    n = int(round(seconds * fs))
    tt = np.arange(n) / fs
    w = np.radians(rate_dps) * (1.0 - tt / seconds)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) / fs)])
    psi -= psi[-1] + w[-1] / fs  # the turn ends where the original starts
    q0 = np.tile(d.truth_q[0], (n, 1))
    qz = np.stack([np.cos(psi / 2), 0 * psi, 0 * psi, np.sin(psi / 2)], axis=1)
    body = quat.rotate_inverse(q0, np.stack([0 * w, 0 * w, w], axis=1))
    found = first_rest(d.gyro, d.accel, d.t, fs, strict=True)
    if found is None or found[0] != 0:
        raise ImucalError(f"{d.shown}: does not start still (the turn goes before a still start)")
    k = np.arange(n) % (found[1] - found[0])
    out = dataclasses.replace(
        d, t=np.concatenate([tt, d.t + seconds]), gyro=np.vstack([d.gyro[k] + body, d.gyro]),
        accel=np.vstack([d.accel[k], d.accel]),
        temp=None if d.temp is None else np.concatenate([d.temp[k], d.temp]),
        truth_q=np.vstack([quat.multiply(qz, q0), d.truth_q]), truth_omega=None)
    return out, np.vstack([truth[k], truth])


def gyro_matrix_truth(sim: Simulation, accel_matrix: np.ndarray) -> dict[str, np.ndarray]:
    """The simulated sensor's gyro matrix (``corrected = M @ (measured − bias)``) in the terms
    a fit can be held to. ``sensor``: T_g⁻¹ in the accelerometer's true lower-triangular frame
    (C·T_a a rotation, C lower-triangular), per true second. ``clock``: the same per second of
    the recording's clock — the board's, ``host_clock_error`` fast, so that every turn
    integrates that much larger. ``frame``: per recording second, in the frame of the
    accelerometer calibrated with ``accel_matrix`` (the rotation nearest accel_matrix·T_a),
    the frame of the up vectors a rotation fit compares (docs/conventions.md §3.3,
    ``gyro.matrix_sigma``)."""
    tp = sim.truth_params()
    ta, tg = np.array(tp["accel_T"]), np.array(tp["gyro_T"])
    _, r_tri = np.linalg.qr(ta.T)  # Tₐ = Rᵀ·Qᵀ: C = (Rᵀ)⁻¹ is lower-triangular, C·Tₐ = Qᵀ
    c_true = np.linalg.inv(r_tri.T)
    c_true *= np.sign(np.diag(c_true))[:, None]
    u, _, vt = np.linalg.svd(np.asarray(accel_matrix, float) @ ta)
    clock = 1.0 + sim.host_clock_error
    m = np.linalg.inv(tg)
    return {"sensor": c_true @ ta @ m, "clock": c_true @ ta @ m / clock,
            "frame": u @ vt @ m / clock}
