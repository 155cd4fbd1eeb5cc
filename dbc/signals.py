"""Signal scaling from the DBC, for everyone: per-signal specs and the one quantiser.

The matrix's factors are powers of two, so a raw value is a Q-format integer: AccAxleFront
has the factor 2^-6 and is the ECU's Q9.6 integer, VehicleSpeed (2^-8, 16 bits unsigned) is
UQ8.8. Every layer that scales a raw value (the plant's sensor model and frame builders, the
ECU's estimators and limits, the tools) reads the LSB, the fractional bits and the ranges
from a :class:`SignalSpec` made here from the DBC, never from a constant of its own.

:func:`quantise` is the project's one rule from a physical value to a raw integer: divide
by the LSB, round half away from zero (as C's ``lround``; cantools' Python ``encode`` rounds
half to even, so the plant does not use it on the hot path), then saturate to the given raw
limits. A frame builder saturates to the signal's limits (:attr:`SignalSpec.raw_min`,
:attr:`SignalSpec.raw_max`); a sensor model may saturate narrower (the accelerometers clip
symmetrically at +-32767 so that -32768 never appears).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from dbc.errors import CodecError

if TYPE_CHECKING:
    import cantools.database
    import numpy as np

__all__ = ["SignalLimits", "SignalSpec", "signal_limits", "spec_of", "signal_spec", "message_specs",
           "quantise", "round_half_away", "round_half_away_array"]

_NEAR_INT = 1e-9  # a DBC limit within this of an integer raw value is that integer


class SignalLimits(NamedTuple):
    """Limits of one signal: raw integers and the physical values they stand for."""

    raw_min: int
    raw_max: int
    phys_min: float
    phys_max: float


def _ceil_raw(x: float) -> int:
    r = round(x)
    return int(r) if abs(x - r) < _NEAR_INT else math.ceil(x)


def _floor_raw(x: float) -> int:
    r = round(x)
    return int(r) if abs(x - r) < _NEAR_INT else math.floor(x)


def signal_limits(signal: "cantools.database.can.Signal") -> SignalLimits:
    """Raw and physical saturation limits of an integer signal.

    The DBC ``[minimum, maximum]`` converted to raw (``ceil((min - offset) / scale)``,
    ``floor((max - offset) / scale)``) and intersected with the bit field's range (a missing
    DBC limit means the bit field's limit). Physical limits are the raw limits scaled back,
    so they are exactly representable.

    Raises
    ------
    CodecError
        For a float signal or a non-positive scale (not used in this matrix).
    """
    if signal.is_float:
        raise CodecError(f"signal {signal.name}: float signals are not supported")
    scale, offset = float(signal.scale), float(signal.offset)
    if not scale > 0:
        raise CodecError(f"signal {signal.name}: scale must be > 0, got {scale}")
    n = signal.length
    bit_lo, bit_hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if signal.is_signed else (0, (1 << n) - 1)
    lo = bit_lo if signal.minimum is None else max(bit_lo, _ceil_raw((signal.minimum - offset) / scale))
    hi = bit_hi if signal.maximum is None else min(bit_hi, _floor_raw((signal.maximum - offset) / scale))
    if lo > hi:
        raise CodecError(f"signal {signal.name}: empty range [{signal.minimum}, {signal.maximum}]")
    return SignalLimits(lo, hi, lo * scale + offset, hi * scale + offset)


def round_half_away(x: float) -> int:
    """``x`` rounded to the nearest integer, halves away from zero (C's ``lround``)."""
    return int(math.floor(x + 0.5)) if x >= 0.0 else -int(math.floor(0.5 - x))


def round_half_away_array(x: "np.ndarray") -> "np.ndarray":
    """:func:`round_half_away` elementwise; float result (integer-valued), the sign of ``x`` kept."""
    import numpy as np

    return np.copysign(np.floor(np.abs(x) + 0.5), x)


def quantise(phys: float, lsb: float, raw_min: int, raw_max: int) -> int:
    """Physical value -> raw integer: ``phys / lsb`` rounded half away from zero, saturated.

    Parameters
    ----------
    phys : float
        Physical value (finite; NaN raises ValueError).
    lsb : float
        Physical value of one raw count (the DBC factor; a power of two in this matrix, so
        the division is exact).
    raw_min, raw_max : int
        Saturation limits in raw counts.
    """
    y = phys / lsb
    c = int(math.floor(y + 0.5)) if y >= 0.0 else -int(math.floor(0.5 - y))
    return raw_max if c > raw_max else (raw_min if c < raw_min else c)


def _frac_bits(scale: float) -> int | None:
    m, e = math.frexp(scale)  # scale = m * 2**e with m in [0.5, 1)
    return 1 - e if m == 0.5 else None


@dataclass(frozen=True)
class SignalSpec:
    """Scaling and range of one DBC signal, as every layer must use it.

    Attributes
    ----------
    message, name : str
        Message and signal names.
    bits : int
        Length of the bit field.
    signed : bool
        Two's complement signal.
    lsb : float
        The DBC factor: physical value of one raw count.
    offset : float
        The DBC offset (0 throughout this matrix).
    frac_bits : int or None
        ``-log2(lsb)`` when the factor is a power of two (6 for a Q9.6 signal, 0 for a
        factor of 1), else None.
    raw_min, raw_max, phys_min, phys_max : int, int, float, float
        Saturation limits (:func:`signal_limits`).
    unit : str
        The DBC unit.
    """

    message: str
    name: str
    bits: int
    signed: bool
    lsb: float
    offset: float
    frac_bits: int | None
    raw_min: int
    raw_max: int
    phys_min: float
    phys_max: float
    unit: str

    @property
    def q_format(self) -> str:
        """The raw integer's Q format as named in identifiers: ``q9_6``, ``uq8_8`` ...

        ``q<m>_<n>``: signed, m integer bits besides the sign, n fractional bits;
        ``uq<m>_<n>``: unsigned. CodecError for a factor that is not a power of two.
        """
        f = self.frac_bits
        if f is None:
            raise CodecError(f"{self.message}.{self.name}: factor {self.lsb} is not a power of two")
        return f"q{self.bits - 1 - f}_{f}" if self.signed else f"uq{self.bits - f}_{f}"

    @property
    def raw_symmetric_max(self) -> int:
        """Largest raw magnitude both signs can carry (32767 for an int16 signal)."""
        return min(self.raw_max, -self.raw_min) if self.raw_min < 0 else self.raw_max

    def to_raw(self, phys: float) -> int:
        """``phys`` quantised to this signal and saturated to its limits (:func:`quantise`)."""
        return quantise(phys - self.offset, self.lsb, self.raw_min, self.raw_max)

    def to_phys(self, raw: int) -> float:
        """The physical value of a raw integer."""
        return raw * self.lsb + self.offset

    def raw_within(self, limit_phys: float) -> int:
        """A physical magnitude limit in raw counts, truncated toward zero (never beyond it)."""
        return int(limit_phys / self.lsb)


def spec_of(message: str, signal: "cantools.database.can.Signal") -> SignalSpec:
    """The :class:`SignalSpec` of a cantools signal of ``message``."""
    lim = signal_limits(signal)
    scale = float(signal.scale)
    return SignalSpec(message=message, name=signal.name, bits=signal.length, signed=bool(signal.is_signed),
                      lsb=scale, offset=float(signal.offset), frac_bits=_frac_bits(scale),
                      raw_min=lim.raw_min, raw_max=lim.raw_max, phys_min=lim.phys_min, phys_max=lim.phys_max,
                      unit=signal.unit or "")


def message_specs(message: str, db: "cantools.database.can.Database | None" = None) -> dict[str, SignalSpec]:
    """Specs of every signal of ``message``, in the DBC's order (CodecError if unknown).

    With ``db`` None the packaged matrix is used and the result cached (read-only: do not
    mutate the returned dict).
    """
    if db is None:
        return _default_specs(message)
    return _specs(db, message)


def signal_spec(message: str, signal: str, db: "cantools.database.can.Database | None" = None) -> SignalSpec:
    """The spec of ``message.signal`` (CodecError if either is unknown)."""
    try:
        return message_specs(message, db)[signal]
    except KeyError:
        raise CodecError(f"{message}: no signal {signal!r}") from None


def _specs(db: "cantools.database.can.Database", message: str) -> dict[str, SignalSpec]:
    try:
        msg = db.get_message_by_name(message)
    except KeyError:
        raise CodecError(f"unknown message {message!r}") from None
    return {s.name: spec_of(message, s) for s in msg.signals}


@functools.lru_cache(maxsize=None)
def _default_specs(message: str) -> dict[str, SignalSpec]:
    from dbc import load_database

    return _specs(load_database(), message)
