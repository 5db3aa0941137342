"""The block CSV formatter against the plain writers it replaces: the same bytes, value for value
(Python's correctly rounded ``%``), including NaN, ±inf, −0, ties and extreme magnitudes."""

import numpy as np
import pytest

from imucal import mpu6050
from imucal.io import csv_format as cf
from imucal.io.imu_csv import _write, _write_reference, write_imu_csv
from imucal.io.imu_data import ImuData


def awkward(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cols = [np.arange(n) / 1000.0 + rng.integers(0, 3, n) * 5e-7,       # t, with 6th-digit ties
            rng.integers(-32768, 32768, n) * mpu6050.accel_scale(2),      # accel counts in m/s²
            rng.normal(size=n) * 10.0 ** rng.integers(-12, 12, n),
            rng.integers(-32768, 32768, n) * 1.0,
            10.0 ** rng.integers(-13, 22, n),
            rng.normal(size=n) * 1e25,
            np.round(rng.normal(size=n), 3) / 2 ** 20,                     # short decimals
            rng.uniform(-1e-6, 1e-6, n),
            rng.integers(-2 ** 24, 2 ** 24, n) * 2.0 ** -14,  # exact decimals: ties of %.9g
            rng.integers(0, 2 ** 30, n) * 2.0 ** -7]           # ties of %.6f
    v = np.stack(cols, axis=1)
    for bad in (np.nan, np.inf, -np.inf, -0.0, 0.0, 1234567885.0, 0.5, 2.5e-7, 1e-5, 99999999.95,
                1e300, -3e-200):
        v[rng.integers(0, n, 30), rng.integers(0, v.shape[1], 30)] = bad
    return v


def test_rows_equal_python_formatting(monkeypatch):
    v = awkward(5000)
    slow = []
    monkeypatch.setattr(cf, "format_rows_reference",
                        lambda *a: slow.append(1) or cf.__dict__["_reference"](*a))
    kinds = [cf.FIXED6] + [cf.GENERAL9] * 6 + [cf.FIXED6, cf.GENERAL9, cf.FIXED6]
    for blank in (True, False):
        for s in range(0, len(v), 700):
            block = v[s:s + 700]
            assert bytes(cf.format_rows(block, kinds, blank)) == cf._reference(block, kinds, blank)
    assert len(slow) < 300  # only rows with NaN (written as nan) or far from 1 (1e-14, 1e30) leave the kernel


def test_plain_writer_equals_python_formatting():
    """format_rows_plain (one % per run of rows; short CSVs) against the per-value reference,
    rows with values to leave empty (NaN, ±inf) included, first, last and adjacent."""
    v = awkward(3000, seed=5)
    v[0, 3] = v[1, 2] = v[-1, 5] = np.nan
    kinds = [cf.FIXED6] + [cf.GENERAL9] * 6 + [cf.FIXED6, cf.GENERAL9, cf.FIXED6]
    for blank in (True, False):
        for block in (v, v[:1], v[1:2], v[5:5], v[2:900]):
            assert cf.format_rows_plain(block, kinds, blank) == cf._reference(block, kinds, blank)


@pytest.mark.parametrize("plain_rows", [0, 10**9])  # the kernel's writer, and the plain one
def test_imu_csv_byte_identical_to_reference_writer(tmp_path, monkeypatch, plain_rows):
    monkeypatch.setattr(cf, "PLAIN_ROWS", plain_rows)
    v = awkward(4000, seed=2)
    temp = 25 + np.cumsum(np.full(4000, 1e-3))
    temp[::97] = np.nan
    data = ImuData(t=np.arange(4000) / 1000.0, accel=v[:, 1:4], gyro=v[:, 4:7], temp=temp,
                   rate_hz=1000.0, source="test", name="x")
    write_imu_csv(tmp_path / "fast.csv", data)
    cols = {"t": data.t, "ax": v[:, 1], "ay": v[:, 2], "az": v[:, 3], "gx": v[:, 4],
            "gy": v[:, 5], "gz": v[:, 6], "temp": temp}
    _write_reference(tmp_path / "ref.csv", cols)
    fast = (tmp_path / "fast.csv").read_bytes()
    assert fast == (tmp_path / "ref.csv").read_bytes()
    assert b",,"in fast or b",\n" in fast  # NaN written empty, as the contract says
    del cols["temp"]
    _write(tmp_path / "f2.csv", cols)
    _write_reference(tmp_path / "r2.csv", cols)
    assert (tmp_path / "f2.csv").read_bytes() == (tmp_path / "r2.csv").read_bytes()


@pytest.mark.parametrize("plain_rows", [0, 10**9])
def test_report_table_byte_identical_to_pandas_writer(tmp_path, monkeypatch, plain_rows):
    import pandas as pd

    monkeypatch.setattr(cf, "PLAIN_ROWS", plain_rows)

    v = awkward(3000, seed=3)
    cols = {"t": v[:, 0], **{f"c{i}": v[:, i] for i in range(1, v.shape[1])}}
    cf.write_columns(tmp_path / "fast.csv", cols, blank=False)
    pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", x) for k, x in cols.items()}
                 ).to_csv(tmp_path / "ref.csv", index=False)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()


def test_blocks_and_empty(tmp_path, monkeypatch):
    monkeypatch.setattr(cf, "BLOCK_ROWS", 7)
    monkeypatch.setattr(cf, "PLAIN_ROWS", 0)
    v = awkward(100, seed=4)
    cols = {"t": v[:, 0], "a": v[:, 1], "b": v[:, 2]}
    cf.write_columns(tmp_path / "a.csv", cols)
    _write_reference(tmp_path / "b.csv", cols)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    cf.write_columns(tmp_path / "e.csv", {"t": np.zeros(0), "a": np.zeros(0)})
    assert (tmp_path / "e.csv").read_text() == "t,a\n"


@pytest.mark.parametrize("plain_rows", [0, 10**9])
@pytest.mark.parametrize("name", ["static", "flight", "multi_position"])
def test_session_csv_from_counts_equals_imu_csv(tmp_path, monkeypatch, plain_rows, name):
    """export's writer (the raw counts converted a block at a time) gives write_imu_csv's bytes
    of from_session's data, with blocks that cut the session several times."""
    from pathlib import Path

    from imucal.io.imu_csv import write_session_csv
    from imucal.io.imu_data import from_session
    from imucal.session.reader import read_session

    monkeypatch.setattr(cf, "PLAIN_ROWS", plain_rows)
    monkeypatch.setattr(cf, "BLOCK_ROWS", 4099)
    s = read_session(Path(__file__).resolve().parents[1] / "sample_logs" / f"{name}.mcap")
    data = from_session(s)
    write_imu_csv(tmp_path / "a.csv", data)
    write_session_csv(tmp_path / "b.csv", data.t, s.raw, s.config)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    write_imu_csv(tmp_path / "c.csv", type(data)(**{**data.__dict__, "temp": None}))
    write_session_csv(tmp_path / "d.csv", data.t, s.raw, s.config, temp=False)
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "d.csv").read_bytes()
