"""Progress on stderr: one redrawn line on a terminal, few lines in a CI log."""

from __future__ import annotations

import io

import pytest

from dbc.link.progress import ProgressLine


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_not_a_tty_writes_a_line_per_tenth_of_the_run_not_per_update() -> None:
    out, clock = io.StringIO(), Clock()
    p = ProgressLine(out, clock=clock)
    assert p.mode == "sparse"
    n = 1200  # 1200 updates within 12 s of wall time (a fast lockstep run)
    for k in range(n + 1):
        clock.t = 0.01 * k
        p.update(f"plant: {100 * k / n:5.1f}%", k / n)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert 10 <= len(lines) <= 12, lines
    assert lines[0].endswith("0.0%") and lines[-1].endswith("100.0%")


def test_not_a_tty_slow_run_writes_every_ten_seconds() -> None:
    out, clock = io.StringIO(), Clock()
    p = ProgressLine(out, clock=clock)
    n = 1200  # 10 minutes of wall time, 0.5 s per update, 1 % of the run per minute
    for k in range(n):
        clock.t = 0.5 * k
        p.update(f"x {k}", 0.01 * k / 120)
    assert p.lines_written == pytest.approx(60, abs=1)


def test_tty_redraws_one_line_and_events_get_their_own() -> None:
    out = Tty()
    p = ProgressLine(out)
    assert p.mode == "redraw"
    p.update("plant:  10.0% long text", 0.1)
    p.update("plant:  20.0%", 0.2)
    p.line("plant: plant_lost at t=1.000 s: ...")
    p.update("plant:  30.0%", 0.3)
    p.end_line()
    p.end_line()  # idempotent
    assert out.getvalue() == ("\rplant:  10.0% long text\rplant:  20.0%" + " " * 10
                              + "\nplant: plant_lost at t=1.000 s: ...\n\rplant:  30.0%\n")


def test_all_mode_and_bad_mode() -> None:
    out = Tty()
    p = ProgressLine(out, mode="all")
    for k in range(5):
        p.update(str(k), k / 4)
    assert out.getvalue().splitlines() == ["0", "1", "2", "3", "4"]
    with pytest.raises(ValueError, match="mode"):
        ProgressLine(out, mode="often")
