"""PnP: receiver pose from LED positions and image points, behind one function.

=============  ==================================================================================
algorithm      method
=============  ==================================================================================
``ippe``       IPPE (Collins & Bartoli 2014), planar only (:mod:`.ippe`, batched; agrees with
               OpenCV's ``SOLVEPNP_IPPE`` to 1e-13 on noisy data and, unlike it, is exact on
               exact data); both solutions kept, the one with the lower reprojection error is
               returned, the other in ``alternative``
``epnp``       EPnP (Lepetit et al. 2009) with its planar branch (:mod:`.epnp`; OpenCV has none)
``rpnp``       RPnP (Li, Xu & Xie 2012), written from the paper (:mod:`.rpnp`)
``sqpnp``      OpenCV SQPnP (Terzakis & Lourakis 2020)
``lm``         maximum-likelihood pose: the best of IPPE/SQPnP refined by Levenberg–Marquardt
=============  ==================================================================================

Traps handled here (docs/conventions.md §4, measured on OpenCV 5): flags by name, never by number; the
solvers run in a frame where a coplanar LED set lies on z = 0 (OpenCV IPPE silently returns a
mirrored pose otherwise); everything is solved in normalized coordinates (x_r / h_ap) with K = I,
so OpenCV's absolute tolerances are meaningful; the image points are the virtual, non-inverted
ones of eq. (4).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import InputError
from ..geometry import euler_from_matrix
from .batch import solve_batch
from .epnp import epnp
from .ippe import ippe
from .rpnp import rpnp

__all__ = ["solve_pnp", "PnPResult", "refine_lm", "plane_frame", "opencv_ippe", "normalized_rms", "ALGORITHMS",
           "MIN_POINTS", "COLLINEAR_TOL", "COINCIDE_TOL"]

ALGORITHMS = ("ippe", "epnp", "rpnp", "sqpnp", "lm")
MIN_POINTS = {"ippe": 4, "epnp": 4, "rpnp": 4, "sqpnp": 3, "lm": 4}
_FLAT_TOL = 0.02  # out-of-plane / in-plane spread below which IPPE and EPnP solve on the best-fit plane
#: second / first singular value of the centred points below which they are collinear [-]
COLLINEAR_TOL = 1e-6
#: closest pair of image points, relative to their spread, below which two coincide [-]
COINCIDE_TOL = 1e-9


@dataclass
class PnPResult:
    """Pose estimates for N problems.

    ==================  ==========================================================
    poses               (N, 6) estimated poses [m, rad] (NaN where not ok)
    ok                  (N,) bool
    reason              (N,) str: ``"ok"`` or why the pose is undetermined
    reprojection_rms    (N,) RMS image-point residual on the sensor [m]
    alternative         (N, 6) IPPE's second solution [m, rad], else NaN
    ==================  ==========================================================
    """

    poses: np.ndarray
    ok: np.ndarray
    reason: np.ndarray
    reprojection_rms: np.ndarray
    algorithm: str
    alternative: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.alternative is None:
            self.alternative = np.full_like(self.poses, np.nan)


# --------------------------------------------------------------------------- frames
def plane_frame(obj: np.ndarray):
    """Per problem: centroid c (N, 3), rotation E (N, 3, 3) world→frame rows, and whether the set
    is (nearly) planar (N,): out-of-plane spread ≤ ``_FLAT_TOL`` of the in-plane spread.

    A slightly non-planar set (e.g. a believed LED map with a 1 cm error, Fig. 10 of the paper) is
    projected onto its best-fit plane for the planar solvers (IPPE, EPnP's planar branch, which is
    the well-conditioned one for 4 points); the others see the points as given.
    """
    c = obj.mean(axis=1)
    _, s, Vt = np.linalg.svd(obj - c[:, None], full_matrices=True)
    planar = s[:, -1] <= _FLAT_TOL * np.maximum(s[:, 0], 1e-300)
    E = Vt.copy()
    E[np.linalg.det(E) < 0, 2] *= -1  # right-handed
    return c, E, planar


def _to_body(Rcf: np.ndarray, tcf: np.ndarray, c: np.ndarray, E: np.ndarray):
    """Solver output in the plane frame (X_c = R X_f + t) → body→world rotation and position."""
    Rcw = Rcf @ E                                   # X_f = E (X_w − c)
    tcw = tcf - np.einsum("nij,nj->ni", Rcw, c)
    R = np.swapaxes(Rcw, -1, -2)
    t = -np.einsum("nij,nj->ni", R, tcw)
    return R, t


def _pose6(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, g = euler_from_matrix(R)
    return np.concatenate([t, np.stack([a, b, g], axis=-1)], axis=-1)


def _project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    Xc = np.einsum("nij,nkj->nki", R, X) + t[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return Xc[..., :2] / Xc[..., 2:3]


def normalized_rms(R, t, X, u) -> np.ndarray:
    """(N,) RMS reprojection residual in normalized image coordinates of poses X_c = R X + t [-]."""
    r = _project(R, t, X) - u
    return np.sqrt(np.mean(np.sum(r * r, axis=-1), axis=-1))


# --------------------------------------------------------------------------- OpenCV solvers
def _rodrigues(rvec) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def opencv_ippe(X: np.ndarray, u: np.ndarray):
    """OpenCV's ``SOLVEPNP_IPPE`` per problem: both solutions (N, 2, 3, 3), (N, 2, 3) (NaN if none).

    ``X`` (N, n, 3) on z = 0 of the plane frame, ``u`` (N, n, 2) normalized image points; the
    independent reference of :mod:`.ippe`."""
    X, u = np.ascontiguousarray(X), np.ascontiguousarray(u)  # OpenCV misreads strided views
    N = X.shape[0]
    R = np.full((N, 2, 3, 3), np.nan)
    t = np.full((N, 2, 3), np.nan)
    for i in range(N):
        try:
            n, rv, tv, _ = cv2.solvePnPGeneric(X[i], u[i], np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
        except cv2.error:
            continue
        for k in range(min(n, 2)):
            R[i, k] = _rodrigues(rv[k])
            t[i, k] = np.asarray(tv[k], float).ravel()
    return R, t


def _cv_sqpnp(X: np.ndarray, u: np.ndarray):
    X, u = np.ascontiguousarray(X), np.ascontiguousarray(u)
    N = X.shape[0]
    R = np.full((N, 3, 3), np.nan)
    t = np.full((N, 3), np.nan)
    for i in range(N):
        try:
            ok, rv, tv = cv2.solvePnP(X[i], u[i], np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
        except cv2.error:
            continue
        if ok:
            R[i], t[i] = _rodrigues(rv), np.asarray(tv, float).ravel()
    return R, t


# --------------------------------------------------------------------------- LM refinement
def _skew(w: np.ndarray) -> np.ndarray:
    Z = np.zeros(w.shape[:-1] + (3, 3))
    Z[..., 0, 1], Z[..., 0, 2], Z[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    return Z - np.swapaxes(Z, -1, -2)


def _expm_so3(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(th > 1e-12, np.sin(th) / th, 1.0)
        b = np.where(th > 1e-12, (1 - np.cos(th)) / th**2, 0.5)
    return np.eye(3) + a * K + b * (K @ K)


def refine_lm(R: np.ndarray, t: np.ndarray, X: np.ndarray, u: np.ndarray, iters: int = 30):
    """Batched Levenberg–Marquardt on the normalized reprojection error (maximum likelihood for
    isotropic Gaussian image noise).

    ============  ===================================================
    R, t          (N, 3, 3), (N, 3) initial camera-from-object pose
    X             (N, n, 3) object points [m]
    u             (N, n, 2) normalized image points [-]
    returns       refined R, t
    ============  ===================================================
    """
    R, t = R.copy(), t.copy()
    N, n = X.shape[:2]
    mu = np.full(N, 1e-3)

    def cost(R, t):
        r = _project(R, t, X) - u
        return np.sum(r * r, axis=(1, 2)), r

    c0, r = cost(R, t)
    for _ in range(iters):
        Xr = np.einsum("nij,nkj->nki", R, X)
        Xc = Xr + t[:, None]
        z = Xc[..., 2]
        dpi = np.zeros((N, n, 2, 3))
        dpi[..., 0, 0] = dpi[..., 1, 1] = 1 / z
        dpi[..., 0, 2] = -Xc[..., 0] / z**2
        dpi[..., 1, 2] = -Xc[..., 1] / z**2
        J = np.concatenate([-dpi @ _skew(Xr), dpi], axis=-1).reshape(N, 2 * n, 6)
        rf = r.reshape(N, 2 * n)
        H = np.einsum("nki,nkj->nij", J, J)
        g = np.einsum("nki,nk->ni", J, rf)
        Hd = H + mu[:, None, None] * (np.eye(6) * np.maximum(np.diagonal(H, axis1=1, axis2=2), 1e-12)[:, None])
        d = -solve_batch(Hd, g[..., None])[..., 0]      # NaN for a singular problem: its step is refused
        Rn = _expm_so3(d[:, :3]) @ R
        tn = t + d[:, 3:]
        c1, r1 = cost(Rn, tn)
        better = c1 < c0
        R[better], t[better], r[better], c0[better] = Rn[better], tn[better], r1[better], c1[better]
        mu = np.where(better, mu * 0.3, mu * 10)
        if np.all(np.abs(d) < 1e-15):
            break
    return R, t


# --------------------------------------------------------------------------- dispatch
def _solve_group(alg: str, X: np.ndarray, u: np.ndarray, planar: np.ndarray):
    """Solve one group of problems with the same visible-point count. Returns R, t (plane frame),
    the IPPE alternative and a per-problem failure reason ('' if fine)."""
    N = X.shape[0]
    Xflat = X.copy()
    Xflat[planar, :, 2] = 0.0  # exactly z = 0 for IPPE: OpenCV mirrors the pose otherwise
    alt_R = np.full((N, 3, 3), np.nan)
    alt_t = np.full((N, 3), np.nan)
    reason = np.full(N, "", dtype=object)
    if alg in ("ippe", "lm"):
        Rs, ts = ippe(Xflat[planar], u[planar]) if planar.any() else (np.zeros((0, 2, 3, 3)), np.zeros((0, 2, 3)))
        R = np.full((N, 3, 3), np.nan)
        t = np.full((N, 3), np.nan)
        if planar.any():
            e = np.stack([normalized_rms(Rs[:, k], ts[:, k], Xflat[planar], u[planar]) for k in range(2)], axis=1)
            e = np.where(np.isfinite(e), e, np.inf)
            best = np.argmin(e, axis=1)
            ii = np.arange(len(best))
            idx = np.flatnonzero(planar)
            R[idx], t[idx] = Rs[ii, best], ts[ii, best]
            alt_R[idx], alt_t[idx] = Rs[ii, 1 - best], ts[ii, 1 - best]
        if alg == "ippe":
            reason[~planar] = "ippe needs coplanar LEDs (use epnp, rpnp, sqpnp or lm)"
        else:
            # SQPnP starts the non-planar problems, and those where IPPE found nothing (it does
            # at a few symmetric poses on exact data, e.g. (1, 0, 0) m at γ = 120°)
            redo = ~planar | ~np.all(np.isfinite(t), axis=1)
            if redo.any():
                R[redo], t[redo] = _cv_sqpnp(X[redo], u[redo])
            ok = np.all(np.isfinite(t), axis=1)
            R[ok], t[ok] = refine_lm(R[ok], t[ok], X[ok], u[ok])
        return R, t, alt_R, alt_t, reason
    if alg == "sqpnp":
        R, t = _cv_sqpnp(X, u)
    elif alg == "epnp":
        R, t, _ = epnp(np.where(planar[:, None, None], Xflat, X), u)
    elif alg == "rpnp":
        R, t, _ = rpnp(X, u)
    else:
        raise InputError(f"algorithm: unknown {alg!r}; choose one of {', '.join(ALGORITHMS)}")
    return R, t, alt_R, alt_t, reason


def _degenerate(X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Per problem, why its points determine no pose ('' when they may): LEDs or image points
    that coincide or lie on a line. ``X`` (N, n, 3) [m], ``u`` (N, n, 2) normalized [-]."""
    N, n = u.shape[:2]
    why = np.full(N, "", dtype=object)
    sx = np.linalg.svd(X - X.mean(1, keepdims=True), compute_uv=False)            # (N, 3)
    why[sx[:, 1] <= COLLINEAR_TOL * np.maximum(sx[:, 0], 1e-300)] = "collinear LEDs"
    du = u - u.mean(1, keepdims=True)
    su = np.linalg.svd(du, compute_uv=False)                                        # (N, 2)
    d = np.linalg.norm(u[:, :, None] - u[:, None], axis=-1) + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    scale = np.maximum(su[:, 0], 1e-300)
    coincide = d.min(axis=(1, 2)) <= COINCIDE_TOL * scale
    line = su[:, 1] <= COLLINEAR_TOL * scale
    why[(why == "") & (su[:, 0] <= 1e-12)] = "degenerate image points (all coincide)"
    why[(why == "") & coincide] = "degenerate image points (two coincide)"
    why[(why == "") & line] = "collinear image points"
    return why


def solve_pnp(points, image_points, h_ap: float, algorithm: str = "ippe", mask=None,
              refine: bool = False, max_rms=None, bounds=None, max_image: float | None = None) -> PnPResult:
    """Estimate receiver poses, one outcome per problem (a degenerate problem never fails the batch).

    ============  ==========================================================================
    points        (L, 3) or (N, L, 3) LED positions, world frame [m]
    image_points  (N, L, 2) image points, eq. (4) convention (virtual, non-inverted) [m]
    h_ap          focal length of eq. (6) [m]
    algorithm     one of :data:`ALGORITHMS`
    mask          (N, L) bool, LEDs to use (default: all with finite image points)
    refine        polish any solver's result with :func:`refine_lm`
    max_rms       largest accepted RMS reprojection residual on the sensor [m], scalar or (N,)
                  (default: no limit)
    bounds        ``(lo, hi)``, each (3,): the plausible volume of the receiver [m] (default: any)
    max_image     largest |x_r| the sensor can produce [m] (default: any)
    returns       :class:`PnPResult`
    ============  ==========================================================================

    A pose is ``ok`` only when all of these hold; otherwise ``ok = False``, the pose is NaN and
    ``reason`` says which failed, in this order:

    1. enough points (:data:`MIN_POINTS`): ``too few points (k < n for alg)``;
    2. every image point within ``max_image``: ``image points outside the sensor's field of view``;
    3. points in general position (:func:`_degenerate`): ``collinear LEDs``, ``collinear image
       points``, ``degenerate image points (two coincide | all coincide)``;
    4. a finite solution: ``<alg> found no solution``;
    5. every LED in front of the receiver: ``solution puts LEDs behind the receiver``;
    6. the RMS reprojection residual ≤ ``max_rms``: ``reprojection error … above …``;
    7. the position inside ``bounds``: ``position outside the plausible volume``.
    """
    if algorithm not in ALGORITHMS:
        raise InputError(f"algorithm: unknown {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    img = np.asarray(image_points, float)
    if img.ndim == 2:
        img = img[None]
    N, L = img.shape[:2]
    P = np.broadcast_to(np.asarray(points, float), (N, L, 3))
    m = np.all(np.isfinite(img), axis=-1) & np.all(np.isfinite(P), axis=-1)
    if mask is not None:
        m &= np.asarray(mask, bool)
    u = img / h_ap
    poses = np.full((N, 6), np.nan)
    alt = np.full((N, 6), np.nan)
    rms = np.full(N, np.nan)
    reason = np.full(N, "", dtype=object)
    need = MIN_POINTS[algorithm]
    lim = np.broadcast_to(np.inf if max_rms is None else np.asarray(max_rms, float), (N,))
    if algorithm == "ippe" and np.asarray(points).ndim == 2 and len(points) >= 4:
        _, _, planar = plane_frame(np.asarray(points, float)[None])
        if not planar[0]:
            raise InputError("algorithm: 'ippe' needs coplanar LEDs (within 2 % of their spread); "
                             "use epnp, rpnp, sqpnp or lm")
    for pattern in np.unique(m, axis=0):
        sel = np.flatnonzero(np.all(m == pattern, axis=1))
        k = int(pattern.sum())
        if k < need:
            reason[sel] = f"too few points ({k} < {need} for {algorithm})"
            continue
        X = P[sel][:, pattern]
        uu = u[sel][:, pattern]
        pre = _degenerate(X, uu)
        if max_image is not None:
            far = np.max(np.abs(img[sel][:, pattern]), axis=(1, 2))
            pre = np.where(far > max_image, "image points outside the sensor's field of view (|x_r| up to "
                           + np.char.mod("%.3g", far * 1e3).astype(object) + f" mm > {max_image * 1e3:.3g} mm)",
                           pre)
        if np.all(pre != ""):
            reason[sel] = pre
            continue
        live = pre == ""
        sel_l, X, uu = sel[live], X[live], uu[live]
        reason[sel[~live]] = pre[~live]
        c, E, planar = plane_frame(X)
        Xf = np.einsum("nij,nkj->nki", E, X - c[:, None])
        with np.errstate(all="ignore"):   # degenerate problems give NaN, caught below
            R, t, aR, at, why = _solve_group(algorithm, Xf, uu, planar)
            fin = np.all(np.isfinite(t), axis=1) & np.all(np.isfinite(R), axis=(1, 2))
            if refine and algorithm != "lm" and fin.any():
                R[fin], t[fin] = refine_lm(R[fin], t[fin], Xf[fin], uu[fin])
                fin = np.all(np.isfinite(t), axis=1) & np.all(np.isfinite(R), axis=(1, 2))
            Xc = np.einsum("nij,nkj->nki", np.nan_to_num(R), Xf) + np.nan_to_num(t)[:, None]
            front = np.all(Xc[..., 2] > 0, axis=1)
            e = np.full(len(sel_l), np.nan)
            e[fin] = h_ap * normalized_rms(R[fin], t[fin], Xf[fin], uu[fin])
        why = np.where((why == "") & ~fin, f"{algorithm} found no solution", why)
        why = np.where((why == "") & ~front, "solution puts LEDs behind the receiver", why)
        high = ~(e <= lim[sel_l])
        why = np.where((why == "") & high, "reprojection error " + np.char.mod("%.3g", e * 1e6).astype(object)
                       + " µm above the limit " + np.char.mod("%.3g", lim[sel_l] * 1e6).astype(object) + " µm",
                       why)
        g = np.flatnonzero(why == "")
        if g.size:
            Rb, tb = _to_body(R[g], t[g], c[g], E[g])
            p6 = _pose6(Rb, tb)
            if bounds is not None:
                lo, hi = (np.asarray(b, float) for b in bounds)
                out = ~np.all((p6[:, :3] >= lo) & (p6[:, :3] <= hi), axis=1)
                why[g[out]] = "position outside the plausible volume"
                keep = ~out
                g, p6, Rb = g[keep], p6[keep], Rb[keep]
            poses[sel_l[g]] = p6
            rms[sel_l[g]] = e[g]
            fa = np.all(np.isfinite(at[g]), axis=1)
            if fa.any():
                Ra, ta = _to_body(aR[g][fa], at[g][fa], c[g][fa], E[g][fa])
                alt[sel_l[g][fa]] = _pose6(Ra, ta)
        why[g] = "ok"
        reason[sel_l] = why
    ok = reason == "ok"
    return PnPResult(poses=poses, ok=ok, reason=reason, reprojection_rms=rms, algorithm=algorithm,
                     alternative=alt)
