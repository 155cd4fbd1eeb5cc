"""``cdc-sil ecu``: the ECU node's own command (:mod:`ecu.__main__`, also ``python -m ecu``)."""

from ecu.__main__ import DESCRIPTION, HELP, add_arguments, build_app, run

__all__ = ["HELP", "DESCRIPTION", "add_arguments", "run", "build_app"]

