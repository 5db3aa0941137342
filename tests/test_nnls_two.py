"""The gyro bias' variogram fit solves its two-column non-negative least squares in closed form
(gyro_calibration.nnls_two); scipy's nnls is the reference it must equal."""
from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from imucal.algo.gyro_calibration import nnls_two


def test_nnls_two_equals_scipys_nnls():
    rng = np.random.default_rng(0)
    for trial in range(400):
        m = int(rng.integers(2, 60))
        a = np.column_stack([np.ones(m), np.abs(rng.normal(size=m)) * rng.uniform(0, 10)])
        if trial % 7 == 0:
            a[:, 1] = 0.0  # no time spread: a rank-one problem
        y = rng.normal(size=m) * rng.uniform(0.1, 3) + rng.normal() * a[:, 1] + rng.normal()
        ref, _ = nnls(a, y)
        got = np.array(nnls_two(a, y))
        r_ref = np.sum((a @ ref - y) ** 2)
        r_got = np.sum((a @ got - y) ** 2)
        assert np.all(got >= 0)
        assert r_got <= r_ref * (1 + 1e-9) + 1e-12, (trial, got, ref)
        if trial % 7:
            np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-9)
