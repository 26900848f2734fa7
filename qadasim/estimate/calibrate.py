"""Calibration of eq. (3) from known poses and measured ratios.

Eq. (3), x_r = a·M(δ)·p + c with a = −(l/2)·λ and M = [[1, δ], [−δ, 1]], inverts to the same
similarity form in the other direction::

    p_x =  A·x_r + B·y_r + C          A = 1 / (a (1 + δ²)),  B = −A·δ
    p_y = −B·x_r + A·y_r + D          (C, D) = −A·M(δ)ᵀ-like terms in (x_c, y_c)

With known poses, x_r (eq. 4) is exact and the noise sits in the measured ratios, so the ratios
are the dependent variable: regressing x_r on noisy p instead would attenuate the slope
(errors-in-variables) and bias λ low. The fit is linear in (A, B, C, D): a closed form with a
unique global minimum, so no branch-and-bound start is needed (the paper used one). Robustness:
saturated ratios (|p| ≥ ``p_max``) are dropped, then iteratively reweighted least squares with
Huber weights tames outliers. Uncertainties: the LS covariance σ̂²(AᵀWA)⁻¹ mapped to (λ, δ, x_c,
y_c) with the Jacobian of the inversion (delta method).

Identifiability: only l·λ/h_ap, δ and (x_c, y_c)/h_ap are observable from image points, so l and
h_ap are held at the calibration's values and λ absorbs any scale error (aperture side, height,
dead gap, window); fitting h_ap instead gives h_ap = h_ap,nominal / λ.

==============  ===============================================================
image_points    (N, 2) true image points, eq. (4) [m]
px, py          (N,) measured ratios [-]
side            aperture side l used by eq. (3) [m]
returns         :class:`CalibrationFit`
==============  ===============================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import MM, Scene
from ..errors import InputError
from ..geometry import project

__all__ = ["fit_eq3", "calibrate_scene", "CalibrationFit", "MAX_COND"]

#: largest condition number of the (column-scaled) design matrix of a fit [-]
MAX_COND = 1e8


@dataclass
class CalibrationFit:
    """Fitted eq. (3) parameters with 1-σ standard errors (same units)."""

    focal_scale: float
    skew_rad: float
    center_m: tuple[float, float]
    focal_scale_stderr: float
    skew_rad_stderr: float
    center_stderr_m: tuple[float, float]
    residual_rms_m: float
    n_used: int
    n_total: int

    def as_dict(self) -> dict:
        return {"focal_scale": self.focal_scale, "focal_scale_stderr": self.focal_scale_stderr,
                "skew_rad": self.skew_rad, "skew_rad_stderr": self.skew_rad_stderr,
                "center_mm": [1e3 * c for c in self.center_m],
                "center_stderr_mm": [1e3 * c for c in self.center_stderr_m],
                "residual_rms_um": 1e6 * self.residual_rms_m, "n_used": self.n_used, "n_total": self.n_total}


def fit_eq3(image_points, px, py, side: float, p_max: float = 0.95, huber_k: float = 2.5,
            iters: int = 10) -> CalibrationFit:
    xr = np.asarray(image_points, float).reshape(-1, 2)
    px, py = np.ravel(px).astype(float), np.ravel(py).astype(float)
    use = np.isfinite(px) & np.isfinite(py) & np.all(np.isfinite(xr), 1) & (np.abs(px) < p_max) & (np.abs(py) < p_max)
    n = int(use.sum())
    if n < 3:
        raise InputError(f"calibration: only {n} usable points (need ≥ 3 unsaturated, finite ratios)")
    X, Y, p = xr[use, 0], xr[use, 1], np.c_[px[use], py[use]]
    # unknowns θ = (A, B, C, D); rows: p_x equations then p_y equations
    Am = np.zeros((2 * n, 4))
    Am[:n] = np.c_[X, Y, np.ones(n), np.zeros(n)]
    Am[n:] = np.c_[Y, -X, np.zeros(n), np.ones(n)]
    # identifiability: the image points must spread (rank 4 in θ); columns scaled to unit norm so
    # the condition number measures the geometry, not the units
    Ms = Am / np.maximum(np.linalg.norm(Am, axis=0), 1e-300)
    sv = np.linalg.svd(Ms, compute_uv=False)
    if sv[-1] <= MAX_COND ** -1 * sv[0]:
        raise InputError(f"calibration: underdetermined: the {n} usable image points span too little "
                         f"(condition number {sv[0] / max(sv[-1], 1e-300):.2g} > {MAX_COND:.0e}); "
                         "use poses that spread the LEDs over the sensor")
    rhs = np.r_[p[:, 0], p[:, 1]]
    w = np.ones(2 * n)
    for _ in range(iters):
        Aw = Am * w[:, None]
        theta = np.linalg.lstsq(Aw.T @ Am, Aw.T @ rhs, rcond=None)[0]
        r = rhs - Am @ theta
        s = 1.4826 * np.median(np.abs(r)) + 1e-300        # robust scale
        w_new = np.minimum(1.0, huber_k * s / np.maximum(np.abs(r), 1e-300))
        if np.allclose(w_new, w):
            break
        w = w_new
    Aw = Am * w[:, None]
    r = rhs - Am @ theta
    slope = math.hypot(theta[0], theta[1])
    if not slope > 1e-9 * np.max(np.abs(rhs)) / max(float(np.ptp(xr[use])), 1e-300) or not np.isfinite(theta).all():
        raise InputError("calibration: underdetermined: the ratios do not change with the image points "
                         "(zero slope), so λ and δ are undetermined")
    dof = max(2 * n - 4, 1)
    cov = np.sum(w * r * r) / dof * np.linalg.inv(Aw.T @ Am)

    def params(t):
        A, B, C, D = t
        dl = -B / A
        a = 1.0 / (A * (1 + dl * dl))
        # p = A·N·(x − c) with N = [[1, −δ], [δ, 1]] → offset terms −A·N·c = (C, D)
        N = np.array([[1.0, -dl], [dl, 1.0]])
        c = np.linalg.solve(-A * N, np.array([C, D]))
        return np.array([-2 * a / side, dl, c[0], c[1]])

    est = params(theta)
    G = np.empty((4, 4))
    for j in range(4):
        h = 1e-7 * max(abs(theta[j]), 1e-9)
        d = np.zeros(4)
        d[j] = h
        G[:, j] = (params(theta + d) - params(theta - d)) / (2 * h)
    pc = G @ cov @ G.T
    err = np.sqrt(np.diag(pc))
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(err))):
        raise InputError("calibration: underdetermined: the fit has no finite parameters or standard errors")
    # residual in image units: the fitted eq. (3) applied to the ratios vs the true image points
    lam, dlt, xc, yc = est
    k = -0.5 * side * lam
    pred = np.c_[k * (p[:, 0] + dlt * p[:, 1]) + xc, k * (-dlt * p[:, 0] + p[:, 1]) + yc]
    res_img = np.sqrt(np.mean(np.sum((pred - xr[use]) ** 2, axis=1) / 2))
    return CalibrationFit(focal_scale=float(lam), skew_rad=float(dlt), center_m=(float(xc), float(yc)),
                          focal_scale_stderr=float(err[0]), skew_rad_stderr=float(err[1]),
                          center_stderr_m=(float(err[2]), float(err[3])),
                          residual_rms_m=float(res_img), n_used=n, n_total=len(px))


def calibrate_scene(scene: Scene, poses: np.ndarray, px: np.ndarray, py: np.ndarray) -> tuple[Scene, CalibrationFit]:
    """Fit eq. (3) to ratios ``px``, ``py`` (P, L) measured at known ``poses`` (P, 6) [m, rad].

    Returns the scene with the fitted λ, δ and (x_c, y_c) (l and h_ap kept) and the fit."""
    xr = project(scene.led_positions, poses, scene.calibration.height)
    fit = fit_eq3(xr.reshape(-1, 2), np.ravel(px), np.ravel(py), scene.calibration.side)
    return scene.replace({"calibration.focal_scale": fit.focal_scale, "calibration.skew_rad": fit.skew_rad,
                          "calibration.center_mm": [c / MM for c in fit.center_m]}), fit
