"""Analysis commands: ``validate`` (the QADA/pinhole approximation against physics) and ``design``
(aperture design charts). Their options are validated by the analyses' own models."""
from __future__ import annotations

from pathlib import Path

from ..estimate.imagepoints import INVERSES
from .common import (CLIError, Progress, add_engine_args, add_subcommand, check_out_dir, engine_flags_given,
                     engine_from_args, finite_float, options_from_flags, solver_choices, stage_log,
                     writing)

__all__ = ["add_commands"]

_FLAGS = {"gammas_deg": "--gamma-deg", "vary": "--vary"}


def _options(model, **kw):
    """Build an options model; its first validation error becomes a CLIError naming the flag."""
    from pydantic import ValidationError

    try:
        return model(**kw)
    except ValidationError as e:
        err = e.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        field = str(err["loc"][0]) if err["loc"] else ""
        head, _, rest = msg.partition(": ")
        if not field and head in model.model_fields:     # a model-level check names its field first
            field, msg = head, rest
        flag = _FLAGS.get(field, "--" + field.replace("_", "-")) if field else "options"
        raise CLIError(f"{flag}: {msg}") from None


def cmd_validate(args) -> None:
    from ..analysis.validate import ValidateOptions, run_validation
    from ..config import QADA, load_scene
    from ..report.validate import write_validation

    engine = engine_from_args(args, "raytrace")
    gammas = tuple(args.gamma_deg) if args.gamma_deg else (0.0, 120.0, 240.0)
    opts = _options(ValidateOptions, quick=args.quick, gammas_deg=gammas, algorithm=args.algorithm,
                    raytrace=not args.no_raytrace, electronics=not args.no_electronics, engine=engine)
    check_out_dir(args.out)
    scene = load_scene(args.scene)
    if not isinstance(scene.receiver, QADA):
        raise CLIError(f"SCENE {args.scene}: validate needs a QADA receiver")
    bar = Progress(args, "validate")
    try:
        res = run_validation(scene, opts, log=stage_log(args, "validate"), progress=bar)
    finally:
        bar.close()
    with writing(args.out):
        files = write_validation(res, Path(args.out))
    for p in files:
        print(p)


def cmd_design(args) -> None:
    from ..analysis.design import (VARIANTS, Checkpoint, DesignOptions, best_scene, check_design, compare_apertures,
                                   parse_vary, run_design)
    from ..config.dump import scene_toml
    from ..config import QADA, RaytraceOptions, load_scene
    from ..errors import InputError
    from ..report.design import write_apertures, write_design

    if not args.vary and not args.mesh:
        raise CLIError("--vary: give one or two --vary KEY=LO..HIunit (and/or --mesh FILE)")
    for m in args.mesh:
        if not Path(m).is_file():
            raise CLIError(f"--mesh: file {m!r} not found")
    if len(args.vary) > 2:
        raise CLIError(f"--vary: at most two keys (a 2-D chart), got {len(args.vary)}")
    vary = []
    for spec in args.vary:
        try:
            vary.append(parse_vary(spec))
        except ValueError as e:
            raise CLIError(f"--vary {e}") from None
    # the ray tracer's flags go to the mesh apertures, the hybrid engine's to the room's light probes
    engine = options_from_flags(args, "raytrace")
    probes = options_from_flags(args, "hybrid")
    probe_only = [k for k in engine_flags_given(args) if k not in RaytraceOptions.model_fields]
    gammas = tuple(args.gamma_deg) if args.gamma_deg else (0.0, 120.0, 240.0)
    compare = tuple(x.strip() for x in args.compare.split(",")) if args.compare else ()
    bad = next((x for x in compare if x not in VARIANTS), None)
    if bad is not None:
        raise CLIError(f"--compare: unknown receiver {bad!r}; choose two or three of {', '.join(VARIANTS)}")
    if args.write_scene:
        if not args.vary:
            raise CLIError("--write-scene: needs a --vary sweep (its best design is written)")
        ws = Path(args.write_scene)
        if ws.suffix.lower() != ".toml":
            raise CLIError(f"--write-scene: {args.write_scene!r} must end in .toml")
        check_out_dir(str(ws.parent), "--write-scene")
    opts = _options(DesignOptions, vary=vary, steps=args.steps, gammas_deg=gammas, quick=args.quick,
                    noise=args.noise, snr_db=args.snr_db, ambient_w_m2=args.ambient_w_m2,
                    realizations=args.realizations, algorithm=args.algorithm, linearity=args.linearity,
                    seed=args.seed or 0, ideal_adc=args.ideal_adc, inverse=args.inverse, engine=engine, mc=args.mc,
                    tolerance_study=not args.no_tolerance, room=args.room, probes=probes, compare=compare)
    check_out_dir(args.out)
    scene = load_scene(args.scene)
    if not isinstance(scene.receiver, QADA):
        raise CLIError(f"SCENE {args.scene}: design needs a QADA receiver")
    for m in args.mesh:                  # the scene's own check of an aperture mesh, before any work
        try:
            scene.replace({"receiver.aperture.shape": "mesh", "receiver.aperture.mesh": str(m)})
        except InputError as e:          # its last line names the key and the reason
            raise CLIError(f"--mesh {m}: {str(e).splitlines()[-1].strip()}") from None
    no_room = args.room == "none" or (args.room is None and scene.room is None)
    if probe_only and no_room:
        raise CLIError(f"--{probe_only[0].replace('_', '-')}: a light-probe option, only meaningful with a room "
                       "(--room SCENE, or a design scene with a room)")
    if args.room not in (None, "none"):
        try:
            room = load_scene(args.room)
        except InputError as e:          # its last line names the key and the reason
            raise CLIError(f"--room {args.room}: {str(e).splitlines()[-1].strip()}") from None
        if room.room is None:
            raise CLIError(f"--room {args.room}: the scene has no room")
    if opts.vary:
        try:
            check_design(scene, opts)
        except InputError as e:          # names the varied key and why it changes nothing
            raise CLIError("--" + str(e).replace("vary: ", "vary ", 1)) from None
    say = stage_log(args, "design")
    out = Path(args.out)
    if opts.vary:
        try:
            ckpt = Checkpoint.open(out / ".design", scene, opts.effective(), args.resume)
        except InputError as e:
            raise CLIError(f"--out {args.out}: {e}") from None
        if ckpt.done() and say:
            say(f"resuming: {ckpt.done()} design(s) finished before are read from {ckpt.folder}")
        bar = Progress(args, "design")
        try:
            res = run_design(scene, opts, log=say, progress=bar, checkpoint=ckpt)
        finally:
            bar.close()
        with writing(args.out):
            files = write_design(res, out)
        for p in files:
            print(p)
        if args.write_scene:
            try:
                chosen = best_scene(scene, res)
            except (InputError, ValueError) as e:
                raise CLIError(f"--write-scene: {str(e).splitlines()[-1]}") from None
            text = scene_toml(chosen, (
                f"{chosen.description}\nwritten by qadasim design from {args.scene}; eq. 3 fitted to the design's "
                "noise-free ratios over the grid poses\n"))
            with writing(args.write_scene, "--write-scene"):
                Path(args.write_scene).parent.mkdir(parents=True, exist_ok=True)   # checked makeable before the work
                Path(args.write_scene).write_text(text)
            print(args.write_scene)
        ckpt.remove()
    if args.mesh:
        res = compare_apertures(scene, args.mesh, opts.effective(), n_sweep=21 if opts.quick else 41, log=say)
        with writing(args.out):
            files = write_apertures(res, out, scene.name)
        for p in files:
            print(p)


def add_commands(sub) -> None:
    """Register ``validate`` and ``design``."""
    from ..analysis.design.options import VARIANTS, VARY_KEYS

    p = add_subcommand(sub, "validate", ["qadasim validate aparicio2021 --out runs/validate --quick",
                        "qadasim validate aparicio2021-room --out runs/validate-room --bounces 5"])
    p.add_argument("scene", help="scene TOML or bundled name (a QADA receiver)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (summary.json, summary.md, PNGs)")
    p.add_argument("--quick", action="store_true",
                   help="0.5 m grid, coarser sweeps, ray tracer at 4096 samples / 512 paths unless given")
    p.add_argument("--gamma-deg", dest="gamma_deg", type=float, action="append", metavar="DEG",
                   help="receiver yaw of the pose grid [deg], repeatable (default 0, 120, 240)")
    p.add_argument("--algorithm", choices=solver_choices(), default="lm", help="PnP algorithm (default lm)")
    p.add_argument("--no-raytrace", dest="no_raytrace", action="store_true", help="skip the ray-traced parts")
    p.add_argument("--no-electronics", dest="no_electronics", action="store_true",
                   help="skip the electronics error budget (not run with --quick anyway)")
    add_engine_args(p, engine_choice=False, engines=("raytrace",))
    p.set_defaults(func=cmd_validate)

    p = add_subcommand(sub, "design", ["qadasim design aparicio2021 --vary aperture.side=2..4mm --vary aperture.height=1.5..3.5mm "
                        "--out runs/design",
                        "qadasim design aparicio2021-room --vary hood.height=0..10mm --vary hood.inner_side=3..15mm "
                        "--realizations 0 --out runs/hood",
                        "qadasim design aparicio2021 --mesh assets/apertures/round_d2p75_thin.ply --out runs/apertures"])
    p.add_argument("scene", help="scene TOML or bundled name (a QADA receiver)")
    p.add_argument("--vary", action="append", metavar="KEY=LO..HIunit", default=[],
                   help=f"varied receiver key, once or twice; keys: {', '.join(VARY_KEYS)}")
    p.add_argument("--mesh", action="append", metavar="FILE", default=[],
                   help="aperture plate mesh (PLY/OBJ, body frame, mm) to compare with the scene's square "
                        "hole through the ray tracer; repeatable (e.g. assets/apertures/round_d2p75_thin.ply)")
    p.add_argument("--room", metavar="SCENE",
                   help="scene (TOML or bundled name) whose room and LEDs judge every design's multipath from its "
                        "light probes, built once (reflected/direct power, p scale κ, position bias with and without "
                        "the room-aware estimator); default: the design scene's own room if it has one; 'none': off. "
                        "Probe options: --probe-step-m, --degree, --directions, --probes, --replicas, …")
    p.add_argument("--steps", type=int, default=5, help="grid points per varied key, 2 … 41 (default 5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (design.json, design.md, charts)")
    p.add_argument("--quick", action="store_true", help="0.5 m pose grid, first γ only, 3 MC poses")
    p.add_argument("--noise", choices=["physical", "snr"], default="physical",
                   help="noise model of the CRLB and the Monte Carlo (default physical)")
    p.add_argument("--snr-db", dest="snr_db", type=finite_float, help="with --noise snr: the SNR [dB]")
    p.add_argument("--ambient-w-m2", dest="ambient_w_m2", type=finite_float, help="ambient irradiance [W/m²] (physical)")
    p.add_argument("--realizations", type=int, default=5,
                   help="Monte Carlo realizations per pose (0: skip the simulated error; default 5)")
    p.add_argument("--mc", choices=["grid", "table1"], default="grid",
                   help="Monte Carlo poses: grid = every covered grid pose and γ (RMSE ± s.e.), table1 = the paper's "
                        "Table 1 points at the first γ (default grid)")
    p.add_argument("--no-tolerance", dest="no_tolerance", action="store_true",
                   help="skip the tolerance study of the best design")
    p.add_argument("--gamma-deg", dest="gamma_deg", type=float, action="append", metavar="DEG",
                   help="receiver yaw of the pose grid [deg], repeatable (default 0, 120, 240)")
    p.add_argument("--algorithm", choices=solver_choices(), default="lm", help="PnP algorithm (default lm)")
    p.add_argument("--linearity", type=finite_float, default=0.01, help="relative tolerance of the linear range [-] (default 0.01)")
    p.add_argument("--inverse", choices=("auto", *INVERSES), default="auto",
                   help="ratios → image points for the simulated error: eq3 (calibrated eq. 3), exact (the analytic "
                        "model's exact inverse), auto (default: exact for round or turned holes, where eq. 3 leaves "
                        "≈ 0.5 m of bias, eq3 for a square or a mesh)")
    p.add_argument("--compare", metavar="R1,R2[,R3]",
                   help=f"compare receivers over one sweep: two or three of {', '.join(VARIANTS)} (the scene's hole "
                        "as a square, a round hole as wide, the square under a black hood); one --vary key they all "
                        "have (aperture.side is the round hole's diameter)")
    p.add_argument("--resume", action="store_true",
                   help="continue a killed run in --out (its finished designs are kept in OUT/.design)")
    p.add_argument("--write-scene", dest="write_scene", metavar="FILE.toml",
                   help="write the best design as a ready scene, with its fitted eq.-3 calibration")
    p.add_argument("--ideal-adc", dest="ideal_adc", action="store_true",
                   help="no ADC quantization/clipping (the CRLB ignores quantization)")
    add_engine_args(p, engine_choice=False)
    p.set_defaults(func=cmd_design)
