"""Direct (line-of-sight) light: from each LED through the aperture opening onto the pads.

For every (pose, LED) that is in front of the receiver, emitted towards it and not occluded by
the room (one visibility ray from the aperture centre), rays are traced from the LED through
points of each entry face (a shifted Fibonacci lattice, :mod:`qadasim.engines.raytrace.sampling`) and
followed through the receiver (:mod:`qadasim.engines.raytrace.receiver_trace`). The power that crosses a
face element dA at y and reaches pad j is

* ``source = "point"`` (the physics): dΦ = I(φ_y) cos θ_y / r_y² · T_j(y) dA — rays diverge from
  the LED's position, so the spot is the hole projected from a point (≈ (1 + h/d) larger);
* ``source = "parallel"`` (the analytic model's far-field assumption): every ray is parallel to
  the centre direction v and dΦ = (I/d²)(n · v) T_j dA with I, d taken at the aperture centre.

All (pose, LED, face) groups of a call go in one launch per replica; a replica is one randomly
shifted lattice of M points per group, so its estimate is unbiased and the K replicas give the
standard error. Each lane sums a strided subset of its group's points in registers (no atomics,
so a fixed seed reproduces bit for bit, and no per-sample memory traffic).

Accuracy: the count of lattice points in a quadrant's part of the spot is off by ~one point
(Roth's bound for boxes), so the relative error of a quadrant holding a fraction f of the spot
is ≈ 0.7 √K / (N f) typically, a few times that at worst; the default N = 98304, K = 4 gives
≈ 0.03 % at f = 5 % (measured: ``benchmarks/README_raytrace.md``).

The pads are found as regions of the diode plane (``pads="plane"``, exact outline) rather than
as meshes, and without a window one any-hit query per ray decides whether the plate or the
housing blocks it (timings: ``benchmarks/README_raytrace.md``).

==============  ==========================================================================
stage           what it does
==============  ==========================================================================
los             line-of-sight geometry per (pose, LED), host side (:class:`LOS`)
occlusion       one room ``ray_test`` per (pose, LED)
_groups         the lit (pose, LED) × entry-face groups and their parameters on the device
_launch         one replica: every group's shifted lattice, traced into the receiver and
                summed in registers
trace_direct    the replicas: mean and standard error per (pose, LED, quadrant)
==============  ==========================================================================

``trace_direct``:

==============  ==========================================================
rs              :class:`~qadasim.engines.raytrace.scenes.ReceiverScene`
geom            :class:`LOS` (per pose and LED, host side)
samples         lattice points per (pose, LED, face) over all replicas [-]
replicas        K independent shifts [-] (≥ 2)
lanes_target    lanes per launch [-] (work split; changes results only by rounding);
                default 2¹⁵ on the CPU (fewer, longer lanes keep the loop state in
                cache), 2²⁰ on a GPU
seed            integer seed
source          ``"point"`` | ``"parallel"``
pads            ``"plane"`` (exact pad outline in the diode plane) | ``"mesh"``
                (pad meshes); see :mod:`qadasim.engines.raytrace.receiver_trace`
returns         :class:`DirectResult`
==============  ==========================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...geometry import rotation_matrix
from ...emission import led_intensities
from .backend import is_cuda
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .receiver_trace import trace_receiver
from .sampling import lattice_next, lattice_start, lattice_uv, mix32, rank1_lattice, shifts

__all__ = ["LOS", "los", "occlusion", "DirectResult", "trace_direct"]


@dataclass
class LOS:
    """Line-of-sight geometry per pose and LED (host, float64).

    ==========  ==========================================================
    R, t        (P, 3, 3) body→world rotations, (P, 3) aperture centres [m]
    v           (P, L, 3) unit direction receiver → LED, body frame [-]
    dist        (P, L) distance [m]
    I           (P, L) intensity towards the aperture centre [W/sr]
    led_body    (P, L, 3) LED position in the body frame [m]
    axis_body   (P, L, 3) LED pointing direction in the body frame [-]
    ==========  ==========================================================
    """

    R: np.ndarray
    t: np.ndarray
    v: np.ndarray
    dist: np.ndarray
    I: np.ndarray
    led_body: np.ndarray
    axis_body: np.ndarray


def los(scene, poses: np.ndarray) -> LOS:
    R = rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])
    t = poses[:, :3]
    I, dist, u = led_intensities(scene.leds, t)              # u: LED → receiver, world
    v = -np.einsum("pji,plj->pli", R, u)
    led_body = np.einsum("pji,plj->pli", R, scene.led_positions[None] - t[:, None])
    axis = np.array([l.pointing for l in scene.leds], float)
    axis_body = np.einsum("pji,lj->pli", R, axis)
    return LOS(R, t, v, dist, I, led_body, axis_body)


def occlusion(room, g: LOS, check: np.ndarray, eps: float = 1e-4) -> tuple[np.ndarray, int]:
    """(P, L) True where room geometry blocks the segment aperture centre → LED; rays cast.

    One ``ray_test`` per (pose, LED) with ``check`` set, from ε [m] off the aperture (which may lie
    on the floor) to ε before the LED (which may sit on the ceiling).
    """

    occ = np.zeros(check.shape, bool)
    if room is None or not check.any():
        return occ, 0
    p_idx, l_idx = np.nonzero(check)
    o = g.t[p_idx]
    wdir = g.led_body[p_idx, l_idx]  # body-frame vector; world vector is R · it
    wdir = np.einsum("nij,nj->ni", g.R[p_idx], wdir)
    d = np.linalg.norm(wdir, axis=1)
    u = wdir / d[:, None]
    o = o + eps * u
    ray = mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*u.T.astype(np.float32)))
    ray.maxt = mi.Float((d - 2 * eps).astype(np.float32))
    hit = np.asarray(room.ray_test(ray), bool)
    occ[p_idx, l_idx] = hit
    return occ, len(p_idx)


@dataclass
class DirectResult:
    """Direct power per pose, LED and quadrant.

    ==========  ==========================================================
    power_w     (P, L, 4) mean over replicas [W]
    stderr_w    (P, L, 4) standard error [W]
    replicas_w  (P, L, K, 4) each replica's estimate [W]
    rays        rays cast [-]
    samples     lattice points per (pose, LED, face) actually used [-]
    ==========  ==========================================================
    """

    power_w: np.ndarray
    stderr_w: np.ndarray
    replicas_w: np.ndarray
    rays: int
    samples: int


@dataclass
class _Groups:
    """The (pose, LED, face) groups of a call: a lit (pose, LED) × an entry face the light can
    cross, with their parameters on the device (SoA: component k of group i at k·G + i).

    ==========  ==========================================================
    G, C        groups, and distinct (pose, LED) pairs among them [-]
    uniq        (C,) flat p·L + l of each pair; ``pair`` (G,) its index per group
    data        name → mi.Float SoA of o, e1, e2, n, dir, axis (body frame)
    w0, led     per group: weight per point [W or m²], LED index
    gid         (G,) host id (p·L + l)·8 + face (≤ 8 faces): seeds the shifts
    key         mi.UInt32 of ``gid``: seeds a reflective hood's bounces
    lift        per group: the face's ``lift_mm`` [mm]; ``lifted``: any > 0
    ==========  ==========================================================
    """

    G: int
    C: int
    uniq: np.ndarray
    pair: np.ndarray
    data: dict
    w0: object
    led: object
    gid: np.ndarray
    key: object
    lift: object
    lifted: bool

    def vec(self, name: str, idx):
        a = self.data[name]
        return mi.Vector3f(dr.gather(mi.Float, a, idx), dr.gather(mi.Float, a, idx + self.G),
                           dr.gather(mi.Float, a, idx + 2 * self.G))


def _groups(faces, g: LOS, lit: np.ndarray, M: int, source: str) -> _Groups | None:
    """The groups of the lit (pose, LED) pairs (None: none), M lattice points each."""
    L = lit.shape[1]
    nf = np.array([f.normal for f in faces])
    p_i, l_i = np.nonzero(lit)
    cos_f = np.einsum("nk,fk->nf", g.v[p_i, l_i], nf)                   # (n, F)
    gi, fi = np.nonzero(cos_f > 1e-9)
    if len(gi) == 0:
        return None
    pl = (p_i * L + l_i)[gi]                                             # compact pair → flat (p, l)
    uniq, pair = np.unique(pl, return_inverse=True)
    f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
    origin = np.array([f.origin for f in faces])[fi]
    e1 = np.array([f.e1 for f in faces])[fi]
    e2 = np.array([f.e2 for f in faces])[fi]
    area_m2 = np.array([f.area_mm2 for f in faces])[fi] * 1e-6
    pp, ll = p_i[gi], l_i[gi]
    if source == "parallel":
        w0 = g.I[pp, ll] / g.dist[pp, ll] ** 2 * area_m2 * cos_f[gi, fi] / M
        dirs = -g.v[pp, ll]
    else:
        w0 = area_m2 / M
        dirs = g.led_body[pp, ll] * 1e3                                  # LED position [mm]
    data = {k: f32(a.T.ravel()) for k, a in (("o", origin), ("e1", e1), ("e2", e2), ("n", nf[fi]),
                                                ("dir", dirs), ("axis", g.axis_body[pp, ll]))}
    gid = (pp * L + ll) * 8 + fi                           # stable per (pose, LED, face): ≤ 8 faces
    lift = np.array([f.lift_mm for f in faces])[fi]
    return _Groups(len(gi), len(uniq), uniq, pair, data, f32(w0), mi.UInt32(np.ascontiguousarray(ll, np.uint32)),
                   gid, mi.UInt32(np.ascontiguousarray(gid, np.uint32)), f32(lift), bool(np.any(lift > 0)))


def trace_direct(rs, scene, g: LOS, lit: np.ndarray, *, samples: int = 98304, replicas: int = 4,
                 seed: int = 0, source: str = "point", lanes_target: int | None = None,
                 pads: str = "plane", step: Callable[[], None] | None = None) -> DirectResult:
    """Trace direct light for the (pose, LED) pairs where ``lit`` (P, L) is True."""

    if source not in ("point", "parallel"):
        raise ValueError(f"source: {source!r}; choose 'point' or 'parallel'")
    K = max(int(replicas), 2)
    M, gen = rank1_lattice(int(np.ceil(samples / K)))
    P, L = lit.shape
    out = np.zeros((P, L, K, 4))
    grp = _groups(rs.assembly.entry, g, lit, M, source)
    if grp is None:
        for _ in range(K):
            step and step()
        return DirectResult(out.sum(2) / K, np.zeros((P, L, 4)), out, 0, M * K)
    table = mi.Float(np.ascontiguousarray(intensity_table(scene.leds).ravel(), np.float32))
    # each lane sums the lattice points i = s, s + S, s + 2S, … of its group in registers: no
    # atomics (a fixed seed reproduces bit for bit) and no per-sample memory traffic
    if lanes_target is None:
        lanes_target = 1 << 20 if is_cuda() else 1 << 15
    Sl = int(min(M, max(1, -(-lanes_target // grp.G))))
    rays = 0
    for r in range(K):
        sh = shifts(seed, r, P * L * 8)[grp.gid]
        salt = dr.opaque(mi.UInt32, (int(seed) * 0x9E3779B1 + int(r) * 0x85EBCA77 + 0x2C1B3C6D) & 0xFFFFFFFF)
        per_group, n = _launch(rs, table, grp, sh, salt, M, gen, Sl, source, pads)
        a = np.zeros((grp.C, 4))
        np.add.at(a, grp.pair, per_group)
        flat = out.reshape(P * L, K, 4)
        flat[grp.uniq, r] = a
        rays += n
        if step:
            step()
    mean = out.mean(axis=2)
    se = out.std(axis=2, ddof=1) / np.sqrt(K)
    return DirectResult(mean, se, out, rays, M * K)


def _launch(rs, table, grp: _Groups, sh: np.ndarray, salt, M: int, gen: int, Sl: int, source: str, pads: str):
    """One replica: lattice (M, gen) shifted by ``sh`` (G, 2), Sl lanes per group; (G, 4) power
    per group [W] and the rays cast."""
    G = grp.G
    f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
    Mo, Go = dr.opaque(mi.UInt32, M), dr.opaque(mi.UInt32, gen)
    So = dr.opaque(mi.UInt32, Sl)
    dj = dr.opaque(mi.UInt32, (Sl * gen) % M)                 # lattice index step of the second coordinate
    inv_M = dr.opaque(mi.Float, 1.0 / M)
    g_su, g_sv = f32(sh[:, 0]), f32(sh[:, 1])
    idx = dr.arange(mi.UInt32, G * Sl)
    gi = idx // So
    i0 = idx - gi * So
    su, sv = dr.gather(mi.Float, g_su, gi), dr.gather(mi.Float, g_sv, gi)
    k_grp = mix32(dr.gather(mi.UInt32, grp.key, gi), salt)
    o_f, e1_f, e2_f = grp.vec("o", gi), grp.vec("e1", gi), grp.vec("e2", gi)
    w0 = dr.gather(mi.Float, grp.w0, gi)
    dir_g = grp.vec("dir", gi)
    lifted = grp.lifted
    if source == "point" or lifted:
        n_f = grp.vec("n", gi)
    if source == "point":
        axis_f = grp.vec("axis", gi)
        led_g = dr.gather(mi.UInt32, grp.led, gi)
    if lifted:
        lift_g = dr.gather(mi.Float, grp.lift, gi)

    def body(i, j, a0, a1, a2, a3, cnt):
        u, v = lattice_uv(i, j, inv_M, su, sv)
        y = mi.Point3f(o_f + u * e1_f + v * e2_f)
        if source == "parallel":
            d, w = dir_g, w0
        else:
            dv = y - dir_g                                           # LED → point [mm]
            rr = dr.norm(dv)
            d = dv / rr
            cos_t = dr.maximum(-dr.dot(d, n_f), 0.0)
            I = lookup(table, TABLE_NODES, led_g, angle_between(d, axis_f))
            w = w0 * I * cos_t / dr.square(rr * 1e-3)
        back = 1e-4 + lift_g / dr.maximum(-dr.dot(d, n_f), 1e-6) if lifted else 1e-4   # just outside
        quad, wt, _, _, _, c = trace_receiver(rs, y - back * d, d, mi.Bool(True), pads=pads, key=mix32(k_grp, i))
        val = w * wt
        a0 += dr.select(quad == 0, val, 0.0)
        a1 += dr.select(quad == 1, val, 0.0)
        a2 += dr.select(quad == 2, val, 0.0)
        a3 += dr.select(quad == 3, val, 0.0)
        return i + So, lattice_next(j, dj, Mo), a0, a1, a2, a3, cnt + c

    z = dr.zeros(mi.Float, G * Sl)
    _, _, a0, a1, a2, a3, cnt = dr.while_loop((mi.UInt32(i0), lattice_start(i0, Mo, Go), z, mi.Float(z),
                                               mi.Float(z), mi.Float(z), dr.zeros(mi.UInt32, G * Sl)),
                                              lambda i, *_: i < Mo, body, label="qadasim_direct")
    n_rays = dr.sum(mi.UInt64(cnt))
    dr.eval(a0, a1, a2, a3, n_rays)
    per_lane = np.stack([np.asarray(x, float) for x in (a0, a1, a2, a3)], axis=1)
    return per_lane.reshape(G, Sl, 4).sum(axis=1), int(n_rays[0])                  # fixed order
