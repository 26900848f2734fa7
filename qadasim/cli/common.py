"""What every command shares: the error type, CSV readers, pose arguments, engine flags generated
from the options model, JSON output, output-path checks (before any work starts) and the guard of
every write (:func:`writing`: a failed write is one line naming the flag)."""
from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import sys
import tempfile
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, OptionsError
from . import COMMANDS, EXIT_USAGE

if typing.TYPE_CHECKING:
    from ..config.options import EngineOptions

__all__ = ["CLIError", "EXIT_USAGE", "read_csv", "read_poses_csv", "MAX_CSV_BYTES", "poses_from_args", "dump", "plain",
           "check_out_file", "check_out_dir", "writing", "PLOT_SUFFIXES", "finite_float", "length", "add_pose_args",
           "add_engine_args", "engine_flags",
           "engine_from_args", "engine_flags_given", "light_line", "options_from_flags", "flag_models", "flag_fields", "solver_choices",
           "progress_default", "add_subcommand", "Progress", "stage_log",
           "add_front_end_args", "front_end_from_args", "front_end_text"]



class CLIError(InputError):
    """A bad argument or input file (the message names it and the reason)."""


# --------------------------------------------------------------------------- CSV inputs
#: largest CSV input read [bytes] (a larger file is refused before it is parsed)
MAX_CSV_BYTES = 256 * 2**20


def read_csv(path: str, flag: str, need: list[str], numeric: list[str]) -> list[tuple[int, dict[str, Any]]]:
    """Rows of a CSV input as ``(line number, {column: value})``, checked: a UTF-8 text file (a
    BOM is allowed), a header with the ``need`` columns, every row as long as the header, and the
    ``numeric`` columns finite numbers (converted to float). Blank lines are skipped; a file
    without data rows is an error. Every error names ``flag``, the file and the line."""
    p = Path(path)
    if not p.is_file():
        raise CLIError(f"{flag}: file {path!r} not found")
    if p.stat().st_size > MAX_CSV_BYTES:
        raise CLIError(f"{flag} {path}: {p.stat().st_size / 2**20:.0f} MiB is larger than the "
                       f"{MAX_CSV_BYTES // 2**20} MiB a CSV input may have")
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise CLIError(f"{flag} {path}: line {line}: not UTF-8 text (byte 0x{raw[e.start]:02x}); "
                       "save the file as UTF-8") from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise CLIError(f"{flag} {path}: line {line}: a NUL byte: not a text CSV file")
    rd = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next((r for r in rd if r), None)
        if header is None:
            raise CLIError(f"{flag} {path}: empty file; need the columns {','.join(need)}")
        header = [h.strip() for h in header]
        missing = [c for c in need if c not in header]
        if missing:
            raise CLIError(f"{flag} {path}: missing column(s) {missing}; need {','.join(need)}")
        dup = sorted({h for h in header if header.count(h) > 1})
        if dup:
            raise CLIError(f"{flag} {path}: column(s) {dup} given twice")
        rows = []
        for r in rd:
            if not r or all(not c.strip() for c in r):
                continue
            n = rd.line_num
            if len(r) != len(header):
                raise CLIError(f"{flag} {path}: line {n}: {len(r)} fields, the header has {len(header)}")
            row: dict[str, Any] = {h: c.strip() for h, c in zip(header, r)}
            for c in numeric:
                try:
                    v = float(row[c])
                except ValueError:
                    raise CLIError(f"{flag} {path}: line {n}: {c} = {row[c]!r} is not a number") from None
                if not math.isfinite(v):
                    raise CLIError(f"{flag} {path}: line {n}: {c} = {row[c]!r} is not a finite number")
                row[c] = v
            rows.append((n, row))
    except csv.Error as e:
        raise CLIError(f"{flag} {path}: line {rd.line_num}: not valid CSV ({e})") from None
    if not rows:
        raise CLIError(f"{flag} {path}: no data rows (only a header)")
    return rows


def read_poses_csv(path: str, flag: str = "--poses") -> np.ndarray:
    """(N, 6) poses [m, rad] from a CSV with columns x,y,z,alpha_deg,beta_deg,gamma_deg."""
    need = ["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"]
    rows = read_csv(path, flag, need, need)
    a = np.array([[r[c] for c in need] for _, r in rows], float)
    a[:, 3:] = np.deg2rad(a[:, 3:])
    return a


def poses_from_args(args) -> np.ndarray:
    """(N, 6) poses [m, rad] from ``--pose`` (repeatable) and/or ``--poses FILE.csv``."""
    parts = []
    if getattr(args, "pose", None):
        for p in args.pose:
            v = np.array(p, float)
            if not np.all(np.isfinite(v)):
                raise CLIError("--pose: values must be finite numbers")
            parts.append(np.r_[v[:3], np.deg2rad(v[3:])][None])
    if getattr(args, "poses", None):
        parts.append(read_poses_csv(args.poses))
    if not parts:
        raise CLIError("give --pose X Y Z ALPHA BETA GAMMA (m, deg) and/or --poses FILE.csv")
    return np.concatenate(parts)


# --------------------------------------------------------------------------- outputs
def plain(v, digits: int = 6) -> str:
    """A number as a person writes it: ``0.3``, ``30`` (not ``np.float64(0.3)``, ``29.999999999999996``)."""
    v = float(v)
    if v == 0:
        return "0"
    s = format(v, f".{digits}g")
    return s if "e" not in s else f"{s.split('e')[0]}e{int(s.split('e')[1])}"


def dump(obj, out=None, flag: str = "--out") -> None:
    """Print ``obj`` as JSON, or write it to the file ``out`` (a failed write names ``flag``)."""
    text = json.dumps(obj, indent=2, allow_nan=False)
    if out:
        with writing(out, flag):
            Path(out).write_text(text + "\n")
    else:
        print(text)


#: the figure formats ``--plot`` accepts, by suffix (any case)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".eps", ".jpg", ".jpeg", ".tif", ".tiff")


def _reason(e: OSError) -> str:
    return e.strerror or str(e) or type(e).__name__


@contextlib.contextmanager
def writing(path, flag: str = "--out"):
    """Turn a failed write in the block (a full disk, a device or folder that refuses, a name the
    file system refuses) into one line naming ``flag``, the path and the system's reason. Wrap
    the writing only, never the work before it."""
    try:
        yield
    except OSError as e:
        raise CLIError(f"{flag} {path}: cannot write ({_reason(e)})") from None


def _no_nul(path: str, flag: str) -> None:
    if "\x00" in str(path):
        raise CLIError(f"{flag}: {str(path)!r} holds a NUL byte; give a file name")


def check_out_file(path: str | None, flag: str = "--out", suffixes: tuple[str, ...] | None = None) -> str | None:
    """A file can be written at ``path``, checked before any work: its suffix is one of
    ``suffixes`` (any case; None: any), its folder exists, it is not a folder, and the system lets
    it be created or appended to (tried: a new file is made and removed; root passes every
    permission test, so only a try tells). Returns the suffix in lower case."""
    if path is None:
        return None
    _no_nul(path, flag)
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        if p.is_dir():
            raise CLIError(f"{flag}: {path!r} is a directory; give a file name")
        if suffixes is not None and suffix not in suffixes:
            what = "has no suffix" if not suffix else f"unknown format {p.suffix!r}"
            raise CLIError(f"{flag} {path}: {what}; name the file with one of {', '.join(suffixes)}")
        parent = p.parent if str(p.parent) else Path(".")
        if parent.exists() and not parent.is_dir():
            raise CLIError(f"{flag}: {str(parent)!r} is a file, not a folder")
        if not parent.is_dir():
            raise CLIError(f"{flag}: folder {str(parent)!r} does not exist")
        if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
            raise CLIError(f"{flag}: {path!r} is not writable")
        if p.is_file():
            open(p, "ab").close()                  # neither truncates nor changes it
        elif not p.exists() and not p.is_symlink():     # (a device or a pipe is not opened here)
            open(p, "xb").close()
            p.unlink()
    except OSError as e:                           # a name too long, a folder that refuses
        raise CLIError(f"{flag} {path}: cannot write ({_reason(e)})") from None
    return suffix


def check_out_dir(path: str, flag: str = "--out") -> None:
    """``path`` is a writable folder or can be made one, checked before any work: its nearest
    existing ancestor is a folder, and the folders can be made and a file written in them (tried;
    the folders made for the try are removed again)."""
    _no_nul(path, flag)
    p = Path(path)
    made: list[Path] = []
    try:
        if p.exists() and not p.is_dir():
            raise CLIError(f"{flag}: {path!r} exists and is not a directory")
        q = p.absolute()
        while not q.exists():
            q = q.parent
        if not q.is_dir():
            raise CLIError(f"{flag}: {str(q)!r} is a file; {path!r} cannot be made a folder")
        if not os.access(q, os.W_OK | os.X_OK):
            raise CLIError(f"{flag}: {str(q)!r} is not writable")
        for d in reversed([p.absolute(), *p.absolute().parents]):
            if not d.exists():
                d.mkdir()
                made.append(d)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:                           # a name too long, a folder that refuses
        raise CLIError(f"{flag} {path}: cannot write there ({_reason(e)})") from None
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass


# --------------------------------------------------------------------------- arguments
def finite_float(text: str) -> float:
    """argparse type: a finite number (NaN and ±inf are refused with the flag named by argparse)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return v


#: a length's unit → metres
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}


def length(text: str) -> float:
    """argparse type: a positive finite length with its unit (``10cm``, ``0.05m``, ``30 mm``) [m]."""
    t = text.strip().replace(" ", "")
    unit = next((u for u in sorted(LENGTH_UNITS, key=len, reverse=True) if t.endswith(u)), None)
    if unit is None:
        raise argparse.ArgumentTypeError(f"give a length with its unit ({', '.join(LENGTH_UNITS)}), e.g. 10cm: {text!r}")
    try:
        v = float(t[: -len(unit)]) * LENGTH_UNITS[unit]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a length: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite length: {text!r}")
    return v


def add_pose_args(p) -> None:
    p.add_argument("--pose", nargs=6, type=finite_float, action="append",
                   metavar=("X", "Y", "Z", "ALPHA", "BETA", "GAMMA"),
                   help="receiver pose: position [m] and angles [deg]; repeatable")
    p.add_argument("--poses", metavar="FILE.csv", help="CSV with columns x,y,z,alpha_deg,beta_deg,gamma_deg")


def solver_choices() -> tuple[str, ...]:
    """The PnP solvers ``--algorithm`` accepts (the table of :mod:`qadasim.estimate.solvers`)."""
    from ..estimate.solvers import solver_names

    return solver_names()


def flag_models() -> dict[str, type[EngineOptions]]:
    """The engines whose options have command-line flags (every engine with options), and their models."""
    from ..engines.plugins import engine_names, get_engine

    models = {n: get_engine(n).options for n in engine_names()}
    return {n: m for n, m in models.items() if m.model_fields}


def flag_fields() -> tuple[str, ...]:
    """The options that have a command-line flag (``progress`` follows the terminal)."""
    return tuple(dict.fromkeys(k for m in flag_models().values() for k in m.model_fields if k != "progress"))


def _int_or(words: tuple[str, ...]):
    """argparse type: an integer, or one of ``words``."""
    def parse(text: str):
        if text in words:
            return text
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer or {' or '.join(words)}, got {text!r}") from None
    parse.__name__ = "int or " + "/".join(words)
    return parse


def _flag_type(annotation) -> tuple[type, tuple | None]:
    """argparse type and choices of a field annotation (int, float, Literal, int | Literal, optional)."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        kinds = [a for a in args if a is not type(None)]
        words = [w for a in kinds if typing.get_origin(a) is typing.Literal for w in typing.get_args(a)]
        if words and len(kinds) > 1:                      # e.g. bounces: N or "all"
            return _int_or(tuple(words)), None
        annotation = kinds[0]
        args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal:
        return str, args
    if typing.get_origin(annotation) in (tuple, typing.Annotated):
        return _flag_type(args[0])
    return annotation, None


def engine_flags(engines: tuple[str, ...] | None = None) -> dict[str, dict[str, Any]]:
    """Flag name → argparse keywords for every option of ``engines`` (default: all), generated from
    the models (an option of several engines has one flag, its help naming each engine's meaning)."""
    models = flag_models()
    engines = tuple(models) if engines is None else engines
    out = {}
    for name in flag_fields():
        owners = {e: m.model_fields[name] for e, m in models.items() if e in engines and name in m.model_fields}
        if not owners:
            continue
        f = next(iter(owners.values()))
        typ, choices = _flag_type(f.annotation)
        helps = []
        for e, fe in owners.items():
            default = "auto" if fe.default is None else fe.default
            helps.append(f"{e}: {fe.description} (default {default})")
        kw: dict[str, Any] = {"dest": name, "type": typ, "default": None, "help": "; ".join(helps)}
        if choices:
            kw["choices"] = choices
        else:
            kw["metavar"] = "N" if typ is int else "X" if typ is float else "FILE" if typ is str else \
                "N|" + typ.__name__.split(" or ")[-1]
        if any(typing.get_origin(a) is tuple for a in (f.annotation, *typing.get_args(f.annotation))):
            kw["nargs"] = "+"                                     # e.g. --probe-heights-m 0 0.8
        out["--" + name.replace("_", "-")] = kw
    return out


def add_engine_args(p, engine_choice: bool = True, engines: tuple[str, ...] | None = None) -> None:
    """``--engine`` (optional) and one flag per option of ``engines`` (default: every engine; a
    command that only ray traces offers the ray tracer's)."""
    if engine_choice:
        from ..engines.plugins import AUTO, engine_names, get_engine

        names = engine_names()
        p.add_argument("--engine", choices=(AUTO, *names), default=AUTO,
                       help=f"{AUTO} (the default): analytic in free space; in a room hybrid where light probes "
                            "represent it (a diffuse box), else raytrace; "
                            + "; ".join(f"{n}: {get_engine(n).summary}" for n in names))
    flags = engine_flags(engines)
    for flag, kw in flags.items():
        p.add_argument(flag, **kw)
    # the options not offered are still in the namespace, unset, as for every other command
    p.set_defaults(**{k: None for k in flag_fields() if "--" + k.replace("_", "-") not in flags})


def _given(args) -> dict[str, Any]:
    return {k: getattr(args, k) for k in flag_fields() if getattr(args, k, None) is not None}


def engine_from_args(args, engine: str | None = None, **fixed) -> EngineOptions:
    """The validated engine options from the parsed flags (``fixed`` wins); flags of the ray tracer
    with another engine are an error naming the flag."""
    from ..engines.plugins import engine_options

    engine = engine or getattr(args, "engine", "raytrace")
    given = _given(args)
    models = flag_models()
    model = models.get(engine)
    if model is None:
        given.pop("seed", None)   # --seed also seeds the signal noise
        if given:
            name = next(iter(given))
            owners = [e for e, m in models.items() if name in m.model_fields]
            raise CLIError(f"--{name.replace('_', '-')}: only meaningful with --engine {' or '.join(owners)}")
        return engine_options(engine)
    other = [k for k in given if k not in model.model_fields]
    if other:
        owners = [e for e, m in models.items() if other[0] in m.model_fields]
        raise CLIError(f"--{other[0].replace('_', '-')}: only meaningful with --engine {' or '.join(owners)}")
    fixed = {k: v for k, v in fixed.items() if k in model.model_fields}
    try:
        return engine_options(engine, given | fixed)
    except OptionsError as e:
        name, _, rest = str(e).partition(": ")
        raise CLIError(f"--{name.replace('_', '-')}: {rest}") from None


def light_line(scene, resp) -> str:
    """The first line of a text output: the engine and the reflections it includes, and a note
    when the scene has a room whose reflections the engine leaves out."""
    from ..engines.plugins import get_engine

    eng = get_engine(resp.engine)
    line = eng.describe(resp)
    if scene.room is not None and not eng.reflections:
        line += " — the scene's room reflects light this engine leaves out (--engine auto, hybrid or raytrace)"
    return line


def engine_flags_given(args) -> dict[str, Any]:
    """The engine-option flags given on the command line: option name → value."""
    return _given(args)


def options_from_flags(args, engine: str) -> EngineOptions:
    """``engine``'s validated options from the flags its model has, the others ignored (for a
    command that hands flags to two engines, e.g. ``design``: the ray tracer and the probes)."""
    from ..engines.plugins import engine_options, get_engine

    model = get_engine(engine).options
    given = {k: v for k, v in _given(args).items() if k in model.model_fields}
    try:
        return engine_options(engine, given)
    except OptionsError as e:
        name, _, rest = str(e).partition(": ")
        raise CLIError(f"--{name.replace('_', '-')}: {rest}") from None


def progress_default(args) -> bool:
    """Progress bars on a terminal, unless JSON goes to stdout or ``--quiet`` is given."""
    return not getattr(args, "json", False) and not getattr(args, "quiet", False) and sys.stderr.isatty()


class Progress:
    """A progress bar with ETA on stderr (tqdm) for a command's stages, when on a terminal and not
    ``--quiet``; call it as ``progress(done, total, label)``. Off a terminal it prints nothing."""

    def __init__(self, args, desc: str):
        self.enabled = progress_default(args)
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int, label: str) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            import shutil

            from tqdm import tqdm

            cols = shutil.get_terminal_size((100, 24)).columns or 100    # a pty may report 0 columns
            self.bar = tqdm(total=total, desc=self.desc, unit="step", file=sys.stderr, ncols=min(cols, 140),
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                                       "[{elapsed} elapsed, ETA {remaining}] {postfix}")
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def stage_log(args, cmd: str):
    """Stage lines on stderr (``cmd: message``), none with ``--quiet`` or while a bar is shown."""
    if getattr(args, "quiet", False) or progress_default(args):
        return None
    return lambda m: print(f"{cmd}: {m}", file=sys.stderr)


def add_subcommand(sub, name: str, examples: list[str] | None = None) -> argparse.ArgumentParser:
    """A subcommand parser (its help line from :data:`qadasim.cli.COMMANDS`) with its examples in the
    epilog and ``--quiet``."""
    help = COMMANDS[name][1]
    epilog = None
    if examples:
        epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    p = sub.add_parser(name, help=help, description=help, epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bars, stage lines or elapsed time on stderr (results still go to stdout)")
    return p


# --------------------------------------------------------------------------- front end (gain, ADC)
def add_front_end_args(p) -> None:
    """``--gain`` and ``--adc``: the TIA gain and the ADC model."""
    p.add_argument("--gain", metavar="auto|V/A",
                   help="TIA gain: 'auto' (chosen from the scene to fill the ADC) or R_f in V/A, e.g. 1e6 "
                        "(default: the scene's signal.gain)")
    p.add_argument("--adc", choices=["on", "off"],
                   help="on: quantize and clip with the scene's ADC; off: an ideal converter (default: the scene's)")


def front_end_from_args(scene, args):
    """The scene with ``--gain`` and ``--adc`` applied."""
    upd: dict[str, Any] = {}
    g = getattr(args, "gain", None)
    if g is not None:
        if g == "auto":
            upd |= {"signal.gain": "auto", "signal.gain_v_per_a": 1e6, "signal.difference_gain": 1.0}
        else:
            try:
                v = float(g)
            except ValueError:
                raise CLIError(f"--gain: 'auto' or a gain in V/A, got {g!r}") from None
            if not (math.isfinite(v) and v > 0):
                raise CLIError(f"--gain: must be a positive number of V/A, got {g!r}")
            upd |= {"signal.gain": "fixed", "signal.gain_v_per_a": v, "signal.difference_gain": 1.0}
    if getattr(args, "adc", None) is not None:
        upd["signal.adc.enabled"] = args.adc == "on"
    return scene.replace(upd) if upd else scene


def front_end_text(m) -> str:
    """One line on the front end of a measurement: gain, ADC and quantization, utilisation, clipping."""
    fe = m.front_end_json()
    a = fe["adc"]
    how = "auto, from the scene" if fe["gain"] == "auto" else "fixed"
    adc = (f"{a['bits']}-bit ADC, quantization applied, utilisation ≤ {a['utilisation_max']:.2f} of FS/2, "
           f"{100 * a['clipped_rate']:.1f} % of realizations clipped" if a["enabled"] else
           f"ADC off (ideal converter, no quantization; the gain would use ≤ {a['utilisation_max']:.2f} of FS/2)")
    noise = fe["noise"] + (f" (SNR measured on: {fe['snr_reference']})" if fe["snr_reference"] else "")
    gc = fe["gain_choice"]
    if gc is not None and gc["beyond_grid"]:
        how += f" and {gc['beyond_grid']} poses beyond its grid"
    # a gain sized on the grid alone that clips: say what sizes it over the poses rendered
    hint = ('; the gain was sized on the scene\'s [grid]: signal.gain_poses = "call" sizes it over these poses'
            if gc is not None and not gc["beyond_grid"] and a["enabled"] and a["clipped_rate"] > 0 else "")
    hw = fe.get("hardware")
    built = ""
    if hw is not None:            # the receiver as built: say which, and what it lost to its rails
        rails = f"rails ±{hw['rail_v']:g} V" if hw["rail_v"] is not None else "no rails"
        built = (f"; receiver as built: profile {hw['profile']}, {hw['coupling'].upper()}-coupled, {rails}, "
                 f"{hw['acquisition']} acquisition, {100 * fe.get('saturated_rate', 0.0):.1f} % of realizations "
                 "saturated" + (", flat field applied" if hw["flat_field"] else ""))
    return (f"front end: R_f = {fe['gain_v_per_a']:.4g} V/A ({how}), difference gain {fe['difference_gain']:.3g}; "
            f"{adc}; noise {noise}{hint}{built}")
