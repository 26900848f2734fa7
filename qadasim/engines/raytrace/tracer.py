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

Options: :class:`~qadasim.config.RaytraceOptions` (one default per option, documented there).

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
from ...config import Photodiode, RaytraceOptions, Scene
from ...geometry import as_poses
from ...sensor.photodiode import photodiode_power
from .angular import PhotodiodeResponse
from .backend import configure
from .direct import los, occlusion, trace_direct
from .multipath import SPEED_OF_LIGHT, trace_multipath
from .plan import REPLICAS, Plan, resolve
from .receiver_mesh import build_receiver
from .scenes import diffuse_table, receiver_scene, room_scene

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
    rcv = scene.receiver
    pd = isinstance(rcv, Photodiode)
    info = configure(o.variant, o.threads)

    t_start = time.perf_counter()
    poses = as_poses(poses)
    P, L = poses.shape[0], len(scene.leds)
    Q = rcv.quadrants
    rs = None if pd else receiver_scene(build_receiver(rcv))
    room = room_scene(scene)
    diffuse = diffuse_table(room)
    plan = resolve(scene, P, o, diffuse=diffuse is not None)
    g = los(scene, poses)

    # ---- status and visibility (one ray per pose and LED)
    front = g.v[..., 2] > 1e-12
    emitted = g.I > 0
    occ, n_vis = occlusion(room, g, front & emitted)
    lit = front & emitted & ~occ

    bar = _progress(plan.direct_replicas + plan.multipath_replicas, o.progress, "raytrace")
    step = (lambda: bar.update(1)) if bar is not None else None
    t0 = time.perf_counter()
    if pd:      # a point detector: the closed form, exactly (no Monte Carlo)
        cos_psi = g.v[..., 2]
        e_plane = np.where(cos_psi > 0, g.I * cos_psi / g.dist**2, 0.0)
        direct = np.where(lit[..., None], photodiode_power(rcv, g.v, e_plane), 0.0)
        direct_se, d_rays, d_samples = np.zeros_like(direct), 0, 0
    else:
        d = trace_direct(rs, scene, g, lit, samples=plan.samples, replicas=plan.direct_replicas, seed=plan.seed,
                         source=plan.source, step=step)
        direct, direct_se, d_rays, d_samples = d.power_w, d.stderr_w, d.rays, d.samples
    t_direct = time.perf_counter() - t0
    rays = d_rays + n_vis

    # ---- multipath
    tail = tail_se = None
    truncation = None
    if plan.multipath:
        t0 = time.perf_counter()
        response = PhotodiodeResponse(rcv.area_mm2, np.radians(rcv.fov_deg)) if pd else None
        t_room = g.t
        if plan.wall_margin_m is not None:
            lo, hi = scene.room.bounds()
            t_room = np.clip(g.t, lo + plan.wall_margin_m, hi - plan.wall_margin_m)
        cache = ({"tolerance": plan.tolerance} if plan.tail else {}) if plan.mode == "cache" else None
        m = trace_multipath(rs, room, scene, g.R, t_room, paths=plan.paths, bounces=plan.orders,
                            replicas=plan.multipath_replicas, seed=plan.seed, cir_bin_s=plan.cir_bin_s,
                            convex=plan.convex, diffuse=diffuse, cache=cache,
                            angular={} if plan.angular == "table" else None, photons=plan.photons or None,
                            tail=plan.tail, max_orders=MAX_ORDERS, response=response, step=step)
        t_mp = time.perf_counter() - t0
        multipath, mp_se, mp_tse, cir = m.power_w, m.stderr_w, m.total_se_w, m.cir_w
        tail, tail_se = m.tail_w, m.tail_se_w
        rays += m.rays
        paths_used, photons_used = m.paths, m.photons
        if plan.tail:
            truncation = _truncation(m, plan)
    else:
        t_mp, photons_used = 0.0, 0
        multipath = np.zeros((P, L, Q, 0))
        mp_se = np.zeros((P, L, Q, 0))
        mp_tse = np.zeros((P, L, Q))
        T = int(np.ceil(np.max(g.dist) / SPEED_OF_LIGHT / o.cir_bin_s)) + 1
        cir = np.zeros((P, L, Q, T))
        paths_used = 0
    if bar is not None:
        bar.close()

    # direct light into the delay bin of its distance (grow the CIR if needed)
    tb = np.floor(g.dist / SPEED_OF_LIGHT / o.cir_bin_s).astype(int)
    if tb.max() >= cir.shape[-1]:
        cir = np.concatenate([cir, np.zeros(cir.shape[:-1] + (tb.max() + 1 - cir.shape[-1],))], axis=-1)
    pi, li = np.indices((P, L))
    cir[pi, li, :, tb] += direct

    power = direct + multipath.sum(-1) + (tail if tail is not None else 0.0)
    stderr = np.sqrt(direct_se**2 + mp_tse**2)
    status = np.zeros((P, L), np.int8)
    status[direct.sum(-1) <= 0] = STATUS_CODE["outside_fov"]
    status[occ] = STATUS_CODE["occluded"]
    status[~emitted] = STATUS_CODE["not_emitted"]
    status[~front] = STATUS_CODE["behind"]
    resp_a_w = rcv.responsivity_a_per_w if pd else rcv.diode.responsivity_a_per_w
    do_mp = plan.multipath
    diag = plan.diagnostics(
        variant=info.variant, threads=info.threads, receiver=rcv.type, samples=d_samples, paths=paths_used,
        photons=photons_used,
        rays_by_scene={"receiver": int(d_rays + (m.rays_receiver if do_mp else 0)),
                       "room": int(n_vis + (m.rays - m.rays_receiver if do_mp else 0))},
        truncation=truncation,
        time_s={"direct": t_direct, "multipath": t_mp, "total": time.perf_counter() - t_start})
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=status, direct_w=direct, multipath_w=multipath if do_mp else None,
                           multipath_tail_w=tail, stderr_w=stderr, cir_w=cir, cir_bin_s=o.cir_bin_s,
                           engine="raytrace", rays_traced=int(rays),
                           led_power_w=np.array([led.power_w for led in scene.leds]),
                           direct_stderr_w=direct_se, multipath_stderr_w=mp_se if do_mp else None,
                           multipath_tail_stderr_w=tail_se, reflected_stderr_w=mp_tse if do_mp else None,
                           options=o, diagnostics=diag)


def _truncation(m, plan: Plan) -> Truncation:
    """What the all-orders result leaves out, and how sure that is."""
    if plan.mode == "cache":
        cs = m.caches or []
        return Truncation(method="radiance cache to convergence + geometric tail",
                          orders=int(max(c.orders for c in cs)) if cs else plan.orders,
                          tolerance=plan.tolerance, converged=bool(all(c.converged for c in cs)),
                          ratio_per_order=np.mean([c.ratio for c in cs], axis=0).tolist() if cs else None,
                          extrapolated_fraction=np.mean([c.extrapolated for c in cs], axis=0).tolist() if cs else None,
                          error_fraction=np.max([c.error for c in cs], axis=0).tolist() if cs else None)
    return Truncation(method="path tracing with Russian roulette (unbiased; its variance is in the standard error)",
                      orders=int(MAX_ORDERS), tolerance=None, converged=True, error_fraction=0.0)


#: the longest path of the Russian-roulette tail [vertices]; the bias of the cut is below ρ^MAX_ORDERS
MAX_ORDERS = 256
