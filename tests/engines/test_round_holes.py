"""Parametric round and chamfered holes: the analytic model (area-preserving polygons, thick-plate
vignetting by the top and bottom rims) against the ray tracer (meshed holes), and the exact
inverse of that model on ray-traced ratios (the calibrated inverse these holes are judged with)."""
import numpy as np
import pytest

import qadasim as q
from qadasim.analysis.common import ratio_stderr
from qadasim.errors import SceneError
from qadasim.geometry import project
from qadasim.pipeline import image_points

SCENE = q.load_scene("aparicio2021")
ROUND = {"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": 2.75}
CHAMFER = {"receiver.aperture.shape": "chamfer", "receiver.aperture.diameter_mm": 2.4,
           "receiver.aperture.chamfer_mm": 0.3, "receiver.aperture.thickness_mm": 0.3}


def _poses(n=10, seed=1):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), rng.normal(0, 0.05, (n, 2)), rng.uniform(0, 6.28, n)]


@pytest.mark.raytrace
@pytest.mark.parametrize("upd", [ROUND, CHAMFER], ids=["round", "chamfer"])
def test_analytic_round_holes_match_the_ray_tracer(backend, upd):
    sc = SCENE.replace(upd)
    P = _poses()
    rt = q.render(sc, P, engine="raytrace", bounces=0, samples=32768, source="parallel", seed=3)
    an = q.render(sc, P)
    pr, pa = np.stack(rt.ratios(), -1), np.stack(an.ratios(), -1)
    se = np.stack(ratio_stderr(rt.power_w, rt.stderr_w), -1)
    m = np.isfinite(pr) & (se > 0)
    z = (pr - pa)[m] / se[m]
    assert m.sum() > 40
    assert np.sqrt(np.mean(z**2)) < 1.6                 # agreement to the tracer's stated error
    np.testing.assert_allclose(rt.power_w.sum(-1), an.power_w.sum(-1), rtol=5e-3)


def test_round_hole_slope_is_the_disc_spot_law():
    # disc spot of diameter d shifted by s on a gap-free-except-g diode: dp/ds = 8(d − g)/(π d² − 8 g d)·…
    # at normal incidence: p_x = −h t · 8(d − g)/(π d² − 8 g d) to first order (docs/findings.md §6)
    rcv = SCENE.replace(ROUND).receiver
    from qadasim.sensor.qada import ratios_from_direction
    t = 1e-5
    p = ratios_from_direction(rcv, np.array([[t, 0.0], [-t, 0.0]]))
    slope = (p[0, 0] - p[1, 0]) / (2 * t)
    d, g, h = rcv.aperture.diameter, rcv.diode.gap, rcv.aperture.height
    assert -slope == pytest.approx(8 * h * (d - g) / (np.pi * d * d - 8 * g * d), rel=2e-3)


@pytest.mark.raytrace
def test_exact_inverse_judges_round_holes_fairly(backend):
    # eq. 3 cannot invert a round hole (p is nonlinear in the spot shift); the exact inverse of the
    # round-hole model recovers the pinhole image points from ray-traced ratios to Monte Carlo error
    sc = SCENE.replace(ROUND)
    P = _poses(8, seed=4)
    rt = q.render(sc, P, engine="raytrace", bounces=0, samples=32768, source="parallel", seed=5)
    px, py = rt.ratios()
    truth = project(sc.led_positions, P, sc.calibration.height)
    xr, ok = image_points(sc, px, py, "exact")
    xe, _ = image_points(sc, px, py, "eq3")
    err_exact = np.nanmax(np.abs(xr - truth)[ok])
    err_eq3 = np.nanmax(np.abs(xe - truth)[ok])
    assert ok.sum() >= 20
    assert err_exact < 3e-6 and err_eq3 > 10 * err_exact


@pytest.mark.parametrize("upd, needle", [
    ({"receiver.aperture.shape": "round"}, "diameter_mm"),
    ({"receiver.aperture.shape": "chamfer", "receiver.aperture.diameter_mm": 2.0}, "thickness_mm"),
    ({**CHAMFER, "receiver.aperture.chamfer_mm": -1.5}, "chamfer_mm"),
    ({"receiver.aperture.chamfer_mm": 0.2}, "chamfer_mm")])
def test_bad_parametric_holes_name_the_key(upd, needle):
    with pytest.raises(SceneError, match=needle):
        SCENE.replace(upd)


def test_a_symmetric_receivers_response_from_a_quarter_of_the_azimuths():
    # the hybrid engine traces a mirror-symmetric receiver's response on φ ∈ [0, π/2] and mirrors
    # it; the whole quadrature, quadrant by quadrant, is the independent check
    from qadasim.engines import hybrid, sh
    from qadasim.sensor.qada import mirror_symmetric, quadrant_powers

    sc = SCENE.replace(ROUND)
    assert mirror_symmetric(sc.receiver) and not mirror_symmetric(SCENE.replace(
        ROUND | {"receiver.aperture.offset_mm": [0.1, 0.0]}).receiver)
    n = 48
    v, _ = sh.quadrature(n, 2 * n)
    full = np.zeros((len(v), 4))
    up = v[:, 2] > 0
    full[up] = quadrant_powers(sc.receiver, v[up], v[up, 2])
    np.testing.assert_allclose(hybrid._mirrored_response(sc.receiver, v, n, 2 * n), full, rtol=0,
                               atol=1e-12 * full.max())
