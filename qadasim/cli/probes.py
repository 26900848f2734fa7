"""``qadasim probes build|info``: the light probes of a room (:mod:`qadasim.engines.probes`)."""
from __future__ import annotations

import sys
import time

from .common import CLIError, add_subcommand, check_out_file, dump, engine_flags, progress_default, writing

__all__ = ["add_commands", "PROBE_FLAGS"]

#: the hybrid options that make a set of probes, with a flag on ``probes build``
PROBE_FLAGS = ("probe_step_m", "probe_heights_m", "degree", "directions", "replicas", "tolerance", "seed")


def _options(args):
    from ..engines import engine_options
    from ..errors import OptionsError

    given = {k: getattr(args, k) for k in PROBE_FLAGS if getattr(args, k, None) is not None}
    try:
        return engine_options("hybrid", given | {"progress": progress_default(args)})
    except OptionsError as e:
        name, _, rest = str(e).partition(": ")
        raise CLIError(f"--{name.replace('_', '-')}: {rest}") from None


def _summary(ps, path) -> dict:
    import numpy as np

    K, Nz, Ny, Nx, L, S = ps.coeffs.shape
    lo, hi = ps.bounds()
    return {"file": str(path), "key": ps.key, "scene": ps.meta.get("scene"), "leds": ps.led_ids,
            "degree": ps.degree, "replicas": K, "grid": {"x_m": [float(lo[0]), float(hi[0]), Nx],
                                                          "y_m": [float(lo[1]), float(hi[1]), Ny],
                                                          "z_m": [float(z) for z in ps.zs]},
            "options": ps.identity.get("spec"), "qadasim": ps.identity.get("qadasim"),
            "build": {k: ps.meta.get(k) for k in ("time_s", "rays", "points", "directions", "cache_orders")},
            "truncation_error_max": float(np.max(ps.meta.get("truncation_error") or [0.0]))}


def cmd_build(args):
    from ..config import load_scene
    from ..engines.probes import build, cache_dir, get_probes, probe_heights, probe_identity

    sc = load_scene(args.scene)
    opts = _options(args)
    if args.out:
        check_out_file(args.out)
    if sc.room is not None:                                # their cost, before the grid is made
        from ..engines.limits import check_probes

        check_probes(sc, opts, len(probe_heights(sc, opts)))
    ident = probe_identity(sc, opts)                       # ProbeError (no room …) before any work
    t0 = time.perf_counter()
    if args.out:
        ps = build(sc, opts, probe_heights(sc, opts), ident)
        with writing(args.out):
            path = ps.save(args.out)
    else:
        ps = get_probes(sc, opts, log=None if not args.quiet else (lambda m: None))
        path = cache_dir()
    out = _summary(ps, path) | {"elapsed_s": time.perf_counter() - t0}
    if args.json:
        dump(out)
    elif not args.quiet:
        b = out["build"]
        print(f"probes of {sc.name}: {path}\n  {out['grid']['x_m'][2]}×{out['grid']['y_m'][2]} points at "
              f"z = {out['grid']['z_m']} m, degree {ps.degree}, {out['replicas']} replicas; built in "
              f"{b['time_s']:.1f} s ({b['rays']:.3g} rays), truncation ≤ {out['truncation_error_max']:.1e}",
              file=sys.stdout)


def cmd_info(args):
    from ..engines.probes import load_probes

    ps = load_probes(args.file)
    out = _summary(ps, args.file)
    if args.json:
        dump(out)
        return
    for k, v in out.items():
        print(f"{k}: {v}")


def add_commands(sub) -> None:
    p = add_subcommand(sub, "probes", ["qadasim probes build aparicio2021-room",
                        "qadasim probes build aparicio2021-room --probe-heights-m 0 0.8 --out room.npz",
                        "qadasim probes info room.npz --json"])
    ps = p.add_subparsers(dest="probes_cmd", required=True, help="build: trace and store; info: describe a file")
    b = ps.add_parser("build", help="build the probes of a scene (into the probe cache, or --out)",
                      description="Trace the reflected radiance of every order on the probe grid and store "
                                  "its spherical harmonics; the hybrid engine finds them in the cache.")
    b.add_argument("scene", help="scene TOML or bundled name (a box room with diffuse materials)")
    b.add_argument("--out", metavar="FILE.npz", help="write the probes here (default: the probe cache, "
                   "$QADASIM_PROBES_DIR or ~/.cache/qadasim/probes)")
    b.add_argument("--json", action="store_true", help="print a JSON summary")
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar or messages")
    flags = engine_flags()
    for name in PROBE_FLAGS:
        flag = "--" + name.replace("_", "-")
        kw = dict(flags[flag])
        kw["help"] = next((h for h in kw["help"].split("; ") if h.startswith("hybrid:")), kw["help"])[8:]
        b.add_argument(flag, **kw)
    b.set_defaults(func=cmd_build)
    i = ps.add_parser("info", help="what a probes file was built from, and how")
    i.add_argument("file", help="a probes .npz")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.add_argument("-q", "--quiet", action="store_true", help="nothing on stderr")
    i.set_defaults(func=cmd_info)
