"""DBC messages compiled into vectorised signal extractors.

Every frame payload is held as one ``uint64`` whose least significant byte is the frame's
byte 0 (the frame padded with zero bytes to eight). A little-endian (Intel) signal is then
``(payload >> start) & mask``; a big-endian (Motorola) signal is the same on the byte-swapped
payload, with the shift derived from the DBC start bit (the signal's most significant bit in
the DBC's sawtooth numbering).

Physical values are written as exact decimals where the DBC's factor and offset are decimal
numbers (every power-of-two factor of the project's matrix is): ``raw * factor + offset`` is
computed as the integer ``raw * (factor * 10**D) + offset * 10**D`` and printed with ``D``
fractional digits, trailing zeros trimmed. Signals for which that does not hold (IEEE float
signals, factors with more than 12 decimals, products beyond 63 bits) fall back to numpy's
shortest ``repr`` of the float64 physical value.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from tools.logs.blocks import frame_key

#: largest number of fractional digits tried for an exact decimal rendering
MAX_FRACTION_DIGITS = 12


@dataclass(frozen=True)
class SignalPlan:
    """How to extract and print one signal.

    Attributes
    ----------
    column : str
        CSV column name, ``Message.Signal``.
    shift : int
        Right shift of the payload (byte-swapped first when ``big_endian``).
    length : int
        Signal length in bits (1..64).
    big_endian : bool
        Motorola byte order.
    signed : bool
        Two's complement raw value.
    is_float : bool
        IEEE 754 float signal (32 or 64 bits).
    scale, offset : float
        DBC factor and offset, physical = raw * scale + offset.
    exact : bool
        True when printed as an exact decimal from ``raw * mult + add``.
    mult, add : int
        Integer multiplier and addend of the exact rendering (value scaled by ``10**frac_digits``).
    frac_digits : int
        Fractional digits of the exact rendering.
    int_digits : int
        Integer digits needed for the largest magnitude the signal can carry.
    mux_signal : str or None
        Name of the multiplexer signal this signal depends on.
    mux_ids : tuple of int
        Multiplexer values for which this signal is present.
    """

    column: str
    name: str
    shift: int
    length: int
    big_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float
    exact: bool
    mult: int
    add: int
    frac_digits: int
    int_digits: int
    mux_signal: str | None
    mux_ids: tuple[int, ...]

    @property
    def width(self) -> int:
        """Bytes of the widest rendering of this signal (sign, digits, point)."""
        if not self.exact:
            return 24
        return 1 + self.int_digits + (1 + self.frac_digits if self.frac_digits else 0)


@dataclass(frozen=True)
class MessagePlan:
    """The signals of one DBC message, in DBC order."""

    name: str
    key: int
    length: int
    signals: tuple[SignalPlan, ...]


def _decimal_rendering(scale: float, offset: float) -> tuple[int, int, int] | None:
    """``(frac_digits, mult, add)`` so that ``raw*scale+offset == (raw*mult+add) / 10**D``."""
    for digits in range(MAX_FRACTION_DIGITS + 1):
        p = 10**digits
        m, a = scale * p, offset * p
        if m == round(m) and a == round(a) and abs(m) < 2**62 and abs(a) < 2**62:
            return digits, int(round(m)), int(round(a))
    # DBC factors are decimal text: a factor like 0.1 is not exact in binary, so accept the
    # decimal reading of the float when it is unambiguous at 12 digits
    fs = Fraction(str(scale)).limit_denominator(10**MAX_FRACTION_DIGITS)
    fo = Fraction(str(offset)).limit_denominator(10**MAX_FRACTION_DIGITS)
    for digits in range(MAX_FRACTION_DIGITS + 1):
        p = 10**digits
        if (fs * p).denominator == 1 and (fo * p).denominator == 1:
            return digits, int(fs * p), int(fo * p)
    return None


def _plan_signal(message_name: str, sig) -> SignalPlan:
    length = int(sig.length)
    big = sig.byte_order == "big_endian"
    if big:
        msb_from_left = (sig.start // 8) * 8 + (7 - sig.start % 8)
        shift = 64 - (msb_from_left + length)
    else:
        shift = int(sig.start)
    if shift < 0 or shift + length > 64:
        raise ValueError(f"signal {message_name}.{sig.name} does not fit in 8 bytes")
    scale, offset = float(sig.scale), float(sig.offset)
    raw_min = -(1 << (length - 1)) if sig.is_signed else 0
    raw_max = (1 << (length - 1)) - 1 if sig.is_signed else (1 << length) - 1
    exact, mult, add, digits, int_digits = False, 0, 0, 0, 0
    rendering = None if sig.is_float else _decimal_rendering(scale, offset)
    if rendering is not None:
        digits, mult, add = rendering
        lo, hi = sorted((raw_min * mult + add, raw_max * mult + add))
        # raw values of unsigned 64-bit signals stay uint64, so only the identity applies
        fits = (-(2**63) <= lo and hi < 2**63) if raw_max < 2**63 else (mult, add) == (1, 0)
        if fits:
            exact = True
            int_digits = max(1, len(str(max(abs(lo), abs(hi)) // 10**digits)))
    return SignalPlan(
        column=f"{message_name}.{sig.name}", name=sig.name, shift=shift, length=length,
        big_endian=big, signed=bool(sig.is_signed), is_float=bool(sig.is_float),
        scale=scale, offset=offset, exact=exact, mult=mult, add=add, frac_digits=digits,
        int_digits=int_digits, mux_signal=sig.multiplexer_signal,
        mux_ids=tuple(sig.multiplexer_ids or ()),
    )


def compile_database(db, message: str | None = None) -> list[MessagePlan]:
    """Compile the messages of a cantools database, ordered by frame key.

    Parameters
    ----------
    db : cantools.database.can.Database
        Loaded database.
    message : str, optional
        Only this message (by name); ``ValueError`` naming the known messages if absent.
    """
    messages = list(db.messages)
    if message is not None:
        chosen = [m for m in messages if m.name == message]
        if not chosen:
            names = ", ".join(sorted(m.name for m in messages))
            raise ValueError(f"message {message!r} is not in the DBC (messages: {names})")
        messages = chosen
    plans = []
    for m in messages:
        if m.length > 8:
            raise ValueError(f"message {m.name} is {m.length} bytes long: only classic CAN "
                             "frames (up to 8 bytes) are supported")
        plans.append(MessagePlan(
            name=m.name, key=frame_key(m.frame_id, m.is_extended_frame), length=int(m.length),
            signals=tuple(_plan_signal(m.name, s) for s in m.signals),
        ))
    plans.sort(key=lambda p: p.key)
    return plans


def extract_raw(payload_le: np.ndarray, payload_be: np.ndarray | None,
                sig: SignalPlan) -> np.ndarray:
    """Raw values of one signal: int64 (uint64 for unsigned 64-bit signals).

    Parameters
    ----------
    payload_le : ndarray of uint64
        Payloads, byte 0 in the least significant byte.
    payload_be : ndarray of uint64 or None
        The byte-swapped payloads (needed for big-endian signals only).
    """
    src = payload_be if sig.big_endian else payload_le
    raw = src >> np.uint64(sig.shift) if sig.shift else src.copy()
    if sig.length < 64:
        raw &= np.uint64((1 << sig.length) - 1)
    if sig.is_float:
        return raw
    if sig.signed:
        if sig.length == 64:
            return raw.view(np.int64)
        raw = raw.view(np.int64)
        sign = np.int64(1 << (sig.length - 1))
        return (raw ^ sign) - sign
    if sig.length == 64:
        return raw
    return raw.view(np.int64)


def physical_float(raw: np.ndarray, sig: SignalPlan) -> np.ndarray:
    """Physical values as float64 (the rendering of non-exact signals)."""
    if sig.is_float:
        if sig.length == 32:
            vals = raw.astype(np.uint32).view(np.float32).astype(np.float64)
        elif sig.length == 64:
            vals = raw.view(np.float64)
        else:
            raise ValueError(f"float signal {sig.column} must be 32 or 64 bits, not {sig.length}")
    else:
        vals = raw.astype(np.float64)
    return vals * sig.scale + sig.offset
