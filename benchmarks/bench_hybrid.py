"""Hybrid engine benchmarks (plain script, not a test): the probes' build, the evaluation speed
against the full ray tracer in the same run, the accuracy against it, and a room study end to
end. Numbers and commands: benchmarks/README_hybrid.md; results in benchmarks/hybrid.json.

    python benchmarks/bench_hybrid.py                      # everything (≈ 10 min on 2 cores)
    python benchmarks/bench_hybrid.py --only build speed   # or: accuracy, hood, study
    python benchmarks/bench_hybrid.py --poses 500          # accuracy poses

Probes go to a fresh temporary cache, so the build is timed from nothing. The machine is shared:
``load`` (1-min load average) is reported with each section.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import qadasim as q  # noqa: E402
from qadasim.config import HybridOptions  # noqa: E402
from qadasim.engines import render  # noqa: E402
from qadasim.engines.probes import get_probes  # noqa: E402

SCENE = "aparicio2021-room"


def load() -> float:
    return os.getloadavg()[0]


def random_poses(n: int, seed: int, heights=(0.0, 0.8), tilt_deg: float = 10.0, wall_m: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = 1.0 - wall_m
    return np.c_[rng.uniform(-xy, xy, (n, 2)), rng.choice(heights, n), np.radians(rng.uniform(-tilt_deg, tilt_deg, (n, 2))),
                 rng.uniform(-np.pi, np.pi, n)]


def bench_build(out: dict) -> None:
    sc = q.load_scene(SCENE)
    t0 = time.perf_counter()
    ps = get_probes(sc, HybridOptions(), log=lambda m: None)
    out["build"] = {"time_s": time.perf_counter() - t0, "rays": ps.meta["rays"], "points": ps.meta["points"],
                    "directions": ps.meta["directions"], "cache_orders": ps.meta["cache_orders"],
                    "truncation_error_max": float(np.max(ps.meta["truncation_error"])), "load": load()}
    print(f"build: {out['build']['time_s']:.1f} s, {ps.meta['rays']:.3g} rays, {ps.meta['points']} points × "
          f"{ps.meta['directions']} directions")


def bench_speed(out: dict, n_rt: int = 100) -> None:
    sc = q.load_scene(SCENE)
    L = len(sc.leds)
    rows = {}
    for what, poses in (("random orientations", random_poses(20000, 1, heights=(0.0,))),
                        ("paper grid, 3 yaws", np.array([[x, y, 0.0, 0, 0, g] for g in np.radians([0, 120, 240])
                                                         for x in np.linspace(-1, 1, 21) for y in np.linspace(-1, 1, 21)]))):
        render(sc, poses[:50], "hybrid")
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            render(sc, poses, "hybrid")
            best = min(best, time.perf_counter() - t0)
        rows[what] = {"poses": len(poses), "time_s": best, "pose_led_per_s": len(poses) * L / best}
    rt_poses = random_poses(n_rt, 2, heights=(0.0,))
    render(sc, rt_poses[:4], "raytrace", bounces="all")
    t0 = time.perf_counter()
    render(sc, rt_poses, "raytrace", bounces="all")
    t_rt = time.perf_counter() - t0
    rows["ray tracer, all orders"] = {"poses": n_rt, "time_s": t_rt, "pose_led_per_s": n_rt * L / t_rt}
    for r in rows.values():
        r["vs_raytrace"] = r["pose_led_per_s"] / rows["ray tracer, all orders"]["pose_led_per_s"]
    out["speed"] = rows | {"load": load()}
    for k, r in rows.items():
        print(f"speed {k}: {r['pose_led_per_s']:.3g} pose×LED/s ({r['vs_raytrace']:.0f}× the ray tracer)")


def bench_accuracy(out: dict, n: int, paths: int) -> None:
    sc = q.load_scene(SCENE)
    poses = random_poses(n, 3)
    t0 = time.perf_counter()
    h = render(sc, poses, "hybrid", probe_heights_m=(0.0, 0.8))
    t_h = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = render(sc, poses, "raytrace", bounces="all", paths=paths)
    t_r = time.perf_counter() - t0
    ok = r.status == 0
    se = np.sqrt(h.stderr_w ** 2 + r.stderr_w ** 2)
    m = np.broadcast_to(ok[..., None], r.power_w.shape)
    rel = np.abs(h.power_w / r.power_w - 1)[m]
    within = (np.abs(h.power_w - r.power_w) <= 0.01 * r.power_w + 3 * se)[m]
    hx, hy = h.ratios()
    rx, ry = r.ratios()
    dp = np.maximum(np.abs(hx - rx), np.abs(hy - ry))[ok]
    wall = (1 - np.max(np.abs(poses[:, :2]), axis=1))[:, None].repeat(len(sc.leds), 1)[ok]
    # the reference's own spread: the same poses traced with another seed
    r2 = render(sc, poses, "raytrace", bounces="all", paths=paths, seed=99)
    r2x, r2y = r2.ratios()
    dp_ref = np.maximum(np.abs(r2x - rx), np.abs(r2y - ry))[ok & (r2.status == 0)]
    # against the mean of both references (half their variance), with the combined 3σ allowance
    mx, my = 0.5 * (rx + r2x), 0.5 * (ry + r2y)
    dp_mean = np.maximum(np.abs(hx - mx), np.abs(hy - my))[ok]
    se_m = np.sqrt(h.stderr_w ** 2 + 0.5 * (r.stderr_w ** 2 + r2.stderr_w ** 2) / 2)
    sp = (2 * np.sqrt((se_m ** 2).sum(-1)) / r.power_w.sum(-1))[ok]
    out["accuracy"] = {
        "poses": n, "heights_m": [0.0, 0.8], "tilt_deg": 10.0, "reference_paths": paths,
        "quadrant_rel_median": float(np.median(rel)), "quadrant_rel_max": float(rel.max()),
        "within_1pct_3sigma": float(within.mean()), "dp_median": float(np.median(dp)), "dp_max": float(dp.max()),
        "dp_within_2e-3": float(np.mean(dp <= 2e-3)), "dp_max_beyond_2cm_of_walls": float(dp[wall > 0.02].max()),
        "reference_vs_itself_dp_median": float(np.median(dp_ref)), "reference_vs_itself_dp_max": float(dp_ref.max()),
        "dp_vs_mean_reference_max": float(dp_mean.max()),
        "dp_vs_mean_reference_within_2e-3_plus_3sigma": float(np.mean(dp_mean <= 2e-3 + 3 * sp)),
        "time_s": {"hybrid_with_build": t_h, "raytrace": t_r}, "load": load()}
    a = out["accuracy"]
    print(f"accuracy ({n} poses): quadrant |rel| median {a['quadrant_rel_median']:.2e}, max {a['quadrant_rel_max']:.2e}, "
          f"{100 * a['within_1pct_3sigma']:.2f} % within 1 % + 3σ; |Δp| median {a['dp_median']:.1e}, max "
          f"{a['dp_max']:.1e} ({100 * a['dp_within_2e-3']:.2f} % ≤ 2e-3); the reference against itself: median "
          f"{a['reference_vs_itself_dp_median']:.1e}, max {a['reference_vs_itself_dp_max']:.1e}; against both "
          f"references' mean: max {a['dp_vs_mean_reference_max']:.1e}, "
          f"{100 * a['dp_vs_mean_reference_within_2e-3_plus_3sigma']:.2f} % within 2e-3 + 3σ")


def bench_study(out: dict, raytrace: bool) -> None:
    root = Path(__file__).resolve().parent.parent
    study = root / "scenes" / "studies" / "paper-fig3-6-room.toml"
    text = study.read_text().replace('name = "raytrace"', 'name = "hybrid"').replace(
        'bounces = "all"           # the default in a room: converged (the ray tracer\'s tolerance)', "")
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        hy = Path(d) / "paper-fig3-6-room-hybrid.toml"
        hy.write_text(text.replace('name = "paper-fig3-6-room"', 'name = "paper-fig3-6-room-hybrid"'))
        cases = [("hybrid (probes built from nothing)", hy)] + ([("raytrace", study)] if raytrace else [])
        for what, path in cases:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "qadasim", "study", str(path), "--out", str(Path(d) / path.stem),
                            "--quiet"], check=True, env=os.environ | {"QADASIM_PROBES_DIR": str(Path(d) / "probes")})
            rows[what] = {"time_s": time.perf_counter() - t0}
            import pyarrow.parquet as pq
            t = pq.read_table(Path(d) / path.stem / "results.parquet").to_pandas()
            rows[what]["median_position_error_m"] = {a: float(g.err_position_m.median()) for a, g in t.groupby("algorithm")}
            print(f"study paper-fig3-6-room, {what}: {rows[what]['time_s']:.1f} s; median position error "
                  + ", ".join(f"{a} {v:.2f} m" for a, v in rows[what]["median_position_error_m"].items()))
    out["study"] = rows | {"load": load()}


def bench_hood(out: dict, n: int, paths: int, degrees=(16, 24), height_mm: float = 30.0, side_mm: float = 36.0) -> None:
    """The hybrid engine with a black hood against the ray tracer (every order) tracing the hood's
    walls, at each probe degree: the design study's multipath numbers come from the hybrid's
    hooded response, whose sharp angular cut the harmonics must resolve."""
    sc = q.load_scene(SCENE).replace({"receiver.hood.height_mm": height_mm, "receiver.hood.inner_side_mm": side_mm,
                                      "receiver.aperture.plate_side_mm": side_mm + 2 * 0.3 + 1.0})   # as design grows it
    poses = random_poses(n, 5, heights=(0.0,), wall_m=0.05)
    r = render(sc, poses, "raytrace", bounces="all", paths=paths)
    rx, ry = r.ratios()
    r2 = render(sc, poses, "raytrace", bounces="all", paths=paths, seed=99)       # the reference's own spread
    r2x, r2y = r2.ratios()
    seen = (r.status == 0) & (r.direct_w.sum(-1) > 0)
    dp_ref = np.maximum(np.abs(r2x - rx), np.abs(r2y - ry))[seen & (r2.status == 0) & (r2.direct_w.sum(-1) > 0)]
    dp_ref = dp_ref[np.isfinite(dp_ref)]
    f_r = (r.power_w - r.direct_w).sum(-1)[seen] / r.direct_w.sum(-1)[seen]
    res = {"height_mm": height_mm, "inner_side_mm": side_mm, "poses": n, "pairs_seen": int(seen.sum()),
           "reference_paths": paths, "reference_vs_itself_dp_median": float(np.median(dp_ref)),
           "reference_vs_itself_dp_max": float(dp_ref.max()), "reflected_over_direct_median_raytrace":
           float(np.median(f_r)), "degrees": {}, "load": load()}
    print(f"hood h = {height_mm:g} mm, s = {side_mm:g} mm ({res['pairs_seen']} pose × LED seen); the reference "
          f"against itself: |Δp| median {res['reference_vs_itself_dp_median']:.1e}, max "
          f"{res['reference_vs_itself_dp_max']:.1e}; reflected/direct median {np.median(f_r):.3f}")
    for deg in degrees:
        h = render(sc, poses, "hybrid", degree=deg)
        ok = seen & (h.status == 0)
        se = np.sqrt(h.stderr_w ** 2 + r.stderr_w ** 2)
        m = np.broadcast_to(ok[..., None], r.power_w.shape)
        within = (np.abs(h.power_w - r.power_w) <= 0.01 * r.power_w + 3 * se)[m]
        rel = np.abs(h.power_w / r.power_w - 1)[m]
        hx, hy = h.ratios()
        dp = np.maximum(np.abs(hx - rx), np.abs(hy - ry))[ok]
        f_h = (h.power_w - h.direct_w).sum(-1)[ok] / h.direct_w.sum(-1)[ok]
        a = res["degrees"][str(deg)] = {
            "within_1pct_3sigma": float(within.mean()), "quadrant_rel_median": float(np.median(rel)),
            "quadrant_rel_max": float(rel.max()), "dp_median": float(np.median(dp)), "dp_max": float(dp.max()),
            "dp_within_2e-3": float(np.mean(dp <= 2e-3)), "reflected_over_direct_median": float(np.median(f_h))}
        print(f"  degree {deg}: {100 * a['within_1pct_3sigma']:.2f} % of quadrants within 1 % + 3σ (|rel| median "
              f"{a['quadrant_rel_median']:.1e}, max {a['quadrant_rel_max']:.1e}); |Δp| median {a['dp_median']:.1e}, "
              f"max {a['dp_max']:.1e} ({100 * a['dp_within_2e-3']:.1f} % ≤ 2e-3); reflected/direct median "
              f"{a['reflected_over_direct_median']:.3f}")
    out["hood"] = res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", choices=["build", "speed", "accuracy", "hood", "study"])
    ap.add_argument("--poses", type=int, default=500, help="accuracy poses (default 500)")
    ap.add_argument("--paths", type=int, default=8192, help="the reference ray tracer's paths (default 8192)")
    ap.add_argument("--hood-degrees", type=int, nargs="+", default=[16, 24], help="probe degrees of the hood section")
    ap.add_argument("--no-raytrace-study", action="store_true", help="skip the ray-traced study (minutes)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "hybrid.json"))
    args = ap.parse_args()
    todo = args.only or ["build", "speed", "accuracy", "hood", "study"]
    prev = json.loads(Path(args.out).read_text()) if Path(args.out).is_file() else {}
    out: dict = {**prev, "qadasim": q.__version__, "cores": os.cpu_count()}       # sections not run are kept
    with tempfile.TemporaryDirectory() as d:
        os.environ["QADASIM_PROBES_DIR"] = d
        if "build" in todo:
            bench_build(out)
        if "speed" in todo:
            bench_speed(out)
        if "accuracy" in todo:
            bench_accuracy(out, args.poses, args.paths)
        if "hood" in todo:
            bench_hood(out, 100, args.paths, tuple(args.hood_degrees))
    if "study" in todo:
        bench_study(out, not args.no_raytrace_study)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
