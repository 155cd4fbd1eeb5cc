"""``cdc-sil bench ecu``: wall time of the ECU's control step and classifier window in Python.

Measures, on this machine:

- the app's :meth:`ecu.app.EcuApp.step` with a full cycle of frames (PLANT_AccelAxle,
  PLANT_AccelBody, and PLANT_VehicleSpeed every 10th cycle), returning the command (and the
  status frames every 100 ms), with the integer classifier in the loop;
- the same with a diagnostic tester polling: can-isotp's protocol logic sends a
  ReadDataByIdentifier of three live DIDs (a segmented response) every ``--poll-ms`` and
  answers the ECU's first frames with flow control; the row shows what the diagnostic port
  adds to a step (the command is computed before it, see ``ecu.app``);
- the controller core alone (:class:`ecu.controller.HybridControllerQ.step`);
- the classifier: the cycles that complete a hop (a window evaluation) and the others;
- the frame path of every cycle: the raw codec (``encode_raw``, ``decode_raw``,
  ``RawCodec.decode``, slowest message) and the E2E ``protect`` and ``E2EReceiver.check``
  per call (wall clock, the best of 5 repeats of ``--calls`` calls: the floor, not the mean);

and prints the operation counts of ``cdc-sil budget``. A control step must take well under
the 2 ms cycle, a window well under its hop.

Each call is timed with the thread's CPU clock (``time.thread_time``): on a shared machine
the wall clock of a single call includes preemption by other processes (milliseconds), which
says nothing about the step. The wall-clock mean over the whole run is printed as well.
The classifier uses the packaged transfer tables when there are any; otherwise flat tables
(H = 1) built for the default classifier configuration, which cost the same work per window
(the timing does not depend on the table values).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
import time

#: calls at the start of each timed loop left out of the statistics
WARMUP = 10
HELP = "CPU time per ECU control step and per classifier window, plus the budget's op counts"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycles", type=int, default=6000, help="control cycles to time (default 6000 = 12 s)")
    parser.add_argument("--speed-kmh", type=float, default=50.0, help="vehicle speed of the frames (default 50)")
    parser.add_argument("--calls", type=int, default=20_000,
                        help="calls per repeat of the frame-path timings (default 20000)")
    parser.add_argument("--poll-ms", type=float, default=20.0,
                        help="tester polling period of the diagnostic row (default 20 ms)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def _tables(config):
    """(tables, description): the packaged tables, or flat ones for the default classifier."""
    import numpy as np

    from ecu.classifier.calib import assemble_tables
    from ecu.classifier.config import band_plan, default_config
    from ecu.errors import CalibrationError
    from ecu.classifier.tables import load_transfer_tables

    sensors = ("axle", "body") if config.classifier_sensor == "fused" else (config.classifier_sensor,)
    try:
        t = load_transfer_tables()
        if all(s in t.sensors for s in sensors):
            return t, "packaged transfer tables"
    except CalibrationError:
        pass
    cfgs = {s: default_config(s) for s in sensors}
    h = {(s, b.index, lvl): np.zeros(b.bin_hi - b.bin_lo + 1)
         for s, ccfg in cfgs.items() for b in band_plan(ccfg) for lvl in range(8)}
    return assemble_tables(cfgs, h, {}, {"note": "flat tables for benchmarking"}), \
        "flat tables (no packaged calibration found)"


def _frames(n: int, speed_kmh: float, seed: int = 3):
    """n cycles of protected input frames with plant-like accelerations."""
    import numpy as np

    import dbc
    from dbc.codec import RawCodec
    from dbc.e2e import DATA_IDS, next_counter, protect
    from dbc.frame import Frame
    from dbc.signals import signal_spec

    from ecu.velocity_q31 import ACC_AXLE, ACC_BODY

    codec = RawCodec()
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.002
    # raw integers: axle Q9.6, body Q5.10 (the DBC factors)
    ax = np.clip(np.round((rng.standard_normal((n, 2)) * 2 + 4 * np.sin(2 * math.pi * 11 * t)[:, None])
                          * (1 << ACC_AXLE.frac_bits)), -32767, 32767).astype(int)
    bd = np.clip(np.round((rng.standard_normal((n, 3)) * 0.2 + 0.5 * np.sin(2 * math.pi * 1.2 * t)[:, None])
                          * (1 << ACC_BODY.frac_bits)), -32767, 32767).astype(int)
    ctr = {dbc.MSG_ACCEL_AXLE: 0, dbc.MSG_ACCEL_BODY: 0, dbc.MSG_VEHICLE_SPEED: 0}
    speed_raw = signal_spec(dbc.MSG_VEHICLE_SPEED, "VehicleSpeed").to_raw(speed_kmh / 3.6)

    def frame(name, values):
        c = codec[name]
        buf = bytearray(c.encode(**values))
        protect(DATA_IDS[name], buf, ctr[name])
        ctr[name] = next_counter(ctr[name])
        return Frame(c.frame_id, bytes(buf))

    out = []
    for k in range(n):
        fr = []
        if k % 10 == 0:
            fr.append(frame(dbc.MSG_VEHICLE_SPEED, {"VehicleSpeed": speed_raw}))
        fr.append(frame(dbc.MSG_ACCEL_BODY, {"AccBodyFront": int(bd[k, 0]), "AccBodyRear": int(bd[k, 1]),
                                             "AccBodyCoM": int(bd[k, 2])}))
        fr.append(frame(dbc.MSG_ACCEL_AXLE, {"CycleCounter": k & 0xFFFF, "AccAxleFront": int(ax[k, 0]),
                                             "AccAxleRear": int(ax[k, 1])}))
        out.append(fr)
    return out, ax, bd, speed_raw


def _tester_times(cfg, tables, frames, poll_cycles: int, clock) -> tuple[list[float], int]:
    """CPU time per app step with a can-isotp tester polling; and the responses it received."""
    import isotp

    import dbc
    from dbc.frame import Frame
    from ecu.app import EcuApp

    req, resp = dbc.DIAG_IDS[dbc.MSG_DIAG_REQ_PHYS], dbc.DIAG_IDS[dbc.MSG_DIAG_RESP]
    inbox: list = []
    outbox: list[Frame] = []
    tl = isotp.TransportLayerLogic(
        rxfn=lambda timeout: inbox.pop(0) if inbox else None,
        txfn=lambda m: outbox.append(Frame(m.arbitration_id, bytes(m.data))),
        address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=req, rxid=resp),
        params={"tx_padding": 0xCC, "tx_data_min_length": 8, "blocking_send": False})
    app = EcuApp(cfg, tables)
    times, answers = [], 0
    # a single frame (the tester's own STmin pacing runs on wall time, the ECU's on t_ns)
    request = bytes.fromhex("22" "0101" "0104" "0105")
    for k, fr in enumerate(frames):
        if k % poll_cycles == 0 and not tl.transmitting():
            tl.send(request)
        tl.process()
        step_in = fr + outbox
        outbox.clear()
        t0 = clock()
        out = app.step(k * cfg.cycle_ns, step_in)
        times.append(clock() - t0)
        for f in out:
            if f.can_id == resp:
                inbox.append(isotp.CanMessage(arbitration_id=resp, data=f.data))
        tl.process()
        while tl.available():
            tl.recv()
            answers += 1
    return times, answers


def _stats_us(xs) -> dict[str, float]:
    import numpy as np

    a = np.asarray(xs) * 1e6
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "mean_us": round(float(a.mean()), 1), "p50_us": round(float(np.median(a)), 1),
            "p99_us": round(float(np.percentile(a, 99)), 1), "max_us": round(float(a.max()), 1)}


def _frame_path_us(n: int = 20_000) -> dict[str, float]:
    """Per-call cost [us] of the raw codec and E2E calls every cycle makes (best of 5 repeats)."""
    import timeit

    import dbc
    from dbc.codec import RawCodec
    from dbc.e2e import E2EReceiver, next_counter, protect, protected

    def best_us(fn) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    fast = RawCodec()
    worst = {"encode_raw": 0.0, "decode_raw": 0.0, "raw_codec_decode": 0.0}
    for m in dbc.load_database().messages:
        c = fast[m.name]
        values = tuple(lim.raw_max for lim in c.limits)
        data = c.encode_raw(values)
        for key, fn in (("encode_raw", lambda: c.encode_raw(values)), ("decode_raw", lambda: c.decode_raw(data)),
                        ("raw_codec_decode", lambda: fast.decode(c.frame_id, data))):
            worst[key] = max(worst[key], best_us(fn))
    buf = bytearray(8)
    cycle_ns = 2_000_000
    frames, ctr = [], 0
    for _ in range(15):
        frames.append(protected(0x110, bytes(8), ctr))
        ctr = next_counter(ctr)
    rx = E2EReceiver(0x110, 8, cycle_ns)
    clock = iter(range(cycle_ns, 10**18, cycle_ns))

    def check():
        t = next(clock)
        return rx.check(t, frames[(t // cycle_ns) % 15])

    out = {k: round(v, 2) for k, v in worst.items()}
    out["e2e_protect"] = round(best_us(lambda: protect(0x110, buf, 3)), 2)
    out["e2e_check"] = round(best_us(check), 2)
    return out


def run(args: argparse.Namespace) -> int:
    from ecu.app import EcuApp, build_classifier
    from ecu.config import EcuConfig
    from ecu.controller import HybridControllerQ, SensorSampleQ
    from tools.commands.budget import compute_budget
    from tools.errors import UsageError

    if args.cycles < 100:
        raise UsageError(f"--cycles must be >= 100, got {args.cycles}")
    if args.calls < 1:
        raise UsageError(f"--calls must be >= 1, got {args.calls}")
    if not 0 < args.speed_kmh <= 250:
        raise UsageError(f"--speed-kmh must be in (0, 250], got {args.speed_kmh}")
    if not args.poll_ms >= 2:
        raise UsageError(f"--poll-ms must be >= 2 (one control cycle), got {args.poll_ms}")
    cfg = EcuConfig()
    tables, tables_desc = _tables(cfg)
    frames, ax, bd, speed_raw = _frames(args.cycles, args.speed_kmh)
    print(f"bench ecu: {args.cycles} cycles at {args.speed_kmh:g} km/h, {tables_desc}", file=sys.stderr)

    # 1. the app with a full cycle of frames. The garbage collector is off while timing: its
    # pauses are Python's, not the ECU's (a C port allocates nothing per cycle).
    app = EcuApp(cfg, tables)
    clock = time.thread_time
    wall0 = time.perf_counter()
    gc.collect()
    gc.disable()
    app_t = []
    for k, fr in enumerate(frames):
        t0 = clock()
        app.step(k * cfg.cycle_ns, fr)
        app_t.append(clock() - t0)
    internal = app.faults["internal"]
    app_wall_mean_us = (time.perf_counter() - wall0) / args.cycles * 1e6

    # 1b. the same with a diagnostic tester polling
    poll_cycles = max(1, int(round(args.poll_ms * 1e6 / cfg.cycle_ns)))
    tester_t, answers = _tester_times(cfg, tables, frames, poll_cycles, clock)

    # 2. the controller core
    ctrl = HybridControllerQ(cfg)
    ctrl_t = []
    for k in range(args.cycles):
        s = SensorSampleQ(int(ax[k, 0]), int(ax[k, 1]), int(bd[k, 0]), int(bd[k, 1]))
        t0 = clock()
        ctrl.step(k * cfg.cycle_ns, s, 2)
        ctrl_t.append(clock() - t0)

    # 3. the classifier: hop-completing calls vs the others
    clf = build_classifier(cfg, tables)
    hop_t, other_t = [], []
    for k in range(args.cycles):
        acc = int(ax[k, 0]) if cfg.classifier_sensor == "axle" else int(bd[k, 2])
        t0 = clock()
        if cfg.classifier_sensor == "fused":
            out = clf.push_samples(int(ax[k, 0]), int(bd[k, 2]), speed_raw)
        else:
            out = clf.push_sample(acc, speed_raw)
        dt = clock() - t0
        (hop_t if out is not None and out.valid else other_t).append(dt)
    gc.enable()
    frame_path = _frame_path_us(args.calls)

    b = compute_budget(cfg)
    cycle_us = cfg.cycle_ns / 1000
    hop_cycles = b.classifier_ops["hop_cycles_at_50kmh"]
    res = {
        "cycles": args.cycles, "speed_kmh": args.speed_kmh, "tables": tables_desc,
        # the first calls pay for lazy imports and first-use setup: warm-up, not counted
        "app_step_full_cycle": _stats_us(app_t[WARMUP:]), "controller_step": _stats_us(ctrl_t[WARMUP:]),
        "app_step_tester_polling": _stats_us(tester_t[WARMUP:]), "tester_poll_ms": args.poll_ms,
        "tester_responses": answers,
        "classifier_window": _stats_us(hop_t), "classifier_other_cycles": _stats_us(other_t),
        "cycle_us": cycle_us, "hop_us_at_50kmh": hop_cycles * cycle_us,
        "frame_path_us": frame_path, "app_internal_faults": internal, "app_step_wall_mean_us": round(app_wall_mean_us, 1),
        "ops": {"control_cycle_mean": b.control_ops["mean"], "control_cycle_max": b.control_ops["max"],
                "app_per_cycle": b.app_ops_per_cycle, "classifier_per_hop": b.classifier_ops["per_hop"],
                "classifier_per_window": b.classifier_ops["per_window_at_50kmh"]},
    }
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    a, c, w, o = res["app_step_full_cycle"], res["controller_step"], res["classifier_window"], res["classifier_other_cycles"]
    print(f"app step, full cycle of frames: mean {a['mean_us']} us, p50 {a['p50_us']} us, p99 {a['p99_us']} us, max {a['max_us']} us "
          f"CPU ({a['mean_us'] / cycle_us * 100:.1f} % of the {cycle_us:.0f} us cycle; wall mean "
          f"{res['app_step_wall_mean_us']} us)")
    d = res["app_step_tester_polling"]
    print(f"app step, tester polling:       mean {d['mean_us']} us, p50 {d['p50_us']} us, p99 {d['p99_us']} us, "
          f"max {d['max_us']} us CPU (ReadDataByIdentifier of 3 DIDs every {args.poll_ms:g} ms, "
          f"{answers} responses)")
    print(f"controller step alone:          mean {c['mean_us']} us, p50 {c['p50_us']} us, p99 {c['p99_us']} us, max {c['max_us']} us")
    if w.get("n"):
        print(f"classifier window (hop call):   mean {w['mean_us']} us, max {w['max_us']} us over {w['n']} windows "
              f"(hop {res['hop_us_at_50kmh'] / 1000:.0f} ms at 50 km/h)")
    else:
        print("classifier window: no window completed; raise --cycles")
    print(f"classifier other cycles:        mean {o['mean_us']} us, p99 {o['p99_us']} us")
    fp = res["frame_path_us"]
    print(f"frame path per call (best of 5): encode_raw {fp['encode_raw']} us, decode_raw {fp['decode_raw']} us, "
          f"RawCodec.decode {fp['raw_codec_decode']} us (slowest message); E2E protect {fp['e2e_protect']} us, "
          f"check {fp['e2e_check']} us")
    ops = res["ops"]
    print(f"ops (cdc-sil budget): control cycle mean {ops['control_cycle_mean']} / max {ops['control_cycle_max']}, "
          f"app {ops['app_per_cycle']}, classifier per hop {ops['classifier_per_hop']}, "
          f"per window {ops['classifier_per_window']}")
    if internal:
        print(f"WARNING: {internal} internal faults in the app", file=sys.stderr)
    return 0
