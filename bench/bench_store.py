"""Session store benchmark: imucal's chunk reader against np.load, the mcap library and Parquet.

Builds a session (simulated static MPU-6050 at 1 kHz, so the data compress like real data;
10 M samples by default) in the default block layout (revision 3, lz4) and the same samples in the
per-sample layout (lz4), then in fresh processes, interleaved round by round, measures the load
time and peak memory of:
  imucal        read_session of the block-layout session (every chunk CRC-checked, each array
                copied once into the output)
  samples       read_session of the per-sample session (lz4), side by side
  imucal-nocrc  the block session with the CRC check switched off (what the check costs)
  imucal-nometa the same with the metadata records' own checksums unchecked (what they cost)
  floor         a plain reader: each chunk read, decompressed and each block's arrays copied
                once, on 2 threads (no CRC, no checks, a Python call per array and chunk)
  npload        np.load of the same four arrays from .npy files (one copy from the page cache)
  parquet       pyarrow reading the same arrays from a Parquet file (zstd) to numpy
  mcap          the mcap library's iter_messages over the same file (no payload decoding)
and, for each layout and chunk compression (per sample: lz4, zstd-1; blocks: none, lz4, zstd
levels), the writer's throughput, the file's size against the raw arrays and Parquet, its bytes
per sample (chunks, message indexes, the rest) and the load time. It ends with every target as a
pair and its ratio, for both layouts, and the load average.

It also prints what the data-section CRC (the data-end record's data_section_crc, which info and
repair check, docs/session-format.md "Checksums") would add to a load, measured apart.

Targets: CRC-checked load within 10 % of the unchecked one (issue 18), and the metadata
checksums within it too (finding T15); load ≤ 2.5× np.load, file ≤ 0.7× the raw arrays,
writing ≥ 1 M samples/s (issue 19 item 6); ≥ 50× faster than mcap (per-sample layout: a block
session has a message per chunk, so iter_messages is no longer the slow peer).

Measured since (issue 19 item 6: the chunks read from a memory map under a read lease, the
workers' ufunc buffers at 2048, the counter's order from the uint16 offsets, the headers compared
as bytes; docs/session-format.md, "Load time"), 4 M samples, fresh processes, 10 interleaved
rounds of best of 3 against the reader at 1470097 (scratch script; load average 5.4-5.9, wall
times starved): CPU best 127.6 -> 109.9 ms, median 133.9 -> 116.3 (3.34x -> 2.94x np.load's
39 ms), peak extra memory 186 -> 167 MB; per thread the main 5.2-5.3 -> 4.7 ms, the workers
126-144 -> 104-111 ms (two idle cores: about 57-60 ms against 68-77). This script under
nice -n 10, once before at load average 7 and once after at 7-8 (starved): CPU 0.134 -> 0.130 s
vs np.load's 0.031 / 0.032 s, peak extra memory 1.34x -> 1.26x decoded.

Measured, block revision 3 (the counts row by row, the counter as a base plus uint16 offsets;
docs/session-format.md, "Load time"), 4 M samples, against the reader at 3f9c313 on the same
samples in revision 2 (its layout then). Fresh processes, 8 interleaved rounds of best-of-3 loads
(scratch script beside this one; load average 2.3-2.4, so a load got both cores): wall best 85 ms
(median 90) vs 126 (127), per-round wall ratio to np.load median 2.43x (2.31-2.53) vs 3.46x
(3.41-3.61), CPU 150 ms vs 202 (4.32x vs 5.56x np.load's 36 ms); main thread 5.2 ms vs 10.5, the
idle-2-core estimate (main + workers / 2) 81 ms vs 106 ms (2.2x vs 2.9x). This script, twice
each, alternated with the one at 3f9c313 (load average 4.7-5.2, wall times starved): CPU
0.136 / 0.139 s vs np.load's 0.031 / 0.032 s (4.4x; before 6.0x / 5.5x), file 0.638x (before
0.681x), writing 2.8 / 2.9 M samples/s wall (5.6-5.7 per CPU second; before 6.0 / 5.2 wall, 6.3 /
5.7 per CPU second), peak memory 1.37-1.40x decoded (the 4 MB groups' buffers; 1.12x before).

Measured before, block revision 2 (times as a base plus uint32 offsets), read by its verified summary
(docs/session-format.md, "Load time"), 4 M samples of this session, on a machine busy all session
(load average 10-13 on 2 cores: wall times inflated 3-5x, CPU seconds steadier). Interleaved
fresh processes, four rounds (load average 10.3-11.6): lz4 (the default) 0.681x the raw arrays,
load CPU 0.122-0.163 s = 3.4-3.5x np.load's 0.036-0.037 s (wall 5.2x: 0.50 s vs 0.096 s), the
reader before (7163f5b) 6.6-6.8x; zstd-1 6.3x; uncompressed 2.6-2.7x; revision 1 zstd-3 7.5-7.9x
(before 10.3-10.6x). This script, twice (load average 12.9-13.0, then 11.8-12.7): CPU 0.145 /
0.170 s vs np.load's 0.028 / 0.029 s (5.2x / 5.9x; its codec table 0.129 / 0.117 s, 4.6x /
4.1x), wall 0.566 / 0.633 s vs 0.122 / 0.093 s (4.6x / 6.8x), peak memory 1.10-1.11x decoded
(1.98x before), CRC 0.999x / 0.880x (its CPU 5.9-6.5 ms, 1 %), writing 2.43 / 2.75 M samples/s
(7.3 / 10.4 per CPU second); uncompressed blocks 3.0-3.6x np.load's CPU. np.load's own CPU moves
with the page cache (0.025-0.047 s for the same files on this machine), so compare ratios within
one run only. The wall time two idle cores would give, estimated from each thread's CPU time
(the main thread's 9-10 ms plus half the workers' ~110 ms): ~70 ms, 1.9-2.0x np.load - not
measured idle here. The plain reader ("floor") is no faster than imucal's any more: imucal took
0.72x and 0.85x its wall time in the two runs (1.83x in a third, at load average 14, broken
off). The figures before the block layout (10 M samples, per-sample layout, load
average 9–14): imucal 6.8–7.5× np.load's CPU, its floor 6.6×, the CRC 6 %.
Finding T15, 3.6 M samples (1 h at 1 kHz, per-sample layout, 186 MB; load average 7–11): the
metadata checksums cost about 0.2 ms per load (CPU 0.150–0.162 s checked vs 0.153–0.163 s
unchecked; median of 12 interleaved rounds' wall ratios 0.999×); the data-section CRC 15.6 ms
of CPU, 10 % of the load's CPU, which is why only info and repair check it.

    python bench/bench_store.py [--samples N] [--repeat R] [--rounds K] [--skip-mcap] [--levels 1,3]
Needs pyarrow (pip install '.[bench]').
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import reset_peak, rss_kib  # noqa: E402

WORK = Path(__file__).resolve().parent / "_work"


def arrays_of(n: int) -> tuple[dict, object]:
    from imucal.sim.simulator import SimSettings, simulate

    sim = simulate(SimSettings(scenario="static", seed=1, rate_hz=1000.0, duration_s=n / 990.0 + 5))
    parts = {k: [] for k in ("raw", "counter", "device_time_us", "log_time_ns")}
    got = 0
    for b in sim.blocks():
        for k in parts:
            parts[k].append(getattr(b, k))
        got += len(b.raw)
        if got >= n:
            break
    return {k: np.concatenate(v)[:n] for k, v in parts.items()}, sim.config


WRITE_CPU: list[float] = []
"""CPU seconds of every write() (this process), beside the wall seconds it returns."""


def write(path: Path, arrays: dict, config, compression: str | None, level: int | None,
          layout: str | None = None) -> float:
    """Write a session (``layout`` None: the default); returns seconds (and appends the CPU
    seconds to WRITE_CPU)."""
    from imucal.session import records as mr
    from imucal.session.writer import SessionWriter

    n = len(arrays["raw"])
    if level is not None:
        mr.ZSTD_LEVEL = mr.BLOCK_ZSTD_LEVEL = level
    t0, c0 = time.perf_counter(), time.process_time()
    with SessionWriter(path, config, compression=compression, layout=layout) as w:
        step = 1_000_000
        for i in range(0, n, step):
            s = slice(i, i + step)
            w.write_samples(arrays["raw"][s], arrays["counter"][s], arrays["device_time_us"][s],
                            arrays["log_time_ns"][s])
    WRITE_CPU.append(time.process_time() - c0)
    return time.perf_counter() - t0


def build(n: int, path: Path, parquet: Path, npdir: Path) -> tuple[dict, dict, object]:
    arrays, config = arrays_of(n)
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {f"raw{i}": arrays["raw"][:, i] for i in range(7)}
    cols.update(counter=arrays["counter"], device_time_us=arrays["device_time_us"],
                log_time_ns=arrays["log_time_ns"])
    pq.write_table(pa.table(cols), parquet, compression="zstd")
    npdir.mkdir(exist_ok=True)
    for k, v in arrays.items():
        np.save(npdir / f"{k}.npy", v)
    decoded = sum(a.nbytes for a in arrays.values())
    write_s = write(path, arrays, config, None, None)  # the default: blocks, lz4
    samples_s = write(per_sample(path), arrays, config, None, None, "samples")  # lz4
    return ({"write_s": write_s, "samples_write_s": samples_s, "decoded_bytes": decoded,
             "file_bytes": path.stat().st_size,
             "samples_file_bytes": per_sample(path).stat().st_size,
             "parquet_bytes": parquet.stat().st_size}, arrays, config)


def per_sample(path: Path) -> Path:
    """The same session in the per-sample layout (LZ4), beside the default one."""
    return path.with_name(path.stem + "_samples.mcap")


CHILD = {
    "imucal": """
from imucal.session.reader import read_session
def run(p, pq):
    s = read_session(p)
    return s.samples
""",
    "imucal-nocrc": """
from imucal.session import reader
from imucal.session.reader import read_session
reader._CHECK_CRC = False
def run(p, pq):
    s = read_session(p)
    return s.samples
""",
    "imucal-nometa": """
from imucal.session import integrity
from imucal.session.reader import read_session
def _unchecked(name, values, raw=None):
    return {k: v for k, v in values.items() if k != integrity.METADATA_CRC_KEY}, True
integrity.unseal = _unchecked
def run(p, pq):
    s = read_session(p)
    return s.samples
""",
    "npload": """
import numpy as np
from pathlib import Path
def run(p, pq):
    d = Path(pq).with_suffix('.npy.d')
    a = {k: np.load(d / f'{k}.npy') for k in ('raw', 'counter', 'device_time_us', 'log_time_ns')}
    return len(a['counter'])
""",
    "floor": """
# A plain reader of block chunks: read each chunk (offsets from the summary's chunk index) into
# a buffer it reuses, decompress it, view its arrays (schema.decode_block) and copy each once into
# preallocated arrays, on 2 threads; no CRC, no check of the message header, no handling of other
# records or damage (imucal's reader, which checks all that, now reads faster: it decodes a group
# of chunks at once).
import threading
import numpy as np
from concurrent.futures import ThreadPoolExecutor
from imucal.session import records as mr, schema as ss
def run(p, pq):
    src = mr.PreadFile(p)
    start, _, _ = mr.parse_footer(src)
    chunks = [mr.parse_chunk_index(src.read(body, ln)) for op, body, ln
              in mr.iter_records(src, start, src.size - 8 - mr.FOOTER_SIZE)
              if op == mr.OP_CHUNK_INDEX]
    fields, head = ss.SAMPLE_BLOCK3_FIELDS, ss.MESSAGE_HEADER_SIZE
    sizes = [ss.block_samples(fields, mr._U64.unpack_from(src.read(off + 9 + 16, 8))[0] - head)
             for off, _ in chunks]
    n = sum(sizes)
    out = {"raw": np.empty((n, 7), "<i2"), "counter": np.empty(n, "<u4"),
           "device_time_us": np.empty(n, "<u8"), "log_time": np.empty(n, "<u8")}
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    local = threading.local()
    def one(i):
        off, ln = chunks[i]
        if not hasattr(local, "raw"):
            local.raw = np.empty(max(l for _, l in chunks), np.uint8)
        ch = mr.parse_chunk(src.read_into(off + 9, ln - 9, local.raw))
        data = mr.decompress(ch.data, ch.compression, ch.uncompressed_size)
        cols = ss.decode_block(fields, memoryview(data)[head:])
        a, b = starts[i], starts[i] + sizes[i]
        np.add(cols["counter_offset"], cols["counter_base"], out=out["counter"][a:b],
               casting="unsafe")
        np.add(cols["device_time_offset_us"], cols["device_time_base_us"],
               out=out["device_time_us"][a:b])
        np.add(cols["log_time_offset_ns"], cols["log_time_base_ns"], out=out["log_time"][a:b])
        out["raw"][a:b] = cols["counts"]  # revision 3: the counts row by row
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(one, range(len(chunks))))
    src.close()
    return n
""",
    "mcap": """
from mcap.reader import make_reader
def run(p, pq):
    n = 0
    with open(p, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
    return n
""",
    "parquet": """
import pyarrow.parquet as pq_
def run(p, pq):
    t = pq_.read_table(pq)
    arrays = {c: t[c].to_numpy() for c in t.column_names}
    return len(arrays['counter'])
""",
}


def child(kind: str, path: str, parquet: str, repeat: int) -> None:
    ns: dict = {}
    exec(CHILD[kind], ns)
    base = rss_kib("VmRSS")
    reset_peak()
    times, cpu = [], []
    n = 0
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        n = ns["run"](path, parquet)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    peak = rss_kib("VmHWM")
    print(json.dumps({"n": n, "best_s": min(times), "median_s": float(np.median(times)),
                      "cpu_s": min(cpu), "peak_extra_bytes": (peak - base) * 1024}))


def measure(kind: str, path: Path, parquet: Path, repeat: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", kind, str(path), str(parquet),
                          str(repeat)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def file_parts(path: Path) -> dict[str, int]:
    """Bytes of a session file by kind of top-level record: chunks, message indexes, the rest."""
    from imucal.session import records as mr

    data = path.read_bytes()
    out = {"chunks": 0, "message indexes": 0, "the rest": 2 * len(mr.MAGIC)}
    pos = len(mr.MAGIC)
    while pos + mr.RECORD_HEADER_SIZE <= len(data) - len(mr.MAGIC):
        op, length = mr._REC_HEAD.unpack_from(data, pos)
        kind = {mr.OP_CHUNK: "chunks", mr.OP_MESSAGE_INDEX: "message indexes"}.get(op, "the rest")
        out[kind] += mr.RECORD_HEADER_SIZE + length
        pos += mr.RECORD_HEADER_SIZE + length
    return out


def crc_seconds(path: Path) -> float:
    """CPU seconds (this thread, best of 3) to CRC-32 every chunk's decompressed records, as the
    reader does: the check's cost measured apart from the load, so less shaken by other jobs."""
    from imucal.session import records as mr

    src = mr.PreadFile(path)
    start, _, _ = mr.parse_footer(src)
    data = []
    for op, body, ln in mr.iter_records(src, start, src.size - 8 - mr.FOOTER_SIZE):
        if op == mr.OP_CHUNK_INDEX:
            off, length = mr.parse_chunk_index(src.read(body, ln))
            ch = mr.parse_chunk(memoryview(src.read(off + 9, length - 9)))
            data.append(mr.decompress(ch.data, ch.compression, ch.uncompressed_size))
    src.close()
    best = float("inf")
    for _ in range(3):
        t0 = time.thread_time()
        for d in data:
            mr.crc32(d)
        best = min(best, time.thread_time() - t0)
    return best


def data_crc_seconds(path: Path) -> float:
    """CPU seconds (this thread, best of 3) of the data-section CRC as ``imucal info`` computes
    it (integrity.data_section_crc: the bytes before the data-end record, read in 8 MB blocks
    from the page cache, and their CRC-32)."""
    from imucal.session import integrity
    from imucal.session import records as mr
    from imucal.session.reader import _Reader

    src = mr.PreadFile(path)
    r = _Reader(src, path)
    r.read_summary()
    r.walk(src.size, 1)
    at, want = r.data_end or (0, 0)
    best = float("inf")
    for _ in range(3):
        t0 = time.thread_time()
        got = integrity.data_section_crc(src, at)
        best = min(best, time.thread_time() - t0)
    src.close()
    assert want and got == want, (got, want)
    return best


def verdict(value: float, target: float, below: bool = True) -> str:
    ok = value <= target if below else value >= target
    return f"(target {'≤' if below else '≥'} {target:g}: {'met' if ok else 'NOT met'})"


def main() -> None:
    import os

    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-mcap", action="store_true", help="skip the slow mcap iteration")
    ap.add_argument("--levels", default="1,3", help="zstd levels to measure")
    ap.add_argument("--rounds", type=int, default=4,
                    help="interleaved rounds of the load measurements (best of all is kept)")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        kind, path, parquet, repeat = a.child
        child(kind, path, parquet, int(repeat))
        return
    from imucal.session import records as mr
    from imucal.session.writer import BLOCK_COMPRESSION

    load0 = os.getloadavg()
    WORK.mkdir(exist_ok=True)
    n = a.samples
    path, parquet = WORK / f"store_{n}.mcap", WORK / f"store_{n}.parquet"
    b, arrays, config = build(n, path, parquet, parquet.with_suffix(".npy.d"))
    raw_b = b["decoded_bytes"]
    print(f"session: {n:,} samples (simulated, static, 1 kHz); raw arrays (raw, counter, "
          f"device_time_us, log_time_ns) {raw_b / 1e6:.0f} MB = {raw_b / n:.0f} B/sample")
    # loads, interleaved so that machine load hits all alike; "imucal" reads the default
    # layout (blocks, lz4), "samples" the same session in the per-sample layout (lz4)
    kinds = ["imucal", "samples", "imucal-nocrc", "imucal-nometa", "floor", "npload", "parquet"]
    where = {k: path for k in kinds} | {"samples": per_sample(path)}
    res: dict[str, list] = {k: [] for k in kinds}
    for _ in range(a.rounds):
        for k in kinds:
            res[k].append(measure("imucal" if k == "samples" else k, where[k], parquet,
                                  a.repeat))
    best = {k: min(r["best_s"] for r in v) for k, v in res.items()}
    med = {k: float(np.median([r["best_s"] for r in v])) for k, v in res.items()}
    cpu = {k: min(r["cpu_s"] for r in v) for k, v in res.items()}
    for k, v in res.items():
        assert v[0]["n"] == n, (k, v[0]["n"])
        print(f"  {k:13s} load best {best[k]:.3f} s (median of rounds {med[k]:.3f}), CPU "
              f"{cpu[k]:.3f} s, peak extra memory {v[0]['peak_extra_bytes'] / 1e6:.0f} MB "
              f"({v[0]['peak_extra_bytes'] / raw_b:.2f}× decoded)")
    # the mcap library's iterator over the per-sample session (a block session has a message
    # per chunk: nothing slow to iterate)
    m = None if a.skip_mcap else measure("mcap", per_sample(path), parquet, 1)
    # layouts and codecs: size, write and read speed of each
    levels = [int(x) for x in a.levels.split(",") if x.strip()]
    default_levels = mr.ZSTD_LEVEL, mr.BLOCK_ZSTD_LEVEL
    # written and loaded codec by codec in interleaved rounds, so machine load hits all alike
    codecs = ([("samples", "lz4", None), ("samples", "zstd", 1), ("blocks", "", None),
               ("blocks", "lz4", None)] + [("blocks", "zstd", lv) for lv in levels])
    files = [WORK / f"store_{n}_{lay}_{comp or 'none'}{level or ''}.mcap"
             for lay, comp, level in codecs]
    WRITE_CPU.clear()
    write_s = [min(w) for w in zip(*[[write(p, arrays, config, comp, level, lay)
                                       for p, (lay, comp, level) in zip(files, codecs,
                                                                        strict=True)]
                                      for _ in range(2)], strict=True)]
    write_cpu = [min(WRITE_CPU[i], WRITE_CPU[i + len(codecs)]) for i in range(len(codecs))]
    mr.ZSTD_LEVEL, mr.BLOCK_ZSTD_LEVEL = default_levels
    loads = list(zip(*[[measure("imucal", p, parquet, a.repeat) for p in files]
                       for _ in range(a.rounds)], strict=True))
    load_s = [min(r["best_s"] for r in m) for m in loads]
    load_cpu = [min(r["cpu_s"] for r in m) for m in loads]
    table = []
    for p, (lay, comp, level), ws, wc, ls, lc in zip(files, codecs, write_s, write_cpu, load_s,
                                                      load_cpu, strict=True):
        name = f"{lay} {(comp or 'none') if level is None else f'zstd-{level}'}"
        table.append((name, p.stat().st_size, n / ws, ls, file_parts(p), n / wc, lc))
        p.unlink()
    load1 = os.getloadavg()

    print(f"\ntargets (issue 19 item 6, issue 18), load average {load0[0]:.1f} at the start, "
          f"{load1[0]:.1f} at the end ({os.cpu_count()} cores); the default layout (blocks, "
          f"{BLOCK_COMPRESSION}) beside the per-sample one (lz4):")
    for k, what in (("imucal", "blocks "), ("samples", "samples")):
        r_load = best[k] / best["npload"]
        print(f"  load   {what} {best[k]:.3f} s vs np.load {best['npload']:.3f} s of the same "
              f"arrays: {r_load:.2f}× {verdict(r_load, 2.5)}; median of rounds "
              f"{med[k] / med['npload']:.2f}×; CPU (all threads) {cpu[k]:.3f} s vs "
              f"{cpu['npload']:.3f} s: {cpu[k] / cpu['npload']:.2f}×")
    print("         (np.load runs on one core, imucal on two: on an idle 2-core machine the "
          "wall ratio is about half the CPU ratio)")
    print(f"         blocks against a plain reader (chunk by chunk, one copy, 2 threads, no "
          f"checks: {best['floor']:.3f} s, {best['floor'] / best['npload']:.2f}× np.load, CPU "
          f"{cpu['floor']:.3f} s): {best['imucal'] / best['floor']:.2f}× its time")
    r_crc = best["imucal"] / best["imucal-nocrc"]
    print(f"  CRC    checked {best['imucal']:.3f} s vs unchecked {best['imucal-nocrc']:.3f} s: "
          f"{r_crc:.3f}× {verdict(r_crc, 1.10)}")
    crc_s = crc_seconds(path)
    print(f"         the CRC-32 of every chunk's records alone takes {crc_s * 1e3:.1f} ms of CPU in this "
          f"process = {crc_s / best['imucal']:.1%} of the checked load (steadier than the ratio)")
    r_meta = best["imucal"] / best["imucal-nometa"]
    print(f"         metadata checksums: checked {best['imucal']:.3f} s vs unchecked "
          f"{best['imucal-nometa']:.3f} s: {r_meta:.3f}× {verdict(r_meta, 1.10)}; CPU "
          f"{cpu['imucal']:.3f} s vs {cpu['imucal-nometa']:.3f} s")
    data_s = data_crc_seconds(path)
    print(f"         data-section CRC (info and repair, not a load): {data_s * 1e3:.1f} ms of CPU "
          f"for {path.stat().st_size / 1e6:.0f} MB = {data_s / cpu['imucal']:.1%} of the load's "
          f"CPU, {data_s / best['imucal']:.1%} of its best wall time")
    pq_size = b["parquet_bytes"]
    for size, what in ((b["file_bytes"], "blocks "), (b["samples_file_bytes"], "samples")):
        print(f"  file   {what} {size / 1e6:.1f} MB vs raw arrays {raw_b / 1e6:.1f} MB: "
              f"{size / raw_b:.3f}× {verdict(size / raw_b, 0.7)}; vs Parquet (zstd) "
              f"{pq_size / 1e6:.1f} MB: {size / pq_size:.2f}× (Parquet/raw {pq_size / raw_b:.2f}×)")
    for name, key in (("blocks ", "blocks " + BLOCK_COMPRESSION),
                      ("samples", "samples lz4")):
        rows = [t for t in table if t[0] == key]
        first = b["write_s"] if name == "blocks " else b["samples_write_s"]
        rate = max([n / first] + [t[2] for t in rows])
        per_cpu = max([t[5] for t in rows], default=float("nan"))
        print(f"  write  {name} {rate / 1e6:.2f} M samples/s "
              f"{verdict(rate / 1e6, 1.0, below=False)} ({per_cpu / 1e6:.2f} M samples per "
              "CPU second: the wall rate on a machine whose other jobs leave a core free)")
    print(f"  vs Parquet load: blocks {best['imucal']:.3f} s, samples {best['samples']:.3f} s vs "
          f"{best['parquet']:.3f} s: {best['imucal'] / best['parquet']:.2f}× and "
          f"{best['samples'] / best['parquet']:.2f}× the time")
    if m is not None:
        r_mcap = m["best_s"] / best["samples"]
        print(f"  vs mcap iter_messages {m['best_s']:.2f} s (per-sample layout): {r_mcap:.0f}× faster "
              f"{verdict(r_mcap, 50, below=False)}")
    print("\nlayouts and chunk compression (file/raw target ≤ 0.70, write ≥ 1.0 M samples/s; "
          "load against the np.load above):")
    print("  layout codec    file/raw  file/parquet  B/sample: chunks + msg index + rest  "
          "write M/s (per CPU s)  load s  load/np.load  load CPU s (/np.load)")
    for name, fsize, rate, load_s, parts, cpu_rate, load_c in table:
        print(f"  {name:15s}  {fsize / raw_b:8.3f}  {fsize / pq_size:12.2f}  "
              f"{parts['chunks'] / n:16.2f} + {parts['message indexes'] / n:9.2f} + "
              f"{parts['the rest'] / n:4.2f}  {rate / 1e6:9.2f} ({cpu_rate / 1e6:5.2f})      "
              f"{load_s:6.3f}  {load_s / best['npload']:12.2f}  {load_c:10.3f} "
              f"({load_c / cpu['npload']:.2f})")
    print("  (per-sample: a message index entry of 16 B per sample, outside the compressed "
          "chunks by the MCAP spec, is 0.47× the raw arrays on its own; blocks: one entry per "
          "chunk)")


if __name__ == "__main__":
    main()
