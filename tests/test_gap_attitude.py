"""A gap in the samples (a dropout, a paused log): the rotation across it is not measured.
The complementary filter integrates a sample's rate over at most ``step_cap`` of it (it used to
extrapolate one sample's rate over the whole gap: ±70° for a second after an hour's gap on a
still sensor), and fuse warns of any gap longer than that (tester's F13)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.algo.attitude.complementary import (
    complementary,
    complementary_angles,
    complementary_angles_reference,
    step_cap,
)
from imucal.analysis.fuse import fuse, gap_warning, inclination_errors_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.imu_data import ImuData
from imucal.sim.simulator import SimSettings, simulate
from imucal.sim.truth import calibrated_with_truth


@pytest.fixture(scope="module")
def still(tmp_path_factory) -> ImuData:
    path = tmp_path_factory.mktemp("gaps") / "still.mcap"
    simulate(SimSettings(scenario="static", seed=3, duration_s=40.0)).write(path)
    return calibrated_with_truth(path)[0]


def with_gap(data: ImuData, seconds: float) -> tuple[ImuData, int]:
    t = data.t.copy()
    m = len(t) // 2
    t[m:] += seconds
    truth = data.truth_q
    return dataclasses.replace(data, t=t, truth_q=truth), m


def test_step_cap_keeps_every_ordinary_step():
    assert step_cap(1000.0) == 0.05 and step_cap(200.0) == 0.05
    assert step_cap(10.0) == pytest.approx(0.2)  # a slow log: two periods


@pytest.mark.parametrize("method", ["complementary", "quaternion", "smoother"])
@pytest.mark.parametrize("gap_s", [10.0, 3600.0])
def test_filters_do_not_swing_after_a_gap(still, gap_s, method):
    data, m = with_gap(still, gap_s)
    r = fuse(data, fuse_settings(method))
    assert data.truth_q is not None
    e = inclination_errors_deg(r.q, data.truth_q)
    assert e[m:m + 2 * int(data.rate_hz)].max() < 1.0, e[m:m + 400].max()
    assert any("gap(s) in the samples" in w and f"{gap_s:.3g} s" in w for w in r.warnings)
    # the gyro method extrapolates, and is warned the same way
    g = fuse(data, fuse_settings("gyro"))
    assert any("gyro method extrapolates" in w for w in g.warnings)


def test_capped_filter_equals_its_reference_on_gaps(still):
    data, _ = with_gap(still, 100.0)
    cap = step_cap(data.rate_hz)
    got = complementary_angles(data.gyro, data.accel, data.t, 0.98, cap)
    ref = complementary_angles_reference(data.gyro, data.accel, data.t, 0.98, cap)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    q = complementary(data.gyro, data.accel, data.t, 0.98, max_dt=cap)
    np.testing.assert_array_equal(q, quat.from_euler(*got))


def test_no_gap_no_warning_and_no_change(still):
    assert gap_warning(still) is None
    cap = step_cap(still.rate_hz)
    np.testing.assert_array_equal(
        complementary(still.gyro, still.accel, still.t, 0.95, max_dt=cap),
        complementary(still.gyro, still.accel, still.t, 0.95))


@pytest.mark.parametrize("tail", [1, 2, 5, 70])
def test_smoother_takes_a_short_piece_after_a_gap(still, tail):
    t = still.t.copy()
    t[-tail:] += 100.0
    data = dataclasses.replace(still, t=t)
    r = fuse(data, fuse_settings("smoother"))
    assert r.q.shape == (data.n, 4) and np.all(np.isfinite(r.q))
    assert data.truth_q is not None
    e = inclination_errors_deg(r.q, data.truth_q)
    assert e[:-tail].max() < 1.0 and any("pieces" in n for n in r.notes)
