"""CPU cost of `imucal capture --live` at 1 kHz against the same capture without it
(target: ≤ +5 % of one core), with no viewer and with a viewer subscribed to every channel.

Each configuration is a simulated 1 kHz capture run as the user runs it (`python -m imucal
capture --source sim --rate 1000 …`). Its CPU time (every thread of the process: the scheduler's run
time from /proc/PID/task/*/schedstat) is read over a steady window: from ``--settle`` s after the view
started (or, with a viewer, after the viewer subscribed) for ``--window`` s, so start-up
(imports, loading the compiled filter) and shut-down are not in it. The viewer is
imucal.live.client.FoxgloveClient in a process of its own: its CPU is not counted (a real
viewer runs elsewhere) and it does not share the capture's interpreter. The three
configurations run interleaved (off, no viewer, viewer; off, …) ``--repeats`` times, so a
change in the machine's load hits all three; the figures are medians with their spread
(min–max) and the paired difference (each repeat's --live run minus that repeat's plain run).
The CPU is also split by thread (the capture's main thread, the view's thread, the SDK's
sending threads): on a shared machine the main thread's share moves by several points from
run to run, the view's threads much less. Also prints the load average and the viewer's
received fraction and latency.

    python bench/bench_live.py [--repeats 5] [--window 8] [--settle 2.5]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MODES = ("off", "alone", "viewer")
LABEL = {"off": "without --live", "alone": "--live, no viewer", "viewer": "--live, viewer on all"}

CLIENT = r"""
import json, sys
import numpy as np
from imucal.live import messages as lm
from imucal.live.client import FoxgloveClient
import time
c = FoxgloveClient(sys.argv[1], expect=(lm.RAW_TOPIC, lm.SI_TOPIC, lm.TF_TOPIC, lm.STATUS_TOPIC))
print("subscribed", flush=True)
t0, w0 = time.process_time(), time.monotonic()
c.wait_closed(120)
cpu = 100 * (time.process_time() - t0) / (time.monotonic() - w0)
c.close()
raw = c.topic(lm.RAW_TOPIC)
from imucal.session import schema as ss
got = np.frombuffer(b"".join(raw.payloads), ss.SAMPLE_PAYLOAD)["counter"]
recv = np.array(raw.recv_time_ns)
lat = (recv - np.array(raw.log_time_ns)) / 1e6
steady = lat[recv > c.subscribed_ns + 500_000_000]
si = np.frombuffer(b"".join(c.topic(lm.SI_TOPIC).payloads), lm.SI_PAYLOAD)["counter"]
json.dump({"counters": got.tolist(), "si_counters": si.tolist(),
           "lat_median": float(np.median(steady)), "lat_p99": float(np.percentile(steady, 99)),
           "lat_max": float(steady.max()), "viewer_cpu": cpu}, sys.stdout)
"""


def threads_cpu(pid: int) -> dict[tuple[int, str], float]:
    """CPU seconds of each thread of ``pid`` so far: the scheduler's exact run time
    (schedstat), not the clock-tick samples of stat's utime/stime, which miss a thread that
    wakes for a fraction of a tick between two ticks (as the view's thread does)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            st = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            run_ns = int(Path(f"/proc/{pid}/task/{tid}/schedstat").read_text().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            continue
        name = st[st.index("(") + 1:st.rindex(")")]
        out[(int(tid), name)] = run_ns * 1e-9
    return out


def run(mode: str, out: Path, settle: float, window: float) -> dict:
    """One capture; its CPU over the steady window, % of one core, by thread group."""
    out.unlink(missing_ok=True)  # a capture never replaces a recording
    duration = settle + window + 4.0
    cmd = [sys.executable, "-m", "imucal", "capture", "--source", "sim", "--rate", "1000",
           "--duration", f"{duration:g}", "-o", str(out)]
    if mode != "off":
        cmd += ["--live", "--live-port", "0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = None
    assert p.stdout is not None
    if mode == "off":
        # the plain capture prints nothing before it ends: wait out its start-up (imports,
        # opening the session) as long as --live's start-up takes, roughly
        time.sleep(1.5)
    else:
        for line in p.stdout:
            m = re.search(r"ws://[\d.]+:\d+", line)
            if m:
                if mode == "viewer":
                    client = subprocess.Popen([sys.executable, "-c", CLIENT, m.group(0)],
                                              stdout=subprocess.PIPE, text=True)
                    assert client.stdout is not None
                    client.stdout.readline()
                break
    time.sleep(settle)
    load = os.getloadavg()[0]
    a, t0 = threads_cpu(p.pid), time.monotonic()
    time.sleep(window)
    b, span = threads_cpu(p.pid), time.monotonic() - t0
    _, err = p.communicate()
    if p.returncode != 0:
        raise SystemExit(f"capture failed: {err}")
    groups = {"main": 0.0, "view": 0.0, "sdk": 0.0}
    for k, v in b.items():
        d = 100 * (v - a.get(k, 0.0)) / span
        groups["main" if k[0] == p.pid else "sdk" if "tokio" in k[1] else "view"] += d
    res = {"total": sum(groups.values()), **groups, "load": load}
    if client is not None:
        from imucal.session.reader import read_session

        info = json.loads(client.communicate(timeout=60)[0])
        got = np.array(info.pop("counters"), np.int64)
        si = np.array(info.pop("si_counters"), np.int64)
        s = read_session(out)
        after = s.counter[s.counter >= got.min()]
        res.update(info, fraction=float(np.isin(after, got).mean()),
                   si_fraction=float(np.isin(after, si).mean()))
    return res


def spread(v: list[float]) -> str:
    return f"{np.median(v):6.2f} % ({min(v):.2f}–{max(v):.2f})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--window", type=float, default=8.0)
    ap.add_argument("--settle", type=float, default=2.5)
    a = ap.parse_args()
    runs: dict[str, list[dict]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.mcap"
        run("alone", out, 0.5, 0.5)  # compile the live filter once, outside the measurement
        for _ in range(a.repeats):
            for mode in MODES:  # interleaved, so that a change in the machine's load hits all
                runs[mode].append(run(mode, out, a.settle, a.window))
    loads = [r["load"] for m in MODES for r in runs[m]]
    print(f"1 kHz simulated capture, CPU over a steady {a.window:g} s window, % of one core: "
          f"median (min–max) of {a.repeats} interleaved repeats; load average "
          f"{min(loads):.1f}–{max(loads):.1f} on {os.cpu_count()} cores")
    for mode in MODES:
        r = runs[mode]
        line = f"  {LABEL[mode]:23s} {spread([x['total'] for x in r])}"
        if mode != "off":
            diff = [x["total"] - o["total"] for x, o in zip(r, runs["off"], strict=True)]
            line += (f"   paired {np.median(diff):+.2f} % ({min(diff):+.2f}…{max(diff):+.2f}; "
                     "target ≤ +5 %)")
        print(line)
        print(f"      main thread {spread([x['main'] for x in r])}, view's thread "
              f"{spread([x['view'] for x in r])}, SDK threads {spread([x['sdk'] for x in r])}")
    for x in runs["viewer"]:
        print(f"  viewer received {100 * x['fraction']:.2f} % of /imu/raw and "
              f"{100 * x['si_fraction']:.2f} % of /imu/si after subscribing; latency median "
              f"{x['lat_median']:.1f} ms, p99 {x['lat_p99']:.1f} ms, max {x['lat_max']:.1f} ms; "
              f"the viewer's own CPU {x['viewer_cpu']:.1f} % of one core (not counted; on this "
              "machine it competes with the capture)")
    every = " ".join(f"{m}={[round(x['total'], 2) for x in runs[m]]}" for m in MODES)
    print(f"  ({time.strftime('%Y-%m-%d %H:%M')}; every run, total %: {every})")


if __name__ == "__main__":
    main()
