"""Mitsuba scenes: the room (world frame, metres) and the receiver assembly (body frame, mm).

Nothing here runs at import time: every ``mi.*`` object is built by a function, after
:func:`qadasim.engines.raytrace.backend.configure` has chosen the variant.

Room (from ``scene.room``):

* ``kind = "box"``: six inward-facing rectangles — floor z = 0, ceiling z = H, walls at
  x = cx ± sx/2, y = cy ± sy/2 — each with its material's BSDF;
* ``kind = "xml"``: a Mitsuba XML file (its shapes; its emitters, sensors and integrator are
  ignored: the LEDs come from the TOML);
* plus ``room.boxes`` (Mitsuba ``cube`` shapes placed by a ``to_world`` transform, no files;
  two-sided BSDF), ``room.meshes`` (PLY/OBJ furniture, ``scale`` and ``translate_m``; two-sided
  BSDF) and, in a box room, ``room.surfaces`` (windows, doors: a one-sided rectangle 0.1 mm in
  front of its face, named ``<face>_surface_<k>``, so that it is hit before the face).

Materials (:class:`qadasim.config.Material`) map to Mitsuba BSDFs:

==============  ===========================================================================
diffuse         ``diffuse``, reflectance ρ (Lambertian albedo)
roughplastic    ``roughplastic`` (GGX, α = roughness), diffuse_reflectance ρ, specular coat
roughconductor  ``roughconductor`` (GGX, α = roughness), ideal metal scaled by ρ
conductor       ``conductor``, ideal mirror scaled by ρ
black           ``diffuse`` with ρ = 0 (absorbs everything)
==============  ===========================================================================

The LEDs are not part of the room scene: the tracer samples them itself (their intensity
patterns are not Mitsuba emitters). :func:`world_scene` builds a scene with everything placed in
the world — room, receiver at a pose, LEDs as emitters, pad irradiance meters, a camera — for
pictures and for the independent reference (Mitsuba's own ``path`` integrator).
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...config import FACES, Material, Scene
from ...errors import SceneError
from .receiver_mesh import ROLE_PAD, ReceiverAssembly

__all__ = ["bsdf_dict", "box_faces", "room_scene", "diffuse_table", "receiver_scene", "ReceiverScene",
           "to_mi_mesh", "world_scene", "surface_frame", "ROLE_MISS"]

#: role-table value for "no shape" (a miss)
ROLE_MISS = 15


def bsdf_dict(mat: Material) -> dict[str, Any]:
    """Mitsuba BSDF description of a scene material (see the module table)."""
    rho = {"type": "uniform", "value": float(mat.reflectance)}
    if mat.bsdf == "diffuse":
        return {"type": "diffuse", "reflectance": rho}
    if mat.bsdf == "black":
        return {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}}
    if mat.bsdf == "roughplastic":
        return {"type": "roughplastic", "distribution": "ggx", "alpha": float(mat.roughness),
                "diffuse_reflectance": rho}
    if mat.bsdf == "roughconductor":
        return {"type": "roughconductor", "distribution": "ggx", "alpha": float(mat.roughness),
                "material": "none", "specular_reflectance": rho}
    if mat.bsdf == "conductor":
        return {"type": "conductor", "material": "none", "specular_reflectance": rho}
    raise ValueError(f"unknown bsdf {mat.bsdf!r}")


def box_faces(size_m, center_m) -> dict[str, np.ndarray]:
    """4×4 ``to_world`` matrices of the six inward-facing rectangles of a box room [m].

    Mitsuba's rectangle spans [−1, 1]² in local x, y with normal +z; the columns are
    (a·u, b·v, n, c) with u × v = n pointing into the room.
    """
    sx, sy, H = map(float, size_m)
    cx, cy = map(float, center_m)
    X, Y, Z = np.eye(3)
    spec = {  # name: centre, u, v, n, half-size along u, along v
        "floor": ((cx, cy, 0.0), X, Y, Z, sx / 2, sy / 2),
        "ceiling": ((cx, cy, H), X, -Y, -Z, sx / 2, sy / 2),
        "wall_xmin": ((cx - sx / 2, cy, H / 2), Y, Z, X, sy / 2, H / 2),
        "wall_xmax": ((cx + sx / 2, cy, H / 2), Z, Y, -X, H / 2, sy / 2),
        "wall_ymin": ((cx, cy - sy / 2, H / 2), Z, X, Y, H / 2, sx / 2),
        "wall_ymax": ((cx, cy + sy / 2, H / 2), X, Z, -Y, sx / 2, H / 2),
    }
    out = {}
    for name, (c, u, v, n, a, b) in spec.items():
        assert np.allclose(np.cross(u, v), n)
        M = np.eye(4)
        M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = a * u, b * v, n, c
        out[name] = M
    return out


def surface_frame(f, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """4×4 ``to_world`` of a window's or door's rectangle (:class:`qadasim.config.Surface`) in the box
    room ``lo`` … ``hi`` [m]: the columns (a·u, b·v, n, c) as :func:`box_faces`, n into the room."""
    c, half, n = f.rectangle(lo, hi)
    _, _, (iu, iv) = FACES[f.face]
    u, v = np.eye(3)[iu], np.eye(3)[iv]
    if np.dot(np.cross(u, v), n) < 0:       # keep u × v = n: the rectangle faces the room
        u, v = v, u
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = half @ u * u, half @ v * v, n, c
    return M


def load_room_xml(path: str):
    """The room XML through Mitsuba's own parser, in a guarded step: what the load-time check
    (:func:`~qadasim.config.files.check_room_xml`) cannot see is one line naming the file, not a
    parser traceback."""
    try:
        return mi.load_file(path)
    except RuntimeError as e:
        lines = [l.strip() for l in str(e).splitlines() if l.strip()]
        why = lines[-1] if lines else type(e).__name__
        raise SceneError(f"room XML {path!r}: Mitsuba cannot load it: {why[:300]}") from None


def _room_shapes(scene: Scene) -> dict[str, Any]:
    room = scene.room
    shapes: dict[str, Any] = {}
    if room.kind == "box":
        mats = room.materials
        for name, M in box_faces(room.size_m, room.center_m).items():
            mat = mats.floor if name == "floor" else mats.ceiling if name == "ceiling" else mats.walls
            shapes[name] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(M), "bsdf": bsdf_dict(mat)}
    else:
        xml = load_room_xml(str(room.xml))
        for k, s in enumerate(xml.shapes()):
            shapes[f"xml_{k}_{s.id()}"] = s
    if room.kind == "box":
        lo, hi = room.bounds()
        for k, f in enumerate(room.surfaces):
            shapes[f"{f.face}_surface_{k}"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(surface_frame(f, lo, hi)),
                                                "bsdf": bsdf_dict(f.material)}
    for k, b in enumerate(room.boxes):
        # Mitsuba's cube spans [−1, 1]³: scaled to half the edges, turned about z, moved to the centre
        T = mi.ScalarTransform4f().translate(list(b.center_m)).rotate([0, 0, 1], float(b.yaw_deg)) \
            .scale([s / 2 for s in b.size_m])
        shapes[f"box_{k}"] = {"type": "cube", "to_world": T,
                              "bsdf": {"type": "twosided", "bsdf": bsdf_dict(b.material)}}
    for k, mo in enumerate(room.meshes):
        path = Path(mo.file)
        T = mi.ScalarTransform4f().translate(list(mo.translate_m)).scale(float(mo.scale))
        shapes[f"mesh_{k}"] = {"type": "obj" if path.suffix.lower() == ".obj" else "ply",
                               "filename": str(path), "to_world": T,
                               "bsdf": {"type": "twosided", "bsdf": bsdf_dict(mo.material)}}
    return shapes


_ROOM_CACHE: dict[tuple, Any] = {}


def room_scene(scene: Scene):
    """The room as an ``mi.Scene`` in the world frame [m], or None in free space (cached)."""

    if scene.room is None:
        return None
    key = (mi.variant(), scene.room.model_dump_json())
    if key not in _ROOM_CACHE:
        if len(_ROOM_CACHE) > 4:
            _ROOM_CACHE.clear()
        # optimize=False keeps the six faces separate shapes (the radiance cache maps them)
        _ROOM_CACHE[key] = mi.load_dict({"type": "scene", **_room_shapes(scene)}, optimize=False)
    return _ROOM_CACHE[key]


def _diffuse_albedo(bsdf) -> tuple[float, bool] | None:
    """(ρ, two-sided) of a Mitsuba diffuse BSDF with a uniform reflectance (or twosided of one)."""

    text = str(bsdf)
    params = mi.traverse(bsdf)
    if text.startswith("SmoothDiffuse") and "reflectance.value" in params:
        return float(np.ravel(params["reflectance.value"])[0]), False
    if text.startswith("TwoSided") and "SmoothDiffuse" in text:
        for k in ("brdf_0.reflectance.value", "nested_bsdf.reflectance.value"):
            if k in params and "UniformSpectrum" in text:
                return float(np.ravel(params[k])[0]), True
    return None


def diffuse_table(room):
    """Per-shape (ρ, two-sided) lookup tables when every room BSDF is uniform diffuse, else None.

    Returns ``(rho, two_sided)`` as ``mi.Float``/``mi.Bool`` indexed by shape id (0 = no shape):
    the multipath tracer then evaluates ρ/π·cos θ itself instead of through BSDF virtual calls
    (several times faster on the CPU).
    """

    if room is None:
        return None
    rows = {}
    for sh in room.shapes():
        alb = _diffuse_albedo(sh.bsdf())
        if alb is None:
            return None
        rows[int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh))[0])] = alb
    n = max(rows) + 1
    rho = np.zeros(n, np.float32)
    two = np.zeros(n, bool)
    for k, (r, t) in rows.items():
        rho[k], two[k] = r, t
    return mi.Float(rho), mi.Bool(two)


# --------------------------------------------------------------------------- receiver
def to_mi_mesh(name: str, mesh, bsdf: dict | None = None):
    """An ``mi.Mesh`` from a trimesh (positions and faces copied, no normals: flat shading)."""

    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(name, len(mesh.vertices), len(mesh.faces), props)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(np.asarray(mesh.vertices, np.float32).ravel())
    p["faces"] = mi.UInt32(np.asarray(mesh.faces, np.uint32).ravel())
    p.update()
    return m


@dataclass
class ReceiverScene:
    """Receiver assembly loaded in Mitsuba (body frame, mm).

    ==========  ==============================================================
    scene       ``mi.Scene`` of the parts, loaded with ``optimize=False``
    roles       ``mi.UInt32`` table: shape id → role (ROLE_* of receiver_mesh;
                :data:`ROLE_MISS` for id 0, i.e. no hit)
    assembly    the :class:`~qadasim.engines.raytrace.receiver_mesh.ReceiverAssembly`
    occluders   ``mi.Scene`` of the parts without the pads (plate, housing, window):
                the tracer's default lands rays on the exact pad outline in the
                diode plane instead of on the pad meshes (faster queries)
    occ_roles   role table of ``occluders``
    ==========  ==============================================================
    """

    scene: Any
    roles: Any
    assembly: ReceiverAssembly
    occluders: Any
    occ_roles: Any


def receiver_scene(assembly: ReceiverAssembly) -> ReceiverScene:
    """Load the assembly's parts as separate Mitsuba shapes and build the role table."""

    def load(parts):
        shapes = {name: to_mi_mesh(name, m) for name, m in parts.items()}
        sc = mi.load_dict({"type": "scene", **shapes}, optimize=False)
        ids = {s.id(): int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) for s in sc.shapes()}
        table = np.full(max(ids.values(), default=0) + 1, ROLE_MISS, np.uint32)
        for name, sid in ids.items():
            table[sid] = assembly.roles[name]
        return sc, table

    sc, table = load(assembly.parts)
    if sorted(int(r) for r in table if ROLE_PAD <= r < ROLE_PAD + 4) != [2, 3, 4, 5]:
        raise RuntimeError("receiver_scene: the four pads did not load as separate shapes")
    occ, occ_table = load({k: m for k, m in assembly.parts.items()
                           if not ROLE_PAD <= assembly.roles[k] < ROLE_PAD + 4})
    return ReceiverScene(scene=sc, roles=mi.UInt32(table), assembly=assembly, occluders=occ,
                         occ_roles=mi.UInt32(occ_table))


# --------------------------------------------------------------------------- world (pictures, reference)
def world_scene(scene: Scene, R: np.ndarray, t: np.ndarray, assembly: ReceiverAssembly, *,
                led_radius_m: float = 1e-3, pad_meters: bool = False, receiver_scale: float = 1.0,
                camera: dict | None = None, led_markers_m: float = 0.0, ambient: float = 0.0,
                extra: dict | None = None, omit: tuple[str, ...] = ()):
    """Everything placed in the world frame [m], for Mitsuba's own integrators.

    ================  ==============================================================
    scene             the qadasim Scene (room, LEDs)
    R, t              receiver pose: body→world rotation, aperture centre [m]
    assembly          receiver meshes (body frame, mm); black (absorbing) surfaces, but
                      a reflective hood (two-sided diffuse: only its inner faces see the hole)
    led_radius_m      LEDs as one-sided discs of this radius facing their pointing
                      direction with an ``area`` emitter of radiance P/(πA): a
                      Lambertian (m = 1) source of power P [m]
    pad_meters        attach an ``irradiancemeter`` (1×1 film) to each pad; the
                      scene's sensors are then Q1..Q4 in order
    receiver_scale    draw the receiver this many times larger (pictures only)
    camera            a Mitsuba sensor dict to add (pictures)
    led_markers_m     radius of extra glowing spheres at the LEDs (pictures) [m]
    ambient           radiance of a ``constant`` environment emitter (pictures)
    omit              room faces to leave out (a cut-away view), e.g. ``("wall_xmax",)``,
                      with the windows and doors on them
    ================  ==============================================================

    Only Lambertian m = 1 patterns are represented exactly by the disc emitters. The meshes go
    through PLY files in a temporary folder because Mitsuba attaches sensors to file shapes.
    """

    d: dict[str, Any] = {"type": "scene"}
    if scene.room is not None:
        d.update({k: v for k, v in _room_shapes(scene).items() if k.split("_surface_")[0] not in omit})
    tmp = Path(tempfile.mkdtemp(prefix="qadasim-world-"))
    M = np.eye(4)
    M[:3, :3] = np.asarray(R, float) * 1e-3 * receiver_scale
    M[:3, 3] = np.asarray(t, float)
    black = {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}}
    for name, mesh in assembly.parts.items():
        f = tmp / f"{name}.ply"
        mesh.export(f)
        sd: dict[str, Any] = {"type": "ply", "filename": str(f), "to_world": mi.ScalarTransform4f(M),
                              "face_normals": True}
        if name == "window":
            sd["bsdf"] = {"type": "dielectric", "int_ior": float(assembly.window_n or 1.5), "ext_ior": 1.0}
        elif name == "hood" and assembly.hood_reflectance > 0:
            sd["bsdf"] = {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
                "type": "uniform", "value": float(assembly.hood_reflectance)}}}
        elif name.startswith("pad"):
            sd["bsdf"] = {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}}
            if pad_meters:
                sd["sensor"] = {"type": "irradiancemeter",
                                "film": {"type": "hdrfilm", "width": 1, "height": 1,
                                         "pixel_format": "luminance", "rfilter": {"type": "box"}}}
        else:
            sd["bsdf"] = {"type": "twosided", "bsdf": black}
        d[f"rcv_{name}"] = sd
    for k, led in enumerate(scene.leds):
        if led_radius_m > 0:
            n = np.asarray(led.pointing, float)
            area = np.pi * led_radius_m**2
            T = mi.ScalarTransform4f().look_at(origin=led.position_m, target=list(led.position + n),
                                               up=[0, 1, 0] if abs(n[1]) < 0.9 else [1, 0, 0])
            d[f"led_{k}"] = {"type": "disk", "to_world": T @ mi.ScalarTransform4f().scale(led_radius_m),
                             "emitter": {"type": "area", "radiance": {"type": "uniform",
                                                                      "value": led.power_w / (np.pi * area)}},
                             "bsdf": black}
        if led_markers_m > 0:
            d[f"marker_{k}"] = {"type": "sphere", "center": list(led.position_m), "radius": led_markers_m,
                                "emitter": {"type": "area", "radiance": {"type": "uniform", "value": 50.0}}}
    if ambient > 0:
        d["ambient"] = {"type": "constant", "radiance": {"type": "uniform", "value": float(ambient)}}
    if camera is not None:
        d["camera"] = camera
    if extra:
        d.update(extra)
    return mi.load_dict(d, optimize=False)
