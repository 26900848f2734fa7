"""Irradiance on the diode plane for one pose: the spot images, as a 2-D histogram (data only).

Rays are traced exactly as for direct light (:mod:`qadasim.engines.raytrace.direct`, point source, lattice
points of the opening, window refraction, housing), but instead of summing per pad, each ray's
landing point on the diode plane z = −h is binned: rays that hit a pad land at the hit; rays that
pass through the gap or beside the disc are continued to the plane. Absorbed rays do not land.

==============  ==========================================================
scene           qadasim Scene (QADA receiver)
pose            (6,) pose [m, rad]
resolution      pixels per side [-]
half_width_mm   half side of the mapped square, centred on the diode [mm]
samples         rays per LED [-]
returns         :class:`IrradianceMap`
==============  ==========================================================
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...geometry import as_poses
from .backend import configure
from .direct import los, occlusion
from .leds import TABLE_NODES, angle_between, intensity_table, lookup
from .receiver_mesh import build_receiver
from .receiver_trace import NO_QUADRANT, trace_receiver
from .sampling import lattice_point, rank1_lattice, shifts
from .scenes import receiver_scene, room_scene

__all__ = ["IrradianceMap", "irradiance_map"]


@dataclass
class IrradianceMap:
    """Diode-plane irradiance, body frame (x right, y up), pixel (row, col) = (y, x).

    ==============  ==========================================================
    image_w_m2      (L, n, n) irradiance per LED [W/m²]
    extent_mm       (x0, x1, y0, y1) of the image [mm]
    led_ids         LED ids
    power_w         (L, 4) power on each pad from the same rays [W]
    diode_center    (2,) diode centre in body xy [mm]
    diode_radius    [mm]; gap [mm]; rotation [rad] of the quadrant axes
    ==============  ==========================================================
    """

    image_w_m2: np.ndarray
    extent_mm: tuple[float, float, float, float]
    led_ids: list[str]
    power_w: np.ndarray
    diode_center: np.ndarray
    diode_radius: float
    gap: float
    rotation: float


def irradiance_map(scene, pose, resolution: int = 256, half_width_mm: float | None = None,
                   samples: int = 1 << 18) -> IrradianceMap:
    configure()
    rcv = scene.receiver
    asm = build_receiver(rcv)
    rs = receiver_scene(asm)
    poses = as_poses(pose)[:1]
    g = los(scene, poses)
    front, emitted = g.v[0, :, 2] > 1e-12, g.I[0] > 0
    occ, _ = occlusion(room_scene(scene), g, (front & emitted)[None])
    lit = front & emitted & ~occ[0]
    dc = -np.asarray(rcv.aperture.offset_mm, float)
    R = rcv.diode.diameter_mm / 2
    hw = half_width_mm or 1.15 * R
    L = len(scene.leds)
    img = np.zeros((L, resolution, resolution))
    pw = np.zeros((L, 4))
    table = mi.Float(intensity_table(scene.leds).ravel().astype(np.float32))
    M, gen = rank1_lattice(samples)
    for l in range(L):
        if not lit[l]:
            continue
        for f_i, face in enumerate(asm.entry):
            sh = shifts(0, l, len(asm.entry))[f_i]
            i = dr.arange(mi.UInt32, M)
            u, v = lattice_point(i, dr.opaque(mi.UInt32, M), dr.opaque(mi.UInt32, gen), float(sh[0]), float(sh[1]))
            y = mi.Point3f(*map(float, face.origin)) + u * mi.Vector3f(*map(float, face.e1)) + \
                v * mi.Vector3f(*map(float, face.e2))
            q = mi.Point3f(*[float(x) for x in g.led_body[0, l] * 1e3])
            dv = y - q
            rr = dr.norm(dv)
            d = dv / rr
            cos_t = dr.maximum(-dr.dot(d, mi.Vector3f(*map(float, face.normal))), 0.0)
            I = lookup(table, TABLE_NODES, mi.UInt32(l), angle_between(d, mi.Vector3f(*[float(x) for x in g.axis_body[0, l]])))
            w = I * cos_t / dr.square(rr * 1e-3) * (face.area_mm2 * 1e-6 / M)
            back = 1e-4 + face.lift_mm / dr.maximum(cos_t, 1e-6) if face.lift_mm else 1e-4
            quad, wt, o, dd, esc, _ = trace_receiver(rs, y - back * d, d, mi.Bool(True), pads="mesh")
            # rays through the gap or beside the disc: continue to the diode plane
            tz = (asm.diode_z - o.z) / dd.z
            land = esc & (dd.z < 0) & (tz > 0)
            p = dr.select(land, o + tz * dd, o)
            wl = dr.select(quad < NO_QUADRANT, w * wt, dr.select(land, w, 0.0))
            dr.eval(p, wl, quad)
            P = np.column_stack([np.asarray(p.x), np.asarray(p.y)])
            W = np.asarray(wl, float)
            Q = np.asarray(quad)
            ok = W > 0
            H, _, _ = np.histogram2d(P[ok, 1], P[ok, 0], bins=resolution,
                                     range=[[dc[1] - hw, dc[1] + hw], [dc[0] - hw, dc[0] + hw]], weights=W[ok])
            img[l] += H / ((2 * hw / resolution) ** 2 * 1e-6)
            for j in range(4):
                pw[l, j] += float(np.sum(W[ok & (Q == j)]))
    return IrradianceMap(img, (dc[0] - hw, dc[0] + hw, dc[1] - hw, dc[1] + hw), scene.led_ids, pw, dc, R,
                         rcv.diode.gap_um * 1e-3, rcv.diode.rotation)
