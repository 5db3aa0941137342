"""Start-up (issue 19 item 3): what a short command loads, and that the light paths it takes
give the results of the compiled ones."""

import json
import os
import subprocess
import sys

import numpy as np
from conftest import ROOT

FLIGHT = ROOT / "sample_logs" / "flight.mcap"

_FUSE = """
import sys, numpy as np
from imucal import api
from imucal.analysis.fuse_settings import AccelFuse, ComplementaryFuse, GyroFuse
d = api.load(sys.argv[1])
out = {}
for name, s in [("complementary", ComplementaryFuse()), ("strapdown", GyroFuse()),
                ("euler", GyroFuse(kinematics="euler")), ("accel", AccelFuse())]:
    r = api.fuse(d, s)
    out[name] = r.q
    out[name + "_notes"] = np.array(r.notes)
np.savez(sys.argv[2], **out)
print("numba" in sys.modules)
"""


def _fuse_in_a_fresh_process(path, out, **env) -> bool:
    proc = subprocess.run([sys.executable, "-c", _FUSE, str(path), str(out)], capture_output=True,
                          text=True, timeout=600, check=True, env={**os.environ, **env})
    return json.loads(proc.stdout.strip().splitlines()[-1].lower())


def test_short_recordings_fuse_as_plain_python_with_the_compiled_results(tmp_path):
    """The accelerometer, gyro and complementary methods on a short log: no numba loaded, and
    every quaternion equal to the bit to the compiled kernels' (IMUCAL_JIT=always)."""
    assert not _fuse_in_a_fresh_process(FLIGHT, tmp_path / "plain.npz")
    assert _fuse_in_a_fresh_process(FLIGHT, tmp_path / "jit.npz", IMUCAL_JIT="always")
    plain, jit = np.load(tmp_path / "plain.npz"), np.load(tmp_path / "jit.npz")
    assert set(plain.files) == set(jit.files)
    for name in plain.files:
        assert np.array_equal(plain[name], jit[name]), name
    assert len(plain["complementary"]) == 5999 and "pre-flight" in str(plain["complementary_notes"])
