"""A scene follows its own receiver: eq. (3)'s nominal calibration comes from the aperture when the
scene gives none (and a given one that disagrees warns); furniture must lie in the room; the scene
file's reference is generated from the models (issue 22)."""
import math
import re
import warnings

import numpy as np
import pytest

import qadasim as q
from qadasim.config import REPO_ROOT
from qadasim.config.reference import scene_reference
from qadasim.config.scene import CalibrationWarning
from qadasim.sensor.qada import ratios_from_direction

LEDS = "".join(f'[[leds]]\nid = "L{k + 1}"\nposition_m = [{x}, {y}, 3.4]\ncode = {k}\n'
               for k, (x, y) in enumerate([(0.6, 0.6), (-0.6, 0.6), (-0.6, -0.6), (0.6, -0.6)]))


def _scene(tmp_path, body: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(LEDS + '[receiver]\ntype = "qada"\n' + body)
    return p


def test_without_a_calibration_table_eq3_follows_the_aperture(tmp_path):
    # the designer's case: side 2.5 mm at 1.0 mm, no [calibration]: it used to keep the paper's
    # 2.75/2.55 mm and put the receiver 3.57 m off at the room centre
    sc = q.load_scene(_scene(tmp_path, "[receiver.aperture]\nside_mm = 2.5\nheight_mm = 1.0\n"))
    c = sc.calibration
    assert (c.side_mm, c.height_mm, c.focal_scale, c.derived) == (2.5, 1.0, 1.0, ("side_mm", "height_mm"))
    e = q.locate(sc, [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.0, 0.0, 0.0, 0.5]])
    assert e.ok.all() and np.max(e.errors["position"]) < 0.1     # the dead gap's scale error only (l − g vs l)
    # a variant follows its aperture; a given calibration key stays given
    v = sc.replace("receiver.aperture.side_mm", 3.0)
    assert v.calibration.side_mm == 3.0 and v.calibration_mismatch() is None
    g = q.load_scene(_scene(tmp_path, "[calibration]\nheight_mm = 1.0\n[receiver.aperture]\nside_mm = 2.5\n"
                            "height_mm = 1.0\n", "g.toml"))
    assert g.calibration.derived == ("side_mm",) and g.replace("receiver.aperture.height_mm", 1.5).calibration.height_mm == 1.0


def test_a_round_hole_gets_the_side_of_its_eq3_slope(tmp_path):
    """The eq.-(3) side of a disc is π·d/4 (area over the chord through the centre): checked against
    the slope of the exact analytic model near the centre (gap-free diode: p = 2·spot/l)."""
    sc = q.load_scene(_scene(tmp_path, "[receiver.diode]\ngap_um = 0.0\n[receiver.aperture]\nshape = \"round\"\n"
                                       "diameter_mm = 2.0\nheight_mm = 2.0\n"))
    assert sc.calibration.side_mm == pytest.approx(math.pi / 4 * 2.0, rel=1e-12)
    t = 1e-4                                           # tan of the incidence: spot shift h·t
    p = ratios_from_direction(sc.receiver, np.array([[t, 0.0], [-t, 0.0]]))[:, 0]
    slope = (p[0] - p[1]) / (2 * t)                    # dp/dt = −2h / l_eq
    l_eq = -2 * sc.receiver.aperture.height / slope
    assert l_eq == pytest.approx(sc.calibration.side, rel=2e-3)     # the 64-gon vs the disc


def test_a_calibration_that_disagrees_with_the_aperture_warns(tmp_path):
    p = _scene(tmp_path, "[calibration]\nside_mm = 2.75\nheight_mm = 2.55\n[receiver.aperture]\nside_mm = 2.5\n"
                         "height_mm = 1.0\n")
    # the paper's l and h_ap on a 2.5 mm hole at 1 mm: scale 2.75/2.55 against (2.5 − 0.042)/1.0
    with pytest.warns(CalibrationWarning, match=r"scale .* = 1.078 .* \(l − g\)/h = 2.458 .* −56 %|-56 %"):
        q.load_scene(p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # a calibration, not a disagreement: h 1.999 mm and λ = 1.25 with h_ap 2.55 mm give the same scale
        q.load_scene("aparicio2021-experiment")
        q.load_scene("aparicio2021")                      # the nominal l = 2.75 mm leaves the gap out (1.5 %)


def test_furniture_outside_the_room_is_refused(tmp_path):
    cab = REPO_ROOT / "assets" / "furniture" / "cabinet.obj"       # 1 × 0.4 × 1.2 m from its corner
    room = ('[room]\nkind = "box"\nsize_m = [4.0, 3.0, 3.4]\n'
            f'[[room.meshes]]\nfile = "{cab}"\ntranslate_m = [{{x}}, 1.1, 0.0]\n')
    ok = q.load_scene(_scene(tmp_path, room.format(x=0.2), "in.toml"))
    lo, hi = ok.room.meshes[0].bounds()
    np.testing.assert_allclose([lo, hi], [[0.2, 1.1, 0.0], [1.2, 1.5, 1.2]])    # flush with the wall y = 1.5
    with pytest.raises(q.SceneError, match=r"meshes\[0\]\.translate_m: the mesh spans .* beyond the room box"):
        q.load_scene(_scene(tmp_path, room.format(x=1.5), "out.toml"))          # through the wall x = 2


def _slab(lo, hi, a, b):
    """Segments a → b crossing the box [lo, hi] (the slab method: an independent closed form)."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - a) / d, (hi - a) / d
    tmin, tmax = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
    return (tmin < tmax) & (tmin < 1) & (tmax > 0)


def test_furniture_blocks_the_line_of_sight_and_holds_its_inside():
    sc = q.load_scene("scenes/office.toml")                  # a cabinet and a desk, both closed boxes
    leds = np.array([led.position_m for led in sc.leds])
    a = np.random.default_rng(1).uniform([0, 0, 0], [4, 3, 1.9], (2000, 3))
    b = np.tile(leds, (500, 1))
    for m in sc.room.meshes:
        lo, hi = m.bounds()
        inside = np.all((a > lo) & (a < hi), axis=1)
        np.testing.assert_array_equal(m.contains(a), inside)
        np.testing.assert_array_equal(m.blocks(a, b)[~inside], _slab(lo, hi, a, b)[~inside])
        assert m.blocks(a, b)[inside].all()                      # out of a closed box: through a face
        assert 10 < _slab(lo, hi, a, b)[~inside].sum() < 1900     # the sample crosses both ways
    sh = sc.room.shadowed(a[:10], leds)
    assert sh.shape == (10, 4) and np.array_equal(sh.ravel(), np.any(
        [m.blocks(np.repeat(a[:10], 4, 0), np.tile(leds, (10, 1))) for m in sc.room.meshes], axis=0))


def test_the_scene_reference_is_generated_and_up_to_date():
    text = scene_reference()
    assert (REPO_ROOT / "docs" / "scene.md").read_text() == text, "regenerate: qadasim scene --reference > docs/scene.md"
    for key in ("receiver.aperture.diameter_mm", "receiver.aperture.vertices_mm", "room.meshes[i].translate_m",
                "calibration.side_mm", "signal.noise.ambient_w_m2", "leds[i].pattern.half_angle_deg"):
        assert f"`{key}`" in text, key
    rows = [l for l in text.splitlines() if l.startswith("| `")]
    cells = lambda l: len(re.findall(r"(?<!\\)\|", l))              # unescaped cell borders
    assert all(cells(l) == 7 for l in rows), [l for l in rows if cells(l) != 7][:3]          # no broken cells
