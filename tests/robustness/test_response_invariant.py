"""Results that break conservation are never ``ok`` (issue 23): every engine's response passes one
invariant (:mod:`qadasim.engines.invariant`) before a (pose, LED) keeps the status ``ok`` — finite,
non-negative powers, no more power than the LED can put on the receiver, ratios in [−1, 1] — and
a room material of reflectance 1 (a room whose reflections never converge) is refused at load."""
import numpy as np
import pytest

import qadasim as q
from qadasim.channel import STATUS, STATUS_CODE, ChannelResponse
from qadasim.config import load_scene, parse_scene
from qadasim.engines.invariant import check_response, largest_reflectance, power_bound

from robustkit import assert_one_line_error, bundled_scene, to_toml

POSE = [0.3, 0.2, 0.0, 0.0, 0.0, 0.0]


def _response(scene, power, stderr=None, status=0):
    power = np.asarray(power, float).reshape(1, 1, 4) * np.ones((1, len(scene.leds), 1))
    return ChannelResponse(poses=np.array([POSE]), led_ids=scene.led_ids, power_w=power, current_a=0.6 * power,
                           status=np.full((1, len(scene.leds)), status, np.int8), direct_w=power.copy(),
                           stderr_w=None if stderr is None else np.asarray(stderr, float) * np.ones_like(power))


def _status(scene, power, **kw):
    return STATUS[int(check_response(scene, _response(scene, power, **kw)).status[0, 0])]


@pytest.fixture(scope="module")
def room():
    return load_scene("aparicio2021-room")


def test_the_new_statuses_keep_the_old_codes():
    assert [STATUS[k] for k in range(6)] == ["ok", "behind", "not_emitted", "outside_fov", "occluded", "outside_room"]
    assert {"nonfinite_power", "negative_power", "nonconservative", "ratio_out_of_range"} <= set(STATUS_CODE)


@pytest.mark.parametrize("power, want", [
    ([1e-8, 2e-8, 3e-8, 4e-8], "ok"),                     # a plausible channel passes unchanged
    ([np.nan, np.nan, np.nan, np.nan], "nonfinite_power"),  # the hybrid engine's NaN at tiny probe settings
    ([np.inf, 1e-8, 1e-8, 1e-8], "nonfinite_power"),
    ([-np.inf, 1e-8, 1e-8, 1e-8], "nonfinite_power"),
    ([1e-8, -1e-8, 1e-8, 1e-8], "negative_power"),
    ([40.0, 30.0, 30.0, 34.0], "nonconservative"),         # 134 W from a 1 W LED
    ([np.nan, -1.0, 50.0, 50.0], "nonfinite_power"),        # the first failed check names the status
])
def test_hand_made_responses(room, power, want):
    assert _status(room, power) == want


def test_a_negative_within_its_noise_is_not_negative_but_its_ratio_beyond_one_is_flagged(room):
    # Q3 is 1 % below zero, within 5 standard errors: not 'negative_power'; but p_x = 1.02
    assert _status(room, [1e-8, 0.0, -1e-10, 0.0], stderr=[0, 0, 1e-10, 0]) == "ratio_out_of_range"
    # a tiny negative (rounding) with a ratio of at most 1 + 1e-6 passes
    assert _status(room, [1e-8, 0.0, -1e-22, 0.0]) == "ok"


def test_an_earlier_status_is_kept_where_nothing_is_violated_and_replaced_where_it_is(room):
    behind = STATUS_CODE["behind"]
    r = check_response(room, _response(room, [0.0, 0.0, 0.0, 0.0], status=behind))
    assert np.all(r.status == behind)
    r = check_response(room, _response(room, [np.nan] * 4, status=behind))
    assert np.all(r.status == STATUS_CODE["nonfinite_power"])


def test_valid_response_is_returned_untouched(room):
    resp = _response(room, [1e-8, 2e-8, 3e-8, 4e-8])
    before = resp.status
    assert check_response(room, resp).status is before      # not even copied


def test_the_bound_of_a_free_space_scene_is_the_direct_bound():
    s = load_scene("aparicio2021")
    assert largest_reflectance(s) == 0.0
    b = power_bound(s, np.array([POSE]))
    assert np.all(b > 0) and np.all(b <= np.array([l.power_w for l in s.leds]))
    assert largest_reflectance(load_scene("aparicio2021-room")) == pytest.approx(0.8)


def _grid(scene, n=7):
    lo, hi = scene.room.bounds() if scene.room is not None else (np.array([-1.0, -1.0, 0]), np.array([1.0, 1.0, 3]))
    xs = np.linspace(lo[0] + 0.05, hi[0] - 0.05, n)
    ys = np.linspace(lo[1] + 0.05, hi[1] - 0.05, n)
    zs = [0.0, 1.0, 2.5]
    tilts = [(0, 0, 0), (0.4, -0.3, 1.0), (np.pi / 2 - 0.05, 0, 0)]
    return np.array([[x, y, z, *t] for x in xs for y in ys for z in zs for t in tilts])


@pytest.mark.parametrize("name", ["aparicio2021", "aparicio2021-room", "aparicio2021-experiment",
                                  "aparicio2021-experiment-room", "office", "photodiode-room"])
def test_the_bound_never_flags_analytic_renders_of_the_bundled_scenes(name):
    # truth: the analytic model is conservative; no valid pose may be flagged by the invariant
    scene = load_scene(name)
    poses = _grid(scene)
    r = q.render(scene, poses, engine="analytic")
    bad = r.status >= STATUS_CODE["nonfinite_power"]
    assert not bad.any(), (name, poses[np.argwhere(bad)[0][0]], STATUS[int(r.status[bad][0])])
    # and the bound is not tight: the brightest render stays far under it
    ok = r.ok
    if ok.any():
        ratio = r.power_w.sum(-1)[ok] / power_bound(scene, r.poses)[ok]
        assert ratio.max() < 0.5


def test_a_pattern_narrower_than_the_aperture_is_flagged_not_ok(tmp_path, cli):
    # a 2-row pattern 0…0.001°: the analytic model's I·A/d² puts ~250 W on each quadrant from 1 W
    f = tmp_path / "narrow.csv"
    f.write_text("angle_deg,relative\n0,1\n1e-3,0\n")
    d = bundled_scene()
    for led in d["leds"]:
        led["pattern"] = {"type": "table", "file": str(f)}
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    led = d["leds"][0]["position_m"]
    r = q.render(str(p), [[led[0], led[1], 0.0, 0, 0, 0]], engine="analytic")
    assert STATUS[int(r.status[0, 0])] == "nonconservative"
    assert not r.ok.any()
    code, out, _ = cli("render", str(p), "--pose", str(led[0]), str(led[1]), "0", "0", "0", "0", "--engine", "analytic")
    assert code == 0 and "L1 nonconservative" in out and " ok " not in out.split("L1", 1)[1].splitlines()[0]
    e = q.estimate(str(p), [[led[0], led[1], 0.0, 0, 0, 0]], realizations=2)
    assert all("L1 nonconservative" in str(x) for x in np.asarray(next(iter(e.estimates.values())).reason).ravel())


@pytest.mark.parametrize("surface", ["walls", "ceiling", "floor"])
def test_reflectance_one_is_refused_at_load(tmp_path, cli, surface):
    d = bundled_scene("aparicio2021-room")
    d["room"]["materials"][surface] = {"bsdf": "diffuse", "reflectance": 1.0}
    p = tmp_path / "white.toml"
    p.write_text(to_toml(d))
    assert_one_line_error(cli("render", str(p), "--pose", *map(str, POSE), "--engine", "analytic"), "render",
                          f"room.materials.{surface}.reflectance", "must be below 1", "never converge")
    with pytest.raises(q.SceneError, match="never converge"):
        parse_scene(d)


def test_reflectance_just_below_one_and_a_black_surface_still_load():
    d = bundled_scene("aparicio2021-room")
    d["room"]["materials"]["walls"] = {"bsdf": "diffuse", "reflectance": 0.99}
    d["room"]["materials"]["floor"] = {"bsdf": "black", "reflectance": 1.0}
    s = parse_scene(d)
    assert largest_reflectance(s) == pytest.approx(0.99)


def test_the_largest_reflectance_counts_coats_and_hoods():
    d = bundled_scene("aparicio2021-room")
    d["room"]["materials"]["floor"] = {"bsdf": "roughplastic", "reflectance": 0.2}
    assert largest_reflectance(parse_scene(d)) == 1.0          # its specular coat adds to ρ: no bound
    d = bundled_scene("aparicio2021")
    d["receiver"]["hood"] = {"height_mm": 2.0, "reflectance": 0.5}
    s = parse_scene(d)
    assert largest_reflectance(s) == 0.5
    assert np.all(np.isfinite(power_bound(s, np.array([POSE]))))


def test_hybrid_at_tiny_probe_settings_is_finite_or_flagged(tmp_path, monkeypatch):
    pytest.importorskip("mitsuba")
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path))
    poses = np.array([POSE, [0.0, 0.0, 0.0, 0, 0, 0], [-0.7, 0.6, 0.0, 0.2, -0.1, 0.5]])
    r = q.render("aparicio2021-room", poses, engine="hybrid", degree=4, directions=16, replicas=2, progress=False)
    finite = np.all(np.isfinite(r.power_w), axis=-1)
    assert np.all(finite | ~r.ok), "a non-finite power is called ok"
    assert np.all(r.power_w[r.ok] >= -5 * r.stderr_w[r.ok] - 1e-9 * np.abs(r.power_w[r.ok]).sum(-1, keepdims=True))
    assert np.all(r.power_w.sum(-1)[r.ok] <= power_bound(load_scene("aparicio2021-room"), poses)[r.ok])
