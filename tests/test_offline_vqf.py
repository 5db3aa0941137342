"""Offline VQF a block at a time (imucal/algo/attitude/offline_vqf.py, issue 19 item 5) against
the vqf package's ``offlineVQF`` run side by side on the same samples: attitude, bias, rest
flags and bias σ equal to the bit — on the sample logs, simulated flights and drones, BROAD's
real trials, blocks of every size; its kernels interpreted as plain Python give the same bits;
and where the covariance it recomputes is not the package's, it hands over to the package."""

from __future__ import annotations

import glob
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

from imucal.algo.attitude import offline_vqf as ov
from imucal.algo.attitude.offline_bias import initial_bias
from imucal.analysis.fuse import fuse
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate

BROAD = sorted(glob.glob(str(SHARED_DATA / "broad" / "*.mat")))


def _peer(gyro, accel, ts, bias=None):
    from vqf import offlineVQF

    g = np.ascontiguousarray(gyro if bias is None else gyro - bias, dtype=np.float64)
    out = offlineVQF(g, np.ascontiguousarray(accel, dtype=np.float64), None, ts)
    return (out["quat6D"], out["bias"], np.asarray(out["restDetected"], bool),
            out["biasSigma"])


def _assert_same(gyro, accel, ts, bias=None, blocks=(ov.BLOCK, 997)):
    want = _peer(gyro, accel, ts, bias)
    for block in blocks:
        got = ov.offline_vqf(gyro, accel, ts, bias, block=block, whole_below=0)
        for name, x, y in zip(("q", "bias", "rest", "sigma"), got, want, strict=True):
            assert x.shape == y.shape and np.array_equal(x, y), (name, block)
    return want


@pytest.mark.parametrize("log", ["flight", "static", "multi_position", "six_position"])
def test_sample_logs_equal_offline_vqf(log):
    d = load_imu(ROOT / "sample_logs" / f"{log}.mcap")
    ts = float(np.median(np.diff(d.t)))
    b = initial_bias(d.gyro, d.accel, d.t, d.rate_hz)
    _assert_same(d.gyro, d.accel, ts, blocks=(ov.BLOCK, 997, 64))
    if b is not None:  # the pre-flight bias removed first, as fuse does
        _assert_same(d.gyro, d.accel, ts, b)


@pytest.mark.parametrize("scenario,seed,seconds,rate", [("flight", 3, 90.0, 1000.0),
                                                        ("drone", 5, 80.0, 500.0),
                                                        ("hand-held", 2, 0.0, 200.0)])
def test_simulated_recordings_equal_offline_vqf(tmp_path, scenario, seed, seconds, rate):
    kw = {"duration_s": seconds} if seconds else {}
    simulate(SimSettings(scenario=scenario, seed=seed, rate_hz=rate, **kw)).write(tmp_path / "s")
    d = load_imu(tmp_path / "s")
    ts = float(np.median(np.diff(d.t)))
    _assert_same(d.gyro, d.accel, ts)
    b = initial_bias(d.gyro, d.accel, d.t, d.rate_hz)
    assert b is not None  # each starts still
    rest = _assert_same(d.gyro, d.accel, ts, b, blocks=(ov.BLOCK,))[2]
    assert rest.any()  # the bias learnt at rest too (within VQF's ±2 deg/s once b is removed)


@pytest.mark.skipif(not BROAD, reason="../shared/data/broad not present")
def test_broad_trials_equal_offline_vqf():
    import scipy.io as sio

    for f in BROAD:
        m = sio.loadmat(f)
        _assert_same(m["imu_gyr"], m["imu_acc"], 1.0 / float(m["sampling_rate"].item()),
                     blocks=(ov.BLOCK,))


def test_edge_inputs_equal_offline_vqf():
    """Shorter than the low-pass's start (3 s), one sample, exactly-zero accelerometer samples
    (which VQF skips), a still stretch, a block of one sample."""
    rng = np.random.default_rng(4)
    n = 2500
    g = rng.normal(0.0, 0.3, (n, 3))
    a = rng.normal(0.0, 0.2, (n, 3)) + [0.3, -0.2, 9.8]
    g[1000:1800] = 0.01 + rng.normal(0.0, 1e-4, (800, 3))
    a[1000:1800] = [0.1, 0.2, 9.8]
    a[[5, 1200, 2499]] = 0.0
    _assert_same(g, a, 0.01, np.array([0.01, -0.02, 0.005]), blocks=(ov.BLOCK, 1, 333))
    _assert_same(g[:1], a[:1], 0.01)
    _assert_same(g[:200], a[:200], 0.001, blocks=(7,))
    q, b, rest, sigma = ov.offline_vqf(g[:0], a[:0], 0.01, whole_below=-1)
    assert q.shape == (0, 4) and b.shape == (0, 3) and rest.shape == sigma.shape == (0,)


def test_sigma_rows():
    d = load_imu(ROOT / "sample_logs" / "flight.mcap")
    ts = float(np.median(np.diff(d.t)))
    rows = np.array([0, 1, 998, 999, 1000, 4321, d.n - 1])
    sigma = ov.offline_vqf(d.gyro, d.accel, ts, sigma_rows=rows, block=999, whole_below=0)[3]
    assert np.array_equal(sigma, _peer(d.gyro, d.accel, ts)[3][rows])


def test_fuse_vqf_offline_is_offline_vqf():
    """fuse's attitude and bias are offlineVQF's of the gyro less the pre-flight bias."""
    d = load_imu(ROOT / "sample_logs" / "flight.mcap")
    b = initial_bias(d.gyro, d.accel, d.t, d.rate_hz)
    q, bias, _, _ = _peer(d.gyro, d.accel, float(np.median(np.diff(d.t))), b)
    r = fuse(d, fuse_settings("vqf-offline"))
    assert np.array_equal(r.q, q) and np.array_equal(r.bias, bias + b)


def test_a_covariance_not_reproduced_hands_over_to_the_package(monkeypatch):
    """If the online filter's covariance recomputed from its outputs is not its own (another
    version of the package), the package's offlineVQF gives the result: still its bits."""
    rng = np.random.default_rng(1)
    g, a = rng.normal(0.0, 0.2, (3000, 3)), rng.normal(0.0, 0.1, (3000, 3)) + [0, 0, 9.81]
    calls = []
    kernel = ov.bias_covariance

    def off(q6, rest, acc, p, r_state, c, out):
        calls.append(len(q6))
        kernel(q6, rest, acc, p, r_state, c, out)
        p[0] += 1e-9

    monkeypatch.setattr(ov, "bias_covariance", off)
    for x, y in zip(ov.offline_vqf(g, a, 0.01, block=1000, whole_below=0), _peer(g, a, 0.01),
                    strict=True):
        assert np.array_equal(x, y)
    assert calls == [1000]  # the first block checked refused it


_PLAIN = """
import json, sys
import numpy as np
import imucal._numba as nb
nb._compile = lambda f, args, kwargs: f  # every kernel runs as its Python source
from imucal.algo.attitude import offline_vqf as ov
from vqf import offlineVQF
rng = np.random.default_rng(2)
n = 1500
g = rng.normal(0.0, 0.3, (n, 3))
a = rng.normal(0.0, 0.2, (n, 3)) + [0.3, -0.2, 9.8]
g[600:1100] = 0.01
a[600:1100] = [0.1, 0.2, 9.8]
got = ov.offline_vqf(g, a, 0.005, block=400, whole_below=0)
o = offlineVQF(g, a, None, 0.005)
want = (o["quat6D"], o["bias"], o["restDetected"], o["biasSigma"])
print(json.dumps([bool(np.array_equal(x, y)) for x, y in zip(got, want)] + ["numba" in sys.modules]))
"""


def test_plain_python_kernels_give_the_same_bits():
    """The kernels interpreted (their Python source: numba not loaded) give offlineVQF's bits
    as the compiled ones do."""
    out = subprocess.run([sys.executable, "-c", _PLAIN], capture_output=True, text=True,
                         timeout=600, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == [True, True, True, True, False]


def test_smoother_zero_phase_with_offline_vqfs_bias_is_offline_vqf():
    """The smoother's zero-phase estimate is offline VQF's scheme: run with offline VQF's own
    bias trajectory (fuse's: the pre-flight bias removed first, added back) it gives offline
    VQF's inclination within 0.01° at every sample of the sample flight (measured: 0.009° max
    in the first second, 0.003° after 5 s, 0.0016° rms), so at blend weight 0 the smoother
    differs from offline VQF by its bias trajectory only (bench/bench_smoother_blend.py).
    Another low-pass time constant is off by far more (2.9 s instead of 3 s: 0.06° rms)."""
    from imucal.algo import quaternion as quat
    from imucal.algo.attitude.smoother import zero_phase

    d = load_imu(ROOT / "sample_logs" / "flight.mcap")
    r = fuse(d, fuse_settings("vqf-offline"))

    def errors(tau_s):
        return np.degrees(quat.inclination_error(
            zero_phase(d.gyro, d.accel, d.t, d.rate_hz, r.bias, tau_s), r.q))

    e = errors(3.0)
    assert e.max() < 0.01 and np.sqrt(np.mean(e ** 2)) < 0.003
    assert np.sqrt(np.mean(errors(2.9) ** 2)) > 0.03
