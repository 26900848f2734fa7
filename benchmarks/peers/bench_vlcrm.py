"""Peer benchmark: qadasim's bare photodiode against vlc-rm (Barry's recursive model, PyPI ``vlc-rm``).

    python benchmarks/peers/bench_vlcrm.py [--out benchmarks/peers/vlcrm.json] [--quick]

Same empty room for both (2 × 2 × 3.4 m, ρ = 0.8 walls and ceiling, 0.3 floor), one LED on the
ceiling pointing down (Lambertian m = 1, 1 W, 1 cm below the ceiling), a bare photodiode of 50 mm²
on the floor facing up, at the room's centre and 0.2 m from a wall; orders 0–3 and, for qadasim,
all orders.

- **Reference** (independent of both): order 0 from the closed form; orders 1–3 and all orders
  from Mitsuba's own ``path`` integrator with an ``irradiancemeter`` on the detector
  (``tests/engines/conftest.py::mitsuba_photodiode_reference``), ≥ 4·10⁷ paths per depth.
- **vlc-rm** at patch sizes 0.2, 0.1 and 0.05 m, in its own virtual environment
  (``benchmarks/peers/.venv-vlcrm``, made here on the first run: it needs numpy < 2.4 and luxpy;
  it is never a dependency of qadasim), one process per run: wall time and peak memory
  (``/usr/bin/time``).
- **qadasim** (``engine="raytrace"``, path tracing, kernels compiled beforehand) at growing path
  counts, one process per run for its peak memory; for each vlc-rm resolution, the cheapest run at
  least as accurate on orders 1–3, and its time ratio.

All of it in one invocation, so the times compare on the same (shared) machine. The JSON holds every
number; ``benchmarks/peers/README.md`` quotes them.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
VENV = HERE / ".venv-vlcrm"
SCENE = "photodiode-room"          # scenes/photodiode-room.toml
POSITIONS = {"centre": (0.0, 0.0), "0.2 m from a wall": (0.8, 0.0)}
RESOLUTIONS = (0.2, 0.1, 0.05)


def ensure_venv() -> Path:
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "numpy<2.4", "vlc-rm", "luxpy", "matplotlib"], check=True)
    return py


def timed(cmd: list[str]) -> tuple[str, float, float]:
    """stdout, wall seconds, peak RSS [GB] of a child process."""
    t0 = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    rss_kb = float(p.stderr.strip().splitlines()[-1])
    return p.stdout, wall, rss_kb / 1e6


def run_vlcrm(py: Path, pos, res: float) -> dict:
    cfg = {"size": [2, 2, 3.4], "led": [1, 1, 3.39], "m": 1, "pd": [1 + pos[0], 1 + pos[1], 0.0], "area": 5e-5,
           "fov": 89.99, "rho": {"ceiling": 0.8, "floor": 0.3, "walls": 0.8}, "orders": 3, "resolution": res}
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(cfg, f)
    out, wall, rss = timed([str(py), str(HERE / "vlcrm_run.py"), f.name])
    os.unlink(f.name)
    d = json.loads(out.strip().splitlines()[-1])
    # compute time in its process (grid, form factors, recursion), without the interpreter's start
    return {"resolution_m": res, "h": d["h"], "seconds": d["total_s"], "process_s": wall, "channel_s": d["channel_s"],
            "peak_gb": rss, "points": d["points"]}


def qadasim_worker(scene_path: str, x: float, y: float, paths: int, bounces: str) -> None:
    """One qadasim run (child process): JSON with the orders, the tail and the seconds."""
    import qadasim as q

    sc = q.load_scene(scene_path)
    pose = [[x, y, 0.0, 0.0, 0.0, 0.0]]
    b = "all" if bounces == "all" else int(bounces)
    q.render(sc, pose, engine="raytrace", bounces=b, paths=256, multipath="path", progress=False)  # compile
    t0 = time.perf_counter()
    r = q.render(sc, pose, engine="raytrace", bounces=b, paths=paths, multipath="path", progress=False)
    dt = time.perf_counter() - t0
    tail = r.multipath_tail_w
    print(json.dumps({"h": [float(r.direct_w[0, 0, 0]), *map(float, r.multipath_w[0, 0, 0])],
                      "tail": None if tail is None else float(tail[0, 0, 0]),
                      "se": list(map(float, r.multipath_stderr_w[0, 0, 0])),
                      "total_se": float(r.reflected_stderr_w[0, 0, 0]), "seconds": dt}))


def reference(scene, pos, spp: int, reps: int) -> dict:
    spec = importlib.util.spec_from_file_location("engine_refs", ROOT / "tests" / "engines" / "conftest.py")
    refs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(refs)
    t0 = time.perf_counter()
    depths, mean, se = refs.mitsuba_photodiode_reference(scene, (*pos, 1e-4), spp=spp, reps=reps, depths=(2, 3, 4, -1))
    led = scene.leds[0]
    d = np.asarray(led.position_m) - [*pos, 0.0]
    r = np.linalg.norm(d)
    los = led.power_w * 2 / (2 * np.pi) * (d[2] / r) ** 2 / r**2 * scene.receiver.area_mm2 * 1e-6
    orders = np.diff(np.r_[0.0, mean[:3]])
    se_o = np.r_[se[0], np.sqrt(se[1:3] ** 2 + se[:2] ** 2)]        # differences: conservative
    return {"h": [los, *orders], "se": [0.0, *se_o], "all": float(mean[3]), "all_se": float(se[3]),
            "paths_per_depth": spp * reps, "seconds": time.perf_counter() - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "vlcrm.json"))
    ap.add_argument("--quick", action="store_true", help="resolutions 0.2 and 0.1 m only, a smaller reference")
    ap.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        qadasim_worker(a.worker[0], float(a.worker[1]), float(a.worker[2]), int(a.worker[3]), a.worker[4])
        return 0
    sys.path.insert(0, str(ROOT))
    import qadasim as q
    from qadasim.engines.raytrace import configure

    configure()
    py = ensure_venv()
    scene = q.load_scene(SCENE)
    resolutions = RESOLUTIONS[:2] if a.quick else RESOLUTIONS
    spp, reps = (1 << 21, 4) if a.quick else (1 << 23, 6)
    report: dict = {"room": "2 x 2 x 3.4 m, rho 0.8 walls/ceiling, 0.3 floor; LED 1 W, m = 1, at 3.39 m; "
                            "photodiode 50 mm2 facing up on the floor", "positions": {}}
    for name, pos in POSITIONS.items():
        ref = reference(scene, pos, spp, reps)
        rec: dict = {"position_m": pos, "reference": ref, "vlcrm": [], "qadasim": []}
        href = np.array(ref["h"])
        for res in resolutions:
            v = run_vlcrm(py, pos, res)
            v["rel_error"] = (np.array(v["h"]) / href - 1).tolist()
            rec["vlcrm"].append(v)
        # orders 0–3 (what vlc-rm computes), at growing path counts
        for paths in [1 << k for k in range(10, 21)]:
            out, wall, rss = timed([sys.executable, __file__, "--worker", SCENE, str(pos[0]), str(pos[1]),
                                    str(paths), "3"])
            d = json.loads(out.strip().splitlines()[-1])
            h = np.array(d["h"])
            d |= {"paths": paths, "peak_gb": rss, "process_s": wall, "rel_error": (h / href - 1).tolist(),
                  "rel_stderr": (np.r_[0.0, d["se"]] / href).tolist()}
            rec["qadasim"].append(d)
        # every order (qadasim only): the converged total
        out, wall, rss = timed([sys.executable, __file__, "--worker", SCENE, str(pos[0]), str(pos[1]),
                                str(1 << 18), "all"])
        d = json.loads(out.strip().splitlines()[-1])
        tot = sum(d["h"][1:]) + d["tail"]
        rec["qadasim_all_orders"] = d | {"paths": 1 << 18, "peak_gb": rss, "rel_error": float(tot / ref["all"] - 1),
                                         "rel_stderr": float(d["total_se"] / tot)}
        # qadasim's time to reach vlc-rm's accuracy at each resolution: the cheapest run whose error
        # on every order 1–3 is within vlc-rm's there, and whose 3σ is too (not a lucky draw)
        for v in rec["vlcrm"]:
            target = [abs(e) for e in v["rel_error"][1:]]
            hit = [d for d in rec["qadasim"]
                   if all(abs(e) <= t and 3 * s <= t for e, s, t in zip(d["rel_error"][1:], d["rel_stderr"][1:], target))]
            best = min(hit, key=lambda d: d["seconds"]) if hit else None
            v["qadasim_to_match"] = None if best is None else {
                "paths": best["paths"], "seconds": best["seconds"], "speedup": v["seconds"] / best["seconds"]}
        report["positions"][name] = rec
        print(json.dumps({name: {"vlcrm": [(v["resolution_m"], round(v["seconds"], 1), round(v["peak_gb"], 2),
                                            [round(e, 4) for e in v["rel_error"]], v["qadasim_to_match"])
                                           for v in rec["vlcrm"]],
                                 "qadasim": [(d["paths"], round(d["seconds"], 3), [round(e, 4) for e in d["rel_error"]])
                                             for d in rec["qadasim"]],
                                 "qadasim_all_orders": round(rec["qadasim_all_orders"]["rel_error"], 5)}}, indent=1))
    report["machine"] = {"cpus": os.cpu_count(), "note": "shared 2-core machine; times from one invocation"}
    Path(a.out).write_text(json.dumps(report, indent=1) + "\n")
    print(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
