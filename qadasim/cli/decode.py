"""``decode``: recorded (or simulated) ADC samples → ratios, detection, image points and pose
(docs/recording.md)."""
from __future__ import annotations

import math

import numpy as np

from .common import add_subcommand, dump, solver_choices

__all__ = ["add_commands"]


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _groups(rec) -> list[np.ndarray]:
    """Records of one pose id solve together (the reprojection limit uses their spread, as
    ``estimate`` does over a pose's realizations); without pose ids each record is alone."""
    if rec.pose_ids is None:
        return [np.array([r]) for r in range(rec.n_records)]
    ids, first = np.unique(rec.pose_ids, return_index=True)
    return [np.flatnonzero(rec.pose_ids == i) for i in ids[np.argsort(first)]]


def decode_file(sc, path: str, acquisition: str | None, algorithm: str, inverse: str,
                ratio_rule: str | None) -> list[dict]:
    """Every record of one file, JSON-ready: per LED its ratios and detection, the pose and its error."""
    from ..pipeline import image_points, pose_json, solve
    from ..signal.recording import read_recording, receive_recording

    rec = read_recording(path, sc)
    o = receive_recording(rec, sc, acquisition, ratio_rule)
    xr, valid = image_points(sc, o["px"], o["py"], inverse)
    valid &= o["detect"]
    ids = sc.led_ids
    out: list[dict] = [{} for _ in range(rec.n_records)]
    for g in _groups(rec):
        truth = rec.poses[g[:1]] if rec.poses is not None else None
        est = solve(sc, xr[g][None], valid[g][None], algorithm, truth=truth)
        for j, r in enumerate(g):
            leds = []
            for k, lid in enumerate(ids):
                d = {"led": lid, "detected": bool(o["detect"][r, k]), "psr": _num(o["psr"][r, k]),
                     "px": _num(o["px"][r, k]) if o["detect"][r, k] else None,
                     "py": _num(o["py"][r, k]) if o["detect"][r, k] else None,
                     "code_phase_samples": float(o["tau"][r, k] if "tau" in o else o["lag"][r, k])}
                if "eps" in o:
                    d["clock_offset_ppm"] = float(o["eps"][r, k] * 1e6)
                leds.append(d)
            ok = bool(est.ok[0, j])
            reason = str(est.reason[0, j])
            missing = [lid for k, lid in enumerate(ids) if not o["detect"][r, k]]
            if not ok and missing:
                reason = f"{', '.join(missing)} undetected; {reason}"
            e = {"file": str(path), "record": int(r),
                 "pose_id": None if rec.pose_ids is None else int(rec.pose_ids[r]),
                 "leds": leds, "ok": ok, "reason": reason,
                 "estimate": pose_json(est.poses[0, j]) if ok else None,
                 "reprojection_rms_m": _num(est.reprojection_rms[0, j])}
            if truth is not None:
                e["truth"] = pose_json(truth[0])
                err = est.errors
                e["error"] = None if not ok else (
                    {f"{k}_m": _num(err[k][0, j]) for k in ("x", "y", "z", "position")}
                    | {f"{k}_deg": _num(np.degrees(err[k][0, j])) for k in ("alpha", "beta", "gamma", "rotation")})
            out[r] = e
    return out


def cmd_decode(args):
    from ..config import load_scene

    sc = load_scene(args.scene)
    records = []
    for path in args.recording:
        records += decode_file(sc, path, args.acquisition, args.algorithm, args.inverse, args.ratio_rule)
    acq = args.acquisition or sc.signal.hardware.receiver.acquisition
    if args.json:
        dump({"scene": sc.name, "acquisition": acq, "algorithm": args.algorithm, "inverse": args.inverse,
              "records": records})
        return
    print(f"scene {sc.name}, acquisition {acq}, {args.algorithm}, inverse {args.inverse}: {len(records)} records")
    for e in records:
        pid = "" if e["pose_id"] is None else f" (pose {e['pose_id']})"
        print(f"{e['file']} record {e['record']}{pid}")
        for d in e["leds"]:
            if not d["detected"]:
                print(f"  {d['led']:>6} undetected (PSR {d['psr'] if d['psr'] is not None else float('nan'):.3g})")
                continue
            clk = f"  clock {d['clock_offset_ppm']:+.2f} ppm" if "clock_offset_ppm" in d else ""
            print(f"  {d['led']:>6} PSR {d['psr']:8.3g}  px {d['px']:+.6f}  py {d['py']:+.6f}  "
                  f"phase {d['code_phase_samples']:.3f} samples{clk}")
        if e["ok"]:
            print("  estimate", "  ".join(f"{k}={v:+.4f}" for k, v in e["estimate"].items()))
        else:
            print("  estimate none:", e["reason"])
        if "truth" in e:
            print("  truth   ", "  ".join(f"{k}={v:+.4f}" for k, v in e["truth"].items()))
            if e["error"] is not None:
                print("  error   ", "  ".join(f"{k}={v:+.3g}" for k, v in e["error"].items() if v is not None))


def add_commands(sub) -> None:
    """Register ``decode``."""
    from ..estimate.imagepoints import INVERSES

    p = add_subcommand(sub, "decode", ["qadasim decode rec/pose_000000.npz --scene aparicio2021",
                                       "qadasim decode rec/*.h5 --scene my_scene.toml --acquisition fractional "
                                       "--json"])
    p.add_argument("recording", nargs="+", metavar="RECORDING",
                   help="acquisition file(s), .npz or .h5 (format: docs/recording.md)")
    p.add_argument("--scene", required=True, help="scene TOML or bundled name: its LEDs, codes, signal settings "
                   "and calibration")
    p.add_argument("--algorithm", choices=solver_choices(), default="ippe", help="PnP algorithm (default ippe)")
    p.add_argument("--inverse", choices=INVERSES, default="eq3",
                   help="ratios → image points: eq. (3) or the exact inverse of the sensor model (default eq3)")
    p.add_argument("--acquisition", choices=["grid", "fractional"],
                   help="grid: code phase at whole samples; fractional: code phase and clock offset fitted "
                        "(unknown start offsets, clocks off by ppm) (default: the scene's "
                        "signal.hardware.receiver.acquisition)")
    p.add_argument("--ratio-rule", choices=["peak-lag", "paper-max"], help="default: the scene's")
    p.add_argument("--json", action="store_true", help="print JSON (docs/recording.md, 'decode JSON')")
    p.set_defaults(func=cmd_decode)
