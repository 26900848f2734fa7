"""Exact laws of the analytic sensor, measured numerically (fits and bisections on
:func:`~qadasim.sensor.qada.quadrant_areas`, never from the closed forms of
:mod:`qadasim.sensor.laws` they are compared with), and the analytic incidence sweeps.

The laws are measured on the scene's diode and aperture reduced to a thin, windowless plate (gap
and disc kept), so that the closed forms apply; the ray-traced sweeps
(:mod:`.raytraced`) give the slope with its Monte Carlo standard error.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...config import DEG, MM, UM, QADA, Calibration
from ...estimate.imagepoints import eq3, exact_inverse
from ...sensor.laws import areas_along, closed_forms, disc_edge_onset, last_light, straddle_limit
from ...sensor.qada import ratios, ratios_from_direction

__all__ = ["incidence_sweep", "measure_laws", "thick_plate_law"]


def incidence_sweep(rcv: QADA, cal: Calibration, tan_max: float, n: int = 1601,
                    azimuth_deg: float = 0.0) -> dict[str, np.ndarray]:
    """p and image points against incidence along one azimuth, analytic model.

    ============  ================================================================
    rcv, cal      receiver and the eq.-3 calibration
    tan_max       sweep t = tan θ over [−tan_max, tan_max] [-]
    returns       ``t``, ``theta_deg``, ``px``, ``py`` [-], ``area`` (n, 4) [m²],
                  ``xr_pinhole``, ``xr_eq3``, ``xr_exact`` (n, 2) [m] (exact: NaN
                  where not invertible)
    ============  ================================================================
    """
    t = np.linspace(-tan_max, tan_max, n)
    az = azimuth_deg * DEG
    uv = np.stack([t * math.cos(az), t * math.sin(az)], axis=-1)
    areas = areas_along(rcv, t, az)
    px, py = ratios(areas)
    xr_ex, _ = exact_inverse(px, py, rcv, cal)
    return {"t": t, "theta_deg": np.degrees(np.arctan(t)), "px": px, "py": py, "area": areas,
            "xr_pinhole": cal.height * uv, "xr_eq3": eq3(px, py, cal), "xr_exact": xr_ex,
            "azimuth_deg": azimuth_deg}


def measure_laws(rcv: QADA, n: int = 4001, seed: int = 0) -> dict[str, Any]:
    """Measure the exact laws on ``rcv`` numerically and compare them with :func:`closed_forms`.

    Returns a dict of ``{"measured", "closed_form", "rel_error"}`` entries (tangents and slopes
    [-], image scales [-]) plus the gap-law residual over random 2-D spot positions [-]."""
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
    out: dict[str, Any] = {}
    for k, v in meas.items():
        c = cf[k]
        out[k] = {"measured": float(v), "closed_form": float(c), "rel_error": float(abs(v - c) / abs(c))}
    out["slope_intercept"] = float(icpt)
    out["gap_law_max_residual"] = gap_resid
    out["saturation_image_mm"] = {"measured": t_sat * rcv.aperture.height / MM,
                                  "closed_form": 0.5 * (rcv.aperture.side - rcv.diode.gap) / MM}
    # does the disc clip the spot anywhere inside the linear range? worst corner radius (l − g/2)·√2
    a, d = rcv.aperture, rcv.diode
    worst = math.sqrt(2) * (a.side - d.gap / 2)
    out["disc_margin_in_linear_range_um"] = (d.radius - worst) / UM
    out["geometry"] = {"side_mm": a.side / MM, "height_mm": a.height / MM, "gap_um": d.gap / UM,
                       "radius_mm": d.radius / MM}
    return out


def thick_plate_law(rcv: QADA, n: int = 801) -> dict[str, float]:
    """Thick-plate law check: max |p_x − (−2h t/(l − g − T|t|))| inside the straddle range [-]."""
    t_sat = straddle_limit(rcv)
    t = np.linspace(-0.98 * t_sat, 0.98 * t_sat, n)
    px, _ = ratios(areas_along(rcv, t))
    a = rcv.aperture
    law = -2 * a.height * t / (a.side - rcv.diode.gap - a.thickness * np.abs(t))
    return {"max_residual": float(np.max(np.abs(px - law))), "tan_saturation": t_sat,
            "tan_saturation_closed_form": (a.side - rcv.diode.gap) / (2 * a.height + a.thickness)}
