"""Codec helpers over cantools: saturating physical encode, raw decode, and a fast raw path.

Three ways to turn signals into payloads and back, all driven by the DBC:

* :class:`PhysicalCodec` - physical values in, bytes out. Each value is saturated to its
  signal's DBC ``[minimum, maximum]`` (and counted in a :class:`ClampCounter`) *before* a
  strict cantools encode, so an :class:`~dbc.errors.CodecError` from it always means a bug in
  the caller (missing or unknown signal, NaN, unknown choice name), never an out-of-range
  value. It also decodes to raw integers (``scaling=False``), checking the length itself
  because cantools accepts over-long frames.
* :class:`RawFrameCodec` - the hot path of the 2 ms loop: one message, raw integers as named
  fields (a NamedTuple per message, :attr:`RawFrameCodec.fields`: ``fields.CycleCounter``,
  never an index), compiled once from the cantools signal definitions into straight-line
  code over a single little-endian ``int`` (``int.from_bytes``). Bit-identical to cantools
  with ``scaling=False`` (a hypothesis test holds it so).
* :class:`RawCodec` - the receiving side: dispatches on the arbitration ID and returns a
  :class:`DecodeStatus` for an unknown ID or a wrong length instead of raising, because bus
  faults are counted, not fatal.

Saturation of raw values: the raw limits of a signal are its DBC minimum and maximum converted
to raw and intersected with what its bit field can hold (:func:`dbc.signals.signal_limits`,
re-exported here). Encoding a value outside them stores the nearest limit and
counts one clamp for that signal; no value is ever truncated or wrapped into its bit field
(cantools' generated C code truncates, which would turn 2501 mA into 2501 & 0xFFF).
"""

from __future__ import annotations

import collections
import enum
import numbers
import operator
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from dbc.errors import CodecError
from dbc.signals import SignalLimits, signal_limits

if TYPE_CHECKING:
    import cantools.database

__all__ = [
    "ClampCounter", "DecodeStatus", "RawDecoded", "PhysicalDecoded", "SignalLimits",
    "signal_limits", "PhysicalCodec", "RawFrameCodec", "RawCodec", "E2E_SIGNALS",
]

#: signals an E2E-protected frame carries; the E2E layer fills them, so encoders default them to 0
E2E_SIGNALS: frozenset[str] = frozenset({"E2E_CRC", "E2E_Counter"})

class ClampCounter:
    """Saturation events per ``(message, signal)``.

    One object can be shared by several codecs (e.g. a node's physical and raw encoders) so a
    node reports one number per signal.
    """

    __slots__ = ("_counts",)

    def __init__(self) -> None:
        self._counts: dict[tuple[str, str], int] = {}

    def add(self, message: str, signal: str, n: int = 1) -> None:
        """Count ``n`` clamps of ``message.signal``."""
        key = (message, signal)
        self._counts[key] = self._counts.get(key, 0) + n

    def get(self, message: str, signal: str) -> int:
        """Clamps counted for ``message.signal`` (0 if none)."""
        return self._counts.get((message, signal), 0)

    @property
    def total(self) -> int:
        """All clamps counted."""
        return sum(self._counts.values())

    def as_dict(self) -> dict[str, int]:
        """``{"Message.Signal": count}`` for the signals clamped at least once."""
        return {f"{m}.{s}": n for (m, s), n in sorted(self._counts.items())}

    def reset(self) -> None:
        """Forget every count."""
        self._counts.clear()

    def __repr__(self) -> str:
        return f"ClampCounter({self.as_dict()!r})"


class DecodeStatus(enum.IntEnum):
    """Outcome of decoding a received frame (the receiving side never raises on bus input)."""

    OK = 0
    UNKNOWN_ID = 1  # ID not in the matrix, or an extended (29-bit) ID
    WRONG_LENGTH = 2  # payload length differs from the message's DLC


class RawDecoded(NamedTuple):
    """Result of :meth:`RawCodec.decode` / :meth:`PhysicalCodec.decode_raw`.

    ``name`` is None for an unknown ID; ``values`` is None unless ``status`` is OK. For
    :class:`RawCodec` ``values`` is the message's named fields (:attr:`RawFrameCodec.fields`);
    for :class:`PhysicalCodec` a ``{signal: int}`` dict.
    """

    status: DecodeStatus
    name: str | None
    values: Any


class PhysicalDecoded(NamedTuple):
    """Result of :meth:`PhysicalCodec.decode`: ``values`` maps signal -> float/int or None."""

    status: DecodeStatus
    name: str | None
    values: dict[str, float] | None


def _database(db: "cantools.database.can.Database | None") -> "cantools.database.can.Database":
    if db is None:
        from dbc import load_database

        db = load_database()
    return db


class PhysicalCodec:
    """Encode physical values with saturation; decode to raw integers or physical values.

    Parameters
    ----------
    db : cantools Database, optional
        Default :func:`dbc.load_database()`.
    clamps : ClampCounter, optional
        Where saturations are counted; a new one if omitted (see :attr:`clamps`).
    """

    def __init__(self, db: "cantools.database.can.Database | None" = None,
                 clamps: ClampCounter | None = None) -> None:
        self.db = _database(db)
        self.clamps = ClampCounter() if clamps is None else clamps
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages if not m.is_extended_frame}
        self._limits = {m.name: {s.name: signal_limits(s) for s in m.signals} for m in self.db.messages}

    def message(self, name: str) -> "cantools.database.can.Message":
        """The cantools message called ``name`` (CodecError if there is none)."""
        try:
            return self._by_name[name]
        except KeyError:
            raise CodecError(f"unknown message {name!r}") from None

    def encode(self, name: str, values: Mapping[str, float | int | str]) -> bytes:
        """Encode physical values into the payload of message ``name``.

        Every signal must be given except ``E2E_CRC`` and ``E2E_Counter``, which default to 0
        (:func:`dbc.e2e.protect` fills them). A string is taken as a value-table name
        (``"C"`` for RoadLevel). Each number is saturated to the signal's limits
        (:func:`signal_limits`), each saturation counted in :attr:`clamps`, and the result
        encoded by cantools with ``strict=True`` (rounding half to even to the raw LSB).

        Raises
        ------
        CodecError
            Unknown message or signal, a missing signal, NaN, or an unknown choice name: a bug
            in the caller. Out-of-range numbers never raise.
        """
        msg = self.message(name)
        limits = self._limits[name]
        unknown = set(values) - set(limits)
        if unknown:
            raise CodecError(f"{name}: unknown signal(s) {', '.join(sorted(unknown))}")
        data: dict[str, float | int] = {}
        for sig in msg.signals:
            sname = sig.name
            if sname in values:
                v = values[sname]
            elif sname in E2E_SIGNALS:
                v = 0
            else:
                raise CodecError(f"{name}: missing signal {sname}")
            if isinstance(v, str):
                try:
                    v = sig.conversion.choice_to_number(v) if sig.choices else None
                except KeyError:
                    v = None
                if v is None:
                    raise CodecError(f"{name}.{sname}: unknown value name {values[sname]!r}")
            elif not isinstance(v, numbers.Real):
                raise CodecError(f"{name}.{sname}: expected a number, got {type(v).__name__}")
            elif v != v:  # NaN: there is no sensible value to saturate it to
                raise CodecError(f"{name}.{sname}: value is NaN")
            else:  # numpy scalars trip cantools' encoder: hand it Python numbers
                v = int(v) if isinstance(v, numbers.Integral) else float(v)
            lim = limits[sname]
            if v < lim.phys_min:
                v = lim.phys_min
                self.clamps.add(name, sname)
            elif v > lim.phys_max:
                v = lim.phys_max
                self.clamps.add(name, sname)
            data[sname] = v
        try:
            return msg.encode(data, scaling=True, padding=False, strict=True)
        except Exception as exc:  # after saturation this is a bug here, not the caller's range
            raise CodecError(f"{name}: encode failed after saturation: {exc}") from exc

    def _lookup(self, can_id: int, data: bytes, is_extended_id: bool):
        msg = None if is_extended_id else self._by_id.get(can_id)
        if msg is None:
            return DecodeStatus.UNKNOWN_ID, None
        if len(data) != msg.length:
            return DecodeStatus.WRONG_LENGTH, msg
        return DecodeStatus.OK, msg

    def decode_raw(self, can_id: int, data: bytes, is_extended_id: bool = False) -> RawDecoded:
        """Decode a received frame to raw integers ``{signal: int}`` (the ECU's Q integers).

        Never raises on bus input: an unknown or extended ID gives ``UNKNOWN_ID``, a payload
        whose length is not the message's DLC gives ``WRONG_LENGTH`` (cantools alone would
        accept an over-long frame).
        """
        status, msg = self._lookup(can_id, data, is_extended_id)
        if status is not DecodeStatus.OK:
            return RawDecoded(status, None if msg is None else msg.name, None)
        values = msg.decode(data, decode_choices=False, scaling=False)
        return RawDecoded(status, msg.name, values)

    def decode(self, can_id: int, data: bytes, is_extended_id: bool = False) -> PhysicalDecoded:
        """Decode a received frame to physical values (choices as numbers); statuses as
        :meth:`decode_raw`."""
        status, msg = self._lookup(can_id, data, is_extended_id)
        if status is not DecodeStatus.OK:
            return PhysicalDecoded(status, None if msg is None else msg.name, None)
        values = msg.decode(data, decode_choices=False, scaling=True)
        return PhysicalDecoded(status, msg.name, values)


class RawFrameCodec:
    """Fast raw-integer encoder/decoder of one message, compiled from its cantools definition.

    The signal layout (start bit, length, signedness of each little-endian integer signal)
    and the raw limits (:func:`signal_limits`) are baked into two small generated functions,
    so a call is a few integer operations on one Python ``int`` (well under 1 us per frame
    here; ``tests/unit/test_codec.py::test_raw_path_cost`` measures and bounds it).

    Parameters
    ----------
    message : cantools Message
        Little-endian, non-multiplexed integer signals only.
    clamps : ClampCounter, optional
        Where saturations of :meth:`encode_raw` are counted; a new one if omitted.

    Attributes
    ----------
    name, frame_id, length : str, int, int
        From the message.
    signal_names : tuple of str
        Order of the values of :meth:`encode_raw` and :meth:`decode_raw` (the DBC's order,
        which is start-bit order in ``suspension.dbc``: E2E_CRC, E2E_Counter, ...).
    fields : type
        The message's NamedTuple of raw integers, one field per signal in that order, named
        like the signal (``PLANT_AccelAxle(E2E_CRC, E2E_Counter, CycleCounter, ...)``):
        what :meth:`decode_raw` returns and :meth:`encode_raw` accepts.
    limits : tuple of SignalLimits
        Raw saturation limits, same order.
    source : str
        The generated Python source (for review and debugging).
    """

    def __init__(self, message: "cantools.database.can.Message",
                 clamps: ClampCounter | None = None) -> None:
        if message.is_multiplexed():
            raise CodecError(f"{message.name}: multiplexed messages are not supported")
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.clamps = ClampCounter() if clamps is None else clamps
        sigs = list(message.signals)
        for s in sigs:
            if s.byte_order != "little_endian":
                raise CodecError(f"{message.name}.{s.name}: only little-endian signals are supported")
            if s.start + s.length > 8 * self.length:
                raise CodecError(f"{message.name}.{s.name}: beyond the {self.length}-byte frame")
        self.signal_names: tuple[str, ...] = tuple(s.name for s in sigs)
        self.limits: tuple[SignalLimits, ...] = tuple(signal_limits(s) for s in sigs)
        try:
            self.fields: type = collections.namedtuple(self.name, self.signal_names)
        except ValueError as exc:  # a name that is no Python identifier: no named fields
            raise CodecError(f"{message.name}: signal names must be identifiers: {exc}") from None
        self.fields.__doc__ = f"Raw integers of {self.name}, one field per signal."
        self._index = {n: i for i, n in enumerate(self.signal_names)}
        self.source = self._generate(sigs)
        namespace: dict[str, Any] = {"_from_bytes": int.from_bytes, "_clamped": self._clamped,
                                     "_index": operator.index, "_new": tuple.__new__,
                                     "_fields": self.fields, "_CodecError": CodecError}
        exec(compile(self.source, f"<RawFrameCodec {self.name}>", "exec"), namespace)
        self.encode_raw: Callable[[Sequence[int]], bytes] = namespace["encode_raw"]
        self.decode_raw: Callable[[bytes], tuple[int, ...]] = namespace["decode_raw"]
        #: Raw integers by signal name -> payload bytes; E2E_CRC and E2E_Counter default to 0
        #: (:func:`dbc.e2e.protect` fills them). Saturates and counts clamps as
        #: :meth:`encode_raw`; a value that is not an integer raises CodecError, a missing or
        #: unknown signal a TypeError naming it (a plain call error: the caller's bug).
        self.encode: Callable[..., bytes] = namespace["encode"]
        self.encode.__qualname__ = f"{self.name}.encode"

    def _clamped(self, k: int) -> None:
        self.clamps.add(self.name, self.signal_names[k])

    def index(self, signal: str) -> int:
        """Position of ``signal`` in :attr:`signal_names` (CodecError if absent); prefer the
        named :attr:`fields`."""
        try:
            return self._index[signal]
        except KeyError:
            raise CodecError(f"{self.name}: no signal {signal!r}") from None

    def _generate(self, sigs: list) -> str:
        # Straight-line code with the layout as literals: no per-call loop, attribute lookup
        # or zip over per-signal tables, because this runs several times per 2 ms cycle.
        n = len(sigs)
        args = ", ".join(f"v{k}" for k in range(n)) + ("," if n == 1 else "")
        enc = [
            "def encode_raw(values):",
            '    """Raw integers (signal order) -> payload bytes; saturates and counts clamps."""',
            "    try:",
            f"        {args} = values",
            "    except (TypeError, ValueError):",
            f"        raise _CodecError('{self.name}: encode_raw needs {n} integers in the order "
            f"{', '.join(self.signal_names)}') from None",
        ]
        terms = []
        # operator.index: numpy integers become Python ints (a numpy uint16 shifted left
        # would wrap silently), floats are refused instead of truncated.
        enc.append("    try:")
        enc.append(f"        {args} = {', '.join(f'_index(v{k})' for k in range(n))}")
        enc.append("    except TypeError:")
        enc.append(f"        raise _CodecError('{self.name}: encode_raw needs integers, got %r' % (values,)) from None")
        for k, (s, lim) in enumerate(zip(sigs, self.limits)):
            enc.append(f"    if v{k} < {lim.raw_min}:")
            enc.append(f"        v{k} = {lim.raw_min}; _clamped({k})")
            enc.append(f"    elif v{k} > {lim.raw_max}:")
            enc.append(f"        v{k} = {lim.raw_max}; _clamped({k})")
            mask = (1 << s.length) - 1
            field = f"(v{k} & {mask:#x})" if lim.raw_min < 0 else f"v{k}"
            terms.append(f"({field} << {s.start})" if s.start else field)
        enc.append(f"    return ({' | '.join(terms) or '0'}).to_bytes({self.length}, 'little')")

        dec = [
            "def decode_raw(data):",
            '    """Payload bytes -> named raw integers (signal order); CodecError on a wrong length."""',
            f"    if len(data) != {self.length}:",
            f"        raise _CodecError('{self.name}: expected {self.length} bytes, got %d' % len(data))",
            "    x = _from_bytes(data, 'little')",
        ]
        items = []
        for s in sigs:
            mask = (1 << s.length) - 1
            field = f"((x >> {s.start}) & {mask:#x})" if s.start else f"(x & {mask:#x})"
            if s.is_signed:  # two's complement sign extension without a branch
                sign = 1 << (s.length - 1)
                field = f"(({field} ^ {sign:#x}) - {sign:#x})"
            items.append(field)
        dec.append(f"    return _new(_fields, ({', '.join(items)}{',' if n == 1 else ''}))")

        # keyword form: E2E signals default to 0, every other signal is required
        params = ", ".join(f"{nm}=0" if nm in E2E_SIGNALS else nm for nm in self.signal_names)
        kw = [
            f"def encode(*, {params}):",
            '    """Raw integers by signal name -> payload bytes (E2E signals default to 0)."""',
            f"    return encode_raw(({', '.join(self.signal_names)}{',' if n == 1 else ''}))",
        ]
        return "\n".join(enc) + "\n\n\n" + "\n".join(dec) + "\n\n\n" + "\n".join(kw) + "\n"

    def __repr__(self) -> str:
        return f"RawFrameCodec({self.name}, id={self.frame_id:#x}, signals={self.signal_names})"


class RawCodec:
    """All messages' :class:`RawFrameCodec` plus a never-raising receive dispatcher.

    Parameters
    ----------
    db : cantools Database, optional
        Default :func:`dbc.load_database()`.
    clamps : ClampCounter, optional
        Shared by every message's encoder; a new one if omitted.
    """

    def __init__(self, db: "cantools.database.can.Database | None" = None,
                 clamps: ClampCounter | None = None) -> None:
        self.db = _database(db)
        self.clamps = ClampCounter() if clamps is None else clamps
        self._by_name = {m.name: RawFrameCodec(m, self.clamps) for m in self.db.messages}
        self._by_id = {c.frame_id: c for m, c in zip(self.db.messages, self._by_name.values())
                       if not m.is_extended_frame}

    def __getitem__(self, name: str) -> RawFrameCodec:
        try:
            return self._by_name[name]
        except KeyError:
            raise CodecError(f"unknown message {name!r}") from None

    def by_id(self, can_id: int) -> RawFrameCodec | None:
        """The codec of 11-bit ID ``can_id``, or None."""
        return self._by_id.get(can_id)

    def decode(self, can_id: int, data: bytes, is_extended_id: bool = False) -> RawDecoded:
        """Decode a received frame to its named fields; UNKNOWN_ID / WRONG_LENGTH instead of raising."""
        codec = None if is_extended_id else self._by_id.get(can_id)
        if codec is None:
            return RawDecoded(DecodeStatus.UNKNOWN_ID, None, None)
        if len(data) != codec.length:
            return RawDecoded(DecodeStatus.WRONG_LENGTH, codec.name, None)
        return RawDecoded(DecodeStatus.OK, codec.name, codec.decode_raw(data))
