"""Batch tasks keep glibc's large-allocation thresholds on Dask workers (imucal/batch/malloc.py).

Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which made every task ~2× slower
than in a plain process (issue 17). Not timed: the kernel's page-fault counter shows the cause
(a fresh mmap per large temporary), and the workers report their own environment and state.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from imucal.batch.malloc import dynamic_threshold_disabled, is_glibc

ROOT = Path(__file__).resolve().parents[1]

glibc_only = pytest.mark.skipif(not is_glibc(), reason="glibc's malloc only")

_FAULTS = """
import resource, sys
import numpy as np
from imucal.batch.malloc import restore_malloc
state = restore_malloc() if sys.argv[1] == "restore" else "-"
np.ones(1)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):
    a = np.ones(131072)  # 1 MiB, freed again at once: a session-sized numpy temporary
    del a
print(state, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""

PAGES_PER_MIB = 1024 * 1024 // os.sysconf("SC_PAGE_SIZE")


def _faults(restore: bool, env: dict[str, str]) -> tuple[str, int]:
    base = {k: v for k, v in os.environ.items()
            if k not in ("MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")}
    r = subprocess.run([sys.executable, "-c", _FAULTS, "restore" if restore else "no"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env=dict(base, PYTHONPATH=str(ROOT), **env))
    assert r.returncode == 0, r.stderr
    state, faults = r.stdout.split()
    return state, int(faults)


@glibc_only
@pytest.mark.parametrize("env", [{"MALLOC_TRIM_THRESHOLD_": "65536"},
                                 {"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=65536"}])
def test_restore_malloc_ends_the_page_faults_of_a_fixed_threshold(env):
    """With Dask's setting each 1 MiB temporary is a fresh mmap whose every page faults; after
    restore_malloc it comes from the heap again, as in a process without the setting."""
    state, slow = _faults(False, env)
    assert slow >= 200 * PAGES_PER_MIB * 0.9  # the cause, counted by the kernel
    state, fast = _faults(True, env)
    assert state == "restored"
    _, plain = _faults(False, {})
    assert fast < slow / 20 and fast < plain + 200 * PAGES_PER_MIB / 20
    state, _ = _faults(True, {})
    assert state == "default"  # nothing to undo: a plain process is left as it is


def test_which_environments_switch_the_dynamic_threshold_off():
    assert not dynamic_threshold_disabled({})
    assert not dynamic_threshold_disabled({"GLIBC_TUNABLES": "glibc.pthread.rseq=0"})
    assert dynamic_threshold_disabled({"MALLOC_TRIM_THRESHOLD_": "65536"})
    assert dynamic_threshold_disabled({"MALLOC_MMAP_THRESHOLD_": "131072"})
    assert dynamic_threshold_disabled({"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=1"})


def _reporting_task(command: str, path: str, options: dict, report_path: str | None) -> dict:
    """The batch task, and what its worker's environment and malloc state were."""
    from imucal.batch.malloc import malloc_state
    from imucal.batch.tasks import run_file

    row = run_file(command, path, options, report_path)
    row["batch"]["worker_env"] = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    row["batch"]["malloc"] = malloc_state()
    return row


@glibc_only
def test_imucal_local_workers_start_without_dasks_trim_threshold(tmp_path, monkeypatch):
    """The workers of the cluster `imucal batch` starts have no MALLOC_TRIM_THRESHOLD_, so their
    malloc is glibc's default and the task has nothing to undo."""
    pytest.importorskip("distributed")
    import cloudpickle

    from imucal.batch.runner import BatchSettings, run_batch
    from imucal.sim.simulator import SimSettings, simulate

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # workers inherit this process's
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/
    files = []
    for i in (1, 2, 3, 4):
        p = tmp_path / f"b{i}.mcap"
        simulate(SimSettings(scenario="multi-position", seed=i, poses=12,
                             samples_per_pose=200)).write(p)
        files.append(p)
    doc = run_batch("calibrate", files, {"latitude": 50.0}, BatchSettings(workers=2),
                    task=_reporting_task)
    assert doc["failed"] == 0 and doc["cluster"]["kind"] == "local"
    for row in doc["results"]:
        assert row["batch"]["worker"] != os.getpid()
        assert row["batch"]["worker_env"] is None
        assert row["batch"]["malloc"] == "default"
