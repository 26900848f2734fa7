"""Room XML is parsed at load (issue 23, groups 7 and 14): what Mitsuba's parser refused only at
render time (a RuntimeError traceback) is one line naming the file and the fault when the scene is
loaded; what the light check cannot see is caught by a guarded Mitsuba load at render; an open room
is a warning at load and renders finite powers (its escaped photons made them NaN)."""
import warnings

import numpy as np
import pytest
import trimesh

import qadasim as q

from robustkit import assert_one_line_error, bundled_scene, to_toml

V = "version='3.0.0'"
BSDF = "<bsdf type='twosided'><bsdf type='diffuse'><float name='reflectance' value='0.8'/></bsdf></bsdf>"
WALLS = f"<shape type='ply'><string name='filename' value='walls.ply'/>{BSDF}</shape>"
POSE = [[0.3, 0.2, 0.0, 0.0, 0.0, 0.5]]


def _room(tmp_path, body: str, **files: str):
    """A scene whose room is ``room.xml`` = ``body`` (and more XML ``files``), next to a closed
    2 m × 2 m × 3.4 m box ``walls.ply``, a floor ``floor.ply`` and an STL box ``walls.stl``."""
    box = trimesh.creation.box((2.0, 2.0, 3.4)).apply_translation((0, 0, 1.7))
    box.export(tmp_path / "walls.ply")
    box.export(tmp_path / "walls.stl")
    trimesh.Trimesh([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], [[0, 1, 2], [0, 2, 3]]).export(tmp_path / "floor.ply")
    (tmp_path / "room.xml").write_text(body)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    d = bundled_scene("aparicio2021-room")
    d["room"] = {"kind": "xml", "xml": "room.xml"}
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    return p


@pytest.mark.parametrize("body, needle", [
    (f"<scene {V}></scene>", "holds no <shape>"),                                   # was: max() arg is an empty sequence
    (f"<scene {V}><include filename='room.xml'/>{WALLS}</scene>", "includes itself"),
    (f"<scene {V}><include filename='nope.xml'/>{WALLS}</scene>", "<include filename='nope.xml'> names no file"),
    (f"<scene>{WALLS}</scene>", "needs a version attribute"),
    (f"<scene {V}><shape type='teapot'>{BSDF}</shape></scene>", "<shape type='teapot'> is not a Mitsuba shape"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='walls.ply'/><ref id='m'/></shape></scene>",
     "<ref id='m'> names no object"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='$f'/>{BSDF}</shape></scene>",
     "$f has no <default"),
    (f"<scene {V}><shape type='stl'><string name='filename' value='walls.stl'/>{BSDF}</shape></scene>",
     "convert the STL to PLY"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='walls.stl'/>{BSDF}</shape></scene>",
     "reads .ply files, not 'walls.stl'"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='walls.ply'/></shape></scene>", "has no <bsdf>"),
    (f"<scene {V}>{WALLS}<emitter type='point'><point name='position' x='0' y='0' z='1'/></emitter></scene>",
     "holds an <emitter type='point'>"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='walls.ply'/>{BSDF}<emitter type='area'/></shape>"
     "</scene>", "holds an <emitter type='area'>"),
    (f"<scene {V}><shape type='ply'><string name='filename' value='walls.ply'/><bsdf type='diffuse'>"
     "<float name='reflectance' value='abc'/></bsdf></shape></scene>", "'abc', not a number"),
])
def test_bad_room_xml_is_one_line_at_load(tmp_path, cli, body, needle):
    p = _room(tmp_path, body)
    with pytest.raises(q.SceneError, match="room.xml") as e:
        q.load_scene(p)
    assert needle in str(e.value), str(e.value)
    assert_one_line_error(cli("scene", p), "scene", "room.xml", needle)


def test_an_included_file_is_checked_and_part_of_the_identity(tmp_path):
    from qadasim.config.files import scene_files

    p = _room(tmp_path, f"<scene {V}><include filename='walls.xml'/></scene>", **{"walls.xml": f"<scene {V}>{WALLS}</scene>"})
    sc = q.load_scene(p)
    assert str(tmp_path / "walls.xml") in scene_files(sc) and str(tmp_path / "walls.ply") in scene_files(sc)
    (tmp_path / "walls.xml").write_text(f"<scene {V}><shape type='ply'><string name='filename' value='gone.ply'/>"
                                        f"{BSDF}</shape></scene>")
    with pytest.raises(q.SceneError, match="references 'gone.ply'"):
        q.load_scene(p)


def test_a_default_parameter_is_substituted(tmp_path):
    p = _room(tmp_path, f"<scene {V}><default name='f' value='walls.ply'/><shape type='ply'>"
                        f"<string name='filename' value='$f'/>{BSDF}</shape></scene>")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                     # a closed room: no warning
        sc = q.load_scene(p)
    assert sc.room.kind == "xml"


def test_an_stl_room_mesh_is_refused_at_load(tmp_path, cli):
    trimesh.creation.box((0.5, 0.5, 0.5)).apply_translation((0, 0, 0.25)).export(tmp_path / "table.stl")
    d = bundled_scene("aparicio2021-room")
    d["room"]["meshes"] = [{"file": "table.stl"}]
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    assert_one_line_error(cli("scene", p), "scene", "room.meshes[0].file", "table.stl", "PLY and OBJ")


def test_an_open_room_is_flagged_at_load(tmp_path, cli):
    p = _room(tmp_path, f"<scene {V}><shape type='ply'><string name='filename' value='floor.ply'/>{BSDF}</shape></scene>")
    with pytest.warns(q.errors.QadasimWarning, match="room.xml: the room is not closed .4 open edges."):
        q.load_scene(p)
    code, _, err = cli("scene", p)
    assert code == 0
    lines = [l for l in err.splitlines() if "warning" in l]
    assert len(lines) == 1 and lines[0].startswith("qadasim scene: warning: room XML") and "not closed" in lines[0], err


@pytest.mark.raytrace
def test_open_and_closed_rooms_render_finite(tmp_path, backend):
    """The floor only: a receiver on it, looking up, sees the open sky: no reflected light, finite
    and ok (it was NaN: photons that left the room weighed 0 · inf); the closed box reflects."""
    opts = dict(engine="raytrace", samples=256, paths=256, bounces=1)
    with pytest.warns(q.errors.QadasimWarning, match="not closed"):
        floor = q.load_scene(_room(tmp_path, f"<scene {V}><shape type='ply'><string name='filename' value='floor.ply'/>"
                                             f"{BSDF}</shape></scene>"))
    r = q.render(floor, POSE, **opts)
    assert (r.status == 0).all() and np.isfinite(r.power_w).all()
    assert np.all(r.multipath_w == 0)
    box = tmp_path / "box"
    box.mkdir()
    r = q.render(q.load_scene(_room(box, f"<scene {V}>{WALLS}</scene>")), POSE, **opts)
    assert (r.status == 0).all() and np.all(r.multipath_w > 0)


@pytest.mark.raytrace
def test_what_only_mitsuba_refuses_is_one_line_at_render(tmp_path, backend):
    p = _room(tmp_path, f"<scene {V}><shape type='ply'><string name='filename' value='walls.ply'/>"
                        "<bsdf type='velvet'/></shape></scene>")
    sc = q.load_scene(p)
    with pytest.raises(q.SceneError) as e:
        q.render(sc, POSE, engine="raytrace", samples=256, paths=256, bounces=1)
    msg = str(e.value)
    assert "\n" not in msg and "room.xml" in msg and "Mitsuba cannot load it" in msg and "velvet" in msg, msg


# ------------------------------------------------------------------ group 11: the azimuthal-average warning
@pytest.mark.raytrace
def test_azimuthal_average_warning_is_one_cli_line(tmp_path, cli, backend):
    from qadasim.config import REPO_ROOT

    d = bundled_scene("aparicio2021")
    for led in d["leds"]:
        led["pattern"] = {"type": "table", "file": str(REPO_ROOT / "assets/patterns/ir_led_850nm_elliptical.ies")}
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    code, _, err = cli("render", p, "--engine", "raytrace", "--bounces", "0", "--samples", "256", "--pose",
                       "0.3", "0.2", "0", "0", "0", "0", "-q")
    assert code == 0, err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("qadasim render: warning: LED(s) L1, L2, L3, L4: the ray tracer uses the azimuthal "
                               "average"), err
