"""Radiance cache for the higher bounces in a diffuse box room (shared by all poses of a call).

In a room of uniform diffuse surfaces the radiance leaving a surface point after k ≥ 2
reflections, L_k(x) (per LED), does not depend on the direction, nor on the receiver pose. So it
is computed once per call on a grid of nodes over the six faces and looked up (bilinearly) at
the first wall point x₁ that each receiver path hits. Bounce 1 is never cached: the tracer
evaluates it exactly by next-event estimation at x₁. The recursion, with cosine-weighted rays
from each node x:

    L_2(x) = ρ(x) · mean_rays[ ρ(y)/π · E_l(y) ]      (E_l: exact irradiance from LED l)
    L_k(x) = ρ(x) · mean_rays[ L_{k−1}(y) ]           (k ≥ 3, bilinear from the level below)

and for the delay bins, the radiance-weighted mean delay τ_k(x) since emission (so a cached
bounce lands in the CIR at its node-mean delay plus the distance x₁ → receiver: the CIR of the
cached bounces is smoothed over the delay spread of one node, a few ns in a small room).

Each replica builds its own cache (new random shifts), so the replica spread of the final
estimates includes the cache's Monte Carlo error. The interpolation error is O(h²) in the node
spacing h on the smooth interreflection field (checked against Mitsuba's path integrator).

All orders (``tail=True``): after the ``levels`` cached orders kept one by one, the recursion goes
on, order by order, and the cache gains one more level, the *rest* R(x) = Σ_{k>levels+1} L_k(x)
(with its radiance-weighted mean delay). Once the field has spread over the room every order is
a fixed fraction q of the previous one (the transport operator's dominant eigenvalue; ≈ 0.75 in
the paper's room), so after order K the remainder is the geometric tail L_K·q/(1 − q). The ratio q_K
itself converges geometrically; its limit is extrapolated (Aitken) from the last three ratios.
The recursion stops at the first K ≥ 5 where the bound on the remainder's error (the size of that
correction plus the last change of q, see :func:`_tail`) is below ``tolerance`` of the total
reflected radiance L̄_1 + … + L̄_K + tail (area-weighted over the room, per LED; L_1 = ρE/π
exactly, at the nodes): that bound is the stated truncation error. ``max_levels`` caps it (a room with ρ → 1 does
not converge; :attr:`RadianceCache.converged` says so).

==============  ==========================================================================
stage           what it does
==============  ==========================================================================
_face_of_id     the room's shape ids → box faces
_nodes          the node grid of each face, 1 mm inside its rim (host)
_Gather.level   one order: cosine-weighted rays from every node (a shifted lattice), the
                radiance arriving along them (:meth:`_Gather._arriving`)
build_cache     the orders one by one, the convergence test and the rest (all orders)
interpolate     a level at surface points (bilinear), for the tracers
==============  ==========================================================================

``build_cache``:

==============  ==========================================================
scene           qadasim Scene with a box room, all materials diffuse
room            its ``mi.Scene`` (six separate rectangles, see scenes.room_scene)
levels          cached bounce orders 2..B kept one by one: B − 1 levels [-]
tail            also cache the rest of all higher orders (converged, see above)
tolerance       relative truncation error of the rest [-]
max_levels      highest order the recursion may reach [-]
node_spacing_m  grid spacing [m] (default 0.05)
rays_per_node   gathering rays per node and level [-]
tail_rays_per_node  the same for the orders folded into the rest (``tail``) [-]
returns         :class:`RadianceCache`
==============  ==========================================================
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ..limits import SPEED_OF_LIGHT
from ...emission import led_intensities
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .sampling import lattice_next, lattice_start, lattice_uv, mix32, rank1_lattice, shift2
from .scenes import box_faces

__all__ = ["RadianceCache", "build_cache"]



@dataclass
class RadianceCache:
    """Node grid over the box faces and the cached radiance/delay (device arrays).

    ============  ==========================================================
    face_of_id    mi.UInt32: shape id → face index (6 = not a face)
    centre, u, v  mi.Float (6·3): face centre [m], unit axes; half sizes a, b [m]
    na, nb        node cells per face along u, v; offset: first node index
    rad           mi.Float ((level·L + l)·N + node) outgoing radiance [W/(m² sr)]
    tau           mi.Float, same layout: radiance-weighted mean delay [s]
    levels        number of cached levels kept one by one (bounces 2..levels + 1)
    nodes         N, total nodes
    tail          level ``levels`` holds the rest of all higher orders
    orders        highest order computed by the recursion (the rest beyond it is the
                  geometric tail) [-]
    ratio         (L,) order-to-order ratio q at the last order [-]
    extrapolated  (L,) area-weighted fraction of the total reflected radiance in the
                  geometric tail [-]
    error         (L,) its truncation-error bound, as a fraction of the total [-]
    converged     the bound met the tolerance within ``max_levels``
    ============  ==========================================================
    """

    face_of_id: object
    centre: object
    uax: object
    vax: object
    half: object
    cells: object
    offset: object
    rad: object
    tau: object
    levels: int
    nodes: int
    n_leds: int
    tail: bool = False
    orders: int = 0
    ratio: np.ndarray | None = None
    extrapolated: np.ndarray | None = None
    error: np.ndarray | None = None
    converged: bool = True


def _faces(scene):
    mats = scene.room.materials
    out = []
    for name, M in box_faces(scene.room.size_m, scene.room.center_m).items():
        mat = mats.floor if name == "floor" else mats.ceiling if name == "ceiling" else mats.walls
        rho = 0.0 if mat.bsdf == "black" else float(mat.reflectance)
        a, b = np.linalg.norm(M[:3, 0]), np.linalg.norm(M[:3, 1])
        out.append((name, M[:3, 3], M[:3, 0] / a, M[:3, 1] / b, M[:3, 2], a, b, rho))
    return out


def _first_bounce(scene, P_nodes: np.ndarray, N_nodes: np.ndarray, rho_nodes: np.ndarray) -> np.ndarray:
    """(L, N) outgoing radiance after one reflection ρE/π at the nodes, exactly (box: no occlusion).

    Evaluated 0.1 mm off the surface, as the gathering rays start: a node may sit on an LED."""
    I, dist, u = led_intensities(scene.leds, P_nodes + 1e-4 * N_nodes)   # u: LED → node
    cos_in = np.clip(-np.einsum("nlk,nk->nl", u, N_nodes), 0.0, None)
    return (rho_nodes[:, None] / np.pi * I * cos_in / dist**2).T


def build_cache(scene, room, levels: int, *, tail: bool = False, tolerance: float = 1e-3, max_levels: int = 100,
                node_spacing_m: float = 0.05, rays_per_node: int = 128, tail_rays_per_node: int = 32,
                seed: int = 0, replica: int = 0, sub_lanes: int = 16) -> tuple[RadianceCache, int]:
    """Build the cache for bounce orders 2..levels + 1 (and the rest, ``tail``); returns (cache,
    rays cast)."""

    faces = _faces(scene)
    L = len(scene.leds)
    cells = np.array([[max(1, int(round(2 * f[5] / node_spacing_m))), max(1, int(round(2 * f[6] / node_spacing_m)))]
                      for f in faces])
    counts = (cells[:, 0] + 1) * (cells[:, 1] + 1)
    offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
    N = int(counts.sum())
    P_nodes, N_nodes, rho_nodes = _nodes(faces, cells, counts)
    cache = RadianceCache(face_of_id=_u32(_face_of_id(room, faces)), centre=_f32(np.array([f[1] for f in faces]).T),
                          uax=_f32(np.array([f[2] for f in faces]).T), vax=_f32(np.array([f[3] for f in faces]).T),
                          half=_f32(np.array([[f[5], f[6]] for f in faces]).T), cells=_u32(cells.T),
                          offset=_u32(offset), rad=None, tau=None, levels=levels, nodes=N, n_leds=L)
    gather = _Gather(scene, room, cache, faces, P_nodes, N_nodes)

    rad_all, tau_all = [], []
    rays = 0
    # convergence bookkeeping (all orders): area weights per node, ΣL̄ per LED
    w_node = np.concatenate([np.full(counts[k], 4 * f[5] * f[6] / counts[k]) for k, f in enumerate(faces)])
    mean = lambda a: a @ w_node                                   # (L, N) → (L,) area-weighted sums
    total = mean(_first_bounce(scene, P_nodes, N_nodes, rho_nodes)) if tail else None
    hist: list[np.ndarray] = []                                   # ΣL̄ per order from 2 on
    cache.converged = True
    lev = -1
    while True:
        lev += 1
        if not tail and lev >= levels:
            break
        # the orders folded into the rest are smooth fields and a small share of the power
        M = rays_per_node if lev < levels else tail_rays_per_node
        salt = dr.opaque(mi.UInt32, (int(seed) * 0x2545F491 + replica * 0x9E3779B9 + lev * 0x632BE5AB + 7) & 0xFFFFFFFF)
        prev = None if lev == 0 else (_f32(rad_all[lev - 1]), _f32(tau_all[lev - 1]))
        s_val, s_tau, M, n = gather.level(M, sub_lanes, salt, prev)
        rays += n
        rad_l, tau_l = np.zeros((L, N)), np.zeros((L, N))
        for l in range(L):
            rad_l[l] = rho_nodes * s_val[l] / M                        # cosine-weighted: ρ · mean L_in
            tau_l[l] = np.where(s_val[l] > 0, s_tau[l] / np.where(s_val[l] > 0, s_val[l], 1), 0.0)
        rad_all.append(rad_l)
        tau_all.append(tau_l)
        if not tail:
            continue
        hist.append(mean(rad_l))
        total = total + hist[-1]
        done = _tail_done(hist, total, tolerance)
        if done or lev + 2 >= max_levels:
            cache.converged = done
            break
    rad_all, tau_all = np.array(rad_all), np.array(tau_all)
    if tail:
        rad_all, tau_all = _with_rest(cache, rad_all, tau_all, levels, hist, total)
    cache.rad = _f32(rad_all)
    cache.tau = _f32(tau_all)
    return cache, rays


def _f32(a):
    return mi.Float(np.ascontiguousarray(np.asarray(a, float).ravel(), np.float32))


def _u32(a):
    return mi.UInt32(np.ascontiguousarray(np.asarray(a).ravel(), np.uint32))


def _face_of_id(room, faces) -> np.ndarray:
    """Shape id → face index (6: not a face); the box faces are separate shapes, matched by their
    centre."""
    ids = {}
    for sh in room.shapes():
        sid = int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh))[0])
        bb = sh.bbox()
        c = 0.5 * (np.asarray(bb.min, float) + np.asarray(bb.max, float))
        ids[sid] = int(np.argmin([np.linalg.norm(c - f[1]) for f in faces]))
    table = np.full(max(ids) + 1, 6, np.uint32)
    for sid, k in ids.items():
        table[sid] = k
    return table


def _nodes(faces, cells: np.ndarray, counts: np.ndarray):
    """Node positions (N, 3) [m], normals (N, 3) and albedos (N,) of the faces' grids (host)."""
    P_nodes, N_nodes, rho_nodes = [], [], []
    for k, (name, c, u, v, n, a, b, rho) in enumerate(faces):
        # nodes on a face's rim gather from 1 mm inside it: from the rim itself, rays towards the
        # adjacent face would start on its plane and slip through
        gu = np.clip(np.linspace(-1, 1, cells[k, 0] + 1) * a, -a + 1e-3, a - 1e-3)
        gv = np.clip(np.linspace(-1, 1, cells[k, 1] + 1) * b, -b + 1e-3, b - 1e-3)
        U, V = np.meshgrid(gu, gv, indexing="ij")
        P_nodes.append(c + U.ravel()[:, None] * u + V.ravel()[:, None] * v)
        N_nodes.append(np.broadcast_to(n, (counts[k], 3)))
        rho_nodes.append(np.full(counts[k], rho))
    return np.vstack(P_nodes), np.vstack(N_nodes), np.concatenate(rho_nodes)


class _Gather:
    """One level of the recursion on the device: cosine-weighted rays from every node, the
    radiance arriving along them (the LEDs' first bounce, or the level below, bilinear)."""

    def __init__(self, scene, room, cache: RadianceCache, faces, P_nodes: np.ndarray, N_nodes: np.ndarray):
        L = self.L = len(scene.leds)
        self.room, self.cache, self.N = room, cache, len(P_nodes)
        self.face_rho = _f32([f[7] for f in faces] + [0.0])
        self.face_n = _f32(np.array([f[4] for f in faces] + [[0, 0, 1]]).T)
        self.table = _f32(intensity_table(scene.leds))
        lp = _f32(scene.led_positions.T)
        la = _f32(np.array([l.pointing for l in scene.leds], float).T)
        self.led_pos = [mi.Point3f(*[dr.gather(mi.Float, lp, dr.opaque(mi.UInt32, l + k * L)) for k in range(3)])
                        for l in range(L)]
        self.led_axis = [mi.Vector3f(*[dr.gather(mi.Float, la, dr.opaque(mi.UInt32, l + k * L)) for k in range(3)])
                         for l in range(L)]
        self.pn, self.nn = _f32(P_nodes.T), _f32(N_nodes.T)

    def level(self, M: int, sub_lanes: int, salt, prev):
        """Sums over each node's M rays (a shifted rank-1 lattice; M rounded to it) of the
        radiance and the radiance-weighted delay per LED, (L, N) each; M; rays cast. ``prev``:
        the level below (rad, tau), or None for the first cached bounce."""
        N, L = self.N, self.L
        Mr, gr = rank1_lattice(M)
        S = int(min(sub_lanes, Mr))
        idx = dr.arange(mi.UInt32, N * S)
        node = idx // dr.opaque(mi.UInt32, S)
        sub = idx - node * S
        x = mi.Point3f(*[dr.gather(mi.Float, self.pn, node + k * N) for k in range(3)])
        nx = mi.Vector3f(*[dr.gather(mi.Float, self.nn, node + k * N) for k in range(3)])
        su, sv = shift2(mix32(node, salt), salt)
        frame = mi.Frame3f(nx)
        Mro = dr.opaque(mi.UInt32, Mr)
        dj = dr.opaque(mi.UInt32, (S * gr) % Mr)
        inv_M = dr.opaque(mi.Float, 1.0 / Mr)

        def body(i, j, cnt, *acc):
            u, v = lattice_uv(i, j, inv_M, su, sv)
            w = frame.to_world(mi.warp.square_to_cosine_hemisphere(mi.Point2f(u, v)))
            ray = mi.Ray3f(x + 1e-4 * nx, w)
            si = self.room.ray_intersect(ray, mi.RayFlags.Minimal, False)
            acc = self._arriving(si, si.is_valid(), prev, list(acc))
            return (i + S, lattice_next(j, dj, Mro), cnt + mi.UInt32(1), *acc)

        z = dr.zeros(mi.Float, N * S)
        state = (mi.UInt32(sub), lattice_start(sub, Mro, dr.opaque(mi.UInt32, gr)), dr.zeros(mi.UInt32, N * S),
                 *[mi.Float(z) for _ in range(2 * L)])
        res = dr.while_loop(state, lambda i, *_: i < Mr, body, label="qadasim_cache")[1:]   # drop i
        cnt = dr.sum(mi.UInt64(res[1]))
        dr.eval(*res[2:], cnt)
        s_val = [np.asarray(res[2 + 2 * l], float).reshape(N, S).sum(1) for l in range(L)]
        s_tau = [np.asarray(res[3 + 2 * l], float).reshape(N, S).sum(1) for l in range(L)]
        return s_val, s_tau, Mr, int(cnt[0])

    def _arriving(self, si, ok, prev, acc: list) -> list:
        """Add the radiance arriving from ``si`` and its delay since emission [s] per LED into
        ``acc`` (value, value × delay): the exact first bounce ρ/π·E_l, or the level ``prev``."""
        inv_c = 1.0 / SPEED_OF_LIGHT
        if prev is None:
            f = dr.gather(mi.UInt32, self.cache.face_of_id, dr.reinterpret_array(mi.UInt32, si.shape), ok)
            rho_y = dr.gather(mi.Float, self.face_rho, f, ok)
            ny = mi.Vector3f(*[dr.gather(mi.Float, self.face_n, f + k * 7, ok) for k in range(3)])
            for l in range(self.L):
                to = self.led_pos[l] - si.p
                d = dr.norm(to)
                wl = to / d
                I = lookup(self.table, TABLE_NODES, mi.UInt32(l), angle_between(-wl, self.led_axis[l]))
                val = dr.select(ok, rho_y * dr.inv_pi * I * dr.maximum(dr.dot(ny, wl), 0.0) / dr.square(d), 0.0)
                acc[2 * l] += val
                acc[2 * l + 1] += dr.select(ok, val * (d + si.t) * inv_c, 0.0)   # misses: t = ∞
        else:
            vals, taus = interpolate(self.cache, prev, si, ok, self.L, 0)
            for l in range(self.L):
                acc[2 * l] += vals[l]
                acc[2 * l + 1] += dr.select(ok, vals[l] * (taus[l] + si.t * inv_c), 0.0)
        return acc


def _ratios(hist: list[np.ndarray], n: int = 3) -> list[np.ndarray]:
    """The last ``n`` order-to-order ratios q_K, q_{K−1}, … per LED (0 where an order vanishes)."""
    out = []
    for i in range(1, n + 1):
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(np.clip(np.where(hist[-i - 1] > 0, hist[-i] / hist[-i - 1], 0.0), 0.0, 1.0))
    return out


def _geometric(q: np.ndarray) -> np.ndarray:
    return np.where(q < 1.0, q / np.where(q < 1.0, 1.0 - q, 1.0), np.inf)


def _tail(hist: list[np.ndarray], total: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Geometric remainder after the last order, per LED: (ratio q∞, tail ΣL̄, error bound ΣL̄, full).

    The ratio itself converges geometrically (factor r, from its last two steps, ≤ 0.9): Aitken's
    limit q∞ = q_K + Δq·r/(1 − r) extrapolates the remainder, and the bound is the size of that
    correction, L̄_K·|g(q∞) − g(q_K)|, g(q) = q/(1 − q), plus L̄_K·|g(q_K) − g(q_{K−1})|."""
    qK, qK1, qK2 = _ratios(hist)
    d1, d2 = qK - qK1, qK1 - qK2
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(np.abs(d2) > 0, np.clip(np.abs(d1 / np.where(d2 != 0, d2, 1.0)), 0.0, 0.9), 0.5)
    q_inf = np.clip(qK + d1 * r / (1 - r), 0.0, 1.0)
    last = hist[-1]
    tail = last * _geometric(q_inf)
    with np.errstate(invalid="ignore"):     # q = 1 (ρ → 1, Monte Carlo noise): inf − inf, nothing bounded
        err = last * (np.abs(_geometric(q_inf) - _geometric(qK)) + np.abs(_geometric(qK) - _geometric(qK1)))
    err = np.where(np.isnan(err), np.inf, err)
    return q_inf, tail, err, total + tail


def _tail_done(hist: list[np.ndarray], total: np.ndarray, tolerance: float) -> bool:
    """The tail bound meets the tolerance for every LED (orders 2 … 5 at least)."""
    if len(hist) < 4:
        return False
    _, _, err, full = _tail(hist, total)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(full > 0, err / full, 0.0)
    return bool(np.all(np.isfinite(frac)) and np.all(frac <= tolerance))


def _with_rest(cache: RadianceCache, rad: np.ndarray, tau: np.ndarray, levels: int, hist, total):
    """Keep ``levels`` orders one by one and fold the others and the geometric tail into one level."""
    K = rad.shape[0] + 1                                          # highest computed order
    L = rad.shape[1]
    if len(hist) >= 4:
        q, tail, err, full = _tail(hist, total)
    else:                                                          # too few orders: no extrapolation
        q, tail, err, full = np.zeros(L), np.zeros(L), np.zeros(L), total
    g = _geometric(q)
    ok = np.isfinite(g) & np.isfinite(tail)                        # not converged (q → 1): no tail
    g, tail = np.where(ok, g, 0.0), np.where(ok, tail, 0.0)
    extra = rad[-1] * g[:, None]                                  # (L, N) beyond order K
    rest = rad[levels:].sum(0) + extra
    # the tail's delay: each further order adds the last order's mean step
    step = (tau[-1] - tau[-2]) if rad.shape[0] >= 2 else np.zeros_like(tau[-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_extra = tau[-1] + step * np.where(q < 1, 1.0 / np.where(q < 1, 1.0 - q, 1.0), 0.0)[:, None]
        t_rest = np.where(rest > 0, ((rad[levels:] * tau[levels:]).sum(0) + extra * t_extra) / np.where(rest > 0, rest, 1),
                          0.0)
        cache.extrapolated = np.where(full > 0, tail / full, 0.0)
        cache.error = np.where(full > 0, np.where(np.isfinite(err), err, np.inf) / full, 0.0)
    cache.ratio, cache.orders, cache.tail, cache.levels = q, K, True, levels
    return np.concatenate([rad[:levels], rest[None]]), np.concatenate([tau[:levels], t_rest[None]])


def interpolate(cache: RadianceCache, arrays, si, active, L: int, level: int):
    """Bilinear (radiance, delay) per LED of one cached level at surface interactions ``si``.

    ``arrays`` = (rad, tau) laid out (level·L + l)·N + node.
    """

    rad, tau = arrays
    f = dr.gather(mi.UInt32, cache.face_of_id, dr.reinterpret_array(mi.UInt32, si.shape), active)
    ok = active & (f < 6)
    c = mi.Vector3f(*[dr.gather(mi.Float, cache.centre, f + k * 6, ok) for k in range(3)])
    ua = mi.Vector3f(*[dr.gather(mi.Float, cache.uax, f + k * 6, ok) for k in range(3)])
    va = mi.Vector3f(*[dr.gather(mi.Float, cache.vax, f + k * 6, ok) for k in range(3)])
    a = dr.gather(mi.Float, cache.half, f, ok)
    b = dr.gather(mi.Float, cache.half, f + 6, ok)
    na = dr.gather(mi.UInt32, cache.cells, f, ok)
    nb = dr.gather(mi.UInt32, cache.cells, f + 6, ok)
    off = dr.gather(mi.UInt32, cache.offset, f, ok)
    rel = si.p - c
    gx = dr.clip((dr.dot(rel, ua) / a + 1.0) * 0.5, 0.0, 1.0) * mi.Float(na)
    gy = dr.clip((dr.dot(rel, va) / b + 1.0) * 0.5, 0.0, 1.0) * mi.Float(nb)
    ix = mi.UInt32(dr.minimum(dr.floor(gx), mi.Float(na) - 1))
    iy = mi.UInt32(dr.minimum(dr.floor(gy), mi.Float(nb) - 1))
    fx, fy = gx - mi.Float(ix), gy - mi.Float(iy)
    stride = nb + 1
    n00 = off + ix * stride + iy
    corners = ((n00, (1 - fx) * (1 - fy)), (n00 + 1, (1 - fx) * fy), (n00 + stride, fx * (1 - fy)),
               (n00 + stride + 1, fx * fy))
    N = cache.nodes
    vals, taus = [], []
    for l in range(L):
        base = (level * L + l) * N
        v = mi.Float(0.0)
        t = mi.Float(0.0)
        for node, w in corners:
            v += w * dr.gather(mi.Float, rad, base + node, ok)
            t += w * dr.gather(mi.Float, tau, base + node, ok)
        vals.append(dr.select(ok, v, 0.0))
        taus.append(t)
    return vals, taus
