"""The JSON each analysis writes keeps its schema: summary.json (validate), design.json and
apertures.json (design), twin.json and reproduce.json, as key trees (every path and the JSON types
seen there) recorded in tests/analysis/data/*.keys from the code before the results became typed.

A key tree's paths are ``$["key"]…`` with ``[*]`` for any list element; a path's types are those
of every value found there (``object``, ``array``, ``string``, ``integer``, ``number``, ``boolean``,
``null``). Values are compared elsewhere (``scripts/golden.py``); here only the shape.

Record the trees again (only when a schema change is intended)::

    PYTHONPATH=. python tests/analysis/test_schemas.py record
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"

#: coarse ray tracer and light probes (seconds), as in the analyses' own tests
RT = dict(samples=1024, paths=64)
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


def _validate(out: Path, scene: str, raytrace: bool = True, **engine) -> Path:
    from qadasim.analysis.validate import ValidateOptions, run_validation
    from qadasim.config import RaytraceOptions
    from qadasim.report.validate import write_validation

    opts = ValidateOptions(quick=True, gammas_deg=(0.0,), raytrace=raytrace, engine=RaytraceOptions(**(RT | engine)))
    write_validation(run_validation(scene, opts), out)
    return out / "summary.json"


def _design(out: Path, scene: str, vary: list[str], **kw) -> Path:
    from qadasim.analysis.design import DesignOptions, parse_vary, run_design
    from qadasim.report.design import write_design

    write_design(run_design(scene, DesignOptions(vary=[parse_vary(v) for v in vary], steps=2, quick=True, **kw)), out)
    return out / "design.json"


def _apertures(out: Path) -> Path:
    from qadasim.analysis.design import DesignOptions, compare_apertures
    from qadasim.config import REPO_ROOT, RaytraceOptions, load_scene
    from qadasim.report.design import write_apertures

    scene = load_scene("aparicio2021")
    opts = DesignOptions(quick=True, gammas_deg=(0.0,), realizations=2, engine=RaytraceOptions(samples=1024))
    write_apertures(compare_apertures(scene, [str(REPO_ROOT / "assets/apertures/round_d2p75_thin.ply")], opts,
                                      n_sweep=21), out, scene.name)
    return out / "apertures.json"


def _twin(out: Path) -> Path:
    from qadasim.analysis.twin import TwinOptions, run_twin
    from qadasim.config import RaytraceOptions
    from qadasim.report.twin import write_twin

    opts = TwinOptions(reflectances=(0.5,), bounces=3, calibration_step_m=0.9, realizations=4, geometry_in_room=False,
                       engine=RaytraceOptions(samples=4096, paths=256))
    write_twin(run_twin("aparicio2021-experiment-room", opts), out)
    return out / "twin.json"


def _reproduce(out: Path) -> Path:
    from qadasim.report.reproduce import write_reproduce
    from qadasim.study.reproduce import ReproduceOptions, run_reproduce

    write_reproduce(run_reproduce(out, ReproduceOptions(references=("sum",), realizations=2, quick=True)), out,
                    figures=False)
    return out / "report" / "reproduce.json"


def _hybrid():
    from qadasim.config import HybridOptions

    return HybridOptions(**TINY)


#: name → (writes the file into a folder and returns it, needs the ray tracer)
CASES = {
    "validate_analytic": (lambda o: _validate(o, "aparicio2021", raytrace=False), False),
    "validate_free": (lambda o: _validate(o, "aparicio2021"), True),
    "validate_room": (lambda o: _validate(o, "aparicio2021-room", bounces=2), True),
    "validate_room_all": (lambda o: _validate(o, "aparicio2021-room", bounces="all"), True),
    "design_grid": (lambda o: _design(o, "aparicio2021", ["aperture.thickness=0.5..2.5mm", "aperture.height=1..3mm"],
                                      realizations=2), False),
    "design_room": (lambda o: _design(o, "aparicio2021-room", ["hood.height=0..3mm"], realizations=2,
                                      probes=_hybrid()), True),
    "apertures": (_apertures, True),
    "twin": (_twin, True),
    "reproduce": (_reproduce, False),
}


def json_type(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    return {dict: "object", list: "array", str: "string", int: "integer", float: "number"}[type(v)]


def key_tree(obj) -> dict[str, list[str]]:
    """Every path of ``obj`` (``$["a"][*]["b"]``) → the sorted JSON types found there."""
    out: dict[str, set[str]] = {}

    def walk(v, path):
        out.setdefault(path, set()).add(json_type(v))
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{path}[{json.dumps(k, ensure_ascii=False)}]")
        elif isinstance(v, list):
            for x in v:
                walk(x, f"{path}[*]")

    walk(obj, "$")
    return {k: sorted(v) for k, v in sorted(out.items())}


def _text(tree: dict[str, list[str]]) -> str:
    return "".join(f"{k}\t{','.join(v)}\n" for k, v in tree.items())


def _read(name: str) -> dict[str, list[str]]:
    rows = (line.split("\t") for line in (DATA / f"{name}.keys").read_text(encoding="utf-8").splitlines())
    return {k: v.split(",") for k, v in rows}


def _raytracer() -> str | None:
    """Why the ray tracer cannot run here (None: it can)."""
    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        return str(e)
    return None


#: the cases that trace rooms or run whole analyses (CI runs them; -m "not slow" skips them)
HEAVY = {"validate_analytic", "validate_free", "validate_room", "validate_room_all", "design_grid", "design_room", "twin"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in HEAVY else n for n in CASES])
def test_json_keeps_its_schema(name, tmp_path, monkeypatch):
    make, needs_rt = CASES[name]
    if needs_rt and (why := _raytracer()):
        pytest.skip(f"ray tracer unavailable: {why}")
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))      # probes built, as when recorded
    got = key_tree(json.loads(make(tmp_path / "out").read_text()))
    want = _read(name)
    assert [k for k in want if k not in got] == [], "paths gone"
    assert [k for k in got if k not in want] == [], "paths new"
    assert {k: v for k, v in got.items() if v != want[k]} == {}, "types changed"


if __name__ == "__main__" and sys.argv[1:] == ["record"]:
    import os
    import tempfile

    DATA.mkdir(exist_ok=True)
    for name, (make, _) in CASES.items():
        with tempfile.TemporaryDirectory() as d:
            os.environ["QADASIM_PROBES_DIR"] = str(Path(d) / "probes")
            (DATA / f"{name}.keys").write_text(_text(key_tree(json.loads(make(Path(d) / "out").read_text()))),
                                               encoding="utf-8")
        print(name, flush=True)
