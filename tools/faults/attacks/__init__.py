"""Attacks on a running SIL system, each a function that plays one and returns what it measured.

Every attack takes an output directory (``out``, a new temporary one if None) and keyword
options with defaults, plays its attack against real processes on 127.0.0.1 (bounded in time
and count, every process and socket it starts stopped before it returns) and returns a dict
of figures: ``attack`` (its name), ``ok`` (the defence held) and the measured numbers.
:data:`ATTACKS` lists them for ``cdc-sil fuzz --attacks``.

- :mod:`tools.faults.attacks.hub`: attacks on the SIL hub (silent and idle connections,
  replies never read, garbage, floods).
"""

from __future__ import annotations

from typing import Any, Callable

from tools.faults.attacks import hub

#: every attack, in the order a report lists them
ATTACKS: list[Callable[..., dict[str, Any]]] = [*hub.HUB_ATTACKS]

__all__ = ["ATTACKS"]
