"""The Allan deviation's degrees of freedom over gap-free segments (session 9 T9-6): at each τ
only the segments long enough to have terms there count, pooled by their terms — a recording
that drops a sample every 150 after its first minute has at its long τ the degrees of freedom
of that minute alone. Checked by the coverage of the 68.3 % interval of white noise's known
ADEV over many simulated recordings, and against one contiguous stretch."""

from __future__ import annotations

import numpy as np
import pytest

from imucal.algo import allan

LONG, SHORT, SHORTS = 6149, 149, 79
"""The tester's gappy recording: 6,149 whole samples, then a sample dropped every 150."""


def _segments(y: np.ndarray) -> list[np.ndarray]:
    out = [y[:LONG]]
    for k in range(SHORTS):
        a = LONG + k * SHORT
        out.append(y[a:a + SHORT])
    return out


def test_the_interval_covers_the_true_adev_as_often_as_it_says():
    """White rate noise of σ = 1 has ADEV 1/√m at every m: at m = 128 … 1024, which only the
    long segment reaches, the 68.3 % interval holds it in 68 % of 300 recordings (before: its
    degrees of freedom counted every segment's samples, the interval half as wide, and it
    covered ≈ 40 %)."""
    rng = np.random.default_rng(11)
    ms = np.array([128, 256, 512, 1024])
    hits = np.zeros(len(ms))
    trials = 300
    for _ in range(trials):
        y = rng.standard_normal((LONG + SHORTS * SHORT, 1))
        r = allan.oadev(_segments(y), 1.0, ms)
        true = 1.0 / np.sqrt(ms)
        hits += (r.ci_low[:, 0] <= true) & (true <= r.ci_high[:, 0])
    coverage = hits / trials
    assert np.all(np.abs(coverage - 0.683) < 0.09), coverage


def test_where_only_one_segment_reaches_it_is_that_segments_own():
    y = np.random.default_rng(3).standard_normal((LONG + SHORTS * SHORT, 2))
    ms = allan.tau_grid(LONG, 1.0, "octave")
    gappy = allan.oadev(_segments(y), 1.0, ms)
    alone = allan.oadev([y[:LONG]], 1.0, ms)
    only = ms >= SHORT // 2  # the short segments (149 samples) have no terms at m ≥ 75
    assert np.array_equal(gappy.adev[only], alone.adev[only])
    assert np.allclose(gappy.edf[only], alone.edf[only], rtol=1e-12)
    # where every segment has terms the pooled degrees of freedom exceed the long one's
    assert np.all(gappy.edf[~only] > alone.edf[~only])


def test_equal_segments_add_their_degrees_of_freedom():
    m = np.array([1, 4, 16])
    alpha = np.array([0, -1, -2])
    one = allan.edf_simple(500, m, alpha)
    four = allan.pooled_edf(np.full(4, 500.0), np.tile(501 - 2 * m, (4, 1)), m, alpha)
    assert np.allclose(four, 4 * one, rtol=1e-12)


@pytest.mark.parametrize("alpha", [-2, -1, 0, 1, 2])
def test_the_array_form_equals_the_table(alpha):
    n = np.array([10, 50, 149, 1000, 6149, 100_000], float)
    for m in (1, 2, 3, 7, 32):
        ok = n > 2 * m + 3
        a = np.full(int(ok.sum()), alpha)
        ref = np.array([allan.edf_simple(x, np.array([m]), np.array([alpha]))[0]
                        for x in n[ok]])
        assert np.allclose(allan.edf_simple_array(n[ok], np.full(ok.sum(), m), a), ref,
                           rtol=1e-12)
