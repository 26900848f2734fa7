"""Multipath estimators against truths they do not use: the analytic overlap for the angular
table, the per-path receiver rays (unbiased) for its interpolation, exact emission integrals for
the photon sampler, and gathering (a different sampling of the same integral) for light tracing."""
from __future__ import annotations

import numpy as np
import pytest

from qadasim import load_scene
from qadasim.config import LED, TablePattern
from qadasim.emission import load_table
from qadasim.sensor.qada import quadrant_areas


pytestmark = pytest.mark.raytrace


def _receiver(name: str):
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    sc = load_scene(name)
    return sc, receiver_scene(build_receiver(sc.receiver))


def test_angular_table_equals_the_analytic_overlap(backend):
    """Thin plate: A_j(ω) is the hole shifted by −h tan θ overlapping pad j (closed form)."""
    import mitsuba as mi

    from qadasim.engines.raytrace.angular import build_table, lookup_table

    sc, rs = _receiver("aparicio2021")
    tab = build_table(rs, rays_per_node=1024, step_rad=0.04)
    vals = tab.numpy()                                       # (4, ny, nx) [mm²]
    tx, ty = tab.axes()
    TX, TY = np.meshgrid(tx, ty)
    v = np.stack([np.tan(TX), np.tan(TY), np.ones_like(TX)], -1).reshape(-1, 3)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ref = quadrant_areas(sc.receiver, v).T.reshape(vals.shape) * 1e6
    big = ref > 0.05 * sc.receiver.aperture.side_mm ** 2
    rel = np.abs(vals - ref)[big] / ref[big]
    assert big.sum() > 1000
    assert np.median(rel) < 3e-3 and np.percentile(rel, 99) < 0.03   # lattice of 1024 points per node
    assert np.all(vals[ref == 0] == 0)                     # no light where the geometry allows none
    assert abs(vals.sum() / ref.sum() - 1) < 1e-3
    # bilinear lookup between nodes: error of the order of the node error plus O(Δθ²)
    rng = np.random.default_rng(1)
    w = np.column_stack([rng.uniform(-1.5, 1.5, 4000), rng.uniform(-1.5, 1.5, 4000), np.ones(4000)])
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    a = lookup_table(tab, mi.Vector3f(*[mi.Float(c.astype(np.float32)) for c in w.T]), mi.Bool(True))
    got = np.stack([np.asarray(x, float) for x in a], 1)
    ref = quadrant_areas(sc.receiver, w) * 1e6
    big = ref > 0.05 * sc.receiver.aperture.side_mm ** 2
    rel = np.abs(got - ref)[big] / ref[big]
    assert np.median(rel) < 0.01 and abs(got.sum() / ref.sum() - 1) < 3e-3


def test_table_range_bounds_the_field_of_view(backend):
    """Directions just outside the table range reach no pad (traced, not assumed)."""
    import drjit as dr
    import mitsuba as mi

    from qadasim.engines.raytrace.angular import table_range
    from qadasim.engines.raytrace.receiver_trace import trace_receiver

    _, rs = _receiver("aparicio2021")
    (x0, x1), (y0, y1) = table_range(rs.assembly)
    f = rs.assembly.entry[0]
    n = 20000
    rng = np.random.default_rng(0)
    th_out = np.concatenate([rng.uniform(x1 + 1e-3, np.pi / 2 - 1e-3, n // 2), rng.uniform(-np.pi / 2 + 1e-3, x0 - 1e-3, n // 2)])
    th_y = rng.uniform(y0, y1, n)
    w = np.stack([np.tan(th_out), np.tan(th_y), np.ones(n)], 1)
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    y = f.origin + rng.random((n, 1)) * f.e1 + rng.random((n, 1)) * f.e2
    o = y + 1e-4 * w
    ray_o = mi.Point3f(*[mi.Float(c.astype(np.float32)) for c in o.T])
    ray_d = mi.Vector3f(*[mi.Float(-c.astype(np.float32)) for c in w.T])
    quad, *_ = trace_receiver(rs, ray_o, ray_d, mi.Bool(True))
    assert np.all(np.asarray(quad) == 4)
    del dr


def test_photon_weights_integrate_to_the_led_power():
    """E[w] = ∫ I dΩ = P_t for the sampler of any pattern (Lambertian m = 1 and 20, tabulated)."""
    from qadasim.engines.raytrace.lighttrace import sample_emission

    M = 1 << 16
    u = (np.arange(M) + 0.5) / M
    v = (np.arange(M) * 40503 % M) / M
    leds = [LED(id="a", position_m=[0, 0, 3], power_w=2.0, code=0, pattern={"type": "lambertian"}),
            LED(id="b", position_m=[0, 0, 3], power_w=0.5, code=1, pointing=[0.3, 0, -1],
                pattern={"type": "lambertian", "half_angle_deg": 15.0}),
            LED(id="c", position_m=[0, 0, 3], power_w=1.0, code=2,
                pattern={"type": "table", "file": "assets/patterns/narrow_20deg.csv"})]
    for led in leds:
        d, w, pdf = sample_emission(led, u, v)
        assert abs(w.mean() / led.power_w - 1) < 2e-4, led.id
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-12)
        # the photons follow the pattern: fraction inside 30° equals the exact integral
        cos = d @ np.asarray(led.pointing, float)
        if isinstance(led.pattern, TablePattern):
            ang, f, omega = load_table(led.pattern.file)
            phi = np.linspace(0, np.radians(30), 20001)
            frac = 2 * np.pi * np.trapezoid(np.interp(phi, ang, f) * np.sin(phi), phi) / omega
        else:
            m = led.pattern.order
            frac = 1 - np.cos(np.radians(30)) ** (m + 1)
        assert abs(np.mean(cos > np.cos(np.radians(30))) - frac) < 1e-3, led.id


def _multipath(sc, poses, **opts):
    """The multipath tracer on its own (no direct light), with the plan of these options."""
    from qadasim.config import RaytraceOptions
    from qadasim.engines.raytrace.device import Receiver, Room
    from qadasim.engines.raytrace.direct import los
    from qadasim.engines.raytrace.multipath import MultipathTracer
    from qadasim.engines.raytrace.plan import resolve

    room = Room(sc)
    plan = resolve(sc, len(poses), RaytraceOptions(**opts), diffuse=room.diffuse is not None)
    g = los(sc, poses)
    return MultipathTracer(plan, Receiver(sc.receiver), room, sc, g.R, g.t).run()


@pytest.fixture(scope="module")
def estimators(backend, random_poses):
    """Six poses (some 0.1–0.3 m from a wall): a converged gathering reference (per-path receiver
    rays, 2¹⁸ paths), table gathering, and photons + gathering (MIS) at the default budget."""
    sc = load_scene("aparicio2021-room")
    poses = random_poses(24, seed=4, z=0.01, xy=0.9, tilt=0.1)[[16, 10, 19, 14, 0, 5]]
    kw = dict(bounces=2, replicas=8, multipath="cache")
    return {
        "ref": _multipath(sc, poses, seed=1, paths=1 << 16, angular="rays", **kw),
        "table": _multipath(sc, poses, seed=2, paths=2048, angular="table", photons=0, **kw),
        "mis": _multipath(sc, poses, seed=3, paths=2048, angular="table", photons=8192 * 8, **kw),
    }


@pytest.mark.slow
def test_mis_agrees_with_the_converged_reference(estimators):
    """Per LED, quadrant and bounce within the combined standard error; totals within 0.3 %."""
    a, b = estimators["ref"], estimators["mis"]
    se = np.sqrt(a.stderr_w ** 2 + b.stderr_w ** 2)
    big = a.power_w > 0.02 * a.power_w.max()
    z = (b.power_w - a.power_w)[big] / se[big]
    assert big.sum() > 120
    assert np.sqrt(np.mean(z ** 2)) < 1.6 and np.abs(z).max() < 4.5
    for k in range(2):
        assert abs(b.power_w[..., k].sum() / a.power_w[..., k].sum() - 1) < 3e-3


@pytest.mark.slow
def test_table_gathering_agrees_with_receiver_rays(estimators):
    """The interpolated angular table is unbiased to < 0.5 % (LED-summed, per quadrant and bounce)."""
    a, b = estimators["ref"], estimators["table"]
    pa, pb = a.power_w.sum(1), b.power_w.sum(1)
    se = np.sqrt((a.stderr_w ** 2).sum(1) + (b.stderr_w ** 2).sum(1))
    big = pa > 0.02 * pa.max()
    rel = np.abs(pb - pa)[big] / pa[big]
    assert np.all(rel < np.maximum(5e-3, 4 * se[big] / pa[big]))
    for k in range(2):
        assert abs(pb[..., k].sum() / pa[..., k].sum() - 1) < 5e-3


def test_light_tracing_cuts_the_first_bounce_error(estimators):
    """Photons + MIS at the same path budget: first-bounce error per LED and quadrant ≥ 3× smaller
    (and gathering alone misses the bright wall patch near a wall: it is off by more than it says)."""
    ref, a, b = estimators["ref"], estimators["table"], estimators["mis"]
    big = ref.power_w[..., 0] > 0.02 * ref.power_w[..., 0].max()
    err_a = np.abs(a.power_w[..., 0] - ref.power_w[..., 0])[big] / ref.power_w[..., 0][big]
    err_b = np.abs(b.power_w[..., 0] - ref.power_w[..., 0])[big] / ref.power_w[..., 0][big]
    assert np.sqrt(np.mean(err_b ** 2)) < np.sqrt(np.mean(err_a ** 2)) / 3
    rb = (b.stderr_w[..., 0] / b.power_w[..., 0])[big]
    assert rb.max() < 0.01
    assert b.photons == 8192 * 8


@pytest.mark.slow
def test_light_tracing_alone_matches_gathering(backend, random_poses):
    """Photons without MIS weights (pure light tracing) against gathering, first bounce, LED-summed."""
    from qadasim.engines.raytrace.angular import build_table
    from qadasim.engines.raytrace.direct import los
    from qadasim.engines.raytrace.lighttrace import connect, emit_photons
    from qadasim.engines.raytrace.scenes import diffuse_table, room_scene

    sc, rs = _receiver("aparicio2021-room")
    room = room_scene(sc)
    dt = diffuse_table(room)
    poses = random_poses(6, seed=9, z=0.01, xy=0.5, tilt=0.1)
    g = los(sc, poses)
    lt = []
    for r in range(6):
        tab = build_table(rs, seed=5, replica=r)
        ph, _ = emit_photons(room, sc, dt, photons=1 << 16, seed=5, replica=r)
        t_rx = g.t + np.einsum("pij,j->pi", g.R, (rs.assembly.entry[0].origin + 0.5 * (rs.assembly.entry[0].e1
                                                                                  + rs.assembly.entry[0].e2)) * 1e-3)
        lt.append(connect(ph, tab, g.R, t_rx, 4, room=room)[0].sum(1))   # shadow rays on: same answer here
    lt = np.array(lt)
    m = _multipath(sc, poses, paths=8192, bounces=1, replicas=8, seed=6, multipath="path", angular="table",
                   photons=0)
    gath = m.power_w[..., 0].sum(1)
    se = np.sqrt(lt.std(0, ddof=1) ** 2 / len(lt) + (m.stderr_w[..., 0] ** 2).sum(1))
    z = (lt.mean(0) - gath) / se
    assert np.sqrt(np.mean(z ** 2)) < 2 and np.abs(z).max() < 4.5
    assert abs(lt.mean(0).sum() / gath.sum() - 1) < 0.01
