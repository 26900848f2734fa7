"""Table 2 against the receiver as built: the experiment twin's free-space and prototype-geometry
cases (``qadasim.analysis.twin``) under each electronics hypothesis (issue 20, Deliver 8).

    python scripts/twin_electronics.py [--realizations 50] [--out twin_electronics.json]

The hypotheses are fixed here, before any run, at their stated (not fitted) values: the ideal
receiver; the prototype profile (``aparicio2021``: rails, 1 % gains, TIA poles, ENOB 10, ±50 ppm
clocks, 0.5 µs jitter); the prototype with DC restoration; without synchronisation (random code
phases) with the paper's whole-sample receiver; with 10 % flicker at 100 Hz reaching the correlator
(no rejection). Each runs the twin without the room cases (3 points × γ ∈ {0, 120, 210, 300}° ×
the realizations, IPPE, 3σ rule, 1 W/m² ambient, physical noise), calibrated as the paper did.
Prints Table 2's 'Total' row (mean |error| and the within-group std) for each hypothesis.
"""
from __future__ import annotations

import argparse
import json
import time

from qadasim.analysis.twin import TwinOptions, run_twin
from qadasim.config import load_scene

PAPER = {"mean": (4.33, 3.51, 28.90, 5.36, 8.53, 6.87), "std": (1.84, 1.17, 19.80, 3.1, 4.2, 0.63)}
HYPOTHESES = [
    ("ideal receiver", {}),
    ("prototype profile", {"profile": "aparicio2021"}),
    ("prototype, DC restoration", {"profile": "aparicio2021", "front_end": {"coupling": "ac"}}),
    # the prototype taken apart: its DC-coupled rails and converter alone, its part tolerances alone
    ("prototype's rails and ENOB only", {"front_end": {"rail_v": 1.55, "offset_v": 2e-3}, "converter": {"enob": 10.0}}),
    ("prototype's tolerances only", {"front_end": {"tia_pole_hz": 1e5},
                                     "tolerances": {"quadrant_gain": 0.01, "tia_pole": 0.05, "difference_gain": 0.005}}),
    ("prototype, no synchronisation", {"profile": "aparicio2021", "timing": {"offsets": "random"}}),
    ("prototype, 10 % flicker unrejected", {"profile": "aparicio2021", "receiver": {"reject": "none"},
                                            "interference": {"flicker_depth": 0.1, "flicker_hz": 100.0}}),
]
Q = ("x", "y", "z", "alpha", "beta", "gamma")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realizations", type=int, default=50)
    ap.add_argument("--out", default=None)
    ap.add_argument("--only", nargs="+", metavar="N", type=int, help="run only these hypotheses (0-based indices)")
    ap.add_argument("--units", nargs="+", metavar="U", type=int,
                    help="run the tolerances-only hypothesis for these receivers of the lot (tolerances.unit)")
    a = ap.parse_args()
    base = load_scene("aparicio2021-experiment-room")
    opts = TwinOptions(reflectances=(), geometry_in_room=False, realizations=a.realizations)
    out = []
    print("| hypothesis | case | x | y | z | α | β | γ | std x, y, z [cm] |\n|---|---|---|---|---|---|---|---|---|")
    print("| **paper** | Table 2 | " + " | ".join(f"{v:.2f}" for v in PAPER["mean"]) + " | "
          + ", ".join(f"{v:.2f}" for v in PAPER["std"][:3]) + " |")
    todo = list(enumerate(HYPOTHESES))
    if a.units:
        name, hw = next(h for h in HYPOTHESES if h[0] == "prototype's tolerances only")
        todo = [(i, (f"{name}, unit {u}", hw | {"tolerances": hw["tolerances"] | {"unit": u}})) for i, u in enumerate(a.units)]
    for i, (name, hw) in todo:
        if a.only is not None and i not in a.only and not a.units:
            continue
        sc = base.replace("signal.hardware", hw) if hw else base
        t = time.perf_counter()
        res = run_twin(sc, opts)
        for case in res.cases:
            if case.case.startswith("LED"):
                continue
            tot = case.table2["A"].table.total
            mean = [getattr(tot, q).mean for q in Q]
            std = [getattr(tot, q).std for q in Q]
            f = lambda v: "–" if v is None else f"{v:.2f}"                       # noqa: E731
            print(f"| {name} | {case.case} | " + " | ".join(f(v) for v in mean) + " | "
                  + ", ".join(f(v) for v in std[:3]) + " |", flush=True)
            out.append(dict(hypothesis=name, hardware=hw, case=case.case, mean=mean, std=std,
                            ok_rate=case.table2["A"].ok_rate, gain_v_per_a=case.front_end.gain_v_per_a))
        print(f"<!-- {name}: {time.perf_counter() - t:.0f} s -->", flush=True)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(dict(paper=PAPER, realizations=a.realizations, rows=out), fh, indent=1)


if __name__ == "__main__":
    main()
