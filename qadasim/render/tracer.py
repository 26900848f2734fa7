"""Ray-traced engine: scene + poses → :class:`~qadasim.render.response.ChannelResponse`.

Mitsuba 3 serves as a vectorised ray engine driven by our own Dr.Jit code (as Sionna RT does),
not by Mitsuba's integrators (their ``irradiancemeter`` never counts point emitters, mitsuba3
issue #365). Two static scenes, built once per call: the room (world frame, m) and the receiver
assembly (body frame, mm); rays cross between them through each pose's transform, so every pose
of a call shares one launch per replica and no BVH is rebuilt per pose.

Pipeline (one module per algorithm):

* :mod:`~qadasim.render.receiver_mesh` / :mod:`~qadasim.render.scenes` — geometry;
* :mod:`~qadasim.render.direct` — line of sight: one room visibility ray per (pose, LED), then
  rays from the LED through lattice points of the aperture opening onto the pads;
* :mod:`~qadasim.render.multipath` — 1..B bounces, next-event estimation to every LED, per LED,
  per bounce and per delay bin;
* :mod:`~qadasim.render.angular` — the receiver's traced angular response A_j(ω), shared by all
  poses and paths;
* :mod:`~qadasim.render.lighttrace` — first-bounce photons from every LED, connected to every
  pose, combined with gathering by the balance heuristic;
* :mod:`~qadasim.render.receiver_trace` — plate, housing, window (Snell + Fresnel), pads.

Options of :func:`render_raytrace`:

==============  ==================================================================
bounces         reflections for multipath, 0 = direct only [-]; default 0 without a
                room, 3 with one
samples         direct-light lattice points per (pose, LED) over all replicas [-]
                (default 98304: ≤ 0.2 % per quadrant vs the exact overlap)
paths           multipath paths per pose and quadrant [-] (default 2048; 4·paths
                paths per pose are traced)
replicas        independent randomisations for the standard errors [-] (default 4
                direct, 8 multipath)
seed            integer seed; the same seed gives identical results (default 0)
cir_bin_s       delay-bin width of the channel impulse response [s] (default 1 ns)
source          ``"point"`` (physics: rays diverge from the LED, default) or
                ``"parallel"`` (the analytic model's far-field assumption)
multipath       ``"path"``: path tracing with NEE at every vertex; ``"cache"``: bounce 1
                by NEE, bounces ≥ 2 from a radiance cache shared by all poses (diffuse
                box rooms; 5–20× less variance per ray); ``"auto"`` (default): the
                cache where it applies and the call has ≥ 16 poses
photons         first-bounce photons per LED over all replicas [-] (default 16384;
                0 = gathering only); used where the angular table is and the room
                is uniformly diffuse
angular         ``"table"``: the receiver's angular response traced once per call
                and replica and looked up per path; ``"rays"``: 8 receiver rays per
                path; ``"auto"`` (default): the table when the assembly has one
                entry face (housing enabled)
progress        tqdm bar on stderr; None = only when stderr is a terminal
variant         Mitsuba variant (``llvm_ad_mono``, ``cuda_ad_mono``, ``auto``)
threads         Dr.Jit worker threads [-]
==============  ==================================================================

Status per (pose, LED), as the analytic engine: ``behind`` (LED at or below the aperture
plane), ``not_emitted`` (I = 0 towards the receiver), ``occluded`` (the room blocks the line of
sight), ``outside_fov`` (no traced ray reached a pad), else ``ok``. The CIR holds the direct
power in the bin of its LED distance and the multipath power in the bins of its path lengths.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from ..config import QADA, Scene
from ..geometry import as_poses
from .response import STATUS_CODE, ChannelResponse

__all__ = ["render_raytrace", "DEFAULTS"]

DEFAULTS = {"samples": 98304, "paths": 2048, "photons": 16384, "direct_replicas": 4, "multipath_replicas": 8,
            "cir_bin_s": 1e-9, "seed": 0, "source": "point"}


def _progress(total: int, enabled: bool | None, desc: str):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="launch", file=sys.stderr, leave=False)


def render_raytrace(scene: Scene, poses, *, bounces: int | None = None, samples: int | None = None,
                    paths: int | None = None, seed: int | None = None, cir_bin_s: float | None = None,
                    source: str | None = None, replicas: int | None = None, progress: bool | None = None,
                    multipath: str = "auto", photons: int | None = None, angular: str = "auto",
                    variant: str | None = None, threads: int | None = None, **unknown) -> ChannelResponse:
    """Render the optical channel by ray tracing (see the module doc for the options)."""
    if unknown:
        raise TypeError(f"render_raytrace: unknown option(s) {sorted(unknown)}")
    from .backend import configure

    if not isinstance(scene.receiver, QADA):
        raise ValueError("engine 'raytrace' models QADA receivers only (receiver.type = 'qada')")
    info = configure(variant, threads)
    from .direct import los, occlusion, trace_direct
    from .multipath import SPEED_OF_LIGHT, trace_multipath
    from .receiver_mesh import build_receiver
    from .scenes import diffuse_table, receiver_scene, room_scene

    t_start = time.perf_counter()
    poses = as_poses(poses)
    P, L = poses.shape[0], len(scene.leds)
    samples = int(DEFAULTS["samples"] if samples is None else samples)
    paths = int(DEFAULTS["paths"] if paths is None else paths)
    photons = int(DEFAULTS["photons"] if photons is None else photons)
    if angular not in ("auto", "table", "rays"):
        raise ValueError(f"angular: {angular!r}; choose 'auto', 'table' or 'rays'")
    seed = int(DEFAULTS["seed"] if seed is None else seed)
    cir_bin_s = float(DEFAULTS["cir_bin_s"] if cir_bin_s is None else cir_bin_s)
    source = DEFAULTS["source"] if source is None else source
    if bounces is None:
        bounces = 0 if scene.room is None else 3
    bounces = int(bounces)
    if samples < 2 or paths < 1 or bounces < 0 or cir_bin_s <= 0 or photons < 0:
        raise ValueError("samples ≥ 2, paths ≥ 1, photons ≥ 0, bounces ≥ 0 and cir_bin_s > 0 are required")
    k_dir = replicas or DEFAULTS["direct_replicas"]
    k_mp = replicas or DEFAULTS["multipath_replicas"]

    rs = receiver_scene(build_receiver(scene.receiver))
    room = room_scene(scene)
    g = los(scene, poses)

    # ---- status and visibility (one ray per pose and LED)
    front = g.v[..., 2] > 1e-12
    emitted = g.I > 0
    occ, n_vis = occlusion(room, g, front & emitted)
    lit = front & emitted & ~occ

    do_mp = bounces > 0 and room is not None
    bar = _progress(k_dir + (k_mp if do_mp else 0), progress, "raytrace")
    step = (lambda: bar.update(1)) if bar is not None else None
    t0 = time.perf_counter()
    d = trace_direct(rs, scene, g, lit, samples=samples, replicas=k_dir, seed=seed, source=source, step=step)
    t_direct = time.perf_counter() - t0
    direct = d.power_w
    rays = d.rays + n_vis

    # ---- multipath
    B = bounces if do_mp else 0
    if do_mp:
        t0 = time.perf_counter()
        from .radiance_cache import usable

        convex = scene.room.kind == "box" and not scene.room.meshes   # no shadow rays needed
        if multipath not in ("auto", "cache", "path"):
            raise ValueError(f"multipath: {multipath!r}; choose 'auto', 'cache' or 'path'")
        # the cache costs ~2·10⁷ rays per call whatever the pose count: worth it from ~16 poses
        use_cache = multipath == "cache" or (multipath == "auto" and usable(scene, room) and P >= 16)
        if use_cache and not usable(scene, room):
            raise ValueError("multipath='cache' needs a box room with diffuse materials and no meshes")
        mp_mode = "cache" if use_cache else "path"
        from .angular import applies

        if angular == "table" and not applies(rs.assembly):
            raise ValueError("angular='table' needs a receiver with one entry face (housing enabled)")
        use_table = angular != "rays" and applies(rs.assembly)
        diffuse = diffuse_table(room)
        lt = use_table and diffuse is not None and photons > 0
        m = trace_multipath(rs, room, scene, g.R, g.t, paths=4 * paths, bounces=bounces, replicas=k_mp,
                            seed=seed, cir_bin_s=cir_bin_s, convex=convex, diffuse=diffuse,
                            cache={} if use_cache else None, angular={} if use_table else None,
                            photons=-(-photons // k_mp) if lt else None, step=step)
        t_mp = time.perf_counter() - t0
        multipath, mp_se, mp_tse, cir = m.power_w, m.stderr_w, m.total_se_w, m.cir_w
        rays += m.rays
        paths_used = m.paths
    else:
        t_mp, mp_mode, use_table, lt = 0.0, None, False, False
        multipath = np.zeros((P, L, 4, 0))
        mp_se = np.zeros((P, L, 4, 0))
        mp_tse = np.zeros((P, L, 4))
        T = int(np.ceil(np.max(g.dist) / SPEED_OF_LIGHT / cir_bin_s)) + 1
        cir = np.zeros((P, L, 4, T))
        paths_used = 0
    if bar is not None:
        bar.close()

    # direct light into the delay bin of its distance (grow the CIR if needed)
    tb = np.floor(g.dist / SPEED_OF_LIGHT / cir_bin_s).astype(int)
    if tb.max() >= cir.shape[-1]:
        cir = np.concatenate([cir, np.zeros(cir.shape[:-1] + (tb.max() + 1 - cir.shape[-1],))], axis=-1)
    pi, li = np.indices((P, L))
    cir[pi, li, :, tb] += direct

    power = direct + multipath.sum(-1)
    stderr = np.sqrt(d.stderr_w**2 + mp_tse**2)
    status = np.zeros((P, L), np.int8)
    status[direct.sum(-1) <= 0] = STATUS_CODE["outside_fov"]
    status[occ] = STATUS_CODE["occluded"]
    status[~emitted] = STATUS_CODE["not_emitted"]
    status[~front] = STATUS_CODE["behind"]
    resp_a_w = scene.receiver.diode.responsivity_a_per_w
    meta = {
        "variant": info.variant, "threads": info.threads, "source": source, "seed": seed,
        "samples": d.samples, "direct_replicas": k_dir, "paths_per_pose": paths_used,
        "multipath_replicas": k_mp if do_mp else 0, "bounces": B, "multipath_mode": mp_mode,
        "angular": "table" if use_table else ("rays" if do_mp else None),
        "photons_per_led": m.photons if lt else 0,
        "rays_by_scene": {"receiver": int(d.rays + (m.rays_receiver if do_mp else 0)),
                          "room": int(n_vis + (m.rays - m.rays_receiver if do_mp else 0))},
        "direct_stderr_w": d.stderr_w, "multipath_stderr_w": mp_se, "multipath_total_stderr_w": mp_tse,
        "time_s": {"direct": t_direct, "multipath": t_mp, "total": time.perf_counter() - t_start},
    }
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=status, direct_w=direct, multipath_w=multipath if do_mp else None,
                           stderr_w=stderr, cir_w=cir, cir_bin_s=cir_bin_s, engine="raytrace",
                           rays_traced=int(rays), meta=meta)
