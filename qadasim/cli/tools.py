"""Tool commands: ``doctor`` (the ray tracer's backend) and ``preview`` (pictures of a pose)."""
from __future__ import annotations

from .common import CLIError, add_pose_args, add_subcommand, check_out_dir, dump, poses_from_args, stage_log

__all__ = ["add_commands"]


def cmd_doctor(args):
    try:
        from ..engines.raytrace import doctor   # imports Mitsuba: only here
    except ImportError as e:
        info = {"ok": False, "error": f"cannot import Mitsuba/Dr.Jit: {e}", "fix": "pip install mitsuba"}
    else:
        info = doctor()
    if args.json:
        dump(info)
    else:
        for k, v in info.items():
            print(f"{k:>16}: {v}")
    if not info.get("ok", False):
        raise SystemExit(1)


def cmd_preview(args):
    import numpy as np

    from ..config import QADA, load_scene
    from ..report.preview import write_preview

    check_out_dir(args.out)
    sc = load_scene(args.scene)
    if not isinstance(sc.receiver, QADA):
        raise CLIError(f"SCENE {args.scene}: preview draws a QADA receiver (receiver.type = 'qada'), "
                       f"not a {sc.receiver.type}")
    poses = poses_from_args(args) if (args.pose or args.poses) else np.zeros((1, 6))
    if args.bounces is not None and args.bounces < 0:
        raise CLIError(f"--bounces: must be ≥ 0, got {args.bounces}")
    say = stage_log(args, "preview")
    for f in write_preview(sc, poses, args.out, bounces=args.bounces, samples=args.samples, log=say):
        print(f)


def add_commands(sub) -> None:
    """Register ``doctor`` and ``preview``."""
    p = add_subcommand(sub, "doctor", ["qadasim doctor --json"])
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_doctor)

    p = add_subcommand(sub, "preview", ["qadasim preview aparicio2021-room --pose 0.5 0.5 0.01 0 0 30 --out runs/preview",
                        "qadasim preview aparicio2021-room --poses scenes/table1.csv --bounces 2 --out runs/preview"])
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder for the PNGs (<scene>[_p<i>]_room.png, "
                   "<scene>[_p<i>]_diode.png)")
    p.add_argument("--bounces", type=int, metavar="N", help="raytrace: reflection orders of the reflected-light panel "
                   "[-] (default 3 in a room, 0 in free space: direct light only)")
    p.add_argument("--samples", type=int, metavar="N", help="raytrace: direct-light samples per pose and LED of the "
                   "reflected-light panel [-] (default: the ray tracer's)")
    p.set_defaults(func=cmd_preview)
