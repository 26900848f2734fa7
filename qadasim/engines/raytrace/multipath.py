"""Multipath: light reaching the pads after 1..B reflections in the room, per LED and bounce.

The power on pad j from LED l after exactly k bounces is the flux through the receiver's entry
faces (the aperture opening; plus the open sides without housing),

    P_jlk = ∫_Ω L_lk(ω) A_j(ω) cos θ dω ,      A_j(ω) = ∫_faces T_j(y, −ω) dA_y ,

where L_lk is the radiance arriving from direction ω after k reflections and A_j(ω) the
effective area of pad j for a parallel beam from ω (T_j: 0, or the window's Fresnel factor).
The room sees the receiver as a point (the aperture is ~10⁻³ of the room), so each sampled
direction serves both factors:

1. ω: cosine-weighted, from a randomly shifted rank-1 lattice over the paths of a pose (QMC);
2. A_j(ω): looked up in the receiver's angular-response table (:mod:`qadasim.engines.raytrace.angular`,
   traced once per replica, ``angular``), or from S receiver rays through lattice points of the
   entry face along −ω (:mod:`qadasim.engines.raytrace.receiver_trace`) — every path feeds all four pads,
   and paths that reach no pad cast no room rays;
3. L_lk(ω): a room path from the aperture along ω (pose transform body → world). At its first
   wall point x₁: f_r · I_l(φ) · V / d² for every LED (next-event estimation; V a ``ray_test``,
   skipped in a bare convex box). Bounces k ≥ 2 either continue the path by BSDF sampling with
   NEE at every vertex (mode ``"path"``: exact path tracing, any material), or are read at x₁
   from a :mod:`~qadasim.engines.raytrace.radiance_cache` shared by all poses (mode ``"cache"``:
   diffuse box rooms).

All orders (``tail``): the orders after the first ``bounces`` go into one more term, the *tail*.
With the cache it is the cache's rest level (every further order, converged, plus its geometric
remainder: :mod:`~qadasim.engines.raytrace.radiance_cache`), read at x₁ like a cached bounce.
By path tracing, the path goes on after its ``bounces`` vertices with Russian roulette (survival
probability ρ for a diffuse surface, min(f cos/pdf, 0.95) otherwise, weight divided by it:
unbiased), NEE at every vertex, to at most ``max_orders`` vertices (the cut's bias is bounded by
:func:`~qadasim.engines.raytrace.plan.cut_bound`); the tail's power lands in the
CIR at its power-weighted mean delay per path. The replicas' spread includes the roulette's
variance.

The receiver (:class:`~qadasim.engines.raytrace.device.Receiver`) is the QADA (its traced assembly:
table or receiver rays) or a bare photodiode (its exact response
:class:`~qadasim.engines.raytrace.angular.PhotodiodeResponse`, A·cos θ inside its field of view; one
"quadrant").

With photons (the plan's ``photons``), the first bounce is also estimated from the other end: photons from each LED,
connected to every pose (:mod:`qadasim.engines.raytrace.lighttrace`). The two estimates are combined by the
balance heuristic (weights n_s p_s / Σ n_t p_t with both densities in area measure at the wall
point), which removes gathering's heavy tail near walls (a bright patch under an LED seen at
grazing angle) and light tracing's near the receiver.

The estimate for pose p is Σ_paths (π/N) A_j(ω) C_lk(ω). Delay bins: the path length (aperture →
vertices → LED)/c; cached bounces use the node's radiance-weighted mean delay. K replicas
(independent randomisations, each with its own cache) give the standard errors; no atomics are
used, so a fixed seed reproduces bit for bit.

The tracer's stages, each a method of :class:`MultipathTracer` (one launch is a chunk of the
paths of every pose; one replica is a cache, a table, the photons and its launches):

==============  ==========================================================================
direction       entry face and cosine-weighted direction ω of each path (QMC)
receiver_areas  A_j(ω) from receiver rays through the entry face (no table)
nee             next-event estimation to every LED at a wall vertex: weight and delay
scatter         the next direction by BSDF sampling (ρ for a diffuse room)
survive         Russian roulette: survival probability, weight divided by it
roulette        the path tracing tail: orders B + 1 … with roulette and NEE
room_paths      a path's vertices 1..B (and the tail) per LED: weights and delay bins
gather_cache    bounces 2..B (and the rest) read from the radiance cache at x₁
launch          one chunk: areas, room paths, sums per (pose, LED, pad, order)
bin_cir         the chunk's weights into delay bins (exact fixed-point sums)
replica         one replica: cache, table, photons, launches
run             every replica: means, standard errors, CIR (:class:`MultipathResult`)
==============  ==========================================================================

==============  ==========================================================
plan            :class:`~qadasim.engines.raytrace.plan.Plan` (orders, tail, mode,
                angular response, photons, paths, replicas, seed, bin width)
receiver        :class:`~qadasim.engines.raytrace.device.Receiver`
room            :class:`~qadasim.engines.raytrace.device.Room` (world, m)
scene           qadasim Scene (LEDs)
R, t            (P, 3, 3) body→world rotations, (P, 3) aperture centres [m]
spot_samples    receiver rays per room path (entry points sharing ω; no table) [-]
max_orders      path tracing with the tail: the longest path [vertices]
max_lanes       lanes per launch [-]
==============  ==========================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ..limits import SPEED_OF_LIGHT, cir_bins
from .angular import face_areas, lookup_table
from .backend import is_cuda
from .device import Receiver, Room
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .lighttrace import connect, emission_pdf, emit_photons, pdf_table
from .plan import MIN_TAIL_ORDERS, Plan
from .radiance_cache import build_cache, interpolate
from .sampling import Kronecker, lattice_point, mix32, rank1_lattice, shift2

__all__ = ["MultipathResult", "MultipathTracer", "MAX_ORDERS", "SPEED_OF_LIGHT"]

#: the longest path of the Russian-roulette tail by default [vertices]; the tracer passes the room's
#: own (:func:`~qadasim.engines.raytrace.plan.tail_orders`: the cut's bound within the tolerance)
MAX_ORDERS = MIN_TAIL_ORDERS


@dataclass
class MultipathResult:
    """Multipath power per pose, LED, receiver element (quadrant) and order.

    ============  ==========================================================
    power_w       (P, L, Q, B) mean over replicas, orders 1..B [W]
    stderr_w      (P, L, Q, B) standard error per order [W]
    tail_w        (P, L, Q) all orders after B (``tail``), else None [W]
    tail_se_w     (P, L, Q) its standard error, else None [W]
    total_se_w    (P, L, Q) standard error of the sum over all orders [W]
    cir_w         (P, L, Q, T) power per delay bin [W]
    rays          rays cast [-]
    paths         paths per pose actually used [-]
    photons       first-bounce photons per LED actually used (0: none) [-]
    rays_receiver of ``rays``, those cast in the receiver scene (angular table,
                  receiver rays per path) [-]
    caches        each replica's radiance cache (orders, ratio, truncation), or None
    ============  ==========================================================
    """

    power_w: np.ndarray
    stderr_w: np.ndarray
    total_se_w: np.ndarray
    cir_w: np.ndarray
    rays: int
    paths: int
    photons: int = 0
    rays_receiver: int = 0
    tail_w: np.ndarray | None = None
    tail_se_w: np.ndarray | None = None
    caches: list | None = None


def _f32(a):
    return mi.Float(np.ascontiguousarray(a, np.float32))


def _vec3(arr, n: int, idx):
    """Vector idx of a flat SoA array of n vectors (component k at k·n + idx)."""
    return mi.Vector3f(dr.gather(mi.Float, arr, idx), dr.gather(mi.Float, arr, idx + n),
                       dr.gather(mi.Float, arr, idx + 2 * n))


class MultipathTracer:
    """Reflected light per pose, LED, pad and order (module docstring; stages as methods)."""

    def __init__(self, plan: Plan, receiver: Receiver, room: Room, scene, R: np.ndarray, t: np.ndarray, *,
                 spot_samples: int = 8,
                 max_orders: int = MAX_ORDERS, max_lanes: int = 1 << 20):
        self.plan, self.receiver, self.room, self.scene = plan, receiver, room, scene
        self.R = R
        P, B = R.shape[0], int(plan.orders)
        self.P, self.L, self.B = P, len(scene.leds), B
        self.K = max(int(plan.multipath_replicas), 2)
        self.Np = Np = max(int(np.ceil(plan.paths / self.K)), 1)      # room paths per pose and replica
        self.Q = receiver.quadrants
        self.T = cir_bins(B, room.extent, plan.cir_bin_s, plan.tail)
        self.B_out = B + (1 if plan.tail else 0)                    # orders kept, and the tail
        self.path_tail = plan.tail and plan.mode == "path"           # Russian roulette after B vertices
        self.cache_tail = plan.tail and plan.mode == "cache"
        self.light_traced = plan.photons > 0
        self.max_orders = max_orders
        self.nc_max = max(1, min(Np, max_lanes // P))
        self.dims = 3 + 3 * max(B - 1, 0)
        self.Mw, self.gw = rank1_lattice(Np)
        self.Rf = _f32(R.reshape(P, 9).T.ravel())                  # component k of pose p at k·P + p
        self.tf = _f32(t.T.ravel())
        self._faces(receiver.faces, spot_samples)
        self._leds(scene)
        if self.light_traced:
            self._photons(R, t)

    # ---------------------------------------------------------------- set-up (host → device)
    def _faces(self, faces, spot_samples: int) -> None:
        """The entry faces on the device, their sampling CDF and the receiver-ray lattice."""
        self.F = len(faces)
        areas = np.array([f.area_mm2 for f in faces])
        A_tot = float(areas.sum())
        S = max(int(spot_samples), 1)
        self.Ms, self.gs = rank1_lattice(S)
        self.fo = _f32(np.array([f.origin for f in faces]).T.ravel())
        self.fe1 = _f32(np.array([f.e1 for f in faces]).T.ravel())
        self.fe2 = _f32(np.array([f.e2 for f in faces]).T.ravel())
        self.fn = _f32(np.array([f.normal for f in faces]).T.ravel())
        self.lifted = any(f.lift_mm > 0 for f in faces)            # rays start above a black hood
        self.flift = _f32(np.array([f.lift_mm for f in faces]))
        self.fc_np = np.array([f.origin + 0.5 * (f.e1 + f.e2) for f in faces])
        self.fc = _f32(self.fc_np.T.ravel())
        self.fcdf = _f32(np.cumsum(areas) / A_tot)
        self.a_s = dr.opaque(mi.Float, A_tot * 1e-6 / self.Ms)     # [m²] per receiver ray
        self.nf_rx = faces[0].normal

    def _leds(self, scene) -> None:
        """LED tables and positions; scene constants enter as opaque values, so another scene or
        bin width reuses the kernels."""
        L = self.L
        self.table = _f32(intensity_table(scene.leds).ravel())
        lp = _f32(scene.led_positions.T.ravel())
        la = _f32(np.array([l.pointing for l in scene.leds], float).T.ravel())
        self.led_pos = [mi.Point3f(_vec3(lp, L, dr.opaque(mi.UInt32, l))) for l in range(L)]
        self.led_axis = [_vec3(la, L, dr.opaque(mi.UInt32, l)) for l in range(L)]
        self.inv_c_bin = dr.opaque(mi.Float, 1.0 / (SPEED_OF_LIGHT * self.plan.cir_bin_s))
        self.inv_bin = dr.opaque(mi.Float, 1.0 / self.plan.cir_bin_s)
        self.last_bin = dr.opaque(mi.Float, self.T - 1)
        self.Npo = dr.opaque(mi.UInt32, self.Np)
        self.w_path = dr.opaque(mi.Float, np.pi / self.Np)          # cosine-weighted pdf → π / N

    def _photons(self, R: np.ndarray, t: np.ndarray) -> None:
        """What the first bounce's balance heuristic needs of the photons (lighttrace.py)."""
        self.t_rx = t + np.einsum("pij,j->pi", R, self.fc_np[0] * 1e-3)   # receiver point, as for gathering
        self.pdf_tab = _f32(pdf_table(self.scene.leds).ravel())
        self.n_ph_o = dr.opaque(mi.Float, rank1_lattice(int(self.plan.photons))[0])
        self.Npf = dr.opaque(mi.Float, self.Np)
        self.nf = mi.Vector3f(*[float(c) for c in self.nf_rx])

    # ---------------------------------------------------------------- stages (kernels)
    def direction(self, p, i, salt):
        """Entry face and cosine-weighted direction ω (body frame) of path i of pose p.

        One entry face (housing on): ω from a randomly shifted 2-D rank-1 lattice of the Np paths
        of a pose and replica (better 2-D uniformity than a projection of the R_d sequence);
        several faces: the R_d sequence picks the face and ω. Later dimensions: R_d.
        """
        q = Kronecker(i, p, salt, self.dims)
        uf = q.next()
        fi = mi.UInt32(0)
        for k in range(self.F - 1):
            fi += mi.UInt32(uf > dr.gather(mi.Float, self.fcdf, mi.UInt32(k)))
        if self.F == 1:
            su_p, sv_p = shift2(mix32(p, salt ^ 0x7F4A7C15), salt)
            u, v = lattice_point(i, dr.opaque(mi.UInt32, self.Mw), dr.opaque(mi.UInt32, self.gw), su_p, sv_p)
            q.next(), q.next()
        else:
            u, v = q.next(), q.next()
        wl = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u, v))
        return q, fi, mi.Frame3f(_vec3(self.fn, self.F, fi)).to_world(wl)

    def receiver_areas(self, c0o, nco, nc: int, salt):
        """A_j(ω) of each path from S receiver rays through the entry face (summed in registers);
        (a0, a1, a2, a3, rays)."""
        idx = dr.arange(mi.UInt32, self.P * nc)
        p = idx // nco
        i = c0o + idx - p * nco
        _, fi, omega = self.direction(p, i, salt)
        su, sv = shift2(mix32(p * self.Npo + i, salt), salt)   # per path: independent receiver lattices
        o_f, e1_f, e2_f = _vec3(self.fo, self.F, fi), _vec3(self.fe1, self.F, fi), _vec3(self.fe2, self.F, fi)
        lift = dr.gather(mi.Float, self.flift, fi) if self.lifted else None
        return face_areas(self.receiver.rs, o_f, e1_f, e2_f, omega, su, sv, self.Ms, self.gs, self.a_s,
                          "qadasim_mp_receiver", key=mix32(p * self.Npo + i, salt ^ 0x1B873593), lift=lift)

    def nee(self, si, nrm, rho, bsdf, ray, active, beta, length, k: int, omega):
        """Next-event estimation to every LED at vertex ``si`` (normal ``nrm``, albedo ``rho`` or
        ``bsdf``) of a path of weight ``beta`` and ``length`` [m]: per LED, the weight
        beta · f_r · I(φ) · V / d² and the path length to the LED [m], and the shadow rays cast.
        The first vertex (``k = 0``, arrival ``ray`` and direction ``omega``) takes the balance
        heuristic's share against the photons."""
        ctx = mi.BSDFContext()
        cs, tbs, n_rays = [], [], mi.UInt32(0)
        for l in range(self.L):
            to = self.led_pos[l] - si.p
            dist = dr.norm(to)
            wl = to / dist
            I = lookup(self.table, TABLE_NODES, mi.UInt32(l), angle_between(-wl, self.led_axis[l]))
            if self.room.diffuse is not None:
                f = rho * dr.inv_pi * dr.maximum(dr.dot(nrm, wl), 0.0)
            else:
                f = bsdf.eval(ctx, si, si.to_local(wl), active)[0]
            c = beta * f * I / dr.square(dist)
            if k == 0 and self.light_traced:                  # balance heuristic with the photons
                phi = angle_between(-wl, self.led_axis[l])
                p_lt = self.n_ph_o * emission_pdf(self.pdf_tab, TABLE_NODES, mi.UInt32(l), phi) \
                    * dr.abs(dr.dot(nrm, wl)) / dr.square(dist)
                p_g = self.Npf * dr.inv_pi * dr.abs(dr.dot(omega, self.nf)) * dr.abs(dr.dot(nrm, ray.d)) \
                    / dr.square(length)
                c *= p_g / (p_g + p_lt)
            test = active & (c > 0)
            if not self.plan.convex:
                test &= ~self.room.scene.ray_test(si.spawn_ray_to(self.led_pos[l]), test)
                n_rays += mi.UInt32(active & (c > 0))
            cs.append(dr.select(test, c, 0.0))
            tbs.append(dr.select(test, length + dist, 0.0))
        return cs, tbs, n_rays

    def scatter(self, si, nrm, rho, bsdf, s1, s2, beta, active):
        """Next direction by BSDF sampling: new ray, weight f cos/pdf applied to beta, the lanes
        still alive and that weight (the albedo for a diffuse room)."""
        if self.room.diffuse is not None:
            wo = mi.Frame3f(nrm).to_world(mi.warp.square_to_cosine_hemisphere(s2))
            return si.spawn_ray(wo), beta * rho, active & (rho > 0), rho
        bs, bw = bsdf.sample(mi.BSDFContext(), si, s1, s2, active)
        return si.spawn_ray(si.to_world(bs.wo)), beta * bw[0], active & (bw[0] > 0) & (bs.pdf > 0), bw[0]

    def survive(self, albedo, beta, active, u):
        """Russian roulette at a vertex: a lane of weight ``beta`` after scattering lives on with
        probability ρ (diffuse) or min(f cos/pdf, 0.95) = ``albedo`` for uniform ``u`` and its
        weight is divided by it (unbiased); (weight, alive)."""
        p = dr.minimum(albedo, 0.95) if self.room.diffuse is None else albedo
        alive = active & (u < p)
        return dr.select(alive, beta / dr.maximum(p, 1e-12), 0.0), alive

    def roulette(self, vertex, beta, active, length, salt, seq):
        """Orders B+1 … by path tracing with Russian roulette from the B-th ``vertex`` (si, normal,
        ρ, BSDF): per LED, the tail weight and its power-weighted delay, summed along the path in
        registers (one PCG32 stream per path, so the traced orders' QMC points are unchanged)."""
        rng = mi.PCG32(size=dr.width(seq), initstate=mi.UInt64(salt), initseq=mi.UInt64(seq))
        s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
        ray, beta, active, _ = self.scatter(*vertex, s1, s2, beta, active)
        z = dr.zeros(mi.Float, dr.width(seq))
        state = (ray, beta, active, length, mi.UInt32(0), rng, mi.UInt32(0),
                 *[mi.Float(z) for _ in range(2 * self.L)])
        out = dr.while_loop(state, lambda ray, beta, active, length, depth, *_:
                            active & (depth < self.max_orders - self.B), self._roulette_vertex,
                            label="qadasim_mp_roulette")
        return out[7:], out[6]

    def _roulette_vertex(self, ray, beta, active, length, depth, rng, n_rays, *acc):
        """One vertex of the roulette tail: NEE into the per-LED sums, scatter, survive."""
        si, nrm, rho, bsdf = self.room.surface(ray, active)
        n_rays += mi.UInt32(active)
        active &= si.is_valid()
        length = length + dr.select(active, si.t, 0.0)
        cs, tbs, n_sh = self.nee(si, nrm, rho, bsdf, ray, active, beta, length, 1, None)
        n_rays += n_sh
        acc = list(acc)
        for l in range(self.L):
            acc[2 * l] += cs[l]
            acc[2 * l + 1] += cs[l] * tbs[l]
        s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
        ray, beta_s, active, albedo = self.scatter(si, nrm, rho, bsdf, s1, s2, beta, active)
        beta, alive = self.survive(albedo, beta_s, active, rng.next_float32())
        return (ray, beta, alive, length, depth + 1, rng, n_rays, *acc)

    def room_paths(self, p, i, q, fi, omega, active, rc, salt):
        """Radiance along ω after 1..B bounces (and the tail) per LED: path weights C, delay bins
        TB (lists [l][k]), rays cast."""
        P, L, B = self.P, self.L, self.B
        Rm = [dr.gather(mi.Float, self.Rf, p + k * P) for k in range(9)]

        def rot(a):
            return mi.Vector3f(Rm[0] * a.x + Rm[1] * a.y + Rm[2] * a.z,
                               Rm[3] * a.x + Rm[4] * a.y + Rm[5] * a.z,
                               Rm[6] * a.x + Rm[7] * a.y + Rm[8] * a.z)

        D = rot(omega)
        eps = 1e-4                                              # [m] off the aperture (may lie on the floor)
        O = mi.Point3f(_vec3(self.tf, P, p) + rot(_vec3(self.fc, self.F, fi)) * 1e-3 + eps * D)
        ray = mi.Ray3f(O, D)
        length = mi.Float(eps)
        beta = dr.select(active, self.w_path, 0.0)
        n_rays = mi.UInt32(0)
        # per lane, path weight and delay bin of each (LED, order) as plain kernel outputs:
        # float atomics into one big array in this kernel cost ~50 ns per write on the CPU
        n = dr.width(p)
        C = [[dr.zeros(mi.Float, n) for _ in range(self.B_out)] for _ in range(L)]
        TB = [[dr.zeros(mi.UInt32, n) for _ in range(self.B_out)] for _ in range(L)]
        for k in range(B):
            si, nrm, rho, bsdf = self.room.surface(ray, active)
            n_rays += mi.UInt32(active)
            active &= si.is_valid()
            length += dr.select(active, si.t, 0.0)
            cs, tbs, n_sh = self.nee(si, nrm, rho, bsdf, ray, active, beta, length, k, omega)
            n_rays += n_sh
            for l in range(L):
                C[l][k] = cs[l]
                TB[l][k] = dr.select(cs[l] > 0, self._bin(tbs[l]), 0)
            if rc is not None:                                   # bounces 2..B (and the rest) from the cache at x₁
                self.gather_cache(rc, si, active, beta, length, C, TB)
                break
            if k + 1 < B:
                s1 = q.next()
                s2 = mi.Point2f(q.next(), q.next())
                ray, beta, active, _ = self.scatter(si, nrm, rho, bsdf, s1, s2, beta, active)
        if self.path_tail:
            acc, n_rr = self.roulette((si, nrm, rho, bsdf), beta, active, length, salt, p * self.Npo + i)
            n_rays += n_rr
            for l in range(L):
                c, ct = acc[2 * l], acc[2 * l + 1]
                C[l][B] = c
                TB[l][B] = dr.select(c > 0, self._bin(ct / dr.maximum(c, 1e-38)), 0)
        return C, TB, n_rays

    def _bin(self, d):
        """Delay bin of a path length d [m] (the last bin collects the rest)."""
        return mi.UInt32(dr.minimum(d * self.inv_c_bin, self.last_bin))

    def gather_cache(self, rc, si, active, beta, length, C, TB) -> None:
        """Orders 2..B (and the rest) of paths of weight ``beta`` and ``length`` [m] at their first
        wall point ``si``, from the radiance cache ``rc``: into C[l][1:], TB[l][1:] (at the node's
        mean delay)."""
        for kk in range(1, self.B_out):
            vals, taus = interpolate(rc, (rc.rad, rc.tau), si, active, self.L, kk - 1)
            for l in range(self.L):
                c = beta * vals[l]
                ok = active & (c > 0)
                tbin = length * self.inv_c_bin + taus[l] * self.inv_bin
                C[l][kk] = dr.select(ok, c, 0.0)
                TB[l][kk] = dr.select(ok, mi.UInt32(dr.minimum(tbin, self.last_bin)), 0)

    # ---------------------------------------------------------------- launches and replicas
    def launch(self, c0: int, nc: int, salt, tab, rc):
        """Paths c0 … c0 + nc of every pose: (P, L, Q, B_out) power sums [W], the CIR part (flat,
        (P, L, Q, T)) [W], rays and receiver rays cast."""
        P, L, Q = self.P, self.L, self.Q
        nco = dr.opaque(mi.UInt32, nc)
        c0o = dr.opaque(mi.UInt32, c0)
        rays = rays_rx = 0
        if tab is None:
            *A32, n1 = self.receiver_areas(c0o, nco, nc, salt)
            rays += n1
            rays_rx += n1
        # ---- room: radiance arriving along ω after 1..B bounces, per LED (NEE)
        idx = dr.arange(mi.UInt32, P * nc)
        p = idx // nco
        i = c0o + idx - p * nco
        q, fi, omega = self.direction(p, i, salt)
        if tab is not None:                                   # A_j(ω) from the angular response
            A32 = [a * 1e-6 for a in lookup_table(tab, omega, mi.Bool(True))]
        area_sum = A32[0]
        for a in A32[1:]:
            area_sum = area_sum + a
        C, TB, n_rays = self.room_paths(p, i, q, fi, omega, area_sum > 0, rc, salt)
        n2 = dr.sum(mi.UInt64(n_rays))
        dr.eval(C, TB, n2, A32)
        rays += int(n2[0])
        # power per (pose, LED, pad, order): sums over each pose's nc paths (one block of lanes per
        # pose, fixed order), on the device (float64: a product of two float32 is exact there, so
        # powers and CIR sum the same numbers to ~1e-15)
        A = [mi.Float64(a) for a in A32]
        C64 = [[mi.Float64(c) for c in Cl] for Cl in C]
        sums = [dr.block_sum(A[j] * C64[l][k], nc) for l in range(L) for j in range(Q) for k in range(self.B_out)]
        dr.eval(sums)
        s_np = np.stack([np.asarray(x, float) for x in sums], -1).reshape(P, L, Q, self.B_out)
        return s_np, self.bin_cir(A, C64, TB, p, s_np), rays, rays_rx

    def bin_cir(self, A, C64, TB, p, s_np: np.ndarray) -> np.ndarray:
        """Every (path, LED, pad, order) weight A_j·C into its delay bin TB, as 64-bit fixed point
        per (pose, LED) scaled by its total ``s_np``, so that the sums are exact whatever the
        order (reproducible) and each thread scatters into its own copy (no atomics on the CPU,
        integer atomics on a GPU); the flat (P, L, Q, T) histogram [W]."""
        P, L, Q, T = self.P, self.L, self.Q, self.T
        tot = s_np.sum(axis=(2, 3))                                # ≥ any bin of (p, l)
        unit = np.where(tot > 0, tot * 1.01 / 2.0**60, 1.0)
        inv = mi.Float64(np.ascontiguousarray((1.0 / unit).T.ravel()))   # (L, P)
        mode = dr.ReduceMode.Auto if is_cuda() else dr.ReduceMode.Expand
        acc = dr.zeros(mi.UInt64, P * L * Q * T)
        for l in range(L):
            inv_l = dr.gather(mi.Float64, inv, p + l * P)
            base = (p * L + l) * (Q * T)
            for k in range(self.B_out):
                for j in range(Q):
                    qv = mi.UInt64(dr.round(A[j] * C64[l][k] * inv_l))
                    dr.scatter_reduce(dr.ReduceOp.Add, acc, qv, base + j * T + TB[l][k], mode=mode)
        dr.eval(acc)
        return (np.asarray(acc).astype(float).reshape(P, L, Q * T) * unit[..., None]).ravel()

    def replica(self, r: int, cir: np.ndarray):
        """Replica r (its own cache, table, photons and lattice shifts): (P, L, Q, B_out) power
        [W], rays and receiver rays cast, the cache (or None); its CIR is added into ``cir``."""
        plan, room = self.plan, self.room
        salt = dr.opaque(mi.UInt32, (int(plan.seed) * 0x9E3779B1 + r * 0x85EBCA77 + 0xC2B2AE3D) & 0xFFFFFFFF)
        out = np.zeros((self.P, self.L, self.Q, self.B_out))
        rays = rays_rx = 0
        rc = None
        if plan.mode == "cache" and (self.B > 1 or self.cache_tail):
            kw = {"tail": True, "tolerance": plan.tolerance} if self.cache_tail else {}
            rc, n_c = build_cache(self.scene, room.scene, self.B - 1, seed=plan.seed, replica=r, **kw)
            rays += n_c
        tab = None
        if plan.table:
            tab = self.receiver.table(plan.seed, r)
            rays += tab.rays
            rays_rx += tab.rays
        if self.light_traced:                                 # bounce 1 from photons (lighttrace.py)
            ph, n_ph = emit_photons(room.scene, self.scene, room.diffuse, photons=plan.photons, seed=plan.seed,
                                    replica=r)
            pw, hist, n_sh = connect(ph, tab, self.R, self.t_rx, self.L, n_gather=self.Np,
                                     room=None if plan.convex else room.scene, cir_bin_s=plan.cir_bin_s,
                                     bins=self.T)
            out[..., 0] += pw
            cir += hist.ravel()
            rays += n_ph + n_sh
        for c0 in range(0, self.Np, self.nc_max):
            s_np, hist, n, n_rx = self.launch(c0, min(self.nc_max, self.Np - c0), salt, tab, rc)
            out += s_np
            cir += hist
            rays += n
            rays_rx += n_rx
        return out, rays, rays_rx, rc

    def run(self, step: Callable[[], None] | None = None) -> MultipathResult:
        """Every replica (``step`` after each): means, standard errors and the CIR."""
        K, B = self.K, self.B
        out = np.zeros((K, self.P, self.L, self.Q, self.B_out))
        cir = np.zeros(self.P * self.L * self.Q * self.T)
        rays = rays_rx = 0
        caches = []
        for r in range(K):
            out[r], n, n_rx, rc = self.replica(r, cir)
            rays += n
            rays_rx += n_rx
            if rc is not None:
                caches.append(rc)
            if step:
                step()
        mean = out.mean(axis=0)
        se = out.std(axis=0, ddof=1) / np.sqrt(K)
        tse = out.sum(axis=-1).std(axis=0, ddof=1) / np.sqrt(K)
        n_ph = rank1_lattice(int(self.plan.photons))[0] * K if self.light_traced else 0
        res = MultipathResult(mean[..., :B], se[..., :B], tse, cir.reshape(self.P, self.L, self.Q, self.T) / K,
                              rays, self.Np * K, n_ph, rays_rx, caches=caches or None)
        if self.plan.tail:
            res.tail_w, res.tail_se_w = mean[..., B], se[..., B]
        return res
