"""The run report's level-tracking parts: summary.json's ``tracking`` and the report's lines
come from the bus log, and the level plot is drawn from it."""

from __future__ import annotations

import json

import pytest
from buslogs import drive, write_log

from tools.logs.table import read_bus_log
from tools.sil.report import plot_level_tracking, tracking_report_lines, tracking_summary
from tools.verdicts.tracking import LEVEL_UNKNOWN, track_bus_log


@pytest.fixture()
def bus_log(tmp_path):
    rows = drive(lambda x: 2 if x < 300 else 4, lambda x: LEVEL_UNKNOWN if x < 40 else (2 if x < 360 else 4),
                 failsafe_by_x=lambda x: 500 <= x < 520)
    return write_log(tmp_path / "bus.log", rows)


def test_the_summary_section_is_the_verdict_on_the_bus_log(bus_log):
    tr = tracking_summary({"file": str(bus_log)})
    expected = track_bus_log(read_bus_log(bus_log)).as_dict()
    assert tr["source"] == "bus_log"
    assert {k: tr[k] for k in expected} == expected
    assert tr["changes"] == [{"at_m": 300.0, "from": "C", "to": "E", "delay_m": 60.0, "stretch_m": 299.0}]
    assert tr["settled_windows"]["settled"] > 0
    json.dumps(tr)  # summary.json must be able to carry it


def test_the_report_prints_what_it_read_and_says_when_it_could_not(bus_log, tmp_path):
    lines = tracking_report_lines({"tracking": tracking_summary({"file": str(bus_log)})})
    text = "\n".join(lines)
    assert "right over 83.3 % of 599 m" in text
    assert "unknown 6.7 %, failsafe 3.3 %" in text
    assert "C->E 60 m (median 60 m)" in text
    missing = tracking_report_lines({"tracking": tracking_summary({"file": str(tmp_path / "none.log")})})
    assert len(missing) == 1 and "not scored" in missing[0] and "unreadable" in missing[0]
    assert "not scored" in tracking_report_lines({"tracking": tracking_summary(None)})[0]


def test_the_level_plot_is_drawn_from_the_bus_log(bus_log, tmp_path):
    out = tmp_path / "levels.png"
    assert plot_level_tracking(out, bus_log) == "levels.png"
    assert out.stat().st_size > 10_000
    assert plot_level_tracking(tmp_path / "x.png", tmp_path / "none.log") is None
