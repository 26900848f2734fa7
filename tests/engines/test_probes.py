"""Light probes and the hybrid engine.

Truths: the spherical-harmonic identities (projection by FFT against the plain quadrature sum,
rotation against re-projecting the rotated function, Parseval), the receiver's 4-fold symmetry
(a 90° yaw permutes the quadrants, found with the analytic engine), the cancellation of the LEDs'
power in the reflected light's share, and — slow — the full ray tracer with every order.
"""
import numpy as np
import pytest

import qadasim as q
from qadasim.config import HybridOptions
from qadasim.engines import render, sh
from qadasim.engines.probes import ProbeError, get_probes, load_probes, probe_identity

#: coarse probes: seconds to build, enough for identities, caching and errors
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


@pytest.fixture()
def probe_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    return tmp_path / "probes"


def _room(**materials):
    d = q.load_scene("aparicio2021-room").model_dump(mode="json")
    for k, v in materials.items():
        d["room"]["materials"][k]["reflectance"] = v
    return q.config.parse_scene(d)


# --------------------------------------------------------------------------- harmonics
def test_fft_projection_equals_the_quadrature_sum():
    n = 10
    v, w = sh.quadrature(24, 48)
    f = np.exp(2.0 * v @ np.array([0.3, -0.5, 0.8])) + (v[:, 2] > 0.2)      # smooth plus a step
    direct = sh.project(f, sh.real_sh(n, v), w)
    assert np.allclose(sh.project_grid(f.reshape(24, 48), n), direct, atol=1e-12 * np.abs(direct).max())


def test_rotation_equals_reprojecting_the_rotated_function():
    n = 8
    v, w = sh.quadrature(20, 40)
    a = np.array([0.2, 0.7, -0.4])
    f = lambda x: np.exp(x @ a) + (x @ a) ** 3                              # not band-limited: the test
    rng = np.random.default_rng(1)
    Rs = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(5)])
    Rs *= np.sign(np.linalg.det(Rs))[:, None, None]
    Y = sh.real_sh(n, v)
    c = sh.project(f(v), Y, w)
    got = sh.rotate(c[:, None], Rs, n)[:, :, 0]                              # (S, P)
    for p, R in enumerate(Rs):                                               # (T_R f)(ω) = f(Rᵀω)
        ref = sh.project(f(v @ R), Y, w)
        # band by band the rotation is exact, so it must match the projection of f∘Rᵀ up to the
        # energy above degree n (which the rotation cannot create): compare on low bands exactly
        assert np.allclose(got[:, p], ref, atol=2e-3 * np.abs(ref).max())
    # band energies are rotation invariant (exact)
    for l in range(n + 1):
        sl = slice(l * l, (l + 1) ** 2)
        assert np.allclose((got[sl] ** 2).sum(0), (c[sl] ** 2).sum(), rtol=1e-10)


def test_parseval_product_integral():
    n = 12
    v, w = sh.quadrature(30, 60)
    f = np.exp(v @ np.array([0.1, 0.2, 0.9]))
    g = 1 + v[:, 0] ** 2 * v[:, 2]                                           # degree 3: band-limited
    Y = sh.real_sh(n, v)
    assert sh.project(f, Y, w) @ sh.project(g, Y, w) == pytest.approx((w * f * g).sum(), rel=1e-12)


# --------------------------------------------------------------------------- identity, cache, errors
@pytest.mark.slow
def test_probes_are_built_once_and_rebuilt_when_the_room_changes(backend, probe_dir):
    sc = q.load_scene("aparicio2021-room")
    o = HybridOptions(**TINY)
    said = []
    ps = get_probes(sc, o, log=said.append)
    assert len(said) == 1 and "first use" in said[0]
    assert ps.coeffs.shape[:2] == (2, 1) and ps.coeffs.dtype == np.float32
    get_probes(sc, o, log=said.append)
    assert len(said) == 1                                                    # reused, no message
    get_probes(_room(floor=0.5), o, log=said.append)
    assert len(said) == 2 and "differ in the room" in said[1]
    get_probes(sc, o, log=said.append, poses=np.array([[0, 0, 0.5, 0, 0, 0]]))
    assert len(said) == 3 and "new height" in said[2]
    # a probes file named explicitly must match the scene, else the error names what differs
    f = next(probe_dir.glob("aparicio2021-room-*z+0.000000.npz"))
    with pytest.raises(ProbeError, match="^probes: .* does not match this scene and these options: it differs in the room"):
        get_probes(_room(walls=0.5), HybridOptions(**TINY, probes=str(f)))
    assert load_probes(f).key == probe_identity(sc, o)["key"]


def test_probe_errors_are_one_line_and_name_the_cause(backend, probe_dir, tmp_path):
    o = dict(TINY)
    with pytest.raises(ProbeError, match="^room: the scene has no room"):
        render("aparicio2021", np.zeros((1, 6)), "hybrid", **o)
    with pytest.raises(ProbeError, match="^poses: pose 0 at \\(0.2, 0.1, 0.4\\) m is outside the probed volume"):
        render("aparicio2021-room", np.array([[0.2, 0.1, 0.4, 0, 0, 0]]), "hybrid", probe_heights_m=(0.0,), **o)
    with pytest.raises(ProbeError, match="^poses: at 9 heights"):
        render("aparicio2021-room", np.c_[np.zeros((9, 2)), np.linspace(0, 0.8, 9), np.zeros((9, 3))], "hybrid", **o)
    with pytest.raises(ProbeError, match="^probes: file '.*nope.npz' not found"):
        render("aparicio2021-room", np.zeros((1, 6)), "hybrid", probes=str(tmp_path / "nope.npz"), **o)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a probes file")
    with pytest.raises(ProbeError, match="is not a probes file"):
        render("aparicio2021-room", np.zeros((1, 6)), "hybrid", probes=str(bad), **o)
    with pytest.raises(ProbeError, match="^probe_heights_m: 9 m is outside the room"):
        render("aparicio2021-room", np.zeros((1, 6)), "hybrid", probe_heights_m=(9.0,), **o)


# --------------------------------------------------------------------------- hybrid physics
def test_a_quarter_turn_permutes_the_quadrants_as_the_analytic_engine_does(backend, probe_dir):
    rng = np.random.default_rng(4)
    P = 12
    # upright, so a yaw step turns the receiver about its own axis (its 4-fold symmetry axis)
    base = np.c_[rng.uniform(-0.8, 0.8, (P, 2)), np.zeros((P, 3)), rng.uniform(-3, 3, P)]
    turned = base.copy()
    turned[:, 5] += np.pi / 2
    a0, a1 = render("aparicio2021", base).power_w, render("aparicio2021", turned).power_w
    perm = [int(np.argmin([np.abs(a1[..., j] - a0[..., k]).max() for k in range(4)])) for j in range(4)]
    assert sorted(perm) == [0, 1, 2, 3] and perm != [0, 1, 2, 3]
    assert np.allclose(a1, a0[..., perm], rtol=1e-9)
    h0 = render("aparicio2021-room", base, "hybrid", **TINY)
    h1 = render("aparicio2021-room", turned, "hybrid", **TINY)
    r0, r1 = h0.multipath_tail_w, h1.multipath_tail_w
    assert r0.min() > 0
    assert np.allclose(r1, r0[..., perm], rtol=1e-6)          # exact but for the float32 evaluation


def test_the_reflected_share_does_not_depend_on_led_power(backend, probe_dir):
    d = q.load_scene("aparicio2021-room").model_dump(mode="json")
    for led in d["leds"]:
        led["power_w"] *= 1.1
    brighter = q.config.parse_scene(d)
    poses = np.array([[0.3, -0.2, 0, 0.05, 0, 1.0], [-0.6, 0.5, 0, 0, -0.08, 2.0]])
    a = render("aparicio2021-room", poses, "hybrid", **TINY)
    b = render(brighter, poses, "hybrid", **TINY)
    assert np.allclose(b.power_w, 1.1 * a.power_w, rtol=1e-5)               # float32 probes
    assert np.allclose(b.multipath_tail_w / b.direct_w.sum(-1, keepdims=True),
                       a.multipath_tail_w / a.direct_w.sum(-1, keepdims=True), rtol=1e-5)


def test_hybrid_result_is_a_channel_response_with_standard_errors(backend, probe_dir):
    r = render("aparicio2021-room", np.array([[0.1, 0.2, 0, 0, 0, 0.3]]), "hybrid", **TINY)
    assert r.engine == "hybrid" and r.multipath_w.shape == (1, 4, 4, 0) and r.cir_w is None
    assert np.all(r.stderr_w > 0) and np.all(r.stderr_w < 0.05 * r.multipath_tail_w)
    assert np.allclose(r.power_w, r.direct_w + r.multipath_tail_w)
    assert np.allclose(r.direct_w, render("aparicio2021-room", r.poses).direct_w, rtol=1e-12)
    assert r.diagnostics.probes.degree == 8 and r.diagnostics.bounces == "all"


@pytest.mark.slow
def test_hybrid_matches_the_ray_tracer_with_every_order(backend, probe_dir):
    """Default probes against the full ray tracer (all orders, converged), random poses at two
    heights, every yaw, tilts up to ±10°, 2 cm or more from the walls: quadrant powers within
    1 % + 3σ and ratios within 2e-3 + 3σ."""
    rng = np.random.default_rng(12)
    P = 24            # 96 (pose, LED) pairs, 384 quadrants: each within its bound (1 % + 3σ)
    z = rng.choice([0.0, 0.8], P)
    poses = np.c_[rng.uniform(-0.98, 0.98, (P, 2)), z, np.radians(rng.uniform(-10, 10, (P, 2))),
                  rng.uniform(-np.pi, np.pi, P)]
    h = render("aparicio2021-room", poses, "hybrid", probe_heights_m=(0.0, 0.8))
    r = render("aparicio2021-room", poses, "raytrace", bounces="all", paths=8192)
    se = np.sqrt(h.stderr_w ** 2 + r.stderr_w ** 2)
    assert np.all(np.abs(h.power_w - r.power_w) <= 0.01 * r.power_w + 3 * se)
    assert np.median(np.abs(h.power_w / r.power_w - 1)) < 3e-3
    # the ratios' standard error from the quadrant powers' (independent quadrants)
    hx, hy = h.ratios()
    rx, ry = r.ratios()
    tot = r.power_w.sum(-1)
    sp = np.sqrt((se ** 2).sum(-1)) / tot * 2
    assert np.all(np.abs(hx - rx) <= 2e-3 + 3 * sp) and np.all(np.abs(hy - ry) <= 2e-3 + 3 * sp)
