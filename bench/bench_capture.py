"""Serial decoder throughput: frames/s of the fast decoder and of the byte-by-byte reference,
on a clean stream and on one with injected faults, and the ratio to 1 kHz real time.

    python bench/bench_capture.py [--frames 1000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from imucal.device import serial_protocol as sp


def stream(n: int, faults: bool) -> bytes:
    rng = np.random.default_rng(0)
    raw = rng.integers(-32768, 32767, (n, 7)).astype(np.int16)
    data = bytearray(sp.encode_samples(np.arange(n, dtype=np.uint32),
                                       (np.arange(n) * 1000).astype(np.uint32), raw))
    if faults:
        for i in rng.choice(len(data), n // 100, replace=False):
            data[i] ^= 0x40
    return bytes(data)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1_000_000)
    a = ap.parse_args()
    for faults in (False, True):
        data = stream(a.frames, faults)
        dec = sp.FrameDecoder()
        dec.feed(data[:2800])  # compile the kernels
        dec = sp.FrameDecoder()
        t0 = time.perf_counter()
        got = 0
        for i in range(0, len(data), 65536):  # as a capture reads it: 64 KiB at a time
            got += len(dec.feed(data[i:i + 65536]).counter)
        dt = time.perf_counter() - t0
        k = min(len(data), 28 * 20000)
        t1 = time.perf_counter()
        ref, _ = sp.decode_reference(data[:k])
        dt_ref = (time.perf_counter() - t1) * len(data) / k
        label = "with 1 % of frames corrupted" if faults else "clean"
        print(f"{label}: {got:,} frames decoded; fast decoder {got / dt / 1e6:.2f} M frames/s "
              f"({got / dt / 1000:.0f}× the 1 kHz real-time rate); reference decoder "
              f"{len(ref) * len(data) / k / dt_ref / 1e3:.0f} k frames/s; CRC errors "
              f"{dec.crc_errors}")


if __name__ == "__main__":
    main()
