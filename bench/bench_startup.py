"""Start-up benchmark (issue 19 item 3): wall time of short commands in fresh processes against a
bare ``python -c 'import numpy'``, interleaved (best and median of R runs each), and the demo's
first run against its warm run (the same cache again), wall and CPU time.

Targets: ``info`` ≤ 0.4 s, ``fuse`` / ``calibrate`` of a sample log ≤ 0.8 s warm, the demo's first
run ≤ 1.3× its warm run. On a loaded machine the absolute times are indicative; the ratio to the
bare interpreter measured alongside is the steadier figure.

    python bench/bench_startup.py [--repeat R] [--skip-demo] [--skip-install] [--demo-rounds D]
For where the time goes: python -X importtime -m imucal info <log> 2>&1 | sort -t'|' -k2 -n

The demo's first run is measured twice: from a wheel built from this tree (``pip wheel``, as
``pip install .`` builds it: setup.py compiles every kernel into the wheel's cache,
imucal/_warmup.py) and installed into a fresh folder — what the README's install command
gives — and with an empty numba cache (``NUMBA_CACHE_DIR``), what an editable install, a wheel
from another machine or another numba gets. Each line counts the kernels the first run compiled.

Measured 2026-12-13 on the shared 2-core machine at load average 9-13, so wall times are 3-5×
an idle machine's; CPU seconds (user + system) are the steadier figure:
  * the README's command itself in a fresh venv (``python3 -m venv .venv && .venv/bin/pip
    install . && .venv/bin/imucal demo``, then the demo again): install 360 s wall (every
    dependency from a local index, the build's environment and warm-up included); the demo's
    first run 29.8 s wall / 9.1 s CPU, the second 27.3 / 8.4: 1.09× wall, 1.08× CPU, no kernel
    compiled by either (47 cached signatures installed, 47 after both runs);
  * this benchmark: installed wheel first 41.4 s wall / 9.8 s CPU, warm 41.9 / 10.0 (0.99×,
    0.98×), 0 kernels compiled; without the installed cache first 65.9 / 18.3, warm 45.8 / 10.3
    (1.44× wall, 1.77× CPU), 18 kernels compiled — 16-28 s of numba compiling by its compile
    events (load-dependent), the quaternion filter's ≈ 70 % of it; before issue 19's work on
    it 27.1 s first vs 9.0 s warm (3.01×), 27 s of compiling (Allan 7.3, CSV 2.8, clipped
    means 1.1 of it, which short recordings now do without numba);
  * again at 501cf2e (load 10-11, --repeat 3): installed wheel first 29.2 s wall / 9.8 s CPU,
    warm 31.0 / 9.5 (0.94× wall, 1.04× CPU), 0 kernels compiled; without the installed cache
    first 60.4 / 19.0, warm 34.1 / 9.5 (1.77×, 2.00×), 20 kernels compiled; the wheel build
    120.6 s wall (49 cached signatures);
  * the price: ``pip wheel`` 95-113 s with the warm-up against 25 s without
    (IMUCAL_NO_WARMUP=1), interleaved, load 9-10 (a serial warm-up then: 20.3 s CPU). The
    warm-up now compiles its two halves side by side (imucal/_warmup.py PARTS): 11.9 and 13.7 s
    CPU (load 12; numba's start-up and the shared kernels twice), so on an idle 2-core machine
    ≈ 14 s of wall time instead of ≈ 21 s; on a saturated one no faster.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
ULOG = ROOT.parent / "shared" / "data" / "flight_logs" / "sample_log_small.ulg"


# as installed: pip writes every module's bytecode at install; a shell that sets
# PYTHONDONTWRITEBYTECODE (as some CI and sandboxes do) would have every run of a source tree
# recompile imucal's modules (≈ 0.2 s), which no installed user pays
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall(cmd: list[str], env: dict | None = None) -> float:
    return timed(cmd, env)[0]


def timed(cmd: list[str], env: dict | None = None, cwd: Path | None = None
          ) -> tuple[float, float]:
    """(wall, CPU) seconds of a child process: the CPU time (user + system, all its threads)
    is the steadier figure on a machine other processes load."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True,
                   env=env or ENV, cwd=cwd)
    t = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return t, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def cached_kernels(folder: Path) -> int:
    """numba's cache entries (one file per kernel and signature) below ``folder``."""
    return sum(1 for _ in folder.rglob("*.nbc"))


def install_wheel(work: Path) -> tuple[Path, float]:
    """The package as ``pip install .`` installs it: a wheel built from the source tree (with
    its build's warm-up, setup.py) and installed without dependencies into a folder that goes
    first on PYTHONPATH (the benchmark's interpreter has them); the build's wall time."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(ROOT), "-w",
                    str(work / "wheel")], check=True, env=ENV, stdout=subprocess.DEVNULL)
    build = time.perf_counter() - t0
    wheel = next((work / "wheel").glob("imucal_cli-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
                    str(work / "site"), str(wheel)], check=True, env=ENV,
                   stdout=subprocess.DEVNULL)
    return work / "site", build


def load() -> str:
    try:
        return "load average " + " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "load average unknown"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-demo", action="store_true")
    ap.add_argument("--skip-install", action="store_true",
                    help="no wheel build: the demo without the installed cache only")
    ap.add_argument("--demo-rounds", type=int, default=1)
    a = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        im = [py, "-m", "imucal"]
        cases = {
            "bare python -c 'import numpy'": [py, "-c", "import numpy"],
            "info flight.mcap": [*im, "info", str(SAMPLES / "flight.mcap")],
            "info sample_log_small.ulg": [*im, "info", str(ULOG)],
            "fuse flight.mcap": [*im, "fuse", str(SAMPLES / "flight.mcap")],
            "fuse sample_log_small.ulg": [*im, "fuse", str(ULOG)],
            "calibrate six_position.mcap": [*im, "calibrate", str(SAMPLES / "six_position.mcap"),
                                            "-o", str(work / "c.json")],
            "calibrate multi_position.mcap": [*im, "calibrate",
                                              str(SAMPLES / "multi_position.mcap"),
                                              "-o", str(work / "c.json")],
        }
        for cmd in cases.values():  # warm numba's cache and the OS's file cache
            (work / "c.json").unlink(missing_ok=True)
            wall(cmd)
        times: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(a.repeat):
            for k, cmd in cases.items():
                (work / "c.json").unlink(missing_ok=True)
                times[k].append(wall(cmd))
        bare = min(times["bare python -c 'import numpy'"])
        targets = {"info": 0.4, "fuse": 0.8, "calibrate": 0.8}
        print(f"best / median of {a.repeat} interleaved runs (loaded machine: absolute times "
              f"indicative; {load()})")
        for k, ts in times.items():
            target = targets.get(k.split()[0])
            print(f"  {k:32s} {min(ts):5.2f} / {statistics.median(ts):5.2f} s  "
                  f"{min(ts) / bare:4.1f}× bare" + (f"  (target ≤ {target} s)" if target else ""))
        if a.skip_demo:
            return
        demo = [py, "-m", "imucal", "demo", "-o"]
        site = None
        if not a.skip_install:
            site, build = install_wheel(work)
            print(f"  pip wheel (build with the kernels' warm-up): {build:.1f} s, "
                  f"{cached_kernels(site)} cached kernels installed ({load()})")
        print(f"demo: wall / CPU seconds, the first run then the warm one, interleaved "
              f"({a.demo_rounds} round(s))")
        for r in range(a.demo_rounds):
            # without the installed cache: an empty numba cache (NUMBA_CACHE_DIR), as an
            # editable install, a read-only one or another CPU has it
            cache = work / f"numba-cache-{r}"
            env = {**ENV, "NUMBA_CACHE_DIR": str(cache)}
            runs = {"no installed cache": [(demo + [str(work / f"a{r}-{i}")], env, None)
                                           for i in range(2)]}
            if site is not None:  # as installed: the wheel's own cache beside its sources
                fresh = work / f"site-{r}"
                shutil.copytree(site, fresh)
                env_i = {k: v for k, v in ENV.items() if k != "NUMBA_CACHE_DIR"}
                env_i["PYTHONPATH"] = str(fresh)
                runs["installed wheel"] = [(demo + [str(work / f"b{r}-{i}")], env_i, work)
                                           for i in range(2)]
            res: dict[str, list[tuple[float, float]]] = {k: [] for k in runs}
            compiled = {}
            for i in range(2):
                for k, cmds in runs.items():
                    before = cached_kernels(fresh) if k == "installed wheel" else 0
                    res[k].append(timed(*cmds[i]))
                    if i == 0:
                        compiled[k] = (cached_kernels(fresh) - before if k == "installed wheel"
                                       else cached_kernels(cache))
            for k, ((fw, fc), (ww, wc)) in res.items():
                print(f"  {k:20s} first {fw:6.2f} / {fc:6.2f} s, warm {ww:6.2f} / {wc:6.2f} s:"
                      f" {fw / ww:.2f}× wall, {fc / wc:.2f}× CPU  (target ≤ 1.3); kernels the "
                      f"first run compiled: {compiled[k]}  ({load()})")


if __name__ == "__main__":
    main()
