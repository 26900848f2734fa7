"""``qadasim report`` on the quick study (plain script; target ≤ 3 s for the whole command).

    python benchmarks/bench_report.py [--dir results/quick] [--repeat 3]

Runs the bundled ``quick`` study into DIR if it has no results yet, then times, best of
``--repeat``: (a) ``write_report`` in this process, (b) the whole command ``python -m qadasim
report DIR`` (interpreter start and imports included), and as a baseline measured in the same run
(c) reading ``results.parquet`` into numpy columns, the floor of any report. Prints JSON with the
ratios to the baseline and the load average (the machines are shared).
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from timing import best



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default="results/quick")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    out = Path(a.dir)
    if not (out / "results.parquet").is_file():
        subprocess.run([sys.executable, "-m", "qadasim", "study", "quick", "--out", str(out), "--resume", "--quiet"],
                       check=True)
    from qadasim.report.study import load_columns, write_report

    t_read = best(lambda: load_columns(out), a.repeat)
    t_write = best(lambda: write_report(out), a.repeat)
    t_cli = best(lambda: subprocess.run([sys.executable, "-m", "qadasim", "report", str(out), "--quiet"], check=True,
                                        stdout=subprocess.DEVNULL), a.repeat)
    print(json.dumps({"load_avg": os.getloadavg()[0], "read_table_s": t_read, "write_report_s": t_write,
                      "cli_report_s": t_cli, "write_over_read": t_write / t_read, "target_cli_s": 3.0,
                      "meets_target": t_cli <= 3.0}, indent=2))


if __name__ == "__main__":
    main()
