"""``qadasim scene``: validate a scene and print it (resolved, SI)."""
from __future__ import annotations

from .common import add_subcommand, dump

__all__ = ["add_commands"]


def cmd_scene(args):
    from ..config import load_scene, scene_to_si

    sc = load_scene(args.scene)
    if args.json:
        dump(scene_to_si(sc))
        return
    print(f"{sc.name}: {sc.description}")
    print(f"  room: {'free space' if sc.room is None else sc.room.kind + ' ' + str(sc.room.size_m) + ' m'}")
    for led in sc.leds:
        print(f"  LED {led.id}: {led.position_m} m, {led.power_w} W, {led.pattern.type}, code {led.code}")
    r = sc.receiver
    print(f"  receiver: {r.type}")
    print("  (use --json for the fully resolved scene in SI units)")


def add_commands(sub) -> None:
    """Register ``scene``."""
    p = add_subcommand(sub, "scene", ["qadasim scene aparicio2021", "qadasim scene my_room.toml --json > resolved.json"])
    p.add_argument("scene", help="scene TOML, or a bundled name (aparicio2021, aparicio2021-room, "
                                 "aparicio2021-experiment)")
    p.add_argument("--json", action="store_true", help="print the fully resolved scene in SI units as JSON")
    p.set_defaults(func=cmd_scene)
