"""PnP: receiver pose from LED positions and image points, behind one function.

:func:`solve_pnp` runs any solver of the table in :mod:`.solvers` (``ippe``, ``epnp``, ``rpnp``,
``sqpnp``, ``lm``, or one added with :func:`~qadasim.estimate.solvers.register_solver`) and
judges every outcome the same way (its docstring). IPPE (:mod:`.ippe`, batched) agrees with
OpenCV's ``SOLVEPNP_IPPE`` to 1e-13 on noisy data and, unlike it, is exact on exact data; both
its solutions are kept, the other one in ``alternative``.

Traps handled here (docs/conventions.md §4, measured on OpenCV 5): flags by name, never by number; the
solvers run in a frame where a coplanar LED set lies on z = 0 (OpenCV IPPE silently returns a
mirrored pose otherwise); everything is solved in normalized coordinates (x_r / h_ap) with K = I,
so OpenCV's absolute tolerances are meaningful; the image points are the virtual, non-inverted
ones of eq. (4).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..geometry import euler_from_matrix
from .lm import normalized_rms, project, refine_lm
from .opencv import opencv_ippe
from .residual import FALSE_ALARM, PNP_FLOOR, chi2_test
from .solvers import get_solver, solver_names

__all__ = ["solve_pnp", "PnPResult", "refine_lm", "plane_frame", "opencv_ippe", "normalized_rms", "solver_names",
           "COLLINEAR_TOL", "COINCIDE_TOL", "FLAT_TOL", "check_planar"]

FLAT_TOL = 0.02  # out-of-plane / in-plane spread below which IPPE and EPnP solve on the best-fit plane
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
    is (nearly) planar (N,): out-of-plane spread ≤ ``FLAT_TOL`` of the in-plane spread.

    A slightly non-planar set (e.g. a believed LED map with a 1 cm error, Fig. 10 of the paper) is
    projected onto its best-fit plane for the planar solvers (IPPE, EPnP's planar branch, which is
    the well-conditioned one for 4 points); the others see the points as given.
    """
    c = obj.mean(axis=1)
    _, s, Vt = np.linalg.svd(obj - c[:, None], full_matrices=True)
    planar = s[:, -1] <= FLAT_TOL * np.maximum(s[:, 0], 1e-300)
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


def check_planar(algorithm: str, points: np.ndarray) -> None:
    """InputError when ``algorithm`` needs coplanar LEDs and the (L, 3) set ``points`` [m] is not."""
    if get_solver(algorithm).planar == "required" and len(points) >= 4 and not plane_frame(np.asarray(points, float)[None])[2][0]:
        raise InputError(f"algorithm: {algorithm!r} needs coplanar LEDs (within {FLAT_TOL:.0%} of their spread); "
                         f"use one of {', '.join(n for n in solver_names() if get_solver(n).planar != 'required')}")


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


def _per_coordinate(sigma, N: int, L: int) -> np.ndarray:
    """``sigma`` (scalar, (N,), (N, L) or (N, L, 2)) as an array that broadcasts to (N, L, 2)."""
    s = np.asarray(sigma, float)
    if s.ndim == 1:
        s = s[:, None, None]
    elif s.ndim == 2:
        s = s[..., None]
    if s.ndim > 3 or not np.all(np.isnan(s) | (s >= 0)):     # NaN: unknown; inf: no information
        raise InputError(f"sigma: expected noise ≥ 0 (NaN: unknown) of shape (), (N,), (N, L) or (N, L, 2), "
                         f"got {np.shape(sigma)}")
    return s


def solve_pnp(points, image_points, h_ap: float, algorithm: str = "ippe", mask=None,
              refine: bool = False, max_rms=None, bounds=None, max_image: float | None = None,
              sigma=None, false_alarm: float = FALSE_ALARM) -> PnPResult:
    """Estimate receiver poses, one outcome per problem (a degenerate problem never fails the batch).

    ============  ==========================================================================
    points        (L, 3) or (N, L, 3) LED positions, world frame [m]
    image_points  (N, L, 2) image points, eq. (4) convention (virtual, non-inverted) [m]
    h_ap          focal length of eq. (6) [m]
    algorithm     a solver's name (:func:`~qadasim.estimate.solvers.solver_names`)
    mask          (N, L) bool, LEDs to use (default: all with finite image points)
    refine        polish any solver's result with :func:`refine_lm`
    max_rms       largest accepted RMS reprojection residual on the sensor [m], scalar or (N,)
                  (default: no limit)
    bounds        ``(lo, hi)``, each (3,): the plausible volume of the receiver [m] (default: any)
    max_image     largest |x_r| the sensor can produce [m] (default: any)
    sigma         expected noise of each image point coordinate on the sensor [m]: scalar, (N,),
                  (N, L) or (N, L, 2); 0 for noise-free data, inf for a coordinate that says
                  nothing (a saturated ratio), NaN unknown (default None: no residual test)
    false_alarm   probability that a correct pose fails the residual test [-]
    returns       :class:`PnPResult`
    ============  ==========================================================================

    A pose is ``ok`` only when all of these hold; otherwise ``ok = False``, the pose is NaN and
    ``reason`` says which failed, in this order:

    1. enough points (the solver's ``min_points``): ``too few points (k < n for alg)``;
    2. every image point within ``max_image``: ``image points outside the sensor's field of view``;
    3. points in general position (:func:`_degenerate`): ``collinear LEDs``, ``collinear image
       points``, ``degenerate image points (two coincide | all coincide)``;
    4. a finite solution: ``<alg> found no solution``;
    5. every LED in front of the receiver: ``solution puts LEDs behind the receiver``;
    6. the RMS reprojection residual ≤ ``max_rms``: ``reprojection error … above …``;
    7. with ``sigma``: the residual explained by the noise (:func:`~.residual.chi2_test` at the
       maximum-likelihood pose, σ with ``PNP_FLOOR``·h_ap added in quadrature, 2k − 6 degrees of
       freedom for k points; :func:`~.imagepoints.image_sigma` gives σ from the ratios' noise):
       ``poor_fit: reprojection residual … is …× the expected noise …``;
    8. the position inside ``bounds``: ``position outside the plausible volume``.
    """
    solver = get_solver(algorithm)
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
    need = solver.min_points
    lim = np.broadcast_to(np.inf if max_rms is None else np.asarray(max_rms, float), (N,))
    sig = None if sigma is None else np.broadcast_to(_per_coordinate(sigma, N, L), (N, L, 2))
    if np.asarray(points).ndim == 2:
        check_planar(algorithm, points)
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
            R, t, aR, at, why = solver.solve(Xf, uu, planar)
            fin = np.all(np.isfinite(t), axis=1) & np.all(np.isfinite(R), axis=(1, 2))
            if refine and not solver.refined and fin.any():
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
        if sig is not None and fin.any():
            with np.errstate(all="ignore"):
                # judged at the maximum-likelihood pose: a closed-form solver's own residual is larger
                # than the noise explains even where the model holds (IPPE, EPnP: 5× the false alarms)
                # than the noise explains even where the model holds (IPPE, EPnP: 5× the false alarms),
                # weighted by 1/σ²: a saturated coordinate (σ = inf) must not pull the pose either
                s = sig[sel_l[fin]][:, pattern]
                w = 1.0 / (s * s + (PNP_FLOOR * h_ap) ** 2)
                w = np.where(np.isnan(w), 1.0, w) * h_ap ** 2
                Rm, tm = refine_lm(R[fin], t[fin], Xf[fin], uu[fin], weights=w)
                r = h_ap * (project(Rm, tm, Xf[fin]) - uu[fin])                  # (n, k, 2) on the sensor [m]
            r = r.reshape(len(r), -1)
            s = s.reshape(r.shape)
            poor, txt = chi2_test(r, s, np.ones(r.shape, bool), PNP_FLOOR * h_ap, "reprojection residual", 1e-6, "µm",
                                  false_alarm)
            w = np.flatnonzero(fin)
            why[w] = np.where((why[w] == "") & poor, txt, why[w])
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
