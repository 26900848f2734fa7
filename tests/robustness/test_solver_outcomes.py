"""Solver outcomes per pose, never per batch (issue 15, groups 3 and 4): a degenerate problem gets
``ok = False`` with its reason and the others in the same batch are solved exactly; absurd poses
fail the documented sanity checks of :func:`qadasim.estimate.pnp.solve_pnp`."""
import csv

import numpy as np
import pytest

import qadasim as q
from qadasim.estimate.pnp import solve_pnp
from qadasim.estimate.solvers import solver_names
from qadasim.geometry import project
from qadasim.pipeline import RMS_FLOOR, pnp_limits

SC = q.load_scene("aparicio2021")
X, H = SC.led_positions, SC.calibration.height
TRUE = np.array([[0.2, 0.1, 0.0, 0.02, -0.01, 0.5], [-0.4, 0.7, 0.1, 0.0, 0.03, 2.0]])


def _batch():
    """Two exact problems around five degenerate ones, with the reason each must get."""
    good = project(X, TRUE, H)                                           # exact image points (eq. 4)
    g0 = good[0]
    bad = {
        "degenerate image points (all coincide)": np.zeros((4, 2)),
        "degenerate image points (two coincide)": np.r_[g0[:2], g0[:1], g0[3:]],
        "collinear image points": np.c_[np.linspace(-1e-3, 1e-3, 4), np.zeros(4)],
        "image points outside the sensor's field of view": g0 * 1e3,     # given in mm instead of m
        "image points outside the sensor's field of view ": g0 * 1e6,    # 1000 m points
    }
    img = np.concatenate([good[:1], np.stack(list(bad.values())), good[1:]])
    return img, [r.strip() for r in bad]


@pytest.mark.parametrize("alg", solver_names())
def test_degenerate_poses_fail_alone(alg):
    img, reasons = _batch()
    res = solve_pnp(X, img, H, alg, **pnp_limits(SC))
    assert res.ok[0] and res.ok[-1]
    np.testing.assert_allclose(res.poses[[0, -1], :3], TRUE[:, :3], atol=1e-9)
    for i, why in enumerate(reasons, start=1):
        assert not res.ok[i] and res.reason[i].startswith(why), (alg, i, res.reason[i])
        assert np.isnan(res.poses[i]).all() and np.isnan(res.reprojection_rms[i])


def test_collinear_leds():
    line = np.c_[np.linspace(-0.6, 0.6, 4), np.zeros(4), np.full(4, 3.4)]
    img = project(line, TRUE[:1], H)
    for alg in ("epnp", "rpnp", "sqpnp", "lm"):
        res = solve_pnp(line, img, H, alg)
        assert not res.ok[0] and res.reason[0] == "collinear LEDs"


def test_reprojection_limit_and_plausible_volume():
    img = project(X, TRUE[:1], H)
    lim = pnp_limits(SC)
    noisy = img.copy()
    noisy[0, 0, 0] += 2e-3                                  # one point 2 mm off: inconsistent with the rest
    res = solve_pnp(X, np.concatenate([img, noisy]), H, "lm", **lim)
    assert res.ok[0] and not res.ok[1] and res.reason[1].startswith("reprojection error")
    # the same points with a limit above their residual pass
    assert solve_pnp(X, noisy, H, "lm", max_rms=1e-3).ok[0]
    # an exact pose outside the plausible box is refused: the box of the LEDs (±0.6 m, z = 3.4 m)
    # grown by 3 × 3.4 m, capped at the LED plane (they point down)
    lo, hi = lim["bounds"]
    np.testing.assert_allclose(lo, [-0.6 - 10.2, -0.6 - 10.2, 3.4 - 10.2])
    np.testing.assert_allclose(hi, [0.6 + 10.2, 0.6 + 10.2, 3.4])
    far = np.array([[11.5, 0.0, 0.0, 0.0, 0.0, 0.0]])
    res = solve_pnp(X, project(X, far, H), H, "lm", max_rms=1e-3, bounds=lim["bounds"])
    assert not res.ok[0] and res.reason[0] == "position outside the plausible volume"
    assert lim["max_rms"] == pytest.approx(RMS_FLOOR * 2.75e-3 / 2)


def test_reprojection_limit_follows_the_measured_noise():
    xr = np.zeros((2, 50, 4, 2))
    xr[1] = np.random.default_rng(0).normal(0, 1e-4, (50, 4, 2))      # σ = 100 µm on pose 1
    lim = pnp_limits(SC, xr)["max_rms"]
    assert lim[0, 0] == pytest.approx(RMS_FLOOR * 2.75e-3 / 2)        # noise-free: the floor
    assert lim[1, 0] == pytest.approx(10 * 1e-4, rel=0.15)            # 10 σ̂


def test_noise_does_not_trip_the_checks():
    """At SNR 10 dB and 30 dB every realization at the Table 1 points stays ok (the checks refuse
    failures, not noise)."""
    pts = np.array([[0.5, 0.5, 0], [0.2, 0.9, 0], [0.9, 0.1, 0]])
    P = np.c_[pts, np.zeros((3, 2)), np.radians([0.0, 120.0, 240.0])]
    for snr in (10.0, 30.0):
        for alg in ("ippe", "epnp", "lm", "rpnp"):
            assert q.estimate(SC, P, algorithm=alg, realizations=20, snr_db=snr, seed=3).ok.all()


def test_solve_cli_writes_every_pose(tmp_path, cli):
    img, reasons = _batch()
    f = tmp_path / "img.csv"
    with f.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pose_id", "led", "x_r", "y_r"])
        for i, pts in enumerate(img):
            for k, lid in enumerate(SC.led_ids):
                w.writerow([f"p{i}", lid, repr(float(pts[k, 0])), repr(float(pts[k, 1]))])
    for alg in solver_names():
        out = tmp_path / f"{alg}.csv"
        assert cli("solve", "aparicio2021", "--image-points", f, "--algorithm", alg, "--out", out)[0] == 0
        rows = list(csv.DictReader(out.open()))
        assert [r["ok"] for r in rows] == ["true"] + ["false"] * len(reasons) + ["true"]
        assert all(rows[i]["reason"].startswith(w) for i, w in enumerate(reasons, start=1))
        assert float(rows[-1]["y"]) == pytest.approx(TRUE[1, 1], abs=1e-9)


def test_locate_and_study_with_saturated_poses(tmp_path):
    """Tilted 40° about y, every LED saturates eq. (3) on x (p_x = 1): the image points lie on one line;
    at 33° about x and y, two coincide (p = (1, −1) twice). Both once failed the whole batch with
    LinAlgError; now they fail alone and the level pose next to them is solved."""
    P = np.array([[0.0, 0.0, 0.0, 0.0, np.radians(40), 0.0], [0.0, 0.0, 0.0, np.radians(33.3), np.radians(33.3), 0.0],
                  [0.2, 0.1, 0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 3.4, 0.0, 0.0, 0.0]])
    px, _ = q.render(SC, P).ratios()
    assert np.all(px[0] == 1.0)                                    # saturated: a fact of eq. (1), not of PnP
    for alg in solver_names():
        e = q.locate(SC, P, algorithm=alg, inverse="eq3")
        assert e.reason[0, 0] == "collinear image points", (alg, e.reason[0, 0])
        assert e.reason[1, 0] == "degenerate image points (two coincide)", (alg, e.reason[1, 0])
        assert e.ok[2, 0] and abs(e.errors["position"][2, 0]) < 0.06       # the 5 cm gap bias of eq. (3)
        assert not e.ok[3, 0] and "behind" in e.reason[3, 0]               # on the LED plane: LEDs on its horizon
    from qadasim.study import run_study
    import pyarrow.parquet as pq
    st = tmp_path / "s.toml"
    st.write_text('name = "deg"\nscene = "aparicio2021"\nrealizations = 2\nalgorithms = ["ippe", "lm"]\n'
                  '[poses]\npoints_m = [[0.0, 0.0, 0.0], [0.2, 0.1, 0.0]]\nbeta_deg = [40.0, 0.0]\n'
                  '[noise]\nmode = "none"\n')
    t = pq.read_table(run_study(st, tmp_path / "o")).to_pydict()
    ok = np.array(t["ok"]).reshape(2, 4, 2)                   # algorithms × (point, β) × realizations
    assert not ok[:, [0, 2]].any() and ok[:, [1, 3]].all()    # the β = 40° poses fail, the level ones not
    # through the signal chain the automatic gain (set for the level grid) lets the 40° tilt, p = 1 on
    # every LED, clip the difference channel, or quantizes the saturated ratios just inside ±1 (then
    # refused as saturated): still one failed pose with its reason, never the batch
    reasons = set(np.array(t["reason"])[~np.array(t["ok"])])
    assert all(r in {"collinear image points", "degenerate image points (two coincide)",
                     "solution puts LEDs behind the receiver"} or "clipped" in r or "saturated ratio" in r
               for r in reasons), reasons
