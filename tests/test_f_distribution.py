"""The F test's p-value without scipy.special: against scipy.special.fdtrc over the range
the calibration's g-sensitivity test meets (3 and n − 4 degrees of freedom, p from 1 to 1e-30)
and beyond."""

import math

import numpy as np
import pytest
from scipy.special import betainc, fdtrc

from imucal.algo.f_distribution import f_survival, regularized_beta


@pytest.mark.parametrize("d1", [1, 2, 3, 5, 10])
@pytest.mark.parametrize("d2", [1, 3, 6, 10, 22, 50, 200])
def test_f_survival_is_scipys(d1, d2):
    for f in np.concatenate([[0.0, 1e-9], np.logspace(-4, 3, 60)]):
        want = float(fdtrc(d1, d2, f))
        got = f_survival(float(f), d1, d2)
        assert got == pytest.approx(want, rel=1e-10, abs=1e-300), (d1, d2, f)


def test_regularized_beta_is_scipys_and_checks_its_domain():
    rng = np.random.default_rng(0)
    for a, b, x in zip(rng.uniform(0.2, 40, 300), rng.uniform(0.2, 40, 300),
                       rng.uniform(0, 1, 300), strict=True):
        assert regularized_beta(a, b, x) == pytest.approx(float(betainc(a, b, x)), rel=1e-10,
                                                          abs=1e-300)
    assert regularized_beta(2, 3, 0.0) == 0.0 and regularized_beta(2, 3, 1.0) == 1.0
    with pytest.raises(ValueError):
        regularized_beta(0, 1, 0.5)
    with pytest.raises(ValueError):
        f_survival(1.0, 3, 0)
    assert f_survival(-1.0, 3, 10) == 1.0 and f_survival(math.inf, 3, 10) == 0.0
