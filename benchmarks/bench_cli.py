"""How quickly the command line answers (plain script; targets: ``--help`` ≤ 0.3 s, ``scene`` ≤ 0.6 s,
``report`` on the quick study ≤ 1.5 s, on 2 cores).

    python benchmarks/bench_cli.py [--dir results/quick] [--repeat 5]

Times, best of ``--repeat``, whole processes (interpreter start and imports included): ``qadasim
--help``, ``qadasim scene aparicio2021``, ``qadasim report DIR`` (the bundled ``quick`` study, run
into DIR first if it has no results), ``qadasim render … --help``; and as baselines measured in the
same run, ``python -c pass`` and ``python -c "import numpy"``. Prints JSON with each time, its ratio to
the numpy baseline (the machines are shared: compare ratios across runs), and the load average.
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from timing import best

TARGETS = {"help": 0.3, "scene": 0.6, "report": 1.5}


def _run(args: list[str]) -> None:
    subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="results/quick")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    out = Path(a.dir)
    if not (out / "results.parquet").is_file():
        _run(["-m", "qadasim", "study", "quick", "--out", str(out), "--resume", "--quiet"])
    cases = {"python": ["-c", "pass"], "numpy": ["-c", "import numpy"],
             "help": ["-m", "qadasim", "--help"], "scene": ["-m", "qadasim", "scene", "aparicio2021"],
             "report": ["-m", "qadasim", "report", str(out), "--quiet"],
             "render_help": ["-m", "qadasim", "render", "--help"]}
    t = {k: best(lambda v=v: _run(v), a.repeat) for k, v in cases.items()}
    res = {"load_avg": os.getloadavg()[0], "seconds": t,
           "over_numpy_import": {k: v / t["numpy"] for k, v in t.items()},
           "targets_s": TARGETS, "meets": {k: t[k] <= v for k, v in TARGETS.items()}}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
