"""Files named in a scene are resolved once, against the scene's folder, and stored absolute; the
public variant helper ``Scene.replace`` uses the TOML's keys."""
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import qadasim as q
from qadasim.config import REPO_ROOT
from qadasim.errors import SceneError

SCENE_TOML = """
name = "own-folder"
[[leds]]
id = "A"
position_m = [0.0, 0.0, 3.0]
code = 0
pattern = {type = "table", file = "pat.csv"}
"""


@pytest.fixture
def own_folder(tmp_path):
    d = tmp_path / "project"
    d.mkdir()
    shutil.copy(REPO_ROOT / "assets" / "patterns" / "narrow_20deg.csv", d / "pat.csv")
    (d / "scene.toml").write_text(SCENE_TOML)
    return d


def test_relative_pattern_file_renders_from_any_working_directory(own_folder, tmp_path, monkeypatch):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sc = q.load_scene(own_folder / "scene.toml")
    assert Path(sc.leds[0].pattern.file) == (own_folder / "pat.csv").resolve()
    # a pattern 20° wide: straight below, the intensity is the table's peak; far off axis, none
    r = q.render(sc, [[0, 0, 0, 0, 0, 0], [2.5, 0, 0, 0, 0, 0]])
    assert r.power_w[0].sum() > 0 and r.ok[0, 0]
    monkeypatch.chdir(own_folder.parent)
    r2 = q.render(q.load_scene(Path("project") / "scene.toml"), [[0, 0, 0, 0, 0, 0]])
    assert np.array_equal(r.power_w[:1], r2.power_w)


def test_missing_referenced_file_names_the_key(own_folder):
    os.remove(own_folder / "pat.csv")
    with pytest.raises(SceneError, match=r"leds\[0\]\.pattern\.file: pattern file 'pat.csv' not found"):
        q.load_scene(own_folder / "scene.toml")


def test_replace_uses_the_toml_keys():
    sc = q.load_scene("aparicio2021")
    v = sc.replace("receiver.aperture.side_mm", 3.5)
    assert v.receiver.aperture.side == pytest.approx(3.5e-3) and sc.receiver.aperture.side_mm == 2.75
    w = sc.replace({"receiver.window": {"thickness_mm": 0.5}, "leds[1].power_w": 0.25, "room": None})
    assert w.receiver.window.thickness == pytest.approx(5e-4) and w.leds[1].power_w == 0.25
    assert w.replace("receiver.window", None).receiver.window is None


@pytest.mark.parametrize("key, value, why", [
    ("receiver.aperture.side", 3.5, "no key 'side'"),            # the unit suffix is part of the key
    ("receiver.window.thickness_mm", 0.5, "receiver.window is not set"),
    ("leds[9].power_w", 1.0, r"index \[9\] is out of range"),
    ("receiver.aperture.side_mm", -1.0, "receiver.aperture.side_mm"),
    ("receiver..side_mm", 1.0, "not a key path"),
])
def test_replace_errors_name_the_key(key, value, why):
    with pytest.raises(SceneError, match=why):
        q.load_scene("aparicio2021").replace(key, value)
