"""The few pieces of ``scipy.signal`` the attitude methods use, in numpy and numba kernels:
importing ``scipy.signal`` costs ≈ 75 MB of resident memory alone (it imports scipy.stats,
optimize, interpolate, …), ≈ 45 MB beyond what numba loads anyway (scipy.linalg), and ≈ 1 s
of CPU, which ``fuse --method smoother``, ``quaternion`` and ``compensation`` paid for a
second-order low-pass, a PSD and a third-order filter (issue 19 items 3 and 5; measured: the
smoother's peak on 3.57 M samples 709 → 643 MB with the saturation flags fuse drops,
bench/bench_memory.py).

- :func:`butter2_sos`, :func:`butter2_ba`: the second-order Butterworth low-pass, digital, by
  the bilinear transform of the analogue prototype (poles −exp(±iπ/4), pre-warped cut-off),
  computed by the same numpy operations in the same order as ``scipy.signal.butter(2, fc,
  fs=fs, output="sos" | "ba")`` (``buttap`` → ``lp2lp_zpk`` → ``bilinear_zpk`` → ``zpk2sos`` /
  ``zpk2tf``), so the coefficients are scipy's to the bit (tests/test_iir.py): a low-pass whose
  poles are within 10⁻³ of z = 1 turns a last-bit difference of its coefficients into 10⁻¹⁰ of
  its output.
- :func:`sos_initial_state`: ``scipy.signal.sosfilt_zi`` (each section's steady state for a
  unit step, its ``lfilter_zi``: the 2×2 system (I − Aᵀ) z = b₁.₂ − a₁.₂·b₀ solved by
  ``numpy.linalg.solve``, scaled by the DC gains of the sections before it).
- :func:`sosfilt`: ``scipy.signal.sosfilt(sos, x, axis=0, zi=zi)`` — the cascade of
  direct-form-II-transposed sections, scipy's arithmetic in scipy's order, compiled
  (:func:`_sosfilt_kernel`); :func:`sosfilt_reference` is its plain twin.
- :func:`tustin`, :func:`lfilter`, :func:`lfilter_zi`: the compensation method's filter — a
  continuous transfer function discretised by the bilinear transform, ``scipy.signal.
  cont2discrete((num, den), dt, method="bilinear")`` operation for operation (its state-space
  route: ``tf2ss``, the generalised bilinear transform by ``scipy.linalg.solve`` — scipy.linalg
  is loaded with numba anyway, for its BLAS —, ``ss2tf`` by ``numpy.poly``), and run as
  ``scipy.signal.lfilter`` (direct form II transposed, scipy's arithmetic in its order,
  compiled: :func:`_lfilter_kernel`; :func:`lfilter_reference` its plain twin), to the bit.
- :func:`welch`: ``scipy.signal.welch(x, fs, nperseg=m, axis=0)`` with its defaults (periodic
  Hann window, half overlap, each segment's mean removed, one-sided density, the mean over
  the segments) by ``numpy.fft`` (scipy's pocketfft build: equal to ≈ 1e-15 relative).
"""

from __future__ import annotations

import numpy as np

from imucal._numba import njit


def _butter2_zpk(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(zeros, poles, gain) of the digital second-order Butterworth low-pass at ``cutoff_hz``
    (0 < cutoff < rate/2): ``scipy.signal.butter(2, cutoff_hz, fs=rate_hz, output="zpk")``,
    operation for operation."""
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (rate_hz / 2)
    if not 0 < wn < 1:
        raise ValueError(f"cut-off {cutoff_hz} Hz not within 0 … {rate_hz / 2} Hz")
    fs = 2.0  # the normalised frequencies' sampling rate
    warped = 2 * fs * np.tan(np.pi * wn / fs)  # pre-warped cut-off, rad/s
    # analogue prototype (unit cut-off): no zeros, poles −exp(iπm/4) for m = −1, 1, gain 1
    m = np.arange(-1, 2, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * 2))
    z = np.asarray([], dtype=np.float64)
    # to the cut-off: poles scaled, gain by wo² (two more poles than zeros)
    wo = float(warped)
    p = wo * p
    k = 1.0 * wo**2
    # bilinear transform: s → 2fs(z − 1)/(z + 1); the two zeros at infinity go to z = −1
    fs2 = 2.0 * fs
    z_z = np.concatenate(((fs2 + z) / (fs2 - z), -np.ones(2)))
    p_z = (fs2 + p) / (fs2 - p)
    k_z = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    return z_z, p_z, np.asarray(k_z)


def _poly(roots: np.ndarray) -> np.ndarray:
    """The monic polynomial of ``roots`` (highest power first), real when they are real or
    come in conjugate pairs: scipy's ``_polyutils.poly`` (one convolution per root)."""
    a = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for r in roots:
        a = np.convolve(a, np.stack((one, -r)), mode="full")
    if np.iscomplexobj(a):
        c = np.asarray(roots, dtype=np.complex128)
        if np.all(np.sort(np.imag(c)) == np.sort(np.imag(np.conj(c)))):
            a = np.asarray(np.real(a), copy=True)
    return a


def butter2_ba(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a), 3 each, of the digital second-order Butterworth low-pass: ``scipy.signal.butter(
    2, cutoff_hz, fs=rate_hz)`` to the bit."""
    z, p, k = _butter2_zpk(cutoff_hz, rate_hz)
    return np.multiply(k, _poly(z)), np.atleast_1d(np.asarray(_poly(p)))


def butter2_sos(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """The same low-pass as one second-order section (1×6: b0 b1 b2 1 a1 a2):
    ``scipy.signal.butter(2, cutoff_hz, fs=rate_hz, output="sos")`` to the bit (zpk2sos: the
    pole pair averaged with its conjugate, paired with the two zeros at −1, the gain in b)."""
    z, p, k = _butter2_zpk(cutoff_hz, rate_hz)
    p = p[np.lexsort((abs(p.imag), p.real))]  # _cplxreal: the pair, its upper pole averaged
    upper = (p[p.imag > 0] + p[p.imag < 0].conj()) / 2
    sos = np.zeros((1, 6))
    sos[0, :3] = _poly(np.asarray(z[:2], dtype=np.float64))
    sos[0, 3:] = _poly(np.concatenate((upper, upper.conj())))
    sos[0][:3] *= k.real
    return sos


def lfilter_zi(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The steady state of a direct-form-II-transposed filter (b, a; a[0] ≠ 0) for a unit
    step: ``scipy.signal.lfilter_zi``, by numpy's solver."""
    b, a = np.atleast_1d(np.asarray(b, float)), np.atleast_1d(np.asarray(a, float))
    while len(a) > 1 and a[0] == 0.0:
        a = a[1:]
    if a[0] != 1.0:
        b, a = b / a[0], a / a[0]
    n = max(len(a), len(b))
    a = np.concatenate((a, np.zeros(n - len(a))))
    b = np.concatenate((b, np.zeros(n - len(b))))
    companion = np.zeros((n - 1, n - 1))
    companion[0, :] = -a[1:] / (1.0 * a[0:1])
    companion[np.arange(1, n - 1), np.arange(0, n - 2)] = 1
    return np.linalg.solve(np.eye(n - 1) - companion.T, b[1:] - a[1:] * b[0])


def sos_initial_state(sos: np.ndarray) -> np.ndarray:
    """(sections, 2): each section's state at rest for a unit step at the input:
    ``scipy.signal.sosfilt_zi(sos)``."""
    sos = np.asarray(sos, float)
    zi = np.empty((len(sos), 2))
    scale = 1.0
    for s in range(len(sos)):
        b, a = sos[s, :3], sos[s, 3:]
        zi[s] = scale * lfilter_zi(b, a)
        scale *= b.sum() / a.sum()
    return zi


@njit(cache=True, nogil=True)
def _sosfilt_kernel(sos, x, zi, out):
    """``out`` (N×C, may be ``x`` itself) ← the sections ``sos`` (S×6, a0 = 1) run down each
    column of ``x`` (N×C), the state ``zi`` (S×2×C) carried and left as it ends: scipy's
    ``_sosfilt`` (direct form II transposed), its operations in its order."""
    n, c = x.shape
    ns = sos.shape[0]
    for j in range(c):
        for i in range(n):
            x_cur = x[i, j]
            for s in range(ns):
                x_new = sos[s, 0] * x_cur + zi[s, 0, j]
                zi[s, 0, j] = sos[s, 1] * x_cur - sos[s, 4] * x_new + zi[s, 1, j]
                zi[s, 1, j] = sos[s, 2] * x_cur - sos[s, 5] * x_new
                x_cur = x_new
            out[i, j] = x_cur


def _check_sos(sos: np.ndarray) -> np.ndarray:
    sos = np.ascontiguousarray(sos, float)
    if sos.ndim != 2 or sos.shape[1] != 6 or not np.all(sos[:, 3] == 1.0):
        raise ValueError("sos must be (sections, 6) with a0 = 1 in each")
    return sos


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray, out: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """(y, final state): the sections ``sos`` down the rows of ``x`` (N×C, any layout; a
    reversed view runs backward in time) from the state ``zi`` (S×2×C; it is not changed):
    ``scipy.signal.sosfilt(sos, x, axis=0, zi=zi)`` to the bit. ``out``: where y goes (N×C;
    ``x`` itself allowed); None: a new array laid out column-major, as scipy's output is."""
    sos = _check_sos(sos)
    if x.ndim != 2:
        raise ValueError("x must be N×C")
    state = np.array(zi, dtype=float, order="C")  # a copy: the kernel carries it
    if state.shape != (len(sos), 2, x.shape[1]):
        raise ValueError(f"zi must be {(len(sos), 2, x.shape[1])}, got {state.shape}")
    if out is None:
        out = np.empty((x.shape[1], x.shape[0])).T
    _sosfilt_kernel(sos, x, state, out)
    return out, state


def sosfilt_reference(sos: np.ndarray, x: np.ndarray, zi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sosfilt` as the difference equations read, a sample at a time over all columns
    (plain numpy): its twin, kept for the test that they agree."""
    sos = _check_sos(sos)
    state = np.array(zi, dtype=float)
    y = np.empty(x.shape)
    for i in range(len(x)):
        v = np.array(x[i], dtype=float)
        for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
            w = b0 * v + state[s, 0]
            state[s, 0] = b1 * v - a1 * w + state[s, 1]
            state[s, 1] = b2 * v - a2 * w
            v = w
        y[i] = v
    return y, state


def welch(x: np.ndarray, rate_hz: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies (Hz), one-sided power spectral density of each column): Welch's average of
    the periodograms of ``nperseg``-long segments (1 ≤ nperseg ≤ N) of ``x`` (N or N×C) half
    overlapping, each less its mean, under a periodic Hann window, as density (units²/Hz):
    ``scipy.signal.welch(x, fs=rate_hz, nperseg=nperseg, axis=0)`` (to ≈ 1e-15 relative)."""
    x = np.asarray(x, float)
    n, m = len(x), int(nperseg)
    if not 1 <= m <= n:
        raise ValueError(f"nperseg must be within 1 … {n}")
    fac = np.linspace(-np.pi, np.pi, m + 1)[:m]  # Hann, periodic: the symmetric M+1 less its end
    win = 0.5 * np.cos(0 * fac) + 0.5 * np.cos(fac)
    hop = m - m // 2
    segments = (n - m // 2) // hop
    shape = (m // 2 + 1,) + x.shape[1:]
    acc = np.zeros(shape)
    w = win.reshape((m,) + (1,) * (x.ndim - 1))
    for k in range(segments):
        # each segment column-major (a copy of m rows at most): its mean adds in one order
        # whatever x's layout (a strided or C-contiguous x would round it otherwise)
        seg = np.asfortranarray(x[k * hop:k * hop + m])
        spec = np.fft.rfft(w * (seg - seg.mean(axis=0)), axis=0)
        acc += spec.real**2 + spec.imag**2
    psd = acc / segments / (rate_hz * (win * win).sum())
    psd[1:-1 if m % 2 == 0 else None] *= 2
    return np.fft.rfftfreq(m, 1.0 / rate_hz), psd


def tustin(num: list[float], den: list[float], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the continuous transfer function num(p)/den(p) (highest power first, proper)
    discretised by the bilinear (Tustin) transform for the sample period ``dt``:
    ``scipy.signal.cont2discrete((num, den), dt, method="bilinear")``'s (b, a), raveled, to the
    bit — its operations in its order (normalised by den[0]; controller canonical state
    space; I ∓ A·dt/2 solved; the numerator from the poles of A − BC)."""
    from scipy import linalg  # (what numba's BLAS support imports: no new import here)

    # normalize: by den's first non-zero coefficient; numerator columns ≤ 1e-14 dropped
    d = np.atleast_1d(np.asarray(den, dtype=float))
    d = d[np.flatnonzero(d != 0.0)[0]:] if np.any(d != 0.0) else d
    nm = np.atleast_2d(np.asarray(num, dtype=float))
    nm, d = nm / d[0], d / d[0]
    lead = 0
    while lead < nm.shape[1] - 1 and np.all(np.abs(nm[:, lead]) <= 1e-14):
        lead += 1
    nm = nm[:, lead:]
    k = len(d)
    if nm.shape[1] > k or k < 2:
        raise ValueError("the transfer function must be proper, of order 1 or more")
    # tf2ss: controller canonical form
    nm = np.hstack((np.zeros((nm.shape[0], k - nm.shape[1])), nm))
    a_c = np.r_[-np.array([d[1:]]), np.eye(k - 2, k - 1)]
    b_c = np.eye(k - 1, 1)
    c_c = nm[:, 1:] - np.outer(nm[:, 0], d[1:])
    d_c = np.atleast_2d(nm[:, 0]).reshape((c_c.shape[0], b_c.shape[1]))
    # the generalised bilinear transform, α = 1/2
    alpha = 0.5
    ima = np.eye(a_c.shape[0]) - alpha * dt * a_c
    ad = linalg.solve(ima, np.eye(a_c.shape[0]) + (1.0 - alpha) * dt * a_c)
    bd = linalg.solve(ima, dt * b_c)
    cd = linalg.solve(ima.transpose(), c_c.transpose()).transpose()
    dd = d_c + alpha * np.dot(c_c, bd)
    # ss2tf: the denominator from A's eigenvalues, the numerator from A − BC's
    a_z = np.poly(ad)
    b_z = np.poly(ad - np.dot(bd[:, 0:1], np.atleast_2d(cd[0, :]))) + (dd[0, 0:1] - 1) * a_z
    return np.ravel(b_z), np.ravel(a_z)


def _normalised(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """b and a padded with zeros to one length and divided by a[0] (lfilter's C code)."""
    b, a = np.atleast_1d(np.asarray(b, float)), np.atleast_1d(np.asarray(a, float))
    if b.ndim != 1 or a.ndim != 1 or not len(a) or not len(b) or a[0] == 0.0:
        raise ValueError("b and a must be non-empty 1-D, a[0] ≠ 0")
    n = max(len(a), len(b))
    b = np.concatenate((b, np.zeros(n - len(b))))
    a = np.concatenate((a, np.zeros(n - len(a))))
    return b / a[0], a / a[0]


@njit(cache=True, nogil=True)
def _lfilter_kernel(b, a, x, zi, out):
    """``out`` (N×C, may be ``x``) ← the filter (b, a: one length L, a[0] = 1) down each column
    of ``x``, the state ``zi`` ((L−1)×C) carried and left as it ends: scipy's lfilter C code
    (direct form II transposed), its operations in its order."""
    n, c = x.shape
    m = b.shape[0]
    for j in range(c):
        for i in range(n):
            xn = x[i, j]
            if m > 1:
                yn = zi[0, j] + b[0] * xn
                for k in range(m - 2):
                    zi[k, j] = zi[k + 1, j] + xn * b[k + 1] - yn * a[k + 1]
                zi[m - 2, j] = xn * b[m - 1] - yn * a[m - 1]
            else:
                yn = xn * b[0]
            out[i, j] = yn


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """(y, final state): the filter (b, a) down ``x`` (N, or N×C along its rows) from the state
    ``zi`` (L−1, or (L−1)×C; L = max(len(b), len(a)); not changed): ``scipy.signal.lfilter(b,
    a, x, axis=0, zi=zi)`` to the bit (y C-contiguous)."""
    b, a = _normalised(b, a)
    x = np.asarray(x, float)
    flat = x.ndim == 1
    x2 = x[:, None] if flat else x
    state = np.array(zi, dtype=float, order="C").reshape(len(b) - 1, x2.shape[1])
    y = np.empty(x2.shape)
    _lfilter_kernel(b, a, x2, state, y)
    return (y[:, 0], state[:, 0]) if flat else (y, state)


def lfilter_reference(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lfilter` as the difference equations read, a sample at a time over all columns
    (plain numpy): its twin, kept for the test that they agree."""
    b, a = _normalised(b, a)
    x = np.asarray(x, float)
    state = np.array(zi, dtype=float)
    y = np.empty(x.shape)
    m = len(b)
    for i in range(len(x)):
        v = np.array(x[i], dtype=float)
        if m == 1:
            y[i] = v * b[0]
            continue
        w = state[0] + b[0] * v
        for k in range(m - 2):
            state[k] = state[k + 1] + v * b[k + 1] - w * a[k + 1]
        state[m - 2] = v * b[m - 1] - w * a[m - 1]
        y[i] = w
    return y, state
