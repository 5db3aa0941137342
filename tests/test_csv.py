"""The contract CSV layer: column matching, every unit option, and refusals with line numbers."""

import math

import numpy as np
import pytest

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits, read_imu_csv, read_reference_csv, write_imu_csv
from imucal.io.load import load_imu

G0 = mpu6050.G0


def write(path, text):
    path.write_text(text)
    return path


def test_columns_by_name_any_case_and_order(tmp_path):
    p = write(tmp_path / "a.csv", "GZ,t,Ax,ay,AZ,gx,gy,extra\n3,0,1,2,9.8,0.1,0.2,x\n"
                                  "3,0.01,1,2,9.8,0.1,0.2,y\n")
    d = read_imu_csv(p)
    assert np.allclose(d.accel[0], [1, 2, 9.8]) and np.allclose(d.gyro[0], [0.1, 0.2, 3])
    assert d.temp is None and d.n == 2 and math.isclose(d.rate_hz, 100.0)


@pytest.mark.parametrize(
    "unit, rng, value, expected",
    [("mps2", 2, 9.0, 9.0), ("g", 2, 1.0, G0), ("counts", 2, 16384, G0),
     ("counts", 4, 8192, G0), ("counts", 8, 4096, G0), ("counts", 16, 2048, G0)],
)
def test_accel_units(tmp_path, unit, rng, value, expected):
    p = write(tmp_path / "a.csv", f"t,ax,ay,az,gx,gy,gz\n0,0,0,{value},0,0,0\n0.01,0,0,{value},0,0,0\n")
    d = read_imu_csv(p, CsvUnits(accel_unit=unit, accel_range=rng))
    assert math.isclose(d.accel[0, 2], expected, rel_tol=1e-12)


@pytest.mark.parametrize(
    "unit, rng, value, expected_dps",
    [("rads", 250, math.pi, 180.0), ("dps", 250, 90.0, 90.0), ("counts", 250, 131, 1.0),
     ("counts", 500, 65.5, 1.0), ("counts", 1000, 32.8, 1.0), ("counts", 2000, 16.4, 1.0)],
)
def test_gyro_units(tmp_path, unit, rng, value, expected_dps):
    p = write(tmp_path / "g.csv", f"t,ax,ay,az,gx,gy,gz\n0,0,0,1,{value},0,0\n0.01,0,0,1,{value},0,0\n")
    d = read_imu_csv(p, CsvUnits(gyro_unit=unit, gyro_range=rng))
    assert math.isclose(math.degrees(d.gyro[0, 0]), expected_dps, rel_tol=1e-12)


def test_missing_columns_named(tmp_path):
    p = write(tmp_path / "m.csv", "t,ax,ay,az,gx\n0,0,0,0,0\n")
    with pytest.raises(ImucalError, match="lacks column.*gy, gz"):
        read_imu_csv(p)


def test_nan_and_text_named_with_line(tmp_path):
    p = write(tmp_path / "n.csv", "t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n0.01,0,nan,1,0,0,0\n")
    with pytest.raises(ImucalError, match="line 3, column ay is empty or NaN"):
        read_imu_csv(p)
    p = write(tmp_path / "s.csv", "t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n0.01,0,0,1,0,abc,0\n")
    with pytest.raises(ImucalError, match="line 3, column gy is not a number"):
        read_imu_csv(p)


def test_non_monotonic_time_refused(tmp_path):
    p = write(tmp_path / "t.csv", "t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n0.02,0,0,1,0,0,0\n"
                                  "0.01,0,0,1,0,0,0\n")
    with pytest.raises(ImucalError, match="backwards at line 4"):
        read_imu_csv(p)


def test_bad_unit_options_refused(tmp_path):
    p = write(tmp_path / "u.csv", "t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n")
    with pytest.raises(ImucalError, match="--accel-unit"):
        read_imu_csv(p, CsvUnits(accel_unit="furlongs"))
    with pytest.raises(ImucalError, match="--gyro-range"):
        read_imu_csv(p, CsvUnits(gyro_unit="counts", gyro_range=300))


def test_empty_and_headerless(tmp_path):
    with pytest.raises(ImucalError, match="empty"):
        read_imu_csv(write(tmp_path / "e.csv", ""))
    with pytest.raises(ImucalError, match="no data rows"):
        read_imu_csv(write(tmp_path / "h.csv", "t,ax,ay,az,gx,gy,gz\n"))


def test_gaps_found_from_time(tmp_path):
    t = np.arange(1000) * 0.01
    keep = np.ones(1000, bool)
    keep[100:103] = False
    keep[500] = False
    rows = "\n".join(f"{x:.6f},0,0,9.8,0,0,0" for x in t[keep])
    d = read_imu_csv(write(tmp_path / "g.csv", "t,ax,ay,az,gx,gy,gz\n" + rows + "\n"))
    assert d.dropped == 4 and d.gaps.tolist() == [[100, 3], [497, 1]]
    assert math.isclose(d.rate_hz, 100.0, rel_tol=1e-6)
    assert [s.stop - s.start for s in d.segments()] == [100, 397, 499]


def test_export_then_read_back_equals_session(tmp_path, flight_session):
    d = load_imu(flight_session)
    out = tmp_path / "x.csv"
    write_imu_csv(out, d)
    back = load_imu(out)
    assert back.n == d.n
    assert np.allclose(back.t, d.t, atol=1e-6)
    assert np.allclose(back.accel, d.accel, rtol=1e-8, atol=1e-12)
    assert np.allclose(back.gyro, d.gyro, rtol=1e-8, atol=1e-12)
    assert np.allclose(back.temp, d.temp, rtol=1e-8)


def test_reference_csv_checks_norm(tmp_path):
    p = write(tmp_path / "r.csv", "t,qw,qx,qy,qz\n0,1,0,0,0\n0.01,0.5,0,0,0\n")
    with pytest.raises(ImucalError, match="line 3: quaternion norm"):
        read_reference_csv(p)


def test_attitude_csv_round_trip(tmp_path):
    from imucal.algo import quaternion as quat
    from imucal.io.attitude_csv import COLUMNS, read_attitude_csv, write_attitude_csv

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.006, 200))
    q = quat.normalize(rng.normal(size=(200, 4)))
    p = tmp_path / "att.csv"
    write_attitude_csv(p, t, q)
    assert p.read_text().splitlines()[0] == ",".join(COLUMNS)
    t2, q2 = read_attitude_csv(p)
    assert np.allclose(t2, t, rtol=0, atol=5e-7)  # %.6f
    assert np.allclose(q2, q, rtol=0, atol=1e-8)  # %.9g
    with pytest.raises(ImucalError, match="attitude CSV lacks column"):
        read_attitude_csv(write(tmp_path / "bad.csv", "t,roll_deg\n0,1\n"))
