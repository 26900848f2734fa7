"""Frames, rotations, projection and errors against hand-built truths."""
import numpy as np
import pytest

from qadasim.geometry import (Pose, euler_from_matrix, pose_errors, project, rotation_angle_error,
                              rotation_matrix, world_to_camera, wrap_angle)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(b):
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(g):
    c, s = np.cos(g), np.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_rotation_is_rz_ry_rx():
    rng = np.random.default_rng(0)
    for a, b, g in rng.uniform(-3, 3, (50, 3)):
        np.testing.assert_allclose(rotation_matrix(a, b, g), _rz(g) @ _ry(b) @ _rx(a), atol=1e-15)


def test_euler_round_trip():
    rng = np.random.default_rng(1)
    ang = np.c_[rng.uniform(-np.pi, np.pi, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-np.pi, np.pi, 200)]
    a, b, g = euler_from_matrix(rotation_matrix(*ang.T))
    np.testing.assert_allclose(np.c_[a, b, g], ang, atol=1e-12)


def test_projection_eq4_by_hand():
    h = 2.55e-3
    led = np.array([[0.6, 0.6, 3.4]])
    xr = project(led, Pose(0, 0, 0), h)[0, 0]
    np.testing.assert_allclose(xr, [h * 0.6 / 3.4, h * 0.6 / 3.4])
    # yaw 90°: body x points to world +y, so a world +x LED is at camera −y
    xr = project(np.array([[1.0, 0, 1.0]]), Pose(0, 0, 0, 0, 0, np.pi / 2), h)[0, 0]
    np.testing.assert_allclose(xr, [0.0, -h], atol=1e-15)
    # an LED below the receiver has no image
    assert np.all(np.isnan(project(np.array([[0, 0, -1.0]]), Pose(), h)))


def test_camera_coordinates_translate_and_rotate():
    p = Pose(0.2, -0.1, 0.3, 0.1, -0.2, 0.7)
    P = np.array([[0.6, -0.6, 3.4]])
    want = (_rz(0.7) @ _ry(-0.2) @ _rx(0.1)).T @ (P[0] - [0.2, -0.1, 0.3])
    np.testing.assert_allclose(world_to_camera(P, p)[0, 0], want, atol=1e-15)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([0, np.pi, -np.pi, 3 * np.pi / 2, 2 * np.pi + 0.1]),
                               [0, -np.pi, -np.pi, -np.pi / 2, 0.1], atol=1e-12)


def test_pose_errors():
    t = np.array([[1.0, 2.0, 0.0, 0.0, 0.0, np.radians(179.0)]])
    e = np.array([[1.3, 2.4, 0.0, 0.0, 0.0, np.radians(-179.0)]])
    err = pose_errors(e, t)
    assert err["x"][0] == pytest.approx(0.3) and err["y"][0] == pytest.approx(0.4)
    assert err["position"][0] == pytest.approx(0.5)
    assert err["gamma"][0] == pytest.approx(np.radians(2.0))   # wrapped, not 358°
    assert err["rotation"][0] == pytest.approx(np.radians(2.0))


def test_rotation_error_keeps_precision():
    R = rotation_matrix(0, 0, 0)
    for th in (1e-9, 1e-6, 0.3):
        assert rotation_angle_error(rotation_matrix(th, 0, 0), R) == pytest.approx(th, rel=1e-6)
