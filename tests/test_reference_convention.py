"""A reference CSV in another quaternion convention than docs/conventions.md §2's (scalar last as
scipy's as_quat() writes, world → sensor, a NED world, a flight controller's FRD → NED) is
refused, naming the likely cause and the fix, instead of scored silently (session 5 T5: 136.6°
instead of 2.29°); a reference that fits no common convention is scored with a warning. Truth:
the simulator's own attitude, written in each wrong order."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here

from imucal.algo import quaternion as quat
from imucal.io.imu_csv import write_reference_csv
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate

ENU_TO_NED = np.array([0.0, 1.0, 1.0, 0.0]) / np.sqrt(2.0)  # 180° about the NE diagonal
FRD_TO_SENSOR = np.array([0.0, 1.0, 0.0, 0.0])  # 180° about x: (x, −y, −z)


def _scalar_last(q: np.ndarray) -> np.ndarray:
    return q[:, [1, 2, 3, 0]]  # x, y, z, w written under the qw, qx, qy, qz header


def _inverse(q: np.ndarray) -> np.ndarray:
    return quat.conjugate(q)


def _ned(q: np.ndarray) -> np.ndarray:
    return quat.multiply(np.broadcast_to(ENU_TO_NED, q.shape), q)


def _frd_ned(q: np.ndarray) -> np.ndarray:
    return quat.multiply(_ned(q), np.broadcast_to(FRD_TO_SENSOR, q.shape))


WRONG = {"scalar last": _scalar_last, "world → sensor": _inverse, "sensor → NED": _ned,
         "FRD body → NED": _frd_ned}


@pytest.fixture(scope="module", params=["flight", "multi-position"])
def session(request, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("refconv")
    if request.param == "flight":  # level rests
        sim = SimSettings(scenario="flight", seed=2, duration_s=20.0)
    else:  # tilted rests in many poses: the inverse rotation shows too
        sim = SimSettings(scenario="multi-position", seed=3, poses=8, samples_per_pose=200)
    path = d / f"{request.param}.mcap"
    simulate(sim).write(path)
    return path


def _fuse(session: Path, ref: Path) -> tuple[int, dict | None, str]:
    r = run_here("fuse", str(session), "--reference", str(ref), "--method", "vqf-offline",
                 "--json", check=False)
    return r.returncode, (json.loads(r.stdout) if r.returncode == 0 else None), r


def _truth(session: Path) -> tuple[np.ndarray, np.ndarray]:
    data = load_imu(session)
    assert data.truth_q is not None
    return data.t, data.truth_q


def test_the_documented_reference_is_scored_without_a_word(session, tmp_path):
    t, q = _truth(session)
    ref = tmp_path / "ref.csv"
    write_reference_csv(ref, t, q)
    code, doc, _ = _fuse(session, ref)
    assert code == 0
    assert not any("vertical" in w for w in doc["warnings"]), doc["warnings"]
    own = json.loads(run_here("fuse", str(session), "--method", "vqf-offline", "--json").stdout)
    assert doc["inclination_rmse_deg"] == pytest.approx(own["inclination_rmse_deg"], abs=0.05)
    assert doc["inclination_rmse_deg"] < 5.0


@pytest.mark.parametrize("wrong", list(WRONG))
def test_a_reference_in_another_convention_is_refused_naming_it(session, tmp_path, wrong):
    t, q = _truth(session)
    if wrong in ("world → sensor", "FRD body → NED") and session.stem == "flight":
        # at level rests the inverse tilts as little as the truth, and FRD → NED's two
        # half-turns make a turn about the vertical: the same vertical, nothing to detect
        pytest.skip("level rests: the same vertical as the truth's (not detectable)")
    ref = tmp_path / "wrong.csv"
    write_reference_csv(ref, t, WRONG[wrong](q))
    code, _, proc = _fuse(session, ref)
    assert_one_line_error(proc, "wrong.csv: its vertical disagrees with the accelerometer",
                          f"read as {wrong}", "docs/conventions.md")


def test_a_reference_that_fits_no_convention_is_scored_with_a_warning(session, tmp_path):
    t, q = _truth(session)
    tilt = np.array([np.cos(np.radians(35)), np.sin(np.radians(35)), 0.0, 0.0])  # 70° about x
    ref = tmp_path / "other.csv"
    write_reference_csv(ref, t, quat.multiply(np.broadcast_to(tilt, q.shape), q))
    code, doc, proc = _fuse(session, ref)
    assert code == 0, proc.stderr
    said = [w for w in doc["warnings"] if "its vertical disagrees" in w]
    assert len(said) == 1 and "no common mix-up" in said[0], doc["warnings"]
    angle = float(said[0].split("gravity by ")[1].split("°")[0])
    assert 60 <= angle <= 80  # the 70° put in, seen at the rests
    assert "its vertical disagrees" in proc.stderr
    assert doc["inclination_rmse_deg"] > 40.0  # scored, as the user asked, with the warning
