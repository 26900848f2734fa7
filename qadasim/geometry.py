"""Poses, frames, pinhole projection (eqs. 4–6) and pose-error metrics.

Conventions (docs/conventions.md §2):

* World: right-handed, z up, origin on the floor under the centre of the LED square.
* Body = camera frame: origin at the aperture centre, z along the sensor normal (diode → aperture),
  x, y along the quadrant boundaries.
* Pose (x, y, z, α, β, γ): ``t`` is the aperture centre in world [m]; body→world rotation
  ``R = Rz(γ)·Ry(β)·Rx(α)`` [rad].  A world point P has camera coordinates ``Rᵀ (P − t)``.
* Image point (eq. 4): ``x_r = h_ap·x_cam/z_cam`` — the virtual, non-inverted image; the real spot
  lands at ``−(x_r, y_r)`` on the diode.

Every function takes a leading batch axis (poses) and broadcasts.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "Pose", "as_poses", "rotation_matrix", "euler_from_matrix", "world_to_camera",
    "camera_directions", "project", "wrap_angle", "pose_errors", "rotation_angle_error",
    "POSE_COLUMNS",
]

POSE_COLUMNS = ("x", "y", "z", "alpha", "beta", "gamma")


@dataclass(frozen=True)
class Pose:
    """A receiver pose: aperture centre [m] and Euler angles [rad] (R = Rz(γ)·Ry(β)·Rx(α))."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    gamma: float = 0.0

    @classmethod
    def from_degrees(cls, x, y, z, alpha_deg=0.0, beta_deg=0.0, gamma_deg=0.0) -> "Pose":
        return cls(x, y, z, *np.deg2rad([alpha_deg, beta_deg, gamma_deg]).tolist())

    @classmethod
    def from_matrix(cls, R: np.ndarray, t: np.ndarray) -> "Pose":
        a, b, g = euler_from_matrix(R)
        return cls(*np.asarray(t, float).tolist(), float(a), float(b), float(g))

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z, self.alpha, self.beta, self.gamma])

    @property
    def R(self) -> np.ndarray:
        return rotation_matrix(self.alpha, self.beta, self.gamma)

    @property
    def t(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


def as_poses(poses) -> np.ndarray:
    """Coerce a Pose, a sequence of Poses or an (6,)/(P, 6) array to a (P, 6) float array [m, rad]."""
    if isinstance(poses, Pose):
        poses = [poses]
    try:
        if isinstance(poses, (list, tuple)) and any(isinstance(p, Pose) for p in poses):
            # Poses and rows of six numbers may be mixed: each becomes a row, then the shape is checked
            poses = [p.as_array() if isinstance(p, Pose) else p for p in poses]
        a = np.asarray(poses, float)
    except (TypeError, ValueError):
        raise InputError(f"poses: expected numbers of shape (P, 6) [x, y, z, alpha, beta, gamma], "
                         f"got {type(poses).__name__}") from None
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 6:
        raise InputError(f"poses: expected shape (P, 6) [x, y, z, alpha, beta, gamma], got {a.shape}")
    return a


def rotation_matrix(alpha, beta, gamma) -> np.ndarray:
    """Body→world rotation R = Rz(γ)·Ry(β)·Rx(α).

    ============  =========================================
    alpha, beta,  rotation angles, broadcastable [rad]
    gamma
    returns       (..., 3, 3) rotation matrices
    ============  =========================================
    """
    try:
        a, b, g = np.broadcast_arrays(*(np.asarray(v, float) for v in (alpha, beta, gamma)))
    except (TypeError, ValueError):
        raise InputError(f"alpha, beta, gamma: must be numbers [rad] of broadcastable shapes, got "
                         f"{', '.join(type(v).__name__ for v in (alpha, beta, gamma))}") from None
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    R = np.empty(a.shape + (3, 3))
    R[..., 0, 0] = cg * cb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 0] = sg * cb
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sa
    R[..., 2, 2] = cb * ca
    return R


def euler_from_matrix(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`rotation_matrix`: (α, β, γ) [rad] with β ∈ [−π/2, π/2]."""
    R = np.asarray(R, float)
    beta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    alpha = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    gamma = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return alpha, beta, gamma


def world_to_camera(points: np.ndarray, poses) -> np.ndarray:
    """Camera coordinates of world points for each pose.

    ============  =========================================
    points        (L, 3) or (P, L, 3) world points [m]
    poses         (P, 6) poses [m, rad]
    returns       (P, L, 3) camera coordinates [m]
    ============  =========================================
    """
    poses = as_poses(poses)
    R = rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])
    try:
        d = np.asarray(points, float) - poses[:, None, :3]
    except (TypeError, ValueError):
        raise InputError(f"points: expected (L, 3) or (P, L, 3) world points [m], got {np.shape(points)} "
                         f"{type(points).__name__}") from None
    return np.einsum("pji,plj->pli", R, d)  # Rᵀ (P − t)


def camera_directions(points: np.ndarray, poses) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions receiver → point in camera frame, and distances.

    Returns ``v`` (P, L, 3) [-] and ``d`` (P, L) [m].
    """
    pc = world_to_camera(points, poses)
    d = np.linalg.norm(pc, axis=-1)
    return pc / d[..., None], d


def project(points: np.ndarray, poses, h_ap: float = 1.0) -> np.ndarray:
    """Pinhole image points (eq. 4): ``h_ap · (x_cam, y_cam) / z_cam``.

    ============  =========================================
    points        (L, 3) or (P, L, 3) world points [m]
    poses         (P, 6) poses [m, rad]
    h_ap          focal length [m]; 1 gives normalized coordinates
    returns       (P, L, 2) image points [m]; NaN where z_cam ≤ 0
    ============  =========================================
    """
    if isinstance(h_ap, bool) or not isinstance(h_ap, numbers.Real) or not math.isfinite(h_ap):
        raise InputError(f"h_ap: must be a finite number [m], got {h_ap!r}")
    pc = world_to_camera(points, poses)
    z = pc[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h_ap * pc[..., :2] / z
    return np.where(z > 0, uv, np.nan)


def wrap_angle(a) -> np.ndarray:
    """Wrap angles to [−π, π) [rad]."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def rotation_angle_error(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotations [rad]: |log(R_estᵀ R_true)|.

    Uses θ = 2·asin(‖R_est − R_true‖_F / √8), which keeps full precision for tiny angles
    (arccos of the trace loses it below ~1e-8 rad).
    """
    d = np.linalg.norm(np.asarray(R_est) - np.asarray(R_true), axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(d / np.sqrt(8.0), 0.0, 1.0))


def pose_errors(est, true) -> dict[str, np.ndarray]:
    """Pose errors, estimate − truth, per pose.

    Returns a dict of arrays (P,): ``x, y, z`` [m], ``alpha, beta, gamma`` [rad] (wrapped),
    ``position`` (3-D Euclidean) [m] and ``rotation`` (geodesic) [rad]. NaN estimates give NaN.
    """
    est, true = as_poses(est), as_poses(true)
    out = {k: est[:, i] - true[:, i] for i, k in enumerate(POSE_COLUMNS[:3])}
    for i, k in enumerate(POSE_COLUMNS[3:], start=3):
        out[k] = wrap_angle(est[:, i] - true[:, i])
    out["position"] = np.linalg.norm(est[:, :3] - true[:, :3], axis=1)
    out["rotation"] = rotation_angle_error(rotation_matrix(*est[:, 3:].T), rotation_matrix(*true[:, 3:].T))
    return out
