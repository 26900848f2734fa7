"""The ``qadasim`` command line.

Positions are in m and angles in degrees on the command line; JSON output is SI except where a key
says ``_deg``. Every subcommand validates its inputs before doing any work. An expected failure
(:class:`~qadasim.errors.InputError`, :class:`~qadasim.errors.BackendError`) ends with one line
``qadasim <cmd>: error: …`` and exit code 2; only a bug shows a traceback.

============  ======================================================================
module        commands
============  ======================================================================
scene         scene, render, solve, locate, estimate, calibrate
study         study, report
analysis      validate, design
probes        probes build, probes info
reproduce     reproduce (a paper's simulated figures)
tools         doctor, preview
common        shared readers, flags (generated from the options models), checks
============  ======================================================================
"""
from __future__ import annotations

import argparse
import sys
import time

from ..config import one_line
from ..errors import BackendError, InputError
from ..version import __version__
from . import analysis, probes, reproduce, scene, study, tools
from .common import EXIT_USAGE, CLIError

__all__ = ["main", "build_parser", "CLIError"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``qadasim <cmd>: error: …`` and exit code 2 (no usage dump;
    ``--help`` still shows it)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="qadasim", description="Physics-based simulator of infrared indoor "
                                 "positioning with a QADA receiver.")
    ap.add_argument("--version", action="version", version=f"qadasim {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for group in (scene, study, analysis, probes, reproduce, tools):
        group.add_commands(sub)
    return ap


#: commands that report their elapsed time on stderr when done (unless --quiet)
TIMED = ("probes", "render", "locate", "estimate", "study", "report", "validate", "design", "preview", "calibrate", "channel")


def main(argv=None) -> int:
    ap = build_parser()
    args, extra = ap.parse_known_args(argv)
    if extra:   # named by the subcommand, not by the top-level parser
        ap.exit(EXIT_USAGE, f"qadasim {args.cmd}: error: unrecognized arguments: {' '.join(extra)} "
                            f"(see qadasim {args.cmd} --help)\n")
    t0 = time.perf_counter()
    try:
        args.func(args)
        if args.cmd in TIMED and not getattr(args, "quiet", False):
            print(f"qadasim {args.cmd}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    except (InputError, BackendError) as e:
        print(f"qadasim {args.cmd}: error: {one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
