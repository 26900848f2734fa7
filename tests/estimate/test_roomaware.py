"""Room-aware estimation: the fit on an assumed room's forward model.

Truths: noise-free data from the same model are recovered exactly (a fit of a consistent model);
the free-space fit recovers analytic data exactly; the LEDs' power cancels (a brighter assumed
room gives the same estimates); a model with other LEDs is refused; and the divergence of the
naive correct-and-re-solve iteration that the fit replaces (documented in the module) is real.
"""
import numpy as np
import pytest

import qadasim as q
from qadasim.errors import InputError, StudyError
from qadasim.estimate.roomaware import correct, predict, room_model
from qadasim.pipeline import image_points, locate, solve

TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


@pytest.fixture()
def probe_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    return tmp_path / "probes"


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-0.8, 0.8, (n, 2)), np.zeros(n), rng.normal(0, 0.05, (n, 2)), rng.uniform(-3, 3, n)]


def test_free_space_fit_recovers_analytic_poses_exactly():
    poses = _poses(20)
    e = locate("aparicio2021", poses, room_model="aparicio2021")
    assert e.ok.all()
    assert np.nanmax(e.errors["position"]) < 1e-6 and np.nanmax(e.errors["rotation"]) < 1e-6


def test_room_fit_recovers_poses_of_its_own_model(backend, probe_dir):
    sc = q.load_scene("aparicio2021-room")
    poses = _poses(30, 1)
    m = room_model(sc, "aparicio2021-room", poses, options=TINY)
    resp = q.render(sc, poses, "hybrid", **TINY)
    plain = locate(sc, poses, response=resp, algorithm="lm")
    e = locate(sc, poses, response=resp, room_model=m)
    assert np.nanmedian(plain.errors["position"]) > 1.0                      # reflected light: metres
    err = e.errors["position"][:, 0]
    assert e.ok.mean() >= 0.95 and np.mean(err < 1e-4) >= 0.9, np.sort(err)[-5:]
    assert e.room_aware.room == "aparicio2021-room"


def test_the_leds_power_cancels(backend, probe_dir):
    sc = q.load_scene("aparicio2021-room")
    d = sc.model_dump(mode="json")
    for led in d["leds"]:
        led["power_w"] *= 1.1
    brighter = q.config.parse_scene(d)
    poses = _poses(6, 2)
    resp = q.render(sc, poses, "hybrid", **TINY)
    a = locate(sc, poses, response=resp, room_model=room_model(sc, sc, poses, options=TINY))
    b = locate(sc, poses, response=resp, room_model=room_model(sc, brighter, poses, options=TINY))
    # the same estimates, to the fit's convergence (relative cost change 1e-6) and float32 probes
    assert np.allclose(a.poses, b.poses, atol=1e-5, equal_nan=True)


def test_an_assumed_room_with_other_leds_is_refused():
    d = q.load_scene("aparicio2021-room").model_dump(mode="json")
    d["leds"][1]["position_m"][0] += 0.1
    moved = q.config.parse_scene(d)
    with pytest.raises(InputError, match="^room_model: LED L2 is at"):
        room_model(q.load_scene("aparicio2021-room"), moved)
    d["leds"] = d["leds"][:3]
    with pytest.raises(InputError, match="^room_model: the assumed room's LEDs"):
        room_model(q.load_scene("aparicio2021-room"), q.config.parse_scene(d))
    from qadasim.study.spec import parse_study

    data = {"name": "s", "scene": "aparicio2021-room", "poses": {"points_m": [[0, 0, 0]]}, "algorithms": ["lm"],
            "room_model": "nope.toml"}
    with pytest.raises(StudyError, match="room_model"):
        parse_study(data)


def test_the_naive_correction_iteration_diverges(backend, probe_dir):
    """The documented reason for the fit: correct the ratios at the current pose and re-solve
    with PnP, from a start 5 cm off, drifts away instead of converging."""
    sc = q.load_scene("aparicio2021-room")
    poses = _poses(8, 3)
    m = room_model(sc, sc, poses, options=TINY)
    px, py = q.render(sc, poses, "hybrid", **TINY).ratios()
    f, rx, ry = predict(m, poses)
    cx, cy = correct(px, py, f, rx, ry)
    dx, dy = q.render(sc, poses).ratios()
    assert np.allclose(cx, dx, atol=1e-9) and np.allclose(cy, dy, atol=1e-9)  # exact at the truth
    cur = poses.copy()
    cur[:, :2] += 0.05
    for _ in range(4):
        f, rx, ry = predict(m, cur)
        cx, cy = correct(px, py, f, rx, ry)
        xr, ok = image_points(sc, cx, cy)
        est = solve(sc, xr, ok, "lm").poses[:, 0]
        cur = np.where(np.isfinite(est), est, cur)
    assert np.median(np.linalg.norm(cur[:, :2] - poses[:, :2], axis=1)) > 0.1
