"""Electronics error budget at the paper's setup: each effect of the receiver as built alone, the
prototype profile combined, and with the remedies (issue 20, Deliver 8; the same table as
``qadasim validate``'s "Electronics error budget" section, :mod:`qadasim.analysis.validate.electronics`).

    python scripts/electronics_budget.py [SCENE] [--poses 24] [--realizations 8] [--snr-db X] [--seed 1] [--out budget.json]

Prints a Markdown table (median ± s.e., 90th percentile of the 3-D position error, IPPE; the
fraction of fits ok; the seconds per pose of each row).
"""
from __future__ import annotations

import argparse
import json
import time

from qadasim.analysis.validate.electronics import BUDGET_ROWS, electronics_budget
from qadasim.config import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="aparicio2021")
    ap.add_argument("--poses", type=int, default=24)
    ap.add_argument("--realizations", type=int, default=8)
    ap.add_argument("--snr-db", type=float, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    sc = load_scene(a.scene)
    print("| effect | median [cm] | p90 [cm] | × ideal | ok | s/pose |\n|---|---|---|---|---|---|")
    rows = []
    for row in BUDGET_ROWS:
        t = time.perf_counter()
        b = electronics_budget(sc, a.poses, a.realizations, a.seed, a.snr_db, rows=(row,))
        dt = (time.perf_counter() - t) / a.poses
        w = b.rows[0]
        rows.append(w.to_json() | {"s_per_pose": dt})
        ref = rows[0]["median_m"]
        print(f"| {'↳ ' if w.remedy else ''}{w.effect} | {100 * w.median_m:.2f} ± {100 * w.median_stderr_m:.2f} | "
              f"{100 * w.p90_m:.2f} | {w.median_m / ref:.2f} | {w.ok:.2f} | {dt:.2f} |", flush=True)
    if a.out:
        head = {k: v for k, v in b.to_json().items() if k != "rows"}
        with open(a.out, "w") as f:
            json.dump(head | {"scene": sc.name, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
