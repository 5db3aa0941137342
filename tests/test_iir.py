"""imucal.algo.iir, the Butterworth design, sosfilt and Welch PSD the attitude methods use in
place of scipy.signal (≈ 75 MB of imports: issue 19 item 5), held to scipy.signal itself: the
filter's coefficients, initial state and output to the bit, the PSD to 1e-12; and the fuse
methods that used scipy.signal no longer import it."""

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
    with pytest.raises(ValueError):
        iir.welch(x, 12.5, n + 1)


_MODULES_AFTER = ("import sys, json\nfrom imucal.cli import main\n"
                  "sys.argv = ['imucal', *sys.argv[1:]]\ntry:\n    main()\n"
                  "except SystemExit:\n    pass\n"
                  "print(json.dumps('scipy.signal' in sys.modules), file=sys.stderr)")


@pytest.mark.parametrize("method", ["quaternion", "smoother"])
def test_fuse_does_not_import_scipy_signal(tmp_path, method):
    """fuse --method quaternion / smoother, on a log long enough for the compiled kernels
    (IMUCAL_JIT=always), no longer imports scipy.signal (it cost the smoother ≈ 75 MB of its
    peak: bench/bench_memory.py)."""
    import os

    out = tmp_path / "att.csv"
    proc = subprocess.run([sys.executable, "-c", _MODULES_AFTER, "fuse",
                           str(ROOT / "sample_logs" / "flight.mcap"), "--method", method, "-o",
                           str(out)], capture_output=True, text=True, timeout=600, check=True,
                          env={**os.environ, "IMUCAL_JIT": "always"})
    assert json.loads(proc.stderr.strip().splitlines()[-1]) is False, proc.stderr
    assert out.read_text().splitlines()[0].startswith("t,roll_deg,pitch_deg,yaw_deg")
