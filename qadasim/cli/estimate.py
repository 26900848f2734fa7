"""Pose estimation on one scene: ``solve`` (PnP on given image points), ``locate`` (noise-free),
``estimate`` (through the CDMA signal chain) and ``calibrate`` (eq. (3) from known poses)."""
from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from ..config.signal import SNR_REFERENCES
from ..estimate.roomcal import GROUPS
from ..estimate.imagepoints import INVERSES
from .common import (PLOT_SUFFIXES, CLIError, add_engine_args, add_front_end_args, add_pose_args, add_subcommand,
                     check_out_dir, check_out_file, dump, engine_flags, engine_from_args, finite_float, front_end_from_args, front_end_text,
                     light_line, poses_from_args, progress_default, read_csv, solver_choices, writing)

__all__ = ["add_commands"]


def cmd_solve(args):
    from ..config import load_scene
    from ..pipeline import solve

    check_out_file(args.out)
    sc = load_scene(args.scene)
    ids = sc.led_ids
    groups: dict[str, dict[str, tuple[float, float]]] = {}
    flag = "--image-points"
    for i, row in read_csv(args.image_points, flag, ["pose_id", "led", "x_r", "y_r"], ["x_r", "y_r"]):
        if row["led"] not in ids:
            raise CLIError(f"{flag} {args.image_points}: line {i}: led {row['led']!r} is not in the scene {ids}")
        g = groups.setdefault(row["pose_id"], {})
        if row["led"] in g:
            raise CLIError(f"{flag} {args.image_points}: line {i}: LED {row['led']} given twice for pose "
                           f"{row['pose_id']}")
        g[row["led"]] = (row["x_r"], row["y_r"])
    if not groups:
        raise CLIError(f"--image-points {args.image_points}: no rows")
    pids = list(groups)
    img = np.full((len(pids), len(ids), 2), np.nan)
    for a, pid in enumerate(pids):
        for lid, xy in groups[pid].items():
            img[a, ids.index(lid)] = xy
    est = solve(sc, img, np.all(np.isfinite(img), axis=-1), args.algorithm, refine=args.refine)
    cols = ["pose_id", "x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg", "reprojection_rms", "ok", "reason"]
    rows = []
    for a, pid in enumerate(pids):
        q, rms = est.poses[a, 0], est.reprojection_rms[a, 0]
        vals = [q[0], q[1], q[2], *np.degrees(q[3:])]
        rows.append([pid, *("" if math.isnan(v) else f"{v:.9g}" for v in vals), "" if math.isnan(rms) else f"{rms:.6g}",
                     "true" if est.ok[a, 0] else "false", est.reason[a, 0]])
    if not args.out:
        w = csv.writer(sys.stdout)
        w.writerow(cols)
        w.writerows(rows)
        return
    with writing(args.out), open(args.out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(rows)


def cmd_locate(args):
    from ..config import load_scene
    from ..engines import resolve_engine
    from ..pipeline import locate, pose_json

    sc = load_scene(args.scene)
    engine = resolve_engine(args.engine, sc)
    opts = engine_from_args(args, engine, progress=progress_default(args))
    res = locate(sc, poses_from_args(args), engine=engine, algorithm=args.algorithm, inverse=args.inverse,
                 options=opts, room_model=args.room_model)
    est = res.only()
    if args.json:
        dump({"scene": sc.name} | est.to_json())
        return
    print(light_line(sc, res.response))
    for i, rec in enumerate(est.to_json()["poses"]):
        print("truth    ", "  ".join(f"{k}={v:+.4f}" for k, v in rec["truth"].items()))
        r = rec["realizations"][0]
        if r["ok"]:
            print("estimate ", "  ".join(f"{k}={v:+.4f}" for k, v in pose_json(est.poses[i, 0]).items()))
            print("error    ", "  ".join(f"{k}={v:+.3g}" for k, v in r["error"].items()))
        else:
            print("estimate  none:", r["reason"])


def cmd_estimate(args):
    from ..config import load_scene
    from ..engines import resolve_engine
    from ..pipeline import estimate, summarize

    plot_format = check_out_file(args.plot, "--plot", PLOT_SUFFIXES)
    if args.realizations < 1:
        raise CLIError(f"--realizations: must be ≥ 1, got {args.realizations}")
    if args.record_format and not args.record:
        raise CLIError("--record-format: only with --record DIR")
    if args.record:
        check_out_dir(args.record, "--record")
    sc = front_end_from_args(load_scene(args.scene), args)
    engine = resolve_engine(args.engine, sc)
    opts = engine_from_args(args, engine, progress=progress_default(args))
    poses = poses_from_args(args)
    recorder = None
    if args.record:
        from ..signal.recording import Recorder

        Path(args.record).mkdir(parents=True, exist_ok=True)
        recorder = Recorder(args.record, sc, poses, args.realizations, fmt=args.record_format or "npz")
    res = estimate(sc, poses, engine=engine, algorithm=args.algorithm, inverse=args.inverse,
                   realizations=args.realizations, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise,
                   ratio_rule=args.ratio_rule, snr_reference=args.snr_reference, options=opts,
                   room_model=args.room_model, on_record=recorder, residual_test=args.residual_test)
    est, m = res.only(), res.measurement
    summ = summarize(est)
    if args.plot:
        from ..plots.signal import plot_acquisition
        from ..signal import trace

        tr = trace(res.response.subset([0]), sc, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise,
                   snr_reference=args.snr_reference)
        fig = plot_acquisition(tr)
        with writing(args.plot, "--plot"):
            fig.savefig(args.plot, dpi=130, format=plot_format[1:])
    if args.json:
        dump({"scene": sc.name} | est.to_json() | {"summary": summ, "front_end": m.front_end_json()})
        return
    print(light_line(sc, res.response))
    print(f"{est.ok.size} realizations, {100 * summ['ok_rate']:.1f} % with a pose, "
          f"LED detection rate {100 * summ['detection_rate']:.1f} %")
    print(front_end_text(m))
    print(f"{'':>10} {'mean':>10} {'median':>10} {'std':>10} {'p90':>10}")
    for k in ("x_m", "y_m", "z_m", "alpha_deg", "beta_deg", "gamma_deg", "position_m"):
        s = summ[k]
        if s is None:
            print(f"{k:>10}  (no poses)")
            continue
        print(f"{k:>10} {s['mean']:10.4g} {s['median']:10.4g} {s['std']:10.4g} {s['p90']:10.4g}")


def _read_walk(args, sc):
    """The rows of ``--data``: (poses (N, 6) [m, rad], LED indices (N,), px (N,), py (N,))."""
    need = ["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg", "led", "px", "py"]
    rows = read_csv(args.data, "--data", need, [c for c in need if c != "led"])
    ids = sc.led_ids
    for i, r in rows:
        if r["led"] not in ids:
            raise CLIError(f"--data {args.data}: line {i}: led {r['led']!r} is not in the scene {ids}")
        if abs(r["px"]) > 1 or abs(r["py"]) > 1:
            raise CLIError(f"--data {args.data}: line {i}: px, py must lie in [−1, 1] (quadrant ratios)")
    rows = [r for _, r in rows]
    poses = np.array([[r[c] for c in need[:6]] for r in rows])
    poses[:, 3:] = np.radians(poses[:, 3:])
    return (poses, np.array([ids.index(r["led"]) for r in rows]), np.array([r["px"] for r in rows]),
            np.array([r["py"] for r in rows]))


#: the hybrid engine's probe options ``calibrate --room`` offers (the rest: their defaults)
ROOM_FLAGS = ("--probe-step-m", "--degree", "--directions", "--replicas")


def _calibrate_room(args, sc):
    from ..analysis.calibration import MAX_WALK, calibrate_room, simulate_room_calibration
    from ..config.dump import scene_toml
    from ..engines import engine_options
    from ..errors import OptionsError

    if args.flat_field:
        raise CLIError("--room: fits the room's reflectances; --flat-field the quadrant gains: give one")
    check_out_file(args.write_scene, "--write-scene", (".toml",))
    given = {f[2:].replace("-", "_"): getattr(args, f[2:].replace("-", "_")) for f in ROOM_FLAGS}
    try:
        opts = engine_options("hybrid", {k: v for k, v in given.items() if v is not None})
    except OptionsError as e:
        name, _, rest = str(e).partition(": ")
        raise CLIError(f"--{name.replace('_', '-')}: {rest}") from None
    if args.start_offset is not None and not abs(args.start_offset) < 1.0:
        raise CLIError(f"--start-offset: a reflectance offset lies within ±1, got {args.start_offset:g}")
    if args.data is not None:
        if args.start_offset is not None:
            raise CLIError("--start-offset: only with --simulate (with --data the fit starts from the scene's ρ)")
        if args.sigma is not None and not args.sigma >= 0:
            raise CLIError(f"--sigma: must be ≥ 0, got {args.sigma}")
        poses, led, px, py = _read_walk(args, sc)
        res = calibrate_room(sc, poses, led, px, py, str(args.data), sigma=args.sigma, groups=args.groups,
                             options=opts)
    else:
        if not 1 <= args.simulate <= MAX_WALK:
            raise CLIError(f"--simulate: need 1 … {MAX_WALK:,} poses, got {args.simulate}")
        if args.noise not in (None, "none", "snr"):
            raise CLIError("--noise: with --room, a simulated walk is noise-free or at --snr-db")
        if args.sigma is not None:
            raise CLIError("--sigma: only with --data (a simulated walk's σ is predicted)")
        snr = args.snr_db if args.snr_db is not None else (sc.signal.noise.snr_db if args.noise == "snr" else None)
        res = simulate_room_calibration(sc, args.simulate, seed=args.seed or 0, snr_db=snr,
                                        start_offset=0.1 if args.start_offset is None else args.start_offset,
                                        groups=args.groups, options=opts)
    f = res.fit
    if args.write_scene:
        text = scene_toml(f.scene, f"{sc.description}\nreflectances of {', '.join(f.groups)} fitted by qadasim "
                                   f"calibrate --room from {res.data}\n")
        with writing(args.write_scene, "--write-scene"):
            Path(args.write_scene).write_text(text)
    if args.json:
        dump(res.to_json() | {"written": args.write_scene})
        return
    print(f"room reflectances from {res.data}: {f.n_poses} poses, {f.n_rows} rows; {f.iterations} iterations, "
          f"{f.builds} room models, {f.time_s:.1f} s{'' if f.converged else ' (not converged)'}")
    for j, g in enumerate(f.groups):
        truth = "" if res.truth is None else f", truth {res.truth[j]:g}: {(f.rho[j] - res.truth[j]) / f.stderr[j]:+.2f} σ"
        print(f"  {g:8s} ρ = {f.rho[j]:.5f} ± {f.stderr[j]:.5f}   (start {f.start[j]:g}{truth})")
    pv = "" if np.isnan(f.p_value) else f", p = {f.p_value:.3g}"
    print(f"  χ²/dof = {f.chi2:.4g}/{f.dof}{pv} (σ {f.sigma[0]}: {f.sigma[1]:.3g}), residual RMS {f.rms:.3g}")
    if args.write_scene:
        print(f"  wrote {args.write_scene}")


def cmd_calibrate(args):
    from ..analysis.calibration import MAX_SIMULATE, calibrate_eq3, flat_field, simulate_eq3, simulate_flat_field
    from ..config import QADA, load_scene

    sc = load_scene(args.scene)
    if not isinstance(sc.receiver, QADA):
        raise CLIError(f"SCENE {args.scene}: eq. (3) calibrates a QADA receiver (receiver.type = 'qada'), "
                       f"not a {sc.receiver.type}")
    if (args.data is None) == (args.simulate is None):
        raise CLIError("give exactly one of --data FILE.csv or --simulate N")
    if args.seed is not None and args.seed < 0:
        raise CLIError(f"--seed: must be ≥ 0, got {args.seed}")
    if args.room:
        return _calibrate_room(args, sc)
    for flag in ("write_scene", "start_offset", "sigma", "groups", *(f[2:].replace("-", "_") for f in ROOM_FLAGS)):
        if getattr(args, flag) is not None:
            raise CLIError(f"--{flag.replace('_', '-')}: only with --room")
    if args.data is not None:
        fit = flat_field if args.flat_field else calibrate_eq3
        res = fit(sc, *_read_walk(args, sc), str(args.data))
    else:
        if not 2 <= args.simulate <= MAX_SIMULATE:
            raise CLIError(f"--simulate: need 2 … {MAX_SIMULATE:,} poses, got {args.simulate}")
        sim = simulate_flat_field if args.flat_field else simulate_eq3
        res = sim(sc, args.simulate, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise)
    if args.json:
        dump(res.to_json())
        return
    if args.flat_field:
        d = res.fit.as_dict()
        print(f"flat field from {res.data} ({d['n_used']} of {d['n_total']} rows used)")
        for j, (g, e) in enumerate(zip(d["quadrant_gains"], d["quadrant_gains_stderr"]), 1):
            truth = "" if res.truth is None else f"   (simulated receiver: {res.truth[j - 1]:.5f})"
            print(f"  Q{j}: {g:.5f} ± {e:.5f}{truth}")
        print(f"  residual RMS {d['residual_rms']:.2e}")
        print("  scene: [signal.hardware.receiver] quadrant_gains = ["
              + ", ".join(f"{g:.6f}" for g in d["quadrant_gains"]) + "]")
        return
    d, c = res.fit.as_dict(), sc.calibration
    print(f"eq. (3) fit from {res.data} ({d['n_used']} of {d['n_total']} points used)")
    print(f"  λ   = {d['focal_scale']:.5f} ± {d['focal_scale_stderr']:.5f}   (scene: {c.focal_scale})")
    print(f"  δ   = {d['skew_rad']:.5f} ± {d['skew_rad_stderr']:.5f} rad   (scene: {c.skew_rad})")
    print(f"  x_c = {d['center_mm'][0]:.5f} ± {d['center_stderr_mm'][0]:.5f} mm, y_c = {d['center_mm'][1]:.5f} ± "
          f"{d['center_stderr_mm'][1]:.5f} mm   (scene: {list(c.center_mm)})")
    print(f"  residual RMS {d['residual_rms_um']:.3f} µm")


# --------------------------------------------------------------------------- parsers
def _room_arg(p) -> None:
    p.add_argument("--room-model", metavar="SCENE", help="room-aware estimation: fit the pose with this assumed "
                   "room's forward model (direct light and its light probes' reflected light) instead of PnP; a "
                   "scene without a room fits the direct light alone (--algorithm is then not used)")


def _pose_args(p) -> None:
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    add_engine_args(p)
    p.add_argument("--algorithm", choices=solver_choices(), default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--inverse", choices=INVERSES, default="eq3",
                   help="ratios → image points: eq. (3) or the exact inverse of the sensor model (default eq3)")
    _room_arg(p)


def add_commands(sub) -> None:
    """Register ``solve``, ``locate``, ``estimate`` and ``calibrate``."""
    p = add_subcommand(sub, "solve", ["qadasim solve aparicio2021 --image-points points.csv --algorithm lm "
                                      "--out poses.csv"])
    p.add_argument("scene", help="scene TOML or bundled name (its LEDs and calibration height)")
    p.add_argument("--image-points", required=True, metavar="FILE.csv",
                   help="columns pose_id,led,x_r,y_r; image points [m], eq. (4) convention")
    p.add_argument("--algorithm", choices=solver_choices(), default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--refine", action="store_true", help="polish with Levenberg–Marquardt")
    p.add_argument("--out", metavar="FILE.csv", help="write the poses here (default: stdout)")
    p.set_defaults(func=cmd_solve)

    p = add_subcommand(sub, "locate", ["qadasim locate aparicio2021 --pose 0.5 0.5 0 0 0 30 --algorithm lm "
                                       "--inverse exact"])
    _pose_args(p)
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'locate JSON')")
    p.set_defaults(func=cmd_locate)

    p = add_subcommand(sub, "estimate", ["qadasim estimate aparicio2021 --pose 0.5 0.5 0 0 0 30 --snr-db 10 "
                                         "--realizations 50",
                                         "qadasim estimate aparicio2021 --poses scenes/table1.csv --noise physical "
                                         "--json"])
    _pose_args(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snr-db", type=finite_float, help="noise mode 'snr' at this SNR [dB]")
    g.add_argument("--noise", choices=["snr", "physical", "none"], help="noise mode (default: the scene's)")
    p.add_argument("--snr-reference", choices=(*SNR_REFERENCES, "paper"),
                   help="what the SNR is measured on: sum (qadasim's definition), measured (each acquired signal, "
                        "MATLAB awgn 'measured'), quadrant, led, matched, or paper (the preset: measured) "
                        "(default: the scene's; see qadasim.signal.noise)")
    add_front_end_args(p)
    p.add_argument("--ratio-rule", choices=["peak-lag", "paper-max"],
                   help="peak-lag: signed correlations at the sum channel's peak; paper-max: max(r)/max(s) as "
                        "eqs. 1–2 literally (default: the scene's)")
    p.add_argument("--realizations", type=int, default=50, help="noise realizations per pose (default 50)")
    p.add_argument("--plot", metavar="FILE.png", help="figure of the acquired signals of the first pose "
                   f"({', '.join(PLOT_SUFFIXES)})")
    p.add_argument("--record", metavar="DIR", help="write the acquired records (the receiver as built) to "
                   "DIR/pose_<id>.npz, one acquisition file per pose with its realizations (docs/recording.md; "
                   "qadasim decode reads them)")
    p.add_argument("--record-format", choices=["npz", "h5"], help="acquisition file format of --record "
                   "(default npz)")
    p.add_argument("--residual-test", action="store_true",
                   help="PnP: call a pose whose reprojection residual the expected noise does not explain poor_fit "
                        "(χ², false-alarm rate 1e-3; room-aware fits are always judged)")
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'estimate JSON')")
    p.set_defaults(func=cmd_estimate)

    p = add_subcommand(sub, "calibrate", ["qadasim calibrate aparicio2021-experiment --simulate 200 --snr-db 20",
                                          "qadasim calibrate my_scene.toml --data measured.csv --json",
                                          "qadasim calibrate aparicio2021-room --room --simulate 20 --snr-db 30 "
                                          "--write-scene fitted.toml"])
    p.add_argument("scene", help="scene TOML or bundled name")
    p.add_argument("--data", metavar="FILE.csv", help="columns x,y,z,alpha_deg,beta_deg,gamma_deg,led,px,py")
    p.add_argument("--simulate", type=int, metavar="N", help="simulate N random known poses of the scene")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snr-db", type=finite_float, help="with --simulate: through the signal chain at this SNR [dB]")
    g.add_argument("--noise", choices=["snr", "physical", "none"], help="with --simulate: noise mode")
    p.add_argument("--seed", type=int, help="seed of the simulated poses and noise (default 0)")
    p.add_argument("--flat-field", action="store_true",
                   help="fit the quadrant gains (flat field) instead of eq. (3): the result goes in the scene's "
                        "signal.hardware.receiver.quadrant_gains")
    p.add_argument("--room", action="store_true",
                   help="fit the room's reflectances (walls, ceiling, floor) to the walk instead of eq. (3), with the "
                        "hybrid engine's light probes (qadasim.estimate.roomcal); ratios cancel the LEDs' powers, "
                        "so those are not fitted")
    p.add_argument("--groups", nargs="+", choices=GROUPS, help="with --room: the surfaces to fit (default: every "
                   "surface that is not black)")
    p.add_argument("--start-offset", type=finite_float, metavar="DRHO",
                   help="with --room --simulate: start the fit from the scene's reflectances + DRHO (default 0.1)")
    p.add_argument("--sigma", type=finite_float, help="with --room --data: the ratios' noise σ (default: estimated "
                   "from the residual, so χ²/dof is 1 by construction)")
    hybrid = engine_flags(("hybrid",))
    for flag in ROOM_FLAGS:
        kw = dict(hybrid[flag])
        kw["help"] = "with --room: " + kw.get("help", "")
        p.add_argument(flag, **kw)
    p.add_argument("--write-scene", metavar="OUT.toml", help="with --room: write the fitted room as a scene file "
                   "(use it as --room-model of locate/estimate)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_calibrate)
