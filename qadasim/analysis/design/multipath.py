"""Multipath as a design variable: each design judged in a room, from that room's light probes.

The room (``DesignOptions.room``, default the design scene's own) is a scene of its own: its
room, its LEDs (the same as the design scene's: ids, codes, positions) and, per design, the
design's receiver and calibration. Its reflected light comes from light probes
(:mod:`qadasim.engines.probes`), which depend on the room, the LEDs and the probe options only —
never on the receiver — so they are built (or read from the probe cache) once, before the first
design, and every design reuses them: a new design costs a projection of its angular response
(:func:`qadasim.engines.hybrid.response_coeffs`) and a dot product per pose and LED.

Per design, over the covered grid poses (every LED straddling in its direct light), noise-free:

=========================  ==================================================================
metric                     definition
=========================  ==================================================================
mp_ratio_median            median over (pose, LED) of the reflected / direct power, f = R/D [-]
mp_kappa                   the p scale κ: the least-squares slope, through the origin, of the
                           measured ratios on the direct light's, over every (pose, LED, axis):
                           κ = Σ p·p_D / Σ p_D² [-]. Reflected light arriving evenly (p_R ≈ 0)
                           gives p = p_D/(1 + f), κ ≈ 1/(1 + f); a hood that keeps the walls'
                           light out raises κ towards 1
mp_bias_mm                 RMS 3-D position error [mm] of the design's usual estimator (its
                           ``inverse`` with its free-space calibration, its PnP ``algorithm``)
                           on the room's response (direct + reflected light); ``mp_bias_p90_mm``
                           its 90th percentile, ``mp_bias_xy_mm`` the RMS horizontal error,
                           ``mp_bias_z_mm`` the mean height error (signed); ``mp_failed`` the poses
                           it found no pose for
mp_bias_roomaware_mm       the same with the room-aware estimator
                           (:mod:`qadasim.estimate.roomaware`, the room's own model: what is left
                           is its fit's error); ``mp_roomaware_failed`` the poses it refused. Its
                           start table holds the probe points at every 15° of yaw: where the grid
                           poses are among them (a 0.1 m grid on 0.1 m probes, γ multiples of 15°)
                           the fit starts at the truth and the bias is exactly 0: an exact room
                           model leaves no bias; what limits that estimator is its noise, next
mp_crlb_roomaware_mm       median over poses of the Cramér–Rao bound of the 3-D position [mm] for
                           an estimator that knows the room (the room-aware one): the Jacobian of
                           the room's ratios (direct + reflected light) in the six pose
                           parameters, by central differences, and each ratio's noise from the
                           design's noise model on the room's light (its shot noise, the front-end
                           gain set for it), LEDs and axes independent
mp_crlb_direct_mm          the same bound with the direct light only (no room), by the same method
mp_crlb_ratio              median over poses of their ratio: what the room's light costs a
                           room-aware estimator in precision (1: nothing)
=========================  ==================================================================

:func:`room_context` makes the room once; :func:`multipath_metrics` evaluates one design in it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ...config import HybridOptions, Scene, load_scene
from ...engines import render
from ...engines.hybrid import render_hybrid
from ...engines.probes import ProbeSet, get_probes
from ...errors import InputError, OptionsError
from ...estimate.roomaware import STEPS, RoomModel, check_assumed, forward
from ...pipeline import locate
from ...sensor.qada import ratios
from ...signal import predict_ratio_std
from ..common import FLAT, Record

__all__ = ["RoomContext", "RoomInfo", "RoomMetrics", "RoomAwareBound", "room_context", "room_scene_for", "room_scene_of", "unprobed_reason",
           "multipath_metrics", "position_bound", "MULTIPATH_METRICS", "HOOD_DEGREE"]

#: the probes' harmonic degree when a design has a hood and none was given
HOOD_DEGREE = 24

#: the metrics of this module (in :data:`qadasim.analysis.design.METRICS` too)
MULTIPATH_METRICS = ("mp_ratio_median", "mp_kappa", "mp_bias_mm", "mp_bias_p90_mm", "mp_bias_xy_mm", "mp_bias_z_mm",
                     "mp_bias_roomaware_mm", "mp_crlb_roomaware_mm", "mp_crlb_direct_mm", "mp_crlb_ratio")


@dataclass(frozen=True)
class RoomInfo(Record):
    """The room the designs were judged in: its scene's name, its probes' key and harmonic degree,
    the probed heights [m], replicas [-], probe step [m], directions [-] and build time [s]."""

    scene: str
    probes: str
    degree: int
    heights_m: tuple[float, ...]
    replicas: int
    probe_step_m: float
    directions: int
    build_time_s: float | None


@dataclass(frozen=True)
class RoomAwareBound(Record):
    """Median CRLB of the 3-D position for a room-aware estimator, with the room's light and with
    the direct light only [mm], and the median of their ratio [-]."""

    mp_crlb_roomaware_mm: float
    mp_crlb_direct_mm: float
    mp_crlb_ratio: float


@dataclass(frozen=True)
class RoomMetrics(Record):
    """One design in the room (module docstring): reflected / direct power (median) [-], κ (and
    1/(1 + f)) [-], the bias of its estimator (RMS, p90, horizontal RMS, mean z) [mm] with the poses
    it failed [-], the room-aware bias [mm] and refusals [-], and the room-aware bound (None: no
    pose where every LED is lit)."""

    mp_ratio_median: float
    mp_kappa: float
    mp_kappa_from_ratio: float
    mp_bias_mm: float | None
    mp_bias_p90_mm: float | None
    mp_failed: int
    mp_bias_xy_mm: float | None
    mp_bias_z_mm: float | None
    mp_bias_roomaware_mm: float | None
    mp_roomaware_failed: int
    bound: RoomAwareBound | None = field(default=None, metadata=FLAT)


@dataclass
class RoomContext:
    """The room the designs are judged in.

    ==========  ==========================================================
    scene       the room scene, its grid replaced by the design scene's (the probes cover it)
    options     the hybrid engine's options (probe options)
    probes      the room's probes at the poses' heights, built once
    ==========  ==========================================================
    """

    scene: Scene
    options: HybridOptions
    probes: ProbeSet

    def describe(self) -> RoomInfo:
        """The room's name, its probes' key, degree, heights and options."""
        ps = self.probes
        return RoomInfo(self.scene.name, ps.key, ps.degree, tuple(float(z) for z in ps.zs), int(ps.coeffs.shape[0]),
                        self.options.probe_step_m, self.options.directions, ps.meta.get("time_s"))


def room_scene_of(scene: Scene, opts) -> Scene | None:
    """The scene whose room judges the designs (``opts.room``; None: ``scene``'s own; ``"none"``:
    no room), or None. Raises OptionsError naming ``room`` when it has no room or other LEDs."""
    if opts.room == "none":
        return None
    if opts.room is None:
        return scene if scene.room is not None else None
    room = load_scene(opts.room)
    if room.room is None:
        raise OptionsError(f"room: scene {room.name!r} has no room (give one with a [room] table, or 'none')")
    try:
        return check_assumed(scene, room)
    except InputError as e:
        raise OptionsError("room: " + str(e).removeprefix("room_model: ")) from None


def unprobed_reason(room: Scene | None) -> str | None:
    """Why the light probes cannot represent ``room``'s room (None: they can, or no room): they
    need an empty box of diffuse (or black) materials, as the radiance cache does."""
    if room is None or room.room.diffuse_box:
        return None
    r = room.room
    why = ([f"{len(r.furniture)} piece(s) of furniture"] if r.furniture else []) + \
          ([f"{len(r.surfaces)} window(s) or door(s)"] if r.surfaces else []) + \
          ([f"room kind {r.kind!r}"] if r.kind != "box" else []) + \
          [f"{n} material {getattr(r.materials, n).bsdf!r}" for n in ("walls", "ceiling", "floor")
           if getattr(r.materials, n).bsdf not in ("diffuse", "black")]
    return (f"room {room.name!r}: its {', '.join(why)} are beyond the light probes (an empty diffuse box), so the "
            "designs are judged in free space; judge the chosen one in the room with "
            "qadasim validate or the ray tracer (engine 'raytrace')")


def room_context(scene: Scene, opts, poses: np.ndarray, log: Callable[[str], None] | None = None
                 ) -> RoomContext | None:
    """The room of ``opts.room`` (None: ``scene``'s own room; ``"none"``: no room) for the design
    scene ``scene`` and its grid ``poses``, with its probes built or read once; None without a
    room. Raises :class:`~qadasim.errors.InputError` naming ``room`` when it has no room or other
    LEDs than the design scene."""
    room = room_scene_of(scene, opts)
    if room is None or unprobed_reason(room):
        return None
    base = room.replace({"grid": scene.grid.model_dump(mode="json")})
    popts = opts.probes
    hooded = scene.receiver.hood.enabled or any(v.key.startswith("hood.") for v in opts.vary)
    if hooded and "degree" not in popts.model_fields_set and not popts.probes:
        # a hood's sharp angular cut needs finer harmonics (benchmarks/README_hybrid.md: |Δp| median
        # 1.8e-3 at degree 16, 6e-4 at 24 against the ray tracer)
        if popts.directions > HOOD_DEGREE:
            popts = HybridOptions.model_validate(popts.given() | {"degree": HOOD_DEGREE})
        if log:
            log(f"hoods: light probes of degree {popts.degree}"
                + (" (give --degree to choose)" if popts.degree == HOOD_DEGREE else
                   f"; {HOOD_DEGREE} would resolve a hood better, but needs --directions above {HOOD_DEGREE}"))
    ps = get_probes(base, popts, log=log, poses=poses)
    return RoomContext(base, popts, ps)


def room_scene_for(ctx: RoomContext, design: Scene) -> Scene:
    """The room scene with the design's receiver, calibration and front end."""
    return ctx.scene.replace({"receiver": design.receiver.model_dump(mode="json"),
                              "calibration": design.calibration.model_dump(mode="json"),
                              "signal": design.signal.model_dump(mode="json")})


def position_bound(model: RoomModel, poses: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Cramér–Rao bound of the 3-D position [m] per pose (P,) for the ratios of ``model`` with
    independent noise ``sigma`` (P, L, 2); inf where the pose is not determined. The Jacobian is
    by central differences (the reflected light is clamped at the probed volume's faces, so its
    gradient there is one-sided)."""
    P = len(poses)
    J = np.empty(sigma.shape + (6,))
    for k in range(6):
        d = np.zeros(6)
        d[k] = STEPS[k]
        J[..., k] = (forward(model, poses + d) - forward(model, poses - d)) / (2 * STEPS[k])
    good = np.isfinite(sigma) & (sigma > 0) & np.all(np.isfinite(J), axis=-1)
    Jw = np.where(good[..., None], J / np.where(good, sigma, 1.0)[..., None], 0.0).reshape(P, -1, 6)
    F = np.einsum("pik,pil->pkl", Jw, Jw)
    out = np.full(P, np.inf)
    ok = np.linalg.cond(F) < 1e12
    if ok.any():
        C = np.linalg.inv(F[ok])
        out[ok] = np.sqrt(np.trace(C[:, :3, :3], axis1=1, axis2=2))
    return out


def _rms(e: np.ndarray) -> float | None:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else None


def multipath_metrics(design: Scene, ctx: RoomContext, poses: np.ndarray, opts) -> RoomMetrics | None:
    """The module's metrics for the calibrated design scene ``design`` at ``poses`` (its covered
    grid poses), in the room ``ctx`` (module docstring); None without a pose."""
    if len(poses) == 0:
        return None
    sc = room_scene_for(ctx, design)
    resp = render_hybrid(sc, poses, ctx.options, probes=ctx.probes, stderr=False)
    D, R = resp.direct_w, resp.multipath_tail_w
    d = D.sum(-1)
    ok = resp.ok & (d > 0)
    f = R.sum(-1)[ok] / d[ok]
    pd = np.stack(ratios(D), -1)[ok]
    pt = np.stack(resp.ratios(), -1)[ok]
    loc = locate(sc, poses, algorithm=opts.algorithm, inverse=opts.inverse_for(sc.receiver), response=resp)
    e = np.where(loc.ok, loc.errors["position"], np.nan)[:, 0] * 1e3
    fin = np.isfinite(e)
    ex, ey, ez = (np.where(loc.ok, loc.errors[k], np.nan)[:, 0] * 1e3 for k in ("x", "y", "z"))
    model = RoomModel(sc, ctx.options, ctx.probes)
    ra = locate(sc, poses, response=resp, room_model=model)
    er = np.where(ra.ok, ra.errors["position"], np.nan)[:, 0] * 1e3
    # the room-aware estimator's precision: the bound with the room's light against the direct light's
    kw = {"noise": opts.noise} | ({"snr_db": opts.snr_db} if opts.noise == "snr" and opts.snr_db is not None else {})
    sub = resp.subset(ok.all(1))
    bound = None
    if len(sub.poses):
        ps = poses[ok.all(1)]
        b_room = position_bound(model, ps, np.stack(predict_ratio_std(sub, sc, **kw), -1))
        direct = RoomModel(sc, ctx.options, None)
        b_dir = position_bound(direct, ps, np.stack(predict_ratio_std(render(sc, ps), sc, **kw), -1))
        both = np.isfinite(b_room) & np.isfinite(b_dir)
        if both.any():
            bound = RoomAwareBound(float(np.median(b_room[both])) * 1e3, float(np.median(b_dir[both])) * 1e3,
                                   float(np.median(b_room[both] / b_dir[both])))
    return RoomMetrics(float(np.median(f)), float(np.sum(pt * pd) / np.sum(pd * pd)), float(np.median(1.0 / (1.0 + f))),
                       _rms(e), float(np.nanpercentile(e, 90)) if fin.any() else None, int((~fin).sum()),
                       _rms(np.hypot(ex, ey)), float(np.mean(ez[fin])) if fin.any() else None, _rms(er),
                       int((~np.isfinite(er)).sum()), bound)
