"""Batched helpers shared by the PnP solvers written from their papers (:mod:`.epnp`, :mod:`.rpnp`):
input shaping, point-set shape, guards for batched LAPACK, Horn's absolute orientation and the
final NaN-filling."""
from __future__ import annotations

import numpy as np

__all__ = ["solve_batch", "as_batch", "point_shape", "guard_finite", "sym4_adjugate", "rotation_from_cov",
           "reprojection_error", "nan_pose", "finish", "HORN_ITERATIONS"]

HORN_ITERATIONS = 100      # max Newton steps for the largest root of Horn's quartic


def solve_batch(A, b):
    """Batched ``np.linalg.solve(A, b)`` for A (..., m, m) and b (..., m, k) that never raises on
    a singular stack: the problems whose matrix is singular get NaN, the others their solution.
    One degenerate problem must not take the batch down with it."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        pass
    A, b = np.asarray(A, float), np.asarray(b, float)
    shape = np.broadcast_shapes(A.shape[:-2], b.shape[:-2])
    Af = np.broadcast_to(A, shape + A.shape[-2:]).reshape((-1,) + A.shape[-2:])
    bf = np.broadcast_to(b, shape + b.shape[-2:]).reshape((-1,) + b.shape[-2:])
    out = np.full(bf.shape, np.nan)
    for i in range(len(Af)):
        try:
            out[i] = np.linalg.solve(Af[i], bf[i])
        except np.linalg.LinAlgError:
            pass
    return out.reshape(shape + b.shape[-2:])


def as_batch(obj, img):
    """Return float64 batched arrays (N, n, 3), (N, n, 2) and whether the input was batched.

    Shared object points (n, 3) with batched images (N, n, 2) are broadcast (and vice versa).
    Inconsistent shapes are a programming error and raise ValueError.
    """
    obj = np.asarray(obj, dtype=np.float64)
    img = np.asarray(img, dtype=np.float64)
    if obj.ndim not in (2, 3) or obj.shape[-1] != 3:
        raise ValueError(f"obj must have shape (N, n, 3) or (n, 3), got {obj.shape}")
    if img.ndim not in (2, 3) or img.shape[-1] != 2 or img.shape[-2] != obj.shape[-2]:
        raise ValueError(f"img must have shape (N, {obj.shape[-2]}, 2) or ({obj.shape[-2]}, 2), "
                         f"got {img.shape}")
    batched = obj.ndim == 3 or img.ndim == 3
    N = obj.shape[0] if obj.ndim == 3 else img.shape[0] if img.ndim == 3 else 1
    n = obj.shape[-2]
    if (obj.ndim == 3 and obj.shape[0] != N) or (img.ndim == 3 and img.shape[0] != N):
        raise ValueError(f"batch sizes differ: obj {obj.shape}, img {img.shape}")
    return np.broadcast_to(obj, (N, n, 3)), np.broadcast_to(img, (N, n, 2)), batched


def point_shape(obj, collinear_tol):
    """Centroid, PCA of the centred object points and a non-degeneracy flag.

    Returns centroid (N,3), singular values s (N,3) descending, Vh (N,3,3) (rows: principal
    axes), U (N,n,3) (normalised PCA coordinates) and ``good`` (N,): not all points coincident
    and not collinear (s2 > collinear_tol·s1).
    """
    cen = obj.mean(axis=1)
    Pc = obj - cen[:, None, :]
    # eigh of the 3×3 scatter is ~2× cheaper than an SVD of the n×3 points; its eigenvalue
    # error (~eps·λ1) is far below the planarity threshold (planar_tol² · λ1)
    w, V = np.linalg.eigh(np.swapaxes(Pc, 1, 2) @ Pc)
    V = V[:, :, ::-1]                                            # descending
    s = np.sqrt(np.maximum(w[:, ::-1], 0.0))
    Vh = np.swapaxes(V, 1, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        U = np.where(s[:, None, :] > 0, (Pc @ V) / s[:, None, :], 0.0)
    scale = np.abs(obj).max(axis=(1, 2)) + np.linalg.norm(cen, axis=1)
    good = (s[:, 0] > 1e-12 * np.maximum(scale, 1e-300)) & (s[:, 1] > collinear_tol * s[:, 0])
    return cen, s, Vh, U, good


def guard_finite(a):
    """Replace non-finite matrices of a stack by identity so batched LAPACK calls never raise.

    Returns the safe stack and the mask of replaced matrices (their results must be discarded).
    """
    bad = ~np.isfinite(a).all(axis=(-2, -1))
    if bad.any():
        a = a.copy()
        a[bad] = np.eye(a.shape[-2], a.shape[-1])
    return a, bad


def sym4_adjugate(a, det_only=False):
    """Adjugate (as 4 columns of 4 arrays) and determinant of stacks of symmetric 4×4 matrices.

    ``a`` = ((a00, a01, a02, a03), (a11, a12, a13), (a22, a23), a33), elementwise arrays; the
    Laplace expansion in the 2×2 minors of rows (0, 1) and (2, 3).  Elementwise numpy is far
    cheaper than stacks of tiny LAPACK calls.
    """
    (a00, a01, a02, a03), (a11, a12, a13), (a22, a23), a33 = a
    s0, s1, s2 = a00 * a11 - a01 * a01, a00 * a12 - a01 * a02, a00 * a13 - a01 * a03
    s3, s4, s5 = a01 * a12 - a11 * a02, a01 * a13 - a11 * a03, a02 * a13 - a12 * a03
    c0, c1, c2 = a02 * a13 - a03 * a12, a02 * a23 - a03 * a22, a02 * a33 - a03 * a23
    c3, c4, c5 = a12 * a23 - a13 * a22, a12 * a33 - a13 * a23, a22 * a33 - a23 * a23
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    if det_only:
        return None, det
    col = [
        (a11 * c5 - a12 * c4 + a13 * c3, -a01 * c5 + a02 * c4 - a03 * c3,
         a13 * s5 - a23 * s4 + a33 * s3, -a12 * s5 + a22 * s4 - a23 * s3),
        (-a01 * c5 + a12 * c2 - a13 * c1, a00 * c5 - a02 * c2 + a03 * c1,
         -a03 * s5 + a23 * s2 - a33 * s1, a02 * s5 - a22 * s2 + a23 * s1),
        (a01 * c4 - a11 * c2 + a13 * c0, -a00 * c4 + a01 * c2 - a03 * c0,
         a03 * s4 - a13 * s2 + a33 * s0, -a02 * s4 + a12 * s2 - a23 * s0),
        (-a01 * c3 + a11 * c1 - a12 * c0, a00 * c3 - a01 * c1 + a02 * c0,
         -a03 * s3 + a13 * s1 - a23 * s0, a02 * s3 - a12 * s1 + a22 * s0),
    ]
    return col, det


def rotation_from_cov(H, newton_iterations=HORN_ITERATIONS):
    """Proper rotation R maximising tr(Rᵀ H), and that maximum, for stacks of 3×3 H.

    H = Σ (target − mean)(source − mean)ᵀ, so R·source ≈ target.  Horn's closed-form quaternion
    solution (J. Opt. Soc. Am. A 4:629, 1987): q is the eigenvector of the largest eigenvalue
    λ = max tr(RᵀH) of a symmetric 4×4 matrix built from H.  λ is the largest root of the
    characteristic quartic λ⁴ − 2‖H‖²λ² − 8 det(H) λ + det(N), found by Newton from the upper
    bound √3‖H‖_F (monotone: the quartic is convex beyond its largest root), and q is the
    largest column of adj(N − λI).  Always a proper rotation — the same optimum as the SVD
    (Kabsch/Umeyama) with the det fix, correct for rank-2 H from coplanar points — but
    elementwise, ~20× faster than stacks of 3×3 SVDs.  Non-finite or zero H gives NaN.
    """
    h = [[H[..., i, j] for j in range(3)] for i in range(3)]
    n00 = h[0][0] + h[1][1] + h[2][2]
    n11 = h[0][0] - h[1][1] - h[2][2]
    n22 = -h[0][0] + h[1][1] - h[2][2]
    n33 = -h[0][0] - h[1][1] + h[2][2]
    n01, n02, n03 = h[2][1] - h[1][2], h[0][2] - h[2][0], h[1][0] - h[0][1]
    n12, n13, n23 = h[1][0] + h[0][1], h[0][2] + h[2][0], h[2][1] + h[1][2]
    hf2 = sum(h[i][j] ** 2 for i in range(3) for j in range(3))
    det_h = (h[0][0] * (h[1][1] * h[2][2] - h[1][2] * h[2][1])
             - h[0][1] * (h[1][0] * h[2][2] - h[1][2] * h[2][0])
             + h[0][2] * (h[1][0] * h[2][1] - h[1][1] * h[2][0]))

    _, det_n = sym4_adjugate(((n00, n01, n02, n03), (n11, n12, n13), (n22, n23), n33),
                              det_only=True)
    c2, c1, c0 = -2.0 * hf2, -8.0 * det_h, det_n
    lam = np.sqrt(3.0 * hf2)
    with np.errstate(divide="ignore", invalid="ignore"):
        # linear (halving) convergence while far from a near-double root, then quadratic
        for _ in range(newton_iterations):
            lam2 = lam * lam
            p = (lam2 + c2) * lam2 + c1 * lam + c0
            dp = (4.0 * lam2 + 2.0 * c2) * lam + c1
            step = np.where(dp > 0, p / dp, 0.0)
            lam = lam - step
            if not (np.abs(step) > 1e-15 * lam).any():
                break
    # adjugate of A = N − λI (symmetric, rank 3): every column ∝ q; take the largest diagonal
    col, _ = sym4_adjugate(((n00 - lam, n01, n02, n03), (n11 - lam, n12, n13),
                             (n22 - lam, n23), n33 - lam))
    adj = np.stack([np.stack(cj, axis=-1) for cj in col], axis=-1)   # (..., 4, 4)
    j = np.abs(np.diagonal(adj, axis1=-2, axis2=-1)).argmax(axis=-1)
    q = np.take_along_axis(adj, j[..., None, None], axis=-1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.stack([
        np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1),
    ], axis=-2)
    return R, lam


def reprojection_error(R, t, obj, img):
    """Mean image distance [-] of each candidate pose; inf if non-finite or a point Z_c <= 0.

    R (..., 3, 3), t (..., 3); obj (..., n, 3) and img (..., n, 2) broadcast against them.
    """
    Xc = np.einsum("...ij,...kj->...ki", R, obj) + t[..., None, :]
    z = Xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = Xc[..., :2] / z[..., None]
        err = np.linalg.norm(uv - img, axis=-1).mean(axis=-1)
    bad = ~np.isfinite(err) | ~(z > 0).all(axis=-1)
    return np.where(bad, np.inf, err)


def nan_pose(N):
    return np.full((N, 3, 3), np.nan), np.full((N, 3), np.nan), np.zeros(N, dtype=bool)


def finish(R, t, ok, batched):
    """NaN-fill failed problems and strip the batch axis for unbatched input."""
    ok = ok & np.isfinite(R).all(axis=(1, 2)) & np.isfinite(t).all(axis=1)
    R = np.where(ok[:, None, None], R, np.nan)
    t = np.where(ok[:, None], t, np.nan)
    if not batched:
        return R[0], t[0], bool(ok[0])
    return R, t, ok
