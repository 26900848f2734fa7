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

from ...channel import STATUS_CODE, ChannelResponse, RaytraceDiagnostics, Truncation
from ...config import Photodiode, RaytraceOptions, Scene
from ...errors import OptionsError
from ...geometry import as_poses
from ...sensor.photodiode import photodiode_power
from .angular import PhotodiodeResponse, applies
from .backend import configure
from .direct import los, occlusion, trace_direct
from .multipath import SPEED_OF_LIGHT, trace_multipath
from .radiance_cache import usable
from .receiver_mesh import build_receiver
from .scenes import diffuse_table, receiver_scene, room_scene

__all__ = ["render_raytrace", "REPLICAS"]

#: replicas (independent randomisations) when the options leave them unset
REPLICAS = {"direct": 4, "multipath": 8}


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
    samples, paths, photons, seed, cir_bin_s, source = o.samples, o.paths, o.photons, o.seed, o.cir_bin_s, o.source
    multipath, angular, progress = o.multipath, o.angular, o.progress
    bounces = o.resolved_bounces(scene.room is not None)
    all_orders = bounces == "all"
    k_dir = o.replicas or REPLICAS["direct"]
    k_mp = o.replicas or REPLICAS["multipath"]

    rs = None if pd else receiver_scene(build_receiver(rcv))
    room = room_scene(scene)
    g = los(scene, poses)

    # ---- status and visibility (one ray per pose and LED)
    front = g.v[..., 2] > 1e-12
    emitted = g.I > 0
    occ, n_vis = occlusion(room, g, front & emitted)
    lit = front & emitted & ~occ

    do_mp = room is not None and (all_orders or bounces > 0)
    B = (o.orders if all_orders else bounces) if do_mp else 0
    bar = _progress((0 if pd else k_dir) + (k_mp if do_mp else 0), progress, "raytrace")
    step = (lambda: bar.update(1)) if bar is not None else None
    t0 = time.perf_counter()
    if pd:      # a point detector: the closed form, exactly (no Monte Carlo)
        cos_psi = g.v[..., 2]
        e_plane = np.where(cos_psi > 0, g.I * cos_psi / g.dist**2, 0.0)
        direct = np.where(lit[..., None], photodiode_power(rcv, g.v, e_plane), 0.0)
        direct_se, d_rays, d_samples = np.zeros_like(direct), 0, 0
    else:
        d = trace_direct(rs, scene, g, lit, samples=samples, replicas=k_dir, seed=seed, source=source, step=step)
        direct, direct_se, d_rays, d_samples = d.power_w, d.stderr_w, d.rays, d.samples
    t_direct = time.perf_counter() - t0
    rays = d_rays + n_vis

    # ---- multipath
    tail = tail_se = None
    truncation = None
    if do_mp:
        t0 = time.perf_counter()
        convex = scene.room.kind == "box" and not scene.room.meshes   # no shadow rays needed
        # the cache costs ~2·10⁷ rays per call whatever the pose count: worth it from ~16 poses
        use_cache = multipath == "cache" or (multipath == "auto" and usable(scene, room) and P >= 16)
        if use_cache and not usable(scene, room):
            raise OptionsError("multipath: 'cache' needs a box room with diffuse materials and no meshes")
        mp_mode = "cache" if use_cache else "path"
        if pd:
            response, use_table = PhotodiodeResponse(rcv.area_mm2, np.radians(rcv.fov_deg)), True
        else:
            response = None
            if angular == "table" and not applies(rs.assembly):
                raise OptionsError("angular: 'table' needs a receiver with one entry face (housing enabled)")
            use_table = angular != "rays" and applies(rs.assembly)
        diffuse = diffuse_table(room)
        lt = use_table and diffuse is not None and photons > 0
        cache_opts = {"tolerance": o.tolerance} if all_orders else {}
        # a receiver on a wall of a box gathers from 1 mm inside it: from the wall's plane the rays
        # towards it start on it and slip through, losing the wall's light (as the cache's rim nodes)
        t_room = g.t
        if scene.room.kind == "box":
            lo, hi = scene.room.bounds()
            t_room = np.clip(g.t, lo + 1e-3, hi - 1e-3)
        m = trace_multipath(rs, room, scene, g.R, t_room, paths=4 * paths, bounces=B, replicas=k_mp,
                            seed=seed, cir_bin_s=cir_bin_s, convex=convex, diffuse=diffuse,
                            cache=cache_opts if use_cache else None, angular={} if use_table and not pd else None,
                            photons=-(-photons // k_mp) if lt else None, tail=all_orders, max_orders=MAX_ORDERS,
                            response=response,
                            step=step)
        t_mp = time.perf_counter() - t0
        multipath, mp_se, mp_tse, cir = m.power_w, m.stderr_w, m.total_se_w, m.cir_w
        tail, tail_se = m.tail_w, m.tail_se_w
        rays += m.rays
        paths_used = m.paths
        if all_orders:
            truncation = _truncation(m, mp_mode, o)
    else:
        t_mp, mp_mode, use_table, lt = 0.0, None, False, False
        multipath = np.zeros((P, L, Q, 0))
        mp_se = np.zeros((P, L, Q, 0))
        mp_tse = np.zeros((P, L, Q))
        T = int(np.ceil(np.max(g.dist) / SPEED_OF_LIGHT / cir_bin_s)) + 1
        cir = np.zeros((P, L, Q, T))
        paths_used = 0
    if bar is not None:
        bar.close()

    # direct light into the delay bin of its distance (grow the CIR if needed)
    tb = np.floor(g.dist / SPEED_OF_LIGHT / cir_bin_s).astype(int)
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
    diag = RaytraceDiagnostics(
        variant=info.variant, threads=info.threads, receiver=rcv.type, source=None if pd else source, seed=seed,
        samples=d_samples, direct_replicas=0 if pd else k_dir, bounces="all" if all_orders and do_mp else B,
        orders_traced=B, paths_per_pose=paths_used, photons_per_led=m.photons if lt else 0,
        multipath_replicas=k_mp if do_mp else 0, multipath_mode=mp_mode,
        angular=("exact" if pd else "table" if use_table else "rays") if do_mp else None,
        rays_by_scene={"receiver": int(d_rays + (m.rays_receiver if do_mp else 0)),
                       "room": int(n_vis + (m.rays - m.rays_receiver if do_mp else 0))},
        truncation=truncation,
        time_s={"direct": t_direct, "multipath": t_mp, "total": time.perf_counter() - t_start})
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=status, direct_w=direct, multipath_w=multipath if do_mp else None,
                           multipath_tail_w=tail, stderr_w=stderr, cir_w=cir, cir_bin_s=cir_bin_s,
                           engine="raytrace", rays_traced=int(rays),
                           led_power_w=np.array([led.power_w for led in scene.leds]),
                           direct_stderr_w=direct_se, multipath_stderr_w=mp_se if do_mp else None,
                           multipath_tail_stderr_w=tail_se, reflected_stderr_w=mp_tse if do_mp else None,
                           options=o, diagnostics=diag)


def _truncation(m, mode: str, o: RaytraceOptions) -> Truncation:
    """What the all-orders result leaves out, and how sure that is."""
    if mode == "cache":
        cs = m.caches or []
        return Truncation(method="radiance cache to convergence + geometric tail",
                          orders=int(max(c.orders for c in cs)) if cs else o.orders,
                          tolerance=o.tolerance, converged=bool(all(c.converged for c in cs)),
                          ratio_per_order=np.mean([c.ratio for c in cs], axis=0).tolist() if cs else None,
                          extrapolated_fraction=np.mean([c.extrapolated for c in cs], axis=0).tolist() if cs else None,
                          error_fraction=np.max([c.error for c in cs], axis=0).tolist() if cs else None)
    return Truncation(method="path tracing with Russian roulette (unbiased; its variance is in the standard error)",
                      orders=int(MAX_ORDERS), tolerance=None, converged=True, error_fraction=0.0)


#: the longest path of the Russian-roulette tail [vertices]; the bias of the cut is below ρ^MAX_ORDERS
MAX_ORDERS = 256
