"""Property-based fuzzing of qadasim's boundaries (issue 15, deliverable 6): scene TOML, study TOML,
the three CSV inputs and the command-line options.

Every generated input must end in a clean error (exit code 2, one line ``qadasim <cmd>: error: …``)
or a valid result (exit code 0, JSON without NaN, no ``ok`` pose with a NaN or absurd value), and
never a traceback or a hang (each example has a deadline). The command line runs in process and
only with the analytic engine: no Mitsuba. Hypothesis is derandomized, so a run is reproducible;
the examples are counted and each test checks that its share of the ≥ 1000 cases ran.
"""
import contextlib
import io
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import qadasim as q
from qadasim.cli import main
from qadasim.geometry import project

from robustkit import to_toml

COUNT: dict[str, int] = {}
#: generated inputs per boundary (≥ 1000 in all)
SHARES = {"scene": 400, "scene_bytes": 100, "study": 100, "csv": 300, "cli": 250}


def fuzz(name: str):
    """Hypothesis settings of one boundary: derandomized (a run is reproducible), no example database,
    a deadline per example (a hang fails), its share of the examples."""
    return settings(derandomize=True, database=None, deadline=20_000, max_examples=SHARES[name],
                    suppress_health_check=list(HealthCheck), print_blob=True)
WORK = Path(tempfile.mkdtemp(prefix="qadasim-fuzz-"))
FILE = WORK / "a-file"
FILE.write_text("not a folder")


def _no_nan(c):
    raise ValueError(f"NaN/inf in JSON output: {c}")


def run(argv: list[str]) -> tuple[int, str, str]:
    """Run the CLI in process; check the outcome is a clean error or a sane result."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:          # argparse: one line too (qadasim.cli._Parser)
            code = e.code
    out, err = out.getvalue(), err.getvalue()
    assert time.perf_counter() - t0 < 15, f"slow: {argv}"
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"qadasim {argv[0]}: error: "), (argv, err)
        assert "Traceback" not in err
    else:
        _check_output(argv, out)
    return code, out, err


def _check_output(argv, out: str) -> None:
    if "--json" in argv:
        d = json.loads(out, parse_constant=_no_nan)
        for pose in d.get("poses", []) if isinstance(d, dict) else []:
            for r in pose.get("realizations", []):
                if r["ok"]:
                    est = r["estimate"]
                    assert all(math.isfinite(v) for v in est.values()), r
                    assert abs(est["z"]) < 100 and abs(est["x"]) < 100, r      # inside the plausible box
    if argv[0] == "solve":
        import csv as _csv
        for row in _csv.DictReader(io.StringIO(out)):
            if row["ok"] == "true":
                assert all(math.isfinite(float(row[k])) for k in ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"))


# ------------------------------------------------------------------ values
BAD_FLOATS = [math.nan, math.inf, -math.inf, -1.0, 0.0, -0.0, 1e-300, 1e300, -1e300, 5e-324, 2.5]
BAD_INTS = [-1, 0, 1, 2, 3, 99, 2**31, 2**63 - 1, -(2**63)]
ANY = st.one_of(
    st.sampled_from(BAD_FLOATS), st.sampled_from(BAD_INTS), st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(-5, 50),
    st.text(max_size=8), st.just(""), st.just([]), st.just({}),
    st.lists(st.sampled_from(BAD_FLOATS + [0.5, 1.0]), max_size=4),
    st.sampled_from(["kasami", "gold", "qada", "photodiode", "box", "xml", "snr", "none", "mesh", "table",
                     "lambertian", "nosuch.csv", "../x.ply"]),
)


def _leaves(d, path=""):
    """Dotted paths of every leaf (lists of numbers count as leaves too)."""
    if isinstance(d, dict):
        out = [path] if path else []
        for k, v in d.items():
            out += _leaves(v, f"{path}.{k}" if path else k)
        return out
    if isinstance(d, list) and d and isinstance(d[0], dict):
        return [path] + [p for i, v in enumerate(d) for p in _leaves(v, f"{path}[{i}]")]
    return [path]


def _set(d, path, value, delete=False):
    """Set (or delete) a dotted key; a path an earlier mutation destroyed is left alone."""
    try:
        _set_path(d, path, value, delete)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError):
        pass


def _set_path(d, path, value, delete):
    node, parts = d, path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    elif delete:
        node.pop(last, None)
    else:
        node[last] = value


def _typo(key: str) -> str:
    """An unknown key next to ``key`` (a misspelling, or a new key in a list's table)."""
    return key + ".typo_key" if key.endswith("]") else key + "_typo"


def _resolved(name):
    return q.load_scene(name).model_dump(mode="json")


SCENES = {n: _resolved(n) for n in ("aparicio2021", "aparicio2021-room", "aparicio2021-experiment")}
SCENE_KEYS = {n: _leaves(d) for n, d in SCENES.items()}
POSE = ["--pose", "0.3", "0.2", "0", "1", "-2", "30"]


def _tmp(name: str) -> Path:
    d = Path(tempfile.mkdtemp(dir=WORK))
    return d / name


# ------------------------------------------------------------------ scene TOML
@st.composite
def mutated_scene(draw):
    name = draw(st.sampled_from(sorted(SCENES)))
    d = json.loads(json.dumps(SCENES[name]))
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(SCENE_KEYS[name]))
        action = draw(st.sampled_from(["set", "set", "set", "delete", "unknown"]))
        if action == "unknown":
            key = _typo(key)
        _set(d, key, draw(ANY), delete=action == "delete")
    return d


@pytest.mark.slow
@fuzz("scene")
@given(mutated_scene())
def test_fuzz_scene_toml(d):
    COUNT["scene"] = COUNT.get("scene", 0) + 1
    p = _tmp("scene.toml")
    p.write_text(to_toml(d))
    code, _, _ = run(["scene", p, "--json"])
    if code == 0:                  # a valid scene: it must also render and locate cleanly (line of sight:
        run(["render", p, *POSE, "--engine", "analytic", "--json"])       # no probes built for a room here)
        run(["locate", p, *POSE, "--engine", "analytic", "--json"])


@fuzz("scene_bytes")
@given(st.binary(max_size=300))
def test_fuzz_scene_bytes(raw):
    COUNT["scene_bytes"] = COUNT.get("scene_bytes", 0) + 1
    p = _tmp("scene.toml")
    p.write_bytes(raw)
    run(["scene", p])


# ------------------------------------------------------------------ study TOML
STUDY = {"name": "fz", "scene": "aparicio2021", "realizations": 2, "algorithms": ["ippe", "lm"], "seed": 1,
         "chunk_poses": 2, "inverse": "eq3",
         "poses": {"points_m": [[0.2, 0.1, 0.0], [-0.3, 0.4, 0.0]], "gamma_deg": [0.0, 120.0],
                   "alpha_deg": {"start": 0.0, "stop": 2.0, "step": 2.0, "endpoint": True}},
         "noise": {"mode": "snr", "snr_db": [20.0]},
         "perturbations": [{"kind": "led_position", "led": "L1", "sigma_m": 0.01}]}
GRID = {"x_m": [-0.5, 0.5], "y_m": [-0.5, 0.5], "step_m": 1.0, "z_m": 0.0}
STUDY_KEYS = _leaves(STUDY) + ["poses.grid", "engine.name", "engine.samples"]
STUDY_VALUES = st.one_of(ANY.filter(lambda v: not (isinstance(v, int) and not isinstance(v, bool) and v > 50)),
                         st.just(GRID), st.just({"x_m": [1.0, -1.0], "y_m": [0.0, 0.0], "step_m": 0.1}))


@st.composite
def mutated_study(draw):
    d = json.loads(json.dumps(STUDY))
    for _ in range(draw(st.integers(1, 2))):
        key = draw(st.sampled_from(STUDY_KEYS))
        if key.startswith("engine."):
            d.setdefault("engine", {"name": "analytic"})
        action = draw(st.sampled_from(["set", "set", "delete", "unknown"]))
        _set(d, _typo(key) if action == "unknown" else key, draw(STUDY_VALUES), delete=action == "delete")
    return d


@pytest.mark.slow
@fuzz("study")
@given(mutated_study())
def test_fuzz_study_toml(d):
    COUNT["study"] = COUNT.get("study", 0) + 1
    if isinstance(d.get("engine"), dict) and d["engine"].get("name") == "raytrace":
        d["engine"]["name"] = "raytrace-no"             # never start Mitsuba here
    p = _tmp("study.toml")
    p.write_text(to_toml(d))
    out = p.parent / "out"
    code, _, _ = run(["study", p, "--out", out])
    if code == 0:
        import pyarrow.parquet as pq
        t = pq.read_table(out / "results.parquet").to_pydict()
        ok = np.array(t["ok"], bool)
        assert np.isfinite(np.array(t["x_m"], float)[ok]).all()
        assert np.all(np.abs(np.array(t["z_m"], float)[ok]) < 100)
    else:
        assert not (out / "results.parquet").exists()


# ------------------------------------------------------------------ the three CSV inputs
FIELD = st.one_of(st.sampled_from(["0", "0.3", "-0.2", "30", "nan", "inf", "-inf", "1e309", "", " ", "abc",
                                   "L1", "L2", "L9", "p0", "1,5", '"0.1"', "0x10", "1e-3", "-1e3", "é"]),
                  st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=5))
FORMATS = {
    "poses": (["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg"], ["render", "aparicio2021", "--json", "--poses"]),
    "image-points": (["pose_id", "led", "x_r", "y_r"], ["solve", "aparicio2021", "--image-points"]),
    "data": (["x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg", "led", "px", "py"],
             ["calibrate", "aparicio2021", "--json", "--data"]),
}


def _good_rows(fmt, n, seed):
    """Valid rows of a format (so that the mutations start from a file that works)."""
    sc = q.load_scene("aparicio2021")
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-0.8, 0.8, (n, 2)), np.zeros(n), rng.normal(0, 0.05, (n, 2)), rng.uniform(0, 6, n)]
    if fmt == "poses":
        return [[f"{v:.6g}" for v in (*p[:3], *np.degrees(p[3:]))] for p in P]
    img = project(sc.led_positions, P, sc.calibration.height)
    if fmt == "image-points":
        return [[f"p{i}", lid, repr(float(img[i, k, 0])), repr(float(img[i, k, 1]))]
                for i in range(n) for k, lid in enumerate(sc.led_ids)]
    px, py = q.render(sc, P).ratios()
    return [[*(f"{v:.6g}" for v in (*p[:3], *np.degrees(p[3:]))), lid, repr(float(px[i, k])), repr(float(py[i, k]))]
            for i, p in enumerate(P) for k, lid in enumerate(sc.led_ids)]


@st.composite
def mutated_csv(draw):
    fmt = draw(st.sampled_from(sorted(FORMATS)))
    cols, _ = FORMATS[fmt]
    header = list(cols)
    if draw(st.booleans()):
        header = draw(st.permutations(header))
    if draw(st.integers(0, 4)) == 0:
        header = header[: draw(st.integers(0, len(header)))] + draw(st.lists(st.sampled_from(["q", "x", "led"]),
                                                                             max_size=2))
    rows = _good_rows(fmt, draw(st.integers(1, 3)), draw(st.integers(0, 3)))
    rows = [[r[cols.index(h)] if h in cols else "0" for h in header] for r in rows]
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["field", "field", "drop", "extend", "blank", "empty"]))
        i = draw(st.integers(0, len(rows) - 1)) if rows else 0
        if kind == "field" and rows and rows[i]:
            rows[i][draw(st.integers(0, len(rows[i]) - 1))] = draw(FIELD)
        elif kind == "drop" and rows and rows[i]:
            rows[i].pop()
        elif kind == "extend" and rows:
            rows[i].append(draw(FIELD))
        elif kind == "blank":
            rows.insert(i, [])
        elif kind == "empty":
            rows = []
    text = ",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows)
    enc = draw(st.sampled_from(["utf-8", "utf-8", "utf-8-sig", "latin-1", "utf-16", "bytes"]))
    raw = draw(st.binary(max_size=200)) if enc == "bytes" else text.encode(enc, errors="replace")
    return fmt, raw


@pytest.mark.slow
@fuzz("csv")
@given(mutated_csv())
def test_fuzz_csv_inputs(case):
    COUNT["csv"] = COUNT.get("csv", 0) + 1
    fmt, raw = case
    p = _tmp(f"{fmt}.csv")
    p.write_bytes(raw)
    run([*FORMATS[fmt][1], p])


# ------------------------------------------------------------------ command-line options
TOKENS = ["nan", "inf", "-inf", "-1", "0", "1", "2", "1e309", "1e-300", "abc", "", "999999999999", "-0",
          "2.5", "1e6", "45", "ippe", "lm", "exact", "snr", "none", "physical", "raytrace", "analytic"]
FLAGS = {
    "scene": ["--json"],
    "render": ["--pose", "--poses", "--engine", "--samples", "--bounces", "--cir-bin-s", "--seed", "--json",
               "--out", "--cir", "--paths"],
    "locate": ["--pose", "--algorithm", "--inverse", "--engine", "--json", "--samples"],
    "estimate": ["--pose", "--snr-db", "--noise", "--realizations", "--algorithm", "--ratio-rule", "--json",
                 "--seed", "--plot", "--inverse"],
    "calibrate": ["--simulate", "--snr-db", "--seed", "--json", "--data", "--noise"],
    "solve": ["--image-points", "--algorithm", "--out", "--refine"],
    "report": ["--gamma-deg"],
    "study": ["--workers", "--resume", "--scheduler", "--report"],
    "validate": ["--quick", "--samples", "--gamma-deg", "--algorithm", "--bounces"],
    "design": ["--vary", "--steps", "--realizations", "--snr-db", "--noise", "--linearity", "--mesh"],
    "preview": ["--pose"],
}
NARGS = {"--pose": 6}
SWITCHES = {"--json", "--cir", "--refine", "--resume", "--report", "--quick"}


@st.composite
def cli_argv(draw):
    cmd = draw(st.sampled_from(sorted(FLAGS)))
    argv = [cmd]
    if cmd in ("scene", "render", "locate", "estimate", "calibrate", "solve", "validate", "design", "preview"):
        argv.append(draw(st.sampled_from(["aparicio2021", "aparicio2021-room", "nosuchscene", str(FILE), ""])))
    if cmd == "report":
        argv.append(draw(st.sampled_from([str(WORK), str(FILE), "/nonexistent"])))
    if cmd == "study":
        argv += [draw(st.sampled_from(["quick", "nosuchstudy", str(FILE)])), "--out", str(FILE)]
    if cmd in ("validate", "design", "preview"):
        argv += ["--out", str(FILE)]                 # always refused: these commands must not run here
    for _ in range(draw(st.integers(0, 4))):
        f = draw(st.sampled_from(FLAGS[cmd]))
        argv.append(f)
        if f in SWITCHES:
            continue
        n = NARGS.get(f, 1)
        if draw(st.integers(0, 9)) == 0:
            n = draw(st.integers(0, n + 1))          # a wrong number of values
        if f == "--pose":
            argv += draw(st.lists(st.sampled_from(["0", "0.3", "nan", "1e309", "-5", "x", "3.4"]), min_size=n,
                                  max_size=n))
        elif f in ("--realizations", "--simulate", "--samples", "--paths", "--steps", "--workers"):
            argv += draw(st.lists(st.sampled_from(["nan", "-1", "0", "1", "2", "2.5", "abc", "999999999999",
                                                   "1e6"]), min_size=n, max_size=n))
        else:
            argv += draw(st.lists(st.sampled_from(TOKENS + [str(FILE), str(WORK / "none" / "x.csv")]),
                                  min_size=n, max_size=n))
    if cmd == "estimate" and "--realizations" not in argv:
        argv += ["--realizations", "2"]
    return argv


@fuzz("cli")
@given(cli_argv())
def test_fuzz_cli_options(argv):
    COUNT["cli"] = COUNT.get("cli", 0) + 1
    if "--engine" in argv and "raytrace" in argv:
        argv = [a if a != "raytrace" else "analytic" for a in argv]   # never start Mitsuba here
    if argv[0] in ("render", "locate", "estimate") and "--engine" not in argv:
        argv = [*argv, "--engine", "analytic"]     # nor build light probes (the default in a room)
    run(argv)


# ------------------------------------------------------------------ the budget
def test_fuzz_ran_at_least_1000_cases():
    """Runs last in this file: the generated inputs of this run, by boundary."""
    ran = {k: COUNT.get(k, 0) for k in SHARES}
    if not all(ran.values()):
        pytest.skip(f"not every fuzz test ran in this session: {ran}")
    assert sum(ran.values()) >= 1000, ran
    assert all(ran[k] >= 0.9 * SHARES[k] for k in SHARES), ran
