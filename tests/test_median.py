"""imucal.algo.median against np.median, to the bit (it skips only numpy's import of numpy.ma)."""

import subprocess
import sys

import numpy as np
import pytest

from imucal.algo.median import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 100, 101, 4096, 4097])
def test_median_equals_numpys_to_the_bit(n):
    rng = np.random.default_rng(n)
    x = rng.normal(0, 1, n) * 10.0 ** rng.integers(-8, 8, n)
    cases = [x, x.astype(np.float32), np.round(x * 3), rng.integers(-5, 5, n),
             np.diff(np.cumsum(rng.uniform(0.004, 0.006, n + 1))), list(x)]
    for v in cases:
        got, want = median(v), np.median(v)
        assert type(got) is type(want) and np.array_equal(got, want), (v, got, want)
    y = x.copy()
    y[n // 2] = np.nan
    assert np.isnan(median(y)) and np.isnan(np.median(y))
    m = rng.normal(0, 1, (n, 3))
    m[0, 1] = np.nan
    for axis in (0, 1, -1):
        got, want = median(m, axis=axis), np.median(m, axis=axis)
        assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True), axis
    assert median(m[:, 2], axis=0) == np.median(m[:, 2], axis=0)


def test_median_leaves_numpy_ma_unloaded_and_np_median_does_not():
    code = ("import sys, numpy as np\nfrom imucal.algo.median import median\n"
            "median(np.arange(5.0)); print('numpy.ma' in sys.modules)\n"
            "np.median(np.arange(5.0)); print('numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True"]


def test_median_of_nothing_is_numpys():
    with pytest.warns(RuntimeWarning):
        assert np.isnan(median(np.zeros(0)))
