"""IPPE (Collins & Bartoli, "Infinitesimal Plane-Based Pose Estimation", IJCV 2014), batched.

The object points lie on z = 0 with their centroid at the origin. The homography H from the plane
to the normalized image is estimated by DLT (exact for 4 points), its Jacobian J at the origin
and the image v of the origin give the two IPPE rotations in closed form (IPPE_dec), and each
rotation's translation follows by linear least squares (IPPE_t). Both solutions are returned.

Cross-checked against OpenCV's ``SOLVEPNP_IPPE`` in the tests. OpenCV's implementation leaves a
residual of ~1e-9 m at rare poses on exact data (20 µm pose error); this one is exact to
round-off, and it runs batched rather than one Python call per problem.

============  ==========================================================
X             (N, n, 3) object points on z = 0, centred [m], n ≥ 4
u             (N, n, 2) normalized image points [-]
returns       R (N, 2, 3, 3), t (N, 2, 3): camera-from-object poses; NaN where
              the homography is degenerate
============  ==========================================================
"""
from __future__ import annotations

import numpy as np

from .batch import solve_batch

__all__ = ["ippe"]


def _homography(X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """DLT with isotropic normalization (Hartley) of the image side: (N, 3, 3), H[2, 2] = 1."""
    N, n = X.shape[:2]
    c = u.mean(axis=1, keepdims=True)
    s = np.sqrt(2.0) / np.maximum(np.sqrt(np.mean(np.sum((u - c) ** 2, axis=-1), axis=1)), 1e-300)
    un = (u - c) * s[:, None, None]
    x, y = X[..., 0], X[..., 1]
    a, b = un[..., 0], un[..., 1]
    o, z = np.ones_like(x), np.zeros_like(x)
    r1 = np.stack([x, y, o, z, z, z, -a * x, -a * y, -a], axis=-1)
    r2 = np.stack([z, z, z, x, y, o, -b * x, -b * y, -b], axis=-1)
    M = np.concatenate([r1, r2], axis=1)                          # (N, 2n, 9)
    _, _, Vt = np.linalg.svd(M)
    Hn = Vt[:, -1].reshape(N, 3, 3)
    Tinv = np.zeros((N, 3, 3))                                    # un = T·u, T = [[s, 0, −s c], [0, s, −s c], [0, 0, 1]]
    with np.errstate(divide="ignore", over="ignore"):
        Tinv[:, 0, 0] = Tinv[:, 1, 1] = 1.0 / s                   # its inverse in closed form: no singular solve
    Tinv[:, 0, 2], Tinv[:, 1, 2] = c[:, 0, 0], c[:, 0, 1]
    Tinv[:, 2, 2] = 1.0
    with np.errstate(invalid="ignore", over="ignore"):
        H = Tinv @ Hn
    with np.errstate(divide="ignore", invalid="ignore"):
        return H / H[:, 2:3, 2:3]


def _rot_z_to(t: np.ndarray) -> np.ndarray:
    """Rotations taking [0, 0, 1] to the unit vectors t (N, 3) (Rodrigues)."""
    z = np.array([0.0, 0.0, 1.0])
    k = np.cross(z, t)
    s = np.linalg.norm(k, axis=1)
    c = t[:, 2]
    R = np.tile(np.eye(3), (len(t), 1, 1))
    m = s > 1e-14
    k = k[m] / s[m, None]
    K = np.zeros((m.sum(), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - np.swapaxes(K, 1, 2)
    R[m] = np.eye(3) + s[m, None, None] * K + (1 - c[m])[:, None, None] * (K @ K)
    return R


def _translation(R: np.ndarray, X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Least-squares t with u_i ≈ π(R X_i + t): rows [1 0 −u; 0 1 −v] (R X_i + t) = 0."""
    Y = np.einsum("nij,nkj->nki", R, X)
    N, n = u.shape[:2]
    A = np.zeros((N, n, 2, 3))
    A[..., 0, 0] = A[..., 1, 1] = 1.0
    A[..., 0, 2], A[..., 1, 2] = -u[..., 0], -u[..., 1]
    b = -np.einsum("nkij,nkj->nki", A, Y)
    A = A.reshape(N, 2 * n, 3)
    b = b.reshape(N, 2 * n)
    AtA = np.einsum("nki,nkj->nij", A, A)
    Atb = np.einsum("nki,nk->ni", A, b)
    return solve_batch(AtA, Atb[..., None])[..., 0]


def ippe(X: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    N = X.shape[0]
    H = _homography(X, u)
    bad = ~np.all(np.isfinite(H), axis=(1, 2))
    H = np.where(bad[:, None, None], np.eye(3), H)
    v = H[:, :2, 2]                                                # image of the plane origin
    J = H[:, :2, :2] - v[:, :, None] * H[:, 2:3, :2]               # ∂(u, v)/∂(x, y) at the origin
    t = np.concatenate([v, np.ones((N, 1))], axis=1)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    Rv = _rot_z_to(t)
    Bm = np.concatenate([np.tile(np.eye(2), (N, 1, 1)), -v[:, :, None]], axis=2) @ Rv[:, :, :2]
    A = solve_batch(Bm, J)
    AA = np.swapaxes(A, 1, 2) @ A
    gamma = np.sqrt(0.5 * (AA[:, 0, 0] + AA[:, 1, 1]
                           + np.sqrt((AA[:, 0, 0] - AA[:, 1, 1]) ** 2 + 4 * AA[:, 0, 1] ** 2)))
    R22 = A / gamma[:, None, None]
    h = np.eye(2) - np.swapaxes(R22, 1, 2) @ R22
    b = np.stack([np.sqrt(np.maximum(h[:, 0, 0], 0)), np.sqrt(np.maximum(h[:, 1, 1], 0))], axis=1)
    b[h[:, 0, 1] < 0, 1] *= -1
    d = np.cross(np.concatenate([R22[:, :, 0], b[:, :1]], axis=1), np.concatenate([R22[:, :, 1], b[:, 1:]], axis=1))
    c, a = d[:, :2], d[:, 2]
    Rs = np.empty((N, 2, 3, 3))
    for k, sg in enumerate((1.0, -1.0)):
        M = np.empty((N, 3, 3))
        M[:, :2, :2] = R22
        M[:, :2, 2] = sg * c
        M[:, 2, :2] = sg * b
        M[:, 2, 2] = a
        Rs[:, k] = Rv @ M
    ts = np.stack([_translation(Rs[:, k], X, u) for k in range(2)], axis=1)
    Rs[bad] = np.nan
    ts[bad] = np.nan
    return Rs, ts
