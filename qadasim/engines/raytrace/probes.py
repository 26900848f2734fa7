"""Light probes, traced: the reflected radiance arriving at points of a grid from every direction.

For a probe point x and a direction ω, the ray from x along ω meets the room at y, and the
radiance arriving at x from y after k ≥ 1 reflections, summed over every order, is

    L_l(x, ω) = ρ(y)/π · E_l(y)  +  R_l(y)

with E_l(y) the exact irradiance of LED l at y (next-event estimation, a shadow ray in a room with
meshes) and R_l(y) the radiance cache's rest level (orders 2 … ∞ converged,
:mod:`~qadasim.engines.raytrace.radiance_cache`). Direct light is left out (the hybrid engine
keeps it exact). The values on a direction quadrature are projected on real spherical harmonics
(:mod:`qadasim.engines.sh`) by the caller.

==============  ==========================================================
scene, room     qadasim Scene (a diffuse box room) and its ``mi.Scene``
points          (N, 3) probe points [m]
dirs            (D, 3) unit directions (world) [-]
cache           a :class:`~qadasim.engines.raytrace.radiance_cache.RadianceCache` built with
                ``tail = True`` (its levels sum to orders 2 … ∞)
returns         (L, N, D) radiance [W/(m² sr)] and the rays cast
==============  ==========================================================
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...config import HybridOptions, Photodiode, Scene
from ...errors import ProbeError
from .. import sh
from .angular import build_table, lookup_table
from .backend import configure
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .plan import cache_applies
from .radiance_cache import build_cache, interpolate
from .receiver_mesh import build_receiver
from .scenes import diffuse_table, receiver_scene, room_scene

__all__ = ["probe_radiance", "build_probes", "angular_response"]


def probe_radiance(scene, room, points: np.ndarray, dirs: np.ndarray, cache, diffuse, *, convex: bool = True,
                   max_lanes: int = 1 << 21) -> tuple[np.ndarray, int]:
    N, D, L = len(points), len(dirs), len(scene.leds)
    f32 = lambda a: mi.Float(np.ascontiguousarray(np.asarray(a, float).ravel(), np.float32))
    table = f32(intensity_table(scene.leds))
    lp = f32(scene.led_positions.T)
    la = f32(np.array([led.pointing for led in scene.leds], float).T)
    led_pos = [mi.Point3f(*[dr.gather(mi.Float, lp, dr.opaque(mi.UInt32, l + k * L)) for k in range(3)])
               for l in range(L)]
    led_axis = [mi.Vector3f(*[dr.gather(mi.Float, la, dr.opaque(mi.UInt32, l + k * L)) for k in range(3)])
                for l in range(L)]
    pts, dd = f32(np.asarray(points).T), f32(np.asarray(dirs).T)
    out = np.zeros((L, N, D))
    rays = 0
    per = max(1, max_lanes // D)                                  # points per launch
    for p0 in range(0, N, per):
        n = min(per, N - p0)
        idx = dr.arange(mi.UInt32, n * D)
        pi = idx // dr.opaque(mi.UInt32, D) + dr.opaque(mi.UInt32, p0)
        di = idx % dr.opaque(mi.UInt32, D)
        o = mi.Point3f(*[dr.gather(mi.Float, pts, pi + k * N) for k in range(3)])
        w = mi.Vector3f(*[dr.gather(mi.Float, dd, di + k * D) for k in range(3)])
        si = room.ray_intersect(mi.Ray3f(o, w), mi.RayFlags.Minimal, False)
        active = si.is_valid()
        sid = dr.reinterpret_array(mi.UInt32, si.shape)
        rho = dr.gather(mi.Float, diffuse[0], sid, active)
        two = dr.gather(mi.Bool, diffuse[1], sid, active)
        facing = dr.dot(si.n, w) < 0
        nrm = dr.select(facing, si.n, -si.n)
        rho = dr.select(active & (facing | two), rho, 0.0)
        rest = [mi.Float(0.0) for _ in range(L)]
        for lev in range(cache.levels + 1):                       # orders 2, 3 … and the rest
            part, _ = interpolate(cache, (cache.rad, cache.tau), si, active, L, lev)
            rest = [a + b for a, b in zip(rest, part)]
        vals = []
        n_sh = mi.UInt32(0)
        for l in range(L):
            to = led_pos[l] - si.p
            dist = dr.norm(to)
            wl = to / dist
            I = lookup(table, TABLE_NODES, mi.UInt32(l), angle_between(-wl, led_axis[l]))
            e = rho * dr.inv_pi * I * dr.maximum(dr.dot(nrm, wl), 0.0) / dr.square(dist)
            test = active & (e > 0)
            if not convex:
                test &= ~room.ray_test(si.spawn_ray_to(led_pos[l]), test)
                n_sh += mi.UInt32(active & (e > 0))
            vals.append(dr.select(test, e, 0.0) + dr.select(active, rest[l], 0.0))
        cnt = dr.sum(mi.UInt64(n_sh))
        dr.eval(vals, cnt)
        for l in range(L):
            out[l, p0:p0 + n] = np.asarray(vals[l], float).reshape(n, D)
        rays += n * D + int(cnt[0])
    return out, rays


def _points(scene: Scene, xs, ys, zs) -> np.ndarray:
    """The probe grid's points (z, y, x order), 1 mm inside the room's faces (a ray started on a
    face would slip through it)."""
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    lo, hi = scene.room.bounds()
    return np.clip(pts, lo + 1e-3, hi - 1e-3)


def build_probes(scene: Scene, opts: HybridOptions, xs: np.ndarray, ys: np.ndarray, heights, chunk: int = 24
                 ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Trace and project the probes of ``scene`` on the grid ``xs`` × ``ys`` [m] at ``heights`` [m]
    (:mod:`qadasim.engines.probes` makes them a probe set); returns the coefficients
    (K, Nz, Ny, Nx, L, S) float32, the sorted heights and the build's statistics.

    Per replica r: a radiance cache iterated to convergence (``opts.tolerance``), a direction
    quadrature turned by a random rotation, L on it at every probe point, projected on the
    harmonics. Raises ProbeError for a room the cache cannot represent."""
    configure()
    room = room_scene(scene)
    if room is None or not cache_applies(scene):
        raise ProbeError("room: light probes need an empty box room (no furniture, windows or doors) of diffuse (or black) materials; "
                         "use engine 'raytrace' for this room")
    t0 = time.perf_counter()
    diffuse = diffuse_table(room)
    zs = np.array(sorted(float(z) for z in heights))
    pts = _points(scene, xs, ys, zs)
    n, K, L = opts.degree, opts.replicas, len(scene.leds)
    S = sh.n_coeffs(n)
    nt = opts.directions
    v0, _ = sh.quadrature(nt, 2 * nt)
    coeffs = np.zeros((K, len(pts), L, S), np.float32)
    rays, orders, errors, ratio = 0, [], [], []
    show = opts.progress if opts.progress is not None else sys.stderr.isatty()
    bar = None
    if show:
        from tqdm import tqdm
        bar = tqdm(total=K * len(pts), desc="probes", unit="probe", file=sys.stderr, leave=False)
    for r in range(K):
        cache, n_c = build_cache(scene, room, 1, tail=True, tolerance=opts.tolerance, seed=opts.seed, replica=r)
        rays += n_c
        orders.append(cache.orders)
        errors.append(np.asarray(cache.error, float).tolist())
        ratio.append(np.asarray(cache.ratio, float).tolist())
        # a randomly turned grid: its aliasing varies between replicas, so their spread shows it
        rot = _random_rotation(np.random.default_rng([opts.seed, r, 0x9B0E]))
        v = v0 @ rot.T
        part = np.empty((len(pts), L, S))
        for p0 in range(0, len(pts), chunk):
            sl = slice(p0, min(len(pts), p0 + chunk))
            rad, nr = probe_radiance(scene, room, pts[sl], v, cache, diffuse)
            rays += nr
            m = sl.stop - sl.start
            part[sl] = sh.project_grid(rad.reshape(L, m, nt, 2 * nt), n).transpose(1, 0, 2)
            if bar is not None:
                bar.update(m)
        # coefficients of the turned grid's samples g(ω) = f(rot ω) → those of f
        coeffs[r] = sh.rotate(part.reshape(-1, S).T, rot[None], n)[:, 0].T.reshape(len(pts), L, S)
    if bar is not None:
        bar.close()
    shape = (K, len(zs), len(ys), len(xs), L, S)
    meta = {"scene": scene.name, "time_s": time.perf_counter() - t0, "rays": int(rays), "points": int(len(pts)),
            "directions": int(len(v0)), "cache_orders": orders, "truncation_error": errors, "order_ratio": ratio}
    return coeffs.reshape(shape), zs, meta


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def angular_response(scene: Scene, dirs: np.ndarray, *, seed: int = 0, replicas: int = 4) -> np.ndarray:
    """The traced receiver's response K_j(ω) = A_j(ω) cos θ at body-frame directions ``dirs``
    (D, 3), averaged over ``replicas`` angular tables [m²]; (D, Q). A bare photodiode: A·[θ ≤ FoV]·cos θ."""
    rcv = scene.receiver
    dirs = np.asarray(dirs, float)
    cos = np.clip(dirs[:, 2], 0.0, None)
    if isinstance(rcv, Photodiode):
        inside = dirs[:, 2] >= math.cos(math.radians(rcv.fov_deg)) - 1e-12
        return (np.where(inside, rcv.area_mm2 * 1e-6 * cos, 0.0))[:, None]
    configure()
    rs = receiver_scene(build_receiver(rcv))
    up = dirs[:, 2] > 1e-9
    om = mi.Vector3f(*[mi.Float(np.ascontiguousarray(dirs[up, k], np.float32)) for k in range(3)])
    out = np.zeros((len(dirs), rcv.quadrants))
    for r in range(replicas):
        tab = build_table(rs, seed=seed, replica=r)
        a = lookup_table(tab, om, mi.Bool(True))
        dr.eval(a)
        out[up] += np.stack([np.asarray(x, float) for x in a], axis=1)
    return out / replicas * 1e-6 * cos[:, None]
