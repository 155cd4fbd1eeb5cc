"""Verdicts on a run, computed from its bus log (the decoded frames), never from a node's own view.

One concept per module: :mod:`tools.verdicts.tracking` (road-level tracking by distance: the
ECU's ECU_Status against the plant's PLANT_Truth) and :mod:`tools.verdicts.integrity` (did
the run lose data or miss deadlines: frames sent against frames logged, plant cycles against
the commands that answered them, an ECU that never answered). Each reads the log through
:func:`tools.logs.table.read_bus_log` and reports the nodes' own counters beside its
figures, never instead of them.
"""
