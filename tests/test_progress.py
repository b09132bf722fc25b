"""Progress output: one line per finished unit when not in a terminal, numbers with units."""

from __future__ import annotations

import math

from seasnake.common.progress import Progress, format_number, format_seconds


def test_numbers_and_durations_are_formatted_with_units() -> None:
    assert format_seconds(4.25) == "4.2 s"
    assert format_seconds(286.4) == "4 min 46 s"
    assert format_seconds(5400) == "1 h 30 min"
    assert format_number(41.23456789012345, "/s") == "41.2/s"
    assert format_number(3.4123456789, "cycles/m") == "3.41 cycles/m"
    assert format_number(123456) == "123,456"
    assert format_number(2.1972245773362196) == "2.2"
    assert format_number(None) == "-" and format_number(math.nan, "s") == "-"


def test_piped_progress_is_one_line_per_unit_with_a_time_estimate() -> None:
    lines: list[str] = []
    with Progress("eval compliant", 3, "trial", echo=lines.append, terminal=False) as progress:
        for score in (3.41234, 2.9, 3.0):
            progress.advance(format_number(score, "cycles/m"))
    assert [line.split(" (")[0] for line in lines] == [
        "eval compliant: trial 1/3, 3.41 cycles/m",
        "eval compliant: trial 2/3, 2.9 cycles/m",
        "eval compliant: trial 3/3, 3 cycles/m",
    ]
    assert "left)" in lines[0] and "left" not in lines[2]
    silent: list[str] = []
    with Progress("quiet", 2, echo=silent.append, enabled=False, terminal=False) as progress:
        progress.advance()
    assert silent == [] and progress.done == 1
