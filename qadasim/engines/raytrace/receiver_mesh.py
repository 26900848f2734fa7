"""QADA receiver assembly as triangle meshes (trimesh), in the body frame, in millimetres.

Millimetres, not metres, because Mitsuba's self-intersection offsets scale with (1 + |p|): in
metres a 3 mm receiver would get µm-sized offsets, in mm they are nm-sized.

Body frame (docs/conventions.md §2): origin at the aperture centre (plate mid-plane), z from the diode to
the aperture. Parts (each a separate shape, so a hit tells which one; loaded with
``optimize=False`` so Mitsuba does not merge them):

==========  ==========================================================================
plate       opaque plate of side ``aperture.plate_side``, thickness T, mid-plane z = 0,
            with the hole's outline (:class:`qadasim.config.Aperture`: top and bottom; a
            square turns the plate with it; thin plate T = 0: one sheet); or a PLY/OBJ file
            (``shape = "mesh"``) [mm]
housing     four opaque walls, inner side ``housing.inner_side``, thickness ``housing.wall``,
            from the diode plane z = −h up to the plate's underside, centred on the diode
hood        optional square tube on the plate's top face around the hole (``receiver.hood``):
            four walls of inner side s, thickness ``hood.wall``, from z = T/2 up to
            T/2 + ``hood.height``, centred on the hole, axes along the body's; black
            (ROLE_ABSORBER) or Lambertian inside (ROLE_HOOD, reflectance ``hood.reflectance``)
window      optional glass slab (index n) from z = −h to −h + t_w; its bottom face lies on the
            diode and is not meshed (the tracer applies that interface at the pads)
pad1..pad4  the four quadrants Q1..Q4 at z = −h, facing +z: the disc of radius R minus the
            dead-gap strips |x'|, |y'| < g/2 in the diode frame; diode frame = body frame
            turned by ``diode.rotation`` and shifted so the diode centre is at −offset
==========  ==========================================================================

The diode-frame ↔ body-frame relation matches :func:`qadasim.sensor.qada.spot_polygons`:
``xy_diode = Rot(−rotation) · (xy_body + offset)``.

Light enters the assembly only through its *entry faces* (:class:`EntryFace`): the hole's top
opening (with a hood: the hood's top opening, which every ray into the hole crosses), plus, when
the housing is disabled, the four open sides under the plate. Every ray that reaches a pad
crosses exactly one of them (the assembly's bounding box is convex), so sampling them is
complete.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ...config import QADA

__all__ = ["parametric_plate", "HOLE_SEGMENTS", "EntryFace", "ReceiverAssembly", "build_receiver", "export", "plate_mesh", "pad_polygon",
           "pad_mesh", "ring_triangles", "round_hole", "square_hole", "ROLE_ABSORBER", "ROLE_WINDOW", "ROLE_PAD",
           "ROLE_HOOD"]

#: part roles for the tracer: pads are ROLE_PAD + j (j = 0..3 for Q1..Q4); ROLE_HOOD a Lambertian
#: reflector (the hood's inner walls, reflectance ``ReceiverAssembly.hood_reflectance``)
ROLE_ABSORBER, ROLE_WINDOW, ROLE_PAD, ROLE_HOOD = 0, 1, 2, 6


@dataclass(frozen=True)
class EntryFace:
    """A planar rectangle through which light enters the assembly [mm].

    ========  ======================================================
    origin    (3,) corner [mm]
    e1, e2    (3,) edge vectors; the face is origin + u e1 + v e2, u, v ∈ [0, 1] [mm]
    normal    (3,) unit outward normal (towards the room) [-]
    lift_mm   the tracers start a ray into the face where it crosses the plane ``lift_mm``
              above it (along ``normal``), so that parts standing on the face (a black
              hood) are traced too [mm]; 0: just outside the face
    ========  ======================================================
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    lift_mm: float = 0.0

    @property
    def area_mm2(self) -> float:
        return float(np.linalg.norm(np.cross(self.e1, self.e2)))


@dataclass
class ReceiverAssembly:
    """Receiver meshes and what the tracer needs to know about them (body frame, mm).

    ==============  ===============================================================
    parts           name → trimesh.Trimesh [mm]
    roles           name → ROLE_ABSORBER | ROLE_WINDOW | ROLE_PAD + j
    entry           entry faces (:class:`EntryFace`)
    diode_z         diode plane height z = −h [mm]
    window_n        window refractive index [-], or None
    fresnel         apply Fresnel transmittance at the window faces
    pad_area_mm2    (4,) area of each pad mesh [mm²]
    diode           (radius [mm], gap [mm], rotation [rad], offset (2,) [mm]): the exact
                    pad outline, body = Rot(rotation)·diode − offset
    hood_reflectance  Lambertian reflectance of the ROLE_HOOD parts [-] (0: none)
    ==============  ===============================================================
    """

    parts: dict[str, trimesh.Trimesh]
    roles: dict[str, int]
    entry: list[EntryFace]
    diode_z: float
    window_n: float | None = None
    fresnel: bool = True
    pad_area_mm2: np.ndarray = field(default_factory=lambda: np.zeros(4))
    diode: tuple = (0.0, 0.0, 0.0, (0.0, 0.0))
    hood_reflectance: float = 0.0

    def world_meshes(self, R: np.ndarray, t: np.ndarray) -> dict[str, trimesh.Trimesh]:
        """The parts placed at a pose, in metres: p_world = t + R · (p_body · 1e-3)."""
        M = np.eye(4)
        M[:3, :3] = np.asarray(R, float) * 1e-3
        M[:3, 3] = np.asarray(t, float)
        out = {}
        for k, m in self.parts.items():
            c = m.copy()
            c.apply_transform(M)
            out[k] = c
        return out


# --------------------------------------------------------------------------- polygons
def square_hole(side: float, rotation: float = 0.0) -> np.ndarray:
    """(4, 2) CCW corners of a square of side ``side`` turned by ``rotation`` [rad]."""
    h = 0.5 * side
    sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    c, s = math.cos(rotation), math.sin(rotation)
    return sq @ np.array([[c, s], [-s, c]])  # row p → Rot(+rotation) p, as hole_vertices()


def round_hole(diameter: float, segments: int = 128) -> np.ndarray:
    """(segments, 2) CCW polygon with the area of a disc of ``diameter`` (area-preserving radius)."""
    d = 2 * math.pi / segments
    r = 0.5 * diameter * math.sqrt(d / math.sin(d))
    a = np.arange(segments) * d
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def pad_polygon(radius: float, gap: float, sx: float, sy: float, arc_segments: int = 256) -> np.ndarray:
    """(K, 2) CCW polygon of one quadrant in the diode frame: {sx·x ≥ g/2, sy·y ≥ g/2, |p| ≤ R}.

    The arc vertices sit on a slightly larger radius so that every chord's triangle from the disc
    centre has its circular sector's area: the pad areas are exact to O(Δ⁴).
    """
    g2 = 0.5 * gap
    a0 = math.asin(min(g2 / radius, 1.0))
    a1 = 0.5 * math.pi - a0
    n = arc_segments
    d = (a1 - a0) / n
    rr = radius * math.sqrt(d / math.sin(d)) if d > 0 else radius
    ang = a0 + d * np.arange(n + 1)
    arc = np.stack([rr * np.cos(ang), rr * np.sin(ang)], axis=1)
    arc[0] = [math.sqrt(max(radius**2 - g2**2, 0.0)), g2]    # ends exactly on the gap lines
    arc[-1] = [g2, math.sqrt(max(radius**2 - g2**2, 0.0))]
    poly = np.vstack([[g2, g2], arc])                        # first quadrant, CCW
    poly = poly * np.array([sx, sy])
    if sx * sy < 0:                                          # a mirror flips the winding
        poly = poly[::-1]
    return poly


def pad_mesh(radius: float, gap: float, sx: float, sy: float, arc_segments: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 2), faces (T, 3)) of one quadrant pad, CCW seen from +z, diode frame.

    The outline is :func:`pad_polygon`'s. Triangles are kept compact for the BVH (a fan from
    the corner makes every triangle overlap the corner and slows ray casting tenfold): vertical
    strips under the arc for θ < 45°, horizontal strips beside it for θ > 45°, and the square
    between the gap lines and the 45° arc point.
    """
    n = arc_segments + (arc_segments % 2)                    # even: the 45° point is a vertex
    poly = pad_polygon(radius, gap, 1.0, 1.0, n)             # [corner, arc from θ = a0 to 90° − a0]
    g2 = 0.5 * gap
    arc = poly[1:]
    mid = n // 2
    verts = [arc]                                            # indices 0..n
    low = np.column_stack([arc[: mid + 1, 0], np.full(mid + 1, g2)])   # feet of the vertical strips
    left = np.column_stack([np.full(n - mid + 1, g2), arc[mid:, 1]])   # feet of the horizontal strips
    base_low, base_left = n + 1, n + 1 + mid + 1
    verts += [low, left, [[g2, g2]]]
    corner = base_left + n - mid + 1
    faces = []
    for k in range(mid):                                     # strip between arc k and k+1 (x decreasing)
        a, b, la, lb = k, k + 1, base_low + k, base_low + k + 1
        faces += [(la, a, b), (la, b, lb)]
    for k in range(mid, n):                                  # strip between arc k and k+1 (y increasing)
        a, b, la, lb = k, k + 1, base_left + (k - mid), base_left + (k - mid) + 1
        faces += [(a, b, lb), (a, lb, la)]
    faces += [(corner, base_low + mid, mid), (corner, mid, base_left)]
    V = np.vstack(verts)
    F = np.asarray(faces, np.int64)
    # orient every triangle CCW (the strips' sense depends on the arc direction)
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    cr = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    F[cr < 0] = F[cr < 0][:, ::-1]
    F = F[np.abs(cr) > 1e-12 * radius**2]                    # strips end in zero-width slivers
    V = V * np.array([sx, sy])
    if sx * sy < 0:                                          # a mirror flips the winding
        F = F[:, ::-1]
    return V, F


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def ring_triangles(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """Triangulate the annulus between two CCW convex loops around the origin.

    Returns (T, 3) indices into ``vstack([inner, outer])``, CCW seen from +z. Walks both loops by
    polar angle, always advancing the loop whose next vertex comes first.
    """
    n, m = len(inner), len(outer)

    def start(p):  # rotate the loop to begin at its smallest polar angle; angles then increase
        a = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
        idx = (np.arange(len(p)) + int(np.argmin(a))) % len(p)
        aa = a[idx]
        return idx, np.concatenate([aa, [aa[0] + 2 * np.pi]])

    ii, ai = start(inner)
    oo, ao = start(outer)
    tris = []
    i = j = 0
    while i < n or j < m:
        adv_inner = j >= m or (i < n and ai[i + 1] <= ao[j + 1])
        a, b = ii[i % n], oo[j % m] + n
        if adv_inner:
            tris.append((a, b, ii[(i + 1) % n]))
            i += 1
        else:
            tris.append((a, b, oo[(j + 1) % m] + n))
            j += 1
    return np.asarray(tris, np.int64)


def _flat(poly2d: np.ndarray, z: float, faces: np.ndarray, flip: bool = False) -> trimesh.Trimesh:
    v = np.column_stack([poly2d, np.full(len(poly2d), z)])
    f = faces[:, ::-1] if flip else faces
    return trimesh.Trimesh(v, f, process=False)


def _wall(loop_top: np.ndarray, loop_bot: np.ndarray, z_top: float, z_bot: float, inward: bool) -> trimesh.Trimesh:
    """Side wall joining two loops with the same vertex count; normals inward (hole) or outward (rim)."""
    k = len(loop_top)
    v = np.vstack([np.column_stack([loop_top, np.full(k, z_top)]), np.column_stack([loop_bot, np.full(k, z_bot)])])
    i = np.arange(k)
    j = (i + 1) % k
    # CCW loop seen from +z; quad (top_i, bot_i, bot_j, top_j) has its normal outward
    f = np.concatenate([np.stack([i, i + k, j + k], 1), np.stack([i, j + k, j], 1)])
    if inward:
        f = f[:, ::-1]
    return trimesh.Trimesh(v, f, process=False)


def _subdivide(loop: np.ndarray, k: int) -> np.ndarray:
    """Split each edge of a closed loop into k pieces."""
    nxt = np.roll(loop, -1, axis=0)
    t = np.arange(k)[None, :, None] / k
    return (loop[:, None] + t * (nxt - loop)[:, None]).reshape(-1, 2)


def plate_mesh(top_hole: np.ndarray, plate_side: float, thickness: float, rotation: float = 0.0,
               bottom_hole: np.ndarray | None = None) -> trimesh.Trimesh:
    """Opaque plate with a convex hole, mid-plane at z = 0 [mm].

    ============  =========================================================
    top_hole      (K, 2) CCW hole polygon on the top face z = +T/2 [mm]
    plate_side    outer side of the square plate [mm]
    thickness     T [mm]; 0 gives a single sheet
    rotation      turn of the outer square [rad]
    bottom_hole   (K, 2) hole polygon on the bottom face (a chamfer); default = top_hole
    ============  =========================================================
    """
    outer = _subdivide(square_hole(plate_side, rotation), 16)  # dense, so every stitch is visible
    bot = top_hole if bottom_hole is None else bottom_hole
    if len(bot) != len(top_hole):
        raise ValueError("bottom_hole must have as many vertices as top_hole")
    for loop in (top_hole, bot):
        tri = ring_triangles(loop, outer)
        ring = _flat(np.vstack([loop, outer]), 0.0, tri)
        want = abs(_polygon_area(outer)) - abs(_polygon_area(loop))
        if not (np.all(ring.face_normals[:, 2] > 0) and abs(ring.area - want) < 1e-9 * plate_side**2):
            raise ValueError("plate_mesh: the hole must be convex, contain the centre and fit in the plate")
    if thickness <= 0:
        return ring
    zt, zb = 0.5 * thickness, -0.5 * thickness
    parts = [
        _flat(np.vstack([top_hole, outer]), zt, ring_triangles(top_hole, outer)),
        _flat(np.vstack([bot, outer]), zb, ring_triangles(bot, outer), flip=True),
        _wall(top_hole, bot, zt, zb, inward=True),
        _wall(outer, outer, zt, zb, inward=False),
    ]
    return trimesh.util.concatenate(parts)


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    b.apply_translation(0.5 * (lo + hi))
    return b


def _to_body(xy: np.ndarray, rotation: float, offset: np.ndarray) -> np.ndarray:
    """Diode-frame → body-frame: Rot(+rotation) · xy − offset."""
    c, s = math.cos(rotation), math.sin(rotation)
    return xy @ np.array([[c, s], [-s, c]]) - offset


# --------------------------------------------------------------------------- assembly
def build_receiver(rcv: QADA, arc_segments: int = 256) -> ReceiverAssembly:
    """Meshes of a QADA receiver in the body frame [mm] (see the module doc)."""
    if not isinstance(rcv, QADA):
        raise TypeError("the ray tracer models QADA receivers only (receiver.type = 'qada')")
    a, dio, hs = rcv.aperture, rcv.diode, rcv.housing
    h = a.height_mm
    off = np.asarray(a.offset_mm, float)
    parts: dict[str, trimesh.Trimesh] = {}
    roles: dict[str, int] = {}

    # ---- plate
    if a.analytic:
        plate, entry_top = parametric_plate(a)
        z_top, z_plate_bot = 0.5 * a.thickness_mm, -0.5 * a.thickness_mm
        half_outer, plate_rot = 0.5 * a.plate_side_mm, a.plate_rotation
    else:
        plate, entry_top, z_top, z_plate_bot, half_outer = _mesh_plate(a.mesh)
        plate_rot = 0.0
    parts["plate"] = plate
    roles["plate"] = ROLE_ABSORBER
    hd = rcv.hood
    if hd.enabled:                          # (the scene refuses a hood over a mesh hole)
        parts["hood"], roles["hood"], entry_top = _hood(hd, a.extent_mm, z_top, entry_top)
    entry = [entry_top]
    if hs.enabled:
        parts["housing"] = _housing(hs, dio.rotation, -off, -h, z_plate_bot)
        roles["housing"] = ROLE_ABSORBER
    else:
        entry += _open_sides(plate_rot, half_outer, -h, z_plate_bot)

    # ---- window (glass slab on the diode; bottom face not meshed, see module doc)
    window_n = None
    if rcv.window is not None:
        side = (hs.inner_side_mm if hs.enabled else 2 * half_outer) - 2e-3  # clear of the walls
        parts["window"] = _window(side, rcv.window.thickness_mm, -off, -h)
        roles["window"] = ROLE_WINDOW
        window_n = rcv.window.refractive_index

    # ---- pads
    R, g = dio.diameter_mm / 2, dio.gap_um * 1e-3
    areas = np.zeros(4)
    for j, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        V, F = pad_mesh(R, g, sx, sy, arc_segments)
        parts[f"pad{j + 1}"] = _flat(_to_body(V, dio.rotation, off), -h, F)
        areas[j] = float(parts[f"pad{j + 1}"].area)
        roles[f"pad{j + 1}"] = ROLE_PAD + j

    return ReceiverAssembly(parts=parts, roles=roles, entry=entry, diode_z=-h, window_n=window_n,
                            fresnel=bool(rcv.window.fresnel) if rcv.window is not None else True,
                            pad_area_mm2=areas, diode=(R, g, dio.rotation, tuple(float(x) for x in off)),
                            hood_reflectance=float(hd.reflectance) if hd.enabled else 0.0)


def _walls(inner: float, wall: float, zb: float, zt: float) -> trimesh.Trimesh:
    """Four boxes of thickness ``wall`` around a square of side ``inner``, from zb to zt [mm]."""
    s, w = inner, wall
    return trimesh.util.concatenate(
        [_box([s / 2, -s / 2 - w, zb], [s / 2 + w, s / 2 + w, zt]),
         _box([-s / 2 - w, -s / 2 - w, zb], [-s / 2, s / 2 + w, zt]),
         _box([-s / 2, s / 2, zb], [s / 2, s / 2 + w, zt]),
         _box([-s / 2, -s / 2 - w, zb], [s / 2, -s / 2, zt])])


def _hood(hd, extent_mm: float, z_top: float, entry_top: EntryFace) -> tuple[trimesh.Trimesh, int, EntryFace]:
    """A square tube on the plate's top face, centred on the hole, body axes: (mesh, role, the
    entry face it makes)."""
    sh = hd.inner_side_mm if hd.inner_side_mm is not None else extent_mm
    zt = z_top + hd.height_mm
    mesh = _walls(sh, hd.wall_mm, z_top, zt)
    if hd.reflectance > 0:
        # light reflected by the walls enters the hole from anywhere in the tube: sample the
        # hood's top opening, which every ray into the hole crosses
        return mesh, ROLE_HOOD, EntryFace(np.array([-sh / 2, -sh / 2, zt]), np.array([sh, 0.0, 0.0]),
                                          np.array([0.0, sh, 0.0]), np.array([0.0, 0, 1]))
    # black: straight rays only, so sample the hole and start each ray above the hood's top, where
    # the walls can block it ((l/s)² fewer wasted samples than the opening)
    return mesh, ROLE_ABSORBER, EntryFace(entry_top.origin, entry_top.e1, entry_top.e2, entry_top.normal,
                                          lift_mm=hd.height_mm + 1e-3)


def _housing(hs, rotation: float, centre: np.ndarray, z_diode: float, z_plate_bot: float) -> trimesh.Trimesh:
    """The housing's four walls from the diode plane to the plate, centred on the diode
    (``centre``, body xy) and turned with it [mm]."""
    housing = _walls(hs.inner_side_mm, hs.wall_mm, z_diode, z_plate_bot)
    M = np.eye(4)
    cr, sr = math.cos(rotation), math.sin(rotation)
    M[:2, :2] = [[cr, -sr], [sr, cr]]
    M[:2, 3] = centre
    housing.apply_transform(M)
    return housing


def _open_sides(plate_rot: float, half_outer: float, z_diode: float, z_plate_bot: float) -> list[EntryFace]:
    """Without a housing: the vertical faces of the bounding box under the plate, from the diode
    plane up, as entry faces."""
    c, s = math.cos(plate_rot), math.sin(plate_rot)
    ex, ey = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    zdir = np.array([0, 0, z_plate_bot - z_diode])
    out = []
    for nrm, tang in ((ex, ey), (ey, -ex), (-ex, -ey), (-ey, ex)):
        centre = half_outer * nrm + np.array([0, 0, z_diode])
        out.append(EntryFace(centre - half_outer * tang, 2 * half_outer * tang, zdir, nrm))
    return out


def _window(side: float, thickness: float, centre: np.ndarray, z_diode: float) -> trimesh.Trimesh:
    """A glass slab of ``side`` × ``thickness`` on the diode, centred on it, without its bottom
    face [mm]."""
    box = _box([-side / 2, -side / 2, z_diode], [side / 2, side / 2, z_diode + thickness])
    keep = ~np.isclose(box.triangles_center[:, 2], z_diode)
    win = trimesh.Trimesh(box.vertices, box.faces[keep], process=False)
    win.apply_translation([centre[0], centre[1], 0.0])
    return win


def export(assembly: ReceiverAssembly, out_dir: str | Path, fmt: str = "ply") -> list[Path]:
    """Write each part as ``<out_dir>/<name>.<fmt>`` (body frame, mm) for inspection; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, mesh in assembly.parts.items():
        p = out / f"{name}.{fmt}"
        mesh.export(p)
        files.append(p)
    return files


# --------------------------------------------------------------------------- plates
#: polygon segments of a meshed round or chamfered hole (area-preserving, as ``round_hole``)
HOLE_SEGMENTS = 256


def parametric_plate(a) -> tuple[trimesh.Trimesh, EntryFace]:
    """The plate of a hole of known outline (:class:`qadasim.config.Aperture`: square, round,
    chamfered, polygon) and its entry face: the outline on top (z = +T/2) and at the bottom
    (z = −T/2) at :data:`HOLE_SEGMENTS` where it is curved, in a square plate of ``plate_side_mm``
    turned with the hole [mm]. The entry face is the shape's entry square (every ray that reaches
    the diode crosses it; rays that land on the plate are absorbed)."""
    T = a.thickness_mm
    top = a.mesh_outline(HOLE_SEGMENTS)
    bot = a.mesh_outline(HOLE_SEGMENTS, bottom=True) if T > 0 else None
    plate = plate_mesh(top, a.plate_side_mm, T, a.plate_rotation, bot)
    corner, e1, e2, lift = a.entry_square_mm(HOLE_SEGMENTS)
    z = 0.5 * T + lift
    entry = EntryFace(np.array([corner[0], corner[1], z]), np.array([e1[0], e1[1], 0.0]),
                      np.array([e2[0], e2[1], 0.0]), np.array([0.0, 0.0, 1.0]))
    return plate, entry


def _mesh_plate(path: str) -> tuple[trimesh.Trimesh, EntryFace, float, float, float]:
    """A plate from a PLY/OBJ file [mm]: the mesh, the entry face over its hole (the bounding box of
    its inner vertices), the z of its top and bottom and its outer half size."""
    plate = trimesh.load(path, force="mesh", process=False)
    plate = trimesh.Trimesh(np.asarray(plate.vertices, float), np.asarray(plate.faces), process=False)
    v = plate.vertices
    lo, hi = v.min(0), v.max(0)
    tol = 1e-6 * float(np.max(hi - lo))
    inner = v[(v[:, 0] > lo[0] + tol) & (v[:, 0] < hi[0] - tol) & (v[:, 1] > lo[1] + tol) & (v[:, 1] < hi[1] - tol)]
    if len(inner) == 0:
        raise ValueError(f"aperture mesh {path!r}: no hole found (all vertices on the outer boundary)")
    pad = 1e-3  # [mm] margin around the hole's bounding box
    hlo, hhi = inner[:, :2].min(0) - pad, inner[:, :2].max(0) + pad
    z_top, z_bot = float(hi[2]), float(lo[2])
    entry = EntryFace(np.array([hlo[0], hlo[1], z_top + 1e-6]), np.array([hhi[0] - hlo[0], 0, 0]),
                      np.array([0, hhi[1] - hlo[1], 0]), np.array([0.0, 0, 1]))
    return plate, entry, z_top, z_bot, 0.5 * float(np.max(hi[:2] - lo[:2]))
