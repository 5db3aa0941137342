"""The pose-mean fit's between-pose scatter τ² (Paule–Mandel, imucal.algo.multi_position): the
bisection whose decisions come from the probes where they tell (paule_mandel) equals the plain
bisection that refits at every midpoint (paule_mandel_reference) to the bit — the same τ², so
the same fit — on pose sets with no scatter beyond the noise floor up to scatter a hundred times
it, every model, with and without a bias temperature slope, and it refits far less often."""

from __future__ import annotations

import dataclasses

import numpy as np

from imucal.algo import multi_position as mp

G = 9.80665


def _stats(seed: int, poses: int, scatter: float, samples: int = 400):
    """Pose statistics of ``poses`` random orientations (true bias, scale and
    non-orthogonality), 0.04 m/s² white noise per sample, each pose mean moved by an extra
    ``scatter`` (m/s², per axis); (stats, dtemp of a 6 °C warm-up)."""
    r = np.random.default_rng(seed)
    ups = r.standard_normal((poses, 3))
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    a = mp.forward_matrix(np.array([1.01, 0.995, 1.003]), np.array([2e-3, -1e-3, 3e-3]))
    bias = np.array([0.1, -0.05, 0.2])
    dtemp = np.linspace(-3.0, 3.0, poses)
    tempco = np.array([2e-3, -1e-3, 1.5e-3])
    data = [G * u @ a.T + bias + tempco * dt + scatter * r.standard_normal(3)
            + 0.04 * r.standard_normal((samples, 3)) for u, dt in zip(ups, dtemp, strict=True)]
    return mp.pose_stats(data), dtemp


CASES = [(seed, poses, scatter) for seed, (poses, scatter) in enumerate(
    [(26, 0.0), (26, 0.002), (26, 0.02), (14, 0.005), (40, 0.01), (12, 0.2), (30, 0.05)])]


def _counted(solver, calls: list[int]):
    def wrapped(residuals_at, *args):
        def counted(t: float) -> np.ndarray:
            calls[0] += 1
            return residuals_at(t)
        return solver(counted, *args)
    return wrapped


def test_the_seeded_bisection_equals_the_plain_one_to_the_bit(monkeypatch):
    fast, plain = [0], [0]
    scattered = 0
    for seed, poses, scatter in CASES:
        stats, dtemp = _stats(seed, poses, scatter)
        for model in mp.MODELS:
            dt = dtemp if (seed + model) % 2 else None  # with the slope in half the cases
            monkeypatch.setattr(mp, "paule_mandel", _counted(mp.paule_mandel_reference, plain))
            before = plain[0]
            want = mp.fit_pose_stats(stats, G, model=model, dtemp=dt)
            scattered += plain[0] > before
            monkeypatch.undo()
            monkeypatch.setattr(mp, "paule_mandel", _counted(mp.paule_mandel, fast))
            got = mp.fit_pose_stats(stats, G, model=model, dtemp=dt)
            monkeypatch.undo()
            assert got.between_pose_sigma == want.between_pose_sigma
            for name, value in dataclasses.asdict(want).items():
                if value is None:
                    assert getattr(got, name) is None, name
                else:
                    assert np.array_equal(getattr(got, name), value, equal_nan=True), name
    assert scattered >= 15  # most cases have a scatter to find (τ² > 0)
    assert fast[0] * 3 < plain[0]  # 15–20 refits each by plain bisection, 2–4 seeded


def test_the_scatter_found_is_the_truth():
    """τ (between_pose_sigma) against the scatter put in, 26 poses, the bias temperature slope
    fitted, 8 seeds each: the median within 20 % of the truth where it stands clear of the
    noise floor of a pose mean (0.04/√400 = 2 mm/s²), and below a third of that floor
    without a scatter."""
    def found(seed: int, scatter: float) -> float:
        stats, dtemp = _stats(seed, 26, scatter)
        return mp.fit_pose_stats(stats, G, dtemp=dtemp).between_pose_sigma

    for scatter in (0.01, 0.05):
        taus = [found(100 + s, scatter) for s in range(8)]
        assert abs(np.median(taus) / scatter - 1) < 0.2, (scatter, taus)
    none = [found(200 + s, 0.0) for s in range(8)]
    assert np.median(none) < 0.7e-3, none
