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


_CALIBRATE = """
import json, sys
from imucal import api
out = {}
for path in sys.argv[1:-1]:
    r = api.calibrate(api.load(path)).to_json()
    r.pop("created", None)
    out[path] = r
json.dump(out, open(sys.argv[-1], "w"))
print("numba" in sys.modules)
"""


def _flat(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flat(v, f"{prefix}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _flat(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def test_sample_logs_calibrate_without_numba_to_the_compiled_results(tmp_path):
    """calibrate of the six- and multi-position sample logs loads no numba; every value equals
    the compiled path's except the gyro fit's, which integrates the moves by the vectorised
    twin (products grouped otherwise): those agree to 1e-9, under 1e-5 of their 1σ."""
    logs = [str(ROOT / "sample_logs" / f"{n}_position.mcap") for n in ("six", "multi")]
    runs = {}
    for name, env in (("plain", {}), ("jit", {"IMUCAL_JIT": "always"})):
        proc = subprocess.run([sys.executable, "-c", _CALIBRATE, *logs, str(tmp_path / name)],
                              capture_output=True, text=True, timeout=600, check=True,
                              env={**os.environ, **env})
        runs[name] = json.loads((tmp_path / name).read_text()), proc.stdout.split()[-1]
    assert runs["plain"][1] == "False" and runs["jit"][1] == "True"
    differ = 0
    for path in logs:
        plain, jit = dict(_flat(runs["plain"][0][path])), dict(_flat(runs["jit"][0][path]))
        assert plain.keys() == jit.keys()
        for key, value in jit.items():
            if plain[key] == value:
                continue
            differ += 1
            assert key.startswith((".gyro.matrix", ".gyro.scale", ".gyro.rotation_residual")), key
            assert abs(plain[key] - value) <= 1e-9 * max(abs(value), 1.0), (key, plain[key], value)
    assert differ > 0  # the multi-position log's gyro fit did run the twin
