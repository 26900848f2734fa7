"""The receiver and the room on the device, built once per call and shared by every stage.

==========  ==========================================================================
object      holds
==========  ==========================================================================
Receiver    the QADA's traced assembly (:class:`~.scenes.ReceiverScene`) and its angular
            tables (one per replica), or a bare photodiode's exact response; the entry faces
Room        the room's ``mi.Scene`` (None in free space), its diffuse table, a box's bounds;
            the intersection that the tracers share (lit-side normal and albedo)
==========  ==========================================================================
"""
from __future__ import annotations

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...config import Photodiode, Scene
from ...errors import SceneError
from .angular import AngularTable, PhotodiodeResponse, build_table
from .receiver_mesh import EntryFace, build_receiver
from .scenes import diffuse_table, receiver_scene, room_scene

__all__ = ["Receiver", "Room"]


class Receiver:
    """The receiver on the device.

    ==========  ==========================================================
    rs          :class:`~.scenes.ReceiverScene` of the QADA, or None (photodiode)
    response    :class:`~.angular.PhotodiodeResponse` (exact), or None (QADA)
    faces       entry faces (:class:`~.receiver_mesh.EntryFace`) [mm]
    quadrants   Q: pads (4), or the photodiode's one element
    ==========  ==========================================================
    """

    def __init__(self, rcv):
        if isinstance(rcv, Photodiode):
            self.rs = None
            self.response = PhotodiodeResponse(rcv.area_mm2, np.radians(rcv.fov_deg))
        else:
            self.rs = receiver_scene(build_receiver(rcv))
            self.response = None
        self.faces: list[EntryFace] = self.response.entry if self.rs is None else self.rs.assembly.entry
        self.quadrants = 1 if self.rs is None else 4

    def table(self, seed: int, replica: int) -> AngularTable | PhotodiodeResponse:
        """The angular response A_j(ω) of one replica: a traced table (its rays in ``.rays``), or
        the photodiode's exact one."""
        return self.response if self.rs is None else build_table(self.rs, seed=seed, replica=replica)


#: the largest room the tracer takes [m]: its diagonal sizes the delay bins and bounds every segment
MAX_EXTENT_M = 1e4


def _check_extent(room, scene: Scene) -> None:
    """SceneError naming the room when its loaded geometry is not finite or absurdly large (an XML
    room scaled by 1e30 or NaN: the delay bins would be NaN or beyond any memory)."""
    bb = room.bbox()
    lo, hi = np.asarray(bb.min, float), np.asarray(bb.max, float)
    d = float(np.linalg.norm(hi - lo)) if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) else np.nan
    if not d <= MAX_EXTENT_M:
        where = scene.room.xml if scene.room is not None and scene.room.xml else "the room"
        raise SceneError(f"room: {where} spans {d:.3g} m (its bounding box {lo.tolist()} … {hi.tolist()}); "
                         f"a room is finite and at most {MAX_EXTENT_M:g} m across")


class Room:
    """The room on the device.

    ==========  ==========================================================
    scene       ``mi.Scene`` (world, m), or None in free space
    diffuse     :func:`~.scenes.diffuse_table` (ρ, two-sided per shape), or None
                (then Mitsuba's BSDF ``eval``/``sample`` are called)
    bounds      (lo, hi) corners of a box room [m], or None
    ==========  ==========================================================
    """

    def __init__(self, scene: Scene):
        self.scene = room_scene(scene)
        if self.scene is not None:
            _check_extent(self.scene, scene)
        self.diffuse = diffuse_table(self.scene)
        self.bounds = scene.room.bounds() if scene.room is not None and scene.room.kind == "box" else None

    @property
    def extent(self) -> float:
        """Diagonal of the room's bounding box [m] (bounds every segment inside it)."""
        bb = self.scene.bbox()
        return float(np.linalg.norm(np.asarray(bb.max, float) - np.asarray(bb.min, float)))

    def inside(self, t: np.ndarray, margin: float | None) -> np.ndarray:
        """Points ``t`` (…, 3) moved ``margin`` inside a box room's walls [m] (unchanged otherwise)."""
        if self.bounds is None or margin is None:
            return t
        lo, hi = self.bounds
        return np.clip(t, lo + margin, hi - margin)

    def surface(self, ray, active):
        """Intersect the room: (si, lit-side normal, albedo ρ, None) in a uniform diffuse room
        (ρ/π cos θ is then evaluated by the caller, no BSDF virtual calls), else (si, normal,
        None, BSDF)."""
        if self.diffuse is not None:
            si = self.scene.ray_intersect(ray, mi.RayFlags.Minimal, False, active)
            sid = dr.reinterpret_array(mi.UInt32, si.shape)
            rho = dr.gather(mi.Float, self.diffuse[0], sid, active)
            two = dr.gather(mi.Bool, self.diffuse[1], sid, active)
            facing = dr.dot(si.n, ray.d) < 0
            nrm = dr.select(facing, si.n, -si.n)
            rho = dr.select(facing | two, rho, 0.0)      # back of a one-sided surface absorbs
            return si, nrm, rho, None
        si = self.scene.ray_intersect(ray, active)
        return si, si.n, None, si.bsdf(ray)
