"""The SIL run's orchestration: bus options, child processes, the bus logger, progress, report.

``busopts`` gives every command python-can's bus options with the SIL hub as the default
bus; ``processes`` starts and stops the run's child processes; ``logger`` is the logging
process (``python -m tools.sil.logger``); ``progress`` prints progress lines; ``report``
turns a run's files into ``summary.json``, plots and the printed report.
"""
