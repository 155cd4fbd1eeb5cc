"""The shared parameter-validation helpers of the frozen parameter dataclasses.

Every parameter set of the project (the vehicle and its damper, the scenario, the ECU and
classifier configurations, the E2E settings) is a frozen dataclass validated in
``__post_init__``; the checks they share live here. :mod:`dbc` is the one package that both
:mod:`plant` and :mod:`ecu` may import, so this is their common home.

Each helper takes the caller's error class, so every package keeps raising its own
(:class:`plant.errors.ParameterError`, :class:`ecu.errors.ConfigError`,
:class:`dbc.errors.CodecError`), and writes one line that starts with the field's name:
``NAME must be WHAT, got VALUE``, with an optional ``where`` suffix (``" in DamperParams"``)
that says whose field it is.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Callable, Iterable, Mapping

#: an exception class taking one message (each package passes its own)
ErrorClass = Callable[[str], Exception]


def is_int(value: Any) -> bool:
    """True for an integer that is not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    """True for a finite real number that is not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(float(value))


def require(cond: bool, name: str, what: str, value: Any, error: ErrorClass, *, where: str = "") -> None:
    """Raise ``error("NAME must be WHAT, got VALUE" + where)`` unless ``cond``."""
    if not cond:
        raise error(f"{name} must be {what}, got {value!r}{where}")


def real(name: str, value: Any, error: ErrorClass, *, where: str = "") -> float:
    """``value`` as a finite float, else ``error`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{name} must be a real number, got {value!r} ({type(value).__name__}){where}")
    out = float(value)
    if not math.isfinite(out):
        raise error(f"{name} must be finite, got {out!r}{where}")
    return out


def integer(name: str, value: Any, error: ErrorClass, *, where: str = "") -> int:
    """``value`` as an int (a bool is not one), else ``error`` naming ``name``."""
    if not is_int(value):
        raise error(f"{name} must be an integer, got {value!r} ({type(value).__name__}){where}")
    return int(value)


def positive(name: str, value: Any, error: ErrorClass, *, where: str = "") -> float:
    """``value`` as a finite float > 0, else ``error`` naming ``name``."""
    out = real(name, value, error, where=where)
    require(out > 0.0, name, "finite and > 0", out, error, where=where)
    return out


def non_negative(name: str, value: Any, error: ErrorClass, *, where: str = "") -> float:
    """``value`` as a finite float >= 0, else ``error`` naming ``name``."""
    out = real(name, value, error, where=where)
    require(out >= 0.0, name, "finite and >= 0", out, error, where=where)
    return out


def coerce_reals(obj: Any, names: Iterable[str], error: ErrorClass, *, where: str = "") -> None:
    """Replace the fields ``names`` of the frozen dataclass ``obj`` by :func:`real` of them."""
    for name in names:
        object.__setattr__(obj, name, real(name, getattr(obj, name), error, where=where))


def table(name: str, value: Any, error: ErrorClass) -> Mapping[str, Any]:
    """``value`` if it is a mapping (a TOML table), else ``error`` naming ``name``."""
    if not isinstance(value, Mapping):
        raise error(f"{name} must be a table, got {type(value).__name__}")
    return value


def reject_unknown(prefix: str, data: Mapping[str, Any], known: Iterable[str], error: ErrorClass) -> None:
    """``error`` naming every key of ``data`` not in ``known`` (each as ``PREFIX.KEY``)."""
    known = tuple(known)
    unknown = sorted(set(data) - set(known))
    if unknown:
        where = f"{prefix}." if prefix else ""
        names = ", ".join(f"{where}{u}" for u in unknown)
        raise error(f"unknown key(s) {names} (known: {', '.join(known)})")
