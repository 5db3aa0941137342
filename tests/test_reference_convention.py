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
from conftest import SHARED_DATA, assert_one_line_error, run_here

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
    if wrong == "world → sensor" and session.stem == "flight":
        # at level rests the inverse tilts as little as the truth: nothing to detect
        pytest.skip("level rests: the same vertical as the truth's (not detectable)")
    ref = tmp_path / "wrong.csv"
    write_reference_csv(ref, t, WRONG[wrong](q))
    code, doc, proc = _fuse(session, ref)
    if wrong == "FRD body → NED" and session.stem == "flight":
        # at level rests FRD → NED's two half-turns make a turn about the vertical; in the
        # flight's climbs and turns its vertical's x has the wrong sign (session 6 T6-17)
        assert code == 0, proc.stderr
        said = [w for w in doc["warnings"] if "read as FRD body → NED" in w]
        assert len(said) == 1 and "scores twice the pitch" in said[0], doc["warnings"]
        return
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


SMALL = SHARED_DATA / "flight_logs" / "sample_appended_multiple.ulg"


@pytest.mark.skipif(not SMALL.exists(), reason="shared flight logs not present")
def test_px4s_own_frd_ned_attitude_as_a_reference_is_warned_its_conversion_is_not(tmp_path):
    """Session 6 T6-17: PX4's vehicle_attitude q (FRD body → NED) written as a reference CSV
    scored 6.24° instead of 0.049° without a word (the bench log's 3° pitch, doubled; 9.6 s,
    all of it rest, within the rest check's 20°). The x-flip sees it; imucal's own
    conversion (export --reference) passes the same check silently."""
    from pyulog import ULog

    sam, own = tmp_path / "sam.csv", tmp_path / "samref.csv"
    run_here("export", str(SMALL), "-o", str(sam), "--reference", str(own))
    u = ULog(str(SMALL))
    t0 = u.get_dataset("sensor_combined").data["timestamp"][0]
    va = u.get_dataset("vehicle_attitude").data
    t = (va["timestamp"].astype(float) - t0) / 1e6
    k = t >= 0
    q = np.c_[[va[f"q[{i}]"][k] for i in range(4)]].T
    ned = tmp_path / "ned_ref.csv"
    write_reference_csv(ned, t[k], q)
    r = run_here("fuse", str(sam), "--reference", str(ned), "--method", "smoother", "--json")
    doc = json.loads(r.stdout)
    said = [w for w in doc["warnings"] if "read as FRD body → NED" in w]
    assert len(said) == 1 and "\n" not in said[0], doc["warnings"]
    off = float(said[0].split("its vertical is ")[1].split("°")[0])
    assert off == pytest.approx(doc["inclination_rmse_deg"], abs=0.3)  # twice the pitch
    assert "q_ENU←NED ⊗ q ⊗ q_FRD←sensor" in said[0] and said[0] in r.stderr
    r = run_here("fuse", str(sam), "--reference", str(own), "--method", "smoother", "--json")
    doc = json.loads(r.stdout)
    assert not any("vertical" in w or "convention" in w for w in doc["warnings"])
    assert doc["inclination_rmse_deg"] < 0.2


@pytest.mark.parametrize("scenario", ["flight", "drone", "hand-held"])
def test_the_checks_in_motion_pass_the_truth_and_see_the_mix_ups(scenario, tmp_path):
    """Without rests (the rest mask emptied), on the low-passed directions: the simulator's
    truth passes silently (three seeds), its FRD → NED form is warned as that, its sensor →
    NED form refused naming it."""
    from imucal.analysis import reference_check as rc
    from imucal.errors import ImucalError

    for seed in (1, 2, 3):
        sim = (SimSettings(scenario=scenario, seed=seed) if scenario == "hand-held"
               else SimSettings(scenario=scenario, seed=seed, duration_s=30.0))
        simulate(sim).write(tmp_path / f"{seed}.mcap")
        d = load_imu(tmp_path / f"{seed}.mcap")
        assert d.truth_q is not None
        no_rest = np.zeros(d.n, bool)
        assert rc.check_reference(d.accel, d.truth_q, no_rest, d.rate_hz, "ref") is None
        assert rc.check_reference(d.accel, d.truth_q, no_rest | True, d.rate_hz, "ref") is None
        with pytest.raises(ImucalError, match="read as sensor → NED"):
            rc.check_reference(d.accel, _ned(d.truth_q), no_rest, d.rate_hz, "ref")
        if scenario != "drone":  # the drones hover level: 2× their pitch is under 5°
            w = rc.check_reference(d.accel, _frd_ned(d.truth_q), no_rest, d.rate_hz, "ref")
            assert w is not None and "read as FRD body → NED" in w


def test_a_reference_that_cannot_be_checked_says_so(tmp_path):
    """No rest and under 5 s with a reference attitude: one warning naming the convention to
    keep (session 6 T6-17 (a)), not silence."""
    from imucal.analysis import reference_check as rc

    simulate(SimSettings(scenario="flight", seed=2, duration_s=20.0)).write(tmp_path / "f.mcap")
    d = load_imu(tmp_path / "f.mcap")
    assert d.truth_q is not None
    short = slice(0, int(3.0 * d.rate_hz))
    w = rc.check_reference(d.accel[short], d.truth_q[short], np.zeros(short.stop, bool),
                           d.rate_hz, "ref.csv")
    assert w is not None and "the reference's convention could not be checked (no rest in " \
        "the recording" in w and "make sure it is sensor → ENU, scalar first" in w


def test_a_drones_steady_turns_are_no_rests_to_check_its_truth_at(tmp_path):
    """A simulated drone (seed 3, 60 s): fuse's rest detector passes 59.7 s of it, most of
    it steady banked turns where the accelerometer reads g / cos(bank) along the body's z;
    its own truth was warned '21° off at rest'. Rests more than 10 % from 1 g are left out:
    the truth passes, and its sensor → NED form is still refused."""
    from imucal.analysis import reference_check as rc
    from imucal.analysis.fuse import quasi_static
    from imucal.errors import ImucalError

    simulate(SimSettings(scenario="drone", seed=3, duration_s=60.0)).write(tmp_path / "d.mcap")
    d = load_imu(tmp_path / "d.mcap")
    assert d.truth_q is not None
    rest = quasi_static(d)
    assert rest.mean() > 0.9  # the turns count as rest
    assert rc.check_reference(d.accel, d.truth_q, rest, d.rate_hz, "ref") is None
    with pytest.raises(ImucalError, match="read as sensor → NED"):
        rc.check_reference(d.accel, _ned(d.truth_q), rest, d.rate_hz, "ref")
