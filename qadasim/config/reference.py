"""The scene file's reference, generated from the models themselves: every key, its type and unit,
its default, its allowed values and what it means (``qadasim scene --reference``, ``docs/scene.md``).

A key's meaning is its field's ``description`` or, failing that, its row in the table of its model's
docstring; its unit is its suffix (``_mm`` → mm). Tables whose variants have keys of their own
(the aperture shapes, the receiver types, the LED patterns) get one section per variant.
"""
from __future__ import annotations

import re
import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from .aperture import APERTURE_SHAPES
from .scene import LED, QADA, Box, LambertianPattern, MeshObject, Photodiode, Room, Scene, Surface, TablePattern
from .signal import SignalSettings
from .spectrum import FlatSpectrum, GaussianSpectrum, TableSpectrum

__all__ = ["scene_reference", "UNITS"]

#: a key's unit by its suffix
UNITS = {"_mm2": "mm²", "_mm": "mm", "_um": "µm", "_m": "m", "_deg": "deg", "_rad": "rad", "_w_m2": "W/m²",
         "_w": "W", "_a_per_w": "A/W", "_a": "A", "_v_per_a": "V/A", "_v": "V", "_hz": "Hz", "_nm": "nm",
         "_k": "K", "_pf": "pF", "_db": "dB", "_a_rthz": "A/√Hz", "_v_rthz": "V/√Hz", "_s": "s"}

_ROW = re.compile(r"^\s*([a-z_][a-z0-9_./]*)\s{2,}(.*)$")

EXAMPLES = '''
## Examples

A room with a cabinet (a mesh in metres, placed with `translate_m`) and a grey floor:

```toml
[room]
kind = "box"
size_m = [4.0, 3.0, 2.8]
center_m = [2.0, 1.5]

[room.materials]
walls = { bsdf = "diffuse", reflectance = 0.7 }
ceiling = { bsdf = "diffuse", reflectance = 0.8 }
floor = { bsdf = "diffuse", reflectance = 0.2 }

[[room.meshes]]
file = "../assets/furniture/cabinet.obj"     # relative to the scene file
translate_m = [0.2, 2.55, 0.0]
material = { bsdf = "diffuse", reflectance = 0.5 }
```

The same kind of furniture without a file: a desk turned 30° standing on the floor (`center_m` is
the box's centre, so z is half its height; `yaw_deg` turns it about the vertical through that
centre), and a dark window on the wall x = 0 (`center_m` is (y, z) on the x walls, (x, z) on the
y walls, (x, y) on the floor and ceiling, in world coordinates):

```toml
[[room.boxes]]
name = "desk"
center_m = [1.0, 1.0, 0.375]
size_m = [1.4, 0.7, 0.75]
yaw_deg = 30.0
material = { bsdf = "diffuse", reflectance = 0.4 }

[[room.surfaces]]
name = "window"
face = "wall_xmin"
center_m = [1.5, 1.5]          # y, z [m]
size_m = [1.2, 1.0]
material = { bsdf = "diffuse", reflectance = 0.05 }
```

LEDs at two wavelengths through the bundled silicon PIN curve (each LED's responsivity is then its
spectrum's mean of the curve, the ambient's that of `signal.noise.ambient_spectrum`; leave
`responsivity_a_per_w` out):

```toml
[[leds]]
id = "L1"
position_m = [0.6, 0.6, 3.4]
code = 0
wavelength_nm = 850.0
spectrum = { type = "gaussian", fwhm_nm = 40.0 }

[receiver]
type = "qada"

[receiver.diode]
responsivity_curve = "si-pin"      # or a CSV file: nm,a_per_w
```

A round hole instead of the square one (eq. (3)'s side and height then follow the hole unless a
`[calibration]` table gives them):

```toml
[receiver.aperture]
shape = "round"
diameter_mm = 2.0
height_mm = 2.55
```

Any convex hole, counter-clockwise about its centre:

```toml
[receiver.aperture]
shape = "polygon"
vertices_mm = [[-1.25, -0.72], [1.25, -0.72], [0.0, 1.44]]
```
'''


def _doc_rows(model: type[BaseModel]) -> dict[str, str]:
    """``key → text`` from the simple tables in the docstrings of ``model`` and its bases."""
    rows: dict[str, str] = {}
    for cls in reversed(model.__mro__):
        last = None
        for line in (cls.__doc__ or "").splitlines():
            if set(line.strip()) <= {"=", " "}:
                last = None
                continue
            m = _ROW.match(line)
            if m and not line.startswith(" " * 8) or (m and last is None):
                for key in m.group(1).split("/"):
                    rows[key.split(".")[-1]] = m.group(2).strip()
                last = m.group(1).split("/")[0].split(".")[-1]
            elif last and line.strip():
                rows[last] += " " + line.strip()
    return rows


def _unit(name: str) -> str:
    return next((u for suf, u in sorted(UNITS.items(), key=lambda kv: -len(kv[0])) if name.endswith(suf)), "")


def _type(ann: Any) -> str:
    origin = typing.get_origin(ann)
    args = typing.get_args(ann)
    if origin is typing.Annotated:
        return _type(args[0])
    if origin is typing.Literal:
        return ", ".join(f"`{a!r}`".replace("'", '"') for a in args)
    if origin in (typing.Union, types.UnionType):
        kinds = dict.fromkeys(_type(a) for a in args if a is not type(None))
        return " or ".join(kinds) + (" or none" if type(None) in args else "")
    if origin in (list, tuple):
        inner = [a for a in args if a is not Ellipsis]
        return f"list of {_type(inner[0])}" if inner else "list"
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return "table"
    return {"float": "number", "int": "integer", "str": "text", "bool": "true/false"}.get(
        getattr(ann, "__name__", ""), getattr(ann, "__name__", str(ann)))


def _bounds(field) -> str:
    out = []
    for m in field.metadata:
        for attr, sym in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
            v = getattr(m, attr, None)
            if v is not None:
                out.append(f"{sym} {v:g}" if isinstance(v, (int, float)) else f"{sym} {v}")
    return ", ".join(out)


def _default(field) -> str:
    d = field.default
    if d is PydanticUndefined:
        return "**required**"
    if isinstance(d, BaseModel):
        return "(table)"
    if d is None:
        return "—"
    return f"`{d!r}`".replace("'", '"').replace("(", "[").replace(")", "]") if isinstance(d, tuple) else f"`{d!r}`".replace("'", '"')


def _table(prefix: str, model: type[BaseModel], skip: tuple[str, ...] = ()) -> list[str]:
    rows = _doc_rows(model)
    out = ["| key | type | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for name, f in model.model_fields.items():
        if name in skip:
            continue
        text = " ".join((f.description or rows.get(name, "")).split()).replace("|", "\\|")
        out.append(f"| `{prefix}{name}` | {_type(f.annotation)} | {_unit(name)} | {_default(f)} | {_bounds(f)} | {text} |")
    return out


def _section(title: str, prefix: str, model: type[BaseModel], skip: tuple[str, ...] = ()) -> list[str]:
    doc = " ".join((model.__doc__ or "").strip().split("\n\n")[0].split())
    return ["", f"## {title}", "", doc, "", *_table(prefix, model, skip)]


def scene_reference() -> str:
    """The scene file's reference as Markdown (docs/scene.md is this text)."""
    lines = ["# Scene file reference", "",
             "Generated from the models by `qadasim scene --reference` (a test keeps this file equal to it). "
             "A scene is a TOML file; every key with a unit names it (`side_mm`); unknown keys are errors. "
             "Files a scene names are relative to the scene file.", ""]
    lines += _section("Top level", "", Scene)
    lines += _section("`[[leds]]`", "leds[i].", LED)
    lines += _section("`leds[i].pattern` — `type = \"lambertian\"`", "leds[i].pattern.", LambertianPattern)
    lines += _section("`leds[i].pattern` — `type = \"table\"`", "leds[i].pattern.", TablePattern)
    for kind, cls in (("gaussian", GaussianSpectrum), ("flat", FlatSpectrum), ("table", TableSpectrum)):
        lines += _section(f"`leds[i].spectrum` and `signal.noise.ambient_spectrum` — `type = \"{kind}\"`",
                          "leds[i].spectrum.", cls)
    lines += _section("`[receiver]` — `type = \"qada\"`", "receiver.", QADA)
    for name, f in QADA.model_fields.items():
        ann = typing.get_args(f.annotation)[0] if typing.get_origin(f.annotation) in (typing.Union, types.UnionType) \
            else f.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel) and name != "aperture":
            lines += _section(f"`[receiver.{name}]`", f"receiver.{name}.", ann)
    for shape, cls in APERTURE_SHAPES.items():
        lines += _section(f"`[receiver.aperture]` — `shape = \"{shape}\"`", "receiver.aperture.", cls)
    lines += _section("`[receiver]` — `type = \"photodiode\"`", "receiver.", Photodiode)
    lines += _section("`[room]`", "room.", Room)
    lines += _section("`[room.materials]` (walls, ceiling, floor) and a mesh's `material`", "room.materials.walls.",
                      type(Room().materials.walls))
    lines += _section("`[[room.meshes]]` (furniture)", "room.meshes[i].", MeshObject)
    lines += _section("`[[room.boxes]]` (furniture without a mesh file)", "room.boxes[i].", Box)
    lines += _section("`[[room.surfaces]]` (windows, doors)", "room.surfaces[i].", Surface)
    lines += _section("`[calibration]`", "calibration.", type(Scene.model_fields["calibration"].default))
    lines += _section("`[signal]`", "signal.", SignalSettings)
    for name, f in SignalSettings.model_fields.items():
        if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            lines += _section(f"`[signal.{name}]`", f"signal.{name}.", f.annotation)
    for name, f in SignalSettings.model_fields["hardware"].annotation.model_fields.items():
        if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            lines += _section(f"`[signal.hardware.{name}]`", f"signal.hardware.{name}.", f.annotation)
    lines += _section("`[grid]`", "grid.", type(Scene.model_fields["grid"].default))
    return "\n".join(lines) + "\n" + EXAMPLES
