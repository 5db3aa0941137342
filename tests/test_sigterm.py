"""SIGTERM is Ctrl-C (docs/conventions.md §3; session 12 T12-2): what `timeout`, systemd,
`docker stop` and batch schedulers send. Every command removes its hidden ``.NAME.XXXX.part.*``
temporaries, prints the one ``imucal: interrupted; …`` line and exits with 143 (128 + SIGTERM;
Ctrl-C: 130); a timed or guided capture cut by it is interrupted (the fraction done, non-zero
exit), an open-ended one stopped (exit 0), as by Ctrl-C. Real signals to real processes; the
signal is sent when a known point is reached (a flag file), not after a guessed sleep."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from imucal.session.reader import read_session

ROOT = Path(__file__).resolve().parents[1]
STATIC = ROOT / "sample_logs" / "static.mcap"
HALF_WRITTEN = ("imucal: interrupted; no output is left half-written: each one is renamed into "
                "place only when complete\n")

_HOLD = textwrap.dedent("""
    import contextlib, sys, time
    from pathlib import Path
    import imucal.io.output as output
    real, flag = output.atomic_output, Path(sys.argv.pop(1))

    @contextlib.contextmanager
    def held(path, *args, **kwargs):  # the output written, not yet renamed into place:
        with real(path, *args, **kwargs) as tmp:  # the signal comes while its
            yield tmp  # temporary holds every byte
            Path(f"{flag}.new").write_text(str(Path(tmp).resolve()))
            Path(f"{flag}.new").rename(flag)
            time.sleep(120)

    output.atomic_output = held
    from imucal.__main__ import main
    sys.argv[0] = "imucal"
    main()
""")
"""``python -c _HOLD FLAG ARGS…``: ``imucal ARGS`` whose first output, once written to its
temporary, waits there (FLAG names the temporary) for the test's signal."""


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("IMUCAL_DEBUG", None)
    return env


def _start(args: list[str], **kw) -> subprocess.Popen:
    """A fresh process with the default signal dispositions (as a shell or systemd starts one)."""
    def defaults() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)  # (a test run under nohup ignores it)

    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=_env(), preexec_fn=defaults,
                            cwd=kw.get("cwd"))


def _wait_for(check, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not check():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"ended before the signal ({proc.returncode}):\n{out}\n{err}")
        assert time.monotonic() - t0 < timeout_s, "the known point was never reached"
        time.sleep(0.02)


def _held_run(tmp_path: Path, sig: int, *args: str) -> tuple[subprocess.CompletedProcess, Path]:
    flag = tmp_path / "flag"
    proc = _start([sys.executable, "-c", _HOLD, str(flag), *args], cwd=tmp_path)
    _wait_for(flag.exists, proc)
    tmp = Path(flag.read_text())
    assert tmp.exists() and tmp.name.startswith(".") and ".part" in tmp.name
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    flag.unlink()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), tmp


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".part" in p.name)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130),
                                           (signal.SIGHUP, 129)])
@pytest.mark.parametrize("command", ["export", "report", "simulate"])
def test_a_signal_while_an_output_is_written_leaves_no_temporary(tmp_path, sig, code, command):
    """Before: SIGTERM killed export/report/simulate with no line (rc −15) and left their
    hidden temporaries (12–42 MB each) in the output folder; Ctrl-C cleaned up (rc 130)."""
    out = {"export": "x.csv", "report": "r.csv", "simulate": "s.mcap"}[command]
    args = {"export": ["export", str(STATIC), "-o", out],
            "report": ["report", str(STATIC), "-o", out],
            "simulate": ["simulate", "static", "-o", out, "--duration", "20"]}[command]
    proc, tmp = _held_run(tmp_path, sig, *args)
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    assert proc.stderr == HALF_WRITTEN
    assert not tmp.exists() and _leftovers(tmp_path) == []
    assert not (tmp_path / out).exists()


def test_sigterm_keeps_the_file_an_output_would_have_replaced(tmp_path):
    """The old export stays as it was: the new one never reached its name."""
    old = tmp_path / "x.csv"
    first = subprocess.run([sys.executable, "-m", "imucal", "export", str(STATIC), "-o",
                            str(old)], capture_output=True, text=True, env=_env(), timeout=120)
    assert first.returncode == 0, first.stderr
    before = old.read_bytes()
    proc, _ = _held_run(tmp_path, signal.SIGTERM, "export", str(STATIC), "-o", "x.csv")
    assert proc.returncode == 143 and proc.stderr == HALF_WRITTEN
    assert old.read_bytes() == before and _leftovers(tmp_path) == []


def _capture(tmp_path: Path, sig: int, *args: str) -> tuple[subprocess.CompletedProcess, Path]:
    """A simulated capture, signalled once its file holds samples (a first flush: > 4 kB)."""
    out = tmp_path / "c.mcap"
    proc = _start([sys.executable, "-m", "imucal", "capture", "--source", "sim", *args,
                   "-o", str(out)])
    _wait_for(lambda: out.exists() and out.stat().st_size > 4096, proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), out


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130),
                                           (signal.SIGHUP, 129)])
def test_a_timed_capture_cut_by_a_signal_is_interrupted_with_the_fraction_done(tmp_path, sig,
                                                                               code):
    """Before: SIGTERM ended a `--duration 60` capture at 3 s as "stopped", exit 0, like a
    complete one; Ctrl-C said "interrupted … (646 samples, 3.2 of 60 s)", exit 130. SIGHUP
    (the SSH session to the board dropped, T12-2 addendum) killed it: no line, rc −1, the file
    left unclosed ("the recording was not closed … imucal repair"), up to a second lost."""
    proc, out = _capture(tmp_path, sig, "--rate", "200", "--duration", "600")
    s = read_session(out)
    assert not s.truncated and s.samples > 0
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    assert proc.stdout.rstrip().endswith("pose(s); interrupted"), proc.stdout
    done = proc.stderr.split(" samples, ")[1].split(" of 600 s")[0]
    assert 0 < float(done) < 600
    assert proc.stderr == (f"imucal: interrupted; the capture so far is saved in {out} "
                           f"({s.samples:,} samples, {done} of 600 s), a complete file\n")


@pytest.mark.parametrize(("sig", "how"), [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "Ctrl-C"),
                                          (signal.SIGHUP, "SIGHUP")])
def test_an_open_ended_capture_is_stopped_by_a_signal(tmp_path, sig, how):
    """Without an end, the signal is the stop button: a complete file, exit 0."""
    proc, out = _capture(tmp_path, sig, "--rate", "200")
    s = read_session(out)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.rstrip().endswith(f"pose(s); stopped ({how})"), proc.stdout
    assert not s.truncated and f"{s.samples:,} samples" in proc.stdout


def test_a_guided_capture_cut_by_sigterm_names_the_poses_done(tmp_path):
    proc, out = _capture(tmp_path, signal.SIGTERM, "--rate", "200", "--guided",
                         "multi-position", "--scenario", "multi-position",
                         "--samples-per-pose", "200", "--speed", "5")
    s = read_session(out)
    assert proc.returncode == 143, (proc.stdout, proc.stderr)
    assert proc.stderr.startswith(f"imucal: interrupted; the capture so far is saved in {out} "
                                  f"({s.samples:,} samples, ")
    assert proc.stderr.endswith(" of 26 poses), a complete file\n"), proc.stderr


_SLOW_IMPORT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    flag = Path(sys.argv.pop(1))

    class Slow:  # holds the import of imucal.cli (numpy, Typer …) until the signal comes
        def find_spec(self, name, path=None, target=None):
            if name == "imucal.cli":
                flag.touch()
                time.sleep(120)
            return None

    sys.meta_path.insert(0, Slow())
    sys.argv[0] = "imucal"
    from imucal.__main__ import main
    main()
""")


def test_sigterm_while_the_command_is_imported_is_one_line_too(tmp_path):
    """A signal before any command runs (the interpreter importing the CLI): one line, 143."""
    flag = tmp_path / "flag"
    proc = _start([sys.executable, "-c", _SLOW_IMPORT, str(flag), "info", str(STATIC)])
    _wait_for(flag.exists, proc)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and out == "" and err == HALF_WRITTEN, err


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_an_ignored_signal_stays_ignored(name):
    """A parent that set SIGTERM or SIGHUP ignored (``nohup imucal capture …``: the capture goes
    on when the terminal goes) keeps it so: imucal installs its handler only over the
    default, and an in-process run puts the default back."""
    code = (f"import signal\nfrom imucal.errors import install_sigterm, restore_sigterm\n"
            f"s, other = signal.{name}, ({{signal.SIGTERM, signal.SIGHUP}} - {{signal.{name}}}).pop()\n"
            "signal.signal(other, signal.SIG_DFL)\n"
            "signal.signal(s, signal.SIG_IGN)\nb = install_sigterm()\n"
            "assert s not in b and signal.getsignal(s) == signal.SIG_IGN\n"
            "assert b == {other: signal.SIG_DFL} and signal.getsignal(other) != signal.SIG_DFL\n"
            "restore_sigterm(b)\nassert signal.getsignal(other) == signal.SIG_DFL\n"
            "signal.signal(s, signal.SIG_DFL)\nb = install_sigterm()\n"
            "assert b == {s: signal.SIG_DFL, other: signal.SIG_DFL}\n"
            "assert signal.getsignal(s) != signal.SIG_DFL\n"
            "restore_sigterm(b)\nassert signal.getsignal(s) == signal.SIG_DFL\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_env(), timeout=60)
    assert proc.returncode == 0, proc.stderr


_WORKER_TASK = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, {root!r})
    from pathlib import Path

    def task(path):
        from imucal.io.output import atomic_output
        with atomic_output(path) as tmp:
            Path(tmp).write_text("half")
            Path(path + ".pid").write_text(f"{{os.getpid()}} {{tmp}}")
            time.sleep(120)

    if __name__ == "__main__":
        import signal
        from distributed import Client
        from imucal.batch.runner import start_local_cluster
        from imucal.batch.worker_signals import CleanUpOnTerm

        out = sys.argv[1]
        cluster = start_local_cluster(1)
        client = Client(cluster)
        client.register_plugin(CleanUpOnTerm())
        client.submit(task, out, retries=0, pure=False)
        while not os.path.exists(out + ".pid"):
            time.sleep(0.05)
        pid, tmp = Path(out + ".pid").read_text().split(" ", 1)
        os.kill(int(pid), signal.SIGTERM)  # as systemd stops every process of a service
        t0 = time.monotonic()
        while os.path.exists(tmp) and time.monotonic() - t0 < 20:
            time.sleep(0.05)
        print("left" if os.path.exists(tmp) else "removed", tmp)
        client.close()
        cluster.close()
""")


def test_a_batch_worker_stopped_by_sigterm_removes_its_temporaries(tmp_path):
    """A batch's reports are written in Dask worker processes, whose tasks run in threads no
    signal reaches: SIGTERM (the nanny's when the interrupted batch closes its cluster,
    systemd's to every process) killed the worker with the report's temporary left behind."""
    script = tmp_path / "worker_sigterm.py"
    script.write_text(_WORKER_TASK.format(root=str(ROOT)))
    proc = subprocess.run([sys.executable, str(script), str(tmp_path / "r.html")],
                          capture_output=True, text=True, env=_env(), timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("removed "), proc.stdout
    assert _leftovers(tmp_path) == [] and not (tmp_path / "r.html").exists()


@pytest.mark.parametrize("force", [False, True])
def test_sighup_with_the_terminal_gone_still_closes_the_capture(tmp_path, force):
    """The SSH session dropped: SIGHUP comes and the terminal is gone (writes to it fail with
    EIO). The file is closed complete all the same, in its place (a --force capture cut short
    beside the old one, NAME.interrupted.mcap, the old kept: T12-8), and the exit code says
    interrupted (129). Before: the live
    display's end failed with EIO, exit code 1."""
    import pty

    out = tmp_path / "c.mcap"
    if force:
        out.write_bytes(STATIC.read_bytes())
    master, slave = pty.openpty()

    def defaults() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)

    proc = subprocess.Popen([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                             "--rate", "200", "--duration", "600", "-o", str(out),
                             *(["--force"] if force else [])],
                            stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, env=_env(),
                            preexec_fn=defaults)
    os.close(slave)
    try:
        growing = tmp_path / "c.partial.mcap" if force else out
        _wait_for(lambda: growing.exists() and growing.stat().st_size > 4096, proc)
    finally:
        os.close(master)  # the terminal gone
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=60) == 129
    if force:  # cut short, it does not replace the old recording: saved beside it (T12-8)
        assert out.read_bytes() == STATIC.read_bytes()
        saved = tmp_path / "c.interrupted.mcap"
    else:
        saved = out
    s = read_session(saved)
    assert not s.truncated and s.samples > 0 and s.truth is None  # the capture, not STATIC
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({"c.mcap", saved.name})
