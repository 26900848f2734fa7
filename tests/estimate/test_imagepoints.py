"""Eq. (3), its inverse and the exact inverse of the sensor model."""
import numpy as np
import pytest

import qadasim as q
from qadasim.config import Calibration
from qadasim.estimate.imagepoints import eq3, eq3_inverse, exact_inverse
from qadasim.geometry import project
from qadasim.pipeline import locate


def test_eq3_by_hand():
    cal = Calibration(side_mm=2.0, focal_scale=1.5, skew_rad=0.1, center_mm=(0.01, -0.02))
    xr = eq3(0.2, -0.4, cal)
    k = -1e-3 * 1.5
    np.testing.assert_allclose(xr, [k * (0.2 + 0.1 * -0.4) + 1e-5, k * (-0.1 * 0.2 - 0.4) - 2e-5])
    px, py = eq3_inverse(xr, cal)
    assert (px, py) == (pytest.approx(0.2), pytest.approx(-0.4))


def test_eq3_is_exact_for_ideal_sensor():
    """Square spot inside a gap-free diode: eq. (3) with λ = 1 returns the pinhole image points."""
    d = q.load_scene("aparicio2021").model_dump(mode="json")
    d["receiver"]["diode"]["gap_um"] = 0.0
    sc = q.config.parse_scene(d)
    P = np.c_[np.random.default_rng(0).uniform(-1, 1, (200, 2)), np.zeros((200, 3)),
              np.random.default_rng(1).uniform(0, 6.28, 200)]
    r = q.render(sc, P)
    px, py = r.ratios()
    xr = eq3(px, py, sc.calibration)
    want = project(sc.led_positions, P, 2.55e-3)
    lin = np.all(np.abs(want) < 1.375e-3, axis=-1)   # spot straddles both axes: the linear range
    assert lin.mean() > 0.9
    np.testing.assert_allclose(xr[lin], want[lin], atol=1e-15)
    # beyond it the ratio saturates at ±1 and eq. (3) clips at l/2
    sat = np.abs(want[..., 0]) > 1.375e-3
    np.testing.assert_allclose(np.abs(xr[..., 0][sat]), 1.375e-3)


def test_exact_inverse_recovers_pinhole_points_with_gap_and_disc_edge():
    d = q.load_scene("aparicio2021").model_dump(mode="json")
    d["receiver"]["aperture"].update(thickness_mm=0.3, rotation_deg=8.0)
    sc = q.config.parse_scene(d)
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-1.5, 1.5, (300, 2)), np.zeros(300), np.radians(rng.uniform(-5, 5, (300, 2))),
              rng.uniform(0, 6.28, 300)]
    r = q.render(sc, P)
    px, py = r.ratios()
    xr, ok = exact_inverse(px, py, sc.receiver, sc.calibration)
    want = project(sc.led_positions, P, 2.55e-3)
    sat = ~(np.abs(px) < 1) | ~(np.abs(py) < 1)
    assert ok[~sat].mean() > 0.99
    np.testing.assert_allclose(xr[ok], want[ok], atol=1e-12)
    assert not ok[sat].any()    # saturated ratios are undetermined, never invented


def test_exact_inverse_removes_gap_bias_in_pose():
    sc = q.load_scene("aparicio2021")
    P = np.array([[0.5, 0.3, 0.0, 0.01, -0.02, 1.0]])
    e3 = locate(sc, P, inverse="eq3")
    ex = locate(sc, P, inverse="exact")
    assert abs(e3.errors["z"][0, 0]) > 0.02          # the 42 µm gap scales eq. (3) by l/(l − g)
    assert ex.errors["position"][0, 0] < 1e-9
