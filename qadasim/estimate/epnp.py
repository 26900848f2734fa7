"""EPnP — the efficient O(n) Perspective-n-Point solver, with its planar branch.

Reference
---------
V. Lepetit, F. Moreno-Noguer, P. Fua, "EPnP: An Accurate O(n) Solution to the PnP Problem",
International Journal of Computer Vision 81(2):155–166, 2009.

Algorithm (as in the paper, vectorised over a batch of independent problems)
-----------------------------------------------------------------------------
1. Control points from the object points: the centroid plus the principal axes, scaled by
   sqrt(λ_j / n) (λ_j: eigenvalues of the scatter matrix), as in the authors' code.  If the
   points are coplanar (smallest singular value of the centred points < ``planar_tol`` × the
   largest) only 3 control points are used (centroid + the 2 in-plane axes) and the
   barycentric coordinates are 2-D (paper §3.5): M is 2n×9 instead of 2n×12.
2. x = Σ_k β_k v_k over the N right-singular vectors of M with the smallest singular values
   (eigenvectors of MᵀM), N = 1 … 4 (general) or N = 1 … 3 (planar).
3. β from the preserved control-point distances, linearised in the products β_kβ_l:
   N = 1 closed form; N = 2 least squares in (β11, β12, β22); N = 3 (general) the square 6×6
   system; N = 4 (general) relinearisation: the 10 products obey 6 linear equations plus the
   quadratic identities β_abβ_cd = β_adβ_cb, which are linear in the null-space coefficients
   λ_i and their products λ_iλ_j (21 equations, 14 unknowns, solved by QR: the system is
   ill-conditioned).  Planar N = 3 has 6 products but only 3 distance equations, too few even
   for relinearisation (9 unknowns, 6 identities), so it uses the approximation of the authors'
   reference code: solve for (β11, β12, β13) only and set β_k = β1k / β1.  β is read from the
   products through the largest diagonal product β_kk (robust when β1 happens to be small).
4. Gauss–Newton on the distance residuals over all N_max β (paper §3.4; 5 iterations as in the
   authors' code; a step is kept only if it lowers the residual).
5. Sign so that the points are in front of the camera, R, t by absolute orientation from the
   camera-frame control points (Horn's quaternion form of Kabsch/Umeyama: always a proper
   rotation, correct for coplanar points too), and the candidate (one per N) with the smallest
   mean reprojection error wins.

Aligning the control points with the centroid as origin is identical to aligning all n
reference points, because the barycentric coordinates are orthogonal PCA coordinates.

Conventions: normalized image coordinates u = (X_c/Z_c, Y_c/Z_c), X_c = R·X_o + t (OpenCV:
R, t map object frame → camera frame), Z_c > 0.

OpenCV's ``SOLVEPNP_EPNP`` has no planar branch and is off by metres on 4 coplanar points in
a sizeable fraction of noise-free poses; this implementation is exact there.
"""
from __future__ import annotations

import numpy as np

from .batch import (as_batch, finish, guard_finite, nan_pose, point_shape, reprojection_error, rotation_from_cov,
                    sym4_adjugate)

__all__ = ["epnp"]

#: Minimum number of correspondences accepted by :func:`epnp` (planar and non-planar).
EPNP_MIN_POINTS = 4

_GN_ITERATIONS = 5          # Gauss–Newton steps on β, as in the authors' code


# ----------------------------------------------------------------------------------------------
# EPnP core
# ----------------------------------------------------------------------------------------------
def _lstsq(A, b, qr=False):
    """Batched least squares A x ≈ b (A (…, p, m), p ≥ m); never raises on singular stacks.

    Default: regularised normal equations (a relative ridge of 1e-13 keeps LAPACK from raising
    on an exactly singular system, whose meaningless solution then loses the reprojection
    vote).  ``qr=True`` (for the ill-conditioned relinearisation, cond(A) up to ~1e9, where
    normal equations would square it) uses a reduced QR.  Stacks of SVD-based pinv would be
    several times slower.
    """
    A, bad = guard_finite(A)
    b = np.where(bad[..., None], 0.0, b)
    m = A.shape[-1]
    if qr:
        Q, Rq = np.linalg.qr(A)
        Aq, rhs = Rq, np.einsum("...ji,...j->...i", Q, b)
    else:
        At = np.swapaxes(A, -1, -2)
        Aq = At @ A
        ridge = 1e-13 * np.trace(Aq, axis1=-2, axis2=-1) / m + 1e-300
        Aq[..., np.arange(m), np.arange(m)] += ridge[..., None]
        rhs = np.einsum("...ij,...j->...i", At, b)
    try:
        x = np.linalg.solve(Aq, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:                  # pathological stacks only
        x = np.einsum("...ij,...j->...i", np.linalg.pinv(Aq), rhs)
    x[bad] = np.nan
    return x


def _normal_solve4(J, r):
    """Gauss–Newton step: least squares J x ≈ r for stacks of J (…, p, 4) via the normal
    equations solved by the symmetric 4×4 adjugate.  Singular → non-finite (step rejected)."""
    A = np.swapaxes(J, -1, -2) @ J
    b = np.einsum("...ji,...j->...i", J, r)
    col, det = sym4_adjugate(((A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3]),
                               (A[..., 1, 1], A[..., 1, 2], A[..., 1, 3]),
                               (A[..., 2, 2], A[..., 2, 3]), A[..., 3, 3]))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.stack([sum(col[j][i] * b[..., j] for j in range(4)) / det for i in range(4)],
                        axis=-1)


def _solve3(A, b):
    """Batched square 3×3 solve by Cramer's rule (elementwise: far cheaper than LAPACK stacks).

    Singular or non-finite systems give non-finite x, which the callers treat as a failed
    candidate.
    """
    a = [[A[..., i, j] for j in range(3)] for i in range(3)]
    c0 = a[1][1] * a[2][2] - a[1][2] * a[2][1]
    c1 = a[1][2] * a[2][0] - a[1][0] * a[2][2]
    c2 = a[1][0] * a[2][1] - a[1][1] * a[2][0]
    det = a[0][0] * c0 + a[0][1] * c1 + a[0][2] * c2
    inv = [[c0, a[0][2] * a[2][1] - a[0][1] * a[2][2], a[0][1] * a[1][2] - a[0][2] * a[1][1]],
           [c1, a[0][0] * a[2][2] - a[0][2] * a[2][0], a[0][2] * a[1][0] - a[0][0] * a[1][2]],
           [c2, a[0][1] * a[2][0] - a[0][0] * a[2][1], a[0][0] * a[1][1] - a[0][1] * a[1][0]]]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([(inv[i][0] * b[..., 0] + inv[i][1] * b[..., 1] + inv[i][2] * b[..., 2])
                         / det for i in range(3)], axis=-1)


def _relinearize(L10, rho):
    """Products β_kβ_l (k ≤ l, row-major) for N = 4 by relinearisation (paper §3.3, N = 4).

    L10 (…, 6, 10) b = ρ is underdetermined: b = b_p + Σ_i λ_i n_i over the 4 null vectors
    n_i of L10.  The products of a rank-1 matrix B = ββᵀ obey B_ab·B_cd = B_ad·B_cb (all 21
    distinct 2×2 minors of the symmetric 4×4 B vanish); in the unknowns λ_i and λ_iλ_j these
    are 21 linear equations in 4 + 10 unknowns, solved by least squares, and λ_i gives b.
    """
    m = 4
    iu = np.triu_indices(m)
    pos = np.zeros((m, m), dtype=int)
    pos[iu] = np.arange(iu[0].size)
    pos[iu[1], iu[0]] = pos[iu]
    # null space and minimum-norm particular solution of L10 from the 10×10 normal matrix
    A, bad = guard_finite(np.swapaxes(L10, -1, -2) @ L10)
    mu, W = np.linalg.eigh(A)                                  # ascending: 4 null vectors first
    nvec = W[..., :, :m]                                       # (…, 10, 4)
    rng_ = W[..., :, m:]
    proj = np.einsum("...ji,...kj,...k->...i", rng_, L10, rho)  # Wᵀ L10ᵀ ρ on the range
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = np.einsum("...ij,...j->...i", rng_, proj / mu[..., m:])
    # the 21 distinct minors: rows (a, c), columns (b, d), a < c, b < d, unordered pair
    pairs = [(a, c) for a in range(m) for c in range(a + 1, m)]
    quads = [(r, q) for i, r in enumerate(pairs) for q in pairs[i:]]
    e1 = np.array([pos[r[0], q[0]] for r, q in quads])         # B[a,b]·B[c,d] − B[a,d]·B[c,b]
    e2 = np.array([pos[r[1], q[1]] for r, q in quads])
    e3 = np.array([pos[r[0], q[1]] for r, q in quads])
    e4 = np.array([pos[r[1], q[0]] for r, q in quads])
    p1, p2, p3, p4 = (bp[..., e] for e in (e1, e2, e3, e4))    # (…, 21)
    n1, n2, n3, n4 = (nvec[..., e, :] for e in (e1, e2, e3, e4))  # (…, 21, 4)
    const = p1 * p2 - p3 * p4
    lin = p1[..., None] * n2 + p2[..., None] * n1 - p3[..., None] * n4 - p4[..., None] * n3
    quad = (n1[..., :, None] * n2[..., None, :] - n3[..., :, None] * n4[..., None, :])
    quad = quad + np.swapaxes(quad, -1, -2)                    # coefficient of λ_iλ_j, i < j
    qi, qj = np.triu_indices(m)
    quad = np.where(qi == qj, 0.5, 1.0) * quad[..., qi, qj]    # (…, 21, 10)
    lam = _lstsq(np.concatenate([lin, quad], axis=-1), -const, qr=True)[..., :m]
    b = bp + np.einsum("...ij,...j->...i", nvec, lam)
    b[bad] = np.nan
    return b


def _betas_from_symmetric(sol, m):
    """β (…, m) from a linearised solution of all products β_kβ_l (k ≤ l, row-major order).

    The largest diagonal product fixes the reference magnitude, the products with it the rest
    (robust when β1 happens to be small).
    """
    iu = np.triu_indices(m)
    B = np.zeros(sol.shape[:-1] + (m, m))
    B[..., iu[0], iu[1]] = sol
    B[..., iu[1], iu[0]] = sol
    diag = np.abs(np.diagonal(B, axis1=-2, axis2=-1))
    r = diag.argmax(axis=-1)
    br = np.sqrt(np.take_along_axis(diag, r[..., None], axis=-1))
    row = np.take_along_axis(B, r[..., None, None], axis=-2)[..., 0, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(br > 0, row / br, 0.0)
    np.put_along_axis(beta, r[..., None], br, axis=-1)
    return beta


def _betas_from_first_row(sol):
    """β from (β11, β12, …, β1m): β1 = sqrt|β11|, β_k = β1k/β1 (authors' approximation)."""
    b1 = np.sqrt(np.abs(sol[..., :1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(b1 > 0, sol / b1, 0.0)
    beta[..., 0] = b1[..., 0]
    return beta


def _epnp_group(obj, img, cen, s, Vh, U, K):
    """EPnP for a batch that is all planar (K = 3 control points) or all general (K = 4)."""
    N, n, _ = obj.shape
    # control points: centroid + principal axes scaled by sqrt(λ/n) = s/sqrt(n)
    k = s[:, : K - 1] / np.sqrt(n)
    cw = np.concatenate([cen[:, None, :], cen[:, None, :] + k[..., None] * Vh[:, : K - 1, :]],
                        axis=1)                                        # (N, K, 3)
    # barycentric coordinates: α_j = (p − c0)·v_j / k_j = sqrt(n)·U_ij, α_0 = 1 − Σ α_j
    a_rest = U[:, :, : K - 1] * np.sqrt(n)
    alphas = np.concatenate([1.0 - a_rest.sum(-1, keepdims=True), a_rest], axis=-1)  # (N,n,K)

    # M x = 0 with x the stacked camera-frame control points (fu = fv = 1, no offset)
    M = np.zeros((N, n, 2, K, 3))
    M[:, :, 0, :, 0] = alphas
    M[:, :, 0, :, 2] = -alphas * img[..., 0:1]
    M[:, :, 1, :, 1] = alphas
    M[:, :, 1, :, 2] = -alphas * img[..., 1:2]
    M = M.reshape(N, 2 * n, 3 * K)
    MtM, bad = guard_finite(np.swapaxes(M, 1, 2) @ M)
    _, V = np.linalg.eigh(MtM)                     # ascending eigenvalues
    nmax = K                                       # N = 1..4 (general) / 1..3 (planar)
    vk = V[:, :, :nmax].reshape(N, K, 3, nmax)     # [problem, control point, xyz, null vector]

    ia, ib = np.triu_indices(K, 1)                 # the K(K−1)/2 control-point pairs
    dv = vk[:, ia] - vk[:, ib]                     # (N, P, 3, nmax)
    G = np.einsum("npxk,npxl->npkl", dv, dv)       # ‖Σβ_k dv_k‖² = βᵀ G β
    rho = ((cw[:, ia] - cw[:, ib]) ** 2).sum(-1)   # (N, P) world distances²

    def L(cols):
        """Columns of the linearised system for the products β_kβ_l listed in cols."""
        return np.stack([(1.0 if a == b else 2.0) * G[:, :, a, b] for a, b in cols], axis=-1)

    inits = np.zeros((N, nmax, nmax))
    # N = 1: β = Σ‖dv‖·‖dc‖ / Σ‖dv‖²
    g00 = G[:, :, 0, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inits[:, 0, 0] = (np.sqrt(g00 * rho)).sum(-1) / g00.sum(-1)
    # N = 2: (β11, β12, β22), least squares (3 equations planar, 6 general)
    solve = _solve3 if K == 3 else _lstsq
    sol = solve(L([(0, 0), (0, 1), (1, 1)]), rho)
    inits[:, 1, :2] = _betas_from_symmetric(sol, 2)
    if K == 4:
        # N = 3: all 6 products from the 6 distance equations
        sol = _lstsq(L([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]), rho)
        inits[:, 2, :3] = _betas_from_symmetric(sol, 3)
        # N = 4: 10 products > 6 equations → relinearisation (paper §3.3)
        inits[:, 3, :] = _betas_from_symmetric(
            _relinearize(L([(a, b) for a in range(4) for b in range(a, 4)]), rho), 4)
    else:
        # planar N = 3: 6 products > 3 equations → (β11, β12, β13)
        sol = _solve3(L([(0, 0), (0, 1), (0, 2)]), rho)
        inits[:, 2, :] = _betas_from_first_row(sol)

    beta = _gauss_newton(G, rho, inits)            # (N, ncand, nmax)

    # camera-frame control points; the centroid (control point 0) must be in front
    cc = np.einsum("naxk,nck->ncax", vk, beta)    # (N, ncand, K, 3)
    cc = np.where(cc[..., :1, 2:3] < 0, -cc, cc)

    # absolute orientation about the centroid control point (≡ aligning all n points)
    H = np.einsum("ncax,nay->ncxy", cc[:, :, 1:] - cc[:, :, :1], cw[:, 1:] - cw[:, :1])
    R, _ = rotation_from_cov(H)
    t = cc[:, :, 0] - np.einsum("ncij,nj->nci", R, cw[:, 0])

    err = reprojection_error(R, t, obj[:, None], img[:, None])   # (N, ncand)
    err[bad] = np.inf
    best = err.argmin(axis=1)
    idx = np.arange(N)
    return R[idx, best], t[idx, best], np.isfinite(err[idx, best])


def _gauss_newton(G, rho, beta, iterations=_GN_ITERATIONS):
    """Gauss–Newton on r_p(β) = βᵀG_pβ − ρ_p for every candidate (paper §3.4).

    G (N, P, m, m), ρ (N, P), β (N, C, m).  A step is kept only where it lowers Σ r_p².
    """
    N, P, m, _ = G.shape
    Gf = G.reshape(N, P * m, m)

    def evaluate(b):
        """Residuals (N, C, P) and Jacobian (N, C, P, m) at b."""
        Gb = np.moveaxis((Gf @ np.swapaxes(b, 1, 2)).reshape(N, P, m, -1), -1, 1)  # G_p β
        return (Gb * b[:, :, None, :]).sum(-1) - rho[:, None], 2.0 * Gb

    r, J = evaluate(beta)
    cost = (r ** 2).sum(-1)
    for _ in range(iterations):
        step = _solve3(J, -r) if P == m == 3 else _normal_solve4(J, -r)
        trial = beta + step
        r_t, J_t = evaluate(trial)
        cost_t = (r_t ** 2).sum(-1)
        better = cost_t < cost                     # NaN compares False: keep the old β
        beta = np.where(better[..., None], trial, beta)
        r = np.where(better[..., None], r_t, r)
        J = np.where(better[..., None, None], J_t, J)
        cost = np.where(better, cost_t, cost)
    return beta


# ----------------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------------
def epnp(obj: np.ndarray, img: np.ndarray, *, planar_tol: float = 1e-6,
         collinear_tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose from n ≥ 4 point correspondences with the original EPnP (planar branch included).

    Parameters
    ----------
    obj : array (N, n, 3) or (n, 3)
        Object points [m] in any object frame (e.g. world, LED plane at z = 3.4 or z = 0).
        (n, 3) with a batched ``img`` is shared by all problems.
    img : array (N, n, 2) or (n, 2)
        Normalized image points u = (X_c/Z_c, Y_c/Z_c) [-].
    planar_tol : float, keyword-only
        Coplanarity threshold [-]: the points are treated as planar (3 control points) when the
        smallest singular value of the centred points is below ``planar_tol`` × the largest.
    collinear_tol : float, keyword-only
        Collinearity threshold [-] on the second singular value (such problems fail).

    Returns
    -------
    R : array (N, 3, 3) or (3, 3)
        Rotation object → camera [-] (X_c = R·X_o + t).  NaN where ``ok`` is False.
    t : array (N, 3) or (3,)
        Translation object → camera [m] (camera centre in the object frame is −Rᵀt).
    ok : array (N,) of bool, or bool
        False for fewer than 4 points, non-finite input, coincident or collinear object points,
        or when no candidate put all points in front of the camera.  Never raises for a single
        bad problem in a batch.

    Notes
    -----
    Minimum n = 4 for both planar and non-planar points (3 points give a P3P ambiguity that
    EPnP cannot resolve).  Cost is O(n) per problem; all problems of a batch are solved
    together with stacked numpy linear algebra.
    """
    obj, img, batched = as_batch(obj, img)
    N, n, _ = obj.shape
    R_out, t_out, ok = nan_pose(N)
    if n < EPNP_MIN_POINTS or N == 0:
        return finish(R_out, t_out, ok, batched)

    finite = np.isfinite(obj).all(axis=(1, 2)) & np.isfinite(img).all(axis=(1, 2))
    idx = np.flatnonzero(finite)
    if idx.size:
        o, m = obj[idx], img[idx]
        cen, s, Vh, U, good = point_shape(o, collinear_tol)
        planar = s[:, 2] < planar_tol * s[:, 0]
        for K, sel in ((3, good & planar), (4, good & ~planar)):
            if sel.any():
                R, t, k_ok = _epnp_group(o[sel], m[sel], cen[sel], s[sel], Vh[sel], U[sel], K)
                R_out[idx[sel]], t_out[idx[sel]], ok[idx[sel]] = R, t, k_ok
    return finish(R_out, t_out, ok, batched)
