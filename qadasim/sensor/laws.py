"""Exact laws of the analytic QADA model: closed forms and their numerical measurement.

For a thin square hole of side l at height h over a disc of radius r with dead gap g, a source at
tangent t = tan θ along the x axis puts the spot centre at s = −h·t, and:

======================  ==================================================================
linear (gap) law        p_x = 2·s/(l − g) = −2h·t/(l − g) while the spot straddles the gap;
                        slope |dp/dt| = 2h/(l − g)
saturation              |p_x| = 1 from |s| = (l − g)/2, i.e. |t| = (l − g)/(2h)
disc edge (onset)       the spot's outer corner (|s| + l/2, l/2) leaves the disc:
                        |t| = (√(r² − l²/4) − l/2)/h
last light (FoV)        the spot's nearest lit point (|s| − l/2, g/2) leaves the disc:
                        |t| = (√(r² − g²/4) + l/2)/h
thick plate (T)         spot width l − T|t|: straddling ends at |t| = (l − g)/(2h + T)
point source            an LED at distance D⊥ from the aperture plane magnifies the spot by
                        k = (D⊥ + h)/D⊥: p_x = −2h·t/(k·l − g)
======================  ==================================================================

:func:`closed_forms` gives the formulas; :func:`straddle_limit`, :func:`last_light` and
:func:`disc_edge_onset` measure the same boundaries on :func:`~.qada.quadrant_areas` by bisection,
never from the formulas, so the two can be compared.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import QADA
from .qada import quadrant_areas

__all__ = ["closed_forms", "areas_along", "bisect_boundary", "straddle_limit", "last_light", "disc_edge_onset",
           "point_source_law", "BIG_DIODE_MM"]

BIG_DIODE_MM = 1000.0   # an "infinite" disc: never clips a spot [mm]


def closed_forms(rcv: QADA) -> dict[str, float]:
    """The closed forms of the module docstring for ``rcv`` (thin-plate, windowless laws; the
    thick-plate straddle limit uses its T). Tangents [-], slopes [-] (dp per unit tan θ)."""
    a, d = rcv.aperture, rcv.diode
    l, h, g, r, T = a.side, a.height, d.gap, d.radius, a.thickness
    return {
        "slope_abs": 2 * h / (l - g),
        "tan_saturation": (l - g) / (2 * h + T),
        "tan_disc_edge": (math.sqrt(r * r - l * l / 4) - l / 2) / h,
        "tan_last_light": (math.sqrt(r * r - g * g / 4) + l / 2) / h,
        "image_scale_eq3": l / (l - g),
    }


def areas_along(rcv: QADA, t: np.ndarray, azimuth: float = 0.0) -> np.ndarray:
    """(n, 4) lit quadrant areas [m²] for sources at tangents ``t`` along ``azimuth`` [rad]."""
    t = np.atleast_1d(np.asarray(t, float))
    v = np.stack([t * math.cos(azimuth), t * math.sin(azimuth), np.ones_like(t)], axis=-1)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return quadrant_areas(rcv, v)


def bisect_boundary(pred, lo: float, hi: float, iters: int = 200) -> float:
    """Boundary t* with pred(t) True below it and False above (pred(lo) True, pred(hi) False)."""
    if not pred(lo) or pred(hi):
        return float("nan")
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if pred(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def straddle_limit(rcv: QADA, azimuth: float = 0.0, t_max: float = 20.0) -> float:
    """Largest tan θ (along ``azimuth`` [rad]) with light on all four quadrants [-]."""
    return bisect_boundary(lambda t: bool(np.all(areas_along(rcv, t, azimuth) > 0)), 0.0, t_max)


def last_light(rcv: QADA, azimuth: float = 0.0, t_max: float = 20.0) -> float:
    """Largest tan θ with any light on the diode [-] (the field of view's edge)."""
    return bisect_boundary(lambda t: bool(areas_along(rcv, t, azimuth).sum() > 0), 0.0, t_max)


def disc_edge_onset(rcv: QADA, azimuth: float = 0.0, t_max: float = 20.0) -> float:
    """Smallest tan θ at which the disc edge clips the spot (area below the unclipped one) [-]."""
    big = rcv.model_copy(update={"diode": rcv.diode.model_copy(update={"diameter_mm": BIG_DIODE_MM})})
    rel = lambda t: areas_along(rcv, t, azimuth).sum() >= areas_along(big, t, azimuth).sum() * (1 - 1e-13)
    return bisect_boundary(lambda t: bool(rel(t)), 0.0, t_max)


def point_source_law(rcv: QADA, t: np.ndarray, distance: float) -> np.ndarray:
    """p_x of a thin plate lit by a point source at ``distance`` [m] from the aperture centre, in
    direction tangent ``t`` along x, while the spot straddles [-].

    The central projection from the LED onto the diode plane is a homothety of ratio
    k = (D⊥ + h)/D⊥, D⊥ = distance·cos θ the LED's distance to the aperture plane: the spot centre
    stays at −h·t (as for parallel rays) but its side grows to k·l, so p_x = −2h·t/(k·l − g)."""
    t = np.asarray(t, float)
    a = rcv.aperture
    dperp = distance / np.sqrt(1 + t * t)
    k = (dperp + a.height) / dperp
    return -2 * a.height * t / (k * a.side - rcv.diode.gap)
