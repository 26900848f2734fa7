"""A name that becomes a file name (a scene's, in the probe cache and the preview pictures) keeps the
file inside its folder and short enough: ``../escaped/probe``, a NUL or a 300-character name is
neither a file written elsewhere nor a ValueError or ``OSError: File name too long`` (issue 23.2)."""
import json

import pytest

import qadasim as q
from qadasim.config import HybridOptions, file_stem
from qadasim.config.paths import MAX_STEM_BYTES
from qadasim.engines.probes import get_probes, load_probes, plane_path, probe_identity
from qadasim.report.preview import preview_paths

from robustkit import bundled_scene, to_toml
from test_probe_files import FLAGS, TINY, _probes

NAMES = ["../escaped/probe", "/etc/passwd", "a\x00b", "x" * 300, "ü" * 200, "..", ".", "", ".hidden", "a\\b",
         "C:\\temp", "room [v2]*?", "tab\tnew\nline", "\ud800lone"]


@pytest.mark.parametrize("name", NAMES)
def test_file_stem_is_one_short_safe_component(name, tmp_path):
    s = file_stem(name)
    assert s and len(s.encode()) <= MAX_STEM_BYTES and s not in (".", "..") and not s.startswith(".")
    assert not any(c in s for c in '/\\\x00\n\t*?[]:')
    assert (tmp_path / f"{s}-key-z+0.000000.npz").parent == tmp_path
    (tmp_path / f"{s}_p12_diode.png").write_bytes(b"")          # a real file name on this system


def test_file_stem_keeps_plain_names_and_keeps_names_apart():
    assert file_stem("aparicio2021-room") == "aparicio2021-room"
    assert file_stem("büro 2.OG") == "büro 2.OG"
    stems = {file_stem(n) for n in ["a/b", "a_b", "a\\b", "a:b", "x" * 300, "x" * 301]}
    assert len(stems) == 6


def _named(tmp_path, name):
    d = bundled_scene("aparicio2021-room") | {"name": name}
    p = tmp_path / "named.toml"
    p.write_text(to_toml(d), encoding="utf-8")
    return p


@pytest.fixture
def fake_build(monkeypatch):
    """The probe builder stands in (no ray tracer): probes of the right identity and shape."""
    def build(scene, opts, heights, identity=None):
        return _probes(scene)
    monkeypatch.setattr("qadasim.engines.probes.build", build)


@pytest.mark.parametrize("name", ["../escaped/probe", "a\x00b", "x" * 300])
def test_probes_build_writes_inside_the_probe_cache(tmp_path, monkeypatch, cli, fake_build, name):
    cache = tmp_path / "work" / "cache" / "probes"
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(cache))
    code, out, err = cli("probes", "build", _named(tmp_path, name), *FLAGS, "--json", "-q")
    assert code == 0, err
    files = [p for p in (tmp_path / "work").rglob("*") if p.is_file()]
    assert len(files) == 1 and files[0].parent == cache, files
    assert len(files[0].name.encode()) < 255
    assert not (tmp_path / "work" / "cache" / "escaped").exists()
    sc = q.load_scene(_named(tmp_path, name))
    assert files[0] == plane_path(sc, probe_identity(sc, HybridOptions(**TINY)), 0.0)
    assert load_probes(files[0]).led_ids == sc.led_ids
    ps = get_probes(sc, HybridOptions(**TINY), log=pytest.fail)       # found again in the cache: no rebuild
    assert ps.key == json.loads(out)["key"]


@pytest.mark.parametrize("name", ["../escaped/probe", "a\x00b", "x" * 300])
def test_preview_pictures_stay_in_the_out_folder(tmp_path, name):
    sc = q.load_scene(_named(tmp_path, name))
    for n in (1, 3):
        for p in preview_paths(sc, tmp_path / "out", n, n - 1):
            assert p.parent == tmp_path / "out" and len(p.name.encode()) < 255 and p.name.endswith(".png")
    assert preview_paths(q.load_scene("aparicio2021-room"), tmp_path, 2, 1)[0].name == "aparicio2021-room_p1_room.png"
