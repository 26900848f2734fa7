"""Engine options: one model, one default per option, used by every entry point; unknown or
inapplicable options are errors naming the option."""
import numpy as np
import pytest

import qadasim as q
from qadasim.analysis.design import DesignOptions
from qadasim.analysis.validate import QUICK_RAYTRACE, ValidateOptions
from qadasim.cli import build_parser
from qadasim.cli.common import CLIError, engine_from_args, flag_fields
from qadasim.config import HybridOptions, RaytraceOptions
from qadasim.engines import engine_options
from qadasim.errors import OptionsError, StudyError
from qadasim.study.spec import parse_study

PHYSICS = [k for k in RaytraceOptions.model_fields if k != "progress"]
HYBRID = [k for k in HybridOptions.model_fields if k != "progress"]


def _cli(*argv):
    return build_parser().parse_args(list(argv))


def _study(engine: dict):
    data = {"name": "s", "scene": "aparicio2021-room", "poses": {"points_m": [[0, 0, 0.01]]},
            "algorithms": ["lm"], "engine": engine}
    return parse_study(data)[0]


def test_every_entry_point_has_the_same_defaults():
    ref = RaytraceOptions()
    got = {
        "render CLI": engine_from_args(_cli("render", "s", "--engine", "raytrace", "--pose", *"000000")),
        "estimate CLI": engine_from_args(_cli("estimate", "s", "--engine", "raytrace", "--pose", *"000000")),
        "validate CLI": engine_from_args(_cli("validate", "s", "--out", "o"), "raytrace"),
        "design CLI": engine_from_args(_cli("design", "s", "--out", "o"), "raytrace"),
        "study": _study({"name": "raytrace"}).engine.options(),
        "validate API": ValidateOptions().raytrace_options(),
        "design API": DesignOptions().engine,
        "engine_options": engine_options("raytrace"),
    }
    for where, o in got.items():
        for k in PHYSICS:
            assert getattr(o, k) == getattr(ref, k), (where, k)
    # the one default that depends on the scene: no reflections in free space, all orders in a room
    assert ref.bounces is None and ref.resolved_bounces(False) == 0 and ref.resolved_bounces(True) == "all"


def test_quick_validation_is_a_stated_preset_over_the_defaults():
    o = ValidateOptions(quick=True).raytrace_options()
    assert {k: getattr(o, k) for k in QUICK_RAYTRACE} == QUICK_RAYTRACE
    assert ValidateOptions(quick=True, engine=RaytraceOptions(samples=8192)).raytrace_options().samples == 8192


def test_every_option_has_one_flag_in_every_command():
    for cmd in (["render", "s"], ["locate", "s"], ["estimate", "s"], ["validate", "s", "--out", "o"],
                ["design", "s", "--out", "o"]):
        args = _cli(*cmd)
        assert all(hasattr(args, k) and getattr(args, k) is None for k in flag_fields()), cmd
    assert set(flag_fields()) == set(PHYSICS) | set(HYBRID)


def test_hybrid_flags_reach_the_hybrid_options_and_are_refused_elsewhere():
    args = _cli("render", "s", "--engine", "hybrid", "--pose", *"000000", "--degree", "8", "--probe-heights-m",
                "0", "0.5", "--seed", "3")
    o = engine_from_args(args)
    assert isinstance(o, HybridOptions) and o.degree == 8 and o.probe_heights_m == (0.0, 0.5) and o.seed == 3
    with pytest.raises(CLIError, match="^--paths: only meaningful with --engine raytrace$"):
        engine_from_args(_cli("render", "s", "--engine", "hybrid", "--pose", *"000000", "--paths", "9"))
    with pytest.raises(CLIError, match="^--degree: only meaningful with --engine hybrid$"):
        engine_from_args(_cli("render", "s", "--engine", "raytrace", "--pose", *"000000", "--degree", "9"))
    with pytest.raises(CLIError, match="^--samples: only meaningful with --engine raytrace or hybrid$"):
        engine_from_args(_cli("render", "s", "--pose", *"000000", "--samples", "9"))


def test_probe_directions_must_resolve_the_degree():
    """n Gauss-Legendre rings and 2n azimuths project harmonics up to degree n − 1 exactly: fewer
    directions than degree + 1 is refused naming the option, before any tracing (it was a
    ValueError deep in the projection)."""
    assert engine_options("hybrid", degree=32, directions=33).degree == 32
    with pytest.raises(OptionsError, match=r"^directions: must exceed the degree \(32\)"):
        engine_options("hybrid", degree=32, directions=32)
    with pytest.raises(OptionsError, match=r"^directions: must exceed the degree \(16\)"):
        engine_options("hybrid", directions=16)


@pytest.mark.parametrize("kw, name", [({"bogus": 1}, "bogus"), ({"samples": 1}, "samples"),
                                      ({"bounces": -1}, "bounces"), ({"cir_bin_s": 0.0}, "cir_bin_s"),
                                      ({"samples": 2.5}, "samples"), ({"source": "laser"}, "source")])
def test_bad_raytrace_options_name_the_option(kw, name):
    with pytest.raises(OptionsError, match=f"^{name}"):
        engine_options("raytrace", **kw)


def test_the_analytic_engine_rejects_raytrace_options():
    with pytest.raises(OptionsError, match="samples: not an option of the analytic engine"):
        q.render("aparicio2021", np.zeros((1, 6)), samples=4096)
    with pytest.raises(OptionsError, match="bogus"):
        q.render("aparicio2021", np.zeros((1, 6)), engine="raytrace", bogus=1)
    with pytest.raises(OptionsError, match="engine: unknown engine"):
        q.render("aparicio2021", np.zeros((1, 6)), engine="magic")


def test_study_engine_tables_use_the_same_model():
    assert _study({"name": "raytrace", "bounces": 2, "samples": 4096}).engine.options().samples == 4096
    for bad, name in (({"name": "raytrace", "samplez": 3}, "samplez"), ({"name": "analytic", "bounces": 3}, "bounces"),
                      ({"name": "raytrace", "seed": 3}, "seed"), ({"name": "raytrace", "paths": 0}, "paths")):
        with pytest.raises(StudyError, match=name):
            _study(bad)


def test_cli_flag_errors_name_the_flag():
    with pytest.raises(q.InputError, match="--cir-bin-s"):
        engine_from_args(_cli("render", "s", "--engine", "raytrace", "--cir-bin-s", "0"))
    with pytest.raises(q.InputError, match="--samples: only meaningful with --engine raytrace"):
        engine_from_args(_cli("render", "s", "--samples", "4096"))
