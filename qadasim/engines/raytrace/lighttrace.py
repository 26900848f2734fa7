"""First bounce by light tracing: photons from each LED, connected to every receiver pose.

Gathering the first bounce from the receiver (a direction ω, then next-event estimation at the
wall point it hits) is noisy where a small, bright patch of wall sits near the receiver's field
of view — the wall just below an LED seen at grazing angle from a receiver close to that wall:
such a patch covers a sliver of the hemisphere that few directions hit. Light tracing samples the
same integral from the other end. Photons leave LED l with density ∝ I_l (so they land with
density ∝ the LED's irradiance E_l(x) on the room), and each photon x is connected to every
receiver r through the receiver's angular response A_j (:mod:`qadasim.engines.raytrace.angular`):

    P_jl1 = ∫_room (ρ(x)/π) E_l(x) · cos θ_x · A_j(ω_b) ω_b,z / |r − x|² · V(x, r) dA_x ,

ω_b the direction receiver → x in the body frame (ω_b,z = cos θ at the entry face) and θ_x the
angle at x. The photon weight is Φ-normalised: w = I(φ)/pdf_Ω(φ) for the sampled emission
angle, so the mean weight is the LED's optical power exactly, whatever the pattern. Photons are
shared by all poses of a call (one room ray per photon; a shadow ray per photon and pose only in
a non-convex room). Emission angles come from a randomly shifted 2-D rank-1 lattice per LED and
replica (inverse CDF of I(φ) sin φ, uniform azimuth), so the K replicas are independent and
their spread is the standard error.

Each lane (pose, LED, sub-lane) sums its photons in registers and writes its own slice of the
delay histogram, so no two lanes add to the same memory: a fixed seed reproduces bit for bit.
The room sees the receiver as a point at its entry face (as for gathering, error ~ aperture /
room ≈ 10⁻³); uniform diffuse rooms only (the ρ table of :func:`scenes.diffuse_table`).

==============  ==========================================================
room            room ``mi.Scene`` (world, m)
scene           qadasim Scene (LEDs)
diffuse         :func:`~qadasim.engines.raytrace.scenes.diffuse_table` (required)
photons         photons per LED and replica [-]
seed, replica   randomisation (integers)
returns         :class:`Photons` (device arrays) and rays cast
==============  ==========================================================
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ..limits import LIGHT_LANES, SPEED_OF_LIGHT
from ...emission import intensity
from .angular import lookup_table
from .leds import TABLE_NODES
from .sampling import rank1_lattice, shifts

__all__ = ["Photons", "emit_photons", "connect", "emission_sampler", "sample_emission", "pdf_table", "emission_pdf"]



@dataclass
class Photons:
    """First-bounce photons, N per LED, flat (l·N + i); device arrays (mi.Float, 3 per vector).

    ==========  ==========================================================
    x, n        hit point [m] and normal on the lit side [-], SoA (3·L·N)
    w           weight (ρ/π)·I/pdf / N [W/sr] (0: lost, absorbed, back side)
    pa          photon density at x per unit area [1/m²] (for MIS)
    length      LED → x distance [m]
    N           photons per LED [-]
    ==========  ==========================================================
    """

    x: object
    n: object
    w: object
    pa: object
    length: object
    N: int


def emission_sampler(led, nodes: int = TABLE_NODES):
    """(φ nodes [rad], bin CDF, bin mass) of I(φ) sin φ over [0, π] (trapezoid masses per bin)."""
    phi = np.linspace(0.0, np.pi, nodes)
    f = intensity(led, np.cos(phi)) * np.sin(phi)
    mass = 0.5 * (f[1:] + f[:-1]) * (phi[1] - phi[0])
    cdf = np.concatenate([[0.0], np.cumsum(mass)])
    return phi, cdf, mass


def pdf_table(leds, nodes: int = TABLE_NODES) -> np.ndarray:
    """(L, nodes − 1) density of the sampled φ per bin [1/rad]: pdf_Ω(φ) = value / (2π sin φ)."""
    out = []
    for led in leds:
        phi, cdf, mass = emission_sampler(led, nodes)
        out.append(mass / max(cdf[-1], 1e-300) / (phi[1] - phi[0]))
    return np.stack(out)


def emission_pdf(table, nodes: int, led, phi):
    """pdf_Ω [1/sr] of the photon sampler of LED index ``led`` (UInt32) at angle ``phi`` [rad] (kernel)."""

    x = dr.clip(phi, 0.0, dr.pi) * ((nodes - 1) / dr.pi)
    k = mi.UInt32(dr.minimum(dr.floor(x), nodes - 2))
    return dr.gather(mi.Float, table, led * (nodes - 1) + k) / (2 * dr.pi * dr.maximum(dr.sin(phi), 1e-12))


def sample_emission(led, u: np.ndarray, v: np.ndarray):
    """World directions, weights I(φ)/pdf_Ω(φ) [W] and pdf_Ω [1/sr] for lattice points (u, v)."""
    phi_n, cdf, mass = emission_sampler(led)
    tot = cdf[-1]
    if tot <= 0:
        return np.zeros((len(u), 3)), np.zeros(len(u)), np.zeros(len(u))
    t = u * tot
    k = np.clip(np.searchsorted(cdf, t, side="right") - 1, 0, len(mass) - 1)
    while np.any(mass[k] <= 0):                       # never land in an empty bin
        k = np.where(mass[k] <= 0, np.minimum(k + 1, len(mass) - 1), k)
    dphi = phi_n[1] - phi_n[0]
    phi = phi_n[k] + np.clip((t - cdf[k]) / mass[k], 0.0, 1.0) * dphi
    pdf_omega = (mass[k] / tot) / dphi / (2 * np.pi * np.maximum(np.sin(phi), 1e-300))
    w = np.interp(phi, phi_n, intensity(led, np.cos(phi_n))) / pdf_omega
    az = 2 * np.pi * v
    a = np.asarray(led.pointing, float)
    a = a / np.linalg.norm(a)
    b = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    s = np.sin(phi)
    d = np.cos(phi)[:, None] * a + (s * np.cos(az))[:, None] * b + (s * np.sin(az))[:, None] * c
    return d, w, pdf_omega


def emit_photons(room, scene, diffuse, *, photons: int = 8192, seed: int = 0, replica: int = 0):
    """Trace N photons per LED to their first room surface; returns (:class:`Photons`, rays)."""

    if diffuse is None:
        raise ValueError("light tracing needs a room of uniform diffuse surfaces")
    L = len(scene.leds)
    N, g = rank1_lattice(int(photons))
    i = np.arange(N)
    sh = shifts(seed ^ 0x1D7, replica, L)
    dirs, ws, pdfs, orig = [], [], [], []
    for l, led in enumerate(scene.leds):
        u = (i / N + sh[l, 0]) % 1.0
        v = ((i * g) % N / N + sh[l, 1]) % 1.0
        d, w, pdf = sample_emission(led, u, v)
        dirs.append(d)
        ws.append(w)
        pdfs.append(pdf)
        orig.append(np.broadcast_to(scene.led_positions[l], d.shape))
    d = np.concatenate(dirs)
    w = np.concatenate(ws)
    pdf = np.concatenate(pdfs)
    o = np.concatenate(orig) + 1e-4 * d                   # the LED may sit on the ceiling
    f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
    ray = mi.Ray3f(mi.Point3f(*[f32(c) for c in o.T]), mi.Vector3f(*[f32(c) for c in d.T]))
    active = mi.Bool(np.ascontiguousarray(w > 0))
    si = room.ray_intersect(ray, mi.RayFlags.Minimal, False, active)
    sid = dr.reinterpret_array(mi.UInt32, si.shape)
    valid = active & si.is_valid()
    rho = dr.gather(mi.Float, diffuse[0], sid, valid)
    two = dr.gather(mi.Bool, diffuse[1], sid, valid)
    facing = dr.dot(si.n, ray.d) < 0
    nrm = dr.select(facing, si.n, -si.n)                  # the lit side
    rho = dr.select(valid & (facing | two), rho, 0.0)
    W = f32(w) * rho * dr.inv_pi / N
    length = dr.select(valid, si.t + 1e-4, 0.0)
    # a photon that leaves an open room hits nothing: weight 0 at a finite point (its si.p is inf,
    # and 0 · inf in the connection would make every pose's power NaN)
    pa = dr.select(valid, f32(pdf) * dr.abs(dr.dot(nrm, ray.d)) / dr.square(length), 0.0)  # solid angle → area at x
    p = dr.select(valid, si.p, mi.Point3f(0.0))
    nrm = dr.select(valid, nrm, mi.Vector3f(0.0, 0.0, 1.0))
    x = dr.concat([p.x, p.y, p.z])
    nn = dr.concat([nrm.x, nrm.y, nrm.z])
    dr.eval(x, nn, W, pa, length)
    return Photons(x, nn, W, pa, length, N), int(np.count_nonzero(w > 0))


def connect(ph: Photons, tab, R: np.ndarray, t_rx: np.ndarray, n_leds: int, *, n_gather: int = 0, room=None,
            cir_bin_s: float = 1e-9, bins: int = 64, lanes_target: int = LIGHT_LANES):
    """Connect photons to every pose: (P, L, Q) power [W], (P, L, Q, T) delay histogram, rays.

    ==========  ==========================================================
    ph          :class:`Photons` (N per LED)
    tab         :class:`~qadasim.engines.raytrace.angular.AngularTable` (Q = 4) or
                :class:`~qadasim.engines.raytrace.angular.PhotodiodeResponse` (Q = 1)
    R, t_rx     (P, 3, 3) body→world rotations, (P, 3) receiver points [m]
    n_gather    gathering directions per pose that sample the same bounce
                (cosine-weighted): balance-heuristic MIS weights; 0 = light
                tracing alone
    room        ``mi.Scene`` for shadow rays (non-convex rooms), or None
    cir_bin_s   delay-bin width [s]; ``bins`` bins (the last one collects the tail)
    ==========  ==========================================================
    """

    P, L, N, T = R.shape[0], int(n_leds), ph.N, int(bins)
    Q = getattr(tab, "quadrants", 4)
    S = int(max(1, min(N, -(-lanes_target // (P * L)))))  # sub-lanes per (pose, LED)
    So, No = dr.opaque(mi.UInt32, S), dr.opaque(mi.UInt32, N)
    nA = dr.opaque(mi.UInt32, L * N)
    inv_c_bin = dr.opaque(mi.Float, 1.0 / (SPEED_OF_LIGHT * cir_bin_s))
    last = dr.opaque(mi.Float, T - 1)
    No_f, Ng_f = dr.opaque(mi.Float, N), dr.opaque(mi.Float, max(int(n_gather), 0))
    lane, s0, l, Rm, r_w = _lanes(R, t_rx, L, S)
    cir = dr.zeros(mi.Float, P * L * S * Q * T)
    cbase = lane * (Q * T)

    def body(i, cnt, *acc):
        k = l * No + i
        x = mi.Point3f(dr.gather(mi.Float, ph.x, k), dr.gather(mi.Float, ph.x, k + nA),
                       dr.gather(mi.Float, ph.x, k + 2 * nA))
        n = mi.Vector3f(dr.gather(mi.Float, ph.n, k), dr.gather(mi.Float, ph.n, k + nA),
                        dr.gather(mi.Float, ph.n, k + 2 * nA))
        w = dr.gather(mi.Float, ph.w, k)
        to = r_w - x                                        # photon → receiver, world
        d2 = dr.squared_norm(to)
        dist = dr.sqrt(d2)
        u = to / dist
        cos_x = dr.dot(n, u)
        ow = -u                                             # receiver → photon, world
        ob = mi.Vector3f(Rm[0] * ow.x + Rm[3] * ow.y + Rm[6] * ow.z,   # Rᵀ ω: body frame
                         Rm[1] * ow.x + Rm[4] * ow.y + Rm[7] * ow.z,
                         Rm[2] * ow.x + Rm[5] * ow.y + Rm[8] * ow.z)
        ok = (w > 0) & (cos_x > 0) & (ob.z > 0)
        if room is not None:
            ray = mi.Ray3f(x + 1e-4 * u, u)
            ray.maxt = dist - 2e-4
            ok &= ~room.ray_test(ray, ok)
            cnt += mi.UInt32(ok)
        c = dr.select(ok, w * cos_x * ob.z / d2 * 1e-6, 0.0)   # A in mm² → m²
        if n_gather:                                        # balance heuristic against gathering
            p_lt = No_f * dr.gather(mi.Float, ph.pa, k)
            # the weight only where the photon counts: elsewhere it may be 0/0
            c = dr.select(ok, c * p_lt / (p_lt + Ng_f * dr.inv_pi * ob.z * cos_x / d2), 0.0)
        A = lookup_table(tab, ob, ok)
        tb = mi.UInt32(dr.minimum((dr.gather(mi.Float, ph.length, k) + dist) * inv_c_bin, last))
        vals = [c * A[j] for j in range(Q)]
        for j in range(Q):
            dr.scatter_reduce(dr.ReduceOp.Add, cir, vals[j], cbase + j * T + tb, ok & (vals[j] > 0))
        return (i + So, cnt, *[a + v for a, v in zip(acc, vals)])

    z = dr.zeros(mi.Float, P * L * S)
    _, cnt, *acc = dr.while_loop((mi.UInt32(s0), dr.zeros(mi.UInt32, P * L * S), *[mi.Float(z) for _ in range(Q)]),
                                 lambda i, *_: i < No, body, label="qadasim_lighttrace")
    n_rays = dr.sum(mi.UInt64(cnt))
    dr.eval(acc, cir, n_rays)
    power = np.stack([np.asarray(a, float) for a in acc], axis=-1).reshape(P, L, S, Q).sum(2)
    hist = np.asarray(cir, float).reshape(P, L, S, Q, T).sum(2)
    return power, hist, int(n_rays[0])


def _lanes(R: np.ndarray, t_rx: np.ndarray, L: int, S: int):
    """Lanes (pose, LED, sub-lane): lane index, first photon, LED, the pose's rotation (9 Floats)
    and receiver point (world) [m]."""
    P = R.shape[0]
    f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))
    Rf = f32(R.reshape(P, 9).T.ravel())
    tf = f32(t_rx.T.ravel())
    So = dr.opaque(mi.UInt32, S)
    lane = dr.arange(mi.UInt32, P * L * S)
    pl = lane // So
    s0 = lane - pl * So
    p = pl // dr.opaque(mi.UInt32, L)
    l = pl - p * dr.opaque(mi.UInt32, L)
    Rm = [dr.gather(mi.Float, Rf, p + k * P) for k in range(9)]
    r_w = mi.Point3f(*[dr.gather(mi.Float, tf, p + k * P) for k in range(3)])
    return lane, s0, l, Rm, r_w
