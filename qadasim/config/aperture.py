"""The hole in the aperture plate: a small family of shapes, one class each (as Optiland's apertures).

==========  ===================  =================================================================
shape       class                the hole
==========  ===================  =================================================================
square      :class:`SquareHole`  side ``side_mm``, turned by ``rotation_deg`` (the default)
round       :class:`RoundHole`   a circular hole of ``diameter_mm``
chamfer     :class:`ChamferHole` a conical hole: ``diameter_mm`` on top, ``diameter_mm + 2·chamfer_mm``
                                 at the bottom of a plate ``thickness_mm`` thick (a negative chamfer
                                 narrows towards the diode)
polygon     :class:`PolygonHole` any convex outline ``vertices_mm`` (body x, y about the hole's
                                 centre, counter-clockwise)
mesh        :class:`MeshHole`    a PLY/OBJ plate (ray tracer only), ``side_mm`` its nominal size
==========  ===================  =================================================================

Every shape shares the plate: ``height_mm`` (diode plane to the plate's mid-plane),
``thickness_mm``, ``rotation_deg``, ``offset_mm`` (hole centre vs diode centre) and
``plate_side_mm``. Each shape owns what the rest of qadasim asks of a hole, so a new shape is one
class here (and :func:`register_shape`):

=================  ==============================================================================
member             what it is
=================  ==============================================================================
side               its nominal size [m]: the side of a square, the diameter of a round hole (the
                   checks against the diode)
eq3_side           the side of the square whose eq.-(3) slope near the centre it has [m]: its area
                   over its chord through the centre (a square's side, π·d/4 for a round hole): the
                   calibration's default l
size_key           the key of its size (``side_mm``, ``diameter_mm``): design sweeps, tolerances
extent_mm          its width along the body axes [mm] (a hood flush with it has this inner side)
reach              the farthest point of its outline from its centre [m]
open_area          the area light passes at normal incidence [m²] (ambient light)
analytic           whether the analytic model draws it exactly (the outline is known)
axis_aligned       whether the analytic model's rectangle closed form applies
outline()          (K, 2) counter-clockwise outline on top of the plate, or at its bottom [m]
                   (the analytic model's polygon)
mesh_outline()     the same at a mesh resolution [mm] (the ray tracer's plate)
entry_square_mm()  the square (corner, two edges) [mm] that every ray into the hole crosses
plate_rotation     the plate's turn about the body z axis [rad]
as_square()        the square hole of the same nominal side (passes at least as much light)
=================  ==============================================================================
"""
from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from .base import Strict
from .files import check_aperture_mesh
from .paths import resolve_file
from .types import Finite, Vec2
from .units import DEG, MM

__all__ = ["Aperture", "SquareHole", "RoundHole", "ChamferHole", "PolygonHole", "MeshHole", "APERTURE_SHAPES",
           "register_shape", "parse_aperture", "ROUND_SEGMENTS", "disc_polygon"]

#: polygon vertices of a round hole in the analytic model (area-preserving; the spot area is then
#: exact and its outline within 0.05 % of the circle's radius)
ROUND_SEGMENTS = 64


def disc_polygon(diameter: float, n: int = ROUND_SEGMENTS) -> np.ndarray:
    """(n, 2) CCW n-gon with the area of a disc of ``diameter`` [its unit]."""
    d = 2 * np.pi / n
    r = 0.5 * diameter * np.sqrt(d / np.sin(d))
    a = np.arange(n) * d
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def _mesh_disc(diameter: float, segments: int) -> np.ndarray:
    """(segments, 2) CCW polygon with the area of a disc of ``diameter`` [mm] (the meshed hole)."""
    d = 2 * math.pi / segments
    r = 0.5 * diameter * math.sqrt(d / math.sin(d))
    a = np.arange(segments) * d
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


class Aperture(Strict):
    """The plate and its hole: what every shape shares (module docstring). Not used directly."""

    shape: str
    height_mm: Finite = Field(2.55, gt=0, description="diode plane to the plate's mid-plane")
    thickness_mm: Finite = Field(0.0, ge=0)
    rotation_deg: Finite = 0.0
    offset_mm: Vec2 = (0.0, 0.0)
    plate_side_mm: Finite = Field(12.0, gt=0, description="outer size of the plate (ray tracer)")

    analytic: ClassVar[bool] = True
    size_key: ClassVar[str] = "side_mm"

    @model_validator(mode="after")
    def _plate(self) -> "Aperture":
        if self.thickness_mm >= 2 * self.height_mm:
            raise ValueError("thickness_mm: the plate would reach the diode (needs thickness < 2·height)")
        if 0.5 * self.extent_mm >= 0.5 * self.plate_side_mm:
            raise ValueError(f"{self.size_key}: the hole must fit in the plate (plate_side_mm)")
        if max(abs(self.offset_mm[0]), abs(self.offset_mm[1])) + 0.5 * self.extent_mm >= 0.5 * self.plate_side_mm:
            raise ValueError(f"offset_mm: the hole offset by {list(self.offset_mm)} mm reaches beyond the "
                             f"plate (plate_side_mm = {self.plate_side_mm})")
        return self

    # ---- the plate, SI
    @property
    def height(self) -> float:
        return self.height_mm * MM

    @property
    def thickness(self) -> float:
        return self.thickness_mm * MM

    @property
    def rotation(self) -> float:
        return self.rotation_deg * DEG

    @property
    def offset(self) -> np.ndarray:
        return np.asarray(self.offset_mm, float) * MM

    @property
    def plate_rotation(self) -> float:
        """The plate's turn about the body z axis [rad] (it turns with a square hole)."""
        return 0.0

    # ---- what a shape answers
    @property
    def side(self) -> float:
        """The nominal side l [m] (eq. (3)'s scale)."""
        raise NotImplementedError

    @property
    def eq3_side(self) -> float:
        """The side of the square with this hole's eq.-(3) slope near the centre [m]: a spot shifted by
        s changes p by 2·s·chord/area (the chord through the centre, gap-free), a square's 2·s/l;
        the smaller opening (top or bottom) lets the light through, the x and y chords averaged."""
        o = min((self.outline(b) for b in (False, True)), key=_area)
        return _area(o) / (0.5 * (_chord(o, 0) + _chord(o, 1)))

    @property
    def extent_mm(self) -> float:
        """Width of the outline along the body axes [mm]."""
        o = self.mesh_outline(256)
        return float(2 * np.max(np.abs(o)))

    @property
    def reach(self) -> float:
        """Farthest point of the outline (top or bottom) from the hole's centre [m]."""
        return float(max(np.max(np.hypot(*self.outline(b).T)) for b in (False, True)))

    @property
    def open_area(self) -> float:
        """The area light passes at normal incidence: the smaller of the top and bottom openings [m²]."""
        return min(_area(self.outline(False)), _area(self.outline(True)))

    @property
    def axis_aligned(self) -> bool:
        """Whether the hole is an unturned square (the analytic model's rectangle closed form)."""
        return False

    def outline(self, bottom: bool = False) -> np.ndarray:
        """(K, 2) CCW outline in the body frame about the hole's centre [m], on top of the plate or
        at its ``bottom``."""
        raise NotImplementedError

    def mesh_outline(self, segments: int, bottom: bool = False) -> np.ndarray:
        """The outline at ``segments`` vertices where it is curved [mm] (the ray tracer's plate)."""
        return self.outline(bottom) / MM

    def entry_square_mm(self, segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Corner (2,), edges e1, e2 (2,) [mm] of the square every ray into the hole crosses, and its
        lift above the plate's top face [mm] (the ray tracer's entry face)."""
        r = max(float(np.max(np.abs(self.mesh_outline(segments, b)))) for b in (False, True)) + 1e-3
        return np.array([-r, -r]), np.array([2 * r, 0.0]), np.array([0.0, 2 * r]), 1e-6

    def as_square(self) -> "SquareHole":
        """The square hole of the same nominal side and plate (at least as much light as this one)."""
        common = {k: getattr(self, k) for k in Aperture.model_fields if k != "shape"}
        return SquareHole(**common, side_mm=self.side / MM)


def _chord(poly: np.ndarray, axis: int) -> float:
    """Length of the chord of a convex polygon through its centre (0, 0), across ``axis`` (0: the
    chord along y at x = 0) [its unit]."""
    a, b = poly[:, axis], poly[:, 1 - axis]
    a2, b2 = np.roll(a, -1), np.roll(b, -1)
    cross = (a <= 0) != (a2 <= 0)                     # edges that cross the line a = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, a / (a - a2), np.nan)
    y = (b + t * (b2 - b))[cross]
    return float(y.max() - y.min()) if y.size >= 2 else 0.0


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


class SquareHole(Aperture):
    """A square hole of side ``side_mm`` turned by ``rotation_deg``; the plate turns with it."""

    shape: Literal["square"] = "square"
    side_mm: Finite = Field(2.75, gt=0)

    @model_validator(mode="after")
    def _diagonal(self) -> "SquareHole":
        if self.plate_side_mm <= self.side_mm * math.sqrt(2):
            raise ValueError("plate_side_mm: must exceed the hole's diagonal")
        return self

    @property
    def side(self) -> float:
        return self.side_mm * MM

    @property
    def extent_mm(self) -> float:
        r = math.radians(self.rotation_deg)
        return self.side_mm * (abs(math.cos(r)) + abs(math.sin(r)))

    @property
    def reach(self) -> float:
        return self.side / np.sqrt(2)

    @property
    def eq3_side(self) -> float:
        return self.side

    @property
    def open_area(self) -> float:
        return self.side ** 2

    @property
    def axis_aligned(self) -> bool:
        return self.rotation == 0

    @property
    def plate_rotation(self) -> float:
        return self.rotation

    def outline(self, bottom: bool = False) -> np.ndarray:
        h = 0.5 * self.side
        sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        return sq @ np.array([[c, s], [-s, c]])

    def mesh_outline(self, segments: int, bottom: bool = False) -> np.ndarray:
        h = 0.5 * self.side_mm
        sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return sq @ np.array([[c, s], [-s, c]])  # row p → Rot(+rotation) p, as outline()

    def entry_square_mm(self, segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        e1, e2 = self.side_mm * np.array([c, s]), self.side_mm * np.array([-s, c])
        return -0.5 * (e1 + e2), e1, e2, 0.0


class RoundHole(Aperture):
    """A circular hole of ``diameter_mm`` (drawn as an area-preserving polygon: the analytic model's
    :data:`ROUND_SEGMENTS`-gon, the ray tracer's finer mesh)."""

    shape: Literal["round"] = "round"
    diameter_mm: Finite = Field(gt=0, description="hole diameter (on top of the plate) [mm]")
    size_key: ClassVar[str] = "diameter_mm"

    @property
    def bottom_diameter_mm(self) -> float:
        """The hole's diameter at the bottom of the plate [mm]."""
        return self.diameter_mm

    @property
    def diameter(self) -> float:
        """Hole diameter on top [m]."""
        return self.diameter_mm * MM

    @property
    def bottom_diameter(self) -> float:
        """Hole diameter at the bottom of the plate [m]."""
        return self.bottom_diameter_mm * MM

    @property
    def side(self) -> float:
        return self.diameter

    @property
    def extent_mm(self) -> float:
        return max(self.diameter_mm, self.bottom_diameter_mm)

    @property
    def reach(self) -> float:
        return 0.5 * max(self.diameter, self.bottom_diameter)

    @property
    def eq3_side(self) -> float:
        return math.pi / 4 * min(self.diameter, self.bottom_diameter)

    @property
    def open_area(self) -> float:
        return math.pi / 4 * min(self.diameter, self.bottom_diameter) ** 2

    def outline(self, bottom: bool = False) -> np.ndarray:
        return disc_polygon(self.bottom_diameter if bottom else self.diameter)

    def mesh_outline(self, segments: int, bottom: bool = False) -> np.ndarray:
        return _mesh_disc(self.bottom_diameter_mm if bottom else self.diameter_mm, segments)

    def entry_square_mm(self, segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        d = 2 * math.pi / segments
        r = 0.5 * self.diameter_mm * math.sqrt(d / math.sin(d)) + 1e-3
        return np.array([-r, -r]), np.array([2 * r, 0.0]), np.array([0.0, 2 * r]), 1e-6


class ChamferHole(RoundHole):
    """A conical hole: ``diameter_mm`` on top, ``diameter_mm + 2·chamfer_mm`` at the bottom of a plate
    ``thickness_mm`` > 0 thick."""

    shape: Literal["chamfer"] = "chamfer"
    chamfer_mm: Finite = Field(0.0, description="radial widening from top to bottom [mm]")

    @model_validator(mode="after")
    def _cone(self) -> "ChamferHole":
        if self.thickness_mm <= 0:
            raise ValueError("thickness_mm: a chamfered hole needs a plate thickness > 0")
        if self.diameter_mm + 2 * self.chamfer_mm <= 0:
            raise ValueError("chamfer_mm: the bottom diameter diameter_mm + 2·chamfer_mm must be > 0")
        return self

    @property
    def bottom_diameter_mm(self) -> float:
        return self.diameter_mm + 2 * self.chamfer_mm


class PolygonHole(Aperture):
    """Any convex hole: its outline ``vertices_mm`` [mm] (body x, y about the hole's centre,
    counter-clockwise, turned by ``rotation_deg``); ``side_mm`` its nominal side (default: the
    side of the square of the same area)."""

    shape: Literal["polygon"] = "polygon"
    vertices_mm: list[Vec2] = Field(min_length=3, max_length=256)
    side_mm: Finite | None = Field(None, gt=0, description="nominal side [mm] (default: √area)")

    @model_validator(mode="after")
    def _convex(self) -> "PolygonHole":
        v = np.asarray(self.vertices_mm, float)
        e = np.roll(v, -1, axis=0) - v
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        if not np.all(cross > 0):
            raise ValueError("vertices_mm: the outline must be convex and counter-clockwise, without repeated "
                             "or collinear vertices")
        if not np.all(e[:, 0] * -v[:, 1] - e[:, 1] * -v[:, 0] > 0):
            raise ValueError("vertices_mm: the outline must contain the hole's centre (0, 0) (the vertices are "
                             "about the centre, which offset_mm places over the diode)")
        return self

    @property
    def side(self) -> float:
        return (self.side_mm if self.side_mm is not None else math.sqrt(_area(np.asarray(self.vertices_mm)))) * MM

    def outline(self, bottom: bool = False) -> np.ndarray:
        v = np.asarray(self.vertices_mm, float) * MM
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        return v @ np.array([[c, s], [-s, c]])


class MeshHole(Aperture):
    """A plate from a PLY/OBJ file in the body frame [mm] (the ray tracer only); ``side_mm`` is the
    hole's nominal side (eq. (3)'s default scale, the automatic gain's stand-in square) and
    ``open_area_mm2`` its open area (default: side²)."""

    shape: Literal["mesh"] = "mesh"
    mesh: str = Field(description="PLY/OBJ of the plate in body frame [mm]")
    side_mm: Finite = Field(2.75, gt=0, description="nominal side of the hole [mm]")
    open_area_mm2: Finite | None = Field(None, gt=0, description="open area of the hole [mm²] (default side²)")
    analytic: ClassVar[bool] = False

    @field_validator("mesh")
    @classmethod
    def _resolve(cls, v: str, info: ValidationInfo) -> str:
        path = resolve_file(v, info.context, "aperture mesh")
        check_aperture_mesh(path, "aperture mesh")   # a plate with an opening, in mm (issue 23)
        return path

    @property
    def side(self) -> float:
        return self.side_mm * MM

    @property
    def extent_mm(self) -> float:
        return self.side_mm

    @property
    def eq3_side(self) -> float:
        return self.side

    @property
    def reach(self) -> float:
        return self.side / np.sqrt(2)

    @property
    def open_area(self) -> float:
        return (self.open_area_mm2 if self.open_area_mm2 is not None else self.side_mm ** 2) * MM * MM

    def outline(self, bottom: bool = False) -> np.ndarray:
        raise ValueError("receiver.aperture.shape: a mesh hole has no analytic outline (ray tracer only)")

    def mesh_outline(self, segments: int, bottom: bool = False) -> np.ndarray:
        return self.outline(bottom)


#: the shapes by name (``receiver.aperture.shape``); :func:`register_shape` adds one
APERTURE_SHAPES: dict[str, type[Aperture]] = {c.model_fields["shape"].default: c for c in (
    SquareHole, RoundHole, ChamferHole, PolygonHole, MeshHole)}


def register_shape(cls: type[Aperture]) -> type[Aperture]:
    """Add an aperture shape (a subclass of :class:`Aperture` whose ``shape`` field defaults to its
    name); usable as a class decorator."""
    if not (isinstance(cls, type) and issubclass(cls, Aperture)) or not isinstance(
            cls.model_fields["shape"].default, str):
        raise TypeError("register_shape: needs an Aperture subclass with a default shape name")
    APERTURE_SHAPES[cls.model_fields["shape"].default] = cls
    return cls


def parse_aperture(v: Any, handler, info: ValidationInfo) -> Aperture:
    """The shape named by ``v["shape"]`` (default square), validated with the caller's context (the
    scene's folder, for a mesh file)."""
    if isinstance(v, Aperture):
        return v
    if not isinstance(v, dict):
        raise ValueError("must be a table (shape and its keys)")
    name = v.get("shape", "square")
    cls = APERTURE_SHAPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ValueError(f"shape: unknown {name!r}; choose one of {', '.join(APERTURE_SHAPES)}")
    return cls.model_validate(v, context=info.context)
