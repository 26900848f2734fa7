"""All reflection orders and the bare photodiode in the ray tracer, against truths computed
without it: energy conservation in a uniform box (every order carries exactly ρ times the flux of
the previous one), a long fixed series of orders, the closed-form line of sight, a wall quadrature
of the first bounce and Mitsuba's own path integrator with an irradiance meter."""
from __future__ import annotations

import numpy as np
import pytest

import qadasim as q
from qadasim.cli import main

pytestmark = pytest.mark.raytrace

PD_SCENE = "photodiode-room"      # bundled: the peer benchmark's room


@pytest.fixture(scope="module")
def pd_scene():
    return q.load_scene(PD_SCENE)


def uniform_room(rho: float):
    return q.load_scene("aparicio2021-room").replace({f"room.materials.{s}.reflectance": rho
                                                      for s in ("floor", "walls", "ceiling")})


# --------------------------------------------------------------------------- the cache's orders
def test_every_cached_order_carries_rho_times_the_flux_in_a_uniform_box(backend):
    """In a closed box of albedo ρ, the flux after k reflections is exactly ρᵏ P: the order-to-
    order ratio of the cache's rest must converge to ρ, and the all-orders sum to P ρ/(1 − ρ)."""
    from qadasim.engines.raytrace.radiance_cache import build_cache
    from qadasim.engines.raytrace.scenes import room_scene

    rho = 0.6
    sc = uniform_room(rho)
    c, _ = build_cache(sc, room_scene(sc), 2, tail=True, tolerance=1e-4, seed=1)
    assert c.converged and c.orders >= 6
    assert np.allclose(c.ratio, rho, rtol=2e-3)              # the eigenvalue of a uniform box is ρ
    assert np.all(c.error <= 1e-4)
    # the rest (orders 4 …) holds ρ⁴/(1 − ρ) of the power: flux = π ∫ L dA (trapezoid over the
    # node grid, which is what bilinear interpolation integrates); 1 % covers the grid's error
    N = c.nodes
    cells = np.asarray(c.cells).reshape(2, 6).T
    off, half = np.asarray(c.offset), np.asarray(c.half).reshape(2, 6).T
    w = np.zeros(N)
    for f in range(6):
        na, nb = cells[f]
        wa, wb = np.ones(na + 1), np.ones(nb + 1)
        wa[[0, -1]] = wb[[0, -1]] = 0.5
        w[off[f]:off[f] + (na + 1) * (nb + 1)] = (np.outer(wa, wb) * 4 * half[f, 0] * half[f, 1] / (na * nb)).ravel()
    rest = np.asarray(c.rad).reshape(c.levels + 1, len(sc.leds), N)[-1]
    flux = np.pi * rest @ w
    power = np.array([led.power_w for led in sc.leds])
    assert np.allclose(flux / (power * rho**4 / (1 - rho)), 1.0, atol=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["cache", "path"])
def test_all_orders_equal_a_long_fixed_series(backend, random_poses, mode):
    """ρ = 0.3: 16 orders leave 0.3¹⁶ ≈ 4e-9 of the reflected power, so they are 'all' orders."""
    sc = uniform_room(0.3)
    poses = random_poses(16, seed=3, z=0.2, xy=0.7, tilt=0.1)
    kw = dict(engine="raytrace", samples=2048, paths=512, multipath=mode, seed=5, replicas=4)
    a = q.render(sc, poses, bounces="all", tolerance=1e-4, **kw)
    b = q.render(sc, poses, bounces=16, **kw)
    ra, rb = a.power_w - a.direct_w, b.power_w - b.direct_w
    assert np.array_equal(a.direct_w, b.direct_w)
    assert np.allclose(a.multipath_w, b.multipath_w[..., :3])          # the traced orders are the same numbers
    se = np.sqrt(a.reflected_stderr_w ** 2 + b.reflected_stderr_w ** 2)
    pooled = abs(ra.sum() - rb.sum()) / np.sqrt((se**2).sum())
    assert pooled < 4, pooled
    if mode == "cache":
        # cache vs cache: the same random numbers up to order 3, the rest within 0.5 % + 4σ
        assert abs(ra.sum() / rb.sum() - 1) < 5e-3
        t = a.diagnostics.truncation
        assert t.converged and t.orders >= 5 and max(t.error_fraction) <= 1e-4


def test_bounces_all_is_the_default_in_a_room(backend, random_poses):
    r = q.render("aparicio2021-room", random_poses(2, seed=1, z=0.3), engine="raytrace", samples=2048, paths=64)
    assert r.diagnostics.bounces == "all" and r.multipath_tail_w is not None and r.multipath_w.shape[-1] == 3
    assert np.allclose(r.power_w, r.direct_w + r.multipath_w.sum(-1) + r.multipath_tail_w)
    assert np.all(r.multipath_tail_w > 0)
    free = q.render("aparicio2021", random_poses(2, seed=1), engine="raytrace", samples=2048)
    assert free.diagnostics.bounces == 0 and free.multipath_tail_w is None


# --------------------------------------------------------------------------- the bare photodiode
def _pd_los(scene, pose):
    """Closed form: E·A = P (m + 1)/(2π) cos^m φ cos ψ / d² · A for ψ ≤ FoV, tilted detector."""
    led = scene.leds[0]
    m = led.pattern.order
    d = np.asarray(led.position_m) - pose[:3]
    r = np.linalg.norm(d)
    cos_phi = d[2] / r                                   # LED pointing down, receiver below
    R = q.rotation_matrix(*pose[3:])
    cos_psi = R[:, 2] @ d / r
    inside = cos_psi >= np.cos(np.radians(scene.receiver.fov_deg))
    return led.power_w * (m + 1) / (2 * np.pi) * cos_phi**m * cos_psi / r**2 * scene.receiver.area_mm2 * 1e-6 * inside


def test_photodiode_line_of_sight_is_the_closed_form(backend, pd_scene):
    sc = pd_scene.replace("receiver.fov_deg", 40.0)
    poses = np.array([[0.0, 0.0, 0.0, 0, 0, 0], [0.7, -0.4, 0.3, 0.2, -0.1, 1.0], [0.9, 0.9, 0.0, 0.0, 0.9, 0.0]])
    r = q.render(sc, poses, engine="raytrace", bounces=1, paths=64)
    ref = np.array([_pd_los(sc, p) for p in poses])
    assert r.n_quadrants == 1
    assert np.allclose(r.direct_w[:, 0, 0], ref, rtol=1e-6, atol=0)
    assert ref[2] == 0 and r.status[2, 0] == q.channel.STATUS_CODE["outside_fov"]   # 0.9 rad tilt > 40°
    h = r.dc_gain()
    assert np.allclose(h["los"][:, 0, 0], ref / sc.leds[0].power_w, rtol=1e-6)


def test_photodiode_first_bounce_matches_a_wall_quadrature(backend, pd_scene):
    """Σ over wall cells of (ρ/π) E(x) dA cos θ_x cos θ_r / d² · A (Gauss points, no ray tracing)."""
    from qadasim.engines.raytrace.scenes import box_faces

    sc = pd_scene
    pose = np.array([0.2, -0.3, 0.0, 0.0, 0.0, 0.0])
    led = sc.leds[0]
    m, P = led.pattern.order, led.power_w
    ref = 0.0
    g = np.array([-1.0, 1.0]) / np.sqrt(3.0)
    for name, M in box_faces(sc.room.size_m, sc.room.center_m).items():
        mats = sc.room.materials
        rho = (mats.floor if name == "floor" else mats.ceiling if name == "ceiling" else mats.walls).reflectance
        a, b = np.linalg.norm(M[:3, 0]), np.linalg.norm(M[:3, 1])
        na, nb = int(2 * a * 60), int(2 * b * 60)
        ua = (((np.arange(na) + 0.5) / na * 2 - 1)[:, None] + g[None] / na).ravel()
        ub = (((np.arange(nb) + 0.5) / nb * 2 - 1)[:, None] + g[None] / nb).ravel()
        U, V = np.meshgrid(ua, ub, indexing="ij")
        X = M[:3, 3] + U.ravel()[:, None] * M[:3, 0] + V.ravel()[:, None] * M[:3, 1]
        n = M[:3, 2]
        dl = X - led.position
        rl = np.linalg.norm(dl, axis=1)
        E = P * (m + 1) / (2 * np.pi) * np.clip(-dl[:, 2] / rl, 0, None) ** m * np.clip(-(dl @ n) / rl, 0, None) / rl**2
        dr_ = X - pose[:3]
        rr = np.linalg.norm(dr_, axis=1)
        cos_x = np.clip(-(dr_ @ n) / rr, 0, None)
        cos_r = np.clip(dr_[:, 2] / rr, 0, None)
        dA = 4 * a * b / len(X)
        ref += np.sum(rho / np.pi * E * dA * cos_x * cos_r / rr**2) * sc.receiver.area_mm2 * 1e-6
    r = q.render(sc, pose, engine="raytrace", bounces=1, paths=1 << 14, multipath="path")
    got, se = r.multipath_w[0, 0, 0, 0], r.multipath_stderr_w[0, 0, 0, 0]
    assert abs(got / ref - 1) < 3e-3 + 3 * se / ref, (got, ref, se)


@pytest.mark.slow
@pytest.mark.parametrize("position", [(0.0, 0.0), (0.8, 0.3)])     # the centre, and 0.2 m from a wall
def test_photodiode_orders_match_mitsuba(backend, pd_scene, mitsuba_pd_reference, position):
    """Orders 1–3 and all orders against Mitsuba's path integrator (irradiance meter): 0.3 % and 3σ."""
    depths, ref, ref_se = mitsuba_pd_reference(pd_scene, (*position, 1e-4), spp=1 << 20, reps=4)
    r = q.render(pd_scene, [[*position, 0.0, 0, 0, 0]], engine="raytrace", paths=1 << 17, multipath="path")
    cum = np.cumsum(r.multipath_w[0, 0, 0])
    se_cum = np.sqrt(np.cumsum(r.multipath_stderr_w[0, 0, 0] ** 2))
    got = np.r_[cum, cum[-1] + r.multipath_tail_w[0, 0, 0]]
    se = np.r_[se_cum, r.reflected_stderr_w[0, 0, 0]]
    for k in range(4):
        tol = max(3e-3, 3 * np.hypot(se[k], ref_se[k]) / ref[k])
        assert abs(got[k] / ref[k] - 1) < tol, (depths[k], got[k], ref[k], se[k], ref_se[k])


def test_photodiode_gives_no_image_points_and_says_so(pd_scene, capsys, tmp_path):
    with pytest.raises(q.InputError, match="photodiode gives one signal per LED and no image points"):
        q.locate(pd_scene, [[0, 0, 0, 0, 0, 0]])
    assert main(["locate", PD_SCENE, "--pose", *"000000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "photodiode" in err


# --------------------------------------------------------------------------- VLC quantities
def test_delay_statistics_of_a_hand_made_cir():
    from qadasim.channel import delay_statistics

    b = 1e-9
    h = np.zeros(10)
    h[2], h[5] = 1.0, 3.0                                  # centres 2.5 ns and 5.5 ns
    s = delay_statistics(h, b)
    mean = (2.5 * 1 + 5.5 * 3) / 4 * b
    assert s["first"] == pytest.approx(2.5e-9) and s["mean"] == pytest.approx(mean)
    assert s["mean_excess"] == pytest.approx(mean - 2.5e-9)
    assert s["rms_spread"] == pytest.approx(np.sqrt((1 * (2.5e-9 - mean) ** 2 + 3 * (5.5e-9 - mean) ** 2) / 4))
    assert np.isnan(delay_statistics(np.zeros(4), b)["mean"])


@pytest.mark.slow
def test_channel_command_and_exports(backend, pd_scene, tmp_path):
    assert main(["channel", PD_SCENE, "--engine", "raytrace", "--step", "0.5", "--paths", "64", "--bounces", "2",
                 "--out", str(tmp_path / "ch")]) == 0
    import json

    d = json.loads((tmp_path / "ch" / "channel.json").read_text())
    assert len(d["poses"]) == 25 and d["elements"] == ["PD"]
    rec = d["poses"][12]["leds"][0]
    assert rec["h_total"] == pytest.approx(rec["h_los"] + sum(rec["h_orders"]) + rec["h_tail"])
    assert 0 < rec["rms_spread_s"] < 50e-9
    assert (tmp_path / "ch" / "dc_gain_map.png").read_bytes()[:4] == b"\x89PNG"
    for suffix in (".npz", ".csv"):
        f = tmp_path / f"r{suffix}"
        assert main(["render", PD_SCENE, "--engine", "raytrace", "--pose", "0", "0", "0", "0", "0", "0", "--paths", "64",
                     "--bounces", "1", "--out", str(f)]) == 0
        assert f.stat().st_size > 0
    z = np.load(tmp_path / "r.npz")
    assert z["power_w"].shape == (1, 1, 1) and np.allclose(z["h_total"] * 1.0, z["power_w"])


@pytest.mark.parametrize("argv, name", [(["--bounces", "-1"], "--bounces"), (["--bounces", "foo"], "--bounces"),
                                        (["--tolerance", "0"], "--tolerance"), (["--orders", "0"], "--orders")])
def test_bad_order_options_are_one_line_errors(argv, name, capsys):
    rc = None
    try:
        rc = main(["render", "aparicio2021-room", "--engine", "raytrace", "--pose", *"000000", *argv])
    except SystemExit as e:                                # argparse: not an integer or "all"
        rc = e.code
    assert rc == 2
    assert name in capsys.readouterr().err
