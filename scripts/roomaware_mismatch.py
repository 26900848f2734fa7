"""Room-aware estimation on the paper's grid, and its robustness to a wrong room model.

The true channel is the ray tracer's with every reflection order (the paper room; for the
furniture case the same room with a cabinet, path-traced); the estimator knows only its assumed
room (light probes). Rows: the assumed room exact; its reflectances (walls, ceiling, floor) all
off by ±0.1 and ±0.2; its LEDs 10 % brighter; its receiver height 5 cm high; the cabinet missing
from it. Beside them: the same estimator in free space (``aparicio2021``, analytic channel) and
plain PnP (LM on eq. 3) in the room, at the same SNR. Medians carry a bootstrap standard error
(poses resampled, fixed seed).

    python scripts/roomaware_mismatch.py                         # grid step 0.2 m (≈ 15 min)
    python scripts/roomaware_mismatch.py --step 0.1 --only exact # the full paper grid, exact model
    python scripts/roomaware_mismatch.py --hood 35 40 --only exact rho+0.1 rho-0.1 \
        --out docs/roomaware_mismatch_hood.json                  # the same receiver with a black hood
                                                                  # (h, s in mm; probes of degree 24)

Writes a JSON (``--out``) and prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import qadasim as q  # noqa: E402
from qadasim.config import parse_scene  # noqa: E402
from qadasim.estimate.roomaware import room_model  # noqa: E402
from qadasim.pipeline import estimate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CABINET = {"file": str(ROOT / "assets" / "furniture" / "cabinet.obj"),
           "material": {"bsdf": "diffuse", "reflectance": 0.5}, "translate_m": [-0.5, 0.6, 0.0]}
CABINET_BOX = ((-0.5, 0.5), (0.6, 1.0))          # its footprint [m]: poses inside it are left out


def variant(base: dict, **kw) -> q.Scene:
    d = json.loads(json.dumps(base))
    if "rho" in kw:
        for k in ("walls", "ceiling", "floor"):
            m = d["room"]["materials"][k]
            m["reflectance"] = float(np.clip(m["reflectance"] + kw["rho"], 0.0, 1.0))
    if "power" in kw:
        for led in d["leds"]:
            led["power_w"] *= kw["power"]
    if kw.get("cabinet"):
        d["room"]["meshes"] = [CABINET]
    d["name"] = kw.get("name", d["name"])
    return parse_scene(d)


def median_se(x: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n_boot: int = 200) -> tuple[float, float]:
    """Median of ``x`` and its bootstrap standard error, resampling whole poses (``groups``)."""
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    ids = np.unique(groups[ok])
    by = {g: x[ok & (groups == g)] for g in ids}
    boots = [np.median(np.concatenate([by[g] for g in rng.choice(ids, len(ids))])) for _ in range(n_boot)]
    return float(np.median(x[ok])), float(np.std(boots, ddof=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--step", type=float, default=0.2, help="grid step [m] (the paper's: 0.1)")
    ap.add_argument("--realizations", type=int, default=5)
    ap.add_argument("--snr-db", type=float, default=30.0)
    ap.add_argument("--only", nargs="+", help="rows to run (exact, rho+0.1, …, cabinet)")
    ap.add_argument("--hood", nargs=2, type=float, metavar=("H_MM", "S_MM"),
                    help="a black hood of height H and inner side S on every receiver (true and assumed)")
    ap.add_argument("--degree", type=int, default=None, help="probe degree (default 16; 24 with --hood)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "roomaware_mismatch.json"))
    args = ap.parse_args()
    degree = args.degree or (24 if args.hood else 16)
    popts = {"degree": degree}

    def hooded(sc: q.Scene) -> q.Scene:
        if not args.hood:
            return sc
        h, s_ = args.hood
        return sc.replace({"receiver.hood.height_mm": h, "receiver.hood.inner_side_mm": s_,
                           "receiver.aperture.plate_side_mm": max(sc.receiver.aperture.plate_side_mm, s_ + 1.6)})

    g = np.round(np.arange(-1.0, 1.0 + 1e-9, args.step), 10)
    poses = np.array([[x, y, 0.0, 0, 0, c] for c in np.radians([0.0, 120.0, 240.0]) for x in g for y in g])
    P, R = len(poses), args.realizations
    pid = np.repeat(np.arange(P), R)
    rng = np.random.default_rng(2021)
    kw = dict(realizations=R, snr_db=args.snr_db, seed=7)
    out: dict = {"grid_step_m": args.step, "poses": P, "realizations": R, "snr_db": args.snr_db,
                 "hood_mm": args.hood, "probe_degree": degree, "rows": {}}

    def row(name, est, note=""):
        err = est.errors["position"].reshape(-1)
        med, se = median_se(err, pid, rng)
        out["rows"][name] = {"median_m": med, "median_se_m": se, "p90_m": float(np.nanpercentile(err, 90)),
                             "ok_rate": float(est.ok.mean()), "note": note}
        print(f"{name:38s} median {med:.4f} ± {se:.4f} m   p90 {out['rows'][name]['p90_m']:.4f} m   "
              f"ok {100 * est.ok.mean():.1f} %  {note}", flush=True)

    t0 = time.perf_counter()
    free = hooded(q.load_scene("aparicio2021"))
    row("free space: LM on eq. 3", estimate(free, poses, algorithm="lm", **kw))
    row("free space: fit (direct light only)", estimate(free, poses, room_model=free, **kw))
    room = hooded(q.load_scene("aparicio2021-room"))
    base = room.model_dump(mode="json")
    truth = q.render(room, poses, "raytrace", bounces="all")
    row("room: LM on eq. 3 (no room model)", estimate(room, poses, algorithm="lm", response=truth, **kw))
    cases = {"exact": {}, "rho+0.1": {"rho": 0.1}, "rho-0.1": {"rho": -0.1}, "rho+0.2": {"rho": 0.2},
             "rho-0.2": {"rho": -0.2}, "led power x1.1": {"power": 1.1}, "height +5 cm": {}, "cabinet missing": {}}
    for name, v in cases.items():
        if args.only and name not in args.only:
            continue
        if name == "height +5 cm":
            m = room_model(room, room, poses=poses + [0, 0, 0.05, 0, 0, 0], options=popts)
            row(f"room-aware, {name}", estimate(room, poses, response=truth, room_model=m, **kw),
                "model's probe plane 5 cm above the receiver")
        elif name == "cabinet missing":
            true_sc = variant(base, cabinet=True, name="aparicio2021-room-cabinet")
            (x0, x1), (y0, y1) = CABINET_BOX
            keep = ~((poses[:, 0] >= x0) & (poses[:, 0] <= x1) & (poses[:, 1] >= y0) & (poses[:, 1] <= y1))
            t_c = q.render(true_sc, poses[keep], "raytrace", bounces="all")
            e = estimate(true_sc, poses[keep], response=t_c, room_model=room_model(true_sc, room, poses, popts), **kw)
            sub = pid[np.repeat(keep, R)]
            err = e.errors["position"].reshape(-1)
            med, se = median_se(err, sub, rng)
            out["rows"][f"room-aware, {name}"] = {"median_m": med, "median_se_m": se,
                                                  "p90_m": float(np.nanpercentile(err, 90)),
                                                  "ok_rate": float(e.ok.mean()),
                                                  "note": f"{int((~keep).sum())} poses inside the cabinet left out"}
            print(f"{'room-aware, ' + name:38s} median {med:.4f} ± {se:.4f} m   p90 "
                  f"{out['rows']['room-aware, ' + name]['p90_m']:.4f} m   ok {100 * e.ok.mean():.1f} %", flush=True)
        else:
            assumed = variant(base, **v, name=f"aparicio2021-room-{name}") if v else room
            row(f"room-aware, {name}", estimate(room, poses, response=truth,
                                                room_model=room_model(room, assumed, poses, popts), **kw))
    fs = out["rows"]["free space: fit (direct light only)"]["median_m"]
    for r in out["rows"].values():
        r["vs_free_space_fit"] = r["median_m"] / fs
    out["time_s"] = time.perf_counter() - t0
    Path(args.out).write_text(json.dumps(out, indent=1))
    print("\n| case | median 3-D error [m] | p90 [m] | with a pose | × free-space fit |\n|---|---|---|---|---|")
    for k, r in out["rows"].items():
        print(f"| {k} | {r['median_m']:.4f} ± {r['median_se_m']:.4f} | {r['p90_m']:.4f} | {100 * r['ok_rate']:.1f} % | "
              f"{r['vs_free_space_fit']:.2f} |")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
