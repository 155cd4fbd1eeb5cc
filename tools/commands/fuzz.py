"""``cdc-sil fuzz``: a normal SIL run with a fault injector on the same hub, checked.

The command starts the SIL hub and the injector (:mod:`tools.faults.injector`), then runs
``cdc-sil run`` itself (:func:`tools.commands.run.run_captured`, on that hub, so the run's own
orchestration, logger and summary are used unchanged). The injector follows the plant's
cycles and injects, one kind at a time with quiet gaps (:func:`tools.faults.inject.default_schedule`):
random IDs, every wrong length of each ECU input, bad CRCs, repeated and skipped alive
counters, out-of-range signals, error frames, a CRC storm that makes the sensor data
unusable, and a burst at the bus limit. Afterwards the log and the processes' stats are
checked (:mod:`tools.faults.fuzz_report`):

- the ECU never crashed (its process ran to the stop, no internal fault counted);
- every ECU_DamperCmd in the log lies within [current_min_ma, current_max_ma];
- each fault kind is counted by the ECU and shows on ECU_FaultCounters (with the count)
  within one status period of the count (when the ECU counted what: the log replayed
  through the ECU app, :func:`tools.faults.fuzz_report.app_count_times`);
- the CRC storm takes the ECU to failsafe within its deadline and it recovers by itself
  within the stated time once valid frames return;
- every frame sent (plant + ECU + injector) is in the log;
- error frames, which the socketcand path cannot carry as such, are also fed to the ECU app
  directly over the first second of the run's own frames: counted, and the commands stay
  identical to the run without them.

Writes ``OUT/fuzz.json`` and ``OUT/fuzz.md`` beside the run's files (the run's own report in
``OUT/run_report.txt``); prints the figures.
Exit code 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys

HELP = "fuzz the ECU: a SIL run with injected bus faults; checks crashes, ranges, flags, failsafe, recovery"
DESCRIPTION = HELP + (". Writes OUT/fuzz.json and OUT/fuzz.md beside the run's files. "
                      "--quick is the CI-sized variant (about half the simulated time).")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.outputs import add_force_argument, default_out

    parser.add_argument("--out", metavar="DIR", default=str(default_out("fuzz")),
                        help=f"output directory (default {default_out('fuzz')}); refused if not empty, unless --force")
    add_force_argument(parser)
    parser.add_argument("--quick", action="store_true", help="shorter episodes and burst (CI)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the run and of the injector (default 1)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the built-in one, cut short)")
    parser.add_argument("--startup-timeout-s", type=float, default=60.0, metavar="S",
                        help="how long a process may take to join the bus (default 60)")
    parser.add_argument("--process-faults", action="store_true",
                        help="also kill the ECU (and restart it), kill the plant, stop the hub, each in its own "
                             "run under OUT/process/, and report detection and recovery (about 40 s more)")
    parser.add_argument("--attacks", action="store_true",
                        help="instead of the fault run: play every attack of the registry "
                             "(tools.faults.attacks: spoofed commands without and with SecOC, out-of-range "
                             "commands, replays, a "
                             "counter jump, a second plant ...), each a short lockstep run with a hostile "
                             "client on a loopback hub, and print their figures as a Markdown table "
                             "(OUT/attacks.md, OUT/attacks.json); exit 1 if a defence failed")
    parser.add_argument("--attack-duration-s", type=float, default=4.0, metavar="S",
                        help="simulated time of each attack run (default 4)")
    parser.add_argument("--attack", action="append", metavar="NAME",
                        help="with --attacks: play only this attack (repeatable; default: every one)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _run_argv(args, out, port: int, duration_s: float) -> list[str]:
    from tools.sil.launcher import hub_bus

    # --force: the run writes into this command's own folder, which the output rule already checked
    argv = ["--out", str(out), "--force", "--seed", str(args.seed), "--duration-s", repr(duration_s),
            "--no-passive", "--no-plots", *hub_bus(port),
            "--startup-timeout-s", repr(args.startup_timeout_s)]
    if args.scenario:
        argv += ["--scenario", args.scenario]
    if args.quiet:
        argv += ["--quiet"]
    return argv


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import time

    from tools.commands.run import run_captured
    from tools.faults.inject import default_schedule, schedule_end_s
    from dbc.link.outfile import write_output_text
    from tools.outputs import prepare_output_folder
    from tools.sil.launcher import SilLauncher, hub_bus

    out = prepare_output_folder(args.out, args.force)  # a non-empty folder only with --force
    if args.attacks:
        return run_attacks(out, duration_s=args.attack_duration_s, quiet=args.quiet, only=args.attack)
    for stale in ("fuzz.json", "fuzz.md", "injector.json", "fuzz-hub.port", "fuzz-hub.json", "run_report.txt"):
        (out / stale).unlink(missing_ok=True)
    episodes = default_schedule(quick=args.quick)
    # the burst's simulated length depends on the machine; leave time for it and a recovery
    duration_s = round(schedule_end_s(episodes) + (3.5 if args.quick else 5.0), 3)
    write_output_text(out / "schedule.json", json.dumps([e.to_dict() for e in episodes], indent=1) + "\n")
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    sil = SilLauncher(out / "logs", progress=progress)
    rc_run = None
    with sil:
        hub = sil.start_hub("fuzz-hub", port_file=out / "fuzz-hub.port", stats_file=out / "fuzz-hub.json")
        port = sil.wait_hub(hub, args.startup_timeout_s)
        inj = sil.start_injector(schedule=out / "schedule.json", seed=args.seed, stats_file=out / "injector.json",
                                 bus=hub_bus(port), wait_s=args.startup_timeout_s)
        if progress:
            progress(f"fuzz: hub on 127.0.0.1:{port}, injector ready, {len(episodes)} episodes; starting the run")
        # the run's own report goes to a file: its "differ from sent" line cannot know the
        # injector's frames; the fuzz report below accounts for all three senders
        rc_run, _ = run_captured(_run_argv(args, out, port, duration_s), report_file=out / "run_report.txt")
        inj.signal_group(signal.SIGTERM)
        sil.wait_exit(inj, timeout_s=10.0)
        sil.stop(hub, timeout_s=5.0)
    process = []
    if args.process_faults:
        from tools.faults.process_faults import SCENARIOS

        for name, scenario in SCENARIOS.items():
            if progress:
                progress(f"fuzz: process fault {name} ...")
            process.append(dict(scenario(out / "process" / name), scenario=name))
    wall = time.perf_counter() - t0
    report = build_report(out, rc_run=rc_run, wall_s=wall, quick=args.quick)
    if process:
        report["process_faults"] = process
        for r in process:
            report["checks"][f"process_{r['scenario']}"] = bool(r["ok"])
        report["ok"] = all(report["checks"].values())
    write_output_text(out / "fuzz.json", json.dumps(report, indent=1, sort_keys=True) + "\n")
    text = report_markdown(report)
    write_output_text(out / "fuzz.md", text)
    print(text, end="")
    return 0 if report["ok"] else 1


def run_attacks(out, *, duration_s: float, quiet: bool, only: list[str] | None = None) -> int:
    """The attacks of :data:`tools.faults.attacks.ATTACKS` (``only``: these names), their
    figures as a Markdown table."""
    import inspect
    import json
    import time

    from dbc.link.outfile import write_output_text
    from tools.errors import UsageError
    from tools.faults.attacks import ATTACKS, description_of, name_of

    if not 0.5 <= duration_s <= 60.0:
        raise UsageError(f"--attack-duration-s must be in [0.5, 60], got {duration_s}")
    names = [name_of(a) for a in ATTACKS]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise UsageError(f"--attack {unknown[0]}: no such attack (one of: {', '.join(names)})")
    results = []
    for att in ATTACKS:
        name, description = name_of(att), description_of(att)
        if only and name not in only:
            continue
        if not quiet:
            print(f"fuzz: attack {name}: {description} ...", file=sys.stderr, flush=True)
        kwargs = {"duration_s": duration_s} if "duration_s" in inspect.signature(att).parameters else {}
        t0 = time.perf_counter()
        fig = att(out / "attacks" / name, **kwargs)
        fig["wall_s"] = round(time.perf_counter() - t0, 1)
        # an attack's own verdict ("passed" or "ok": did the defence hold); without one, no errors
        passed = bool(fig.get("passed", fig.get("ok", not fig.get("errors"))))
        results.append({**fig, "name": name, "description": description, "passed": passed})
    text = attacks_markdown(results)
    write_output_text(out / "attacks.json", json.dumps(results, indent=1, sort_keys=True) + "\n")
    write_output_text(out / "attacks.md", text)
    print(text, end="")
    return 0 if all(r["passed"] for r in results) else 1


def attacks_markdown(results: list[dict]) -> str:
    """The attacks' figures: one row per attack (what was sent, what got through, detection)."""
    def v(x) -> str:
        return "-" if x is None else str(x)

    lines = ["# cdc-sil fuzz --attacks: " + ("PASS" if all(r["passed"] for r in results) else "FAIL"), "",
             "Each attack: a lockstep run of the built-in scenario with a hostile raw socketcand client on the "
             "hub (CRC-valid frames, the next alive counters), from 1 s on. \"applied\": what got through: from "
             "the bus log, the cycles whose first command the plant accepts is the attacker's (out-of-range spoofs: "
             "the cycles whose valve target left the damper's range, from the plant's trace; replayed axle frames: "
             "the extra commands they caused); \"on the bus after\": simulated time from the first attack frame to "
             "the first counter frame showing it.", "",
             "| attack | frames sent | applied | honest commands lost | clock moved | counted by the nodes | "
             "on the bus after [ms] | defence held |",
             "|---|---:|---:|---:|---:|---|---:|---|"]
    for r in results:
        sent = r.get("spoofs_sent", r.get("replays_sent", r.get("jumps_sent", r.get("frames_sent"))))
        applied = r.get("spoofs_applied", r.get("replays_applied", r.get("extra_commands")))
        counted = r.get("plant_counts") or {k: r[k] for k in ("stale_counted", "second_sender_counted",
                                                              "jumps_counted", "implausible_counted",
                                                              "refused_as_replay", "refused_mac",
                                                              "plant_own_id_counted") if r.get(k)}
        lines.append(f"| {r['name']} | {v(sent)} | {v(applied)} | {v(r.get('honest_commands_lost'))} | "
                     f"{v(r.get('clock_moved'))} | {', '.join(f'{k} {n}' for k, n in counted.items()) or '-'} | "
                     f"{v(r.get('detect_ms'))} | {'yes' if r['passed'] else 'NO'} |")
    lines.append("")
    return "\n".join(lines)


def error_frames_app_level(log_path, n_cycles: int = 500, every: int = 5) -> dict:
    """Error frames fed straight to the ECU app over the run's first plant cycles.

    The plant's frames of the first ``n_cycles`` cycles of the log drive two fresh
    :class:`ecu.app.EcuApp` instances through :class:`ecu.drive.LockstepDriver`; one also
    gets an error frame before every ``every``-th axle frame. The counts must match and the
    commands must be identical.
    """
    import dbc
    from dbc.frame import Frame
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver
    from ecu.classifier.tables import load_transfer_tables
    from tools.logs.reader import read_log_frames

    inputs = {dbc.FRAME_IDS[n] for n in (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_VEHICLE_SPEED)}
    axle_id = dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE]
    frames = []
    axles = 0
    for f in read_log_frames(log_path):
        if f.can_id in inputs and not f.is_extended_id and not f.is_error_frame:
            frames.append(f)
            if f.can_id == axle_id:
                axles += 1
                if axles >= n_cycles:
                    break
    tables = load_transfer_tables()
    outs, apps, injected = [], [], 0
    for with_errors in (False, True):
        app = EcuApp(EcuConfig(), tables)
        drv = LockstepDriver(app)
        cmds = []
        k = 0
        for f in frames:
            if with_errors and f.can_id == axle_id:
                k += 1
                if k % every == 0:
                    drv.push(Frame(0, b"", False, True))
                    injected += 1
            o = drv.push(f)
            if o:
                cmds += [x for x in o if x.can_id == dbc.FRAME_IDS[dbc.MSG_DAMPER_CMD]]
        outs.append(cmds)
        apps.append(app)
    return {"cycles": axles, "error_frames_injected": injected,
            "error_frames_counted": apps[1].faults["error_frames"],
            "internal_faults": apps[1].faults["internal"],
            "commands_identical": [c.data for c in outs[0]] == [c.data for c in outs[1]] and len(outs[0]) > 0}


def build_report(out, *, rc_run, wall_s: float, quick: bool) -> dict:
    """Checks and figures of a fuzz run from its files (see the module doc)."""
    from ecu.config import EcuConfig
    from tools.faults.fuzz_report import (analyse_episode, app_count_times, command_range, commands_per_cycle,
                                          deadlines_s, frames_sent, load_json, read_timeline)

    cfg = EcuConfig()
    dl = deadlines_s(cfg)
    inj = load_json(out / "injector.json") or {}
    ecu = load_json(out / "ecu.json") or {}
    plant = load_json(out / "plant.json") or {}
    logger = load_json(out / "logger.json") or {}
    summary = load_json(out / "summary.json") or {}
    rep: dict = {"quick": quick, "wall_time_s": round(wall_s, 2), "run_exit_code": rc_run,
                 "deadlines_s": dl, "injected": inj.get("frames_by_kind", {}),
                 "injected_total": inj.get("frames_total", 0)}
    log = out / "bus.log"
    try:
        tl = read_timeline(log)
        log_error = None
    except Exception as exc:  # noqa: BLE001 - an unreadable log is a failed check, reported
        tl, log_error = None, f"{type(exc).__name__}: {exc}"
    ecu_rc = summary.get("processes", {}).get("ecu", {}).get("returncode")
    internal = ecu.get("app_faults", {}).get("internal")
    # the run stops the ECU with SIGTERM: a clean stop exits 128 + 15 with its stats written
    crashed = not ecu or ecu.get("stopped_by") is None or ecu_rc not in (0, 143) or internal != 0
    rep["ecu"] = {"returncode": ecu_rc, "stopped_by": ecu.get("stopped_by"), "internal_faults": internal,
                  "app_faults": ecu.get("app_faults", {}), "peer_events": ecu.get("peer_events", [])}
    rep["crashes"] = int(bool(crashed))
    checks: dict[str, bool] = {"log_readable": tl is not None, "ecu_no_crash": not crashed,
                               "run_complete": bool(summary.get("complete"))}
    if tl is not None:
        cr = command_range(tl, cfg.current_min_ma, cfg.current_max_ma)
        rep["commands"] = cr
        checks["commands_in_range"] = cr["out_of_range"] == 0 and cr["count"] > 0
        checks["commands_crc_intact"] = cr["bad_crc"] == 0
        try:
            per = commands_per_cycle(log)
        except Exception as exc:  # noqa: BLE001 - reported as a failed check
            per = {"error": f"{type(exc).__name__}: {exc}"}
        rep["commands_per_cycle"] = per
        checks["one_command_per_cycle"] = per.get("max_per_cycle") == 1
        try:
            counted = app_count_times(log)
        except Exception as exc:  # noqa: BLE001 - without it the detection is timed from the injection
            counted = None
            rep["replay_error"] = f"{type(exc).__name__}: {exc}"
        eps = inj.get("episodes", [])
        starts = [e.get("sim_start_cycle", e.get("first_cycle")) for e in eps]
        res = []
        for i, ep in enumerate(eps):
            nxt = next((s * 0.002 for s in starts[i + 1:] if s is not None), None)
            res.append(analyse_episode(tl, ep, nxt, dl, counted))
        rep["episodes"] = res
        for r in res:
            k = r["kind"]
            checks[f"{k}_injected"] = bool(r.get("injected"))
            checks[f"{k}_flagged_in_time"] = bool(r.get("detect_within_deadline"))
            if k == "crc_storm":
                checks["crc_storm_delivered"] = bool(r.get("storm_delivered"))
                checks["crc_storm_failsafe_in_time"] = bool(r.get("failsafe_within_deadline"))
                checks["crc_storm_recovered_in_time"] = bool(r.get("recovery_within_deadline"))
        sent = frames_sent(plant, ecu, inj)
        logged = dict(tl.frames_by_id)
        lost = {k: n - logged.get(k, 0) for k, n in sent.items() if n != logged.get(k, 0)}
        rep["frames"] = {"sent_total": sum(sent.values()), "logged_total": tl.lines,
                         "logger_received_total": logger.get("frames_total"), "mismatch_by_id": lost}
        checks["frames_logged_equal_sent"] = not lost and tl.lines == sum(sent.values())
        try:
            ef = error_frames_app_level(log)
        except Exception as exc:  # noqa: BLE001 - reported as a failed check
            ef = {"error": f"{type(exc).__name__}: {exc}"}
        rep["error_frames_app_level"] = ef
        checks["error_frames_app_level"] = (ef.get("error_frames_counted") == ef.get("error_frames_injected", -1) > 0
                                            and ef.get("internal_faults") == 0 and bool(ef.get("commands_identical")))
    else:
        rep["log_error"] = log_error
    rep["checks"] = checks
    rep["ok"] = all(checks.values())
    return rep


def _storm_lines(rep: dict) -> list[str]:
    """The CRC storm's failsafe clock, when it did not start at the first injection."""
    r = next((e for e in rep.get("episodes", []) if e.get("kind") == "crc_storm"), None)
    if r is None or not r.get("injected"):
        return []
    if r.get("failsafe_latency_s") is None:
        return [f"crc_storm: no failsafe; the longest stretch without a usable sample inside the storm was "
                f"{r.get('longest_unusable_s', 0) * 1e3:.0f} ms"
                + ("" if r.get("storm_delivered") else " (the storm was not delivered)"), ""]
    if not r.get("failsafe_clock_start_s"):
        return []
    return [f"crc_storm: the injector missed {r.get('late_cycles', 0)} cycles and the log shows a usable sample "
            f"{r['failsafe_clock_start_s'] * 1e3:.0f} ms into the storm; failsafe "
            f"{r['failsafe_latency_s'] * 1e3:.0f} ms after it", ""]


def report_markdown(rep: dict) -> str:
    """The figures as Markdown (what the README and the closing note quote)."""
    dl = rep["deadlines_s"]
    lines = [f"# cdc-sil fuzz{' --quick' if rep['quick'] else ''}: {'PASS' if rep['ok'] else 'FAIL'}", "",
             f"wall time {rep['wall_time_s']} s; ECU crashes {rep['crashes']}; "
             f"out-of-range commands {rep.get('commands', {}).get('out_of_range', 'n/a')} of "
             f"{rep.get('commands', {}).get('count', 'n/a')} (range [{rep.get('commands', {}).get('i_min_ma')}, "
             f"{rep.get('commands', {}).get('i_max_ma')}] mA, seen {rep.get('commands', {}).get('min_ma')}.."
             f"{rep.get('commands', {}).get('max_ma')} mA)",
             f"commands per plant cycle (ECU_DamperCmd per CycleEcho, from the bus log): at most "
             f"{rep.get('commands_per_cycle', {}).get('max_per_cycle')} "
             f"({rep.get('commands_per_cycle', {}).get('commands')} commands for "
             f"{rep.get('commands_per_cycle', {}).get('cycles_answered')} cycles, "
             f"{rep.get('commands_per_cycle', {}).get('n_answered_more_than_once')} answered twice; the rule: "
             "every CycleEcho at most once, whatever copies arrive)",
             f"deadlines: flag {dl['flag_s'] * 1e3:.0f} ms, failsafe {dl['failsafe_s'] * 1e3:.0f} ms, "
             f"recovery {dl['recovery_s'] * 1e3:.0f} ms", "",
             *_storm_lines(rep),
             "detected: first injection -> first ECU_FaultCounters showing it; counted: first injection -> "
             "the ECU's first count (log replay); shown: that count -> the status frame (the flag deadline); "
             "failsafe: the storm's start, or the last usable sample in it, -> the first failsafe command", "",
             "| fault | frames injected | counter | count (delta) | all counter changes | detected [ms] | "
             "counted [ms] | shown [ms] | failsafe after [ms] | recovered after [ms] |",
             "|---|---:|---|---:|---|---:|---:|---:|---:|---:|"]
    for r in rep.get("episodes", []):
        def ms(key: str) -> str:
            v = r.get(key)
            return "-" if v is None else f"{v * 1e3:.0f}"
        sat = " (saturated)" if r.get("counter_saturated") else ""
        other = ", ".join(f"{k} +{v}" for k, v in r.get("all_counter_deltas", {}).items()) or "-"
        lines.append(f"| {r['kind']} | {r['frames']} | {r['counter']} | {r.get('counter_delta', '-')}{sat} | "
                     f"{other} | {ms('detect_s')} | {ms('counted_s')} | {ms('flag_latency_s')} | "
                     f"{ms('failsafe_latency_s')} | {ms('recovery_s')} |")
    fr = rep.get("frames", {})
    lines += ["", f"frames: sent {fr.get('sent_total')}, logged {fr.get('logged_total')}"
              + (f", mismatch {fr['mismatch_by_id']}" if fr.get("mismatch_by_id") else " (all sent frames logged)")]
    ef = rep.get("error_frames_app_level", {})
    if ef:
        lines.append(f"error frames at app level (the socketcand path carries them as data frames of ID 0x000): "
                     f"{ef.get('error_frames_injected')} injected, {ef.get('error_frames_counted')} counted, "
                     f"commands identical: {ef.get('commands_identical')}")
    if rep.get("process_faults"):
        from tools.faults.process_faults import markdown

        lines += ["", markdown(rep["process_faults"]).rstrip("\n")]
    failed = [k for k, v in rep["checks"].items() if not v]
    lines += ["", "checks: " + ("all passed" if not failed else "FAILED: " + ", ".join(failed)), ""]
    return "\n".join(lines)
