"""A ResourceWarning (the garbage collector finding a file left open) is a developer's
diagnostic: a command's collected warnings never word it as the input's (a CI run once printed
"warning: unclosed file <…test.BIN>" during a later in-process command)."""

import gc
import warnings

import numpy as np

from imucal.errors import ImucalWarning, reissue_developer_warnings
from imucal.io.load import _read_session_checked
from imucal.session.model import SensorConfig
from imucal.session.writer import SessionWriter


def test_a_resource_warning_is_not_a_warning_of_the_input(tmp_path):
    p = tmp_path / "s.mcap"
    w = SessionWriter(p, SensorConfig(source="serial", rate_hz=100.0))
    t = np.arange(50, dtype=np.uint64)
    w.write_samples(np.ones((50, 7), np.int16), t.astype(np.uint32), t * 10_000,
                    1_700_000_000_000_000_000 + t * 10_000_000)
    w.close()
    with warnings.catch_warnings(record=True) as outer:
        warnings.simplefilter("always")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.warn("unclosed file <x>", ResourceWarning, stacklevel=1)
            warnings.warn("the input's", ImucalWarning, stacklevel=1)
        kept = reissue_developer_warnings(caught)
        _session, found = _read_session_checked(p, truth=False)
        gc.collect()
    assert [str(k.message) for k in kept] == ["the input's"]
    assert not any("unclosed" in f for f in found)
    # issued again to Python's own handling, not lost
    assert [str(m.message) for m in outer if m.category is ResourceWarning] == ["unclosed file <x>"]
