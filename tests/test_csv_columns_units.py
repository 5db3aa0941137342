"""The contract CSV's temperature column, separators and headers (session 6 findings T6-1,
T6-3): a column not in the contract's units is refused in one line naming the unit it is
likely in and the fix, never read as °C; numbers against the temperatures that made them."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.io.imu_csv import TEMP_REPORTED_C, CsvUnits, read_imu_csv, read_reference_csv
from imucal.io.imu_data import ImuData
from imucal.io.load import load_imu

G0 = mpu6050.G0


def still_data(temp_c: np.ndarray, rate_hz: float = 100.0, seed: int = 0) -> ImuData:
    """A still sensor, flat, with the MPU-6050's noise, warming along ``temp_c`` (°C)."""
    rng = np.random.default_rng(seed)
    n = temp_c.size
    accel = np.array([0.0, 0.0, G0]) + rng.normal(0, 0.04, (n, 3))
    gyro = np.radians([0.5, -0.3, 0.2]) + rng.normal(0, 1e-3, (n, 3))
    return ImuData(t=np.arange(n) / rate_hz, accel=accel, gyro=gyro, temp=temp_c,
                   rate_hz=rate_hz, source="test", name="still")


def write_with_temp(path, data: ImuData, temp_text: list[str]) -> None:
    rows = ["t,ax,ay,az,gx,gy,gz,temp"]
    for i in range(data.n):
        rows.append(",".join([f"{data.t[i]:.6f}", *(f"{v:.9g}" for v in data.accel[i]),
                              *(f"{v:.9g}" for v in data.gyro[i]), temp_text[i]]))
    path.write_text("\n".join(rows) + "\n")


def test_temperature_limits_are_the_registers_span():
    """−32768 … 32767 counts at 340 LSB/°C from 36.53 °C (docs/conventions.md §1)."""
    assert TEMP_REPORTED_C[0] == pytest.approx(-59.847, abs=1e-3)
    assert TEMP_REPORTED_C[1] == pytest.approx(132.9035, abs=1e-3)


def test_raw_temp_out_counts_refused_naming_the_conversion(tmp_path):
    """The register as an Arduino sketch prints it (−3922 at 25 °C): refused, and the
    conversion the message names gives back the temperatures that made the counts."""
    truth = np.linspace(24.8, 25.3, 300)
    d = still_data(truth)
    counts = np.rint((truth - mpu6050.TEMP_OFFSET_C) * mpu6050.TEMP_SENSITIVITY)
    p = tmp_path / "raw.csv"
    write_with_temp(p, d, [f"{c:.0f}" for c in counts])
    with pytest.raises(ImucalError) as e:
        load_imu(p)
    msg = str(e.value)
    assert f"temp reaches {counts.min():.0f} °C" in msg, msg
    assert "raw TEMP_OUT register? °C = raw/340 + 36.53" in msg and "\n" not in msg
    fixed = tmp_path / "fixed.csv"
    write_with_temp(fixed, d, [f"{c / 340 + 36.53:.6f}" for c in counts])
    back = load_imu(fixed)
    assert np.abs(back.temp - truth).max() <= 0.5 / 340 + 1e-6
    assert back.load_warnings == []
    proc = run_here("info", str(p), check=False)
    assert_one_line_error(proc, "raw TEMP_OUT register")


def test_kelvin_refused_naming_kelvin(tmp_path):
    truth = np.linspace(20.0, 22.0, 200)
    p = tmp_path / "k.csv"
    write_with_temp(p, still_data(truth), [f"{v + 273.15:.4f}" for v in truth])
    with pytest.raises(ImucalError, match=r"temp reaches 295\.15 °C.*kelvin\? °C = K − 273\.15"):
        read_imu_csv(p)


def test_fahrenheit_warm_up_warned_in_stderr_and_json(tmp_path):
    """A warm-up 12 → 48 °C logged in °F (53.6 → 118.4): every value is one the chip can
    report, so it is read, with a warning naming °F (stderr and the JSON warnings), and
    ``info`` does not call the file truncated."""
    truth = np.linspace(12.0, 48.0, 400)
    p = tmp_path / "f.csv"
    write_with_temp(p, still_data(truth), [f"{v * 1.8 + 32:.4f}" for v in truth])
    d = load_imu(p)
    assert np.allclose(d.temp, truth * 1.8 + 32, atol=1e-4)  # read as given, not converted
    assert len(d.load_warnings) == 1
    w = d.load_warnings[0]
    assert "temp reaches 118.4 °C, outside the MPU-6050's operating range" in w, w
    assert "°F? °C = (°F − 32) / 1.8" in w
    proc = run_here("fuse", str(p), "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["warnings"][0] == w
    assert proc.stderr.count(f"warning: {w}") == 1
    info = json.loads(run_here("info", str(p), "--json").stdout)
    assert info["truncated"] is False and info["truncation"] == "" and info["warnings"] == [w]


@pytest.mark.parametrize("top, warned, refused", [(85.0, False, False), (-40.0, False, False),
                                                  (90.0, True, False), (-50.0, True, False),
                                                  (132.5, True, False), (133.5, False, True),
                                                  (-61.0, False, True)])
def test_operating_and_reported_ranges(tmp_path, top, warned, refused):
    truth = np.linspace(25.0, top, 200)
    p = tmp_path / "r.csv"
    write_with_temp(p, still_data(truth), [f"{v:.4f}" for v in truth])
    if refused:
        with pytest.raises(ImucalError, match="which no MPU-6050 reports"):
            read_imu_csv(p)
        return
    d = read_imu_csv(p)
    assert np.allclose(d.temp, truth, atol=1e-4)
    assert bool(d.load_warnings) is warned, d.load_warnings
    if warned:
        assert f"temp reaches {top:.4g} °C" in d.load_warnings[0]


# --- T6-3: separators other than the comma, and column names carrying units -----------------

def sample_csv(tmp_path, n: int = 300) -> tuple[str, ImuData]:
    """A contract CSV's text (as imucal writes it) and the data in it."""
    d = still_data(np.linspace(24.0, 25.0, n), seed=3)
    p = tmp_path / "plain.csv"
    write_with_temp(p, d, [f"{v:.6f}" for v in d.temp])
    return p.read_text(), read_imu_csv(p)


def same_data(a: ImuData, b: ImuData) -> bool:
    return (np.array_equal(a.t, b.t) and np.array_equal(a.accel, b.accel)
            and np.array_equal(a.gyro, b.gyro) and np.array_equal(a.temp, b.temp)
            and a.rate_hz == b.rate_hz)


@pytest.mark.parametrize("sep, name, fix", [("\t", "tabs", "replace the tabs with commas"),
                                            (" ", "spaces", "replace each run of spaces"),
                                            ("   ", "spaces", "replace each run of spaces"),
                                            (";", "semicolons", "export it that way")])
def test_other_separators_refused_naming_them_and_the_fix(tmp_path, sep, name, fix):
    """Refused as the semicolon file always was (the contract is comma-separated, decimal
    points: docs/conventions.md §3.1); the fix the message names gives back the comma file."""
    text, truth = sample_csv(tmp_path)
    p = tmp_path / "other.csv"
    p.write_text(text.replace(",", sep))
    with pytest.raises(ImucalError) as e:
        read_imu_csv(p)
    msg = str(e.value)
    assert f"the columns are separated by {name};" in msg and fix in msg and "\n" not in msg
    assert "lacks column" not in msg

    fixed = tmp_path / "fixed.csv"
    fixed.write_text("\n".join(re.sub(r" +", ",", line.lstrip(" ")) if sep.startswith(" ") else
                               line.replace(sep, ",") for line in p.read_text().splitlines())
                     + "\n")
    assert same_data(read_imu_csv(fixed), truth)
    assert_one_line_error(run_here("info", str(p), check=False), f"separated by {name}")


def test_semicolons_with_decimal_commas_named_as_semicolons(tmp_path):
    """A spreadsheet's export in a decimal-comma locale: the separator is named, not the
    commas inside the numbers as 'more fields than the header'."""
    text, _ = sample_csv(tmp_path)
    p = tmp_path / "semi.csv"
    p.write_text(text.replace(",", ";").replace(".", ","))
    with pytest.raises(ImucalError, match="separated by semicolons"):
        read_imu_csv(p)


def test_names_with_their_units_read_as_the_bare_names(tmp_path):
    """``t [s], ax (m/s^2), …, temp [°C]``: the units are the ones the columns are read in, so
    the file reads exactly as the bare header; in FRD columns and a reference's t too."""
    text, truth = sample_csv(tmp_path)
    body = text.split("\n", 1)[1]
    p = tmp_path / "units.csv"
    p.write_text("t [s],ax (m/s^2),ay [m/s²],az [m/s2],gx [rad/s],gy (rad/s),gz [rad/s],"
                 "temp [°C]\n" + body)
    assert same_data(read_imu_csv(p), truth)
    frd = tmp_path / "frd.csv"
    frd.write_text("t (s),ax_frd [m/s^2],ay_frd [m/s^2],az_frd [m/s^2],gx_frd [rad/s],"
                   "gy_frd [rad/s],gz_frd [rad/s],temp [C]\n" + body)
    d = read_imu_csv(frd)
    assert np.array_equal(d.accel, truth.accel * [1, -1, -1]) and d.frame_note
    ref = tmp_path / "ref.csv"
    ref.write_text("t [s],qw,qx,qy,qz,ax [g]\n0,1,0,0,0,1\n0.01,1,0,0,0,1\n")
    t, q = read_reference_csv(ref)
    assert np.array_equal(t, [0, 0.01]) and np.array_equal(q[:, 0], [1, 1])


def test_name_units_must_agree_with_the_unit_options(tmp_path):
    """A header in g or deg/s is checked against --accel-unit/--gyro-unit, not applied: with
    the options it names the values are those of the bare header with the same options."""
    text, _ = sample_csv(tmp_path)
    head, body = text.split("\n", 1)
    cols = head.split(",")
    named = [f"{c} [g]" if c.startswith("a") else f"{c} [deg/s]" if c.startswith("g") else c
             for c in cols]
    p = tmp_path / "g.csv"
    p.write_text(",".join(named) + "\n" + body)
    with pytest.raises(ImucalError, match=r"column 'ax \[g\]' is in g, but --accel-unit is mps2: "
                                          "give --accel-unit g"):
        read_imu_csv(p)
    with pytest.raises(ImucalError, match=r"'gx \[deg/s\]' is in deg/s, but --gyro-unit is rads"):
        read_imu_csv(p, CsvUnits(accel_unit="g"))
    u = CsvUnits(accel_unit="g", gyro_unit="dps")
    bare = tmp_path / "bare.csv"
    bare.write_text(text)
    assert same_data(read_imu_csv(p, u), read_imu_csv(bare, u))
    proc = run_here("info", str(p), check=False)
    assert_one_line_error(proc, "give --accel-unit g")


@pytest.mark.parametrize("header, needle", [
    ("time [s],ax,ay,az,gx,gy,gz", "the column names carry units; name them t, ax, ay, az, gx"),
    ("t [ms],ax,ay,az,gx,gy,gz", "t is read in seconds; convert it to seconds"),
    ("t,ax [mg],ay [mg],az [mg],gx,gy,gz", "units imucal does not read ('ax [mg]')"),
    ("t,ax,ay,az,gx,gy,gz,temp [°F]", "temp is read in °C"),
])
def test_names_with_other_units_refused(tmp_path, header, needle):
    p = tmp_path / "u.csv"
    p.write_text(header + "\n0,0,0,9.8,0,0,0" + (",25" if "temp" in header else "")
                 + "\n0.01,0,0,9.8,0,0,0" + (",25" if "temp" in header else "") + "\n")
    with pytest.raises(ImucalError) as e:
        read_imu_csv(p)
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


@pytest.mark.parametrize("header", ["t [s],ax (m/s^2),ay,az,gx [rad/s],gy,gz",
                                    "t\tax\tay\taz\tgx\tgy\tgz", "t;ax;ay;az;gx;gy;gz",
                                    "t ax ay az gx gy gz"])
def test_such_a_csv_is_a_recording_no_output_replaces(tmp_path, header):
    """A CSV of samples with units in its names or another separator is a recording as a
    plain one is (README, "Outputs are safe"): no output replaces it, not even with --force."""
    from imucal.io.output import SAMPLES_CSV, csv_table_kind

    sep = "\t" if "\t" in header else ";" if ";" in header else " " if "," not in header else ","
    p = tmp_path / "rec.csv"
    p.write_text(header + "\n" + sep.join(["0.000000", *["1"] * 6]) + "\n")
    assert csv_table_kind(p) == (SAMPLES_CSV, False)
    before = p.read_bytes()
    proc = run_here("simulate", "static", "--duration", "1", "-o", str(tmp_path / "s.mcap"))
    proc = run_here("export", str(tmp_path / "s.mcap"), "-o", str(p), "--force", check=False)
    assert proc.returncode != 0 and p.read_bytes() == before
    assert_one_line_error(proc, "rec.csv")


def test_sparse_temp_interpolated_onto_the_samples(tmp_path):
    """Session 6 T6-11: a sensor reporting °C at 1 Hz into a 100 Hz CSV (temp on every 100th
    row) was refused as "fix or remove that row" (99 % of the recording); it is interpolated
    linearly onto the samples, with a note, within the warm-up's curvature of the truth."""
    truth = 25.0 + 15.0 * (1 - np.exp(-np.arange(6000) / 100.0 / 30.0))  # 60 s warm-up
    d = still_data(truth)
    p = tmp_path / "sparse.csv"
    write_with_temp(p, d, [f"{v:.9g}" if i % 100 == 3 else "" for i, v in enumerate(truth)])
    back = read_imu_csv(p)
    assert back.temp is not None
    inside = slice(3, 5904)  # between the first and the last filled row: the chord's error,
    assert np.abs(back.temp - truth)[inside].max() < 0.003  # h²/8·|T''| = 0.002 °C
    # before the first and after the last: held flat (as np.interp, the PX4 path), off by
    # the warming over that stretch (0.07 °C/s for 0.96 s at the end)
    assert np.abs(back.temp - truth).max() < 0.07
    assert back.notes == ["temp filled on 60 of 6000 rows (every 1 s), interpolated linearly "
                          "onto the samples"]
    out = run_here("info", p).stdout
    assert "temp filled on 60 of 6000 rows" in out, out


@pytest.mark.parametrize("keep, needle", [
    (lambda i: i in (10, 20, 4000, 5990), "at irregular times"),   # bunched, then a 40 s hole
    (lambda i: i == 3000, "temp is empty on 5999 of 6000 rows: fill it"),
    (lambda i: i % 1500 == 3, "every 15 s, further apart than the 10 s"),  # too slow
    (lambda i: 2000 <= i < 2400, "its readings are on neighbouring rows (within t = 20 … 23.99 s)"),
])
def test_irregular_sparse_temp_refused_naming_the_choices(tmp_path, keep, needle):
    d = still_data(np.full(6000, 30.0))
    p = tmp_path / "irregular.csv"
    write_with_temp(p, d, ["30.5" if keep(i) else "" for i in range(6000)])
    proc = run_here("info", p, check=False)
    assert_one_line_error(proc)
    assert needle in proc.stderr and "fill it, or drop the temp column" in proc.stderr, \
        proc.stderr


def test_a_few_empty_temp_cells_are_still_rows_to_fix(tmp_path):
    """A full column with a dropout here and there is not a sparse one: those rows are named."""
    d = still_data(np.full(600, 30.0))
    p = tmp_path / "holes.csv"
    write_with_temp(p, d, ["" if i in (5, 9) else "30.5" for i in range(600)])
    with pytest.raises(ImucalError, match="line 7, column temp is empty or NaN; fix or remove"):
        read_imu_csv(p)


def _counts_csv(path, data: ImuData, offset: int = 0, over: tuple[int, int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """``data`` as ±2 g / ±250 deg/s int16 counts (plus ``offset``; ``over``: row, column,
    value put in), the counts returned (accel, gyro)."""
    ca = np.rint(data.accel / mpu6050.accel_scale(2)).astype(np.int64)
    cg = np.rint(data.gyro / mpu6050.gyro_scale(250)).astype(np.int64)
    table = np.c_[ca, cg] + offset
    if over is not None:
        table[over[0], over[1]] = over[2]
    rows = ["t,ax,ay,az,gx,gy,gz"]
    rows += [f"{data.t[i]:.6f}," + ",".join(str(v) for v in table[i]) for i in range(data.n)]
    path.write_text("\n".join(rows) + "\n")
    return ca, cg


COUNTS = CsvUnits(accel_unit="counts", accel_range=2, gyro_unit="counts", gyro_range=250)


def test_int16_counts_read_back_the_values_that_made_them(tmp_path):
    d = still_data(np.full(400, 25.0))
    p = tmp_path / "counts.csv"
    ca, cg = _counts_csv(p, d)
    r = read_imu_csv(p, COUNTS)
    assert np.allclose(r.accel, ca * mpu6050.accel_scale(2))
    assert np.allclose(r.gyro, cg * mpu6050.gyro_scale(250))
    assert np.median(np.linalg.norm(r.accel, axis=1)) == pytest.approx(G0, rel=0.01)


def test_a_count_outside_int16_refused_naming_its_line(tmp_path):
    """Session 6 T6-19: one accelerometer count of 40000 (no int16 holds it) was read."""
    d = still_data(np.full(400, 25.0))
    p = tmp_path / "over.csv"
    _counts_csv(p, d, over=(100, 0, 40000))
    with pytest.raises(ImucalError) as e:
        read_imu_csv(p, COUNTS)
    msg = str(e.value)
    assert "line 102, column ax is 40000, not an MPU-6050 count" in msg and "\n" not in msg
    assert "offset-binary" not in msg and "--accel-unit" in msg
    r = run_here("info", str(p), "--accel-unit", "counts", "--accel-range", "2",
                 "--gyro-unit", "counts", "--gyro-range", "250", check=False)
    assert_one_line_error(r, "not an MPU-6050 count")


def test_offset_binary_counts_refused_naming_the_fix_which_reads_1_g(tmp_path):
    """imu_tk's Xsens files: unsigned counts, 32768 at zero. Read as int16 they were refused
    as 'not about 1 g: the unit does not match --accel-range', which no range fixes; the fix
    named (subtract 32768) gives back the counts that made them."""
    d = still_data(np.full(400, 25.0))
    p = tmp_path / "xs.csv"
    ca, _ = _counts_csv(p, d, offset=32768)
    with pytest.raises(ImucalError) as e:
        read_imu_csv(p, COUNTS)
    msg = str(e.value)
    assert "line 2, column ax" in msg and "\n" not in msg
    assert "counts near 32768 at rest: unsigned/offset-binary counts? subtract 32768" in msg
    fixed = tmp_path / "fixed.csv"
    _counts_csv(fixed, d)
    r = read_imu_csv(fixed, COUNTS)
    assert np.allclose(r.accel, ca * mpu6050.accel_scale(2))
    assert np.median(np.linalg.norm(r.accel, axis=1)) == pytest.approx(G0, rel=0.01)


def test_sensor_and_frd_columns_together_refused_as_ambiguous(tmp_path):
    """Session 6 T6-17 (related): a CSV with both ax … gz and ax_frd … gz_frd was read from the
    sensor-frame columns, the others ignored unchecked; now refused as a duplicated column is,
    and either set alone reads the same samples (the FRD one as (x, −y, −z))."""
    d = still_data(np.full(200, 25.0))
    frd = np.array([1.0, -1.0, -1.0])
    def table(with_sensor: bool, with_frd: bool) -> str:
        head = ["t"] + (["ax", "ay", "az", "gx", "gy", "gz"] if with_sensor else []) \
            + (["ax_frd", "ay_frd", "az_frd", "gx_frd", "gy_frd", "gz_frd"] if with_frd else [])
        rows = [",".join(head)]
        for i in range(d.n):
            v = [d.t[i]] + (list(d.accel[i]) + list(d.gyro[i]) if with_sensor else []) \
                + (list(d.accel[i] * frd) + list(d.gyro[i] * frd) if with_frd else [])
            rows.append(",".join(f"{x:.9g}" for x in v))
        return "\n".join(rows) + "\n"
    both = tmp_path / "both.csv"
    both.write_text(table(True, True))
    with pytest.raises(ImucalError) as e:
        read_imu_csv(both)
    msg = str(e.value)
    assert "both sensor-frame columns (ax, ay, az, gx, gy, gz) and FRD ones" in msg
    assert "keep one set" in msg and "\n" not in msg
    r = run_here("info", str(both), check=False)
    assert_one_line_error(r, "keep one set")
    for name, s, f in (("s.csv", True, False), ("f.csv", False, True)):
        p = tmp_path / name
        p.write_text(table(s, f))
        got = read_imu_csv(p)
        assert np.allclose(got.accel, d.accel, atol=1e-6) and np.allclose(got.gyro, d.gyro,
                                                                           atol=1e-9)


@pytest.fixture(scope="module")
def warm_up_csv(tmp_path_factory):
    """Findings R6-6's wu.csv: `simulate warm-up --duration 120 --rate 200 --seed 2` exported
    (12 → 48 °C in two minutes), its rows and temperature column."""
    from conftest import make_session

    from imucal.io.imu_csv import write_imu_csv

    d = tmp_path_factory.mktemp("wu")
    data = load_imu(make_session(d, "wu", scenario="warm-up", duration_s=120.0, rate_hz=200.0,
                                 seed=2))
    p = d / "wu.csv"
    write_imu_csv(p, data)
    lines = p.read_text().splitlines()
    return lines[0], [r.rsplit(",", 1)[0] for r in lines[1:]], data.temp


def _blank(path, warm_up_csv, filled) -> None:
    header, rows, temp = warm_up_csv
    path.write_text("\n".join([header] + [f"{r},{v:.9g}" if f else f"{r},"
                                          for r, v, f in zip(rows, temp, filled, strict=True)])
                    + "\n")


def test_temp_on_every_other_row_is_interpolated(warm_up_csv, tmp_path):
    """R6-6 ts_half.csv (a 100 Hz temperature in a 200 Hz log): refused as "line 3, column temp
    is empty or NaN; fix or remove that row" (12003 bad values); it is as regular as a 1 Hz
    column and read the same way, within 0.02 °C of the truth over the 12 → 48 °C ramp."""
    _, rows, temp = warm_up_csv
    k = np.arange(len(rows))
    p = tmp_path / "ts_half.csv"
    _blank(p, warm_up_csv, k % 2 == 0)
    back = read_imu_csv(p)
    assert np.abs(back.temp - temp).max() < 0.02
    assert re.fullmatch(f"temp filled on {(k % 2 == 0).sum()} of {k.size} rows \\(every "
                        r"(9\.99\d|10) ms\), interpolated linearly onto the samples",
                        back.notes[0]), back.notes
    assert back.load_warnings == []


def test_temp_that_starts_late_is_held_or_refused_for_what_it_is(warm_up_csv, tmp_path):
    """R6-6 ts_1hz_late.csv (1 Hz, the first reading 10 s in, the last 10 s before the end):
    refused "at irregular times" though the readings are regular. On the warm-up (0.66 °C/s at
    the start) holding the first reading would be 6.7 °C off: refused naming that; on a still
    sensor at a steady temperature it is held, with a warning (stderr and --json)."""
    _, rows, temp = warm_up_csv
    k = np.arange(len(rows))
    late = (k % 200 == 50) & (k > 2000) & (k < k.size - 2000)
    p = tmp_path / "ts_1hz_late.csv"
    _blank(p, warm_up_csv, late)
    proc = run_here("info", p, check=False)
    assert_one_line_error(proc, "no reading in the first 10.25 s and the last 10.", "°C/s at "
                          "its first readings", "cut those rows, fill it, or drop the temp column")
    assert "irregular" not in proc.stderr
    steady = still_data(np.full(12000, 30.0), rate_hz=200.0)
    q = tmp_path / "steady_late.csv"
    write_with_temp(q, steady, ["30.5" if (i % 200 == 50 and 2000 < i < 10000) else ""
                                for i in range(12000)])
    back = read_imu_csv(q)
    assert np.all(back.temp == 30.5)
    assert len(back.load_warnings) == 1 and "no reading in the first 10.25 s and the last " \
        "10.74 s (its readings every 1 s lie between): held at its first and last reading" in \
        back.load_warnings[0], back.load_warnings
    out = json.loads(run_here("drift", q, "--json").stdout)
    assert any("held at its first and last reading" in w for w in out["warnings"])
