"""imucal: record, calibrate and characterise MPU-6050 IMUs, and reconstruct attitude from logs."""

__version__ = "0.1.0"
