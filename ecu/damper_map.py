"""Inverse CDC damper map in integers: desired force and damper velocity -> current in mA.

The damper (docs/model.md#inverse-map) makes ``F = A_s(i) * g_s(V)`` with the amplitude
``A_s(i) = a0s + a1s*i`` linear in the current and the shape ``g_s(V) = 1 - exp(-x)``,
``x = b0s*|V|/V0s``, ``s`` = rebound (V > 0) or compression (V < 0). The inverse is

    i = clip((F/g - a0s) / a1s, i_min, i_max),   soft end i_max when |V| < deadband,

which the ECU evaluates with one shared ROM table of the *secant* ``s(x) = g(x)/x``
(smooth, 1 at x = 0), so that ``g = s(x)*x`` keeps its relative precision down to small
speeds where a table of ``g`` itself would not. Table step 2^-5 in x over [0, 12]
(385 int32 entries, linear interpolation, relative error of g <= 4e-5); beyond x = 12,
``g = 1`` (true value within 6.2e-6 of it).

Number formats:

- force in: Q15.16 N (int32, LSB 2^-16 N, +-32768 N);
- damper velocity in: Q7.24 m/s (int32, as :mod:`ecu.velocity_q31` produces);
- ``x``: Q8.24 (int32, saturated at 12); rate constants ``b0s/V0s``: Q8.24 per m/s;
- secant table and ``g``: Q2.30 (1.0 = 2^30);
- ``F/g``: Q15.16 N saturated to int32 (a larger quotient clips the current anyway:
  ``|a0s + a1s*i| < 32768 N`` for every current in range);
- ``a0s``, ``a1s``: Q15.16 N and Q15.16 N/A; current out: integer mA.

The table is built at configuration time from the ECU's own copy of the damper
characteristic (:class:`ecu.config.EcuConfig`), never from the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu.config import EcuConfig
from ecu.fixed_point import INT32_MAX, INT32_MIN, div_round

#: Secant table: step 2^-X_STEP_BITS in x, up to X_MAX.
X_STEP_BITS = 5
X_MAX = 12
X_FRAC_BITS = 24
G_FRAC_BITS = 30
FORCE_FRAC_BITS = 16
_X_MAX_Q24 = X_MAX << X_FRAC_BITS
_IDX_SHIFT = X_FRAC_BITS - X_STEP_BITS
# the rounding halves of the three shifts of shape_q30: rshift_round(x, n) == (x + half) >> n for n > 0
_HALF_24, _HALF_IDX, _IDX_MASK = 1 << 23, 1 << (_IDX_SHIFT - 1), (1 << _IDX_SHIFT) - 1


def _q(value: float, frac_bits: int) -> int:
    """Round a float to a Q integer with ``frac_bits`` fractional bits (half away from zero)."""
    return int(math.copysign(math.floor(abs(value) * (1 << frac_bits) + 0.5), value))


def secant_table_q30() -> tuple[int, ...]:
    """``s(x) = (1 - exp(-x))/x`` at ``x = k*2^-5``, k = 0..384, in Q2.30 (s(0) = 1)."""
    n = (X_MAX << X_STEP_BITS) + 1
    out = []
    for k in range(n):
        x = k / (1 << X_STEP_BITS)
        s = 1.0 if k == 0 else -math.expm1(-x) / x
        out.append(_q(s, G_FRAC_BITS))
    return tuple(out)


@dataclass(frozen=True)
class DamperSideQ:
    """One side (rebound or compression) of the map in Q integers.

    Attributes
    ----------
    rate_q24 : int
        ``b0s/V0s`` [1/(m/s)], Q8.24.
    a0_q16 : int
        ``a0s`` [N], Q15.16.
    a1_q16 : int
        ``a1s`` [N/A], Q15.16 (non-zero).
    """

    rate_q24: int
    a0_q16: int
    a1_q16: int


class InverseDamperMapQ:
    """Integer inverse of the CDC damper map with range clipping and a soft-end deadband.

    Parameters
    ----------
    config : EcuConfig
        Supplies ``damper_*``, ``current_min_ma``, ``current_max_ma``, ``damper_deadband_mps``.
    """

    def __init__(self, config: EcuConfig) -> None:
        c = config
        self.rebound = DamperSideQ(rate_q24=_q(c.damper_b0p / c.damper_v0p_mps, X_FRAC_BITS),
                                   a0_q16=_q(c.damper_a0p_n, FORCE_FRAC_BITS),
                                   a1_q16=_q(c.damper_a1p_n_per_a, FORCE_FRAC_BITS))
        self.compression = DamperSideQ(rate_q24=_q(c.damper_b0m / c.damper_v0m_mps, X_FRAC_BITS),
                                       a0_q16=_q(c.damper_a0m_n, FORCE_FRAC_BITS),
                                       a1_q16=_q(c.damper_a1m_n_per_a, FORCE_FRAC_BITS))
        self.current_min_ma = c.current_min_ma
        self.current_max_ma = c.current_max_ma
        self.deadband_q7_24 = _q(c.damper_deadband_mps, 24)
        self.table_q30 = secant_table_q30()
        # each side's zero-force current round(-1000*a0s/a1s) (current_and_saturated_ma), once
        self._zero_force_rebound_ma, self._zero_force_compression_ma = (
            div_round(-1000 * side.a0_q16, side.a1_q16) for side in (self.rebound, self.compression))

    def shape_q30(self, vd_q7_24: int) -> int:
        """``g(V) = 1 - exp(-b0s*|V|/V0s)`` in Q2.30 from the secant table.

        Scaling and rounding: ``x = rate_q24*|V| >> 24`` (int64 product < 2^55 before the
        shift, rounded half up, saturated at ``x = 12``); the table index is ``x >> 19``,
        the interpolation weight the low 19 bits (rounded half up); ``g = s*x >> 24``
        (int64 product < 2^58, rounded half up). Returns 2^30 (g = 1) for ``x >= 12`` and
        0 for ``V = 0``.
        """
        side = self.rebound if vd_q7_24 > 0 else self.compression
        # the three rshift_round calls (ecu.fixed_point) inlined: add the half, shift
        x = (side.rate_q24 * abs(vd_q7_24) + _HALF_24) >> 24
        if x >= _X_MAX_Q24:
            return 1 << G_FRAC_BITS
        k = x >> _IDX_SHIFT
        table = self.table_q30
        s0 = table[k]
        s = s0 + (((table[k + 1] - s0) * (x & _IDX_MASK) + _HALF_IDX) >> _IDX_SHIFT)
        return (s * x + _HALF_24) >> 24

    def current_ma(self, force_q15_16: int, vd_q7_24: int) -> int:
        """Current [mA] that makes the damper produce ``force`` at damper velocity ``vd``.

        The current of :meth:`current_and_saturated_ma` (see there for the scaling).
        """
        return self.current_and_saturated_ma(force_q15_16, vd_q7_24)[0]

    def current_and_saturated_ma(self, force_q15_16: int, vd_q7_24: int) -> tuple[int, bool]:
        """``(current_mA, saturated)`` for ``force`` at damper velocity ``vd``.

        ``i = clip((F/g - a0s)/a1s, i_min, i_max)``; the soft end ``i_max`` when
        ``|vd| < deadband`` (no force possible at V ~ 0) or ``g == 0``. A force of the wrong
        sign (pull in compression, push in rebound) comes out as the soft end too, a force
        beyond the hard end as ``i_min``.

        ``saturated`` tells a genuine saturation of the force request from the designed
        soft end: it is True when the unclipped current lies below ``current_min_ma`` (more
        force than the hardest setting gives at this velocity) or above the zero-force
        current ``-a0s/a1s`` of the side, i.e. beyond what the soft-end request (F ~ 0, as
        at |V| ~ 0) asks for: an active force a semi-active damper cannot make. A request
        softer than the softest setting (between zero force and ``A(i_max)*g``) clips at
        ``i_max`` by physics (docs/model.md#force-map) and is not saturated; neither is the
        deadband/``g == 0`` soft end.

        Scaling and rounding: ``F/g = (F << 30)/g`` in int64 (< 2^61), rounded to nearest
        (halves away from zero) and saturated to int32 (Q15.16 N); ``i_mA =
        round(1000*(F/g - a0s)/a1s)`` in int64 (< 2^43), halves away from zero; then the
        clip to ``[current_min_ma, current_max_ma]``. The zero-force current is
        ``round(-1000*a0s/a1s)`` with the same rounding.
        """
        if abs(vd_q7_24) < self.deadband_q7_24:
            return self.current_max_ma, False
        g = self.shape_q30(vd_q7_24)
        if g <= 0:
            return self.current_max_ma, False
        side = self.rebound if vd_q7_24 > 0 else self.compression
        # sat_int32(div_round(force << 30, g)) inlined for the g > 0 here: halves away from zero
        num, half = force_q15_16 << G_FRAC_BITS, g >> 1
        fg_q16 = (num + half) // g if num >= 0 else -((half - num) // g)
        fg_q16 = INT32_MAX if fg_q16 > INT32_MAX else INT32_MIN if fg_q16 < INT32_MIN else fg_q16
        i_ma = div_round(1000 * (fg_q16 - side.a0_q16), side.a1_q16)
        if i_ma < self.current_min_ma:
            return self.current_min_ma, True
        if i_ma > self.current_max_ma:
            zero_force_ma = self._zero_force_rebound_ma if vd_q7_24 > 0 else self._zero_force_compression_ma
            return self.current_max_ma, i_ma > zero_force_ma
        return i_ma, False

    def memory_bytes(self) -> dict[str, int]:
        """Bytes a C port needs: ROM = secant table (int32) + six side constants + limits."""
        return {"ram": 0, "rom": 4 * len(self.table_q30) + 4 * 6 + 4 * 3}
