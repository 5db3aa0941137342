"""Inputs that are no UTF-8 text CSV are refused in one short line naming what they are and the
fix, before a line of them is split or quoted (session 11, T11-8): a file of NUL bytes (a FAT
card's file whose data were never written) printed its 20 MB of NULs as the "header"; one long
line cost ≈ 150× its size (4 MB: 26 s, 0.6 GB) before its refusal; a UTF-16 CSV was "binary,
or a copy damaged"; random bytes were "separated by spaces"."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_one_line_error, run_here

HEADER = "t,ax,ay,az,gx,gy,gz\n"


def _csv(n: int = 300) -> str:
    rng = np.random.default_rng(2)
    rows = [f"{k * 0.01:.2f},{rng.normal(0, .02):.5f},{rng.normal(0, .02):.5f},"
            f"{9.81 + rng.normal(0, .02):.5f},{rng.normal(0, .001):.6f},"
            f"{rng.normal(0, .001):.6f},{rng.normal(0, .001):.6f}\n" for k in range(n)]
    return HEADER + "".join(rows)


def _short_error(proc, *needles: str) -> None:
    assert_one_line_error(proc, *needles)
    assert len(proc.stderr) < 600, len(proc.stderr)  # one line, not the file's bytes


def test_a_file_of_nul_bytes_is_named_not_printed(tmp_path):
    f = tmp_path / "nul.csv"
    f.write_bytes(bytes(3_000_000))
    _short_error(run_here("info", f, check=False), "nul.csv: the file is all NUL bytes (0x00), "
                 "3,000,000 of them", "nothing to read; copy it from the logger again")


def test_nul_bytes_before_a_csv_are_named_with_the_way_to_strip_them(tmp_path):
    f = tmp_path / "late.csv"
    f.write_bytes(bytes(70_000) + _csv().encode())
    _short_error(run_here("info", f, check=False), "late.csv: the file starts with 70,000 NUL "
                 "bytes (0x00)", "tr -d '\\000' < late.csv > late-text.csv")
    (tmp_path / "late-text.csv").write_bytes(f.read_bytes().replace(b"\x00", b""))
    assert '"samples": 300' in run_here("info", tmp_path / "late-text.csv", "--json").stdout


@pytest.mark.parametrize(("encoding", "bom", "named"), [
    ("utf-16", True, "UTF-16 text (it starts with UTF-16's byte-order mark FF FE)"),
    ("utf-16-be", False, "UTF-16 text without a byte-order mark"),
    ("utf-16-le", False, "UTF-16 text without a byte-order mark"),
    ("utf-32", True, "UTF-32 text (it starts with UTF-32's byte-order mark FF FE 00 00)"),
])
def test_utf16_and_utf32_text_is_named_with_the_conversion(tmp_path, encoding, bom, named):
    f = tmp_path / "w.csv"
    f.write_bytes(_csv().encode(encoding))
    iconv = {"utf-16-be": "UTF-16BE", "utf-16-le": "UTF-16LE"}.get(encoding, encoding.upper())
    _short_error(run_here("info", f, check=False), f"w.csv: {named}",
                 f"iconv -f {iconv} -t UTF-8 w.csv > w-utf8.csv")
    (tmp_path / "w-utf8.csv").write_text(f.read_bytes().decode(encoding))
    assert '"samples": 300' in run_here("info", tmp_path / "w-utf8.csv", "--json").stdout


@pytest.mark.parametrize("seed", range(4))
def test_random_bytes_are_binary_not_a_separator(tmp_path, seed):
    f = tmp_path / "rnd.csv"
    f.write_bytes(np.random.default_rng(seed).integers(0, 256, 20_000, np.uint8).tobytes())
    proc = run_here("info", f, check=False)
    _short_error(proc, "rnd.csv: line 1 holds a", "a binary file")
    assert "separated by" not in proc.stderr


@pytest.mark.parametrize("line", [1, 2])
def test_a_line_too_long_for_a_row_is_refused_before_it_is_split(tmp_path, monkeypatch, line):
    import pandas as pd

    def never(*a, **k):
        raise AssertionError("pandas split the line")

    monkeypatch.setattr(pd, "read_csv", never)
    f = tmp_path / "long.csv"
    f.write_text((HEADER if line == 2 else "") + "1.0," * 1_000_000 + "\n")
    _short_error(run_here("info", f, check=False), f"long.csv: line {line} is longer than "
                 "65,536 bytes (it starts '1.0,1.0,", "fix or remove that line")


def test_a_header_of_control_bytes_is_quoted_short(tmp_path):
    f = tmp_path / "ctl.csv"
    f.write_text("t,\x01\x02" + "x" * 500 + ",ay\n1,2,3\n")
    proc = run_here("info", f, check=False)
    _short_error(proc, "ctl.csv: IMU CSV lacks column(s) ax, az, gx, gy, gz",
                 "(has: t, '\\x01\\x02xxxx")
    assert "x" * 100 not in proc.stderr


def test_a_plain_csv_still_reads(tmp_path):
    f = tmp_path / "ok.csv"
    f.write_text(_csv())
    assert '"samples": 300' in run_here("info", f, "--json").stdout
