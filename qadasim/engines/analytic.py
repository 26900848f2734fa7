"""Analytic engine: exact LOS power per quadrant from the closed-form QADA model (the model under test).

No reflections and no room occlusion (free space). Vectorised over poses × LEDs in one pass.

==============  ==========================================================
scene           validated :class:`~qadasim.config.Scene`
poses           (P, 6) receiver poses [m, rad]
returns         :class:`~qadasim.channel.ChannelResponse`
==============  ==========================================================
"""
from __future__ import annotations

import numpy as np

from ..channel import STATUS_CODE, ChannelResponse
from ..config import QADA, AnalyticOptions, Scene
from ..emission import led_intensities
from ..errors import SceneError
from ..geometry import as_poses, rotation_matrix
from ..sensor.photodiode import photodiode_power
from ..sensor.qada import check_analytic, quadrant_powers
from .base import Engine

__all__ = ["AnalyticEngine", "render_analytic", "los_geometry", "check_receiver"]


def check_receiver(scene: Scene) -> None:
    """Refuse a receiver the analytic model does not draw exactly (SceneError / OptionsError naming
    the key): a mesh aperture, a hood with reflective walls."""
    rcv = scene.receiver
    if not isinstance(rcv, QADA):
        return
    if not rcv.aperture.analytic:
        raise SceneError(f"receiver.aperture.shape: {rcv.aperture.shape!r} is modelled by the ray tracer only; the "
                         "analytic model knows the holes of known outline (square, round, chamfer, polygon): use "
                         "engine 'raytrace'")
    check_analytic(rcv)


class AnalyticEngine(Engine):
    """The exact closed-form line-of-sight model (module docstring); no options, no Monte Carlo."""

    name = "analytic"
    options = AnalyticOptions
    summary = "exact closed-form line-of-sight model (free space: no reflections, no occlusion)"

    def check(self, scene: Scene, poses: np.ndarray, opts: AnalyticOptions) -> None:
        check_receiver(scene)
        super().check(scene, poses, opts)

    def render(self, scene: Scene, poses: np.ndarray, opts: AnalyticOptions, log=None) -> ChannelResponse:
        return render_analytic(scene, poses, opts)

    def describe(self, response: ChannelResponse) -> str:
        return "engine analytic: the line of sight only (no reflections, no occlusion)"


def los_geometry(scene: Scene, poses: np.ndarray):
    """Line-of-sight quantities for every (pose, LED).

    Returns ``v`` (P, L, 3) unit direction receiver → LED in camera frame, ``e_plane`` (P, L)
    irradiance on the aperture plane [W/m²] (0 when behind), and the LED intensity I (P, L) [W/sr].
    """
    poses = as_poses(poses)
    I, dist, u = led_intensities(scene.leds, poses[:, :3])   # u: LED → receiver, world
    R = rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])
    v = -np.einsum("pji,plj->pli", R, u)                      # Rᵀ (LED − t)/d
    cos_psi = v[..., 2]
    e_plane = np.where(cos_psi > 0, I * cos_psi / dist**2, 0.0)
    return v, e_plane, I


def render_analytic(scene: Scene, poses, options: AnalyticOptions | None = None) -> ChannelResponse:
    """The exact LOS channel of every (pose, LED) (module docstring); ``options`` has no fields."""
    poses = as_poses(poses)
    rcv = scene.receiver
    v, e_plane, I = los_geometry(scene, poses)
    if isinstance(rcv, QADA):
        power = quadrant_powers(rcv, v, e_plane)
    else:
        power = photodiode_power(rcv, v, e_plane)
    resp = scene.led_responsivity[:, None]                   # (L, 1): each LED's light
    status = np.zeros(v.shape[:2], np.int8)
    total = power.sum(-1)
    status[total <= 0] = STATUS_CODE["outside_fov"]
    status[I <= 0] = STATUS_CODE["not_emitted"]
    status[v[..., 2] <= 0] = STATUS_CODE["behind"]
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp * power,
                           status=status, direct_w=power.copy(), engine="analytic",
                           led_power_w=np.array([led.power_w for led in scene.leds]),
                           options=options if options is not None else AnalyticOptions())
