"""Experiment twin: the geometric tail against the series it sums, the paper's 3σ rule and Table 2's
total row, the paper's calibration objective on a receiver whose eq. (3) is known exactly, and a
small run of every hypothesis."""
import numpy as np
import pytest

import qadasim as q
from qadasim.analysis.twin import TwinOptions, run_twin, table2_stats, with_tail
from qadasim.channel import ChannelResponse
from qadasim.estimate.calibrate import fit_eq3, fit_eq3_pose
from qadasim.geometry import project


def test_geometric_tail_sums_the_missing_orders():
    P, L, Q, B, r = 2, 3, 4, 5, 0.7
    first = np.random.default_rng(0).uniform(1, 2, (P, L, Q))
    mp = first[..., None] * r ** np.arange(B)                  # order k: first · r^k
    direct = np.ones((P, L, Q))
    resp = ChannelResponse(poses=np.zeros((P, 6)), led_ids=["a", "b", "c"], power_w=direct + mp.sum(-1),
                           current_a=0.6 * (direct + mp.sum(-1)), status=np.zeros((P, L), np.int8),
                           direct_w=direct, multipath_w=mp)
    out, tail, _ = with_tail(resp, 0.6)
    exact = first * r ** B / (1 - r)                          # Σ_{k ≥ B} first · r^k
    assert np.allclose(tail, exact, rtol=1e-12)
    assert np.allclose(out.power_w, direct + first / (1 - r), rtol=1e-12)
    assert np.allclose(out.current_a, 0.6 * out.power_w, rtol=1e-12)


def test_three_sigma_rule_and_total_row():
    rng = np.random.default_rng(1)
    n = 200
    e = {k: rng.normal(0.01, 0.002, (3, n)) for k in ("x", "y", "z", "alpha", "beta", "gamma")}
    e["x"][1, 7] = 0.5                                        # one outlier, far beyond 3σ
    st = table2_stats(e, np.ones((3, n), bool), [np.array([0]), np.array([1]), np.array([2])], 3.0)
    g1 = st.groups[1].x
    assert g1.dropped >= 1
    keep = np.delete(e["x"][1], 7) * 100
    assert g1.mean == pytest.approx(np.mean(np.abs(keep)), rel=0.02)
    assert st.total.x.mean == pytest.approx(np.mean([g.x.mean for g in st.groups]))


def test_paper_objective_recovers_a_known_calibration_and_cannot_see_the_skew():
    """aparicio2021-experiment is built so that the paper's eq. (3) is exact in the linear range."""
    sc = q.load_scene("aparicio2021-experiment")
    xy = [(x, y) for x in (-0.5, 0.0, 0.5) for y in (-0.5, 0.0, 0.5)]
    poses = np.array([[x, y, 0, 0, 0, np.radians(g)] for x, y in xy for g in (0, 90, 200)])
    px, py = q.render(sc, poses).ratios()
    nominal = sc.calibration.model_copy(update={"focal_scale": 1.0, "skew_rad": 0.0, "center_mm": (0.0, 0.0)})
    xr = project(sc.led_positions, poses, sc.calibration.height)
    closed = fit_eq3(xr.reshape(-1, 2), px.ravel(), py.ravel(), sc.calibration.side)
    fit, flat = fit_eq3_pose(sc.led_positions, poses, px, py, nominal, start=closed)
    assert fit.focal_scale == pytest.approx(1.25, abs=1e-6)
    assert fit.center_m == pytest.approx((0.055e-3, -0.035e-3), abs=1e-9)
    assert fit.skew_rad == pytest.approx(0.1, abs=1e-7) and fit.residual_rms_m < 1e-6
    # a skew error turns the pose by Δatan(δ) about the receiver's axis (first order) and moves it only
    # through the scale √(1 + δ²) of eq. (3)'s skew matrix (second order): Δz = D (1 − 1/k) at D = 3.4 m
    assert abs(flat["yaw_shift_deg_skew_plus"]) == pytest.approx(np.degrees(np.arctan(0.2) - np.arctan(0.1)), abs=0.05)
    k = np.sqrt(1 + 0.2 ** 2) / np.sqrt(1 + 0.1 ** 2)
    assert flat["rms_m_skew_plus"] == pytest.approx(3.4 * (1 - 1 / k), rel=0.05)


@pytest.mark.slow
def test_small_twin_run():
    opts = TwinOptions(reflectances=(0.5,), bounces=3, calibration_step_m=0.9, realizations=4, geometry_in_room=False,
                       engine=q.config.RaytraceOptions(samples=4096, paths=256))
    res = run_twin("aparicio2021-experiment-room", opts)
    by = {c.case: c for c in res.cases}
    lam = {k: v.calibration_paper_objective.focal_scale for k, v in by.items()}
    g = 42e-6 / 2.75e-3
    assert lam["free space"] == pytest.approx(1 - g, abs=0.01)            # the gap: λ = (l − g)/l
    assert lam["aperture geometry"] == pytest.approx(1.25, abs=0.01)
    assert lam["multipath ρ = 0.5"] > 1.2                                  # reflections shrink p
    assert by["multipath ρ = 0.5"].multipath.reflected_over_direct_mean > 0.3
    assert by["free space"].multipath is None and res.to_json()["cases"][0]["multipath"] == {}
    t = by["free space"].table2["A"]
    assert t.ok_rate == 1.0 and t.table.total.z.mean < 3.0
    assert set(by["free space"].table2) == {"A", "B (nearer the centre)", "C (nearer the walls)"}
