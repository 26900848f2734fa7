"""Scenes written as TOML read back (by the standard library's parser) into equal scenes."""
from __future__ import annotations

import tomllib

import pytest

from qadasim.config import load_scene
from qadasim.config.dump import dumps, scene_toml
from qadasim.config.load import bundled


def _data(scene):
    d = scene.model_dump(mode="json")
    d["calibration"].pop("derived", None)
    return d


@pytest.mark.parametrize("name", sorted(p.stem for p in bundled("scenes").glob("*.toml")))
def test_every_bundled_scene_round_trips(name, tmp_path):
    s = load_scene(name)
    f = tmp_path / "s.toml"
    f.write_text(scene_toml(s, "a header\nof two lines"))
    assert f.read_text().startswith("# a header\n# of two lines\n")
    assert _data(load_scene(f)) == _data(s)


def test_dumps_writes_what_tomllib_reads():
    data = {"a": 1, "b": -2.5e-300, "c": "quote \" and ünïcode\n", "d": [1.0, 2.0], "e": True,
            "t": {"x": [0.0, 1.0], "u": {"deep": "yes"}}, "arr": [{"k": 1, "sub": {"m": 2}}, {"k": 2}],
            "weird key": 3, "none": None}
    back = tomllib.loads(dumps(data))
    assert back == {k: v for k, v in data.items() if v is not None}
