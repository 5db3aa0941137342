"""CPU cost of `imucal capture --live` at 1 kHz against the same capture without it
(target: ≤ 5 % of one core), with no viewer and with a viewer subscribed to every channel.

Each configuration is a simulated 1 kHz capture run as the user runs it (`python -m imucal
capture --source sim --rate 1000 …`), at two durations; the CPU time (user + system, from the
process's rusage) of the longer minus that of the shorter, over the difference in duration, is
the steady cost per second of capture: start-up (imports, compiling or loading the filter)
cancels out. The viewer is imucal.live.client.FoxgloveClient in this process, so its own
CPU is not counted (a real viewer runs elsewhere). Also prints the viewer's received fraction
and latency.

    python bench/bench_live.py [--short 3] [--long 13] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def run(duration: float, live: str, out: Path) -> tuple[float, dict]:
    """CPU seconds of one capture; ``live``: "" (off), "alone" (no viewer) or "viewer"."""
    out.unlink(missing_ok=True)  # a capture never replaces a recording
    cmd = [sys.executable, "-m", "imucal", "capture", "--source", "sim", "--rate", "1000",
           "--duration", str(duration), "-o", str(out)]
    if live:
        cmd += ["--live", "--live-port", "0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = None
    info: dict = {}
    if live == "viewer":
        from imucal.live import messages as lm
        from imucal.live.client import FoxgloveClient

        for line in p.stdout:
            m = re.search(r"ws://[\d.]+:\d+", line)
            if m:
                client = FoxgloveClient(m.group(0), expect=(lm.RAW_TOPIC, lm.SI_TOPIC,
                                                            lm.TF_TOPIC, lm.STATUS_TOPIC))
                break
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read()
    if p.returncode != 0:
        raise SystemExit(f"capture failed: {err}")
    if client is not None:
        from imucal.live import messages as lm
        from imucal.session import schema as ss
        from imucal.session.reader import read_session

        client.wait_closed(5)
        client.close()
        raw = client.topic(lm.RAW_TOPIC)
        got = np.frombuffer(b"".join(raw.payloads), ss.SAMPLE_PAYLOAD)["counter"]
        s = read_session(out)
        after = s.counter >= got.min()
        recv = np.array(raw.recv_time_ns)
        lat = (recv - np.array(raw.log_time_ns)) / 1e6
        steady = lat[recv > client.subscribed_ns + 500_000_000]
        info = {"fraction": float(np.isin(s.counter[after], got).mean()),
                "lat_median": float(np.median(steady)), "lat_p99": float(np.percentile(steady, 99)),
                "lat_max": float(lat.max())}
    return ru.ru_utime + ru.ru_stime, info


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--short", type=float, default=3.0)
    ap.add_argument("--long", type=float, default=13.0)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    span = a.long - a.short
    per_s: dict[str, list[float]] = {"": [], "alone": [], "viewer": []}
    infos = []
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.mcap"
        run(1.0, "alone", out)  # compile the live filter once, outside the measurement
        for _ in range(a.repeats):
            for live in per_s:  # interleaved, so that a change in the machine's load hits all
                c_short, _ = run(a.short, live, out)
                c_long, info = run(a.long, live, out)
                per_s[live].append((c_long - c_short) / span)
                if info:
                    infos.append(info)
    base = float(np.median(per_s[""]))
    print(f"1 kHz simulated capture, steady CPU per second of capture (median of {a.repeats}; "
          f"{a.long:g} s − {a.short:g} s runs; load average {os.getloadavg()[0]:.1f}):")
    print(f"  without --live          {100 * base:6.2f} % of one core")
    for live, label in (("alone", "--live, no viewer"), ("viewer", "--live, viewer on all")):
        v = float(np.median(per_s[live]))
        print(f"  {label:23s} {100 * v:6.2f} % of one core: +{100 * (v - base):.2f} % of one "
              f"core ({v / base:.2f}× the capture alone; target ≤ +5 %)")
    for i in infos:
        print(f"  viewer received {100 * i['fraction']:.2f} % of the samples after subscribing; "
              f"latency median {i['lat_median']:.1f} ms, p99 {i['lat_p99']:.1f} ms, "
              f"max {i['lat_max']:.1f} ms")
    runs = " ".join(f"{k or 'off'}={[round(100 * x, 2) for x in v]}" for k, v in per_s.items())
    print(f"  ({time.strftime('%Y-%m-%d %H:%M')}; every run, %: {runs})")


if __name__ == "__main__":
    main()
