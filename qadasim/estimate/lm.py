"""Levenberg–Marquardt refinement of a pose on the normalized reprojection error, and that error.

Maximum likelihood for isotropic Gaussian image noise: the last stage of the ``lm`` solver
(:mod:`.solvers`) and ``refine=True`` of :func:`~qadasim.estimate.pnp.solve_pnp`. Poses are
camera-from-object (X_c = R X + t); points are in normalized image coordinates (x_r / h_ap).
"""
from __future__ import annotations

import numpy as np

from .batch import solve_batch

__all__ = ["project", "normalized_rms", "refine_lm"]


def project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Normalized image points (N, n, 2) of object points X (N, n, 3) at poses R, t [-]."""
    Xc = np.einsum("nij,nkj->nki", R, X) + t[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return Xc[..., :2] / Xc[..., 2:3]


def normalized_rms(R, t, X, u) -> np.ndarray:
    """(N,) RMS reprojection residual in normalized image coordinates of poses X_c = R X + t [-]."""
    r = project(R, t, X) - u
    return np.sqrt(np.mean(np.sum(r * r, axis=-1), axis=-1))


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


def refine_lm(R: np.ndarray, t: np.ndarray, X: np.ndarray, u: np.ndarray, iters: int = 30, weights=None):
    """Batched Levenberg–Marquardt on the normalized reprojection error (maximum likelihood for
    isotropic Gaussian image noise, or for independent noise of variance 1/``weights``).

    ============  ===================================================
    R, t          (N, 3, 3), (N, 3) initial camera-from-object pose
    X             (N, n, 3) object points [m]
    u             (N, n, 2) normalized image points [-]
    weights       (N, n, 2) 1/σ² per coordinate (0: left out), default all equal
    returns       refined R, t
    ============  ===================================================
    """
    R, t = R.copy(), t.copy()
    N, n = X.shape[:2]
    mu = np.full(N, 1e-3)
    sw = None if weights is None else np.sqrt(np.broadcast_to(np.asarray(weights, float), (N, n, 2)))

    def cost(R, t):
        r = project(R, t, X) - u
        if sw is not None:
            r = r * sw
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
        J = np.concatenate([-dpi @ _skew(Xr), dpi], axis=-1)
        if sw is not None:
            J = J * sw[..., None]
        J = J.reshape(N, 2 * n, 6)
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
