"""The scoring against truth a block at a time (tester2-5 R5): the inclination error and its RMSE
made :data:`quaternion.BLOCK` rows at a time equal the whole-array computation to the bit, and
the RMSE is the known one on a constructed attitude error."""

from __future__ import annotations

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.algo.block_sum import pairwise_sum
from imucal.analysis.fuse import inclination_rmse_deg


def _whole_error(q: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """The plain reference: the whole arrays at once (the computation before R5)."""
    up = np.array([0.0, 0.0, 1.0])
    a = quat.rotate_inverse(q, up)
    b = quat.rotate_inverse(q_true, up)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def _whole_rmse(q: np.ndarray, q_true: np.ndarray, mask: np.ndarray | None = None) -> float:
    ok = np.all(np.isfinite(q_true), axis=1)
    if mask is not None:
        ok &= mask
    e = np.degrees(_whole_error(q[ok], q_true[ok]))
    return float(np.sqrt(np.mean(e * e)))


def _attitudes(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random truth and an estimate a few degrees off it, N×4."""
    rng = np.random.default_rng(seed)
    truth = quat.normalize(rng.normal(size=(n, 4)))
    est = quat.multiply(truth, quat.from_rotvec(np.radians(3.0) * rng.normal(size=(n, 3))))
    return est, truth


@pytest.mark.parametrize("n", [0, 1, 7, 128, 129, 8193, 65536, 65537, 200_003])
@pytest.mark.parametrize("leaf", [128, 1024, 1 << 16])
def test_pairwise_sum_is_numpys_to_the_bit(n: int, leaf: int) -> None:
    x = np.random.default_rng(n).random(n) ** 2
    calls: list[int] = []

    def values(a: int, b: int) -> np.ndarray:
        calls.append(b - a)
        return x[a:b]

    got = pairwise_sum(values, n, leaf)
    assert got == float(np.add.reduce(x)) if n else got == 0.0
    assert max(calls, default=0) <= leaf and sum(calls) == n


def test_pairwise_sum_refuses_a_leaf_numpy_does_not_split_at() -> None:
    with pytest.raises(ValueError):
        pairwise_sum(lambda a, b: np.zeros(b - a), 10, 100)


@pytest.mark.parametrize("n", [quat.BLOCK, quat.BLOCK + 1, 3 * quat.BLOCK + 17])
def test_inclination_error_blocks_equal_the_whole(n: int) -> None:
    est, truth = _attitudes(n, n)
    assert np.array_equal(quat.inclination_error(est, truth), _whole_error(est, truth))


def test_rmse_blocks_equal_the_whole_with_unknown_rows_and_a_mask() -> None:
    n = 250_001
    est, truth = _attitudes(n, 5)
    rng = np.random.default_rng(6)
    holed = truth.copy()
    holed[rng.random(n) < 0.05] = np.nan  # a tracker's dropouts
    mask = rng.random(n) < 0.7
    for args in [(est, truth), (est, truth, mask), (est, holed), (est, holed, mask)]:
        got, ref = inclination_rmse_deg(*args), _whole_rmse(*args)
        assert got == ref  # the same additions in the same order (block_sum.pairwise_sum)
    assert inclination_rmse_deg(est, np.full_like(truth, np.nan)) is None
    assert inclination_rmse_deg(est, truth, np.zeros(n, bool)) is None


def test_rmse_is_the_known_tilt_error() -> None:
    """An estimate tilted θ_k about x from a truth turning about z (yaw does not count): the
    RMSE is the RMS of θ_k."""
    n = 3 * quat.BLOCK + 5
    rng = np.random.default_rng(7)
    theta = np.radians(rng.uniform(0, 20, n))
    yaw = rng.uniform(-np.pi, np.pi, n)
    truth = quat.from_euler(np.zeros(n), np.zeros(n), yaw)
    est = quat.multiply(truth, quat.from_euler(theta, np.zeros(n), np.zeros(n)))
    expect = float(np.sqrt(np.mean(np.degrees(theta) ** 2)))
    assert inclination_rmse_deg(est, truth) == pytest.approx(expect, rel=1e-12)


def test_report_reference_rows_equal_the_whole_arrays() -> None:
    """The report's attitude plot against a reference (report/builder.py), a block at a time,
    equals the whole-array computation it replaced, to the bit, with unknown rows."""
    from imucal.report.builder import reference_rows

    n = 2 * quat.BLOCK + 999
    est, truth = _attitudes(n, 8)
    truth = quat.multiply(truth[:1], quat.from_euler(  # a yaw turning many times over
        np.zeros(n), np.zeros(n), np.linspace(0, 40 * np.pi, n)))
    ok = np.random.default_rng(9).random(n) > 0.03
    r, p, y = quat.to_euler(np.where(ok[:, None], truth, [1, 0, 0, 0]))
    ref = np.degrees(np.stack([r, p, np.unwrap(y)], axis=1))
    err = np.where(ok, np.degrees(_whole_error(est, np.where(
        ok[:, None], truth, [1, 0, 0, 0]))), np.nan)
    got_ref, got_err = reference_rows(est, truth, ok)
    assert np.array_equal(got_ref, ref) and np.array_equal(got_err, err, equal_nan=True)
    assert np.ptp(got_ref[:, 2]) > 7000  # the unwrap across blocks was exercised
