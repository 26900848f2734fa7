"""Fits judged by their residual (issue 23.9, Deliver 3): the χ² test against the noise expected.

Truths: the χ² quantile of 2 degrees of freedom in closed form (an exponential: −2 ln p);
synthetic Gaussian noise of known σ on exact image points, whose flag rate must be the stated
false-alarm rate; image points from another model (a moved LED), and line-of-sight ratios fitted
with a room model (the issue's case), which must be flagged."""
import numpy as np
import pytest

import qadasim as q
from qadasim.estimate.imagepoints import image_sigma
from qadasim.estimate.pnp import solve_pnp
from qadasim.estimate.residual import FALSE_ALARM, POOR_FIT, chi2_limit
from qadasim.estimate.roomaware import room_model
from qadasim.geometry import project
from qadasim.pipeline import locate

SC = q.load_scene("aparicio2021")
H = SC.calibration.height
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-0.8, 0.8, (n, 2)), np.zeros(n), rng.normal(0, 0.05, (n, 2)), rng.uniform(-3, 3, n)]


def test_chi2_limit_by_hand():
    assert chi2_limit(2, 1e-3) == pytest.approx(-2 * np.log(1e-3))      # χ²(2) is exponential of mean 2
    assert np.isnan(chi2_limit(0))                                       # 3 points, 6 unknowns: nothing to test


@pytest.mark.parametrize("alg, fa", [("ippe", FALSE_ALARM), ("epnp", 0.05), ("sqpnp", 0.05), ("lm", FALSE_ALARM)])
def test_correct_fits_are_flagged_at_the_stated_rate(alg, fa):
    N, sig = 8000 if fa < 0.01 else 2000, 20e-6
    P = _poses(N, 1)
    xr = project(SC.led_positions, P, H)
    xn = xr + np.random.default_rng(2).normal(0, sig, xr.shape)
    r = solve_pnp(SC.led_positions, xn, H, alg, sigma=sig, false_alarm=fa)
    poor = np.char.startswith(r.reason.astype(str), POOR_FIT)
    k, n = poor.sum(), N * fa
    assert abs(k - n) < 4 * np.sqrt(n) + 1, (k, n)                      # Poisson: 4σ
    assert (r.ok | poor).mean() > 0.999                                  # nothing else refused


def test_noise_free_exact_points_pass_and_another_model_is_flagged():
    P = _poses(50, 3)
    xr = project(SC.led_positions, P, H)
    assert solve_pnp(SC.led_positions, xr, H, "ippe", sigma=0.0).ok.all()   # the floor: numerics only
    moved = SC.led_positions + np.array([[0.0, 0.0, 0.0]] * 3 + [[0.3, 0.0, 0.0]])    # another LED map's data
    xm = project(moved, P, H)
    r = solve_pnp(SC.led_positions, xm, H, "ippe", sigma=1e-6)
    assert not r.ok.any()
    assert all(str(w).startswith("poor_fit: reprojection residual") and "× the expected noise" in w for w in r.reason)
    assert solve_pnp(SC.led_positions, xm, H, "ippe").ok.all()           # without sigma: as before


def test_image_sigma_leaves_saturated_ratios_out():
    p = np.array([[0.2, -0.5], [0.99, 0.1]])
    s = image_sigma(p[:, 0], p[:, 1], 0.01, SC.receiver, SC.calibration, "eq3")
    assert np.isinf(s[1, 0]) and np.isfinite(s[1, 1]) and np.isfinite(s[0]).all()
    # eq. (3)'s own model error: the gap makes its slope 1.5 % off, so σ ≥ (l/2)·σ_p
    assert s[0, 0] >= 0.5 * SC.calibration.side * 0.01


def test_room_model_on_line_of_sight_ratios_is_a_poor_fit(backend, tmp_path, monkeypatch):
    # issue 23.9: truth from the analytic engine (no reflections), model with reflections → ok 1.59 m off
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    sc = q.load_scene("aparicio2021-room")
    P = np.array([[0.3, 0.2, 0.0, 0.0, 0.0, np.radians(10.0)], [-0.4, 0.3, 0.0, 0.0, 0.0, 1.0]])
    m = room_model(sc, "aparicio2021-room", P, options=TINY)
    for engine, flagged in (("analytic", True), ("hybrid", False)):
        resp = q.render(sc, P, engine, **(TINY if engine == "hybrid" else {}))
        e = locate(sc, P, response=resp, room_model=m).only()
        reasons = list(e.reason[:, 0])
        assert (~e.ok[:, 0]).all() == flagged and (~e.ok[:, 0]).any() == flagged, (engine, reasons)
        if flagged:              # the pipeline judged the fit: no pose, and the reason says why
            assert all(w.startswith("poor_fit: ratio residual") for w in reasons)
            assert not np.isfinite(e.poses[:, 0]).any()


def test_pose_outside_the_probed_volume_is_a_poor_fit(backend, tmp_path, monkeypatch):
    # issue 23.9: the model's reflected light is clamped into its probed volume (z = 0 here), so a
    # receiver at 1.2 m is fitted 0.1 m off and reported ok; its residual is 3000× the floor
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    sc = q.load_scene("aparicio2021-room")
    m = room_model(sc, "aparicio2021-room", np.zeros((1, 6)), options=TINY)
    P = np.array([[0.3, 0.2, 1.2, 0.0, 0.0, 0.2], [0.3, 0.2, 0.0, 0.0, 0.0, 0.2]])
    resp = q.render(sc, P, "hybrid", **TINY)
    e = locate(sc, P, response=resp, room_model=m).only()             # before: ok, 0.1 m off
    assert list(e.ok[:, 0]) == [False, True] and e.reason[0, 0].startswith("poor_fit")


def test_pipeline_residual_test_is_opt_in_for_pnp(backend, tmp_path, monkeypatch):
    """PnP in a room without its model: the default keeps every fit (the multipath bias is the
    finding); ``residual_test=True`` calls the fits the noise does not explain poor_fit; free space
    at 10 dB flags none of 120 (expected 0.1 at the false-alarm rate 1e-3)."""
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    rng = np.random.default_rng(4)
    P = np.c_[rng.uniform(-1, 1, (6, 2)), np.zeros(6), np.zeros((6, 2)), rng.uniform(0, 6, 6)]
    free = q.pipeline.estimate("aparicio2021", P, realizations=20, seed=1, snr_db=10.0, residual_test=True).only()
    assert not any(r.startswith("poor_fit") for r in free.reason.ravel())
    sc = q.load_scene("aparicio2021-room")
    resp = q.render(sc, P, "hybrid", **TINY)
    plain = q.pipeline.estimate(sc, P, response=resp, realizations=10, seed=1, snr_db=30.0).only()
    judged = q.pipeline.estimate(sc, P, response=resp, realizations=10, seed=1, snr_db=30.0,
                                 residual_test=True).only()
    assert plain.ok.all() and not judged.ok.all()
    assert all(r.startswith("poor_fit") for r in judged.reason[~judged.ok])
