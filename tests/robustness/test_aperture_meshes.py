"""Aperture meshes are checked when the scene is loaded (issue 23, aperture meshes): a plate
without a hole, a mesh of zero area, a piece of furniture or a plate in metres is a one-line
error naming ``receiver.aperture.mesh``, the file and the reason (before: a ValueError traceback
at render, or ``ok`` with zero power); ``qadasim design --mesh`` refuses the same files before any
work."""
import math

import numpy as np
import pytest
import trimesh

import qadasim as q
from qadasim.config import REPO_ROOT
from qadasim.config.files import aperture_mesh_opening

from robustkit import assert_one_line_error, bundled_scene, set_key, to_toml

ROUND = REPO_ROOT / "assets/apertures/round_d2p75_thin.ply"
CHAMFER = REPO_ROOT / "assets/apertures/chamfer_d2p4_d3p0_t0p3.ply"
CABINET = REPO_ROOT / "assets/furniture/cabinet.obj"


def _square_ring(outer: float, inner: float | None, centre=(0.0, 0.0)) -> trimesh.Trimesh:
    """A flat square plate of half side ``outer`` with a square hole of half side ``inner`` at
    ``centre`` (None: no hole) [mm], in the z = 0 plane."""
    o = outer * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    if inner is None:
        return trimesh.Trimesh(np.c_[o, np.zeros(4)], [[0, 1, 2], [0, 2, 3]], process=False)
    i = np.asarray(centre) + inner * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    v = np.c_[np.vstack([o, i]), np.zeros(8)]
    f = [[k, (k + 1) % 4, 4 + k] for k in range(4)] + [[(k + 1) % 4, 4 + (k + 1) % 4, 4 + k] for k in range(4)]
    return trimesh.Trimesh(v, f, process=False)


def _disc(r: float, n: int = 64) -> trimesh.Trimesh:
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    v = np.vstack([[0, 0, 0], np.c_[r * np.cos(t), r * np.sin(t), np.zeros(n)]])
    return trimesh.Trimesh(v, [[0, 1 + k, 1 + (k + 1) % n] for k in range(n)], process=False)


def _bad(tmp_path, which: str):
    if which == "cabinet":
        return CABINET, "no opening"
    if which == "no hole":
        m, why = _square_ring(6.0, None), "no opening"
    elif which == "round plate, no hole":
        m, why = _disc(6.0), "no opening"          # the corners of its box are open but not enclosed
    elif which == "zero area":
        m, why = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False), "zero area"
    else:                                           # the bundled round hole, in metres
        r = trimesh.load(ROUND, force="mesh", process=False)
        m, why = trimesh.Trimesh(np.asarray(r.vertices) * 1e-3, r.faces, process=False), "looks like metres"
    p = tmp_path / f"{which.replace(' ', '_').replace(',', '')}.ply"
    m.export(p)
    return p, why


def _mesh_scene(tmp_path, mesh) -> str:
    d = set_key(bundled_scene(), "receiver.aperture", {"shape": "mesh", "mesh": str(mesh), "side_mm": 2.75,
                                                       "height_mm": 2.55})
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    return p


BAD = ["no hole", "round plate, no hole", "zero area", "cabinet", "metres"]


@pytest.mark.parametrize("which", BAD)
def test_bad_aperture_meshes_are_refused_at_load(tmp_path, cli, which):
    mesh, why = _bad(tmp_path, which)
    p = _mesh_scene(tmp_path, mesh)
    assert_one_line_error(cli("scene", p), "scene", "receiver.aperture.mesh", mesh.name, why)
    with pytest.raises(q.SceneError, match=why):
        q.load_scene(p)


@pytest.mark.parametrize("which", BAD)
def test_design_refuses_the_same_meshes_before_any_work(tmp_path, cli, which):
    mesh, why = _bad(tmp_path, which)
    out = tmp_path / "out"
    assert_one_line_error(cli("design", "aparicio2021", "--mesh", mesh, "--out", out, "-q"), "design",
                          f"--mesh {mesh}", why)
    assert not out.exists() or not any(out.iterdir())


def test_the_bundled_plates_load_and_their_opening_is_the_hole():
    for path, d_mm in ((ROUND, 2.75), (CHAMFER, 2.4)):        # the chamfer's narrowest diameter: top
        sc = q.load_scene(q.load_scene("aparicio2021").replace(
            {"receiver.aperture.shape": "mesh", "receiver.aperture.mesh": str(path)}))
        assert sc.receiver.aperture.mesh == str(path)
        m = trimesh.load(path, force="mesh", process=False)
        area, box = aperture_mesh_opening(np.asarray(m.vertices), np.asarray(m.faces))
        cell = box / 96 ** 2
        # the grid's estimate of π d²/4, within the cells along the rim
        assert area == pytest.approx(math.pi * d_mm ** 2 / 4, abs=math.pi * d_mm * 12 / 96 * 0.5 + cell)


def test_opening_against_a_square_hole_and_a_pinhole(tmp_path):
    # a 2 × 2 mm hole off the axis: 4 mm² (cells of 12/96 mm fall on its edges, so exactly)
    m = _square_ring(6.0, 1.0, centre=(1.5, -2.0))
    area, box = aperture_mesh_opening(np.asarray(m.vertices), np.asarray(m.faces))
    assert box == pytest.approx(144.0) and area == pytest.approx(4.0, abs=2 * 4 * 12 / 96)
    # a 20 µm pinhole on the axis, finer than the grid: open, and the scene loads
    pin = _square_ring(6.0, 0.01)
    area, _ = aperture_mesh_opening(np.asarray(pin.vertices), np.asarray(pin.faces))
    assert 0 < area < box / 96 ** 2
    pin.export(tmp_path / "pin.ply")
    q.load_scene(_mesh_scene(tmp_path, tmp_path / "pin.ply"))
