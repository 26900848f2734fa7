"""The validated scene model: LEDs, receiver, room, calibration, signal settings and pose grid.

A scene is a TOML file (see ``scenes/aparicio2021.toml``). Every key that has a unit names it
(``side_mm``, ``half_angle_deg``); the models keep those keys verbatim, so an error message names
exactly the key the user wrote, and expose SI values through properties. Unknown keys are errors
(typos must not be silently ignored). Files named in a scene (pattern tables, meshes, room XML)
are resolved when the scene is validated (:mod:`.paths`), parsed and checked (:mod:`.files`), and
stored as absolute paths.

Checks at load, each naming its key: every number finite, counts integers and flags booleans
(:mod:`.types`); a QADA whose hole is smaller than the diode, whose dead gap is narrower than the
hole, whose hole centre lies over the diode and whose hole lies inside the plate; LED codes inside
the code set (``signal.code``); a Lambertian order that is finite; grids with ordered ranges and at
most :data:`MAX_GRID_POINTS` points.

:meth:`Scene.replace` makes a validated variant with the TOML's own keys:
``scene.replace("receiver.aperture.side_mm", 3.5)``.
"""
from __future__ import annotations

import copy
import math
import re
from typing import Annotated, Any, Literal, Union

from pathlib import Path

import numpy as np
from pydantic import Field, SerializeAsAny, ValidationError, ValidationInfo, WrapValidator, field_validator, model_validator

from ..errors import QadasimWarning, SceneError
from .aperture import APERTURE_SHAPES, ROUND_SEGMENTS, Aperture, SquareHole, parse_aperture
from .base import Strict
from .paths import resolve_file
from .files import check_mesh_file, check_room_xml, mesh_bounds, mesh_blocks, mesh_contains
from .photometry import PatternTable, read_pattern
from .signal import SignalSettings
from .spectrum import NM_RANGE, FlatSpectrum, GaussianSpectrum, Spectrum, TableSpectrum, effective_responsivity, resolve_curve
from .types import Count, Finite, Flag, Vec2, Vec3
from .units import DEG, MM, UM
from .validation import error_key, format_error

__all__ = [
    "CalibrationWarning", "CALIBRATION_MISMATCH", "Scene", "LED", "QADA", "Photodiode", "Room", "Calibration", "Grid", "Diode", "Aperture", "Window",
    "Housing", "Hood", "Material", "RoomMaterials", "MeshObject", "Box", "Surface", "FACES", "SURFACE_OFFSET_M", "LambertianPattern", "TablePattern", "arange_inclusive",
    "ROUND_SEGMENTS", "AnyAperture",
]





# --------------------------------------------------------------------------- LEDs
class LambertianPattern(Strict):
    """Generalized Lambertian: I(φ) = P_t (m+1)/(2π) cos^m φ, m = −ln2 / ln cos Φ½."""

    type: Literal["lambertian"] = "lambertian"
    half_angle_deg: float = Field(60.0, gt=0, lt=90, description="half-power half angle Φ½ [deg]")

    @property
    def order(self) -> float:
        return -math.log(2.0) / math.log(math.cos(self.half_angle_deg * DEG))


class TablePattern(Strict):
    """Tabulated relative intensity f(C, γ) from a file (:mod:`qadasim.config.photometry`): a CSV
    (``angle_deg,relative`` or ``relative_percent``, a symmetric −γ…+γ datasheet profile, or
    C-plane columns), an IES LM-63 or a EULUMDAT (LDT) file. The file is read and checked when the
    scene is loaded.

    ==================  =====================================================================
    file                the pattern file (.csv, .ies, .ldt)
    format              ``auto`` (by extension) | ``csv`` | ``ies`` | ``ldt``
    symmetry_tolerance  largest disagreement of the −γ and +γ halves of a folded CSV profile,
                        as a fraction of the peak [-]
    rotation_deg        turn of the C = 0 plane about the LED axis from its default (the world
                        x axis projected normal to the axis) [deg]
    ==================  =====================================================================
    """

    type: Literal["table"] = "table"
    file: str
    format: Literal["auto", "csv", "ies", "ldt"] = "auto"
    symmetry_tolerance: float = Field(0.05, ge=0, le=1)
    rotation_deg: float = Field(0.0, allow_inf_nan=False)

    @field_validator("file")
    @classmethod
    def _resolve(cls, v: str, info: ValidationInfo) -> str:
        return resolve_file(v, info.context, "pattern file")

    @model_validator(mode="after")
    def _read(self) -> "TablePattern":
        read_pattern(self.file, self.format, self.symmetry_tolerance)   # PhotometryError (a ValueError) names the problem
        return self

    @property
    def table(self) -> PatternTable:
        """The parsed, checked table (cached)."""
        return read_pattern(self.file, self.format, self.symmetry_tolerance)

    @property
    def rotation(self) -> float:
        return self.rotation_deg * DEG


Pattern = Annotated[Union[LambertianPattern, TablePattern], Field(discriminator="type")]

#: an aperture of any registered shape (:mod:`.aperture`), chosen by its ``shape`` key (default square)
AnyAperture = Annotated[SerializeAsAny[Aperture], WrapValidator(parse_aperture)]


class LED(Strict):
    """A ceiling LED: where it is, where it points, its power, pattern, wavelength and CDMA code."""

    id: str = Field(description="the LED's name (unique)")
    position_m: Vec3 = Field(description="position in the world frame (z up, floor at z = 0) [m]")
    pointing: Vec3 = Field((0.0, 0.0, -1.0), description="direction of the pattern's axis (normalised) [-]")
    power_w: Finite = Field(0.5, gt=0, description="optical power [W]")
    pattern: Pattern = Field(LambertianPattern(), description="emission pattern: a table with type = "
                             "'lambertian' or 'table' (sections below)")
    wavelength_nm: Finite = Field(940.0, gt=0, description="peak wavelength [nm]")
    spectrum: Spectrum | None = Field(None, description="emission spectrum, used with a responsivity_curve: type = "
                                      "'gaussian' (peak wavelength_nm), 'flat' or 'table' (sections below); none: a "
                                      "line at wavelength_nm")
    code: Count = Field(ge=0, description="index into the scene's code set")

    @field_validator("pointing")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(c * c for c in v))
        if n == 0:
            raise ValueError("pointing must be a non-zero vector")
        return tuple(c / n for c in v)

    @model_validator(mode="after")
    def _pattern(self) -> "LED":
        if isinstance(self.pattern, LambertianPattern):
            try:
                m = self.pattern.order
            except ZeroDivisionError:
                m = math.inf
            if not math.isfinite(m):
                raise ValueError(f"pattern.half_angle_deg: {self.pattern.half_angle_deg} is too small "
                                 "(the Lambertian order would be infinite)")
        sp, lam = self.spectrum, self.wavelength_nm
        if isinstance(sp, GaussianSpectrum):
            if sp.peak_nm is not None and sp.peak_nm != lam:
                raise ValueError(f"spectrum.peak_nm: {sp.peak_nm:g} nm differs from wavelength_nm ({lam:g} nm); leave "
                                 "it out (an LED's Gaussian peaks at its wavelength_nm)")
            lo, hi = sp.support(lam)
            if lo < NM_RANGE[0] or hi > NM_RANGE[1]:
                raise ValueError(f"spectrum.fwhm_nm: the line {lam:g} ± 3·{sp.fwhm_nm:g} nm spans {lo:g}–{hi:g} nm, "
                                 f"beyond {NM_RANGE[0]:g}–{NM_RANGE[1]:g} nm")
        elif isinstance(sp, TableSpectrum):
            lo, hi = sp.half_power_band()       # a 940 nm default left beside an 850 nm table is a slip
            if not lo <= lam <= hi:
                raise ValueError(f"wavelength_nm: {lam:g} nm is outside the spectrum table's half-power band "
                                 f"{lo:g}–{hi:g} nm (peak {sp.peak():g} nm); set it to the table's peak")
        elif isinstance(sp, FlatSpectrum) and not sp.low_nm <= lam <= sp.high_nm:
            raise ValueError(f"wavelength_nm: {lam:g} nm is outside the spectrum's band {sp.low_nm:g}–{sp.high_nm:g} nm")
        return self

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.position_m, float)


# --------------------------------------------------------------------------- receivers
CURVE_TEXT = ("responsivity curve R(λ): a CSV file (nm,a_per_w) or the bundled 'si-pin' (a silicon PIN model of "
              "the paper's QP50-6 class, assets/responsivity/si_pin.csv); each LED's responsivity is then its "
              "spectrum's mean of R, the ambient's signal.noise.ambient_spectrum's. None: responsivity_a_per_w")


class _Responsive(Strict):
    """A diode's responsivity: the single ``responsivity_a_per_w`` or a ``responsivity_curve``, exactly
    one (two sources of one number would disagree at every wavelength but one)."""

    @model_validator(mode="before")
    @classmethod
    def _curve_or_number(cls, d: Any) -> Any:
        # a curve given without a number: the number is none (its 0.6 A/W default does not apply)
        if isinstance(d, dict) and d.get("responsivity_curve") is not None and "responsivity_a_per_w" not in d:
            return d | {"responsivity_a_per_w": None}
        return d

    @field_validator("responsivity_curve", check_fields=False)
    @classmethod
    def _resolve_curve(cls, v: str | None, info: ValidationInfo) -> str | None:
        return None if v is None else resolve_curve(v, info.context)

    @model_validator(mode="after")
    def _one(self) -> Any:
        if self.responsivity_curve is not None and self.responsivity_a_per_w is not None:
            raise ValueError(f"responsivity_a_per_w: give it or responsivity_curve ({self.responsivity_curve!r}), not "
                             "both (the curve gives each LED's responsivity from its spectrum); remove one")
        if self.responsivity_curve is None and self.responsivity_a_per_w is None:
            raise ValueError("responsivity_a_per_w: required without a responsivity_curve")
        return self


class Diode(_Responsive):
    """The circular four-quadrant photodiode (QP50-6-like defaults)."""

    diameter_mm: Finite = Field(7.8, gt=0, description="active diameter [mm]")
    gap_um: Finite = Field(42.0, ge=0, description="dead gap between the quadrants [µm]")
    responsivity_a_per_w: Finite | None = Field(0.6, gt=0, description="responsivity R_λ [A/W] of every LED and "
                                                "the ambient; none (left out) with a responsivity_curve")
    responsivity_curve: str | None = Field(None, description=CURVE_TEXT)
    rotation_deg: Finite = Field(0.0, description="quadrant axes vs body axes (misalignment) [deg]")

    @property
    def rotation(self) -> float:
        return self.rotation_deg * DEG

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter_mm * MM

    @property
    def gap(self) -> float:
        return self.gap_um * UM


class Window(Strict):
    """Glass slab between aperture and diode, resting on the diode side."""

    thickness_mm: Finite = Field(gt=0, description="slab thickness [mm]")
    refractive_index: Finite = Field(1.5, ge=1.0, description="refractive index n [-]")
    fresnel: Flag = Field(True, description="apply the slab's Fresnel transmittance")

    @property
    def thickness(self) -> float:
        return self.thickness_mm * MM


class Housing(Strict):
    """The opaque walls between the plate and the diode (without them the diode sees the room under
    the plate; the ray tracer models them)."""

    enabled: Flag = Field(True, description="walls present")
    inner_side_mm: Finite = Field(11.0, gt=0, description="inner side of the square housing [mm]")
    wall_mm: Finite = Field(0.5, gt=0, description="wall thickness [mm]")


class Hood(Strict):
    """A square tube (baffle) standing on the aperture plate around the hole, to keep out light
    that arrives at large angles (reflected light from the walls).

    ==============  ==========================================================================
    height_mm       height of the tube above the plate's top face [mm]; 0 (or None): no hood
    inner_side_mm   inner side of the square tube, centred on the hole, axes along the body's
                    [mm]; default (None): the hole's extent (flush with a square hole)
    reflectance     Lambertian reflectance of the inner walls [-]; 0: black. The analytic
                    model is exact for a black hood only (reflective: the ray tracer)
    wall_mm         wall thickness (ray tracer meshes) [mm]
    ==============  ==========================================================================

    For a black hood the lit region on the diode is the hole's shadow intersected with the
    shadow of the tube's top opening (:mod:`qadasim.sensor.qada`): along an axis, light at
    tangent t starts to be cut at h·|t| = (s − l)/2 and is gone at h·|t| = (s + l)/2
    (s the inner side, l the hole's side, h the hood's height)."""

    height_mm: Finite | None = Field(0.0, ge=0)
    inner_side_mm: Finite | None = Field(None, gt=0)
    reflectance: Finite = Field(0.0, ge=0, le=1)
    wall_mm: Finite = Field(0.3, gt=0)

    @property
    def enabled(self) -> bool:
        return bool(self.height_mm)

    @property
    def height(self) -> float:
        """Height above the plate's top face [m] (0: no hood)."""
        return (self.height_mm or 0.0) * MM

    def inner_side_of(self, aperture: "Aperture") -> float:
        """The inner side [m]: ``inner_side_mm``, or the hole's extent along the body axes."""
        return (self.inner_side_mm if self.inner_side_mm is not None else aperture.extent_mm) * MM


class QADA(Strict):
    """A quadrant-photodiode angle-of-arrival receiver: an aperture plate over a four-quadrant diode."""

    type: Literal["qada"] = "qada"
    diode: Diode = Field(Diode(), description="the photodiode")
    aperture: AnyAperture = Field(SquareHole(), description="the plate and its hole: shape = 'square' "
                                  "(default), 'round', 'chamfer', 'polygon' or 'mesh' (sections below)")
    window: Window | None = Field(None, description="a glass slab on the diode (none by default)")
    housing: Housing = Field(Housing(), description="the housing walls")
    hood: Hood = Field(Hood(), description="a baffle on the plate (none by default)")

    @model_validator(mode="after")
    def _check(self) -> "QADA":
        a = self.aperture
        if self.window is not None and self.window.thickness_mm >= a.height_mm - a.thickness_mm / 2:
            raise ValueError("window.thickness_mm: the window must fit below the plate")
        if self.housing.enabled and self.housing.inner_side_mm >= a.plate_side_mm:
            raise ValueError("housing.inner_side_mm: must be smaller than aperture.plate_side_mm")
        if self.housing.enabled and self.housing.inner_side_mm <= self.diode.diameter_mm:
            raise ValueError("housing.inner_side_mm: must exceed diode.diameter_mm")
        d = self.diode
        l_mm, key = a.side / MM, f"aperture.{a.size_key}"
        if l_mm >= d.diameter_mm:
            raise ValueError(f"{key}: the hole ({l_mm:g} mm) must be smaller than the diode "
                             f"(diode.diameter_mm = {d.diameter_mm}); its spot would cover the whole diode")
        if d.gap_um * 1e-3 >= l_mm:
            raise ValueError(f"diode.gap_um: the dead gap ({d.gap_um} µm) must be narrower than the hole "
                             f"({key} = {l_mm:g}); a centred spot would fall into it")
        if math.hypot(*a.offset_mm) >= 0.5 * d.diameter_mm:
            raise ValueError(f"aperture.offset_mm: the hole's centre {list(a.offset_mm)} mm lies beyond the "
                             f"diode's edge (radius {0.5 * d.diameter_mm} mm)")
        hd = self.hood
        if hd.enabled:
            if not a.analytic:
                raise ValueError(f"hood.height_mm: a hood needs a hole of known outline (aperture.shape = "
                                 f"{a.shape!r} has none; put the hood into the mesh)")
            ext = a.extent_mm
            side = hd.inner_side_mm if hd.inner_side_mm is not None else ext
            if side < ext - 1e-9:
                raise ValueError(f"hood.inner_side_mm: the hood ({side} mm inside) must be at least the hole's "
                                 f"extent ({ext:.6g} mm) so that it stands on the plate around the hole")
            if side + 2 * hd.wall_mm > a.plate_side_mm:
                raise ValueError(f"hood.inner_side_mm: the hood and its walls ({side} + 2·{hd.wall_mm} mm) must fit "
                                 f"on the plate (aperture.plate_side_mm = {a.plate_side_mm})")
        return self

    @property
    def hood_z(self) -> float:
        """Height of the hood's top opening above the plate's mid-plane (body frame z) [m];
        the plate's top face without a hood."""
        return 0.5 * self.aperture.thickness + self.hood.height

    @property
    def quadrants(self) -> int:
        return 4


class Photodiode(_Responsive):
    """Bare single photodiode: the classic VLC receiver."""

    type: Literal["photodiode"] = "photodiode"
    area_mm2: Finite = Field(50.0, gt=0, description="detector area [mm²]")
    fov_deg: Finite = Field(90.0, gt=0, le=90, description="field of view (half angle) [deg]")
    responsivity_a_per_w: Finite | None = Field(0.6, gt=0, description="responsivity R_λ [A/W] of every LED and "
                                                "the ambient; none (left out) with a responsivity_curve")
    responsivity_curve: str | None = Field(None, description=CURVE_TEXT)

    @property
    def quadrants(self) -> int:
        return 1


Receiver = Annotated[Union[QADA, Photodiode], Field(discriminator="type")]


# --------------------------------------------------------------------------- room
class Material(Strict):
    """A surface's reflection: Lambertian (``diffuse``), glossy (Mitsuba's rough BSDFs: ray tracer),
    or ``black``."""

    bsdf: Literal["diffuse", "roughplastic", "roughconductor", "conductor", "black"] = Field(
        "diffuse", description="the BSDF (the radiance cache and light probes need diffuse or black)")
    reflectance: Finite = Field(0.8, ge=0, le=1, description="infrared reflectance ρ [-]")
    roughness: Finite = Field(0.1, gt=0, le=1, description="roughness α of the rough BSDFs [-]")

    @field_validator("reflectance")
    @classmethod
    def _lossy(cls, v: float, info: ValidationInfo) -> float:
        if v >= 1.0 and info.data.get("bsdf") != "black":     # light that is never absorbed: the reflections of a closed room never end
            raise ValueError(f"must be below 1 (got {v}): a surface that absorbs nothing makes a closed "
                             f"room's reflections never converge")
        return v


class RoomMaterials(Strict):
    """The box room's materials."""

    walls: Material = Field(Material(reflectance=0.8), description="the four walls")
    ceiling: Material = Field(Material(reflectance=0.8), description="the ceiling")
    floor: Material = Field(Material(reflectance=0.3), description="the floor")


#: how far furniture may reach beyond the room box (a face flush with a wall, rounding) [m]
FURNITURE_TOLERANCE_M = 1e-3


class MeshObject(Strict):
    """A piece of furniture or a fixture: a mesh (PLY/OBJ, in metres after ``scale``) placed in the
    room by ``translate_m``; it must lie inside the room box."""

    file: str = Field(description="the mesh file (PLY/OBJ), relative to the scene file")
    material: Material = Field(Material(), description="its surface")
    scale: Finite = Field(1.0, gt=0, description="scale of the file's coordinates to metres [-]")
    translate_m: Vec3 = Field((0.0, 0.0, 0.0), description="where its origin goes in the world frame [m]")

    @field_validator("file")
    @classmethod
    def _resolve(cls, v: str, info: ValidationInfo) -> str:
        path = resolve_file(v, info.context, "mesh file")
        if Path(path).suffix.lower() not in (".ply", ".obj"):    # what Mitsuba's shape plugins read
            raise ValueError(f"mesh file {path!r}: the ray tracer reads PLY and OBJ room meshes; convert it "
                             "(e.g. trimesh.load(f).export('table.ply'))")
        check_mesh_file(path, "mesh file")
        return path

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the placed mesh's box in the world frame [m]."""
        lo, hi = mesh_bounds(self.file)
        t = np.asarray(self.translate_m, float)
        return lo * self.scale + t, hi * self.scale + t

    def contains(self, p: np.ndarray) -> np.ndarray:
        """(N,) True for the world points ``p`` (N, 3) [m] inside the placed mesh (a closed mesh;
        an open one, a surface, has no inside)."""
        p = np.asarray(p, float).reshape(-1, 3)
        lo, hi = self.bounds()
        near = np.all((p >= lo) & (p <= hi), axis=1)
        out = np.zeros(len(p), bool)
        if near.any():
            out[near] = mesh_contains(self.file, (p[near] - np.asarray(self.translate_m, float)) / self.scale)
        return out

    def blocks(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N,) True where the placed mesh crosses the segment from ``a`` (N, 3) to ``b`` (N, 3) [m]."""
        a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
        lo, hi = self.bounds()
        near = np.all((np.minimum(a, b) <= hi) & (np.maximum(a, b) >= lo), axis=1)   # boxes overlap
        out = np.zeros(len(a), bool)
        if near.any():
            t, s = np.asarray(self.translate_m, float), self.scale
            out[near] = mesh_blocks(self.file, (a[near] - t) / s, (b[near] - t) / s)
        return out


def _yaw(deg: float) -> np.ndarray:
    """Rotation about z by ``deg`` (counter-clockwise seen from above) [3×3]."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Box(Strict):
    """A solid box (a cabinet, a desk, a shelf) without a mesh file: ``center_m`` is its centre in
    the world frame (a box on the floor has z = height/2), ``size_m`` its edges along its own x, y,
    z before ``yaw_deg`` turns it about the vertical through its centre. It may stand anywhere in
    the room (a wall cabinet floats), but inside the room box."""

    name: str = Field("", description="a label for messages and pictures")
    center_m: Vec3 = Field(description="its centre in the world frame [m] (on the floor: z = size_m[2]/2)")
    size_m: Vec3 = Field(description="its edges along its own x, y and z [m]")
    yaw_deg: Finite = Field(0.0, description="rotation about the vertical through its centre, counter-clockwise "
                                             "seen from above [°]")
    material: Material = Field(Material(), description="its surface (all six faces)")

    @field_validator("size_m")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if any(s <= 0 for s in v):
            raise ValueError(f"every edge must be > 0 (got {list(v)})")
        return v

    @property
    def rotation(self) -> np.ndarray:
        """Box frame → world rotation [3×3]."""
        return _yaw(self.yaw_deg)

    def corners(self) -> np.ndarray:
        """(8, 3) corners in the world frame [m]."""
        h = np.asarray(self.size_m, float) / 2
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return (signs * h) @ self.rotation.T + np.asarray(self.center_m, float)

    def local(self, p: np.ndarray) -> np.ndarray:
        """World points ``p`` (N, 3) in the box's own frame (centre at 0) [m]."""
        return (np.asarray(p, float).reshape(-1, 3) - np.asarray(self.center_m, float)) @ self.rotation

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the turned box's axis-aligned bounding box in the world frame [m]."""
        c = self.corners()
        return c.min(axis=0), c.max(axis=0)

    def contains(self, p: np.ndarray) -> np.ndarray:
        """(N,) True for the world points ``p`` (N, 3) [m] inside the box (faces included)."""
        return np.all(np.abs(self.local(p)) <= np.asarray(self.size_m, float) / 2, axis=1)

    def blocks(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N,) True where the box crosses the segment from ``a`` (N, 3) to ``b`` (N, 3) [m] (the slab
        method in the box's frame)."""
        a, b = self.local(a), self.local(b)
        h = np.asarray(self.size_m, float) / 2
        d = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-h - a) / d, (h - a) / d
        # a segment parallel to a slab (d = 0) gives nan there: it is inside that slab or never
        par = d == 0
        lo = np.where(par, np.where(np.abs(a) <= h, -np.inf, np.inf), np.minimum(t1, t2)).max(axis=1)
        hi = np.where(par, np.where(np.abs(a) <= h, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=1)
        return (lo <= hi) & (lo <= 1) & (hi >= 0)


#: a window's or door's rectangle sits this far inside its face, towards the room, so that it is hit
#: before the face behind it (and a receiver on the face, WALL_MARGIN_M inside, still sees it) [m]
SURFACE_OFFSET_M = 1e-4

#: the six faces of a box room (names as the ray tracer's shapes and the picture's cut-away): the
#: axis of the face's normal, its side (0: at lo, 1: at hi), and the two world axes of ``center_m``
FACES = {"floor": (2, 0, (0, 1)), "ceiling": (2, 1, (0, 1)), "wall_xmin": (0, 0, (1, 2)),
         "wall_xmax": (0, 1, (1, 2)), "wall_ymin": (1, 0, (0, 2)), "wall_ymax": (1, 1, (0, 2))}


class Surface(Strict):
    """A window, a door or a whiteboard: a rectangle of its own material on a face of the box room,
    drawn :data:`SURFACE_OFFSET_M` in front of it, so that it replaces the face's material there."""

    name: str = Field("", description="a label for messages and pictures")
    face: Literal["floor", "ceiling", "wall_xmin", "wall_xmax", "wall_ymin", "wall_ymax"] = Field(
        description="the face it is on: the wall at x = x_min, …, the floor or the ceiling")
    center_m: Vec2 = Field(description="its centre in world coordinates along the face: (y, z) on the x walls, "
                                       "(x, z) on the y walls, (x, y) on the floor and ceiling [m]")
    size_m: Vec2 = Field(description="its extent along the same two axes [m]")
    material: Material = Field(Material(), description="its surface")

    @field_validator("size_m")
    @classmethod
    def _positive(cls, v: Vec2) -> Vec2:
        if any(s <= 0 for s in v):
            raise ValueError(f"both sides must be > 0 (got {list(v)})")
        return v

    def rectangle(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centre (3,), half-extents along the world axes (3,), inward normal (3,)) in the room box
        ``lo`` … ``hi`` [m], offset :data:`SURFACE_OFFSET_M` into the room."""
        axis, side, (u, v) = FACES[self.face]
        n = np.zeros(3)
        n[axis] = 1.0 if side == 0 else -1.0
        c = np.zeros(3)
        c[axis] = (lo if side == 0 else hi)[axis]
        c[[u, v]] = self.center_m
        half = np.zeros(3)
        half[[u, v]] = np.asarray(self.size_m, float) / 2
        return c + SURFACE_OFFSET_M * n, half, n


class Room(Strict):
    """The room: a box (floor at z = 0) with its materials and furniture, or a Mitsuba XML scene."""

    kind: Literal["box", "xml"] = Field("box", description="a box room, or a Mitsuba scene file (xml)")
    size_m: Vec3 = Field((2.0, 2.0, 3.4), description="the box's width (x), depth (y) and height (z) [m]")
    center_m: Vec2 = Field((0.0, 0.0), description="the box's centre on the floor (x, y) [m]")
    materials: RoomMaterials = Field(RoomMaterials(), description="walls, ceiling and floor")
    xml: str | None = Field(None, description="the Mitsuba scene file (kind = 'xml')")
    meshes: list[MeshObject] = Field([], description="furniture and fixtures: [[room.meshes]] tables")
    boxes: list[Box] = Field([], description="solid boxes: [[room.boxes]] tables")
    surfaces: list[Surface] = Field([], description="windows, doors: [[room.surfaces]] tables (box rooms)")

    @field_validator("xml")
    @classmethod
    def _resolve(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return None
        path = resolve_file(v, info.context, "room XML")
        check_room_xml(path)
        return path

    @model_validator(mode="after")
    def _check(self) -> "Room":
        if any(s <= 0 for s in self.size_m):
            raise ValueError("size_m: every dimension must be > 0")
        lo, hi = self.bounds()
        if self.kind == "box":
            for k, m in enumerate(self.meshes):
                mlo, mhi = m.bounds()
                if np.any(mlo < lo - FURNITURE_TOLERANCE_M) or np.any(mhi > hi + FURNITURE_TOLERANCE_M):
                    raise ValueError(f"meshes[{k}].translate_m: the mesh spans {np.round(mlo, 3).tolist()} … "
                                     f"{np.round(mhi, 3).tolist()} m, beyond the room box {lo.tolist()} … "
                                     f"{hi.tolist()} m (check translate_m and scale: the mesh is in metres after scale)")
            for k, b in enumerate(self.boxes):
                self._check_box(k, b, lo, hi)
            for k, f in enumerate(self.surfaces):
                self._check_surface(k, f, lo, hi)
        elif self.surfaces:
            raise ValueError("surfaces: windows and doors go on the faces of a box room; in an XML room, "
                             "give them as shapes of the XML file")
        if self.kind == "xml" and not self.xml:
            raise ValueError("xml: required when kind = 'xml'")
        return self

    @staticmethod
    def _check_box(k: int, b: Box, lo: np.ndarray, hi: np.ndarray) -> None:
        """A box inside the room box: its centre, then its turned corners (a face flush with a wall
        within FURNITURE_TOLERANCE_M)."""
        c = np.asarray(b.center_m, float)
        if not np.all((c >= lo) & (c <= hi)):
            raise ValueError(f"boxes[{k}].center_m: {c.tolist()} m is outside the room box {lo.tolist()} … "
                             f"{hi.tolist()} m")
        cs = b.corners()
        beyond = np.stack([(lo - cs).max(axis=0), (cs - hi).max(axis=0)], axis=1)   # (axis, side) [m]
        ax, side = np.unravel_index(int(np.argmax(beyond)), beyond.shape)
        if beyond[ax, side] > FURNITURE_TOLERANCE_M:
            face = next(n for n, (a_, s_, _) in FACES.items() if (a_, s_) == (ax, side))
            blo, bhi = b.bounds()
            raise ValueError(f"boxes[{k}].size_m: the box{' ' + repr(b.name) if b.name else ''} reaches "
                             f"{beyond[ax, side]:.3g} m through the room's {face} ("
                             f"{'xyz'[ax]} = {(lo, hi)[side][ax]:g} m): its corners span "
                             f"{np.round(blo, 3).tolist()} … {np.round(bhi, 3).tolist()} m (yaw_deg "
                             f"{b.yaw_deg:g}); move center_m or shrink size_m")

    @staticmethod
    def _check_surface(k: int, f: Surface, lo: np.ndarray, hi: np.ndarray) -> None:
        """A window or door within its face."""
        _, _, (u, v) = FACES[f.face]
        c, h = np.asarray(f.center_m, float), np.asarray(f.size_m, float) / 2
        flo, fhi = lo[[u, v]], hi[[u, v]]
        if np.any(c - h < flo - FURNITURE_TOLERANCE_M) or np.any(c + h > fhi + FURNITURE_TOLERANCE_M):
            names = "xyz"
            raise ValueError(f"surfaces[{k}].center_m: the rectangle spans {names[u]} {c[0] - h[0]:g} … "
                             f"{c[0] + h[0]:g} m, {names[v]} {c[1] - h[1]:g} … {c[1] + h[1]:g} m, beyond its "
                             f"face {f.face} ({names[u]} {flo[0]:g} … {fhi[0]:g} m, {names[v]} {flo[1]:g} … "
                             f"{fhi[1]:g} m); center_m is ({names[u]}, {names[v]}) in world coordinates")

    @property
    def furniture(self) -> list["MeshObject | Box"]:
        """Meshes and boxes alike (``material``, ``bounds``, ``contains``, ``blocks``)."""
        return [*self.meshes, *self.boxes]

    @property
    def diffuse_box(self) -> bool:
        """An empty box room (no furniture, windows or doors) whose materials are all diffuse (or
        black): what the radiance cache and the light probes represent."""
        m = self.materials
        return self.kind == "box" and not self.furniture and not self.surfaces and all(x.bsdf in ("diffuse", "black")
                                                              for x in (m.walls, m.ceiling, m.floor))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the box [m] (floor at z = 0)."""
        lo = np.array([self.center_m[0] - self.size_m[0] / 2, self.center_m[1] - self.size_m[1] / 2, 0.0])
        hi = np.array([self.center_m[0] + self.size_m[0] / 2, self.center_m[1] + self.size_m[1] / 2,
                       self.size_m[2]])
        return lo, hi

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(…) True for the points ``p`` (…, 3) [m] in the box (``margin`` added), the furniture not
        counted (:meth:`free`)."""
        p = np.asarray(p, float)
        lo, hi = self.bounds()
        return np.all((p >= lo - margin) & (p <= hi + margin), axis=-1)

    def free(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) True for the points ``p`` (N, 3) [m] where a receiver can be: in the box and not inside
        any piece of furniture."""
        p = np.asarray(p, float).reshape(-1, 3)
        out = self.contains(p, margin)
        for m in self.furniture:
            if out.any():
                out[out] &= ~m.contains(p[out])
        return out

    def shadowed(self, p: np.ndarray, leds: np.ndarray) -> np.ndarray:
        """(N, L) True where furniture stands between the points ``p`` (N, 3) and the LEDs ``leds``
        (L, 3) [m]: the straight line is blocked, so no direct light (bar a penumbra at its edges)."""
        p, leds = np.asarray(p, float).reshape(-1, 3), np.asarray(leds, float).reshape(-1, 3)
        a = np.repeat(p, len(leds), axis=0)
        b = np.tile(leds, (len(p), 1))
        out = np.zeros(len(a), bool)
        for m in self.furniture:
            out |= m.blocks(a, b)
        return out.reshape(len(p), len(leds))


# --------------------------------------------------------------------------- calibration, grid
#: plausible eq.-(3) focal scale λ = h'_ap/h_ap [-]: the effective height of a real receiver (window
#: refraction, a plate not quite where drawn) is within a factor 10 of the nominal one; beyond, the
#: value is a slip (a scale of 1e6 puts every image point a million times off)
FOCAL_SCALE = (0.1, 10.0)

#: smallest plausible calibration height h_ap [mm]: a plate nearer the diode than its dead gap
#: (tens of µm) is no aperture; a value below is a unit slip (µm written as mm)
MIN_CALIBRATION_HEIGHT_MM = 0.05

#: h·c/q [W·µm/A] (1.23984 eV·µm per electron): the quantum limit of a photodiode's responsivity R ≤ λ·q/(h·c) = λ[µm]/1.23984 A/W
#: (one electron per photon, quantum efficiency 1)
HC_OVER_Q_UM = 1.23984198


class Calibration(Strict):
    """Eq. (3): [x_r, y_r] = −(l/2)·λ·[p_x + δ p_y, −δ p_x + p_y] + [x_c, y_c]; K from h_ap.

    ``side_mm`` (l) and ``height_mm`` (h_ap) left out of the scene's ``[calibration]`` (or the whole
    table left out) come from the receiver's own aperture — its eq.-(3) side
    (:attr:`~qadasim.config.Aperture.eq3_side`) and its height — with λ = 1, δ = 0 and no centre
    offset: the nominal calibration of that receiver. ``derived`` lists the keys taken from the
    aperture (they follow it when a variant of the scene changes the aperture)."""

    side_mm: Finite | None = Field(None, gt=0, description="l [mm] (default: the aperture's eq.-(3) side)")
    focal_scale: Finite = Field(1.0, ge=FOCAL_SCALE[0], le=FOCAL_SCALE[1], description="λ = h'_ap / h_ap; "
                                "0.1 … 10: a real receiver's effective height is within a factor 10 of its nominal one")
    skew_rad: Finite = Field(0.0, description="δ")
    center_mm: Vec2 = (0.0, 0.0)
    height_mm: Finite | None = Field(None, ge=MIN_CALIBRATION_HEIGHT_MM, description="h_ap used as focal length by "
                                     "PnP [mm] (default: the aperture's height); at least 0.05 mm: a plate closer to "
                                     "the diode than its own dead gap (~40 µm) is no aperture")
    derived: tuple[Literal["side_mm", "height_mm"], ...] = ()
    fitted: Flag = Field(False, description="fitted to data (a real receiver's, or the model's by qadasim calibrate "
                         "or design --write-scene): it need not agree with the aperture's nominal one (no warning)")

    @field_validator("focal_scale", "height_mm", mode="before")
    @classmethod
    def _plausible(cls, v, info: ValidationInfo):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            return v                       # the type check names it
        if info.field_name == "focal_scale" and not FOCAL_SCALE[0] <= v <= FOCAL_SCALE[1]:
            raise ValueError(f"{v:g} is outside the plausible {FOCAL_SCALE[0]:g} … {FOCAL_SCALE[1]:g}: λ = h'_ap/h_ap "
                             "is the effective over the nominal height, and no real receiver is off by a factor 10")
        if info.field_name == "height_mm" and v < MIN_CALIBRATION_HEIGHT_MM:
            raise ValueError(f"{v:g} mm is below the plausible {MIN_CALIBRATION_HEIGHT_MM:g} mm: a plate closer to the "
                             "diode than its dead gap (~40 µm) is no aperture (a unit slip, µm or m?; where not given "
                             "it is the aperture's height_mm)")
        return v

    def _need(self, key: str) -> float:
        v = getattr(self, key)
        if v is None:
            raise SceneError(f"calibration.{key}: not set, and a receiver without an aperture gives none "
                             "(eq. (3) needs a QADA receiver)")
        return v

    @property
    def side(self) -> float:
        return self._need("side_mm") * MM

    @property
    def center(self) -> np.ndarray:
        return np.asarray(self.center_mm, float) * MM

    @property
    def height(self) -> float:
        return self._need("height_mm") * MM


#: relative disagreement of a given calibration's l or h_ap with the aperture's, beyond which
#: loading the scene warns (eq. (3) would mis-scale every image point by as much)
CALIBRATION_MISMATCH = 0.02


class CalibrationWarning(QadasimWarning):
    """A scene's eq. (3) calibration disagrees with its own aperture."""


def _nominal_calibration(data: dict, context) -> dict:
    """The scene's ``calibration`` table with the keys it leaves out (or that were derived) taken
    from its receiver's aperture; unchanged where the receiver is not a valid QADA (its own errors
    are reported by the validation that follows)."""
    cal = data.get("calibration") or {}
    if not isinstance(cal, dict):
        return data                        # not a table: the validation says so
    cal = dict(cal)
    derived = cal.pop("derived", None) or ()
    if not isinstance(derived, (list, tuple)) or not set(derived) <= {"side_mm", "height_mm"}:
        return data                        # the validation names the bad key
    for k in derived:
        cal.pop(k, None)
    missing = [k for k in ("side_mm", "height_mm") if cal.get(k) is None]
    rcv = data.get("receiver", {})
    if not missing or not isinstance(rcv, (dict, QADA)) or (isinstance(rcv, dict) and rcv.get("type", "qada") != "qada"):
        return data
    try:
        a = rcv.aperture if isinstance(rcv, QADA) else QADA.model_validate(rcv, context=context).aperture
    except (ValidationError, ValueError, TypeError):
        return data
    nominal = {"side_mm": a.eq3_side / MM, "height_mm": a.height_mm}
    return dict(data, calibration=cal | {k: nominal[k] for k in missing} | {"derived": tuple(missing)})


#: largest pose grid [points]: 10⁶ poses hold ~50 MB per float per LED and quadrant downstream
MAX_GRID_POINTS = 1_000_000


class Grid(Strict):
    """A pose grid on a horizontal plane (the scene's ``[grid]``, used by validate/design, and a
    study's ``poses.grid``): x and y from the first to the second value every ``step_m``."""

    x_m: Vec2 = Field((-1.0, 1.0), description="x range [m]")
    y_m: Vec2 = Field((-1.0, 1.0), description="y range [m]")
    step_m: Finite = Field(0.1, gt=0, description="grid step [m]")
    z_m: Finite = Field(0.0, description="receiver height [m]")

    @model_validator(mode="after")
    def _check(self) -> "Grid":
        for k in ("x_m", "y_m"):
            lo, hi = getattr(self, k)
            if hi < lo:
                raise ValueError(f"{k}: reversed range {[lo, hi]} (give [low, high])")
        n = self.size
        if n > MAX_GRID_POINTS:
            many = f"{float(n):.3g}" if n < 1e300 else "over 1e300"        # 1e-300 m steps: too big a float
            raise ValueError(f"step_m: {self.step_m} m gives {many} grid points (at most {MAX_GRID_POINTS:,}); "
                             "use a larger step")
        return self

    @property
    def size(self) -> int:
        """Number of grid points [-] (computed without building them)."""
        nx = math.floor((self.x_m[1] - self.x_m[0]) / self.step_m + 1e-9) + 1
        ny = math.floor((self.y_m[1] - self.y_m[0]) / self.step_m + 1e-9) + 1
        return int(nx) * int(ny)

    def points(self) -> np.ndarray:
        xs = arange_inclusive(*self.x_m, self.step_m)
        ys = arange_inclusive(*self.y_m, self.step_m)
        X, Y = np.meshgrid(xs, ys, indexing="xy")
        return np.stack([X.ravel(), Y.ravel(), np.full(X.size, self.z_m)], axis=1)


def arange_inclusive(a: float, b: float, step: float) -> np.ndarray:
    """a, a + step, … ≤ b (b included within rounding) [same unit as a]."""
    n = int(math.floor((b - a) / step + 1e-9)) + 1
    return np.round(a + step * np.arange(n), 12)


# --------------------------------------------------------------------------- scene
class Scene(Strict):
    """A scene: the LEDs, the receiver, the room (none: free space), eq. (3)'s calibration, the
    signal chain and the pose grid that analyses use."""

    name: str = Field("scene", description="the scene's name (file names, pages)")
    description: str = Field("", description="one line on what it is")
    room: Room | None = Field(None, description="the room (none: free space)")
    leds: list[LED] = Field(description="the LEDs: [[leds]] tables")
    receiver: Receiver = Field(QADA(), description="type = 'qada' (default) or 'photodiode'")
    calibration: Calibration = Field(Calibration(), description="eq. (3)'s parameters (default: the receiver's "
                                     "nominal ones, from its aperture)")
    signal: SignalSettings = Field(SignalSettings(), description="the CDMA signal chain")
    grid: Grid = Field(Grid(), description="the pose grid of validate, design and the automatic gain")

    @model_validator(mode="before")
    @classmethod
    def _nominal(cls, data: Any, info: ValidationInfo) -> Any:
        return _nominal_calibration(data, info.context) if isinstance(data, dict) else data

    def calibration_mismatch(self) -> str | None:
        """Why the scene's given calibration disagrees with its receiver, or None. Only eq. (3)'s scale
        l·λ·√(1 + δ²)/h_ap is identifiable (it maps ratios to normalized image points); the
        receiver's is (l_eq − g)/h (its eq.-(3) side less the dead gap, over its height: exact for a
        square spot inside the diode). Beyond :data:`CALIBRATION_MISMATCH` apart, every image point
        is mis-scaled by as much."""
        rcv, c = self.receiver, self.calibration
        if not isinstance(rcv, QADA) or c.fitted or set(c.derived) == {"side_mm", "height_mm"}:
            return None
        a = rcv.aperture
        given = c.side_mm * c.focal_scale * math.hypot(1.0, c.skew_rad) / c.height_mm
        own = (a.eq3_side / MM - rcv.diode.gap_um * 1e-3) / a.height_mm
        if abs(given / own - 1) <= CALIBRATION_MISMATCH:
            return None
        return (f"eq. (3)'s scale l·λ·√(1 + δ²)/h_ap = {given:.4g} from the calibration (l = {c.side_mm:g} mm, "
                f"λ = {c.focal_scale:g}, h_ap = {c.height_mm:g} mm) but the receiver's (l − g)/h = {own:.4g} "
                f"(aperture.{a.size_key}, diode.gap_um, aperture.height_mm): every image point off by "
                f"{100 * (given / own - 1):+.0f} %; leave calibration.side_mm and height_mm out to follow the aperture, "
                "or fit the calibration (qadasim calibrate)")

    @model_validator(mode="after")
    def _check(self) -> "Scene":
        if len(self.leds) == 0:
            raise ValueError("leds: at least one LED is required")
        ids = [l.id for l in self.leds]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"leds: duplicate id(s) {dup}")
        codes = [l.code for l in self.leds]
        if len(set(codes)) != len(codes):
            raise ValueError("leds: two LEDs share a code; CDMA needs one code per LED")
        size = self.signal.code.size
        for k, led in enumerate(self.leds):
            if led.code >= size:
                c = self.signal.code
                raise ValueError(f"leds[{k}].code: {led.code} is beyond the code set (signal.code: {c.family} "
                                 f"{c.length} has {size} codes, 0 … {size - 1})")
        off = self.signal.hardware.timing.offset_chips
        if off is not None and len(off) != len(self.leds):
            raise ValueError(f"signal.hardware.timing.offset_chips: {len(off)} offsets for {len(self.leds)} LEDs "
                             "(one start offset per LED, in the order of [[leds]])")
        key, d = self._diode
        if d.responsivity_curve is None:
            resp = d.responsivity_a_per_w
            lam_nm = max(l.wavelength_nm for l in self.leds)
            limit = lam_nm * 1e-3 / HC_OVER_Q_UM
            if resp > limit:
                raise ValueError(f"{key}.responsivity_a_per_w: {resp:g} A/W is above the quantum limit λ·q/(h·c) = "
                                 f"{limit:.4g} A/W at the LEDs' longest wavelength {lam_nm:g} nm (one electron per "
                                 "photon at most)")
        else:                              # every curve point is below the quantum limit (read_curve)
            for k, led in enumerate(self.leds):
                try:
                    effective_responsivity(led.spectrum, d.responsivity_curve, led.wavelength_nm)
                except ValueError as e:
                    raise ValueError(f"leds[{k}].{'spectrum' if led.spectrum else 'wavelength_nm'}: {e} "
                                     f"({key}.responsivity_curve)") from None
            try:                            # only an ambient that is there must lie inside the curve
                if self.signal.noise.ambient_w_m2 > 0:
                    effective_responsivity(self.signal.noise.ambient_spectrum, d.responsivity_curve)
            except ValueError as e:
                raise ValueError(f"signal.noise.ambient_spectrum: {e} ({key}.responsivity_curve)") from None
        if self.room is not None and self.room.kind == "box":
            for k, led in enumerate(self.leds):
                if not self.room.contains(led.position, margin=1e-9):
                    raise ValueError(f"leds[{k}].position_m: LED {led.id!r} lies outside the room box")
            lo, hi = self.room.bounds()
            for j, f in enumerate(self.room.surfaces):
                c, half, n = f.rectangle(lo, hi)
                for led in self.leds:
                    d = led.position - c        # an LED between the face and the rectangle shines into its back
                    if np.all((np.abs(d) <= half + 1e-9) | (n != 0)) and d @ n <= 1e-9:
                        raise ValueError(f"room.surfaces[{j}]: it covers LED {led.id!r} at {list(led.position_m)} m on "
                                         f"the {f.face}, hiding it ({SURFACE_OFFSET_M * 1e3:g} mm in front of the face); "
                                         "leave the LED out of the rectangle or put it ≥ 1 mm in front of the face")
        return self

    @property
    def _diode(self) -> tuple[str, "Diode | Photodiode"]:
        """(key, model) of what holds the responsivity: ``receiver.diode`` or the bare ``receiver``."""
        rcv = self.receiver
        return ("receiver.diode", rcv.diode) if isinstance(rcv, QADA) else ("receiver", rcv)

    @property
    def led_responsivity(self) -> np.ndarray:
        """(L,) each LED's responsivity [A/W]: its spectrum's mean of the diode's curve
        (:func:`~qadasim.config.spectrum.effective_responsivity`), or the diode's single number."""
        d = self._diode[1]
        if d.responsivity_curve is None:
            out = np.full(len(self.leds), d.responsivity_a_per_w)
        else:
            out = np.array([effective_responsivity(l.spectrum, d.responsivity_curve, l.wavelength_nm) for l in self.leds])
        out.setflags(write=False)
        return out

    def responsivity_of(self, spectrum: Any) -> float:
        """The responsivity to light of ``spectrum`` [A/W] (a spectrum model, :mod:`.spectrum`): its
        mean of the diode's curve, or the diode's single number without a curve."""
        d = self._diode[1]
        if d.responsivity_curve is None:
            return d.responsivity_a_per_w
        return effective_responsivity(spectrum, d.responsivity_curve)

    @property
    def ambient_responsivity(self) -> float:
        """The ambient light's responsivity [A/W] (:meth:`responsivity_of` ``signal.noise.ambient_spectrum``)."""
        return self.responsivity_of(self.signal.noise.ambient_spectrum)

    @property
    def led_positions(self) -> np.ndarray:
        """(L, 3) LED positions [m]."""
        return np.array([l.position_m for l in self.leds], float)

    @property
    def led_ids(self) -> list[str]:
        return [l.id for l in self.leds]

    def replace(self, key: str | dict[str, Any], value: Any = None) -> "Scene":
        """A validated copy with keys replaced, named as in the TOML (unit suffixes included).

        ``scene.replace("receiver.aperture.side_mm", 3.5)``, or several at once:
        ``scene.replace({"receiver.diode.gap_um": 0.0, "receiver.window": None})``. A key is a
        dotted path; ``leds[2].power_w`` indexes a list. A value of None removes an optional
        table; a dict replaces a whole table. Raises :class:`~qadasim.errors.SceneError` naming
        the key when it does not exist or the variant is invalid."""
        updates = key if isinstance(key, dict) else {key: value}
        bad = [k for k in updates if not isinstance(k, str)]     # a list: a key of None is bad too
        if bad:
            raise SceneError(f"replace: a key is a dotted path string such as 'receiver.aperture.side_mm', got {bad[0]!r}")
        d = self.model_dump(mode="json")
        added = [k for k, v in updates.items() if _set_key(d, k, _plain(v))]
        _drop_stale(d, updates)
        _one_responsivity(d, updates)
        try:
            return type(self).model_validate(d)
        except ValidationError as e:
            for err in e.errors():
                k = error_key(err["loc"])
                if err["type"] == "extra_forbidden" and k in added:
                    raise SceneError(f"{k}: no key {k.rsplit('.', 1)[-1]!r} in this scene (check its spelling and "
                                     "unit suffix)") from None
            raise SceneError(format_error(e, f"<{self.name} with {', '.join(updates)}>")) from None


def _plain(v: Any) -> Any:
    """numpy scalars and arrays as Python numbers and lists (the strict types accept those only)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return type(v)(_plain(x) for x in v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


#: the discriminator of each kind of table, and its variants' models (a changed shape or type drops
#: the keys the new variant does not have)
def _variants() -> dict[str, dict[str, type]]:
    return {"shape": APERTURE_SHAPES, "type": {"qada": QADA, "photodiode": Photodiode,
                                              "lambertian": LambertianPattern, "table": TablePattern,
                                              "gaussian": GaussianSpectrum, "flat": FlatSpectrum}}


def _drop_stale(d: dict, updates: dict[str, Any]) -> None:
    """Where an update changed a table's ``shape`` (or ``type``), drop the keys of the old variant
    that the new one does not have, unless they were given too."""
    given = set(updates)
    for key, value in updates.items():
        head, _, disc = key.rpartition(".")
        models = _variants().get(disc)
        if not head or models is None or not isinstance(value, str) or value not in models:
            continue
        node: Any = d
        for tok in head.split("."):
            m = _PART.match(tok)
            node = node.get(m.group(1)) if isinstance(node, dict) else None
            for i in re.findall(r"\[(\d+)\]", m.group(2)):
                node = node[int(i)] if isinstance(node, list) and int(i) < len(node) else None
        if isinstance(node, dict):
            keep = set(models[value].model_fields)
            for k in [k for k in node if k not in keep and f"{head}.{k}" not in given]:
                del node[k]


#: the two sources of a diode's responsivity: setting one in :meth:`Scene.replace` clears the other
_RESPONSIVITY = ("responsivity_a_per_w", "responsivity_curve")


def _one_responsivity(d: dict, updates: dict[str, Any]) -> None:
    """Where an update set one of :data:`_RESPONSIVITY` (not None) and not the other, clear the other,
    so that a curve replaces the single number and back."""
    for key, value in updates.items():
        head, _, name = key.rpartition(".")
        if name not in _RESPONSIVITY or value is None:
            continue
        other = _RESPONSIVITY[1 - _RESPONSIVITY.index(name)]
        node = d
        for tok in head.split(".") if head else ():
            node = node.get(tok) if isinstance(node, dict) else None
        if isinstance(node, dict) and f"{head}.{other}" not in updates:
            node[other] = None


def _set_key(d: dict, key: str, value: Any) -> bool:
    """Set ``d[a][b][i]… = value`` for the dotted key ``a.b[i]…`` (SceneError if its table does not
    exist); returns True when the last key was new to the table (validation then says whether the
    table has it: e.g. ``diameter_mm`` once ``shape`` is ``"round"``)."""
    parts: list[str | int] = []
    for tok in key.split("."):
        m = _PART.match(tok)
        if not m:
            raise SceneError(f"{key}: not a key path (write e.g. receiver.aperture.side_mm or leds[0].power_w)")
        parts.append(m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    node: Any = d
    for n, p in enumerate(parts[:-1]):
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                raise SceneError(f"{key}: index [{p}] is out of range")
        elif not isinstance(node, dict) or p not in node:
            hint = ""
            if n == 0 and isinstance(d.get("receiver"), dict) and p in d["receiver"]:
                hint = f"; did you mean 'receiver.{key}'?"
            raise SceneError(f"{key}: no key {p!r} in this scene (check its spelling and unit suffix){hint}")
        elif node[p] is None:
            raise SceneError(f"{key}: {'.'.join(map(str, parts[:n + 1]))} is not set in this scene; "
                             f"give the whole table, e.g. replace({'.'.join(map(str, parts[:n + 1]))!r}, {{...}})")
        node = node[p]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError(f"{key}: index [{last}] is out of range")
    elif not isinstance(node, dict):
        raise SceneError(f"{key}: no key {last!r} in this scene (check its spelling and unit suffix)")
    new = not isinstance(last, int) and last not in node
    node[last] = copy.deepcopy(value)
    return new


