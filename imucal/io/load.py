"""One entry point for every analysis command: a session .mcap, a contract .csv, or a flight log
(PX4 .ulg, ArduPilot .bin, ROS 2 bag; imucal/logs/, docs/flight-logs.md) → ImuData."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from imucal._memory import release
from imucal.algo.median import median
from imucal.algo.timebase import Timebase, fit_timebase
from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits, read_imu_csv
from imucal.io.imu_data import DeadStretch, ImuData, from_session, session_timebase
from imucal.io.output import check_input_file
from imucal.logs.common import DEFAULT_SELECTION, SourceSelection
from imucal.session import records as mcap_records
from imucal.session import schema as ss
from imucal.session.model import HOST_STAMPED, SensorConfig, Session, without_temperature
from imucal.session.reader import read_session

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np


def is_session_file(path: Path) -> bool:
    """An MCAP file by its opening magic, or by its closing one when the opening is damaged
    (the reader reads such a file and names the damage)."""
    magic = mcap_records.MAGIC
    try:
        with open(path, "rb") as f:
            if f.read(len(magic)) == magic:
                return True
            size = f.seek(0, 2)
            if size < 2 * len(magic):
                return False
            f.seek(size - len(magic))
            return f.read(len(magic)) == magic
    except OSError:
        return False


def _is_samples_csv(path: Path) -> bool:
    """Text whose header names the contract's sample columns (units and separators as the CSV
    reader takes them: imucal.io.output.csv_table_kind)."""
    from imucal.io.file_magic import content_kind
    from imucal.io.output import SAMPLES_CSV, csv_table_kind

    if content_kind(path) != "text":
        return False
    kind = csv_table_kind(path)
    return kind is not None and kind[0] == SAMPLES_CSV


def reads_as_session(path: Path) -> bool:
    """Whether the session reader takes ``path``: an MCAP by its magic (:func:`is_session_file`),
    or a ``.mcap`` that is not a CSV of samples (the reader names its damage); a CSV saved as
    ``.mcap`` is read as the CSV it is (docs/flight-logs.md)."""
    return is_session_file(path) or (path.suffix.lower() == ".mcap" and
                                      not _is_samples_csv(path))


_LOG_SUFFIXES = {".ulg": "a PX4 ULog (it does not start with the ULog magic)",
                 ".bin": "an ArduPilot DataFlash log (it does not start with an FMT record)"}


def _refuse_text_log(path: Path) -> None:
    """A ``.ulg`` / ``.bin`` of text that is no CSV of samples: neither reader takes it, and the
    log reader's "cut short inside its format definitions" would send the user to copy it
    again."""
    from imucal.io.file_magic import content_kind
    from imucal.io.imu_csv import REQUIRED

    what = _LOG_SUFFIXES.get(path.suffix.lower())
    if what is None or content_kind(path) != "text" or _is_samples_csv(path):
        return
    raise ImucalError(f"{path}: a text file, not {what}, nor an IMU CSV (its header must name "
                      f"{', '.join(REQUIRED)}): give the log itself, or a contract CSV")


def load_imu(path: str | Path, units: CsvUnits | None = None,
             selection: SourceSelection | None = None) -> ImuData:
    """Load IMU data by file type: a session (.mcap), a flight log or bag (``selection`` picks
    its IMU source), or a contract CSV; unit options apply to CSVs only."""
    return load_imu_and_session(path, units, selection)[0]


def load_imu_and_session(path: str | Path, units: CsvUnits | None = None,
                         selection: SourceSelection | None = None, truth: bool = True,
                         ) -> tuple[ImuData, Session | None]:
    """As :func:`load_imu`, and the session the data were decoded from (None for a flight log
    or CSV), for callers that need both without reading the file twice. ``truth=False``: a
    simulated session's ground truth is never decoded (only counted: neither the data nor the
    session returned hold it; 56 B per sample off the load's peak)."""
    from imucal.logs import read_log

    path = Path(path)
    sel = selection or DEFAULT_SELECTION
    kind = _input_kind(path, sel)
    check_options_apply(path, kind, units)
    if kind == "session":
        session, found, dead = _read_session_dead(path, truth)
        data = from_session(session)
        release()  # the reader's and the decoding's freed heap, before the analysis adds to it
        data.dead_stretches = dead
        data.notes.extend(found)
        data.load_warnings.extend(found)
        data.path = str(path)
        if session.samples == 0:
            raise ImucalError(no_samples_reason(session, path))
        return _enough(data, path), session
    if kind != "csv":
        try:
            log = read_log(path, sel, kind)
        except ImucalError as exc:
            if kind == "rosbag" and is_session_file(path) and "no IMU data" in str(exc):
                raise ImucalError(_topic_not_in_session(path, sel)) from None
            raise
        log.path = str(path)
        return _enough_log(log, path), None
    data = read_imu_csv(path, units)
    data.path = str(path)
    return plausible_csv(_enough(data, path), path, units), None


def input_kind(path: str | Path, selection: SourceSelection | None = None) -> str:
    """What :func:`load_imu` reads ``path`` as, by its content: "session", "csv" or the flight
    log's kind (imucal.logs.log_kind); raises ImucalError for what none of them reads."""
    return _input_kind(Path(path), selection or DEFAULT_SELECTION)


SESSION_TOPICS = (None, ss.SAMPLE_TOPIC, ss.SAMPLE_BLOCK_TOPIC)
"""``--topic`` values that name a session's own samples (either layout) or none."""


def _input_kind(path: Path, sel: SourceSelection) -> str:
    """"session", "csv" or the flight log's kind (imucal.logs.log_kind), refusing what none of
    them reads."""
    from imucal.logs import log_kind

    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    check_input_file(path)  # a FIFO would block every reader below, /dev/zero never end
    kind = log_kind(path)
    if kind is None and sel.topic not in SESSION_TOPICS and is_session_file(path):
        kind = "rosbag"  # e.g. --topic /imu/data of a session: read as ROS tools read it
    if kind is not None:
        return kind
    if path.is_dir():
        raise ImucalError(f"{path}: is a directory (and not a ROS 2 bag: no metadata.yaml); give "
                          "a session .mcap, a flight log (.ulg, .bin) or a contract .csv")
    if sel.imu not in (None, 0):
        raise ImucalError(f"{path}: --imu {sel.imu}: an imucal session or CSV holds one IMU")
    if reads_as_session(path):
        return "session"
    _refuse_text_log(path)
    if sel.topic is not None:
        raise ImucalError(f"{path}: --topic {sel.topic}: a CSV has no topics (it holds one "
                          "IMU); omit --topic")
    return "csv"


def _topic_not_in_session(path: Path, sel: SourceSelection) -> str:
    """The error for ``--topic`` naming what an imucal session (read as a ROS bag for that
    topic) does not hold: the session's own IMU channel is right there."""
    return (f"{path}: --topic {sel.topic}: not in this session, which holds no ROS Imu "
            f"messages; its IMU is {ss.SAMPLE_TOPIC} (omit --topic)")


def check_options_apply(path: Path, kind: str, units: CsvUnits | None) -> None:
    """Refuse a unit option that does not apply to the input (README: an option the input
    does not take is refused, not ignored): ``--accel-unit/--gyro-unit/--accel-range/
    --gyro-range`` on a session or flight log (they record their own units and ranges), and a
    range on a CSV whose values are not in counts (the range scales counts only). An option
    given at its default cannot be told from one not given, and changes nothing."""
    if units is None:
        return
    from imucal.io.imu_csv import DEFAULT_CSV_UNITS as D

    given = [(f"--accel-unit {units.accel_unit}", units.accel_unit != D.accel_unit),
             (f"--gyro-unit {units.gyro_unit}", units.gyro_unit != D.gyro_unit),
             (f"--accel-range {units.accel_range}", units.accel_range != D.accel_range),
             (f"--gyro-range {units.gyro_range}", units.gyro_range != D.gyro_range)]
    if kind != "csv":
        named = [name for name, differs in given if differs]
        if named:
            what = "an imucal session" if kind == "session" else "a flight log"
            raise ImucalError(f"{path}: {', '.join(named)}: the unit options apply to a CSV "
                              f"only; {what} records its own units and ranges (omit "
                              f"{'them' if len(named) > 1 else 'it'})")
        return
    for sensor, unit, (name, differs) in (("accel", units.accel_unit, given[2]),
                                          ("gyro", units.gyro_unit, given[3])):
        if differs and unit != "counts":
            raise ImucalError(f"{path}: {name}: a range scales raw counts only "
                              f"(--{sensor}-unit counts); this CSV's {sensor} values are read "
                              f"in {unit}, which the range does not change (omit it, or give "
                              f"--{sensor}-unit counts)")


def _read_session_checked(path: Path, truth: bool) -> tuple[Session, list[str]]:
    """The session (``truth`` False: without its ground truth) and its warnings: the reader's
    (damage), then the doubts about its counts (a dead sensor, a wrong range)."""
    session, found, _ = _read_session_dead(path, truth)
    return session, found


def _read_session_dead(path: Path, truth: bool,
                       ) -> tuple[Session, list[str], list[DeadStretch]]:
    """:func:`_read_session_checked`, and the dead stretches left out (their warnings are among
    the warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        session = read_session(path, truth=truth)  # its values never decoded without it
    from imucal.errors import reissue_developer_warnings

    found = [str(w.message) for w in reissue_developer_warnings(caught)]
    session, dead = drop_dead_session_stretches(session, path.name)  # before the doubts
    found.extend(d.warning for d in dead)
    for doubt in (dead_sensor_doubt(session), config_doubt(session)):
        if doubt is not None:
            found.append(f"{path.name}: {doubt}")
    return session, found, dead


@dataclass(frozen=True)
class SessionCounts:
    """A session's samples as its raw counts and their instants: what ``imucal export`` writes
    (the values are :func:`imucal.io.imu_data.sample_values` of the counts, a block at a time),
    without the float arrays, the counter, the timestamps or the truth beside them."""

    t: np.ndarray
    """Sample instants, s, from the first sample (:func:`from_session`'s)."""
    raw: np.ndarray
    """N×7 int16 counts (accel xyz, temperature, gyro xyz)."""
    config: SensorConfig
    temperature: bool
    """False for a session imported from a log without temperature (no temp column)."""
    warnings: list[str]
    """As :func:`load_imu_and_session` gives them in ``load_warnings``."""
    rate_hz: float = 0.0
    """The sample rate :func:`from_session` gives (the time base's, else the configured)."""
    session: Session | None = None
    """The session itself, when asked to keep it (:func:`session_data`)."""
    timebase: Timebase | None = None
    """The time base ``t`` and ``rate_hz`` are of (:func:`session_data` fits it once)."""
    dead_stretches: list[DeadStretch] | None = None
    """The dead stretches left out (:attr:`ImuData.dead_stretches`)."""


def load_session_counts(path: str | Path, selection: SourceSelection | None = None,
                        keep_session: bool = False, units: CsvUnits | None = None,
                        ) -> SessionCounts | None:
    """A session's t and raw counts (None when ``path`` is a flight log, a bag or a CSV: read
    those with :func:`load_imu`), refused as :func:`load_imu` refuses it. Its peak is the
    session's arrays and the time base's fit, 40-60 B per sample, not the 150 of loading it
    whole (issue 19 item 1). ``keep_session``: the session kept beside them (its counter, 4 B
    per sample more), so that :func:`session_data` decodes it without reading the file again
    (``report -o x.csv`` of a recording that turns out to move)."""
    path = Path(path)
    if _input_kind(path, selection or DEFAULT_SELECTION) != "session":
        return None
    check_options_apply(path, "session", units)  # the CSV unit options (``units``) refused
    session, found, dead = _read_session_dead(path, truth=False)
    if session.samples == 0:
        raise ImucalError(no_samples_reason(session, path))
    _check_enough(session.samples, path)
    raw, config = session.raw, session.config
    temperature = not without_temperature(session.metadata)
    counter, device_time_us = session.unwrapped_counter(), session.device_time_us
    # a device that restarted: its runs joined on the host's clock, which is let go below
    tb = session_timebase(session, counter) if session.restarts else None
    kept = None
    if keep_session:  # without the host's log times (8 B per sample): from_session reads none
        from dataclasses import replace

        import numpy as np

        kept = replace(session, log_time_ns=np.empty(0, np.uint64),  # nor the device times
                       device_time_us=np.empty(0, session.device_time_us.dtype))  # (fitted)
    del session  # its other arrays (the raw counter, the host's times) before the fit
    release()
    if tb is None:
        tb = fit_timebase(counter, device_time_us, host_stamped=config.source == HOST_STAMPED,
                          nominal_rate_hz=config.rate_hz)
    rate = 1.0 / tb.period_s if tb.period_s and math.isfinite(tb.period_s) else config.rate_hz
    if tb.note:  # a clock that stood still or stepped coarsely (said as from_session says it)
        found = [*found, tb.note]
    return SessionCounts(tb.t, raw, config, temperature, found, float(rate), kept, tb, dead)


def session_data(counts: SessionCounts, gyro: bool = True) -> ImuData:
    """The data :func:`load_imu_and_session` gives (``truth=False``) of the session
    :func:`load_session_counts` kept (``keep_session``), its ``t`` the counts' own;
    ``gyro`` False: without the gyro (:func:`imucal.io.imu_data.from_session`)."""
    session = counts.session
    if session is None:
        raise ValueError("load_session_counts(keep_session=True) keeps the session")
    data = from_session(session, timebase=counts.timebase, gyro=gyro)  # not a second fit
    data.dead_stretches = list(counts.dead_stretches or [])
    data.notes.extend(counts.warnings)
    data.load_warnings.extend(counts.warnings)
    return data


def no_samples_reason(session: Session, path: Path,
                      consequence: str = "so nothing can be analysed") -> str:
    """Why a session yields no samples: the damage that took them when the reader found any
    (the warning alone is not printed by a command that stops at this error)."""
    if session.truncated:
        from imucal.session.reader import truncation_reason

        lost = (f"all {session.dropped:,} samples were in damaged chunks" if session.dropped
                else "every chunk of samples is damaged or missing")
        return (f"{path}: {truncation_reason(session)}: no sample could be recovered "
                f"({lost}), {consequence}")
    return f"{path}: the session holds no samples"


STILL_GYRO_RAD_S = 0.1
"""A sample turning slower than this (about 6 deg/s) counts as still for :func:`config_doubt`."""
GRAVITY_BAND_G = (0.7, 1.4)
"""At rest the accelerometer reads 1 g; a range off by a factor of two reads 0.5 or 2 g."""
DOUBT_SUBSAMPLE = 8192
"""Samples :func:`config_doubt` looks at (evenly spread), so it costs nothing on long sessions."""


def dead_sensor_doubt(session: Session) -> str | None:
    """Whether the accelerometer or the gyro gave the same counts in every sample: no sensor
    does (its noise alone moves the counts by several), but an unpowered chip, a stuck I2C bus
    or a wrong address reads constant registers (often all zero). Looks at the same even
    subsample as :func:`config_doubt`; None when both sensors vary (or too few samples)."""
    import numpy as np

    n = session.samples
    if n < 10:
        return None
    raw = session.raw[:: max(1, n // DOUBT_SUBSAMPLE)]
    dead = [name for name, cols in (("accelerometer", slice(0, 3)), ("gyro", slice(4, 7)))
            if not np.ptp(raw[:, cols], axis=0).any()]
    if not dead:
        return None
    what = " and the ".join(dead)
    values = ", ".join(f"{name} {raw[0, cols].tolist()}" for name, cols in
                       (("accelerometer", slice(0, 3)), ("gyro", slice(4, 7)))
                       if name in dead)
    zero = not raw[0, [c for name, cols in (("accelerometer", (0, 1, 2)), ("gyro", (4, 5, 6)))
                       if name in dead for c in cols]].any()
    return (f"the {what} read the same counts in every sample ({values}): "
            f"{not_measuring(zero)}")


ASLEEP = ("an MPU-6050 left asleep reads 0: it powers up with PWR_MGMT_1 (0x6B) = 0x40, and "
          "the sketch must write 0 there to wake it")


def not_measuring(zero: bool) -> str:
    """The cause and fix of a sensor whose every sample is one value (0: ``zero``)."""
    causes = (f"{ASLEEP}; or it is unpowered, not wired, or a logger filled a missing column"
              if zero else "unpowered, a stuck I2C bus, or another device at its address")
    return (f"the sensor is not measuring ({causes}); check the wiring and record again — "
            "nothing in these samples is a measurement")


def dead_sensors(data: ImuData) -> list[tuple[str, bool]]:
    """(sensor, all zero) of each of a CSV's sensors whose three columns hold one value each on
    every sample: no sensor's noise leaves its value alone for two samples running."""
    import numpy as np

    out: list[tuple[str, bool]] = []
    if data.n < 10:
        return out
    for name, values in (("accelerometer", data.accel), ("gyro", data.gyro)):
        if not np.ptp(values, axis=0).any():
            out.append((name, not values[0].any()))
    return out


DEAD_STRETCH_ROWS = 50
DEAD_STRETCH_S = 1.0
"""A stretch of at least this many samples and seconds over which all six axes repeat the
sample before exactly is a sensor that stopped measuring mid-recording (finding T11-6): no
sensor's noise leaves six axes alone for two samples running; a hung I2C bus or a brown-out
with the logger writing on does (all zero, or the last values read)."""


def dead_stretches(accel, gyro, t) -> list[tuple[int, int]]:
    """Every run of samples [i, j) each of which repeats sample i's six values exactly, when it
    holds :data:`DEAD_STRETCH_ROWS` samples and spans :data:`DEAD_STRETCH_S` (``t`` s; None:
    the samples alone decide), and is not the whole recording (that is :func:`dead_sensors`');
    in order. ``accel``/``gyro`` N×3 of any type compared exactly (SI values or raw counts)."""
    import numpy as np

    n = len(accel)
    if n < DEAD_STRETCH_ROWS:
        return []
    same = np.zeros(n + 1, np.int8)  # 1 B per sample; the comparisons a block at a time
    for a in range(1, n, 1 << 20):
        b = min(n, a + (1 << 20))
        same[a:b] = (accel[a:b] == accel[a - 1:b - 1]).all(axis=1) & \
            (gyro[a:b] == gyro[a - 1:b - 1]).all(axis=1)
    edges = np.flatnonzero(np.diff(same))  # runs of repeats: [edges[2k], edges[2k + 1])
    out = []
    for start, stop in zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True):
        i, j = start, stop + 1  # the sample repeated, and the run after it
        if j - i < DEAD_STRETCH_ROWS or (i == 0 and j == n) or \
                (t is not None and t[j - 1] - t[i] < DEAD_STRETCH_S):
            continue
        out.append((i, j))
    return out


REPEAT_BLOCK = 256
"""Samples per block over which :func:`repeated_samples` takes each axis' own repeat rate (a
few seconds at most: the rates of a still stretch are not those of a move)."""
REPEAT_WARN_FRACTION = 0.01
"""Samples repeating the one before on all six axes beyond what the axes' quantised noise gives
(:func:`repeated_samples`), as a fraction of the samples, above which drift, calibrate and fuse
warn (:func:`repeat_warning`). Measured on simulated still recordings (MPU-6050 noise, 300 s at
100 Hz, three seeds), a sample lost and the last one read again (a FIFO underrun) at 1 / 3 /
10 / 20 % of the samples: drift's noise densities +0.8 / +2.6 / +8.6 / +19 %, the Allan
deviation at the shortest τ −0.45 / −1.3 / −4.7 / −9.3 %, the per-sample σ unchanged; a driver
polling faster than the output data rate, as many repeats: +0.5 / +1.3 / +3.7 / +4.9 %. Up to
1 % the noise density moves by under 1 %, within its own scatter between recordings; beyond, the
bias grows with the share. Real files stay below it: BROAD's trials repeat at most 0.50 % of
their samples on all six axes (26_disturbed_phone_vibration_A, runs of up to 6; 0.28 % in
24_disturbed_tapping_A, the rest under 0.06 %), imu_tk, Ferraris and the shared flight logs
none."""


@dataclass(frozen=True)
class Repeats:
    """:func:`repeated_samples`' count."""

    samples: int
    """Samples whose six values equal the sample before's exactly."""
    expected: float
    """How many the axes' own repeat rates give when they repeat independently (a quantised
    sensor at low noise: an MPU-6050 with the 5 Hz DLPF at 1 kHz repeats 80 % of its samples on
    all six axes, each axis on its own), a block of :data:`REPEAT_BLOCK` at a time."""
    n: int
    """Samples looked at."""

    @property
    def excess(self) -> float:
        """The fraction of the samples that repeat beyond :attr:`expected`."""
        return max(0.0, self.samples - self.expected) / self.n if self.n else 0.0


def repeated_samples(accel, gyro) -> Repeats:
    """The samples that repeat the sample before on all six axes exactly (``accel``/``gyro``
    N×3 of any type: SI values or raw counts) and how many of them independent axes would give.
    No sensor's noise leaves six axes alone for a sample unless each axis is quantised coarsely
    against its noise — then each repeats often on its own, and the six together as often as
    the product of their rates; a driver that reads the data registers again before the next
    sample (polling faster than the output data rate), a FIFO underrun or a link that fills a
    lost sample with the last repeats all six together, far more often than that product."""
    import numpy as np

    n = len(accel)
    if n < 2:
        return Repeats(0, 0.0, n)
    count, expected = 0, 0.0
    step = REPEAT_BLOCK * 4096
    for a in range(1, n, step):
        b = min(n, a + step)
        eq = np.concatenate([accel[a:b] == accel[a - 1:b - 1], gyro[a:b] == gyro[a - 1:b - 1]],
                            axis=1)
        count += int(eq.all(axis=1).sum())
        m = len(eq)
        full = m // REPEAT_BLOCK * REPEAT_BLOCK
        rates = [eq[:full].reshape(-1, REPEAT_BLOCK, 6).mean(axis=1)]
        if full < m:
            rates.append(eq[full:].mean(axis=0, keepdims=True))
        sizes = np.r_[np.full(full // REPEAT_BLOCK, REPEAT_BLOCK), [m - full] if full < m else []]
        expected += float(sizes @ np.prod(np.concatenate(rates), axis=1))
    return Repeats(count, expected, n)


def repeat_warning(data: ImuData, repeats: Repeats | None = None) -> str | None:
    """The warning of drift, calibrate and fuse when more than :data:`REPEAT_WARN_FRACTION` of
    the samples repeat the one before on all six axes beyond what the axes' quantised noise
    gives (:func:`repeated_samples`), else None. Those samples are kept, drift's included:
    which of them the driver repeated cannot be told from those the sensor's quantised noise
    did; left out as gaps they would mend a FIFO underrun's (simulated: the noise density
    within 0.4 % up to 3 % repeated) but not a stream read faster than its sensor's rate (its
    time base is the reads', and no sample is missing), and from 10 % on the gaps leave drift
    no window of 100 samples (it refuses)."""
    r = repeats or repeated_samples(data.accel, data.gyro)
    if r.excess <= REPEAT_WARN_FRACTION:
        return None
    return (f"{r.samples:,} samples ({100 * r.samples / r.n:.1f} %) repeat the sample before "
            f"exactly on all six axes, where the axes' own quantised noise gives "
            f"{r.expected:,.0f}: the driver read the data registers again before the next "
            "sample (polling faster than the output data rate), or a FIFO underrun or a link "
            "filled lost samples with the last; they bias noise densities up and the shortest-τ "
            "Allan deviation down (simulated, 1 / 3 / 10 % of the samples repeated: noise "
            "density +0.8 / +2.6 / +9 %) — read the sensor at its output data rate (on its "
            "data-ready interrupt, or as SMPLRT_DIV "
            "sets it)")


def dead_stretch(accel, gyro, t) -> tuple[int, int] | None:
    """The longest of :func:`dead_stretches`, None when there is none."""
    found = dead_stretches(accel, gyro, t)
    return max(found, key=lambda r: r[1] - r[0]) if found else None


def _stretch_words(values, i: int, j: int, t, n: int, unit: str, offset: int = 0,
                   at: Callable[[int], str] | None = None) -> str:
    """What a :func:`dead_stretch` [i, j) of ``n`` samples read (``values``: sample i's six),
    where (``t`` s; ``unit`` "line" or "sample", numbered from ``offset``; ``at``: how sample
    k is named instead) and for how long."""
    what = "0 on every axis" if not values.any() else \
        "the values " + ", ".join(f"{v:.4g}" for v in values)
    return (f"the accelerometer and gyro read {what} on all {j - i:,} samples "
            f"{_stretch_where(i, j, t, n, unit, offset, at)}: the sensor stopped measuring "
            "there (a hung I2C bus or a brown-out, the logger writing on; no sensor's noise "
            "leaves six axes alone for two samples)")


def _stretch_where(i: int, j: int, t, n: int, unit: str, offset: int = 0,
                   at: Callable[[int], str] | None = None) -> str:
    """``from t = … (sample …) to …, 12.3 s`` of a stretch [i, j) (:func:`_stretch_words`)."""
    def default_at(k: int) -> str:
        return f"t = {t[k]:.3f} s ({unit} {k + offset:,})"

    name = at or default_at
    span = f"from {name(i)} to the end" if j == n else f"from {name(i)} to {name(j - 1)}"
    return f"{span}, {t[j - 1] - t[i]:.1f} s"


def dead_stretch_error(data: ImuData, line_offset: int | None = None) -> str | None:
    """The refusal of samples with a :func:`dead_stretch`, naming where it lies (CSV lines
    when ``line_offset`` is given: line = row + offset; else sample numbers), or None."""
    import numpy as np

    found = dead_stretch(data.accel, data.gyro, data.t)
    if found is None:
        return None
    i, j = found
    words = _stretch_words(np.r_[data.accel[i], data.gyro[i]], i, j, data.t, data.n,
                           "line" if line_offset is not None else "sample", line_offset or 0)
    return f"{words} — cut those samples out and give the rest: nothing in them is a measurement"


def left_out_dead(found: list[tuple[int, int]], values, t, name: str = "",
                  at: Callable[[int], str] | None = None,
                  ) -> tuple[np.ndarray, list[DeadStretch]]:
    """The one way a recording that no tool edits (a captured session, a flight log) is read
    without its :func:`dead_stretches` ``found`` (finding T11-6; docs/conventions.md §3.1): the
    samples to keep, and each stretch as a :class:`DeadStretch` with its warning, prefixed
    ``name: ``: one inside the recording is left out as a gap, one at its start or end as lost
    there. ``values(i)``: sample i's six values in SI (for the words); ``t``: the samples'
    instants, s; ``at``: how sample k is named (default ``t = … s (sample k)``)."""
    import numpy as np

    n = len(t)
    keep = np.ones(n, bool)
    for i, j in found:
        keep[i:j] = False
    kept_before = np.cumsum(keep)  # rows kept up to and with each sample
    out = []
    for i, j in found:
        where = "end" if j == n else "start" if i == 0 else "gap"
        left = {"end": "left out as lost at the end", "start": "left out as lost at the start",
                "gap": "left out as a gap"}[where]
        warning = (f"{name + ': ' if name else ''}"
                   f"{_stretch_words(np.asarray(values(i)), i, j, t, n, 'sample', at=at)}: "
                   f"those {j - i:,} samples are {left}, the rest read (nothing in them is a "
                   "measurement)")
        out.append(DeadStretch(j - i, float(t[j - 1] - t[i]), where,
                               int(kept_before[j - 1]), _stretch_where(i, j, t, n, "sample",
                                                                       at=at), warning))
    return keep, out


def drop_dead_stretches(session: Session, name: str = "") -> tuple[Session, list[str]]:
    """:func:`drop_dead_session_stretches`, with the stretches' warnings."""
    session, found = drop_dead_session_stretches(session, name)
    return session, [d.warning for d in found]


def drop_dead_session_stretches(session: Session, name: str = "",
                                ) -> tuple[Session, list[DeadStretch]]:
    """A captured session without its :func:`dead_stretches` (on its raw counts, timed by its
    time base), and each as a :class:`DeadStretch` whose warning is prefixed ``name: ``: every
    stretch's samples are left out as the samples of a damaged chunk are (:func:`left_out_dead`)
    — one inside the recording is a gap of the counter, one at its start or end is counted in
    ``lost_before`` / ``lost_after`` — so the rest is read and nothing in them reaches an
    analysis; the pose annotations it took samples of are named on it (calibrate says so). A
    simulated session (whose noise-free poses may hold still counts) is kept whole, as is one
    without a stretch (the session itself, not a copy)."""
    from dataclasses import replace

    import numpy as np

    n = session.samples
    if session.config.source == "sim" or n < DEAD_STRETCH_ROWS:
        return session, []
    accel, gyro = session.raw[:, 0:3], session.raw[:, 4:7]
    if not dead_stretches(accel, gyro, None):  # the usual case: no fit of the time base
        return session, []
    t = session_timebase(session).t
    found = dead_stretches(accel, gyro, t)
    if not found:
        return session, []
    cfg = session.config
    scale = np.r_[[cfg.accel_scale] * 3, [cfg.gyro_scale] * 3]
    keep, said = left_out_dead(found, lambda i: session.raw[i, [0, 1, 2, 4, 5, 6]] * scale, t,
                               name)
    said = _poses_lost(session, found, said)
    lost_before = found[0][1] if found[0][0] == 0 else 0
    lost_after = n - found[-1][0] if found[-1][1] == n else 0
    kept = np.flatnonzero(keep)
    m = len(kept)
    restarts = sorted({int(np.searchsorted(kept, r)) for r in session.restarts} - {0, m})
    per_sample = {k: getattr(session, k)[keep] for k in
                  ("raw", "counter", "device_time_us", "log_time_ns")
                  if len(getattr(session, k)) == n}
    return replace(session, **per_sample, restarts=restarts,
                   lost_before=session.lost_before + lost_before,
                   lost_after=session.lost_after + lost_after), said


def _poses_lost(session: Session, found: list[tuple[int, int]], said: list[DeadStretch],
                ) -> list[DeadStretch]:
    """``said`` with each stretch's share of the session's pose annotations (:class:`DeadStretch`
    ``poses``: their rows in the session as recorded)."""
    from dataclasses import replace

    if not session.poses:
        return said
    counter = session.unwrapped_counter()
    rows = [(p, *session.pose_rows(p, counter)) for p in session.poses]
    out = []
    for (i, j), d in zip(found, said, strict=True):
        hit = tuple((pose_name(p.pose, p.label), min(b, j) - max(a, i), b - a)
                    for p, a, b in rows if min(b, j) > max(a, i))
        out.append(replace(d, poses=hit) if hit else d)
    return out


def pose_name(pose: int, label: str = "") -> str:
    """How a pose annotation is named: by its label (``the z up pose``, ``pose 3``), else its
    number."""
    if not label:
        return f"pose {pose}"
    return label if label.lower().startswith("pose") else f"the {label} pose"


def config_doubt(session: Session) -> str | None:
    """Whether the configuration's accelerometer range fits the counts: the median magnitude of
    (mostly) still samples, at the configured range, is about 1 g. A metadata record sits outside
    the CRC-checked chunks (docs/session-format.md), so a damaged ``accel_range_g`` that is still
    one of the chip's ranges would otherwise convert every sample wrongly without a word. Looks at
    an even subsample; None when it fits (or there are too few samples to tell)."""
    import numpy as np

    from imucal import mpu6050

    n = session.samples
    if n < 10:
        return None
    raw = session.raw[:: max(1, n // DOUBT_SUBSAMPLE)]
    cfg = session.config
    a = np.linalg.norm(raw[:, 0:3].astype(np.float64), axis=1) * (cfg.accel_scale / mpu6050.G0)
    w = np.linalg.norm(raw[:, 4:7].astype(np.float64), axis=1) * cfg.gyro_scale
    still = w < STILL_GYRO_RAD_S
    g = float(median(a[still] if still.sum() >= 10 else a))
    lo, hi = GRAVITY_BAND_G
    if lo <= g <= hi or g == 0.0:
        return None
    r = cfg.accel_range_g
    fits = min(mpu6050.ACCEL_RANGES, key=lambda alt: abs(np.log(g * alt / r)))
    hint = (f"; at ±{fits} g it would read {g * fits / r:.2f} g" if fits != r else "")
    return (f"the accelerometer reads {g:.2f} g at rest (median), not about 1 g, at the "
            f"configured range ±{r} g (accel_range_g in the imucal.config record, which no "
            f"checksum covers): the configuration may be wrong{hint}")


MIN_SAMPLES = 2
"""Fewer samples have no sample rate: nothing can be analysed."""
ACCEL_LIMIT_G = 32.0
GYRO_LIMIT_DPS = 4000.0
"""Twice the MPU-6050's widest ranges (±16 g, ±2000 deg/s): a calibrated reading may exceed a
range a little, a value beyond these was never measured by the chip."""
LOG_ACCEL_LIMIT_G = 320.0
LOG_GYRO_LIMIT_DPS = 40000.0
"""Flight logs: ten times the widest ranges of any IMU a flight controller logs (±32 g,
±4000 deg/s: ICM-45686; most are ±16 g / ±2000 deg/s, BMI088 ±24 g). A sensor clips at its range
and the logged value is at most its calibration's few percent beyond, so a real flight, a crash
included, never exceeds these; a value beyond them is a corrupt record (ULog and DataFlash carry
no checksum: one flipped exponent bit makes 9.8 m/s² read 1.8e20, docs/flight-logs.md)."""
LOG_TEMP_LIMITS_C = (-100.0, 200.0)
"""Flight logs: IMU die temperatures beyond these are corrupt (the chips work from −40 to 85 °C,
heated boards hold 45–85 °C; nothing logs −100 or 200 °C and keeps measuring)."""


def _enough(data: ImuData, path: Path) -> ImuData:
    _check_enough(data.n, path)
    return data


def _enough_log(data: ImuData, path: Path) -> ImuData:
    """:func:`_enough` for a flight log, which damage may leave with one sample (it is
    refused as a one-row CSV is, the damage named: the command's warnings are not reached)."""
    if data.n < MIN_SAMPLES:
        damage = (data.log_info or {}).get("warnings") or []
        why = f" — {damage[0]}" + (f" (and {len(damage) - 1} more)" if len(damage) > 1 else "") \
            if damage else ""
        raise ImucalError(f"{path}: {data.n} sample(s): at least {MIN_SAMPLES} are needed "
                          f"(a sample rate needs two){why}")
    return data


def _check_enough(n: int, path: Path) -> None:
    if n < MIN_SAMPLES:
        raise ImucalError(f"{path}: {n} sample(s): at least {MIN_SAMPLES} are needed "
                          "(a sample rate needs two)")


def beyond_limits(values, limit: float):
    """Per sample (row of an N×3 array): not finite, or an axis beyond ±``limit`` — the one
    plausibility test of the CSV loader and the flight-log readers."""
    import numpy as np

    v = np.asarray(values, float)
    with np.errstate(invalid="ignore"):
        return ~(np.abs(v) <= limit).all(axis=-1)


ZEROED_RUN_MAX = 2
"""Flight logs: a sensor's three axes exactly 0.0 on this many samples running at most, amid
samples that are not, is a zeroed record (finding T11-2): a live IMU's noise never leaves a
float at exactly 0 on three axes, and a zero block inside one message leaves the message
sequence whole (T10-1's check at a break does not see it)."""


def zeroed_samples(values) -> np.ndarray:
    """Per sample (row of an N×3 array): its three axes exactly 0.0 (or −0.0) in a run of at
    most :data:`ZEROED_RUN_MAX` such samples with a sample that is not on each side (a longer
    run, or all of them, is a sensor reading 0, which the loader names otherwise)."""
    import numpy as np

    v = np.asarray(values, float)
    zero = (v == 0.0).all(axis=-1)
    out = np.zeros(len(v), bool)
    if not zero.any() or zero.all():
        return out
    z = np.r_[0, zero.astype(np.int8), 0]
    edges = np.flatnonzero(np.diff(z))
    for a, b in zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True):
        if b - a <= ZEROED_RUN_MAX and a > 0 and b < len(v):
            out[a:b] = True
    return out


def impossible_log_samples(accel, gyro, temp=None) -> dict[str, np.ndarray]:
    """Masks of the flight-log samples whose values no IMU measures (``accel``, ``gyro``,
    ``temp``: not finite or beyond LOG_ACCEL_LIMIT_G / LOG_GYRO_LIMIT_DPS / LOG_TEMP_LIMITS_C;
    ``accel0``, ``gyro0``: three axes exactly 0 amid samples that are not,
    :func:`zeroed_samples`)."""
    import numpy as np

    from imucal.mpu6050 import G0

    out = {"accel": beyond_limits(accel, LOG_ACCEL_LIMIT_G * G0),
           "gyro": beyond_limits(gyro, np.radians(LOG_GYRO_LIMIT_DPS)),
           "accel0": zeroed_samples(accel), "gyro0": zeroed_samples(gyro)}
    if temp is not None:
        lo, hi = LOG_TEMP_LIMITS_C
        t = np.asarray(temp, float)
        with np.errstate(invalid="ignore"):
            out["temp"] = ~((t >= lo) & (t <= hi))
    return out


def plausible_csv(data: ImuData, path: Path, units: CsvUnits | None) -> ImuData:
    """Refuse CSV values no MPU-6050 produces, and an accelerometer that does not read about
    one g: both mean the unit options do not match the file (docs/conventions.md §3.1)."""
    import numpy as np

    from imucal.mpu6050 import G0

    u = units or CsvUnits()
    dead = dead_stretch_error(data, line_offset=2)
    if dead is not None:
        raise ImucalError(f"{path}: {dead}")
    zeroed = np.flatnonzero(zeroed_samples(data.accel))
    if len(zeroed):  # (a gyro may round to 0 at rest: only the accelerometer's 1 g cannot)
        raise ImucalError(
            f"{path}: line {int(zeroed[0]) + 2:,}: the accelerometer reads exactly 0 on all "
            f"three axes where the rows beside it do not ({len(zeroed):,} such row(s)): a "
            "zeroed or damaged row, not a measurement; fix or remove that row")
    for sensor, zero in dead_sensors(data):
        reads = "exactly 0" if zero else "one value"
        said = (f"{path}: the {sensor} reads {reads} on all {data.n:,} samples: "
                f"{not_measuring(zero)}")
        if sensor == "accelerometer" and zero:  # no unit or range turns 0 into 1 g: refused
            raise ImucalError(said)  # as not measuring, not as read in the wrong unit
        data.load_warnings.append(said)  # (a noise-free simulation's: warned, as a session's)
    for name, values, limit, unit in (("accel", data.accel, ACCEL_LIMIT_G * G0, "m/s²"),
                                      ("gyro", data.gyro, np.radians(GYRO_LIMIT_DPS), "rad/s")):
        if beyond_limits(values, limit).any():
            peak = float(np.max(np.abs(values)))
            opt = (f"--accel-unit {u.accel_unit}" if name == "accel"
                   else f"--gyro-unit {u.gyro_unit}")
            raise ImucalError(
                f"{path}: {name} reaches {peak:.4g} {unit}, beyond anything an MPU-6050 "
                f"measures (±{ACCEL_LIMIT_G / 2:g} g, ±{GYRO_LIMIT_DPS / 2:g} deg/s): check "
                f"{opt} and the ranges")
    norm = float(median(np.linalg.norm(data.accel, axis=1))) / G0
    if not 0.3 <= norm <= 3.0:
        hint = (f"--accel-range {u.accel_range}" if u.accel_unit == "counts"
                else f"--accel-unit {u.accel_unit}")
        raise ImucalError(
            f"{path}: the accelerometer's median magnitude is {norm:.3g} g, not about 1 g "
            f"(gravity): the file's unit does not match {hint}")
    return data
