"""How fast the imucal firmware can stream: the sample-rate ceiling for a baud rate and an I2C
clock, measured on the emulated Arduino with honest UART and TWI timing (docs/serial-protocol.md,
"Rate ceilings"). Above it the FIFO overflows over and over, so a capture refuses such a rate.

Each sample costs the firmware its share of the I2C bus — 14 FIFO bytes read two samples a
transfer (31 bytes of 9 clocks for two samples) plus, per burst of 16, the count and status reads
— and about 460 µs of AVR time (Wire's interrupt latency on every byte, the frame, its CRC and the
UART interrupt); the UART sends the 28-byte frames (280 bits, 8N1) meanwhile, from a queue.
"""

from __future__ import annotations

from imucal import mpu6050

F_CPU_HZ = 16_000_000
FRAME_BITS = 280
"""A SAMPLE frame: 28 bytes of 10 bits (8N1)."""
I2C_BITS_PER_SAMPLE = 148.0
"""(31 bytes × 9 + 3) / 2 for the FIFO transfers, + (11 bytes × 9 + 6) / 16 for count and status."""
CPU_S_PER_SAMPLE = 463e-6
"""AVR time per sample besides the bus, fitted to the emulated ceilings (the table in the docs)."""
DEFAULT_I2C_HZ = 400_000
UART_MARGIN = 0.97
"""Share of the line a rate may fill: a ceiling at 99 % of the UART (889 Hz at 250 kbaud) is
not one to record at."""


def uart_baud(baud: int) -> float:
    """The baud rate a 16 MHz AVR really makes for ``baud`` (U2X, UBRR rounded down as the
    firmware and the Arduino core compute it)."""
    ubrr = int((F_CPU_HZ / 4 / baud - 1) // 2)
    return F_CPU_HZ / (8 * (ubrr + 1))


def capacity_hz(baud: int, i2c_hz: float = DEFAULT_I2C_HZ) -> float:
    """Samples per second the firmware sustains at ``baud`` with the sensor on ``i2c_hz``."""
    uart = UART_MARGIN * uart_baud(baud) / FRAME_BITS
    i2c = 1.0 / (CPU_S_PER_SAMPLE + I2C_BITS_PER_SAMPLE / i2c_hz)
    return min(uart, i2c)


def highest_rate_hz(baud: int, i2c_hz: float = DEFAULT_I2C_HZ, dlpf: int = 1) -> float:
    """The highest MPU-6050 rate (gyro output / (1 + SMPLRT_DIV)) that fits, for ``dlpf``."""
    cap = capacity_hz(baud, i2c_hz)
    base = mpu6050.gyro_output_rate_hz(dlpf)
    for div in range(256):
        if base / (1 + div) <= cap:
            return base / (1 + div)
    return base / 256
