"""Work done a block at a time to bound memory (issue 19 item 5) gives the bytes and values of the
whole-array version: the attitude CSV against its plain writer, the in-flight drift against the
formula on whole arrays."""

import filecmp
import math

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.analysis.fuse import inflight_drift
from imucal.io.attitude_csv import write_attitude_csv, write_attitude_csv_reference


@pytest.mark.parametrize("n", [0, 1, 7, 65536, 65537, 200_001])
def test_attitude_csv_in_blocks_equals_plain_writer(tmp_path, n):
    rng = np.random.default_rng(n)
    q = quat.normalize(rng.normal(size=(n, 4)))
    q[::977] = np.nan  # written as nan, as np.char.mod does
    t = np.arange(n) / 1000.0 + 12.5
    write_attitude_csv(tmp_path / "a.csv", t, q)
    write_attitude_csv_reference(tmp_path / "b.csv", t, q)
    assert filecmp.cmp(tmp_path / "a.csv", tmp_path / "b.csv", shallow=False)


def _inflight_whole(q, gyro, t, window_s=5.0, max_points=2000):
    dq = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    dt = np.maximum(np.diff(t), 1e-9)
    d = gyro[1:] - quat.to_rotvec(dq) / dt[:, None]
    tm = t[1:]
    w = max(1, int(round(window_s / float(np.median(dt)))))
    m = len(d) // w
    if m == 0:
        return tm[:1], d.mean(axis=0, keepdims=True)
    k = max(1, int(math.ceil(m / max_points)))
    return (tm[: m * w].reshape(m, w).mean(axis=1)[::k],
            d[: m * w].reshape(m, w, 3).mean(axis=1)[::k])


@pytest.mark.parametrize("n,rate,window_s", [(50, 100.0, 5.0), (300_000, 100.0, 5.0),
                                             (700_001, 1000.0, 5.0), (200_000, 1000.0, 0.01),
                                             (200_000, 1000.0, 150.0)])
def test_inflight_drift_in_chunks_equals_whole_arrays(n, rate, window_s):
    rng = np.random.default_rng(3)
    t = np.arange(n) / rate
    q = quat.normalize(rng.normal(size=(n, 4)) * 0.01 + [1.0, 0.0, 0.0, 0.0])
    g = rng.normal(size=(n, 3))
    a, b = inflight_drift(q, g, t, window_s), _inflight_whole(q, g, t, window_s)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_variance_norm_in_blocks_equals_whole_arrays():
    from imucal.algo import static_intervals as si

    def whole(x, window):
        window = si._odd_window(window)
        h, n = window // 2, len(x)
        out = np.full(n, np.nan)
        if n <= window:
            return out
        xc = np.asarray(x, dtype=np.float64) - np.mean(x, axis=0)
        c1, c2 = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
        np.cumsum(xc, axis=0, out=c1[1:])
        np.cumsum(xc * xc, axis=0, out=c2[1:])
        s1, s2 = c1[window:] - c1[:-window], c2[window:] - c2[:-window]
        var = np.maximum((s2 - s1 * s1 / window) / (window - 1), 0.0)
        out[h: n - h] = np.linalg.norm(var, axis=1)
        return out

    rng = np.random.default_rng(4)
    for n in (5, 12, 65_547, 300_007):
        x = rng.normal(size=(n, 3)) + 9.8
        for window in (11, 1001):
            assert np.array_equal(si.variance_norm(x, window), whole(x, window), equal_nan=True)


@pytest.mark.parametrize("n", [65536, 65537, 200_003])
def test_euler_conversions_in_blocks_equal_whole_arrays(n):
    rng = np.random.default_rng(n)
    r, p, y = rng.uniform(-3, 3, (3, n))
    assert np.array_equal(quat.from_euler(r, p, y), quat._from_euler(r, p, y))
    assert np.array_equal(quat.from_euler(r, p, np.broadcast_to(0.3, (n,))),
                          quat._from_euler(r, p, np.full(n, 0.3)))
    q = rng.normal(size=(n, 4))
    for a, b in zip(quat.to_euler(q), quat._to_euler(q), strict=True):
        assert np.array_equal(a, b)
    q32 = q.astype(np.float32)
    for a, b in zip(quat.to_euler(q32), quat._to_euler(q32), strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)
