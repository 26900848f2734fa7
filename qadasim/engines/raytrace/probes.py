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
                ``levels = 0, tail = True`` (its level 0 is orders 2 … ∞)
returns         (L, N, D) radiance [W/(m² sr)] and the rays cast
==============  ==========================================================
"""
from __future__ import annotations

import numpy as np

import drjit as dr
import mitsuba as mi

from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .radiance_cache import interpolate

__all__ = ["probe_radiance"]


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
        rest, _ = interpolate(cache, (cache.rad, cache.tau), si, active, L, 0)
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
