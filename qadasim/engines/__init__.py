"""Engines: scene + poses → :class:`~qadasim.channel.ChannelResponse` (power per pose, LED, quadrant).

==========  =====================================================================================
engine      what it computes
==========  =====================================================================================
analytic    the exact closed-form line-of-sight model of the QADA (:mod:`.analytic`); free space
raytrace    Mitsuba 3: the receiver's geometry, room occlusion and multipath (:mod:`.raytrace`;
            Mitsuba is imported only when it renders, so ``import qadasim`` stays free of it)
hybrid      direct light exact, reflected light of every order from light probes precomputed
            once per room (:mod:`.hybrid`, :mod:`.probes`); Mitsuba only to build the probes
==========  =====================================================================================

The engines implement :class:`~.base.Engine` and are found by name in the table of
:mod:`.plugins` (where another package adds its own). Options are validated by
:func:`engine_options` before any work starts.
"""
from __future__ import annotations

import numpy as np

from ..channel import STATUS, STATUS_CODE, ChannelResponse
from ..config import EngineOptions, Scene, load_scene
from ..errors import InputError
from ..geometry import as_poses
from .base import Engine, backend_errors
from .invariant import check_response
from .plugins import AUTO, engine_names, engine_options, get_engine, register_engine, resolve_engine

__all__ = ["render", "flag_outside_room", "ChannelResponse", "STATUS", "Engine", "engine_names", "engine_options",
           "get_engine", "register_engine", "resolve_engine", "prepare", "AUTO"]


def render(scene: Scene | str, poses, engine: str = "analytic", options: EngineOptions | dict | None = None,
           log=None, **kw) -> ChannelResponse:
    """Render the optical channel for a batch of poses.

    ==============  ==========================================================
    scene           Scene, path to a scene TOML or a bundled scene name
    poses           Pose, list of Poses or (P, 6) array [m, rad]
    engine          an engine's name (:func:`engine_names`: ``"analytic"``,
                    ``"raytrace"``, ``"hybrid"``, …), or ``"auto"``: the one that
                    sees the scene's room (:func:`resolve_engine`)
    options         engine options (its options model, e.g.
                    :class:`~qadasim.config.RaytraceOptions`, or a dict)
    log             where an engine says what it prepares (e.g. the hybrid
                    engine building probes): a callable taking a line
    kw              engine options as keywords (``bounces=3``, ``samples=4096`` …)
    returns         ChannelResponse, with its ``options`` and ``diagnostics``
    ==============  ==========================================================

    Every response passes the conservation invariant of :mod:`.invariant` (finite, non-negative
    powers, no more than the LED can put on the receiver, ratios in [−1, 1]) before a (pose, LED)
    keeps the status ``ok``: one that fails gets the failed check's name as its status
    (``nonfinite_power``, ``negative_power``, ``nonconservative``, ``ratio_out_of_range``).

    A receiver outside a box room, under its floor or inside a piece of its furniture gets the
    status ``outside_room`` for every LED and no light: the engine renders only the poses in the
    room's free space. Raises :class:`~qadasim.errors.OptionsError` for an
    unknown engine or an unknown or invalid option, :class:`~qadasim.errors.InputError` for
    non-finite poses or a scene the engine cannot render, :class:`~qadasim.errors.ResourceError`
    for a render beyond the engine's bounds, :class:`~qadasim.errors.ProbeError` for stale probes
    or a pose outside the probed volume, and :class:`~qadasim.errors.BackendError` when a package
    the engine needs cannot run here.
    """
    scene = load_scene(scene)
    engine = resolve_engine(engine, scene)
    opts = engine_options(engine, options, **kw)
    eng = get_engine(engine)
    poses = as_poses(poses)
    bad = ~np.all(np.isfinite(poses), axis=1)
    if bad.any():
        raise InputError(f"poses: pose {int(np.flatnonzero(bad)[0])} is not finite ({poses[bad][0].tolist()})")
    inside = _inside_room(scene, poses)
    if not inside.all():          # the engine sees the poses inside the room only
        sub = render(scene, poses[inside], engine, opts, log) if inside.any() else None
        return flag_outside_room(scene, ChannelResponse.scatter(sub, inside, poses, scene.led_ids,
                                                                         scene.receiver.quadrants, engine, opts))
    eng.check(scene, poses, opts)
    with backend_errors(f"engine {eng.name}", eng.requires, eng.install):
        resp = eng.render(scene, poses, opts, log)
    if resp.options is None:
        resp.options = opts
    return flag_outside_room(scene, check_response(scene, resp))


def _inside_room(scene: Scene, poses: np.ndarray) -> np.ndarray:
    """(P,) True where the receiver lies in the scene's box room (boundary included) and not inside
    its furniture, or there is no box room."""
    room = scene.room
    if room is None or room.kind != "box":
        return np.ones(len(poses), bool)
    return room.free(poses[:, :3], margin=1e-9)


def prepare(scene: Scene, engine: str, options: EngineOptions, poses: np.ndarray, log=None) -> None:
    """Do the work every chunk of a study shares (e.g. build the hybrid engine's probes) once."""
    eng = get_engine(engine)
    with backend_errors(f"engine {eng.name}", eng.requires, eng.install):
        eng.prepare(scene, options, as_poses(poses), log)


def flag_outside_room(scene: Scene, resp: ChannelResponse) -> ChannelResponse:
    """Set the status ``outside_room`` for every LED of the poses whose receiver lies outside the
    scene's box room or under its floor (boundary included in the room); other scenes unchanged."""
    out = ~_inside_room(scene, resp.poses)
    if out.any():
        resp.status = np.array(resp.status, copy=True)
        resp.status[out] = STATUS_CODE["outside_room"]
    return resp
