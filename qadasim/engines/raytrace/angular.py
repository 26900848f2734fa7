"""Angular response of the receiver: the effective area of each pad for a parallel beam.

For light arriving from direction ω (body frame, ω_z > 0), pad j collects

    A_j(ω) = ∫_face T_j(y, −ω) dA_y                                   [mm²]

over the aperture's entry face (T_j: 0, 1, or the window's Fresnel factor for the ray entering
at y along −ω). It is a property of the receiver alone — plate thickness, window refraction,
housing and pads all enter through the traced rays — so it is computed once per call (and per
replica) and shared by every pose and every multipath path. Multipath then needs no receiver
rays per path: it looks A_j(ω) up (bilinear), which removes the receiver-sampling noise of a
few rays per path and makes each path several times cheaper.

The table is uniform in (θ_x, θ_y) = (atan(ω_x/ω_z), atan(ω_y/ω_z)): for a thin aperture the
spot offset is h·tan θ, so a step Δθ moves the spot by ≤ h Δθ / cos²θ (13 µm at the zenith for
h = 2.55 mm and Δθ = 5 mrad, well under the 42 µm gap). Without a window the range is bounded
by the geometry (no ray outside it can land on a pad); with a window refraction can bring
grazing light onto the pads, so the table spans (−π/2, π/2)². Each node is a randomly shifted
rank-1 lattice of R entry points (independent shift per node and replica): the table's Monte
Carlo error is independent between nodes and replicas, so the replica spread of the multipath
estimates includes it. The bilinear interpolation error is O(Δθ²) on a function with kinks;
``tests/engines/test_raytrace.py`` checks it against per-path receiver rays (unbiased).

==============  ==========================================================
rs              :class:`~qadasim.engines.raytrace.scenes.ReceiverScene` (one entry face)
step_rad        node spacing Δθ [rad] (default 5·10⁻³)
rays_per_node   entry points per node R [-] (default 16)
seed, replica   randomisation (integers)
returns         :class:`AngularTable`
==============  ==========================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from .receiver_mesh import ROLE_PAD, EntryFace
from .receiver_trace import trace_receiver
from .sampling import lattice_next, lattice_uv, mix32, rank1_lattice, shift2

__all__ = ["AngularTable", "PhotodiodeResponse", "build_table", "lookup_table", "table_range", "applies",
           "face_areas"]


def face_areas(rs, o_f, e1_f, e2_f, omega, su, sv, M: int, g: int, a_ray, label: str, key=None, lift=None):
    """Effective area of each pad for light arriving along −ω, from the M points of a shifted
    rank-1 lattice (M, g) on the entry face (o_f + u e1_f + v e2_f) per lane, summed in registers.

    ``a_ray`` is each ray's share of the face [any area unit]; ``key`` (UInt32 per lane, hashed
    from the caller's seed and replica) seeds a reflective hood's bounces; ``lift`` (Float per
    lane, or None) is the face's :attr:`~.receiver_mesh.EntryFace.lift_mm` (faces facing +z);
    returns (a0, a1, a2, a3, rays).
    """

    n = dr.width(omega)
    Mo, go = dr.opaque(mi.UInt32, M), dr.opaque(mi.UInt32, g)
    inv_M = dr.opaque(mi.Float, 1.0 / M)

    def body(i, j, a0, a1, a2, a3, cnt):
        u, v = lattice_uv(i, j, inv_M, su, sv)
        y = mi.Point3f(o_f + u * e1_f + v * e2_f)
        back = 1e-4 if lift is None else 1e-4 + lift / dr.maximum(omega.z, 1e-6)
        quad, wt, _, _, _, c = trace_receiver(rs, y + back * omega, -omega, mi.Bool(True),
                                              key=None if key is None else mix32(key, i))
        val = wt * a_ray
        a0 += dr.select(quad == 0, val, 0.0)
        a1 += dr.select(quad == 1, val, 0.0)
        a2 += dr.select(quad == 2, val, 0.0)
        a3 += dr.select(quad == 3, val, 0.0)
        return i + 1, lattice_next(j, go, Mo), a0, a1, a2, a3, cnt + c

    z = dr.zeros(mi.Float, n)
    _, _, a0, a1, a2, a3, cnt = dr.while_loop((dr.zeros(mi.UInt32, n), dr.zeros(mi.UInt32, n), z, mi.Float(z),
                                               mi.Float(z), mi.Float(z), dr.zeros(mi.UInt32, n)),
                                              lambda i, *_: i < Mo, body, label=label)
    n_rays = dr.sum(mi.UInt64(cnt))
    dr.eval(a0, a1, a2, a3, n_rays)
    return a0, a1, a2, a3, int(n_rays[0])


@dataclass
class AngularTable:
    """A_j on an (ny, nx) node grid; ``values`` flat as ((j·ny + iy)·nx + ix), [mm²].

    ==========  ==========================================================
    values      mi.Float (device) effective areas [mm²]
    lo          (θx₀, θy₀) first node [rad]
    step        (Δθx, Δθy) node spacing [rad]
    n           (nx, ny) nodes per axis [-]
    rays        rays cast to build it [-]
    ==========  ==========================================================
    """

    values: object
    lo: tuple[float, float]
    step: tuple[float, float]
    n: tuple[int, int]
    rays: int

    def numpy(self) -> np.ndarray:
        """(4, ny, nx) host copy [mm²] (for plots and checks)."""
        nx, ny = self.n
        return np.asarray(self.values, float).reshape(4, ny, nx)

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Node angles θx (nx,), θy (ny,) [rad]."""
        return (self.lo[0] + self.step[0] * np.arange(self.n[0]),
                self.lo[1] + self.step[1] * np.arange(self.n[1]))


@dataclass
class PhotodiodeResponse:
    """The angular response of a bare photodiode, exactly: A(ω) = A for θ ≤ FoV, else 0 [mm²]
    (the cos θ of the flux is in the cosine-weighted sampling, as for the QADA's table).

    The receiver is a point for the room (its area ≪ the room); body frame: the detector at the
    origin, facing +z. One element ("quadrant")."""

    area_mm2: float
    fov_rad: float
    rays: int = 0
    quadrants: int = 1

    @property
    def entry(self):
        """The detector as the one entry face, centred on the origin, normal +z [mm]."""
        side = math.sqrt(self.area_mm2)
        return [EntryFace(np.array([-0.5 * side, -0.5 * side, 0.0]), np.array([side, 0.0, 0.0]),
                          np.array([0.0, side, 0.0]), np.array([0.0, 0.0, 1.0]))]


def applies(assembly) -> bool:
    """True when the assembly has a single entry face facing +z (housing on)."""
    return len(assembly.entry) == 1 and np.allclose(assembly.entry[0].normal, [0, 0, 1])


def table_range(assembly) -> tuple[tuple[float, float], tuple[float, float]]:
    """((θx_lo, θx_hi), (θy_lo, θy_hi)) [rad] outside which no pad is reachable.

    Without a window rays are straight: a ray entering at y along −ω lands at
    y − H (tan θx, tan θy), so tan θx ∈ [(x_face_min − x_pad_max)/H, (x_face_max − x_pad_min)/H]
    (a black hood raises the entry face to its top opening: H grows, the range shrinks). With a
    window, grazing light can refract onto the pads, and a reflective hood's walls send light
    from any direction into the hole: the whole hemisphere.
    """
    lim = 0.5 * math.pi * (1 - 1e-6)
    if assembly.window_n is not None or getattr(assembly, "hood_reflectance", 0.0) > 0:
        return (-lim, lim), (-lim, lim)
    f = assembly.entry[0]
    corners = np.array([f.origin, f.origin + f.e1, f.origin + f.e2, f.origin + f.e1 + f.e2])
    pads = np.vstack([m.vertices for k, m in assembly.parts.items()
                      if assembly.roles[k] >= ROLE_PAD and assembly.roles[k] < ROLE_PAD + 4])
    H = float(corners[:, 2].min() - assembly.diode_z)
    out = []
    for a in (0, 1):
        lo = math.atan((corners[:, a].min() - pads[:, a].max()) / H)
        hi = math.atan((corners[:, a].max() - pads[:, a].min()) / H)
        out.append((max(lo - 1e-3, -lim), min(hi + 1e-3, lim)))
    return out[0], out[1]


def build_table(rs, *, step_rad: float = 5e-3, rays_per_node: int = 16, seed: int = 0,
                replica: int = 0) -> AngularTable:

    asm = rs.assembly
    if not applies(asm):
        raise ValueError("angular table: the assembly needs a single +z entry face (housing enabled)")
    if not (step_rad > 0 and rays_per_node >= 1):
        raise ValueError("angular table: step_rad > 0 and rays_per_node ≥ 1 are required")
    (x0, x1), (y0, y1) = table_range(asm)
    nx = max(int(math.ceil((x1 - x0) / step_rad)) + 1, 2)
    ny = max(int(math.ceil((y1 - y0) / step_rad)) + 1, 2)
    dx, dy = (x1 - x0) / (nx - 1), (y1 - y0) / (ny - 1)
    f = asm.entry[0]
    M, g = rank1_lattice(int(rays_per_node))
    salt = dr.opaque(mi.UInt32, (int(seed) * 0x27D4EB2F + int(replica) * 0x165667B1 + 0x3C6EF372) & 0xFFFFFFFF)

    idx = dr.arange(mi.UInt32, nx * ny)
    iy = idx // dr.opaque(mi.UInt32, nx)
    ix = idx - iy * dr.opaque(mi.UInt32, nx)
    tx = dr.tan(dr.opaque(mi.Float, x0) + mi.Float(ix) * dr.opaque(mi.Float, dx))
    ty = dr.tan(dr.opaque(mi.Float, y0) + mi.Float(iy) * dr.opaque(mi.Float, dy))
    omega = dr.normalize(mi.Vector3f(tx, ty, 1.0))
    su, sv = shift2(mix32(idx, salt), salt)
    o_f, e1_f, e2_f = (mi.Vector3f(*[dr.opaque(mi.Float, float(c)) for c in v]) for v in (f.origin, f.e1, f.e2))
    a0, a1, a2, a3, n_rays = face_areas(rs, o_f, e1_f, e2_f, omega, su, sv, M, g,
                                         dr.opaque(mi.Float, f.area_mm2 / M), "qadasim_angular_table",
                                         key=mix32(idx, salt ^ 0x68E31DA4),
                                         lift=dr.opaque(mi.Float, f.lift_mm) if f.lift_mm else None)
    values = dr.concat([a0, a1, a2, a3])
    dr.eval(values)
    return AngularTable(values, (x0, y0), (dx, dy), (nx, ny), n_rays)


def lookup_table(tab: AngularTable | PhotodiodeResponse, omega, active):
    """(A_0, A_1, A_2, A_3) [mm²] at body-frame directions ``omega`` (bilinear; 0 outside the grid);
    for a :class:`PhotodiodeResponse`, (A,) inside its field of view."""
    if isinstance(tab, PhotodiodeResponse):
        inside = active & (omega.z >= dr.opaque(mi.Float, math.cos(tab.fov_rad) - 1e-7))
        return (dr.select(inside, dr.opaque(mi.Float, tab.area_mm2), 0.0),)

    nx, ny = tab.n
    fx = (dr.atan2(omega.x, omega.z) - dr.opaque(mi.Float, tab.lo[0])) * dr.opaque(mi.Float, 1.0 / tab.step[0])
    fy = (dr.atan2(omega.y, omega.z) - dr.opaque(mi.Float, tab.lo[1])) * dr.opaque(mi.Float, 1.0 / tab.step[1])
    inside = active & (omega.z > 0) & (fx >= 0) & (fy >= 0) & (fx <= nx - 1) & (fy <= ny - 1)
    ix = mi.UInt32(dr.clip(dr.floor(fx), 0, nx - 2))
    iy = mi.UInt32(dr.clip(dr.floor(fy), 0, ny - 2))
    wx, wy = fx - mi.Float(ix), fy - mi.Float(iy)
    nxo, nyo = dr.opaque(mi.UInt32, nx), dr.opaque(mi.UInt32, ny)
    base = iy * nxo + ix
    out = []
    for j in range(4):
        b = base + mi.UInt32(j) * nyo * nxo
        v00 = dr.gather(mi.Float, tab.values, b, inside)
        v10 = dr.gather(mi.Float, tab.values, b + 1, inside)
        v01 = dr.gather(mi.Float, tab.values, b + nxo, inside)
        v11 = dr.gather(mi.Float, tab.values, b + nxo + 1, inside)
        a = dr.lerp(dr.lerp(v00, v10, wx), dr.lerp(v01, v11, wx), wy)
        out.append(dr.select(inside, a, 0.0))
    return tuple(out)
