"""Checks of the files a scene names, run when the scene is loaded (before any work).

Meshes (PLY/OBJ/STL…) are parsed with trimesh: the file must hold at least one triangle and
only finite vertices. A room XML (Mitsuba's format) is checked without Mitsuba (importing it
takes seconds), for what its parser would refuse only at render time:

* well-formed XML with a ``<scene version="x.y.z">`` root, in the file and every ``<include>``d
  one (which must exist, and not include itself directly or through others);
* every ``<ref id>`` names an element's ``id``; every ``$name`` has a ``<default name>`` (qadasim
  passes the XML no parameters); ``<float>``/``<integer>`` values are numbers;
* at least one ``<shape>``, each of a Mitsuba shape type (an ``stl`` shape is not one: Mitsuba
  reads ply, obj and serialized meshes) with a file of its format, and each with a ``<bsdf>`` (or
  a ``<ref>`` to one: Mitsuba would silently make it diffuse, ρ = 0.5);
* no ``<emitter>``: the light comes from the scene's LEDs only;
* every file it names (``<string name="filename" value="…"/>``, next to the file that names it,
  then next to the room XML) exists; named meshes are parsed as above.

An **open room** is legal: light that leaves it is lost, as under an open sky. Since a missing wall
is more often a mistake, loading warns (:class:`~qadasim.errors.QadasimWarning`) when the ply/obj
meshes of the room, joined, leave open edges (:func:`room_xml_gaps`; rooms with other shapes or
transforms are not judged). What this check cannot see (an unknown BSDF plugin, say) fails in
the ray tracer's guarded ``mi.load_file``, as one line naming the file.

Errors are ``ValueError`` in one line naming the file and the reason (pydantic turns them into
the key's error).
"""
from __future__ import annotations

import hashlib
import os
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import QadasimWarning

__all__ = ["check_mesh_file", "check_aperture_mesh", "aperture_mesh_opening", "check_room_xml", "room_xml_gaps", "XML_SHAPES", "mesh_bounds", "mesh_contains", "xml_references", "scene_files", "file_hash", "MESH_SUFFIXES"]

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


#: Mitsuba 3's shape plugins a room XML may use
XML_SHAPES = ("ply", "obj", "serialized", "rectangle", "cube", "sphere", "disk", "cylinder", "shapegroup",
              "instance", "bsplinecurve", "linearcurve", "sdfgrid", "ellipsoids", "ellipsoidsmesh")
#: the mesh file a shape plugin reads, by its suffix (Mitsuba reads the content as this format)
XML_MESH_SUFFIX = {"ply": ".ply", "obj": ".obj", "serialized": ".serialized"}
#: number-valued elements whose ``value`` Mitsuba parses as a float (a typo fails only at render)
_XML_FLOATS = ("float", "integer")
#: deepest chain of <include>s followed
MAX_XML_INCLUDES = 32


def _xml_root(path: Path, top: Path) -> ET.Element:
    """The parsed root of one XML file of the room (``top`` is the room XML, named in the errors)."""
    where = f"room XML {str(top)!r}" + ("" if path == top else f" (included {path.name!r})")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"{where}: not well-formed XML ({e})") from None
    except OSError as e:
        raise ValueError(f"{where}: cannot read ({e.strerror})") from None
    if root.tag != "scene":
        raise ValueError(f"{where}: the root element is <{root.tag}>, not <scene>")
    if not re.fullmatch(r"\d+\.\d+\.\d+", root.get("version") or ""):
        raise ValueError(f"{where}: <scene> needs a version attribute such as version=\"3.0.0\", "
                         f"got {root.get('version')!r}")
    return root


def _xml_tree(path: Path, top: Path, chain: tuple[Path, ...] = ()) -> list[tuple[Path, ET.Element]]:
    """(file, root) of the room XML and every file it includes, depth first; an include that is
    missing, includes itself (directly or not) or nests too deep is a ValueError naming it."""
    chain = (*chain, path.resolve())
    root = _xml_root(path, top)
    out = [(path, root)]
    for inc in root.iter("include"):
        name = inc.get("filename") or ""
        f = Path(name) if Path(name).is_absolute() else path.parent / name
        if not name or not f.is_file():
            raise ValueError(f"room XML {str(top)!r}: <include filename={name!r}> names no file (looked in {path.parent})")
        if f.resolve() in chain:
            raise ValueError(f"room XML {str(top)!r}: <include filename={name!r}> includes itself (a cycle through "
                             f"{' → '.join(p.name for p in (*chain, f))})")
        if len(chain) > MAX_XML_INCLUDES:
            raise ValueError(f"room XML {str(top)!r}: includes nest deeper than {MAX_XML_INCLUDES}")
        out += _xml_tree(f, top, chain)
    return out


def _substitute(value: str, defaults: dict[str, str], top: Path) -> str:
    """``$name`` replaced by its ``<default>`` (qadasim passes Mitsuba no parameters)."""
    def sub(m: re.Match) -> str:
        if m.group(1) not in defaults:
            raise ValueError(f"room XML {str(top)!r}: ${m.group(1)} has no <default name={m.group(1)!r} value=…/> "
                             "(qadasim passes the XML no parameters)")
        return defaults[m.group(1)]
    return re.sub(r"\$(\w+)", sub, value)


def check_room_xml(path: str) -> None:
    """Check a Mitsuba room XML without Mitsuba (module docstring), so that what Mitsuba's parser
    would refuse at render time is a one-line error at load naming the file and the fault; an
    open room is a :class:`~qadasim.errors.QadasimWarning` (:func:`room_xml_gaps`)."""
    top = Path(path)
    tree = _xml_tree(top, top)
    els = [(f, el) for f, root in tree for el in root.iter()]
    defaults = {el.get("name"): el.get("value") or "" for _, el in els if el.tag == "default" and el.get("name")}
    ids = {el.get("id") for _, el in els if el.get("id") and el.tag != "ref"}     # a <ref id> names, not defines
    for f, el in els:
        for k, v in el.attrib.items():
            if "$" in v:
                el.set(k, _substitute(v, defaults, top))
        if el.tag == "ref" and el.get("id") not in ids:
            raise ValueError(f"room XML {path!r}: <ref id={el.get('id')!r}> names no object (no element has that id)")
        if el.tag in _XML_FLOATS and el.get("value") is not None:
            try:
                float(el.get("value"))
            except ValueError:
                raise ValueError(f"room XML {path!r}: <{el.tag} name={el.get('name')!r}> has the value "
                                 f"{el.get('value')!r}, not a number") from None
        if el.tag == "emitter":
            raise ValueError(f"room XML {path!r}: holds an <emitter type={el.get('type')!r}>; the light comes from the "
                             "scene's [[leds]] only (remove the emitter)")
    shapes = [(f, el) for f, root in tree for el in root if el.tag == "shape"]
    if not shapes:
        raise ValueError(f"room XML {path!r}: holds no <shape> (a room needs surfaces to reflect light)")
    base = top.parent
    for f, sh in shapes:
        kind = sh.get("type")
        if kind not in XML_SHAPES:
            hint = (" (Mitsuba reads meshes as ply, obj or serialized: convert the STL to PLY, e.g. with trimesh)"
                    if kind in ("stl", "off") else "")
            raise ValueError(f"room XML {path!r}: <shape type={kind!r}> is not a Mitsuba shape{hint}; "
                             f"use one of {', '.join(XML_SHAPES)}")
        if kind in ("shapegroup", "instance"):
            continue
        if kind in XML_MESH_SUFFIX:
            name = next((c.get("value") for c in sh if c.tag == "string" and c.get("name") == "filename"), None)
            if not name:
                raise ValueError(f"room XML {path!r}: <shape type={kind!r}{_id(sh)}> names no filename")
            if Path(name).suffix.lower() != XML_MESH_SUFFIX[kind]:
                raise ValueError(f"room XML {path!r}: <shape type={kind!r}> reads {XML_MESH_SUFFIX[kind]} files, "
                                 f"not {name!r}")
    for name, f in _references(els, base):
        if not f.is_file():
            raise ValueError(f"room XML {path!r}: references {name!r}, which does not exist (looked in {base})")
        if f.suffix.lower() in MESH_SUFFIXES:
            check_mesh_file(str(f), f"mesh {name!r} of room XML")
    for f, sh in shapes:
        if sh.get("type") not in ("shapegroup", "instance") and not any(
                c.tag == "bsdf" or (c.tag == "ref" and c.get("id") in ids) for c in sh):
            raise ValueError(f"room XML {path!r}: <shape type={sh.get('type')!r}{_id(sh)}> has no <bsdf> (Mitsuba "
                             "would make it diffuse with reflectance 0.5 without a word): give it one")
    gaps = room_xml_gaps(shapes, base)
    if gaps:
        warnings.warn(f"room XML {path}: the room is not closed ({gaps}): light that leaves through the gaps "
                      "is lost, as under an open sky (fine if the room is meant to be open)", QadasimWarning,
                      stacklevel=2)


def _id(el: ET.Element) -> str:
    return f" id={el.get('id')!r}" if el.get("id") else ""


def room_xml_gaps(shapes: list[tuple[Path, ET.Element]], base: Path) -> str:
    """Why the room's surfaces do not close it ('' when they do, or when it cannot be told): the
    triangles of its ply/obj meshes, joined (vertices merged to 1 µm), must leave no open edge.
    Shapes of other types, or transforms other than translate/scale/matrix, are not checked."""
    import trimesh

    parts = []
    for f, sh in shapes:
        name = next((c.get("value") for c in sh if c.tag == "string" and c.get("name") == "filename"), None)
        if sh.get("type") not in ("ply", "obj") or not name:
            return ""
        M = _to_world(sh)
        if M is None:
            return ""
        try:
            m = trimesh.load(_find(name, f, base), force="mesh", process=False)
        except Exception:  # noqa: BLE001 — already checked readable; anything else: not told
            return ""
        parts.append(trimesh.Trimesh(m.vertices, m.faces, process=False).apply_transform(M))
    mesh = trimesh.util.concatenate(parts)
    mesh.merge_vertices(digits_vertex=6)
    open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
    return f"{open_edges} open edges" if open_edges else ""


def _to_world(sh: ET.Element) -> np.ndarray | None:
    """The shape's ``to_world`` as a 4 × 4 matrix (identity without one); None for a transform
    this check does not read (rotate, lookat)."""
    M = np.eye(4)
    tr = next((c for c in sh if c.tag == "transform" and c.get("name") == "to_world"), None)
    for op in ([] if tr is None else list(tr)):
        T = np.eye(4)
        try:
            if op.tag == "translate":
                T[:3, 3] = [float(op.get(k, 0)) for k in "xyz"]
            elif op.tag == "scale":
                v = op.get("value")
                T[:3, :3] = np.diag([float(v)] * 3 if v is not None else [float(op.get(k, 1)) for k in "xyz"])
            elif op.tag == "matrix":
                T = np.array([float(x) for x in re.split(r"[\s,]+", op.get("value", "").strip())]).reshape(4, 4)
            else:
                return None
        except ValueError:
            return None
        M = T @ M
    return M


def _references(els, base: Path) -> list[tuple[str, Path]]:
    """(name, path) of every file the elements name: ``els`` are (file, element) pairs, a relative
    name looked up next to the file that names it, then next to the room XML (``base``), as
    Mitsuba's file resolver does."""
    out = []
    for f, el in els:
        name = el.get("value") or ""
        if el.tag != "string" or el.get("name") != "filename" or not name:
            continue
        out.append((name, _find(name, f, base)))
    return out


def _find(name: str, f: Path, base: Path) -> Path:
    p = Path(name)
    if p.is_absolute():
        return p
    return f.parent / name if (f.parent / name).is_file() else base / name


def xml_references(path: str) -> list[str]:
    """The files a (valid) room XML names, as paths [str]: the files it includes and the files
    their shapes name (``$name`` taken from its ``<default>``)."""
    top = Path(path)
    tree = _xml_tree(top, top)
    els = [(f, el) for f, root in tree for el in root.iter()]
    defaults = {el.get("name"): el.get("value") or "" for _, el in els if el.tag == "default" and el.get("name")}
    for _, el in els:
        for k, v in el.attrib.items():
            if "$" in v:
                el.set(k, _substitute(v, defaults, top))
    return [str(f) for f, _ in tree[1:]] + [str(f) for _, f in _references(els, top.parent)]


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
