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

__all__ = ["check_mesh_file", "check_room_xml", "mesh_bounds", "mesh_contains", "xml_references", "scene_files", "file_hash", "MESH_SUFFIXES"]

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
