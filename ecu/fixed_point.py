"""Fixed-point helpers written the way the C port writes them.

Every function takes and returns Python ``int`` (unbounded), so each one states the C type
it models and what happens at the edges: *saturation* clamps to the type's range (as
CMSIS-DSP's ``__SSAT`` and its ``clip_q63_to_q31`` do), never wraps; *rounding* is named
per function (``rshift_round`` adds half an LSB before an arithmetic shift, which is
CMSIS-DSP's ``ARM_MATH_ROUNDING`` behaviour: ties go towards +inf); *division* truncates
towards zero like C ``/`` (Python ``//`` floors: the classic porting bug).

Logs and exponentials use small ROM tables with linear interpolation:
``log2(x) = msb_index(x) + log2(mantissa)``, the mantissa term from :data:`LOG2_TABLE_Q16`
(65 entries, 1/64 octave), and ``2**y = 2**floor(y) * 2**frac(y)`` from
:data:`EXP2_TABLE_Q30`. Both tables are literals (ROM); tests check them against ``math``.

Vectorised twins (``*_array``) take and return ``numpy.int64`` arrays and give the same
integers element by element; they exist because Python loops over a few hundred FFT bins
per window are slow, not because the C port needs them.
"""

from __future__ import annotations

import numpy as np

INT16_MIN = -(1 << 15)
INT16_MAX = (1 << 15) - 1
UINT16_MAX = (1 << 16) - 1
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
UINT32_MAX = (1 << 32) - 1
INT64_MIN = -(1 << 63)
INT64_MAX = (1 << 63) - 1

#: Q16 fraction bits of the log2 / exp2 helpers.
LOG2_FRAC_BITS = 16
#: ``log2_q16`` of a non-positive argument: the most negative int32 (a C port returns the
#: same sentinel; callers test for it instead of getting -inf).
LOG2_Q16_OF_ZERO = INT32_MIN

#: round(log2(1 + k/64) * 2**16), k = 0..64 (ROM, 65 x uint32 = 260 bytes).
LOG2_TABLE_Q16: tuple[int, ...] = (
    0, 1466, 2909, 4331, 5732, 7112, 8473, 9814, 11136, 12440, 13727, 14996, 16248, 17484,
    18704, 19909, 21098, 22272, 23433, 24579, 25711, 26830, 27936, 29029, 30109, 31178,
    32234, 33279, 34312, 35334, 36346, 37346, 38336, 39316, 40286, 41246, 42196, 43137,
    44068, 44990, 45904, 46809, 47705, 48593, 49472, 50344, 51207, 52063, 52911, 53751,
    54584, 55410, 56229, 57040, 57845, 58643, 59434, 60219, 60997, 61769, 62534, 63294,
    64047, 64794, 65536,
)
#: round(2**(k/64) * 2**30), k = 0..64 (ROM, 65 x uint32 = 260 bytes).
EXP2_TABLE_Q30: tuple[int, ...] = (
    1073741824, 1085434106, 1097253708, 1109202018, 1121280436, 1133490379, 1145833280,
    1158310587, 1170923762, 1183674286, 1196563654, 1209593378, 1222764986, 1236080024,
    1249540052, 1263146652, 1276901417, 1290805962, 1304861917, 1319070932, 1333434672,
    1347954824, 1362633090, 1377471191, 1392470869, 1407633882, 1422962010, 1438457051,
    1454120821, 1469955159, 1485961921, 1502142985, 1518500250, 1535035634, 1551751076,
    1568648537, 1585730000, 1602997467, 1620452965, 1638098541, 1655936265, 1673968228,
    1692196547, 1710623359, 1729250827, 1748081133, 1767116489, 1786359126, 1805811301,
    1825475297, 1845353420, 1865448001, 1885761398, 1906295993, 1927054196, 1948038440,
    1969251188, 1990694927, 2012372174, 2034285470, 2056437387, 2078830522, 2101467502,
    2124350982, 2147483648,
)
#: Bytes of ROM the two tables take in a C port (uint32 entries).
TABLES_ROM_BYTES = 4 * (len(LOG2_TABLE_Q16) + len(EXP2_TABLE_Q30))

_LOG2_T = np.array(LOG2_TABLE_Q16, dtype=np.int64)


# --------------------------------------------------------------------------- saturation
def sat_signed(x: int, bits: int) -> int:
    """Clamp ``x`` to the range of a signed ``bits``-bit integer (no wrap).

    Scaling: none. Saturation: to ``[-2**(bits-1), 2**(bits-1) - 1]`` (``__SSAT``).
    """
    hi = (1 << (bits - 1)) - 1
    lo = -(1 << (bits - 1))
    return hi if x > hi else lo if x < lo else x


def sat_unsigned(x: int, bits: int) -> int:
    """Clamp ``x`` to ``[0, 2**bits - 1]`` (``__USAT``). Scaling: none."""
    hi = (1 << bits) - 1
    return hi if x > hi else 0 if x < 0 else x


def sat_int16(x: int) -> int:
    """Clamp to int16 ``[-32768, 32767]``; scaling none, saturating (q15 range)."""
    return INT16_MAX if x > INT16_MAX else INT16_MIN if x < INT16_MIN else x


def sat_uint16(x: int) -> int:
    """Clamp to uint16 ``[0, 65535]``; scaling none, saturating."""
    return UINT16_MAX if x > UINT16_MAX else 0 if x < 0 else x


def sat_int32(x: int) -> int:
    """Clamp to int32; scaling none, saturating (``clip_q63_to_q31``)."""
    return INT32_MAX if x > INT32_MAX else INT32_MIN if x < INT32_MIN else x


def sat_int64(x: int) -> int:
    """Clamp to int64; scaling none, saturating (a 64-bit accumulator that never wraps)."""
    return INT64_MAX if x > INT64_MAX else INT64_MIN if x < INT64_MIN else x


# --------------------------------------------------------------------------- shifts, division
def rshift_round(x: int, n: int) -> int:
    """Arithmetic right shift by ``n`` with rounding: ``(x + 2**(n-1)) >> n``.

    Scaling: divides by ``2**n``. Rounding: to nearest, ties towards +inf (CMSIS-DSP
    ``ARM_MATH_ROUNDING``); ``n <= 0`` shifts left by ``-n`` exactly. Saturation: none (the
    result always fits the input's type for ``n >= 1``).
    """
    if n <= 0:
        return x << (-n)
    return (x + (1 << (n - 1))) >> n


def rshift_trunc(x: int, n: int) -> int:
    """Arithmetic right shift by ``n`` (C ``>>`` on a signed int): rounds towards -inf.

    Scaling: divides by ``2**n``; ``n <= 0`` shifts left exactly. Saturation: none.
    """
    return x >> n if n >= 0 else x << (-n)


def div_trunc(a: int, b: int) -> int:
    """C integer division ``a / b``: the quotient truncated towards zero.

    Scaling: none. Rounding: towards zero (C99), unlike Python's floor ``//``.
    Saturation: none. ``b == 0`` returns 0, as Cortex-M ``SDIV``/``UDIV`` do with
    ``DIV_0_TRP`` clear, so a guard that slipped never raises inside a cycle.
    """
    if b == 0:
        return 0
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def div_round(a: int, b: int) -> int:
    """``a / b`` rounded to nearest, ties away from zero; ``b == 0`` returns 0.

    Scaling: none. Implemented as ``(|a| + |b|/2) / |b|`` with the sign restored, the usual
    C idiom.
    """
    if b == 0:
        return 0
    q = (abs(a) + abs(b) // 2) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def msb_index(x: int) -> int:
    """Index of the most significant set bit of ``x >= 0`` (``31 - __CLZ(x)``); -1 for 0."""
    return x.bit_length() - 1 if x > 0 else -1


def clz32(x: int) -> int:
    """Count leading zeros of ``x`` as a uint32 (``__CLZ``): 32 for 0. ``x`` is masked."""
    return 32 - (x & UINT32_MAX).bit_length()


def clz64(x: int) -> int:
    """Count leading zeros of ``x`` as a uint64: 64 for 0. ``x`` is masked to 64 bits."""
    return 64 - (x & ((1 << 64) - 1)).bit_length()


# --------------------------------------------------------------------------- products
def mul_q31(a_q31: int, b_q31: int) -> int:
    """Q31 x Q31 -> Q31: ``(a*b) >> 31`` of the 64-bit product, rounded, saturated.

    Scaling: Q31 in and out. Rounding: ``rshift_round`` (ties to +inf). Saturation: int32
    (only ``-1 * -1`` saturates).
    """
    return sat_int32(rshift_round(a_q31 * b_q31, 31))


def mul_q15(a_q15: int, b_q15: int) -> int:
    """Q15 x Q15 -> Q15, rounded (ties to +inf) and saturated to int16."""
    return sat_int16(rshift_round(a_q15 * b_q15, 15))


def mul_shift_round(a: int, b: int, shift: int, bits: int = 32) -> int:
    """``(a*b) >> shift`` of the full product, rounded, saturated to signed ``bits``.

    Scaling: the result has ``frac(a) + frac(b) - shift`` fraction bits. Rounding:
    ``rshift_round``. Saturation: signed ``bits`` (32 or 64 in the ECU).
    """
    return sat_signed(rshift_round(a * b, shift), bits)


# --------------------------------------------------------------------------- log2 / exp2
def log2_q16(x: int) -> int:
    """log2 of a positive integer in Q16.16 (int32), by table with linear interpolation.

    Scaling: result = round-ish(log2(x) * 2**16); an input in a Q format with ``m`` fraction
    bits needs ``- (m << 16)`` by the caller. Method: ``e = msb_index(x)``; the mantissa is
    normalised to 31 bits ``u = x * 2**(30-e)`` (a right shift truncates for ``e > 30``);
    its top 6 fraction bits index :data:`LOG2_TABLE_Q16`, the next 24 interpolate linearly
    with rounding. Error (measured over 3e5 inputs): at most 3.5 LSB of Q16 (5.3e-5) below
    the true log2 (the chord lies below the concave curve) and at most 1 LSB above (the
    rounding of the table entries and of the interpolation), for any x >= 1.
    Saturation: ``x <= 0`` returns :data:`LOG2_Q16_OF_ZERO`; inputs up to 2**64 - 1 fit
    (e <= 63, result < 64 * 2**16).
    """
    if x <= 0:
        return LOG2_Q16_OF_ZERO
    e = x.bit_length() - 1
    u = (x << (30 - e)) if e <= 30 else (x >> (e - 30))
    idx = (u >> 24) & 63
    rem = u & 0xFFFFFF
    t0 = LOG2_TABLE_Q16[idx]
    frac = t0 + (((LOG2_TABLE_Q16[idx + 1] - t0) * rem + (1 << 23)) >> 24)
    return (e << 16) + frac


def log2_q16_array(x: np.ndarray) -> np.ndarray:
    """Element-wise :func:`log2_q16` of an int64 array (values >= 0, < 2**63).

    Same integers as the scalar function; zeros and negatives give
    :data:`LOG2_Q16_OF_ZERO`.
    """
    x = np.asarray(x, dtype=np.int64)
    pos = x > 0
    xs = np.where(pos, x, 1)
    # msb index by binary search on the bit length (6 compare-and-shift steps, as a C
    # port without CLZ would do)
    e = np.zeros(x.shape, dtype=np.int64)
    t = xs.copy()
    for step in (32, 16, 8, 4, 2, 1):
        big = t >= (np.int64(1) << step)
        t = np.where(big, t >> step, t)
        e = e + np.where(big, step, 0)
    u = np.where(e <= 30, xs << np.maximum(30 - e, 0), xs >> np.maximum(e - 30, 0))
    idx = (u >> 24) & 63
    rem = u & 0xFFFFFF
    t0 = _LOG2_T[idx]
    frac = t0 + (((_LOG2_T[idx + 1] - t0) * rem + (1 << 23)) >> 24)
    return np.where(pos, (e << 16) + frac, np.int64(LOG2_Q16_OF_ZERO))


def exp2_q16(y_q16: int, frac_bits: int = 16) -> int:
    """``2**(y_q16 / 2**16)`` as an integer with ``frac_bits`` fraction bits.

    Scaling: input Q16.16 (signed), output ``round(2**y * 2**frac_bits)``. Method: the
    integer part of y is a shift, its top 6 fraction bits index :data:`EXP2_TABLE_Q30` and
    the low 10 bits interpolate linearly (relative error <= 3e-5). Rounding: the final
    shift rounds (ties to +inf). Saturation: int64 (``INT64_MAX`` for large y); results
    below half an LSB are 0.
    """
    ip = y_q16 >> 16
    f = y_q16 & 0xFFFF
    idx = f >> 10
    rem = f & 0x3FF
    t0 = EXP2_TABLE_Q30[idx]
    mant_q30 = t0 + (((EXP2_TABLE_Q30[idx + 1] - t0) * rem + (1 << 9)) >> 10)
    shift = 30 - frac_bits - ip
    if shift <= 0:
        if -shift >= 63:
            return INT64_MAX
        return sat_int64(mant_q30 << (-shift))
    if shift > 62:
        return 0
    return rshift_round(mant_q30, shift)
