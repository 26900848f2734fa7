"""Scene files: bundled scenes load; bad ones fail naming the key and the reason."""
import json

import pytest

import qadasim as q
from qadasim.config import SceneError, parse_scene, scene_to_si

BUNDLED = ["aparicio2021", "aparicio2021-room", "aparicio2021-experiment", "aparicio2021-experiment-room"]


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenes_load(name):
    sc = q.load_scene(name)
    assert len(sc.leds) == 4
    d = scene_to_si(sc)
    json.dumps(d)
    assert d["leds"][0]["position"] == [0.6, 0.6, 3.4]
    assert d["receiver"]["aperture"]["side"] == pytest.approx(2.75e-3)


def test_paper_values():
    sc = q.load_scene("aparicio2021")
    assert sc.room is None and sc.calibration.focal_scale == 1 and sc.calibration.height == pytest.approx(2.55e-3)
    room = q.load_scene("aparicio2021-room").room
    assert room.size_m == (2.0, 2.0, 3.4)
    assert room.materials.walls.reflectance == 0.8 and room.materials.floor.reflectance == 0.3
    c = q.load_scene("aparicio2021-experiment").calibration
    assert (c.focal_scale, c.skew_rad, c.center_mm) == (1.25, 0.1, (0.055, -0.035))


def _base():
    return q.load_scene("aparicio2021").model_dump(mode="json")


@pytest.mark.parametrize("mutate, key, why", [
    (lambda d: d["leds"][1].update(positon_m=[0, 0, 3]), "leds[1].positon_m", "unknown key"),
    (lambda d: d["leds"][0].pop("code"), "leds[0].code", "missing"),
    (lambda d: d["leds"][2].update(position_m=[0, 0]), "leds[2].position_m", ""),
    (lambda d: d["leds"][3].update(power_w=-1), "leds[3].power_w", "greater than 0"),
    (lambda d: d["leds"][1].update(id="L1"), "leds", "duplicate id"),
    (lambda d: d["leds"][1].update(code=0), "leds", "share a code"),
    (lambda d: d["receiver"]["aperture"].update(side_mm="wide"), "receiver.aperture.side_mm", "number"),
    (lambda d: d["receiver"].update(type="camera"), "receiver", ""),
    (lambda d: d["leds"][0].update(pattern={"type": "table", "file": "nope.csv"}), "leds[0].pattern.file", "not found"),
    (lambda d: d.update(room={"kind": "box", "size_m": [1, 1, 3]}), "leds[0].position_m", "outside the room"),
    (lambda d: d["receiver"]["aperture"].update(thickness_mm=6), "receiver.aperture", "reach the diode"),
    (lambda d: d["signal"]["code"].update(length=100), "signal.code.length", ""),
])
def test_bad_scene_names_key(mutate, key, why):
    d = _base()
    mutate(d)
    with pytest.raises(SceneError) as e:
        parse_scene(d, "bad.toml")
    msg = str(e.value)
    assert key in msg and why in msg, msg


def test_bad_files(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        q.load_scene(tmp_path / "missing.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[[leds]\nid = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        q.load_scene(p)
