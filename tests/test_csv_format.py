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


KINDS = [cf.FIXED6] + [cf.GENERAL9] * 6 + [cf.FIXED6, cf.GENERAL9, cf.FIXED6]


def test_rows_equal_python_formatting(monkeypatch):
    """The compiled kernel, value for value against Python's %; only the rows it cannot take
    are the reference's."""
    v = awkward(5000)
    slow = []
    monkeypatch.setattr(cf, "format_rows_reference",
                        lambda *a: slow.append(1) or cf.__dict__["_reference"](*a))
    for blank in (True, False):
        for s in range(0, len(v), 700):
            block = v[s:s + 700]
            assert bytes(cf.format_rows(block, KINDS, blank, compiled=True)) == \
                cf._reference(block, KINDS, blank)
    assert len(slow) < 300  # only rows with NaN (written as nan) or far from 1 (1e-14, 1e30) leave the kernel


@pytest.mark.parametrize("seed", [1, 5, 6])
def test_vectorised_cells_equal_python_formatting(seed):
    """The numpy cells (csv_cells; no numba) against the per-value reference: NaN, ±inf, −0,
    ties, extreme magnitudes, rows of them first, last and adjacent, single and empty blocks."""
    from imucal.io.csv_cells import format_rows_vectorised, value_cells

    v = awkward(3000, seed=seed)
    v[0, 3] = v[1, 2] = v[-1, 5] = np.nan
    for blank in (True, False):
        for block in (v, v[:1], v[1:2], v[5:5], v[2:900], v[:, 2:7], v[:, :1]):
            kinds = KINDS[:block.shape[1]] if block.shape[1] != 5 else [cf.GENERAL9] * 5
            assert format_rows_vectorised(block, kinds, blank) == \
                cf._reference(block, kinds, blank)
    # the rows left to the reference are only those with a magnitude the cells cannot hold
    x = v[:, 2]
    _, bad = value_cells(x, cf.GENERAL9, True)
    a = np.abs(x[np.isfinite(x)])
    assert bad.sum() == ((a != 0) & ((a < 1e-14) | (a > 1e280))).sum() > 0
    # every decimal exponent and digit count of %.9g, either side of each power of ten
    grid = np.concatenate([np.nextafter(10.0 ** np.arange(-13, 30), k) for k in (0, np.inf)])
    grid = np.concatenate([grid, grid * 1.5, -grid, np.round(grid, 3), 10.0 ** np.arange(-13, 30)])
    rows = grid.reshape(-1, 1)
    assert format_rows_vectorised(rows, [cf.GENERAL9], True) == \
        cf._reference(rows, [cf.GENERAL9], True)
    small = rows[np.abs(rows[:, 0]) < 1e9]
    assert format_rows_vectorised(small, [cf.FIXED6], True) == \
        cf._reference(small, [cf.FIXED6], True)


@pytest.mark.parametrize("accel_range", [2, 16])
@pytest.mark.parametrize("gyro_range", [250, 2000])
def test_count_tables_equal_python_formatting(accel_range, gyro_range):
    """export's text of every count (−32768 … 32767) of each sensor, at the loader's own
    values, is Python's %.9g of that value."""
    from imucal.io.csv_cells import count_table
    from imucal.io.imu_data import sample_values
    from imucal.session.model import SensorConfig

    cfg = SensorConfig(accel_range_g=accel_range, gyro_range_dps=gyro_range)
    every = np.repeat(np.arange(-32768, 32768, dtype=np.int16)[:, None], 7, axis=1)
    accel, gyro, temp = sample_values(every, cfg)
    for values, last in ((accel[:, 1], False), (gyro[:, 2], True), (temp, True)):
        tab = count_table(values, last)
        assert not tab.bad.any()
        text = tab.cells.reshape(-1).view(np.uint8)
        ref = cf._reference(values[:, None], [cf.GENERAL9], True)
        assert text[text != 0].tobytes() == (ref if last else ref.replace(b"\n", b","))


@pytest.mark.parametrize("compiled", [True, False])  # the kernel's writer, and numpy's
def test_imu_csv_byte_identical_to_reference_writer(tmp_path, monkeypatch, compiled):
    monkeypatch.setattr(cf, "_kernel_pays", lambda rows: compiled)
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


@pytest.mark.parametrize("compiled", [True, False])
def test_report_table_byte_identical_to_pandas_writer(tmp_path, monkeypatch, compiled):
    import pandas as pd

    monkeypatch.setattr(cf, "_kernel_pays", lambda rows: compiled)

    v = awkward(3000, seed=3)
    cols = {"t": v[:, 0], **{f"c{i}": v[:, i] for i in range(1, v.shape[1])}}
    cf.write_columns(tmp_path / "fast.csv", cols, blank=False)
    pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", x) for k, x in cols.items()}
                 ).to_csv(tmp_path / "ref.csv", index=False)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()


@pytest.mark.parametrize("compiled", [True, False])
def test_blocks_and_empty(tmp_path, monkeypatch, compiled):
    monkeypatch.setattr(cf, "BLOCK_ROWS", 7)
    monkeypatch.setattr(cf, "_kernel_pays", lambda rows: compiled)
    v = awkward(100, seed=4)
    cols = {"t": v[:, 0], "a": v[:, 1], "b": v[:, 2]}
    cf.write_columns(tmp_path / "a.csv", cols)
    _write_reference(tmp_path / "b.csv", cols)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    cf.write_columns(tmp_path / "e.csv", {"t": np.zeros(0), "a": np.zeros(0)})
    assert (tmp_path / "e.csv").read_text() == "t,a\n"


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("name", ["static", "flight", "multi_position"])
def test_session_csv_from_counts_equals_imu_csv(tmp_path, monkeypatch, compiled, name):
    """export's writer (each count's text looked up, a block of rows at a time) gives
    write_imu_csv's bytes of from_session's data (by the kernel, and by numpy), with blocks
    that cut the session several times."""
    from pathlib import Path

    from imucal.io.imu_csv import write_session_csv
    from imucal.io.imu_data import from_session
    from imucal.session.reader import read_session

    monkeypatch.setattr(cf, "_kernel_pays", lambda rows: compiled)
    monkeypatch.setattr(cf, "BLOCK_ROWS", 4099)
    s = read_session(Path(__file__).resolve().parents[1] / "sample_logs" / f"{name}.mcap")
    data = from_session(s)
    write_imu_csv(tmp_path / "a.csv", data)
    write_session_csv(tmp_path / "b.csv", data.t, s.raw, s.config)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    write_imu_csv(tmp_path / "c.csv", type(data)(**{**data.__dict__, "temp": None}))
    write_session_csv(tmp_path / "d.csv", data.t, s.raw, s.config, temp=False)
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "d.csv").read_bytes()
