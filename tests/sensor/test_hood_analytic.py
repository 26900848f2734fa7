"""The hood (a square tube on the aperture plate) in the analytic QADA model.

Truths: a hood of height 0 is no hood (bit for bit); the closed form of a black hood's clipping
(along an axis the hole's shadow loses h·|t| − (s − l)/2 of its width, all of it beyond
h·|t| = (s + l)/2, so the cutoff tangent is (s + l)/(2h), s/h for a flush hood); the two
independent exact area codes (rectangle closed form, polygon clipping) agree; a point-membership
count of diode points whose ray clears the hole and the hood's top opening; the analytic model
refuses a reflective hood, naming the key.
"""
import math

import numpy as np
import pytest

import qadasim as q
from qadasim.config import parse_scene
from qadasim.errors import OptionsError, SceneError
from qadasim.sensor.laws import last_light
from qadasim.sensor.qada import quadrant_areas, quadrant_powers, ratios_from_direction

L = 2.75e-3


def _scene(hood=None, **receiver):
    base = q.load_scene("aparicio2021").model_dump(mode="json")
    rcv = base["receiver"]
    for k, v in receiver.items():
        rcv[k] = (rcv.get(k) or {}) | v if isinstance(v, dict) else v
    if hood is not None:
        rcv["hood"] = rcv["hood"] | hood
    return parse_scene(base)


def _dirs(n, tan_max, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-tan_max, tan_max, (n, 2))
    v = np.c_[u, np.ones(n)]
    return v / np.linalg.norm(v, axis=1, keepdims=True), u


#: a diode so large that it never clips, without a gap: the lit area is the spot's
BIG = dict(diode={"diameter_mm": 60.0, "gap_um": 0.0}, housing={"inner_side_mm": 62.0},
           aperture={"plate_side_mm": 70.0})


def _width(t, s, h, l=L):
    """Closed form: width of the hole's shadow left by the hood's opening along one axis [m]."""
    return np.clip((s + l) / 2 - h * np.abs(t), 0.0, l)


# ----------------------------------------------------------------------------- no hood
@pytest.mark.parametrize("kw", [{}, dict(aperture={"thickness_mm": 0.4}),
                                dict(window={"thickness_mm": 1.0, "refractive_index": 1.5}),
                                dict(aperture={"rotation_deg": 12.0})])
def test_a_hood_of_height_zero_is_no_hood(kw):
    v, _ = _dirs(2000, 1.5, seed=1)
    bare = _scene(**kw).receiver
    for hood in ({"height_mm": 0.0, "inner_side_mm": 4.0}, {"height_mm": None}):
        rcv = _scene(hood=hood, **kw).receiver
        assert not rcv.hood.enabled
        for m in ("rect", "polygon") if not kw.get("aperture", {}).get("rotation_deg") else ("polygon",):
            np.testing.assert_array_equal(quadrant_areas(rcv, v, m), quadrant_areas(bare, v, m))


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("s_mm,h_mm", [(2.75, 3.0), (5.0, 4.0), (6.5, 10.0)])
def test_black_hood_clips_by_the_closed_form(s_mm, h_mm):
    """Big gap-free diode, thin plate: lit area = w(t_x)·w(t_y), w = clip((s + l)/2 − h|t|, 0, l)."""
    rcv = _scene(hood={"height_mm": h_mm, "inner_side_mm": s_mm}, **BIG).receiver
    v, u = _dirs(3000, 1.2, seed=3)
    s, h = s_mm * 1e-3, h_mm * 1e-3
    want = _width(u[:, 0], s, h) * _width(u[:, 1], s, h)
    for m in ("rect", "polygon"):
        np.testing.assert_allclose(quadrant_areas(rcv, v, m).sum(-1), want, rtol=1e-12, atol=1e-20)
    assert (want == 0).sum() > 100 and ((want > 0) & (want < L * L * 0.99)).sum() > 100   # both regimes seen


def test_thick_plate_hood_stands_on_the_top_face():
    """Thick plate (T): the hood stands on the top face, so its opening is H above the hole's top
    edge and H + T above its bottom edge; the far side is cut by the opening against the bottom
    edge, the near side by the two edges of the hole: per axis the width is
    clip(min(l − T|t|, (s + l)/2 − (H + T)|t|), 0, ·)."""
    T, H, s = 0.5e-3, 3e-3, 4e-3
    rcv = _scene(hood={"height_mm": 3.0, "inner_side_mm": 4.0}, **(BIG | {"aperture": BIG["aperture"] | {"thickness_mm": 0.5}})).receiver
    v, u = _dirs(2000, 1.0, seed=4)
    w = lambda t: np.clip(np.minimum(L - T * np.abs(t), (s + L) / 2 - (H + T) * np.abs(t)), 0, None)
    np.testing.assert_allclose(quadrant_areas(rcv, v).sum(-1), w(u[:, 0]) * w(u[:, 1]), rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("s_mm,h_mm", [(2.75, 4.0), (4.0, 6.0)])
def test_a_tall_hood_cuts_everything_beyond_its_cutoff(s_mm, h_mm):
    """The field of view's edge becomes the hood's cutoff tan θ = (s + l)/(2h) (s/h when flush) —
    found by bisection on the model, on the real diode (gap, disc) — and nothing is lit beyond it."""
    rcv = _scene(hood={"height_mm": h_mm, "inner_side_mm": s_mm}).receiver
    s, h = s_mm * 1e-3, h_mm * 1e-3
    cut = (s + L) / (2 * h)
    assert cut < last_light(_scene().receiver)                       # the hood, not the diode, limits
    if s_mm == 2.75:
        assert cut == pytest.approx(s / h, rel=1e-12)
    for az in (0.0, math.pi / 2, math.pi):
        assert last_light(rcv, az) == pytest.approx(cut, rel=1e-9)
    # beyond the cutoff along either axis nothing at all; a diagonal is cut by its larger component
    v, u = _dirs(4000, 1.5, seed=6)
    dark = np.max(np.abs(u), axis=1) >= cut
    a = quadrant_areas(rcv, v).sum(-1)
    assert dark.sum() > 100 and np.all(a[dark] == 0)
    near_axis = (np.max(np.abs(u), axis=1) < 0.95 * cut) & (np.min(np.abs(u), axis=1) < 0.2)   # (diagonals fall off the disc)
    assert near_axis.sum() > 100 and np.all(a[near_axis] > 0)


def test_no_clipping_below_the_hood_onset():
    """Within h·|t| ≤ (s − l)/2 on both axes the hood shades nothing: the areas equal the bare
    receiver's exactly (real diode)."""
    s, h = 6e-3, 5e-3
    rcv = _scene(hood={"height_mm": 5.0, "inner_side_mm": 6.0}).receiver
    bare = _scene().receiver
    onset = (s - L) / (2 * h)
    v, u = _dirs(3000, 1.3 * onset, seed=8)
    inside = np.max(np.abs(u), axis=1) <= onset
    a, b = quadrant_areas(rcv, v), quadrant_areas(bare, v)
    np.testing.assert_array_equal(a[inside], b[inside])
    assert np.any(a[~inside].sum(-1) < b[~inside].sum(-1) * (1 - 1e-6))


# ----------------------------------------------------------------------------- membership truth
def _membership(rcv, v, n=1400):
    """Count diode grid points whose ray back along +v clears the hole's top and bottom and the
    hood's top opening (windowless; independent of the model's clipping code)."""
    a, d, hd = rcv.aperture, rcv.diode, rcv.hood
    r = d.radius
    xs = (np.arange(n) + 0.5) / n * 2 * r - r
    X, Y = np.meshgrid(xs, xs)
    bx, by = X - a.offset[0], Y - a.offset[1]                       # diode → body (hole centred)
    ca, sa = math.cos(-a.rotation), math.sin(-a.rotation)
    lit = np.ones_like(X, bool)
    for z0 in {a.thickness / 2, -a.thickness / 2}:
        px, py = bx + (z0 + a.height) * v[0] / v[2], by + (z0 + a.height) * v[1] / v[2]
        hx, hy = ca * px - sa * py, sa * px + ca * py
        lit &= (np.abs(hx) <= a.side / 2) & (np.abs(hy) <= a.side / 2)
    zt = a.thickness / 2 + hd.height + a.height
    half = hd.inner_side_of(a) / 2
    lit &= (np.abs(bx + zt * v[0] / v[2]) <= half) & (np.abs(by + zt * v[1] / v[2]) <= half)
    g2 = d.gap / 2
    return np.array([np.sum(lit & (X**2 + Y**2 <= r * r) & (sx * X >= g2) & (sy * Y >= g2))
                     for sx, sy in [(1, 1), (-1, 1), (-1, -1), (1, -1)]]) * (2 * r / n) ** 2


@pytest.mark.parametrize("kw", [dict(aperture={"offset_mm": [0.3, -0.2], "thickness_mm": 0.3}),
                                dict(aperture={"rotation_deg": 20.0})])
def test_hood_areas_match_point_membership(kw):
    rcv = _scene(hood={"height_mm": 3.0, "inner_side_mm": 4.2}, **kw).receiver
    v, _ = _dirs(8, 0.7, seed=9)
    for vi in v:
        got = quadrant_areas(rcv, vi[None])[0]
        np.testing.assert_allclose(got, _membership(rcv, vi), atol=2e-3 * L * L)
    if not kw["aperture"].get("rotation_deg"):
        np.testing.assert_allclose(quadrant_areas(rcv, v, "rect"), quadrant_areas(rcv, v, "polygon"), atol=1e-15)


def test_round_hole_under_a_hood_is_a_circular_segment():
    """A round hole of diameter d under a flush hood (s = d), light along x at tangent t: the lit
    region is the disc cut by the chord at distance e = d/2 − h·t from its centre (closed form
    r²·acos(−e/r) + e·√(r² − e²))."""
    d, h = 2.75e-3, 2e-3
    rcv = _scene(hood={"height_mm": 2.0}, **BIG).replace({"receiver.aperture.shape": "round",
                                                          "receiver.aperture.diameter_mm": 2.75}).receiver
    t = np.linspace(0.0, 1.45, 30)                                             # cutoff d/h = 1.375
    v = np.c_[t, 0 * t, np.ones_like(t)]
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r = d / 2 * math.sqrt((2 * math.pi / 64) / math.sin(2 * math.pi / 64))     # the model's 64-gon radius
    e = np.clip(d / 2 - h * t, -r, r)
    seg = r * r * np.arccos(np.clip(-e / r, -1, 1)) + e * np.sqrt(np.maximum(r * r - e * e, 0))
    got = quadrant_areas(rcv, v).sum(-1)
    np.testing.assert_allclose(got, seg, atol=5e-3 * d * d)                    # 64-gon vs circle
    # the model's area-preserving 64-gon pokes 0.08 % beyond d/2 on the axes, where the flush hood trims it
    assert got[-1] == 0 and got[0] == pytest.approx(math.pi * d * d / 4, rel=1e-4)


def test_a_hood_shifts_the_ratios_only_once_it_clips():
    """The ratios are the bare receiver's below the onset and move away from the pinhole law
    beyond it (the hood shades the spot's far side)."""
    rcv = _scene(hood={"height_mm": 4.0, "inner_side_mm": 5.0}).receiver
    bare = _scene().receiver
    onset = (5e-3 - L) / (2 * 4e-3)
    t = np.array([[0.5 * onset, 0.0], [1.3 * onset, 0.0]])
    a, b = ratios_from_direction(rcv, t), ratios_from_direction(bare, t)
    np.testing.assert_array_equal(a[0], b[0])
    assert abs(a[1, 0]) > abs(b[1, 0]) + 1e-3         # the lit part lies further out: |p_x| grows


# ----------------------------------------------------------------------------- refusals
def test_the_analytic_model_refuses_a_reflective_hood():
    sc = _scene(hood={"height_mm": 3.0, "reflectance": 0.4})
    v = np.array([[0.0, 0.0, 1.0]])
    for call in (lambda: quadrant_areas(sc.receiver, v), lambda: quadrant_powers(sc.receiver, v, np.ones(1)),
                 lambda: q.render(sc, np.zeros((1, 6)))):
        with pytest.raises(OptionsError, match=r"^receiver\.hood\.reflectance: 0\.4 > 0 .*raytrace.*direct = 'raytrace'"):
            call()
    # a black hood is fine
    assert quadrant_areas(_scene(hood={"height_mm": 3.0}).receiver, v).sum() > 0


@pytest.mark.parametrize("hood,match", [
    ({"height_mm": 3.0, "inner_side_mm": 2.0}, r"receiver\.hood\.inner_side_mm: the hood \(2\.0 mm inside\) must be at least"),
    ({"height_mm": 3.0, "inner_side_mm": 11.8}, r"receiver\.hood\.inner_side_mm: the hood and its walls"),
    ({"height_mm": -1.0}, r"receiver\.hood\.height_mm: Input should be greater than or equal to 0"),
    ({"reflectance": 1.2}, r"receiver\.hood\.reflectance: Input should be less than or equal to 1"),
])
def test_hood_validation_names_the_key(hood, match):
    with pytest.raises(SceneError, match=match):
        q.load_scene("aparicio2021").replace({f"receiver.hood.{k}": v for k, v in hood.items()})


def test_hood_extent_of_a_turned_hole():
    """A turned square hole's extent along the body axes is side·(|cos ρ| + |sin ρ|): the default
    hood is flush with it, and a narrower one is refused."""
    sc = _scene(hood={"height_mm": 2.0}, aperture={"rotation_deg": 30.0})
    want = 2.75e-3 * (math.cos(math.radians(30)) + math.sin(math.radians(30)))
    assert sc.receiver.hood.inner_side_of(sc.receiver.aperture) == pytest.approx(want, rel=1e-12)
    with pytest.raises(SceneError, match="at least the hole's extent"):
        sc.replace("receiver.hood.inner_side_mm", 3.0)
