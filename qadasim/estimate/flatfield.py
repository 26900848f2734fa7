"""Flat-field calibration of a QADA's quadrant gains from known poses.

At a known pose the sensor model gives each LED's quadrant fractions f_j (the light on quadrant j
over the light on the diode); a receiver whose quadrant gains are g_j measures

    p_x = Σ_j h_x,j g_j f_j / Σ_j g_j f_j,   p_y likewise (h_x = (1, −1, −1, 1), h_y = (1, 1, −1, −1)),

so every row gives two equations Σ_j g_j f_j (p − h_j) = 0, linear and homogeneous in g. With the
gains' mean fixed at 1 (only their ratios are observable: a common factor is the TIA gain),
g_4 = 4 − g_1 − g_2 − g_3 and the rest is ordinary least squares with standard errors σ̂² (MᵀM)⁻¹.
The measured ratios carry the noise, so the fit is errors-in-variables; at the SNRs where a pose
is found at all the bias is of order σ_p², far below the standard errors. Rows with |p| ≥
``p_max`` (a spot leaving the diode) are left out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["FlatFieldFit", "fit_quadrant_gains"]

_H = np.array([[1.0, -1, -1, 1], [1.0, 1, -1, -1]])


@dataclass(frozen=True)
class FlatFieldFit:
    """Quadrant gains relative to their mean, their standard errors, the ratio residual RMS and
    the rows used."""

    gains: tuple[float, float, float, float]
    stderr: tuple[float, float, float, float]
    residual_rms: float
    n_used: int
    n_total: int

    def as_dict(self) -> dict:
        return {"quadrant_gains": list(self.gains), "quadrant_gains_stderr": list(self.stderr),
                "residual_rms": self.residual_rms, "n_used": self.n_used, "n_total": self.n_total}


def fit_quadrant_gains(fractions: np.ndarray, px: np.ndarray, py: np.ndarray, p_max: float = 0.95) -> FlatFieldFit:
    """Gains from ``fractions`` (N, 4) at the known poses and the measured ``px``, ``py`` (N,)."""
    f = np.asarray(fractions, float)
    p = np.stack([np.asarray(px, float), np.asarray(py, float)], -1)                  # (N, 2)
    use = np.isfinite(p).all(-1) & np.isfinite(f).all(-1) & (np.abs(p) < p_max).all(-1)
    n = int(use.sum())
    if n < 3:
        raise InputError(f"flat field: {n} usable rows (finite, |p| < {p_max}); the four gains need at least 3")
    A = (f[use, None, :] * (p[use, :, None] - _H[None])).reshape(-1, 4)               # (2n, 4)
    M = A[:, :3] - A[:, 3:]
    b = -4.0 * A[:, 3]
    x, *_ = np.linalg.lstsq(M, b, rcond=None)
    r = M @ x - b
    dof = max(len(b) - 3, 1)
    s2 = float(r @ r) / dof
    cov3 = s2 * np.linalg.pinv(M.T @ M)
    J = np.vstack([np.eye(3), -np.ones((1, 3))])                                       # g = J x + (0, 0, 0, 4)
    cov = J @ cov3 @ J.T
    g = np.r_[x, 4.0 - x.sum()]
    if np.linalg.cond(M) > 1e8:
        raise InputError("flat field: the known poses do not determine the four gains (spots on too few "
                         "quadrants); spread the poses so that each LED's spot visits every quadrant")
    return FlatFieldFit(gains=tuple(float(v) for v in g), stderr=tuple(float(v) for v in np.sqrt(np.diag(cov))),
                        residual_rms=float(np.sqrt(np.mean(r ** 2))), n_used=n, n_total=len(p))
