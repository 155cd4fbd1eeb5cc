"""One test scenario run and judged: its run folder, its faults carried out, its verdicts.

:func:`run_test` writes into its folder the plant's scenario (``scenario.toml``), the fault
schedule as given (``faults.json``: each fault with its simulated start and end) and what
each carrier reads (``frame_faults.json`` for the plant, ``schedule.json`` for the
injector), then runs ``cdc-sil run`` itself (:func:`tools.commands.run.run_captured`). A lockstep
scenario whose faults are all the plant's transmitter faults runs in one process
(``--in-process``, :mod:`tools.sil.inprocess`: the same bus.log byte for byte, several times
faster); every other one, and every one with ``processes=True``, takes the multi-process
path (hub, plant, ECU and logger), on a hub of its own with the injector beside it when an
injector fault is scheduled (:func:`process_reason` says why a scenario needs the
processes). Afterwards :mod:`tools.testbench.judge` reads the bus log; the verdicts go to ``verdicts.json`` and, with the fault episodes, into
``summary.json`` under ``testbench``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: the run's files the bench adds
FAULTS_FILE = "faults.json"
FRAME_FAULTS_FILE = "frame_faults.json"
SCHEDULE_FILE = "schedule.json"
VERDICTS_FILE = "verdicts.json"
RUN_REPORT_FILE = "run_report.txt"
#: the tester reads the DTCs this long before the scenario's end [s simulated] (the ECU must
#: still be stepping: a lockstep ECU answers a tester inside its steps)
DTC_READ_BEFORE_END_S = 1.0
CYCLE_S = 0.002


@dataclass
class TestResult:
    """What :func:`run_test` gives back (picklable: it crosses process and Dask boundaries)."""

    __test__ = False

    name: str
    path: str
    out: str
    run_exit_code: int | None
    verdicts: list[dict] = field(default_factory=list)
    expect_fail: bool = False
    wall_s: float = 0.0
    error: str | None = None
    #: how the run went: ``"in-process"`` or ``"processes"``
    runner: str = "processes"

    @property
    def failed_checks(self) -> list[dict]:
        return [v for v in self.verdicts if not v["passed"]]

    @property
    def passed(self) -> bool:
        """Every check passed (an ``expect_fail`` scenario: at least one failed, and it ran)."""
        if self.error is not None:
            return False
        failed = bool(self.failed_checks)
        return failed if self.expect_fail else not failed


def _write_json(path: Path, data: Any) -> None:
    from dbc.link.outfile import write_output_text

    write_output_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n")


def process_reason(spec) -> str | None:
    """Why ``spec`` needs the multi-process path, or None when it runs in one process.

    The injector's frames reach the hub beside the ECU's output, in an order the processes'
    race decides anew each run (and a burst is paced on wall time), so no one-process order is
    *the* order; a node fault needs a node process, the DTC tester a hub, realtime a clock.
    """
    if spec.scenario.mode != "lockstep":
        return f"mode {spec.scenario.mode!r}"
    if spec.expect.confirmed_dtcs:
        return "the DTC tester (a client of the hub)"
    other = sorted({f.carrier for f in spec.faults} - {"plant"})
    return f"{' and '.join(other)} faults" if other else None


def _run_argv(spec, out: Path, scenario_file: Path, *, plots: bool, hub_port: int | None,
              in_process: bool = False) -> list[str]:
    from tools.sil.launcher import hub_bus

    argv = ["--out", str(out), "--force", "--scenario", str(scenario_file), "--quiet"]
    if in_process:
        argv.append("--in-process")
    if spec.expect.comfort_gain_min_pct is None:
        argv.append("--no-passive")  # the passive reference run only where a check needs it
    if not plots:
        argv.append("--no-plots")
    if any(f.carrier == "plant" for f in spec.faults):
        argv += ["--frame-faults", str(out / FRAME_FAULTS_FILE)]
    if hub_port is not None:
        argv += hub_bus(hub_port)
    return argv


def _run(argv: list[str], out: Path) -> int:
    """``cdc-sil run ARGV`` in this process; its report and its stderr lines (why it failed,
    if it did) go to ``OUT/run_report.txt``, not between the verdict tables."""
    import contextlib
    import io

    from dbc.link.outfile import write_output_text
    from tools.commands.run import run_captured

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            rc, report = run_captured(argv)
    except BaseException:
        write_output_text(out / RUN_REPORT_FILE, err.getvalue())
        raise
    write_output_text(out / RUN_REPORT_FILE, report + ("\n" + err.getvalue() if err.getvalue() else ""))
    return rc


def _execute(spec, out: Path, scenario_file: Path, *, plots: bool,
             in_process: bool = False) -> tuple[int, list[str], list[dict]]:
    """The SIL run (with the injector, the tester and the node faults); (run exit code, carrier
    errors, what was done to the nodes)."""
    import contextlib
    import signal

    from tools.sil.launcher import SilLauncher, hub_bus
    from tools.testbench.dtc_reader import DtcReader
    from tools.testbench.nodes import NodePauser

    if in_process:  # plant faults only (process_reason): nothing beside the run
        return _run(_run_argv(spec, out, scenario_file, plots=plots, hub_port=None, in_process=True), out), [], []
    injected = [f for f in spec.faults if f.carrier == "injector"]
    errors: list[str] = []
    if not injected and not spec.expect.confirmed_dtcs:
        with NodePauser(out, spec.faults) as pauser:
            rc = _run(_run_argv(spec, out, scenario_file, plots=plots, hub_port=None), out)
        return rc, pauser.errors, pauser.events
    # a hub of the bench's own: the injector and the tester join it beside the run's nodes
    sil = SilLauncher(out / "logs-bench")
    with sil:
        hub = sil.start_hub("bench-hub", port_file=out / "bench-hub.port", stats_file=out / "bench-hub.json")
        port = sil.wait_hub(hub, 60.0)
        inj = None
        if injected:
            inj = sil.start_injector(schedule=out / SCHEDULE_FILE, seed=spec.scenario.seed,
                                     stats_file=out / "injector.json", bus=hub_bus(port), wait_s=60.0)
        tester = None
        try:
            with contextlib.ExitStack() as stack:
                pauser = stack.enter_context(NodePauser(out, spec.faults))
                if spec.expect.confirmed_dtcs:
                    tester = stack.enter_context(DtcReader(port, spec.scenario.duration_s - DTC_READ_BEFORE_END_S,
                                                           token_file=sil.hub_token_file(port)))
                rc = _run(_run_argv(spec, out, scenario_file, plots=plots, hub_port=port), out)
            errors += pauser.errors
            if tester is not None and tester.error:
                errors.append(tester.error)
        finally:
            if inj is not None:
                inj.signal_group(signal.SIGTERM)
                sil.wait_exit(inj, timeout_s=10.0)
            sil.stop(hub, timeout_s=5.0)
    return rc, errors, pauser.events


def run_test(spec, out: str | Path, *, plots: bool = False, processes: bool = False) -> TestResult:
    """Run and judge one test scenario (a :class:`TestSpec`, or a path to its file) in ``out``:
    in one process where it can (:func:`process_reason`), on the processes' path if not or
    with ``processes``."""
    from dbc.link.outfile import output_dir
    from tools.testbench.judge import judge_folder
    from tools.testbench.spec import load_test

    t0 = time.perf_counter()
    if not hasattr(spec, "expect"):
        spec = load_test(spec)
    out = output_dir(out)
    scenario_file = spec.write_plant_scenario(out)
    _write_json(out / FAULTS_FILE, [f.to_dict() for f in spec.faults])
    _write_json(out / FRAME_FAULTS_FILE, [f.frame.to_dict()
                                          for f in spec.faults if f.carrier == "plant"])
    _write_json(out / SCHEDULE_FILE, [f.injector_episode() for f in spec.faults if f.carrier == "injector"])
    in_process = not processes and process_reason(spec) is None
    result = TestResult(name=spec.name, path=spec.path, out=str(out), run_exit_code=None,
                        expect_fail=spec.expect_fail, runner="in-process" if in_process else "processes")
    try:
        rc, errors, node_events = _execute(spec, out, scenario_file, plots=plots, in_process=in_process)
    except Exception as exc:  # noqa: BLE001 - a scenario that cannot run is one failed test, not a dead suite
        result.error = f"{type(exc).__name__}: {exc}"
        result.wall_s = round(time.perf_counter() - t0, 3)
        return result
    result.run_exit_code = rc
    if errors:
        result.error = "; ".join(errors)
    result.verdicts = [v.as_dict() for v in judge_folder(spec, out)]
    result.wall_s = round(time.perf_counter() - t0, 3)
    _write_json(out / VERDICTS_FILE, {"scenario": spec.name, "file": spec.path, "passed": result.passed,
                                      "expect_fail": spec.expect_fail, "verdicts": result.verdicts})
    _mark_summary(out, spec, result, node_events)
    return result


def _carried_out(out: Path, spec, node_events: list[dict]) -> list[dict]:
    """Each fault episode as scheduled and as carried out: the plant's in its own cycles (exact),
    the injector's from its stats (first and last plant cycle it injected in, frames), the
    node's from the pauser (wall seconds after the plant's ready line)."""
    try:
        injected = json.loads((out / "injector.json").read_text(encoding="utf-8")).get("episodes", [])
    except (OSError, ValueError):
        injected = []
    by_label = {e["fault"]: e for e in node_events}
    rows, k = [], 0
    for f in spec.faults:
        row = {"label": f.label, "kind": f.kind, "carrier": f.carrier, "start_s": f.start_s, "end_s": f.end_s,
               "at_m": f.at_m}
        if f.carrier == "plant":
            row["plant_cycles"] = [f.frame.start_cycle, f.frame.end_cycle]
        elif f.carrier == "injector":
            ep = injected[k] if k < len(injected) else {}
            k += 1
            first, last = ep.get("first_cycle"), ep.get("last_cycle")
            row["injected"] = {"frames": ep.get("frames", 0),
                               "first_s": None if first is None else round(first * CYCLE_S, 6),
                               "last_s": None if last is None else round(last * CYCLE_S, 6)}
        else:
            row["done"] = by_label.get(f.label)
        rows.append(row)
    return rows


def _mark_summary(out: Path, spec, result: TestResult, node_events: list[dict]) -> None:
    """The fault episodes (scheduled and carried out) and the verdicts into summary.json."""
    path = out / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    summary["testbench"] = {"file": spec.path, "passed": result.passed, "expect_fail": spec.expect_fail,
                            "runner": result.runner,
                            "fault_episodes": _carried_out(out, spec, node_events), "verdicts": result.verdicts}
    _write_json(path, summary)
