"""The default source of a flight log with several IMUs at one rate does not depend on a sample
count that damage can change: test.BIN logs IMU (instance 0) and IMU2 at 50.2 Hz, 45 samples
each; 64 zeroed bytes that cost IMU one record switched the read to IMU2, another sensor, with
no word (session 10, T10-2; docs/flight-logs.md "Sources and the choice among them")."""

from __future__ import annotations

import pytest
from conftest import SHARED_DATA

from imucal.errors import ImucalError
from imucal.logs.common import Source, SourceSelection, choose

BIN = SHARED_DATA / "flight_logs" / "test.BIN"
needs_data = pytest.mark.skipif(not BIN.exists(), reason="shared flight logs not present")


@needs_data
@pytest.mark.parametrize("off", [60160, 61252,  # the tester's: IMU 44 samples, IMU2 45
                                 *range(2048, 65536 - 64, 6007)])
def test_damage_that_costs_imu_samples_does_not_switch_the_sensor(tmp_path_factory, off):
    from imucal.logs import read_raw

    raw = bytearray(BIN.read_bytes())
    raw[off:off + 64] = bytes(64)
    path = tmp_path_factory.mktemp("d") / f"y{off}.BIN"
    path.write_bytes(raw)
    try:
        got = read_raw(path, "dataflash", SourceSelection())
    except ImucalError:
        return  # refused in one line: another test's
    imu0 = [s for s in got.sources if s.label == "IMU[0]"]
    if imu0 and imu0[0].samples > 1:
        assert got.source.label == "IMU[0]", (off, [(s.label, s.samples) for s in got.sources])


def _src(inst: int | None, samples: int, rate: float = 50.21, dur: float | None = None) -> Source:
    return Source("IMU", inst, samples, rate, True, True, True,
                  (samples - 1) / rate if dur is None else dur, 0, (f"IMU{inst}",))


def test_the_tie_goes_to_the_first_instance_and_a_short_one_loses():
    # one sample fewer in the middle (same span): still instance 0
    assert choose([_src(0, 44, dur=44 / 50.21), _src(1, 45)], SourceSelection(), "f", []
                  ).instance == 0
    # an instance that stopped half way is not the recording
    assert choose([_src(0, 300), _src(1, 3000)], SourceSelection(), "f", []).instance == 1
    # a higher rate still wins, and a physical instance before a combined stream
    assert choose([_src(0, 45), _src(1, 90, rate=100.0)], SourceSelection(), "f", []
                  ).instance == 1
    assert choose([_src(None, 45), _src(2, 45)], SourceSelection(), "f", []).instance == 2
