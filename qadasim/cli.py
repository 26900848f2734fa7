"""The ``qadasim`` command line.

Positions are in m and angles in degrees on the command line; JSON output is SI except where a key
says ``_deg``. Every subcommand validates its inputs before doing any work.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import __version__

EXIT_USAGE = 2


class CLIError(Exception):
    """A bad argument or input file (message names it and the reason)."""


# --------------------------------------------------------------------------- helpers
def _scene(arg: str):
    from .config import load_scene

    return load_scene(arg)


def _read_poses_csv(path: str) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise CLIError(f"--poses: file {path!r} not found")
    need = ["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"]
    with p.open(newline="") as f:
        rd = csv.DictReader(f)
        missing = [c for c in need if c not in (rd.fieldnames or [])]
        if missing:
            raise CLIError(f"--poses {path}: missing column(s) {missing}; need {','.join(need)}")
        rows = []
        for i, row in enumerate(rd, start=2):
            try:
                rows.append([float(row[c]) for c in need])
            except (TypeError, ValueError):
                raise CLIError(f"--poses {path}: line {i}: non-numeric value in {need}") from None
    if not rows:
        raise CLIError(f"--poses {path}: no poses")
    a = np.array(rows)
    a[:, 3:] = np.deg2rad(a[:, 3:])
    return a


def _poses(args) -> np.ndarray:
    parts = []
    if getattr(args, "pose", None):
        for p in args.pose:
            v = np.array(p, float)
            if not np.all(np.isfinite(v)):
                raise CLIError("--pose: values must be finite numbers")
            parts.append(np.r_[v[:3], np.deg2rad(v[3:])][None])
    if getattr(args, "poses", None):
        parts.append(_read_poses_csv(args.poses))
    if not parts:
        raise CLIError("give --pose X Y Z ALPHA BETA GAMMA (m, deg) and/or --poses FILE.csv")
    return np.concatenate(parts)


def _pose_dict(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2]), "alpha_deg": float(np.degrees(p[3])),
            "beta_deg": float(np.degrees(p[4])), "gamma_deg": float(np.degrees(p[5]))}


def _err_dict(errs: dict, i, j=0) -> dict:
    d = {}
    for k in ("x", "y", "z", "position"):
        d[f"{k}_m"] = _num(errs[k][i, j])
    for k in ("alpha", "beta", "gamma", "rotation"):
        d[f"{k}_deg"] = _num(np.degrees(errs[k][i, j]))
    return d


def _num(v):
    v = float(v)
    return None if math.isnan(v) else v


def _dump(obj, out=None):
    text = json.dumps(obj, indent=2, allow_nan=False)
    if out:
        Path(out).write_text(text + "\n")
    else:
        print(text)


def _render_opts(args) -> dict:
    opts = {}
    if args.engine == "raytrace":
        for k in ("bounces", "samples", "paths", "photons", "seed", "cir_bin_s", "source", "multipath", "angular"):
            v = getattr(args, k, None)
            if v is not None:
                opts[k] = v
        opts["progress"] = not getattr(args, "json", False) and sys.stderr.isatty()
    return opts


def _check_engine_args(args):
    if args.engine != "raytrace":
        given = [k for k in ("bounces", "samples", "paths", "photons", "cir_bin_s", "source", "multipath", "angular")
                 if getattr(args, k, None) is not None]
        if given:
            raise CLIError(f"--{given[0].replace('_', '-')}: only meaningful with --engine raytrace")
    for k in ("bounces", "samples", "paths", "photons"):
        v = getattr(args, k, None)
        lo = 0 if k in ("bounces", "photons") else 1
        if v is not None and v < lo:
            raise CLIError(f"--{k}: must be ≥ {lo}, got {v}")


# --------------------------------------------------------------------------- commands
def cmd_scene(args):
    from .config import scene_to_si

    sc = _scene(args.scene)
    d = scene_to_si(sc)
    if args.json:
        _dump(d)
        return
    print(f"{sc.name}: {sc.description}")
    print(f"  room: {'free space' if sc.room is None else sc.room.kind + ' ' + str(sc.room.size_m) + ' m'}")
    for led in sc.leds:
        print(f"  LED {led.id}: {led.position_m} m, {led.power_w} W, {led.pattern.type}, code {led.code}")
    r = sc.receiver
    print(f"  receiver: {r.type}")
    print("  (use --json for the fully resolved scene in SI units)")


def cmd_render(args):
    from .render import render

    _check_engine_args(args)
    sc = _scene(args.scene)
    poses = _poses(args)
    resp = render(sc, poses, engine=args.engine, **_render_opts(args))
    out = {"scene": sc.name, "engine": resp.engine, "units": "W, A; pose in m and degrees",
           "quadrants": ["Q1", "Q2", "Q3", "Q4"][: resp.n_quadrants], "rays_traced": int(resp.rays_traced),
           "poses": resp.to_json(cir=args.cir)}
    if resp.cir_bin_s is not None:
        out["cir_bin_s"] = resp.cir_bin_s
    if resp.engine == "raytrace":
        keys = ("variant", "threads", "source", "seed", "samples", "direct_replicas", "bounces", "paths_per_pose",
                "photons_per_led", "multipath_replicas", "multipath_mode", "angular")
        out["raytrace"] = {k: resp.meta.get(k) for k in keys} | {
            "time_s": {k: round(v, 3) for k, v in resp.meta["time_s"].items()}}
    if args.json or args.out:
        _dump(out, args.out)
        return
    for rec in out["poses"]:
        print("pose", rec["pose"])
        for led in rec["leds"]:
            p = ", ".join(f"{v:.4e}" for v in led["power_w"])
            px = "—" if led["px"] is None else f"{led['px']:+.5f}"
            py = "—" if led["py"] is None else f"{led['py']:+.5f}"
            print(f"  {led['id']:>4} {led['status']:<11} P=[{p}] W  px={px} py={py}")


def cmd_solve(args):
    from .estimate.pnp import solve_pnp

    sc = _scene(args.scene)
    p = Path(args.image_points)
    if not p.is_file():
        raise CLIError(f"--image-points: file {args.image_points!r} not found")
    ids = sc.led_ids
    groups: dict[str, dict[str, tuple[float, float]]] = {}
    with p.open(newline="") as f:
        rd = csv.DictReader(f)
        need = ["pose_id", "led", "x_r", "y_r"]
        miss = [c for c in need if c not in (rd.fieldnames or [])]
        if miss:
            raise CLIError(f"--image-points {p}: missing column(s) {miss}; need {','.join(need)}")
        for i, row in enumerate(rd, start=2):
            if row["led"] not in ids:
                raise CLIError(f"--image-points {p}: line {i}: led {row['led']!r} is not in the scene {ids}")
            try:
                xy = (float(row["x_r"]), float(row["y_r"]))
            except ValueError:
                raise CLIError(f"--image-points {p}: line {i}: x_r, y_r must be numbers") from None
            g = groups.setdefault(row["pose_id"], {})
            if row["led"] in g:
                raise CLIError(f"--image-points {p}: line {i}: LED {row['led']} given twice for pose {row['pose_id']}")
            g[row["led"]] = xy
    if not groups:
        raise CLIError(f"--image-points {p}: no rows")
    pids = list(groups)
    img = np.full((len(pids), len(ids), 2), np.nan)
    for a, pid in enumerate(pids):
        for lid, xy in groups[pid].items():
            img[a, ids.index(lid)] = xy
    res = solve_pnp(sc.led_positions, img, sc.calibration.height, args.algorithm, refine=args.refine)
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
                          "estimate": _pose_dict(est.poses[i, j]) if est.ok[i, j] else None,
                          "error": _err_dict(est.errors, i, j) if est.ok[i, j] else None,
                          "reprojection_rms_m": _num(est.reprojection_rms[i, j]),
                          "leds_detected": [sc.led_ids[k] for k in np.flatnonzero(est.detected[i, j])]})
        poses.append({"truth": _pose_dict(est.truth[i]), "realizations": reals})
    out = {"scene": sc.name, "algorithm": est.algorithm, "engine": est.meta.get("engine"),
           "inverse": est.meta.get("inverse"), "poses": poses}
    if summary is not None:
        out["summary"] = summary
    return out


def cmd_locate(args):
    from .pipeline import locate

    _check_engine_args(args)
    sc = _scene(args.scene)
    poses = _poses(args)
    est = locate(sc, poses, engine=args.engine, algorithm=args.algorithm, inverse=args.inverse,
                 **_render_opts(args))
    if args.json:
        _dump(_estimate_json(sc, est))
        return
    for i in range(est.ok.shape[0]):
        t = _pose_dict(est.truth[i])
        print("truth    ", "  ".join(f"{k}={v:+.4f}" for k, v in t.items()))
        if est.ok[i, 0]:
            e = _pose_dict(est.poses[i, 0])
            print("estimate ", "  ".join(f"{k}={v:+.4f}" for k, v in e.items()))
            d = _err_dict(est.errors, i)
            print("error    ", "  ".join(f"{k}={v:+.3g}" for k, v in d.items()))
        else:
            print("estimate  none:", est.reason[i, 0])


def cmd_estimate(args):
    from .pipeline import estimate, summarize

    _check_engine_args(args)
    if args.realizations < 1:
        raise CLIError(f"--realizations: must be ≥ 1, got {args.realizations}")
    sc = _scene(args.scene)
    poses = _poses(args)
    est = estimate(sc, poses, engine=args.engine, algorithm=args.algorithm, inverse=args.inverse,
                   realizations=args.realizations, seed=args.seed or 0, snr_db=args.snr_db,
                   noise=args.noise, ratio_rule=args.ratio_rule, **_render_opts(args))
    summ = summarize(est)
    if args.plot:
        from .plots.signal import plot_acquisition  # noqa: F401  (figure of one realization)
        from .signal import trace

        tr = trace(est.response.subset([0]), sc, seed=args.seed or 0, snr_db=args.snr_db, noise=args.noise)
        fig = plot_acquisition(tr)
        fig.savefig(args.plot, dpi=130)
    if args.json:
        _dump(_estimate_json(sc, est, summ))
        return
    print(f"{est.ok.size} realizations, {100 * summ['ok_rate']:.1f} % with a pose, "
          f"LED detection rate {100 * summ['detection_rate']:.1f} %")
    print(f"{'':>10} {'mean':>10} {'median':>10} {'std':>10} {'p90':>10}")
    for k in ("x_m", "y_m", "z_m", "alpha_deg", "beta_deg", "gamma_deg", "position_m"):
        s = summ[k]
        if s is None:
            print(f"{k:>10}  (no poses)")
            continue
        print(f"{k:>10} {s['mean']:10.4g} {s['median']:10.4g} {s['std']:10.4g} {s['p90']:10.4g}")


def cmd_doctor(args):
    from .render.backend import doctor

    info = doctor()
    if args.json:
        _dump(info)
    else:
        for k, v in info.items():
            print(f"{k:>16}: {v}")
    if not info.get("ok", False):
        raise SystemExit(1)


def cmd_preview(args):
    from .plots.render import preview

    sc = _scene(args.scene)
    poses = _poses(args) if (args.pose or args.poses) else np.zeros((1, 6))
    files = preview(sc, poses[0], args.out)
    for f in files:
        print(f)


def cmd_study(args):
    from .study import load_study, run_study

    st, scene, text, path = load_study(args.study)      # validates study and scene before any work
    if args.workers < 1:
        raise CLIError(f"--workers: must be ≥ 1, got {args.workers}")
    try:
        res = run_study(st, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                        study_text=text, base_dir=path.resolve().parent)
    except KeyboardInterrupt:
        print(f"qadasim study: interrupted; finished chunks are kept in {args.out}; "
              "continue with --resume", file=sys.stderr)
        raise SystemExit(130)
    print(res)
    if args.report:
        from .study.report import write_report

        for f in write_report(Path(args.out)):
            print(f)


def cmd_report(args):
    from .study.report import write_report

    if not (Path(args.dir) / "results.parquet").is_file():
        raise CLIError(f"DIR {args.dir}: no results.parquet (run `qadasim study` first)")
    for f in write_report(Path(args.dir), gamma_map=args.gamma_deg):
        print(f)


def cmd_calibrate(args):
    from .estimate.calibrate import fit_eq3
    from .geometry import project

    sc = _scene(args.scene)
    if (args.data is None) == (args.simulate is None):
        raise CLIError("give exactly one of --data FILE.csv or --simulate N")
    if args.data:
        p = Path(args.data)
        if not p.is_file():
            raise CLIError(f"--data: file {args.data!r} not found")
        need = ["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg", "led", "px", "py"]
        with p.open(newline="") as f:
            rd = csv.DictReader(f)
            miss = [c for c in need if c not in (rd.fieldnames or [])]
            if miss:
                raise CLIError(f"--data {p}: missing column(s) {miss}; need {','.join(need)}")
            rows = list(rd)
        ids = sc.led_ids
        bad = [r["led"] for r in rows if r["led"] not in ids]
        if bad:
            raise CLIError(f"--data {p}: led {bad[0]!r} is not in the scene {ids}")
        try:
            poses = np.array([[float(r[c]) for c in need[:6]] for r in rows])
            px = np.array([float(r["px"]) for r in rows])
            py = np.array([float(r["py"]) for r in rows])
        except ValueError:
            raise CLIError(f"--data {p}: non-numeric value") from None
        poses[:, 3:] = np.radians(poses[:, 3:])
        k = np.array([ids.index(r["led"]) for r in rows])
        xr = project(sc.led_positions, poses, sc.calibration.height)[np.arange(len(rows)), k]
        source = str(p)
    else:
        if args.simulate < 2:
            raise CLIError(f"--simulate: need ≥ 2 poses, got {args.simulate}")
        from .pipeline import estimate

        rng = np.random.default_rng(args.seed or 0)
        n = args.simulate
        poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
                      rng.uniform(0, 2 * np.pi, n)]
        if args.snr_db is None and args.noise is None:
            resp = __import__("qadasim").render(sc, poses)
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
        _dump(out)
        return
    d = fit.as_dict()
    print(f"eq. (3) fit from {source} ({d['n_used']} of {d['n_total']} points used)")
    print(f"  λ   = {d['focal_scale']:.5f} ± {d['focal_scale_stderr']:.5f}   (scene: {sc.calibration.focal_scale})")
    print(f"  δ   = {d['skew_rad']:.5f} ± {d['skew_rad_stderr']:.5f} rad   (scene: {sc.calibration.skew_rad})")
    print(f"  x_c = {d['center_mm'][0]:.5f} ± {d['center_stderr_mm'][0]:.5f} mm, y_c = {d['center_mm'][1]:.5f} ± "
          f"{d['center_stderr_mm'][1]:.5f} mm   (scene: {list(sc.calibration.center_mm)})")
    print(f"  residual RMS {d['residual_rms_um']:.3f} µm")


# --------------------------------------------------------------------------- parser
def _add_pose_args(p):
    p.add_argument("--pose", nargs=6, type=float, action="append", metavar=("X", "Y", "Z", "ALPHA", "BETA", "GAMMA"),
                   help="receiver pose: position [m] and angles [deg]; repeatable")
    p.add_argument("--poses", metavar="FILE.csv", help="CSV with columns x,y,z,alpha_deg,beta_deg,gamma_deg")


def _add_engine_args(p):
    p.add_argument("--engine", choices=["analytic", "raytrace"], default="analytic")
    p.add_argument("--bounces", type=int, help="raytrace: diffuse bounces (0 = direct only)")
    p.add_argument("--samples", type=int, help="raytrace: direct-light samples per pose and LED (default 98304)")
    p.add_argument("--paths", type=int, help="raytrace: multipath paths per pose and quadrant (default 2048)")
    p.add_argument("--source", choices=["point", "parallel"],
                   help="raytrace: LED as a point source (physics, default) or parallel rays (the analytic model)")
    p.add_argument("--multipath", choices=["auto", "cache", "path"],
                   help="raytrace: radiance cache for bounces ≥ 2 (auto in box rooms) or full path tracing")
    p.add_argument("--photons", type=int,
                   help="raytrace: first-bounce photons per LED, combined with gathering by MIS (default 16384; 0 = off)")
    p.add_argument("--angular", choices=["auto", "table", "rays"],
                   help="raytrace: receiver angular-response table for multipath (auto: where the housing "
                        "leaves one entry face) or receiver rays per path")
    p.add_argument("--seed", type=int, help="seed: ray-tracer Monte Carlo and signal noise (default 0)")
    p.add_argument("--cir-bin-s", dest="cir_bin_s", type=float, help="raytrace: CIR delay-bin width [s]")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="qadasim", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"qadasim {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    from .estimate.pnp import ALGORITHMS
    from .pipeline import INVERSES

    p = sub.add_parser("scene", help="validate a scene and print it (resolved, SI) ")
    p.add_argument("scene")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("render", help="optical power per LED and quadrant for poses")
    p.add_argument("scene")
    _add_pose_args(p)
    _add_engine_args(p)
    p.add_argument("--cir", action="store_true", help="include the channel impulse response (raytrace)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", help="write the JSON to this file")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("solve", help="PnP on image points from a CSV (pose_id,led,x_r,y_r)")
    p.add_argument("scene")
    p.add_argument("--image-points", required=True, metavar="FILE.csv")
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe")
    p.add_argument("--refine", action="store_true", help="polish with Levenberg–Marquardt")
    p.add_argument("--out", metavar="FILE.csv")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("locate", help="noise-free end to end: render → ratios → image points → PnP")
    p.add_argument("scene")
    _add_pose_args(p)
    _add_engine_args(p)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe")
    p.add_argument("--inverse", choices=INVERSES, default="eq3", help="ratios → image points")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_locate)

    p = sub.add_parser("estimate", help="end to end with the CDMA signal chain and noise realizations")
    p.add_argument("scene")
    _add_pose_args(p)
    _add_engine_args(p)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="ippe")
    p.add_argument("--inverse", choices=INVERSES, default="eq3")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snr-db", type=float, help="noise mode 'snr' at this SNR [dB]")
    g.add_argument("--noise", choices=["snr", "physical", "none"], help="noise mode (default: the scene's)")
    p.add_argument("--ratio-rule", choices=["peak-lag", "paper-max"])
    p.add_argument("--realizations", type=int, default=50)
    p.add_argument("--plot", metavar="FILE.png", help="figure of the acquired signals of the first pose")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("doctor", help="check Mitsuba/Dr.Jit/LLVM and run a tiny self-test")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("preview", help="room render and diode irradiance map for a pose (PNG)")
    p.add_argument("scene")
    _add_pose_args(p)
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("calibrate", help="fit eq. (3)'s λ, δ, x_c, y_c from known poses and ratios")
    p.add_argument("scene")
    p.add_argument("--data", metavar="FILE.csv", help="columns x,y,z,alpha_deg,beta_deg,gamma_deg,led,px,py")
    p.add_argument("--simulate", type=int, metavar="N", help="simulate N random known poses of the scene")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snr-db", type=float, help="with --simulate: through the signal chain at this SNR")
    g.add_argument("--noise", choices=["snr", "physical", "none"])
    p.add_argument("--seed", type=int)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("study", help="run a study file (grids × orientations × noise × algorithms)")
    p.add_argument("study", help="study TOML, or a bundled name (scenes/studies)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--workers", type=int, default=1, help="1: in process; N: Dask LocalCluster of N processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--resume", action="store_true", help="continue an interrupted study in DIR")
    p.add_argument("--report", action="store_true", help="write the report when done")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("report", help="figures, tables and an HTML page for a finished study")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--gamma-deg", type=float, help="orientation for the heatmaps (default 120 if present)")
    p.set_defaults(func=cmd_report)

    from .analysis import design as _design, validate as _validate

    _validate.add_cli(sub)
    _design.add_cli(sub)
    return ap


def main(argv=None) -> int:
    from .config import SceneError

    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        args.func(args)
    except (CLIError, SceneError) as e:
        print(f"qadasim {args.cmd}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
