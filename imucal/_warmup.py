"""Compile every numba kernel once, ahead of a first run, so that numba's cache holds them:
``python -m imucal._warmup`` (issue 19 item 3: the demo's first run paid ≈ 20 s of compiling).

The package build runs it (``setup.py``, ``build_py``): the kernels are compiled into the
``__pycache__`` folders beside the built modules and the wheel carries them, so ``pip install .``
installs a warm cache (numba's in-tree cache locator finds it beside the installed sources).
numba keys every cached kernel on its source file's content, the function's bytecode, numba's
version, the Python version and the CPU (name and features); when any of them differs — a
wheel built on another machine, another numba — numba does not use the entry and compiles
the kernel at its first call, as without the warm-up (the same results: the cache holds the
same compiled code). Where the installed package cannot be written (a system-wide install),
numba caches in the user's folder instead and the shipped entries are not read.

Each kernel is called through the library functions the commands use, on a few seconds of
synthetic data, so that it is compiled for the argument types (dtype, layout) those pass it:
a kernel given other types later compiles that signature at its first call. numba compiles a
whole kernel whatever branch the data take. Needs numpy, scipy and numba only."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any


def _motion(n: int, rate_hz: float) -> tuple[Any, Any, Any, Any]:
    """t, gyro (rad/s), accel (m/s²), temperature (°C): still for a third, then turning."""
    import numpy as np

    rng = np.random.default_rng(0)
    t = np.arange(n) / rate_hz
    gyro = rng.normal(0.0, 0.002, (n, 3))
    gyro[n // 3:, 0] += 0.5 * np.sin(t[n // 3:])
    accel = rng.normal(0.0, 0.05, (n, 3))
    accel[:, 2] += 9.81
    temp = 25.0 + 0.01 * t
    return t, gyro, accel, temp


PARTS = ("filter", "others")
"""Halves of the kernels by compile time (the quaternion filter and the smoother that runs it;
everything else), compiled side by side in two processes on a machine with two cores or more.
A kernel both halves call (the per-sample quaternion operations, the rest detector) gets the
same signatures from both, so their cache entries are the same."""


def compile_kernels(n: int = 3000, part: str | None = None) -> list[str]:
    """Call every kernel once (compiled: outside ``plain_below``) on ``n`` samples at 100 Hz,
    or those of one of :data:`PARTS`; the names of those compiled."""
    import numpy as np

    from imucal.algo import allan, clipped_stats, iir, integration
    from imucal.algo.attitude import (
        compensation,
        complementary,
        drift_smoother,
        gyro_integration,
        offline_bias,
        offline_vqf,
        preflight,
        quaternion_filter,
        smoother,
    )
    from imucal.device import serial_protocol
    from imucal.io import csv_format
    from imucal.logs import ulog

    rate = 100.0
    t, gyro, accel, temp = _motion(n, rate)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    if part in (None, "filter"):
        # the quaternion filter, whole and chunk by chunk (live), and the smoother's kernels
        # (rest detection, strapdown, the per-sample quaternion kernels, the low-pass's
        # sections: algo/iir)
        quaternion_filter.run_quaternion_filter(gyro, accel, t, q0, temp=temp)
        quaternion_filter.temperature_offset_chunk(temp, 0.1, True, np.zeros(3), np.empty(n))
        smoother.smooth(gyro, accel, t, rate, with_sigma=True, temp=temp)
    if part in (None, "others"):
        _others(n, rate, t, gyro, accel, q0)
    modules = (allan, clipped_stats, iir, integration, compensation, complementary,
               gyro_integration, offline_bias, offline_vqf, preflight, quaternion_filter, smoother,
               drift_smoother, csv_format, serial_protocol, ulog)
    return sorted(f"{m.__name__}.{k}" for m in modules for k, v in vars(m).items()
                  if _compiled(v))


def _others(n: int, rate: float, t: Any, gyro: Any, accel: Any, q0: Any) -> None:
    """The kernels of the other fuse methods, calibration, drift, CSV export and devices."""
    import numpy as np

    from imucal.algo import allan, clipped_stats, integration
    from imucal.algo.attitude import (
        compensation,
        complementary,
        gyro_integration,
        offline_bias,
        offline_vqf,
        preflight,
    )
    from imucal.io import csv_format

    complementary.complementary(gyro, accel, t, 0.95)
    complementary.complementary_masked(gyro, accel, t, np.full(n, 0.98))
    gyro_integration.strapdown(gyro, t, q0)
    gyro_integration.euler_kinematics(gyro, t, q0)
    compensation.compensation(gyro, accel, t, rate)
    offline_vqf.warm_up(gyro, accel, 1.0 / rate)  # fuse --method vqf-offline (no vqf needed)
    offline_bias.rest_mask(gyro, accel, rate)
    preflight.preflight_loop(gyro, accel, t, q0)
    # calibration: the moves' integration (and its Jacobian), the still intervals' clipped means
    starts = np.array([0, n // 3], np.int64)
    integration.integrate_segments(gyro, t, starts, starts + n // 6)
    integration.integrate_segments_jacobian(gyro, t, starts, starts + n // 6, np.eye(3))
    clipped_stats.clipped_window_means(accel, clipped_stats.ClipSettings())
    clipped_stats.column_mean_std(accel)
    # drift: the Allan sums of one sensor (three columns, as drift passes them) and of six
    ms = allan.tau_grid(n, rate, "log")
    allan.oadev_sums(gyro, rate, ms)
    allan.oadev_sums((accel, gyro), rate, ms)
    # the CSV formatter of long CSVs written where numba is loaded (report -o x.csv, fuse -o)
    csv_format.format_rows(np.column_stack([t, accel, gyro]),
                           [csv_format.FIXED6] + [csv_format.GENERAL9] * 6, True, compiled=True)
    # the byte-level kernels: the serial frames' sync and CRC (capture), the ULog walk
    from imucal.device import serial_protocol
    from imucal.logs import ulog

    frames = serial_protocol.encode_samples(np.arange(50), np.arange(50) * 1000,
                                            np.ones((50, 7), np.int16))
    serial_protocol.FrameDecoder().feed(b"\x01\x02" + frames)
    ulog.message_walk_end(np.zeros(64, np.uint8), 16)


def _compiled(v: object) -> bool:
    """A kernel compiled in this process (a LazyKernel with its dispatcher, or the dispatcher
    put in its place)."""
    from imucal._numba import LazyKernel

    if isinstance(v, LazyKernel):
        return v._dispatcher is not None
    return bool(getattr(v, "signatures", None)) and hasattr(v, "py_func")


def main(argv: list[str]) -> int:
    """``python -m imucal._warmup [part]``: every kernel (the two :data:`PARTS` in two
    processes side by side when there are two cores), or one part."""
    t0 = time.perf_counter()
    part = argv[0] if argv else None
    if part is None and (os.cpu_count() or 1) > 1:
        procs = [subprocess.Popen([sys.executable, "-m", "imucal._warmup", p]) for p in PARTS]
        failed = sum(p.wait() != 0 for p in procs)
        print(f"imucal warm-up: kernels compiled and cached in {time.perf_counter() - t0:.1f} s"
              + (f" ({failed} part(s) failed)" if failed else ""), file=sys.stderr)
        return 1 if failed else 0
    try:
        names = compile_kernels(part=part)
    except Exception as exc:  # noqa: BLE001 - a warm-up never fails the build or the caller
        print(f"imucal warm-up: kernels not compiled ahead ({type(exc).__name__}: {exc}); "
              "numba compiles them at their first call", file=sys.stderr)
        return 1
    print(f"imucal warm-up{' (' + part + ')' if part else ''}: {len(names)} kernels compiled "
          f"and cached in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
