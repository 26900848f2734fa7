"""Issue 20's acceptance numbers for the receiver as built (the cases of tests/signal/test_hardware.py,
at larger sample counts), printed with their standard errors.

    python scripts/hardware_acceptance.py [--poses 12] [--realizations 10]

Paper scene, random floor poses (yaw uniform, seed 1), IPPE, median 3-D position error ± its
bootstrap standard error:
1. arbitrary fractional code phases and ±100 ppm clocks at 30 dB: synchronous, whole-sample
   receiver, fractional receiver, and the paper's plain matched filter;
2. 10 % flicker at 100 Hz on 1 W/m² ambient (physical noise): none, default (rejecting) band,
   unrejected;
3. flat field: 1 % quadrant tolerance (unit 3), 20 known poses at 30 dB: matched, mismatched,
   after the flat field; the fitted gains against the drawn ones.
"""
from __future__ import annotations

import argparse

import numpy as np

from qadasim import pipeline
from qadasim.analysis.calibration import simulate_flat_field
from qadasim.analysis.validate.electronics import median_stderr
from qadasim.config import load_scene


def _med(sc, poses, R, snr):
    e = pipeline.estimate(sc, poses, realizations=R, seed=1, snr_db=snr, algorithm="ippe").only()
    err = e.errors["position"].ravel()
    se = median_stderr(err)
    return f"{100 * np.nanmedian(err):.2f} ± {100 * se:.2f} cm (ok {e.ok.mean():.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=12)
    ap.add_argument("--realizations", type=int, default=10)
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    n, R = a.poses, a.realizations
    poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.zeros((n, 2)), rng.uniform(0, 2 * np.pi, n)]
    sc = load_scene("aparicio2021")
    t = {"offsets": "random", "clock_ppm": 100.0}
    print("1. fractional code phases, ±100 ppm clocks, 30 dB")
    print("   synchronous:          ", _med(sc, poses, R, 30.0))
    print("   whole-sample receiver:", _med(sc.replace("signal.hardware", {"timing": t}), poses, R, 30.0))
    print("   fractional receiver:  ", _med(sc.replace("signal.hardware", {"timing": t, "receiver": {"acquisition":
                                                                                              "fractional"}}),
                                           poses, R, 30.0))
    plain = sc.replace({"signal.mai_cancellation": False, "signal.ratio_rule": "paper-max"})
    print("   the paper's plain matched filter (no MAI removal, max rule): synchronous",
          _med(plain, poses, R, 30.0), "; with the offsets and clocks",
          _med(plain.replace("signal.hardware", {"timing": t}), poses, R, 30.0))
    amb = sc.replace({"signal.noise.ambient_w_m2": 1.0, "signal.noise.mode": "physical"})
    fl = {"flicker_depth": 0.1, "flicker_hz": 100.0}
    print("2. 10 % flicker at 100 Hz, 1 W/m², physical noise")
    print("   no flicker:           ", _med(amb, poses, R, None))
    print("   default band:         ", _med(amb.replace("signal.hardware", {"interference": fl}), poses, R, None))
    print("   unrejected:           ", _med(amb.replace("signal.hardware", {"interference": fl,
                                                                            "receiver": {"reject": "none"}}),
                                           poses, R, None))
    mis = sc.replace("signal.hardware", {"tolerances": {"quadrant_gain": 0.01, "unit": 3}})
    ff = simulate_flat_field(mis, 20, seed=2, snr_db=30.0)
    g, e = np.array(ff.fit.gains), np.array(ff.fit.stderr)
    print("3. flat field, 1 % quadrant tolerance (unit 3), 20 known poses at 30 dB")
    print("   fitted gains", np.round(g, 5), "± ", np.round(e, 5), " drawn", np.round(ff.truth, 5),
          f" max |z| {np.max(np.abs(g - ff.truth) / e):.2f}")
    cal = mis.replace("signal.hardware.receiver.quadrant_gains", list(ff.fit.gains))
    print("   matched:              ", _med(sc, poses, R, 30.0))
    print("   mismatched:           ", _med(mis, poses, R, 30.0))
    print("   after the flat field: ", _med(cal, poses, R, 30.0))


if __name__ == "__main__":
    main()
