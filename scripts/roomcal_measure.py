"""Issue 21.3's measurements: room self-calibration from a 20-pose walk, and the room-aware
estimator with the fitted room.

    PYTHONPATH=. python scripts/roomcal_measure.py [--options default|medium|tiny] [--json OUT]

1. For start offsets ±0.1, ±0.2 on every surface: the fit of a 20-pose walk (seed 0, 30 dB) —
   fitted ρ against the scene's (in stderr), χ²/dof, iterations, room models built, time.
2. Room-aware pose error at 30 dB (10 test poses × 5 realizations, other seed): the fitted room,
   the exact room, and the uncalibrated start room.
3. The walk's Cramér–Rao bound (Fisher information at the truth) for other designs and sizes.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

import qadasim as q
from qadasim.analysis.calibration import simulate_room_calibration, walk
from qadasim.estimate.roomaware import room_model
from qadasim.estimate.roomcal import fisher, with_rho
from qadasim.pipeline import estimate
from qadasim.signal import predict_ratio_std

OPTIONS = {"default": {}, "medium": dict(probe_step_m=0.25, directions=48, degree=12, replicas=2),
           "tiny": dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)}
SNR = 30.0


def median_error(sc, P, resp, model, seed=1):
    e = estimate(sc, P, response=resp, realizations=5, seed=seed, snr_db=SNR, room_model=model).only()
    pos = e.errors["position"]
    return float(np.nanmedian(pos)), float(e.ok.mean())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--options", choices=OPTIONS, default="default")
    ap.add_argument("--json")
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.1, -0.1, 0.2, -0.2])
    ap.add_argument("--no-crlb", action="store_true")
    a = ap.parse_args()
    opts = OPTIONS[a.options]
    sc = q.load_scene("aparicio2021-room")
    out = {"options": a.options, "fits": [], "crlb": []}
    T = walk(sc, 10, 100)                                         # test poses, not the walk's
    resp = q.render(sc, T, "hybrid", **opts)
    exact = median_error(sc, T, resp, room_model(sc, sc, T, options=opts))
    print(f"exact room: median position error {exact[0]:.4f} m (ok {exact[1]:.0%})", flush=True)
    out["exact"] = exact
    for off in a.offsets:
        r = simulate_room_calibration(sc, 20, seed=0, snr_db=SNR, start_offset=off, options=opts)
        f = r.fit
        z = (f.rho - np.array(r.truth)) / f.stderr
        fitted = median_error(sc, T, resp, room_model(sc, f.scene, T, options=opts))
        start = with_rho(sc, f.groups, f.start)
        unfit = median_error(sc, T, resp, room_model(sc, start, T, options=opts))
        rec = {"offset": off, "start": f.start.tolist(), "rho": f.rho.tolist(), "stderr": f.stderr.tolist(),
               "z": z.tolist(), "chi2": f.chi2, "dof": f.dof, "p": f.p_value, "iterations": f.iterations,
               "builds": f.builds, "time_s": f.time_s, "median_fitted": fitted, "median_start": unfit}
        out["fits"].append(rec)
        print(f"offset {off:+.1f}: ρ {np.round(f.rho, 4).tolist()} ± {np.round(f.stderr, 4).tolist()}, "
              f"z {np.round(z, 2).tolist()}, χ²/dof {f.chi2:.1f}/{f.dof} (p {f.p_value:.2f}), {f.iterations} it, "
              f"{f.builds} models, {f.time_s:.0f} s; median error fitted {fitted[0]:.4f} m (ok {fitted[1]:.0%}), "
              f"start room {unfit[0]:.4f} m (ok {unfit[1]:.0%})", flush=True)
    if not a.no_crlb:
        L = len(sc.leds)
        g = np.radians(10.0)

        def design(name, P):
            rs = q.render(sc, P, "hybrid", **opts)
            sx, sy = predict_ratio_std(rs, sc, snr_db=SNR)
            F, _ = fisher(sc, np.repeat(P, L, axis=0), np.tile(np.arange(L), len(P)),
                          np.stack([sx.ravel(), sy.ravel()], 1), options=opts)
            cov = np.linalg.inv(F)
            se = np.sqrt(np.diag(cov))
            c = cov / np.outer(se, se)
            rec = {"design": name, "n": len(P), "stderr": se.tolist(), "corr": c.tolist(),
                   "condition": float(np.linalg.cond(F))}
            out["crlb"].append(rec)
            print(f"CRLB {name:34s} n={len(P):3d}: stderr walls {se[0]:.4f} ceiling {se[1]:.4f} floor {se[2]:.4f}; "
                  f"corr w-c {c[0, 1]:+.2f} w-f {c[0, 2]:+.2f} c-f {c[1, 2]:+.2f}", flush=True)

        for n in (5, 10, 20, 40):
            design("spread, tilted ±10°", walk(sc, n, 0))
        rng = np.random.default_rng(5)
        up = walk(sc, 20, 0)
        up[:, 3:5] = 0
        design("spread, upright", up)
        c = walk(sc, 20, 0)
        c[:, :2] *= 0.25
        design("centre only (|x|,|y| ≤ 0.25 m)", c)
        w = walk(sc, 20, 0)
        w[:, :2] = np.sign(w[:, :2]) * rng.uniform(0.75, 1.0, (20, 2))
        design("corners only (0.75 ≤ |x|,|y| ≤ 1 m)", w)
        t = walk(sc, 20, 0)
        t[10:, 2] = 0.75
        design("spread, tilted, z = 0 and 0.75 m", t)
        tt = walk(sc, 20, 0)
        tt[:, 3:5] = rng.uniform(-np.radians(30), np.radians(30), (20, 2))
        design("spread, tilted ±30°", tt)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.0f} s")
