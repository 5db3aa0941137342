import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imucal.sim.simulator import SimSettings, simulate

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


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
