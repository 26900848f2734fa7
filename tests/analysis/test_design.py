"""qadasim design: --vary parsing and argument checks, optics metrics against closed forms written
out here, monotonic trends that follow from them, and a small end-to-end design grid."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pydantic import ValidationError

from qadasim.analysis import design as D
from qadasim.cli import main
from qadasim.config import REPO_ROOT, RaytraceOptions, load_scene
from qadasim.report.design import write_apertures, write_design

SCENE = load_scene("aparicio2021")
G_, R_ = 42e-6, 3.9e-3           # the scene's dead gap and diode radius [m]


def metrics(side, height, **more):
    sd = D.design_scene(SCENE, {"aperture.side": side, "aperture.height": height, **more})
    return D.optics_metrics(sd.receiver)


# --------------------------------------------------------------------------- parsing, CLI
def test_parse_vary():
    v = D.parse_vary("aperture.side=2..4mm")
    assert (v.key, v.lo, v.hi) == ("aperture.side", pytest.approx(2e-3), pytest.approx(4e-3))
    assert D.parse_vary("diode.gap=0um..60um").hi == pytest.approx(60e-6)
    assert D.parse_vary("aperture.height=1.5..3.5mm").values(3) == pytest.approx([1.5e-3, 2.5e-3, 3.5e-3])


@pytest.mark.parametrize("spec, why", [
    ("aperture.sid=2..4mm", "unknown key"), ("aperture.side=2..4", "give a unit"),
    ("aperture.side=4..2mm", "LO < HI"), ("aperture.side=2..4in", "unknown unit"),
    ("aperture.side=2-4mm", "expected KEY=LO..HI"), ("aperture.side=0..4mm", "> 0")])
def test_parse_vary_errors(spec, why):
    with pytest.raises(ValueError, match=why):
        D.parse_vary(spec)


@pytest.mark.parametrize("argv, name", [
    (["--vary", "aperture.side=2..4mm", "--vary", "aperture.height=1..2mm", "--vary", "diode.gap=0..50um"], "--vary"),
    (["--vary", "aperture.side=2..4mm", "--vary", "aperture.side=1..2mm"], "--vary"),
    (["--vary", "aperture.bogus=2..4mm"], "--vary"),
    (["--vary", "aperture.side=2..4mm", "--steps", "1"], "--steps"),
    (["--vary", "aperture.side=2..4mm", "--realizations", "-1"], "--realizations"),
    (["--vary", "aperture.side=2..4mm", "--snr-db", "10"], "--snr-db"),
    (["--vary", "aperture.side=2..4mm", "--linearity", "2"], "--linearity"),
    (["--vary", "aperture.side=2..4mm", "--samples", "1"], "--samples"),
    ([], "--vary"), (["--mesh", "no/such/plate.ply"], "--mesh")])
def test_cli_rejects_bad_arguments(tmp_path, capsys, argv, name):
    assert main(["design", "aparicio2021", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert name in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()                  # rejected before any work


def test_options_model_checks_like_the_cli():
    with pytest.raises(ValidationError, match="snr_db"):
        D.DesignOptions(vary=[D.parse_vary("aperture.side=2..4mm")], snr_db=10.0)
    with pytest.raises(ValidationError, match="steps"):
        D.DesignOptions(steps=1)


# --------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("l, h", [(2.75e-3, 2.55e-3), (2e-3, 1.5e-3), (3.5e-3, 3e-3)])
def test_optics_closed_forms(l, h):
    m = metrics(l, h)
    assert m["sensitivity_per_rad"] == pytest.approx(2 * h / (l - G_), rel=1e-6)
    assert m["fov_straddle_deg"] == pytest.approx(math.degrees(math.atan((l - G_) / (2 * h))), rel=1e-12)
    last = (math.sqrt(R_**2 - G_**2 / 4) + l / 2) / h
    assert m["fov_any_deg"] == pytest.approx(math.degrees(math.atan(last)), rel=1e-5)
    assert m["area_mm2"] == pytest.approx((l - G_) ** 2 * 1e6, rel=1e-12)


def test_linear_range_thin_plate_and_disc_clipping():
    # thin plate whose disc never clips a straddling spot (√2·(l − g/2) < r): linear up to straddling
    m = metrics(2.75e-3, 2.55e-3)
    assert m["linear_range_deg"] == pytest.approx(m["fov_straddle_deg"], abs=0.05)
    # l = 4 mm: √2·(l − g/2) = 5.6 mm > r, the disc clips the spot on the diagonal inside the range
    m4 = metrics(4e-3, 2.55e-3)
    assert m4["linear_range_diagonal_deg"] < math.degrees(math.atan(math.sqrt(2) * (4e-3 - G_) / (2 * 2.55e-3)))
    assert m4["linear_range_deg"] < m4["fov_straddle_deg"]


def test_thick_plate_fov_and_window_sensitivity():
    l, h, T = 2.75e-3, 2.55e-3, 0.4e-3
    m = metrics(l, h, **{"aperture.thickness": T})
    assert m["fov_straddle_deg"] == pytest.approx(math.degrees(math.atan((l - G_) / (2 * h + T))), rel=1e-12)
    tw, n = 0.5e-3, 1.5
    mw = metrics(l, h, **{"window.thickness": tw})
    assert mw["sensitivity_per_rad"] == pytest.approx(2 * (h - tw * (1 - 1 / n)) / (l - G_), rel=1e-6)


def test_monotonic_trends():
    sides, heights = [2e-3, 2.75e-3, 3.5e-3], [1.5e-3, 2.5e-3, 3.5e-3]
    M = {(l, h): metrics(l, h) for l in sides for h in heights}
    for l in sides:
        col = [M[l, h] for h in heights]
        assert np.all(np.diff([m["sensitivity_per_rad"] for m in col]) > 0)
        assert np.all(np.diff([m["fov_straddle_deg"] for m in col]) < 0)
        assert np.all(np.diff([m["fov_any_deg"] for m in col]) < 0)
        assert np.ptp([m["area_mm2"] for m in col]) < 1e-12
    for h in heights:
        row = [M[l, h] for l in sides]
        assert np.all(np.diff([m["sensitivity_per_rad"] for m in row]) < 0)
        assert np.all(np.diff([m["fov_straddle_deg"] for m in row]) > 0)
        assert np.all(np.diff([m["area_mm2"] for m in row]) > 0)


def test_design_scene_follows_the_aperture_and_rejects_impossible_designs():
    sd = D.design_scene(SCENE, {"aperture.side": 3e-3, "aperture.height": 2e-3})
    assert (sd.calibration.side_mm, sd.calibration.height_mm) == pytest.approx((3.0, 2.0))
    from qadasim.config import SceneError

    with pytest.raises(SceneError):
        D.design_scene(SCENE, {"aperture.height": 1e-3, "aperture.thickness": 2.5e-3})


# --------------------------------------------------------------------------- end to end
def test_run_design_small_grid(tmp_path):
    opts = D.DesignOptions(vary=[D.parse_vary("aperture.side=2.5..3mm"), D.parse_vary("aperture.height=2..3mm")],
                           steps=2, quick=True, realizations=2)
    res = D.run_design(SCENE, opts)
    assert res.grids["crlb_median_mm"].shape == (2, 2)
    paths = write_design(res, tmp_path)
    s = json.loads((tmp_path / "design.json").read_text())
    assert {p.name for p in paths} == {"design.json", "design.md", "design.csv", "index.html", "design_charts.png",
                                       "pareto.png", "tolerance.png"}
    assert len(s["designs"]) == 4 and s["noise_model"].startswith("physical")
    # each design is calibrated: λ absorbs the gap, λ = (l − g)/l for a thin plate
    for d in s["designs"]:
        l = d["values"]["aperture.side_mm"] * 1e-3
        assert d["calibration"]["focal_scale"] == pytest.approx((l - G_) / l, rel=1e-6)
    # the bound at the centre pose falls with h at fixed l (same power, σ_x/h_ap ∝ 1/h)
    c = res.grids["crlb_centre_mm"]
    assert np.all(c[:, 1] < c[:, 0])
    assert np.all(np.isfinite(res.grids["sim_rmse_mm"]))


def test_mesh_apertures_through_the_ray_tracer(tmp_path):
    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        pytest.skip(f"ray tracer unavailable: {e}")
    opts = D.DesignOptions(quick=True, gammas_deg=(0.0,), realizations=0, engine=RaytraceOptions(samples=4096))
    cmp = D.compare_apertures(SCENE, [str(REPO_ROOT / "assets/apertures/round_d2p75_thin.ply")], opts, n_sweep=21)
    res = cmp.summary
    assert res["available"], res.get("reason")
    sq, rd = res["apertures"]["square (scene)"], res["apertures"]["round_d2p75_thin"]
    l = d = 2.75e-3
    assert sq["area_mm2"] == pytest.approx((l - G_) ** 2 * 1e6, rel=1e-2)
    # round hole minus the two gap strips: π d²/4 − 2 g d + g²
    assert rd["area_mm2"] == pytest.approx((math.pi * d * d / 4 - 2 * G_ * d + G_**2) * 1e6, rel=1e-2)
    # small-shift slopes: square 2h/(l − g); disc spot ≈ 8h/(π d) — steeper for d = l
    assert sq["sensitivity_per_rad"] == pytest.approx(2 * 2.55e-3 / (l - G_), rel=0.02)
    assert rd["sensitivity_per_rad"] > sq["sensitivity_per_rad"]
    names = {p.name for p in write_apertures(cmp, tmp_path, SCENE.name)}
    assert names == {"apertures.json", "apertures.md", "apertures.png"}


def test_round_holes_are_swept_and_judged_with_their_own_inverse():
    opts = D.DesignOptions(vary=[D.parse_vary("aperture.diameter=2.5..3mm")], steps=2, quick=True, realizations=0,
                           inverse="exact", tolerance_study=False)
    res = D.run_design(SCENE, opts)
    for d in res.summary["designs"]:
        assert d["noise_free_error_mm"] < 1e-4          # the exact inverse of the round-hole model (< 0.1 µm)
    eq3 = D.run_design(SCENE, opts.model_copy(update={"inverse": "eq3"}))
    assert all(d["noise_free_error_mm"] > 10 for d in eq3.summary["designs"])   # eq. 3 cannot read a round hole
    # the slope of a thin round hole: 8h(d − g)/(π d² − 8gd) (docs/findings.md §6)
    d0 = res.summary["designs"][0]
    dm, h, g = 2.5e-3, 2.55e-3, 42e-6
    assert d0["sensitivity_per_rad"] == pytest.approx(8 * h * (dm - g) / (np.pi * dm**2 - 8 * g * dm), rel=2e-3)
