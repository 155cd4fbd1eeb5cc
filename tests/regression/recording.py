"""The regression recording: a lockstep SIL run made in-process, written as a candump -L log.

The plant app (:class:`plant.app.PlantApp`) and the ECU app (:class:`ecu.app.EcuApp`, driven by
:class:`ecu.drive.LockstepDriver`, the node's rule) run in closed loop, cycle by cycle, as the
lockstep nodes do over the bus; every frame the ECU receives and every frame it sends is
logged in bus order with the cycle's simulated time, as ``tools/sil/logger.py`` stamps a
lockstep run. On the way to the ECU a few bus faults are injected, so the recording also pins
the fault paths: corrupted CRCs (body and axle), a dropped stretch of speed frames (speed
timeout), a wrong-length frame, an unknown ID, and 60 lost plant cycles (axle and body),
during which the plant misses commands.

The classifier runs on flat transfer tables (log10 H = 0 everywhere, stored as
``data/flat_tables.json``): the packaged calibration is not there yet, and the recording pins
the ECU's arithmetic for given inputs, not the classification quality.

Regenerate only on purpose (``pytest tests/regression --update-goldens``).
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
LOG_PATH = DATA / "sil_lockstep_12s.log"
TABLES_PATH = DATA / "flat_tables.json"
GOLDEN_DECISIONS = DATA / "sil_lockstep_12s.golden-decisions.csv"
GOLDEN_SUMMARY = DATA / "sil_lockstep_12s.golden-summary.json"
CHANNEL = "cdc0"
CYCLE_S = 0.002

SCENARIO = {
    "seed": 11, "mode": "lockstep", "duration_s": 12.0,
    "road": [{"level": "C", "length_m": 200.0, "v_kmh": 120.0},
             {"level": "E", "length_m": 250.0, "v_kmh": 120.0}],
    "speed": {"ramp_mps2": 2.0},
    "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0},
    "plant": {"valve_tau_s": 0.012, "default_current_a": 0.95, "command_timeout_s": 0.1},
}
#: injected faults, by plant cycle
#: (the first 7 s are clean so the classifier's 180 m window fills and it reports levels)
CORRUPT_BODY_CYCLES = range(3600, 3604)
CORRUPT_AXLE_CYCLES = (3800,)
DROP_SPEED_CYCLES = range(4000, 4200)
LOST_PLANT_CYCLES = range(4500, 4560)
WRONG_LENGTH_CYCLE = 5000
UNKNOWN_ID_CYCLE = 5200
UNKNOWN_ID = 0x7AB


def flat_tables():
    """Transfer tables with log10 H = 0 for every band and level of both sensors (the default
    ECU classifier is the fused one, axle + body)."""
    import numpy as np

    from ecu.classifier.calib import assemble_tables
    from ecu.classifier.config import band_plan, default_config

    cfgs = {s: default_config(s) for s in ("axle", "body")}
    h = {(s, b.index, lvl): np.zeros(b.bin_hi - b.bin_lo + 1)
         for s, ccfg in cfgs.items() for b in band_plan(ccfg) for lvl in range(8)}
    return assemble_tables(cfgs, h, {}, {})


def _inject(k: int, frames: list):
    """The plant's frames of cycle ``k`` as the ECU receives them (faults applied)."""
    import dbc
    from dbc.frame import Frame

    axle_id, body_id = dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE], dbc.FRAME_IDS[dbc.MSG_ACCEL_BODY]
    speed_id = dbc.FRAME_IDS[dbc.MSG_VEHICLE_SPEED]
    out = []
    for f in frames:
        if k in LOST_PLANT_CYCLES and f.can_id in (axle_id, body_id):
            continue
        if k in DROP_SPEED_CYCLES and f.can_id == speed_id:
            continue
        if (k in CORRUPT_BODY_CYCLES and f.can_id == body_id) or (k in CORRUPT_AXLE_CYCLES and f.can_id == axle_id):
            f = Frame(f.can_id, bytes([f.data[0] ^ 0x5A]) + f.data[1:])
        if k == WRONG_LENGTH_CYCLE and f.can_id == body_id:
            f = Frame(f.can_id, f.data[:6])
        out.append(f)
    if k == UNKNOWN_ID_CYCLE:
        out.insert(0, Frame(UNKNOWN_ID, bytes(range(8))))
    return out


def record(path: Path = LOG_PATH, tables_path: Path = TABLES_PATH) -> dict:
    """Run the closed loop and write the log (and the flat tables file); returns counts."""
    import can

    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver
    from ecu.classifier.tables import save_transfer_tables
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    path.parent.mkdir(parents=True, exist_ok=True)
    tables = flat_tables()
    save_transfer_tables(tables, tables_path)
    sc = scenario_from_mapping(SCENARIO)
    plant = PlantApp(sc, vehicle_params_for(sc))
    driver = LockstepDriver(EcuApp(EcuConfig(), tables))
    writer = can.Logger(str(path))
    n_lines = 0

    def log(t_s: float, frames) -> None:
        nonlocal n_lines
        for f in frames:
            writer(can.Message(timestamp=t_s, arbitration_id=f.can_id, data=f.data,
                               is_extended_id=f.is_extended_id, channel=CHANNEL, is_rx=True))
            n_lines += 1

    try:
        while not plant.done:
            k = plant.cycle
            t_s = round(k * CYCLE_S, 6)
            sent = plant.begin_cycle()
            plant.integrate()
            to_ecu = _inject(k, sent)
            log(t_s, to_ecu)
            replies = []
            for f in to_ecu:
                out = driver.push(f)
                if out:
                    replies.extend(out)
            log(t_s, replies)
            plant.end_cycle(replies)
    finally:
        writer.stop()
    return {"lines": n_lines, "cycles": plant.n_cycles, "ecu_steps": driver.steps,
            "deadline_misses": plant.counters.deadline_misses}


if __name__ == "__main__":  # pragma: no cover - manual regeneration helper
    print(record())
