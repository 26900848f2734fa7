"""A Mitsuba picture of the scene for a designer: the room, the LEDs and the receiver (data only).

:func:`room_image` renders with Mitsuba's ``path`` integrator on
:func:`~qadasim.engines.raytrace.scenes.world_scene`: the LEDs as glowing markers and the receiver
drawn ``receiver_scale`` times larger so it is visible. In a room, the two walls nearest the camera
are cut away. Figures are drawn by :mod:`qadasim.plots.render`.
"""
from __future__ import annotations

from dataclasses import dataclass

import mitsuba as mi
import numpy as np

from ...config import Scene
from ...geometry import as_poses, rotation_matrix
from .backend import configure
from .receiver_mesh import build_receiver
from .scenes import world_scene

__all__ = ["RoomImage", "room_image"]


@dataclass
class RoomImage:
    """``image`` (H, W) linear luminance [-]; ``pose`` (6,) [m, rad]; what the picture shows."""

    image: np.ndarray
    pose: np.ndarray
    receiver_scale: float
    cut_away: bool


def _camera(scene: Scene, width: int, height: int) -> dict:
    if scene.room is not None:
        sx, sy, H = scene.room.size_m
        cx, cy = scene.room.center_m
        origin = [cx + 1.6 * sx, cy - 1.9 * sy, 0.85 * H]   # outside: a cut-away view
        target = [cx, cy, 0.5 * H]
        fov = 58.0
    else:
        z = float(scene.led_positions[:, 2].max())
        origin, target, fov = [3.2, -3.2, 1.1 * z], [0.0, 0.0, 0.45 * z], 62.0
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 0, 1]),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "luminance",
                     "rfilter": {"type": "gaussian"}},
            "sampler": {"type": "independent", "sample_count": 64}}


def room_image(scene: Scene, pose, width: int = 480, height: int = 360, spp: int = 48,
               receiver_scale: float = 25.0) -> RoomImage:
    """Render the room (or free space over a floor grid) seen from outside, for one pose."""
    configure()
    p = as_poses(pose)[0]
    R, t = rotation_matrix(*p[3:]), p[:3]
    extra = {}
    if scene.room is None:  # a floor grid for orientation in free space
        extra["floor"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([3, 3, 1]),
                          "bsdf": {"type": "diffuse", "reflectance": {
                              "type": "checkerboard", "color0": 0.25, "color1": 0.45,
                              "to_uv": mi.ScalarTransform4f().scale([6, 6, 1])}}}
    sc = world_scene(scene, R, t, build_receiver(scene.receiver), led_radius_m=0.0,
                     receiver_scale=receiver_scale, camera=_camera(scene, width, height),
                     led_markers_m=0.05, ambient=0.15 if scene.room is not None else 0.01, extra=extra,
                     omit=("wall_xmax", "wall_ymin"))
    img = np.asarray(mi.render(sc, spp=spp, integrator=mi.load_dict({"type": "path", "max_depth": 4})), float)
    img = img[..., 0] if img.ndim == 3 else img
    return RoomImage(image=img, pose=p, receiver_scale=receiver_scale, cut_away=scene.room is not None)
