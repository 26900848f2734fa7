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


@pytest.mark.parametrize("upd, half, n", [
    ({"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": 2.0}, 0.6, 61),
    ({"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": 2.0, "receiver.aperture.thickness_mm": 0.3},
     0.45, 19),                                   # 56 of its 225 were lost before (slow polygons: few)
    ({"receiver.aperture.thickness_mm": 0.3, "receiver.aperture.rotation_deg": 8.0}, 0.6, 61)],
                         ids=["round", "round-thick", "square-thick-turned"])
def test_exact_inverse_inverts_every_ratio_the_model_produces(upd, half, n):
    # issue 23.9: straddling spots of round holes and thick plates were lost (the start, or a full
    # Newton step, landed where a ratio saturates and the Jacobian is singular); a dense grid of
    # spot positions, straddling ones near saturation included, must round-trip
    from qadasim.sensor.qada import ratios_from_direction
    sc = q.load_scene("aparicio2021").replace(upd)
    g = np.linspace(-half, half, n)
    U = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    p = ratios_from_direction(sc.receiver, U)
    m = np.all(np.abs(p) < 1, axis=1)
    assert 0.2 < m.mean() < 1                      # saturated directions exist and are left out
    xr, ok = exact_inverse(p[m, 0], p[m, 1], sc.receiver, sc.calibration)
    assert ok.all()
    np.testing.assert_allclose(xr / sc.calibration.height, U[m], atol=1e-9)
    xs, oks = exact_inverse(p[~m, 0], p[~m, 1], sc.receiver, sc.calibration)
    assert not oks.any() and np.isnan(xs).all()    # saturated: undetermined, never invented


def test_round_hole_pose_from_straddling_spots():
    # issue 23.9's case: d = 2 mm, pose (0.2, 0.1, 0, 0, 0, 20°), |p| ≤ 0.87 on all four LEDs
    sc = q.load_scene("aparicio2021").replace({"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": 2.0})
    P = np.array([[0.2, 0.1, 0.0, 0.0, 0.0, np.radians(20.0)]])
    e = locate(sc, P, inverse="exact").only()
    assert e.ok.all() and e.errors["position"][0, 0] < 1e-9
