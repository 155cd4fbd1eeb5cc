"""The SIL test bench: scenario files with expectations and fault schedules, judged from the bus log.

- :mod:`tools.testbench.spec`: a test scenario file split into the plant's scenario (given to
  :mod:`plant.scenario.loader` unchanged) and the test parts, ``[expect]``,
  ``[[expect.signal]]`` and ``[[fault]]``, each checked here;
- :mod:`tools.testbench.expectations`, :mod:`tools.testbench.faults`: those parts' keys;
- :mod:`tools.testbench.runner`: one test scenario run and judged (verdicts from
  :mod:`tools.verdicts.checks`);
- :mod:`tools.testbench.junit`: the JUnit XML report.

The keys are documented in ``docs/testbench.md``.
"""
