"""Exact analytic QADA model: aperture spot on a four-quadrant circular photodiode.

For a source in camera-frame direction ``v`` (unit, receiver → LED), every ray through the hole is
parallel, so the lit region on the diode is the hole translated along −v:

* thin plate: the hole shifted by −h·(v_x, v_y)/v_z;
* thick plate (thickness T): the intersection of the projections of the hole's top (z = +T/2) and
  bottom (z = −T/2) edges — vignetting;
* window (glass slab of thickness t_w, index n, resting on the diode): inside the glass the ray's
  lateral slope is v_xy / sqrt(n² − |v_xy|²) instead of v_xy / v_z (Snell), which shortens the
  effective focal length by ≈ t_w (1 − 1/n); the slab's Fresnel transmittance (both interfaces,
  s/p averaged, multiple internal reflections neglected, ≈ R² ≈ 0.2 %) scales the power.

Power on quadrant j = E_plane · area(spot ∩ Q_j) · T_window, with E_plane = I(φ) cos ψ / d² the
irradiance on the aperture plane, and Q_j the disc minus the dead-gap strips |x| < g/2, |y| < g/2.
Quadrants: Q1 (+x, +y), Q2 (−x, +y), Q3 (−x, −y), Q4 (+x, −y) in the body frame; the diode centre
sits at −offset from the aperture centre.

The opaque housing only blocks light that would enter under the plate; this model ignores that
light altogether, so the housing does not appear here (the ray tracer models both).

Hood (``receiver.hood``: a square tube of inner side s and height H standing on the plate around
the hole, axes along the body's): a ray from direction v reaches the hole only if it crossed the
tube's top opening, at z = T/2 + H. For a black hood that is one more clipping outline, exactly:
the lit region is the intersection of the hole's shadow(s) with the shadow of the top opening,
shifted by −(T/2 + H + h)·(v_x, v_y)/v_z (with the window's refraction below the plate, as for
the hole). An axis-aligned square hole under the square hood lights a rectangle (the
intersection of the rectangles, then the closed form per quadrant); other holes are clipped as
polygons by the opening's four edges. A reflective hood (``reflectance`` > 0) adds light
reflected by its walls, which is no projection of the hole: the analytic model refuses it
(:class:`~qadasim.errors.OptionsError` naming the key) and the ray tracer models it.
"""
from __future__ import annotations

import numpy as np

from ..config import QADA
from ..errors import OptionsError
from .area import clip_halfplane, quadrant_areas_of, rect_disc_area

__all__ = ["mirror_symmetric", "quadrant_powers", "spot_polygons", "linear_range", "ratios", "ratio_stderr", "ratios_from_direction", "QUADRANT_SIGNS",
           "window_transmittance", "hole_vertices", "check_analytic"]

#: (sign_x, sign_y) of each quadrant Q1..Q4
QUADRANT_SIGNS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)


def hole_vertices(rcv: QADA, bottom: bool = False) -> np.ndarray:
    """(K, 2) CCW outline of the hole in the body frame [m], on top of the plate (or at its
    ``bottom``): the shape's own (:meth:`qadasim.config.Aperture.outline`)."""
    return rcv.aperture.outline(bottom)


def _shift(rcv: QADA, v: np.ndarray, z0: float) -> np.ndarray:
    """Lateral displacement on the diode plane of a ray leaving height z0 (body frame) along −v [m]."""
    h = rcv.aperture.height
    vxy, vz = v[..., :2], v[..., 2:3]
    if rcv.window is None:
        return -(z0 + h) * vxy / vz
    tw, n = rcv.window.thickness, rcv.window.refractive_index
    sin2 = np.sum(vxy * vxy, axis=-1, keepdims=True)
    return -(z0 + h - tw) * vxy / vz - tw * vxy / np.sqrt(n * n - sin2)


def window_transmittance(rcv: QADA, cos_theta: np.ndarray) -> np.ndarray:
    """Fresnel power transmittance of the window slab (unpolarized, two interfaces) [-]."""
    if rcv.window is None or not rcv.window.fresnel:
        return np.ones_like(cos_theta)
    n = rcv.window.refractive_index
    ci = np.clip(cos_theta, 0.0, 1.0)
    ct = np.sqrt(1.0 - (1.0 - ci * ci) / (n * n))
    rs = ((ci - n * ct) / (ci + n * ct)) ** 2
    rp = ((n * ci - ct) / (n * ci + ct)) ** 2
    return 0.5 * ((1 - rs) ** 2 + (1 - rp) ** 2)


def check_analytic(rcv: QADA) -> None:
    """OptionsError (one line, naming the key) when the analytic model is not exact for ``rcv``:
    a hood with reflective inner walls."""
    hd = rcv.hood
    if hd.enabled and hd.reflectance > 0:
        raise OptionsError(f"receiver.hood.reflectance: {hd.reflectance:g} > 0 — the analytic model is exact only "
                           "for a black hood (light reflected by its walls is no projection of the hole); use engine "
                           "'raytrace', or engine 'hybrid' with direct = 'raytrace'")


def _hood(rcv: QADA, v: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre (B, 2) [m, diode-plane coordinates before the diode's rotation] and half side [m] of
    the shadow of the hood's top opening, or None without a hood."""
    hd = rcv.hood
    if not hd.enabled:
        return None
    return _shift(rcv, v, rcv.hood_z) + rcv.aperture.offset, 0.5 * hd.inner_side_of(rcv.aperture)


def mirror_symmetric(rcv: QADA) -> bool:
    """The receiver is its own mirror image in x → −x and in y → −y (quadrants swapped): a centred
    hole whose outlines are (to rounding), an unrotated diode; a hood is centred on the hole."""
    a = rcv.aperture
    if rcv.diode.rotation or np.any(np.asarray(a.offset) != 0):
        return False
    for o in (a.outline(), a.outline(bottom=True)):
        tol = 1e-12 * np.max(np.abs(o))
        for m in ((-1.0, 1.0), (1.0, -1.0)):
            d = np.linalg.norm((o * m)[:, None] - o[None], axis=-1)
            if np.max(np.min(d, axis=1)) > tol:
                return False
    return True


def _axis_aligned(rcv: QADA) -> bool:
    return rcv.aperture.axis_aligned and rcv.diode.rotation == 0


def spot_polygons(rcv: QADA, v: np.ndarray) -> np.ndarray:
    """Lit region on the diode plane, in diode (quadrant-axis) coordinates, for directions ``v`` (B, 3).

    Returns (B, K, 2) convex polygons [m] (padded, see :mod:`qadasim.sensor.area`).
    """
    check_analytic(rcv)
    a = rcv.aperture
    hole = hole_vertices(rcv) + a.offset
    poly = hole[None] + _shift(rcv, v, +0.5 * a.thickness)[:, None, :]
    if a.thickness > 0:
        bot = (hole_vertices(rcv, bottom=True) + a.offset)[None] + _shift(rcv, v, -0.5 * a.thickness)[:, None, :]
        K = bot.shape[1]
        for k in range(K):  # clip by the bottom outline's edges (CCW: inside is to the left)
            p, q = bot[:, k], bot[:, (k + 1) % K]
            e = q - p
            nrm = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward normal of a CCW edge
            poly = clip_halfplane(poly, nrm, np.einsum("bj,bj->b", nrm, p))
    hood = _hood(rcv, v)
    if hood is not None:  # the shadow of the hood's top opening: |x − c_x| ≤ s/2, |y − c_y| ≤ s/2
        c, hh = hood
        for k, sgn in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
            nrm = np.zeros(2)
            nrm[k] = sgn
            poly = clip_halfplane(poly, nrm, sgn * c[:, k] + hh)
    if rcv.diode.rotation:  # body axes → quadrant axes
        c, s = np.cos(rcv.diode.rotation), np.sin(rcv.diode.rotation)
        poly = poly @ np.array([[c, -s], [s, c]])
    return poly


def _quadrant_areas_rect(rcv: QADA, v: np.ndarray) -> np.ndarray:
    a = rcv.aperture
    hs = 0.5 * a.side
    r, g2 = rcv.diode.radius, 0.5 * rcv.diode.gap
    s_top = _shift(rcv, v, +0.5 * a.thickness) + a.offset
    s_bot = _shift(rcv, v, -0.5 * a.thickness) + a.offset if a.thickness > 0 else s_top
    lo = np.maximum(s_top, s_bot) - hs
    hi = np.minimum(s_top, s_bot) + hs
    hood = _hood(rcv, v)
    if hood is not None:  # intersect with the top opening's shadow (a product of intervals too)
        c, hh = hood
        lo = np.maximum(lo, c - hh)
        hi = np.minimum(hi, c + hh)
    x0, y0, x1, y1 = lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]
    big = 2 * r
    out = np.empty((v.shape[0], 4))
    for j, (sx, sy) in enumerate(QUADRANT_SIGNS):
        qx0, qx1 = (g2, big) if sx > 0 else (-big, -g2)
        qy0, qy1 = (g2, big) if sy > 0 else (-big, -g2)
        out[:, j] = rect_disc_area(np.maximum(x0, qx0), np.minimum(x1, qx1),
                                   np.maximum(y0, qy0), np.minimum(y1, qy1), r)
    return out


def _quadrant_areas_poly(rcv: QADA, v: np.ndarray) -> np.ndarray:
    poly = spot_polygons(rcv, v)
    r, g2 = rcv.diode.radius, 0.5 * rcv.diode.gap
    out = np.zeros((v.shape[0], 4))
    # a spot wholly on the disc needs no disc clipping; one wholly off it gets nothing (its
    # bounding circle about the vertices' mean misses the disc); the rest is clipped to the disc
    inside = np.max(np.einsum("bkj,bkj->bk", poly, poly), axis=1) <= r * r
    m = poly.mean(axis=1)
    reach = np.sqrt(np.max(np.sum((poly - m[:, None]) ** 2, axis=-1), axis=1))
    edge = ~inside & (np.linalg.norm(m, axis=1) - reach < r)
    if inside.any():
        out[inside] = quadrant_areas_of(poly[inside], g2)
    if edge.any():
        out[edge] = quadrant_areas_of(poly[edge], g2, r)
    return out


def quadrant_areas(rcv: QADA, v: np.ndarray, method: str = "auto") -> np.ndarray:
    """Lit area on each quadrant (B, 4) [m²] for unit directions ``v`` (B, 3) with v_z > 0.

    ``method``: ``"rect"`` (closed form, unrotated square holes), ``"polygon"`` (general), ``"auto"``.
    """
    check_analytic(rcv)
    v = np.asarray(v, float).reshape(-1, 3)
    if method == "auto":
        method = "rect" if _axis_aligned(rcv) else "polygon"
    if method == "rect":
        if not _axis_aligned(rcv):
            raise ValueError("method='rect' needs an unrotated square aperture")
        return _quadrant_areas_rect(rcv, v)
    return _quadrant_areas_poly(rcv, v)


def quadrant_powers(rcv: QADA, v: np.ndarray, e_plane: np.ndarray, method: str = "auto") -> np.ndarray:
    """Optical power on each quadrant [W].

    ============  =========================================
    rcv           QADA receiver
    v             (..., 3) unit directions receiver → LED, camera frame [-]; v_z ≤ 0 gives 0
    e_plane       (...) irradiance on the aperture plane, I cos ψ / d² [W/m²]
    returns       (..., 4) power on Q1..Q4 [W]
    ============  =========================================
    """
    check_analytic(rcv)
    v = np.asarray(v, float)
    shape = v.shape[:-1]
    vf = v.reshape(-1, 3)
    front = vf[:, 2] > 1e-12
    areas = np.zeros((vf.shape[0], 4))
    if front.any():
        areas[front] = quadrant_areas(rcv, vf[front], method)
    T = window_transmittance(rcv, vf[:, 2])
    P = areas * (np.asarray(e_plane, float).reshape(-1) * T)[:, None]
    return P.reshape(shape + (4,))


def linear_range(rcv: QADA, v: np.ndarray) -> np.ndarray:
    """(...) True where the spot of unit directions ``v`` (..., 3) lies wholly on the diode and
    straddles both dead gaps: the range where the ratios follow the spot linearly (eq. (3)'s law;
    outside it the quadrant ratios saturate or the disc edge bends them)."""
    v = np.asarray(v, float)
    shape = v.shape[:-1]
    vf = v.reshape(-1, 3)
    out = np.zeros(vf.shape[0], bool)
    front = vf[:, 2] > 1e-12
    if front.any():
        poly = spot_polygons(rcv, vf[front])
        g2, r = 0.5 * rcv.diode.gap, rcv.diode.radius
        lo, hi = poly.min(axis=1), poly.max(axis=1)
        out[front] = (np.all(lo < -g2, axis=1) & np.all(hi > g2, axis=1)
                      & (np.max(np.linalg.norm(poly, axis=-1), axis=1) <= r))
    return out.reshape(shape)


def ratios(power: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadrant ratios (eqs. 1–2 on noise-free powers): p_x = (Q1+Q4−Q2−Q3)/ΣQ, p_y = (Q1+Q2−Q3−Q4)/ΣQ.

    ``power`` (..., 4) [W] → (p_x, p_y) (...) [-]; NaN where ΣQ = 0.
    """
    q1, q2, q3, q4 = np.moveaxis(np.asarray(power, float), -1, 0)
    s = q1 + q2 + q3 + q4
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.where(s > 0, (q1 + q4 - q2 - q3) / s, np.nan)
        py = np.where(s > 0, (q1 + q2 - q3 - q4) / s, np.nan)
    return px, py


def ratio_stderr(power: np.ndarray, stderr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """σ(p_x), σ(p_y) (P, L) from per-quadrant powers and standard errors (P, L, 4) [W],
    quadrants taken as independent (σ²(p) = Σ_j ((h_j − p)/S)² σ_j², S the total power)."""
    power, stderr = np.asarray(power, float), np.asarray(stderr, float)
    S = power.sum(-1)
    px, py = ratios(power)
    sx = np.array([1, -1, -1, 1.0])
    sy = np.array([1, 1, -1, -1.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.sum(((sx - px[..., None]) / S[..., None]) ** 2 * stderr**2, axis=-1)
        vy = np.sum(((sy - py[..., None]) / S[..., None]) ** 2 * stderr**2, axis=-1)
    return np.sqrt(vx), np.sqrt(vy)


def ratios_from_direction(rcv: QADA, uv: np.ndarray, method: str = "auto") -> np.ndarray:
    """Noise-free (p_x, p_y) for normalized image coordinates uv = (v_x/v_z, v_y/v_z), shape (..., 2)."""
    uv = np.asarray(uv, float)
    v = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    areas = quadrant_areas(rcv, v.reshape(-1, 3), method).reshape(uv.shape[:-1] + (4,))
    return np.stack(ratios(areas), axis=-1)
