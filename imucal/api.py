"""The Python API (for notebooks and scripts): load a recording, then calibrate, characterise
the noise or reconstruct attitude — the same calls the commands make.

    import imucal
    data = imucal.load("flight.mcap")            # ImuData: t, accel, gyro, temp in SI units
    cal = imucal.calibrate("multi.mcap", latitude_deg=50.45)
    noise = imucal.drift(imucal.load("still.mcap", calibration=cal))
    att = imucal.fuse(data, "smoother")          # FuseResult: q (N×4), euler_deg()
    tc = imucal.tempcal("warm.mcap", calibration=cal)  # bias(T) from a still warm-up

Options are the fields of the settings types (units in their names, docs/conventions.md §1):
:class:`~imucal.analysis.calibrate_settings.CalibrationSettings`,
:class:`~imucal.analysis.drift_settings.DriftSettings`, and per fuse method the types of
:mod:`imucal.analysis.fuse_settings`. Bad input raises :class:`~imucal.errors.ImucalError`
with a one-line message. Everything behind these calls may change; these stay.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from imucal.analysis.calibrate import CalibrationResult
    from imucal.analysis.calibrate_settings import CalibrationSettings
    from imucal.analysis.drift import DriftResult
    from imucal.analysis.drift_settings import DriftSettings
    from imucal.analysis.fuse import FuseResult
    from imucal.analysis.fuse_settings import FuseSettings
    from imucal.analysis.tempcal import TempcalResult, TempcalSettings
    from imucal.io.calibration_file import Calibration
    from imucal.io.imu_data import ImuData

def load(path: str | Path, *, accel_unit: str = "mps2", gyro_unit: str = "rads",
         accel_range: int = 2, gyro_range: int = 250, imu: int | None = None,
         topic: str | None = None,
         calibration: Calibration | CalibrationResult | str | Path | None = None) -> ImuData:
    """A recording in SI units: an imucal session (.mcap), a flight log (PX4 .ulg, ArduPilot
    .bin, a ROS 2 bag) or a contract CSV. The result has ``t`` (s from the first sample),
    ``accel`` (N×3 m/s²), ``gyro`` (N×3 rad/s), ``temp`` (°C or None) and ``metadata``.

    The unit options apply to CSVs (docs/conventions.md §3.1); ``imu``/``topic`` pick a flight
    log's IMU; ``calibration`` (a calibration file, or a result of :func:`calibrate`) is applied
    to the samples."""
    from imucal.io.calibration_file import apply_calibration
    from imucal.io.imu_csv import CsvUnits
    from imucal.io.load import load_imu
    from imucal.logs.common import SourceSelection

    data = load_imu(path, CsvUnits(accel_unit, gyro_unit, accel_range, gyro_range),
                    SourceSelection(imu=imu, topic=topic))
    if calibration is None:
        return data
    return apply_calibration(data, _calibration(calibration))


def calibrate(data: ImuData | str | Path, settings: CalibrationSettings | None = None,
              **options: Any) -> CalibrationResult:
    """Calibrate the accelerometer (bias, scale, non-orthogonality, with 1σ) and the gyro from
    a recording with still poses. ``options`` are fields of ``CalibrationSettings``
    (``method``, ``latitude_deg``, ``gravity_mps2`` …) and replace those of ``settings``.
    ``result.calibration()`` is what ``imucal calibrate -o`` writes."""
    from imucal.analysis.calibrate import calibrate as run
    from imucal.analysis.calibrate_settings import DEFAULT_CALIBRATION

    s = _replace(settings or DEFAULT_CALIBRATION, options, "calibrate")
    return run(_data(data), s)


def drift(data: ImuData | str | Path, settings: DriftSettings | None = None,
          **options: Any) -> DriftResult:
    """Drift statistics (the thesis' clipped window means, trend, temperature slope) and the
    Allan-deviation noise terms of a still recording. ``options`` are fields of
    ``DriftSettings`` (``clip``, ``tau_spacing`` …)."""
    from imucal.analysis.drift import drift as run
    from imucal.analysis.drift_settings import DEFAULT_DRIFT

    return run(_data(data), _replace(settings or DEFAULT_DRIFT, options, "drift"))


def fuse(data: ImuData | str | Path, method: str | FuseSettings = "complementary", *,
         bias_rows: Any = None, **options: Any) -> FuseResult:
    """Attitude at every sample: ``method`` is a method name (gyro, accel, complementary,
    compensation, quaternion, vqf, vqf-offline, smoother) with ``options`` the fields of its
    settings (``gain``, ``time_constant_s``, ``tau_s`` …), or a settings object itself.
    ``bias_rows`` (sample indices, ascending): keep the bias estimate and its σ at those rows
    only (``result.bias_rows``; memory: imucal.analysis.fuse.fuse)."""
    from imucal.analysis.fuse import fuse as run
    from imucal.analysis.fuse_settings import fuse_settings

    if isinstance(method, str):
        settings = fuse_settings(method, **options)
        unknown = sorted(set(options) - {f.name for f in fields(settings)})
        if unknown:
            from imucal.errors import ImucalError

            raise ImucalError(f"fuse method {method!r} has no option {', '.join(unknown)}; its "
                              f"options: {', '.join(f.name for f in fields(settings)) or 'none'}")
    else:
        settings = replace(method, **options) if options else method
    return run(_data(data), settings, bias_rows)


def tempcal(data: ImuData | str | Path, settings: TempcalSettings | None = None, *,
            calibration: Calibration | CalibrationResult | str | Path | None = None,
            **options: Any) -> TempcalResult:
    """Bias against temperature from a still recording through ≥ 10 °C
    (docs/temperature-calibration.md). ``options`` are fields of ``TempcalSettings``
    (``order``, ``bin_width_c`` …); ``calibration`` is the static calibration the model extends
    (at the temperature it was made at). ``result.calibration()`` is what ``imucal tempcal -o``
    writes; ``imucal.load(path, calibration=result)`` corrects each sample from its
    temperature."""
    from imucal.analysis.tempcal import DEFAULT_TEMPCAL
    from imucal.analysis.tempcal import tempcal as run

    static = None if calibration is None else _calibration(calibration)
    return run(_data(data), _replace(settings or DEFAULT_TEMPCAL, options, "tempcal"), static)


def _replace(settings: Any, options: dict[str, Any], call: str) -> Any:
    """``settings`` with ``options`` (its fields) replaced, an unknown name or a value of the
    wrong kind refused in one line naming the option and what it takes (session 9 T9-10:
    ``calibrate(path, latitude_deg="50")`` raised a bare TypeError from a comparison)."""
    from numbers import Real

    from imucal.errors import ImucalError

    known = {f.name: f for f in fields(settings)}
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ImucalError(f"{call} has no option {', '.join(unknown)}; its options: "
                          f"{', '.join(known)}")
    for name, value in options.items():
        ann = str(known[name].type)  # the annotation as written (from __future__ annotations)
        kinds = {k for k in ("float", "int", "bool", "str") if k in ann.replace("tuple", "")}
        if value is None and "None" in ann or not kinds or "tuple" in ann or "[" in ann:
            continue  # None where allowed; containers and other types left to the settings
        number = bool(kinds & {"float", "int"}) and "str" not in kinds
        ok = (isinstance(value, Real) and not isinstance(value, bool)) if number else \
            isinstance(value, bool) if kinds == {"bool"} else \
            isinstance(value, str) if kinds == {"str"} else True
        if not ok:
            kind = ("a number" if number else "True or False" if kinds == {"bool"}
                    else "a string")
            raise ImucalError(f"{call}: {name} must be {kind}"
                              + (" or None" if "None" in ann else "")
                              + f", not {value!r} ({type(value).__name__})")
    try:
        return replace(settings, **options)
    except TypeError as exc:  # a comparison in a validation: a value of another kind
        raise ImucalError(f"{call}: an option has a value of the wrong kind ({exc}); give "
                          "numbers for the numeric options") from None


def _data(data: ImuData | str | Path) -> ImuData:
    if isinstance(data, (str, Path)):
        return load(data)  # its reader refuses what is not a number
    data = _shaped(data)
    _refuse_non_finite(data)
    _refuse_unordered_time(data)
    _refuse_rate_mismatch(data)
    return data


def _shaped(data: ImuData) -> ImuData:
    """``data`` with its arrays as float arrays (a list given for one is converted), refused in
    one line naming the array and the shape it must have when one does not fit ``t`` (N): t N,
    accel and gyro N×3, temp N or None (finding T11-10: a gyro a row short, an accelerometer of
    two columns or a temp of 10 rows raised ValueError or IndexError deep inside a method)."""
    import dataclasses

    import numpy as np

    from imucal.errors import ImucalError

    def as_array(name: str, v):
        try:
            return np.asarray(v, float)
        except (TypeError, ValueError):
            raise ImucalError(f"{data.shown}: {name} is not an array of numbers "
                              f"({type(v).__name__}): give a numpy array") from None

    t = as_array("t", data.t)
    if t.ndim != 1:
        raise ImucalError(f"{data.shown}: t has shape {t.shape}: it must be one value per "
                          "sample (shape (N,))")
    n = len(t)
    arrays = {"t": t}
    for name, want in (("accel", (n, 3)), ("gyro", (n, 3)), ("temp", (n,))):
        v = getattr(data, name)
        if v is None and name == "temp":
            continue
        a = as_array(name, v)
        if a.shape != want:
            raise ImucalError(
                f"{data.shown}: {name} has shape {a.shape}, t {n:,} samples: {name} must be "
                f"{'N×3 (x, y, z per sample)' if len(want) == 2 else 'one value per sample'} "
                f"with N = len(t) = {n:,} — cut every array to the same rows"
                + (" (or temp=None)" if name == "temp" else ""))
        arrays[name] = a
    changed = {k: a for k, a in arrays.items() if a is not getattr(data, k)}
    return dataclasses.replace(data, **changed) if changed else data


RATE_MISMATCH = 1.5
"""``rate_hz`` and the median step of ``t`` may differ by this factor at most (a rate changed
mid-way, many gaps); beyond it one of them is in the wrong unit (finding T11-10)."""


def _refuse_rate_mismatch(data: ImuData) -> None:
    """Refuse a ``t`` whose median step disagrees with ``rate_hz`` (t rescaled in a notebook:
    in milliseconds, or divided by 1000 once too often), which the methods integrated at the
    wrong period without a word (finding T11-10: the smoother's roll −5…6° where the flight
    rolls −57…51°)."""
    import numpy as np

    from imucal.algo.median import median
    from imucal.errors import ImucalError

    if len(data.t) < 3 or not (data.rate_hz and np.isfinite(data.rate_hz)):
        return
    step = float(median(np.diff(data.t)))  # np.median's value without importing numpy.ma
    if not step > 0:
        return
    ratio = (1.0 / step) / data.rate_hz
    if 1 / RATE_MISMATCH <= ratio <= RATE_MISMATCH:
        return
    hint = ("multiply t by 1000 if it was divided once too often" if ratio > 1
            else "divide t by 1000 if it is in milliseconds")
    raise ImucalError(
        f"{data.shown}: t steps by {step:.4g} s (median), a rate of {1.0 / step:.4g} Hz, but "
        f"rate_hz is {data.rate_hz:.4g} Hz: t must be in seconds — {hint}, or set rate_hz to "
        "the samples' rate (dataclasses.replace(data, rate_hz=…))")


def _refuse_unordered_time(data: ImuData) -> None:
    """Refuse a ``t`` that does not strictly increase (an array sorted, concatenated or
    resampled in a notebook), in one line naming the first row and the fix, as the CSV reader
    refuses such a file (docs/conventions.md §3.1; session 9 T9-1): the methods integrate over
    dt, and a dt of 0 or below made a quaternion filter divide by zero and the others integrate
    backwards without a word."""
    import numpy as np

    from imucal.errors import ImucalError

    t = np.asarray(data.t, float)
    if t.size < 2:
        return
    d = np.diff(t)
    if bool((d > 0).all()):
        return
    if bool((d == 0).all()):
        raise ImucalError(
            f"{data.shown}: t is {t[0]:.6g} s on every row (it never advances): t must "
            "increase from row to row, in seconds — give the samples' times")
    i = int(np.flatnonzero(d <= 0)[0]) + 1
    from imucal.io.imu_csv import restart_text

    restart = restart_text(t, d, i, f"row {i}")
    if restart is not None:  # a clock that began again: not rows to sort (finding T11-5)
        raise ImucalError(f"{data.shown}: {restart}")
    back = int(np.count_nonzero(d < 0))
    same = int(np.count_nonzero(d == 0))
    counts = ", ".join(x for x in (back and f"{back:,} step(s) back",
                                   same and f"{same:,} repeat(s)") if x)
    raise ImucalError(
        f"{data.shown}: t goes {'backwards' if d[i - 1] < 0 else 'nowhere'} at row {i} "
        f"(t = {t[i - 1]:.6g} then {t[i]:.6g} s; {counts} in all): t must increase strictly "
        "— sort the rows by t (np.argsort) and drop repeated instants, or pass the rows "
        "before it")


def _refuse_non_finite(data: ImuData) -> None:
    """Refuse samples that are not finite (a notebook's NaN mask), in one line naming the first
    row and the fix (session 6 T6-14). Each method would otherwise do its own thing with them
    (a recursive filter carries one NaN into every later row; others step over it): a masked
    sample is no sample, and imucal takes missing ones only as gaps its readers find."""
    import numpy as np

    from imucal.errors import ImucalError

    arrays = {"t": data.t, "accel": data.accel, "gyro": data.gyro, "temp": data.temp}
    bad = {k: ~np.isfinite(np.asarray(v, float)).reshape(len(data.t), -1).all(axis=1)
           for k, v in arrays.items() if v is not None}
    rows = np.logical_or.reduce(list(bad.values()))
    if not rows.any():
        return
    first = int(np.argmax(rows))
    which = ", ".join(k for k, b in bad.items() if b[first])
    at = f" (t = {float(data.t[first]):.6g} s)" if np.isfinite(data.t[first]) else ""
    raise ImucalError(
        f"{data.shown}: {which} not finite (NaN or inf) at row {first}{at}, "
        f"{int(rows.sum())} of {len(rows)} rows in all: imucal takes no masked samples; fill "
        "them (e.g. np.interp over t) or pass the rows before the first one")


def _calibration(cal: Calibration | CalibrationResult | str | Path) -> Calibration:
    from imucal.io.calibration_file import Calibration, read_calibration

    if isinstance(cal, (str, Path)):
        return read_calibration(cal)
    if isinstance(cal, Calibration):
        return cal
    return cal.calibration()
