"""Preview pictures of poses: the room as Mitsuba renders it (labelled) and the spots on the diode,
with the direct and the reflected light shown apart. One pair of files per pose, never a drop."""
from __future__ import annotations

from pathlib import Path

from ..config import Scene, file_stem, load_scene
from ..engines import render
from ..engines.base import backend_errors
from ..geometry import Pose, as_poses
from ..plots.render import diode_figure, room_figure

__all__ = ["write_preview", "preview_paths"]


def preview_paths(scene: Scene, out_dir, n_poses: int, i: int) -> tuple[Path, Path]:
    """The room and diode pictures of pose ``i`` of ``n_poses``: ``<name>[_p<i>]_room.png`` and
    ``_diode.png`` in ``out_dir`` whatever the scene's name (made a file name by
    :func:`~qadasim.config.paths.file_stem`)."""
    out = Path(out_dir)
    base = file_stem(scene.name) + ("" if n_poses == 1 else f"_p{i}")
    return out / f"{base}_room.png", out / f"{base}_diode.png"


def write_preview(scene: Scene | str, poses, out_dir, bounces: int | None = None, samples: int | None = None,
                  log=None, size: tuple[int, int] = (640, 480), spp: int = 64, map_samples: int = 1 << 18) -> list[Path]:
    """Write ``<name>_room.png`` and ``<name>_diode.png`` per pose (``_p<i>`` added when there are
    several; :func:`preview_paths`). ``poses``: (6,) or (P, 6) [m, rad] or a Pose. ``bounces``: reflection orders of the
    reflected-light panel (default: 3 in a room, none in free space); ``samples`` its direct samples;
    ``size`` and ``spp`` of the room picture [pixels], [-]; ``map_samples`` rays per LED of the diode map."""
    with backend_errors("preview"):
        from ..engines.raytrace.irradiance_map import irradiance_map   # Mitsuba: only when asked for
        from ..engines.raytrace.preview import room_image

    scene = load_scene(scene)
    if isinstance(poses, Pose):
        poses = poses.as_array()
    P = as_poses(poses)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    B = bounces if bounces is not None else (3 if scene.room is not None else 0)
    files = []
    for i, pose in enumerate(P):
        if log:
            log(f"pose {i + 1}/{len(P)}")
        room_png, diode_png = preview_paths(scene, out, len(P), i)
        room_figure(room_image(scene, pose, size[0], size[1], spp), scene.name).savefig(room_png)
        resp = None
        if B > 0:
            kw = {"samples": samples} if samples else {}
            resp = render(scene, pose[None], engine="raytrace", bounces=B, progress=False, **kw)
        diode_figure(irradiance_map(scene, pose, samples=map_samples), pose, resp, B).savefig(diode_png)
        files += [room_png, diode_png]
    return files
