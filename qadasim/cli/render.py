"""``qadasim render`` (the optical channel of poses) and ``qadasim channel`` (the VLC channel over
the scene's floor grid)."""
from __future__ import annotations

import math

from .common import (CLIError, add_engine_args, add_pose_args, add_subcommand, check_out_dir, check_out_file, dump,
                     engine_from_args, finite_float, light_line, plain, poses_from_args, progress_default, writing)

__all__ = ["add_commands"]

def cmd_render(args):
    from ..report.channel import EXPORT_SUFFIXES
    from ..report.export import FORMATS

    from ..config import load_scene
    from ..engines import render, resolve_engine

    known = (".json", *dict.fromkeys((*EXPORT_SUFFIXES, *FORMATS)))
    suffix = check_out_file(args.out, suffixes=known) or ".json"
    sc = load_scene(args.scene)
    engine = resolve_engine(args.engine, sc)
    opts = engine_from_args(args, engine, progress=progress_default(args))
    if suffix == ".csv" and engine != "raytrace":
        raise CLIError("--out: the flat CIR table (.csv) needs --engine raytrace")
    resp = render(sc, poses_from_args(args), engine=engine, options=opts)
    if suffix in FORMATS:          # .mat, .h5, .hdf5: named dims and units, read back by read_response
        from ..report.export import write_response

        with writing(args.out):
            print(write_response(resp, args.out))
        return
    if suffix != ".json":
        from ..report.channel import write_channel

        with writing(args.out):
            print(write_channel(resp, args.out))
        return
    out = resp.document(sc.name, cir=args.cir)
    if args.json or args.out:
        dump(out, args.out)
        return
    print(light_line(sc, resp))
    for rec in out["poses"]:
        q = rec["pose"]
        print(f"pose x = {plain(q['x'])} m, y = {plain(q['y'])} m, z = {plain(q['z'])} m, α = {plain(q['alpha_deg'])}°, "
              f"β = {plain(q['beta_deg'])}°, γ = {plain(q['gamma_deg'])}°")
        for led in rec["leds"]:
            p = ", ".join(f"{v:.4e}" for v in led["power_w"])
            px = "—" if led["px"] is None else f"{led['px']:+.5f}"
            py = "—" if led["py"] is None else f"{led['py']:+.5f}"
            print(f"  {led['id']:>4} {led['status']:<11} P=[{p}] W  px={px} py={py}")


def cmd_channel(args):
    from ..config import load_scene
    from ..engines import resolve_engine
    from ..report.channel import channel_grid, write_channel_map

    check_out_dir(args.out)
    if args.step is not None and not (args.step > 0 and math.isfinite(args.step)):
        raise CLIError(f"--step: must be a positive number of metres, got {args.step}")
    sc = load_scene(args.scene)
    engine = resolve_engine(args.engine, sc)
    opts = engine_from_args(args, engine, progress=progress_default(args))
    resp, xs, ys = channel_grid(sc, step_m=args.step, height_m=args.height, engine=engine, options=opts)
    with writing(args.out):
        files = write_channel_map(resp, xs, ys, args.out, sc.name)
    for f in files:
        print(f)


def add_commands(sub) -> None:
    """Register ``render`` and ``channel``."""
    p = add_subcommand(sub, "render", ["qadasim render aparicio2021 --pose 0.5 0.5 0 0 0 30",
                                       "qadasim render aparicio2021-room --poses scenes/table1.csv --engine raytrace "
                                       "--json"])
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    add_engine_args(p)
    p.add_argument("--cir", action="store_true", help="include the channel impulse response (raytrace)")
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'render JSON')")
    p.add_argument("--out", metavar="FILE", help="write the result to this file: .json (the JSON below), "
                   ".npz (arrays), .csv (flat CIR table, raytrace), .mat (MATLAB) or .h5/.hdf5 (HDF5): every array "
                   "with its dims and units, the DC gains included (qadasim.report.export)")
    p.set_defaults(func=cmd_render)

    p = add_subcommand(sub, "channel", ["qadasim channel aparicio2021-room --engine raytrace --out runs/channel",
                                        "qadasim channel my_pd_room.toml --engine raytrace --step 0.2 --bounces all "
                                        "--out runs/pd"])
    p.add_argument("scene", help="scene TOML or bundled name (QADA or bare photodiode receiver)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (channel.json, channel.npz, "
                   "dc_gain_map.png)")
    p.add_argument("--step", type=finite_float, metavar="M", help="grid step [m] (default: the scene's grid)")
    p.add_argument("--height", type=finite_float, metavar="M", help="receiver height z [m] (default: the scene's grid)")
    add_engine_args(p)
    p.set_defaults(func=cmd_channel)
