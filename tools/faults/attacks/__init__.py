"""Attacks on a running SIL system, each a function that plays one and returns what it measured.

Every attack takes an output directory (``out``) and keyword options with defaults, plays its
attack against real processes on 127.0.0.1 (bounded in time and count, every process and
socket it starts stopped before it returns) and returns a dict of figures: its verdict
(``ok`` or ``passed``: the defence held) and the measured numbers, computed from the run's
bus log where the attack is on the bus (:func:`tools.logs.table.read_bus_log`).
:data:`ATTACKS` lists them, in order, for ``cdc-sil fuzz --attacks``.

- :mod:`tools.faults.attacks.hub`: attacks on the SIL hub (silent and idle connections,
  replies never read, garbage, floods);
- :mod:`tools.faults.attacks.frames`: a bus client sending CRC-valid frames built with the
  project's own E2E code (spoofed commands, replays, counter jumps, a second plant).
"""

from __future__ import annotations

from typing import Any, Callable

#: every attack, in the order a report lists them
ATTACKS: list[Callable[..., dict[str, Any]]] = []


def register(name: str, description: str) -> Callable[[Callable[..., dict]], Callable[..., dict]]:
    """Decorator: add an attack function to :data:`ATTACKS` under ``name`` with a one-line description."""

    def deco(fn: Callable[..., dict]) -> Callable[..., dict]:
        fn.attack_name = name
        fn.description = description
        ATTACKS.append(fn)
        return fn

    return deco


def name_of(attack: Callable[..., dict]) -> str:
    return getattr(attack, "attack_name", attack.__name__)


def description_of(attack: Callable[..., dict]) -> str:
    return getattr(attack, "description", None) or (attack.__doc__ or "").strip().split("\n")[0]


from tools.faults.attacks import hub  # noqa: E402 - after register: the modules use it

ATTACKS.extend(hub.HUB_ATTACKS)

from tools.faults.attacks import frames  # noqa: E402,F401 - registers the frame attacks

__all__ = ["ATTACKS", "register", "name_of", "description_of"]
