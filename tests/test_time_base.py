"""A CSV whose t carries a time base (Unix time from a logger): `info` shows the first sample's
time on the file's clock (`t0_s`), and `export`/`fuse -o`, whose t counts from the first sample
(docs/conventions.md §3.1, §3.5), say in a note what to add back (session 12 T12-14)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from conftest import run_here

T0 = 1700000000.123456


def _csvs(tmp_path, flight_session):
    zero = tmp_path / "zero.csv"
    run_here("export", flight_session, "-o", zero)
    d = pd.read_csv(zero)
    epoch = tmp_path / "epoch.csv"
    d.assign(t=d["t"] + T0).to_csv(epoch, index=False, float_format="%.6f")
    return zero, epoch, d


def test_info_export_fuse_keep_the_time_base_in_view(tmp_path, flight_session):
    zero, epoch, d = _csvs(tmp_path, flight_session)
    js = json.loads(run_here("info", epoch, "--json").stdout)
    assert js["t0_s"] == T0  # to the µs the file holds
    assert json.loads(run_here("info", zero, "--json").stdout)["t0_s"] == 0.0
    human = run_here("info", epoch).stdout
    assert "t = 1700000000.123456 s on the file's clock" in " ".join(human.split())
    # export: t from the first sample, and the note giving t₀ back
    proc = run_here("export", epoch, "-o", tmp_path / "ex.csv")
    ex = pd.read_csv(tmp_path / "ex.csv")
    assert ex["t"].iloc[0] == 0.0
    np.testing.assert_allclose(ex["t"] + T0, d["t"] + T0, atol=2e-6)  # t₀ added back: the clock
    note = "own clock read t₀ = 1700000000.123456 s there: add it to t"
    assert note in proc.stdout + proc.stderr
    assert note not in (lambda p: p.stdout + p.stderr)(
        run_here("export", zero, "-o", tmp_path / "ex0.csv"))  # a clock from 0: nothing to say
    # fuse -o: the same t, the note in the human summary and the JSON's notes
    proc = run_here("fuse", epoch, "-o", tmp_path / "att.csv")
    assert note in proc.stdout
    att = pd.read_csv(tmp_path / "att.csv")
    np.testing.assert_allclose(att["t"], ex["t"], atol=1e-6)
    js = json.loads(run_here("fuse", epoch, "-o", tmp_path / "att2.csv", "--json").stdout)
    assert any(note in n for n in js["notes"])
    js = json.loads(run_here("fuse", epoch, "--json").stdout)  # no t written: no note
    assert not any("t₀" in n for n in js["notes"])
