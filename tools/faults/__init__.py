"""Faults injected into a SIL run and what the ECU and the plant made of them (``cdc-sil fuzz``).

``inject`` holds the fault episodes and the frames each one puts on the bus; ``injector``
is the process that sends them in step with the plant (``python -m tools.faults.injector``);
``fuzz_report`` checks a fuzz run from its files; ``process_faults`` kills and restarts
the run's processes and measures detection and recovery.
"""
