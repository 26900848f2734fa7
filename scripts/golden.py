"""Regression snapshots: the outputs a refactor must leave unchanged, written and compared.

    python scripts/golden.py snapshot DIR [--tree PATH] [--studies quick,paper-fig3-6,…|all|none]
    python scripts/golden.py compare OLD NEW

``snapshot`` runs a fixed set of commands (render, locate, estimate, calibrate, solve,
validate --quick, design --quick, bundled studies) with the qadasim found in ``--tree`` (default:
this checkout; another worktree is put first on PYTHONPATH) and keeps what each writes. Each run
gets its own light-probe cache, so probes are built, not reused. ``compare`` prints every
difference: JSON by key (timings and paths ignored), NumPy archives array by array (bitwise), and
Parquet tables row for row (``pyarrow.Table.equals``, schema metadata excluded: it holds the
run's provenance).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

#: keys whose values differ from run to run (timings, provenance, output paths)
VOLATILE = ("time_s", "elapsed_s", "elapsed_s_last_run", "build_time_s", "file", "out", "path", "qadasim_version",
            "version", "generated", "created")

ROUND_TOML = """\
name = "round-office"
description = "golden: a 2 mm round hole, physical noise, 1 W/m2 ambient (the ambient-area fix shows here)"
[[leds]]
id = "L1"
position_m = [0.6, 0.6, 3.4]
code = 0
[[leds]]
id = "L2"
position_m = [-0.6, 0.6, 3.4]
code = 1
[[leds]]
id = "L3"
position_m = [-0.6, -0.6, 3.4]
code = 2
[[leds]]
id = "L4"
position_m = [0.6, -0.6, 3.4]
code = 3
[receiver]
type = "qada"
[receiver.aperture]
shape = "round"
diameter_mm = 2.0
height_mm = 2.55
[calibration]
side_mm = 2.0
height_mm = 2.55
[signal.noise]
mode = "physical"
ambient_w_m2 = 1.0
"""

POSES = [["--pose", "0.3", "0.2", "0", "0", "0", "10"], ["--pose", "-0.5", "0.4", "0", "2", "-3", "200"]]
P = [a for p in POSES for a in p]

#: (name, argv, output file written by the command or None for stdout JSON)
COMMANDS: list[tuple[str, list[str], str | None]] = [
    ("render_analytic", ["render", "aparicio2021", "--poses", "scenes/table1.csv", "--json"], None),
    ("render_round", ["render", "{round}", *P, "--json"], None),
    ("render_raytrace_free", ["render", "aparicio2021", *P, "--engine", "raytrace", "--samples", "4096", "--json"],
     None),
    ("render_raytrace_room", ["render", "aparicio2021-room", *P, "--engine", "raytrace", "--samples", "4096",
                              "--paths", "128", "--photons", "2048", "--cir", "--json"], None),
    ("render_raytrace_room_path", ["render", "aparicio2021-room", *P, "--engine", "raytrace", "--samples", "2048",
                                   "--paths", "64", "--multipath", "path", "--bounces", "2", "--json"], None),
    ("render_photodiode", ["render", "photodiode-room", *P, "--engine", "raytrace", "--paths", "128", "--json"], None),
    ("render_hybrid", ["render", "aparicio2021-room", *P, "--engine", "hybrid", "--directions", "32",
                       "--degree", "8", "--replicas", "2", "--json"], None),
    ("render_npz", ["render", "aparicio2021-room", *P, "--engine", "raytrace", "--samples", "2048", "--paths", "64",
                    "--out", "{dir}/render.npz"], "render.npz"),
    ("locate_ippe", ["locate", "aparicio2021", "--poses", "scenes/table1.csv", "--json"], None),
    ("locate_lm_exact", ["locate", "aparicio2021", "--poses", "scenes/table1.csv", "--algorithm", "lm",
                         "--inverse", "exact", "--json"], None),
    ("locate_round", ["locate", "{round}", *P, "--algorithm", "lm", "--inverse", "exact", "--json"], None),
    ("locate_roomaware", ["locate", "aparicio2021-room", *P, "--engine", "hybrid", "--directions", "32",
                          "--degree", "8", "--replicas", "2", "--room-model", "aparicio2021-room", "--json"], None),
    ("estimate_snr", ["estimate", "aparicio2021", "--poses", "scenes/table1.csv", "--snr-db", "10",
                      "--realizations", "10", "--json"], None),
    ("estimate_epnp", ["estimate", "aparicio2021", *P, "--algorithm", "epnp", "--realizations", "10", "--json"], None),
    ("estimate_rpnp", ["estimate", "aparicio2021", *P, "--algorithm", "rpnp", "--realizations", "10", "--json"], None),
    ("estimate_sqpnp", ["estimate", "aparicio2021", *P, "--algorithm", "sqpnp", "--realizations", "10", "--json"],
     None),
    ("estimate_physical", ["estimate", "aparicio2021-experiment-room", *P, "--engine", "analytic", "--realizations", "10",
                           "--json"], None),
    ("estimate_round_physical", ["estimate", "{round}", *P, "--algorithm", "lm", "--inverse", "exact",
                                 "--realizations", "10", "--json"], None),
    ("estimate_paper_ref", ["estimate", "aparicio2021", *P, "--snr-reference", "paper", "--ratio-rule", "paper-max",
                            "--realizations", "10", "--json"], None),
    ("estimate_raytrace_room", ["estimate", "aparicio2021-room", *P, "--engine", "raytrace", "--samples", "4096",
                                "--paths", "128", "--realizations", "5", "--json"], None),
    ("calibrate", ["calibrate", "aparicio2021-experiment", "--simulate", "200", "--snr-db", "20", "--json"], None),
    ("validate_quick", ["validate", "aparicio2021", "--quick", "--out", "{dir}/validate"], "validate/summary.json"),
    ("design_quick", ["design", "aparicio2021", "--quick", "--vary", "aperture.side=2..4mm",
                      "--vary", "aperture.height=1.5..3.5mm", "--steps", "3", "--out", "{dir}/design"],
     "design/design.json"),
    ("design_round", ["design", "aparicio2021", "--quick", "--vary", "aperture.diameter=2..3mm", "--steps", "3",
                      "--inverse", "exact", "--no-tolerance", "--out", "{dir}/design_round"],
     "design_round/design.json"),
]

STUDIES = ["quick", "paper-fig3-6", "paper-fig3-6-snr", "paper-fig7-9", "paper-fig10", "paper-fig3-6-room",
           "paper-fig7-9-room", "paper-fig10-room", "aparicio2021-table2"]


def snapshot(out: Path, tree: Path, studies: list[str], only: list[str] | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree), QADASIM_PROBES_DIR=str(out / "probes"),
               PYTHONHASHSEED="0", QADASIM_THREADS=os.environ.get("QADASIM_THREADS", "2"))
    (out / "round.toml").write_text(ROUND_TOML)
    log = out / "log.txt"
    for name, argv, written in COMMANDS:
        if only and name not in only:
            continue
        argv = [a.format(dir=out, round=out / "round.toml") for a in argv]
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "qadasim", *argv, "--quiet"], cwd=tree, env=env,
                           capture_output=True, text=True)
        dt = time.perf_counter() - t0
        with log.open("a") as fh:
            fh.write(f"{name}: rc {r.returncode} in {dt:.1f} s\n{r.stderr[-2000:]}\n")
        if written is None:
            (out / f"{name}.json").write_text(r.stdout if r.returncode == 0 else json.dumps({"rc": r.returncode,
                                                                                            "stderr": r.stderr[-400:]}))
        print(f"{name}: rc {r.returncode} ({dt:.1f} s)", flush=True)
    for st in studies:
        t0 = time.perf_counter()
        d = out / "studies" / st
        r = subprocess.run([sys.executable, "-m", "qadasim", "study", st, "--out", str(d), "--workers", "1",
                            "--quiet"], cwd=tree, env=env, capture_output=True, text=True)
        with log.open("a") as fh:
            fh.write(f"study {st}: rc {r.returncode} in {time.perf_counter() - t0:.1f} s\n{r.stderr[-2000:]}\n")
        print(f"study {st}: rc {r.returncode} ({time.perf_counter() - t0:.1f} s)", flush=True)


def _diff(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k in VOLATILE:
                continue
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'new' if k in b else 'old'}")
                continue
            out += _diff(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} → {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} → {b!r}"]


def _same_column(a, b) -> bool:
    """Bit for bit, NaN equal to NaN (pyarrow's equals counts NaN unequal)."""
    import numpy as np

    x, y = a.to_numpy(zero_copy_only=False), b.to_numpy(zero_copy_only=False)
    if x.dtype.kind == "f" and y.dtype.kind == "f":
        return x.dtype == y.dtype and np.array_equal(x.view(np.uint8), y.view(np.uint8))
    return x.dtype == y.dtype and np.array_equal(x, y)


def _table_diff(ta, tb) -> list[str]:
    """The differences of two tables (schema metadata ignored: it holds the run's provenance); the
    columns only the new one has are listed apart (a table may grow columns)."""
    if ta.num_rows != tb.num_rows:
        return [f"{ta.num_rows} vs {tb.num_rows} rows"]
    out = [f"column {c}: only in old" for c in ta.column_names if c not in tb.column_names]
    out += [f"column {c}: differs" for c in ta.column_names if c in tb.column_names and not _same_column(ta[c], tb[c])]
    out += [f"column {c}: only in new (added)" for c in tb.column_names if c not in ta.column_names]
    return out


def compare(old: Path, new: Path) -> int:
    import numpy as np

    bad = 0
    for f in sorted(old.rglob("*")):
        rel = f.relative_to(old)
        g = new / rel
        if f.is_dir() or rel.parts[0] in ("probes",) or "chunks" in rel.parts or f.suffix not in (
                ".json", ".npz", ".parquet"):
            continue
        if not g.exists():
            print(f"{rel}: missing in {new}")
            bad += 1
            continue
        if f.suffix == ".json":
            try:
                a, b = json.loads(f.read_text()), json.loads(g.read_text())
            except json.JSONDecodeError as e:
                print(f"{rel}: not JSON ({e})")
                bad += 1
                continue
            d = _diff(a, b)
        elif f.suffix == ".npz":
            a, b = np.load(f, allow_pickle=False), np.load(g, allow_pickle=False)
            d = [f"{k}: only in one" for k in set(a.files) ^ set(b.files)]
            d += [f"{k}: differs" for k in set(a.files) & set(b.files)
                  if not (a[k].shape == b[k].shape and a[k].dtype == b[k].dtype
                          and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc"))]
        else:
            import pyarrow.parquet as pq

            ta, tb = pq.read_table(f), pq.read_table(g)
            d = _table_diff(ta, tb)
        if d:
            bad += 1
            print(f"{rel}: {len(d)} difference(s)")
            for line in d[:12]:
                print(textwrap.indent(line, "    "))
        else:
            print(f"{rel}: identical")
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("snapshot")
    s.add_argument("out", type=Path)
    s.add_argument("--tree", type=Path, default=HERE)
    s.add_argument("--studies", default="quick", help="comma list, 'all' or 'none' (default quick)")
    s.add_argument("--only", default="", help="comma list of command names (default all)")
    c = sub.add_parser("compare")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    a = ap.parse_args()
    if a.cmd == "snapshot":
        st = STUDIES if a.studies == "all" else [] if a.studies == "none" else a.studies.split(",")
        snapshot(a.out.resolve(), a.tree.resolve(), st, [x for x in a.only.split(",") if x] or None)
        return 0
    return compare(a.old, a.new)


if __name__ == "__main__":
    sys.exit(main())
