"""The ``qadasim`` command line.

Positions are in m and angles in degrees on the command line; JSON output is SI except where a key
says ``_deg``. Every subcommand validates its inputs before doing any work. An expected failure
(:class:`~qadasim.errors.InputError`, :class:`~qadasim.errors.BackendError`) ends with one line
``qadasim <cmd>: error: …`` and exit code 2; only a bug shows a traceback. Ctrl-C ends any command
with one line ``qadasim <cmd>: interrupted`` and exit code 130, no result printed.

A command's module is imported only when that command runs (``qadasim --help`` imports none), and
a handler imports what it computes with when it runs: each handler parses its arguments, calls one
library function and prints.

============  ======================================================================
module        commands
============  ======================================================================
scene         scene
render        render, channel
estimate      solve, locate, estimate, calibrate
decode        decode (acquisition files: docs/recording.md)
study         study, report, export
analysis      validate, design
probes        probes build, probes info
reproduce     reproduce (a paper's simulated figures), twin (its experiment)
tools         doctor, preview
common        shared readers, flags (generated from the options models), checks
============  ======================================================================
"""
from __future__ import annotations

import argparse
import re
import sys
import time
import warnings
from importlib import import_module

from ..errors import BackendError, InputError, QadasimWarning, one_line
from ..version import __version__

__all__ = ["main", "build_parser", "COMMANDS", "EXIT_USAGE", "EXIT_INTERRUPTED"]

EXIT_USAGE = 2
#: Ctrl-C: 128 + SIGINT, as a shell reports a command killed by it
EXIT_INTERRUPTED = 130

#: every command: its module and its one-line help (the module's parser uses the same line)
COMMANDS: dict[str, tuple[str, str]] = {
    "scene": ("scene", "validate a scene and print it (resolved, SI)"),
    "render": ("render", "optical power per LED and quadrant for poses"),
    "channel": ("render", "VLC channel over the scene's floor grid: DC gains by order, delays, a map"),
    "solve": ("estimate", "PnP on image points from a CSV (pose_id,led,x_r,y_r)"),
    "locate": ("estimate", "noise-free end to end: render → ratios → image points → PnP"),
    "estimate": ("estimate", "end to end with the CDMA signal chain and noise realizations"),
    "calibrate": ("estimate", "fit eq. (3)'s λ, δ, x_c, y_c from known poses and ratios"),
    "decode": ("decode", "recorded ADC samples (an acquisition file) → ratios, image points, pose"),
    "study": ("study", "run a study file (grids × orientations × noise × algorithms)"),
    "report": ("study", "figures, tables and an HTML page for a finished study"),
    "export": ("study", "a finished study's table as HDF5, MATLAB or CSV, with units"),
    "validate": ("analysis", "validate the QADA/pinhole approximation (laws, (a)–(e), effects)"),
    "design": ("analysis", "aperture design charts (FoV, linear range, sensitivity, CRLB, MC)"),
    "probes": ("probes", "light probes: the reflected light of a room, built once per room"),
    "reproduce": ("reproduce", "a paper's simulated figures in one command, its numbers beside ours"),
    "twin": ("reproduce", "the paper's experiment (Table 2) simulated under the hypotheses for its errors"),
    "doctor": ("tools", "check Mitsuba/Dr.Jit/LLVM and run a tiny self-test"),
    "preview": ("tools", "labelled room render and diode map (direct and reflected light), one pair of PNGs "
                         "per pose"),
}

#: commands that report their elapsed time on stderr when done (unless --quiet)
TIMED = ("probes", "render", "locate", "estimate", "decode", "study", "report", "validate", "design", "preview", "calibrate",
         "channel")


#: what argparse takes for a negative number rather than an option: argparse's own pattern (-3,
#: -0.5) misses the exponent form (-1e-3, -1E6) and -inf / -nan, so ``--pose 0.3 0.2 -1e-3 …`` or
#: ``--snr-db -1e6`` failed with "expected one argument"; -inf and -nan then reach the argument's
#: type, which names the flag and says the value is not finite. (No qadasim option looks like a
#: negative number, so nothing is lost.)
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``qadasim <cmd>: error: …`` and exit code 2 (no usage dump;
    ``--help`` still shows it), and negative numbers in any float syntax read as values
    (:data:`NEGATIVE_NUMBER`). Every subcommand's parser is a ``_Parser`` (argparse makes a
    subparser of its parent's class)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _wanted(argv: list[str]) -> str | None:
    """The command named on the command line (the first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser: every command's full parser when ``argv`` is None, else only the named command's
    (the others are listed with their help line, their modules not imported)."""
    ap = _Parser(prog="qadasim", description="Physics-based simulator of infrared indoor "
                                 "positioning with a QADA receiver.")
    ap.add_argument("--version", action="version", version=f"qadasim {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    modules = {m for m, _ in COMMANDS.values()}
    if argv is not None:
        want = _wanted(argv)
        modules = {COMMANDS[want][0]} if want in COMMANDS else set()
    built: set[str] = set()
    for name, (m, line) in COMMANDS.items():       # the table's order (a module's commands are adjacent)
        if m not in modules:
            sub.add_parser(name, help=line, add_help=False)
        elif m not in built:
            import_module(f".{m}", __name__).add_commands(sub)
            built.add(m)
    return ap


def _interrupted(cmd: str | None) -> int:
    """Ctrl-C: one line ``qadasim <cmd>: interrupted`` on stderr (after clearing a progress bar's
    line on a terminal), no traceback, exit code 130 and nothing more on stdout."""
    clear = "\r\x1b[K" if sys.stderr.isatty() else ""
    print(f"{clear}qadasim{' ' + cmd if cmd else ''}: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def main(argv=None) -> int:
    """Run one command; Ctrl-C anywhere (parsing, imports, the work, the printing) ends with
    :func:`_interrupted` (``study`` says first which chunks are kept and exits 130 itself)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _main(argv)
    except KeyboardInterrupt:
        return _interrupted(_wanted(argv) if _wanted(argv) in COMMANDS else None)


def _main(argv: list[str]) -> int:
    ap = build_parser(argv)
    args, extra = ap.parse_known_args(argv)
    if extra:   # named by the subcommand, not by the top-level parser
        ap.exit(EXIT_USAGE, f"qadasim {args.cmd}: error: unrecognized arguments: {' '.join(extra)} "
                            f"(see qadasim {args.cmd} --help)\n")
    show = warnings.showwarning

    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, QadasimWarning):
            print(f"qadasim {args.cmd}: warning: {one_line(message)}", file=sys.stderr)
        else:
            show(message, category, filename, lineno, file, line)
    warnings.showwarning = one_line_warning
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
    finally:
        warnings.showwarning = show
    return 0


if __name__ == "__main__":
    sys.exit(main())
