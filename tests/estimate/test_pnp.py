"""PnP solvers: noise-free round trips, OpenCV traps, missing points, noise accuracy."""
import numpy as np
import pytest

import qadasim as q
from qadasim.estimate.pnp import solve_pnp
from qadasim.estimate.solvers import solver_names
from qadasim.geometry import pose_errors, project

H = 2.55e-3
LEDS = q.load_scene("aparicio2021").led_positions


def _poses(n, seed=0, tilt_deg=5.0, span=1.5):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-span, span, (n, 2)), rng.uniform(0, 0.5, n),
                 np.radians(rng.uniform(-tilt_deg, tilt_deg, (n, 2))), rng.uniform(0, 2 * np.pi, n)]


@pytest.mark.parametrize("alg", solver_names())
def test_noise_free_round_trip(alg):
    P = _poses(1000, seed=11)
    res = solve_pnp(LEDS, project(LEDS, P, H), H, alg)
    assert res.ok.all(), set(res.reason[~res.ok])
    e = pose_errors(res.poses, P)
    assert e["position"].max() < 1e-6
    assert e["rotation"].max() < 1e-6
    for k in ("alpha", "beta", "gamma"):
        assert np.abs(e[k]).max() < 1e-6


@pytest.mark.parametrize("alg", ["ippe", "epnp", "rpnp", "sqpnp", "lm"])
def test_clockwise_order_and_ceiling_height(alg):
    """OpenCV IPPE returns a mirrored pose with ok=True for a clockwise set off z = 0 (docs/conventions.md §4)."""
    P = _poses(200, seed=2)
    for order in ([0, 1, 2, 3], [0, 3, 2, 1]):
        leds = LEDS[order]
        res = solve_pnp(leds, project(leds, P, H), H, alg)
        e = pose_errors(res.poses, P)
        assert res.ok.all() and e["position"].max() < 1e-6


def test_ippe_keeps_both_solutions():
    P = _poses(50, seed=3)
    res = solve_pnp(LEDS, project(LEDS, P, H), H, "ippe")
    assert np.all(np.isfinite(res.alternative))
    # the kept one reprojects best; the alternative is a distinct pose
    assert np.all(pose_errors(res.alternative, P)["rotation"] > 1e-6)


def test_too_few_points_is_reported():
    P = _poses(4, seed=4)
    img = project(LEDS, P, H)
    img[0, 1] = np.nan                 # one LED missed: 3 points left
    mask = np.ones((4, 4), bool)
    mask[1, :2] = False                # two LEDs missed
    for alg in ("ippe", "epnp", "rpnp"):
        res = solve_pnp(LEDS, img, H, alg, mask=mask)
        assert not res.ok[0] and "too few points" in res.reason[0]
        assert not res.ok[1] and np.all(np.isnan(res.poses[1]))
        assert res.ok[2:].all()
    res = solve_pnp(LEDS, img, H, "sqpnp", mask=mask)   # P3P-capable: 3 points suffice
    assert res.ok[0]


def test_non_coplanar_leds():
    rng = np.random.default_rng(5)
    leds = np.c_[rng.uniform(-1, 1, (6, 2)), rng.uniform(2.5, 3.4, 6)]
    P = _poses(300, seed=6)
    img = project(leds, P, H)
    for alg in ("epnp", "rpnp", "sqpnp", "lm"):
        res = solve_pnp(leds, img, H, alg)
        assert res.ok.all(), alg
        e = pose_errors(res.poses, P)
        assert e["position"].max() < 1e-6 and e["rotation"].max() < 1e-6, alg
    with pytest.raises(ValueError, match="coplanar"):
        solve_pnp(leds, img, H, "ippe")


def test_accuracy_with_1um_image_noise():
    """Medians in this geometry (published implementations): IPPE ≈ 21 mm, EPnP ≈ 29 mm,
    RPnP 30–32 mm, maximum likelihood ≈ 16 mm. No metre-scale failures."""
    P = _poses(2000, seed=7)
    rng = np.random.default_rng(8)
    img = project(LEDS, P, H) + rng.normal(0, 1e-6, (2000, 4, 2))
    med = {}
    for alg in ("ippe", "epnp", "rpnp", "lm"):
        res = solve_pnp(LEDS, img, H, alg)
        e = pose_errors(res.poses, P)["position"]
        assert res.ok.mean() > 0.999, alg
        assert np.nanmax(e) < 0.5, alg
        med[alg] = np.nanmedian(e)
    assert 0.010 < med["lm"] < 0.022
    assert med["lm"] <= min(med.values()) + 1e-9          # ML is the best of them
    assert 0.012 < med["ippe"] < 0.035
    assert 0.015 < med["epnp"] < 0.060
    assert 0.015 < med["rpnp"] < 0.060


def test_unknown_algorithm():
    with pytest.raises(ValueError, match="algorithm"):
        solve_pnp(LEDS, project(LEDS, _poses(1), H), H, "p3p-magic")


def test_ippe_port_matches_opencv():
    """The batched IPPE against OpenCV's SOLVEPNP_IPPE on noisy data: the same two solutions."""
    from qadasim.estimate.ippe import ippe
    from qadasim.estimate.pnp import opencv_ippe, plane_frame, normalized_rms

    P = _poses(500, seed=21)
    u = project(LEDS, P, 1.0) + np.random.default_rng(22).normal(0, 4e-4, (500, 4, 2))
    X = np.broadcast_to(LEDS, (500, 4, 3))
    c, E, _ = plane_frame(X)
    Xf = np.einsum("nij,nkj->nki", E, X - c[:, None])
    Xf[..., 2] = 0
    ours, cv = ippe(Xf, u), opencv_ippe(Xf, u)
    for (R, t) in (ours, cv):
        assert np.all(np.isfinite(t))
    pick = lambda R, t: np.argmin(np.stack([normalized_rms(R[:, k], t[:, k], Xf, u) for k in range(2)], 1), 1)
    i = np.arange(500)
    b0, b1 = pick(*ours), pick(*cv)
    # OpenCV itself is off by up to ~1e-7 at rare poses (see qadasim.estimate.ippe)
    np.testing.assert_allclose(ours[1][i, b0], cv[1][i, b1], atol=1e-6)
    np.testing.assert_allclose(ours[0][i, b0], cv[0][i, b1], atol=1e-6)
    assert np.median(np.abs(ours[1][i, b0] - cv[1][i, b1])) < 1e-12
