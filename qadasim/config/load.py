"""Loading scenes: TOML → validated :class:`~qadasim.config.scene.Scene`, and its SI export."""
from __future__ import annotations

import tomllib
import warnings
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import SceneError
from .paths import REPO_ROOT
from .scene import CalibrationWarning, LambertianPattern, Scene
from .units import to_si
from .validation import format_error

__all__ = ["load_scene", "parse_scene", "read_toml", "scene_to_si", "bundled"]


def bundled(kind: str) -> Path:
    """Folder of the bundled ``"scenes"`` or ``"studies"``."""
    return REPO_ROOT / "scenes" if kind == "scenes" else REPO_ROOT / "scenes" / "studies"


def read_toml(path: Path, error=SceneError) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file raises ``error`` in one line."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise error(f"{path}: not a UTF-8 text file") from None
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None


def parse_scene(data: dict[str, Any], source: str = "<scene>", base_dir: Path | None = None) -> Scene:
    """Validate a scene dict (as read from TOML); relative file names are resolved against
    ``base_dir`` (default: the working directory), then the repository root. Raises
    :class:`~qadasim.errors.SceneError`."""
    try:
        return Scene.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as e:
        raise SceneError(format_error(e, source)) from None


def load_scene(path: str | Path | Scene) -> Scene:
    """Load and validate a TOML scene. A bare name (``aparicio2021``) finds a bundled scene; a
    :class:`Scene` is returned as it is."""
    if isinstance(path, Scene):
        return path
    if not isinstance(path, (str, Path)) or not str(path).strip() or "\x00" in str(path):
        raise SceneError(f"scene: a Scene, a TOML path or a bundled name, got {type(path).__name__} {path!r:.60}")
    p = Path(path)
    if not p.suffix and not p.exists():
        p = bundled("scenes") / f"{p}.toml"
    if not p.is_file():
        raise SceneError(f"{path}: scene file not found")
    scene = parse_scene(read_toml(p), str(p), base_dir=p.resolve().parent)
    why = scene.calibration_mismatch()
    if why:
        warnings.warn(f"{p}: {why}", CalibrationWarning, stacklevel=2)
    return scene


def scene_to_si(scene: Scene) -> dict[str, Any]:
    """The resolved scene (defaults filled) as a JSON-ready dict in SI units.

    Unit suffixes are dropped from the keys and the values converted: ``side_mm: 2.75`` becomes
    ``side: 0.00275`` [m], ``half_angle_deg`` becomes ``half_angle`` [rad], ``area_mm2`` [m²].
    Derived quantities useful downstream are added (``leds[i].lambertian_order``).
    """
    if not isinstance(scene, Scene):
        raise SceneError(f"scene: a Scene (from load_scene), got {type(scene).__name__}")
    d = to_si(scene.model_dump(mode="json"))
    for led, src in zip(d["leds"], scene.leds):
        if isinstance(src.pattern, LambertianPattern):
            led["pattern"]["lambertian_order"] = src.pattern.order
    d["units"] = "SI (m, rad, W, A, V, s, Hz)"
    return d
