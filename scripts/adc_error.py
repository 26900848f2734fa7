"""The ADC's error on the pose, noise-free, on the paper's grid (docs/findings.md §8).

For each front end (the automatic gain, and the old fixed R_f = 1e6 V/A), every pose of the 0.1 m
grid × γ ∈ {0°, 120°, 240°} is estimated through the signal chain without noise (LM, exact
inverse), once with the scene's 12-bit ADC and once with an ideal converter; the table gives the
position shift the ADC causes, over the poses the ideal chain solves exactly (< 1 µm).

    python scripts/adc_error.py
"""
from __future__ import annotations

import numpy as np

import qadasim as q
from qadasim.pipeline import estimate


def main() -> None:
    sc = q.load_scene("aparicio2021")
    g = sc.grid.points()
    poses = np.concatenate([np.c_[g, np.zeros((len(g), 2)), np.full(len(g), np.radians(a))] for a in (0, 120, 240)])
    kw = dict(algorithm="lm", inverse="exact", realizations=1, noise="none")
    print("| front end | R_f [V/A] | difference gain | ADC utilisation (max) | poses | median | p90 | p99 | max [mm] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in (("auto (default)", sc), ("fixed 1e6 V/A (before)", sc.replace("signal.gain", "fixed"))):
        ideal = estimate(s.replace("signal.adc.enabled", False), poses, **kw)
        good = ideal.ok[:, 0] & (ideal.errors["position"][:, 0] < 1e-6)
        e = estimate(s, poses, **kw)
        m = e.measurement
        use = good & e.ok[:, 0]
        d = np.linalg.norm(e.poses[use, 0, :3] - ideal.poses[use, 0, :3], axis=-1) * 1e3
        p = np.percentile(d, [50, 90, 99, 100])
        print(f"| {name} | {m.gain_v_per_a:.4g} | {m.settings.difference_gain:.3g} | {m.adc_utilisation.max():.3f} | "
              f"{use.sum()} of {len(poses)} | {p[0]:.3f} | {p[1]:.3f} | {p[2]:.3f} | {p[3]:.3f} |")


if __name__ == "__main__":
    main()
