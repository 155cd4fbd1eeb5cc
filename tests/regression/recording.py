"""The regression recording: a lockstep SIL run made in-process, written as a candump -L log.

The plant app (:class:`plant.app.PlantApp`) and the ECU app (:class:`ecu.app.EcuApp` with the
shipped transfer tables and its default fused classifier, driven by
:class:`ecu.drive.LockstepDriver`, the node's rule) run in closed loop, cycle by cycle, as
the lockstep nodes do over the bus; every frame the ECU receives and every frame it sends is
logged in bus order with the cycle's simulated time from the scenario's log epoch, in the
exact candump -L format, as ``tools/sil/logger.py`` stamps and writes a lockstep run.

The road (120 km/h throughout) is 450 m of class C, long enough for the body classifier's
360 m window to fill and for the fused classifier to confirm C from both sensors, then
650 m of class E: the axle's 180 m window sees the change first (reading D while it holds
both roads) and the fused classifier confirms E from the axle alone (the two estimates too
far apart), then from both once the body window has caught up. On the E road at 120 km/h
the wheel accelerometer reaches its rails, a legal sample the classifier counts as clipped. After that a few bus faults are injected on the way to the ECU,
so the recording also pins the fault paths: corrupted CRCs (body and axle), a dropped
stretch of speed frames (speed timeout: both windows restart and the level is unknown), 60
lost plant cycles (axle and body; the plant misses commands), a wrong-length frame and an
unknown ID; the windows refill and E is confirmed again before the road ends.

The plant is the stop-free vehicle (``no_stops``, the model the transfer tables are calibrated
on): at 120 km/h the E road would put the default car on its bump and rebound stops, where the
classifier is out of its calibration (it reads D for a while), and the recording pins the
classifier and the fault paths, not the stops.

The recording is deterministic (fixed seed), so it is not stored: the test makes it again
(a few seconds) and keeps its SHA-256 in the golden summary, which tells a change of the
recording (plant, scenario, codec, fault injection) from a change of the ECU. Only the
goldens are stored: the status decisions in full, the fused classifier's output of every
hop, and the command decisions as one digest line per simulated second. Regenerate only on
purpose (``pytest tests/regression --update-goldens``) and review the diff.
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
NAME = "fused_33s"
GOLDEN_STATUS = DATA / f"{NAME}.golden-status.csv"
GOLDEN_COMMANDS = DATA / f"{NAME}.golden-commands.csv"
GOLDEN_OUTPUTS = DATA / f"{NAME}.golden-outputs.csv"
GOLDEN_SUMMARY = DATA / f"{NAME}.golden-summary.json"
CHANNEL = "cdc0"
CYCLE_S = 0.002
SPEED_KMH = 120.0
#: where the road changes from C to E [m]
CHANGE_M = 450.0

SCENARIO = {
    "seed": 11, "mode": "lockstep",
    "road": [{"level": "C", "length_m": CHANGE_M}, {"level": "E", "length_m": 650.0}],
    "speed": {"v_kmh": SPEED_KMH},
    "sensors": {"sigma_mps2": 0.05, "bias_mps2": 0.0},
    "plant": {"valve_tau_s": 0.012, "default_current_a": 0.95, "command_timeout_s": 0.1},
}
#: injected faults, by plant cycle: from 25.2 s (840 m), when both windows read the E road
CORRUPT_BODY_CYCLES = range(12600, 12604)
CORRUPT_AXLE_CYCLES = (12700,)
DROP_SPEED_CYCLES = range(12800, 13000)
LOST_PLANT_CYCLES = range(13100, 13160)
WRONG_LENGTH_CYCLE = 13300
UNKNOWN_ID_CYCLE = 13400
UNKNOWN_ID = 0x7AB
FIRST_FAULT_CYCLE = CORRUPT_BODY_CYCLES[0]
LAST_FAULT_CYCLE = UNKNOWN_ID_CYCLE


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


def ecu_app(kernels: str = "auto"):
    """The ECU app as shipped: default configuration (fused classifier), packaged tables;
    ``kernels`` as :class:`ecu.app.EcuApp` takes it."""
    from ecu.app import EcuApp
    from ecu.config import EcuConfig
    from ecu.classifier.tables import load_transfer_tables

    return EcuApp(EcuConfig(), load_transfer_tables(), kernels=kernels)


def record(path: Path, kernels: str = "auto") -> dict:
    """Run the closed loop and write the log to ``path`` (the ECU on ``kernels``); returns counts."""
    import can

    from ecu.drive import LockstepDriver
    from plant.app import PlantApp
    from plant.params import NO_STOPS
    from plant.scenario import scenario_from_mapping, vehicle_params_for
    from tools.logs.writers import CandumpWriter

    path.parent.mkdir(parents=True, exist_ok=True)
    sc = scenario_from_mapping(SCENARIO)
    plant = PlantApp(sc, vehicle_params_for(sc, base=NO_STOPS))
    driver = LockstepDriver(ecu_app(kernels))
    writer = CandumpWriter(path, channel=CHANNEL)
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
            t_s = sc.log_epoch_s + round(k * CYCLE_S, 6)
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


if __name__ == "__main__":  # pragma: no cover - manual look at a recording
    import sys

    print(record(Path(sys.argv[1] if len(sys.argv) > 1 else "fused_33s.log")))
