"""Image points and poses over the scene's pose grid by each method, against the truth:
(a) the exact pinhole, (b) analytic sensor + eq. 3, (c) analytic + exact inverse,
(d) ray-traced direct light + eq. 3, (e) ray-traced light with multipath + eq. 3 (room scenes)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ...config import UM, Scene
from ...engines import render
from ...geometry import POSE_COLUMNS, as_poses, project
from ...pipeline import image_points, solve
from ..common import DATA, PoseStats, Record, finite, pose_map, pose_shift, pose_stats
from .options import ValidateOptions
from .raytraced import RaytracedGrid
from .variants import free_space

__all__ = ["ImageErrorStats", "MethodResult", "grid_comparison"]


@dataclass(frozen=True)
class ImageErrorStats(Record):
    """The largest image-point error over the LEDs, per pose: median and max [µm] over the poses
    where every LED gave a point (None: none did), and the ``undetermined_poses`` [-]."""

    median: float | None
    max: float | None
    undetermined_poses: int


@dataclass(frozen=True)
class MethodResult(Record):
    """One method of (a)–(e) on the grid: its ``label``, the ``poses`` it ran on, the image-point
    and pose errors against the truth; not in the JSON: the maps ``image_error`` (gamma, y, x)
    [m] and ``shift`` (gamma, y, x, component) [m, rad]."""

    label: str
    poses: int
    image_error_um: ImageErrorStats
    pose_error: PoseStats
    image_error: xr.DataArray = field(metadata=DATA)
    shift: xr.DataArray = field(metadata=DATA)


def _image_error_map(xr: np.ndarray, xr_true: np.ndarray) -> np.ndarray:
    """(P,) largest image-point error over the LEDs [m] (NaN if any LED gave no point)."""
    e = np.linalg.norm(xr - xr_true, axis=-1)
    return np.max(e, axis=-1)


def grid_comparison(scene: Scene, poses: np.ndarray, opts: ValidateOptions,
                    rtg: RaytracedGrid | None) -> dict[str, MethodResult]:
    """Image-point and pose errors of methods (a)–(e) vs the truth on the grid poses, by key."""
    truth = as_poses(poses)
    cal = scene.calibration
    free = scene.replace(free_space()) if scene.room is not None else scene
    xr_true = project(scene.led_positions, truth, cal.height)
    an = render(free, truth)
    px, py = an.ratios()
    meth: dict[str, MethodResult] = {}

    def add(key, label, xi, ok, n_poses):
        est = solve(scene, xi, ok & np.all(np.isfinite(xi), -1), opts.algorithm).poses[:, 0]
        sh = pose_shift(est, truth[:n_poses])
        ie = _image_error_map(np.where(ok[..., None], xi, np.nan), xr_true[:n_poses])
        fin = np.isfinite(ie)
        meth[key] = MethodResult(label, int(n_poses), ImageErrorStats(
            finite(np.median(ie[fin]) / UM) if fin.any() else None, finite(np.max(ie[fin]) / UM) if fin.any() else None,
            int((~fin).sum())), pose_stats(sh), pose_map(ie, truth, "image_error", "m"),
            pose_map(sh, truth, "shift", "m, rad", POSE_COLUMNS))

    add("a", "exact pinhole", xr_true, np.ones(px.shape, bool), len(truth))
    add("b", "analytic + eq. 3", image_points(scene, px, py, "eq3")[0], an.ok, len(truth))
    xe, conv = image_points(scene, px, py, "exact")
    add("c", "analytic + exact inverse", xe, an.ok & conv, len(truth))
    if rtg is not None:
        n = rtg.response.n_poses
        pdx, pdy = rtg.direct.ratios()
        add("d", "ray-traced direct + eq. 3", image_points(scene, pdx, pdy, "eq3")[0], rtg.direct.ok, n)
        if rtg.room:
            ex, ey = rtg.response.ratios()
            add("e", f"ray-traced, {rtg.bounces} bounces + eq. 3", image_points(scene, ex, ey, "eq3")[0],
                rtg.response.ok, n)
    return meth
