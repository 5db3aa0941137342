"""The contract CSV layer: column matching, every unit option, and refusals with line numbers."""

import json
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


def _rows(n: int) -> list[str]:
    """Still rows whose accelerometer and gyro vary by a few counts, as a live sensor's do (a sensor
    that reads one value on every row is refused: tests/test_dead_sensor.py)."""
    return [f"{k * 0.01:.6f},{0.1 + 0.001 * (k % 3):.3f},0.2,9.8,{0.001 + 0.0001 * (k % 5):.4f},"
            "0.002,0.003,25.0211765\n" for k in range(n)]


def test_a_last_line_without_its_newline_is_dropped_and_named(tmp_path):
    """Session 4, T11: a CSV cut while being written ends inside a row; its temperature
    25.0211765 cut to "2" was read as 2 °C, silently. The row is dropped with a warning (in
    --json too); a file that ends with its newline keeps every row."""
    from conftest import run_here

    whole = tmp_path / "whole.csv"
    whole.write_text("t,ax,ay,az,gx,gy,gz,temp\n" + "".join(_rows(300)))
    cut = tmp_path / "cut.csv"
    cut.write_text("t,ax,ay,az,gx,gy,gz,temp\n" + "".join(_rows(300)) + "3.000000,0.1,0.2,9.8,"
                   "0.001,0.002,0.003,2")
    d = read_imu_csv(whole)
    assert d.n == 300 and not d.load_warnings
    d = read_imu_csv(cut)
    assert d.n == 300 and d.temp is not None and d.temp.min() == pytest.approx(25.0211765)
    assert len(d.load_warnings) == 1 and "ends inside a line" in d.load_warnings[0]
    assert "'3.000000,0.1,0.2,9.8,0.001,0.002,0.003,2'" in d.load_warnings[0]
    r = run_here("fuse", str(cut), "--json")
    out = json.loads(r.stdout)
    assert out["samples"] == 300 and "ends inside a line" in out["warnings"][0]
    assert "warning: cut.csv: the file ends inside a line" in r.stderr
    # a reference cut the same way: its last row dropped too, said in --json
    ref = tmp_path / "ref.csv"
    ref.write_text("t,qw,qx,qy,qz\n" + "".join(f"{k * 0.01:.6f},1,0,0,0\n" for k in range(300))
                   + "3.0,0.7")
    r = run_here("fuse", str(whole), "--reference", str(ref), "--json")
    out = json.loads(r.stdout)
    assert any(w.startswith("ref.csv: the file ends inside a line") for w in out["warnings"])
    # a cut header-and-one-row file: nothing left, refused with the reason
    one = tmp_path / "one.csv"
    one.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0")
    with pytest.raises(ImucalError, match="no data rows .*ends inside a line"):
        read_imu_csv(one)


def test_a_byte_that_is_not_utf8_is_named_by_its_line(tmp_path):
    """T11 (minor): pandas named "position 0" of its own buffer; the line is named."""
    body = "t,ax,ay,az,gx,gy,gz\n" + "".join(r[: r.rindex(",")] + "\n" for r in _rows(3000))
    raw = bytearray(body.encode())
    lines = body.splitlines(keepends=True)
    at = sum(len(x) for x in lines[:1625]) + 3  # on line 1626
    raw[at] = 0xFF
    bad = tmp_path / "bad.csv"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ImucalError, match=r"bad.csv: line 1626 holds a byte that is not UTF-8 "
                       rf"text \(0xff at byte {at}\)"):
        read_imu_csv(bad)
