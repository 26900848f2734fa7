"""The accuracy limit (CRLB vs Monte Carlo ML) and the eq. (3) calibration fit."""
import numpy as np
import pytest

import qadasim as q
from qadasim.estimate.calibrate import fit_eq3
from qadasim.estimate.crlb import pose_std_bound
from qadasim.estimate.pnp import solve_pnp
from qadasim.geometry import pose_errors, project

H = 2.55e-3


def test_lm_reaches_the_crlb():
    """The ML estimator is efficient at small noise: its RMSE matches the Fisher bound (an
    independent computation: numerical Jacobian of eq. 4 vs. Monte Carlo of the solver)."""
    sc = q.load_scene("aparicio2021")
    L = sc.led_positions
    truth = np.array([[0.5, -0.3, 0.0, 0.02, -0.01, 0.7]])
    n = 4000
    rng = np.random.default_rng(0)
    img = project(L, np.repeat(truth, n, 0), H) + rng.normal(0, 1e-6, (n, 4, 2))
    e = pose_errors(solve_pnp(L, img, H, "lm").poses, np.repeat(truth, n, 0))
    b = pose_std_bound(L, truth, H, 1e-6)
    for k in ("x", "y", "z", "alpha", "beta", "gamma"):
        rmse = np.sqrt(np.mean(e[k] ** 2))
        assert rmse == pytest.approx(b[k][0], rel=0.06), k   # 4000 draws: RMSE known to ~1.1 %


def test_crlb_scale_in_paper_geometry():
    """docs/conventions.md §5: at 1 µm image noise the horizontal bound is about 8–22 mm here."""
    sc = q.load_scene("aparicio2021")
    g = sc.grid.points()
    P = np.c_[g, np.zeros((len(g), 3))]
    b = pose_std_bound(sc.led_positions, P, H, 1e-6)
    assert 0.006 < b["x"].min() and b["x"].max() < 0.03
    assert np.all(b["z"] < b["x"])      # tilt and sideways shift are confounded, height is not
    # 4× the noise, 4× the bound (the bound is linear in σ)
    np.testing.assert_allclose(pose_std_bound(sc.led_positions, P, H, 4e-6)["x"], 4 * b["x"], rtol=1e-9)


def _data(n, seed):
    sc = q.load_scene("aparicio2021-experiment")
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
              rng.uniform(0, 2 * np.pi, n)]
    return sc, P, project(sc.led_positions, P, sc.calibration.height)


def test_calibration_recovers_experiment_parameters_noise_free():
    sc, P, xr = _data(300, 1)
    px, py = q.render(sc, P).ratios()
    f = fit_eq3(xr, px, py, sc.calibration.side)
    assert f.focal_scale == pytest.approx(1.25, abs=1e-5)
    assert f.skew_rad == pytest.approx(0.1, abs=1e-5)
    np.testing.assert_allclose(f.center_m, [0.055e-3, -0.035e-3], atol=1e-9)


def test_calibration_with_ratio_noise_is_unbiased_within_its_stderr():
    sc, P, xr = _data(400, 2)
    px, py = q.render(sc, P).ratios()
    rng = np.random.default_rng(3)
    fits = []
    for _ in range(30):
        f = fit_eq3(xr, px + rng.normal(0, 0.01, px.shape), py + rng.normal(0, 0.01, py.shape), sc.calibration.side)
        fits.append([f.focal_scale, f.skew_rad, f.focal_scale_stderr, f.skew_rad_stderr])
    fits = np.array(fits)
    # the mean over 30 fits sits within 3 standard errors of the mean from the truth …
    assert abs(fits[:, 0].mean() - 1.25) < 3 * fits[:, 2].mean() / np.sqrt(30)
    assert abs(fits[:, 1].mean() - 0.1) < 3 * fits[:, 3].mean() / np.sqrt(30)
    # … and the stated standard error matches the scatter of the fits
    assert fits[:, 0].std(ddof=1) == pytest.approx(fits[:, 2].mean(), rel=0.35)


def test_ml_through_the_signal_chain_reaches_the_crlb():
    """Signal-level bound: the ratio noise predicted from the correlator (an independent linear
    propagation) mapped through eq. (3) gives the image noise; LM on the exact inverse then
    attains the bound (RMSE within 12 %) once the ratio noise is small (30 dB); at 10 dB the
    ratios saturate and p = r/s is biased, and the bound is not attained (closing note)."""
    from qadasim.estimate.crlb import image_sigma_from_ratio
    from qadasim.pipeline import estimate
    from qadasim.signal import predict_ratio_std

    sc = q.load_scene("aparicio2021")
    P = np.array([[x, y, 0, 0, 0, np.radians(g)] for x, y in [(0, 0), (0.5, 0.5), (1, 0), (0.5, -0.8)]
                  for g in (0, 120)])
    resp = q.render(sc, P)
    sx, sy = predict_ratio_std(resp, sc, snr_db=30)
    sig = image_sigma_from_ratio(np.stack([sx, sy], -1), sc.calibration.side)
    b = pose_std_bound(sc.led_positions, P, sc.calibration.height, sig)
    e = estimate(sc, P, response=resp, realizations=400, snr_db=30, algorithm="lm", inverse="exact", seed=5)
    assert e.ok.all()
    for k in ("x", "y", "z", "gamma"):
        ratio = np.sqrt(np.mean(e.errors[k] ** 2, axis=1)) / b[k]
        assert np.all((ratio > 0.88) & (ratio < 1.12)), (k, ratio)
