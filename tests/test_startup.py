"""Start-up (issue 19 item 3): what a short command loads, and that the light paths it takes
give the results of the compiled ones."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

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
print("scipy.special" in sys.modules, "numba" in sys.modules)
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
    """calibrate of the six- and multi-position sample logs loads no numba, nor scipy.special
    (0.3 s for the g-sensitivity F test's p-value: algo/f_distribution); every value equals
    the compiled path's except the gyro fit's, which integrates the moves by the vectorised
    twin (products grouped otherwise): those agree to 1e-9, under 1e-5 of their 1σ."""
    logs = [str(ROOT / "sample_logs" / f"{n}_position.mcap") for n in ("six", "multi")]
    runs = {}
    for name, env in (("plain", {}), ("jit", {"IMUCAL_JIT": "always"})):
        proc = subprocess.run([sys.executable, "-c", _CALIBRATE, *logs, str(tmp_path / name)],
                              capture_output=True, text=True, timeout=600, check=True,
                              env={**os.environ, **env})
        special, numba = proc.stdout.split()[-2:]
        runs[name] = json.loads((tmp_path / name).read_text()), numba, special
    assert runs["plain"][1] == "False" and runs["jit"][1] == "True"
    assert runs["plain"][2] == runs["jit"][2] == "False"  # no scipy.special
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


def test_values_typer_leaves_as_they_are_skip_pydantic_with_typers_results():
    """imucal/cli.py light_value: for every parameter of every command, its default (and, for
    paths, strings) coerced without pydantic equals Typer's own coercion, type included; a
    short command then never imports pydantic, and a user's number still goes through Typer's
    coercion (and its messages)."""
    import typer

    from imucal.cli import _NOT_LIGHT, app, light_value

    ctx_class = typer.main.get_command(app).context_class

    def commands(group):
        for cmd in group.commands.values():
            yield from (commands(cmd) if hasattr(cmd, "commands") else [cmd])

    checked = paths = 0
    for cmd in commands(typer.main.get_command(app)):
        ctx = ctx_class(cmd)
        for p in cmd.params:
            if not hasattr(p, "type_descriptor"):
                continue
            values = [p.get_default(ctx)]
            if p.type_descriptor.annotation is Path:
                values += ["sample_logs/flight.mcap", "", "-", "no/such/dir/x.csv"]
            for value in values:
                light = light_value(p, value, ctx)
                if light is _NOT_LIGHT:
                    continue
                ref = p.get_runtime_param().coerce(value, param=p, ctx=ctx)
                assert light == ref and type(light) is type(ref), (cmd.name, p.name, value)
                checked += 1
                paths += isinstance(value, str) and p.type_descriptor.annotation is Path
    assert checked > 100 and paths > 20, (checked, paths)
    code = ("import sys\nfrom imucal.cli import main\nsys.argv = ['imucal', *sys.argv[1:]]\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('pydantic' in sys.modules, file=sys.stderr)")
    for args, loads in ((["info", str(FLIGHT), "--json"], "False"),
                        (["fuse", str(FLIGHT), "--json"], "False"),
                        # a number given (its default: a session refuses another range)
                        (["info", str(FLIGHT), "--accel-range", "2", "--json"], "True")):
        proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                              text=True, timeout=300, check=True)
        assert json.loads(proc.stdout)["samples"] > 0
        assert proc.stderr.strip().splitlines()[-1] == loads, args


def test_short_attitude_csv_without_numba(tmp_path):
    """fuse -o of a short log writes its CSV by the plain formatter (csv_format.PLAIN_ROWS):
    no numba loaded; the bytes are the kernel's (tests/test_csv_format.py runs both)."""
    code = ("import sys\nfrom imucal.cli import main\nsys.argv = ['imucal', *sys.argv[1:]]\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('numba' in sys.modules, file=sys.stderr)")
    out = tmp_path / "att.csv"
    proc = subprocess.run([sys.executable, "-c", code, "fuse", str(FLIGHT), "-o", str(out)],
                          capture_output=True, text=True, timeout=300, check=True)
    assert proc.stderr.strip().splitlines()[-1] == "False"
    assert out.read_text().splitlines()[0] == "t,roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz"
    assert len(out.read_text().splitlines()) == 6000


def test_export_without_numba(tmp_path):
    """export of a session (each count's text looked up) and of a contract CSV (the vectorised
    cells) never loads numba (issue 19 items 1 and 3); the bytes are the kernel's
    (tests/test_csv_format.py holds both to Python's %)."""
    code = ("import sys\nfrom imucal.cli import main\nsys.argv = ['imucal', *sys.argv[1:]]\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'llvmlite', 'scipy', 'pandas') if m in "
            "sys.modules), file=sys.stderr)")
    first = tmp_path / "a.csv"
    for src, out, loads in ((FLIGHT, first, "[]"), (first, tmp_path / "b.csv", "['pandas']")):
        proc = subprocess.run([sys.executable, "-c", code, "export", str(src), "-o", str(out)],
                              capture_output=True, text=True, timeout=300, check=True)
        assert proc.stderr.strip().splitlines()[-1] == loads, proc.stderr  # (pandas reads a CSV)
        assert out.read_text().splitlines()[0] == "t,ax,ay,az,gx,gy,gz,temp"
    assert (tmp_path / "b.csv").read_bytes() == first.read_bytes()  # the CSV read back


@pytest.mark.parametrize("kind", ["still", "moving"])
def test_report_csv_without_numba_or_scipy(tmp_path, sim_dir, kind):
    """report -o x.csv of a still recording (its still detection and the calibration decision
    by numpy, analysis/fuse.quasi_static) loads neither numba, llvmlite nor scipy (issue 19
    item 1: ≈ 170 MB and ≈ 1 s of imports); its bytes are those of the compiled path's
    (IMUCAL_JIT=always loads numba before the detection). So does that of a recording that
    moves, longer than fuse's plain rows (the calibration analyse tries, the attitude's rest
    detection and recursion by their plain twins: report_table.table_blocks)."""
    from conftest import make_session

    if kind == "moving":
        flight = make_session(sim_dir, "flight_1khz", scenario="flight", seed=3,
                              rate_hz=1000.0, duration_s=30.0)
        outs = []
        for env, loads in (({}, "[]"), ({"IMUCAL_JIT": "always"}, None)):
            out = tmp_path / f"m{len(outs)}.csv"
            proc = subprocess.run([sys.executable, "-c", _IMPORTS_AFTER, "report", str(flight),
                                   "-o", str(out)], capture_output=True, text=True,
                                  timeout=300, check=True, env={**os.environ, **env})
            last = proc.stderr.strip().splitlines()[-1]
            assert last == loads if loads else "'numba'" in last, proc.stderr
            outs.append(out.read_bytes())
        assert outs[0] == outs[1] and outs[0].startswith(b"t,ax,ay,az,gx,gy,gz,temp,roll_deg")
        assert len(outs[0].splitlines()) > 20_001  # beyond fuse's PLAIN_ROWS
        return
    code = ("import sys, os\nif os.environ.get('IMUCAL_JIT'):\n    import numba\n"
            "from imucal.cli import main\nsys.argv = ['imucal', *sys.argv[1:]]\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'llvmlite', 'scipy', 'pandas') if m in "
            "sys.modules), file=sys.stderr)")
    still = ROOT / "sample_logs" / "static.mcap"
    outs = []
    for env, loads in (({}, "[]"), ({"IMUCAL_JIT": "always"}, "['llvmlite', 'numba', 'scipy']")):
        out = tmp_path / f"r{len(outs)}.csv"
        proc = subprocess.run([sys.executable, "-c", code, "report", str(still), "-o", str(out)],
                              capture_output=True, text=True, timeout=300, check=True,
                              env={**os.environ, **env})
        assert proc.stderr.strip().splitlines()[-1] == loads, proc.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] and outs[0].startswith(b"t,ax,ay,az,gx,gy,gz")


_IMPORTS_AFTER = ("import sys, os\nif os.environ.get('IMUCAL_JIT'):\n    import numba\n"
                  "from imucal.cli import main\nsys.argv = ['imucal', *sys.argv[1:]]\n"
                  "try:\n    main()\nexcept SystemExit:\n    pass\n"
                  "print(sorted(m for m in ('numba', 'llvmlite', 'scipy', 'pandas') if m in "
                  "sys.modules), file=sys.stderr)")
"""A command run, then the heavy modules it loaded printed on stderr."""


_MODULES_AFTER = ("import sys, json\nfrom imucal.cli import main\nmodule = sys.argv[-1]\n"
                  "sys.argv = ['imucal', *sys.argv[1:-1]]\ntry:\n    main()\n"
                  "except SystemExit:\n    pass\n"
                  "print(json.dumps(module in sys.modules), file=sys.stderr)")
"""A command run (the arguments but the last), then whether the module the last names is
loaded, on stderr."""


@pytest.mark.parametrize("args", [
    ["info", "{ulog}"], ["info", str(FLIGHT)], ["fuse", str(FLIGHT)], ["fuse", "{ulog}"],
    ["calibrate", str(ROOT / "sample_logs" / "multi_position.mcap"), "-o", "{tmp}/c.json"]])
def test_short_commands_leave_numpy_ma_unloaded(tmp_path, args):
    """info, fuse and calibrate of the sample logs never import numpy.ma (≈ 14 ms CPU of a
    0.4 s info): np.median and np.unique import it at their first call, so these commands take
    medians with imucal.algo.median (np.median's values to the bit, tests/test_median.py)."""
    ulog = SHARED_DATA / "flight_logs" / "sample_log_small.ulg"
    if "{ulog}" in args and not ulog.exists():
        pytest.skip("../shared/data not present")
    argv = [a.format(ulog=ulog, tmp=tmp_path) for a in args]
    proc = subprocess.run([sys.executable, "-c", _MODULES_AFTER, *argv, "numpy.ma"],
                          capture_output=True, text=True, timeout=300, check=True)
    assert proc.stderr.strip().splitlines()[-1] == "false", proc.stderr


@pytest.mark.parametrize("args", [
    ["info", str(FLIGHT)], ["fuse", str(FLIGHT)],
    ["calibrate", str(ROOT / "sample_logs" / "multi_position.mcap"), "-o", "{tmp}/c.json"]])
def test_commands_on_a_session_leave_the_mcap_library_unloaded(tmp_path, args):
    """Telling an imucal session from a ROS 2 bag's .mcap reads its summary's channels with
    imucal's own record parser (logs/rosbag.mcap_imu_topics), not the mcap library (≈ 25 ms
    of its import and summary parse): a command on a session never imports it."""
    argv = [a.format(tmp=tmp_path) for a in args]
    proc = subprocess.run([sys.executable, "-c", _MODULES_AFTER, *argv, "mcap"],
                          capture_output=True, text=True, timeout=300, check=True)
    assert proc.stderr.strip().splitlines()[-1] == "false", proc.stderr


_WARMUP_COVERAGE = """
import importlib, json, sys
from pathlib import Path
import imucal._numba as nb
root = Path(sys.argv[1])
every = []
for path in sorted(root.rglob("*.py")):
    if "@njit" in path.read_text():
        mod = importlib.import_module(".".join(path.relative_to(root.parent).with_suffix("").parts))
        every += [v.py_func.__module__ + "." + v.py_func.__name__ for v in vars(mod).values()
                  if isinstance(v, nb.LazyKernel)]
nb._compile = lambda f, args, kwargs: f  # record the compiles, run the kernels as Python
compiled = []
orig = nb.LazyKernel.compiled
def compiled_(self):
    compiled.append(self.py_func.__module__ + "." + self.py_func.__name__)
    return orig(self)
nb.LazyKernel.compiled = compiled_
from imucal import _warmup
_warmup.compile_kernels(n=600)
print(json.dumps([sorted(set(every)), sorted(set(compiled))]))
"""


def test_the_warm_up_compiles_every_kernel(tmp_path):
    """imucal._warmup (which the package build runs, setup.py) reaches every compiled kernel of
    the package, so that a kernel added later is not left out of the installed cache (which
    argument types it compiles them for, bench/bench_startup.py checks: the demo's first run
    after an install compiles nothing). The kernels run as Python here, nothing is compiled."""
    proc = subprocess.run([sys.executable, "-c", _WARMUP_COVERAGE, str(ROOT / "imucal")],
                          capture_output=True, text=True, timeout=600, check=True)
    every, compiled = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(every) > 30
    assert sorted(set(every) - set(compiled)) == []
