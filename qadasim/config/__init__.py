"""Configuration: the scene model, signal settings, engine options, units and loading.

The bottom layer of qadasim: it imports nothing from the package but :mod:`qadasim.errors`.
"""
from ..errors import OptionsError, SceneError
from .load import bundled, load_scene, parse_scene, read_toml, scene_to_si
from .options import AnalyticOptions, EngineOptions, HybridOptions, RaytraceOptions
from .aperture import (APERTURE_SHAPES, Aperture, ChamferHole, MeshHole, PolygonHole, RoundHole, SquareHole,
                       register_shape)
from .paths import REPO_ROOT, file_stem, resolve_file
from .scene import (
    FACES,
    LED,
    QADA,
    Box,
    Calibration,
    Diode,
    Grid,
    Hood,
    Housing,
    LambertianPattern,
    Material,
    MeshObject,
    Photodiode,
    Room,
    RoomMaterials,
    Scene,
    Surface,
    TablePattern,
    Window,
    arange_inclusive,
)
from .signal import ADCSettings, CodeSettings, NoiseSettings, SignalSettings
from .units import DEG, MM, NM, UM
from .validation import format_error, one_line

__all__ = [
    "ADCSettings", "AnalyticOptions", "Box", "FACES", "Surface", "Aperture", "APERTURE_SHAPES", "SquareHole", "RoundHole", "ChamferHole",
    "PolygonHole", "MeshHole", "register_shape", "Calibration", "CodeSettings", "DEG", "Diode",
    "EngineOptions", "HybridOptions", "Grid", "Hood", "Housing", "LED", "LambertianPattern", "MM", "Material", "MeshObject", "NM",
    "NoiseSettings", "OptionsError", "Photodiode", "QADA", "REPO_ROOT", "RaytraceOptions", "Room",
    "RoomMaterials", "Scene", "SceneError", "SignalSettings", "TablePattern", "UM", "Window",
    "arange_inclusive", "bundled", "format_error", "load_scene", "one_line", "parse_scene",
    "read_toml",
    "file_stem", "resolve_file", "scene_to_si",
]
