"""The real firmware on an emulated Arduino (simavr, ATmega328P at 16 MHz) with a virtual
MPU-6050 on its TWI bus and its UART on a pty that `imucal capture` opens like a real port."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_here

from imucal.session.reader import read_session

PTY = Path("/tmp/simavr-uart0")
HAVE = Path("/usr/share/arduino/Arduino.mk").exists() and Path("/usr/include/simavr").exists()
pytestmark = [pytest.mark.skipif(not HAVE and not os.environ.get("IMUCAL_CI"),
                                 reason="gcc-avr/arduino-mk/simavr not installed (CI installs them)"),
              # the emulated UART and bus run in real time, and the pty path is fixed
              # (conftest: alone under -n 2)
              pytest.mark.alone]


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


@pytest.fixture(scope="module")
def built_100khz(built):
    """The firmware built for a 100 kHz I2C bus (a fixture: built outside the alone call)."""
    return build_firmware(built[2], "-DIMUCAL_I2C_HZ=100000UL")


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
        cap = run_here("capture", "--source", "serial", "--port", str(PTY), "--baud", "1000000",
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


def record_overloaded(built, raw: np.ndarray, rate: float, dlpf: int, seconds: float,
                      elf: Path | None = None, harness_args: tuple[str, ...] = ()):
    """Records a rate above the link's ceiling through the library (the CLI refuses it)."""
    from imucal.device import capture as cap
    from imucal.device.sources import SerialBinarySource

    elf_default, harness, work = built
    samples = work / "samples.bin"
    raw.astype(">i2").tofile(samples)
    status = work / "status.txt"
    if PTY.is_symlink() or PTY.exists():
        PTY.unlink()
    proc = subprocess.Popen([str(harness), str(elf or elf_default), str(samples), "-t", "30",
                             "-w", "90", "-s", str(status), *harness_args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for _ in range(100):
            if PTY.exists():
                break
            time.sleep(0.05)
        src = SerialBinarySource(str(PTY), 1_000_000, 2, 250, dlpf, rate, allow_overload=True)
        stats = cap.record(src, work / "over.mcap", duration=seconds)
        proc.terminate()
        log, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    regs = dict(line.split() for line in status.read_text().splitlines())
    return read_session(work / "over.mcap", warn=False), stats, regs, log


def documented_ceilings() -> dict[tuple[int, int], float]:
    """The table in docs/serial-protocol.md: (baud, I2C kHz) → highest rate that fits."""
    text = (ROOT / "docs" / "serial-protocol.md").read_text()
    section = text.split("## Rate ceilings")[1].split("\n## ")[0]
    out = {}
    for row in (ln for ln in section.splitlines() if ln.startswith("| ") and ln[2].isdigit()):
        cells = [c.strip() for c in row.strip("|").split("|")]
        out[(int(cells[0].replace(" ", "")), int(cells[1].split()[0]))] = float(
            cells[3].split()[0])
    return out


def test_documented_ceilings_are_the_model():
    from imucal.device import link

    table = documented_ceilings()
    assert (1_000_000, 400) in table and (1_000_000, 100) in table and len(table) >= 5
    for (baud, khz), rate in table.items():
        dlpf = 1 if rate in (1000, 500) else 0
        assert abs(link.highest_rate_hz(baud, khz * 1000, dlpf) - rate) < 1  # the table's row
        base = 8000.0 if dlpf == 0 else 1000.0
        div = round(base / rate) - 1
        assert link.capacity_hz(baud, khz * 1000) < base / div  # the next rate up does not fit


def test_ceiling_at_1mbaud_400khz_keeps_up_and_above_it_is_refused(built):
    """The documented ceiling (1143 Hz: 8 kHz / 7) streams without a loss; the next rate
    (1333 Hz) overflows when forced, and the CLI refuses it naming the ceiling."""
    top = documented_ceilings()[(1_000_000, 400)]
    raw = np.random.default_rng(3).integers(-3000, 3000, (12000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", f"{top:g}", "--dlpf", "0",
                                                  "--duration", "1.5"])
    assert s.dropped == 0 and s.samples >= 1.4 * top and regs["streaming_overflows"] == "0"
    over, stats, regs, log = record_overloaded(built, raw, 1333.3, 0, 1.0)
    assert over.dropped > 0 and stats.overflows >= 1
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "1333", "--dlpf", "0",
                                                  "--duration", "1"], check=False)
    assert cap.returncode == 2 and f"--rate {top:g} or lower" in cap.stderr and s is None


def test_1khz_over_a_100khz_bus_is_refused_and_its_ceiling_keeps_up(built, built_100khz):
    """Firmware built for a 100 kHz I2C bus: 1 kHz cannot be carried (a capture refuses it,
    never records shifted or uncounted samples); the documented ceiling streams loss-free."""
    elf = built_100khz
    raw = np.random.default_rng(4).integers(-3000, 3000, (6000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "1000", "--duration", "1"], elf=elf,
                                     check=False)
    assert cap.returncode == 2 and "I2C at 100 kHz" in cap.stderr and s is None
    top = documented_ceilings()[(1_000_000, 100)]
    s, cap, regs, log = run_emulated(built, raw, ["--rate", f"{top:g}", "--duration", "1.5"],
                                     elf=elf)
    assert regs["scl_hz"] == "100000" and s.dropped == 0 and s.samples >= 1.4 * top
    where = truth_index(raw, s.raw)
    assert np.array_equal(where, where[0] + np.arange(s.samples))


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
    s, stats, regs, log = record_overloaded(built, raw, 4000.0, 0, 1.5)
    assert regs["SMPLRT_DIV"] == "1" and regs["CONFIG"] == "0"  # 8 kHz / 2 = 4 kHz
    assert any("FIFO overflow" in e for e in stats.events) and s.dropped > 0
    where = truth_index(raw, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)  # never a shifted sample
    c = s.unwrapped_counter()
    assert np.array_equal(where - where[0], c - c[0])  # every loss counted exactly
    assert s.samples + s.dropped == c[-1] - c[0] + 1
    assert stats.overflows >= 3 and abs(stats.overflows - int(regs["streaming_overflows"])) <= 1
    # above 1 kHz the accelerometer repeats: each value is one of the last four ticks'
    acc = s.raw[:, 0:3]
    assert all((acc[i] == raw[max(0, w - 3):w + 1, 0:3]).all(axis=1).any()
               for i, w in enumerate(where[:400]))
    assert len(np.unique(acc[:400], axis=0)) < 150
    assert "accelerometer repeats" in s.config.note


# -H: the emulated instants at which the host's commands reach the AVR, so the phase of the
# firmware's loop against the sample clock is fixed (without it, how soon the host wrote decides
# it, and a busy machine delays that). At these three phases the firmware before the two added
# bounds in firstAfterReset() miscounted 3, 10 and 5 gaps (each one sample short or long; 11-13
# of 48-49 re-enables after an overflow had a sample fall during the FIFO_EN write); at random
# phases test_overload_counts_every_loss_exactly met such a phase now and then. With the bounds
# 5-10 re-enables still meet a sample there and every gap is exact.
RACE_HOLDS_S = (0.00570175, 0.0127036875, 0.0142040625)


@pytest.mark.parametrize("hold_s", RACE_HOLDS_S)
def test_overload_counts_every_loss_when_a_sample_falls_during_the_fifo_enable(built, hold_s):
    """A sample the chip takes while the FIFO_EN write after an overflow's reset is on the bus
    is not in the FIFO, and the counts read afterwards fit it as well as the next one; the bound
    from the first count (the sample after the newest came after it began) and the one from the
    write (the sample before the first came before it ended) tell them apart: every gap exact."""
    rng = np.random.default_rng(1)
    raw = rng.integers(-3000, 3000, (16000, 7)).astype(np.int16)
    s, stats, regs, log = record_overloaded(built, raw, 4000.0, 0, 1.5,
                                            harness_args=("-H", f"{hold_s:.10f}"))
    # the race was there to be met: samples fell during re-enables after overflows
    assert int(regs["enables_after_overflow"]) >= 40 and int(regs["enable_races"]) >= 3
    where = truth_index(raw, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)
    c = s.unwrapped_counter()
    gaps = np.flatnonzero(np.diff(where) != np.diff(c))
    assert gaps.size == 0, [(int(i), where[i:i + 2].tolist(), c[i:i + 2].tolist()) for i in gaps]
    assert s.samples + s.dropped == c[-1] - c[0] + 1 and s.dropped > 4000


def test_loss_counts_with_a_chip_clock_off_the_crystal(built):
    """A real chip's sample clock is not the Arduino's crystal: 0.5 % off, the bounds that follow
    it keep every overflow's count within two samples (in the emulator: within one, mostly
    exact), the stored samples still all genuine and in order."""
    rng = np.random.default_rng(5)
    raw = rng.integers(-3000, 3000, (16000, 7)).astype(np.int16)
    s, stats, regs, log = record_overloaded(built, raw, 4000.0, 0, 1.5,
                                            harness_args=("-C", "5000"))
    where = truth_index(raw, s.raw)
    assert (where >= 0).all() and np.all(np.diff(where) > 0)
    c = s.unwrapped_counter()
    jumps = np.flatnonzero(np.diff(c) > 1)
    error = np.diff(c)[jumps] - np.diff(where)[jumps]
    assert len(jumps) >= 20 and np.abs(error).max() <= 2 and np.abs(error).mean() < 1, error


def test_clone_chip_is_recorded_and_named(built):
    raw = np.random.default_rng(2).integers(-3000, 3000, (2000, 7)).astype(np.int16)
    s, cap, regs, log = run_emulated(built, raw, ["--rate", "100", "--duration", "0.5"],
                                     harness_args=("-W", "0x98"))
    assert s.samples >= 45 and s.config.device.startswith("ICM-20689")
    assert "ICM-20689" in cap.stderr and "512 bytes" in s.config.note


