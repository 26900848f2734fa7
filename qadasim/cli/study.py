"""Study commands: ``study`` (run or resume a campaign) and ``report`` (its figures and pages)."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import (CLIError, add_subcommand, check_out_dir, check_out_file, finite_float, length, progress_default,
                     writing)

__all__ = ["add_commands"]


def cmd_study(args):
    from ..study import load_study, run_study

    st, scene, text, path = load_study(args.study)      # validates study and scene before any work
    if args.workers < 1:
        raise CLIError(f"--workers: must be ≥ 1, got {args.workers}")
    check_out_dir(args.out)
    try:
        res = run_study(st, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                        study_text=text, base_dir=path.resolve().parent, progress=progress_default(args))
    except KeyboardInterrupt:
        print(f"qadasim study: interrupted; finished chunks are kept in {args.out}; "
              "continue with --resume", file=sys.stderr)
        raise SystemExit(130)
    print(res)
    if args.report:
        from ..report.study import write_report

        for f in write_report(Path(args.out)):
            print(f)


def cmd_report(args):
    import numpy as np

    from ..report.study import write_report
    from ..study.store import check_results

    have = check_results(Path(args.dir))                # a readable qadasim table, before any work
    if args.gamma_deg is not None and not np.any(np.isclose(have["gamma_deg"], args.gamma_deg)):
        g = have["gamma_deg"]
        listed = ", ".join(f"{v:g}" for v in g[:12]) + (" …" if len(g) > 12 else "")
        raise CLIError(f"--gamma-deg: the study has no poses at γ = {args.gamma_deg:g}° (it has {listed})")
    for f in write_report(Path(args.dir), gamma_map=args.gamma_deg, requirement_m=args.requirement,
                          paper={"auto": None, "on": True, "off": False}[args.paper]):
        print(f)


def cmd_export(args):
    from ..report.export import STUDY_FORMATS, write_study
    from ..study.store import check_results

    out = Path(args.out)
    if args.format and out.suffix.lower() not in STUDY_FORMATS:
        out = out.with_name(out.name + f".{args.format}")
    check_out_file(str(out))
    if not args.format and out.suffix.lower() not in STUDY_FORMATS:
        raise CLIError(f"--out: unknown format {out.suffix!r}; use {', '.join(STUDY_FORMATS)} or --format")
    check_results(Path(args.dir))
    with writing(out):
        print(write_study(Path(args.dir), out, args.format))


def add_commands(sub) -> None:
    """Register ``study``, ``report`` and ``export``."""
    p = add_subcommand(sub, "study", ["qadasim study quick --out results/quick --report",
                        "qadasim study paper-fig3-6 --out runs/f36 --workers 2 --resume"])
    p.add_argument("study", help="study TOML, or a bundled name (scenes/studies: quick, paper-fig3-6, …)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (chunks, results.parquet)")
    p.add_argument("--workers", type=int, default=1, help="1: in process; N: Dask LocalCluster of N processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--resume", action="store_true", help="continue an interrupted study in DIR")
    p.add_argument("--report", action="store_true", help="write the report when done")
    p.set_defaults(func=cmd_study)

    p = add_subcommand(sub, "report", ["qadasim report results/quick"])
    p.add_argument("dir", metavar="DIR", help="a study output folder with results.parquet")
    p.add_argument("--gamma-deg", type=finite_float, help="orientation for the heatmaps [deg] (default: every γ)")
    p.add_argument("--requirement", type=length, metavar="LENGTH",
                   help="coverage requirement on the position error, e.g. 10cm, 0.05m, 30mm [m]: the page maps where "
                        "90 %% of realizations meet it (default: the study's requirement_m, else none)")
    p.add_argument("--paper", choices=("auto", "on", "off"), default="auto",
                   help="compare with the seed paper's figures: auto (for its scenes only, the default), on, off")
    p.set_defaults(func=cmd_report)

    p = add_subcommand(sub, "export", ["qadasim export results/quick --out quick.h5",
                                       "qadasim export results/quick --out quick --format mat"])
    p.add_argument("dir", metavar="DIR", help="a study output folder with results.parquet")
    p.add_argument("--out", required=True, metavar="FILE", help="the file: .h5/.hdf5 (HDF5), .mat (MATLAB) or .csv")
    p.add_argument("--format", choices=("h5", "hdf5", "mat", "csv"),
                   help="the format, where --out's suffix does not say it (default: from the suffix)")
    p.set_defaults(func=cmd_export)
