"""Image points and poses over the scene's pose grid by each method, against the truth:
(a) the exact pinhole, (b) analytic sensor + eq. 3, (c) analytic + exact inverse,
(d) ray-traced direct light + eq. 3, (e) ray-traced light with multipath + eq. 3 (room scenes)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...config import UM, Scene
from ...engines import render
from ...geometry import as_poses, project
from ...pipeline import image_points, solve
from ..common import finite, pose_shift, pose_stats
from .options import ValidateOptions
from .raytraced import RaytracedGrid
from .variants import free_space

__all__ = ["GridComparison", "grid_comparison"]


@dataclass
class GridComparison:
    """``methods`` key → JSON-ready summary; ``data`` key → ``image_error`` (P,) [m] and
    ``shift`` (P, 6) [m, rad] for the maps."""

    methods: dict[str, Any]
    data: dict[str, dict[str, np.ndarray]]

    def to_json(self) -> dict[str, Any]:
        return self.methods


def _image_error_map(xr: np.ndarray, xr_true: np.ndarray) -> np.ndarray:
    """(P,) largest image-point error over the LEDs [m] (NaN if any LED gave no point)."""
    e = np.linalg.norm(xr - xr_true, axis=-1)
    return np.max(e, axis=-1)


def grid_comparison(scene: Scene, poses: np.ndarray, opts: ValidateOptions,
                    rtg: RaytracedGrid | None) -> GridComparison:
    """Image-point and pose errors of methods (a)–(e) vs the truth on the grid poses."""
    truth = as_poses(poses)
    cal = scene.calibration
    free = scene.replace(free_space()) if scene.room is not None else scene
    xr_true = project(scene.led_positions, truth, cal.height)
    an = render(free, truth)
    px, py = an.ratios()
    meth: dict[str, Any] = {}
    data: dict[str, Any] = {}

    def add(key, label, xr, ok, n_poses):
        est = solve(scene, xr, ok & np.all(np.isfinite(xr), -1), opts.algorithm).poses[:, 0]
        sh = pose_shift(est, truth[:n_poses])
        ie = _image_error_map(np.where(ok[..., None], xr, np.nan), xr_true[:n_poses])
        fin = np.isfinite(ie)
        meth[key] = {"label": label, "poses": int(n_poses),
                     "image_error_um": {"median": finite(np.median(ie[fin]) / UM) if fin.any() else None,
                                        "max": finite(np.max(ie[fin]) / UM) if fin.any() else None,
                                        "undetermined_poses": int((~fin).sum())},
                     "pose_error": pose_stats(sh)}
        data[key] = {"image_error": ie, "shift": sh}

    add("a", "exact pinhole", xr_true, np.ones(px.shape, bool), len(truth))
    add("b", "analytic + eq. 3", image_points(scene, px, py, "eq3")[0], an.ok, len(truth))
    xe, conv = image_points(scene, px, py, "exact")
    add("c", "analytic + exact inverse", xe, an.ok & conv, len(truth))
    if rtg is not None:
        n = rtg.response.n_poses
        pdx, pdy = rtg.direct.ratios()
        add("d", "ray-traced direct + eq. 3", image_points(scene, pdx, pdy, "eq3")[0], rtg.direct.ok, n)
        if rtg.summary["room"]:
            ex, ey = rtg.response.ratios()
            add("e", f"ray-traced, {rtg.summary['bounces']} bounces + eq. 3", image_points(scene, ex, ey, "eq3")[0],
                rtg.response.ok, n)
    return GridComparison(methods=meth, data=data)
