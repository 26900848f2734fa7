"""Boxes and windows in the ray tracer (issue 21, part 1): a ``[[room.boxes]]`` box and the same box
as a PLY mesh give the same light; a black window on a white wall takes away what that patch of
wall reflected (a quadrature of the first bounce, independent of the tracer); a receiver inside a
box is flagged as outside the room; the light probes refuse a furnished room; the picture draws
them. Tiny sample counts: the comparisons are in units of the runs' own standard errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from qadasim import load_scene, render
from qadasim.geometry import rotation_matrix

pytestmark = pytest.mark.raytrace

#: the paper's room with a bare photodiode (no receiver meshes: fast)
PD = {"receiver": {"type": "photodiode", "area_mm2": 50.0, "fov_deg": 90.0}}
#: a shelf turned 25° hanging under the LEDs at x, y > 0
SHELF = {"name": "shelf", "center_m": [0.3, -0.4, 1.2], "size_m": [0.6, 0.4, 0.3], "yaw_deg": 25.0,
         "material": {"bsdf": "diffuse", "reflectance": 0.6}}


def _shelf_mesh(path):
    """The shelf written as a closed PLY mesh in the world frame (trimesh, not the Box code)."""
    import trimesh

    a = math.radians(SHELF["yaw_deg"])
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = SHELF["center_m"]
    trimesh.creation.box(extents=SHELF["size_m"], transform=T).export(path)
    return str(path)


def test_a_box_and_the_same_box_as_a_mesh_give_the_same_light(backend, tmp_path):
    empty = load_scene("aparicio2021-room").replace(PD)
    boxed = empty.replace("room.boxes", [SHELF])
    meshed = empty.replace("room.meshes", [{"file": _shelf_mesh(tmp_path / "shelf.ply"), "material": SHELF["material"]}])
    poses = np.array([[0.3, -0.4, 0.5, 0, 0, 0],          # under the shelf: LEDs L1, L3, L4 shadowed
                      [-0.5, 0.5, 0.5, 0.1, 0, 0],
                      [0.3, -0.4, 1.6, math.pi, 0, 0]])   # above it, facing down onto its lit top
    # 32 replicas: standard errors good to ~13 %, so that |z| < 3 holds as for a normal variable
    kw = dict(engine="raytrace", bounces=2, paths=256, replicas=32)
    b, m, e = (render(sc, poses, seed=s, **kw) for sc, s in ((boxed, 1), (meshed, 2), (empty, 3)))
    z = (b.power_w - m.power_w) / np.hypot(b.stderr_w, m.stderr_w)
    assert np.all(np.abs(z) < 3), z                                   # independent seeds
    assert np.array_equal(b.status, m.status) and (b.status[0] == 4).sum() == 3
    # and the shelf matters: far beyond the errors, both in shadow and in what it reflects
    ze = (b.power_w - e.power_w) / np.hypot(b.stderr_w, e.stderr_w)
    assert np.all(np.abs(ze[0][b.status[0] == 4]) > 10) and np.abs(ze[2]).max() > 10


def test_a_black_window_takes_away_its_patch_of_the_first_bounce(backend, lambertian):
    """Walls ρ 0.8 and a ρ 0 window of 1.2 × 1.2 m on the wall x = −1 m: with one bounce, the light
    lost is ∫ ρE/π · cos θ cos ψ / d² · A over the window (24² Gauss points)."""
    empty = load_scene("aparicio2021-room").replace(PD)
    win = empty.replace("room.surfaces", [{"name": "window", "face": "wall_xmin", "center_m": [0.0, 1.2],
                                           "size_m": [1.2, 1.2], "material": {"reflectance": 0.0}}])
    poses = np.array([[-0.5, 0.0, 0.6, 0.0, -0.8, 0.0], [-0.3, 0.4, 0.3, 0.0, -0.5, 0.3]])   # facing the wall
    kw = dict(engine="raytrace", bounces=1, paths=512)
    e, w = render(empty, poses, seed=1, **kw), render(win, poses, seed=2, **kw)
    lost = (e.multipath_w - w.multipath_w).sum(axis=(2, 3))
    sigma = np.hypot(e.stderr_w, w.stderr_w).sum(-1)
    g, gw = np.polynomial.legendre.leggauss(24)
    Y, Z = np.meshgrid(0.6 * g, 1.2 + 0.6 * g, indexing="ij")
    x = np.column_stack([np.full(Y.size, -1.0), Y.ravel(), Z.ravel()])
    dA = (np.outer(gw, gw) * 0.36).ravel()
    want = np.zeros_like(lost)
    for p, pose in enumerate(poses):
        n = rotation_matrix(*pose[3:])[:, 2]
        d = pose[:3] - x
        r = np.linalg.norm(d, axis=1)
        cos_x, cos_psi = d[:, 0] / r, np.clip(-(d @ n) / r, 0, None)
        for l, led in enumerate(empty.leds):
            E = lambertian(led.position, led.power_w, led.pattern.order, x, np.tile([1.0, 0, 0], (len(x), 1)))
            want[p, l] = np.sum(0.8 * E / np.pi * cos_x * cos_psi / r**2 * 50e-6 * dA)
    assert np.all(np.abs(lost - want) < 3 * sigma + 0.01 * want), (lost, want, sigma)
    assert np.all(want > 0.05 * e.multipath_w.sum(axis=(2, 3)))      # a sizeable part of the first bounce


def test_a_receiver_inside_a_box_is_outside_the_room(backend):
    sc = load_scene("aparicio2021-room").replace("room.boxes", [SHELF])
    poses = np.array([[0.3, -0.4, 1.2, 0, 0, 0], [0.0, 0.0, 0.5, 0, 0, 0]])
    for engine, kw in (("raytrace", dict(bounces=0, samples=1024)), ("analytic", {})):
        r = render(sc, poses, engine=engine, **kw)
        assert np.all(r.status[0] == 5) and np.all(r.power_w[0] == 0), engine        # STATUS 5: outside_room
        assert np.all(r.status[1] != 5), engine


def test_the_light_probes_refuse_a_furnished_room(backend):
    from qadasim.config import HybridOptions
    from qadasim.engines.raytrace.probes import build_probes
    from qadasim.errors import ProbeError

    base = load_scene("aparicio2021-room")
    for sc in (base.replace("room.boxes", [SHELF]),
               base.replace("room.surfaces", [{"face": "floor", "center_m": [0, 0], "size_m": [1, 1]}])):
        with pytest.raises(ProbeError, match="empty box room .no furniture, windows or doors"):
            build_probes(sc, HybridOptions(), np.array([0.0]), np.array([0.0]), [0.0])


def test_the_picture_draws_boxes_and_windows_and_cuts_away_their_walls(backend):
    from qadasim.engines.raytrace.preview import room_image
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import world_scene

    base = load_scene("aparicio2021-room")
    sc = base.replace({"room.boxes": [SHELF], "room.surfaces": [
        {"face": "wall_xmax", "center_m": [0, 1], "size_m": [1, 1]},
        {"face": "wall_xmin", "center_m": [0, 1], "size_m": [1, 1], "material": {"reflectance": 0.0}}]})
    ws = world_scene(sc, np.eye(3), np.zeros(3), build_receiver(sc.receiver), omit=("wall_xmax", "wall_ymin"))
    ids = {s.id() for s in ws.shapes()}
    assert {"box_0", "wall_xmin_surface_1"} <= ids and not ids & {"wall_xmax", "wall_xmax_surface_0"}
    pose = [0.0, 0.0, 0.5, 0, 0, 0]
    a, b = (room_image(s, pose, width=48, height=36, spp=4, denoise=False).image for s in (base, sc))
    assert np.abs(a - b).mean() > 0.02 * a.mean()
