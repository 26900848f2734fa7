"""The hood in the ray tracer and the hybrid engine, against truths not computed with them.

* black hood: the analytic model's exact clipping (an independent implementation: interval
  algebra against traced mesh walls) at incidence angles across the hood's onset and cutoff, to
  the tracer's stated Monte Carlo error;
* reflective hood: its first reflection against a quadrature over the wall (Lambertian radiance
  ρE/π, the hole's solid angle seen from each wall element, numpy only);
* the angular table's range still bounds the light (black hood), the whole hemisphere for a
  reflective one; the response's étendue against a closed-form quadrature;
* the hybrid engine's reflected light falls with a hood, its direct light is untouched below
  the onset angle.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import qadasim as q
from qadasim import load_scene, render
from qadasim.engines.analytic import render_analytic
from qadasim.engines.hybrid import response_coeffs
from qadasim.sensor.qada import quadrant_areas

pytestmark = pytest.mark.raytrace

L_MM, H_AP_MM = 2.75, 2.55
#: coarse probes (seconds to build), as in test_probes.py
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


@pytest.fixture()
def probe_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    return tmp_path / "probes"


def _hooded(name="aparicio2021", **hood):
    return load_scene(name).replace({f"receiver.hood.{k}": v for k, v in hood.items()})


def _tilts():
    """Poses under L1 (0.6, 0.6, 3.4) m tilted about y, x and the diagonal by 0…40°: every LED
    then arrives at its own angle, across the hood's onset (16°) and cutoff (44°)."""
    out = []
    for th in np.radians([0, 8, 16, 22, 28, 34, 40]):
        out += [[0.6, 0.6, 0, 0, th, 0], [0.6, 0.6, 0, th, 0, 0], [0.6, 0.6, 0, th / math.sqrt(2), th / math.sqrt(2), 0.3]]
    return np.array(out)


# --------------------------------------------------------------------------- black hood: direct light
def test_black_hood_direct_light_matches_the_analytic_clipping(backend):
    """Parallel rays (the analytic model's assumption), 8 replicas: the traced per-quadrant power
    of a receiver with a black hood (s = 5 mm, H = 4 mm) equals the analytic clipping to the
    stated standard error: normalized errors of RMS ≈ 1 and none beyond 5σ (+ 1e-4 relative,
    float32 geometry); the hood changes many of these powers by ≫ 100σ, so a wrong clipping fails."""
    sc = _hooded(height_mm=4.0, inner_side_mm=5.0)
    poses = _tilts()
    r = render(sc, poses, engine="raytrace", source="parallel", samples=65536, replicas=8, seed=2)
    ref = render_analytic(sc, poses).power_w
    bare = render_analytic(load_scene("aparicio2021"), poses).power_w
    tot = ref.sum(-1, keepdims=True)
    big = ref >= 0.02 * np.where(tot > 0, tot, np.inf)
    assert big.sum() > 150
    se = r.stderr_w[big]
    z = (r.direct_w - ref)[big] / np.maximum(se, 1e-9 * ref[big])
    assert 0.4 < np.sqrt(np.mean(z**2)) < 1.6, np.sqrt(np.mean(z**2))
    assert np.all(np.abs(r.direct_w - ref)[big] <= 5 * se + 1e-4 * ref[big])
    assert np.all(r.direct_w[ref == 0] == 0)                        # cut light stays cut
    cut = np.abs(bare - ref) > 100 * r.stderr_w
    assert cut.sum() > 40 and (ref[cut] == 0).sum() > 10             # clipped and cut off entirely


# --------------------------------------------------------------------------- reflective hood
def _first_bounce_quadrature(rcv, theta: float, rho: float, nw: int = 48, nq: int = 140) -> np.ndarray:
    """(4,) power on Q1..Q4 [W] after exactly one reflection on the hood's +x wall, for a parallel
    beam of unit irradiance (1 W/m² normal to it) travelling along (sin θ, 0, −cos θ), thin plate.

    The beam lights the wall x = s/2 for z ∈ [max(0, H − s/tan θ), H] (plate at z = 0) with
    irradiance sin θ; each wall element is a Lambertian source of radiance ρ sin θ/π; its power
    through the hole element dA_q at Q is L cos_w (z_X/|X − Q|) dA_q / |X − Q|² dA_w, landing at the
    central projection of Q on the diode plane z = −h (classified into the pads). Units: mm, then W."""
    s, H, l, h = rcv.hood.inner_side_mm, rcv.hood.height_mm, L_MM, H_AP_MM
    R, g = rcv.diode.diameter_mm / 2, rcv.diode.gap_um * 1e-3
    t = math.tan(theta)
    z0 = max(0.0, H - s / t)
    zw = z0 + (np.arange(nw) + 0.5) / nw * (H - z0)
    yw = -s / 2 + (np.arange(nw) + 0.5) / nw * s
    dA_w = (H - z0) / nw * s / nw
    L = rho * math.sin(theta) / math.pi                        # [W/(m² sr)]
    qs = -l / 2 + (np.arange(nq) + 0.5) / nq * l
    QX, QY = np.meshgrid(qs, qs, indexing="ij")
    QX, QY = QX.ravel(), QY.ravel()
    dA_q = (l / nq) ** 2
    out = np.zeros(4)
    for z in zw:
        for y in yw:
            dx, dy, dz = s / 2 - QX, y - QY, z                 # X − Q
            r2 = dx * dx + dy * dy + dz * dz
            r = np.sqrt(r2)
            w = L * (dx / r) * (dz / r) / r2 * dA_q * dA_w     # cos_w · cos_q / r² [mm⁴ W/(m² sr)/mm²]
            k = (z + h) / z                                    # diode plane: P = X + (Q − X)·k
            px, py = s / 2 - dx * k, y - dy * k
            on = (px * px + py * py <= R * R) & (np.abs(px) >= g / 2) & (np.abs(py) >= g / 2)
            for j, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
                out[j] += w[on & (sx * px > 0) & (sy * py > 0)].sum()
    return out * 1e-6                                          # mm² → m²


def _beam(rs, theta: float, n: int, seed: int, max_events=None, face=None):
    """Trace a parallel beam (unit irradiance normal to it, travelling (sin θ, 0, −cos θ)) from
    just above ``face`` (default: the assembly's entry face; its lift ignored): (4,) power per
    quadrant [W]."""
    import drjit as dr
    import mitsuba as mi

    from qadasim.engines.raytrace.receiver_trace import trace_receiver

    f = face if face is not None else rs.assembly.entry[0]
    rng = np.random.default_rng(seed)
    uv = (np.c_[(np.arange(n) + 0.5) / n, np.modf(np.arange(n) * 0.6180339887498949)[0]] + rng.random(2)) % 1.0
    y = f.origin + uv[:, :1] * f.e1 + uv[:, 1:] * f.e2
    d = np.array([math.sin(theta), 0.0, -math.cos(theta)])
    o = y - 1e-4 * d
    quad, wt, *_ = trace_receiver(rs, mi.Point3f(*[mi.Float(o[:, k].astype(np.float32)) for k in range(3)]),
                                  mi.Vector3f(*map(float, d)), mi.Bool(True), max_events=max_events,
                                  key=mi.UInt32(rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)))
    dr.eval(quad, wt)
    qn, wn = np.asarray(quad), np.asarray(wt, float)
    per_ray = f.area_mm2 * 1e-6 / n * math.cos(theta)           # [m²] of beam cross-section per ray
    return np.array([wn[qn == j].sum() for j in range(4)]) * per_ray


@pytest.mark.slow
def test_reflective_hood_first_reflection_matches_a_wall_quadrature(backend):
    """A Lambertian hood (ρ = 0.3, s = 4 mm, H = 4 mm), beam at 35° along x: the tracer's light
    after exactly one wall reflection (at most two events: the wall, the pad; the black hood's
    direct light subtracted, same rays) equals the quadrature, per quadrant, to 2 % + 4σ; all
    orders add a little more."""
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    theta, rho = math.radians(35.0), 0.3
    refl = _hooded(height_mm=4.0, inner_side_mm=4.0, reflectance=rho).receiver
    black = _hooded(height_mm=4.0, inner_side_mm=4.0).receiver
    rs_r, rs_b = receiver_scene(build_receiver(refl)), receiver_scene(build_receiver(black))
    assert rs_r.assembly.entry[0].area_mm2 == pytest.approx(16.0) and rs_r.assembly.entry[0].lift_mm == 0
    n, K = 1 << 21, 4
    first = np.array([_beam(rs_r, theta, n, k, max_events=2) for k in range(K)])
    allo = np.array([_beam(rs_r, theta, n, k) for k in range(K)])
    # the same rays through the black hood: only light that never touched the walls
    top = rs_r.assembly.entry[0]
    direct = np.array([_beam(rs_b, theta, n, k, face=top) for k in range(K)])
    want = _first_bounce_quadrature(refl, theta, rho)
    got = (first - direct).mean(0)
    se = (first - direct).std(0, ddof=1) / math.sqrt(K)
    big = want > 0.05 * want.sum()
    assert big.sum() >= 2 and want.sum() > 0.02 * direct.mean(0).sum()   # the reflection matters
    assert np.all(np.abs(got - want)[big] <= 0.02 * want[big] + 4 * se[big]), (got, want, se)
    more = (allo - first).mean(0)
    assert np.all(more >= -4 * se) and more.sum() > 0
    # the analytic model refuses it, the ray tracer's direct light gains the walls' light
    sc = _hooded(height_mm=4.0, inner_side_mm=4.0, reflectance=rho)
    with pytest.raises(q.errors.OptionsError, match=r"^receiver\.hood\.reflectance"):
        render_analytic(sc, np.zeros((1, 6)))


def test_a_flush_reflective_hood_changes_nothing_at_normal_incidence(backend):
    """s = l: a vertical beam never touches the walls, so reflectance 0.8 and 0 give the same rays."""
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    a = _beam(receiver_scene(build_receiver(_hooded(height_mm=3.0, reflectance=0.8).receiver)), 0.0, 1 << 18, 0)
    b = _beam(receiver_scene(build_receiver(_hooded(height_mm=3.0).receiver)), 0.0, 1 << 18, 0)
    c = _beam(receiver_scene(build_receiver(load_scene("aparicio2021").receiver)), 0.0, 1 << 18, 0)
    assert a.sum() > 0 and np.allclose(a, b, rtol=1e-6) and np.allclose(b, c, rtol=1e-6)


# --------------------------------------------------------------------------- angular table
def test_angular_table_range_bounds_the_light_with_a_hood(backend):
    """Black hood: the straight-ray bound from the (sampled) hole still holds — every direction
    the analytic model lights lies inside it, and the table's rim is dark. Reflective: the whole
    hemisphere (the walls turn light from anywhere into the hole)."""
    from qadasim.engines.raytrace.angular import build_table, table_range
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    sc = _hooded(height_mm=2.0, inner_side_mm=5.0)
    asm = build_receiver(sc.receiver)
    (x0, x1), (y0, y1) = table_range(asm)
    tx = np.tan(np.linspace(-1.5, 1.5, 601))
    T = np.stack(np.meshgrid(tx, tx, indexing="ij"), -1).reshape(-1, 2)
    v = np.c_[T, np.ones(len(T))]
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    lit = quadrant_areas(sc.receiver, v).sum(-1) > 1e-12 * (L_MM * 1e-3) ** 2       # (not rounding dust)
    ang = np.arctan(T[lit])
    assert lit.sum() > 1000
    assert ang[:, 0].min() > x0 and ang[:, 0].max() < x1 and ang[:, 1].min() > y0 and ang[:, 1].max() < y1
    tab = build_table(receiver_scene(asm), seed=0)
    A = tab.numpy()
    rim = np.concatenate([A[:, 0].ravel(), A[:, -1].ravel(), A[:, :, 0].ravel(), A[:, :, -1].ravel()])
    assert np.all(rim == 0) and A.max() > 0
    lim = 0.5 * math.pi * (1 - 1e-6)
    refl = build_receiver(_hooded(height_mm=2.0, inner_side_mm=5.0, reflectance=0.5).receiver)
    assert table_range(refl) == ((-lim, lim), (-lim, lim))
    # and it needs it: the walls bring light from beyond the straight-ray bound onto the pads
    tr = build_table(receiver_scene(refl), seed=0, step_rad=0.02, rays_per_node=64)
    ax, ay = tr.axes()
    X, Y = np.meshgrid(ax, ay, indexing="xy")
    out = (X < x0) | (X > x1) | (Y < y0) | (Y > y1)
    Ar = tr.numpy().sum(0)
    assert out.any() and Ar[out].max() > 0 and Ar[~out].max() > 0


@pytest.mark.slow
def test_response_etendue_with_a_hood_matches_the_closed_form(backend):
    """Σ_j k_00,j = Y00 ∫ ΣA cos θ dω. For a big gap-free diode under a black hood A = w(t_x) w(t_y),
    w = clip((s + l)/2 − H|t|, 0, l), and cos θ dω = dt_x dt_y/(1 + t²)² — a 2-D quadrature
    independent of the response's rings. The analytic response meets it to 1e-3; the ray-traced
    angular table (direct = raytrace) to 1 %; both fall with the hood."""
    big = {"receiver.diode.diameter_mm": 60.0, "receiver.diode.gap_um": 0.0, "receiver.housing.inner_side_mm": 62.0,
           "receiver.aperture.plate_side_mm": 70.0}
    s, H, l = 5.0, 4.0, L_MM
    sc = load_scene("aparicio2021").replace(big | {"receiver.hood.height_mm": H, "receiver.hood.inner_side_mm": s})
    cut = (s + l) / (2 * H)
    t = np.linspace(-cut, cut, 4001)
    w = np.clip((s + l) / 2 - H * np.abs(t), 0, l) * 1e-3
    W = w[:, None] * w[None, :] / (1 + t[:, None] ** 2 + t[None, :] ** 2) ** 2
    want = np.trapezoid(np.trapezoid(W, t, axis=1), t) / (2 * math.sqrt(math.pi))
    ka = response_coeffs(sc, 8, "analytic")[0].sum()
    assert ka == pytest.approx(want, rel=1e-3)
    kr = response_coeffs(sc, 8, "raytrace")[0].sum()
    assert kr == pytest.approx(want, rel=1e-2)
    bare = load_scene("aparicio2021").replace(big)
    assert response_coeffs(bare, 8, "analytic")[0].sum() > 1.5 * ka


# --------------------------------------------------------------------------- hybrid engine
@pytest.mark.slow
def test_a_hood_cuts_the_reflected_light_but_not_the_direct(backend, probe_dir):
    """Hybrid engine in the paper's room: a black hood (s = 7 mm, H = 3 mm: onset 35°) keeps every
    LED's direct light on a grid of the floor (none beyond 34°), and removes part of the
    reflected light (walls seen at large angles) at every pose and LED; a reflective hood of the same shape (ray-traced
    response, direct = raytrace) lets more of it in than the black one."""
    poses = np.array([[x, y, 0, 0, 0, g] for x in (-0.8, 0.0, 0.7) for y in (-0.5, 0.3) for g in (0.0, 2.0)])
    room = load_scene("aparicio2021-room")
    hood = room.replace({"receiver.hood.height_mm": 3.0, "receiver.hood.inner_side_mm": 7.0})
    a = render(room, poses, "hybrid", **TINY)
    b = render(hood, poses, "hybrid", **TINY)
    np.testing.assert_array_equal(a.direct_w, b.direct_w)
    ra, rb = a.multipath_tail_w.sum(-1), b.multipath_tail_w.sum(-1)
    assert np.all(rb < ra) and np.median(rb / ra) < 0.9                       # measured 0.86
    refl = hood.replace("receiver.hood.reflectance", 0.5)
    c = render(refl, poses, "hybrid", direct="raytrace", samples=16384, **TINY)
    d = render(hood, poses, "hybrid", direct="raytrace", samples=16384, **TINY)
    assert np.all(c.multipath_tail_w.sum(-1) > d.multipath_tail_w.sum(-1))
    np.testing.assert_allclose(d.multipath_tail_w.sum(-1), rb, rtol=0.03)     # traced table vs analytic response
