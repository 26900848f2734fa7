"""Scenes are checked when they are loaded: every bad value, impossible receiver and bad referenced
file is a one-line error naming its key (issue 15, groups 5, 6 and 7), before any work."""
import math

import numpy as np
import pytest
import trimesh

import qadasim as q
from qadasim.config import CodeSettings, parse_scene
from qadasim.signal.codes import code_set

from robustkit import assert_one_line_error, bundled_scene, set_key, to_toml

NAN, INF = math.nan, math.inf


def _write(tmp_path, d, name="s.toml"):
    p = tmp_path / name
    p.write_text(to_toml(d))
    return p


# ------------------------------------------------------------------ group 5: NaN and inf, strict types
@pytest.mark.parametrize("key, value, needle", [
    ("leds[0].position_m", [0.6, NAN, 3.4], "leds[0].position_m[1]"),
    ("leds[1].pointing", [0.0, 0.0, -INF], "leds[1].pointing[2]"),
    ("leds[2].power_w", NAN, "leds[2].power_w"),
    ("leds[3].wavelength_nm", INF, "leds[3].wavelength_nm"),
    ("receiver.aperture.rotation_deg", NAN, "receiver.aperture.rotation_deg"),
    ("receiver.aperture.offset_mm", [NAN, 0.0], "receiver.aperture.offset_mm[0]"),
    ("receiver.diode.rotation_deg", INF, "receiver.diode.rotation_deg"),
    ("calibration.skew_rad", NAN, "calibration.skew_rad"),
    ("calibration.center_mm", [0.0, INF], "calibration.center_mm[1]"),
    ("grid.z_m", NAN, "grid.z_m"),
    ("grid.x_m", [-INF, 1.0], "grid.x_m[0]"),
    ("signal.noise.snr_db", NAN, "signal.noise.snr_db"),
    ("signal.chip_rate_hz", INF, "signal.chip_rate_hz"),
    ("receiver.window", {"thickness_mm": 0.5, "refractive_index": NAN}, "receiver.window.refractive_index"),
    # strict types: a bool is not 1 mm, 1.5 is not code 1, 1 is not true
    ("receiver.aperture.side_mm", True, "receiver.aperture.side_mm"),
    ("leds[0].code", 1.5, "leds[0].code"),
    ("leds[0].code", True, "leds[0].code"),
    ("receiver.housing.enabled", 1, "receiver.housing.enabled"),
    ("signal.samples_per_chip", "8", "signal.samples_per_chip"),
])
def test_non_finite_and_mistyped_values_name_their_key(tmp_path, cli, key, value, needle):
    p = _write(tmp_path, set_key(bundled_scene(), key, value))
    assert_one_line_error(cli("scene", p), "scene", needle)
    with pytest.raises(q.SceneError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        q.load_scene(p)


def test_room_size_nan(tmp_path, cli):
    d = bundled_scene("aparicio2021-room")
    d["room"]["size_m"] = [2.0, NAN, 3.4]
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "room.size_m[1]")


def test_an_integer_is_a_valid_float(tmp_path):
    sc = q.load_scene(_write(tmp_path, set_key(bundled_scene(), "receiver.aperture.side_mm", 3)))
    assert sc.receiver.aperture.side == pytest.approx(3e-3)


def test_several_errors_print_one_line_with_the_count(tmp_path, cli):
    d = set_key(bundled_scene(), "leds[0].power_w", NAN)
    set_key(d, "leds[1].power_w", -1.0)
    set_key(d, "grid.step_m", INF)
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "leds[0].power_w", "(and 2 more)")


# ------------------------------------------------------------------ group 7: impossible receivers, codes
@pytest.mark.parametrize("key, value, needle", [
    ("receiver.aperture.side_mm", 8.0, "aperture.side_mm"),                # hole larger than the 7.8 mm diode
    ("receiver.aperture.side_mm", 7.8, "aperture.side_mm"),
    ("receiver.diode.gap_um", 3000.0, "diode.gap_um"),                       # gap wider than the hole
    ("receiver.diode.gap_um", 8000.0, "diode.gap_um"),                       # ... and than the diode
    ("receiver.aperture.offset_mm", [5.0, 0.0], "offset_mm"),               # beyond the 12 mm plate
    ("receiver.aperture.offset_mm", [0.0, 4.5], "offset_mm"),
    ("leds[0].code", 99, "leds[0].code"),                                   # 16 Kasami codes of length 255
    ("leds[0].code", 16, "leds[0].code"),
])
def test_impossible_receivers_and_codes(tmp_path, cli, key, value, needle):
    p = _write(tmp_path, set_key(bundled_scene(), key, value))
    assert_one_line_error(cli("scene", p), "scene", needle)


def test_offset_over_the_diode_edge_but_inside_the_plate(tmp_path, cli):
    # the hole's centre at 4 mm lies beyond the 3.9 mm diode radius although the plate holds it
    d = set_key(bundled_scene(), "receiver.aperture.offset_mm", [4.0, 0.0])
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "aperture.offset_mm", "diode")


@pytest.mark.parametrize("family, length", [("kasami", 63), ("kasami", 255), ("kasami", 1023), ("gold", 31),
                                            ("gold", 127)])
def test_code_set_size_matches_the_generated_set(family, length):
    assert CodeSettings(family=family, length=length).size == code_set(family, length).shape[0]


def test_last_code_of_the_set_is_accepted_and_renders():
    sc = q.load_scene("aparicio2021").replace("leds[0].code", 15)
    est = q.estimate(sc, [[0.2, 0.1, 0, 0, 0, 0.3]], realizations=2, snr_db=30)
    assert est.ok.all()


def test_tiny_lambertian_half_angle(tmp_path, cli):
    d = set_key(bundled_scene(), "leds[0].pattern", {"type": "lambertian", "half_angle_deg": 1e-9})
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "leds[0].pattern.half_angle_deg")


@pytest.mark.parametrize("grid, needle", [
    ({"x_m": [1.0, -1.0], "y_m": [-1.0, 1.0], "step_m": 0.1}, "grid.x_m"),           # reversed
    ({"x_m": [-1.0, 1.0], "y_m": [-1.0, 1.0], "step_m": 1e-6}, "grid.step_m"),       # 4e12 points
    ({"x_m": [-1.0, 1.0], "y_m": [-1.0, 1.0], "step_m": 1e-300}, "grid.step_m"),     # points overflow a float
])
def test_bad_grids(tmp_path, cli, grid, needle):
    d = set_key(bundled_scene(), "grid", grid)
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", needle)


# ------------------------------------------------------------------ group 6: referenced files
@pytest.mark.parametrize("content, needle", [
    (None, "not found"),
    (b"garbage\x00\xff not a mesh", "aperture mesh"),
    (b"", "aperture mesh"),
    (b"ply\nformat ascii 1.0\nelement vertex 0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
     "aperture mesh"),
])
def test_bad_aperture_meshes(tmp_path, cli, content, needle):
    f = tmp_path / "plate.ply"
    if content is not None:
        f.write_bytes(content)
    d = set_key(bundled_scene(), "receiver.aperture.shape", "mesh")
    set_key(d, "receiver.aperture.mesh", "plate.ply")
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "receiver.aperture.mesh", needle)


def test_a_bundled_mesh_loads_and_the_analytic_engine_refuses_it(tmp_path, cli):
    d = set_key(bundled_scene(), "receiver.aperture.shape", "mesh")
    set_key(d, "receiver.aperture.mesh", "assets/apertures/round_d2p75_thin.ply")
    p = _write(tmp_path, d)
    assert cli("scene", p)[0] == 0
    assert_one_line_error(cli("render", p, "--pose", 0, 0, 0, 0, 0, 0), "render", "receiver.aperture.shape",
                          "raytrace")


def _room_xml(tmp_path, body: str):
    (tmp_path / "room.xml").write_text(body)
    d = bundled_scene("aparicio2021-room")
    d["room"] = {"kind": "xml", "xml": "room.xml"}
    return _write(tmp_path, d)


@pytest.mark.parametrize("body, needle", [
    ("<scene version='3.0.0'><shape type='ply'>", "not well-formed"),
    ("", "not well-formed"),
    ("<notascene/>", "root element"),
    ("<scene version='3.0.0'><shape type='ply'><string name='filename' value='walls.ply'/></shape></scene>",
     "walls.ply"),
])
def test_bad_room_xml(tmp_path, cli, body, needle):
    assert_one_line_error(cli("scene", _room_xml(tmp_path, body)), "scene", "room.xml", needle)


def test_room_xml_with_a_garbage_mesh_and_with_a_good_one(tmp_path, cli):
    body = ("<scene version='3.0.0'><shape type='ply'><string name='filename' value='walls.ply'/>"
            "<bsdf type='diffuse'/></shape></scene>")
    (tmp_path / "walls.ply").write_bytes(b"\x00\x01garbage")
    assert_one_line_error(cli("scene", _room_xml(tmp_path, body)), "scene", "walls.ply")
    trimesh.creation.box((2.0, 2.0, 3.4)).export(tmp_path / "walls.ply")
    assert cli("scene", _room_xml(tmp_path, body))[0] == 0


def test_room_mesh_objects_are_parsed(tmp_path, cli):
    (tmp_path / "table.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")      # a face on a missing vertex
    d = bundled_scene("aparicio2021-room")
    d["room"]["meshes"] = [{"file": "table.obj"}]
    assert_one_line_error(cli("scene", _write(tmp_path, d)), "scene", "room.meshes[0].file")


def test_relative_files_are_found_next_to_the_scene_from_any_folder(tmp_path, monkeypatch):
    own = tmp_path / "own"
    own.mkdir()
    trimesh.creation.box((2.0, 2.0, 3.4)).export(own / "walls.ply")
    (own / "room.xml").write_text("<scene version='3.0.0'><shape type='ply'>"
                                  "<string name='filename' value='walls.ply'/><bsdf type='diffuse'/></shape></scene>")
    d = bundled_scene("aparicio2021-room")
    d["room"] = {"kind": "xml", "xml": "room.xml"}
    p = _write(own, d)
    monkeypatch.chdir(tmp_path)
    sc = q.load_scene(p)
    assert sc.room.xml == str((own / "room.xml").resolve())


def test_scene_dict_errors_are_scene_errors_in_the_api():
    d = set_key(bundled_scene(), "leds[0].position_m", [0.0, 0.0, NAN])
    with pytest.raises(q.SceneError, match=r"leds\[0\]\.position_m\[2\]: Input should be a finite number"):
        parse_scene(d)
    sc = q.load_scene("aparicio2021")
    with pytest.raises(q.SceneError, match="receiver.aperture.side_mm"):
        sc.replace("receiver.aperture.side_mm", np.float64(8.0))
    assert sc.replace("leds[0].code", np.int64(5)).leds[0].code == 5    # numpy scalars are plain numbers
