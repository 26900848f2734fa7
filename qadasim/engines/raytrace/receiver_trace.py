"""Rays through the receiver assembly: plate, housing, window refraction with Fresnel, pads.

Rays are given in the body frame [mm], already inside an entry face and heading into the
assembly. Each ray is followed until it hits a pad (recorded), an opaque part (absorbed), or
leaves (escaped):

* plate, housing: perfectly absorbing (the analytic model's assumption);
* window faces: Snell refraction; the Fresnel power transmittances of the s and p components
  are carried separately and averaged only at the pad (as the analytic slab model does, which
  multiplies per polarisation over both interfaces); total internal reflection reflects;
  multiple internal reflections are not followed (≈ R² ≈ 0.2 %, as in the analytic model);
* pads: a ray inside the glass also crosses the window's bottom interface there (that face is
  not meshed because it coincides with the diode), so its Fresnel transmittance is applied at
  the pad; only rays arriving from above count (the pads face +z);
* a reflective hood's inner walls (ROLE_HOOD): Lambertian reflection — a cosine-weighted new
  direction about the wall's normal (towards the ray's side), the weight multiplied by the
  reflectance ρ (unbiased; the orders beyond ``max_events`` interactions, weight ≤ ρ^max_events,
  are dropped). Its random numbers come from ``key`` (one UInt32 per ray: callers hash their
  seed, replica and sample index into it, so replicas are independent) and the event count.

Two ways to find the pad (``pads``):

* ``"plane"`` (default): rays are traced against the occluders only (plate, housing, window) up
  to the diode plane, where they land on the exact pad outline (disc of radius R minus the gap
  strips |x|, |y| < g/2, in the diode frame). The diode is a plane and its pads are regions of
  it, as a camera's pixels are regions of its film: classifying the landing point is exact, and
  the queries skip the 2000-triangle pad meshes (measured in ``benchmarks/bench_raytrace.py --only
  direct``);
* ``"mesh"``: rays hit the pad meshes (256-segment arcs, area-exact to 2·10⁻⁸). The two agree
  to the mesh's arc sagitta (``test_pads_in_the_diode_plane_match_the_pad_meshes``).

Stages (methods of one ``_Assembly``, the assembly's constants; one loop iteration is one event):

==============  ==========================================================================
straight        straight lines only (no window, no reflective hood): one any-hit query
hit             the next event: closest occluder, or the landing on the diode plane
pad_of          the pad under a point of the diode plane (exact outline)
record          a pad hit: quadrant, Fresnel-weighted weight, end point
refract         a window face: Snell refraction or total internal reflection
reflect         a reflective hood's wall: Lambertian reflection, weight × ρ
==============  ==========================================================================

``trace_receiver``:

==============  ==========================================================
rs              :class:`~qadasim.engines.raytrace.scenes.ReceiverScene`
o, d            ray origins [mm] and unit directions (body frame)
active          lanes to trace
max_events      bound on interactions per ray [-] (window: 2–4 needed); default 8, 32 with a
                reflective hood
pads            ``"plane"`` (exact outline in the diode plane) or ``"mesh"``
key             UInt32 per ray seeding the hood's reflections (default: the lane index)
returns         quadrant (UInt32: 0..3, 4 = none), weight [-] (Fresnel
                throughput, 0 if none), end point [mm], end direction,
                escaped (Bool), rays cast (UInt32)
==============  ==========================================================
"""
from __future__ import annotations

import math

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from .receiver_mesh import ROLE_HOOD, ROLE_PAD, ROLE_WINDOW

__all__ = ["trace_receiver", "NO_QUADRANT"]

NO_QUADRANT = 4


def _fresnel(cos_i, n1, n2):
    """s and p power reflectances and cos θ_t for incidence cosine cos_i (> 0) from n1 into n2."""

    eta = n1 / n2
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    tir = sin2_t >= 1.0
    cos_t = dr.sqrt(dr.maximum(1.0 - sin2_t, 0.0))
    rs = dr.square((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t))
    rp = dr.square((n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t))
    rs = dr.select(tir, 1.0, rs)
    rp = dr.select(tir, 1.0, rp)
    return rs, rp, cos_t, tir


class _Assembly:
    """The assembly's constants for the tracer and its stages per event (module docstring)."""

    def __init__(self, rs, pads: str):
        asm = rs.assembly
        self.rho_hood = float(getattr(asm, "hood_reflectance", 0.0))
        self.has_hood = self.rho_hood > 0
        self.plane = pads == "plane"
        self.scene, self.roles = (rs.occluders, rs.occ_roles) if self.plane else (rs.scene, rs.roles)
        self.R_d, self.g_d, rot_d, self.off_d = asm.diode
        self.z_d = float(asm.diode_z)
        self.c_rot, self.s_rot = math.cos(rot_d), math.sin(rot_d)
        self.n_glass = float(asm.window_n) if asm.window_n is not None else 1.0
        self.fresnel = bool(asm.fresnel) and asm.window_n is not None
        self.has_window = asm.window_n is not None

    def pad_of(self, p):
        """Pad under the point p of the diode plane: (on a pad, quadrant index)."""
        c_rot, s_rot, R_d, g_d = self.c_rot, self.s_rot, self.R_d, self.g_d
        bx, by = p.x + self.off_d[0], p.y + self.off_d[1]   # body → diode frame: Rot(−rotation)·(p + offset)
        x = c_rot * bx + s_rot * by
        y = -s_rot * bx + c_rot * by
        on = (x * x + y * y <= R_d * R_d) & (dr.abs(x) >= 0.5 * g_d) & (dr.abs(y) >= 0.5 * g_d)
        q = dr.select(x > 0, dr.select(y > 0, mi.UInt32(0), mi.UInt32(3)),
                      dr.select(y > 0, mi.UInt32(1), mi.UInt32(2)))
        return on, q

    def straight(self, o, d, active):
        """Straight lines only (no window, no reflective hood, pads in the plane): any occluder
        before the diode plane blocks the ray, so one any-hit query decides it (no closest hit, no
        loop); the tracer's outputs."""
        o, d, active = mi.Point3f(o), mi.Vector3f(d), mi.Bool(active)
        down = d.z < 0
        t_d = dr.select(down, dr.maximum((self.z_d - o.z) / d.z, 0.0), dr.largest(mi.Float))
        ray = mi.Ray3f(o, d)
        ray.maxt = t_d
        free = active & ~self.scene.ray_test(ray, active)
        p = dr.select(free & down, ray(t_d), o)
        on, q = self.pad_of(p)
        hit = free & down & on
        return (dr.select(hit, q, NO_QUADRANT), dr.select(hit, 1.0, 0.0), p, d, free & ~down,
                dr.select(active, mi.UInt32(1), mi.UInt32(0)))

    def hit(self, o, d, escaped, count, active):
        """The next event: (ray, preliminary hit, valid, role, point, escaped); ``count`` + 1 on
        the active lanes. In the plane mode a ray that reaches the diode plane lands on its pad."""
        ray = mi.Ray3f(o, d)
        if self.plane:                              # stop at the diode plane; land on the exact pads
            t_d = dr.select(d.z < 0, (self.z_d - o.z) / d.z, dr.inf)
            ray.maxt = dr.select(d.z < 0, dr.maximum(t_d, 0.0), dr.largest(mi.Float))
        pi = self.scene.ray_intersect_preliminary(ray, coherent=False, active=active)
        count[active] += 1
        valid = active & pi.is_valid()
        role = dr.gather(mi.UInt32, self.roles, dr.reinterpret_array(mi.UInt32, pi.shape), valid)
        if self.plane:
            land = active & ~valid & (d.z < 0)
            p = ray(dr.select(land, t_d, pi.t))
            on, q_of = self.pad_of(p)
            on &= land
            role = dr.select(on, q_of + ROLE_PAD, role)
            valid |= on
            escaped |= active & ~valid & ~land
        else:
            escaped |= active & ~valid
            p = ray(pi.t)
        return ray, pi, valid, role, p, escaped

    def record(self, d, valid, role, p, in_glass, ws, wp, quad, weight, o) -> None:
        """A pad hit: its quadrant, the weight (with the window's bottom interface if the ray is in
        the glass) and the end point, into ``quad``, ``weight``, ``o``."""
        pad = valid & (role >= ROLE_PAD) & (role < ROLE_PAD + 4) & (d.z < 0)
        if self.has_window:
            rs_b, rp_b, _, tir_b = _fresnel(dr.abs(d.z), self.n_glass, 1.0)
            if self.fresnel:
                ts = dr.select(in_glass, 1.0 - rs_b, 1.0)
                tp = dr.select(in_glass, 1.0 - rp_b, 1.0)
            else:
                ts = tp = dr.select(in_glass & tir_b, 0.0, 1.0)
        else:
            ts = tp = mi.Float(1.0)
        quad[pad] = role - ROLE_PAD
        weight[pad] = 0.5 * (ws * ts + wp * tp)
        o[pad] = p

    def refract(self, ray, pi, valid, role, o, d, ws, wp, in_glass):
        """A window face: refract (or reflect on TIR) with the s and p Fresnel factors, in place;
        the lanes that go on."""
        win = valid & (role == ROLE_WINDOW)
        si = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal, win)
        n = si.n
        c = -dr.dot(d, n)
        entering = c > 0
        nf = dr.select(entering, n, -n)
        c = dr.abs(c)
        n1 = dr.select(entering, 1.0, self.n_glass)
        n2 = dr.select(entering, self.n_glass, 1.0)
        r_s, r_p, cos_t, tir = _fresnel(c, n1, n2)
        eta = n1 / n2
        d_t = eta * d + (eta * c - cos_t) * nf
        d_r = d + 2.0 * c * nf
        d_new = dr.normalize(dr.select(tir, d_r, d_t))
        if self.fresnel:
            ws[win & ~tir] = ws * (1.0 - r_s)
            wp[win & ~tir] = wp * (1.0 - r_p)
        in_glass[win & ~tir] = entering
        o[win] = si.spawn_ray(d_new).o
        d[win] = d_new
        return win

    def reflect(self, ray, pi, valid, role, o, d, ws, wp, key, count, rho):
        """A reflective hood's wall: Lambertian reflection (random numbers from ``key`` and the
        event count), weight × ρ, in place; the lanes that go on."""
        hood = valid & (role == ROLE_HOOD)
        si_h = pi.compute_surface_interaction(ray, mi.RayFlags.Minimal, hood)
        n_h = dr.select(dr.dot(d, si_h.n) < 0, si_h.n, -si_h.n)
        a, b = mi.sample_tea_32(key, count, 6)
        u = mi.Point2f(mi.Float(a >> 8) * (2.0**-24), mi.Float(b >> 8) * (2.0**-24))
        d_h = mi.Frame3f(n_h).to_world(mi.warp.square_to_cosine_hemisphere(u))
        ws[hood] = ws * rho
        wp[hood] = wp * rho
        o[hood] = si_h.spawn_ray(d_h).o
        d[hood] = d_h
        return hood


def trace_receiver(rs, o, d, active, max_events: int | None = None, pads: str = "plane", key=None):
    if pads not in ("plane", "mesh"):
        raise ValueError(f"pads: {pads!r}; choose 'plane' or 'mesh'")
    asm = _Assembly(rs, pads)
    if max_events is None:
        max_events = 32 if asm.has_hood else 8
    if asm.plane and not asm.has_window and not asm.has_hood:
        return asm.straight(o, d, active)

    n = dr.width(active)
    ws, wp = dr.full(mi.Float, 1.0, n), dr.full(mi.Float, 1.0, n)
    in_glass = dr.full(mi.Bool, False, n)
    quad = dr.full(mi.UInt32, NO_QUADRANT, n)
    weight = dr.zeros(mi.Float, n)
    escaped = dr.full(mi.Bool, False, n)
    count = dr.zeros(mi.UInt32, n)
    o, d, active = mi.Point3f(o), mi.Vector3f(d), mi.Bool(active)
    if asm.has_hood:
        key = dr.arange(mi.UInt32, n) if key is None else mi.UInt32(key)
        rho_o = dr.opaque(mi.Float, asm.rho_hood)
    max_events = dr.opaque(mi.UInt32, int(max_events))

    def cond(o, d, ws, wp, in_glass, quad, weight, escaped, count, active):
        return active & (count < max_events)

    def body(o, d, ws, wp, in_glass, quad, weight, escaped, count, active):
        ray, pi, valid, role, p, escaped = asm.hit(o, d, escaped, count, active)
        asm.record(d, valid, role, p, in_glass, ws, wp, quad, weight, o)
        keep = asm.refract(ray, pi, valid, role, o, d, ws, wp, in_glass) if asm.has_window else mi.Bool(False)
        if asm.has_hood:
            keep = keep | asm.reflect(ray, pi, valid, role, o, d, ws, wp, key, count, rho_o)
        active &= keep
        return o, d, ws, wp, in_glass, quad, weight, escaped, count, active

    o, d, ws, wp, in_glass, quad, weight, escaped, count, active = dr.while_loop(
        (o, d, ws, wp, in_glass, quad, weight, escaped, count, active), cond, body,
        labels=("o", "d", "ws", "wp", "in_glass", "quad", "weight", "escaped", "count", "active"),
        label="qadasim_receiver")
    return quad, weight, o, d, escaped, count
