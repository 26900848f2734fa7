"""The analytic QADA model against closed forms, symmetry and an independent point-membership count."""
import math

import numpy as np
import pytest

import qadasim as q
from qadasim.config import parse_scene
from qadasim.emission import intensity
from qadasim.sensor.area import (QUADRANTS, clip_halfplane, polygon_area, polygon_disc_area, quadrant_areas_of,
                                  rect_disc_area)
from qadasim.sensor.qada import quadrant_areas, ratios, window_transmittance

H, L, G = 2.55e-3, 2.75e-3, 42e-6


def _scene(**receiver):
    base = q.load_scene("aparicio2021").model_dump(mode="json")
    rcv = base["receiver"]
    for k, v in receiver.items():
        rcv[k].update(v) if isinstance(v, dict) and isinstance(rcv.get(k), dict) else rcv.__setitem__(k, v)
    return parse_scene(base)


def _dirs(n, tan_max, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-tan_max, tan_max, (n, 2))
    v = np.c_[u, np.ones(n)]
    return v / np.linalg.norm(v, axis=1, keepdims=True), u


# ----------------------------------------------------------------------------- exact areas
def test_disc_area_primitives():
    r = 1.0
    # whole disc, half disc, a quadrant, and a small inside square
    assert rect_disc_area(-2, 2, -2, 2, r) == pytest.approx(math.pi)
    assert rect_disc_area(0, 2, -2, 2, r) == pytest.approx(math.pi / 2)
    assert rect_disc_area(0, 2, 0, 2, r) == pytest.approx(math.pi / 4)
    assert rect_disc_area(-0.1, 0.2, -0.3, 0.1, r) == pytest.approx(0.3 * 0.4)
    # circular segment beyond x = 0.5: r² acos(d/r) − d sqrt(r² − d²)
    seg = math.acos(0.5) - 0.5 * math.sqrt(0.75)
    assert rect_disc_area(0.5, 2, -2, 2, r) == pytest.approx(seg)
    sq = np.array([[[0.5, -2], [2, -2], [2, 2], [0.5, 2]]], float)
    assert polygon_disc_area(sq, r)[0] == pytest.approx(seg)


def test_quadrant_areas_by_greens_theorem_equal_clipping():
    # an independent method (clip the polygon, then its shoelace or disc area) on random convex
    # polygons of either orientation, padded, with gaps through vertices, with and without the disc
    rng = np.random.default_rng(0)
    for i in range(300):
        K = rng.integers(3, 12)
        ang = np.sort(rng.uniform(0, 2 * np.pi, K))
        pts = np.stack([np.cos(ang), np.sin(ang)], 1) * rng.uniform(0.5, 2) + rng.normal(0, 1, 2)
        pts = pts[::-1] if i % 2 else pts
        pts = np.concatenate([pts, np.repeat(pts[-1:], 3, 0)]) if i % 3 == 0 else pts
        g = 0.0 if i % 7 == 0 else abs(pts[0, i % 2]) if i % 4 == 0 else rng.uniform(0, 0.5)
        r = None if i % 2 == 0 else rng.uniform(0.3, 3)
        want = []
        for sx, sy in QUADRANTS:
            c = clip_halfplane(clip_halfplane(pts[None], np.array([-sx, 0.0]), -g), np.array([0.0, -sy]), -g)
            want.append(polygon_area(c)[0] if r is None else polygon_disc_area(c, r)[0])
        np.testing.assert_allclose(quadrant_areas_of(pts[None], g, r)[0], want, rtol=0, atol=1e-12)
    # a fine polygon of a disc (radius 1, centre c) on the quadrants of a gap-free diode: the
    # disc's own quadrant areas in closed form (the rectangle primitive, shifted)
    n = 4096
    a = np.arange(n) * 2 * np.pi / n
    circ = np.stack([np.cos(a), np.sin(a)], 1) * math.sqrt((2 * np.pi / n) / math.sin(2 * np.pi / n))
    for c in ([0.3, -0.2], [1.5, 0.4]):
        got = quadrant_areas_of(circ[None] + np.array(c), 0.0, 5.0)[0]
        want = [rect_disc_area(*(((0, 9) if sx > 0 else (-9, 0)) - np.array(c[0])),
                               *(((0, 9) if sy > 0 else (-9, 0)) - np.array(c[1])), 1.0) for sx, sy in QUADRANTS]
        np.testing.assert_allclose(got, np.ravel(want), atol=2e-6)


def test_linear_law_with_gap():
    """Inside the diode: p = 2·spot/(l − g) exactly, spot centre = −h·(v_x, v_y)/v_z."""
    sc = q.load_scene("aparicio2021")
    v, u = _dirs(2000, 0.5)
    for method in ("rect", "polygon"):
        px, py = ratios(quadrant_areas(sc.receiver, v, method))
        np.testing.assert_allclose(px, 2 * (-H * u[:, 0]) / (L - G), atol=1e-12)
        np.testing.assert_allclose(py, 2 * (-H * u[:, 1]) / (L - G), atol=1e-12)


def test_saturation_and_miss():
    sc = q.load_scene("aparicio2021")
    # spot wholly right of the centre line: p_x = −1 (image point on the left → spot on the right)
    v = np.array([[-0.7, 0.0, 1.0]])
    v /= np.linalg.norm(v)
    px, py = ratios(quadrant_areas(sc.receiver, v))
    assert px[0] == pytest.approx(1.0) and py[0] == pytest.approx(0.0, abs=1e-12)
    # spot entirely off the diode: no power at all
    v = np.array([[3.0, 0.0, 1.0]]) / math.sqrt(10)
    assert np.all(quadrant_areas(sc.receiver, v) == 0)


def test_total_los_power_closed_form():
    """Gap-free diode, spot inside: ΣP = P_t (m+1)/(2π d²) cos^m φ cos ψ l²."""
    for half in (60.0, 25.0):
        data = q.load_scene("aparicio2021").model_dump(mode="json")
        data["receiver"]["diode"]["gap_um"] = 0.0
        for led in data["leds"]:
            led["pattern"] = {"type": "lambertian", "half_angle_deg": half}
        sc = parse_scene(data)
        rng = np.random.default_rng(3)
        n = 300
        poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
                      rng.uniform(0, 2 * np.pi, n)]
        r = q.render(sc, poses)
        m = -math.log(2) / math.log(math.cos(math.radians(half)))
        for k, led in enumerate(sc.leds):
            d = led.position - poses[:, :3]
            dist = np.linalg.norm(d, axis=1)
            cos_phi = d[:, 2] / dist                       # LED points straight down
            n_rcv = q.rotation_matrix(*poses[:, 3:].T)[:, :, 2]
            cos_psi = np.einsum("ij,ij->i", n_rcv, d) / dist
            want = led.power_w * (m + 1) / (2 * math.pi * dist**2) * cos_phi**m * cos_psi * L**2
            np.testing.assert_allclose(r.power_w[:, k].sum(-1), want, rtol=1e-12)


def test_centre_pose_symmetry():
    sc = q.load_scene("aparicio2021")
    r = q.render(sc, q.Pose(0, 0, 0))
    P = r.power_w[0]
    tot = P.sum(-1)
    np.testing.assert_allclose(tot, tot[0], rtol=1e-13)
    px, py = r.ratios()
    # L1 at (+,+) images at (+,+): its spot falls on Q3, so p_x, p_y < 0 (docs/conventions.md §2 signs)
    signs = np.sign(np.c_[px[0], py[0]])
    np.testing.assert_array_equal(signs, [[-1, -1], [1, -1], [1, 1], [-1, 1]])
    np.testing.assert_allclose(np.abs(px[0]), abs(px[0, 0]), rtol=1e-13)
    # quadrant powers are the same set, permuted by the 90° symmetry
    for k in range(4):
        np.testing.assert_allclose(np.sort(P[k]), np.sort(P[0]), rtol=1e-13)
    assert np.argmax(P[0]) == 2  # Q3 for L1


# ----------------------------------------------------------------------------- membership truth
def _membership_areas(rcv, v, n=1500):
    """Count diode-plane grid points whose ray back along +v clears the hole (independent truth)."""
    a, d = rcv.aperture, rcv.diode
    r = d.radius
    xs = (np.arange(n) + 0.5) / n * 2 * r - r
    X, Y = np.meshgrid(xs, xs)
    cell = (2 * r / n) ** 2
    cd, sd = math.cos(d.rotation), math.sin(d.rotation)
    bx, by = cd * X - sd * Y - a.offset[0], sd * X + cd * Y - a.offset[1]   # diode → body (origin: hole)
    lit = np.ones_like(X, bool)
    ca, sa = math.cos(-a.rotation), math.sin(-a.rotation)
    for z0 in {+a.thickness / 2, -a.thickness / 2}:
        if rcv.window is None:
            off = (z0 + a.height) * v[:2] / v[2]
        else:
            tw, nn = rcv.window.thickness, rcv.window.refractive_index
            st = math.hypot(v[0], v[1]) / nn                       # Snell: sin θ_t
            tan_t = st / math.sqrt(1 - st * st)
            w = v[:2] / max(math.hypot(v[0], v[1]), 1e-300)
            off = (z0 + a.height - tw) * v[:2] / v[2] + tw * tan_t * w
        px, py = bx + off[0], by + off[1]
        hx, hy = ca * px - sa * py, sa * px + ca * py
        lit &= (np.abs(hx) <= a.side / 2) & (np.abs(hy) <= a.side / 2)
    inside = X**2 + Y**2 <= r * r
    g2 = d.gap / 2
    out = []
    for sx, sy in [(1, 1), (-1, 1), (-1, -1), (1, -1)]:
        quad = (sx * X >= g2) & (sy * Y >= g2)
        out.append(np.sum(lit & inside & quad) * cell)
    return np.array(out)


@pytest.mark.parametrize("rcv_kw", [
    dict(aperture={"rotation_deg": 17.0, "offset_mm": [0.3, -0.2]}),
    dict(aperture={"thickness_mm": 0.6}, diode={"rotation_deg": -5.0}),
    dict(aperture={"thickness_mm": 0.4}, window={"thickness_mm": 1.0, "refractive_index": 1.5}),
])
def test_polygon_model_vs_point_membership(rcv_kw):
    rcv = _scene(**rcv_kw).receiver
    v, _ = _dirs(6, 0.75, seed=5)
    for vi in v:
        want = _membership_areas(rcv, vi)
        got = quadrant_areas(rcv, vi[None], "polygon")[0]
        # grid counting error ~ perimeter · cell size
        np.testing.assert_allclose(got, want, atol=2e-3 * L * L)


def test_rect_equals_polygon_for_axis_aligned():
    rcv = _scene(aperture={"thickness_mm": 0.5}, window={"thickness_mm": 0.8, "refractive_index": 1.6}).receiver
    v, _ = _dirs(3000, 1.2, seed=7)   # includes disc-edge and saturated spots
    np.testing.assert_allclose(quadrant_areas(rcv, v, "rect"), quadrant_areas(rcv, v, "polygon"), atol=1e-15)


def test_thick_plate_vignetting_closed_form():
    T = 0.5e-3
    rcv = _scene(aperture={"thickness_mm": 0.5}, diode={"gap_um": 0.0}).receiver
    v, u = _dirs(500, 0.3, seed=2)
    lit = quadrant_areas(rcv, v).sum(-1)
    np.testing.assert_allclose(lit, (L - T * np.abs(u[:, 0])) * (L - T * np.abs(u[:, 1])), rtol=1e-12)


def test_window_shortens_focal_length():
    tw, n = 1.0e-3, 1.5
    rcv = _scene(window={"thickness_mm": 1.0, "refractive_index": 1.5}, diode={"gap_um": 0.0}).receiver
    for th in (1e-4, 0.3):
        v = np.array([[math.sin(th), 0, math.cos(th)]])
        px, _ = ratios(quadrant_areas(rcv, v))
        spot = -px[0] * L / 2
        want = (H - tw) * math.tan(th) + tw * math.tan(math.asin(math.sin(th) / n))
        assert spot == pytest.approx(want, rel=1e-10)
    # paraxially the effective focal length is h − t (1 − 1/n)
    assert spot / math.tan(th) < H
    np.testing.assert_allclose(window_transmittance(rcv, np.array([1.0])), (1 - ((n - 1) / (n + 1)) ** 2) ** 2)


def test_behind_and_flags():
    sc = q.load_scene("aparicio2021")
    r = q.render(sc, q.Pose(0, 0, 0, math.radians(100), 0, 0))   # tipped past the horizon
    assert set(r.status[0]) <= {1, 3}
    assert np.all(r.power_w[r.status != 0] == 0)
    px, _ = r.ratios()
    assert np.all(np.isnan(px[r.status != 0]))


def test_tabulated_pattern_normalisation():
    data = q.load_scene("aparicio2021").model_dump(mode="json")
    lam = parse_scene(data)
    for led in data["leds"]:
        led["pattern"] = {"type": "table", "file": "assets/patterns/lambertian_m1.csv"}
    tab = parse_scene(data)
    c = np.cos(np.radians([0, 10, 33.3, 60, 89]))
    # piecewise-linear table of cos φ at 1° steps: interpolation error < 2e-5 relative
    np.testing.assert_allclose(intensity(tab.leds[0], c), intensity(lam.leds[0], c), rtol=2e-4)
    # the normalisation: ∫ I dΩ = P_t, by independent quadrature
    phi = np.linspace(0, np.pi / 2, 20001)
    I = intensity(tab.leds[0], np.cos(phi))
    total = 2 * np.pi * np.trapezoid(I * np.sin(phi), phi)
    assert total == pytest.approx(tab.leds[0].power_w, rel=1e-6)
