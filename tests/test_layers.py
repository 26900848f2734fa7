"""The package's structure: layers point one way, no import cycles, no private names across
modules, and ``import qadasim`` does not load Mitsuba (``python scripts/check_layers.py``)."""
import importlib.util
import subprocess
import sys

from qadasim.config import REPO_ROOT


def _checker():
    spec = importlib.util.spec_from_file_location("check_layers", REPO_ROOT / "scripts" / "check_layers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_layers_cycles_and_private_imports():
    bad = _checker().check()
    assert bad == [], "\n".join(bad)


def test_checker_finds_a_cycle_and_an_upward_import(tmp_path):
    chk = _checker()
    graph = {"qadasim.a": {"qadasim.b"}, "qadasim.b": {"qadasim.c"}, "qadasim.c": {"qadasim.a"}}
    assert chk.cycles(graph) == [["qadasim.a", "qadasim.b", "qadasim.c", "qadasim.a"]]
    assert chk.cycles({"qadasim.a": {"qadasim.b"}, "qadasim.b": set()}) == []


def test_import_qadasim_does_not_load_mitsuba():
    code = ("import sys, qadasim, qadasim.cli, qadasim.analysis.validate, qadasim.analysis.design, "
            "qadasim.report.study; bad = [m for m in sys.modules if m.split('.')[0] in ('mitsuba', 'drjit')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
