"""The firmware builds from the repository with the Debian AVR toolchain (warnings shown)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT

MK = Path("/usr/share/arduino/Arduino.mk")
needs_toolchain = pytest.mark.skipif(not MK.exists() and not os.environ.get("IMUCAL_CI"),
                                     reason="arduino-mk / gcc-avr not installed (CI installs them)")


@needs_toolchain
def test_firmware_builds(tmp_path):
    src = ROOT / "firmware" / "imucal_mpu6050"
    work = tmp_path / "imucal_mpu6050"
    shutil.copytree(src, work)
    proc = subprocess.run(["make", "-C", str(work)], capture_output=True, text=True, timeout=600)
    warnings = [ln for ln in (proc.stdout + proc.stderr).splitlines()
                if "warning" in ln and "imucal_mpu6050.ino" in ln]
    print("\n".join(warnings))
    assert proc.returncode == 0, proc.stderr[-3000:]
    hexfile = work / "build-uno" / "imucal_mpu6050.hex"
    assert hexfile.exists() and hexfile.stat().st_size > 10_000
    assert not warnings, warnings  # our own code builds clean


SIMAVR = Path("/usr/include/simavr")


@pytest.mark.skipif(not SIMAVR.exists() and not os.environ.get("IMUCAL_CI"),
                    reason="simavr / libsimavr-dev not installed (CI installs them)")
def test_harness_builds_from_source(tmp_path):
    """The emulation harness is built from its C source (no binary is tracked), warnings shown."""
    assert not (ROOT / "firmware" / "sim" / "mpu6050_harness").exists() or \
        subprocess.run(["git", "-C", str(ROOT), "ls-files", "--error-unmatch",
                        "firmware/sim/mpu6050_harness"], capture_output=True).returncode != 0
    work = tmp_path / "sim"
    shutil.copytree(ROOT / "firmware" / "sim", work, ignore=shutil.ignore_patterns("mpu6050_harness"))
    proc = subprocess.run(["make", "-B", "-C", str(work)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (work / "mpu6050_harness").stat().st_size > 5_000
