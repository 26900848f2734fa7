"""LED photometry files: IES LM-63 and EULUMDAT readers against hand-computed intensities, C-plane
symmetries, folded datasheet profiles, % values, and one-line errors at scene load."""
import math

import numpy as np
import pytest

import qadasim as q
from qadasim.config import parse_scene
from qadasim.cli import main
from qadasim.config import REPO_ROOT
from qadasim.config.photometry import read_pattern
from qadasim.emission import intensity, led_intensities
from qadasim.errors import SceneError

IES = REPO_ROOT / "assets/patterns/ir_led_850nm_elliptical.ies"
LDT = REPO_ROOT / "assets/patterns/ir_led_850nm_asymmetric.ldt"
D = math.radians


# hand-computed from the files' tables: (C [deg], γ [deg], f(C, γ) / f(0, 0))
IES_POINTS = [(0, 20, 0.85), (90, 30, 0.52), (0, 25, 0.775), (22.5, 30, 0.655), (180, 40, 0.52),
              (270, 30, 0.52), (135, 20, 0.80), (300, 10, 0.933333333), (45, 95, 0.0)]
LDT_POINTS = [(0, 15, 0.96), (90, 45, 0.54), (180, 30, 0.68), (270, 45, 0.54), (315, 60, 0.38),
              (22.5, 30, 0.82), (90, 52.5, 0.43), (225, 15, 0.90)]


@pytest.mark.parametrize("path, points", [(IES, IES_POINTS), (LDT, LDT_POINTS)], ids=["ies", "ldt"])
def test_readers_give_the_hand_computed_intensities(path, points):
    t = read_pattern(str(path))
    c, g, want = (np.array(v, float) for v in zip(*points))
    got = t.relative(np.radians(g), np.radians(c)) / t.relative(np.array([0.0]), np.array([0.0]))[0]
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert not t.axisymmetric


def _scene(pattern: dict, pointing=(0.0, 0.0, -1.0)):
    return parse_scene({"name": "p", "leds": [{"id": "L1", "position_m": [0, 0, 3], "code": 0,
                                                  "pointing": list(pointing), "pattern": pattern}]})


@pytest.mark.parametrize("path", [IES, LDT], ids=["ies", "ldt"])
def test_intensity_integrates_to_the_power(path):
    # an independent quadrature of I over the sphere (midpoint rule, fine grid) gives P_t
    led = _scene({"type": "table", "file": str(path)}).leds[0]
    g = (np.arange(1800) + 0.5) * (math.pi / 1800)
    c = (np.arange(720) + 0.5) * (2 * math.pi / 720)
    G, C = np.meshgrid(g, c, indexing="ij")
    I = intensity(led, np.cos(G), C)
    total = np.sum(I * np.sin(G)) * (math.pi / 1800) * (2 * math.pi / 720)
    assert total == pytest.approx(led.power_w, rel=2e-4)


def test_c_planes_follow_the_world_axes_and_rotation():
    # LED pointing down: C0 towards +x, C90 towards +y (counter-clockwise seen from above)
    sc = _scene({"type": "table", "file": str(IES)})
    pts = np.array([[3 * math.tan(D(30)), 0, 0], [0, 3 * math.tan(D(30)), 0]])
    I, _, _ = led_intensities(sc.leds, pts)
    assert I[0, 0] / I[1, 0] == pytest.approx(70 / 52, rel=1e-9)
    turned = _scene({"type": "table", "file": str(IES), "rotation_deg": 90})
    I2, _, _ = led_intensities(turned.leds, pts)
    assert I2[1, 0] / I2[0, 0] == pytest.approx(70 / 52, rel=1e-9)


def test_symmetric_datasheet_profile_in_percent_loads_and_renders(capsys):
    f = REPO_ROOT / "assets/patterns/datasheet_symmetric_percent.csv"
    sc = _scene({"type": "table", "file": str(f)})
    t = sc.leds[0].pattern.table
    assert t.gamma[0] == 0 and t.gamma[-1] == pytest.approx(math.pi / 2)
    # folded: the mean of both halves; hand value at 30°: 100 cos³30° (1 + 0.01 sin 30°/2)
    want = math.cos(D(30)) ** 3 * (1 + 0.005 * math.sin(D(30)))
    assert t.relative(np.array([D(30)]))[0] / t.relative(np.array([0.0]))[0] == pytest.approx(want, abs=1e-4)
    r = q.render(sc, [[0.5, 0.2, 0.0, 0, 0, 0]])
    assert r.ok.all() and np.all(r.power_w > 0)
    code = main(["render", str(REPO_ROOT / "scenes/aparicio2021.toml"), "--pose", "0", "0", "0", "0", "0", "0"])
    assert code == 0


def _csv(tmp_path, text, name="p.csv"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_c_plane_csv_and_percent_equal_fractions(tmp_path):
    a = _scene({"type": "table", "file": _csv(tmp_path, "angle_deg,c0,c90\n0,1,1\n45,0.5,0.25\n90,0,0\n")}).leds[0]
    assert a.pattern.table.f.shape == (2, 3)
    frac = _scene({"type": "table", "file": _csv(tmp_path, "angle_deg,relative\n0,1\n45,0.5\n90,0\n", "f.csv")}).leds[0]
    pct = _scene({"type": "table", "file": _csv(tmp_path, "angle_deg,relative_percent\n0,100\n45,50\n90,0\n", "g.csv")}).leds[0]
    cphi = np.cos(np.linspace(0, 1.5, 7))
    np.testing.assert_allclose(intensity(frac, cphi), intensity(pct, cphi), rtol=1e-12)


@pytest.mark.parametrize("text, needle", [
    ("angle,relative\n0,1\n90,0\n", "header"),
    ("angle_deg,rel\n0,1\n90,0\n", "columns after angle_deg"),
    ("angle_deg,relative\n0,1\n30,x\n", "line 3: not a number"),
    ("angle_deg,relative\n0,1\n30,nan\n", "finite"),
    ("angle_deg,relative\n0,1\n30,-0.1\n", "≥ 0"),
    ("angle_deg,relative\n0,1\n30,0.5\n20,0.2\n", "increase"),
    ("angle_deg,relative\n10,1\n90,0\n", "start at 0"),
    ("angle_deg,relative\n0,1\n", "two rows"),
    ("angle_deg,relative\n-90,0\n-30,0.2\n0,1\n30,0.9\n90,0\n", "disagree"),
    ("angle_deg,relative\n-60,0\n0,1\n90,0\n", "span"),
    ("angle_deg,relative\n0,1,2\n90,0\n", "line 2: 3 values"),
    ("", "empty")])
def test_bad_tables_are_one_line_errors_at_scene_load(tmp_path, capsys, text, needle):
    f = _csv(tmp_path, text)
    with pytest.raises(SceneError, match=needle):
        _scene({"type": "table", "file": f})
    toml = tmp_path / "s.toml"
    toml.write_text(f'name = "s"\n[[leds]]\nid = "L1"\nposition_m = [0, 0, 3]\ncode = 0\n'
                    f'pattern = {{ type = "table", file = "{f}" }}\n')
    assert main(["scene", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and needle in err and err.startswith("qadasim scene: error:")


@pytest.mark.parametrize("mutate, needle", [
    (lambda s: s.replace("TILT=NONE", "TILT=lamp.tlt"), "TILT=LAMP.TLT"),
    (lambda s: s.replace("TILT=NONE\n", ""), "TILT"),
    (lambda s: s.replace("1 -1 1 10 3 1 2", "1 -1 1 10 3 2 2"), "photometric type 2"),
    (lambda s: s.rsplit("\n", 2)[0] + "\n", "ends before"),
    (lambda s: s + "7\n", "more numbers"),
    (lambda s: s.replace("0 45 90\n", "0 45 60\n"), "last horizontal angle"),
    (lambda s: s.replace("100 92 74", "100 92 x4"), "not a number")])
def test_bad_ies_files_name_the_problem(tmp_path, mutate, needle):
    f = tmp_path / "bad.ies"
    f.write_text(mutate(IES.read_text()))
    with pytest.raises(SceneError, match=needle):
        _scene({"type": "table", "file": str(f)})


@pytest.mark.parametrize("mutate, needle", [
    (lambda L: L[:2] + ["7"] + L[3:], "Isym = 7"),
    (lambda L: L[:60], "ends at line"),
    (lambda L: L + ["12"], "more lines"),
    (lambda L: L[:70] + ["abc"] + L[71:], "line 71")])
def test_bad_ldt_files_name_the_problem(tmp_path, mutate, needle):
    f = tmp_path / "bad.ldt"
    f.write_text("\n".join(mutate(LDT.read_text().splitlines())) + "\n")
    with pytest.raises(SceneError, match=needle):
        _scene({"type": "table", "file": str(f)})


def test_axisymmetric_ies_and_unknown_extension(tmp_path):
    f = tmp_path / "a.ies"
    f.write_text("IESNA:LM-63-2019\nTILT=NONE\n1 -1 1 3 1 1 2 0 0 0\n1 1 1\n0 45 90\n0\n10 5 0\n")
    led = _scene({"type": "table", "file": str(f)}).leds[0]
    assert led.pattern.table.axisymmetric
    assert intensity(led, np.cos(D(22.5))) / intensity(led, 1.0) == pytest.approx(0.75)
    g = tmp_path / "a.txt"
    g.write_text("x")
    with pytest.raises(SceneError, match="unknown format"):
        _scene({"type": "table", "file": str(g)})


@pytest.mark.raytrace
def test_ray_tracer_renders_tables_and_warns_on_azimuth(backend):
    f = REPO_ROOT / "assets/patterns/datasheet_symmetric_percent.csv"
    P = [[0.4, 0.1, 0.0, 0, 0, 0]]
    sc = _scene({"type": "table", "file": str(f)})
    rt = q.render(sc, P, engine="raytrace", bounces=0, samples=16384)
    an = q.render(sc, P)
    np.testing.assert_allclose(rt.power_w.sum(-1), an.power_w.sum(-1), rtol=5e-3)
    az = _scene({"type": "table", "file": str(IES)})
    with pytest.warns(UserWarning, match="azimuthal average"):
        q.render(az, P, engine="raytrace", bounces=0, samples=4096)
