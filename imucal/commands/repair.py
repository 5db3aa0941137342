"""`imucal repair`: rewrite a session whose writer died (no summary, cut-short chunk)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated

import typer

from imucal.commands.common import console


def repair_cmd(
    broken: Annotated[Path, typer.Argument(help="The damaged or unfinished session .mcap.",
                                           show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Where to write the complete "
                                         "session (never over the input).", show_default=False)],
) -> None:
    """Recover a session cut short by a crash, power loss or an unplugged cable.

    Every complete chunk is kept (CRC-checked) and written as a complete, indexed file."""
    from imucal.io.output import atomic_output, check_outputs
    from imucal.session.reader import read_session, truncation_reason
    from imucal.session.writer import write_session

    check_outputs({"-o": output}, [broken])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        session = read_session(broken, verify=True)
    with atomic_output(output) as tmp:
        write_session(tmp, session)
    if session.truncated:
        problem = truncation_reason(session)
        console.print(
            f"[yellow]repaired[/] {broken.name}: {problem}. Recovered {session.samples:,} "
            f"samples ({session.recovered_bytes:,} of {session.file_bytes:,} bytes); wrote "
            f"{output}"
        )
    else:
        console.print(f"[green]{broken.name} was complete[/]; wrote an identical session to "
                      f"{output} ({session.samples:,} samples)")


def register(app) -> None:
    app.command("repair")(repair_cmd)
