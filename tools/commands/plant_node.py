"""``cdc-sil plant``: the plant node's own command (:mod:`plant.__main__`, also ``python -m plant``)."""

from plant.__main__ import DESCRIPTION, HELP, add_arguments, load_scenario_from_args, run

__all__ = ["HELP", "DESCRIPTION", "add_arguments", "run", "load_scenario_from_args"]
