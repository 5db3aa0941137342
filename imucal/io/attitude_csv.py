"""The attitude CSV (docs/conventions.md §3.5): t, roll_deg, pitch_deg, yaw_deg, qw, qx, qy, qz —
written by ``imucal fuse -o``, read by ``imucal report --attitude``. This module owns the format,
both ways."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imucal.algo import quaternion as quat
from imucal.io.imu_csv import read_reference_csv

COLUMNS = ("t", "roll_deg", "pitch_deg", "yaw_deg", "qw", "qx", "qy", "qz")


def write_attitude_csv(path: str | Path, t: np.ndarray, q: np.ndarray) -> None:
    """Write the attitude at times ``t`` (s); the Euler columns (deg, ZYX) are derived from q.
    t as %.6f, the rest as %.9g (NaN as nan), by the block formatter a block of rows at a time,
    the Euler angles too (memory: one block, issue 19 item 5); :func:`write_attitude_csv_reference`
    is the plain version it must equal byte for byte."""
    from imucal.io.csv_format import write_blocks

    def fill(s: int, e: int, block: np.ndarray) -> None:
        block[:, 0] = t[s:e]
        for j, a in enumerate(quat.to_euler(q[s:e])):
            block[:, 1 + j] = np.degrees(a)
        block[:, 4:8] = q[s:e]

    write_blocks(path, COLUMNS, len(t), fill, blank=False)


def write_attitude_csv_reference(path: str | Path, t: np.ndarray, q: np.ndarray) -> None:
    """The plain writer: every value by ``np.char.mod``, the table by pandas."""
    import pandas as pd

    r, p, y = quat.to_euler(q)
    cols = {"t": t, "roll_deg": np.degrees(r), "pitch_deg": np.degrees(p),
            "yaw_deg": np.degrees(y), "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}
    out = pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", v)
                        for k, v in cols.items()})
    out.to_csv(path, index=False)


def read_attitude_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """t (s) and q (N×4, unit, scalar first) of an attitude CSV. The quaternion is the data;
    the Euler columns are derived from it and not read (any other columns are ignored)."""
    return read_reference_csv(path, what="attitude")
