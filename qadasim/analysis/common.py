"""Helpers shared by the analyses (validate, design, apertures): pose sets, pose shifts and their
statistics, ratio standard errors, the eq.-3 + PnP path through the public pipeline, and JSON
conversion.

Sign conventions: a shift is estimate − reference (:func:`qadasim.geometry.pose_errors`); x, y, z
statistics are in mm and angles in degrees.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..channel import ChannelResponse
from ..config import DEG, Calibration, Scene
from ..config.jsonready import finite, jsonable
from ..geometry import POSE_COLUMNS, pose_errors
from ..pipeline import image_points, solve
from ..sensor.qada import ratios

__all__ = ["grid_poses", "sweep_poses", "odd_slope_fit", "pose_shift", "pose_stats", "ratio_stderr", "mean_se", "straddles",
           "solve_ratios", "with_calibration", "cal_dict", "finite", "jsonable", "unavailable", "truncation_json", "SAT"]

SAT = 1.0 - 1e-12       # |p| at or above this: the spot no longer straddles the gap


def grid_poses(scene: Scene, gammas_deg, quick: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scene's pose grid × yaw angles: (G·N, 6) poses (γ-major), and the grid axes xs, ys [m].

    ``quick`` keeps the grid lines every 0.5 m (both ends kept)."""
    g = scene.grid
    pts = g.points()
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    if quick:
        k = max(1, round(0.5 / g.step_m))
        keepx = xs[np.r_[np.arange(0, len(xs), k)]]
        keepy = ys[np.r_[np.arange(0, len(ys), k)]]
        keepx = np.union1d(keepx, xs[[-1]])
        keepy = np.union1d(keepy, ys[[-1]])
        sel = np.isin(pts[:, 0], keepx) & np.isin(pts[:, 1], keepy)
        pts, xs, ys = pts[sel], keepx, keepy
    out = [np.column_stack([pts, np.zeros((len(pts), 2)), np.full(len(pts), gm * DEG)]) for gm in gammas_deg]
    return np.concatenate(out), xs, ys


def sweep_poses(t: np.ndarray, azimuth_deg: float = 0.0) -> np.ndarray:
    """Receiver tilts at the origin that put an LED straight above at camera direction tangent ``t``
    along ``azimuth_deg``: R = Ry(β)·Rx(α) with Rᵀ e_z = v (γ = 0). (N, 6) [m, rad]."""
    t = np.asarray(t, float)
    az = azimuth_deg * DEG
    v = np.stack([t * math.cos(az), t * math.sin(az), np.ones_like(t)], axis=-1)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    beta = np.arcsin(-v[:, 0])
    alpha = np.arctan2(v[:, 1], v[:, 2])
    return np.column_stack([np.zeros((len(t), 3)), alpha, beta, np.zeros(len(t))])



def odd_slope_fit(t: np.ndarray, p: np.ndarray, sp: np.ndarray) -> tuple[float, float] | None:
    """Weighted fit p = a·t + b·t³ (an odd law: a point source bends it slightly) of a sweep:
    (a, its standard error), or None with fewer than 3 points to fit (``sp`` the ratios' errors)."""
    if len(t) < 3:
        return None
    w = 1 / sp ** 2
    A = np.c_[t, t ** 3]
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    return float((cov @ (A.T @ (w * p)))[0]), float(math.sqrt(cov[0, 0]))


def pose_shift(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    e = pose_errors(np.nan_to_num(est), truth)
    out = np.stack([e[k] for k in POSE_COLUMNS], axis=1)
    out[~np.all(np.isfinite(est), axis=1)] = np.nan
    return out


def pose_stats(shift: np.ndarray, mask: np.ndarray | None = None) -> dict[str, Any]:
    """Per-coordinate mean (signed), RMS and max |·| of (P, 6) shifts; x, y, z in mm, angles in deg."""
    s = shift if mask is None else shift[mask]
    ok = np.all(np.isfinite(s), axis=1)
    s = s[ok]
    out: dict[str, Any] = {"n": len(s), "n_failed": int((~ok).sum())}
    for i, k in enumerate(POSE_COLUMNS):
        scale, unit = (1e3, "mm") if i < 3 else (1 / DEG, "deg")
        v = s[:, i] * scale
        out[f"{k}_{unit}"] = (None if v.size == 0 else
                              {"mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v * v))),
                               "max_abs": float(np.max(np.abs(v)))})
    pos = np.linalg.norm(s[:, :3], axis=1) * 1e3
    out["position_mm"] = None if pos.size == 0 else {"mean": float(pos.mean()), "rms": float(np.sqrt(np.mean(pos**2))),
                                                     "max_abs": float(pos.max())}
    return out


def ratio_stderr(power: np.ndarray, stderr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """σ(p_x), σ(p_y) (P, L) from per-quadrant powers and standard errors (P, L, 4) [W],
    quadrants taken as independent (module docstring)."""
    power, stderr = np.asarray(power, float), np.asarray(stderr, float)
    S = power.sum(-1)
    px, py = ratios(power)
    sx = np.array([1, -1, -1, 1.0])
    sy = np.array([1, 1, -1, -1.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.sum(((sx - px[..., None]) / S[..., None]) ** 2 * stderr**2, axis=-1)
        vy = np.sum(((sy - py[..., None]) / S[..., None]) ** 2 * stderr**2, axis=-1)
    return np.sqrt(vx), np.sqrt(vy)


def mean_se(x: np.ndarray, se: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(x) & np.isfinite(se)
    if not ok.any():
        return float("nan"), float("nan")
    return float(np.mean(x[ok])), float(np.sqrt(np.sum(se[ok] ** 2)) / ok.sum())


def straddles(resp: ChannelResponse) -> np.ndarray:
    """(P, L) every quadrant lit: |p_x|, |p_y| < 1."""
    px, py = resp.ratios()
    return resp.ok & (np.abs(px) < SAT) & (np.abs(py) < SAT)

def solve_ratios(scene: Scene, px, py, ok, algorithm: str) -> tuple[np.ndarray, np.ndarray]:
    """eq. 3 (the scene's calibration) + PnP for (P, L) ratios → (P, 6) poses [m, rad] (NaN where
    no pose) and the (P, L, 2) image points [m]."""
    xr, det = image_points(scene, px, py, "eq3")
    est = solve(scene, xr, np.asarray(ok, bool) & det, algorithm)
    return est.poses[:, 0], xr


def with_calibration(scene: Scene, cal: Calibration) -> Scene:
    """The scene with another eq.-3 calibration."""
    return scene.replace("calibration", cal.model_dump(mode="json"))


def cal_dict(c: Calibration) -> dict:
    return {"side_mm": c.side_mm, "focal_scale": c.focal_scale, "skew_rad": c.skew_rad,
            "center_mm": list(c.center_mm), "height_mm": c.height_mm}



def truncation_json(resp: ChannelResponse) -> dict | None:
    """What an all-orders response leaves out (the ray tracer's truncation), JSON-ready; None where
    its engine reports none."""
    tr = getattr(resp.diagnostics, "truncation", None)
    return None if tr is None else tr.to_json()


def unavailable(e: BaseException) -> dict:
    """What a result part says when the ray tracer could not compute it."""
    return {"available": False, "reason": f"{type(e).__name__}: {e}".strip()}
