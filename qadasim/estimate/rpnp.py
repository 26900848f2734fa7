"""RPnP — the robust O(n) Perspective-n-Point solver of Li, Xu & Xie.

Reference
---------
S. Li, C. Xu, M. Xie, "A Robust O(n) Solution to the Perspective-n-Point Problem",
IEEE Transactions on Pattern Analysis and Machine Intelligence 34(7):1444–1450, 2012.

No maintained Python port exists; this follows the paper and the structure of the authors'
MATLAB code (``RPnP.m``), vectorised over a batch of independent problems:

1. Rotation axis: the pair (i1, i2) whose bearing vectors subtend the largest angle (the
   longest projected edge).  For n ≤ 64 all n(n−1)/2 pairs are examined (the MATLAB code
   draws n random pairs; the exhaustive search is deterministic and cheap at small n, and
   better: on the 4-LED square the random draw often misses the diagonal, which raises the
   1 µm-noise median error from ≈ 23 to ≈ 26 mm and the p90 from ≈ 62 to ≈ 92 mm); for
   larger n a deterministic O(n) two-pass search (farthest from the mean bearing, then
   farthest from that one).
2. A new object frame O_a: origin at the midpoint of P_i1 P_i2, x-axis along the edge.
3. The n−2 subsets {P_i1, P_i2, P_k} each give a P3P quartic f_k(x) in the common unknown
   x = d2/d1 − cos θ12 (depth ratio of the two axis points); the cost F = Σ f_k² is minimised
   through the real roots of its degree-7 derivative F' = 2 Σ f_k f_k' (companion-matrix
   eigenvalues, batched); local minima (F'' > 0) are kept and polished by Gauss–Newton on the
   residuals f_k(x) — companion roots are only eps^(1/3)-accurate at the near-triple root of F'
   that occurs when the camera is on the P3P danger cylinder of concyclic points (the four
   corners of a square, for example).
4. For each minimum, the camera-frame axis is known; the remaining rotation angle about it
   (c = cos θ, s = sin θ, not constrained to c² + s² = 1) and the translation follow from the
   2n linear projection equations (homogeneous least squares, smallest eigenvector of DᵀD).
5. Final linear step of the paper: the depths of all points are re-read from that pose, the
   camera-frame points are rebuilt along the measured bearing vectors and R, t come from the
   3-D alignment (Umeyama with scale, as the authors' ``calcampose``; the rotation by Horn's
   quaternion method, i.e. Kabsch with the proper-rotation fix, which — unlike the MATLAB
   code's sign(det H) test — stays correct for coplanar points, where det H ≈ 0).
6. The minimum with the smallest reprojection error ‖û − u‖_F / n is returned.

Works for planar and non-planar points.  n ≥ 4 is the intended use; n = 3 is accepted (a
single P3P subset) but then returns only one of up to four exact P3P solutions, which need
not be the true pose.

Conventions: normalized image coordinates u = (X_c/Z_c, Y_c/Z_c), X_c = R·X_o + t (OpenCV:
R, t map object frame → camera frame), Z_c > 0.
"""
from __future__ import annotations

import numpy as np

from .batch import as_batch, finish, guard_finite, nan_pose, point_shape, rotation_from_cov

__all__ = ["rpnp"]

#: Minimum number of correspondences accepted by :func:`rpnp` (see the module docstring).
RPNP_MIN_POINTS = 3

_POLISH_ITERATIONS = 30  # Gauss–Newton steps on the minimiser of F (linear rate 1/2 at worst)
_ALL_PAIRS_MAX_N = 64     # up to this n the rotation axis is searched over all pairs
_REAL_TOL = 1e-3          # |Im r| / max|Re r| below which a root of F' counts as real (MATLAB)


def _frame_from_axis(x):
    """Right-handed frame (…, 3, 3) with columns (x, y, z) for unit x, as in RPnP.m."""
    xx, xy, xz = x[..., 0], x[..., 1], x[..., 2]
    zero = np.zeros_like(xx)
    use_y = np.abs(xy) < np.abs(xz)            # x far from ŷ: z ∝ x × ŷ, else y ∝ ẑ × x
    z1 = np.stack([-xz, zero, xx], axis=-1)
    y2 = np.stack([-xy, xx, zero], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z1 = z1 / np.linalg.norm(z1, axis=-1, keepdims=True)
        y2 = y2 / np.linalg.norm(y2, axis=-1, keepdims=True)
    y1 = np.cross(z1, x)
    z2 = np.cross(x, y2)
    y = np.where(use_y[..., None], y1, y2)
    z = np.where(use_y[..., None], z1, z2)
    return np.stack([x, y, z], axis=-1)


def _polyval(c, x):
    """Horner evaluation of polynomials c (…, m) (highest power first) at x (…, k)."""
    out = np.zeros(np.broadcast_shapes(c.shape[:-1] + (1,), x.shape))
    for j in range(c.shape[-1]):
        out = out * x + c[..., j: j + 1]
    return out


def _polish_minimum(f, x, iterations=_POLISH_ITERATIONS):
    """Gauss–Newton on min_x Σ_k f_k(x)²; f (N, n, 5) quartic coefficients, x (N, C) starts.

    A step is kept only where it lowers the cost, so x never moves away from a minimum.
    """
    f = f[:, None]                                                 # (N, 1, n, 5)
    df = f[..., :4] * np.array([4.0, 3.0, 2.0, 1.0])

    def evaluate(x):
        return _polyval(f, x[..., None, None])[..., 0], _polyval(df, x[..., None, None])[..., 0]

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        fx, dfx = evaluate(x)
        cost = (fx ** 2).sum(-1)
        for _ in range(iterations):
            trial = x - (fx * dfx).sum(-1) / (dfx ** 2).sum(-1)
            ft, dft = evaluate(trial)
            cost_t = (ft ** 2).sum(-1)
            better = cost_t < cost
            x = np.where(better, trial, x)
            fx = np.where(better[..., None], ft, fx)
            dfx = np.where(better[..., None], dft, dfx)
            cost = np.where(better, cost_t, cost)
    return x


def _take(a, i):
    """a[b, i[b]] for a (N, n, …) and indices i (N,)."""
    return a[np.arange(a.shape[0]), i]


def _rpnp_core(obj, img):
    """RPnP for a batch of valid, non-collinear problems (N, n, 3), (N, n, 2)."""
    N, n, _ = obj.shape
    ar = np.arange(N)
    bear = np.concatenate([img, np.ones((N, n, 1))], axis=-1)
    bear /= np.linalg.norm(bear, axis=-1, keepdims=True)          # unit bearing vectors

    # 1. rotation axis: the pair of bearings with the smallest cosine
    if n <= _ALL_PAIRS_MAX_N:
        cosm = bear @ np.swapaxes(bear, 1, 2)
        cosm[:, np.arange(n), np.arange(n)] = np.inf
        i1, i2 = np.divmod(cosm.reshape(N, -1).argmin(axis=1), n)
    else:
        # O(n) and deterministic for large n: farthest from the mean bearing, then farthest
        # from that one (the MATLAB code samples n random pairs instead)
        i1 = np.einsum("nkx,nx->nk", bear, bear.mean(axis=1)).argmin(axis=1)
        cos1 = np.einsum("nkx,nx->nk", bear, _take(bear, i1))
        cos1[ar, i1] = np.inf
        i2 = cos1.argmin(axis=1)

    # 2. object frame O_a: origin at the edge midpoint, x along P_i1 → P_i2
    p1, p2 = _take(obj, i1), _take(obj, i2)
    p0 = 0.5 * (p1 + p2)
    with np.errstate(divide="ignore", invalid="ignore"):
        xa = (p2 - p0) / np.linalg.norm(p2 - p0, axis=-1, keepdims=True)
    Ro = _frame_from_axis(xa)
    XX = np.einsum("nki,nij->nkj", obj - p0[:, None], Ro)        # Roᵀ(P − p0), (N, n, 3)

    # 3. P3P quartics of the subsets {i1, i2, k} (getp3p of RPnP.m, vectorised over k)
    v1, v2 = _take(bear, i1), _take(bear, i2)
    cg1 = (v1 * v2).sum(-1)[:, None]
    sg1 = np.linalg.norm(np.cross(v1, v2), axis=-1)[:, None]     # sin via |×|: no cancellation
    cg2 = np.einsum("nkx,nx->nk", bear, v1)
    cg3 = np.einsum("nkx,nx->nk", bear, v2)
    sg2 = np.linalg.norm(np.cross(bear, v1[:, None]), axis=-1)
    X1, X2 = _take(XX, i1)[:, None], _take(XX, i2)[:, None]
    D1 = np.linalg.norm(X1 - X2, axis=-1)
    D2 = np.linalg.norm(XX - X1, axis=-1)
    D3 = np.linalg.norm(XX - X2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        A1 = (D2 / D1) ** 2
        A6 = (D3 ** 2 - D1 ** 2 - D2 ** 2) / (2.0 * D1 ** 2)
    A2 = A1 * sg1 ** 2 - sg2 ** 2
    A3 = cg2 * cg3 - cg1
    A4 = cg1 * cg3 - cg2
    A7 = 1.0 - cg1 ** 2 - cg2 ** 2 + cg1 * cg2 * cg3 + A6 * sg1 ** 2
    # f_k(x) = (A6 x² + A3 x + A7)² − (A1 x² + A2)(cg3 x + A4)²
    a = A6 ** 2 - A1 * cg3 ** 2
    b = 2.0 * (A3 * A6 - A1 * A4 * cg3)
    c = A3 ** 2 + 2.0 * A6 * A7 - A1 * A4 ** 2 - A2 * cg3 ** 2
    d = 2.0 * (A3 * A7 - A2 * A4 * cg3)
    e = A7 ** 2 - A2 * A4 ** 2
    use = np.ones((N, n), dtype=bool)
    use[ar, i1] = False
    use[ar, i2] = False
    # F'/2 = Σ f_k f_k', degree 7 (getpoly7)
    F7 = np.stack([4 * a * a, 7 * b * a, 6 * c * a + 3 * b * b, 5 * d * a + 5 * c * b,
                   4 * e * a + 4 * d * b + 2 * c * c, 3 * e * b + 3 * d * c,
                   2 * e * c + d * d, e * d], axis=-1)
    D7 = np.where(use[..., None], F7, 0.0).sum(axis=1)           # (N, 8)
    D6 = D7[:, :7] * np.arange(7, 0, -1)                           # F''/2

    # real roots of F' via the companion matrix (what np.roots does, batched)
    lead = D7[:, :1]
    scale = np.abs(D7).max(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        monic = D7[:, 1:] / np.where(np.abs(lead) > 1e-300 * scale, lead, np.nan)
    comp = np.zeros((N, 7, 7))
    comp[:, 0, :] = -monic
    comp[:, np.arange(1, 7), np.arange(6)] = 1.0
    comp, bad = guard_finite(comp)
    roots = np.linalg.eigvals(comp)                                # (N, 7) complex
    maxreal = np.abs(roots.real).max(axis=1, keepdims=True)
    is_real = np.abs(roots.imag) <= _REAL_TOL * maxreal
    tr = roots.real
    # local minima of F (F'' > 0).  The tolerance keeps minima where F'' ≈ 0: with concyclic
    # points (e.g. the 4 corners of a square) and the camera on the P3P danger cylinder every
    # f_k has a double root, so F' has a near-triple root whose F'' sign is rounding noise.
    with np.errstate(invalid="ignore", over="ignore"):
        f2 = _polyval(D6, tr)
        f2_mag = _polyval(np.abs(D6), np.abs(tr))
    cand = is_real & (f2 > -1e-8 * f2_mag) & ~bad[:, None]
    # polish each minimum by Gauss–Newton on the residuals f_k(x) (i.e. minimise F itself):
    # companion eigenvalues of a (near-)multiple root of F' are only eps^(1/3) accurate, while
    # the minimiser of F is determined to ~sqrt(eps)
    tr = _polish_minimum(np.where(use[..., None], np.stack([a, b, c, d, e], axis=-1), 0.0), tr)
    # 4. for each minimum (all 7 candidates, masked by `cand`): camera-frame axis, then
    #    (c, s, T) linearly
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = v2[:, None] * (cg1[:, :, None] + tr[..., None]) - v1[:, None]   # (N, C, 3)
        xc = xc / np.linalg.norm(xc, axis=-1, keepdims=True)
    Rx = _frame_from_axis(xc)                                      # (N, C, 3, 3)
    ex, ey, ez = Rx[..., 0], Rx[..., 1], Rx[..., 2]                # (N, C, 3)
    xi, yi, zi = (XX[:, None, :, j, None] for j in range(3))      # (N, 1, n, 1)
    # X_c = xi·ex + c·(yi·ey + zi·ez) + s·(yi·ez − zi·ey) + T
    Av = yi * ey[:, :, None] + zi * ez[:, :, None]                 # (N, C, n, 3)
    Bv = yi * ez[:, :, None] - zi * ey[:, :, None]
    Cv = xi * ex[:, :, None]
    u = img[:, None, :, 0]
    v = img[:, None, :, 1]
    one = np.ones_like(Av[..., 0])
    zero = np.zeros_like(one)
    rows_u = np.stack([Av[..., 0] - u * Av[..., 2], Bv[..., 0] - u * Bv[..., 2], one, zero,
                       -u * one, Cv[..., 0] - u * Cv[..., 2]], axis=-1)
    rows_v = np.stack([Av[..., 1] - v * Av[..., 2], Bv[..., 1] - v * Bv[..., 2], zero, one,
                       -v * one, Cv[..., 1] - v * Cv[..., 2]], axis=-1)
    D = np.concatenate([rows_u, rows_v], axis=2)                   # (N, C, 2n, 6)
    DtD, bad_d = guard_finite(np.swapaxes(D, -1, -2) @ D)
    _, W = np.linalg.eigh(DtD)
    with np.errstate(divide="ignore", invalid="ignore"):
        sol = W[..., :, 0] / W[..., 5:6, 0]                             # [c, s, Tx, Ty, Tz, 1]
    cs, sn, T = sol[..., 0, None, None], sol[..., 1, None, None], sol[..., None, 2:5]
    Xcs = Cv + cs * Av + sn * Bv + T                               # (N, C, n, 3)

    # 5. depths along the measured bearings, then 3-D alignment with scale (calcampose)
    Y = bear[:, None] * np.linalg.norm(Xcs, axis=-1, keepdims=True)
    Xw = obj[:, None]
    mx, my = Xw.mean(axis=2), Y.mean(axis=2)                       # (N, 1|C, 3)
    Xd, Yd = Xw - mx[:, :, None], Y - my[:, :, None]
    sig2 = (Xd ** 2).sum(axis=(-1, -2)) / n                        # (N, 1)
    Sxy = np.einsum("ncki,nckj->ncij", Yd, np.broadcast_to(Xd, Yd.shape)) / n
    R, trace_max = rotation_from_cov(Sxy)                         # = tr(D·S) of calcampose
    with np.errstate(divide="ignore", invalid="ignore"):
        scl = trace_max / sig2                                    # Umeyama scale
    t = my - scl[..., None] * np.einsum("ncij,ncj->nci", R, np.broadcast_to(mx, my.shape))

    # 6. smallest reprojection error ‖û − u‖_F / n among the minima
    Xc = np.einsum("ncij,nkj->ncki", R, obj) + t[:, :, None]
    z = Xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        res = np.sqrt(((Xc[..., :2] / z[..., None] - img[:, None]) ** 2).sum(axis=(-1, -2))) / n
    valid = cand & ~bad_d & np.isfinite(res) & (z > 0).all(axis=-1)
    res = np.where(valid, res, np.inf)
    best = res.argmin(axis=1)
    return R[ar, best], t[ar, best], np.isfinite(res[ar, best])


def rpnp(obj: np.ndarray, img: np.ndarray, *,
         collinear_tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose from n ≥ 4 (or 3, see Notes) point correspondences with RPnP (Li, Xu & Xie 2012).

    Parameters
    ----------
    obj : array (N, n, 3) or (n, 3)
        Object points [m] in any object frame; planar or non-planar.  (n, 3) with a batched
        ``img`` is shared by all problems.
    img : array (N, n, 2) or (n, 2)
        Normalized image points u = (X_c/Z_c, Y_c/Z_c) [-].
    collinear_tol : float, keyword-only
        Collinearity threshold [-]: problems whose centred object points have second singular
        value below ``collinear_tol`` × the largest fail.

    Returns
    -------
    R : array (N, 3, 3) or (3, 3)
        Rotation object → camera [-] (X_c = R·X_o + t).  NaN where ``ok`` is False.
    t : array (N, 3) or (3,)
        Translation object → camera [m] (camera centre in the object frame is −Rᵀt).
    ok : array (N,) of bool, or bool
        False for fewer than 3 points, non-finite input, coincident or collinear object points,
        or when no local minimum of the cost gives a pose with all points in front.  Never
        raises for a single bad problem in a batch.

    Notes
    -----
    n = 3 is accepted but ambiguous: the result is one of the (up to 4) exact P3P solutions.
    Use n ≥ 4 for a unique pose.  Cost is O(n) per problem (the exhaustive O(n²) search for
    the rotation axis is used only up to n = 64).  All problems of a batch, and all local
    minima of each, are solved together with stacked numpy linear algebra.
    """
    obj, img, batched = as_batch(obj, img)
    N, n, _ = obj.shape
    R_out, t_out, ok = nan_pose(N)
    if n < RPNP_MIN_POINTS or N == 0:
        return finish(R_out, t_out, ok, batched)

    finite = np.isfinite(obj).all(axis=(1, 2)) & np.isfinite(img).all(axis=(1, 2))
    idx = np.flatnonzero(finite)
    if idx.size:
        *_, good = point_shape(obj[idx], collinear_tol)
        idx = idx[good]
    if idx.size:
        R_out[idx], t_out[idx], ok[idx] = _rpnp_core(obj[idx], img[idx])
    return finish(R_out, t_out, ok, batched)
