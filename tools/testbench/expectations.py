"""The ``[expect]`` table and the ``[[expect.signal]]`` entries of a test scenario (docs/testbench.md).

Every key is checked here: a number against its bounds, a name against the DBC, an unknown
key refused with its path (``expect.signal[2].betwen``), as :mod:`plant.scenario.loader` does
for the plant's keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from dbc.validate import integer, real, reject_unknown, table
from plant.errors import ParameterError

#: largest distance or time limit accepted [m], [s]: the longest scenario's road and duration
MAX_DISTANCE_M = 50_000.0
MAX_TIME_S = 3600.0
#: largest failsafe / recovery deadline accepted [ms]
MAX_REACTION_MS = 60_000
#: ECU_FaultCounters' counters are uint8, saturating
FAULT_COUNTER_MAX = 255
#: most DTCs one scenario may expect
MAX_DTCS = 32
#: most [[expect.signal]] entries in one scenario
MAX_SIGNAL_CHECKS = 100

EXPECT_KEYS = ("correct_level_share_min", "change_delay_max_m", "no_failsafe", "failsafe_within_ms",
               "recovery_within_ms", "comfort_gain_min_pct", "deadline_misses_max", "deflection_max_m",
               "fault_counters_min", "fault_counters_max", "confirmed_dtcs", "signal")
SIGNAL_KEYS = ("name", "message", "signal", "from_s", "to_s", "from_m", "to_m", "equals", "between",
               "changes_within_s", "changes_within_m")
SIGNAL_CONDITIONS = ("equals", "between", "changes_within_s", "changes_within_m")


@dataclass(frozen=True, kw_only=True)
class SignalExpectation:
    """A condition on one DBC signal over a span of the run (time or distance).

    ``span`` is ``"s"`` or ``"m"``; ``lo``, ``hi`` its ends (``hi`` inf = to the end).
    ``condition`` one of :data:`SIGNAL_CONDITIONS`, ``limit`` its value (a number, a
    ``(lo, hi)`` pair, or a time [s] / distance [m]).
    """

    name: str
    message: str
    signal: str
    span: str
    lo: float
    hi: float
    condition: str
    limit: Any


@dataclass(frozen=True, kw_only=True)
class Expectations:
    """The ``[expect]`` table; ``None`` (or empty) for a check that is not asked for."""

    correct_level_share_min: float | None = None
    change_delay_max_m: float | None = None
    no_failsafe: bool = False
    failsafe_within_ms: float | None = None
    recovery_within_ms: float | None = None
    comfort_gain_min_pct: float | None = None
    deadline_misses_max: int | None = None
    deflection_max_m: float | None = None
    fault_counters_min: Mapping[str, int] = field(default_factory=dict)
    fault_counters_max: Mapping[str, int] = field(default_factory=dict)
    confirmed_dtcs: tuple[int, ...] = ()
    signals: tuple[SignalExpectation, ...] = ()


def _bounded(key: str, value: Any, lo: float, hi: float) -> float:
    out = real(key, value, ParameterError)
    if not lo <= out <= hi:
        raise ParameterError(f"{key} must be in [{lo:g}, {hi:g}], got {out:g}")
    return out


def _counts(key: str, value: Any) -> dict[str, int]:
    import dbc

    tab = table(key, value, ParameterError)
    names = [s.name for s in dbc.load_database().get_message_by_name("ECU_FaultCounters").signals
             if not s.name.startswith("E2E")]
    reject_unknown(key, tab, names, ParameterError)
    out = {}
    for name, v in tab.items():
        n = integer(f"{key}.{name}", v, ParameterError)
        if not 0 <= n <= FAULT_COUNTER_MAX:
            raise ParameterError(f"{key}.{name} must be in [0, {FAULT_COUNTER_MAX}], got {n}")
        out[name] = n
    return out


def dtc_code(text: Any) -> int:
    """The 24-bit code of a DTC written as the tester shows it: 6 hex digits (``"C40083"``)."""
    try:
        if isinstance(text, str) and len(text) == 6:
            return int(text, 16)
    except ValueError:
        pass
    raise ParameterError(f"a DTC is 6 hex digits as the tester shows it (C40083), got {text!r}")


def _dtcs(value: Any) -> tuple[int, ...]:
    from ecu.diag.dtc import DTCS

    if not isinstance(value, list) or not value or len(value) > MAX_DTCS:
        raise ParameterError(f"expect.confirmed_dtcs must be a list of 1..{MAX_DTCS} DTCs, got {value!r}")
    known = {d.code for d in DTCS}
    out = []
    for n, text in enumerate(value):
        try:
            code = dtc_code(text)
        except ParameterError as exc:
            raise ParameterError(f"expect.confirmed_dtcs[{n}]: {exc}") from None
        if code not in known:
            names = ", ".join(f"{d.code:06X}" for d in DTCS)
            raise ParameterError(f"expect.confirmed_dtcs[{n}]: {text!r} is not one of the ECU's DTCs ({names})")
        out.append(code)
    return tuple(out)


def parse_expectations(data: Any, *, n_faults: int) -> Expectations:
    """:class:`Expectations` from the ``[expect]`` table (``expect`` is the key path)."""
    tab = table("expect", data, ParameterError)
    reject_unknown("expect", tab, EXPECT_KEYS, ParameterError)
    kw: dict[str, Any] = {}
    if "correct_level_share_min" in tab:
        kw["correct_level_share_min"] = _bounded("expect.correct_level_share_min", tab["correct_level_share_min"], 0, 1)
    if "change_delay_max_m" in tab:
        kw["change_delay_max_m"] = _bounded("expect.change_delay_max_m", tab["change_delay_max_m"], 0, MAX_DISTANCE_M)
    if "no_failsafe" in tab:
        if not isinstance(tab["no_failsafe"], bool):
            raise ParameterError(f"expect.no_failsafe must be true or false, got {tab['no_failsafe']!r}")
        kw["no_failsafe"] = tab["no_failsafe"]
    for key in ("failsafe_within_ms", "recovery_within_ms"):
        if key in tab:
            if n_faults == 0:
                raise ParameterError(f"expect.{key} needs at least one [[fault]] to measure from")
            kw[key] = _bounded(f"expect.{key}", tab[key], 1, MAX_REACTION_MS)
    if kw.get("no_failsafe") and "failsafe_within_ms" in kw:
        raise ParameterError("expect.no_failsafe and expect.failsafe_within_ms contradict each other: give one")
    if "comfort_gain_min_pct" in tab:
        kw["comfort_gain_min_pct"] = _bounded("expect.comfort_gain_min_pct", tab["comfort_gain_min_pct"], -100, 100)
    if "deadline_misses_max" in tab:
        n = integer("expect.deadline_misses_max", tab["deadline_misses_max"], ParameterError)
        if not 0 <= n <= 10_000_000:
            raise ParameterError(f"expect.deadline_misses_max must be in [0, 10000000], got {n}")
        kw["deadline_misses_max"] = n
    if "deflection_max_m" in tab:
        kw["deflection_max_m"] = _bounded("expect.deflection_max_m", tab["deflection_max_m"], 0, 1)
    for key in ("fault_counters_min", "fault_counters_max"):
        if key in tab:
            kw[key] = _counts(f"expect.{key}", tab[key])
    if "confirmed_dtcs" in tab:
        kw["confirmed_dtcs"] = _dtcs(tab["confirmed_dtcs"])
    if "signal" in tab:
        raw = tab["signal"]
        if not isinstance(raw, list):
            raise ParameterError("expect.signal must be an array of tables ([[expect.signal]])")
        if len(raw) > MAX_SIGNAL_CHECKS:
            raise ParameterError(f"expect.signal has {len(raw)} entries, more than the {MAX_SIGNAL_CHECKS} accepted")
        kw["signals"] = tuple(parse_signal(i, s) for i, s in enumerate(raw))
    return Expectations(**kw)


def _span(key: str, tab: Mapping[str, Any]) -> tuple[str, float, float]:
    has_s = "from_s" in tab or "to_s" in tab
    has_m = "from_m" in tab or "to_m" in tab
    if has_s and has_m:
        raise ParameterError(f"{key}: give a time span (from_s, to_s) or a distance span (from_m, to_m), not both")
    unit, top = ("m", MAX_DISTANCE_M) if has_m else ("s", MAX_TIME_S)
    lo = _bounded(f"{key}.from_{unit}", tab.get(f"from_{unit}", 0.0), 0, top)
    hi = _bounded(f"{key}.to_{unit}", tab[f"to_{unit}"], 0, top) if f"to_{unit}" in tab else math.inf
    if not lo < hi:
        raise ParameterError(f"{key}: from_{unit} must be below to_{unit}, got {lo:g} and {hi:g}")
    return unit, lo, hi


def parse_signal(i: int, data: Any) -> SignalExpectation:
    """One ``[[expect.signal]]`` entry (the ``i``-th)."""
    import dbc

    key = f"expect.signal[{i}]"
    tab = table(key, data, ParameterError)
    reject_unknown(key, tab, SIGNAL_KEYS, ParameterError)
    for k in ("message", "signal"):
        if not isinstance(tab.get(k), str):
            raise ParameterError(f"{key}.{k} is missing (a name from the DBC)")
    db = dbc.load_database()
    try:
        msg = db.get_message_by_name(tab["message"])
    except KeyError:
        raise ParameterError(f"{key}.message: no message {tab['message']!r} in the DBC") from None
    if tab["signal"] not in [s.name for s in msg.signals]:
        raise ParameterError(f"{key}.signal: {msg.name} has no signal {tab['signal']!r}")
    conds = [c for c in SIGNAL_CONDITIONS if c in tab]
    if len(conds) != 1:
        raise ParameterError(f"{key}: give exactly one of {', '.join(SIGNAL_CONDITIONS)}, got {conds or 'none'}")
    cond = conds[0]
    value = tab[cond]
    if cond == "equals":
        limit: Any = real(f"{key}.equals", value, ParameterError)
    elif cond == "between":
        if not isinstance(value, list) or len(value) != 2:
            raise ParameterError(f"{key}.between must be [low, high], got {value!r}")
        lo, hi = (real(f"{key}.between", v, ParameterError) for v in value)
        if not lo <= hi:
            raise ParameterError(f"{key}.between: low must not exceed high, got [{lo:g}, {hi:g}]")
        limit = (lo, hi)
    else:
        top = MAX_TIME_S if cond.endswith("_s") else MAX_DISTANCE_M
        limit = _bounded(f"{key}.{cond}", value, 0, top)
    unit, lo, hi = _span(key, tab)
    name = tab.get("name", f"{msg.name}.{tab['signal']} {cond}")
    if not isinstance(name, str) or not name.strip() or len(name) > 80:
        raise ParameterError(f"{key}.name must be a non-empty string of at most 80 characters")
    return SignalExpectation(name=name.strip(), message=msg.name, signal=tab["signal"], span=unit, lo=lo, hi=hi,
                             condition=cond, limit=limit)
