"""ISO 8608 road profiles from the paper's first-order (Ornstein-Uhlenbeck) road model.

The paper (Eqs. 5-6) drives the road height with ``q' = -alpha*v*q + w`` in time. Written in
space (``dx = v dt``) the same process is ``dq/dx = -alpha*q + w_x`` and it does not depend on
the speed at all, so a road is generated once, in space, and sampled at the wheel positions
of any speed profile. Its exact discrete form on a grid of step ``ds`` is

    q[k+1] = phi*q[k] + rho*sqrt(1 - phi**2)*xi[k],   phi = exp(-alpha*ds),  xi ~ N(0, 1)

which, at constant speed with ``ds = v*dt``, is term by term the temporal exact discrete form
``phi = exp(-alpha*v*dt)`` of docs/model.md#shaping-filter. Its stationary variance is
``rho**2`` and its one-sided spatial PSD is :func:`psd_first_order_m3`.

The roughness comes from the ISO 8608 class, never from the paper's Table 2 as printed (its
rho values are ten times too large: docs/model.md#roughness-from-the-iso-class): class
``K`` (A=0 .. H=7) has the geometric-mean ``Gd_K(n0) = 16e-6 * 4**K m^3`` at
``n0 = 0.1 cycles/m`` and ``rho`` is chosen so that the first-order PSD passes through
``Gd(n0)`` at ``n0`` (:func:`rho_m_from_gd`).

The package holds one concept a module: ISO classes and roughness (``iso``), segments
(``segments``), generated profiles (``profile``), the reference ``Gd(n0)`` estimate
(``estimate``) and the inputs under the axles (``inputs``). A road is a sequence of
:class:`RoadSegment` (a class or an explicit ``Gd(n0)``, and a length). ``rho`` changes at a segment boundary; the process variance then relaxes from the
old ``rho**2`` to the new one as ``exp(-2*alpha*s)`` (a distance constant of
``1/(2*alpha) = 4.5 m`` at the default alpha), as a real road changing surface does, and the
profile itself stays continuous.

Reproducibility: the draws come from ``numpy.random.Generator(PCG64(seed))`` in a fixed order
(the starting value, then one normal per grid step). The same segments, seed and ``ds_m``
give a bit-identical profile. A different ``ds_m`` gives a different realisation (the
random numbers are consumed per grid step), with the same statistics.
"""

from plant.road.estimate import welch_gd_n0_m3
from plant.road.inputs import axle_inputs, sample_axle_inputs, temporal_road_inputs
from plant.road.iso import (ALPHA_1PM, GD_CLASS_A_M3, LEVEL_NAMES, N0_CYCLES_PER_M, N_LEVELS, WAVINESS,
                            class_bounds_gd_n0_m3, draw_gd_in_class, iso_gd_n0_m3, level_of_gd,
                            psd_first_order_m3, rho_m_from_gd)
from plant.road.profile import DEFAULT_DS_M, DEFAULT_LEAD_IN_M, RoadProfile, generate_road_profile
from plant.road.segments import RoadSegment

__all__ = ["ALPHA_1PM", "DEFAULT_DS_M", "DEFAULT_LEAD_IN_M", "GD_CLASS_A_M3", "LEVEL_NAMES", "N0_CYCLES_PER_M",
           "N_LEVELS", "WAVINESS", "RoadProfile", "RoadSegment", "axle_inputs", "class_bounds_gd_n0_m3",
           "draw_gd_in_class", "generate_road_profile", "iso_gd_n0_m3", "level_of_gd", "psd_first_order_m3",
           "rho_m_from_gd", "sample_axle_inputs", "temporal_road_inputs", "welch_gd_n0_m3"]
