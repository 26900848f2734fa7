"""OpenCV's PnP solvers, per problem: ``SOLVEPNP_IPPE`` (the independent reference of :mod:`.ippe`)
and ``SOLVEPNP_SQPNP`` (Terzakis & Lourakis 2020). Flags by name, never by number (OpenCV 5
renumbered them); contiguous arrays (OpenCV misreads strided views); K = I on normalized points."""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["opencv_ippe", "opencv_sqpnp"]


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


def opencv_sqpnp(X: np.ndarray, u: np.ndarray):
    """SQPnP per problem: R (N, 3, 3), t (N, 3) (NaN where OpenCV finds none)."""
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
