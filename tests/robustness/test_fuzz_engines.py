"""The fuzz probe beyond the analytic engine (issue 23, Deliver 8): the ray tracer and the hybrid
engine at tiny sample counts, probe files, photometry files, exports, room XML and the Python API,
each with mutated input, from a fixed seed.

Every case is classified:

============  ==================================================================================
clean         a one-line error: exit code 2 and ``qadasim <cmd>: error: …``, or a qadasim error
              (an ``InputError``, ``BackendError``) with a one-line message
correct       a result that passes the checks below
traceback     any other exception, or any other exit code
silent_wrong  a result that fails a check: a NaN, inf or negative power, a ratio beyond ±1, an
              ``ok`` LED with no light, more power than the LEDs emit times 1/(1 − ρ_max) (every
              reflection keeps at most ρ_max of the flux: the most light any surface can ever
              receive), an export that reports success and wrote nothing readable
hang          past ``DEADLINE_S`` (SIGALRM)
============  ==================================================================================

The checks are this file's own (closed-form bounds), not the engines' invariant. A case that
fails (traceback, silent wrong, hang) fails its test with the case printed, unless it is in
``KNOWN``: failures in code that another session owns, listed with the reason and marked xfail.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import qadasim as q
from qadasim.cli import main
from qadasim.config import HybridOptions, REPO_ROOT, parse_scene
from qadasim.config.photometry import read_pattern
from qadasim.errors import BackendError, InputError

SEED = 2312
DEADLINE_S = 20
CLASSES = ("clean", "correct", "traceback", "silent_wrong", "hang")
TALLY: dict[str, dict[str, int]] = {}
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)
#: failures in code owned elsewhere (family, words in the case's detail, why): xfail, not fixed here
_PIPELINE = ("qadasim/pipeline.py (owned by another session): locate, estimate and solve do not check response=, "
             "pose_ids=, led_positions=, image_points=, valid= and truth= against the scene (issue 23.13)")
KNOWN: list[tuple[str, str, str]] = [
    ("api", "locate(", _PIPELINE), ("api", "estimate(", _PIPELINE), ("api", "solve(", _PIPELINE),
    ("api", "replace(", "qadasim/config/scene.py (owned by another session): Scene.replace with a key that is not "
                        "a string (issue 23.13)"),
    ("room_xml", "RuntimeError: [parser.cpp", "room XML loading (owned by another session): Mitsuba's parser errors "
                                              "(include, $ref, unknown plugin, unused property) reach render as "
                                              "RuntimeError (issue 23.7)"),
]
POSE = [0.3, 0.2, 0.0, 0.0, 0.0, 0.5]


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def _one_line(e: BaseException) -> bool:
    return "\n" not in str(e).strip() and bool(str(e).strip())


def classify(fn, check) -> tuple[str, str]:
    """(class, detail) of running ``fn()`` and ``check(result)`` (None: fine, else what is wrong)."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(DEADLINE_S)
    try:
        res = fn()
        bad = check(res)
    except Hang:
        return "hang", f"past {DEADLINE_S} s"
    except CLIError as e:
        return ("clean", "") if _one_line(e) else ("traceback", f"{type(e).__name__} over lines: {e!s:.300}")
    except (InputError, BackendError):     # the API's errors name the argument; several lines are fine
        return "clean", ""
    except Exception as e:   # noqa: BLE001 - every other exception is a finding
        return "traceback", f"{type(e).__name__}: {e!s:.300}"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return ("correct", "") if bad is None else ("silent_wrong", str(bad)[:300])


def cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


class CLITraceback(Exception):
    pass


class CLIError(Exception):
    """The CLI's error line, as an exception (checked to be one line)."""


def cli_case(argv, check_ok=lambda out: None):
    """A CLI case: exit 2 with one line is clean (raised as InputError), 0 is checked, else a traceback."""
    def fn():
        code, out, err = cli(argv)
        if code == 2:
            lines = err.strip().splitlines()
            if len(lines) == 1 and lines[0].startswith(f"qadasim {argv[0]}: error: ") and "Traceback" not in err:
                raise CLIError(lines[0])
            raise CLITraceback(f"exit 2 but not one line: {err[-300:]!r}")
        if code != 0:
            raise CLITraceback(f"exit {code}: {err[-300:]!r}")
        return out
    return fn, check_ok


def run_family(family: str, cases) -> None:
    """Classify every case of a family; fail with the unexpected failures, xfail the known ones."""
    tally = dict.fromkeys(CLASSES, 0)
    fails, known = [], []
    for label, fn, check in cases:
        cls, detail = classify(fn, check)
        tally[cls] += 1
        if cls in ("traceback", "silent_wrong", "hang"):
            why = next((r for f, w, r in KNOWN if f == family and w in f"{label} {detail}"), None)
            (known if why else fails).append(f"[{cls}] {label}: {detail}" + (f"  (known: {why})" if why else ""))
    TALLY[family] = tally
    print(f"\n{family}: {tally}")
    assert not fails, f"{len(fails)} failing cases of {family}:\n" + "\n".join(fails[:40])
    if known:
        pytest.xfail(f"{len(known)} known failures in code owned elsewhere:\n" + "\n".join(known[:20]))


# ------------------------------------------------------------------ checks (this file's own bounds)
def _rho_max(sc) -> float:
    room = sc.room
    if room is None:
        return 0.0
    if room.kind != "box":
        return 0.999                  # an XML room: its file says (refused at 1 by the loader)
    m = room.materials
    return max(0.0 if x.bsdf == "black" else x.reflectance for x in (m.walls, m.ceiling, m.floor,
                                                                        *(o.material for o in room.meshes)))


def response_check(sc):
    def check(r):
        p = np.asarray(r.power_w, float)
        ok = np.asarray(r.status) == 0
        if p.shape[:2] != ok.shape:
            return f"power shape {p.shape} vs status {ok.shape}"
        okp = p[ok]
        if not np.isfinite(okp).all():
            return f"ok with non-finite power {okp[~np.isfinite(okp)][:3]}"
        if (okp < -1e-6 * np.abs(okp).max(initial=0) - 1e-30).any():
            return f"ok with negative power {okp.min():.3g}"
        if ok.any() and not (okp.sum(-1) > 0).all():
            return "ok with no light"
        emitted = sum(led.power_w for led in sc.leds)
        rho = _rho_max(sc)
        bound = emitted / (1 - rho) if rho < 1 else np.inf
        if ok.any() and okp.sum(-1).max() > bound:
            return f"ok with {okp.sum(-1).max():.3g} W received > {bound:.3g} W (emitted {emitted:g} W, ρ {rho:g})"
        if p.shape[-1] == 4 and ok.any():
            px, py = r.ratios()
            m = np.maximum(np.abs(px[ok]), np.abs(py[ok]))
            if not (m <= 1 + 1e-6).all():
                return f"ok with |p| = {np.nanmax(m):.6g} > 1"
        return None
    return check


def estimate_check(e):
    for alg in getattr(e, "algorithms", []):
        est = e[alg] if hasattr(e, "__getitem__") else e.only()
        ok = np.asarray(est.ok)
        if ok.any():
            P = np.asarray(est.poses)[ok]
            if not np.isfinite(P).all():
                return f"{alg}: ok pose with NaN/inf"
            if np.abs(P[:, :3]).max() > 1e3:
                return f"{alg}: ok pose {np.abs(P[:, :3]).max():.3g} m away"
    return None


# ------------------------------------------------------------------ shared fixtures
@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-engines")
    os.environ["QADASIM_PROBES_DIR"] = str(d / "probes")
    yield d
    os.environ.pop("QADASIM_PROBES_DIR", None)


@pytest.fixture(scope="module")
def probes_file(backend, work):
    from qadasim.engines.probes import get_probes

    sc = q.load_scene("aparicio2021-room")
    ps = get_probes(sc, HybridOptions(**TINY), poses=np.array([POSE]))
    return ps.save(work / "good.npz")


def _rng(k: int) -> np.random.Generator:
    return np.random.default_rng([SEED, k])


def _pick(rng, xs):
    return xs[int(rng.integers(len(xs)))]


# ------------------------------------------------------------------ engines at tiny sample counts
POSES_MUT = [
    lambda: np.array([POSE]), lambda: np.array([POSE, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),
    lambda: np.array([[0.3, 0.2, 0.0, math.pi, 0.0, 0.0]]),                   # upside down
    lambda: np.array([[5.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),                       # outside the room
    lambda: np.array([[0.3, 0.2, 3.4, 0.0, 0.0, 0.0]]),                       # at the LEDs' height
    lambda: np.array([[0.6, 0.6, 3.39, 0.0, 0.0, 0.0]]),                      # just under an LED
    lambda: np.array([[0.3, 0.2, 0.0, 0.0, 1.5707, 0.0]]),                    # on its side
    lambda: np.array([[np.nan] * 6]), lambda: np.array([[np.inf, 0, 0, 0, 0, 0]]),
    lambda: np.zeros((0, 6)), lambda: np.zeros((1, 5)), lambda: [POSE], lambda: "poses",
    lambda: np.array([[1e300, 0, 0, 0, 0, 0]]), lambda: np.array([[0.99, 0.99, 0.0, 0.0, 0.0, 0.0]]),
]
RT_OPTS = {"samples": [0, 1, -1, 1.5, "8", 8, 64, 10**15], "paths": [0, 1, 16, -4, 10**15],
           "replicas": [0, 1, 2, 3], "bounces": [0, 1, 2, "all", -1, "x", 101],
           "seed": [-1, 0, 7, 2**70], "tolerance": [1e-9, 1e-3, 0.5, 0.0, 1.0, math.nan],
           "multipath": ["auto", "cache", "path", "x"], "source": ["point", "parallel", "laser"],
           "cir_bin_s": [1e-9, 0.0, -1.0, 1e-15], "orders": [1, 3, 0, 200]}
RT_SCENES = {"aparicio2021": 60, "photodiode-room": 40, "aparicio2021-room": 10}


def _rt_cases():
    rng = _rng(1)
    out = []
    for name, n in RT_SCENES.items():
        sc = q.load_scene(name)
        for i in range(n):
            kw = {"samples": 32, "paths": 16, "replicas": 2, "progress": False}
            for k in rng.choice(sorted(RT_OPTS), size=int(rng.integers(0, 3)), replace=False):
                kw[str(k)] = _pick(rng, RT_OPTS[str(k)])
            if name == "aparicio2021-room" and kw.get("bounces", "all") == "all" and kw["paths"] not in (0, 1, 16):
                kw["paths"] = 16                               # the room's tail costs 0.3 s per 16 paths
            poses = _pick(rng, POSES_MUT)() if rng.random() < 0.5 else np.array([POSE])
            out.append((f"render({name!r}, {np.asarray(poses).tolist() if not isinstance(poses, str) else poses!r}, "
                        f"engine='raytrace', **{kw})",
                        lambda sc=sc, p=poses, kw=kw: q.render(sc, p, engine="raytrace", **kw), response_check(sc)))
    return out


@pytest.mark.raytrace
def test_fuzz_raytrace(backend, work):
    run_family("raytrace", _rt_cases())


HY_OPTS = [dict(TINY), dict(TINY, degree=4, directions=16),                   # the NaN settings
           dict(TINY, degree=-1), dict(TINY, directions=0), dict(TINY, probe_step_m=0.0),
           dict(TINY, probe_step_m=math.nan), dict(TINY, replicas=0), dict(TINY, degree=33),
           dict(TINY, direct="raytrace"), dict(TINY, probe_heights_m=[0.0, 1.0]), dict(TINY, probe_heights_m=[-1.0])]
HY_SCENES = ["aparicio2021-room", "photodiode-room", "aparicio2021"]


def _hy_cases():
    rng = _rng(2)
    out = []
    for i in range(150):
        name = _pick(rng, HY_SCENES)
        sc = q.load_scene(name)
        if name == "aparicio2021-room":
            sc = sc.replace({"room.materials.walls.reflectance": _pick(rng, [0.8, 0.8, 0.999])})   # each ρ: a probe build
        kw = dict(_pick(rng, HY_OPTS[:2]) if rng.random() < 0.8 else _pick(rng, HY_OPTS))
        poses = _pick(rng, POSES_MUT)() if rng.random() < 0.5 else np.array([POSE])
        base = name == "aparicio2021-room" and kw == TINY and _rho_max(sc) == 0.8
        if not base and isinstance(poses, np.ndarray) and poses.ndim == 2 and poses.shape[1:] == (6,) \
                and np.any(np.nan_to_num(poses[:, 2], nan=0.0) != 0):
            poses = np.array([POSE])          # a new height is a probe build (seconds): the base room only
        out.append((f"render({name!r} ρw={_rho_max(sc):g}, {np.asarray(poses).tolist() if not isinstance(poses, str) else poses!r}, "
                    f"engine='hybrid', **{kw})",
                    lambda sc=sc, p=poses, kw=kw: q.render(sc, p, engine="hybrid", **kw), response_check(sc)))
    return out


@pytest.mark.raytrace
def test_fuzz_hybrid(backend, work):
    run_family("hybrid", _hy_cases())


# ------------------------------------------------------------------ probe files
def _probe_cases(good: Path, d: Path):
    from qadasim.engines.probes import load_probes

    raw = good.read_bytes()
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    rng = _rng(3)
    sc = q.load_scene("aparicio2021-room")
    out = []

    def loaded_then_rendered(path):
        ps = load_probes(path)
        return q.render(sc, np.array([POSE]), engine="hybrid", probes=str(path), **TINY) if ps is not None else None

    for i in range(400):
        kind = _pick(rng, ["truncate", "flip", "flip", "zero", "append", "array", "array", "empty", "cli"])
        p = d / f"probe-{i}.npz"
        b = bytearray(raw)
        if kind == "truncate":
            b = b[: int(rng.integers(0, len(raw)))]
        elif kind in ("flip", "cli"):
            for _ in range(int(rng.integers(1, 9))):
                b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
        elif kind == "zero":
            a0 = int(rng.integers(len(b)))
            b[a0:a0 + int(rng.integers(1, 4096))] = bytes(min(len(b) - a0, 4096))[: len(b[a0:a0 + 4096])]
        elif kind == "append":
            b += bytes(rng.integers(0, 256, int(rng.integers(1, 512)), dtype=np.uint8))
        elif kind == "empty":
            b = bytearray()
        if kind == "array":
            a = dict(arrays)
            key = _pick(rng, sorted(a))
            v = np.asarray(a[key])
            mut = _pick(rng, ["nan", "inf", "neg", "shape", "dtype", "drop", "scalar", "huge"])
            if mut == "drop":
                a.pop(key)
            elif mut == "shape":
                a[key] = v.reshape(-1)[: max(1, v.size // 2)]
            elif mut == "dtype":
                a[key] = np.array(["x"] * max(1, min(v.size, 3)))
            elif mut == "scalar":
                a[key] = np.float64(1.0)
            elif v.dtype.kind == "f" and v.size:
                v = v.copy()
                v.flat[int(rng.integers(v.size))] = {"nan": np.nan, "inf": np.inf, "neg": -1.0, "huge": 1e30}[mut]
                a[key] = v
            np.savez(p, **a)
        else:
            p.write_bytes(bytes(b))
        if kind == "cli":
            fn, check = cli_case(["probes", "info", p])
            out.append((f"probes info <{kind}>", fn, check))
        else:
            out.append((f"load_probes + hybrid render <{kind}{'/' + mut if kind == 'array' else ''}> {p.name}",
                        lambda p=p: loaded_then_rendered(p), lambda r: None if r is None else response_check(sc)(r)))
    return out


@pytest.mark.raytrace
def test_fuzz_probe_files(backend, probes_file, work):
    d = work / "probe-mutants"
    d.mkdir(exist_ok=True)
    run_family("probe_files", _probe_cases(probes_file, d))


# ------------------------------------------------------------------ photometry files
PHOTO = {"ies": REPO_ROOT / "assets/patterns/ir_led_850nm_elliptical.ies",
         "ldt": REPO_ROOT / "assets/patterns/ir_led_850nm_asymmetric.ldt",
         "csv": REPO_ROOT / "assets/patterns/lambertian_m1.csv"}
TOKENS = ["nan", "inf", "-inf", "1e400", "-1", "0", "", "abc", "1e300", "1e-300", "2.5", "-0", "999999", "1,5", "é"]


def _mutate_text(rng, text: str) -> str:
    lines = text.splitlines()
    for _ in range(int(rng.integers(1, 4))):
        if not lines:
            break
        i = int(rng.integers(len(lines)))
        kind = _pick(rng, ["token", "token", "token", "delete", "dup", "swap", "truncate", "blank"])
        if kind == "token":
            toks = lines[i].replace(",", " , ").split(" ")
            if toks:
                toks[int(rng.integers(len(toks)))] = _pick(rng, TOKENS)
            lines[i] = " ".join(toks).replace(" , ", ",")
        elif kind == "delete":
            lines.pop(i)
        elif kind == "dup":
            lines.insert(i, lines[i])
        elif kind == "swap":
            j = int(rng.integers(len(lines)))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "truncate":
            lines = lines[:i]
        else:
            lines[i] = ""
    return "\n".join(lines) + "\n"


def _photo_cases(d: Path):
    rng = _rng(4)
    base = q.load_scene("aparicio2021").model_dump(mode="json")
    out = []
    for i in range(450):
        fmt = _pick(rng, sorted(PHOTO))
        p = d / f"pattern-{i}.{fmt}"
        p.write_text(_mutate_text(rng, PHOTO[fmt].read_text(errors="replace")), errors="replace")

        def case(p=p):
            read_pattern(str(p))
            s = json.loads(json.dumps(base))
            for led in s["leds"]:
                led["pattern"] = {"type": "table", "file": str(p)}
            sc = parse_scene(s)
            return sc, q.render(sc, np.array([POSE, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))
        out.append((f"pattern {p.name}: {p.read_text(errors='replace')[:80]!r}…", case,
                    lambda r: response_check(r[0])(r[1])))
    return out


def test_fuzz_photometry_files(work):
    d = work / "photometry"
    d.mkdir(exist_ok=True)
    run_family("photometry", _photo_cases(d))


# ------------------------------------------------------------------ exports
def _readable(path: Path) -> str | None:
    """None when ``path`` holds what its suffix says, else what is wrong."""
    if not path.is_file() or path.stat().st_size == 0:
        return f"reported success, but {path} is missing or empty"
    suf = path.suffix.lower()
    try:
        if suf == ".json":
            json.loads(path.read_text())
        elif suf == ".npz":
            np.load(path).files
        elif suf == ".mat":
            import scipy.io
            scipy.io.loadmat(path)
        elif suf == ".csv":
            path.read_text().splitlines()[0].split(",")
    except Exception as e:  # noqa: BLE001
        return f"{path} unreadable: {type(e).__name__}: {e}"
    return None


def _export_cases(d: Path):
    rng = _rng(5)
    full = d / "full.json"
    if not full.exists():
        full.symlink_to("/dev/full")
    (d / "a-file").write_text("x")
    dirs = [d, d / "missing" / "deeper", d / "a-file", Path("/sys/kernel"), Path("/proc/self"), Path("/")]
    suffixes = [".json", ".npz", ".mat", ".NPZ", ".Json", ".MAT", ".csv", ".xyz", "", ".json.gz", ".npz.", " .json"]
    out = []
    for i in range(220):
        cmd = _pick(rng, ["render", "render", "render", "solve", "locate"])
        if rng.random() < 0.1:
            target = full
        else:
            name = _pick(rng, ["r", "x" * 300, "..", "a b", "-r", "r\x00", "ü"]) if rng.random() < 0.3 else f"r{i}"
            target = _pick(rng, dirs) / (name + _pick(rng, suffixes))
        if cmd == "render":
            argv = ["render", "aparicio2021", "--pose", *POSE, "--engine", "analytic", "--out", target]
        elif cmd == "locate":
            argv = ["locate", "aparicio2021", "--pose", *POSE, "--json", "--out", target]
        else:
            argv = ["solve", "aparicio2021", "--image-points", d / "ip.csv", "--out", target]
        fn, _ = cli_case(argv)

        def check(out, target=target, cmd=cmd):
            t = Path(str(target))
            if cmd == "locate":          # locate has no --out: argparse refuses it (clean) — never here
                return None
            return _readable(t) if str(target) != str(full) else f"wrote to a full disk and said success"
        out.append((" ".join(map(str, argv)), fn, check))
    return out


def test_fuzz_exports(work):
    d = work / "exports"
    d.mkdir(exist_ok=True)
    sc = q.load_scene("aparicio2021")
    img = q.project(sc.led_positions, np.array([POSE]), sc.calibration.height)[0]
    (d / "ip.csv").write_text("pose_id,led,x_r,y_r\n" + "".join(f"p0,{l},{x!r},{y!r}\n" for l, (x, y)
                                                                 in zip(sc.led_ids, img)))
    run_family("exports", _export_cases(d))


# ------------------------------------------------------------------ room XML
XML = ("<scene version='3.0.0'>\n"
       "  <shape type='cube'>\n"
       "    <transform name='to_world'><scale x='1' y='1' z='1.7'/><translate x='0' y='0' z='1.7'/></transform>\n"
       "    <bsdf type='twosided'><bsdf type='diffuse'><float name='reflectance' value='0.8'/></bsdf></bsdf>\n"
       "  </shape>\n"
       "</scene>\n")
XML_EDITS = [("version='3.0.0'", "version='9.9.9'"), ("version='3.0.0'", ""), ("'cube'", "'nosuchplugin'"),
             ("'cube'", "'ply'"), ("value='0.8'", "value='1.5'"), ("value='0.8'", "value='-1'"),
             ("value='0.8'", "value='nan'"), ("value='0.8'", "value='1.0'"), ("value='0.8'", "value='$rho'"),
             ("<shape type='cube'>", "<shape type='cube'><emitter type='area'><float name='radiance' value='1'/></emitter>"),
             ("<bsdf type='twosided'><bsdf type='diffuse'><float name='reflectance' value='0.8'/></bsdf></bsdf>", ""),
             ("<shape type='cube'>", "<include filename='room.xml'/><shape type='cube'>"),
             ("<shape type='cube'>", "<include filename='missing.xml'/><shape type='cube'>"),
             ("<shape type='cube'>", "<ref id='nothing'/><shape type='cube'>"),
             ("scale x='1'", "scale x='0'"), ("scale x='1'", "scale x='nan'"), ("</scene>", ""),
             ("<scene version='3.0.0'>", "<scene version='3.0.0'><shape type='rectangle'/>"),
             ("'diffuse'", "'roughplastic'"), ("'twosided'", "'diffuse'"), ("z='1.7'/><translate", "z='1e30'/><translate")]


def _xml_cases(d: Path):
    rng = _rng(6)
    out = []
    rendered = 0
    for i in range(200):
        sub = d / f"x{i}"
        sub.mkdir(exist_ok=True)
        text = XML
        for _ in range(int(rng.integers(1, 3))):
            a, b = _pick(rng, XML_EDITS)
            text = text.replace(a, b, 1)
        if rng.random() < 0.15:
            text = text[: int(rng.integers(len(text)))]
        (sub / "room.xml").write_text(text)
        s = q.load_scene("aparicio2021-room").model_dump(mode="json")
        s["room"] = {"kind": "xml", "xml": str(sub / "room.xml")}
        render = rendered < 25 and rng.random() < 0.5
        rendered += render

        def case(s=s, render=render):
            sc = parse_scene(s)
            if not render:
                return sc, None
            return sc, q.render(sc, np.array([POSE]), engine="raytrace", samples=16, paths=16, replicas=2,
                                bounces=_pick(rng, [0, 1, "all"]), progress=False)
        out.append((f"room XML {text!r}" + (" + render" if render else ""), case,
                    lambda r: None if r[1] is None else response_check(r[0])(r[1])))
    return out


@pytest.mark.raytrace
def test_fuzz_room_xml(backend, work):
    d = work / "xml"
    d.mkdir(exist_ok=True)
    run_family("room_xml", _xml_cases(d))


# ------------------------------------------------------------------ the Python API, mutated arguments
def _api_cases():
    from qadasim.pipeline import solve

    rng = _rng(7)
    sc = q.load_scene("aparicio2021")
    img = q.project(sc.led_positions, np.array([POSE]), sc.calibration.height)
    BAD = [None, 42, -1, 0, 1.5, math.nan, math.inf, "x", "", [], {}, [1, 2], np.zeros((2, 2)), True, object()]
    out = []
    for i in range(700):
        f = _pick(rng, ["render", "locate", "estimate", "summarize", "replace", "solve", "load_scene", "engine_options"])
        arg = _pick(rng, BAD)
        poses = _pick(rng, POSES_MUT)() if rng.random() < 0.5 else np.array([POSE])
        if f == "render":
            key = _pick(rng, ["scene", "poses", "engine", "options", "samples"])
            kw = {"scene": sc, "poses": poses, "engine": "analytic"}
            if key == "options":
                kw["options"] = arg
            elif key == "samples":
                kw.update(engine="analytic", samples=arg)
            else:
                kw[key] = arg
            call = lambda kw=kw: q.render(kw.pop("scene"), kw.pop("poses"), **kw)
            check = response_check(sc)
        elif f in ("locate", "estimate"):
            key = _pick(rng, ["algorithm", "inverse", "room_model", "poses", "response", "realizations", "seed",
                              "snr_db", "noise", "pose_ids", "led_positions"])
            if f == "locate" and key in ("realizations", "seed", "snr_db", "noise", "pose_ids", "led_positions"):
                key = "algorithm"
            kw = {key: arg}
            if f == "estimate" and key != "realizations":
                kw["realizations"] = 2
            p = kw.pop("poses", poses)
            call = lambda f=f, p=p, kw=kw: getattr(q, f)(sc, p, **kw)
            check = estimate_check
        elif f == "summarize":
            call = lambda arg=arg: q.summarize(arg)
            check = lambda r: None
        elif f == "replace":
            a2 = _pick(rng, ["receiver.aperture.side_mm", "leds[0].power_w", "nosuch.key", 123, None])
            call = lambda a2=a2, arg=arg: sc.replace(a2, arg)
            check = lambda r: None
        elif f == "solve":
            key = _pick(rng, ["image_points", "valid", "algorithm", "truth", "led_positions"])
            kw = {"image_points": img, "valid": np.ones((1, 4), bool), key: arg}
            call = lambda kw=kw: solve(sc, kw.pop("image_points"), kw.pop("valid"), **kw)
            check = estimate_check
        elif f == "load_scene":
            call = lambda arg=arg: q.load_scene(arg)
            check = lambda r: None
        else:
            call = lambda arg=arg: q.engine_options(_pick(rng, ["analytic", "raytrace", "hybrid", "x"]), arg)
            check = lambda r: None
        out.append((f"{f}(… {arg!r:.60} …)", call, check))
    return out


def test_fuzz_api(work):
    run_family("api", _api_cases())


# ------------------------------------------------------------------ the budget
def test_fuzz_engines_ran_2000_cases():
    """Runs last in this file: the cases of this run by class."""
    if len(TALLY) < 7:
        pytest.skip(f"not every family ran: {sorted(TALLY)}")
    total = {c: sum(t[c] for t in TALLY.values()) for c in CLASSES}
    print(f"\nfuzz (engines, files, exports, API): {sum(total.values())} cases {total}")
    assert sum(total.values()) >= 2000, total
