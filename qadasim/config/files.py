"""Checks of the files a scene names, run when the scene is loaded (before any work).

Meshes (PLY/OBJ/STL…) are parsed with trimesh: the file must hold at least one triangle and
only finite vertices. A room XML (Mitsuba's format) is checked without Mitsuba: it must be
well-formed XML with a ``<scene>`` root, and every file it names (``<string name="filename"
value="…"/>``, relative to the XML's folder) must exist; named meshes are parsed as above. Errors
are ``ValueError`` in one line naming the file and the reason (pydantic turns them into the
key's error).
"""
from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["check_mesh_file", "check_aperture_mesh", "aperture_mesh_opening", "check_room_xml", "mesh_bounds", "mesh_contains", "xml_references", "scene_files", "file_hash", "MESH_SUFFIXES"]

#: mesh formats that are parsed (others are only checked for existence)
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")


def check_mesh_file(path: str, what: str = "mesh") -> None:
    """Parse the mesh at ``path``; ValueError naming it when it is unreadable, empty or not finite."""
    import trimesh  # a heavy import, needed only when a scene names a mesh

    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 — trimesh raises many types on garbage input
        raise ValueError(f"{what} {path!r}: not a readable mesh ({type(e).__name__}: {str(e)[:80]})") from None
    faces = getattr(m, "faces", None)
    verts = getattr(m, "vertices", None)
    if faces is None or verts is None or len(faces) == 0:
        raise ValueError(f"{what} {path!r}: holds no triangles")
    v = np.asarray(verts, float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what} {path!r}: has non-finite vertex coordinates")
    f = np.asarray(faces)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"{what} {path!r}: a face refers to a vertex that does not exist")


#: an aperture plate whose footprint is smaller than this [its unit] is taken for a file in metres
MIN_APERTURE_EXTENT_MM = 0.05


def aperture_mesh_opening(v: np.ndarray, f: np.ndarray, n: int = 96) -> tuple[float, float]:
    """(open area, footprint area) of a plate mesh seen along its z axis [its unit²]: the part of
    its xy bounding box that no triangle covers and that is enclosed by the plate (not connected to
    the box's border, so the corners of a round plate do not count), on an ``n`` × ``n`` grid of
    cell centres plus the axis (x = y = 0: a pinhole on the axis finer than the grid)."""
    lo, hi = v[:, :2].min(0), v[:, :2].max(0)
    size = hi - lo
    xs = lo[0] + (np.arange(n) + 0.5) * size[0] / n
    ys = lo[1] + (np.arange(n) + 0.5) * size[1] / n
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel()]
    axis_in = bool(np.all(lo < 0) and np.all(hi > 0))
    if axis_in:
        pts = np.vstack([pts, [0.0, 0.0]])
    tri = v[f][:, :, :2]                                   # (F, 3, 2) projected triangles
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    keep = np.abs(d) > 1e-12 * max(float(size.max()), 1e-300) ** 2   # edge-on walls cover nothing
    a, b, c, d = a[keep], b[keep], c[keep], d[keep]
    covered = np.zeros(len(pts), bool)
    step = max(1, 2_000_000 // max(len(pts), 1))
    for k in range(0, len(a), step):                       # test only points not yet covered
        todo = np.flatnonzero(~covered)
        if len(todo) == 0:
            break
        q = pts[todo][None]                                # (1, P, 2)
        A, B, C, D = a[k:k + step, None], b[k:k + step, None], c[k:k + step, None], d[k:k + step, None]
        u = ((B[..., 0] - q[..., 0]) * (C[..., 1] - q[..., 1]) - (C[..., 0] - q[..., 0]) * (B[..., 1] - q[..., 1])) / D
        w = ((C[..., 0] - q[..., 0]) * (A[..., 1] - q[..., 1]) - (A[..., 0] - q[..., 0]) * (C[..., 1] - q[..., 1])) / D
        inside = (u >= -1e-9) & (w >= -1e-9) & (1 - u - w >= -1e-9)
        covered[todo[inside.any(0)]] = True
    grid_open = ~covered[:n * n].reshape(n, n)
    outside = np.zeros_like(grid_open)                     # open cells connected to the border
    outside[[0, -1], :] = grid_open[[0, -1], :]
    outside[:, [0, -1]] |= grid_open[:, [0, -1]]
    while True:
        grown = outside.copy()
        grown[1:] |= outside[:-1]
        grown[:-1] |= outside[1:]
        grown[:, 1:] |= outside[:, :-1]
        grown[:, :-1] |= outside[:, 1:]
        grown &= grid_open
        if np.array_equal(grown, outside):
            break
        outside = grown
    enclosed = grid_open & ~outside
    cell = float(size[0] * size[1]) / (n * n)
    area = float(enclosed.sum()) * cell
    if area == 0 and axis_in and not covered[-1]:          # a pinhole on the axis between the grid points
        i, j = np.clip(((0.0 - lo) / size * n).astype(int), 0, n - 1)
        if not outside[i, j]:
            area = 1e-3 * cell                             # smaller than a cell: only that it is open is known
    return area, float(size[0] * size[1])


def check_aperture_mesh(path: str, what: str = "aperture mesh") -> None:
    """An aperture plate [mm] must have triangles of non-zero area, a footprint of plausible size
    in millimetres and an opening (a part of its footprint, seen along z, that no triangle covers
    and the plate surrounds): a plate without a hole, a degenerate mesh, a piece of furniture or a
    plate in metres is refused here rather than failing or rendering nothing later."""
    check_mesh_file(path, what)
    st = os.stat(path)
    key = (str(path), st.st_mtime_ns, st.st_size, what)
    if key in _APERTURES_OK:                               # a scene is re-validated by every variant
        return
    v, f, _ = _mesh(path)
    name = Path(path).name
    tri = v[f]
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    ext = v.max(0) - v.min(0)
    if not area > 0:
        raise ValueError(f"{what} {name}: every triangle has zero area")
    if float(ext[:2].max()) < MIN_APERTURE_EXTENT_MM:
        raise ValueError(f"{what} {name}: the plate spans only {float(ext[:2].max()):.3g} × {float(ext[:2].min()):.3g} "
                         "in x and y; the mesh looks like metres; aperture meshes are in mm")
    if float(ext[:2].min()) <= 0:
        raise ValueError(f"{what} {name}: the plate has no extent in x or y (seen along z, the axis through the "
                         "hole, it covers no area)")
    opening, _ = aperture_mesh_opening(v, f)
    if not opening > 0:
        raise ValueError(f"{what} {name}: no opening: seen along z (the axis through the hole to the diode) "
                         f"the mesh covers its whole {ext[0]:.3g} × {ext[1]:.3g} mm footprint; an aperture is a "
                         "plate with a hole")
    if len(_APERTURES_OK) >= 32:
        _APERTURES_OK.clear()
    _APERTURES_OK.add(key)


_APERTURES_OK: set[tuple] = set()


_MESHES: dict[tuple, tuple[np.ndarray, np.ndarray, bool]] = {}


def _mesh(path: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """(vertices, faces, watertight) of a mesh file, kept while the file is unchanged."""
    import trimesh

    st = os.stat(path)
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _MESHES:
        m = trimesh.load(path, force="mesh", process=False)
        if len(_MESHES) >= 32:
            _MESHES.clear()
        _MESHES[key] = (np.asarray(m.vertices, float), np.asarray(m.faces, int),
                        bool(trimesh.Trimesh(m.vertices, m.faces, process=True).is_watertight))
    return _MESHES[key]


def mesh_bounds(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the box of a mesh file's vertices [its unit]."""
    v = _mesh(path)[0]
    return v.min(0), v.max(0)


def mesh_contains(path: str, points: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """(N,) True for the ``points`` (N, 3) [the mesh's unit] inside a closed (watertight) mesh file:
    an odd number of its triangles above a point along +z (Möller–Trumbore); all False for a mesh
    that is not closed (it has no inside)."""
    v, f, closed = _mesh(path)
    p = np.asarray(points, float).reshape(-1, 3)
    out = np.zeros(len(p), bool)
    if not closed or not len(p):
        return out
    a, e1, e2 = v[f[:, 0]], v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    d = np.array([1e-7, 2e-7, 1.0])                   # +z, tilted off edges and vertices
    d /= np.linalg.norm(d)
    h = np.cross(d, e2)
    det = np.einsum("tk,tk->t", e1, h)
    live = np.abs(det) > 1e-15
    a, e1, e2, h, det = a[live], e1[live], e2[live], h[live], det[live]
    step = max(1, chunk // max(len(a), 1))
    for i in range(0, len(p), step):
        s = p[i:i + step, None, :] - a[None]
        u = np.einsum("ntk,tk->nt", s, h) / det
        q = np.cross(s, e1[None])
        w = np.einsum("ntk,k->nt", q, d) / det
        t = np.einsum("ntk,tk->nt", q, e2) / det
        hit = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
        out[i:i + step] = hit.sum(1) % 2 == 1
    return out


def mesh_blocks(path: str, a: np.ndarray, b: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """(N,) True where the segment from ``a`` (N, 3) to ``b`` (N, 3) [the mesh's unit] crosses a
    triangle of the mesh file strictly between its ends (Möller–Trumbore, one direction per segment)."""
    v, f, _ = _mesh(path)
    a = np.asarray(a, float).reshape(-1, 3)
    d = np.asarray(b, float).reshape(-1, 3) - a                 # t in (0, 1) along d: between the ends
    out = np.zeros(len(a), bool)
    if not len(a) or not len(f):
        return out
    t0, e1, e2 = v[f[:, 0]], v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    step = max(1, chunk // len(f))
    for i in range(0, len(a), step):
        di = d[i:i + step, None, :]
        h = np.cross(di, e2[None])
        det = np.einsum("ntk,tk->nt", h, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(np.abs(det) > 1e-15, 1.0 / det, np.nan)   # parallel to a face: no hit
            s = a[i:i + step, None, :] - t0[None]
            u = np.einsum("ntk,ntk->nt", s, h) * inv
            q = np.cross(s, e1[None])
            w = np.einsum("ntk,ntk->nt", q, di) * inv
            t = np.einsum("ntk,tk->nt", q, e2) * inv
            hit = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 1e-9) & (t < 1 - 1e-9)
        out[i:i + step] = hit.any(1)
    return out


def check_room_xml(path: str) -> None:
    """Check a Mitsuba room XML without Mitsuba (module docstring)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"room XML {path!r}: not well-formed XML ({e})") from None
    except OSError as e:
        raise ValueError(f"room XML {path!r}: cannot read ({e.strerror})") from None
    if root.tag != "scene":
        raise ValueError(f"room XML {path!r}: the root element is <{root.tag}>, not <scene>")
    base = Path(path).parent
    for name, f in _references(root, base):
        if not f.is_file():
            raise ValueError(f"room XML {path!r}: references {name!r}, which does not exist (looked in {base})")
        if f.suffix.lower() in MESH_SUFFIXES:
            check_mesh_file(str(f), f"mesh {name!r} of room XML")


def _references(root: ET.Element, base: Path) -> list[tuple[str, Path]]:
    out = []
    for el in root.iter("string"):
        name = el.get("value") or ""
        if el.get("name") != "filename" or not name or "$" in name:   # "$x": substituted at load, not checkable
            continue
        out.append((name, Path(name) if Path(name).is_absolute() else base / name))
    return out


def xml_references(path: str) -> list[str]:
    """The files a (valid) room XML names, as paths [str]."""
    return [str(f) for _, f in _references(ET.parse(path).getroot(), Path(path).parent)]


def scene_files(scene) -> list[str]:
    """Every file the scene names: pattern tables, the aperture mesh, the room XML (and the files
    it names) and the room's meshes, as absolute paths [str]."""
    out = [getattr(l.pattern, "file", None) for l in scene.leds]
    if scene.receiver.type == "qada":
        out.append(getattr(scene.receiver.aperture, "mesh", None))
    if scene.room is not None:
        if scene.room.xml:
            out += [scene.room.xml, *xml_references(scene.room.xml)]
        out += [m.file for m in scene.room.meshes]
    return sorted({str(f) for f in out if f})


def file_hash(path: str, error=ValueError) -> str:
    """SHA-256 of a file's content [hex]; ``error`` (one line) when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        raise error(f"scene file {path}: cannot read ({e.strerror})") from None
    return h.hexdigest()
