"""Image points from quadrant ratios: eq. (3), its inverse, and the exact inverse of the sensor model.

Eq. (3) (seed paper), with l the aperture side, λ the focal-length ratio, δ the skew and (x_c, y_c)
the optical centre::

    [x_r, y_r] = −(l/2)·λ·[p_x + δ p_y, −δ p_x + p_y] + [x_c, y_c]

It is exact for an ideal square spot fully inside a gap-free diode (p = 2·spot/l, spot = −x_r).
:func:`exact_inverse` instead solves ``ratios(u, v) = p`` for the normalized direction (u, v) with
the exact analytic QADA model (gap, disc edge, thick plate, window), by vectorised Newton
iterations started from eq. (3); it removes the linearisation error wherever the map is invertible
and returns NaN (``converged = False``) where it is not (saturation, spot off the diode).
"""
from __future__ import annotations

import numpy as np

from ..config import QADA, Calibration
from ..sensor.qada import ratios_from_direction

__all__ = ["eq3", "eq3_inverse", "exact_inverse", "image_sigma", "INVERSES", "SATURATION_SIGMAS"]

#: the ways ratios become image points: eq. (3), or the exact inverse of the analytic sensor model
INVERSES = ("eq3", "exact")


def eq3(px, py, cal: Calibration) -> np.ndarray:
    """Image points (..., 2) [m] from ratios ``px, py`` (...) [-] by eq. (3)."""
    px, py = np.asarray(px, float), np.asarray(py, float)
    k = -0.5 * cal.side * cal.focal_scale
    d = cal.skew_rad
    return np.stack([k * (px + d * py), k * (-d * px + py)], axis=-1) + cal.center


def eq3_inverse(xr: np.ndarray, cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Ratios (p_x, p_y) [-] that eq. (3) maps to image points ``xr`` (..., 2) [m]."""
    q = (np.asarray(xr, float) - cal.center) / (-0.5 * cal.side * cal.focal_scale)
    d = cal.skew_rad
    det = 1.0 + d * d  # inverse of [[1, d], [-d, 1]]
    px = (q[..., 0] - d * q[..., 1]) / det
    py = (d * q[..., 0] + q[..., 1]) / det
    return px, py


def _inside(r: np.ndarray) -> np.ndarray:
    """Where the model's ratios ``r`` (n, 2) are strictly inside (−1, 1): the spot straddles both
    gaps, so the map is invertible there (its Jacobian vanishes where a ratio saturates)."""
    return np.all(np.isfinite(r), axis=1) & np.all(np.abs(r) < 1.0, axis=1)


#: halvings of a Newton step (and of a start that lies where a ratio saturates) at most
HALVINGS = 40


def exact_inverse(px, py, rcv: QADA, cal: Calibration, tol: float = 1e-12, max_iter: int = 60,
                  step: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Invert the exact analytic sensor model.

    ============  =========================================================
    px, py        (...) measured ratios [-]
    rcv           the QADA whose physics produced the ratios
    cal           calibration: its ``height`` [m] scales the result to eq.-4 image points
    tol           convergence tolerance on |ratios(u) − p| [-]
    returns       image points (..., 2) [m] (eq. 4 convention, ``h_ap·u``; NaN if not converged)
                  and a (...) bool ``converged``
    ============  =========================================================

    Any p strictly inside (−1, 1)² that the model produces is inverted: the start (eq. (3) with
    the receiver's geometry) is pulled towards the centre until the spot straddles both gaps,
    and each Newton step is halved until it lowers the residual without leaving that region.
    A straddling spot of a round hole or a thick plate otherwise starts (or steps) where one
    ratio saturates, the Jacobian is singular and the point was lost (issue 23.9).
    """
    px, py = np.asarray(px, float), np.asarray(py, float)
    shape = np.broadcast(px, py).shape
    p = np.stack(np.broadcast_arrays(px, py), axis=-1).reshape(-1, 2)
    # eq. (3) with the receiver's true geometry as a start: spot = offset − h·u, p ≈ 2·spot/(l − g)
    a = rcv.aperture
    u0 = a.offset / a.height          # the direction whose spot is centred on the hole's offset
    u = (a.offset - 0.5 * (a.side - rcv.diode.gap) * p) / a.height
    good = np.all(np.isfinite(p), axis=1) & np.all(np.abs(p) < 1.0, axis=1)
    u[~good] = u0
    r = np.full_like(p, np.nan)
    if good.any():
        r[good] = ratios_from_direction(rcv, u[good])
    for _ in range(HALVINGS):           # a start where a ratio saturates: towards the centre
        out = np.flatnonzero(good & ~_inside(r))
        if not len(out):
            break
        u[out] = u0 + 0.5 * (u[out] - u0)
        r[out] = ratios_from_direction(rcv, u[out])
    good &= _inside(r)
    done = np.zeros(len(p), bool)
    for _ in range(max_iter):
        act = np.flatnonzero(good & ~done)
        if not len(act):
            break
        ua = u[act]
        f = r[act] - p[act]
        J = np.empty((len(act), 2, 2))
        for j in range(2):
            e = np.zeros(2)
            e[j] = step
            J[:, :, j] = (ratios_from_direction(rcv, ua + e) - ratios_from_direction(rcv, ua - e)) / (2 * step)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        ok = np.abs(det) > 1e-12
        du = np.zeros_like(ua)
        du[ok, 0] = (J[ok, 1, 1] * f[ok, 0] - J[ok, 0, 1] * f[ok, 1]) / det[ok]
        du[ok, 1] = (-J[ok, 1, 0] * f[ok, 0] + J[ok, 0, 0] * f[ok, 1]) / det[ok]
        good[act[~ok]] = False
        # backtracking: the largest step 2^-k that lowers max|f| and keeps both ratios inside
        fa = np.max(np.abs(f), axis=1)
        met = fa < tol                   # converged: this last step only polishes (quadratic)
        done[act[met & ok]] = True
        pend = np.flatnonzero(ok)
        t = 1.0
        for _ in range(HALVINGS):
            if not len(pend):
                break
            un = ua[pend] - t * du[pend]
            rn = ratios_from_direction(rcv, un)
            acc = _inside(rn) & (np.max(np.abs(rn - p[act[pend]]), axis=1) < fa[pend])
            i = act[pend[acc]]
            u[i], r[i] = un[acc], rn[acc]
            pend = pend[~acc]
            t *= 0.5
        good[act[pend[~met[pend]]]] = False     # no step lowers the residual: not invertible here
    conv = good & done
    out = np.where(conv[:, None], cal.height * u, np.nan)
    return out.reshape(shape + (2,)), conv.reshape(shape)


#: a ratio within this many of its σ of ±1 may be saturated: its image coordinate bounds nothing [-]
SATURATION_SIGMAS = 5.0


def image_sigma(px, py, sigma_p, rcv: QADA, cal: Calibration, inverse: str, image_points=None) -> np.ndarray:
    """Expected noise of image points (..., 2) [m] from the ratios' noise ``sigma_p`` (..., 2) [-]
    (e.g. :func:`qadasim.signal.predict_ratio_std`; 0 noise-free), for a residual test.

    * ``"eq3"``: eq. (3) is linear, σ = (l/2)·λ·σ_p (skew neglected, δ ≪ 1), plus its model
      tolerance in quadrature: the slope it assumes differs from the receiver's ((l_eq − g)/h_ap,
      exact for a square spot inside the diode) by a fraction e, so a point |x_r| off the centre is
      off by e·|x_r| before any noise (the 42 µm gap alone: 1.5 %).
    * ``"exact"``: σ through the inverse's local Jacobian at the point (``image_points``, required),
      σ_u = |J⁻¹|·σ_p: it grows where the spot nears the edge of the straddling range.
    * A coordinate whose ratio is within ``SATURATION_SIGMAS`` σ of ±1 (or at it, noise-free) may be
      saturated and bounds nothing: σ = inf (the residual test leaves it out).
    """
    p = np.stack(np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float)), axis=-1)
    sp = np.broadcast_to(np.asarray(sigma_p, float), p.shape)
    half = 0.5 * cal.side * cal.focal_scale
    if inverse == "eq3":
        xr = eq3(p[..., 0], p[..., 1], cal)
        a = rcv.aperture
        own = (a.eq3_side - rcv.diode.gap) / a.height
        given = cal.side * cal.focal_scale * np.hypot(1.0, cal.skew_rad) / cal.height
        e = abs(given / own - 1.0)
        sig = np.sqrt((half * sp) ** 2 + (e * np.abs(xr - cal.center)) ** 2)
    elif inverse == "exact":
        if image_points is None:
            raise ValueError("image_sigma: the exact inverse needs its image points")
        u = np.asarray(image_points, float).reshape(-1, 2) / cal.height
        f = np.isfinite(u).all(axis=1)
        Jinv = np.full((len(u), 2, 2), np.nan)
        if f.any():
            J = np.empty((int(f.sum()), 2, 2))
            for j in range(2):
                d = np.zeros(2)
                d[j] = 1e-7
                J[:, :, j] = (ratios_from_direction(rcv, u[f] + d) - ratios_from_direction(rcv, u[f] - d)) / 2e-7
            with np.errstate(all="ignore"):
                Jinv[f] = np.linalg.pinv(J)
        s2 = sp.reshape(-1, 2) ** 2
        var = np.einsum("nij,nj->ni", Jinv ** 2, s2)            # independent σ_px, σ_py
        sig = cal.height * np.sqrt(var).reshape(p.shape)
    else:
        raise ValueError(f"image_sigma: unknown inverse {inverse!r}; choose one of {', '.join(INVERSES)}")
    sat = ~(np.abs(p) < 1.0 - SATURATION_SIGMAS * sp)
    return np.where(sat & np.isfinite(p), np.inf, sig)
