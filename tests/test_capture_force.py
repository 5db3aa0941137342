"""`imucal capture --force` replaces an existing recording only with a complete new one (README:
"the old file stays until the new one is complete"; session 12 T12-8 and the T12-3 addenda).
A capture with an end cut short by Ctrl-C or SIGTERM keeps the old file byte for byte and
saves the cut-short one beside it as ``NAME.interrupted.mcap`` (``-2``, ``-3`` … never over a
file already there), named in the interrupted line; a full disk leaves the new samples in
``NAME.partial.mcap``, named in the error with the old file said unchanged; a file-size limit
(EFBIG, ``ulimit -f``) is named with its fix like a full disk. Was: Ctrl-C replaced a 1-hour
recording with the 3.3 s captured (exit 130); the full-disk and EFBIG lines named no file."""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

from imucal.session.reader import read_session
from tests.conftest import run_in_process

ROOT = Path(__file__).resolve().parents[1]
STATIC = ROOT / "sample_logs" / "static.mcap"


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("IMUCAL_DEBUG", None)
    return env


def _old(tmp_path: Path) -> tuple[Path, bytes]:
    old = tmp_path / "old.mcap"
    old.write_bytes(STATIC.read_bytes())
    return old, old.read_bytes()


def _signalled(out: Path, sig: int, *args: str) -> subprocess.CompletedProcess:
    """``capture --source sim ARGS -o OUT --force`` signalled (default dispositions, as a
    terminal's Ctrl-C or systemd's stop) once its new file holds samples (a first flush)."""
    def defaults() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    partial = out.with_name(f"{out.stem}.partial{out.suffix}")
    proc = subprocess.Popen([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                             "--rate", "200", *args, "-o", str(out), "--force"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=_env(), preexec_fn=defaults)
    t0 = time.monotonic()
    while not (partial.exists() and partial.stat().st_size > 4096):
        if proc.poll() is not None:
            raise AssertionError(f"ended before the signal: {proc.communicate()}")
        assert time.monotonic() - t0 < 120, "the capture never flushed"
        time.sleep(0.02)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def test_a_force_capture_cut_short_keeps_the_old_recording_and_saves_itself_beside_it(
        tmp_path):
    """Ctrl-C, then SIGTERM, each cutting a `--duration 600 --force` capture over old.mcap:
    old.mcap unchanged; the first saved as old.interrupted.mcap, the second as
    old.interrupted-2.mcap (the first one kept), each a complete file of the samples named."""
    old, before = _old(tmp_path)
    for sig, code, name in [(signal.SIGINT, 130, "old.interrupted.mcap"),
                            (signal.SIGTERM, 143, "old.interrupted-2.mcap")]:
        proc = _signalled(old, sig, "--duration", "600")
        saved = tmp_path / name
        assert proc.returncode == code, (proc.stdout, proc.stderr)
        assert old.read_bytes() == before
        s = read_session(saved)
        assert not s.truncated and s.samples > 0
        assert proc.stdout.startswith(f"wrote {saved}: {s.samples:,} samples"), proc.stdout
        assert proc.stdout.rstrip().endswith("pose(s); interrupted"), proc.stdout
        done = float(proc.stderr.split(" samples, ")[1].split(" of 600 s")[0])
        assert 0 < done < 600 and abs(done - s.samples / 200) < 0.1  # to 0.1 s, ±0.05 s
        assert proc.stderr == (f"imucal: interrupted; the capture so far is saved in {saved} "
                               f"({s.samples:,} samples, {done:.1f} of 600 s), a complete "
                               f"file; {old}, which --force was to replace, is unchanged\n")
        assert not (tmp_path / "old.partial.mcap").exists()
    first = read_session(tmp_path / "old.interrupted.mcap")  # not overwritten by the second
    assert not first.truncated and first.samples > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "old.interrupted-2.mcap", "old.interrupted.mcap", "old.mcap"]


def test_an_open_ended_force_capture_stopped_by_ctrl_c_replaces_the_old_one(tmp_path):
    """Without an end, Ctrl-C is the stop button: the capture is complete and replaces."""
    old, before = _old(tmp_path)
    proc = _signalled(old, signal.SIGINT)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    s = read_session(old)
    assert old.read_bytes() != before and not s.truncated and s.samples > 0
    assert proc.stdout.startswith(f"wrote {old}: {s.samples:,} samples"), proc.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.mcap"]


def test_keep_beside_never_overwrites_where_links_are_not_supported(tmp_path, monkeypatch):
    """A file system without hard links (FAT, some shares): a rename to a name checked free."""
    from imucal.device import capture as cap

    out = tmp_path / "s.mcap"
    taken = tmp_path / "s.interrupted.mcap"
    taken.write_bytes(b"someone else's")
    rec = tmp_path / "s.partial.mcap"
    rec.write_bytes(b"cut short")

    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(cap.os, "link", no_links)
    got = cap.keep_beside(rec, out)
    assert got == tmp_path / "s.interrupted-2.mcap"
    assert got.read_bytes() == b"cut short" and not rec.exists()
    assert taken.read_bytes() == b"someone else's"


def test_a_force_capture_on_a_full_disk_names_its_new_samples_and_keeps_the_old(
        capsys, monkeypatch, tmp_path):
    """ENOSPC injected after 100 kB of the new file (≈ 2 s at 10× real time): the error names
    old.partial.mcap (where the new samples are) and says old.mcap is unchanged."""
    from imucal.session import writer

    old, before = _old(tmp_path)
    real = writer.SessionWriter._write

    def full(self, data):
        if self._pos + len(data) > 100_000:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(self, data)

    monkeypatch.setattr(writer.SessionWriter, "_write", full)
    code, stdout, err = run_in_process(capsys, "capture", "--source", "sim", "--rate", "200",
                                       "--speed", "10", "--duration", "120", "-o", old,
                                       "--force")
    monkeypatch.setattr(writer.SessionWriter, "_write", real)
    partial = tmp_path / "old.partial.mcap"
    assert code == 2 and "wrote" not in stdout
    assert err.startswith(f"imucal: error: {partial}: no space left on the device after "), err
    assert f"run `imucal repair {partial} -o FIXED.mcap`" in err
    assert err.endswith(f"; {old}, which --force was to replace, is unchanged\n"), err
    assert old.read_bytes() == before and partial.stat().st_size > 50_000
    again = run_in_process(capsys, "capture", "--source", "sim", "--duration", "1", "-o", old,
                           "--force")
    assert again[0] == 2 and again[2] == (
        f"imucal: error: {partial} exists: a --force capture that could not finish (a full "
        f"disk, a crash) left its samples there; run `imucal repair {partial} -o "
        "FIXED.mcap`, or remove it, first\n")


def test_a_file_size_limit_is_named_with_its_file_and_fix(tmp_path):
    """A real RLIMIT_FSIZE of 300 kB (`ulimit -f 300`; Python ignores SIGXFSZ, so a write
    past it fails with EFBIG). Was: "imucal: error: File too large", no file, no fix."""
    out = tmp_path / "ufc.mcap"

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (300 * 1024, resource.RLIM_INFINITY))

    proc = subprocess.run([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                           "--rate", "1000", "--speed", "20", "--duration", "600", "-o",
                           str(out)], capture_output=True, text=True, timeout=240,
                          stdin=subprocess.DEVNULL, env=_env(), preexec_fn=limit)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert out.stat().st_size == 300 * 1024
    err = proc.stderr
    assert err.startswith(f"imucal: error: {out}: file too large: past this process's "
                          "file-size limit or the largest file of the file system after "), err
    n = int(err.split(" after ")[1].split(" samples")[0].replace(",", ""))
    assert 10_000 < n < 600_000  # ≈ 23 bytes a sample: 300 kB hold some 13,000
    assert err.endswith(f"raise the file-size limit (`ulimit -f`) and run `imucal repair "
                        f"{out} -o FIXED.mcap` (FIXED.mcap on another file system if it is "
                        "the file system's limit) for a complete file\n"), err


def test_describe_os_error_names_efbig_and_its_fix():
    from imucal.io.output import describe_os_error

    said = describe_os_error(OSError(errno.EFBIG, "File too large"), "x.csv")
    assert said == ("x.csv: file too large: past this process's file-size limit or the largest "
                    "file of the file system (raise the limit, `ulimit -f`, or write to another "
                    "file system)")


def test_a_complete_force_capture_replaces_the_old_one(capsys, tmp_path):
    """The complete capture (its --duration reached) does replace, and nothing is left beside."""
    old, before = _old(tmp_path)
    code, stdout, err = run_in_process(capsys, "capture", "--source", "sim", "--rate", "200",
                                       "--speed", "20", "--duration", "2", "-o", old,
                                       "--force")
    assert code == 0, err
    s = read_session(old)
    assert s.samples == 400 and not s.truncated and old.read_bytes() != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.mcap"]
