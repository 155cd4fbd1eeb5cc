"""``cdc-sil study table6``: the paper's Table 6 (classifier robustness, body centre-of-mass (P1) accelerometer)
reproduced through the ECU's fixed-point classifier, beside the paper's levels and errors.

18 cases (body mass/inertia 0/+15/+30 %, tyre stiffness 0/+-20/+-40 % with both signs run,
noise sigma 0.05/0.2 m/s^2), class C, 50 km/h, hybrid beta 0.8, transfer tables from the
nominal vehicle, several seeds per case; Markdown on stdout and in --out with CSV and PNG
(see :mod:`tools.studies.robustness_report`).
"""

from __future__ import annotations

import argparse

HELP = "Table 6: classifier robustness with the body sensor (18 cases x seeds), beside the paper"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.studies.robustness_report import add_arguments as add

    add(parser, "table6")


def run(args: argparse.Namespace) -> int:
    from tools.studies.robustness_report import run_table

    return run_table(args, "body")
