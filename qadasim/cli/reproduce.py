"""``reproduce``: a paper's simulated figures in one command, with the paper's numbers beside ours;
``twin``: the paper's experiment simulated under the hypotheses for its errors (Table 2)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..config.signal import SNR_REFERENCES
from .common import CLIError, add_engine_args, add_subcommand, check_out_dir, engine_from_args, finite_float, writing

__all__ = ["add_commands"]

PAPERS = ("aparicio2021",)


def cmd_reproduce(args) -> None:
    from pydantic import ValidationError

    from ..report.reproduce import write_reproduce
    from ..study.reproduce import ReproduceOptions, run_reproduce

    refs = tuple(r.strip() for r in args.references.split(",") if r.strip())
    try:
        opts = ReproduceOptions(references=refs, realizations=args.realizations, workers=args.workers,
                                resume=args.resume, quick=args.quick)
    except ValidationError as e:
        err = e.errors()[0]
        flag = "--" + str(err["loc"][0]).replace("_", "-") if err["loc"] else "options"
        raise CLIError(f"{flag}: {err['msg'].removeprefix('Value error, ')}") from None
    check_out_dir(args.out)
    t0 = time.perf_counter()
    res = run_reproduce(Path(args.out), opts, log=lambda m: print(f"reproduce: {m}", file=sys.stderr))
    with writing(args.out):
        files = write_reproduce(res, Path(args.out))
    print(files[0])
    print(f"reproduce: {time.perf_counter() - t0:.0f} s", file=sys.stderr)


def _validation_error(e, flags: dict[str, str] | None = None) -> CLIError:
    err = e.errors()[0]
    name = str(err["loc"][0]) if err["loc"] else ""
    flag = (flags or {}).get(name, "--" + name.replace("_", "-")) if name else "options"
    return CLIError(f"{flag}: {err['msg'].removeprefix('Value error, ')}")


def cmd_twin(args) -> None:
    from pydantic import ValidationError

    from ..analysis.twin import TwinOptions, run_twin
    from ..config import load_scene
    from ..engines import engine_options
    from ..report.twin import write_twin

    engine = engine_from_args(args, "raytrace")
    kw = {k: v for k, v in {"bounces": engine.bounces, "realizations": args.realizations,
                            "ambient_w_m2": args.ambient_w_m2, "seed": args.seed}.items() if v is not None}
    if args.reflectance:
        kw["reflectances"] = tuple(args.reflectance)
    try:
        # the twin's own engine defaults (fewer samples than a render's), then the flags given
        eng = engine_options("raytrace", TwinOptions.model_fields["engine"].default.given() | engine.given())
        opts = TwinOptions(quick=args.quick, engine=eng, **kw)
    except ValidationError as e:
        raise _validation_error(e, {"reflectances": "--reflectance"}) from None
    check_out_dir(args.out)
    scene = load_scene(args.scene)
    if scene.room is None:
        raise CLIError(f"SCENE {args.scene}: the twin needs a room (e.g. aparicio2021-experiment-room)")
    res = run_twin(scene, opts, log=lambda m: print(f"twin: {m}", file=sys.stderr))
    with writing(args.out):
        files = write_twin(res, Path(args.out))
    for p in files:
        print(p)


def add_commands(sub) -> None:
    """Register ``reproduce`` and ``twin``."""
    p = add_subcommand(sub, "reproduce", ["qadasim reproduce aparicio2021 --out results/paper",
                        "qadasim reproduce aparicio2021 --out results/paper-all --references all --workers 2"])
    p.add_argument("paper", choices=PAPERS, help="the paper: aparicio2021 (Sensors 2021, Figs. 3–10 and §5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (studies and report/index.html)")
    p.add_argument("--references", default="paper,sum", metavar="LIST",
                   help="comma-separated SNR references to run: paper (the preset), "
                        f"{', '.join(SNR_REFERENCES)}, or all (default paper,sum)")
    p.add_argument("--realizations", type=int, default=50, help="noise realizations per pose (default 50, the paper's)")
    p.add_argument("--workers", type=int, default=1, help="1: in process; N: Dask LocalCluster of N processes")
    p.add_argument("--resume", action="store_true", help="keep the studies already finished in DIR")
    p.add_argument("--quick", action="store_true", help="a smoke run: 0.5 m grid, γ every 60° in Figs. 7–9, "
                                                        "≤ 5 realizations (not the paper's statistics)")
    p.set_defaults(func=cmd_reproduce)

    p = add_subcommand(sub, "twin", ["qadasim twin aparicio2021-experiment-room --out results/twin",
                        "qadasim twin aparicio2021-experiment-room --out results/twin-q --quick"])
    p.add_argument("scene", help="a room scene with the experiment's receiver (aparicio2021-experiment-room)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (twin.md, twin.json)")
    p.add_argument("--reflectance", type=finite_float, action="append", metavar="RHO",
                   help="room reflectance [-] of a multipath case; repeatable (default 0.1 0.3 0.5 0.7 0.9)")
    p.add_argument("--realizations", type=int, help="noise realizations per evaluation pose (default 50)")
    p.add_argument("--ambient-w-m2", type=finite_float, help="ambient infrared on the aperture plane [W/m²] (default 1)")
    p.add_argument("--quick", action="store_true", help="one reflectance (0.5), coarse calibration grid, 10 realizations")
    add_engine_args(p, engine_choice=False, engines=("raytrace",))   # --bounces: N orders (+ geometric tail) or all (the twin's default)
    p.set_defaults(func=cmd_twin)
