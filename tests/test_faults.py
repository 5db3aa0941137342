"""Fault injection (issue 18): outputs never destroy inputs, damaged files never yield numbers
that were not recorded, repair salvages, every input is bounded, and every failure is one line.

The output-safety matrix runs the CLI in-process (``imucal.cli.main``) so that every command ×
every spelling of "the output is the input" stays fast; the rest uses the library directly."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from imucal.sim.simulator import SimSettings, simulate


def cli(capsys, *args) -> tuple[int, str, str]:
    """Run `imucal ARGS` in this process through the real error boundary."""
    from imucal.cli import main

    old = sys.argv
    sys.argv = ["imucal", *map(str, args)]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("faults")
    path = d / "small.mcap"
    simulate(SimSettings(scenario="static", seed=1, duration_s=4.0)).write(path)
    return path


# ----------------------------------------------------------------------------- 1: outputs
# (command line with {IN} the input and {OUT} the output, which input it overwrites)
OUTPUT_CASES = {
    "fuse": ("fuse", "{IN}", "-o", "{OUT}"),
    "fuse-reference": ("fuse", "{S}", "--reference", "{IN}", "-o", "{OUT}"),
    "fuse-calibration": ("fuse", "{S}", "--calibration", "{IN}", "-o", "{OUT}"),
    "calibrate": ("calibrate", "{IN}", "-o", "{OUT}"),
    "drift-kalibr": ("drift", "{IN}", "--kalibr", "{OUT}"),
    "report-summary": ("report", "{IN}", "-o", "{D}/r.html", "--summary", "{OUT}"),
    "report-csv": ("report", "{IN}", "-o", "{OUT}"),
    "export": ("export", "{IN}", "-o", "{OUT}"),
    "export-reference": ("export", "{IN}", "-o", "{D}/e.csv", "--reference", "{OUT}"),
    "repair": ("repair", "{IN}", "-o", "{OUT}"),
}
FORMS = ("same", "dot", "symlink", "hardlink")


def _spell(form: str, target: Path, workdir: Path) -> str:
    if form == "same":
        return str(target)
    if form == "dot":
        return "./" + os.path.relpath(target, workdir)
    link = workdir / f"link-{form}{target.suffix}"
    if form == "symlink":
        link.symlink_to(target)
    else:
        os.link(target, link)
    return str(link)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("case", sorted(OUTPUT_CASES))
def test_output_equal_to_an_input_is_refused_before_writing(case, form, small, tmp_path,
                                                            capsys, monkeypatch):
    session = tmp_path / "s.mcap"
    session.write_bytes(small.read_bytes())
    csv = tmp_path / "s.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n")
    is_csv = case in ("report-csv", "fuse-reference", "fuse-calibration")
    target = csv if is_csv else session
    monkeypatch.chdir(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    out = _spell(form, target, tmp_path)
    args = [a.format(IN=target, OUT=out, S=session, D=tmp_path) for a in OUTPUT_CASES[case]]
    code, _, err = cli(capsys, *args)
    assert code == 2, err
    assert "input" in err and "nothing was written" in err and err.count("\n") == 1, err
    for name, data in before.items():
        assert (tmp_path / name).read_bytes() == data, f"{name} changed"
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]
    assert not (tmp_path / "r.html").exists() and not (tmp_path / "e.csv").exists()


def test_two_outputs_that_are_one_file_are_refused(small, tmp_path, capsys):
    code, _, err = cli(capsys, "export", small, "-o", tmp_path / "e.csv", "--reference",
                       tmp_path / "./e.csv")
    assert code == 2 and "same file" in err, err
    assert not (tmp_path / "e.csv").exists()


def test_outputs_are_renamed_into_place(tmp_path):
    from imucal.errors import ImucalError
    from imucal.io.output import atomic_output

    target = tmp_path / "a.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        assert tmp != target and tmp.parent == target.parent and tmp.suffix == ".csv"
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
    with atomic_output(target) as tmp:
        tmp.write_text("new")
        assert target.read_text() == "old"  # nothing visible until the rename
    assert target.read_text() == "new"
    with pytest.raises(ImucalError, match="no such file or folder"), \
            atomic_output(tmp_path / "missing" / "x.csv") as tmp:
        tmp.write_text("x")


@pytest.mark.parametrize("where,needle", [("/nonexistent-dir/x.csv", "/nonexistent-dir"),
                                          ("/dev/full", "no space left")])
def test_os_errors_on_the_output_are_worded(where, needle, small, capsys):
    code, _, err = cli(capsys, "export", small, "-o", where)
    assert code == 2 and "internal error" not in err and needle in err, err
    assert err.count("\n") == 1, err


def test_usage_errors_are_one_line(capsys, small):
    for args in (("fuse", small, "--gain", "abc"), ("fuse", small, "--bogus"), ("fuze",)):
        code, out, err = cli(capsys, *args)
        assert code == 2 and err.startswith("imucal: error:") and err.count("\n") == 1, err
        assert "--help" in err


def test_numpy_warnings_do_not_leak(capsys, tmp_path):
    from imucal.cli import _show_warning

    _show_warning(RuntimeWarning("invalid value encountered in divide"), RuntimeWarning,
                  "x.py", 1)
    assert capsys.readouterr().err == ""
    from imucal.errors import ImucalWarning

    _show_warning(ImucalWarning("a\nb"), ImucalWarning, "x.py", 1)
    assert capsys.readouterr().err == "imucal: warning: a b\n"


