"""The seed paper's stated numbers (Aparicio-Esteve et al., Sensors 2021, §5–6), as data.

The simulated figures are read off CDFs in the text (§5). How each statement is compared with a
simulation is fixed here, before any run: a bound ("below 10 cm", "less than 3 cm in 90 % of
cases") is compared with the 90th percentile of the absolute error, a level ("the absolute error
related to z is 3 cm") with its median, over every pose, orientation and realization of the
figure's campaign. A simulation *matches* a figure when ours / paper lies in [1/1.5, 1.5].

The EPnP figures are the paper's implementation's: its z ≈ 30 cm and γ ≈ 10° are what an EPnP
without a planar branch gives on four coplanar LEDs (docs/conventions.md §4); qadasim's EPnP has
that branch. They are listed and compared like the others, and counted apart.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Claim", "CLAIMS", "QUALITATIVE", "TABLE2", "TABLE2_POINTS_TEXT", "PAPER_CALIBRATION", "MATCH"]

#: a figure matches when ours / paper lies in [1/MATCH, MATCH]
MATCH = 1.5


@dataclass(frozen=True)
class Claim:
    """One stated number: ``figure``, ``study`` (``fig3-6`` | ``fig10``), ``algorithm``,
    ``quantity`` (x, y, z [cm]; alpha, beta, gamma [deg]), ``relation`` ("<" a bound, "≈" a level),
    ``value``, ``unit``, ``statistic`` it is compared with (``p90`` | ``median``)."""

    figure: str
    study: str
    algorithm: str
    quantity: str
    relation: str
    value: float
    unit: str
    statistic: str

    def to_json(self) -> dict:
        return asdict(self)


def _fig36(alg: str, xy: float, z: float, ab: float, g: float) -> list[Claim]:
    f = "Figs. 3–6"
    return [Claim(f, "fig3-6", alg, "x", "<", xy, "cm", "p90"), Claim(f, "fig3-6", alg, "y", "<", xy, "cm", "p90"),
            Claim(f, "fig3-6", alg, "z", "≈", z, "cm", "median"),
            Claim(f, "fig3-6", alg, "alpha", "<", ab, "deg", "p90"), Claim(f, "fig3-6", alg, "beta", "<", ab, "deg", "p90"),
            Claim(f, "fig3-6", alg, "gamma", "≈", g, "deg", "median")]


#: §5: "The errors in the estimation of the 2D coordinates (x and y) are below 10 cm for the IPPE and
#: EPnP algorithms and below 20 cm for the RPnP algorithm. ... z is 3 cm, 7 cm and 30 cm for the
#: IPPE, RPnP and EPnP ... α and β are below 1.5° for the IPPE and EPnP algorithms, whereas the
#: errors are below 4° for RPnP ... γ are 0.2°, 0.4° and 10° for IPPE, RPnP and EPnP". Fig. 10: "For
#: IPPE, ... x and y are below 10 cm, and ... z is less than 3 cm in 90% of cases ... α and β are
#: below 1.5° for 90% of the cases, whereas γ is below 0.2° also for 90% of the cases."
CLAIMS: list[Claim] = [
    *_fig36("ippe", 10.0, 3.0, 1.5, 0.2),
    *_fig36("rpnp", 20.0, 7.0, 4.0, 0.4),
    *_fig36("epnp", 10.0, 30.0, 1.5, 10.0),
    *[Claim("Fig. 10", "fig10", "ippe", q, "<", v, u, "p90")
      for q, v, u in (("x", 10.0, "cm"), ("y", 10.0, "cm"), ("z", 3.0, "cm"), ("alpha", 1.5, "deg"),
                      ("beta", 1.5, "deg"), ("gamma", 0.2, "deg"))],
]

#: the paper's qualitative statements, checked by :mod:`qadasim.study.reproduce.run`
QUALITATIVE = {
    "corners": "Figs. 3–5 (γ = 120°): errors grow with the distance to the transmitters, slightly higher "
               "in the corners",
    "points": "Figs. 7–9: points 3, 6, 7, 8 and 9 (corners) have slightly higher errors than points 1, 2, 4 "
              "and 5 (centre)",
    "similar": "Figs. 7–9: the errors are similar to those of Fig. 6",
    "ippe_best": "Figs. 7–9 and 10: IPPE gives the best results",
}

#: §6, Table 2 "Total" row: mean, median and standard deviation of the absolute errors (cm, deg)
TABLE2 = {
    "mean": {"x": 4.33, "y": 3.51, "z": 28.90, "alpha": 5.36, "beta": 8.53, "gamma": 6.87},
    "median": {"x": 4.08, "y": 3.22, "z": 30.86, "alpha": 4.92, "beta": 11.92, "gamma": 6.71},
    "std": {"x": 1.84, "y": 1.17, "z": 19.80, "alpha": 3.07, "beta": 4.22, "gamma": 0.63},
}

TABLE2_POINTS_TEXT = ("Three points (Fig. 12): points 1 and 2 'located near the corners of the room', point 3 "
                      "'near the centre'; γ ∈ {0°, 120°, 210°, 300°} (the table's rows say 240° where the text "
                      "says 210°), 50 realizations each, outliers beyond 3σ removed")

#: §6: the experiment's calibrated eq. (3)
PAPER_CALIBRATION = {"focal_scale": 1.25, "skew_rad": 0.1, "center_mm": (0.055, -0.035), "side_mm": 2.75,
                     "height_mm": 2.55}
