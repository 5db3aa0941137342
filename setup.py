"""Build hook (the project's metadata is in pyproject.toml): after the modules are copied into
the build folder, their numba kernels are compiled there (``python -m imucal._warmup``), so
that the wheel carries numba's cache of them and the first run after ``pip install .`` does not
compile (issue 19 item 3; how numba checks the cache, and when it compiles anyway:
imucal/_warmup.py). A failed warm-up leaves a wheel without the cache, never a failed build;
``IMUCAL_NO_WARMUP=1`` skips it, and an editable install never runs it."""

from __future__ import annotations

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWarm(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get("IMUCAL_NO_WARMUP"):
            return
        build_lib = os.path.abspath(self.build_lib)
        env = {k: v for k, v in os.environ.items()
               if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "IMUCAL_JIT")}
        # the built modules first (the working folder is the build folder, not the source
        # tree); no .pyc beside them (pip compiles at install)
        env["PYTHONPATH"] = os.pathsep.join([build_lib, *filter(None, [env.get("PYTHONPATH")])])
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        try:
            subprocess.run([sys.executable, "-m", "imucal._warmup"], env=env, cwd=build_lib,
                           check=False, timeout=3600)
        except (OSError, subprocess.SubprocessError) as exc:
            print(f"imucal warm-up not run ({exc}): numba compiles the kernels at first call",
                  file=sys.stderr)


setup(cmdclass={"build_py": BuildPyWarm})
