"""Ray-tracer benchmarks (plain script, not a test): speed, rays/s vs a bare ``ray_test`` loop,
and accuracy against the analytic model. Numbers and commands: benchmarks/README_raytrace.md.

    python benchmarks/bench_raytrace.py                 # everything (≈ 2–3 min on 2 cores)
    python benchmarks/bench_raytrace.py --only direct   # or: multipath, accuracy, reference,
                                                        #     all_orders, reference_all
    python benchmarks/bench_raytrace.py --paths 4096    # multipath paths per pose and quadrant

Each timing is the best of ``--repeat`` warm runs (the first run compiles or loads kernels).
The machine is shared: other jobs on its 2 cores inflate timings; ``load`` is reported.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from qadasim import load_scene, render  # noqa: E402
from qadasim.engines.analytic import render_analytic  # noqa: E402
from qadasim.config import RaytraceOptions  # noqa: E402


def poses_grid(n: int, seed: int = 0, z: float = 0.0, tilt: float = 0.15, xy: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-xy, xy, n), rng.uniform(-xy, xy, n), np.full(n, z),
                            rng.normal(0, tilt, n), rng.normal(0, tilt, n), rng.uniform(-np.pi, np.pi, n)])


def best_of(fn, repeat: int):
    fn()  # warm-up: kernels compiled / loaded from the cache
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bare_ray_test(scene_mi, origins, dirs, maxt=None, repeat: int = 3) -> float:
    """rays/s of a bare ``ray_test`` over the given rays (device arrays, evaluated first)."""
    import drjit as dr
    import mitsuba as mi

    o = mi.Point3f(*[mi.Float(np.ascontiguousarray(c, np.float32)) for c in origins.T])
    d = mi.Vector3f(*[mi.Float(np.ascontiguousarray(c, np.float32)) for c in dirs.T])
    ray = mi.Ray3f(o, d)
    if maxt is not None:
        ray.maxt = mi.Float(np.ascontiguousarray(maxt, np.float32))
    dr.eval(ray)
    dr.sync_thread()

    def run():
        hit = scene_mi.ray_test(ray)
        n = dr.count(hit)
        dr.eval(n)
        dr.sync_thread()
        return int(n[0]) if hasattr(n, "__getitem__") else int(n)

    t, _ = best_of(run, repeat)
    return len(origins) / t


def bench_direct(args) -> dict:
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    sc = load_scene("aparicio2021")
    poses = poses_grid(args.poses, seed=1)
    rs = receiver_scene(build_receiver(sc.receiver))
    # engine and bare loop alternate, best of each, so a busy neighbour on the shared cores
    # slows both alike
    t, bare, r, o = np.inf, 0.0, None, None
    for _ in range(args.repeat + 1):
        t0 = time.perf_counter()
        r = render(sc, poses, engine="raytrace", progress=False)
        t = min(t, time.perf_counter() - t0)
        # the same number of rays through the opening of the scene the engine queries (plate,
        # housing, window; the pads are regions of the diode plane), bare ray_test up to that plane
        if o is None:
            o, d = _receiver_rays(r.rays_traced)
            maxt = (rs.assembly.diode_z - o[:, 2]) / d[:, 2]
        bare = max(bare, bare_ray_test(rs.occluders, o, d, maxt=maxt, repeat=1))
    bare_mesh = bare_ray_test(rs.scene, o, d, repeat=1)              # with the pad meshes, for scale
    engine_rate = r.rays_traced / t
    return {"case": "direct", "poses": args.poses, "leds": 4, "samples": r.diagnostics.samples,
            "time_s": round(t, 3), "rays": int(r.rays_traced), "engine_Mrays_s": round(engine_rate / 1e6, 2),
            "bare_ray_test_Mrays_s": round(bare / 1e6, 2), "ratio": round(engine_rate / bare, 3),
            "bare_ray_test_with_pad_meshes_Mrays_s": round(bare_mesh / 1e6, 2),
            "target": "≤ 5 s; ratio ≥ 0.5"}


BARE_MAX = 1 << 23   # rays per bare loop: the rate is per ray, and 2.6·10⁸ rays of host arrays do not fit


def _receiver_rays(n: int, seed: int = 0):
    """n rays (≤ BARE_MAX) into the opening of the aparicio2021 receiver, directions within ±35°
    (body, mm)."""
    n = min(n, BARE_MAX)
    rng = np.random.default_rng(seed)
    o = np.column_stack([rng.uniform(-1.375, 1.375, n), rng.uniform(-1.375, 1.375, n), np.full(n, 1e-4)])
    th = rng.uniform(0, 0.6, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    d = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)])
    return o, d


def bench_multipath(args) -> dict:
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene, room_scene

    sc = load_scene("aparicio2021-room")
    poses = poses_grid(args.poses, seed=2, xy=0.9)
    kw = dict(engine="raytrace", bounces=3, paths=args.paths, samples=1024, progress=False)
    if args.photons is not None:
        kw["photons"] = args.photons
    t, r = best_of(lambda: render(sc, poses, **kw), args.repeat)
    mp = r.multipath_w.sum(-1)
    se = r.reflected_stderr_w
    rel = se / mp
    rel_sum = np.sqrt((se**2).sum(1)) / mp.sum(1)          # summed over the 4 LEDs, per quadrant
    t_mp = r.diagnostics.time_s["multipath"]
    # bare ray_test loops over the same two scenes; the time for as many rays as the engine cast in each
    nrx, nroom = r.diagnostics.rays_by_scene["receiver"], r.diagnostics.rays_by_scene["room"]
    room = room_scene(sc)
    rng = np.random.default_rng(0)
    nroom_b = min(nroom, BARE_MAX)
    o = np.column_stack([rng.uniform(-0.9, 0.9, nroom_b), rng.uniform(-0.9, 0.9, nroom_b), np.full(nroom_b, 0.01)])
    u1, u2 = rng.random(nroom_b), rng.random(nroom_b)
    d = np.column_stack([np.sqrt(u1) * np.cos(2 * np.pi * u2), np.sqrt(u1) * np.sin(2 * np.pi * u2), np.sqrt(1 - u1)])
    bare_room = bare_ray_test(room, o, d)
    rs = receiver_scene(build_receiver(sc.receiver))
    o, d = _receiver_rays(max(nrx, 1))
    bare_rx = bare_ray_test(rs.occluders, o, d, maxt=(rs.assembly.diode_z - o[:, 2]) / d[:, 2])
    t_bare = nroom / bare_room + nrx / bare_rx
    rate = r.rays_traced / t
    return {"case": "multipath", "poses": args.poses, "bounces": 3, "paths_per_pose": r.diagnostics.paths_per_pose,
            "photons_per_led": r.diagnostics.photons_per_led, "angular": r.diagnostics.angular,
            "time_s": round(t, 2), "multipath_time_s": round(t_mp, 2), "rays": int(r.rays_traced),
            "rays_receiver": int(nrx), "rays_room": int(nroom),
            "engine_Mrays_s": round(rate / 1e6, 2), "bare_ray_test_room_Mrays_s": round(bare_room / 1e6, 2),
            "bare_ray_test_receiver_Mrays_s": round(bare_rx / 1e6, 2),
            "ratio": round(t_bare / t, 3),
            "rel_stderr_per_led_quadrant": {"median": round(float(np.median(rel)), 4),
                                            "p90": round(float(np.percentile(rel, 90)), 4),
                                            "max": round(float(rel.max()), 4)},
            "rel_stderr_led_summed_per_quadrant": {"median": round(float(np.median(rel_sum)), 4),
                                                   "max": round(float(rel_sum.max()), 4)},
            "multipath_over_direct": round(float(mp.sum() / r.direct_w.sum()), 3),
            "target": "≤ 30 s at ≤ 1 % stderr per LED and quadrant; ratio = bare-loop time for the same rays / engine time"}


def bench_accuracy(args) -> dict:
    sc = load_scene("aparicio2021")
    poses = poses_grid(args.acc_poses, seed=11)
    ref = render_analytic(sc, poses).power_w
    tot = ref.sum(-1, keepdims=True)
    big = ref >= 0.05 * np.where(tot > 0, tot, np.inf)
    out = {"case": "accuracy", "poses": args.acc_poses, "quadrants_ge_5pct": int(big.sum())}
    for source in ("parallel", "point"):
        for S in sorted({4096, 16384, 65536, RaytraceOptions().samples}):
            r = render(sc, poses, engine="raytrace", samples=S, source=source, seed=3, progress=False)
            rel = np.abs(r.direct_w - ref)[big] / ref[big]
            z = ((r.direct_w - ref)[big] / np.where(r.stderr_w[big] > 1e-5 * ref[big], r.stderr_w[big], np.inf))
            out[f"{source}_{S}"] = {"max_rel": round(float(rel.max()), 5), "p99_rel": round(float(np.percentile(rel, 99)), 5),
                                    "rms_rel": round(float(np.sqrt(np.mean(rel**2))), 5),
                                    "rms_z": round(float(np.sqrt(np.mean(z[np.isfinite(z)] ** 2))), 2)}
    # the max over other pose sets and seeds (parallel source, default quality and 65536)
    for S in sorted({65536, RaytraceOptions().samples}):
        mx = []
        for k in range(args.acc_seeds):
            ps = poses_grid(args.acc_poses, seed=11 + k)
            rf = render_analytic(sc, ps).power_w
            tt = rf.sum(-1, keepdims=True)
            bg = rf >= 0.05 * np.where(tt > 0, tt, np.inf)
            r = render(sc, ps, engine="raytrace", samples=S, source="parallel", seed=k, progress=False)
            mx.append(round(float(np.max(np.abs(r.direct_w - rf)[bg] / rf[bg])), 5))
        out[f"parallel_{S}_max_rel_per_seed"] = mx
    return out


def bench_reference(args) -> dict:
    """Multipath per bounce and pad vs Mitsuba's own ``path`` integrator with irradiance meters on
    the pads (the setup of ``test_multipath_matches_mitsuba_path_integrator``, more samples)."""
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "tests", "engines", "conftest.py")
    spec = importlib.util.spec_from_file_location("engine_references", path)
    refs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(refs)
    mitsuba_multipath_reference = refs.mitsuba_multipath_reference

    spp, reps = 1 << 20, 4
    t0 = time.perf_counter()
    sc, pose, ref_mean, ref_se = mitsuba_multipath_reference(spp, reps)
    t_ref = time.perf_counter() - t0
    out = {"case": "reference", "pose": pose.tolist(), "mitsuba_spp_per_pad_and_depth": spp * reps,
           "mitsuba_time_s": round(t_ref, 1)}
    for mode in ("cache", "path"):
        t0 = time.perf_counter()
        r = render(sc, pose, engine="raytrace", bounces=3, paths=16384, seed=5, multipath=mode, progress=False)
        got = r.multipath_w[0].sum(0).T
        se = np.sqrt((r.multipath_stderr_w[0] ** 2).sum(0)).T
        out[mode] = {"time_s": round(time.perf_counter() - t0, 2),
                     "rel_diff_bounce_pad": np.round((got - ref_mean) / ref_mean, 4).tolist(),
                     "z_bounce_pad": np.round((got - ref_mean) / np.hypot(se, ref_se), 2).tolist(),
                     "rel_se_engine": np.round(se / ref_mean, 4).tolist(),
                     "rel_se_reference": np.round(ref_se / ref_mean, 4).tolist()}
    return out


def _refs():
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "tests", "engines", "conftest.py")
    spec = importlib.util.spec_from_file_location("engine_references", path)
    refs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(refs)
    return refs


def _all_orders_child(bounces: str, n: int, paths: int) -> None:
    """One render of n poses (a child process: its own peak memory), JSON on stdout."""
    import resource

    sc = load_scene("aparicio2021-room")
    poses = poses_grid(n, seed=2, z=0.01, tilt=0.1, xy=0.9)
    b = "all" if bounces == "all" else int(bounces)
    render(sc, poses[:32], engine="raytrace", bounces=b, paths=64, samples=1024, progress=False)   # compile
    t0 = time.perf_counter()
    r = render(sc, poses, engine="raytrace", bounces=b, paths=paths, progress=False)
    t = time.perf_counter() - t0
    refl = r.power_w - r.direct_w
    rel = r.reflected_stderr_w / refl
    print(json.dumps({"bounces": bounces, "time_s": t, "time_parts_s": r.diagnostics.time_s,
                      "reflected_over_direct": float(refl.sum() / r.direct_w.sum()),
                      "rel_stderr_reflected_median": float(np.median(rel)), "rel_stderr_reflected_max": float(rel.max()),
                      "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                      "truncation": r.diagnostics.truncation.to_json()}))


def bench_all_orders(args) -> dict:
    """All orders against 3 orders, 1000 poses × 4 LEDs, the defaults: time, standard error, memory
    (each run in its own process, the same invocation)."""
    import subprocess

    out = {"case": "all_orders", "poses": args.poses, "leds": 4}
    for b in ("3", "all"):
        p = subprocess.run([sys.executable, __file__, "--all-orders-child", b, str(args.poses), str(args.paths)],
                           capture_output=True, text=True, check=True)
        out[b] = json.loads(p.stdout.strip().splitlines()[-1])
    t3, ta = out["3"]["time_s"], out["all"]["time_s"]
    s3, sa = out["3"]["rel_stderr_reflected_median"], out["all"]["rel_stderr_reflected_median"]
    out["time_ratio_all_over_3"] = round(ta / t3, 3)
    # at the same standard error: the time scales with the variance (paths)
    out["time_ratio_at_equal_stderr"] = round(ta * (sa / s3) ** 2 / t3, 3)
    out["target"] = "all orders ≤ 2× the time of 3 orders at the same standard error, ≤ 2 GB peak"
    return out


def bench_reference_all(args) -> dict:
    """All orders per pad vs Mitsuba's path integrator (max_depth 64, pad meters) at 5 poses,
    one of them tilted, one yawed."""
    refs = _refs()
    sc = load_scene("aparicio2021-room")
    poses = np.array([[0.0, 0.0, 0.3, 0.0, 0.0, 0.0], [0.5, -0.4, 0.3, 0.0, 0.0, 0.0],
                      [-0.6, 0.5, 0.3, 0.15, -0.1, 0.0], [0.3, 0.6, 0.3, 0.0, 0.0, 0.9],
                      [-0.7, -0.7, 0.8, 0.1, 0.1, 2.5]])
    spp, reps = (1 << 18, 4) if args.quick_reference else (1 << 20, 4)
    out = {"case": "reference_all", "mitsuba_spp_per_pad": spp * reps, "poses": poses.tolist(), "rows": []}
    for pose in poses:
        t0 = time.perf_counter()
        ref, ref_se = refs.mitsuba_pads_reference(sc, pose, (64,), spp, reps)
        t_ref = time.perf_counter() - t0
        row = {"pose": pose.tolist(), "mitsuba_time_s": round(t_ref, 1)}
        for mode in ("cache", "path"):
            r = render(sc, np.repeat(pose[None], 16 if mode == "cache" else 1, axis=0), engine="raytrace",
                       bounces="all", paths=16384, seed=5, multipath=mode, progress=False)
            got = (r.power_w - r.direct_w)[0].sum(0)                     # all LEDs, per pad
            se = np.sqrt((r.reflected_stderr_w[0] ** 2).sum(0))
            row[mode] = {"rel_diff_pad": np.round(got / ref[0] - 1, 4).tolist(),
                         "z_pad": np.round((got - ref[0]) / np.hypot(se, ref_se[0]), 2).tolist(),
                         "rel_se_engine": np.round(se / got, 4).tolist(),
                         "rel_se_reference": np.round(ref_se[0] / ref[0], 4).tolist()}
        out["rows"].append(row)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", choices=["direct", "multipath", "accuracy", "reference", "all_orders", "reference_all"])
    p.add_argument("--quick-reference", action="store_true", help="reference_all: fewer Mitsuba samples")
    p.add_argument("--all-orders-child", nargs=3, help=argparse.SUPPRESS)
    p.add_argument("--poses", type=int, default=1000)
    p.add_argument("--acc-poses", type=int, default=120)
    p.add_argument("--acc-seeds", type=int, default=10, help="accuracy: pose sets / seeds for the max")
    p.add_argument("--paths", type=int, default=2048, help="multipath paths per pose and quadrant")
    p.add_argument("--photons", type=int, help="first-bounce photons per LED (default: the engine's)")
    p.add_argument("--repeat", type=int, default=2)
    args = p.parse_args(argv)
    if args.all_orders_child:
        _all_orders_child(*args.all_orders_child[:1], int(args.all_orders_child[1]), int(args.all_orders_child[2]))
        return
    from qadasim.engines.raytrace.backend import configure

    info = configure()
    print(json.dumps({"backend": info.variant, "threads": info.threads, "llvm": info.llvm_version,
                      "load_1min": os.getloadavg()[0]}))
    for case, fn in (("direct", bench_direct), ("multipath", bench_multipath), ("accuracy", bench_accuracy),
                     ("reference", bench_reference), ("all_orders", bench_all_orders),
                     ("reference_all", bench_reference_all)):
        if args.only in (None, case):
            print(json.dumps(fn(args), ensure_ascii=False), flush=True)


if __name__ == "__main__":
    main()
