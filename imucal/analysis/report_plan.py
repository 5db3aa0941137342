"""What a report of one session shows, decided and computed: calibration when the session holds
still poses, drift and noise when it is still, attitude (and a gain sweep against the truth) when
it moves. :mod:`imucal.report` renders the :class:`ReportContent` this returns."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from imucal.errors import ImucalError

if TYPE_CHECKING:
    from imucal.analysis.calibrate import CalibrationResult, CalibrationSettings
    from imucal.analysis.drift import DriftResult
    from imucal.analysis.fuse import FuseResult, SweepResult
    from imucal.analysis.tempcal import TempcalResult
    from imucal.io.calibration_file import Calibration
    from imucal.io.imu_data import ImuData
    from imucal.io.load import SessionCounts


@dataclass
class ReportContent:
    """Everything a report shows of one session; a section is drawn for each result present."""

    data: ImuData
    """The samples analysed (calibrated when a calibration was applied)."""
    raw: ImuData
    """The samples as recorded."""
    info: dict | None = None
    calibration: CalibrationResult | None = None
    calibration_note: str | None = None
    """Why there is no calibration, when one was tried."""
    drift: DriftResult | None = None
    drift_note: str | None = None
    """Why a still recording has no drift and noise section: drift's refusal (finding T8-1)."""
    fused: list[tuple[FuseResult, float | None]] = field(default_factory=list)
    """Attitude results and their inclination RMSE against the truth (deg), when known."""
    q_true: np.ndarray | None = None
    sweep: SweepResult | None = None
    tempcal: TempcalResult | None = None
    """The temperature model of a still recording through ≥ 10 °C (imucal.analysis.tempcal)."""
    calibration_warning: str | None = None
    """``--calibration`` probably another board's (imucal.analysis.board_check), else None."""


STILL_FRACTION = 0.97
"""A recording quasi-static (:func:`imucal.analysis.fuse.quasi_static`, runs of ≥ 1 s) for at
least this fraction of its samples, and with at least this fraction of its 1 s windows within
drift's noise floor (:func:`imucal.analysis.stillness.still_window_fraction`, what
``imucal drift`` warns by), is still: drift and noise, no attitude. The second: the detector
averages 50 ms first, so that motor vibration does not count as motion of the attitude, and a
vehicle vibrating on the ground (a flight log's ~20 Hz at 4 deg/s σ) would count still while
drift's figures are of the vibration."""

CALIBRATE_STILL_FRACTION = 0.2
"""A recording that moves but stands still for more than this fraction of it is tried as a
calibration (its still stretches may be poses), as one with pose annotations always is."""


def tries_calibration(poses: bool, still: float) -> bool:
    """Whether the report tries a calibration of a recording: it has pose annotations, or it
    moves (``still`` < :data:`STILL_FRACTION`) with more than
    :data:`CALIBRATE_STILL_FRACTION` of it still."""
    return poses or CALIBRATE_STILL_FRACTION < still < STILL_FRACTION


def still_fraction(raw: ImuData, quasi: float) -> float:
    """The fraction :func:`analyse` decides by: the smaller of ``quasi`` (the quasi-static
    fraction of the samples) and the fraction of 1 s windows drift counts still."""
    from imucal.analysis.stillness import still_window_fraction

    if quasi < STILL_FRACTION:  # moving already: the windows cannot make it still
        return quasi
    dlpf = raw.config.dlpf_cfg if raw.config else None
    return min(quasi, still_window_fraction(raw.accel, raw.gyro, raw.rate_hz, dlpf))


def analyse(raw: ImuData, *, info: dict | None = None, calibration: Calibration | None = None,
            attitude: FuseResult | None = None, method: str | None = None,
            q_true: np.ndarray | None = None,
            progress: Callable[[str], None] | None = None,
            table_only: bool = False,
            calibration_settings: CalibrationSettings | None = None,
            reference_given: bool = False) -> ReportContent:
    """Run what the session supports: calibration when it holds still poses, drift and noise
    (and the temperature model when the temperature changed by ≥ 10 °C) when it is still,
    attitude (and a gain sweep against truth) when it moves. ``table_only``: only what the
    per-sample table shows (``report -o x.csv`` without ``--summary``): the samples and the
    attitude, and the calibration that decides whether the attitude is computed — not drift,
    the temperature model or the sweep, which only the HTML and the summary show (issue 19
    item 1: a still hour's Allan deviation was most of the CSV's time and memory).
    ``calibration_settings``: the calibration tried (``report --gravity/--latitude``; default
    imucal calibrate's). ``reference_given``: the user gave a reference (``--reference``): the
    attitude is computed and scored against it whatever the recording does (a still one
    too, finding T9-17: the reference was read, warned about and dropped)."""
    # drift (numba's Allan kernels) and the sweep imported where they run: ``report -o x.csv``
    # of a still recording loads neither numba nor scipy (issue 19 items 1 and 3)
    from imucal.analysis.fuse import fuse, inclination_rmse_deg, quasi_static
    from imucal.analysis.fuse_settings import DEFAULT_FUSE, fuse_settings
    from imucal.io.calibration_file import apply_calibration

    def step(msg: str) -> None:
        if progress is not None:
            progress(msg)

    data = apply_calibration(raw, calibration) if calibration is not None else raw
    content = ReportContent(data=data, raw=raw, info=info, q_true=q_true)
    if calibration is not None:  # as fuse, drift and preflight warn (session 8 T8-16)
        from imucal.analysis.board_check import other_board_warning

        content.calibration_warning = other_board_warning(raw, calibration)
    still = still_fraction(raw, float(quasi_static(raw, min_s=1.0).mean())
                           if raw.n > 10 else 0.0)
    if tries_calibration(bool(raw.poses), still) and not (table_only and
                                                             still >= STILL_FRACTION):
        # (not for a still recording's table: it shows no attitude whatever the calibration)
        step("calibrating")
        content.calibration, content.calibration_note = try_calibrate(raw, calibration_settings)
        if content.calibration is None and still >= STILL_FRACTION and len(raw.poses) <= 1:
            # tried for its pose annotation; the refusal's advice (record six poses) is not
            # for a drift recording (tester10's T10-5 addendum)
            content.calibration_note = ("a still recording in one orientation: no poses to "
                                        "calibrate (its drift and noise are analysed)")
    if still >= STILL_FRACTION and raw.n < DRIFT_MIN_SAMPLES and not table_only:
        content.drift_note = (f"{raw.n:,} samples, under the {DRIFT_MIN_SAMPLES:,} the report "
                              "analyses drift and noise on; record longer")
    if still >= STILL_FRACTION and raw.n >= DRIFT_MIN_SAMPLES and not table_only:
        from imucal.analysis.drift import drift

        step("drift and Allan deviation")
        try:
            content.drift = drift(data)
        except ImucalError as exc:  # e.g. a flight log whose gaps leave no whole window:
            content.drift = None  # said where the section would be, not dropped (T8-1)
            content.drift_note = _drift_refusal(str(exc), raw)
        step("temperature model")
        content.tempcal = try_tempcal(raw)
    moving = still < STILL_FRACTION and content.calibration is None
    if attitude is not None:
        content.fused.append((attitude, inclination_rmse_deg(attitude.q, q_true)
                              if q_true is not None else None))
    elif method is not None or moving or (q_true is not None and (
            reference_given or raw.log_info is not None)):
        step("attitude")
        r = fuse(data, fuse_settings(method) if method is not None else DEFAULT_FUSE)
        r.warnings[:] = [options_of("fuse", w, raw) for w in r.warnings]
        content.fused.append((r, inclination_rmse_deg(r.q, q_true) if q_true is not None
                              else None))
    if content.fused and q_true is not None and not table_only and content.fused[0][0].method in (
            "complementary", "compensation", "quaternion"):
        from imucal.analysis.fuse import sweep

        step("gain sweep")
        content.sweep = sweep(data, content.fused[0][0].method, None, q_true)
        content.sweep.warnings[:] = [options_of("sweep", w, raw)
                                     for w in content.sweep.warnings]
    return content


DRIFT_MIN_SAMPLES = 1000
"""A still recording shorter than this gets no drift and noise section (a note says so)."""


def _drift_refusal(why: str, raw: ImuData) -> str:
    """Drift's refusal as the report says it: with the gaps that caused it, when there are
    any, and ``imucal drift`` for the fix its words name."""
    gaps = len(raw.gaps)
    where = f" ({gaps:,} gaps in {raw.n:,} samples)" if gaps else ""
    return f"imucal drift refuses this recording{where}: {options_of('drift', why, raw)}"


REPORT_OPTIONS = frozenset({"--output", "--attitude", "--method", "--reference", "--summary",
                            "--gravity", "--latitude", "--height", "--force", "--calibration",
                            "--accel-unit", "--gyro-unit", "--accel-range",
                            "--gyro-range", "--topic", "--imu"})
"""Options ``imucal report`` takes itself, which another command's words may name as they are
(``--method quaternion``); :func:`options_of` attributes the others to that command."""


def options_of(command: str, why: str, data: ImuData) -> str:
    """Another command's refusal or warning as a report note: the options its fix names
    (``--window``, ``--min-poses``, sweep's ``--gains``, fuse's ``--form``) are that command's,
    which ``report`` does not take (:data:`REPORT_OPTIONS`), so the note says so and how to
    run it (tester10's T10-5: "give --window 29 or less" under `report`, which has no
    --window; tester11's T11-3: "widen the grid (--gains)", "compensation --form vector")."""
    import re
    import shlex

    opts = [o for o in dict.fromkeys(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", why))
            if o not in REPORT_OPTIONS]
    if not opts:
        return why
    # an option some other command takes (sweep's warnings repeat fuse's input warnings)
    command, use = OPTION_USE.get(opts[0], (command, " ".join(opts) + " …")) \
        if len(opts) == 1 else (command, " ".join(opts) + " …")
    which = "the option named is" if len(opts) == 1 else "the options named are"
    return f"{why} ({which} imucal {command}'s: `imucal {command} {shlex.quote(data.shown)} {use}`)"


OPTION_USE = {"--form": ("fuse", "--method compensation --form vector")}
"""Options of one command another's words name, and how that command takes them."""


def still_fraction_of_counts(counts: SessionCounts) -> float:
    """The fraction :func:`analyse` decides by (:func:`still_fraction`) of a
    session's data, from its counts a column at a time (the same values: each is its count's
    times the sensitivity, as :func:`imucal.io.imu_data.sample_values`), without the N×7
    float arrays (``report -o x.csv``, issue 19 item 1)."""
    from imucal.analysis.fuse import quasi_static_columns

    n = len(counts.t)
    if n <= 10:
        return 0.0
    cfg = counts.config
    first = {"accel": (0, cfg.accel_scale), "gyro": (4, cfg.gyro_scale)}

    def column(sensor: str, axis: int) -> np.ndarray:
        k, scale = first[sensor]
        return counts.raw[:, k + axis] * scale

    quasi = float(quasi_static_columns(column, n, counts.rate_hz, 1.0).mean())
    if quasi < STILL_FRACTION:
        return quasi
    from imucal.analysis.stillness import still_window_fraction

    class _Scaled:  # rows a:b of one sensor's counts as SI values, a block at a time
        def __init__(self, sensor: str) -> None:
            self.k, self.scale = first[sensor]

        def __len__(self) -> int:
            return n

        def __getitem__(self, rows: slice) -> np.ndarray:
            return counts.raw[rows, self.k:self.k + 3] * self.scale

    return min(quasi, still_window_fraction(_Scaled("accel"), _Scaled("gyro"), counts.rate_hz,
                                            cfg.dlpf_cfg))


def try_calibrate(data: ImuData, settings: CalibrationSettings | None = None,
                  ) -> tuple[CalibrationResult | None, str | None]:
    """(the calibration result, None), or (None, the reason) when the session has no usable
    poses."""
    from imucal.analysis.calibrate import DEFAULT_CALIBRATION, calibrate

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return calibrate(data, settings or DEFAULT_CALIBRATION), None
    except ImucalError as exc:
        return None, options_of("calibrate", str(exc), data)


def try_calibrate_accel(data: ImuData, settings: CalibrationSettings | None = None
                        ) -> tuple[bool, str | None]:
    """:func:`try_calibrate`'s accelerometer part alone
    (:func:`imucal.analysis.calibrate.accel_part_refusal`, ``data.gyro`` not read): (False,
    the reason) when the calibration is refused there, as :func:`try_calibrate` then refuses
    it; (True, None) when that part passes and the whole calibration decides."""
    from imucal.analysis.calibrate import DEFAULT_CALIBRATION, accel_part_refusal

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        passed, why = accel_part_refusal(data, settings or DEFAULT_CALIBRATION)
    return passed, None if why is None else options_of("calibrate", why, data)


def try_tempcal(data: ImuData) -> TempcalResult | None:
    """The temperature model of a still recording through ≥ 10 °C, or None."""
    from imucal.analysis.tempcal import DEFAULT_TEMPCAL, tempcal

    t = data.temp
    if t is None or not np.any(np.isfinite(t)) or \
            np.nanmax(t) - np.nanmin(t) < DEFAULT_TEMPCAL.min_span_c:
        return None
    try:
        return tempcal(data)
    except ImucalError:
        return None
