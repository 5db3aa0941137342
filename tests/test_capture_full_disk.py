"""`imucal capture` on a full disk (session 12 T12-3). The capture holds room past its file's
end before each chunk from the source is written (fallocate, KEEP_SIZE) and, when the disk has
not the room for it and the summary, ends there with a complete file, named in one line with
its samples.
A write that fails all the same (the room taken by another process, a file system without
fallocate) is one line naming the file, the samples recorded and those it holds (up to its
last flush to disk), and the way to a complete file (`imucal repair FILE -o …`); the file is
left as written, never removed, and repair gets every sample the error says it holds. Was:
"imucal: error: no space left on the device (free space, or write somewhere else)" — no file,
no samples, no repair, the file unclosed."""

from __future__ import annotations

import errno
import re
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from imucal.session.reader import read_session
from tests.conftest import run_in_process

ROOT = Path(__file__).resolve().parents[1]
_SAID = re.compile(r"^imucal: error: (?P<file>\S+): no space left on the device after "
                   r"(?P<n>[\d,]+) samples \((?P<s>[\d.]+) s\) were recorded; the file holds "
                   r"them up to its last flush to disk \(at least (?P<kept>[\d,]+) samples, "
                   r"[\d.]+ s\) but has no summary: free space or run `imucal repair "
                   r"(?P=file) -o FIXED\.mcap` \(FIXED\.mcap on a disk with room\) for a "
                   r"complete file\n$")


def _number(text: str) -> int:
    return int(text.replace(",", ""))


def _check_said(err: str, out: Path) -> tuple[int, int]:
    m = _SAID.match(err)
    assert m is not None, err
    assert m["file"] == str(out)
    return _number(m["n"]), _number(m["kept"])


def _repaired(tmp_path: Path, broken: Path) -> int:
    fixed = tmp_path / f"fixed-{uuid.uuid4().hex[:6]}.mcap"
    proc = subprocess.run([sys.executable, "-m", "imucal", "repair", str(broken), "-o",
                           str(fixed)], capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    s = read_session(fixed)
    assert not s.truncated
    return s.samples


@pytest.mark.parametrize("fail_at", ["chunk", "summary"])
def test_a_write_that_fails_for_lack_of_space_is_named_with_its_samples(capsys, monkeypatch,
                                                                        tmp_path, fail_at):
    """ENOSPC injected in the session writer's writes: after 100 kB of chunks (mid-recording,
    ≈ 2 s at 10× real time: after a flush), or only in the summary at the close (the data
    fitted, the footer did not)."""
    from imucal.session import writer

    real = writer.SessionWriter._write

    def full(self, data):
        if fail_at == "chunk" and self._pos + len(data) > 100_000 or \
                fail_at == "summary" and self._data_crc is None:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(self, data)

    monkeypatch.setattr(writer.SessionWriter, "_write", full)
    out = tmp_path / "cap.mcap"
    speed = "10" if fail_at == "chunk" else "100"
    code, stdout, err = run_in_process(capsys, "capture", "--source", "sim", "--rate", "200",
                                       "--speed", speed, "--duration", "120", "-o", out)
    monkeypatch.setattr(writer.SessionWriter, "_write", real)
    assert code == 2 and "wrote" not in stdout
    n, kept = _check_said(err, out)
    assert out.exists() and 0 < kept <= n
    if fail_at == "summary":
        assert n == kept > 20_000  # every sample reached the file, only its summary did not
    got = _repaired(tmp_path, out)
    assert kept <= got <= n


def test_a_disk_without_room_for_the_next_second_ends_the_capture_complete(capsys,
                                                                          monkeypatch,
                                                                          tmp_path):
    """The room past the file's end held for the source's first 20 chunks, not for the 21st
    (fallocate's ENOSPC, injected): the capture ends there, its summary written — a complete
    file holding every sample it names, no repair needed."""
    from imucal.session import writer

    calls = {"n": 0}
    real = writer.SessionWriter.reserve

    def reserve(self, nbytes):
        calls["n"] += 1
        return real(self, nbytes) if calls["n"] <= 20 else False

    monkeypatch.setattr(writer.SessionWriter, "reserve", reserve)
    out = tmp_path / "cap.mcap"
    code, stdout, err = run_in_process(capsys, "capture", "--source", "sim", "--rate", "200",
                                       "--speed", "10", "--duration", "600", "-o", out)
    assert code == 2 and calls["n"] == 21, err
    m = re.fullmatch(rf"imucal: error: {re.escape(str(out))}: the disk is full: the capture "
                     r"stopped after (?P<n>[\d,]+) samples \([\d.]+ s\), and the file is "
                     r"closed, complete; free space or record somewhere else to go on\n", err)
    assert m is not None, err
    s = read_session(out)
    assert not s.truncated and s.samples == _number(m["n"]) > 50
    # the room held is given back at the close: no blocks past the end (du counts them)
    assert out.stat().st_blocks * 512 < out.stat().st_size + (64 << 10)


def _small_tmpfs(tmp_path: Path, size: str) -> Path:
    where = tmp_path / "tfs"
    where.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (not root, or no mount in this "
                    f"container): {proc.stderr.strip()}")
    return where


def test_a_capture_that_fills_a_real_small_disk_ends_with_a_complete_file(tmp_path):
    """A 1 MiB tmpfs, filled by a 1 kHz simulated capture at 10× real time (≈ 2–3 s): the
    capture holds room past the file's end for each chunk (fallocate, KEEP_SIZE) and ends when
    the disk has not that room, its summary written in the room held — a complete file, the
    disk's room used but for what the next chunks and the summary would need."""
    tfs = _small_tmpfs(tmp_path, "1m")
    try:
        out = tfs / "cap.mcap"
        proc = subprocess.run([sys.executable, "-m", "imucal", "capture", "--source", "sim",
                               "--rate", "1000", "--speed", "10", "--duration", "600", "-o",
                               str(out)], capture_output=True, text=True, timeout=240,
                              stdin=subprocess.DEVNULL,
                              env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
        assert proc.returncode == 2, (proc.stdout, proc.stderr)
        m = re.fullmatch(rf"imucal: error: {re.escape(str(out))}: the disk is full: the "
                         r"capture stopped after (?P<n>[\d,]+) samples \((?P<s>[\d.]+) s\), "
                         r"and the file is closed, complete; free space or record somewhere "
                         r"else to go on\n", proc.stderr)
        assert m is not None, proc.stderr
        s = read_session(out)
        assert not s.truncated and s.samples == _number(m["n"]) > 10_000
        assert out.stat().st_size > 300_000  # most of the 1 MiB (the rest: the room held)
    finally:
        subprocess.run(["umount", str(tfs)], capture_output=True)
