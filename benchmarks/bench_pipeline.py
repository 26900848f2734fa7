"""End-to-end throughput (plain script): signal generation + correlation + IPPE per realization.

    python benchmarks/bench_pipeline.py [--poses 20] [--realizations 500]

4 LEDs, 255-chip Kasami codes, the scene's default sampling, SNR 10 dB. Prints realizations per
second for (a) the signal chain alone, (b) signal chain + eq. (3) + IPPE, and the floor: the time
to draw the Gaussian samples a time-domain chain needs (3 channels × samples per period), all
measured in the same run.
"""
import argparse
import json
import os

import numpy as np

import qadasim as q
from qadasim.pipeline import estimate
from qadasim.signal import measure
from timing import best



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--realizations", type=int, default=500)
    a = ap.parse_args()
    sc = q.load_scene("aparicio2021")
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-1, 1, (a.poses, 2)), np.zeros(a.poses), np.zeros((a.poses, 2)),
              rng.uniform(0, 2 * np.pi, a.poses)]
    resp = q.render(sc, P)
    n = a.poses * a.realizations
    measure(resp, sc, realizations=4)
    t_sig = best(lambda: measure(resp, sc, realizations=a.realizations, snr_db=10))
    t_all = best(lambda: estimate(sc, P, response=resp, realizations=a.realizations, snr_db=10, algorithm="ippe"))
    s = sc.signal
    samples = s.code.length * s.samples_per_chip * s.periods * 3
    g = np.random.default_rng(1)
    t_floor = best(lambda: g.standard_normal((n, samples)))
    out = {"realizations": n, "load_avg": os.getloadavg()[0],
           "signal_chain_per_s": n / t_sig, "signal_chain_ippe_per_s": n / t_all,
           "gaussian_floor_per_s": n / t_floor, "ratio_chain_ippe_to_floor": t_all / t_floor}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
