"""/imu/data's ``header.stamp`` is the sample instant imucal fits (session 8 T8-10;
docs/session-format.md): the counter against the device clock, put on the host's clock under the
arrival stamps — not the arrival stamps, which carry the link's delivery jitter. Checked against
the simulator's truth with a serial link's bursty arrivals, for a binary capture (device clock
0.1 % fast), a text capture (its device times are the arrivals) and a device that restarted,
through the writer that capture's recorder, simulate, import and repair use."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

from imucal.algo.timebase import host_instants_ns
from imucal.io.load import load_imu
from imucal.session.model import SensorConfig
from imucal.session.reader import read_session
from imucal.session.writer import SessionWriter, write_session
from imucal.sim.simulator import SimSettings, simulate

START_NS = 1_700_000_000_000_000_000
LATENCY_S = 2e-3
"""The simulated link's least latency: an arrival is at least this after its sample."""


def _usb_stamps(t_true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Arrival stamps as a serial capture makes them (tests/test_device_clock.py): one stamp per
    read every 20 ms for every sample the read returns, 2 ms + an exponential 1 ms of latency,
    a 50 ms stall in 1 % of the reads."""
    reads = np.arange(0.0, float(t_true[-1]) + 0.1, 0.02)
    delay = LATENCY_S + rng.exponential(1e-3, len(reads)) + (rng.random(len(reads)) < 0.01) * 0.05
    i = np.minimum(np.searchsorted(reads, t_true), len(reads) - 1)
    return (START_NS + np.round((reads[i] + delay[i]) * 1e9).astype(np.int64)).astype(np.uint64)


def ros_stamps(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(header.stamp, MCAP log time) of every /imu/data message, ns, decoded by the mcap
    library's ROS 2 decoder (as a ROS tool reads them)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    stamps, logs = [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, msg, m in reader.iter_decoded_messages(topics=["/imu/data"],
                                                           log_time_order=False):
            stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            logs.append(msg.log_time)
    return np.array(stamps, np.int64), np.array(logs, np.int64)


@pytest.fixture(scope="module")
def usb(tmp_path_factory):
    """A simulated 100 Hz static recording (board clock 1000 ppm fast) whose log times are made
    a serial link's arrivals, written with --ros-imu; the true instants on the host's clock."""
    d = tmp_path_factory.mktemp("stamps")
    sim = simulate(SimSettings(scenario="static", seed=3, duration_s=90.0,
                               device_clock_error_ppm=1000.0))
    plain = d / "plain.mcap"
    sim.write(plain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = read_session(plain)
    t_true = (s.log_time_ns - s.log_time_ns[0]).astype(np.float64) * 1e-9  # exact in the sim
    arrivals = _usb_stamps(t_true, np.random.default_rng(8))
    path = d / "usb.mcap"
    write_session(path, dataclasses.replace(s, log_time_ns=arrivals), ros_imu=True)
    return path, START_NS + np.round(t_true * 1e9).astype(np.int64), arrivals


def test_the_stamps_are_the_fitted_instants_not_the_arrivals(usb):
    path, truth, arrivals = usb
    stamps, logs = ros_stamps(path)
    assert np.array_equal(logs, arrivals.astype(np.int64))  # the MCAP log time: the arrival
    late = (stamps - truth) * 1e-9
    # within 0.25 ms of the truth plus the link's least latency, at every sample (measured:
    # 1.97 to 2.14 ms late, the host rate's error from the arrivals 1.8 ppm over the 90 s);
    # the arrivals are 2 to 74 ms late, in bursts
    assert np.all(np.abs(late - LATENCY_S) < 2.5e-4), (late.min(), late.max())
    arrived = (arrivals.astype(np.int64) - truth) * 1e-9
    assert arrived.max() - arrived.min() > 0.02
    # the steps are the sample period (the truth's) to a microsecond, not the reads' 0 / 20 ms
    assert np.abs(np.diff(stamps) - np.diff(truth)).max() < 1_000
    assert np.abs(np.diff(arrivals.astype(np.int64)) - np.diff(truth)).max() > 15_000_000
    # they are export's t (the instants imucal's analyses use) on the host's clock
    t = load_imu(path).t
    rel = (stamps - stamps[0]) * 1e-9
    rate = np.polyfit(t, rel, 1)[0]
    assert abs(rate - 1 / (1 + 1000e-6)) < 5e-6  # the board clock runs 1000 ppm fast
    assert np.abs(rel - rate * t).max() < 2e-6


def test_repair_keeps_the_fitted_stamps(usb, tmp_path):
    path, truth, _ = usb
    out = tmp_path / "copy.mcap"
    run_here("repair", path, "-o", out)
    stamps, _ = ros_stamps(out)
    assert np.all(np.abs((stamps - truth) * 1e-9 - LATENCY_S) < 2.5e-4)


def test_a_text_capture_is_stamped_under_its_arrivals(tmp_path):
    """A text sketch's device times are the host's arrivals themselves (source serial-text):
    the instants are fitted under the earliest arrivals."""
    n, rate = 6000, 200.0
    t_true = np.arange(n) / rate * (1 + 300e-6)  # the board's sample clock 300 ppm slow
    arrivals = _usb_stamps(t_true, np.random.default_rng(2))
    truth = START_NS + np.round(t_true * 1e9).astype(np.int64)
    path = tmp_path / "text.mcap"
    rng = np.random.default_rng(1)
    with SessionWriter(path, SensorConfig(source="serial-text", rate_hz=rate), ros_imu=True) as w:
        for a in range(0, n, 700):  # in pieces, as capture's recorder writes
            s = slice(a, a + 700)
            w.write_samples(rng.integers(-2000, 2000, (len(arrivals[s]), 7)).astype(np.int16),
                            np.arange(n, dtype=np.uint32)[s], arrivals[s] // 1000, arrivals[s])
    stamps, _ = ros_stamps(path)
    # export's t (imucal's floor under the arrivals) on the host's clock, to a microsecond
    t = load_imu(path).t
    rel = (stamps - stamps[0]) * 1e-9
    assert np.abs(rel - np.polyval(np.polyfit(t, rel, 1), t)).max() < 1e-6
    assert np.all(stamps <= arrivals.astype(np.int64))  # never after the line arrived
    # against the truth (measured: 2.1 / 4.7 / 7.0 / 19.0 ms late at min / median / p99 / max;
    # the arrivals 2.1 / 13.3 / 28.9 / 72.5 ms)
    late = (stamps - truth) * 1e-9
    arrived = (arrivals.astype(np.int64) - truth) * 1e-9
    assert late.min() > LATENCY_S - 1e-4
    assert np.percentile(late, 99) < 0.4 * np.percentile(arrived, 99)
    assert np.percentile(late, 50) < 0.5 * np.percentile(arrived, 50)


def test_a_device_restart_starts_a_run_of_its_own(tmp_path):
    """Each run between the device's restarts is fitted and put on the host's clock alone: its
    counter and clock begin again, the host's time goes on."""
    rate = 100.0
    runs = [(0.0, 4000), (45.0, 3000)]  # (start s, samples): the board off for 5 s
    t_true = np.concatenate([t0 + np.arange(k) / rate for t0, k in runs])
    counter = np.concatenate([np.arange(k) for _, k in runs]).astype(np.uint32)
    dev = np.concatenate([np.arange(k) / rate * (1 - 500e-6) * 1e6 + 1000.0 for _, k in runs])
    arrivals = _usb_stamps(t_true, np.random.default_rng(4))
    path = tmp_path / "restart.mcap"
    with SessionWriter(path, SensorConfig(source="serial", rate_hz=rate), ros_imu=True) as w:
        w.write_samples(np.zeros((len(t_true), 7), np.int16), counter, dev.astype(np.uint64),
                        arrivals)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert read_session(path).restarts == [4000]
    stamps, _ = ros_stamps(path)
    late = (stamps - (START_NS + np.round(t_true * 1e9).astype(np.int64))) * 1e-9
    assert np.all(np.abs(late - LATENCY_S) < 2.5e-4), (late.min(), late.max())


def test_host_instants_keep_a_regular_recording_as_it_is():
    """Arrivals that are the instants plus a constant latency (the simulator's log times) are
    the instants, to the ns; under 2 samples, the arrivals themselves."""
    t = np.arange(5000) / 100.0 * (1 + 700e-6)
    host = (START_NS + np.round((np.arange(5000) / 100.0 + 2e-3) * 1e9).astype(np.int64)
            ).astype(np.uint64)
    assert np.abs(host_instants_ns(t, host) - host.astype(np.int64)).max() <= 1
    assert np.array_equal(host_instants_ns(t[:1], host[:1]), host[:1].astype(np.int64))


def test_a_serial_capture_through_the_recorder_is_stamped_with_its_fitted_instants(tmp_path):
    """capture's recorder (a binary sketch on a pseudo-terminal, its device clock the fake's):
    the stamps are export's t on the host's clock, step by the sample period, and none is after
    its line arrived — the arrivals themselves step by the reads' 0 to several ms."""
    from fakes import FakeArduino

    from imucal.device import capture as cap
    from imucal.device.sources import SerialBinarySource

    rng = np.random.default_rng(3)
    raw = rng.integers(-2000, 2000, (3000, 7)).astype(np.int16)
    fake = FakeArduino(raw, 1000.0)
    fake.start()
    src = SerialBinarySource(fake.port, 1_000_000, 4, 500, 2, 1000.0)
    path = tmp_path / "cap.mcap"
    cap.record(src, path, stop=lambda: not fake.is_alive() and src.ser.in_waiting == 0,
               ros_imu=True)
    fake.close()
    stamps, logs = ros_stamps(path)
    assert len(stamps) == 3000 and np.all(stamps <= logs)
    t = load_imu(path).t
    rel = (stamps - stamps[0]) * 1e-9
    assert np.abs(rel - np.polyval(np.polyfit(t, rel, 1), t)).max() < 2e-6
    assert np.std(np.diff(stamps)) < 0.1 * np.std(np.diff(logs)), \
        (np.std(np.diff(stamps)), np.std(np.diff(logs)))
