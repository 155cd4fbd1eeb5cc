"""Summary, plots and the short report of a ``cdc-sil run``, and the run's result (its exit code).

Inputs are what the processes wrote into the run directory: ``plant.json`` (the plant node's
stats, with the ECU_Status frames it received), ``ecu.json``, ``logger.json`` and
``trace.npz`` (per-cycle records), and the run's integrity checked from ``bus.log``
(:mod:`tools.verdicts.integrity`). Nothing here touches the bus.

The result (:func:`run_result`, the exit code of ``cdc-sil run``): :data:`EXIT_OK` when the
run completed and its bus log shows nothing lost; :data:`EXIT_CHECK_FAILED` when the log
shows frames lost, plant cycles without their command in time, an ECU that made no steps,
or a count that cannot be checked (a stats file missing); :data:`EXIT_PROCESS_FAILED` when
a process of the run died, did not stop cleanly, or the plant did not reach the scenario's
end; :data:`EXIT_INTERRUPTED` for a run stopped by a signal. The first that applies in the
order interrupted, process, check wins; every reason is listed.

Classification windows: the ECU reports a new classifier result whenever ClassifierError or
LogGdEstimate changes on ECU_Status; each such report is a window ending at the front
axle's position at that time, ``window_m`` long. Its true level is the level of the road
under the whole window, or none when it spans two levels (such windows are listed but not
scored). ``classification_accuracy`` is the share of scored windows whose confirmed level
(RoadLevel) equals the truth; "unknown" counts as wrong.

Level tracking (``tracking`` in summary.json, the report's road-level lines and
``levels.png``) is read from the bus log the logger wrote, not from the stats: the ECU's
status frames against the plant's truth frames, by distance (:mod:`tools.verdicts.tracking`).
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

#: exit codes of ``cdc-sil run`` (module doc); 2 is bad input, as for every command
EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_PROCESS_FAILED = 3
EXIT_INTERRUPTED = 130
#: exit codes of a child that stopped as told: done (0), SIGTERM or SIGINT handled (128 + signal)
CLEAN_EXIT_CODES = (0, 128 + 15, 128 + 2)

LEVEL_LETTERS = "ABCDEFGH"
UNKNOWN = 15
#: LogGdEstimate before the first estimate (int16 minimum, -32 decades)
NO_ESTIMATE_LOG_GD = -32.0


def letter(level: int | None) -> str | None:
    if level is None or not 0 <= level <= 7:
        return None
    return LEVEL_LETTERS[level]


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def classifier_windows(status: list[list[float]], trace, app, window_m: float,
                       cycle_s: float = 0.002) -> list[dict[str, Any]]:
    """Windows from the ECU_Status history (see module doc); ``trace`` is a mapping of arrays
    or a :class:`plant.app.trace_file.TraceFile` (read for the windows' cycles only)."""
    from tools.sil.trace_view import length, values_at

    news = []
    prev = None
    for t_s, level, _sensor, err, log_gd, faults in status:
        key = (round(err, 6), round(log_gd, 6))
        if log_gd <= NO_ESTIMATE_LOG_GD or key == prev:
            prev = key if log_gd > NO_ESTIMATE_LOG_GD else prev
            continue
        prev = key
        news.append((t_s, level, err, log_gd, faults))
    n = length(trace) if trace and "x_m" in trace else 0
    ks = [min(int(round(t_s / cycle_s)), n - 1) for t_s, *_ in news] if n else []
    xs = values_at(trace, "x_m", ks).tolist() if n else [0.0] * len(news)
    out = []
    for (t_s, level, err, log_gd, faults), x_end in zip(news, xs):
        truth = app.window_truth(x_end, window_m)
        est = int(level)
        out.append({"t_s": round(float(t_s), 3), "x_m": round(x_end, 1), "true_level": letter(truth),
                    "estimated_level": letter(est) if est != UNKNOWN else "unknown",
                    "error": round(float(err), 4), "log_gd_estimate": round(float(log_gd), 4),
                    "fault_bits": int(faults)})
    return out


def _segment_speed_kmh(scenario, i: int) -> float:
    seg = scenario.road[i]
    if seg.v_mps is not None:
        return round(seg.v_mps * 3.6, 1)
    from plant.errors import ParameterError

    mid = scenario.segment_starts_m()[i] + 0.5 * seg.length_m
    try:
        t = float(scenario.speed_profile.time_at_position_s(mid))
    except ParameterError:  # never reached: the speed drops to 0 before
        t = 0.0
    return round(scenario.speed_mps_at(t) * 3.6, 1)


def accuracy(windows: list[dict]) -> tuple[float | None, int, int]:
    """(accuracy, scored, correct) over windows with a single true level."""
    scored = [w for w in windows if w["true_level"] is not None]
    correct = sum(1 for w in scored if w["estimated_level"] == w["true_level"])
    return (correct / len(scored) if scored else None), len(scored), correct


def passive_reference(scenario, params, current_a: float = 0.95, trace_file: Path | None = None):
    """The same scenario with the dampers held at ``current_a`` (no bus, no ECU); with
    ``trace_file`` its trace streams there (a chunk of cycles in memory) and is written."""
    from plant.app import PlantApp

    app = PlantApp(scenario, params, fixed_current_a=current_a, emit_frames=False)
    if trace_file is not None:
        app.stream_trace(trace_file)
    while not app.done:
        app.begin_cycle()
        app.integrate()
        app.end_cycle(())
    if trace_file is not None:
        app.close_trace()
    return app


def build_summary(*, scenario, plant: dict | None, ecu: dict | None, logger: dict | None, app,
                  trace: dict[str, np.ndarray], passive_app, window_m: float, wall_time_s: float,
                  processes: dict[str, Any], interrupted: bool) -> dict[str, Any]:
    """summary.json: the keys of docs/design.md#summaryjson plus the detail to trust them."""
    p_app = (plant or {}).get("app", {})
    # without the plant's stats (it died) the ECU's time is the best account of the run
    sim = float((plant or {}).get("sim_time_s", (ecu or {}).get("sim_time_s", 0.0)))
    windows = classifier_windows(p_app.get("ecu_status", []), trace, app, window_m)
    acc, n_scored, n_correct = accuracy(windows)
    frames: dict[str, dict[str, int]] = {}

    def put(src: dict | None, key: str, field: str) -> None:
        for name, n in ((src or {}).get(key) or {}).items():
            frames.setdefault(name, {})[field] = n

    put(plant, "frames_sent_bus", "sent_by_plant")
    put(plant, "frames_received_bus", "received_by_plant")
    put(ecu, "frames_sent_bus", "sent_by_ecu")
    put(ecu, "frames_received_bus", "received_by_ecu")
    put(logger, "frames", "logged")
    comfort = dict(p_app.get("comfort", {}))
    if passive_app is not None:
        pc = passive_app.comfort()
        comfort["passive"] = {"jacc": pc["jacc"], "jhand": pc["jhand"], "current_a": passive_app.fixed_current_a}
        if pc["jacc"] > 0 and "jacc" in comfort:
            comfort["jacc_gain_pct"] = round(100.0 * (1.0 - comfort["jacc"] / pc["jacc"]), 2)
        if pc["jhand"] > 0 and "jhand" in comfort:
            comfort["jhand_change_pct"] = round(100.0 * (comfort["jhand"] / pc["jhand"] - 1.0), 2)
    segments = []
    starts = scenario.segment_starts_m()
    by_seg = p_app.get("comfort_by_segment", [])
    pas_seg = passive_app.comfort_by_segment() if passive_app is not None else []
    for i, seg in enumerate(scenario.road):
        lo, hi = starts[i], starts[i] + seg.length_m
        ws = [w for w in windows if w["true_level"] is not None and lo + window_m <= w["x_m"] <= hi]
        est = [w["estimated_level"] for w in ws]
        majority = max(set(est), key=est.count) if est else None
        row = {"segment": i, "true_level": seg.level or letter(app.level_at(lo + 1e-6)),
               "gd_n0_m3": seg.gd_n0_m3, "length_m": seg.length_m,
               "v_kmh": _segment_speed_kmh(scenario, i),
               "windows": len(ws), "estimated_majority": majority,
               "correct_windows": sum(1 for w in ws if w["estimated_level"] == w["true_level"])}
        if i < len(by_seg) and "jacc" in by_seg[i]:
            row["jacc"] = round(by_seg[i]["jacc"], 4)
            row["jhand"] = round(by_seg[i]["jhand"], 5)
        if i < len(pas_seg) and "jacc" in pas_seg[i]:
            row["jacc_passive"] = round(pas_seg[i]["jacc"], 4)
            row["jhand_passive"] = round(pas_seg[i]["jhand"], 5)
        segments.append(row)
    faults = {
        "plant_e2e": p_app.get("faults", {}).get("e2e", {}),
        "plant_unknown_ids": p_app.get("faults", {}).get("unknown_ids", 0),
        "plant_error_frames": p_app.get("faults", {}).get("error_frames", 0),
        "plant_command_timeouts": sum(1 for e in p_app.get("events", []) if e["event"] == "command_timeout"),
        "plant_stale_commands": p_app.get("stale_commands", 0),
        "plant_out_of_range_commands": p_app.get("out_of_range_commands", 0),
        "plant_security": p_app.get("faults", {}).get("security", {}),
        "ecu": (ecu or {}).get("app_faults", {}),
        "ecu_failsafe_cycles_seen_by_plant": p_app.get("ecu_failsafe_cycles", 0),
        "send_errors": {"plant": (plant or {}).get("send_errors"), "ecu": (ecu or {}).get("send_errors")},
        "peer_events": {"plant": (plant or {}).get("peer_events", []), "ecu": (ecu or {}).get("peer_events", [])},
    }
    summary = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "mode": (plant or {}).get("mode", scenario.mode),
        "complete": bool((plant or {}).get("complete")) and not interrupted,
        "interrupted": interrupted,
        "sim_time_s": round(sim, 6),
        "wall_time_s": round(wall_time_s, 3),
        "plant_wall_time_s": (plant or {}).get("wall_time_s"),
        "real_time_factor": (plant or {}).get("real_time_factor"),
        "frames": frames,
        "deadline_misses": p_app.get("deadline_misses"),
        "windows": windows,
        "classification_accuracy": None if acc is None else round(acc, 4),
        "windows_scored": n_scored,
        "windows_correct": n_correct,
        "window_m": window_m,
        "comfort": comfort,
        "segments": segments,
        "faults": faults,
        "events": p_app.get("events", []),
        "timing_us": {"plant": (plant or {}).get("timing_us"), "ecu": (ecu or {}).get("timing_us")},
        "processes": processes,
    }
    summary["tracking"] = tracking_summary(logger, summary["mode"])
    # which implementation of the per-cycle numeric work each node ran (docs/speed.md)
    summary["kernels"] = {"plant": (plant or {}).get("kernels"), "ecu": (ecu or {}).get("kernels")}
    cycles = p_app.get("cycles") or 0
    if cycles:
        cpu = {"plant": (plant or {}).get("cpu_time_s"), "ecu": (ecu or {}).get("cpu_time_s"),
               "hub": (processes.get("hub") or {}).get("cpu_s"), "logger": (logger or {}).get("cpu_time_s")}
        summary["cpu_us_per_cycle"] = {k: round(v / cycles * 1e6, 1) for k, v in cpu.items() if v is not None}
    # peak resident memory of each process [KiB] (their own figures; the hub's sampled at its stop)
    summary["max_rss_kib"] = {"plant": (plant or {}).get("max_rss_kib"), "ecu": (ecu or {}).get("max_rss_kib"),
                              "logger": (logger or {}).get("max_rss_kib"),
                              "hub": (processes.get("hub") or {}).get("max_rss_kib")}
    if (plant or {}).get("jitter_us") is not None:
        summary["jitter_us"] = plant["jitter_us"]
        summary["realtime_deadline_misses"] = plant.get("realtime_deadline_misses")
    summary["model_range"] = model_range_summary(p_app)
    return summary


# -- the model's valid range: stops, deflection, lift-off -----------------------------------

#: The travel a passenger car has before its stops [m] (the nominal vehicle's default): a
#: vehicle without stops that deflects further has left what a car can do.
CAR_TRAVEL_M = 0.09
#: Why a run outside the range matters to the ECU (docs/model.md#bump-and-rebound-stops).
_CALIBRATION_NOTE = "the classifier's transfer functions are calibrated without stop contact"


def _pct(share: float) -> str:
    """A share as a percentage; small non-zero shares keep two significant digits."""
    v = 100.0 * share
    return f"{v:.1f} %" if v == 0.0 or v >= 0.1 else f"{v:.2g} %"


def model_range_summary(p_app: dict) -> dict | None:
    """summary.json's ``model_range``: the plant's figures and one warning per figure out of range.

    ``p_app`` is the plant app's results (``plant.json["app"]``); None if the plant wrote none.
    """
    mr = p_app.get("model_range")
    if not mr:
        return None
    out = dict(mr)
    out["warnings"] = model_range_warnings(mr)
    return out


def model_range_warnings(mr: dict) -> list[str]:
    """One line per figure that says the run left the model's valid range (empty: none did)."""
    out = []
    if mr.get("time_at_stops_s", 0.0) > 0.0:
        out.append(f"the suspension was on its stops for {mr['time_at_stops_s']:.2f} s "
                   f"({_pct(mr['time_at_stops_share'])} of the run; bump "
                   f"{mr['time_at_bump_stop_s']:.2f} s, rebound {mr['time_at_rebound_stop_s']:.2f} s): "
                   f"outside the model's valid range, {_CALIBRATION_NOTE}")
    comp, ext = mr.get("max_compression_m", 0.0), mr.get("max_extension_m", 0.0)
    bump, rebound = mr.get("bump_travel_m"), mr.get("rebound_travel_m")
    beyond = [(d, t, side) for d, t, side in ((comp, bump, "bump"), (ext, rebound, "rebound"))
              if d > (t if t is not None else CAR_TRAVEL_M)]
    if beyond:
        d, t, side = max(beyond)
        if t is not None:
            out.append(f"largest deflection {100.0 * d:.1f} cm, {100.0 * (d - t):.1f} cm beyond the "
                       f"{100.0 * t:g} cm {side} travel: the stop, not the suspension, carried the load "
                       f"there ({_CALIBRATION_NOTE})")
        else:
            out.append(f"largest deflection {100.0 * d:.1f} cm ({side}), beyond the {100.0 * CAR_TRAVEL_M:g} cm a "
                       f"passenger car has before its stops and this vehicle has none: the run describes the "
                       f"stop-free model, not a car")
    if mr.get("lift_off_cycles", 0) > 0:
        how = ("flew (unilateral tyre): the classifier's transfer functions are calibrated with the tyre on "
               "the road" if mr.get("unilateral_tyre") else
               "was pulled back by the bilateral tyre (a negative tyre load, which a real tyre cannot carry)")
        out.append(f"a wheel left the road in {_pct(mr['lift_off_share'])} of the cycles and {how}: "
                   f"outside the model's valid range")
    return out


def model_range_lines(summary: dict) -> list[str]:
    """The report's lines on the model's range: one of figures, then one per warning."""
    mr = summary.get("model_range")
    if not mr:
        return []
    tyre = "unilateral" if mr.get("unilateral_tyre") else "bilateral"
    lines = [f"  model range (vehicle: {mr['vehicle_stops']}, {tyre} tyre): time at stops "
             f"{mr['time_at_stops_s']:.2f} s ({_pct(mr['time_at_stops_share'])}), largest deflection "
             f"{100.0 * mr['max_compression_m']:.1f} cm bump / {100.0 * mr['max_extension_m']:.1f} cm rebound, "
             f"tyre lift-off {_pct(mr['lift_off_share'])} of cycles"]
    lines += [f"  WARNING: {w}" for w in mr.get("warnings", [])]
    return lines


def write_plots(out_dir: Path, *, scenario, summary: dict, trace, passive_trace, app,
                status: list | None = None) -> list[str]:
    """The run's figures as PNG: level timeline, last-window PSD, body/pitch response, currents.

    ``trace`` and ``passive_trace`` (None: no passive run) are mappings of arrays or
    :class:`plant.app.trace_file.TraceFile`; a long run's signals are plotted as their
    envelope (:func:`tools.sil.trace_view.envelope`), never read whole.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.sil.trace_view import envelope, has

    files = []
    # 1. level timeline: from the bus log when it can be read, else from the stats
    bus_log = (summary.get("tracking") or {}).get("bus_log")
    mode = summary.get("mode", "lockstep")
    level_plot = plot_level_tracking(out_dir / "levels.png", bus_log, mode) if bus_log else None
    if level_plot is not None:
        files.append(level_plot)
    else:
        files.append(_plot_levels_from_stats(out_dir / "levels.png", plt, trace, app, summary, status))
    # 2. PSD of the road under the last window, the ECU's estimate and the ISO lines
    from plant.road import N0_CYCLES_PER_M, iso_gd_n0_m3

    st = summary["windows"]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    n = np.logspace(np.log10(0.011), np.log10(2.83), 100)
    for k in range(8):
        ax.loglog(n, iso_gd_n0_m3(k) * (n / N0_CYCLES_PER_M) ** -2, color="0.75", lw=0.8)
        ax.text(2.9, iso_gd_n0_m3(k) * (2.83 / N0_CYCLES_PER_M) ** -2, LEVEL_LETTERS[k], fontsize=7, va="center")
    if st:
        last = st[-1]
        win = float(summary.get("window_m", 180.0))
        prof = app._profile
        lo = max(last["x_m"] - win, prof.x_start_m)
        i0 = int((lo - prof.x_start_m) / prof.ds_m)
        i1 = int((last["x_m"] - prof.x_start_m) / prof.ds_m)
        q = prof.q_m[i0:i1]
        if q.size > 1000:
            import scipy.signal

            f, p = scipy.signal.welch(q, fs=1.0 / prof.ds_m, window="hann", nperseg=min(q.size, int(40 / prof.ds_m)))
            band = (f >= 0.011) & (f <= 2.83)
            ax.loglog(f[band], p[band], color="k", lw=1.0, label=f"road under the last window ({win:.0f} m)")
        gd = 10.0 ** last["log_gd_estimate"]
        ax.loglog(n, gd * (n / N0_CYCLES_PER_M) ** -2, "--", color="tab:red",
                  label=f"ECU estimate Gd(n0)={gd:.2e} m^3 -> {last['estimated_level']}")
        ax.set_title(f"last window at t={last['t_s']:.1f} s (true {last['true_level'] or 'mixed'})")
    ax.set_xlabel("spatial frequency n [cycles/m]")
    ax.set_ylabel("Gd(n) [m^3]")
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3, which="both")
    files.append(_save(fig, out_dir / "psd_last_window.png"))
    # 3. body heave and pitch acceleration, ECU vs passive
    fig, axs = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for a, key, unit in ((axs[0], "acc_y3_mps2", "y3'' [m/s^2]"), (axs[1], "acc_th_radps2", "th'' [rad/s^2]")):
        if passive_trace is not None and has(passive_trace, "t_s", key):
            a.plot(*envelope(passive_trace, key), color="0.6", lw=0.5, label="passive 0.95 A")
        if has(trace, "t_s", key):
            a.plot(*envelope(trace, key), color="tab:blue", lw=0.5, label="ECU (hybrid, road-adaptive)")
        a.set_ylabel(unit)
        a.grid(alpha=0.3)
    axs[0].legend(fontsize=7, loc="upper right")
    axs[1].set_xlabel("time [s]")
    c = summary.get("comfort", {})
    if "passive" in c:
        axs[0].set_title(f"Jacc {c.get('jacc', math.nan):.3f} vs passive {c['passive']['jacc']:.3f} "
                         f"({c.get('jacc_gain_pct', math.nan):+.1f} % better)")
    files.append(_save(fig, out_dir / "response.png"))
    # 4. damper currents
    fig, ax = plt.subplots(figsize=(9, 3.2))
    if has(trace, "t_s", "i_front_a", "i_rear_a"):
        ax.plot(*envelope(trace, "i_front_a"), lw=0.5, label="front valve current")
        ax.plot(*envelope(trace, "i_rear_a"), lw=0.5, label="rear valve current", alpha=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("current [A]")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    files.append(_save(fig, out_dir / "currents.png"))
    plt.close("all")
    return files


def _save(fig, path: Path) -> str:
    from dbc.link.outfile import open_output

    fig.tight_layout()
    with open_output(path, "wb") as fh:
        fig.savefig(fh, dpi=110, format=path.suffix.lstrip(".") or "png")
    return path.name


def report_text(summary: dict) -> str:
    """The short report printed at the end of a run."""
    lines = []
    s = summary
    state = "complete" if s["complete"] else ("INTERRUPTED" if s["interrupted"] else "INCOMPLETE")
    rtf = s.get("real_time_factor")
    lines.append(f"cdc-sil run: {s['scenario']} (seed {s['seed']}, {s['mode']}) {state}: "
                 f"{s['sim_time_s']:.1f} s simulated in {s.get('plant_wall_time_s') or 0:.1f} s "
                 f"({rtf}x real time), deadline misses {s['deadline_misses']}")
    lines.extend(tracking_report_lines(s))
    c = s.get("comfort", {})
    if "jacc" in c:
        pas = c.get("passive")
        extra = (f"; passive {pas['jacc']:.3f} / {pas['jhand'] * 100:.2f} cm -> comfort "
                 f"{c.get('jacc_gain_pct', 0):+.1f} %") if pas else ""
        lines.append(f"  comfort: Jacc {c['jacc']:.3f}, Jhand {c['jhand'] * 100:.2f} cm{extra}")
    lines.append("  segment  true  v[km/h]  windows  estimated  Jacc ECU / passive")
    for seg in s["segments"]:
        j = f"{seg.get('jacc', math.nan):.3f} / {seg.get('jacc_passive', math.nan):.3f}"
        lines.append(f"  {seg['segment']:>7}  {seg['true_level'] or '-':>4}  {seg['v_kmh']:>8}  {seg['windows']:>7}  "
                     f"{(seg['estimated_majority'] or '-'):>9}  {j}")
    f = s["faults"]
    ecu_f = {k: v for k, v in f.get("ecu", {}).items() if v}
    ev = [e["event"] for e in f["peer_events"]["plant"]] + [e["event"] for e in f["peer_events"]["ecu"]]
    ev += [f"{e['process']} exited ({e['returncode']})" for e in f.get("process_events", [])]
    lines.append(f"  faults: ECU {ecu_f or 'none'}; plant E2E "
                 f"{ {k: v for k, v in f['plant_e2e'].items() if k not in ('ok',)} or 'clean'}; "
                 f"command timeouts {f['plant_command_timeouts']}; peer events {ev or 'none'}")
    lines.extend(model_range_lines(s))
    tl = cycle_time_line(s)
    if tl:
        lines.append("  " + tl)
    cpu = s.get("cpu_us_per_cycle")
    kern = s.get("kernels") or {}
    kinds = f"; kernels: plant {kern.get('plant') or '?'}, ECU {kern.get('ecu') or '?'}" if any(kern.values()) else ""
    if cpu:
        wall = 1e6 * (s.get("plant_wall_time_s") or 0.0) / max(s.get("sim_time_s") or 1.0, 1e-9) * 0.002
        if s.get("runner") == "in-process":  # the plant's figure is the whole process's
            lines.append(f"  CPU per cycle [us]: {cpu.get('plant', math.nan):.0f} for plant, ECU and logger in "
                         f"one process (wall per cycle {wall:.0f}{kinds})")
        else:
            lines.append("  CPU per cycle [us]: " + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
                         + f" (sum {sum(cpu.values()):.0f}; wall per cycle {wall:.0f}{kinds})")
    lines += integrity_lines(s)
    return "\n".join(lines)


def cycle_time_line(summary: dict) -> str | None:
    """Where the wall time of a lockstep cycle goes (p50 / mean, us), from both nodes' timings."""
    t = summary.get("timing_us") or {}
    p, e = t.get("plant") or {}, t.get("ecu") or {}
    cyc, rt = p.get("cycle", {}), p.get("round_trip", {})
    react = e.get("trigger_to_command_sent", {})
    if summary.get("mode") != "lockstep" or not cyc.get("count") or not react.get("count"):
        return None

    def pm(d: dict) -> str:
        return f"{d.get('p50_us', math.nan):.0f}/{d.get('mean_us', math.nan):.0f}"

    if summary.get("runner") == "in-process":  # no bus: the cycle is the apps' calls in a row
        return (f"cycle p50/mean {pm(cyc)} us in one process: plant integrate "
                f"{pm(p.get('integrate_and_next_frames', {}))}, ECU step {pm(e.get('app_step', {}))}, plant "
                f"end_cycle {pm(p.get('end_cycle', {}))}, the rest the logger and the frames' hand-over")

    hub = {"p50_us": rt.get("p50_us", math.nan) - react.get("p50_us", math.nan),
           "mean_us": rt.get("mean_us", math.nan) - react.get("mean_us", math.nan)}
    return (f"cycle p50/mean {pm(cyc)} us: round trip {pm(rt)} = ECU (frame in -> command out, app step "
            f"{pm(e.get('app_step', {}))}) {pm(react)} + hub and sockets {pm(hub)}; plant integrate "
            f"{pm(p.get('integrate_and_next_frames', {}))} (overlapped), send {pm(p.get('send', {}))}, "
            f"end_cycle {pm(p.get('end_cycle', {}))} (on one CPU a send also runs the receivers it wakes)")


def load_run_files(out_dir: Path) -> tuple[dict | None, dict | None, dict | None, Any]:
    """``(plant, ecu, logger, trace)`` of a run folder: the stats files (None where missing)
    and ``trace.npz`` as a :class:`plant.app.trace_file.TraceFile` (read lazily, in blocks),
    or ``{}`` without one."""
    from tools.sil.trace_view import open_trace

    plant = _read_json(out_dir / "plant.json")
    ecu = _read_json(out_dir / "ecu.json")
    logger = _read_json(out_dir / "logger.json")
    return plant, ecu, logger, open_trace(out_dir / "trace.npz")


# --------------------------------------------------------------------------- level tracking
@functools.lru_cache(maxsize=2)
def _run_log_cached(path: str, mtime_ns: int, size: int, mode: str, cycle_s: float):
    from tools.verdicts.integrity import read_run_log

    return read_run_log(path, mode=mode, cycle_s=cycle_s)


def cached_run_log(path: str | Path, *, mode: str = "lockstep", cycle_s: float = 0.002):
    """``(log, commands)`` of the bus log ``path`` (:func:`tools.verdicts.integrity.read_run_log`:
    the tracking's messages whole, the commands check streamed), read once per version of
    the file: the run's verdict, tracking and plots share one pass."""
    p = Path(path).resolve()  # the logger's name for it and the run's may differ
    st = p.stat()
    return _run_log_cached(str(p), st.st_mtime_ns, st.st_size, mode, float(cycle_s))


def tracking_summary(logger: dict | None, mode: str = "lockstep") -> dict:
    """summary.json's ``tracking``: the road-level verdict computed from the run's bus log.

    The ECU's ECU_Status frames against the plant's PLANT_Truth frames, by distance
    (:mod:`tools.verdicts.tracking`): share of the distance on the right confirmed level,
    the delay of each change, false switches, unknown and failsafe shares, and the
    settled-window accuracy (windows whose whole road was one level). The log is the file
    the logger wrote (``logger.json``'s ``file``); without it the section says why.
    """
    from tools.logs.reader import LogReadError
    from tools.verdicts.tracking import bus_track, settled_windows

    path = (logger or {}).get("file")
    if not path:
        return {"source": None, "error": "no bus log (the logger wrote no stats file)"}
    try:
        log, _ = cached_run_log(path, mode=mode)
    except (OSError, LogReadError) as exc:
        return {"source": None, "bus_log": None, "error": f"bus log unreadable: {exc}"}
    bt = bus_track(log)
    if bt.distance_m.size == 0:
        return {"source": "bus_log", "bus_log": str(path), "error": "no valid PLANT_Truth frames in the bus log"}
    out = {"source": "bus_log", "bus_log": str(path), "frames_left_out": bt.skipped}
    out.update(bt.tracking().as_dict())
    out["settled_windows"] = settled_windows(log).as_dict()
    return out


def tracking_report_lines(summary: dict) -> list[str]:
    """The report's road-level lines (from summary['tracking']; nothing it did not read)."""
    tr = summary.get("tracking") or {}
    if tr.get("error") or "correct_share" not in tr:
        return [f"  road level: not scored ({tr.get('error', 'no tracking section')})"]

    def pct(x) -> str:
        return "n/a" if x is None else f"{100 * x:.1f} %"

    ch = tr.get("changes", [])
    delays = ", ".join(f"{c['from']}->{c['to']} {c['delay_m'] if c['delay_m'] == 'never' else f'%.0f m' % c['delay_m']}"
                       for c in ch) or "none"
    med = tr.get("median_change_delay_m")
    med_s = "-" if med is None else (med if isinstance(med, str) else f"{med:.0f} m")
    fpk = tr.get("false_switches_per_km")
    lines = [f"  road level (from bus.log): right over {pct(tr['correct_share'])} of {tr['distance_m']:.0f} m; "
             f"unknown {pct(tr['unknown_share'])}, failsafe {pct(tr['failsafe_share'])}",
             f"  level changes: {delays} (median {med_s}); false switches {tr['false_switches']} "
             f"({'n/a' if fpk is None else f'{fpk:.1f}'}/km)"]
    sw = tr.get("settled_windows") or {}
    if sw.get("windows"):
        lines.append(f"  settled windows (whole {sw['window_m']:.0f} m window on one level): "
                     f"{pct(sw['accuracy'])} of {sw['settled']} correct ({sw['windows']} estimates)")
    left = {k: v for k, v in (tr.get("frames_left_out") or {}).items() if v}
    if left:
        lines.append(f"  frames left out of the scoring (wrong length or CRC): {left}")
    return lines


def plot_level_tracking(path: Path, bus_log: str | Path, mode: str = "lockstep") -> str | None:
    """levels.png from the bus log: true and confirmed level by distance, the unknown and
    failsafe spans shaded, the speed on a second axis. None when the log cannot be read."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.logs.reader import LogReadError
    from tools.verdicts.tracking import bus_track

    try:
        bt = bus_track(cached_run_log(bus_log, mode=mode)[0])
    except (OSError, LogReadError):
        return None
    if bt.distance_m.size == 0:
        return None
    tr = bt.tracking()
    d = bt.distance_m
    fig, ax = plt.subplots(figsize=(10, 3.6))
    true = np.where(bt.true_level <= 7, bt.true_level, np.nan).astype(float)
    est = np.where(bt.estimated_level <= 7, bt.estimated_level, np.nan).astype(float)
    ax.step(d, true, where="post", color="k", lw=1.6, label="true level (PLANT_Truth)")
    ax.step(d, est, where="post", color="tab:red", lw=1.2, label="ECU confirmed level (ECU_Status)")
    for mask, colour, label in ((bt.estimated_level > 7, "0.6", "level unknown"),
                                (bt.failsafe, "tab:orange", "failsafe")):
        for k, (a, b) in enumerate(_spans(d, mask, bt.end_m)):
            ax.axvspan(a, b, color=colour, alpha=0.25, lw=0, label=label if k == 0 else None)
    for c in tr.changes:
        if c.detected:
            ax.annotate("", xy=(c.at_m + c.delay_m, c.to_level), xytext=(c.at_m, c.to_level),
                        arrowprops=dict(arrowstyle="->", color="tab:blue", lw=0.8))
            ax.text(c.at_m + 0.5 * c.delay_m, c.to_level + 0.15, f"{c.delay_m:.0f} m", fontsize=7,
                    color="tab:blue", ha="center")
    ax.set_yticks(range(8), list(LEVEL_LETTERS))
    ax.set_ylim(-0.5, 7.5)
    ax.set_xlabel("distance [m] (PLANT_Truth.Distance)")
    ax.set_ylabel("ISO 8608 level")
    med = tr.median_delay_m
    ax.set_title(f"road level: right over {100 * tr.correct_share:.1f} % of {tr.distance_m:.0f} m; median change "
                 f"delay {'-' if math.isnan(med) else ('never' if math.isinf(med) else f'{med:.0f} m')}; "
                 f"{tr.false_switches_per_km:.1f} false switches/km", fontsize=9)
    sp = ax.twinx()
    sp.plot(d, bt.speed_mps * 3.6, color="tab:green", lw=0.8, alpha=0.7, label="speed")
    sp.set_ylabel("speed [km/h]", color="tab:green")
    sp.set_ylim(0, max(10.0, float(np.nanmax(bt.speed_mps * 3.6)) * 1.15) if np.any(np.isfinite(bt.speed_mps)) else 10)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = sp.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _spans(d: np.ndarray, mask: np.ndarray, end_m: float) -> list[tuple[float, float]]:
    """(start, end) distances of the runs where ``mask`` holds (each sample holds to the next)."""
    out = []
    idx = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    ends = np.append(d[1:], max(end_m, float(d[-1])))
    for a, b in zip(idx[::2], idx[1::2]):
        out.append((float(d[a]), float(ends[b - 1])))
    return out


def _plot_levels_from_stats(path: Path, plt, trace, app, summary: dict, status: list | None) -> str:
    """The level timeline from the nodes' stats (when the bus log cannot be read)."""
    from tools.sil.trace_view import has, length, values_at

    fig, ax = plt.subplots(figsize=(9, 3.2))
    n = length(trace) if has(trace, "t_s", "x_m") else 0
    if n:
        every = np.arange(0, n, max(25, -(-n // 40_000)))  # every 25th cycle, at most 40 000 points
        t, x = values_at(trace, "t_s", every), values_at(trace, "x_m", every)
        true_lv = np.array([app.level_at(float(xx)) for xx in x])
        ax.step(t, true_lv, where="post", color="k", lw=1.5, label="true (under the front axle)")
    status = status or []
    if status:
        ts = [s[0] for s in status]
        lv = [s[1] if s[1] != UNKNOWN else np.nan for s in status]
        ax.step(ts, lv, where="post", color="tab:red", lw=1.2, label="ECU confirmed level (plant's copy)")
    ax.set_yticks(range(8), list(LEVEL_LETTERS))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ISO 8608 level")
    ax.set_title("road level (bus log unreadable: from the plant's stats)")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def run_result(summary: dict) -> dict[str, Any]:
    """The run's result: exit code, state and every reason (see the module doc).

    Reads ``complete``, ``interrupted``, ``processes``, ``faults.process_events`` and
    ``integrity`` (:func:`tools.verdicts.integrity.check_run`) of the summary.
    """
    process: list[str] = []
    died = set()
    for ev in (summary.get("faults") or {}).get("process_events") or []:
        died.add(ev["process"])
        process.append(f"the {ev['process']} exited with code {ev['returncode']} during the run "
                       f"({ev.get('last_output') or 'no output'})")
    for name, info in (summary.get("processes") or {}).items():
        rc = info.get("returncode")
        if name not in died and rc is not None and rc not in CLEAN_EXIT_CODES and not summary.get("interrupted"):
            process.append(f"the {name} did not stop cleanly (exit code {rc})")
    if not summary.get("complete") and not summary.get("interrupted"):
        process.append(f"the plant did not reach the scenario's end ({summary.get('sim_time_s', 0):.3f} s "
                       "simulated)")
    integrity = summary.get("integrity") or {}
    checks = list(integrity.get("failures") or [])
    if summary.get("interrupted"):
        code, state = EXIT_INTERRUPTED, "INTERRUPTED"
    elif process:
        code, state = EXIT_PROCESS_FAILED, "FAILED"
    elif checks:
        code, state = EXIT_CHECK_FAILED, "FAILED"
    else:
        code, state = EXIT_OK, "OK"
    return {"exit_code": code, "state": state, "reasons": process + checks}


def integrity_lines(summary: dict) -> list[str]:
    """The report's lines on what the bus log shows (lost frames, commands per cycle) and the result.

    Every count is one that was read: a missing stats file makes its counts "unknown".
    """
    out: list[str] = []
    integ = summary.get("integrity")
    if integ:
        log = integ["log"]
        if not log["readable"]:
            out.append(f"  bus log: unreadable ({log['error']})")
        else:
            fr, cm, nodes = integ["frames"], integ["commands"], integ["nodes"]
            sent = sum(r["sent"] for r in fr["by_message"].values() if r["sent"] is not None)
            if fr["missing_total"] is None:
                lost = (f"lost unknown ({', '.join(f'{n}.json' for n in nodes['stats_files_missing'])} "
                        f"missing; {fr['missing_known']} of the {sent} frames known to be sent)")
            else:
                lost = f"lost {fr['missing_total']} of {sent} sent"
            out.append(f"  from bus.log: {log['frames']} frames, {lost}, {fr['extra_total']} from other senders; "
                       f"{cm['plant_cycles']} plant cycles: {cm['answered_in_time']} answered in time, "
                       f"{cm['missing']} missing, {cm['late']} late"
                       + (f"; {cm['axle_frames_invalid']} axle frames invalid" if cm.get("axle_frames_invalid")
                          else "")
                       + (f"; {cm['axle_frames_refused']} valid axle frames no plant cycle took"
                          if cm.get("axle_frames_refused") else ""))

            def known(v) -> str:
                return "unknown" if v is None else str(v)

            out.append(f"  the nodes' own counts: plant deadline misses {known(nodes['plant_deadline_misses'])}, "
                       f"ECU steps {known(nodes['ecu_steps'])}, logger received {known(nodes['logger_received'])}"
                       f" and wrote {known(nodes['logger_written'])}")
    res = summary.get("result")
    if res:
        out.append(f"  result: {res['state']} (exit {res['exit_code']})"
                   + ("".join(f"\n    - {r}" for r in res["reasons"])))
    return out
