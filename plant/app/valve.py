"""The CDC valve's first-order current lag over one integrator step.

The current ``i`` follows the target ``c`` as ``tau*i' = c - i``. Over a step ``dt`` the
half-car is fed the exact mean of that response, ``c + (i0 - c)*(tau/dt)*(1 - e^(-dt/tau))``
(the true average force input of a zero-order-hold target), and ``i`` moves to
``c + (i0 - c)*e^(-dt/tau)``. ``tau = 0`` is an ideal valve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ValveLag:
    """Per-step factors of the lag: ``i' = c + (i - c)*keep``, mean ``c + (i - c)*mean_keep``.

    Attributes
    ----------
    keep : float
        ``e^(-dt/tau)`` (0 for an ideal valve).
    mean_keep : float
        ``(tau/dt)*(1 - e^(-dt/tau))`` (0 for an ideal valve).
    """

    keep: float
    mean_keep: float

    @classmethod
    def design(cls, tau_s: float, dt_s: float) -> "ValveLag":
        """The factors for a valve time constant ``tau_s`` [s] (0: ideal) and a step ``dt_s`` [s]."""
        if tau_s > 0.0:
            keep = math.exp(-dt_s / tau_s)
            return cls(keep, tau_s / dt_s * (1.0 - keep))
        return cls(0.0, 0.0)
