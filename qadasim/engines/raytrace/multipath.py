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
   NEE at every vertex (``cache=None``: exact path tracing, any material), or are read at x₁
   from a :mod:`~qadasim.engines.raytrace.radiance_cache` shared by all poses (diffuse box rooms).

All orders (``tail``): the orders after the first ``bounces`` go into one more term, the *tail*.
With the cache it is the cache's rest level (every further order, converged, plus its geometric
remainder: :mod:`~qadasim.engines.raytrace.radiance_cache`), read at x₁ like a cached bounce.
By path tracing, the path goes on after its ``bounces`` vertices with Russian roulette (survival
probability ρ for a diffuse surface, min(f cos/pdf, 0.95) otherwise, weight divided by it:
unbiased), NEE at every vertex, to at most ``max_orders`` vertices; the tail's power lands in the
CIR at its power-weighted mean delay per path. The replicas' spread includes the roulette's
variance.

The receiver is the QADA (the traced assembly ``rs``: table or receiver rays) or a bare
photodiode (``response``: :class:`~qadasim.engines.raytrace.angular.PhotodiodeResponse`, A·cos θ
inside its field of view; one "quadrant").

With ``photons``, the first bounce is also estimated from the other end: photons from each LED,
connected to every pose (:mod:`qadasim.engines.raytrace.lighttrace`). The two estimates are combined by the
balance heuristic (weights n_s p_s / Σ n_t p_t with both densities in area measure at the wall
point), which removes gathering's heavy tail near walls (a bright patch under an LED seen at
grazing angle) and light tracing's near the receiver.

The estimate for pose p is Σ_paths (π/N) A_j(ω) C_lk(ω). Delay bins: the path length (aperture →
vertices → LED)/c; cached bounces use the node's radiance-weighted mean delay. K replicas
(independent randomisations, each with its own cache) give the standard errors; no atomics are
used, so a fixed seed reproduces bit for bit.

==============  ==========================================================
rs              :class:`~qadasim.engines.raytrace.scenes.ReceiverScene` (body, mm)
room            room ``mi.Scene`` (world, m)
scene           qadasim Scene (LEDs)
R, t            (P, 3, 3) body→world rotations, (P, 3) aperture centres [m]
paths           room paths per pose (all replicas) [-]
bounces         B ≥ 1 [-]
replicas        K ≥ 2 [-]
seed            integer seed
cir_bin_s       delay-bin width [s]; bins cover paths of B + 1 room diagonals
spot_samples    receiver rays per room path (entry points sharing ω) [-]
convex          the room is convex (a bare box): skip the NEE shadow rays
diffuse         :func:`~qadasim.engines.raytrace.scenes.diffuse_table` of the room, or None
                (then Mitsuba's BSDF ``eval``/``sample`` are called)
cache           None (path tracing: bounces 2..B by BSDF sampling + NEE), or the
                keyword options of :func:`~qadasim.engines.raytrace.radiance_cache.build_cache`
                (bounces 2..B looked up at the first wall point; one cache per
                replica, shared by all poses)
angular         None (S receiver rays per path) or the keyword options of
                :func:`~qadasim.engines.raytrace.angular.build_table` (one table per replica)
photons         first-bounce photons per LED and replica [-] (needs ``angular`` and
                ``diffuse``), or None
tail            add all orders after ``bounces`` (cache: its rest level, built with
                ``cache["tail"] = True``; path tracing: Russian roulette)
max_orders      path tracing with ``tail``: the longest path [vertices]
response        a :class:`PhotodiodeResponse` instead of the QADA assembly (``rs`` unused)
returns         :class:`MultipathResult`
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
from .angular import PhotodiodeResponse, applies as table_applies, build_table, face_areas, lookup_table
from .backend import is_cuda
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .lighttrace import connect, emission_pdf, emit_photons, pdf_table
from .radiance_cache import build_cache, interpolate
from .sampling import Kronecker, lattice_point, mix32, rank1_lattice, shift2

__all__ = ["MultipathResult", "trace_multipath", "SPEED_OF_LIGHT"]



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
    cache         the last replica's radiance cache (orders, ratio, truncation), or None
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


def room_extent(room) -> float:
    """Diagonal of the room's bounding box [m] (bounds every segment inside it)."""
    bb = room.bbox()
    return float(np.linalg.norm(np.asarray(bb.max, float) - np.asarray(bb.min, float)))




def trace_multipath(rs, room, scene, R: np.ndarray, t: np.ndarray, *, paths: int = 4096, bounces: int = 3,
                    replicas: int = 8, seed: int = 0, cir_bin_s: float = 1e-9, spot_samples: int = 8,
                    convex: bool = False, diffuse=None, cache: dict | None = None, angular: dict | None = None,
                    photons: int | None = None, tail: bool = False, max_orders: int = 256,
                    response: PhotodiodeResponse | None = None, max_lanes: int = 1 << 20,
                    step: Callable[[], None] | None = None) -> MultipathResult:

    P, L, B = R.shape[0], len(scene.leds), int(bounces)
    K = max(int(replicas), 2)
    Np = max(int(np.ceil(paths / K)), 1)                      # room paths per pose and replica
    S = max(int(spot_samples), 1)
    Q = response.quadrants if response is not None else 4
    extent = room_extent(room)
    T = cir_bins(B, extent, cir_bin_s, tail)
    faces = response.entry if response is not None else rs.assembly.entry
    F = len(faces)
    areas = np.array([f.area_mm2 for f in faces])
    A_tot = float(areas.sum())
    cdf = np.cumsum(areas) / A_tot
    Ms, gs = rank1_lattice(S)
    path_tail = tail and cache is None                        # Russian roulette after B vertices
    cache_tail = tail and cache is not None

    f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
    Rf = f32(R.reshape(P, 9).T.ravel())                       # component k of pose p at k·P + p
    tf = f32(t.T.ravel())
    fo = f32(np.array([f.origin for f in faces]).T.ravel())
    fe1 = f32(np.array([f.e1 for f in faces]).T.ravel())
    fe2 = f32(np.array([f.e2 for f in faces]).T.ravel())
    fn = f32(np.array([f.normal for f in faces]).T.ravel())
    lifted = any(f.lift_mm > 0 for f in faces)                # rays start above a black hood
    flift = f32(np.array([f.lift_mm for f in faces]))
    fc_np = np.array([f.origin + 0.5 * (f.e1 + f.e2) for f in faces])
    fc = f32(fc_np.T.ravel())
    fcdf = f32(cdf)
    table = f32(intensity_table(scene.leds).ravel())
    lp = f32(scene.led_positions.T.ravel())
    la = f32(np.array([l.pointing for l in scene.leds], float).T.ravel())

    def vec3(arr, n, idx):
        return mi.Vector3f(dr.gather(mi.Float, arr, idx), dr.gather(mi.Float, arr, idx + n),
                           dr.gather(mi.Float, arr, idx + 2 * n))

    # scene constants enter as opaque values, so another scene or bin width reuses the kernels
    led_pos = [mi.Point3f(vec3(lp, L, dr.opaque(mi.UInt32, l))) for l in range(L)]
    led_axis = [vec3(la, L, dr.opaque(mi.UInt32, l)) for l in range(L)]
    inv_c_bin = dr.opaque(mi.Float, 1.0 / (SPEED_OF_LIGHT * cir_bin_s))
    last_bin = dr.opaque(mi.Float, T - 1)
    Npo = dr.opaque(mi.UInt32, Np)
    a_s = dr.opaque(mi.Float, A_tot * 1e-6 / Ms)             # [m²] per receiver ray
    w_path = dr.opaque(mi.Float, np.pi / Np)                  # cosine-weighted pdf → π / N
    dims = 3 + 3 * max(B - 1, 0)
    B_out = B + (1 if tail else 0)                            # orders kept, and the tail

    Mw, gw = rank1_lattice(Np)

    def direction(p, i, salt):
        """Entry face and cosine-weighted direction ω (body frame) of path i of pose p.

        One entry face (housing on): ω from a randomly shifted 2-D rank-1 lattice of the Np paths
        of a pose and replica (better 2-D uniformity than a projection of the R_d sequence);
        several faces: the R_d sequence picks the face and ω. Later dimensions: R_d.
        """
        q = Kronecker(i, p, salt, dims)
        uf = q.next()
        fi = mi.UInt32(0)
        for k in range(F - 1):
            fi += mi.UInt32(uf > dr.gather(mi.Float, fcdf, mi.UInt32(k)))
        if F == 1:
            su_p, sv_p = shift2(mix32(p, salt ^ 0x7F4A7C15), salt)
            u, v = lattice_point(i, dr.opaque(mi.UInt32, Mw), dr.opaque(mi.UInt32, gw), su_p, sv_p)
            q.next(), q.next()
        else:
            u, v = q.next(), q.next()
        wl = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u, v))
        return q, fi, mi.Frame3f(vec3(fn, F, fi)).to_world(wl)

    def receiver_areas(c0o, nco, nc, salt):
        """A_j(ω) of each path from S receiver rays through the entry face (summed in registers)."""
        idx = dr.arange(mi.UInt32, P * nc)
        p = idx // nco
        i = c0o + idx - p * nco
        _, fi, omega = direction(p, i, salt)
        su, sv = shift2(mix32(p * Npo + i, salt), salt)   # per path: independent receiver lattices
        o_f, e1_f, e2_f = vec3(fo, F, fi), vec3(fe1, F, fi), vec3(fe2, F, fi)

        lift = dr.gather(mi.Float, flift, fi) if lifted else None
        return face_areas(rs, o_f, e1_f, e2_f, omega, su, sv, Ms, gs, a_s, "qadasim_mp_receiver",
                          key=mix32(p * Npo + i, salt ^ 0x1B873593), lift=lift)

    def nee(si, nrm, rho, bsdf, ray, active, beta, length, k, omega):
        """Next-event estimation to every LED at vertex ``si``: path weights and delay bins."""
        ctx = mi.BSDFContext()
        cs, tbs, n_rays = [], [], mi.UInt32(0)
        for l in range(L):
            to = led_pos[l] - si.p
            dist = dr.norm(to)
            wl = to / dist
            I = lookup(table, TABLE_NODES, mi.UInt32(l), angle_between(-wl, led_axis[l]))
            if diffuse is not None:
                f = rho * dr.inv_pi * dr.maximum(dr.dot(nrm, wl), 0.0)
            else:
                f = bsdf.eval(ctx, si, si.to_local(wl), active)[0]
            c = beta * f * I / dr.square(dist)
            if k == 0 and light_traced:                  # balance heuristic with the photons
                phi = angle_between(-wl, led_axis[l])
                p_lt = n_ph_o * emission_pdf(pdf_tab, TABLE_NODES, mi.UInt32(l), phi) \
                    * dr.abs(dr.dot(nrm, wl)) / dr.square(dist)
                p_g = Npf * dr.inv_pi * dr.abs(dr.dot(omega, nf_rx)) * dr.abs(dr.dot(nrm, ray.d)) \
                    / dr.square(length)
                c *= p_g / (p_g + p_lt)
            test = active & (c > 0)
            if not convex:
                test &= ~room.ray_test(si.spawn_ray_to(led_pos[l]), test)
                n_rays += mi.UInt32(active & (c > 0))
            cs.append(dr.select(test, c, 0.0))
            tbs.append(dr.select(test, length + dist, 0.0))
        return cs, tbs, n_rays

    def surface(ray, active):
        """Intersect the room; the lit-side normal and albedo (uniform diffuse) or the BSDF."""
        if diffuse is not None:
            # uniform diffuse room: ρ/π cos θ evaluated here, no BSDF virtual calls
            si = room.ray_intersect(ray, mi.RayFlags.Minimal, False, active)
            sid = dr.reinterpret_array(mi.UInt32, si.shape)
            rho = dr.gather(mi.Float, diffuse[0], sid, active)
            two = dr.gather(mi.Bool, diffuse[1], sid, active)
            facing = dr.dot(si.n, ray.d) < 0
            nrm = dr.select(facing, si.n, -si.n)
            rho = dr.select(facing | two, rho, 0.0)      # back of a one-sided surface absorbs
            return si, nrm, rho, None
        si = room.ray_intersect(ray, active)
        return si, si.n, None, si.bsdf(ray)

    def scatter(si, nrm, rho, bsdf, s1, s2, beta, active):
        """Next direction by BSDF sampling: new ray, weight f cos/pdf applied to beta."""
        if diffuse is not None:
            wo = mi.Frame3f(nrm).to_world(mi.warp.square_to_cosine_hemisphere(s2))
            return si.spawn_ray(wo), beta * rho, active & (rho > 0), rho
        bs, bw = bsdf.sample(mi.BSDFContext(), si, s1, s2, active)
        return si.spawn_ray(si.to_world(bs.wo)), beta * bw[0], active & (bw[0] > 0) & (bs.pdf > 0), bw[0]

    def roulette(vertex, beta, active, length, salt, seq):
        """Orders B+1 … by path tracing with Russian roulette from the B-th ``vertex`` (si, normal,
        ρ, BSDF): per LED, the tail weight and its power-weighted delay, summed along the path in
        registers (one PCG32 stream per path, so the traced orders' QMC points are unchanged)."""
        rng = mi.PCG32(size=dr.width(seq), initstate=mi.UInt64(salt), initseq=mi.UInt64(seq))
        s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
        ray, beta, active, _ = scatter(*vertex, s1, s2, beta, active)

        def body(ray, beta, active, length, depth, rng, n_rays, *acc):
            si, nrm, rho, bsdf = surface(ray, active)
            n_rays += mi.UInt32(active)
            active &= si.is_valid()
            length = length + dr.select(active, si.t, 0.0)
            cs, tbs, n_sh = nee(si, nrm, rho, bsdf, ray, active, beta, length, 1, None)
            n_rays += n_sh
            acc = list(acc)
            for l in range(L):
                acc[2 * l] += cs[l]
                acc[2 * l + 1] += cs[l] * tbs[l]
            s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
            ray, beta_s, active, albedo = scatter(si, nrm, rho, bsdf, s1, s2, beta, active)
            survive = dr.minimum(albedo, 0.95) if diffuse is None else albedo
            alive = active & (rng.next_float32() < survive)
            beta = dr.select(alive, beta_s / dr.maximum(survive, 1e-12), 0.0)
            return (ray, beta, alive, length, depth + 1, rng, n_rays, *acc)

        z = dr.zeros(mi.Float, dr.width(seq))
        state = (ray, beta, active, length, mi.UInt32(0), rng, mi.UInt32(0), *[mi.Float(z) for _ in range(2 * L)])
        out = dr.while_loop(state, lambda ray, beta, active, length, depth, *_: active & (depth < max_orders - B),
                            body, label="qadasim_mp_roulette")
        return out[7:], out[6]

    def room_paths(idx, p, i, q, fi, omega, active, rc, nc, salt):
        """Radiance along ω after 1..B bounces (and the tail) per LED: path weights C, delay bins TB."""
        Rm = [dr.gather(mi.Float, Rf, p + k * P) for k in range(9)]

        def rot(a):
            return mi.Vector3f(Rm[0] * a.x + Rm[1] * a.y + Rm[2] * a.z,
                               Rm[3] * a.x + Rm[4] * a.y + Rm[5] * a.z,
                               Rm[6] * a.x + Rm[7] * a.y + Rm[8] * a.z)

        D = rot(omega)
        eps = 1e-4                                              # [m] off the aperture (may lie on the floor)
        O = mi.Point3f(vec3(tf, P, p) + rot(vec3(fc, F, fi)) * 1e-3 + eps * D)
        ray = mi.Ray3f(O, D)
        length = mi.Float(eps)
        beta = dr.select(active, w_path, 0.0)
        n_rays = mi.UInt32(0)
        # per lane, path weight and delay bin of each (LED, order) as plain kernel outputs:
        # float atomics into one big array in this kernel cost ~50 ns per write on the CPU
        C = [[dr.zeros(mi.Float, P * nc) for _ in range(B_out)] for _ in range(L)]
        TB = [[dr.zeros(mi.UInt32, P * nc) for _ in range(B_out)] for _ in range(L)]
        to_bin = lambda d: mi.UInt32(dr.minimum(d * inv_c_bin, last_bin))
        for k in range(B):
            si, nrm, rho, bsdf = surface(ray, active)
            n_rays += mi.UInt32(active)
            active &= si.is_valid()
            length += dr.select(active, si.t, 0.0)
            cs, tbs, n_sh = nee(si, nrm, rho, bsdf, ray, active, beta, length, k, omega)
            n_rays += n_sh
            for l in range(L):
                C[l][k] = cs[l]
                TB[l][k] = dr.select(cs[l] > 0, to_bin(tbs[l]), 0)
            if rc is not None:                                   # bounces 2..B (and the rest) from the cache at x₁
                for kk in range(1, B_out):
                    vals, taus = interpolate(rc, (rc.rad, rc.tau), si, active, L, kk - 1)
                    for l in range(L):
                        c = beta * vals[l]
                        ok = active & (c > 0)
                        tbin = length * inv_c_bin + taus[l] * dr.opaque(mi.Float, 1.0 / cir_bin_s)
                        C[l][kk] = dr.select(ok, c, 0.0)
                        TB[l][kk] = dr.select(ok, mi.UInt32(dr.minimum(tbin, last_bin)), 0)
                break
            if k + 1 < B:
                s1 = q.next()
                s2 = mi.Point2f(q.next(), q.next())
                ray, beta, active, _ = scatter(si, nrm, rho, bsdf, s1, s2, beta, active)
        if path_tail:
            acc, n_rr = roulette((si, nrm, rho, bsdf), beta, active, length, salt, p * Npo + i)
            n_rays += n_rr
            for l in range(L):
                c, ct = acc[2 * l], acc[2 * l + 1]
                C[l][B] = c
                TB[l][B] = dr.select(c > 0, to_bin(ct / dr.maximum(c, 1e-38)), 0)
        return C, TB, n_rays

    if response is not None:
        use_table = True
    else:
        use_table = angular is not None and table_applies(rs.assembly)
    light_traced = use_table and diffuse is not None and photons is not None and photons > 0
    if light_traced:
        t_rx = t + np.einsum("pij,j->pi", R, fc_np[0] * 1e-3)       # receiver point, as for gathering
        pdf_tab = f32(pdf_table(scene.leds).ravel())
        n_ph_o = dr.opaque(mi.Float, rank1_lattice(int(photons))[0])
        Npf = dr.opaque(mi.Float, Np)
        nf_rx = mi.Vector3f(*[float(c) for c in faces[0].normal])
    out = np.zeros((K, P, L, Q, B_out))
    cir = np.zeros(P * L * Q * T)
    rays = rays_rx = 0
    caches = []
    # CIR scatters: per-thread copies on the CPU (no atomics); integer atomics on a GPU
    mode = dr.ReduceMode.Auto if is_cuda() else dr.ReduceMode.Expand
    nc_max = max(1, min(Np, max_lanes // P))
    for r in range(K):
        salt = dr.opaque(mi.UInt32, (int(seed) * 0x9E3779B1 + r * 0x85EBCA77 + 0xC2B2AE3D) & 0xFFFFFFFF)
        rc = None
        if cache is not None and (B > 1 or cache_tail):
            rc, n_c = build_cache(scene, room, B - 1, seed=seed, replica=r, tail=cache_tail, **cache)
            rays += n_c
            caches.append(rc)
        tab = response
        if tab is None and use_table:
            tab = build_table(rs, seed=seed, replica=r, **angular)
            rays += tab.rays
            rays_rx += tab.rays
        if light_traced:                                     # bounce 1 from photons (lighttrace.py)
            ph, n_ph = emit_photons(room, scene, diffuse, photons=photons, seed=seed, replica=r)
            pw, hist, n_sh = connect(ph, tab, R, t_rx, L, n_gather=Np, room=None if convex else room,
                                     cir_bin_s=cir_bin_s, bins=T)
            out[r, ..., 0] += pw
            cir += hist.ravel()
            rays += n_ph + n_sh
        for c0 in range(0, Np, nc_max):
            nc = min(nc_max, Np - c0)
            nco = dr.opaque(mi.UInt32, nc)
            c0o = dr.opaque(mi.UInt32, c0)

            if tab is None:
                *A32, n1 = receiver_areas(c0o, nco, nc, salt)
                rays += n1
                rays_rx += n1
            # ---- 2. room: radiance arriving along ω after 1..B bounces, per LED (NEE)
            idx = dr.arange(mi.UInt32, P * nc)
            p = idx // nco
            i = c0o + idx - p * nco
            q, fi, omega = direction(p, i, salt)
            if tab is not None:                                   # A_j(ω) from the angular response
                A32 = [a * 1e-6 for a in lookup_table(tab, omega, mi.Bool(True))]
            area_sum = A32[0]
            for a in A32[1:]:
                area_sum = area_sum + a
            active = area_sum > 0
            C, TB, n_rays = room_paths(idx, p, i, q, fi, omega, active, rc, nc, salt)
            n2 = dr.sum(mi.UInt64(n_rays))
            dr.eval(C, TB, n2, A32)
            rays += int(n2[0])
            # power per (pose, LED, pad, order): sums over each pose's nc paths (one block of
            # lanes per pose, fixed order), on the device
            # (float64: a product of two float32 is exact there, so powers and CIR sum the same
            # numbers to ~1e-15)
            A = [mi.Float64(a) for a in A32]
            C64 = [[mi.Float64(c) for c in Cl] for Cl in C]
            sums = [dr.block_sum(A[j] * C64[l][k], nc) for l in range(L) for j in range(Q) for k in range(B_out)]
            dr.eval(sums)
            s_np = np.stack([np.asarray(x, float) for x in sums], -1).reshape(P, L, Q, B_out)
            out[r] += s_np
            # delay bins: every (path, LED, pad, order) weight into its bin, as 64-bit fixed point
            # per (pose, LED) so that the sums are exact whatever the order (reproducible) and
            # each thread scatters into its own copy (no atomics)
            tot = s_np.sum(axis=(2, 3))                                # ≥ any bin of (p, l)
            unit = np.where(tot > 0, tot * 1.01 / 2.0**60, 1.0)
            inv = mi.Float64(np.ascontiguousarray((1.0 / unit).T.ravel()))   # (L, P)
            acc = dr.zeros(mi.UInt64, P * L * Q * T)
            for l in range(L):
                inv_l = dr.gather(mi.Float64, inv, p + l * P)
                base = (p * L + l) * (Q * T)
                for k in range(B_out):
                    for j in range(Q):
                        qv = mi.UInt64(dr.round(A[j] * C64[l][k] * inv_l))
                        dr.scatter_reduce(dr.ReduceOp.Add, acc, qv, base + j * T + TB[l][k],
                                          mode=mode)
            dr.eval(acc)
            cir += (np.asarray(acc).astype(float).reshape(P, L, Q * T) * unit[..., None]).ravel()
        if step:
            step()
    mean = out.mean(axis=0)
    se = out.std(axis=0, ddof=1) / np.sqrt(K)
    tot = out.sum(axis=-1)
    tse = tot.std(axis=0, ddof=1) / np.sqrt(K)
    n_ph = rank1_lattice(int(photons))[0] * K if light_traced else 0
    res = MultipathResult(mean[..., :B], se[..., :B], tse, cir.reshape(P, L, Q, T) / K, rays, Np * K, n_ph, rays_rx,
                          caches=caches or None)
    if tail:
        res.tail_w, res.tail_se_w = mean[..., B], se[..., B]
    return res
