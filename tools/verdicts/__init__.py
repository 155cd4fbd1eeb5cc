"""Verdicts on a run, computed from what was on the bus (the decoded log), never from a
node's own account of itself: level tracking (:mod:`tools.verdicts.tracking`) and run
integrity."""
