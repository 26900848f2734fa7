"""Exact laws of the analytic sensor, measured numerically (fits and bisections on
:func:`~qadasim.sensor.qada.quadrant_areas`, never from the closed forms of
:mod:`qadasim.sensor.laws` they are compared with), and the analytic incidence sweeps.

The laws are measured on the scene's diode and aperture reduced to a thin, windowless plate (gap
and disc kept), so that the closed forms apply; the ray-traced sweeps
(:mod:`.raytraced`) give the slope with its Monte Carlo standard error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...config import DEG, MM, UM, QADA, Calibration
from ...estimate.imagepoints import eq3, exact_inverse
from ...sensor.laws import areas_along, closed_forms, disc_edge_onset, last_light, straddle_limit
from ...sensor.qada import ratios, ratios_from_direction
from ..common import OMIT, Record

__all__ = ["IncidenceSweep", "LawCheck", "LawGeometry", "Laws", "SaturationImage", "ThickPlateLaw", "incidence_sweep",
           "measure_laws", "thick_plate_law"]


@dataclass(frozen=True)
class IncidenceSweep:
    """p and image points against incidence along one azimuth, analytic model (not in the JSON).

    ============  ================================================================
    name          the receiver variant swept
    azimuth_deg   azimuth of the sweep [deg]
    t             t = tan θ (n,) [-]; ``theta_deg`` θ (n,) [deg]
    px, py        ratios (n,) [-]; ``area`` lit quadrant areas (n, 4) [m²]
    xr_pinhole,   image points (n, 2) [m]: pinhole, eq. 3, exact inverse (NaN where
    xr_eq3,       not invertible)
    xr_exact
    ============  ================================================================
    """

    name: str
    azimuth_deg: float
    t: np.ndarray
    theta_deg: np.ndarray
    px: np.ndarray
    py: np.ndarray
    area: np.ndarray
    xr_pinhole: np.ndarray
    xr_eq3: np.ndarray
    xr_exact: np.ndarray


@dataclass(frozen=True)
class LawCheck(Record):
    """A law measured numerically against its closed form (same unit, tangents and slopes [-]),
    with their relative difference [-]."""

    measured: float
    closed_form: float
    rel_error: float

    @classmethod
    def of(cls, measured, closed_form) -> "LawCheck":
        v, c = float(measured), float(closed_form)
        return cls(v, c, float(abs(v - c) / abs(c)))


@dataclass(frozen=True)
class SaturationImage(Record):
    """Image-point radius at the straddle limit [mm], measured and closed form (l − g)/2."""

    measured: float
    closed_form: float


@dataclass(frozen=True)
class LawGeometry(Record):
    """The law receiver: hole side l [mm], height h_ap [mm], dead gap g [µm], diode radius r [mm]."""

    side_mm: float
    height_mm: float
    gap_um: float
    radius_mm: float


@dataclass(frozen=True)
class ThickPlateLaw(Record):
    """Thick-plate law: max |p_x − (−2h t/(l − g − T|t|))| inside the straddle range [-], the
    measured straddle limit tan θ [-] and its closed form (l − g)/(2h + T) [-]."""

    max_residual: float
    tan_saturation: float
    tan_saturation_closed_form: float


@dataclass(frozen=True)
class Laws(Record):
    """The exact laws of the analytic model (:func:`measure_laws`); ``thick_plate`` and
    ``ideal_tan_saturation`` (the straddle limit of the ideal receiver) are added by the driver.

    ================================  ===========================================================
    slope_abs                         |dp_x/d tanθ| = 2h/(l − g) [-]
    tan_saturation                    straddle limit tanθ = (l − g)/(2h) [-]
    tan_disc_edge, tan_last_light     disc-edge onset and last light (FoV) tanθ [-]
    image_scale_eq3                   eq. 3's image magnification l/(l − g) [-]
    slope_intercept                   intercept of the linear fit [-]
    gap_law_max_residual              max |p − 2·spot/(l − g)| over random 2-D spots [-]
    saturation_image_mm               image radius at the straddle limit [mm]
    disc_margin_in_linear_range_um    r − the worst straddling corner radius [µm] (> 0: no clipping)
    geometry                          the law receiver
    ================================  ===========================================================
    """

    slope_abs: LawCheck
    tan_saturation: LawCheck
    tan_disc_edge: LawCheck
    tan_last_light: LawCheck
    image_scale_eq3: LawCheck
    slope_intercept: float
    gap_law_max_residual: float
    saturation_image_mm: SaturationImage
    disc_margin_in_linear_range_um: float
    geometry: LawGeometry
    thick_plate: ThickPlateLaw | None = field(default=None, metadata=OMIT)
    ideal_tan_saturation: LawCheck | None = field(default=None, metadata=OMIT)

    #: the laws with a closed form, in order
    CHECKS = ("slope_abs", "tan_saturation", "tan_disc_edge", "tan_last_light", "image_scale_eq3")


def incidence_sweep(rcv: QADA, cal: Calibration, tan_max: float, n: int = 1601,
                    azimuth_deg: float = 0.0, name: str = "") -> IncidenceSweep:
    """p and image points against incidence along one azimuth, analytic model: receiver ``rcv``
    (the variant ``name``) read with the eq.-3 calibration ``cal``, t = tan θ over [−tan_max,
    tan_max] [-] in ``n`` steps."""
    t = np.linspace(-tan_max, tan_max, n)
    az = azimuth_deg * DEG
    uv = np.stack([t * math.cos(az), t * math.sin(az)], axis=-1)
    areas = areas_along(rcv, t, az)
    px, py = ratios(areas)
    xr_ex, _ = exact_inverse(px, py, rcv, cal)
    return IncidenceSweep(name, azimuth_deg, t, np.degrees(np.arctan(t)), px, py, areas, cal.height * uv,
                          eq3(px, py, cal), xr_ex)


def measure_laws(rcv: QADA, n: int = 4001, seed: int = 0) -> Laws:
    """Measure the exact laws on ``rcv`` numerically and compare them with :func:`closed_forms`
    (:class:`Laws`; the gap-law residual over random 2-D spot positions)."""
    cf = closed_forms(rcv)
    t_sat = straddle_limit(rcv)
    # linear fit strictly inside the straddle range (the law is exact there, no window needed)
    t = np.linspace(-0.98 * t_sat, 0.98 * t_sat, n)
    px, _ = ratios(areas_along(rcv, t))
    slope, icpt = np.polyfit(t, px, 1)
    # gap law over the whole 2-D straddle square (areas are separable)
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-0.98 * t_sat, 0.98 * t_sat, (2000, 2))
    p = ratios_from_direction(rcv, uv)
    s = rcv.aperture.offset - rcv.aperture.height * uv            # spot centre on the diode
    law = 2 * s / (rcv.aperture.side - rcv.diode.gap)
    gap_resid = float(np.max(np.abs(p - law)))
    sel = np.abs(t) > 0.05 * t_sat
    # eq. 3's magnification with the receiver's own nominal l and h (λ = 1): (l/2)|p| / (h|t|)
    scale = float(np.median((0.5 * rcv.aperture.side * np.abs(px[sel])) / (rcv.aperture.height * np.abs(t[sel]))))
    meas = {"slope_abs": -slope, "tan_saturation": t_sat, "tan_disc_edge": disc_edge_onset(rcv),
            "tan_last_light": last_light(rcv), "image_scale_eq3": scale}
    # does the disc clip the spot anywhere inside the linear range? worst corner radius (l − g/2)·√2
    a, d = rcv.aperture, rcv.diode
    worst = math.sqrt(2) * (a.side - d.gap / 2)
    return Laws(**{k: LawCheck.of(v, cf[k]) for k, v in meas.items()}, slope_intercept=float(icpt),
                gap_law_max_residual=gap_resid,
                saturation_image_mm=SaturationImage(t_sat * rcv.aperture.height / MM,
                                                    0.5 * (rcv.aperture.side - rcv.diode.gap) / MM),
                disc_margin_in_linear_range_um=(d.radius - worst) / UM,
                geometry=LawGeometry(a.side / MM, a.height / MM, d.gap / UM, d.radius / MM))


def thick_plate_law(rcv: QADA, n: int = 801) -> ThickPlateLaw:
    """Thick-plate law check: max |p_x − (−2h t/(l − g − T|t|))| inside the straddle range [-]."""
    t_sat = straddle_limit(rcv)
    t = np.linspace(-0.98 * t_sat, 0.98 * t_sat, n)
    px, _ = ratios(areas_along(rcv, t))
    a = rcv.aperture
    law = -2 * a.height * t / (a.side - rcv.diode.gap - a.thickness * np.abs(t))
    return ThickPlateLaw(float(np.max(np.abs(px - law))), t_sat, (a.side - rcv.diode.gap) / (2 * a.height + a.thickness))
