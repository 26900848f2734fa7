"""qadasim design: --vary parsing and argument checks, optics metrics against closed forms written
out here, monotonic trends that follow from them, and a small end-to-end design grid."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pydantic import ValidationError

from qadasim.analysis import design as D
from qadasim.analysis.common import Unavailable
from qadasim.cli import main
from qadasim.config import REPO_ROOT, RaytraceOptions, load_scene
from qadasim.report.design import design_conclusions, write_apertures, write_design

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
    assert m.sensitivity_per_rad == pytest.approx(2 * h / (l - G_), rel=1e-6)
    assert m.fov_straddle_deg == pytest.approx(math.degrees(math.atan((l - G_) / (2 * h))), rel=1e-12)
    last = (math.sqrt(R_**2 - G_**2 / 4) + l / 2) / h
    assert m.fov_any_deg == pytest.approx(math.degrees(math.atan(last)), rel=1e-5)
    assert m.area_mm2 == pytest.approx((l - G_) ** 2 * 1e6, rel=1e-12)


def test_linear_range_thin_plate_and_disc_clipping():
    # thin plate whose disc never clips a straddling spot (√2·(l − g/2) < r): linear up to straddling
    m = metrics(2.75e-3, 2.55e-3)
    assert m.linear_range_deg == pytest.approx(m.fov_straddle_deg, abs=0.05)
    # l = 4 mm: √2·(l − g/2) = 5.6 mm > r, the disc clips the spot on the diagonal inside the range
    m4 = metrics(4e-3, 2.55e-3)
    assert m4.linear_range_diagonal_deg < math.degrees(math.atan(math.sqrt(2) * (4e-3 - G_) / (2 * 2.55e-3)))
    assert m4.linear_range_deg < m4.fov_straddle_deg


def test_thick_plate_fov_and_window_sensitivity():
    l, h, T = 2.75e-3, 2.55e-3, 0.4e-3
    m = metrics(l, h, **{"aperture.thickness": T})
    assert m.fov_straddle_deg == pytest.approx(math.degrees(math.atan((l - G_) / (2 * h + T))), rel=1e-12)
    tw, n = 0.5e-3, 1.5
    mw = metrics(l, h, **{"window.thickness": tw})
    assert mw.sensitivity_per_rad == pytest.approx(2 * (h - tw * (1 - 1 / n)) / (l - G_), rel=1e-6)


def test_monotonic_trends():
    sides, heights = [2e-3, 2.75e-3, 3.5e-3], [1.5e-3, 2.5e-3, 3.5e-3]
    M = {(l, h): metrics(l, h) for l in sides for h in heights}
    for l in sides:
        col = [M[l, h] for h in heights]
        assert np.all(np.diff([m.sensitivity_per_rad for m in col]) > 0)
        assert np.all(np.diff([m.fov_straddle_deg for m in col]) < 0)
        assert np.all(np.diff([m.fov_any_deg for m in col]) < 0)
        assert np.ptp([m.area_mm2 for m in col]) < 1e-12
    for h in heights:
        row = [M[l, h] for l in sides]
        assert np.all(np.diff([m.sensitivity_per_rad for m in row]) < 0)
        assert np.all(np.diff([m.fov_straddle_deg for m in row]) > 0)
        assert np.all(np.diff([m.area_mm2 for m in row]) > 0)


def test_design_scene_follows_the_aperture_and_rejects_impossible_designs():
    sd = D.design_scene(SCENE, {"aperture.side": 3e-3, "aperture.height": 2e-3})
    assert (sd.calibration.side_mm, sd.calibration.height_mm) == pytest.approx((3.0, 2.0))
    from qadasim.config import SceneError

    with pytest.raises(SceneError):
        D.design_scene(SCENE, {"aperture.height": 1e-3, "aperture.thickness": 2.5e-3})


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_run_design_small_grid(tmp_path):
    opts = D.DesignOptions(vary=[D.parse_vary("aperture.side=2.5..3mm"), D.parse_vary("aperture.height=2..3mm")],
                           steps=2, quick=True, realizations=2)
    res = D.run_design(SCENE, opts)
    assert res.grids["crlb_median_mm"].shape == (2, 2)
    assert res.grids["crlb_median_mm"].dims == ("aperture.side", "aperture.height")
    assert res.grids["crlb_median_mm"].attrs["units"] == "mm"
    assert res.grids["aperture.side"].values.tolist() == pytest.approx([2.5, 3.0])      # scene unit [mm]
    paths = write_design(res, tmp_path)
    s = json.loads((tmp_path / "design.json").read_text())
    assert {p.name for p in paths} == {"design.json", "design.md", "design.csv", "index.html", "design_charts.png",
                                       "pareto.png", "tolerance.png"}
    assert len(s["designs"]) == 4 and s["noise_model"].startswith("physical")
    # each design is calibrated: λ absorbs the gap, λ = (l − g)/l for a thin plate
    for d in res.designs:
        l = d.values["aperture.side_mm"] * 1e-3
        assert d.metrics.fitted.calibration.focal_scale == pytest.approx((l - G_) / l, rel=1e-6)
    assert s["designs"][0]["calibration"]["focal_scale"] == res.designs[0].metrics.fitted.calibration.focal_scale
    # the bound at the centre pose falls with h at fixed l (same power, σ_x/h_ap ∝ 1/h)
    c = res.grids["crlb_centre_mm"]
    assert np.all(c[:, 1] < c[:, 0])
    assert np.all(np.isfinite(res.grids["sim_rmse_mm"]))


@pytest.mark.slow
def test_mesh_apertures_through_the_ray_tracer(tmp_path):
    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        pytest.skip(f"ray tracer unavailable: {e}")
    opts = D.DesignOptions(quick=True, gammas_deg=(0.0,), realizations=0, engine=RaytraceOptions(samples=4096))
    cmp = D.compare_apertures(SCENE, [str(REPO_ROOT / "assets/apertures/round_d2p75_thin.ply")], opts, n_sweep=21)
    assert not isinstance(cmp, Unavailable), cmp
    sq, rd = cmp.apertures["square (scene)"].sweep, cmp.apertures["round_d2p75_thin"].sweep
    l = d = 2.75e-3
    assert sq.area_mm2 == pytest.approx((l - G_) ** 2 * 1e6, rel=1e-2)
    # round hole minus the two gap strips: π d²/4 − 2 g d + g²
    assert rd.area_mm2 == pytest.approx((math.pi * d * d / 4 - 2 * G_ * d + G_**2) * 1e6, rel=1e-2)
    # small-shift slopes: square 2h/(l − g); disc spot ≈ 8h/(π d) — steeper for d = l
    assert sq.sensitivity_per_rad == pytest.approx(2 * 2.55e-3 / (l - G_), rel=0.02)
    assert rd.sensitivity_per_rad > sq.sensitivity_per_rad
    names = {p.name for p in write_apertures(cmp, tmp_path, SCENE.name)}
    assert names == {"apertures.json", "apertures.md", "apertures.png"}


@pytest.mark.slow
def test_round_holes_are_swept_and_judged_with_their_own_inverse():
    opts = D.DesignOptions(vary=[D.parse_vary("aperture.diameter=2.5..3mm")], steps=2, quick=True, realizations=0,
                           inverse="exact", tolerance_study=False)
    res = D.run_design(SCENE, opts)
    for d in res.designs:
        assert d.metric("noise_free_error_mm") < 1e-4          # the exact inverse of the round-hole model (< 0.1 µm)
    eq3 = D.run_design(SCENE, opts.model_copy(update={"inverse": "eq3"}))
    assert all(d.metric("noise_free_error_mm") > 10 for d in eq3.designs)   # eq. 3 cannot read a round hole
    # the slope of a thin round hole: 8h(d − g)/(π d² − 8gd) (docs/findings.md §6)
    d0 = res.designs[0].metrics.optics
    dm, h, g = 2.5e-3, 2.55e-3, 42e-6
    assert d0.sensitivity_per_rad == pytest.approx(8 * h * (dm - g) / (np.pi * dm**2 - 8 * g * dm), rel=2e-3)


# --------------------------------------------------------------------------- hoods and multipath
#: coarse probes (seconds to build), as in tests/engines/test_probes.py
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)
ROOM = load_scene("aparicio2021-room")


@pytest.fixture()
def probe_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    return tmp_path / "probes"


def test_hood_keys_vary_from_zero_and_grow_the_plate():
    v = D.parse_vary("hood.height=0..10mm")
    assert (v.key, v.lo, v.hi) == ("hood.height", 0.0, pytest.approx(10e-3))
    with pytest.raises(ValueError, match="must be > 0"):
        D.parse_vary("hood.inner_side=0..4mm")
    sd = D.design_scene(SCENE, {"hood.height": 5e-3, "hood.inner_side": 14e-3})
    hd = sd.receiver.hood
    assert (hd.height_mm, hd.inner_side_mm) == pytest.approx((5.0, 14.0))
    assert sd.receiver.aperture.plate_side_mm >= 14.0 + 2 * hd.wall_mm
    # a hood narrower than the hole is infeasible (reported as such by run_design)
    from qadasim.config import SceneError

    with pytest.raises(SceneError, match="hood.inner_side_mm"):
        D.design_scene(SCENE, {"hood.height": 5e-3, "hood.inner_side": 2e-3})
    # height 0: no hood, whatever its inner side (the design equals the bare one's optics)
    bare, zero = D.optics_metrics(SCENE.receiver), D.optics_metrics(D.design_scene(SCENE, {"hood.height": 0.0}).receiver)
    assert zero == bare


def test_hood_optics_follow_the_closed_forms():
    """A wide hood leaves the straddle FoV alone while its onset h·t = (s − l)/2 lies beyond it, and
    puts the FoV's edge at its cutoff tan θ = (s + l)/(2h) when its last sliver, at h_ap·t + l/2
    from the centre, still lands on the disc."""
    l = 2.75e-3
    for h, s in ((4e-3, 4.5e-3), (8e-3, 12e-3)):
        assert 2.55e-3 * (s + l) / (2 * h) + l / 2 < R_
        m = D.optics_metrics(D.design_scene(SCENE, {"hood.height": h, "hood.inner_side": s}).receiver)
        assert m.fov_any_deg == pytest.approx(math.degrees(math.atan((s + l) / (2 * h))), rel=1e-9)
    m0 = D.optics_metrics(SCENE.receiver)
    m = D.optics_metrics(D.design_scene(SCENE, {"hood.height": 2e-3, "hood.inner_side": 8e-3}).receiver)
    assert (8e-3 - l) / (2 * 2e-3) > math.tan(math.radians(m0.fov_straddle_deg))
    assert m.fov_straddle_deg == pytest.approx(m0.fov_straddle_deg, rel=1e-12)


@pytest.mark.slow
def test_multipath_panels_use_probes_built_once(probe_dir, monkeypatch, tmp_path):
    """A hood sweep in the paper's room: the probes are built once for all designs (and the
    reference), read from the cache on a second run; a hood that keeps the coverage cuts the
    reflected light, raises κ and lowers the bias; the room-aware estimator removes the bias."""
    import qadasim.engines.raytrace.probes as rp
    from qadasim.config import HybridOptions

    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        pytest.skip(f"ray tracer unavailable: {e}")
    calls = []
    real = rp.build_probes
    monkeypatch.setattr(rp, "build_probes", lambda *a, **k: calls.append(1) or real(*a, **k))
    opts = D.DesignOptions(vary=[D.parse_vary("hood.height=0..3mm")], steps=2, quick=True, realizations=0,
                           tolerance_study=False, probes=HybridOptions(**TINY))
    wide = ROOM.replace("receiver.hood.inner_side_mm", 8.0)       # onset 35°: every LED's light kept
    res = D.run_design(wide, opts)
    assert len(calls) == 1                                         # 2 designs + the reference, one build
    assert res.room.scene == "aparicio2021-room" and res.room.degree == 8
    bare, hood = (d.metrics for d in res.designs)
    assert bare.coverage == hood.coverage == 1.0
    br, hr = bare.fitted.room, hood.fitted.room
    assert 0 < hr.mp_ratio_median < br.mp_ratio_median
    assert 0 < br.mp_kappa < hr.mp_kappa < 1
    assert hr.mp_bias_mm < br.mp_bias_mm
    assert br.mp_bias_mm > 1000                                    # reflected light ≈ 2.4× direct: metres
    for d in (bare, hood):
        r = d.fitted.room
        assert r.mp_bias_roomaware_mm < 1e-3 * r.mp_bias_mm
        # the direct-light bound by finite differences of the exact model ≈ the pinhole CRLB
        assert r.bound.mp_crlb_direct_mm == pytest.approx(d.fitted.crlb.crlb_median_mm, rel=0.05)
        assert 0 < r.bound.mp_crlb_roomaware_mm < np.inf and r.bound.mp_crlb_ratio > 0
    assert res.in_room.reference["mp_bias_mm"] == pytest.approx(br.mp_bias_mm, rel=1e-12)   # h = 0 is the scene's
    assert res.in_room.best_multipath.design == 1 and res.in_room.best_multipath.bias_reduction > 0
    # the design in the room is the room scene with the design's receiver: the public engine agrees
    from qadasim import render
    from qadasim.analysis.common import grid_poses

    poses, _, _ = grid_poses(wide, opts.effective().gammas_deg, quick=True)
    sd = D.design_scene(wide, {"hood.height": 3e-3})
    r = render(sd, poses, "hybrid", **TINY)
    f = r.multipath_tail_w.sum(-1) / r.direct_w.sum(-1)
    assert hr.mp_ratio_median == pytest.approx(float(np.median(f)), rel=1e-9)
    D.run_design(wide, opts)
    assert len(calls) == 1                                         # the cache serves the second run
    paths = {p.name for p in write_design(res, tmp_path)}
    assert "design_charts.png" in paths
    md = (tmp_path / "design.md").read_text()
    assert "bias in room [mm]" in md and "Least bias in the room" in md


def test_position_bound_without_a_room_is_the_pinhole_crlb():
    """The design's room-aware bound, with no room (direct light, the exact QADA model, central
    differences), against the closed-form pinhole CRLB of :mod:`qadasim.estimate.crlb` at the
    same ratio noise: eq. 3 is nearly linear for the thin plate, so they agree to a few %; and a
    bound scales with the noise."""
    from qadasim.config import HybridOptions
    from qadasim.estimate.crlb import image_sigma_from_ratio, pose_std_bound
    from qadasim.estimate.roomaware import RoomModel

    sc = load_scene("aparicio2021")
    poses = np.array([[x, y, 0.0, 0.0, 0.0, g] for x, y, g in
                      [(0, 0, 0), (0.3, -0.2, 0.5), (-0.5, 0.4, 2.0), (0.6, 0.6, 4.0)]])
    sigma = np.full((len(poses), len(sc.leds), 2), 1e-3)
    b = D.position_bound(RoomModel(sc, HybridOptions(), None), poses, sigma)
    cal = sc.calibration
    ref = pose_std_bound(sc.led_positions, poses, cal.height,
                         image_sigma_from_ratio(np.full((len(poses), len(sc.leds)), 1e-3), cal.side,
                                                cal.focal_scale))["position"]
    np.testing.assert_allclose(b, ref, rtol=0.03)          # measured: −1.5 % at every pose (eq. 3's scale)
    np.testing.assert_allclose(D.position_bound(RoomModel(sc, HybridOptions(), None), poses, 2 * sigma), 2 * b,
                               rtol=1e-9)


@pytest.mark.slow
def test_room_option_none_and_mismatched_leds(tmp_path):
    opts = D.DesignOptions(vary=[D.parse_vary("hood.height=0..3mm")], steps=2, quick=True, realizations=0,
                           tolerance_study=False, room="none")
    res = D.run_design(ROOM, opts)
    assert res.room is None and res.designs[0].metrics.fitted.room is None
    assert "mp_bias_mm" not in res.to_json()["designs"][0]
    assert D.run_design(SCENE, opts.model_copy(update={"room": None})).room is None   # free space
    text = (REPO_ROOT / "scenes" / "aparicio2021-room.toml").read_text().replace("[0.6, 0.6, 3.4]", "[0.5, 0.6, 3.4]", 1)
    f = tmp_path / "moved.toml"
    f.write_text(text)
    from qadasim.errors import OptionsError

    with pytest.raises(OptionsError, match=r"^room: LED L1 is at \[0.5, 0.6, 3.4\] m in the assumed room"):
        D.run_design(ROOM, opts.model_copy(update={"room": str(f)}))
    with pytest.raises(OptionsError, match="^room: scene 'aparicio2021' has no room"):
        D.run_design(ROOM, opts.model_copy(update={"room": "aparicio2021"}))


@pytest.mark.parametrize("argv,name", [
    (["--vary", "hood.height=0..3mm", "--probe-step-m", "0.5"], "--probe-step-m"),
    (["--vary", "hood.height=0..3mm", "--room", "nope-room"], "--room nope-room"),
    (["--vary", "hood.height=0..3mm", "--room", "aparicio2021"], "--room aparicio2021: the scene has no room"),
])
def test_cli_room_arguments(tmp_path, capsys, argv, name):
    assert main(["design", "aparicio2021", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert name in err and err.count("\n") == 1


@pytest.mark.slow
def test_cli_design_in_a_room_hands_the_probe_flags_to_the_probes(tmp_path, probe_dir, capsys):
    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        pytest.skip(f"ray tracer unavailable: {e}")
    out = tmp_path / "o"
    argv = ["design", "aparicio2021-room", "--vary", "hood.height=0..3mm", "--vary", "hood.inner_side=7..9mm",
            "--steps", "2", "--quick", "--realizations", "0", "--no-tolerance", "--probe-step-m", "0.5",
            "--directions", "32", "--degree", "8", "--replicas", "2", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads((out / "design.json").read_text())
    assert (s["room"]["degree"], s["room"]["probe_step_m"], s["room"]["replicas"]) == (8, 0.5, 2)
    assert len(list(probe_dir.glob("*.npz"))) == 1
    assert all(d.get("mp_kappa") is not None for d in s["designs"])
    header = (out / "design.csv").read_text().splitlines()[0]
    assert "mp_bias_mm" in header and "mp_kappa" in header


# --------------------------------------------------------------------------- choice of the best, variants, resume
def _small(**kw):
    return D.DesignOptions(**({"steps": 2, "quick": True, "realizations": 0, "tolerance_study": False} | kw))


def test_a_hood_of_height_zero_is_one_design_however_wide():
    res = D.run_design(SCENE, _small(vary=[D.parse_vary("hood.height=0..4mm"), D.parse_vary("hood.inner_side=6..9mm")]))
    by = {d.index: d for d in res.designs}
    # (0, 1): no hood at another inner side — the same receiver as (0, 0), not evaluated again
    assert by[(0, 0)].duplicate_of is None and by[(0, 1)].duplicate_of == res.designs.index(by[(0, 0)])
    assert by[(0, 1)].metrics is by[(0, 0)].metrics
    assert by[(1, 0)].duplicate_of is None and by[(1, 1)].duplicate_of is None       # real hoods differ
    assert res.best.excluded.get("duplicate") == 1
    assert res.best.design != res.designs.index(by[(0, 1)])


def test_the_best_design_meets_the_constraints_and_its_edge_is_named():
    # at the diagonal straddle limit a thin square hole's spot covers [0, l]², its far corner √2·l
    # from the centre: past the disc's radius R (margin < 0) for l = 3 and 4 mm, not for 2 mm
    res = D.run_design(SCENE, _small(vary=[D.parse_vary("aperture.side=2..4mm")], steps=3))
    clipped = [d for d in res.designs if math.sqrt(2) * d.values["aperture.side_mm"] * 1e-3 > R_]
    assert len(clipped) == 2 and all(d.metric("disc_margin_um") < 0 for d in clipped)
    assert res.best.excluded == {D.CONSTRAINTS[0][0]: 2}
    b = res.designs[res.best.design]
    assert b.values["aperture.side_mm"] == 2.0               # the one design left, at the low end
    assert res.best.on_edge == {"aperture.side_mm": "low"}
    assert any("low end of the aperture.side sweep" in c for c in design_conclusions(res))


@pytest.mark.slow
def test_square_round_and_hooded_receivers_in_one_run(tmp_path):
    opts = _small(vary=[D.parse_vary("aperture.side=2.5..3mm")], compare=("square", "round", "hooded"))
    res = D.run_design(SCENE, opts)
    assert res.grids["coverage"].dims == ("variant", "aperture.side")
    assert [d.variant for d in res.designs] == ["square"] * 2 + ["round"] * 2 + ["hooded"] * 2
    rd = [d for d in res.designs if d.variant == "round"]
    assert all(d.inverse == "exact" for d in rd)              # auto: a round hole is read with the exact inverse
    assert all(d.inverse == "eq3" for d in res.designs if d.variant != "round")
    # the round hole's lit area at 0°: π d²/4 less the two gap strips, d the swept side
    for d in rd:
        dm = d.values["aperture.side_mm"] * 1e-3
        assert d.metric("area_mm2") == pytest.approx((math.pi * dm * dm / 4 - 2 * G_ * dm + G_**2) * 1e6, rel=1e-3)
    # the hood starts cutting at the straddle limit: the same straddle FoV as the bare square
    sq = [d for d in res.designs if d.variant == "square"]
    hd = [d for d in res.designs if d.variant == "hooded"]
    for a, b in zip(sq, hd):
        assert b.metric("fov_straddle_deg") == pytest.approx(a.metric("fov_straddle_deg"), abs=0.6)
        assert b.metric("fov_any_deg") < a.metric("fov_any_deg") - 5        # beyond it, the hood cuts
    names = {p.name for p in write_design(res, tmp_path)}
    assert "design_charts.png" in names
    with pytest.raises(ValidationError, match="one varied key"):
        _small(vary=[D.parse_vary("hood.height=0..4mm")], compare=("square", "round"))


def test_the_hooded_variant_starts_cutting_at_the_straddle_limit():
    h, l, hap = 5.0, SCENE.receiver.aperture.side_mm, SCENE.receiver.aperture.height_mm
    hooded = D.variant_scene(SCENE, "hooded")
    assert hooded.receiver.hood.inner_side_mm == pytest.approx(l * (1 + h / hap))


def test_killed_design_resumes_without_redoing_finished_designs(tmp_path, monkeypatch):
    import qadasim.analysis.design.run as run_mod

    opts = _small(vary=[D.parse_vary("aperture.side=2.5..3mm")], steps=3)
    full = D.run_design(SCENE, opts)
    ck = D.Checkpoint.open(tmp_path / "ck", SCENE, opts.effective(), resume=False)
    calls = []
    real = run_mod.evaluate_design

    def dies_on_the_third(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(run_mod, "evaluate_design", dies_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        D.run_design(SCENE, opts, checkpoint=ck)
    assert ck.done() == 2
    monkeypatch.setattr(run_mod, "evaluate_design", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    with pytest.raises(Exception, match="--resume"):
        D.Checkpoint.open(tmp_path / "ck", SCENE, opts.effective(), resume=False)
    with pytest.raises(Exception, match="options differ"):
        D.Checkpoint.open(tmp_path / "ck", SCENE, opts.model_copy(update={"seed": 1}).effective(), resume=True)
    again = D.run_design(SCENE, opts, checkpoint=D.Checkpoint.open(tmp_path / "ck", SCENE, opts.effective(), True))
    assert len(calls) == 4                                     # only the third design evaluated again
    assert [d.metric("crlb_median_mm") for d in again.designs] == [d.metric("crlb_median_mm")
                                                                      for d in full.designs]


def test_write_scene_is_the_best_design_ready_to_use(tmp_path, capsys):
    from qadasim.pipeline import locate

    out = tmp_path / "o"
    f = tmp_path / "best.toml"
    argv = ["design", "aparicio2021", "--vary", "aperture.side=2.5..3mm", "--steps", "2", "--quick",
            "--realizations", "0", "--no-tolerance", "--out", str(out), "--write-scene", str(f)]
    assert main(argv) == 0
    assert not (out / ".design").exists()                     # finished: the checkpoint is gone
    s = json.loads((out / "design.json").read_text())
    best = load_scene(f)
    b = s["designs"][s["best"]["design"]]
    assert best.receiver.aperture.side_mm == pytest.approx(b["values"]["aperture.side_mm"])
    assert best.calibration.fitted and best.calibration.derived == ()
    # λ = (l − g)/l for a thin plate (the dead gap), fitted, not the nominal 1
    l = best.receiver.aperture.side
    assert best.calibration.focal_scale == pytest.approx((l - G_) / l, rel=1e-6)
    # noise-free, the written scene puts a receiver where it is (eq. 3 of a square hole is exact
    # for a thin plate once λ absorbs the gap)
    truth = np.array([[0.4, -0.3, 0.0, 0.0, 0.0, 0.3]])
    est = locate(best, truth, algorithm="lm")
    assert np.max(np.abs(est.poses[..., :3] - truth[:, :3])) < 1e-6


@pytest.mark.slow
def test_a_design_killed_with_sigkill_resumes_to_the_same_result(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = ["design", "aparicio2021", "--vary", "aperture.side=2.2..3mm", "--steps", "6", "--quick",
            "--realizations", "0", "--no-tolerance", "--quiet"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")]))
    killed = tmp_path / "k"
    p = subprocess.Popen([sys.executable, "-m", "qadasim", *argv, "--out", str(killed)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while len(list((killed / ".design").glob("design-*.pkl"))) < 2 and p.poll() is None and time.time() - t0 < 120:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    done = len(list((killed / ".design").glob("design-*.pkl")))
    assert 2 <= done < 6 and not (killed / "design.json").exists()
    assert main([*argv, "--out", str(killed)]) == 2                 # a folder with a run in it: not without --resume
    assert main([*argv, "--out", str(killed), "--resume"]) == 0
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    a, b = (json.loads((d / "design.json").read_text())["designs"] for d in (killed, tmp_path / "whole"))
    assert a == b                                                    # bitwise the same designs
    assert not (killed / ".design").exists()
