"""Plant and ECU apps in lockstep without a bus: the frames of a closed-loop run, in bus order."""

from __future__ import annotations


def lockstep_closed_loop(scenario: dict, frame_faults=()):
    """Run ``scenario`` (a mapping shaped like the TOML file) to its end, with the plant's
    transmitter faults ``frame_faults`` (:class:`plant.app.frame_faults.FrameFault`).

    Returns ``(frames, app, driver)``: ``(cycle, Frame)`` in bus order (the plant's frames of
    a cycle, then the ECU's answers), the ECU app and its lockstep driver.
    """
    from ecu.app import EcuApp
    from ecu.classifier.tables import load_transfer_tables
    from ecu.config import EcuConfig
    from ecu.drive import LockstepDriver
    from plant.app import PlantApp
    from plant.scenario import scenario_from_mapping, vehicle_params_for

    sc = scenario_from_mapping(scenario)
    plant = PlantApp(sc, vehicle_params_for(sc), frame_faults=frame_faults)
    app = EcuApp(EcuConfig(), load_transfer_tables())
    driver = LockstepDriver(app)
    out = []
    while not plant.done:
        k = plant.cycle
        sent = plant.begin_cycle()
        plant.integrate()
        replies = []
        for f in sent:
            r = driver.push(f)
            if r:
                replies.extend(r)
        out += [(k, f) for f in sent + replies]
        plant.end_cycle(replies)
    return out, app, driver
