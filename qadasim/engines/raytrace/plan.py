"""What a ray-traced call does, resolved once from the scene, the pose count and the options.

Every choice the tracer makes before it casts a ray is taken here, without Mitsuba, so that the
engine's cost check (:func:`~qadasim.engines.limits.check_raytrace`), the tracer
(:mod:`.tracer`) and its diagnostics (:class:`~qadasim.channel.RaytraceDiagnostics`) read the
same facts:

==================  ===========================================================================
fact                rule
==================  ===========================================================================
orders              ``bounces``: N traces N orders; ``"all"`` (the default in a room) traces
                    ``orders`` of them and the rest as the tail; none in free space
multipath mode      ``"cache"`` (radiance cache; a box room of diffuse materials without meshes)
                    or ``"path"``; ``"auto"``: the cache from 16 poses on (it costs ~2·10⁷ rays
                    per call whatever the pose count)
angular response    ``"table"`` (a receiver with one +z entry face: the housing on), ``"rays"``,
                    or ``"exact"`` (a bare photodiode)
photons             first-bounce photons per LED and replica, with the table in a room of
                    uniform diffuse surfaces (0: none)
replicas            direct and multipath (:data:`REPLICAS` when the options leave them unset)
paths, samples      room paths per pose, direct samples per pose and LED (all replicas)
convex              a bare box: next-event estimation needs no shadow rays
wall margin         a box room's receiver gathers from this far inside the walls
tail orders         path tracing's Russian-roulette tail runs to :func:`tail_orders` vertices,
                    and :func:`cut_bound` states what the cut leaves out
==================  ===========================================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ...channel import RaytraceDiagnostics, Truncation
from ...config import Photodiode, RaytraceOptions, Scene
from ...errors import OptionsError

__all__ = ["Plan", "resolve", "REPLICAS", "cache_applies", "diffuse_materials", "albedo_max", "tail_orders",
           "cut_bound", "MIN_TAIL_ORDERS", "MAX_TAIL_ORDERS"]

#: the roulette tail always reaches this many vertices (the cut of ordinary rooms, ρ ≤ 0.95:
#: ρ^256 < 2e-6, far below any tolerance, so their results do not depend on the rule below)
MIN_TAIL_ORDERS = 256
#: ... and never more: at ρ = 0.999 the 1e-3 bound needs 6906; a path's mean length is
#: (1 − ρ^K)/(1 − ρ) ≤ 1000 vertices whatever K, so the bound costs little more than the cut
MAX_TAIL_ORDERS = 8192

#: replicas (independent randomisations) when the options leave them unset
REPLICAS = {"direct": 4, "multipath": 8}

#: the radiance cache pays off from this many poses (``multipath = "auto"``)
CACHE_POSES = 16

#: a receiver on a wall of a box gathers from this far inside it [m]: from the wall's plane the
#: rays towards it start on it and slip through, losing the wall's light (as the cache's rim nodes)
WALL_MARGIN_M = 1e-3

_DIFFUSE = ("diffuse", "black")


def cache_applies(scene: Scene) -> bool:
    """True for an empty box room (no furniture, windows or doors) whose six materials are all
    diffuse (the radiance cache's room)."""
    return scene.room is not None and scene.room.diffuse_box


def diffuse_materials(scene: Scene) -> bool:
    """True when every surface of the room is uniform diffuse, as far as the scene model tells:
    an XML room's materials are in its file (read by Mitsuba), so it counts as diffuse here."""
    room = scene.room
    if room is None:
        return False
    m = room.materials
    faces = (m.walls, m.ceiling, m.floor) if room.kind == "box" else ()
    return all(x.bsdf in _DIFFUSE for x in (*faces, *(mo.material for mo in (*room.furniture, *room.surfaces))))


def albedo_max(scene: Scene) -> float | None:
    """The largest reflectance of any room surface, as far as the scene model tells [-]; None for
    an XML room (its materials are in its file: the tracer reads them from Mitsuba) and free space."""
    room = scene.room
    if room is None or room.kind != "box":
        return None
    m = room.materials
    mats = (m.walls, m.ceiling, m.floor, *(mo.material for mo in room.meshes))
    return max(0.0 if x.bsdf == "black" else float(x.reflectance) for x in mats)


def cut_bound(rho_max: float | None, orders: int) -> float:
    """What a path cut after ``orders`` vertices leaves out, as a fraction of what it keeps [-].

    Each reflection keeps at most ρ_max of the flux, E_{k+1} ≤ ρ_max·E_k, so the orders beyond K
    carry at most E_K·ρ/(1 − ρ) while the first K carry at least E_K·Σ_j ρ^−j; their ratio is
    ρ^K/(1 − ρ^K). ``inf`` where ρ_max is 1 or unknown (None): nothing bounds the cut."""
    if rho_max is None or rho_max >= 1:
        return math.inf
    r = rho_max ** orders
    return r / (1.0 - r)


def tail_orders(rho_max: float | None, tolerance: float | None) -> int:
    """Vertices of the roulette tail: the fewest whose :func:`cut_bound` meets ``tolerance``,
    between ``MIN_TAIL_ORDERS`` and ``MAX_TAIL_ORDERS`` [-]."""
    if tolerance is None or rho_max is None or rho_max >= 1:
        return MIN_TAIL_ORDERS if rho_max is not None and rho_max < 1 else MAX_TAIL_ORDERS
    if rho_max <= 0:
        return MIN_TAIL_ORDERS
    k = math.ceil(math.log(tolerance / (1.0 + tolerance)) / math.log(rho_max))
    return int(min(max(k, MIN_TAIL_ORDERS), MAX_TAIL_ORDERS))


@dataclass(frozen=True)
class Plan:
    """One call's resolved choices (module table).

    ==================  ==========================================================
    poses               P [-]
    photodiode          a bare photodiode (direct light in closed form)
    orders              orders traced one by one, 0: no multipath [-]
    tail                the orders after them as one term (``bounces = "all"``)
    mode                ``"cache"`` | ``"path"`` | None (no multipath)
    angular             ``"table"`` | ``"rays"`` | ``"exact"`` | None (no multipath)
    samples             direct samples per pose and LED, all replicas (0: closed form) [-]
    paths               room paths per pose, all replicas [-]
    photons             first-bounce photons per LED and replica (0: none) [-]
    direct_replicas     K of the direct light (0: closed form) [-]
    multipath_replicas  K of the multipath (0: none) [-]
    convex              the room is a bare box (no shadow rays)
    wall_margin_m       gathering starts this far inside a box room's walls, or None [m]
    seed, source        the options' seed and source model
    cir_bin_s           delay-bin width [s]
    tolerance           the all-orders truncation bound (``tail``), else None [-]
    ==================  ==========================================================
    """

    poses: int
    photodiode: bool
    orders: int
    tail: bool
    mode: str | None
    angular: str | None
    samples: int
    paths: int
    photons: int
    direct_replicas: int
    multipath_replicas: int
    convex: bool
    wall_margin_m: float | None
    seed: int
    source: str
    cir_bin_s: float
    tolerance: float | None

    @property
    def multipath(self) -> bool:
        """Reflected light is traced."""
        return self.orders > 0

    @property
    def bounces(self) -> int | str:
        """The reflection orders as reported: ``"all"``, or the orders traced."""
        return "all" if self.tail else self.orders

    @property
    def passes(self) -> int:
        """Multipath passes: the orders, and one for the tail [-]."""
        return self.orders + self.tail

    @property
    def table(self) -> bool:
        """Multipath reads the receiver's angular response (a table, or a photodiode's exact one)."""
        return self.angular in ("table", "exact")

    def diagnostics(self, *, variant: str, threads: int, receiver: str, samples: int, paths: int, photons: int,
                    rays_by_scene: dict[str, int], truncation: Truncation | None,
                    time_s: dict[str, float]) -> RaytraceDiagnostics:
        """The run's diagnostics: the plan's choices, with the counts the tracers used."""
        return RaytraceDiagnostics(
            variant=variant, threads=threads, receiver=receiver, source=None if self.photodiode else self.source,
            seed=self.seed, samples=samples, direct_replicas=self.direct_replicas, bounces=self.bounces,
            orders_traced=self.orders, paths_per_pose=paths, photons_per_led=photons,
            multipath_replicas=self.multipath_replicas, multipath_mode=self.mode, angular=self.angular,
            rays_by_scene=rays_by_scene, truncation=truncation, time_s=time_s)


def resolve(scene: Scene, poses: int, o: RaytraceOptions, *, diffuse: bool | None = None) -> Plan:
    """The plan of rendering ``poses`` poses of ``scene`` with ``o`` (module table). ``diffuse``:
    every room surface is uniform diffuse (the tracer passes what Mitsuba loaded; None: from the
    scene model, :func:`diffuse_materials`). Raises OptionsError for a ``multipath = "cache"`` or
    ``angular = "table"`` the scene cannot have."""
    pd = isinstance(scene.receiver, Photodiode)
    room = scene.room
    bounces = o.resolved_bounces(room is not None)
    tail = bounces == "all" and room is not None        # (orders ≥ 1)
    orders = (o.orders if bounces == "all" else bounces) if room is not None else 0
    k_mp = o.replicas or REPLICAS["multipath"]
    mode = angular = None
    photons = 0
    if orders > 0:
        mode = _mode(scene, poses, o.multipath)
        angular = _angular(scene, o.angular)
        diffuse = diffuse_materials(scene) if diffuse is None else diffuse
        if angular != "rays" and diffuse and o.photons > 0:
            photons = -(-o.photons // k_mp)
    box = room is not None and room.kind == "box"
    return Plan(poses=int(poses), photodiode=pd, orders=int(orders), tail=tail, mode=mode,
                angular=angular, samples=0 if pd else o.samples, paths=4 * o.paths, photons=photons,
                direct_replicas=0 if pd else o.replicas or REPLICAS["direct"],
                multipath_replicas=k_mp if orders > 0 else 0, convex=box and not room.furniture,
                wall_margin_m=WALL_MARGIN_M if box else None, seed=o.seed, source=o.source,
                cir_bin_s=o.cir_bin_s, tolerance=o.tolerance if tail else None)


def _mode(scene: Scene, poses: int, multipath: str) -> str:
    applies = cache_applies(scene)
    if multipath == "cache" and not applies:
        raise OptionsError("multipath: 'cache' needs an empty box room (no furniture, windows or doors) of diffuse materials")
    return "cache" if multipath == "cache" or (multipath == "auto" and applies and poses >= CACHE_POSES) \
        else "path"


def _angular(scene: Scene, angular: str) -> str:
    rcv = scene.receiver
    if isinstance(rcv, Photodiode):
        return "exact"
    one_face = rcv.housing.enabled          # the housing closes the sides: the hole is the one +z face
    if angular == "table" and not one_face:
        raise OptionsError("angular: 'table' needs a receiver with one entry face (housing enabled)")
    return "table" if angular != "rays" and one_face else "rays"
