"""Electronics error budget at the paper's setup: each effect of the prototype profile alone, all
combined, and with the remedies (issue 20, Deliver 8).

    python scripts/electronics_budget.py [--poses 24] [--realizations 8] [--snr-db 30] [--out budget.json]

The same random poses (floor, yaw uniform), seed and noise for every row; physical noise with
1 W/m² of ambient light unless --snr-db is given. Prints a Markdown table: median and 90th
percentile of the 3-D position error (IPPE) with the standard error of the median (bootstrap,
200 resamples, fixed seed), and the fraction of fits that are ok.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from qadasim import pipeline
from qadasim.config import load_scene

FL = {"flicker_depth": 0.1, "flicker_hz": 100.0}
ROWS = [
    ("ideal receiver", {}),
    ("1 % quadrant gains", {"tolerances": {"quadrant_gain": 0.01}}),
    ("TIA pole 100 kHz ± 5 %", {"front_end": {"tia_pole_hz": 1e5}, "tolerances": {"tia_pole": 0.05}}),
    ("0.5 % difference-stage gain", {"tolerances": {"difference_gain": 0.005}}),
    ("multiplexed ADC (1/3 sample apart)", {"converter": {"channel_delay_s": (0.0, 1 / 3e5, 2 / 3e5)}}),
    ("  + fractional receiver (knows the delays)", {"converter": {"channel_delay_s": (0.0, 1 / 3e5, 2 / 3e5)},
                                                   "receiver": {"acquisition": "fractional", "track_clock": False}}),
    ("ENOB 10 of 12 bits", {"converter": {"enob": 10.0}}),
    ("±50 ppm clocks, 0.5 µs jitter", {"timing": {"clock_ppm": 50.0, "jitter_s": 0.5e-6}}),
    ("  + fractional receiver", {"timing": {"clock_ppm": 50.0, "jitter_s": 0.5e-6},
                                 "receiver": {"acquisition": "fractional"}}),
    ("random code phases", {"timing": {"offsets": "random"}}),
    ("  + fractional receiver", {"timing": {"offsets": "random"}, "receiver": {"acquisition": "fractional"}}),
    ("10 % flicker at 100 Hz, band unchanged", {"interference": FL, "receiver": {"reject": "none"}}),
    ("  + rejecting pass band (default)", {"interference": FL}),
    ("prototype profile (aparicio2021)", {"profile": "aparicio2021"}),
    ("  + fractional receiver", {"profile": "aparicio2021", "receiver": {"acquisition": "fractional"}}),
]


def _median_se(err: np.ndarray, rng) -> float:
    e = err[np.isfinite(err)]
    if e.size < 2:
        return float("nan")
    boot = [np.median(rng.choice(e, e.size)) for _ in range(200)]
    return float(np.std(boot))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=24)
    ap.add_argument("--realizations", type=int, default=8)
    ap.add_argument("--snr-db", type=float, default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    n = a.poses
    poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.zeros((n, 2)), rng.uniform(0, 2 * np.pi, n)]
    base = load_scene("aparicio2021")
    if a.snr_db is None:
        base = base.replace({"signal.noise.mode": "physical", "signal.noise.ambient_w_m2": 1.0})
    out = []
    print(f"| effect | median [cm] | p90 [cm] | ok | s/pose |\n|---|---|---|---|---|")
    for name, hw in ROWS:
        sc = base.replace("signal.hardware", hw) if hw else base
        t = time.perf_counter()
        e = pipeline.estimate(sc, poses, realizations=a.realizations, seed=1, snr_db=a.snr_db,
                              algorithm="ippe").only()
        dt = (time.perf_counter() - t) / n
        err = e.errors["position"].ravel()
        med, p90 = np.nanmedian(err), np.nanpercentile(err, 90)
        se = _median_se(err, np.random.default_rng(2))
        out.append(dict(effect=name.strip(" +"), hardware=hw, median_m=float(med), median_se_m=se,
                        p90_m=float(p90), ok=float(e.ok.mean()), s_per_pose=dt))
        print(f"| {name} | {100 * med:.2f} ± {100 * se:.2f} | {100 * p90:.2f} | {e.ok.mean():.2f} | {dt:.2f} |",
              flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(dict(poses=n, realizations=a.realizations, snr_db=a.snr_db, rows=out), f, indent=1)


if __name__ == "__main__":
    main()
