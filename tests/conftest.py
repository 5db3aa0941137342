import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imucal.sim.simulator import SimSettings, simulate

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def _seed_numba_cache() -> int:
    """Numba's cache of the installed package copied beside the checkout's modules, where the
    checkout has none of a kernel's: the number of kernels copied.

    The README's test command (``pip install '.[test]'`` then ``python -m pytest``) imports the
    checkout's ``imucal``, not the installed copy (``python -m`` puts the working folder first
    on sys.path), so the warm cache the package build wrote beside the installed modules
    (setup.py, imucal/_warmup.py) went unused and the test run compiled every kernel again
    (≈ 65 s of CPU, some of it in both workers). numba keys a cache entry on its source file's
    content (a hash), the function's bytecode, numba's and Python's versions and the CPU, never
    on the file's path, so an entry of the same source is used and any other is ignored and
    compiled as before: what runs is the same either way. Done once, in the process that starts
    the run (under pytest-xdist, before the workers start); a kernel the checkout has an
    index of already is left alone."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return 0
    import importlib.metadata
    import shutil

    import imucal

    here = Path(imucal.__file__).resolve().parent
    try:
        installed = Path(str(importlib.metadata.distribution("imucal-cli").locate_file("imucal")))
    except importlib.metadata.PackageNotFoundError:
        return 0
    if not installed.is_dir() or installed.resolve() == here:
        return 0  # an editable install (or the checkout itself): nothing else to take from
    copied = 0
    for index in sorted(installed.rglob("__pycache__/*.nbi")):
        target = here / index.relative_to(installed)
        if target.exists() or not (target.parent.parent / (index.name.split(".")[0] + ".py")
                                   ).exists():
            continue
        try:
            target.parent.mkdir(exist_ok=True)
            # the compiled files first, the index (which names them) last
            for data in sorted(index.parent.glob(index.name.removesuffix("nbi") + "*.nbc")):
                shutil.copyfile(data, target.parent / data.name)
            shutil.copyfile(index, target)
            copied += 1
        except OSError:  # a read-only checkout: numba compiles, as before
            break
    return copied


_seed_numba_cache()


def _lock(path: Path, how: int):
    """``path`` opened and flock-ed (``how``); closing the file releases the lock."""
    import fcntl

    f = open(path, "a+")
    fcntl.flock(f.fileno(), how)
    return f


HEAVY_FILES_S: dict[str, float] = {
    "test_batch.py": 68,
    "test_attitude.py": 47,
    "test_emulation.py": 45,  # real time (alone): ≈ 45 s of wall, 16 s of CPU
    "test_report.py": 40,
    "test_live.py": 40,  # real time (alone): ≈ 40 s of wall, 33 s of CPU
    "test_calibration.py": 39,
    "test_drift.py": 38,
    "test_gap_attitude.py": 35,
    "test_foreign_outputs.py": 27,
    "test_startup.py": 24,
    "test_fresh_eyes.py": 23,
    "test_log_definitions.py": 22,
    "test_drift_lowpass.py": 22,
    "test_memory.py": 21,
    "test_finite_options.py": 20,
    "test_tempcal_frames.py": 19,
    "test_faults.py": 19,
    "test_integrity.py": 15,
    "test_accel_bias_wander.py": 14,
    "test_plausibility.py": 13,
    "test_tempcal.py": 13,
    "test_logs.py": 12,
    "test_trend.py": 11,
    "test_capture.py": 10,
    "test_store.py": 10,
    "test_faults_blocks.py": 10,
    "test_block_chunks.py": 9,
    "test_drift_white_interval.py": 9,
    "test_drift_gauss_markov.py": 9,
    "test_chunk_damage.py": 8,
}
"""The test files that take longest (≥ 8 s), with their seconds of CPU in one process with warm
numba caches (one run of the whole suite on a busy 2-core machine: 815 s in all; figures for
the order only), and the two files that run in real time by their wall time. A file missing
here, or a figure gone stale, changes only the order in which xdist deals the files."""


def pytest_configure(config):
    """Under pytest-xdist's ``--dist loadfile`` (the README's test command) the files are dealt
    to the workers in the order the workers collected them (not xdist's default, the files with
    the most tests first), which :func:`pytest_collection_modifyitems` makes the longest files
    first: a long file dealt last ran on one worker while the other had nothing left (the
    longest-first order leaves the short files to even the two out at the end)."""
    if getattr(config.option, "dist", "no") in ("loadfile", "loadscope"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(session, config, items):
    """Under pytest-xdist, the files of :data:`HEAVY_FILES_S` first, longest first, then the
    others as xdist would deal them (most tests first, ties in collection order); each file's
    tests in their order (:func:`pytest_configure`). The same order in every worker (xdist
    requires it); a run without xdist keeps pytest's."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    for i, item in enumerate(items):
        name = item.nodeid.split("::")[0]
        counts[name] = counts.get(name, 0) + 1
        first.setdefault(name, i)

    def key(pair: tuple[int, pytest.Item]) -> tuple[float, int, int, int]:
        name = pair[1].nodeid.split("::")[0]
        return (-HEAVY_FILES_S.get(Path(name).name, 0.0), -counts[name], first[name], pair[0])

    items[:] = [item for _, item in sorted(enumerate(items), key=key)]


_HELD = pytest.StashKey[object]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Under pytest-xdist (``-n 2``, the README's test command), a test marked ``alone`` runs
    while no other worker runs anything: those measure real time (a live viewer's latency, an
    emulated UART keeping up, a replay's bounded exit) and were written for a machine that runs
    one test at a time. Every item holds a shared lock on a file of this run for its setup,
    call and teardown; an ``alone`` item holds it exclusively for its call
    (:func:`pytest_runtest_call`), not while its fixtures are made (a firmware build, a
    simulated session), which time nothing. A turnstile lock, taken by every item before the
    shared one, lets a waiting ``alone`` item in before new shared ones. The lock files are in
    the run's own temporary folder (a worker's basetemp is a folder of it), which pytest
    removes with its old runs. Without xdist nothing changes."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    import fcntl

    base = item.config._tmp_path_factory.getbasetemp().parent / "imucal-alone"
    turn = _lock(base.with_suffix(".turn"), fcntl.LOCK_EX)
    try:
        held = _lock(base.with_suffix(".lock"), fcntl.LOCK_SH)
    finally:
        turn.close()
    item.stash[_HELD] = held
    try:
        yield
    finally:
        del item.stash[_HELD]
        held.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    """An ``alone`` item's call, under pytest-xdist: its shared lock given up, the turnstile
    taken (no new item of another worker starts), then the lock exclusively (the other
    worker's item running has ended); shared again for the teardown. The shared lock is given
    up before the turnstile is waited for, so that two ``alone`` items never wait on each
    other."""
    held = item.stash.get(_HELD, None)
    if held is None or item.get_closest_marker("alone") is None:
        yield
        return
    import fcntl

    base = item.config._tmp_path_factory.getbasetemp().parent / "imucal-alone"
    fcntl.flock(held.fileno(), fcntl.LOCK_UN)
    turn = _lock(base.with_suffix(".turn"), fcntl.LOCK_EX)
    try:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(held.fileno(), fcntl.LOCK_SH)
    finally:
        turn.close()


@pytest.fixture(scope="session")
def sim_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("sim")


def make_session(directory: Path, name: str, **kw) -> Path:
    path = directory / f"{name}.mcap"
    if not path.exists():
        simulate(SimSettings(**kw)).write(path)
    return path


@pytest.fixture(scope="session")
def flight_session(sim_dir) -> Path:
    return make_session(sim_dir, "flight", scenario="flight", seed=7, duration_s=30.0)


@pytest.fixture(scope="session")
def multi_session(sim_dir) -> Path:
    return make_session(sim_dir, "multi", scenario="multi-position", seed=3, poses=14,
                        samples_per_pose=300)


@pytest.fixture(scope="session")
def gappy_session(sim_dir) -> Path:
    return make_session(sim_dir, "gappy", scenario="static", seed=5, duration_s=60.0, gaps=4)


def run_cli(*args: str, check: bool = True, stdin: str | None = None) -> subprocess.CompletedProcess:
    """Run the installed entry point the way a user does (fresh process)."""
    env = dict(os.environ)
    env.pop("IMUCAL_DEBUG", None)
    proc = subprocess.run([sys.executable, "-m", "imucal", *map(str, args)], capture_output=True,
                          text=True, env=env, input=stdin, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"imucal {' '.join(map(str, args))} failed ({proc.returncode}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


def run_here(*args: str, check: bool = True, stdin: str | None = None) -> subprocess.CompletedProcess:
    """``run_cli`` without the fresh interpreter: `imucal ARGS` through the real error boundary
    (``imucal.cli.main``) in this process, its exit code, stdout and stderr returned as
    ``run_cli`` returns them. Each subprocess pays ≈ 0.5–1 s of interpreter and library start-up;
    use this wherever the fresh process itself is not what a test checks (start-up, imports,
    signals, Ctrl-C, resource limits, the environment read at import keep ``run_cli``).

    As strict as a subprocess about what reaches the user: Python's sys.stdout/stderr and the
    file descriptors 1 and 2 (what C code writes) are both captured; stdin is empty (CI has
    none); IMUCAL_DEBUG is unset; warnings start from Python's default filters with nothing
    shown yet, as in a new process, and the boundary's warning hook is undone afterwards.
    COLUMNS, which Rich reads when a process creates the commands' consoles, sets their width
    for the run as it would in a new process (a test's monkeypatch.setenv("COLUMNS", ...))."""
    import contextlib
    import io
    import tempfile
    import warnings

    from imucal.cli import main
    from imucal.commands import common

    columns = os.environ.get("COLUMNS", "")
    consoles = [(c, c._width) for c in (common.console, common.err_console)]
    for c, _ in consoles:
        c._width = int(columns) if columns.isdigit() else None

    argv, environ_debug = sys.argv, os.environ.pop("IMUCAL_DEBUG", None)
    streams = {name: io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="backslashreplace",
                                      write_through=True) for name in ("stdout", "stderr")}
    fd_files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    sys.stdout.flush()
    sys.stderr.flush()
    saved_fds = [os.dup(1), os.dup(2)]
    code = 0
    try:
        os.dup2(fd_files[0].fileno(), 1)
        os.dup2(fd_files[1].fileno(), 2)
        sys.argv = ["imucal", *map(str, args)]
        with contextlib.ExitStack() as stack:
            stack.enter_context(warnings.catch_warnings())
            warnings.resetwarnings()
            for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning,
                             ResourceWarning):
                warnings.simplefilter("ignore", category)
            stack.enter_context(contextlib.redirect_stdout(streams["stdout"]))
            stack.enter_context(contextlib.redirect_stderr(streams["stderr"]))
            old_stdin = sys.stdin
            sys.stdin = io.TextIOWrapper(io.BytesIO((stdin or "").encode()), encoding="utf-8")
            stack.callback(setattr, sys, "stdin", old_stdin)
            try:
                main()
            except SystemExit as exc:
                if exc.code is None or isinstance(exc.code, int):
                    code = exc.code or 0
                else:  # sys.exit("text"): Python prints it and exits 1
                    print(exc.code, file=sys.stderr)
                    code = 1
    finally:
        sys.argv = argv
        for c, width in consoles:
            c._width = width
        if environ_debug is not None:
            os.environ["IMUCAL_DEBUG"] = environ_debug
        os.dup2(saved_fds[0], 1)
        os.dup2(saved_fds[1], 2)
        for fd in saved_fds:
            os.close(fd)
    texts = []
    for stream, raw in zip(streams.values(), fd_files, strict=True):
        raw.seek(0)
        text = stream.buffer.getvalue().decode("utf-8", "backslashreplace") + \
            raw.read().decode("utf-8", "backslashreplace")
        raw.close()
        texts.append(text.replace("\r\n", "\n").replace("\r", "\n"))  # as text=True reads
    proc = subprocess.CompletedProcess(["imucal", *map(str, args)], code, texts[0], texts[1])
    if check and proc.returncode != 0:
        raise AssertionError(f"imucal {' '.join(map(str, args))} failed ({proc.returncode}):\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


def run_in_process(capsys, *args) -> tuple[int, str, str]:
    """`imucal ARGS` in this process through the real error boundary (fast: no interpreter
    start-up): (exit code, stdout, stderr)."""
    from imucal.cli import main

    old = sys.argv
    sys.argv = ["imucal", *map(str, args)]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    return code, out, err



def static_csv_rows(tmp_path_factory, n: int):
    """The first ``n`` rows of sample_logs/static.mcap exported as the SI CSV (a numpy array)
    and its header line: the still recording that CSV tests damage row by row."""
    import numpy as np

    path = tmp_path_factory.mktemp("static_csv") / "static.csv"
    run_here("export", ROOT / "sample_logs" / "static.mcap", "-o", path)
    header = path.read_text().split("\n", 1)[0]
    return np.loadtxt(path, delimiter=",", skiprows=1)[:n], header

def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode != 0, proc.stdout
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n.lower() in lines[0].lower(), lines[0]


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit quaternions, degrees."""
    d = np.abs(np.sum(a * b, axis=-1)).clip(0, 1)
    return np.degrees(2 * np.arccos(d))


def yaw_drift_deg(q: np.ndarray, q_true: np.ndarray) -> float:
    """The largest heading error against the truth over the recording, from its start's, deg
    (the yaw of q ⊗ q_true*, unwrapped)."""
    from imucal.algo import quaternion as quat

    _, _, y = quat.to_euler(quat.multiply(q, quat.conjugate(q_true)))
    y = np.degrees(np.unwrap(y))
    return float(np.abs(y - y[0]).max())


@contextlib.contextmanager
def writer_before_checksums():
    """imucal's session writer as it was before the metadata checksums and the data-section CRC
    (finding T15): no ``metadata_crc32`` key, no ``metadata-crc32`` in the header, a data-end
    CRC of 0 (and no ``imucal.counter`` record, which came later still). Its sessions are what
    older imucal wrote: through it the sample logs' README commands give, byte for byte, the
    sample logs shipped before (checked when they were regenerated), so the reader's handling
    of such sessions stays tested."""
    from imucal.session import integrity
    from imucal.session import records as mr
    from imucal.session.writer import SessionWriter

    saved = integrity.seal, mr.header, mr.data_end, SessionWriter._write_first_counter
    header, data_end = mr.header, mr.data_end
    integrity.seal = lambda name, values: dict(values)
    mr.header = lambda profile, library: header(profile, library.split(";")[0])
    mr.data_end = lambda crc=0: data_end(0)
    SessionWriter._write_first_counter = lambda self, counter: None  # no imucal.counter yet
    try:
        yield
    finally:
        (integrity.seal, mr.header, mr.data_end, SessionWriter._write_first_counter) = saved


def close_nested(x: object, y: object) -> bool:
    """Equal structure and strings, floats equal to 1e-12 relative: the simulator's truth as
    another numpy release rounds it (1 ulp apart), where the counts are equal bit for bit."""
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(close_nested(x[k], y[k]) for k in x)
    if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
        return len(x) == len(y) and all(close_nested(p, q) for p, q in zip(x, y, strict=True))
    if isinstance(x, float) or isinstance(y, float):
        return isinstance(x, (int, float)) and isinstance(y, (int, float)) and bool(
            np.isclose(x, y, rtol=1e-12, atol=1e-15))
    return x == y



@pytest.fixture(scope="session")
def old_sample_log(tmp_path_factory):
    """``old_sample_log("flight.mcap")``: that sample log as imucal wrote it before the
    checksums (:func:`writer_before_checksums`), made once per test run by the README's command."""
    import shlex

    folder = tmp_path_factory.mktemp("old_sample_logs")
    commands = {}
    for line in (ROOT / "sample_logs" / "README.md").read_text().splitlines():
        if line.startswith("imucal simulate"):
            args = shlex.split(line)[1:]
            commands[Path(args[args.index("-o") + 1]).name] = args

    def make(name: str) -> Path:
        path = folder / name
        if not path.exists():
            args = list(commands[name])
            args[args.index("-o") + 1] = str(path)
            with writer_before_checksums():
                run_here(*args)
        return path

    return make


def broad_trial(path: str) -> tuple:
    """A BROAD trial (../shared/data/README.md) as ImuData, with its .mat dict (opt_quat,
    movement …)."""
    import scipy.io as sio

    from imucal.io.imu_data import ImuData

    m = sio.loadmat(path)
    fs = float(m["sampling_rate"].item())
    n = len(m["imu_acc"])
    return ImuData(t=np.arange(n) / fs, accel=m["imu_acc"], gyro=m["imu_gyr"], temp=None,
                   rate_hz=fs, source="broad", name=path), m


def broad_longest_rest(path):
    """A BROAD trial's longest rest (the samples its ``movement`` marks still) as ImuData,
    its time from 0 at the trial's rate."""
    from dataclasses import replace

    data, m = broad_trial(str(path))
    rest = ~m["movement"].ravel().astype(bool)
    edges = np.flatnonzero(np.diff(np.r_[0, rest.astype(int), 0]))
    s, e = max(zip(edges[::2], edges[1::2], strict=True), key=lambda r: r[1] - r[0])
    return replace(data, t=data.t[: e - s], accel=np.ascontiguousarray(data.accel[s:e]),
                   gyro=np.ascontiguousarray(data.gyro[s:e]), name=Path(path).stem)
