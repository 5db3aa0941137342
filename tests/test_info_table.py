"""info's IMU sources table: the width it is counted at (to choose the columns left out at a
terminal's width) is the width Rich draws it at."""

import itertools

import pytest
from conftest import SHARED_DATA

from imucal.commands.info import (
    DROPPED_FIRST,
    SOURCE_COLUMNS,
    _drawn_width,
    _narrowest,
    _source_rows,
    _sources_table,
)


def _row(**kw):
    row = dict(zip(SOURCE_COLUMNS, ("sensor_combined ◀", "-", "1298", "204.6", "6.50", "1",
                                    "no", "-"), strict=True))
    row.update(kw)
    return row


CASES = {
    "one short source": [_row(topic="a", instance="0", samples="1")],
    "wide characters and markup": [_row(topic="sensor_gyro_漢字 [bold]x[/bold]", device="ä\\b"),
                                   _row(topic="[", samples="123456789012", temperature="yes")],
    "long values": [_row(topic="sensor_accel_fifo+sensor_gyro_fifo", device="1234567890" * 3),
                    _row(), _row(instance="12")],
}


def _logs():
    logs = {}
    for path in sorted((SHARED_DATA / "flight_logs").glob("*")):
        if path.suffix.lower() in (".ulg", ".bin"):
            from imucal.analysis.info import describe

            logs[path.name] = _source_rows(describe(path)["log"])
    return logs


@pytest.mark.parametrize("rows", list(CASES.values()) + list(_logs().values()),
                         ids=list(CASES) + list(_logs()))
def test_counted_width_is_the_drawn_width(rows):
    """Every subset of columns the table can be left with (and a few more): the count equals
    the width of the table drawn without a limit (the measurement it replaces)."""
    subsets = [list(SOURCE_COLUMNS)]
    for col in DROPPED_FIRST:
        subsets.append([c for c in subsets[-1] if c != col])
    subsets += [list(c) for c in itertools.combinations(SOURCE_COLUMNS, 2)]
    for columns in subsets:
        assert _drawn_width(columns, rows) == _narrowest(_sources_table(columns, rows)), columns
