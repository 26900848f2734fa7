"""EPnP and RPnP solvers against poses generated here, independently of the solvers.

The application geometry: four LEDs on the ceiling at (±0.6, ±0.6, 3.4) m, the receiver on the
floor looking up, aperture centre t_w = (x, y, z), body→world rotation R_bw = Rz(γ)·Ry(β)·Rx(α).
A world point P has camera coordinates X_c = R_bwᵀ (P − t_w) and normalized image point
(X_c/Z_c, Y_c/Z_c).  With an object frame X_o = Q (P − o), the OpenCV-convention truth is
R = R_bwᵀ Qᵀ, t = R_bwᵀ (o − t_w), and the camera centre in the object frame is Q (t_w − o).
"""
from __future__ import annotations

import numpy as np
import pytest

from qadasim.estimate.epnp import epnp
from qadasim.estimate.rpnp import rpnp

SOLVERS = {"epnp": epnp, "rpnp": rpnp}
H_AP = 2.55e-3                       # aperture height = focal length [m]
SIGMA_1UM = 1e-6 / H_AP              # 1 µm on the sensor in normalized units [-]
CEILING = 3.4                        # LED height [m]
SQUARE_CCW = np.array([[0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]])  # seen from above


# ----------------------------------------------------------------------------------------------
# independent truth: poses, projection, errors
# ----------------------------------------------------------------------------------------------
def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "x":
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "y":
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def random_poses(rng, N):
    """Receiver poses of the application: x, y ∈ ±1.5 m, z ∈ [0, 0.5] m, tilts ±5°, any γ."""
    t_w = np.stack([rng.uniform(-1.5, 1.5, N), rng.uniform(-1.5, 1.5, N),
                    rng.uniform(0.0, 0.5, N)], axis=-1)
    alpha, beta = np.deg2rad(rng.uniform(-5.0, 5.0, (2, N)))
    gamma = np.deg2rad(rng.uniform(0.0, 360.0, N))
    R_bw = _rot("z", gamma) @ _rot("y", beta) @ _rot("x", alpha)
    return t_w, R_bw


def project(P, t_w, R_bw):
    """Normalized image points (N, n, 2) of world points P (N, n, 3) or (n, 3)."""
    P = np.broadcast_to(P, (len(t_w),) + np.shape(P)[-2:])
    Xc = np.einsum("nji,nkj->nki", R_bw, P - t_w[:, None, :])      # R_bwᵀ (P − t_w)
    assert (Xc[..., 2] > 0).all()
    return Xc[..., :2] / Xc[..., 2:3]


def random_rigid(rng):
    """A random object frame X_o = Q (P − o)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    Q = np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])
    return Q, rng.normal(size=3) * 5.0


def pose_errors(R, t, t_w, R_bw, Q=None, o=None):
    """Position error [m] of the camera centre and rotation angle error [rad] vs the truth.

    Q, o: the object frame X_o = Q (P − o) (default: the world frame)."""
    Q = np.eye(3) if Q is None else Q
    o = np.zeros(3) if o is None else o
    centre = -np.einsum("nji,nj->ni", R, t)                        # −Rᵀ t, object frame
    centre_true = (t_w - o) @ Q.T
    R_true = np.swapaxes(R_bw, 1, 2) @ Q.T
    pos = np.linalg.norm(centre - centre_true, axis=-1)
    # angle from the chordal distance ‖ΔR‖_F = 2√2 sin(θ/2): accurate at small θ
    rot = 2.0 * np.arcsin(np.clip(np.linalg.norm(R - R_true, axis=(1, 2)) / (2 * np.sqrt(2)),
                                  0.0, 1.0))
    return pos, rot


def square_leds(order, z=CEILING):
    xy = SQUARE_CCW if order == "ccw" else SQUARE_CCW[::-1]
    return np.column_stack([xy, np.full(4, z)])


# ----------------------------------------------------------------------------------------------
# noise-free round trips
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SOLVERS)
@pytest.mark.parametrize("order", ["ccw", "cw"])
@pytest.mark.parametrize("frame", ["world_z3.4", "led_plane_z0", "random_rigid"])
def test_square_noise_free_round_trip(name, order, frame):
    """4 coplanar LEDs, 1000 poses: exact pose, no failure, in any object frame."""
    rng = np.random.default_rng(1)
    N = 1000
    t_w, R_bw = random_poses(rng, N)
    leds = square_leds(order)
    img = project(leds, t_w, R_bw)
    if frame == "world_z3.4":
        Q, o = np.eye(3), np.zeros(3)
    elif frame == "led_plane_z0":
        Q, o = np.eye(3), np.array([0.0, 0.0, CEILING])
    else:
        Q, o = random_rigid(rng)
    obj = np.broadcast_to((leds - o) @ Q.T, (N, 4, 3))
    R, t, ok = SOLVERS[name](obj, img)
    assert ok.all()
    pos, rot = pose_errors(R, t, t_w, R_bw, Q, o)
    assert pos.max() < 1e-6, pos.max()
    assert rot.max() < 1e-6, rot.max()


@pytest.mark.parametrize("name", SOLVERS)
def test_nonplanar_six_leds_noise_free(name):
    """6 random LEDs at 2.5–3.4 m (a different set per pose): exact pose, no failure."""
    rng = np.random.default_rng(2)
    N = 1000
    t_w, R_bw = random_poses(rng, N)
    leds = np.concatenate([rng.uniform(-1.5, 1.5, (N, 6, 2)), rng.uniform(2.5, 3.4, (N, 6, 1))],
                          axis=-1)
    img = project(leds, t_w, R_bw)
    R, t, ok = SOLVERS[name](leds, img)
    assert ok.all()
    pos, rot = pose_errors(R, t, t_w, R_bw)
    assert pos.max() < 1e-6, pos.max()
    assert rot.max() < 1e-6, rot.max()


@pytest.mark.parametrize("name", SOLVERS)
@pytest.mark.parametrize("n", [4, 5, 10, 50])
@pytest.mark.parametrize("planar", [False, True])
def test_generic_configurations_noise_free(name, n, planar):
    """Classic synthetic set-up (points 4–8 m in front, arbitrary object frame), n ≥ 4.

    n = 4 non-planar needs EPnP's N = 4 relinearisation.
    """
    rng = np.random.default_rng(10 + n + 100 * planar)
    N = 500
    Q = np.stack([random_rigid(rng)[0] for _ in range(N)])        # object → camera rotation
    t = np.column_stack([rng.uniform(-1, 1, (N, 2)), rng.uniform(4, 8, N)])
    if planar:
        obj = np.concatenate([rng.uniform(-2, 2, (N, n, 2)), np.zeros((N, n, 1))], axis=-1)
        tilt = np.stack([_rot("x", a) @ _rot("y", b)
                         for a, b in rng.uniform(-1.0, 1.0, (N, 2))])
        Q = tilt                                                   # plane faces the camera
    else:
        cam = np.concatenate([rng.uniform(-2, 2, (N, n, 2)), rng.uniform(4, 8, (N, n, 1))],
                             axis=-1)
        obj = np.einsum("nji,nkj->nki", Q, cam - t[:, None])
    Xc = np.einsum("nij,nkj->nki", Q, obj) + t[:, None]
    img = Xc[..., :2] / Xc[..., 2:3]
    R, tt, ok = SOLVERS[name](obj, img)
    assert ok.all()
    centre = -np.einsum("nji,nj->ni", R, tt)
    centre_true = -np.einsum("nji,nj->ni", Q, t)
    assert np.linalg.norm(centre - centre_true, axis=-1).max() < 1e-6
    assert np.abs(R - Q).max() < 1e-6


def test_epnp_mixed_batch_planar_and_general():
    """One batch holding coplanar and non-coplanar problems takes both branches."""
    rng = np.random.default_rng(3)
    N = 200
    t_w, R_bw = random_poses(rng, N)
    leds = np.broadcast_to(np.vstack([square_leds("ccw"), [[0.0, 1.0, 2.8], [1.0, 0.0, 3.0]]]),
                           (N, 6, 3)).copy()
    leds[::2, 4:, 2] = CEILING                                     # even problems: coplanar
    img = project(leds, t_w, R_bw)
    R, t, ok = epnp(leds, img)
    assert ok.all()
    pos, rot = pose_errors(R, t, t_w, R_bw)
    assert pos.max() < 1e-6 and rot.max() < 1e-6


# ----------------------------------------------------------------------------------------------
# 1 µm image noise
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SOLVERS)
def test_square_one_micron_noise(name, record_property):
    """2000 poses, σ = 1 µm / h_ap: no metre-scale failures and a plausible median error.

    Lower bound: the Cramér–Rao bound is 8–22 mm per horizontal axis (docs/conventions.md §5), so a
    3-D median much below ~10 mm would mean the noise did not reach the solver.  Upper bound:
    published implementations give ≈ 29 mm (EPnP) and 30–32 mm (RPnP) here.
    """
    rng = np.random.default_rng(2024)
    N = 2000
    t_w, R_bw = random_poses(rng, N)
    leds = square_leds("ccw")
    img = project(leds, t_w, R_bw) + rng.normal(0.0, SIGMA_1UM, (N, 4, 2))
    o = np.array([0.0, 0.0, CEILING])                              # the lead's LED-plane frame
    R, t, ok = SOLVERS[name](np.broadcast_to(leds - o, (N, 4, 3)), img)
    assert ok.all()
    pos, _ = pose_errors(R, t, t_w, R_bw, np.eye(3), o)
    median, p90 = np.median(pos), np.percentile(pos, 90)
    record_property(f"{name}_1um_median_mm", 1e3 * median)
    record_property(f"{name}_1um_p90_mm", 1e3 * p90)
    record_property(f"{name}_1um_max_mm", 1e3 * pos.max())
    print(f"\n{name} 1 µm: median {1e3 * median:.1f} mm, p90 {1e3 * p90:.1f} mm, "
          f"max {1e3 * pos.max():.1f} mm")
    assert pos.max() < 0.5
    assert 0.010 < median < 0.060


# ----------------------------------------------------------------------------------------------
# the OpenCV trap
# ----------------------------------------------------------------------------------------------
def test_opencv_epnp_fails_on_coplanar_points_ours_does_not(record_property):
    """OpenCV's EPnP has no planar branch: on 4 coplanar LEDs it is off by metres in a sizeable
    fraction of noise-free poses.  Ours must have no failures on the same problems."""
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(5)
    N = 1000
    t_w, R_bw = random_poses(rng, N)
    leds = square_leds("ccw")
    o = np.array([0.0, 0.0, CEILING])
    obj = leds - o
    img = project(leds, t_w, R_bw)
    centre_true = t_w - o
    cv_err = np.empty(N)
    for i in range(N):
        _, rvec, tvec = cv2.solvePnP(obj, img[i], np.eye(3), None, flags=cv2.SOLVEPNP_EPNP)
        Rc, _ = cv2.Rodrigues(rvec)
        cv_err[i] = np.linalg.norm(-Rc.T @ tvec.ravel() - centre_true[i])
    cv_fail = float(np.mean(~(cv_err < 0.01)))
    R, t, ok = epnp(np.broadcast_to(obj, (N, 4, 3)), img)
    pos, _ = pose_errors(R, t, t_w, R_bw, np.eye(3), o)
    record_property("opencv_epnp_noise_free_failure_rate", cv_fail)
    print(f"\nOpenCV SOLVEPNP_EPNP, 4 coplanar LEDs, noise-free: {100 * cv_fail:.1f} % of poses "
          f"off by > 1 cm (worst {cv_err.max():.2f} m); ours: max {pos.max():.1e} m")
    assert ok.all()
    assert pos.max() < 1e-6


# ----------------------------------------------------------------------------------------------
# degenerate input
# ----------------------------------------------------------------------------------------------
def _nan_pose(R, t):
    return np.isnan(R).all() and np.isnan(t).all()


def _one_good_problem():
    rng = np.random.default_rng(7)
    t_w, R_bw = random_poses(rng, 1)
    leds = square_leds("ccw")
    return leds, project(leds, t_w, R_bw)[0], t_w, R_bw


def test_epnp_three_points_fail():
    leds, img, *_ = _one_good_problem()
    R, t, ok = epnp(leds[:3], img[:3])
    assert ok is False and R.shape == (3, 3) and t.shape == (3,) and _nan_pose(R, t)
    R, t, ok = epnp(np.stack([leds[:3]] * 5), np.stack([img[:3]] * 5))
    assert R.shape == (5, 3, 3) and not ok.any() and _nan_pose(R, t)


@pytest.mark.parametrize("name", SOLVERS)
def test_too_few_points_fail(name):
    leds, img, *_ = _one_good_problem()
    R, t, ok = SOLVERS[name](leds[:2], img[:2])
    assert ok is False and _nan_pose(R, t)


@pytest.mark.parametrize("name", SOLVERS)
def test_collinear_and_coincident_points_fail(name):
    line = np.column_stack([np.linspace(-0.6, 0.6, 4), np.zeros(4), np.full(4, CEILING)])
    same = np.tile([[0.3, 0.2, CEILING]], (4, 1))
    for obj in (line, same):
        img = obj[:, :2] / obj[:, 2:3]                             # camera at the origin
        R, t, ok = SOLVERS[name](obj, img)
        assert ok is False and _nan_pose(R, t)


@pytest.mark.parametrize("name", SOLVERS)
def test_nan_in_one_problem_does_not_spoil_the_batch(name):
    rng = np.random.default_rng(8)
    N = 50
    t_w, R_bw = random_poses(rng, N)
    leds = square_leds("cw")
    obj = np.broadcast_to(leds, (N, 4, 3)).copy()
    img = project(leds, t_w, R_bw)
    img[3, 1, 0] = np.nan
    obj[7, 2, 2] = np.inf
    obj[11, :, 0] = 0.0                                            # collinear (x = 0 line ×2)
    obj[11, :, 1] = [0.0, 0.1, 0.2, 0.3]
    R, t, ok = SOLVERS[name](obj, img)
    bad = np.zeros(N, dtype=bool)
    bad[[3, 7, 11]] = True
    assert not ok[bad].any() and _nan_pose(R[bad], t[bad])
    assert ok[~bad].all()
    pos, rot = pose_errors(R[~bad], t[~bad], t_w[~bad], R_bw[~bad])
    assert pos.max() < 1e-6 and rot.max() < 1e-6


@pytest.mark.parametrize("name", SOLVERS)
def test_unbatched_input_gives_unbatched_output(name):
    leds, img, t_w, R_bw = _one_good_problem()
    R, t, ok = SOLVERS[name](leds, img)
    assert R.shape == (3, 3) and t.shape == (3,) and ok is True
    pos, rot = pose_errors(R[None], t[None], t_w, R_bw)
    assert pos[0] < 1e-6 and rot[0] < 1e-6


@pytest.mark.parametrize("name", SOLVERS)
def test_shape_mismatch_raises(name):
    with pytest.raises(ValueError):
        SOLVERS[name](np.zeros((5, 3)), np.zeros((4, 2)))


def test_rpnp_three_points_returns_an_exact_p3p_solution():
    """n = 3 is accepted by RPnP: the result reprojects exactly (it is one of the P3P
    solutions, not necessarily the true pose)."""
    rng = np.random.default_rng(9)
    N = 200
    t_w, R_bw = random_poses(rng, N)
    leds = square_leds("ccw")[:3]
    img = project(leds, t_w, R_bw)
    R, t, ok = rpnp(np.broadcast_to(leds, (N, 3, 3)), img)
    assert ok.all()
    Xc = np.einsum("nij,kj->nki", R, leds) + t[:, None]
    assert (Xc[..., 2] > 0).all()
    assert np.abs(Xc[..., :2] / Xc[..., 2:3] - img).max() < 1e-9


@pytest.mark.parametrize("name", SOLVERS)
def test_shared_object_points_broadcast(name):
    """(n, 3) object points with (N, n, 2) images: one set of LEDs for the whole batch."""
    rng = np.random.default_rng(11)
    t_w, R_bw = random_poses(rng, 20)
    leds = square_leds("ccw")
    R, t, ok = SOLVERS[name](leds, project(leds, t_w, R_bw))
    assert R.shape == (20, 3, 3) and ok.all()
    pos, rot = pose_errors(R, t, t_w, R_bw)
    assert pos.max() < 1e-6 and rot.max() < 1e-6


def test_rpnp_many_points_linear_axis_search():
    """n > 64 takes the O(n) rotation-axis search; still exact."""
    rng = np.random.default_rng(12)
    N, n = 20, 100
    t_w, R_bw = random_poses(rng, N)
    leds = np.concatenate([rng.uniform(-2, 2, (N, n, 2)), rng.uniform(2.5, 3.4, (N, n, 1))],
                          axis=-1)
    R, t, ok = rpnp(leds, project(leds, t_w, R_bw))
    assert ok.all()
    pos, rot = pose_errors(R, t, t_w, R_bw)
    assert pos.max() < 1e-6 and rot.max() < 1e-6
