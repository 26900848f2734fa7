"""The multipath tracer's stages on their own, against truths they do not use: next-event
estimation against the closed form ρ/π·I(φ)·cos θ/d² of a Lambertian LED, Russian roulette's
survival against the expectation it must keep, diffuse scattering against the moments of the
cosine distribution; and the plan's choices against the rules it states."""
from __future__ import annotations

import numpy as np
import pytest

from qadasim import load_scene
from qadasim.config import RaytraceOptions

pytestmark = pytest.mark.raytrace

#: the paper's room and LEDs with a bare photodiode (no receiver meshes to build)
PD = {"receiver": {"type": "photodiode", "area_mm2": 50.0, "fov_deg": 90.0}}
ROUGH = {"room.materials.walls": {"bsdf": "roughplastic", "reflectance": 0.7, "roughness": 0.3}}


def _tracer(scene, **opts):
    from qadasim.engines.raytrace.device import Receiver, Room
    from qadasim.engines.raytrace.multipath import MultipathTracer
    from qadasim.engines.raytrace.plan import resolve

    room = Room(scene)
    plan = resolve(scene, 1, RaytraceOptions(**opts), diffuse=room.diffuse is not None)
    return MultipathTracer(plan, Receiver(scene.receiver), room, scene, np.eye(3)[None], np.array([[0.0, 0.0, 0.5]]))


def _f(a):
    import mitsuba as mi

    return mi.Float(np.ascontiguousarray(a, np.float32))


def _v(a):
    import mitsuba as mi

    return mi.Vector3f(*[_f(a[:, k]) for k in range(3)])


def test_next_event_estimation_from_a_diffuse_point_is_the_closed_form(backend, lambertian):
    """Points on the floor and on a wall, albedo ρ: per LED the weight of a unit path is
    ρ/π · P(m+1)/(2π) cos^m φ · cos θ / d² (to the LED table's 1e-5) and its length is d."""
    import drjit as dr
    import mitsuba as mi

    sc = load_scene("aparicio2021-room").replace(PD)
    tr = _tracer(sc, bounces=1, photons=0)
    rng = np.random.default_rng(3)
    n = 2000
    floor = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), np.zeros(n)])
    wall = np.column_stack([np.full(n, -1.0), rng.uniform(-1, 1, n), rng.uniform(0, 3.3, n)])
    x = np.vstack([floor, wall]).astype(np.float32).astype(float)
    nrm = np.vstack([np.tile([0.0, 0, 1], (n, 1)), np.tile([1.0, 0, 0], (n, 1))])
    rho = rng.uniform(0.1, 0.9, 2 * n)
    si = dr.zeros(mi.SurfaceInteraction3f, 2 * n)
    si.p = mi.Point3f(_v(x))
    cs, lengths, shadow_rays = tr.nee(si, _v(nrm), _f(rho), None, None, mi.Bool(True), mi.Float(1.0),
                                      mi.Float(0.0), 1, None)
    assert int(dr.sum(shadow_rays)[0]) == 0                         # a bare box: no shadow rays
    for l, led in enumerate(sc.leds):
        ref = rho / np.pi * lambertian(led.position, led.power_w, led.pattern.order, x, nrm)
        c, d = np.asarray(cs[l], float), np.asarray(lengths[l], float)
        lit = ref > 1e-6 * ref.max()
        assert lit.sum() > n
        assert np.allclose(c[lit], ref[lit], rtol=1e-4, atol=0)
        assert np.all(c[ref == 0] == 0)
        assert np.allclose(d[lit], np.linalg.norm(led.position - x, axis=1)[lit], rtol=1e-6)


@pytest.mark.parametrize("rough", [False, True], ids=["diffuse", "bsdf"])
def test_roulette_survival_keeps_the_expectation(backend, rough):
    """Lanes of weight β after scattering with albedo a: they live on with probability a
    (diffuse) or min(a, 0.95) (any BSDF), their weight divided by it, so E[weight] = β exactly;
    dead lanes weigh 0 and inactive lanes stay dead."""
    import mitsuba as mi

    sc = load_scene("aparicio2021-room").replace({**PD, **(ROUGH if rough else {})})
    tr = _tracer(sc, bounces=2, multipath="path")
    assert (tr.room.diffuse is None) == rough
    rng = np.random.default_rng(7)
    n = 1 << 19
    albedo = np.repeat([0.1, 0.5, 0.9] + ([1.3] if rough else []), n)
    beta = 2.5
    active = rng.random(albedo.size) < 0.9
    w, alive = tr.survive(_f(albedo), mi.Float(beta), mi.Bool(active), _f(rng.random(albedo.size)))
    w, alive = np.asarray(w, float), np.asarray(alive, bool)
    assert not np.any(alive & ~active) and np.all(w[~alive] == 0)
    for a in np.unique(albedo):
        on = (albedo == a) & active
        p = min(a, 0.95) if rough else a
        sigma = beta * np.sqrt((1 - p) / p / on.sum())
        assert abs(w[on].mean() - beta) < 5 * sigma + 1e-6 * beta
        assert abs(alive[on].mean() - p) < 5 * np.sqrt(p * (1 - p) / on.sum())
        assert np.allclose(w[on & alive], beta / p, rtol=1e-6)


def test_diffuse_scattering_is_cosine_weighted(backend):
    """From a point with a tilted normal n: every new direction lies in n's hemisphere, with
    E[cos θ] = 2/3 and E[cos² θ] = 1/2; the weight is β·ρ and a black surface ends the path."""
    import drjit as dr
    import mitsuba as mi

    sc = load_scene("aparicio2021-room").replace(PD)
    tr = _tracer(sc, bounces=2, multipath="path")
    rng = np.random.default_rng(11)
    n = 1 << 18
    normal = [float(c) for c in np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])]
    rho = np.where(np.arange(n) % 4 == 0, 0.0, 0.6)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.p = mi.Point3f(0.1, 0.2, 1.0)
    si.n = mi.Vector3f(*normal)
    s2 = mi.Point2f(_f(rng.random(n)), _f(rng.random(n)))
    ray, beta, alive, albedo = tr.scatter(si, mi.Vector3f(*normal), _f(rho), None, mi.Float(0.5), s2,
                                          mi.Float(2.0), mi.Bool(True))
    d = np.stack([np.asarray(c, float) for c in (ray.d.x, ray.d.y, ray.d.z)], 1)
    cos = d @ np.array(normal)
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-6) and np.all(cos >= -1e-6)
    assert abs(cos.mean() - 2 / 3) < 5 * np.sqrt(1 / 18 / n) and abs((cos**2).mean() - 0.5) < 5 * np.sqrt(1 / 12 / n)
    assert np.allclose(np.asarray(beta, float), 2.0 * rho, rtol=1e-6)
    assert np.array_equal(np.asarray(alive, bool), rho > 0) and np.allclose(np.asarray(albedo, float), rho)


def test_the_plan_states_the_rules():
    """The plan (no Mitsuba): orders and the tail, the cache from 16 poses, the angular table only
    with the housing, photons only with the table in a diffuse room, the replicas, the errors."""
    from qadasim.engines.raytrace.plan import REPLICAS, resolve
    from qadasim.errors import OptionsError

    room, free = load_scene("aparicio2021-room"), load_scene("aparicio2021")
    o = RaytraceOptions()
    p15, p16 = resolve(room, 15, o), resolve(room, 16, o)
    assert (p15.mode, p16.mode) == ("path", "cache")
    assert p16.bounces == "all" and p16.orders == o.orders and p16.tail and p16.tolerance == o.tolerance
    assert p16.angular == "table" and p16.photons == -(-o.photons // REPLICAS["multipath"])
    assert (p16.direct_replicas, p16.multipath_replicas) == (REPLICAS["direct"], REPLICAS["multipath"])
    assert p16.paths == 4 * o.paths and p16.convex and p16.wall_margin_m is not None
    f = resolve(free, 16, o)
    assert not f.multipath and f.bounces == 0 and f.mode is None and f.multipath_replicas == 0
    assert f.wall_margin_m is None
    b = resolve(room, 3, RaytraceOptions(bounces=2, replicas=5))
    assert b.bounces == 2 and not b.tail and b.tolerance is None and b.multipath_replicas == b.direct_replicas == 5
    rough = resolve(room.replace(ROUGH), 3, o)
    assert rough.mode == "path" and rough.photons == 0 == resolve(room, 3, o, diffuse=False).photons
    no_housing = room.replace({"receiver.housing.enabled": False})
    assert resolve(no_housing, 3, o).angular == "rays" and resolve(no_housing, 3, o).photons == 0
    pd = resolve(room.replace(PD), 3, o)
    assert pd.photodiode and pd.angular == "exact" and pd.samples == 0 and pd.direct_replicas == 0
    with pytest.raises(OptionsError, match="multipath: 'cache'"):
        resolve(room.replace(ROUGH), 3, RaytraceOptions(multipath="cache"))
    with pytest.raises(OptionsError, match="angular: 'table'"):
        resolve(no_housing, 3, RaytraceOptions(angular="table"))
