"""Vectorised rendering of numbers into fixed-width byte matrices.

A CSV chunk is built as one ``uint8`` matrix, one row per output line, in which every cell
has a fixed slot wide enough for its longest value; unused bytes of a slot are 0 ("pad").
Removing the pad bytes of the whole matrix in one boolean-index pass gives the CSV text, so
no Python code runs per cell or per row.
"""

from __future__ import annotations

import numpy as np

PAD = 0
COMMA = ord(",")
NEWLINE = ord("\n")
_MINUS = ord("-")
_POINT = ord(".")
_ZERO = ord("0")
_HEX_DIGITS = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)


def _abs_u64(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|v| as uint64, v < 0); exact for every int64 including its minimum."""
    neg = values < 0
    mag = values.astype(np.uint64)
    np.negative(mag, out=mag, where=neg)  # two's complement negation is exact in uint64
    return mag, neg


def write_fixed(out: np.ndarray, values: np.ndarray, int_digits: int, frac_digits: int,
                trim: bool = True) -> None:
    """Render scaled integers as decimals into ``out`` (shape ``(n, width)``, pre-zeroed).

    ``values`` holds ``x * 10**frac_digits``; the text is ``[-]III[.FFF]``: leading integer
    zeros are pads except the units digit, and with ``trim`` trailing fractional zeros (and a
    point with no digit after it) are pads too, so ``1500 / 10**3`` prints ``1.5`` and
    ``3000 / 10**3`` prints ``3``. Without ``trim`` all ``frac_digits`` digits are kept.

    Parameters
    ----------
    out : ndarray of uint8, shape (n, 1 + int_digits + (1 + frac_digits if frac_digits else 0))
        Destination slot (a column slice of the chunk matrix is fine).
    values : ndarray of int64 or uint64, shape (n,)
        Scaled values; unsigned 64-bit input is taken as non-negative.
    """
    n = values.shape[0]
    if n == 0:
        return
    if values.dtype == np.uint64:
        mag, neg = values.copy(), np.zeros(n, dtype=bool)
    else:
        mag, neg = _abs_u64(values.astype(np.int64, copy=False))
    total = int_digits + frac_digits
    digits = np.empty((n, total), dtype=np.uint8)
    ten = np.uint64(10)
    for j in range(total - 1, -1, -1):
        # floor division by a scalar is ~10x faster than np.divmod (numpy's libdivide path)
        quot = mag // ten
        digits[:, j] = mag - quot * ten
        mag = quot
    if np.any(mag):
        raise ValueError("value wider than its slot (int_digits too small)")
    out[:, 0] = np.where(neg, _MINUS, PAD)
    ipart = digits[:, :int_digits]
    shown = np.logical_or.accumulate(ipart != 0, axis=1)
    shown[:, -1] = True
    out[:, 1:1 + int_digits] = np.where(shown, ipart + _ZERO, PAD)
    if frac_digits:
        fpart = digits[:, int_digits:]
        if trim:
            fshown = np.logical_or.accumulate((fpart != 0)[:, ::-1], axis=1)[:, ::-1]
            out[:, 1 + int_digits] = np.where(fshown[:, 0], _POINT, PAD)
            out[:, 2 + int_digits:] = np.where(fshown, fpart + _ZERO, PAD)
        else:
            out[:, 1 + int_digits] = _POINT
            out[:, 2 + int_digits:] = fpart + _ZERO


def fixed_width(int_digits: int, frac_digits: int) -> int:
    """Slot width of :func:`write_fixed`."""
    return 1 + int_digits + (1 + frac_digits if frac_digits else 0)


def write_repr(out: np.ndarray, values: np.ndarray) -> None:
    """Shortest ``repr`` of float64 values (numpy's), e.g. ``0.1``, ``1e-05``, ``nan``."""
    width = out.shape[1]
    text = values.astype(f"S{width}")
    out[:, :] = text.view(np.uint8).reshape(len(values), width)


def write_hex(out: np.ndarray, values: np.ndarray, nibbles: int) -> None:
    """Upper-case hex of unsigned integers, ``nibbles`` digits with leading zeros kept."""
    v = values.astype(np.uint64, copy=False)
    for j in range(nibbles):
        shift = np.uint64(4 * (nibbles - 1 - j))
        out[:, j] = _HEX_DIGITS[((v >> shift) & np.uint64(0xF)).astype(np.intp)]


def write_hex_bytes(out: np.ndarray, data: np.ndarray, lengths: np.ndarray) -> None:
    """Hex of payload bytes (``data`` shape (n, 8)), only the first ``lengths`` bytes."""
    n, nbytes = data.shape
    hi = _HEX_DIGITS[(data >> 4).astype(np.intp)]
    lo = _HEX_DIGITS[(data & 0xF).astype(np.intp)]
    keep = np.arange(nbytes)[None, :] < lengths[:, None]
    out[:, 0:2 * nbytes:2] = np.where(keep, hi, PAD)
    out[:, 1:2 * nbytes:2] = np.where(keep, lo, PAD)


def compact(matrix: np.ndarray) -> np.ndarray:
    """The bytes of ``matrix`` without its pads, row after row (a 1-D uint8 array)."""
    flat = matrix.reshape(-1)
    return flat[flat != PAD]
