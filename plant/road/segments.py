"""Road segments: a stretch of one roughness, an ISO class or an explicit ``Gd(n0)``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from dbc.validate import positive
from plant.errors import ParameterError
from plant.road.iso import ALPHA_1PM, _check_level, iso_gd_n0_m3, level_of_gd, rho_m_from_gd


@dataclass(frozen=True)
class RoadSegment:
    """A stretch of road of one roughness: an ISO class or an explicit ``Gd(n0)``.

    Parameters
    ----------
    length_m : float
        Length, m, finite and > 0.
    level : int or str, optional
        ISO class 0..7 (a letter 'A'..'H' is accepted and stored as its int); the segment
        then has the class's geometric-mean ``Gd(n0)``.
    gd_n0_m3 : float, optional
        Explicit displacement PSD at ``n0 = 0.1`` cycles/m, m^3 (e.g. from
        :func:`draw_gd_in_class`); its true level is :func:`level_of_gd` of it.

    Exactly one of ``level`` and ``gd_n0_m3`` is given.
    """

    length_m: float
    level: int | None = None
    gd_n0_m3: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", positive("length_m", self.length_m, ParameterError))
        if (self.level is None) == (self.gd_n0_m3 is None):
            raise ParameterError(
                "exactly one of level and gd_n0_m3 must be given, got "
                f"level={self.level!r}, gd_n0_m3={self.gd_n0_m3!r}")
        if self.level is not None:
            object.__setattr__(self, "level", _check_level(self.level))
        else:
            object.__setattr__(self, "gd_n0_m3", positive("gd_n0_m3", self.gd_n0_m3, ParameterError))

    @property
    def effective_gd_n0_m3(self) -> float:
        """``Gd(n0)`` of the segment, m^3 (the class centre when given by level)."""
        if self.gd_n0_m3 is not None:
            return self.gd_n0_m3
        return iso_gd_n0_m3(self.level)

    @property
    def true_level(self) -> int:
        """ISO class 0..7 of the segment (the truth a classifier is scored against)."""
        if self.level is not None:
            return self.level
        return level_of_gd(self.gd_n0_m3)

    def rho_m(self, alpha_1pm: float = ALPHA_1PM) -> float:
        """Stationary rms road height of the segment, m."""
        return rho_m_from_gd(self.effective_gd_n0_m3, alpha_1pm)


def _check_segments(segments: object) -> tuple[RoadSegment, ...]:
    if isinstance(segments, RoadSegment):
        return (segments,)
    if isinstance(segments, (str, bytes)) or not isinstance(segments, Sequence):
        raise ParameterError(f"segments must be a sequence of RoadSegment, got {type(segments).__name__}")
    if len(segments) == 0:
        raise ParameterError("segments must hold at least one RoadSegment, got none")
    for i, seg in enumerate(segments):
        if not isinstance(seg, RoadSegment):
            raise ParameterError(f"segments[{i}] must be a RoadSegment, got {type(seg).__name__}")
    return tuple(segments)
