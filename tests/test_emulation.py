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


def build_firmware(work: Path, flags: str = "") -> Path:
    fw = work / ("imucal_mpu6050" + (flags and "_" + str(abs(hash(flags)) % 10**6)))
    shutil.copytree(ROOT / "firmware" / "imucal_mpu6050", fw)
    p = subprocess.run(["make", "-C", str(fw), f"IMUCAL_FLAGS={flags}"], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return fw / "build-uno" / "imucal_mpu6050.elf"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    work = tmp_path_factory.mktemp("emu")
    elf = build_firmware(work)
    sim = work / "sim"
    shutil.copytree(ROOT / "firmware" / "sim", sim, ignore=shutil.ignore_patterns("mpu6050_harness"))
    # -B: always compile the harness from its source, never a stale binary from the tree
    p = subprocess.run(["make", "-B", "-C", str(sim)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    return elf, sim / "mpu6050_harness", work


def run_emulated(built, raw: np.ndarray, capture_args: list[str], emu_s: float = 30.0,
                 harness_args: tuple[str, ...] = (), elf: Path | None = None, check=True):
    elf_default, harness, work = built
    samples = work / "samples.bin"
    raw.astype(">i2").tofile(samples)
    status = work / "status.txt"
    if PTY.is_symlink() or PTY.exists():
        PTY.unlink()
    proc = subprocess.Popen([str(harness), str(elf or elf_default), str(samples), "-t", str(emu_s),
                             "-w", "90", "-s", str(status), *harness_args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for _ in range(100):
            if PTY.exists():
                break
            time.sleep(0.05)
        assert PTY.exists(), "the harness did not open its pty"
        out = work / "emu.mcap"
        if out.exists():
            out.unlink()
        cap = run_cli("capture", "--source", "serial", "--port", str(PTY), "--baud", "1000000",
                      *capture_args, "-o", out, check=check)
        proc.terminate()  # the capture is over: the harness writes its status and ends
        log, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    regs = dict(line.split() for line in status.read_text().splitlines())
    s = read_session(out, warn=False) if out.exists() and cap.returncode == 0 else None
    return s, cap, regs, log


def truth_index(raw: np.ndarray, rec: np.ndarray) -> np.ndarray:
    """The tick each recorded sample was taken at, found by its temperature and gyro (the
    accelerometer repeats above 1 kHz); -1 if the chip never produced it."""
    index = {row[3:].tobytes(): i for i, row in enumerate(raw)}
    return np.array([index.get(row[3:].tobytes(), -1) for row in rec])


def test_bit_exact_at_1khz_over_1mbaud_settled(built):
    rng = np.random.default_rng(0)
    raw = rng.integers(-3000, 3000, (3000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "1000", "--dlpf", "1",
                                                  "--accel-range", "8", "--gyro-range", "1000",
                                                  "--duration", "2"])
    assert s.samples >= 2000 and s.dropped == 0
    # a contiguous run of the injected samples, bit for bit, in order, and settled: nothing from
    # the first 100 ms after wake, when the gyro still carries its transient
    where = truth_index(raw, s.raw)
    k = int(where[0])
    assert 100 <= k < 500 and np.array_equal(s.raw, raw[k:k + s.samples])
    assert np.array_equal(s.unwrapped_counter(), np.arange(s.samples))
    # the configuration the host asked for is in the virtual chip's registers and the session
    assert regs["ACCEL_CONFIG"] == str(2 << 3) and regs["GYRO_CONFIG"] == str(2 << 3)
    assert regs["CONFIG"] == "1" and regs["SMPLRT_DIV"] == "0" and regs["FIFO_EN"] == "248"
    c = s.config
    assert (c.accel_range_g, c.gyro_range_dps, c.dlpf_cfg, c.smplrt_div) == (8, 1000, 1, 0)
    assert c.firmware_version == "imucal02" and c.rate_hz == 1000.0 and c.device == "MPU-6050"
    # honest link timing: a UART frame at 1 Mbaud 8N1 is 10 µs, the TWI runs at 400 kHz
    assert regs["uart_frame_us"] == "10.000" and regs["scl_hz"] == "400000"
    # device timestamps follow the 1 kHz sample clock; the counter fit recovers the period
    slope = np.polyfit(np.arange(s.samples), s.device_time_us.astype(float), 1)[0]
    assert abs(slope - 1000.0) < 1.0
    from imucal.io.imu_data import from_session

    assert abs(from_session(s).rate_hz - 1000.0) < 1.0
    print(log.strip().splitlines()[-1])  # emulator speed relative to real time


def test_overload_counts_every_loss_exactly(built):
    """At 4 kHz the link cannot keep up: the FIFO overflows again and again, byte by byte and
    also during bursts. No stored sample is shifted, every counter gap is exactly the number of
    samples the chip took and nobody got, and the firmware reports exactly the overflows the
    chip had (a stale overflow flag would add phantom ones)."""
    rng = np.random.default_rng(1)
    raw = rng.integers(-3000, 3000, (16000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "4000", "--dlpf", "0",
                                                  "--duration", "1.5"])
    assert regs["SMPLRT_DIV"] == "1" and regs["CONFIG"] == "0"  # 8 kHz / 2 = 4 kHz
    assert "FIFO overflow" in cap.stderr and s.dropped > 0
    where = truth_index(raw, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)  # never a shifted sample
    c = s.unwrapped_counter()
    assert np.array_equal(where - where[0], c - c[0])  # every loss counted exactly
    assert s.samples + s.dropped == c[-1] - c[0] + 1
    overflows = int(cap.stdout.split("dropped, ")[1].split(" FIFO")[0])
    assert overflows >= 3 and abs(overflows - int(regs["streaming_overflows"])) <= 1
    # above 1 kHz the accelerometer repeats: each value is one of the last four ticks'
    acc = s.raw[:, 0:3]
    assert all((acc[i] == raw[max(0, w - 3):w + 1, 0:3]).all(axis=1).any()
               for i, w in enumerate(where[:400]))
    assert len(np.unique(acc[:400], axis=0)) < 150
    assert "accelerometer repeats" in s.config.note


def test_clone_chip_is_recorded_and_named(built):
    raw = np.random.default_rng(2).integers(-3000, 3000, (2000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "100", "--duration", "0.5"],
                                     harness_args=("-W", "0x98"))
    assert s.samples >= 45 and s.config.device.startswith("ICM-20689")
    assert "ICM-20689" in cap.stderr and "512 bytes" in s.config.note


