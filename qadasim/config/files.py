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
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["check_mesh_file", "check_room_xml", "mesh_bounds", "xml_references", "scene_files", "file_hash", "MESH_SUFFIXES"]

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


def mesh_bounds(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the box of a mesh file's vertices [its unit]."""
    import trimesh

    v = np.asarray(trimesh.load(path, force="mesh", process=False).vertices, float)
    return v.min(0), v.max(0)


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
