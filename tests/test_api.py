"""The Python API at the package root (README, "Python API"), against simulator truth."""

import subprocess
import sys

import numpy as np
import pytest

import imucal
from imucal.analysis.fuse import inclination_rmse_deg
from imucal.errors import ImucalError


def test_import_stays_light():
    code = ("import sys, imucal; heavy = [m for m in ('numpy', 'scipy', 'numba', 'pandas', "
            "'typer', 'matplotlib') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_load_gives_si_samples_and_metadata(multi_session, tmp_path):
    d = imucal.load(multi_session)
    assert d.t.shape == (d.n,) and d.accel.shape == d.gyro.shape == (d.n, 3)
    assert d.temp is not None and d.temp.shape == (d.n,)
    assert d.metadata["rate_hz"] == pytest.approx(100, rel=0.02) and d.metadata["has_truth"]
    # still poses read |a| ≈ g in m/s² (uncalibrated: within the datasheet's ±3 % scale error)
    assert np.median(np.linalg.norm(d.accel, axis=1)) == pytest.approx(9.81, rel=0.03)
    from imucal.io.imu_csv import write_imu_csv

    csv = tmp_path / "m.csv"
    write_imu_csv(csv, d)
    c = imucal.load(csv)
    assert np.allclose(c.accel, d.accel, rtol=1e-8) and np.allclose(c.gyro, d.gyro, rtol=1e-8)
    from dataclasses import replace

    in_g = tmp_path / "g.csv"
    write_imu_csv(in_g, replace(d, accel=d.accel / 9.80665))
    g = imucal.load(in_g, accel_unit="g")  # the unit options of the contract CSV
    assert np.allclose(g.accel, d.accel, rtol=1e-8)


def test_calibrate_recovers_the_true_accelerometer_bias(multi_session):
    d = imucal.load(multi_session)
    r = imucal.calibrate(d, latitude_deg=50.45)
    assert r.method == "multi"
    z = (r.accel_bias - np.array(d.truth_params["accel_bias"])) / r.accel_sigma[:3]
    assert np.all(np.abs(z) < 4), z
    # the same call from a path, with a settings object, gives the same result
    from imucal.analysis.calibrate_settings import CalibrationSettings

    again = imucal.calibrate(multi_session, CalibrationSettings(latitude_deg=50.45))
    assert np.array_equal(again.accel_matrix, r.accel_matrix)
    # and its calibration applies on load
    cal = imucal.load(multi_session, calibration=r)
    assert np.allclose(cal.accel, (d.accel - r.accel_bias) @ r.accel_matrix.T)
    with pytest.raises(ImucalError, match="--method"):
        imucal.calibrate(d, method="seven")


def test_fuse_against_truth(flight_session):
    d = imucal.load(flight_session)
    smooth = imucal.fuse(d, "smoother")
    comp = imucal.fuse(d, "complementary", gain=0.98)
    e_smooth = inclination_rmse_deg(smooth.q, d.truth_q)
    assert e_smooth < 3.5 and e_smooth < inclination_rmse_deg(comp.q, d.truth_q)
    assert smooth.q.shape == (d.n, 4) and np.allclose(np.linalg.norm(smooth.q, axis=1), 1)
    from imucal.analysis.fuse_settings import ComplementaryFuse

    same = imucal.fuse(d, ComplementaryFuse(gain=0.98))
    assert np.array_equal(same.q, comp.q)
    with pytest.raises(ImucalError, match="no option gain"):
        imucal.fuse(d, "smoother", gain=0.9)
    with pytest.raises(ImucalError, match="--form"):
        imucal.fuse(d, "compensation", form="eular")


def test_drift_noise_density_matches_the_simulated_one(gappy_session):
    d = imucal.load(gappy_session)
    r = imucal.drift(d)
    truth = d.truth_params["noise_effective"]
    for sensor, key in (("gyro", "gyro_noise_density"), ("accel", "accel_noise_density")):
        white = np.array(r.sensors[sensor].term("white"), float)
        assert np.all(np.abs(white / truth[key] - 1) < 0.1), (sensor, white, truth[key])


FLIGHT_LOG = __import__("pathlib").Path(__file__).resolve().parents[1] / "sample_logs" / \
    "flight.mcap"


@pytest.mark.parametrize("call", ["gyro", "accel", "complementary", "compensation",
                                  "quaternion", "vqf", "vqf-offline", "smoother",
                                  "calibrate", "drift", "tempcal"])
def test_non_finite_samples_are_refused_naming_the_first_row(call):
    """Session 6 T6-14: one NaN made the complementary filter's attitude NaN on every later row
    (5899 of 5999) while the other methods stepped over it: every call taking samples refuses
    them in one line naming the first row and the fix."""
    d = imucal.load(FLIGHT_LOG)
    d.accel[100, 0] = np.nan
    d.gyro[300, 2] = np.inf
    run = {"calibrate": imucal.calibrate, "drift": imucal.drift, "tempcal": imucal.tempcal}
    with pytest.raises(ImucalError) as e:
        (run[call] if call in run else lambda x: imucal.fuse(x, call))(d)
    msg = str(e.value)
    assert "accel not finite (NaN or inf) at row 100 (t = 0.500" in msg, msg
    assert "2 of 5999 rows" in msg and "fill them" in msg and "\n" not in msg


def test_the_named_fix_works_against_truth():
    """Filling the masked sample as the message says gives the clean run's score against the
    simulator's truth (and a finite attitude on every row)."""
    d = imucal.load(FLIGHT_LOG)
    clean = inclination_rmse_deg(imucal.fuse(d, "complementary").q, d.truth_q)
    d.temp = None
    d.accel[100] = np.nan
    with pytest.raises(ImucalError, match="accel not finite"):
        imucal.fuse(d, "complementary")
    ok = np.isfinite(d.accel).all(axis=1)
    d.accel = np.stack([np.interp(d.t, d.t[ok], d.accel[ok, j]) for j in range(3)], axis=1)
    r = imucal.fuse(d, "complementary")
    assert np.isfinite(r.q).all()
    assert inclination_rmse_deg(r.q, d.truth_q) == pytest.approx(clean, abs=0.01)


def _time_fault(d, fault: str):
    t = d.t.copy()
    if fault == "constant":
        t[:] = 0.0
    elif fault == "reversed":
        t = t[::-1].copy()
    elif fault == "back":
        t[3000] = t[2990]  # one stamp 10 samples back
    elif fault == "restart":  # the clock began again at row 3000 (finding T11-5)
        t[3000:] -= t[3000] - t[0]
    else:  # a repeated instant
        t[4000] = t[3999]
    return __import__("dataclasses").replace(d, t=t)


@pytest.mark.parametrize("call", ["complementary", "quaternion", "smoother", "vqf", "drift",
                                  "calibrate"])
@pytest.mark.parametrize(("fault", "needle"), [
    ("constant", "t is 0 s on every row (it never advances)"),
    ("reversed", "t goes backwards at row 1 (t = 30.0055 then 30.0005 s; 5,998 step(s) back"),
    ("back", "t goes backwards at row 3000 (t = 15.0028 then 14.9577 s; 1 step(s) back"),
    ("repeat", "t goes nowhere at row 4000 (t = 20.0053 then 20.0053 s; 1 repeat(s)"),
    ("restart", "t restarts at row 3000 (15.0028 s then 0 s, 15.0028 s back, 2,999 sample "
                "periods"),
])
def test_a_time_that_does_not_increase_is_refused_naming_the_row(call, fault, needle):
    """Session 9 T9-1: t = 0 on every row made quaternion and smoother raise ZeroDivisionError,
    and a t reversed or stepping back was integrated without a word: every call taking samples
    refuses a t that does not strictly increase, as the CSV reader refuses such a file."""
    d = _time_fault(imucal.load(FLIGHT_LOG), fault)
    run = {"calibrate": imucal.calibrate, "drift": imucal.drift}
    with pytest.raises(ImucalError) as e:
        (run[call] if call in run else lambda x: imucal.fuse(x, call))(d)
    msg = str(e.value)
    assert needle in msg and "\n" not in msg, msg
    assert ("must increase" in msg) != (fault == "restart")


@pytest.mark.parametrize("call", ["quaternion", "smoother", "drift", "calibrate"])
@pytest.mark.parametrize(("fault", "needle"), [
    ("gyro short", "gyro has shape (5998, 3), t 5,999 samples: gyro must be N×3"),
    ("accel 2 columns", "accel has shape (5999, 2), t 5,999 samples: accel must be N×3"),
    ("temp 10 rows", "temp has shape (10,), t 5,999 samples: temp must be one value per"),
    ("t 2-D", "t has shape (5999, 1)"),
    ("t / 1000", "a rate of 1.999e+05 Hz, but rate_hz is 199.9 Hz: t must be in seconds — "
                 "multiply t by 1000"),
    ("t * 1000", "a rate of 0.1999 Hz, but rate_hz is 199.9 Hz: t must be in seconds — "
                 "divide t by 1000"),
])
def test_arrays_that_do_not_fit_t_are_refused_naming_them(call, fault, needle):
    """Finding T11-10: a gyro a row short, an accelerometer of two columns or a temp of 10 rows
    raised ValueError / IndexError from deep inside a method; a t rescaled by 1000 either way
    was fused without a word (the smoother's roll −5…6° where the flight rolls −57…51°). Each
    is refused in one line naming the array and the fix, as the CSV reader refuses a file."""
    import dataclasses

    d = imucal.load(FLIGHT_LOG)
    change = {"gyro short": {"gyro": d.gyro[:-1]}, "accel 2 columns": {"accel": d.accel[:, :2]},
              "temp 10 rows": {"temp": d.temp[:10]}, "t 2-D": {"t": d.t[:, None]},
              "t / 1000": {"t": d.t / 1000}, "t * 1000": {"t": d.t * 1000}}[fault]
    x = dataclasses.replace(d, **change)
    run = {"calibrate": imucal.calibrate, "drift": imucal.drift}
    with pytest.raises(ImucalError) as e:
        (run[call] if call in run else lambda v: imucal.fuse(v, call))(x)
    msg = str(e.value)
    assert needle in msg and "\n" not in msg, msg


def test_a_list_for_an_array_is_taken_as_the_array():
    """A plain list (accel=d.accel.tolist()) raised AttributeError: 'list' object has no
    attribute 'mean'; it is converted, and the attitude is the array's."""
    import dataclasses

    d = imucal.load(FLIGHT_LOG)
    r = imucal.fuse(dataclasses.replace(d, accel=d.accel.tolist()), "quaternion")
    assert np.array_equal(r.q, imucal.fuse(d, "quaternion").q)
