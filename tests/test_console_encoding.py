"""A console that cannot encode imucal's characters (√, −, α, … ; an ISO-8859-1 locale, Windows'
cp1252 when output is redirected) gets their ASCII fallbacks and the run ends as it worked,
exit 0 (docs/conventions.md §3); the files imucal writes are UTF-8 whatever the locale
(session 12 T12-10)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from imucal.console_text import FALLBACKS, degrade

ROOT = Path(__file__).resolve().parents[1]
STATIC = ROOT / "sample_logs" / "static.mcap"
MULTI = ROOT / "sample_logs" / "multi_position.mcap"
NUMBER = re.compile(r"[-+]?\d[\d,]*\.\d+(?:e[-+]\d+)?")


def _run(encoding: str, *args, debug: bool = False, python: tuple[str, ...] = ()):
    env = {k: v for k, v in os.environ.items() if k not in ("IMUCAL_DEBUG", "PYTHONUTF8")}
    env["PYTHONIOENCODING"] = encoding
    env["PYTHONPATH"] = str(ROOT)
    env["COLUMNS"] = "120"
    if debug:
        env["IMUCAL_DEBUG"] = "1"
    proc = subprocess.run([sys.executable, *python, "-m", "imucal", *map(str, args)],
                          capture_output=True, env=env, timeout=300)
    # what the console got is in that encoding: it must decode as such
    return proc.returncode, proc.stdout.decode(encoding), proc.stderr.decode(encoding)


def test_degrade_keeps_what_the_encoding_holds():
    assert degrade("m/s²/√Hz", "latin-1") == "m/s²/sqrt Hz"  # ² is Latin-1
    assert degrade("−0.5 … τ α", "cp1252") == "-0.5 … tau alpha"  # … is cp1252
    assert degrade("−0.5 … τ", "ascii") == "-0.5 ... tau"
    assert degrade("√Hz ☃", "utf-8") == "√Hz ☃"
    assert degrade("☃", "latin-1") == "?"
    assert all(v.isascii() for v in FALLBACKS.values())


@pytest.mark.parametrize("encoding", ["cp1252", "latin-1"])
def test_summaries_exit_0_on_a_non_utf8_console(tmp_path, encoding):
    # info, drift, calibrate, report --summary: exit 0, no internal error, outputs written
    rc, out, err = _run(encoding, "info", STATIC)
    assert rc == 0 and "internal error" not in err, err
    assert "static.mcap" in out
    rc, out, err = _run(encoding, "drift", STATIC, "--kalibr", tmp_path / "k.yaml")
    assert rc == 0 and "internal error" not in err, err
    assert "deg/s/sqrt Hz" in out and "√" not in out  # the fallback, in a laid-out table
    rc8, out8, _ = _run("utf-8", "drift", STATIC)
    assert rc8 == 0 and "deg/s/√Hz" in out8
    # the same numbers as on a UTF-8 console, in the same order
    assert NUMBER.findall(out) == NUMBER.findall(out8)
    rc, out, err = _run(encoding, "calibrate", MULTI, "-o", tmp_path / "c.json")
    assert rc == 0 and "internal error" not in err, err
    assert "alpha yz / zy / zx, deg" in out
    rc8, out8, _ = _run("utf-8", "calibrate", MULTI)
    assert NUMBER.findall(out) == NUMBER.findall(out8)
    assert json.loads((tmp_path / "c.json").read_text(encoding="utf-8"))["accel"]
    rc, out, err = _run(encoding, "report", STATIC, "-o", tmp_path / "r.html",
                        "--summary", tmp_path / "s.csv")
    assert rc == 0 and "internal error" not in err, err
    # the summary is UTF-8 whatever the console: its units keep their √
    assert "√Hz" in (tmp_path / "s.csv").read_bytes().decode("utf-8")
    assert "gyroscope_noise_density" in (tmp_path / "k.yaml").read_bytes().decode("utf-8")


def test_every_text_file_is_opened_with_an_encoding(tmp_path):
    """Python's EncodingWarning names each open()/write_text() without encoding= (what the
    locale would decide): none of imucal's own, for the commands' files."""
    flags = ("-X", "warn_default_encoding", "-W", "default::EncodingWarning")
    fleet = tmp_path / "fleet"
    fleet.mkdir()
    (fleet / "a.mcap").symlink_to(STATIC)
    runs = [("batch", "drift", fleet, "--workers", "0", "-o", tmp_path / "b.csv"),
            ("report", STATIC, "-o", tmp_path / "r.html", "--summary", tmp_path / "s.csv"),
            ("drift", STATIC, "--kalibr", tmp_path / "k.yaml"),
            ("calibrate", MULTI, "-o", tmp_path / "c.json")]
    for args in runs:
        rc, _, err = _run("utf-8", *args, debug=True, python=flags)
        assert rc == 0, err
        ours = [ln for ln in err.splitlines()
                if "EncodingWarning" in ln and f"{os.sep}imucal{os.sep}" in ln]
        assert not ours, ours
