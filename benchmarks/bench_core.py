"""Core benchmarks (plain script, not a timed test): analytic render throughput and PnP cost.

    python benchmarks/bench_core.py [--poses 100000] [--json out.json]

Runs on one thread (numpy elementwise code is single-threaded anyway; BLAS is pinned to 1).
Prints pose×LED evaluations per second for the analytic engine and µs per problem per solver,
with a numpy baseline measured in the same run (``sin`` over the same number of elements) so
that figures from a noisy shared machine can be compared as ratios.
"""
import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import qadasim as q  # noqa: E402
from qadasim.estimate.pnp import solve_pnp
from qadasim.estimate.solvers import solver_names  # noqa: E402
from qadasim.geometry import project  # noqa: E402
from timing import best  # noqa: E402



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--pnp", type=int, default=2000)
    ap.add_argument("--json")
    a = ap.parse_args()
    sc = q.load_scene("aparicio2021")
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-1, 1, (a.poses, 2)), np.zeros(a.poses), np.radians(rng.uniform(-5, 5, (a.poses, 2))),
              rng.uniform(0, 2 * np.pi, a.poses)]
    q.render(sc, P[:100])
    t_render = best(lambda: q.render(sc, P), 5)
    x = rng.uniform(size=a.poses * 4)
    t_sin = best(lambda: np.sin(x), 5)
    evals = a.poses * len(sc.leds)
    out = {"render_analytic": {"pose_led_evals_per_s": evals / t_render, "seconds": t_render,
                               "poses": a.poses, "baseline_sin_per_s": x.size / t_sin,
                               "ratio_to_sin": t_render / t_sin}}
    # the same on a thick plate with a rotated hole (general polygon path)
    d = sc.model_dump(mode="json")
    d["receiver"]["aperture"].update(thickness_mm=0.3, rotation_deg=10.0)
    sc2 = q.config.parse_scene(d)
    n2 = a.poses // 10
    t_poly = best(lambda: q.render(sc2, P[:n2]), 3)
    out["render_analytic_polygon"] = {"pose_led_evals_per_s": n2 * 4 / t_poly}
    Pp = P[: a.pnp].copy()
    Pp[:, 5] = rng.uniform(0, 2 * np.pi, a.pnp)
    img = project(sc.led_positions, Pp, 2.55e-3) + rng.normal(0, 1e-6, (a.pnp, 4, 2))
    out["pnp_us_per_problem"] = {}
    for alg in solver_names():
        solve_pnp(sc.led_positions, img[:10], 2.55e-3, alg)
        t = best(lambda: solve_pnp(sc.led_positions, img, 2.55e-3, alg), 3)
        out["pnp_us_per_problem"][alg] = 1e6 * t / a.pnp
    # accuracy at 1 µm image noise, the receiver within ±1.5 m, tilts ±5°, any yaw
    from qadasim.geometry import pose_errors

    n = a.pnp
    Pa = np.c_[rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(0, 0.5, n), np.radians(rng.uniform(-5, 5, (n, 2))),
               rng.uniform(0, 2 * np.pi, n)]
    ia = project(sc.led_positions, Pa, 2.55e-3)
    noisy = ia + rng.normal(0, 1e-6, ia.shape)
    out["pnp_accuracy"] = {}
    for alg in solver_names():
        e0 = pose_errors(solve_pnp(sc.led_positions, ia, 2.55e-3, alg).poses, Pa)
        e1 = pose_errors(solve_pnp(sc.led_positions, noisy, 2.55e-3, alg).poses, Pa)["position"]
        out["pnp_accuracy"][alg] = {"noise_free_max_position_m": float(np.nanmax(e0["position"])),
                                    "noise_free_max_rotation_rad": float(np.nanmax(e0["rotation"])),
                                    "noise_1um_median_position_mm": 1e3 * float(np.nanmedian(e1)),
                                    "noise_1um_p90_position_mm": 1e3 * float(np.nanpercentile(e1, 90)),
                                    "noise_1um_max_position_mm": 1e3 * float(np.nanmax(e1))}
    print(json.dumps(out, indent=2))
    if a.json:
        open(a.json, "w").write(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
