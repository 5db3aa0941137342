"""A reference whose t is not in seconds is refused (it would score the whole session against
its first milliseconds), and a session's own ground truth that a damaged chunk cut short gets
the coverage warning a reference CSV gets (tester's F9 and F1)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imucal.analysis.fuse import check_reference_time_unit
from imucal.errors import ImucalError
from imucal.io.imu_csv import write_reference_csv
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("refunits") / "flight.mcap"
    simulate(SimSettings(scenario="flight", seed=2, duration_s=30.0)).write(path)
    return path


def fuse_json(*args) -> tuple[int, dict | None, str]:
    r = subprocess.run([sys.executable, "-m", "imucal", "fuse", *map(str, args), "--json"],
                       capture_output=True, text=True, timeout=300)
    return r.returncode, (json.loads(r.stdout) if r.returncode == 0 else None), r.stderr


def test_reference_in_milliseconds_is_refused(flight, tmp_path):
    data = load_imu(flight)
    assert data.truth_q is not None
    ms = tmp_path / "ref_ms.csv"
    write_reference_csv(ms, data.t * 1000.0, data.truth_q)
    code, _, err = fuse_json(flight, "--reference", ms)
    assert code == 2 and "ref_ms.csv" in err and "milliseconds" in err and "Traceback" not in err
    s = tmp_path / "ref_s.csv"
    write_reference_csv(s, data.t, data.truth_q)
    code, out, err = fuse_json(flight, "--reference", s)
    assert code == 0, err
    assert out["inclination_rmse_deg"] < 10.0


def test_a_long_reference_at_its_full_rate_passes(flight):
    data = load_imu(flight)
    # motion capture at 100 Hz for 2 h around a 30 s recording: long, but in seconds
    t_ref = np.arange(-3600.0, 3600.0, 0.01)
    check_reference_time_unit(data, t_ref, "mocap.csv")
    with pytest.raises(ImucalError, match="milliseconds"):
        check_reference_time_unit(data, data.t * 1000.0, "ms.csv")
    with pytest.raises(ImucalError, match="milliseconds"):
        check_reference_time_unit(data, data.t * 1e6, "us.csv")


def test_damaged_session_truth_gets_the_coverage_warning(flight, tmp_path):
    from mcap.reader import make_reader

    with open(flight, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        truth = [c.id for c in summary.channels.values() if c.topic == "/imucal/truth"]
        chunks = [c for c in summary.chunk_indexes if truth[0] in c.message_index_offsets]
    assert chunks
    raw = bytearray(flight.read_bytes())
    # scramble the middle of the first truth chunk's compressed records: the blocks there
    # fail their checks and their messages are lost (the rest of the chunk is salvaged)
    c = chunks[0]
    a, z = c.chunk_start_offset, c.chunk_start_offset + c.chunk_length
    for i in range(a + (z - a) // 4, a + 3 * (z - a) // 4, 97):
        raw[i] ^= 0x5A
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(raw))
    code, out, err = fuse_json(damaged)
    assert code == 0, err
    lost = [w for w in out["warnings"] if "ground truth covers" in w]
    assert lost and "inclination RMSE is over that part only" in lost[0], out["warnings"]
    code, out, err = fuse_json(flight)
    assert code == 0 and not any("covers" in w for w in out["warnings"])
