"""Furniture without mesh files and windows on the walls (issue 21, part 1): ``[[room.boxes]]`` and
``[[room.surfaces]]`` checked where the scene is read (one line naming the key), a box's inside and
its blocking of a line of sight against computations that do not use its code, and every reader
of the room's furniture (the scene's words and JSON, the engine choice, the design's refusal)
seeing them."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import qadasim as q
from qadasim.cli import main
from qadasim.config import Box

#: a 4 × 3 × 2.8 m room from its corner, one LED
ROOM = '''name = "t"
description = "t"
[[leds]]
id = "L1"
position_m = [2.0, 1.5, 2.8]
code = 0
[receiver]
type = "qada"
[room]
kind = "box"
size_m = [4.0, 3.0, 2.8]
center_m = [2.0, 1.5]
'''


def _box(center, size, yaw=0.0, extra=""):
    return (f"[[room.boxes]]\ncenter_m = {list(center)}\nsize_m = {list(size)}\nyaw_deg = {yaw}\n"
            'material = { bsdf = "diffuse", reflectance = 0.5 }\n' + extra)


def _surface(face, center, size):
    return (f'[[room.surfaces]]\nface = "{face}"\ncenter_m = {list(center)}\nsize_m = {list(size)}\n'
            'material = { bsdf = "diffuse", reflectance = 0.0 }\n')


def _scene_cli(tmp_path, capsys, body: str, *flags):
    p = tmp_path / "s.toml"
    p.write_text(ROOM + body)
    try:
        code = main(["scene", str(p), *flags])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("body", [
    _box((1.0, 1.0, 0.375), (1.4, 0.7, 0.75), 30.0),                       # a turned desk on the floor
    _box((3.5, 2.75, 0.9), (1.0, 0.5, 1.8)),                                # a cabinet flush with two walls
    _box((3.5, 2.7505, 0.9), (1.0, 0.5, 1.8)),                              # 0.5 mm into a wall: rounding
    _box((2.0, 0.4, 2.0), (0.8, 0.4, 0.6), 90.0),                           # a wall cabinet, turned (it floats)
    _box((2.0, 1.5, 1.4), (0.1, 0.1, 2.8)),                                 # a pillar, floor to ceiling
    _surface("wall_xmin", (1.5, 1.5), (1.2, 1.0)) + _surface("wall_ymax", (3.55, 1.0), (0.9, 2.0))
    + _surface("floor", (2.0, 1.5), (4.0, 3.0)) + _surface("ceiling", (1.0, 1.0), (0.5, 0.5)),
])
def test_furniture_and_windows_inside_the_room_load(tmp_path, capsys, body):
    code, out, err = _scene_cli(tmp_path, capsys, body)
    assert code == 0 and err == "", err
    assert ("box 0" in out) or ("surface 0" in out)


@pytest.mark.parametrize("body, needles", [
    (_box((4.5, 1.0, 0.5), (0.5, 0.5, 1.0)), ["room.boxes[0].center_m", "outside the room box"]),
    (_box((1, 1, 0.5), (0.5, 0.5, 1.0)) + _box((3.8, 1.0, 0.5), (0.6, 0.5, 1.0)),
     ["room.boxes[1].size_m", "0.1 m through the room's wall_xmax", "x = 4 m"]),
    (_box((3.45, 1.5, 0.5), (1.0, 1.0, 1.0), 45.0),                           # fits unturned, not turned 45°
     ["room.boxes[0].size_m", "through the room's wall_xmax", "yaw_deg 45"]),
    (_box((1.0, 1.0, 0.3), (0.5, 0.5, 1.0)), ["room.boxes[0].size_m", "through the room's floor (z = 0 m)"]),
    (_box((1.0, 1.0, 2.6), (0.5, 0.5, 1.0)), ["room.boxes[0].size_m", "through the room's ceiling"]),
    (_box((1.0, 1.0, 0.5), (0.5, 0.0, 1.0)), ["room.boxes[0].size_m", "every edge must be > 0"]),
    (_box((1.0, 1.0, 0.5), (0.5, -1.0, 1.0)), ["room.boxes[0].size_m", "every edge must be > 0"]),
    (_box((1.0, 1.0, 0.5), (0.5, 1.0)), ["room.boxes[0].size_m"]),
    ("[[room.boxes]]\ncenter_m = [1.0, 1.0, 0.5]\n", ["room.boxes[0].size_m", "required key is missing"]),
    (_box((1.0, 1.0, 0.5), (0.5, 0.5, 1.0), extra="colour = 'red'\n"), ["room.boxes[0].colour", "unknown key"]),
    (_surface("wall_xmin", (2.8, 1.5), (1.0, 1.0)), ["room.surfaces[0].center_m", "beyond its face wall_xmin",
                                                     "y 2.3 … 3.3 m", "(y, z) in world coordinates"]),
    (_surface("wall_ymin", (2.0, 2.5), (1.0, 1.0)), ["room.surfaces[0].center_m", "z 2 … 3 m"]),
    (_surface("north", (1.0, 1.0), (1.0, 1.0)), ["room.surfaces[0].face", "wall_xmin"]),
    (_surface("floor", (1.0, 1.0), (0.0, 1.0)), ["room.surfaces[0].size_m", "both sides must be > 0"]),
    # a ceiling tile over a ceiling LED would hide it from the room (measured: no direct light at all)
    (_surface("ceiling", (2.0, 1.5), (1.0, 1.0)), ["room.surfaces[0]: it covers LED 'L1' at [2.0, 1.5, 2.8] m"]),
])
def test_furniture_outside_the_room_or_through_a_wall_is_one_line(tmp_path, capsys, body, needles):
    code, _, err = _scene_cli(tmp_path, capsys, body)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("qadasim scene: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_the_resolved_scene_carries_them_in_si(tmp_path, capsys):
    code, out, _ = _scene_cli(tmp_path, capsys, _box((1.0, 1.0, 0.375), (1.4, 0.7, 0.75), 30.0, 'name = "desk"\n')
                              + _surface("wall_xmin", (1.5, 1.5), (1.2, 1.0)), "--json")
    room = json.loads(out)["room"]
    assert code == 0
    assert room["boxes"] == [{"name": "desk", "center": [1.0, 1.0, 0.375], "size": [1.4, 0.7, 0.75],
                              "yaw": pytest.approx(math.pi / 6), "material": room["boxes"][0]["material"]}]
    assert room["surfaces"][0] | {"material": None} == {"name": "", "face": "wall_xmin", "center": [1.5, 1.5],
                                                        "size": [1.2, 1.0], "material": None}


def _turned(rng, n=20000):
    """A turned box and points around it drawn in its own frame (u: box coordinates), with the
    points that lie within 1 µm of a face left out (rounding decides those)."""
    b = Box(center_m=(1.2, 0.8, 0.9), size_m=(1.0, 0.5, 1.8), yaw_deg=-37.0)
    h = np.array(b.size_m) / 2
    u = rng.uniform(-1.3 * h, 1.3 * h, (n, 3))
    keep = np.all(np.abs(np.abs(u) - h) > 1e-6, axis=1)
    u = u[keep]
    a = math.radians(b.yaw_deg)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    return b, u, u @ R.T + np.array(b.center_m)


def test_a_turned_box_holds_what_its_own_frame_says():
    b, u, p = _turned(np.random.default_rng(4))
    want = np.all(np.abs(u) < np.array(b.size_m) / 2, axis=1)
    assert 0.2 < want.mean() < 0.8
    np.testing.assert_array_equal(b.contains(p), want)
    lo, hi = b.bounds()
    assert np.all(p[want] >= lo) and np.all(p[want] <= hi)
    # the corners' box: the turned footprint's extent, |cos| a/2 + |sin| b/2 about the centre
    a = math.radians(b.yaw_deg)
    ext = [abs(math.cos(a)) * 0.5 + abs(math.sin(a)) * 0.25, abs(math.sin(a)) * 0.5 + abs(math.cos(a)) * 0.25, 0.9]
    np.testing.assert_allclose(hi - lo, 2 * np.array(ext), rtol=1e-12)


def test_a_turned_box_blocks_the_segments_that_pass_through_it(tmp_path):
    """Against segments sampled at 4001 points each (a segment that only grazes the box within a
    sampling step is left out)."""
    import trimesh

    rng = np.random.default_rng(5)
    b, _, a = _turned(rng, 600)
    _, _, c = _turned(rng, 600)
    n = min(len(a), len(c))
    a, c = a[:n], c[:n]
    s = np.linspace(0, 1, 4001)
    pts = a[:, None] + s[None, :, None] * (c - a)[:, None]
    hits = b.contains(pts.reshape(-1, 3)).reshape(n, -1)
    # how deep the sampled segment goes inside (negative: its nearest miss) in the box frame
    depth = (np.array(b.size_m) / 2 - np.abs(b.local(pts.reshape(-1, 3)))).min(axis=1).reshape(n, -1).max(axis=1)
    sure = np.abs(depth) > np.linalg.norm(c - a, axis=1) / 4000
    got = b.blocks(a, c)
    np.testing.assert_array_equal(got[sure], hits.any(axis=1)[sure])
    assert 0.2 < got.mean() < 0.95 and sure.mean() > 0.95
    # and the same as the turned box written as a closed mesh (the meshes' own inside test)
    from qadasim.config.files import mesh_contains

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = b.rotation, b.center_m
    trimesh.creation.box(extents=b.size_m, transform=T).export(tmp_path / "box.ply")
    q_ = rng.uniform([0.3, -0.2, -0.2], [2.1, 1.8, 2.0], (3000, 3))
    np.testing.assert_array_equal(b.contains(q_), mesh_contains(str(tmp_path / "box.ply"), q_))


def test_every_reader_of_the_furniture_sees_boxes_and_windows():
    from qadasim.analysis.design.multipath import unprobed_reason
    from qadasim.engines.invariant import largest_reflectance
    from qadasim.engines.plugins import resolve_engine

    empty = q.load_scene("aparicio2021-room")
    boxed = empty.replace("room.boxes", [{"name": "shelf", "center_m": [0.3, -0.4, 1.2], "size_m": [0.6, 0.4, 0.3],
                                          "yaw_deg": 25.0, "material": {"reflectance": 0.95}}])
    window = empty.replace("room.surfaces", [{"face": "wall_xmin", "center_m": [0.0, 1.5], "size_m": [1.0, 1.0]}])
    assert resolve_engine("auto", empty) == "hybrid"
    assert resolve_engine("auto", boxed) == resolve_engine("auto", window) == "raytrace"     # probes cannot
    assert not boxed.room.diffuse_box and not window.room.diffuse_box
    assert "1 piece(s) of furniture" in unprobed_reason(boxed)
    assert "1 window(s) or door(s)" in unprobed_reason(window)
    assert largest_reflectance(boxed) == 0.95
    inside = np.array([[0.3, -0.4, 1.2], [0.45, -0.3, 1.3], [0.3, -0.4, 1.4], [0.0, 0.0, 0.5]])
    np.testing.assert_array_equal(boxed.room.free(inside), [False, False, True, True])
    leds = boxed.led_positions
    sh = boxed.room.shadowed(np.array([[0.3, -0.4, 0.5]]), leds)
    assert sh.any() and not sh.all()
