"""Throughput of the CDMA signal chain (plain script, prints numbers; not a timed test).

    python benchmarks/bench_signal.py [--realizations 20000] [--repeat 3] [--accuracy]

``--accuracy`` also prints the acceptance numbers of benchmarks/README_signal.md (noise-free
exactness on the 0.1 m grid, MAI bias of the plain matched filter, measured SNR, spread of p_x
against the analytic prediction, detection).

Case: the seed paper's setup (``scenes/aparicio2021.toml``): 4 LEDs, Kasami-255, BPSK at
12.5 kchip/s, 8 samples/chip (2040 samples per record), SNR 10 dB, 12-bit ADC, peak-lag rule with
MAI removal, on Table 1's nine poses. Timed: :func:`qadasim.signal.measure` on an already
rendered channel (signal generation, ADC, correlation, detection, ratios; rendering is once per
pose and excluded, as in a study).

Floors, measured in the same run: (A) the time to draw the Gaussian samples a time-domain chain
needs, 3 channels × 2040 samples per realization from NumPy's default generator (PCG64, float64,
one thread); (B) the time to draw what this chain actually draws, Re and Im of the pass-band DFT
bins only (3 × 2 × 510 float32, SFC64, one thread). The chain threads over (pose, block) items.
"""
from __future__ import annotations

import argparse
import os
import platform

import numpy as np

import qadasim as q
from qadasim.signal import measure
from timing import best

TABLE1 = [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (0.5, 0.5), (0.5, 1), (1, 0), (1, 0.5), (1, 1)]




def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--realizations", type=int, default=20000, help="total realizations per timing")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--accuracy", action="store_true", help="also print the accuracy numbers")
    a = ap.parse_args()
    sc = q.load_scene("aparicio2021")
    poses = [q.Pose(x, y, 0.0, 0.0, 0.0, np.radians(120)) for x, y in TABLE1]
    r = q.render(sc, poses)
    R = max(1, a.realizations // len(poses))
    total = R * len(poses)
    n_samples = sc.signal.code.length * sc.signal.samples_per_chip
    cpus = len(os.sched_getaffinity(0))
    print(f"machine: {platform.processor() or platform.machine()}, {cpus} CPUs, numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.2f} (other processes skew the timings)")
    print(f"case: {len(poses)} poses x {R} realizations = {total}, 4 LEDs, Kasami-255, "
          f"{n_samples} samples/record, SNR 10 dB\n")
    measure(r, sc, realizations=64)                     # warm-up: plan, FFT plans, thread pool

    rng = np.random.default_rng(0)
    t_floor = best(lambda: rng.standard_normal(total * 3 * n_samples), a.repeat)
    # the chain's own draws: Re and Im of the pass-band bins of 3 channels, float32, SFC64
    from qadasim.signal.chain import make_plan
    plan = make_plan(sc.signal, tuple(l.code for l in sc.leds))
    lo, hi = plan.noise_band_record
    n_drawn = 3 * 2 * (hi - lo + 1)
    g32 = np.random.Generator(np.random.SFC64(0))
    t_drawn = best(lambda: g32.standard_normal(total * n_drawn, dtype=np.float32), a.repeat)
    rows = []
    cases = [("default (ADC, MAI removal), threads=all", sc, {}),
             ("default, 1 thread", sc, {"workers": 1}),
             ("no ADC", sc.replace({"signal.adc.enabled": False}), {}),
             ("physical noise", sc, {"noise": "physical"}),
             ("plain matched filter (no MAI removal)", sc.replace({"signal.mai_cancellation": False}), {}),
             ("default again (load check)", sc, {})]
    for name, scene, kw in cases:
        t = best(lambda scene=scene, kw=kw: measure(r, scene, realizations=R, seed=1, **kw), a.repeat)
        rows.append((name, total / t, t / t_floor))
    print(f"floor A (time-domain chain's noise): {total * 3 * n_samples / t_floor / 1e6:.1f} M Gaussian/s -> "
          f"{total / t_floor:,.0f} realizations/s (3 x {n_samples} float64 per realization, PCG64, 1 thread)")
    print(f"floor B (what this chain draws):     {total * n_drawn / t_drawn / 1e6:.1f} M Gaussian/s -> "
          f"{total / t_drawn:,.0f} realizations/s ({n_drawn} float32 per realization, SFC64, 1 thread)\n")
    print(f"{'case':<44} {'realizations/s':>15} {'x floor A':>10} {'x floor B':>10}")
    for name, rate, ratio in rows:
        print(f"{name:<44} {rate:>15,.0f} {ratio:>10.2f} {ratio * t_floor / t_drawn:>10.2f}")
    if a.accuracy:
        accuracy(sc)


def accuracy(sc):
    from qadasim.signal import predict_ratio_std

    print("\naccuracy")
    g = np.round(np.arange(-1.0, 1.0001, 0.1), 10)
    grid = [q.Pose(x, y, 0.0, 0.0, 0.0, gam) for x in g for y in g for gam in np.radians([0, 120, 240])]
    r = q.render(sc, grid)
    px0, py0 = r.ratios()
    ok = r.status == 0
    print(f"grid: {len(grid)} poses (x, y in [-1, 1] step 0.1 m, gamma 0/120/240 deg), "
          f"{ok.sum()} LED measurements rendered ok")
    for name, scene, kw in [("decorrelator, no ADC, noise none", sc.replace({"signal.adc.enabled": False}), {"noise": "none"}),
                            ("decorrelator, no ADC, SNR 300 dB", sc.replace({"signal.adc.enabled": False}), {"snr_db": 300}),
                            ("decorrelator, 24-bit ADC, noise none", sc.replace({"signal.adc.bits": 24}), {"noise": "none"}),
                            ("decorrelator, 12-bit ADC (default), noise none", sc, {"noise": "none"}),
                            ("plain matched filter, no ADC, noise none",
                             sc.replace({"signal.adc.enabled": False, "signal.mai_cancellation": False}), {"noise": "none"})]:
        m = measure(r, scene, **kw)
        e = max(np.nanmax(np.abs(m.px[:, 0] - px0)[ok]), np.nanmax(np.abs(m.py[:, 0] - py0)[ok]))
        print(f"  max |p - rendered| {e:9.2e}  detected {m.detected[:, 0][ok].mean():6.1%}  "
              f"min PSR {np.nanmin(m.psr[:, 0][ok]):6.2f}   {name}")
    m = measure(r, sc, realizations=50, seed=1)
    okr = np.broadcast_to(ok[:, None], m.detected.shape)
    print(f"SNR 10 dB, 50 realizations on the grid: detection {m.detected[okr].mean():.4%}, "
          f"false alarms {m.false_alarm.sum()}, clipped {m.clipped.mean():.2%}, "
          f"measured SNR {m.snr_db_measured.mean():.3f} dB (pose means {m.snr_db_measured.mean(1).min():.3f} "
          f"… {m.snr_db_measured.mean(1).max():.3f})")
    sub = r.subset([i for i, p in enumerate(grid) if (p.x, p.y) in TABLE1 and p.gamma == 0])
    R = 4000
    m = measure(sub, sc, realizations=R, seed=2)
    sx, sy = predict_ratio_std(sub, sc)
    qx, qy = np.nanstd(m.px, 1) / sx, np.nanstd(m.py, 1) / sy
    print(f"std(p) / predicted at SNR 10 dB, Table 1 poses x 4 LEDs, {R} realizations: "
          f"p_x {qx.min():.3f} … {qx.max():.3f}, p_y {qy.min():.3f} … {qy.max():.3f} "
          f"(sampling error of a std ≈ {1 / np.sqrt(2 * R):.1%}); predicted σ(p_x) "
          f"{np.nanmin(sx):.4f} … {np.nanmax(sx):.4f}")


if __name__ == "__main__":
    main()
