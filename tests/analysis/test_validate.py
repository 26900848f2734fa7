"""qadasim validate: exact QADA laws against closed forms written out here (not taken from the code
under test), one-factor-at-a-time pose shifts with derived signs, report writing, failure
reporting of the ray-traced parts and the CLI's argument checks."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qadasim.analysis import validate as V
from qadasim.analysis.common import Unavailable, grid_poses, ratio_stderr, sweep_poses
from qadasim.cli import main
from qadasim.config import RaytraceOptions, load_scene
from qadasim.errors import BackendError
from qadasim.geometry import camera_directions
from qadasim.report.validate import write_validation
from qadasim.sensor import laws as sensor_laws
from qadasim.sensor.qada import ratios_from_direction

SCENE = load_scene("aparicio2021")
# the scene's receiver (scenes/aparicio2021.toml), in m
L_, H_, G_, R_ = 2.75e-3, 2.55e-3, 42e-6, 3.9e-3
D_ = 3.4                                            # LED plane above the receiver [m]


def rcv(upd):
    return SCENE.replace(upd | {"room": None}).receiver


def thin():
    return rcv(V.law_receiver())


def gap_free():
    return rcv({"receiver.diode.gap_um": 0.0})


# --------------------------------------------------------------------------- exact laws
def test_scene_geometry_is_what_the_closed_forms_assume():
    a, d = thin().aperture, thin().diode
    assert (a.side, a.height, d.gap, d.radius) == pytest.approx((L_, H_, G_, R_), rel=1e-12)


def test_linear_law_slope_is_2h_over_l_minus_g():
    laws = V.measure_laws(thin())
    assert laws.slope_abs.measured == pytest.approx(2 * H_ / (L_ - G_), rel=1e-9)
    assert abs(laws.slope_intercept) < 1e-12
    assert laws.gap_law_max_residual < 1e-12
    # gap-free diode: eq. 3 exact, slope 2h/l
    assert V.measure_laws(gap_free()).slope_abs.measured == pytest.approx(2 * H_ / L_, rel=1e-9)


def test_eq3_magnification_from_the_gap():
    assert V.measure_laws(thin()).image_scale_eq3.measured == pytest.approx(L_ / (L_ - G_), rel=1e-9)


def test_saturation_at_half_side():
    assert sensor_laws.straddle_limit(thin()) == pytest.approx((L_ - G_) / (2 * H_), rel=1e-12)
    # gap-free: |x_r| = h·tanθ = l/2
    assert sensor_laws.straddle_limit(gap_free()) * H_ == pytest.approx(L_ / 2, rel=1e-12)
    # p saturates at exactly ±1 beyond it
    t = 1.01 * (L_ - G_) / (2 * H_)
    p = ratios_from_direction(thin(), np.array([[t, 0.0], [-t, 0.0]]))
    assert p[:, 0] == pytest.approx([-1.0, 1.0], abs=1e-15)


def test_fov_first_light_and_disc_edge_closed_forms():
    # the area primitive's arcsin near the disc edge limits these to ~1e-6 relative (≈ 20 nm)
    assert sensor_laws.last_light(gap_free()) == pytest.approx((L_ / 2 + R_) / H_, rel=1e-5)
    assert sensor_laws.last_light(thin()) == pytest.approx((math.sqrt(R_**2 - G_**2 / 4) + L_ / 2) / H_, rel=1e-5)
    assert sensor_laws.disc_edge_onset(thin()) == pytest.approx((math.sqrt(R_**2 - L_**2 / 4) - L_ / 2) / H_, rel=1e-5)


def test_thick_plate_law_and_straddle_limit():
    T = 0.3e-3
    r = rcv({"receiver.aperture.thickness_mm": 0.3, "receiver.window": None})
    t = np.linspace(-0.5, 0.5, 11) * (L_ - G_) / (2 * H_ + T)
    p = ratios_from_direction(r, np.c_[t, np.zeros_like(t)])[:, 0]
    assert p == pytest.approx(-2 * H_ * t / (L_ - G_ - T * np.abs(t)), abs=1e-13)
    assert sensor_laws.straddle_limit(r) == pytest.approx((L_ - G_) / (2 * H_ + T), rel=1e-12)


def test_point_source_law_tends_to_parallel_law():
    t = np.array([0.1, 0.3])
    far = sensor_laws.point_source_law(thin(), t, 1e9)
    assert far == pytest.approx(-2 * H_ * t / (L_ - G_), rel=1e-9)
    near = sensor_laws.point_source_law(thin(), t, D_)
    k = 1 + H_ * np.sqrt(1 + t * t) / D_
    assert near == pytest.approx(-2 * H_ * t / (k * L_ - G_), rel=1e-12)


def test_ratio_stderr_closed_form():
    power = np.full((1, 1, 4), 0.25)
    se = np.full((1, 1, 4), 1e-3)
    sx, sy = ratio_stderr(power, se)
    # p = 0, ΣQ = 1: ∂p/∂Q_j = ±1, so σ_p = √4 · σ_Q
    assert sx[0, 0] == pytest.approx(2e-3) and sy[0, 0] == pytest.approx(2e-3)


def test_sweep_poses_put_the_led_at_the_requested_direction():
    t = np.array([0.0, 0.2, 0.7])
    for az in (0.0, 45.0, 130.0):
        v, _ = camera_directions(np.array([[0.0, 0.0, 3.4]]), sweep_poses(t, az))
        uv = v[:, 0, :2] / v[:, 0, 2:3]
        a = math.radians(az)
        assert uv == pytest.approx(np.c_[t * math.cos(a), t * math.sin(a)], abs=1e-12)


# --------------------------------------------------------------------------- one factor at a time
@pytest.fixture(scope="module")
def effects():
    opts = V.ValidateOptions(quick=True, gammas_deg=(0.0, 120.0))
    poses, _, _ = grid_poses(SCENE, opts.gammas_deg, quick=True)
    return V.pose_effects(SCENE, poses, opts)


def test_ideal_variant_gives_zero_pose_shift(effects):
    lin = effects.linear
    for name in ("ideal", "LED pattern", "disc edge"):   # the scene's disc never clips a straddling spot
        sh = effects.shifts.sel(variant=name).values[lin]
        assert np.all(np.isfinite(sh)), name
        # 1e-7: at symmetric poses (e.g. (−1, 0, 0) m, γ = 120°) the pose is ill-conditioned and
        # exact points give it only to ~3e-8 m
        assert np.max(np.abs(sh[:, :3])) < 1e-7 and np.max(np.abs(sh[:, 3:])) < 1e-7, name
    assert effects.reference_calibration.focal_scale == pytest.approx(1.0, abs=1e-12)


def test_gap_makes_the_receiver_seem_higher(effects):
    # eq. 3 magnifies the image by k = l/(l − g): at the centre pose the LEDs look closer, D → D/k
    dz = effects.variants["gap"].centre.z_mm * 1e-3
    assert dz > 0
    assert dz == pytest.approx(D_ * G_ / L_, rel=1e-6)
    # an eq.-3 calibration of the gapped receiver absorbs it completely (λ = (l − g)/l)
    v = effects.variants["gap"]
    assert v.calibration.focal_scale == pytest.approx((L_ - G_) / L_, rel=1e-9)
    assert v.shift_calibrated.position_mm.max_abs < 1e-4     # 0.1 µm (see above)


def test_thickness_and_window_centre_shifts(effects):
    tx = 0.6 / D_                                       # |x_cam / z_cam| of every LED at the centre
    T = 0.3e-3
    dz_t = effects.variants["thickness"].centre.z_mm * 1e-3
    assert dz_t == pytest.approx(D_ * T * tx / L_, rel=1e-6)      # magnified: k = l/(l − T·t_x)
    # window t_w = 0.5 mm, n = 1.5: lateral shift (h − t_w) tanθ + t_w sinθ / √(n² − sin²θ)
    tw, n = 0.5e-3, 1.5
    tan_th = math.hypot(0.6, 0.6) / D_
    sin_th = tan_th / math.sqrt(1 + tan_th**2)
    k = ((H_ - tw) * tan_th + tw * sin_th / math.sqrt(n * n - sin_th**2)) / (H_ * tan_th)
    dz_w = effects.variants["window"].centre.z_mm * 1e-3
    assert dz_w < 0
    assert dz_w == pytest.approx(D_ * (1 - 1 / k), rel=1e-6)


# --------------------------------------------------------------------------- driver, report, CLI
@pytest.mark.slow
def test_run_validation_analytic_writes_report(tmp_path):
    res = V.run_validation(SCENE, V.ValidateOptions(quick=True, raytrace=False, gammas_deg=(0.0,)))
    assert res.raytrace.grid == Unavailable("ray tracing disabled (--no-raytrace)")
    # the maps over the pose grid: (gamma, y, x) with the grid's axes in m
    m = res.methods["b"].image_error
    assert m.dims == ("gamma", "y", "x") and m.attrs["units"] == "m"
    assert m.sizes["x"] * m.sizes["y"] == len(res.poses) and np.all(np.isfinite(m))
    paths = write_validation(res, tmp_path)
    names = {p.name for p in paths}
    assert {"summary.json", "summary.md", "incidence.png", "effects.png", "image_error_maps.png"} <= names
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s["methods"]) == {"a", "b", "c"}
    assert s["methods"]["c"]["image_error_um"]["max"] < 1e-6          # exact inverse: exact
    assert s["methods"]["b"]["image_error_um"]["median"] > 1          # eq. 3 with the gap: ~20 µm
    assert s["raytrace"]["grid"]["available"] is False
    assert "Exact laws" in (tmp_path / "summary.md").read_text()


@pytest.mark.slow
def test_raytrace_failure_is_reported_not_raised(monkeypatch, tmp_path):
    from qadasim.analysis.validate import raytraced

    def boom(*a, **k):
        raise BackendError("tracer unfinished")

    monkeypatch.setattr(raytraced, "render", boom)
    room = load_scene("aparicio2021-room")
    res = V.run_validation(room, V.ValidateOptions(quick=True, gammas_deg=(0.0,)))
    rt = res.raytrace
    for part in (rt.sweeps, rt.grid, rt.multipath):
        assert isinstance(part, Unavailable) and "tracer unfinished" in part.reason
    assert res.to_json()["raytrace"]["grid"] == {"available": False, "reason": rt.grid.reason}
    assert "b" in res.methods and "d" not in res.methods
    write_validation(res, tmp_path)
    assert "unavailable" in (tmp_path / "summary.md").read_text()


@pytest.mark.parametrize("argv, name", [
    (["--samples", "0"], "--samples"), (["--bounces", "-1"], "--bounces"),
    (["--paths", "0"], "--paths"), (["--gamma-deg", "nan"], "--gamma-deg")])
def test_cli_rejects_bad_arguments(tmp_path, capsys, argv, name):
    assert main(["validate", "aparicio2021", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert name in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()                  # rejected before any work


def test_cli_rejects_unknown_algorithm(tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["validate", "aparicio2021", "--out", str(tmp_path / "o"), "--algorithm", "nope"])
    assert e.value.code == 2


# --------------------------------------------------------------------------- ray tracer (when it runs)
def test_raytraced_sweep_matches_the_laws():
    try:
        from qadasim.engines.raytrace.backend import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        pytest.skip(f"ray tracer unavailable: {e}")
    opts = V.ValidateOptions(engine=RaytraceOptions(samples=4096, paths=64))
    out = V.raytrace_sweeps(SCENE, opts, 0.5 * (L_ - G_) / H_, 6)
    for name in ("law", "law, parallel rays"):
        sl = out.variants[name].slope
        assert abs(sl.z) < 4, (name, sl)
    assert out.variants["law, parallel rays"].z_rms < 3
