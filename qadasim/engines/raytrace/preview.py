"""A Mitsuba picture of the scene for a designer: the room, the LEDs and the receiver (data only).

:func:`room_image` renders with Mitsuba's ``path`` integrator on
:func:`~qadasim.engines.raytrace.scenes.world_scene`: the LEDs as glowing markers and the receiver
drawn ``receiver_scale`` times larger so it is visible. In a room, the two walls nearest the camera
are cut away. The picture is denoised (a 3 × 3 median removes the path tracer's isolated fireflies,
then a Gaussian of 1 pixel), and :class:`RoomImage` carries the pixel positions of every LED, of the
receiver and of the world axes (the camera's own projection), so the figure can label them.
Figures are drawn by :mod:`qadasim.plots.render`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import mitsuba as mi
import numpy as np

from ...config import Scene
from ...geometry import as_poses, rotation_matrix
from .backend import configure
from .receiver_mesh import build_receiver
from .scenes import world_scene

__all__ = ["RoomImage", "room_image", "project_pixels"]


@dataclass
class RoomImage:
    """``image`` (H, W) linear luminance [-]; ``pose`` (6,) [m, rad]; what the picture shows.

    ``labels``: name → (column, row) pixel of each LED (its id), of the receiver (``"receiver"``)
    and of the tip of the receiver's normal (``"receiver normal"``); ``axes``: ``"origin"``,
    ``"x"``, ``"y"``, ``"z"`` → pixel of the world origin and of 0.5 m along each axis."""

    image: np.ndarray
    pose: np.ndarray
    receiver_scale: float
    cut_away: bool
    labels: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)
    denoised: bool = False


def _view(scene: Scene) -> tuple[list[float], list[float], float]:
    """(origin, target, horizontal fov [deg]) of the preview camera."""
    if scene.room is not None:
        sx, sy, H = scene.room.size_m
        cx, cy = scene.room.center_m
        return [cx + 1.6 * sx, cy - 1.9 * sy, 0.85 * H], [cx, cy, 0.5 * H], 58.0
    z = float(scene.led_positions[:, 2].max())
    return [3.2, -3.2, 1.1 * z], [0.0, 0.0, 0.45 * z], 62.0


def project_pixels(points: np.ndarray, origin, target, fov_deg: float, width: int, height: int) -> np.ndarray:
    """(N, 2) pixel (column, row) of world points [m] in the preview camera's picture (pinhole with
    the camera's look-at frame and horizontal field of view); NaN behind the camera."""
    o, t = np.asarray(origin, float), np.asarray(target, float)
    f = (t - o) / np.linalg.norm(t - o)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.atleast_2d(np.asarray(points, float)) - o
    z = d @ f
    k = 1 / np.tan(np.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        xn, yn = k * (d @ r) / z, k * (d @ u) / z * (width / height)
    px = np.c_[(1 + xn) * width / 2, (1 - yn) * height / 2]
    px[z <= 0] = np.nan
    return px


def _camera(scene: Scene, width: int, height: int) -> dict:
    origin, target, fov = _view(scene)      # outside the room: a cut-away view
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 0, 1]),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "luminance",
                     "rfilter": {"type": "gaussian"}},
            "sampler": {"type": "independent", "sample_count": 64}}


def room_image(scene: Scene, pose, width: int = 640, height: int = 480, spp: int = 64,
               receiver_scale: float = 25.0, denoise: bool = True) -> RoomImage:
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
    integrator = mi.load_dict({"type": "path", "max_depth": 4})
    img = np.asarray(mi.render(sc, spp=spp, integrator=integrator), float)
    if integrator.should_stop():    # Mitsuba's render catches Ctrl-C itself (it cancels, returns a partial image)
        raise KeyboardInterrupt
    img = img[..., 0] if img.ndim == 3 else img
    if denoise:
        from scipy.ndimage import gaussian_filter, median_filter

        img = gaussian_filter(median_filter(img, size=3), 1.0)
    o, tg, fov = _view(scene)
    pix = lambda pts: project_pixels(pts, o, tg, fov, width, height)
    normal_tip = t + R[:, 2] * 0.35
    pts = np.vstack([scene.led_positions, t, normal_tip])
    P = pix(pts)
    labels = {lid: tuple(P[k]) for k, lid in enumerate(scene.led_ids)}
    labels["receiver"], labels["receiver normal"] = tuple(P[-2]), tuple(P[-1])
    A = pix(np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5]], float))
    axes = dict(zip(("origin", "x", "y", "z"), map(tuple, A)))
    return RoomImage(image=img, pose=p, receiver_scale=receiver_scale, cut_away=scene.room is not None,
                     labels=labels, axes=axes, denoised=denoise)
