"""The paper's Tables 5 and 6 (Kouhi et al. 2024, section 3), transcribed.

Rows in the paper's order (case 1..18): body mass and inertia +30 / +15 / 0 %, tyre stiffness
+-40 / +-20 / 0 %, noise sigma 0.05 / 0.2 m/s^2; each with the estimated level and the
classifier error (the minimum ISO cost, Eq. 15). The text extraction glued the case number
to the error ("14.11." is error 14.1 of case 1); the values below were split by hand and
checked against the prose (failed cases 1, 2, 7, 8 in Table 5 and 2, 4, 8, 10 in Table 6;
Un1..Un4 errors 0.45 / 0.62 / 2.04 / 2.2 axle and 1.36 / 1.65 / 2.21 / 4.83 body).
The paper gives one row per "+-X %": which sign it ran is not stated.
"""

from __future__ import annotations

from dataclasses import dataclass

LEVEL_NAMES = "ABCDEFGH"


@dataclass(frozen=True)
class PaperRow:
    """One row of Table 5 or 6: ``tyre_pct`` is the magnitude of the paper's "+-" change."""

    case: int
    body_mass_pct: float
    tyre_pct: float
    sigma_mps2: float
    level: str
    error: float

    @property
    def failed(self) -> bool:
        """The paper's "(failed)": an estimated level other than the true C."""
        return self.level != "C"


def _rows(data: list[tuple[str, float]]) -> tuple[PaperRow, ...]:
    out = []
    n = 0
    for mass in (30.0, 15.0, 0.0):
        for tyre in (40.0, 20.0, 0.0):
            for sigma in (0.05, 0.2):
                level, err = data[n]
                n += 1
                out.append(PaperRow(case=n, body_mass_pct=mass, tyre_pct=tyre, sigma_mps2=sigma,
                                    level=level, error=err))
    return tuple(out)


#: Table 5, accelerometer on the (front) axle.
TABLE5 = _rows([
    ("D", 14.1), ("D", 14.4), ("C", 3.1), ("C", 3.71), ("C", 0.8), ("C", 1.59),
    ("B", 13.0), ("B", 13.5), ("C", 2.2), ("C", 2.56), ("C", 0.62), ("C", 0.83),
    ("C", 9.91), ("C", 10.2), ("C", 2.04), ("C", 2.17), ("C", 0.45), ("C", 0.54),
])

#: Table 6, accelerometer on the body at the centre of mass (P1).
TABLE6 = _rows([
    ("C", 9.05), ("B", 44.56), ("C", 5.12), ("B", 38.80), ("C", 3.91), ("C", 26.94),
    ("C", 6.48), ("D", 22.44), ("C", 4.83), ("B", 17.85), ("C", 1.65), ("C", 14.74),
    ("C", 2.42), ("C", 13.17), ("C", 2.21), ("C", 11.08), ("C", 1.36), ("C", 8.02),
])

PAPER_TABLES = {"axle": TABLE5, "body": TABLE6}

#: The paper's uncertainty sets of Figures 11-14: (mass %, tyre %, sigma m/s^2) and the
#: classifier errors it reports for them (axle, body).
UNCERTAINTY_SETS = {
    "Un1": ((0.0, 0.0, 0.05), (0.45, 1.36)),
    "Un2": ((15.0, 0.0, 0.05), (0.62, 1.65)),
    "Un3": ((0.0, 20.0, 0.05), (2.04, 2.21)),
    "Un4": ((15.0, 20.0, 0.05), (2.2, 4.83)),
}
#: Figure number of each set.
FIGURE_OF_SET = {"Un1": 11, "Un2": 12, "Un3": 13, "Un4": 14}


def paper_row(sensor: str, body_mass_pct: float, tyre_pct: float, sigma_mps2: float) -> PaperRow:
    """The paper's row for a case (``tyre_pct`` signed; the paper lists the magnitude)."""
    for r in PAPER_TABLES[sensor]:
        if (r.body_mass_pct, r.tyre_pct, r.sigma_mps2) == (body_mass_pct, abs(tyre_pct), sigma_mps2):
            return r
    raise KeyError(f"no paper row for {sensor} m{body_mass_pct:+g}% kt{tyre_pct:+g}% sigma {sigma_mps2:g}")
