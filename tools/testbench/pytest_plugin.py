"""pytest plugin of the SIL test bench (entry point ``pytest11``: ``cdc_sil``).

Fixtures:

- ``sil_run``: a function ``sil_run(scenario) -> SilResult`` that runs a test scenario (a
  file path, a library name such as ``"dtc_crc_confirmed"``, or a dict shaped like the TOML
  file) as ``cdc-sil test`` does, in a folder under the test's ``tmp_path``;
- ``sil_library``: the library's default set (paths), for ``pytest.mark.parametrize``.

A :class:`SilResult` has the run's ``summary`` (summary.json), its ``verdicts``, ``passed``,
the run folder ``out``, and every decoded signal of the bus log as numpy arrays against
simulated time and distance: ``result.signal("ECU_Status", "RoadLevel")`` ->
:class:`SignalTrace` (``t_s``, ``x_m``, ``values``), ``result.signals`` for all of them.

The plugin is loaded in every pytest session of an environment with cdc-sil installed; it
imports nothing heavy until a fixture is used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest


@dataclass(frozen=True)
class SignalTrace:
    """One DBC signal on the bus log: its valid frames' physical values at simulated time and distance."""

    t_s: Any
    x_m: Any
    values: Any


@dataclass
class SilResult:
    """A test scenario's run: summary, verdicts and the decoded bus log (see the module doc)."""

    out: Path
    summary: dict
    verdicts: list[dict]
    passed: bool
    error: str | None = None
    _signals: dict | None = field(default=None, repr=False)

    @property
    def failed(self) -> list[dict]:
        return [v for v in self.verdicts if not v["passed"]]

    @property
    def signals(self) -> dict[str, SignalTrace]:
        """``"MESSAGE.SIGNAL"`` -> :class:`SignalTrace` for every signal of every message in the log."""
        if self._signals is None:
            from tools.logs.table import read_bus_log
            from tools.verdicts.verdict import RunClock

            log = read_bus_log(self.out / "bus.log")
            clock = RunClock(log)
            out = {}
            for name, rows in log.messages.items():
                if not len(rows):
                    continue
                ok = rows.valid
                t = rows.t_s[ok]
                sim, x = clock.sim_s(t), clock.x_m(t)
                for sig in rows.signal_names:
                    out[f"{name}.{sig}"] = SignalTrace(t_s=sim, x_m=x, values=rows[sig][ok])
            self._signals = out
        return self._signals

    def signal(self, message: str, signal: str) -> SignalTrace:
        try:
            return self.signals[f"{message}.{signal}"]
        except KeyError:
            raise KeyError(f"no frames of {message}.{signal} in {self.out / 'bus.log'}") from None


def run_scenario(scenario, out: str | Path, *, processes: bool = False) -> SilResult:
    """Run a test scenario (path, library name or dict) in ``out``: its :class:`SilResult`
    (in one process where it can, as ``cdc-sil test``; as processes with ``processes``)."""
    import json

    from tools.testbench.library import resolve_paths
    from tools.testbench.runner import run_test
    from tools.testbench.spec import spec_from_mapping

    if isinstance(scenario, dict):
        spec = spec_from_mapping(scenario, base_dir=Path.cwd(), source="<dict>")
    else:
        spec = str(resolve_paths([str(scenario)])[0])
    r = run_test(spec, out, processes=processes)
    try:
        summary = json.loads((Path(r.out) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = {}
    return SilResult(out=Path(r.out), summary=summary, verdicts=r.verdicts, passed=r.passed, error=r.error)


@pytest.fixture
def sil_run(tmp_path):
    """``sil_run(scenario, processes=False) -> SilResult``: run a test scenario (file, library name
    or dict); ``processes=True`` takes the processes' path even where one process would do."""
    count = [0]

    def run(scenario, processes: bool = False) -> SilResult:
        count[0] += 1
        return run_scenario(scenario, tmp_path / f"sil-{count[0]}", processes=processes)

    return run


@pytest.fixture
def sil_library():
    """The scenario library's default set (paths)."""
    from tools.testbench.library import default_set

    return default_set()
