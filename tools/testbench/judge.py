"""A test scenario's expectations turned into verdicts on one run folder (bus.log first).

Every check is computed from the decoded bus log by the modules of :mod:`tools.verdicts`
(level and failsafe, signals and fault counters, deadline misses); comfort and deflection,
which are not on the bus, from the plant's trace and the passive reference
(:mod:`tools.verdicts.run_checks`). A run that did not complete fails its ``run_complete``
verdict whatever else it shows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from tools.verdicts.verdict import Verdict, verdict


def judge(spec, log, *, summary: Mapping, trace: Mapping | None) -> list[Verdict]:
    """The verdicts of ``spec`` (:class:`tools.testbench.spec.TestSpec`) on a decoded log."""
    from tools.verdicts import level_checks as lv
    from tools.verdicts import run_checks as rc
    from tools.verdicts import signal_checks as sg
    from tools.verdicts.tracking import bus_track
    from tools.verdicts.verdict import RunClock

    e = spec.expect
    clock = RunClock(log)
    bt = bus_track(log)
    complete = bool(summary.get("complete"))
    out = [verdict("run_complete", complete, "the plant reached the scenario's end", complete,
                   what="completed:")]
    if e.correct_level_share_min is not None:
        out.append(lv.correct_level_share(bt, clock, e.correct_level_share_min))
    if e.change_delay_max_m is not None:
        out.append(lv.change_delay(bt, clock, e.change_delay_max_m))
    if e.no_failsafe:
        out.append(lv.no_failsafe(bt, clock))
    if e.failsafe_within_ms is not None:
        out.append(lv.failsafe_within(bt, clock, spec.faults, e.failsafe_within_ms))
    if e.recovery_within_ms is not None:
        out.append(lv.recovery_within(bt, clock, spec.faults, e.recovery_within_ms))
    if e.comfort_gain_min_pct is not None:
        out.append(rc.comfort_gain(summary, e.comfort_gain_min_pct))
    if e.deadline_misses_max is not None:
        out.append(rc.deadline_misses(log, clock, spec.scenario.mode, e.deadline_misses_max))
    if e.deflection_max_m is not None:
        out.append(rc.largest_deflection(trace, e.deflection_max_m))
    if e.fault_counters_min or e.fault_counters_max:
        out += sg.fault_counters(log, clock, e.fault_counters_min, e.fault_counters_max)
    if e.confirmed_dtcs:
        from tools.verdicts.dtc_checks import confirmed_dtcs_in_log

        out += confirmed_dtcs_in_log(log, clock, e.confirmed_dtcs)
    out += [sg.signal_check(log, clock, s) for s in e.signals]
    return out


def judge_folder(spec, folder: str | Path) -> list[Verdict]:
    """:func:`judge` on a run folder (``bus.log``, ``summary.json``, ``trace.npz``)."""
    import json

    from tools.logs.table import read_bus_log
    from tools.sil.report import load_run_files

    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = {}
    try:
        log = read_bus_log(folder / "bus.log")
    except (OSError, ValueError) as exc:
        return [verdict("run_complete", f"no readable bus log ({exc})", "a bus log", False, what="bus log:")]
    _, _, _, trace = load_run_files(folder)
    return judge(spec, log, summary=summary, trace=trace)
