"""The SIL run's orchestration: child processes, the bus logger, the report.

``launcher`` and ``processes`` start and stop the run's child processes; ``logger`` is the
logging process (``python -m tools.sil.logger``); ``report`` turns a run's files into
``summary.json``, plots and the printed report. The bus options and progress lines the
nodes share with these live in the node runtime (:mod:`dbc.link.options`,
:mod:`dbc.link.progress`).
"""
