"""Valid input refused or work lost (issue 23, item 3): a study's probes file is found next to the
study file (like its scene), an unusable probe cache folder is refused before any probes are
traced, and a design sweep that changes nothing is refused before any work."""
import numpy as np
import pytest

import qadasim as q
from qadasim.analysis.design import DesignOptions, check_design, parse_vary, run_design
from qadasim.config import HybridOptions
from qadasim.engines import probes as probes_mod
from qadasim.engines.probes import ProbeError, ProbeSet, get_probes, load_probes, probe_grid, probe_identity
from qadasim.errors import InputError
from qadasim.study import load_study

from robustkit import assert_one_line_error, bundled_scene, set_key, to_toml

TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)

STUDY = """name = "s"
scene = "scene.toml"
realizations = 1
[poses]
points_m = [[0.1, 0.2, 0.0]]
[engine]
name = "hybrid"
probes = "p.npz"
probe_step_m = 0.5
directions = 32
degree = 8
replicas = 2
"""


def _tiny_probes(sc) -> ProbeSet:
    o = HybridOptions(**TINY)
    xs, ys = probe_grid(sc, o)
    S = (o.degree + 1) ** 2
    c = np.zeros((2, 1, len(ys), len(xs), len(sc.leds), S), np.float32)
    return ProbeSet(xs=xs, ys=ys, zs=np.array([0.0]), degree=o.degree, coeffs=c, led_ids=sc.led_ids,
                    identity=probe_identity(sc, o), meta={"scene": sc.name})


# ------------------------------------------------------------------ a study's probes file
def test_study_probes_relative_to_the_study_file(tmp_path, monkeypatch):
    folder, elsewhere = tmp_path / "study", tmp_path / "elsewhere"
    folder.mkdir(), elsewhere.mkdir()
    (folder / "scene.toml").write_text(to_toml(bundled_scene("aparicio2021-room")))
    sc = q.load_scene(folder / "scene.toml")
    _tiny_probes(sc).save(folder / "p.npz")
    (folder / "study.toml").write_text(STUDY)
    (elsewhere / "p.npz").write_text("not the study's file")   # the working directory's is not it
    monkeypatch.chdir(elsewhere)
    st, scene, _, _ = load_study(folder / "study.toml")
    path = st.engine.options().probes
    assert path == str((folder / "p.npz").resolve())
    assert load_probes(path).key == probe_identity(scene, st.engine.options())["key"]


# ------------------------------------------------------------------ the probe cache folder
def _no_tracing(*a, **k):
    raise AssertionError("probes were traced before the cache folder was checked")


@pytest.mark.parametrize("make", ["file", "under_a_file"])
def test_unusable_probe_cache_before_tracing(tmp_path, monkeypatch, make):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(blocker if make == "file" else blocker / "probes"))
    monkeypatch.setattr(probes_mod, "build", _no_tracing)
    with pytest.raises(ProbeError) as e:
        get_probes(q.load_scene("aparicio2021-room"), HybridOptions(**TINY), log=lambda m: None)
    msg = str(e.value)
    assert msg.startswith("QADASIM_PROBES_DIR=") and "\n" not in msg, msg


def test_unusable_probe_cache_cli(tmp_path, monkeypatch, cli):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(blocker))
    monkeypatch.setattr(probes_mod, "build", _no_tracing)
    assert_one_line_error(cli("probes", "build", "aparicio2021-room", "--probe-step-m", 0.5, "--directions", 32,
                              "--degree", 8, "--replicas", 2), "probes", "QADASIM_PROBES_DIR", "not a folder")


def test_usable_probe_cache_is_made(tmp_path, monkeypatch):
    d = tmp_path / "new" / "probes"
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(d))
    assert probes_mod.check_cache_dir() == d and d.is_dir() and not list(d.iterdir())


# ------------------------------------------------------------------ a design sweep that changes nothing
def test_hood_side_without_a_hood_cli(tmp_path, cli):
    out = tmp_path / "D"
    assert_one_line_error(cli("design", "aparicio2021", "--vary", "hood.inner_side=5..9mm", "--out", out),
                          "design", "--vary hood.inner_side", "no hood", "changes nothing")
    assert not out.exists()


def test_hood_side_without_a_hood_api():
    opts = DesignOptions(vary=[parse_vary("hood.inner_side=5..9mm")])
    with pytest.raises(InputError, match="vary: hood.inner_side: .*changes nothing"):
        run_design("aparicio2021", opts)


def test_hood_side_with_a_hood_is_a_sweep():
    """A black hood cuts light from h·|t| = (s − l)/2: its inner side s matters once it has a height."""
    sc = q.load_scene("aparicio2021")
    check_design(sc.replace("receiver.hood.height_mm", 3.0), DesignOptions(vary=[parse_vary("hood.inner_side=5..9mm")]))
    check_design(sc, DesignOptions(vary=[parse_vary("hood.inner_side=5..9mm"), parse_vary("hood.height=0..3mm")]))
