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
