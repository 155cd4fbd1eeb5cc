"""numba twins of the scalar helpers of :mod:`ecu.fixed_point` that the compiled kernels
share (:mod:`ecu.controller_kernel`, :mod:`ecu.classifier.kernels_nb`); imports numba.

Same integers as the pure helpers for int64 operands whose results fit int64 (each caller
proves that for its own operands). Division by ``//`` on non-negative operands, where floor
and truncation agree. numba's cache does not see a change here from the kernels that call
these (it keys on each kernel's own file): after editing this module, clear the
``__pycache__`` numba files (``*.nbi``, ``*.nbc``) of those kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

I32_MAX = (1 << 31) - 1
I32_MIN = -(1 << 31)
U32_MAX = (1 << 32) - 1


@njit(cache=True, nogil=True)
def sat32(x):
    """:func:`ecu.fixed_point.sat_int32`."""
    if x > I32_MAX:
        return I32_MAX
    if x < I32_MIN:
        return I32_MIN
    return x


@njit(cache=True, nogil=True)
def rshift_round(x, n):
    """:func:`ecu.fixed_point.rshift_round` for ``n >= 1``."""
    return (x + (np.int64(1) << (n - 1))) >> n


@njit(cache=True, nogil=True)
def div(a, b, rounded):
    """:func:`ecu.fixed_point.div_round` (``rounded``) or :func:`ecu.fixed_point.div_trunc`;
    0 for ``b == 0``."""
    if b == 0:
        return 0
    aa = a if a >= 0 else -a
    ab = b if b >= 0 else -b
    q = (aa + (ab // 2 if rounded else 0)) // ab
    return q if (a >= 0) == (b > 0) else -q


@njit(cache=True, nogil=True)
def bit_length(x):
    """``int.bit_length`` of ``x >= 0``."""
    n = 0
    while x > 0:
        x >>= 1
        n += 1
    return n
