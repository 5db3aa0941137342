"""imucal.algo.iir, the Butterworth design, sosfilt, the bilinear transform, lfilter and Welch
PSD the attitude methods use in place of scipy.signal (≈ 75 MB of imports: issue 19 item 5),
held to scipy.signal itself: the filters' coefficients, initial states and outputs to the bit,
the PSD to 1e-12; and the fuse methods that used scipy.signal no longer import it."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from scipy import signal

from imucal.algo import iir

RATES = (25.0, 50.0, 100.0, 200.0, 256.0, 400.0, 500.0, 1000.0, 1024.0, 2000.0, 99.73)


@pytest.mark.parametrize("rate", RATES)
def test_butterworth_design_is_scipys_to_the_bit(rate):
    """butter2_sos, butter2_ba and sos_initial_state equal scipy.signal.butter (sos, ba) and
    sosfilt_zi to the bit, from a cut-off near 0 to the smoother's 0.45 of the rate: a poles'
    last bit is 1e-10 of the output of a low-pass this slow, so near is not enough."""
    rng = np.random.default_rng(int(rate))
    taus = np.concatenate((10 ** rng.uniform(-2.5, 2.5, 40), [0.05, 0.5, 1.0, 3.0, 100.0]))
    for tau in taus:
        fc = min(math.sqrt(2.0) / (2.0 * math.pi * tau), 0.45 * rate)
        sos = iir.butter2_sos(fc, rate)
        assert np.array_equal(sos, signal.butter(2, fc, fs=rate, output="sos")), (rate, tau)
        b, a = iir.butter2_ba(fc, rate)
        b0, a0 = signal.butter(2, fc, fs=rate)
        assert np.array_equal(b, b0) and np.array_equal(a, a0), (rate, tau)
        assert np.array_equal(iir.sos_initial_state(sos), signal.sosfilt_zi(sos))
    with pytest.raises(ValueError):
        iir.butter2_sos(rate / 2, rate)
    # a cascade of two sections: the second state scaled by the first's DC gain
    two = np.vstack([signal.butter(2, 0.3, fs=rate, output="sos"),
                     signal.butter(2, 0.2 * rate, fs=rate, output="sos")])
    assert np.array_equal(iir.sos_initial_state(two), signal.sosfilt_zi(two))


@pytest.mark.parametrize("sections,n", [(1, 1), (1, 5000), (2, 3001)])
def test_sosfilt_kernel_its_twin_and_scipy_agree_to_the_bit(sections, n):
    """The compiled sosfilt, its plain twin and scipy.signal.sosfilt(axis=0, zi=…) give the
    same output and final state to the bit: forward, on a reversed view, in place, into a
    strided view, and a run cut in two blocks (the state carried) equals the whole run."""
    rng = np.random.default_rng(n)
    sos = np.vstack([signal.butter(2, f, fs=100.0, output="sos") for f in (0.07, 11.0)]
                    [:sections])
    x = np.cumsum(rng.normal(0, 1, (n, 3)), axis=0) + [0.0, 0.0, 9.8]
    zi = rng.normal(0, 1, (sections, 2, 3))
    for src in (x, x[::-1], np.asfortranarray(x)):
        want, want_z = signal.sosfilt(sos, src, axis=0, zi=zi)
        got, got_z = iir.sosfilt(sos, src, zi)
        twin, twin_z = iir.sosfilt_reference(sos, src, zi)
        assert np.array_equal(got, want) and np.array_equal(got_z, want_z)
        assert np.array_equal(twin, want) and np.array_equal(twin_z, want_z)
        assert got.flags.f_contiguous  # laid out as scipy's output
    zi_before = zi.copy()
    y = x.copy()
    iir.sosfilt(sos, y[::-1], zi, out=y[::-1])  # backward, in place
    assert np.array_equal(y, signal.sosfilt(sos, x[::-1], axis=0, zi=zi)[0][::-1])
    assert np.array_equal(zi, zi_before)  # the state given is not changed
    q = np.zeros((n, 4))
    iir.sosfilt(sos, x, zi, out=q[:, :3])  # into a strided view (the smoother's q[:, :3])
    assert np.array_equal(q[:, :3], signal.sosfilt(sos, x, axis=0, zi=zi)[0])
    if n > 1:
        cut = n // 3
        first, z1 = iir.sosfilt(sos, x[:cut], zi)
        second, z2 = iir.sosfilt(sos, x[cut:], z1)
        whole, zw = signal.sosfilt(sos, x, axis=0, zi=zi)
        assert np.array_equal(np.vstack([first, second]), whole) and np.array_equal(z2, zw)
    with pytest.raises(ValueError):
        iir.sosfilt(sos, x, zi[:, :, :2])
    with pytest.raises(ValueError):
        iir.sosfilt(sos * 2.0, x, zi)  # a0 ≠ 1


@pytest.mark.parametrize("n,m,cols", [(5000, 600, 2), (5000, 5000, 3), (4999, 601, 3),
                                      (1000, 999, 2), (64, 64, 1), (7, 3, 2), (3000, 120, 0)])
def test_welch_is_scipys(n, m, cols):
    """welch equals scipy.signal.welch(x, fs, nperseg=m, axis=0) — its frequencies exactly,
    the densities to 1e-12 of the largest (numpy's FFT against scipy's) — even and odd
    segment lengths, one segment or many, N×C and N."""
    rng = np.random.default_rng(n + m)
    shape = (n, cols) if cols else (n,)
    x = np.cumsum(rng.normal(0, 1, shape), axis=0) + 3.0
    f0, p0 = signal.welch(x, fs=12.5, nperseg=m, axis=0)
    f, p = iir.welch(x, 12.5, m)
    assert np.array_equal(f, f0) and p.shape == p0.shape
    assert np.max(np.abs(p - p0)) <= 1e-12 * np.max(np.abs(p0))
    if cols:  # the same bits whatever the layout (the smoother's blend weight relies on it)
        for other in (np.asfortranarray(x), np.repeat(x, 2, axis=0)[::2]):
            assert np.array_equal(iir.welch(other, 12.5, m)[1], p)
    with pytest.raises(ValueError):
        iir.welch(x, 12.5, n + 1)


@pytest.mark.parametrize("order", [1, 3])
def test_tustin_and_lfilter_zi_are_scipys_to_the_bit(order):
    """tustin equals scipy.signal.cont2discrete((num, den), dt, method="bilinear") and
    lfilter_zi scipy's, to the bit, for the compensation method's F(p) of order 1 and 3 over
    time constants of 0.03–100 s and rates of 50 Hz–1 kHz (a third-order F at 1 kHz and 2 s
    has its poles 5e-4 from z = 1: a last bit of a coefficient moves its DC gain by 1e-6)."""
    rng = np.random.default_rng(order)
    for _ in range(200):
        t = float(10 ** rng.uniform(-1.5, 2.0))
        dt = 1.0 / float(rng.choice([50.0, 100.0, 200.0, 500.0, 1000.0, 99.7]))
        num, den = ([1.0], [t, 1.0]) if order == 1 else \
            ([3 * t, 1.0], [t**3, 3 * t**2, 3 * t, 1.0])
        b0, a0, _ = signal.cont2discrete((num, den), dt, method="bilinear")
        b, a = iir.tustin(num, den, dt)
        assert np.array_equal(b, np.ravel(b0)) and np.array_equal(a, np.ravel(a0)), (t, dt)
        assert np.array_equal(iir.lfilter_zi(b, a), signal.lfilter_zi(b, a))
    with pytest.raises(ValueError):
        iir.tustin([1.0, 0.0, 0.0], [1.0, 1.0], 0.01)  # improper


@pytest.mark.parametrize("b,a", [([0.3, 0.1], [2.0, -0.5, 0.1]), ([0.5], [1.0, -0.5]),
                                 ([0.25], [1.0]), ("compensation", None)])
def test_lfilter_kernel_its_twin_and_scipy_agree_to_the_bit(b, a):
    """The compiled lfilter, its plain twin and scipy.signal.lfilter(axis=0, zi=…) give the
    same output and final state to the bit: N×C and N, b and a of unequal lengths, a[0] ≠ 1,
    an FIR (a = [1]); a run cut in two blocks (the state carried) equals the whole run."""
    if b == "compensation":
        b, a = iir.tustin([6.0, 1.0], [8.0, 12.0, 6.0, 1.0], 0.001)
    rng = np.random.default_rng(len(b) + len(a))
    m = max(len(a), len(b)) - 1
    x = np.cumsum(rng.normal(0, 1, (4001, 2)), axis=0)
    zi = rng.normal(0, 1, (m, 2))
    want, want_z = signal.lfilter(b, a, x, axis=0, zi=zi)
    for got, got_z in (iir.lfilter(b, a, x, zi), iir.lfilter_reference(b, a, x, zi)):
        assert np.array_equal(got, want) and np.array_equal(got_z, want_z)
    w1, z1 = signal.lfilter(b, a, x[:, 1], zi=zi[:, 1])
    g1, f1 = iir.lfilter(b, a, x[:, 1], zi[:, 1])
    assert np.array_equal(g1, w1) and np.array_equal(f1, z1)
    first, za = iir.lfilter(b, a, x[:1500], zi)
    second, zb = iir.lfilter(b, a, x[1500:], za)
    assert np.array_equal(np.vstack([first, second]), want) and np.array_equal(zb, want_z)


_MODULES_AFTER = ("import sys, json\nfrom imucal.cli import main\n"
                  "sys.argv = ['imucal', *sys.argv[1:]]\ntry:\n    main()\n"
                  "except SystemExit:\n    pass\n"
                  "print(json.dumps('scipy.signal' in sys.modules), file=sys.stderr)")


@pytest.mark.parametrize("args", [["--method", "quaternion"], ["--method", "smoother"],
                                  ["--method", "compensation"],
                                  ["--method", "compensation", "--form", "euler"]])
def test_fuse_does_not_import_scipy_signal(tmp_path, args):
    """fuse --method quaternion / smoother / compensation (both forms), every kernel compiled
    (IMUCAL_JIT=always), no longer imports scipy.signal (≈ 75 MB of the smoother's peak:
    bench/bench_memory.py)."""
    import os

    out = tmp_path / "att.csv"
    proc = subprocess.run([sys.executable, "-c", _MODULES_AFTER, "fuse",
                           str(ROOT / "sample_logs" / "flight.mcap"), *args, "-o",
                           str(out)], capture_output=True, text=True, timeout=600, check=True,
                          env={**os.environ, "IMUCAL_JIT": "always"})
    assert json.loads(proc.stderr.strip().splitlines()[-1]) is False, proc.stderr
    assert out.read_text().splitlines()[0].startswith("t,roll_deg,pitch_deg,yaw_deg")
