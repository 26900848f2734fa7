"""Ray-traced engine: scene + poses → :class:`~qadasim.channel.ChannelResponse`.

Mitsuba 3 serves as a vectorised ray engine driven by our own Dr.Jit code (as Sionna RT does),
not by Mitsuba's integrators (their ``irradiancemeter`` never counts point emitters, mitsuba3
issue #365). Two static scenes, built once per call: the room (world frame, m) and the receiver
assembly (body frame, mm); rays cross between them through each pose's transform, so every pose
of a call shares one launch per replica and no BVH is rebuilt per pose.

Pipeline (one module per algorithm):

* :mod:`~qadasim.engines.raytrace.receiver_mesh` / :mod:`~qadasim.engines.raytrace.scenes` — geometry;
* :mod:`~qadasim.engines.raytrace.direct` — line of sight: one room visibility ray per (pose, LED), then
  rays from the LED through lattice points of the aperture opening onto the pads;
* :mod:`~qadasim.engines.raytrace.multipath` — 1..B bounces, next-event estimation to every LED, per LED,
  per bounce and per delay bin;
* :mod:`~qadasim.engines.raytrace.angular` — the receiver's traced angular response A_j(ω), shared by all
  poses and paths;
* :mod:`~qadasim.engines.raytrace.lighttrace` — first-bounce photons from every LED, connected to every
  pose, combined with gathering by the balance heuristic;
* :mod:`~qadasim.engines.raytrace.receiver_trace` — plate, housing, window (Snell + Fresnel), pads.

Options: :class:`~qadasim.config.RaytraceOptions` (one default per option, documented there),
resolved once into a :class:`~qadasim.engines.raytrace.plan.Plan` (orders, multipath mode, angular
response, photons, replicas), which the cost check and the diagnostics read too.

==============  ==========================================================================
stage           what it does
==============  ==========================================================================
set-up          the plan, the receiver and the room on the device (:mod:`.device`), the
                line-of-sight geometry
visibility      status per (pose, LED): one room ray each
direct          the traced direct light (:mod:`.direct`), or a photodiode's closed form
multipath       :class:`~qadasim.engines.raytrace.multipath.MultipathTracer`
response        power, standard errors, the CIR with the direct light in its delay bin,
                the status and the plan's diagnostics
==============  ==========================================================================

Reflection orders (``bounces``): an integer N traces exactly N orders; ``"all"`` (the default in
a room) traces ``orders`` of them one by one and adds every further order as ``multipath_tail_w``:
from the radiance cache iterated to convergence (``tolerance``: the bound on the geometric
remainder, relative to the total reflected power; box rooms), or by path tracing with Russian
roulette (any room). ``diagnostics.truncation`` states the orders computed and the truncation bound.

Receivers: the QADA (the traced assembly) or a bare photodiode (``receiver.type =
"photodiode"``: a Lambertian detector of area A and field of view FoV, facing the body's +z; its
line of sight is the closed form E·A for ψ ≤ FoV with the room's visibility ray, its reflected
light traced like the QADA's with the exact angular response A·[θ ≤ FoV]; one element).

Status per (pose, LED), as the analytic engine: ``behind`` (LED at or below the aperture
plane), ``not_emitted`` (I = 0 towards the receiver), ``occluded`` (the room blocks the line of
sight), ``outside_fov`` (no traced ray reached a pad), else ``ok``. The CIR holds the direct
power in the bin of its LED distance and the multipath power in the bins of its path lengths.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from ...channel import STATUS_CODE, ChannelResponse, Truncation
from ...config import RaytraceOptions, Scene
from ...geometry import as_poses
from ...sensor.photodiode import photodiode_power
from .backend import configure
from .device import Receiver, Room
from .direct import LOS, los, occlusion, trace_direct
from .multipath import SPEED_OF_LIGHT, MultipathResult, MultipathTracer
from .plan import REPLICAS, Plan, albedo_max, cut_bound, resolve, tail_orders

__all__ = ["render_raytrace", "REPLICAS"]


def _progress(total: int, enabled: bool | None, desc: str):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    return tqdm(total=total, desc=desc, unit="launch", file=sys.stderr, leave=False)


def render_raytrace(scene: Scene, poses, options: RaytraceOptions | None = None) -> ChannelResponse:
    """Render the optical channel by ray tracing (module docstring; options: :class:`RaytraceOptions`)."""
    o = options if options is not None else RaytraceOptions()
    info = configure(o.variant, o.threads)
    t_start = time.perf_counter()
    poses = as_poses(poses)
    receiver = Receiver(scene.receiver)
    room = Room(scene)
    plan = resolve(scene, poses.shape[0], o, diffuse=room.diffuse is not None)
    g = los(scene, poses)

    # ---- status and visibility (one ray per pose and LED)
    front = g.v[..., 2] > 1e-12
    emitted = g.I > 0
    occ, n_vis = occlusion(room.scene, g, front & emitted)

    bar = _progress(plan.direct_replicas + plan.multipath_replicas, o.progress, "raytrace")
    step = (lambda: bar.update(1)) if bar is not None else None
    t0 = time.perf_counter()
    direct, direct_se, d_rays, d_samples = _direct(plan, receiver, scene, g, front & emitted & ~occ, step)
    t_direct = time.perf_counter() - t0
    m, t_mp = None, 0.0
    rho = _albedo_max(scene, room)
    k_max = tail_orders(rho, plan.tolerance)
    if plan.multipath:
        t0 = time.perf_counter()
        m = MultipathTracer(plan, receiver, room, scene, g.R, room.inside(g.t, plan.wall_margin_m),
                            max_orders=k_max).run(step)
        t_mp = time.perf_counter() - t0
    if bar is not None:
        bar.close()

    status = np.zeros(occ.shape, np.int8)
    status[direct.sum(-1) <= 0] = STATUS_CODE["outside_fov"]
    status[occ] = STATUS_CODE["occluded"]
    status[~emitted] = STATUS_CODE["not_emitted"]
    status[~front] = STATUS_CODE["behind"]
    rx = m.rays_receiver if m is not None else 0
    diag = plan.diagnostics(
        variant=info.variant, threads=info.threads, receiver=scene.receiver.type, samples=d_samples,
        paths=m.paths if m is not None else 0, photons=m.photons if m is not None else 0,
        rays_by_scene={"receiver": int(d_rays + rx), "room": int(n_vis + (m.rays - rx if m is not None else 0))},
        truncation=_truncation(m, plan, rho, k_max) if plan.tail else None,
        time_s={"direct": t_direct, "multipath": t_mp, "total": time.perf_counter() - t_start})
    return _response(scene, poses, o, g, direct, direct_se, status, m, d_rays + n_vis, diag)


def _direct(plan: Plan, receiver: Receiver, scene: Scene, g: LOS, lit: np.ndarray, step):
    """Direct light where ``lit`` (P, L): (power (P, L, Q) [W], standard error [W], rays, samples)."""
    if plan.photodiode:     # a point detector: the closed form, exactly (no Monte Carlo)
        cos_psi = g.v[..., 2]
        e_plane = np.where(cos_psi > 0, g.I * cos_psi / g.dist**2, 0.0)
        direct = np.where(lit[..., None], photodiode_power(scene.receiver, g.v, e_plane), 0.0)
        return direct, np.zeros_like(direct), 0, 0
    d = trace_direct(receiver.rs, scene, g, lit, samples=plan.samples, replicas=plan.direct_replicas,
                     seed=plan.seed, source=plan.source, step=step)
    return d.power_w, d.stderr_w, d.rays, d.samples


def _response(scene: Scene, poses: np.ndarray, o: RaytraceOptions, g: LOS, direct: np.ndarray,
              direct_se: np.ndarray, status: np.ndarray, m: MultipathResult | None, rays: int,
              diag) -> ChannelResponse:
    """The ChannelResponse: direct light, multipath ``m`` (or none), the CIR with the direct
    light in the delay bin of its distance."""
    P, L, Q = direct.shape
    if m is not None:
        multipath, mp_se, mp_tse, cir, tail = m.power_w, m.stderr_w, m.total_se_w, m.cir_w, m.tail_w
        rays += m.rays
    else:
        multipath, mp_se, mp_tse, tail = np.zeros((P, L, Q, 0)), np.zeros((P, L, Q, 0)), np.zeros((P, L, Q)), None
        cir = np.zeros((P, L, Q, int(np.ceil(np.max(g.dist) / SPEED_OF_LIGHT / o.cir_bin_s)) + 1))
    # direct light into the delay bin of its distance (grow the CIR if needed)
    tb = np.floor(g.dist / SPEED_OF_LIGHT / o.cir_bin_s).astype(int)
    if tb.max() >= cir.shape[-1]:
        cir = np.concatenate([cir, np.zeros(cir.shape[:-1] + (tb.max() + 1 - cir.shape[-1],))], axis=-1)
    pi, li = np.indices((P, L))
    cir[pi, li, :, tb] += direct

    power = direct + multipath.sum(-1) + (tail if tail is not None else 0.0)
    resp_a_w = scene.led_responsivity[:, None]               # (L, 1): each LED's light
    mp = m is not None
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=status, direct_w=direct, multipath_w=multipath if mp else None,
                           multipath_tail_w=tail, stderr_w=np.sqrt(direct_se**2 + mp_tse**2), cir_w=cir,
                           cir_bin_s=o.cir_bin_s, engine="raytrace", rays_traced=int(rays),
                           led_power_w=np.array([led.power_w for led in scene.leds]),
                           direct_stderr_w=direct_se, multipath_stderr_w=mp_se if mp else None,
                           multipath_tail_stderr_w=m.tail_se_w if mp else None,
                           reflected_stderr_w=mp_tse if mp else None, options=o, diagnostics=diag)


def _albedo_max(scene: Scene, room: Room) -> float | None:
    """The room's largest reflectance [-]: from what Mitsuba loaded where every surface is uniform
    diffuse (an XML room's too), else from the scene model (None: unknown, an XML room of other
    materials)."""
    if room.diffuse is not None:
        rho = np.asarray(room.diffuse[0], float)
        return float(rho.max()) if rho.size else 0.0
    return albedo_max(scene)


def _truncation(m: MultipathResult, plan: Plan, rho_max: float | None, k_max: int) -> Truncation:
    """What the all-orders result leaves out, and how sure that is. Path tracing claims
    convergence only where the cut's bound (:func:`~.plan.cut_bound`) meets the tolerance: a room
    with ρ → 1 keeps its light for thousands of reflections (issue 23.14: at ρ = 0.999 the cut
    at 256 lost 77 % of it and said converged)."""
    if plan.mode == "cache":
        cs = m.caches or []
        return Truncation(method="radiance cache to convergence + geometric tail",
                          orders=int(max(c.orders for c in cs)) if cs else plan.orders,
                          tolerance=plan.tolerance, converged=bool(all(c.converged for c in cs)),
                          ratio_per_order=np.mean([c.ratio for c in cs], axis=0).tolist() if cs else None,
                          extrapolated_fraction=np.mean([c.extrapolated for c in cs], axis=0).tolist() if cs else None,
                          error_fraction=np.max([c.error for c in cs], axis=0).tolist() if cs else None)
    bound = cut_bound(rho_max, k_max)
    why = "" if rho_max is not None else "; the room's largest reflectance is unknown, so nothing bounds the cut"
    return Truncation(method="path tracing with Russian roulette, cut after the longest path (unbiased before "
                             f"the cut; its variance is in the standard error){why}",
                      orders=int(k_max), tolerance=plan.tolerance, converged=bool(bound <= plan.tolerance),
                      error_fraction=float(bound) if np.isfinite(bound) else None)
