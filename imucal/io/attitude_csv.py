"""The attitude CSV (docs/conventions.md §3): t, roll_deg, pitch_deg, yaw_deg, qw, qx, qy, qz."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from imucal.algo import quaternion as quat

COLUMNS = ("t", "roll_deg", "pitch_deg", "yaw_deg", "qw", "qx", "qy", "qz")


def write_attitude_csv(path: str | Path, t: np.ndarray, q: np.ndarray) -> None:
    r, p, y = quat.to_euler(q)
    cols = {"t": t, "roll_deg": np.degrees(r), "pitch_deg": np.degrees(p),
            "yaw_deg": np.degrees(y), "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}
    out = pd.DataFrame({k: np.char.mod("%.6f" if k == "t" else "%.9g", v)
                        for k, v in cols.items()})
    out.to_csv(path, index=False)
