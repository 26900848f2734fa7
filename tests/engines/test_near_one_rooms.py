"""Rooms whose light lives for thousands of reflections (issue 23.14): path tracing's roulette
tail runs until its cut is bounded within the tolerance, and says ``converged: false`` with the
bound where it cannot be. Checked against the integrating sphere, an independent closed form: in
a closed room of area A and uniform reflectance ρ, the reflected irradiance is E ≈ P·ρ/(A·(1 − ρ))
(the first order is not uniform, so this holds to a few % where the high orders dominate)."""
import math

import numpy as np
import pytest

import qadasim as q
from qadasim.engines.raytrace.plan import MAX_TAIL_ORDERS, MIN_TAIL_ORDERS, cut_bound, tail_orders

POSE = np.array([[0.3, 0.2, 0.0, 0.0, 0.0, 0.0]])


def test_cut_bound_and_orders_by_hand():
    assert cut_bound(0.5, 2) == pytest.approx(0.25 / 0.75)        # ρ^K / (1 − ρ^K)
    assert cut_bound(1.0, 10**6) == math.inf and cut_bound(None, 10) == math.inf
    assert tail_orders(0.8, 1e-3) == MIN_TAIL_ORDERS               # ordinary rooms: the old cut
    assert tail_orders(0.999, 1e-3) == 6906                        # ln(1e-3 / 1.001) / ln 0.999 = 6905.3
    assert cut_bound(0.999, 6906) <= 1e-3 < cut_bound(0.999, 6905)
    assert tail_orders(0.999, 1e-6) == MAX_TAIL_ORDERS


def _room(rho):
    sc = q.load_scene("photodiode-room")
    return sc.replace({f"room.materials.{k}.reflectance": rho for k in ("walls", "ceiling", "floor")})


def _sphere(sc):
    a, b, c = sc.room.size_m
    area = 2 * (a * b + a * c + b * c)
    rho = sc.room.materials.walls.reflectance
    return sc.leds[0].power_w * rho / (area * (1 - rho)) * sc.receiver.area_mm2 * 1e-6


@pytest.mark.raytrace
@pytest.mark.parametrize("rho, tol", [(0.95, 0.06), (0.999, 0.06)])
def test_path_tracing_reaches_the_integrating_sphere(backend, rho, tol):
    sc = _room(rho)
    r = q.render(sc, POSE, engine="raytrace", multipath="path", paths=1024, seed=2)
    t = r.diagnostics.truncation
    assert t.converged and t.error_fraction <= t.tolerance         # shown, not assumed
    refl = float(r.power_w.sum() - r.direct_w.sum())
    # before: at 0.999 the cut at 256 vertices kept 23 % of the light and said converged
    assert refl == pytest.approx(_sphere(sc), rel=tol)


@pytest.mark.raytrace
def test_a_cut_that_misses_its_tolerance_says_so(backend):
    sc = _room(0.999)
    r = q.render(sc, POSE, engine="raytrace", multipath="path", paths=256, seed=2, tolerance=1e-6)
    t = r.diagnostics.truncation
    assert not t.converged and t.orders == MAX_TAIL_ORDERS
    assert t.error_fraction == pytest.approx(0.999 ** 8192 / (1 - 0.999 ** 8192), rel=1e-3)   # ρ in float32
    from qadasim.engines import get_engine
    assert "not converged to 1e-06: up to 0.00027" in get_engine("raytrace").describe(r)
