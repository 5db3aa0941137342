"""The shipped sample logs load, and the README's commands regenerate them bit for bit."""

import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, close_nested, run_here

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
    # the sensor's counts are integers: equal bit for bit on any machine
    assert np.array_equal(a.raw, b.raw) and np.array_equal(a.counter, b.counter)
    assert np.array_equal(a.device_time_us, b.device_time_us)
    assert np.array_equal(a.log_time_ns, b.log_time_ns)
    assert a.config == b.config
    assert close_nested([vars(p) for p in a.poses], [vars(p) for p in b.poses])
    # metadata minus imucal.truth, whose floats are truth_params' (compared below)
    assert {k: v for k, v in a.metadata.items() if k != "imucal.truth"} == {
        k: v for k, v in b.metadata.items() if k != "imucal.truth"}
    # the simulator's truth is floating point made by numpy/scipy: another numpy release (the
    # venv is built afresh from PyPI) may round it 1 ulp apart, so equal to 1e-12, not bit for bit
    assert np.array_equal(a.truth.counter, b.truth.counter)
    assert np.allclose(a.truth.q, b.truth.q, rtol=0, atol=1e-12)
    assert np.allclose(a.truth.omega, b.truth.omega, rtol=0, atol=1e-12)
    assert close_nested(a.truth_params, b.truth_params)
    # the writer's layout: a writer change that alters it must regenerate the logs
    assert _layout(shipped) == _layout(tmp_path / "again.mcap")


def _layout(path: Path) -> tuple:
    """The file's schemas, channels, message counts per channel, chunk count and compression."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    schemas = sorted((x.name, x.encoding, x.data) for x in s.schemas.values())
    channels = sorted((c.topic, c.message_encoding, tuple(sorted(c.metadata.items())))
                      for c in s.channels.values())
    counts = sorted((s.channels[k].topic, n) for k, n in s.statistics.channel_message_counts.items())
    chunks = [(c.compression, c.message_start_time, c.message_end_time) for c in s.chunk_indexes]
    return schemas, channels, counts, chunks
