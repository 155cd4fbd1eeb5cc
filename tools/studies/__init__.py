"""The paper's studies: front-ends behind ``cdc-sil study NAME`` and their computations.

Each study named in :mod:`tools.commands.study` is a module here with ``HELP``,
``add_arguments`` and ``run``; ``comfort`` (Tables 3 and 4, Figure 8), ``accuracy_core``,
``pipeline``, ``robustness`` and ``sweep`` (cases over worker processes) compute.
"""
