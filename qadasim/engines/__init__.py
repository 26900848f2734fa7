"""Engines: scene + poses → :class:`~qadasim.channel.ChannelResponse` (power per pose, LED, quadrant).

==========  =====================================================================================
engine      what it computes
==========  =====================================================================================
analytic    the exact closed-form line-of-sight model of the QADA (:mod:`.analytic`); free space
raytrace    Mitsuba 3: the receiver's geometry, room occlusion and multipath (:mod:`.raytrace`,
            imported only when used, so ``import qadasim`` stays free of Mitsuba)
hybrid      direct light exact, reflected light of every order from light probes precomputed
            once per room (:mod:`.hybrid`, :mod:`.probes`); Mitsuba only to build the probes
==========  =====================================================================================

Options are validated by :func:`qadasim.config.engine_options` before any work starts.
"""
from __future__ import annotations

import numpy as np

from ..channel import STATUS, STATUS_CODE, ChannelResponse
from ..config import ENGINES, QADA, EngineOptions, Scene, engine_options, load_scene
from ..errors import BackendError, InputError, SceneError
from ..geometry import as_poses
from ..sensor.qada import check_analytic
from .analytic import render_analytic
from .hybrid import render_hybrid
from .limits import check_render
from .probes import check_inside, get_probes

__all__ = ["render", "flag_outside_room", "ChannelResponse", "STATUS", "ENGINES"]


def render(scene: Scene | str, poses, engine: str = "analytic", options: EngineOptions | dict | None = None,
           log=None, **kw) -> ChannelResponse:
    """Render the optical channel for a batch of poses.

    ==============  ==========================================================
    scene           Scene, path to a scene TOML or a bundled scene name
    poses           Pose, list of Poses or (P, 6) array [m, rad]
    engine          ``"analytic"``, ``"raytrace"`` or ``"hybrid"``
    options         engine options (:class:`~qadasim.config.RaytraceOptions`,
                    :class:`~qadasim.config.HybridOptions`, or a dict)
    log             where the hybrid engine says it builds probes (a callable taking a line)
    kw              engine options as keywords (``bounces=3``, ``samples=4096`` …)
    returns         ChannelResponse
    ==============  ==========================================================

    A receiver outside a box room (or under its floor) gets the status ``outside_room`` for every
    LED, whatever the engine computed there. Raises :class:`~qadasim.errors.OptionsError` for an
    unknown or invalid option, :class:`~qadasim.errors.InputError` for non-finite poses or a
    scene the engine cannot render, :class:`~qadasim.errors.ResourceError` for a render beyond the
    bounds of :mod:`.limits`, :class:`~qadasim.engines.probes.ProbeError` for stale probes or a
    pose outside the probed volume, and :class:`~qadasim.errors.BackendError` when the ray tracer
    cannot run here.
    """
    opts = engine_options(engine, options, **kw)
    scene = load_scene(scene)
    poses = as_poses(poses)
    bad = ~np.all(np.isfinite(poses), axis=1)
    if bad.any():
        raise InputError(f"poses: pose {int(np.flatnonzero(bad)[0])} is not finite ({poses[bad][0].tolist()})")
    analytic_rcv = engine == "analytic" or (engine == "hybrid" and opts.direct == "analytic")
    if analytic_rcv and isinstance(scene.receiver, QADA) and scene.receiver.aperture.shape == "mesh":
        raise SceneError("receiver.aperture.shape: 'mesh' is modelled by the ray tracer only; the analytic "
                         "model knows the parametric holes (square, round, chamfer): use engine 'raytrace'")
    if analytic_rcv and isinstance(scene.receiver, QADA):
        check_analytic(scene.receiver)      # a reflective hood: before any probes are built
    check_render(scene, poses, engine, opts)
    if engine == "analytic":
        resp = render_analytic(scene, poses, opts)
    elif engine == "hybrid":
        resp = _hybrid(scene, poses, opts, log)
    else:
        try:
            from .raytrace import render_raytrace  # Mitsuba: only when the ray tracer is asked for
        except ImportError as e:
            if (e.name or "").split(".")[0] not in ("mitsuba", "drjit"):
                raise
            raise BackendError(f"engine raytrace: cannot import Mitsuba/Dr.Jit ({e}); pip install mitsuba") from None
        resp = render_raytrace(scene, poses, opts)
    return flag_outside_room(scene, resp)


def _hybrid(scene: Scene, poses: np.ndarray, opts, log) -> ChannelResponse:
    try:   # Mitsuba builds the probes and, with direct = "raytrace", traces the direct light
        ps = get_probes(scene, opts, log, poses=poses)
        check_inside(ps, poses)                       # before any direct light is traced
        return render_hybrid(scene, poses, opts, probes=ps)
    except ImportError as e:
        if (e.name or "").split(".")[0] not in ("mitsuba", "drjit"):
            raise
        raise BackendError(f"engine hybrid: needs Mitsuba/Dr.Jit here ({e}); pip install mitsuba") from None


def flag_outside_room(scene: Scene, resp: ChannelResponse) -> ChannelResponse:
    """Set the status ``outside_room`` for every LED of the poses whose receiver lies outside the
    scene's box room or under its floor (boundary included in the room); other scenes unchanged."""
    room = scene.room
    if room is None or room.kind != "box":
        return resp
    out = ~room.contains(resp.poses[:, :3], margin=1e-9)
    if out.any():
        resp.status = np.array(resp.status, copy=True)
        resp.status[out] = STATUS_CODE["outside_room"]
    return resp
