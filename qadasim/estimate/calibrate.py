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

**The paper's objective** (:func:`fit_eq3_pose`, §6: "obtained by minimizing the positioning error
by using iterative methods"): λ and (x_c, y_c) chosen to minimise Σ ‖t̂(θ) − t‖² over the known
poses, t̂ the PnP position from the eq. (3) image points of the measured ratios. It is not linear (a
PnP solve per pose and evaluation); Levenberg–Marquardt (``scipy.optimize.least_squares``) starts
from the closed form. Where the closed form weighs every ratio alike, this objective weighs them
by their effect on the position, so the two differ when eq. (3) cannot describe the ratios
(multipath, a thick plate). **It cannot determine δ**: eq. (3)'s skew matrix [[1, δ], [−δ, 1]] is
√(1 + δ²) times a rotation of the image by −atan δ, and rotating the image about the principal
point is what turning the receiver about its axis does: the PnP position does not move (only its
yaw does), so the objective is flat in δ to first order. δ is therefore held (at the start's
value) and the objective's change over δ ± ``skew_probe`` is reported instead.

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
from scipy.optimize import least_squares

from ..config import MM, Calibration, Scene
from ..errors import InputError
from ..geometry import project
from .imagepoints import eq3
from .pnp import solve_pnp

__all__ = ["fit_eq3", "fit_eq3_pose", "calibrate_scene", "CalibrationFit", "MAX_COND"]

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


def fit_eq3_pose(points: np.ndarray, poses: np.ndarray, px: np.ndarray, py: np.ndarray, cal: Calibration,
                 algorithm: str = "ippe", p_max: float = 0.95, start: CalibrationFit | None = None,
                 skew_probe: float = 0.1) -> tuple[CalibrationFit, dict]:
    """λ and (x_c, y_c) of eq. (3) fitted by minimising the PnP position error over known poses, δ held
    (module docstring).

    ==========  ==============================================================
    points      (L, 3) LED positions [m]
    poses       (P, 6) known poses [m, rad]
    px, py      (P, L) measured ratios [-]
    cal         calibration holding l and h_ap (its λ, δ, centre are the start when ``start`` is None)
    algorithm   the PnP solver of the objective
    p_max       poses with any |p| ≥ p_max (saturated) or a missing LED are left out
    start       the start (usually :func:`fit_eq3`'s result); its δ is kept
    skew_probe  δ offset [rad] at which the objective's flatness in δ is measured
    returns     :class:`CalibrationFit` (``residual_rms_m``: RMS 3-D position error [m]; δ's standard
                error NaN: not determined) and ``{"rms_m": at the fit, "rms_m_skew_plus",
                "rms_m_skew_minus", "yaw_shift_deg_skew_plus"}`` (the objective and the mean yaw
                change at δ ± skew_probe)
    ==========  ==============================================================
    """
    poses = np.asarray(poses, float)
    px, py = np.asarray(px, float), np.asarray(py, float)
    use = np.all(np.isfinite(px) & np.isfinite(py) & (np.abs(px) < p_max) & (np.abs(py) < p_max), axis=1)
    n = int(use.sum())
    if n < 2:
        raise InputError(f"calibration: only {n} usable poses (need ≥ 2 with every LED unsaturated)")
    t, qx, qy = poses[use], px[use], py[use]
    dl = float(start.skew_rad if start is not None else cal.skew_rad)
    # parameters (λ, c_x [mm], c_y [mm]): comparable scales, so one finite-difference step fits all
    x0 = (np.array([start.focal_scale, *(np.asarray(start.center_m) / MM)]) if start is not None else
          np.array([cal.focal_scale, *cal.center_mm]))

    def solve(th, skew):
        c = cal.model_copy(update={"focal_scale": float(th[0]), "skew_rad": float(skew),
                                   "center_mm": (float(th[1]), float(th[2]))})
        return solve_pnp(points, eq3(qx, qy, c), cal.height, algorithm)

    def resid(th, skew=dl):
        r = solve(th, skew)
        e = r.poses[:, :3] - t[:, :3]
        return np.where(np.isfinite(e) & r.ok[:, None], e, 1.0).ravel()    # a failed solve costs 1 m per axis

    sol = least_squares(resid, x0, diff_step=1e-5, method="lm")
    J, r = sol.jac, sol.fun
    dof = max(r.size - 3, 1)
    try:
        cov = (r @ r) / dof * np.linalg.inv(J.T @ J)
        err = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * np.array([1.0, MM, MM])
    except np.linalg.LinAlgError:
        err = np.full(3, np.nan)
    rms = lambda v: float(np.sqrt(np.mean(np.sum(v.reshape(-1, 3) ** 2, 1))))
    yaw = lambda skew: solve(sol.x, skew).poses[:, 5]
    dyaw = np.angle(np.exp(1j * (yaw(dl + skew_probe) - yaw(dl))))
    flat = {"rms_m": rms(r), "rms_m_skew_plus": rms(resid(sol.x, dl + skew_probe)),
            "rms_m_skew_minus": rms(resid(sol.x, dl - skew_probe)), "skew_probe_rad": skew_probe,
            "yaw_shift_deg_skew_plus": float(np.degrees(np.nanmean(dyaw)))}
    lam, xc, yc = sol.x
    fit = CalibrationFit(focal_scale=float(lam), skew_rad=dl, center_m=(float(xc) * MM, float(yc) * MM),
                         focal_scale_stderr=float(err[0]), skew_rad_stderr=float("nan"),
                         center_stderr_m=(float(err[1]), float(err[2])), residual_rms_m=rms(r), n_used=n,
                         n_total=len(poses))
    return fit, flat
