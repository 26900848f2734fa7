"""Preview pictures of one pose: the room as Mitsuba renders it and the spots on the diode."""
from __future__ import annotations

from pathlib import Path

from ..config import Scene, load_scene
from ..geometry import Pose
from ..plots.render import diode_figure, room_figure

__all__ = ["write_preview"]


def write_preview(scene: Scene | str, pose, out_dir) -> list[Path]:
    """Write ``<name>_room.png`` and ``<name>_diode.png`` for ``pose`` ((6,) [m, rad] or a Pose)."""
    from ..engines.raytrace.irradiance_map import irradiance_map   # Mitsuba: only when asked for
    from ..engines.raytrace.preview import room_image

    scene = load_scene(scene)
    if isinstance(pose, Pose):
        pose = pose.as_array()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    room_png, diode_png = out / f"{scene.name}_room.png", out / f"{scene.name}_diode.png"
    room_figure(room_image(scene, pose), scene.name).savefig(room_png)
    diode_figure(irradiance_map(scene, pose), pose).savefig(diode_png)
    return [room_png, diode_png]
