"""Throughput of chain + IPPE with the receiver ideal and as built (plain script, not a timed test).

    python benchmarks/bench_hardware.py [--baseline TREE] [--poses 9] [--realizations 200] [--repeat 3]

Timed: :func:`qadasim.pipeline.estimate` (signal chain, image points, IPPE) on an already rendered
channel of the paper's scene, Table 1's poses, SNR 10 dB. Cases: ``signal.hardware`` ideal (every
effect off: must stay ≥ 0.9× of the tree before the hardware model), and every effect on (the
prototype profile, random code phases, 10 % flicker, the fractional receiver). ``--baseline TREE``
times the ideal case of another checkout (e.g. ``git worktree add /tmp/base ccb80a5``) in a
subprocess, interleaved with this tree's runs, and prints the ratio: the machines are shared and
noisy, so only ratios measured in one run mean anything.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys

CASE = r"""
import sys, time, numpy as np
import qadasim as q
from qadasim import pipeline
sc = q.load_scene("aparicio2021")
hw = {hw}
if hw:
    sc = sc.replace("signal.hardware", hw)
T1 = [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (0.5, 0.5), (0.5, 1), (1, 0), (1, 0.5), (1, 1)]
poses = np.array([(x, y, 0, 0, 0, np.radians(120)) for x, y in T1][:{poses}])
r = q.render(sc, poses)
pipeline.estimate(sc, poses, response=r, realizations=4, snr_db=10.0, algorithm="ippe")
best = 1e9
for _ in range({repeat}):
    t = time.perf_counter()
    pipeline.estimate(sc, poses, response=r, realizations={R}, seed=1, snr_db=10.0, algorithm="ippe")
    best = min(best, time.perf_counter() - t)
print(len(poses) * {R} / best)
"""

ALL_ON = {"profile": "aparicio2021", "timing": {"offsets": "random"}, "interference": {"flicker_depth": 0.1},
          "receiver": {"acquisition": "fractional"}}


def rate(tree: str, hw: dict | None, a) -> float:
    env = dict(os.environ, PYTHONPATH=tree)
    code = CASE.format(hw=repr(hw), poses=a.poses, repeat=a.repeat, R=a.realizations)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=None, help="another checkout to time the ideal case of")
    ap.add_argument("--poses", type=int, default=9)
    ap.add_argument("--realizations", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"load average {os.getloadavg()[0]:.2f}; {a.poses} poses × {a.realizations} realizations, SNR 10 dB, IPPE")
    rows = []
    for rnd in range(2):                 # interleaved: a load change hits both trees
        rows.append(("ideal (this tree)", rate(here, None, a)))
        if a.baseline:
            rows.append(("ideal (baseline)", rate(a.baseline, None, a)))
    on = rate(here, ALL_ON, argparse.Namespace(poses=a.poses, repeat=1, realizations=max(4, a.realizations // 20)))
    best = {}
    for k, v in rows:
        best[k] = max(best.get(k, 0.0), v)
    for k, v in best.items():
        print(f"{k:<28} {v:10.0f} realizations/s")
    print(f"{'every effect on':<28} {on:10.1f} realizations/s")
    if a.baseline:
        print(f"ideal this tree / baseline: {best['ideal (this tree)'] / best['ideal (baseline)']:.3f} (target ≥ 0.9)")
    print(f"every effect on / ideal: {on / best['ideal (this tree)']:.4f}")


if __name__ == "__main__":
    main()
