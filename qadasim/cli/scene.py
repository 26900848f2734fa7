"""Commands on one scene: ``scene``, ``render``, ``solve``, ``locate``, ``estimate``, ``calibrate``."""
from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from ..config import QADA, load_scene, scene_to_si
from ..engines import render
from ..estimate.calibrate import fit_eq3
from ..estimate.pnp import ALGORITHMS, solve_pnp
from ..geometry import project
from ..pipeline import INVERSES, estimate, locate, pnp_limits, summarize
from ..plots.signal import plot_acquisition
from ..report.export import FORMATS as EXPORT_FORMATS
from ..report.export import write_response
from ..signal import trace
from ..config.signal import SNR_REFERENCES
from ..report.channel import EXPORT_SUFFIXES, write_channel, write_channel_map
from .common import (CLIError, add_engine_args, add_front_end_args, add_pose_args, add_subcommand, check_out_dir,
                     check_out_file, dump, engine_from_args, err_dict, finite_float, front_end_from_args, front_end_text,
                     num, plain, pose_dict, poses_from_args, progress_default, read_csv)

__all__ = ["add_commands", "MAX_SIMULATE"]

#: most poses ``calibrate --simulate`` draws (each costs a render and, with noise, a signal-chain run)
MAX_SIMULATE = 1_000_000


def _engine(args):
    fixed = {"progress": progress_default(args)} if args.engine in ("raytrace", "hybrid") else {}
    return engine_from_args(args, **fixed)


def cmd_scene(args):
    sc = load_scene(args.scene)
    d = scene_to_si(sc)
    if args.json:
        dump(d)
        return
    print(f"{sc.name}: {sc.description}")
    print(f"  room: {'free space' if sc.room is None else sc.room.kind + ' ' + str(sc.room.size_m) + ' m'}")
    for led in sc.leds:
        print(f"  LED {led.id}: {led.position_m} m, {led.power_w} W, {led.pattern.type}, code {led.code}")
    r = sc.receiver
    print(f"  receiver: {r.type}")
    print("  (use --json for the fully resolved scene in SI units)")


def cmd_render(args):
    opts = _engine(args)
    check_out_file(args.out)
    suffix = Path(args.out).suffix.lower() if args.out else ".json"
    known = (".json", *dict.fromkeys((*EXPORT_SUFFIXES, *EXPORT_FORMATS)))
    if suffix not in known:
        raise CLIError(f"--out: unknown format {suffix!r}; use {', '.join(known)}")
    if suffix == ".csv" and args.engine != "raytrace":
        raise CLIError("--out: the flat CIR table (.csv) needs --engine raytrace")
    sc = load_scene(args.scene)
    poses = poses_from_args(args)
    resp = render(sc, poses, engine=args.engine, options=opts)
    if suffix in EXPORT_FORMATS:          # .mat, .h5, .hdf5: named dims and units, read back by read_response
        print(write_response(resp, args.out))
        return
    if suffix != ".json":
        print(write_channel(resp, args.out))
        return
    out = {"scene": sc.name, "engine": resp.engine, "units": "W, A; pose in m and degrees",
           "quadrants": ["Q1", "Q2", "Q3", "Q4"] if resp.n_quadrants == 4 else ["PD"],
           "rays_traced": int(resp.rays_traced),
           "poses": resp.to_json(cir=args.cir)}
    if resp.led_power_w is not None:
        h = resp.dc_gain()
        for rec, hp in zip(out["poses"], range(resp.n_poses)):
            for k, led in enumerate(rec["leds"]):
                led["dc_gain"] = {"los": h["los"][hp, k].tolist(), "orders": h["orders"][hp, k].T.tolist(),
                                  "tail": h["tail"][hp, k].tolist(), "total": h["total"][hp, k].tolist()}
    if resp.cir_bin_s is not None:
        out["cir_bin_s"] = resp.cir_bin_s
    if resp.engine == "raytrace":
        keys = ("variant", "threads", "receiver", "source", "seed", "samples", "direct_replicas", "bounces",
                "orders_traced", "paths_per_pose", "photons_per_led", "multipath_replicas", "multipath_mode",
                "angular", "truncation")
        out["raytrace"] = {k: resp.meta.get(k) for k in keys} | {
            "time_s": {k: round(v, 3) for k, v in resp.meta["time_s"].items()}}
    if args.json or args.out:
        dump(out, args.out)
        return
    for rec in out["poses"]:
        q = rec["pose"]
        print(f"pose x = {plain(q['x'])} m, y = {plain(q['y'])} m, z = {plain(q['z'])} m, α = {plain(q['alpha_deg'])}°, "
              f"β = {plain(q['beta_deg'])}°, γ = {plain(q['gamma_deg'])}°")
        for led in rec["leds"]:
            p = ", ".join(f"{v:.4e}" for v in led["power_w"])
            px = "—" if led["px"] is None else f"{led['px']:+.5f}"
            py = "—" if led["py"] is None else f"{led['py']:+.5f}"
            print(f"  {led['id']:>4} {led['status']:<11} P=[{p}] W  px={px} py={py}")


def cmd_solve(args):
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
    res = solve_pnp(sc.led_positions, img, sc.calibration.height, args.algorithm, refine=args.refine,
                    **pnp_limits(sc))
    cols = ["pose_id", "x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg", "reprojection_rms", "ok", "reason"]
    rows = []
    for a, pid in enumerate(pids):
        q = res.poses[a]
        vals = [q[0], q[1], q[2], *np.degrees(q[3:])]
        rows.append([pid, *("" if math.isnan(v) else f"{v:.9g}" for v in vals),
                     "" if math.isnan(res.reprojection_rms[a]) else f"{res.reprojection_rms[a]:.6g}",
                     "true" if res.ok[a] else "false", res.reason[a]])
    fh = open(args.out, "w", newline="") if args.out else sys.stdout
    try:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows(rows)
    finally:
        if args.out:
            fh.close()


def _estimate_json(sc, est, summary=None) -> dict:
    P, R = est.ok.shape
    poses = []
    for i in range(P):
        reals = []
        for j in range(R):
            reals.append({"ok": bool(est.ok[i, j]), "reason": str(est.reason[i, j]),
                          "estimate": pose_dict(est.poses[i, j]) if est.ok[i, j] else None,
                          "error": err_dict(est.errors, i, j) if est.ok[i, j] else None,
                          "reprojection_rms_m": num(est.reprojection_rms[i, j]),
                          "leds_detected": [sc.led_ids[k] for k in np.flatnonzero(est.detected[i, j])]})
        poses.append({"truth": pose_dict(est.truth[i]), "realizations": reals})
    out = {"scene": sc.name, "algorithm": est.algorithm, "engine": est.meta.get("engine"),
           "inverse": est.meta.get("inverse"), "poses": poses}
    if summary is not None:
        out["summary"] = summary
    return out


def cmd_locate(args):
    opts = _engine(args)
    sc = load_scene(args.scene)
    poses = poses_from_args(args)
    est = locate(sc, poses, engine=args.engine, algorithm=args.algorithm, inverse=args.inverse, options=opts,
                 room_model=args.room_model)
    if args.json:
        dump(_estimate_json(sc, est))
        return
    for i in range(est.ok.shape[0]):
        t = pose_dict(est.truth[i])
        print("truth    ", "  ".join(f"{k}={v:+.4f}" for k, v in t.items()))
        if est.ok[i, 0]:
            e = pose_dict(est.poses[i, 0])
            print("estimate ", "  ".join(f"{k}={v:+.4f}" for k, v in e.items()))
            d = err_dict(est.errors, i)
            print("error    ", "  ".join(f"{k}={v:+.3g}" for k, v in d.items()))
        else:
            print("estimate  none:", est.reason[i, 0])


def cmd_estimate(args):
    opts = _engine(args)
    check_out_file(args.plot, "--plot")
    if args.realizations < 1:
        raise CLIError(f"--realizations: must be ≥ 1, got {args.realizations}")
    sc = front_end_from_args(load_scene(args.scene), args)
    poses = poses_from_args(args)
    est = estimate(sc, poses, engine=args.engine, algorithm=args.algorithm, inverse=args.inverse,
                   realizations=args.realizations, seed=args.seed or 0, snr_db=args.snr_db,
                   noise=args.noise, ratio_rule=args.ratio_rule, snr_reference=args.snr_reference, options=opts,
                   room_model=args.room_model)
    summ = summarize(est)
    m = est.meta["measurement"]
    if args.plot:
        tr = trace(est.response.subset([0]), sc, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise,
                   snr_reference=args.snr_reference)
        fig = plot_acquisition(tr)
        fig.savefig(args.plot, dpi=130)
    if args.json:
        out = _estimate_json(sc, est, summ)
        out["front_end"] = m.front_end_json()
        dump(out)
        return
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


def cmd_calibrate(args):
    sc = load_scene(args.scene)
    if not isinstance(sc.receiver, QADA):
        raise CLIError(f"SCENE {args.scene}: eq. (3) calibrates a QADA receiver (receiver.type = 'qada'), "
                       f"not a {sc.receiver.type}")
    if (args.data is None) == (args.simulate is None):
        raise CLIError("give exactly one of --data FILE.csv or --simulate N")
    if args.data is not None:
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
        px = np.array([r["px"] for r in rows])
        py = np.array([r["py"] for r in rows])
        poses[:, 3:] = np.radians(poses[:, 3:])
        k = np.array([ids.index(r["led"]) for r in rows])
        xr = project(sc.led_positions, poses, sc.calibration.height)[np.arange(len(rows)), k]
        source = str(args.data)
    else:
        if not 2 <= args.simulate <= MAX_SIMULATE:
            raise CLIError(f"--simulate: need 2 … {MAX_SIMULATE:,} poses, got {args.simulate}")
        rng = np.random.default_rng(args.seed or 0)
        n = args.simulate
        poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
                      rng.uniform(0, 2 * np.pi, n)]
        if args.snr_db is None and args.noise is None:
            resp = render(sc, poses)
            px, py = resp.ratios()
            source = f"{n} simulated poses, noise-free"
        else:
            est = estimate(sc, poses, realizations=1, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise)
            m = est.meta["measurement"]
            px, py = m.px[:, 0], m.py[:, 0]
            source = f"{n} simulated poses through the signal chain ({m.settings.noise.mode})"
        xr = project(sc.led_positions, poses, sc.calibration.height)
    fit = fit_eq3(xr, px, py, sc.calibration.side)
    out = {"scene": sc.name, "data": source, "fit": fit.as_dict(),
           "scene_calibration": {"focal_scale": sc.calibration.focal_scale, "skew_rad": sc.calibration.skew_rad,
                                 "center_mm": list(sc.calibration.center_mm)},
           "note": "l and h_ap held at the scene's calibration values; only l·λ/h_ap is identifiable"}
    if args.json:
        dump(out)
        return
    d = fit.as_dict()
    print(f"eq. (3) fit from {source} ({d['n_used']} of {d['n_total']} points used)")
    print(f"  λ   = {d['focal_scale']:.5f} ± {d['focal_scale_stderr']:.5f}   (scene: {sc.calibration.focal_scale})")
    print(f"  δ   = {d['skew_rad']:.5f} ± {d['skew_rad_stderr']:.5f} rad   (scene: {sc.calibration.skew_rad})")
    print(f"  x_c = {d['center_mm'][0]:.5f} ± {d['center_stderr_mm'][0]:.5f} mm, y_c = {d['center_mm'][1]:.5f} ± "
          f"{d['center_stderr_mm'][1]:.5f} mm   (scene: {list(sc.calibration.center_mm)})")
    print(f"  residual RMS {d['residual_rms_um']:.3f} µm")


def cmd_channel(args):
    opts = _engine(args)
    check_out_dir(args.out)
    sc = load_scene(args.scene)
    g = sc.grid
    if args.step is not None:
        if not (args.step > 0 and math.isfinite(args.step)):
            raise CLIError(f"--step: must be a positive number of metres, got {args.step}")
        g = g.model_copy(update={"step_m": args.step})
    z = g.z_m if args.height is None else args.height
    if not math.isfinite(z):
        raise CLIError("--height: must be a finite number of metres")
    pts = g.points()
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    poses = np.column_stack([pts[:, :2], np.full(len(pts), z), np.zeros((len(pts), 3))])
    resp = render(sc, poses, engine=args.engine, options=opts)
    for f in write_channel_map(resp, xs, ys, args.out, sc.name):
        print(f)


# --------------------------------------------------------------------------- parsers
def _room_arg(p) -> None:
    p.add_argument("--room-model", metavar="SCENE", help="room-aware estimation: fit the pose with this assumed "
                   "room's forward model (direct light and its light probes' reflected light) instead of PnP; a "
                   "scene without a room fits the direct light alone (--algorithm is then not used)")


def add_commands(sub) -> None:
    """Register the scene commands on an argparse subparsers object."""
    p = add_subcommand(sub, "scene", "validate a scene and print it (resolved, SI)",
                       ["qadasim scene aparicio2021", "qadasim scene my_room.toml --json > resolved.json"])
    p.add_argument("scene", help="scene TOML, or a bundled name (aparicio2021, aparicio2021-room, "
                                 "aparicio2021-experiment)")
    p.add_argument("--json", action="store_true", help="print the fully resolved scene in SI units as JSON")
    p.set_defaults(func=cmd_scene)

    p = add_subcommand(sub, "render", "optical power per LED and quadrant for poses",
                       ["qadasim render aparicio2021 --pose 0.5 0.5 0 0 0 30",
                        "qadasim render aparicio2021-room --poses scenes/table1.csv --engine raytrace --json"])
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    add_engine_args(p)
    p.add_argument("--cir", action="store_true", help="include the channel impulse response (raytrace)")
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'render JSON')")
    p.add_argument("--out", metavar="FILE", help="write the result to this file: .json (the JSON below), "
                   ".npz (arrays), .csv (flat CIR table, raytrace), .mat (MATLAB) or .h5/.hdf5 (HDF5): every array "
                   "with its dims and units, the DC gains included (qadasim.report.export)")
    p.set_defaults(func=cmd_render)

    p = add_subcommand(sub, "channel", "VLC channel over the scene's floor grid: DC gains by order, delays, a map",
                       ["qadasim channel aparicio2021-room --engine raytrace --out runs/channel",
                        "qadasim channel my_pd_room.toml --engine raytrace --step 0.2 --bounces all --out runs/pd"])
    p.add_argument("scene", help="scene TOML or bundled name (QADA or bare photodiode receiver)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (channel.json, channel.npz, "
                   "dc_gain_map.png)")
    p.add_argument("--step", type=finite_float, metavar="M", help="grid step [m] (default: the scene's grid)")
    p.add_argument("--height", type=finite_float, metavar="M", help="receiver height z [m] (default: the scene's grid)")
    add_engine_args(p)
    p.set_defaults(func=cmd_channel)

    p = add_subcommand(sub, "solve", "PnP on image points from a CSV (pose_id,led,x_r,y_r)",
                       ["qadasim solve aparicio2021 --image-points points.csv --algorithm lm --out poses.csv"])
    p.add_argument("scene", help="scene TOML or bundled name (its LEDs and calibration height)")
    p.add_argument("--image-points", required=True, metavar="FILE.csv",
                   help="columns pose_id,led,x_r,y_r; image points [m], eq. (4) convention")
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--refine", action="store_true", help="polish with Levenberg–Marquardt")
    p.add_argument("--out", metavar="FILE.csv", help="write the poses here (default: stdout)")
    p.set_defaults(func=cmd_solve)

    p = add_subcommand(sub, "locate", "noise-free end to end: render → ratios → image points → PnP",
                       ["qadasim locate aparicio2021 --pose 0.5 0.5 0 0 0 30 --algorithm lm --inverse exact"])
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    add_engine_args(p)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--inverse", choices=INVERSES, default="eq3",
                   help="ratios → image points: eq. (3) or the exact inverse of the sensor model (default eq3)")
    _room_arg(p)
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'locate JSON')")
    p.set_defaults(func=cmd_locate)

    p = add_subcommand(sub, "estimate", "end to end with the CDMA signal chain and noise realizations",
                       ["qadasim estimate aparicio2021 --pose 0.5 0.5 0 0 0 30 --snr-db 10 --realizations 50",
                        "qadasim estimate aparicio2021 --poses scenes/table1.csv --noise physical --json"])
    p.add_argument("scene", help="scene TOML or bundled name")
    add_pose_args(p)
    add_engine_args(p)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--inverse", choices=INVERSES, default="eq3",
                   help="ratios → image points: eq. (3) or the exact inverse (default eq3)")
    _room_arg(p)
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
    p.add_argument("--plot", metavar="FILE.png", help="figure of the acquired signals of the first pose")
    p.add_argument("--json", action="store_true", help="print JSON (keys in README, 'estimate JSON')")
    p.set_defaults(func=cmd_estimate)

    p = add_subcommand(sub, "calibrate", "fit eq. (3)'s λ, δ, x_c, y_c from known poses and ratios",
                       ["qadasim calibrate aparicio2021-experiment --simulate 200 --snr-db 20",
                        "qadasim calibrate my_scene.toml --data measured.csv --json"])
    p.add_argument("scene", help="scene TOML or bundled name")
    p.add_argument("--data", metavar="FILE.csv", help="columns x,y,z,alpha_deg,beta_deg,gamma_deg,led,px,py")
    p.add_argument("--simulate", type=int, metavar="N", help="simulate N random known poses of the scene")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snr-db", type=finite_float, help="with --simulate: through the signal chain at this SNR [dB]")
    g.add_argument("--noise", choices=["snr", "physical", "none"], help="with --simulate: noise mode")
    p.add_argument("--seed", type=int, help="seed of the simulated poses and noise (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_calibrate)
