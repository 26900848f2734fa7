"""Engines: scene + poses → :class:`~qadasim.channel.ChannelResponse` (power per pose, LED, quadrant).

==========  =====================================================================================
engine      what it computes
==========  =====================================================================================
analytic    the exact closed-form line-of-sight model of the QADA (:mod:`.analytic`); free space
raytrace    Mitsuba 3: the receiver's geometry, room occlusion and multipath (:mod:`.raytrace`,
            imported only when used, so ``import qadasim`` stays free of Mitsuba)
==========  =====================================================================================

Options are validated by :func:`qadasim.config.engine_options` before any work starts.
"""
from __future__ import annotations

from ..channel import STATUS, ChannelResponse
from ..config import ENGINES, EngineOptions, Scene, engine_options, load_scene
from ..errors import BackendError
from ..geometry import as_poses
from .analytic import render_analytic

__all__ = ["render", "ChannelResponse", "STATUS", "ENGINES"]


def render(scene: Scene | str, poses, engine: str = "analytic", options: EngineOptions | dict | None = None,
           **kw) -> ChannelResponse:
    """Render the optical channel for a batch of poses.

    ==============  ==========================================================
    scene           Scene, path to a scene TOML or a bundled scene name
    poses           Pose, list of Poses or (P, 6) array [m, rad]
    engine          ``"analytic"`` or ``"raytrace"``
    options         engine options (:class:`~qadasim.config.RaytraceOptions`, or a dict)
    kw              engine options as keywords (``bounces=3``, ``samples=4096`` …)
    returns         ChannelResponse
    ==============  ==========================================================

    Raises :class:`~qadasim.errors.OptionsError` for an unknown or invalid option and
    :class:`~qadasim.errors.BackendError` when the ray tracer cannot run here.
    """
    opts = engine_options(engine, options, **kw)
    scene = load_scene(scene)
    poses = as_poses(poses)
    if engine == "analytic":
        return render_analytic(scene, poses, opts)
    try:
        from .raytrace import render_raytrace  # Mitsuba: only when the ray tracer is asked for
    except ImportError as e:
        if (e.name or "").split(".")[0] not in ("mitsuba", "drjit"):
            raise
        raise BackendError(f"engine raytrace: cannot import Mitsuba/Dr.Jit ({e}); pip install mitsuba") from None
    return render_raytrace(scene, poses, opts)
