"""The shipped sample logs load, and the README's commands regenerate them bit for bit."""

import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_here

from imucal.session.reader import read_session

README = ROOT / "sample_logs" / "README.md"
COMMANDS = [ln for ln in README.read_text().splitlines() if ln.startswith("imucal simulate")]


def test_readme_lists_every_sample_log():
    shipped = sorted(p.name for p in (ROOT / "sample_logs").glob("*.mcap"))
    listed = sorted(Path(re.search(r"-o (\S+)", c).group(1)).name for c in COMMANDS)
    assert shipped == listed and len(shipped) == 4


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: c.split()[2])
def test_sample_log_is_reproducible(tmp_path, command):
    args = shlex.split(command)[1:]
    i = args.index("-o")
    shipped = ROOT / args[i + 1]
    args[i + 1] = str(tmp_path / "again.mcap")
    # as in a checkout, the file is already there: the documented command replaces it (--force)
    (tmp_path / "again.mcap").write_bytes(b"an older sample log")
    assert "--force" in args
    run_here(*args)
    a, b = read_session(shipped), read_session(tmp_path / "again.mcap")
    assert a.samples > 1000 and not a.truncated and a.truth is not None
    assert np.array_equal(a.raw, b.raw) and np.array_equal(a.counter, b.counter)
    assert np.array_equal(a.truth.q, b.truth.q)
    assert a.truth_params == b.truth_params
    # bit for bit: a writer change that alters the file's bytes must regenerate the logs
    assert shipped.read_bytes() == (tmp_path / "again.mcap").read_bytes()
