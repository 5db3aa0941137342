"""The real firmware on an emulated Arduino (simavr, ATmega328P at 16 MHz) with a virtual
MPU-6050 on its TWI bus and its UART on a pty that `imucal capture` opens like a real port."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_cli

from imucal.session.reader import read_session

PTY = Path("/tmp/simavr-uart0")
HAVE = Path("/usr/share/arduino/Arduino.mk").exists() and Path("/usr/include/simavr").exists()
pytestmark = pytest.mark.skipif(not HAVE and not os.environ.get("IMUCAL_CI"),
                                reason="gcc-avr/arduino-mk/simavr not installed (CI installs them)")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    work = tmp_path_factory.mktemp("emu")
    fw = work / "imucal_mpu6050"
    shutil.copytree(ROOT / "firmware" / "imucal_mpu6050", fw)
    p = subprocess.run(["make", "-C", str(fw)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    sim = work / "sim"
    shutil.copytree(ROOT / "firmware" / "sim", sim, ignore=shutil.ignore_patterns("mpu6050_harness"))
    # -B: always compile the harness from its source, never a stale binary from the tree
    p = subprocess.run(["make", "-B", "-C", str(sim)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    return fw / "build-uno" / "imucal_mpu6050.elf", sim / "mpu6050_harness", work


def run_emulated(built, raw: np.ndarray, capture_args: list[str], emu_s: float = 30.0):
    elf, harness, work = built
    samples = work / "samples.bin"
    raw.astype(">i2").tofile(samples)
    status = work / "status.txt"
    if PTY.is_symlink() or PTY.exists():
        PTY.unlink()
    proc = subprocess.Popen([str(harness), str(elf), str(samples), "-t", str(emu_s), "-w", "90",
                             "-s", str(status)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        for _ in range(100):
            if PTY.exists():
                break
            time.sleep(0.05)
        assert PTY.exists(), "the harness did not open its pty"
        out = work / "emu.mcap"
        cap = run_cli("capture", "--source", "serial", "--port", str(PTY), "--baud", "1000000",
                      *capture_args, "-o", out)
        log, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    regs = dict(line.split() for line in status.read_text().splitlines())
    return read_session(out, warn=False), cap, regs, log


def test_bit_exact_at_1khz_over_1mbaud(built):
    rng = np.random.default_rng(0)
    raw = rng.integers(-3000, 3000, (3000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "1000", "--dlpf", "1",
                                                  "--accel-range", "8", "--gyro-range", "1000",
                                                  "--duration", "2"])
    assert s.samples >= 2000 and s.dropped == 0
    # a contiguous run of the injected samples, bit for bit, in order (the chip samples from
    # power-up; what it took before the host said START was discarded with the FIFO reset)
    k = int(np.flatnonzero((raw == s.raw[0]).all(axis=1))[0])
    assert k < 500 and np.array_equal(s.raw, raw[k:k + s.samples])
    assert np.array_equal(s.unwrapped_counter(), np.arange(s.samples))
    # the configuration the host asked for is in the virtual chip's registers and the session
    assert regs["ACCEL_CONFIG"] == str(2 << 3) and regs["GYRO_CONFIG"] == str(2 << 3)
    assert regs["CONFIG"] == "1" and regs["SMPLRT_DIV"] == "0" and regs["FIFO_EN"] == "248"
    c = s.config
    assert (c.accel_range_g, c.gyro_range_dps, c.dlpf_cfg, c.smplrt_div) == (8, 1000, 1, 0)
    assert c.firmware_version == "imucal01" and c.rate_hz == 1000.0
    # device timestamps (micros() at the burst read, minus each sample's place in it) follow
    # the 1 kHz sample clock; the counter fit recovers the period
    c = np.arange(s.samples)
    slope = np.polyfit(c, s.device_time_us.astype(float), 1)[0]
    assert abs(slope - 1000.0) < 1.0
    from imucal.io.imu_data import from_session

    assert abs(from_session(s).rate_hz - 1000.0) < 1.0
    print(log.strip().splitlines()[-1])  # emulator speed relative to real time


def test_overload_reports_fifo_overflow_and_counts_the_loss(built):
    rng = np.random.default_rng(1)
    raw = rng.integers(-3000, 3000, (12000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "4000", "--dlpf", "0",
                                                  "--duration", "1.5"])
    assert regs["SMPLRT_DIV"] == "1" and regs["CONFIG"] == "0"  # 8 kHz / 2 = 4 kHz
    assert "FIFO overflow" in cap.stderr and s.dropped > 0
    assert "FIFO overflow" in cap.stdout or "overflow" in cap.stdout
    c = s.unwrapped_counter()
    # nothing silently wrong: every stored sample is an injected one, in the chip's order
    index = {row.tobytes(): i for i, row in enumerate(raw)}
    where = np.array([index.get(row.tobytes(), -1) for row in s.raw])
    assert (where >= 0).all() and np.all(np.diff(where) > 0)
    # and the gaps in the counter are where samples are missing
    jumps = np.flatnonzero(np.diff(c) > 1)
    assert len(jumps) >= 1 and all(where[j + 1] - where[j] > 1 for j in jumps)
    span = c[-1] - c[0] + 1
    assert s.samples + s.dropped == span
