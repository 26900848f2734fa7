"""`qadasim reproduce`: every stated figure is compared by the rule fixed in advance (p90 for bounds,
median for levels), on tables whose statistics are known here, and one small run writes the page."""
import json

import numpy as np
import pytest

from qadasim.study.reproduce import CLAIMS, MATCH, ReproduceOptions, claim_rows, figure_stats, run_reproduce
from qadasim.report.reproduce import write_reproduce


def table(alg_scale: dict[str, float], n: int = 4000, seed: int = 0) -> dict[str, np.ndarray]:
    """A results table whose absolute errors are uniform on [0, s] (cm or deg) per algorithm."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {}
    for alg, s in alg_scale.items():
        u = rng.uniform(0, s, (6, n)) * rng.choice([-1, 1], (6, n))
        block = {"algorithm": np.array([alg] * n), "ok": np.ones(n, bool), "clipped": np.zeros(n, bool),
                 "err_x_m": u[0] / 100, "err_y_m": u[1] / 100, "err_z_m": u[2] / 100, "err_alpha_deg": u[3],
                 "err_beta_deg": u[4], "err_gamma_deg": u[5], "err_position_m": np.abs(u[0]) / 100}
        for k, v in block.items():
            cols.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in cols.items()}


def test_claims_use_p90_for_bounds_and_median_for_levels():
    stats = {"x": {"fig3-6": figure_stats(table({"ippe": 10.0, "rpnp": 20.0, "epnp": 1.0})),
                   "fig10": figure_stats(table({"ippe": 12.0, "rpnp": 1.0, "epnp": 1.0}, seed=1))}}
    rows = {(r.claim.study, r.claim.algorithm, r.claim.quantity): r for r in claim_rows(stats)}
    assert len(rows) == len(CLAIMS) == 24
    # uniform on [0, s]: p90 = 0.9 s, median = 0.5 s
    r = rows[("fig3-6", "ippe", "x")]                     # "< 10 cm" against p90 = 9 cm
    assert r.claim.statistic == "p90" and r.ours == pytest.approx(9.0, rel=0.02) and r.match
    r = rows[("fig3-6", "ippe", "z")]                     # "≈ 3 cm" against the median, 5 cm
    assert r.claim.statistic == "median" and r.ours == pytest.approx(5.0, rel=0.03) and not r.match
    assert r.ratio == pytest.approx(5 / 3, rel=0.03) and r.ratio > MATCH
    r = rows[("fig3-6", "rpnp", "z")]                     # median 10 cm against ≈ 7 cm: 1.43×, a match
    assert r.match and r.bound_holds is None
    r = rows[("fig10", "ippe", "gamma")]                  # p90 10.8° against < 0.2°
    assert not r.bound_holds and not r.match
    assert r.to_json()["figure"] == r.claim.figure and r.to_json()["ours"] == r.ours      # the claim's keys inline


@pytest.mark.slow
def test_small_run_writes_the_page(tmp_path):
    # 'matched' at 10 dB detects no LED at all: the page must say so, not fail
    res = run_reproduce(tmp_path, ReproduceOptions(references=("sum", "matched"), realizations=2, quick=True))
    assert res.verdict["matched"].matched == 0 and res.stats["matched"]["fig3-6"]["ippe"].ok_rate == 0
    assert set(res.stats["sum"]) == {"fig3-6", "fig7-9", "fig10"}
    assert len(res.claims) == 48 and res.verdict["sum"].of == 24
    # 10 dB in the 'sum' reference measures 10 dB in qadasim's definition
    assert abs(res.equivalent_snr_db["sum"].mean - 10.0) < 0.2
    assert res.stats["sum"]["fig3-6"]["ippe"].rows == 25 * 3 * 2 and res.stats["sum"]["fig7-9"]["ippe"].rows == 9 * 6 * 2
    # the γ = 120° maps: one variable per quantity over (y, x) [m]
    m = res.curves["sum"]["fig3-6"].maps["ippe"]
    assert m["z [cm]"].dims == ("y", "x") and m["z [cm]"].attrs["units"] == "cm" and m.sizes["x"] == 5
    files = write_reproduce(res, tmp_path, figures=False)
    page = files[0].read_text()
    assert "<table>" in page and "data:image/png;base64" in page and "Every stated figure" in page
    d = json.loads((tmp_path / "report" / "reproduce.json").read_text())
    assert d["preset"]["paper"] == "measured" and len(d["claims"]) == 48


def test_references_are_validated():
    assert ReproduceOptions(references=("all",)).references == ("paper", "sum", "quadrant", "led", "matched")
    with pytest.raises(ValueError, match="unknown SNR reference"):
        ReproduceOptions(references=("sum", "peak"))
