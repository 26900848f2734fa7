"""Helpers shared by the analyses (validate, design, apertures, twin): pose sets, pose shifts and
their statistics, ratio standard errors, the eq.-3 + PnP path through the public pipeline, and the
typed results: :class:`Record` (a frozen dataclass that writes its own JSON), :class:`Unavailable`
(a part not computed, and why), :class:`Failed` (a part that was tried and failed) and the
pose-grid maps as :class:`xarray.DataArray`.

Sign conventions: a shift is estimate − reference (:func:`qadasim.geometry.pose_errors`); x, y, z
statistics are in mm and angles in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import xarray as xr
from pydantic import BaseModel

from ..channel import ChannelResponse
from ..config import DEG, Calibration, Scene
from ..config.jsonready import finite, jsonable
from ..geometry import POSE_COLUMNS, pose_errors
from ..pipeline import image_points, solve
from ..sensor.qada import ratio_stderr

__all__ = ["grid_poses", "sweep_poses", "odd_slope_fit", "pose_shift", "pose_stats", "ratio_stderr", "mean_se", "straddles",
           "solve_ratios", "with_calibration", "finite", "jsonable", "json_value", "Record", "Part", "Unavailable",
           "Failed", "Spread", "PoseStats", "rms_of", "PoseVector", "CalibrationRecord", "pose_map", "OMIT", "FLAT", "DATA",
           "EMPTY", "SAT"]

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


def pose_stats(shift: np.ndarray, mask: np.ndarray | None = None) -> PoseStats:
    """Per-coordinate mean (signed), RMS and max |·| of (P, 6) shifts [m, rad] (``mask``: the poses
    counted), as :class:`PoseStats` (x, y, z in mm, angles in deg)."""
    s = shift if mask is None else shift[mask]
    ok = np.all(np.isfinite(s), axis=1)
    s = s[ok]
    scale = np.array([1e3] * 3 + [1 / DEG] * 3)
    per = [Spread.of(s[:, i] * scale[i]) for i in range(6)]
    return PoseStats(len(s), int((~ok).sum()), *per, Spread.of(np.linalg.norm(s[:, :3], axis=1) * 1e3))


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


#: field metadata of a :class:`Record`: left out of the JSON where None (a part computed only sometimes)
OMIT = {"json": "omit"}
#: field metadata: the field's record is merged into its parent's JSON (groups of one flat record); None: nothing
FLAT = {"json": "flat"}
#: field metadata: not in the JSON (arrays and maps for the figures)
DATA = {"json": "data"}
#: field metadata: None is written as {} (a record that has no such part)
EMPTY = {"json": "empty"}


def json_value(v: Any) -> Any:
    """``v`` JSON-ready: records and lower layers' typed values write themselves (``to_json``,
    pydantic models, ``as_dict``), containers recursively, numbers through :func:`jsonable` (NaN
    and inf → None)."""
    if hasattr(v, "to_json"):
        return v.to_json()
    if isinstance(v, BaseModel):
        return jsonable(v.model_dump(mode="json"))
    if hasattr(v, "as_dict"):                      # qadasim.estimate.calibrate.CalibrationFit
        return jsonable(v.as_dict())
    if isinstance(v, dict):
        return {str(k): json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_value(x) for x in v]
    return jsonable(v)


class Record:
    """Base of the result dataclasses (frozen): ``to_json()`` writes the fields in order, each by
    :func:`json_value`, as their metadata says (:data:`OMIT`, :data:`FLAT`, :data:`DATA`,
    :data:`EMPTY`); the field names are the JSON keys."""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            how, v = f.metadata.get("json"), getattr(self, f.name)
            if how == "data" or (v is None and how in ("omit", "flat")):
                continue
            if how == "flat":
                out |= json_value(v)
            else:
                out[f.name] = {} if (v is None and how == "empty") else json_value(v)
        return out


class Part(Record):
    """A result part that may be :class:`Unavailable` instead: its JSON opens with
    ``"available": true``."""

    def to_json(self) -> dict[str, Any]:
        return {"available": True} | super().to_json()


@dataclass(frozen=True)
class Unavailable:
    """A result part that was not computed, and why (the ray tracer missing, no room, disabled)."""

    reason: str

    @classmethod
    def because(cls, e: BaseException) -> "Unavailable":
        """The part the error ``e`` prevented (its type and message are the reason)."""
        return cls(f"{type(e).__name__}: {e}".strip())

    def to_json(self) -> dict[str, Any]:
        return {"available": False, "reason": self.reason}


@dataclass(frozen=True)
class Failed:
    """A part that was tried and failed (a calibration that does not fit, a perturbation the scene
    refuses): ``error`` says why."""

    error: str

    def to_json(self) -> dict[str, Any]:
        return {"error": self.error}


@dataclass(frozen=True)
class Spread(Record):
    """Signed mean, RMS and max |·| of a set of values [their unit]."""

    mean: float
    rms: float
    max_abs: float

    @classmethod
    def of(cls, v: np.ndarray) -> "Spread | None":
        """The spread of ``v``, None when it is empty."""
        if v.size == 0:
            return None
        return cls(float(v.mean()), float(np.sqrt(np.mean(v * v))), float(np.max(np.abs(v))))


@dataclass(frozen=True)
class PoseStats(Record):
    """Statistics of pose shifts over ``n`` poses (``n_failed`` without a pose): per coordinate
    [mm] and angle [deg], and of the 3-D position [mm]; None where no pose was counted."""

    n: int
    n_failed: int
    x_mm: Spread | None
    y_mm: Spread | None
    z_mm: Spread | None
    alpha_deg: Spread | None
    beta_deg: Spread | None
    gamma_deg: Spread | None
    position_mm: Spread | None


def rms_of(stats: PoseStats | None, key: str) -> float | None:
    """The RMS of one coordinate of ``stats`` (``x_mm`` … ``position_mm``); None where not computed."""
    sp = None if stats is None else getattr(stats, key)
    return None if sp is None else sp.rms


@dataclass(frozen=True)
class PoseVector(Record):
    """One pose shift: x, y, z [mm], α, β, γ [deg] (None where not finite)."""

    x_mm: float | None
    y_mm: float | None
    z_mm: float | None
    alpha_deg: float | None
    beta_deg: float | None
    gamma_deg: float | None

    @classmethod
    def of(cls, shift: np.ndarray) -> "PoseVector":
        """From a (6,) shift [m, rad]."""
        return cls(*(finite(shift[i] * (1e3 if i < 3 else 1 / DEG)) for i in range(6)))


@dataclass(frozen=True)
class CalibrationRecord(Record):
    """An eq.-3 calibration: nominal side l and height h_ap [mm], focal scale λ [-], skew δ [rad],
    centre (x_c, y_c) [mm]."""

    side_mm: float
    focal_scale: float
    skew_rad: float
    center_mm: tuple[float, float]
    height_mm: float

    @classmethod
    def of(cls, c: Calibration) -> "CalibrationRecord":
        return cls(c.side_mm, c.focal_scale, c.skew_rad, tuple(c.center_mm), c.height_mm)


def pose_map(values: np.ndarray, poses: np.ndarray, name: str, units: str,
             components: tuple[str, ...] | None = None) -> xr.DataArray:
    """Values at grid poses (P,) or (P, C) as a map over (gamma [deg], y [m], x [m]) (and
    ``component``), NaN where the grid has no pose; ``units`` in its attrs."""
    v = np.asarray(values, float)
    p = np.asarray(poses, float)[: len(v)]
    axes = [np.unique(np.round(c, 9)) for c in (np.degrees(p[:, 5]), p[:, 1], p[:, 0])]
    idx = tuple(np.searchsorted(a, np.round(c, 9)) for a, c in zip(axes, (np.degrees(p[:, 5]), p[:, 1], p[:, 0])))
    out = np.full(tuple(len(a) for a in axes) + v.shape[1:], np.nan)
    out[idx] = v
    dims = ("gamma", "y", "x") + (("component",) if v.ndim > 1 else ())
    coords = {"gamma": ("gamma", axes[0], {"units": "deg"}), "y": ("y", axes[1], {"units": "m"}),
              "x": ("x", axes[2], {"units": "m"})}
    if v.ndim > 1:
        coords["component"] = list(components or range(v.shape[1]))
    return xr.DataArray(out, dims=dims, coords=coords, name=name, attrs={"units": units})
