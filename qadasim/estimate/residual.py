"""Fits judged by their residual: does the model explain the data to the noise expected of it?

Every estimator ends with a residual: the image points' reprojection residual (PnP) or the
ratios' residual (room-aware fit). With independent Gaussian noise of standard deviation σ_i on
each of the n measured numbers, a correct model leaves Σ (r_i/σ_i)² ~ χ² with n − 6 degrees of
freedom (six pose parameters fitted). :func:`chi2_test` refuses a fit above the χ² quantile of
``FALSE_ALARM`` (1e-3): a correct fit is then flagged one time in a thousand, whatever n and σ.

Noise-free data (σ = 0) still leave numerical residuals (solver tolerances, the model's own
numerics), so a floor is added in quadrature to σ: the estimator states it (``PNP_FLOOR``,
``ROOM_FLOOR``). A model that differs from the one that made the data (a room model applied to
line-of-sight ratios, a receiver upside down) leaves residuals far above both and is flagged as
``poor_fit``, not reported ``ok`` at a pose metres off (issue 23.9).

With fewer numbers than parameters plus one (n ≤ 6) every pose fits exactly: nothing is tested.
"""
from __future__ import annotations

import numpy as np
from scipy.stats import chi2

__all__ = ["FALSE_ALARM", "PNP_FLOOR", "ROOM_FLOOR", "POOR_FIT", "chi2_limit", "chi2_test"]

#: probability that a correct fit is flagged [-]
FALSE_ALARM = 1e-3
#: the residual a noise-free PnP leaves in normalized image coordinates [-]: the solvers agree
#: with exact data to ~1e-13 (IPPE), LM to its tolerance; 1e-9 leaves them three decades
PNP_FLOOR = 1e-9
#: the residual a noise-free room-aware fit leaves in the ratios [-]: the fit of the hybrid
#: engine's own ratios ends at 2e-8 … 6e-8 (measured, four poses of aparicio2021-room; the
#: fit's tolerance); 1e-6 leaves them a factor 16
ROOM_FLOOR = 1e-6
#: the reason's prefix: a fit that the model does not explain
POOR_FIT = "poor_fit"


def chi2_limit(dof, false_alarm: float = FALSE_ALARM) -> np.ndarray:
    """The χ² value a correct fit with ``dof`` degrees of freedom exceeds with probability
    ``false_alarm`` (NaN where dof ≤ 0: nothing to test)."""
    dof = np.asarray(dof, float)
    with np.errstate(invalid="ignore"):
        return np.where(dof > 0, chi2.isf(false_alarm, np.maximum(dof, 1)), np.nan)


def chi2_test(r: np.ndarray, sigma, used: np.ndarray, floor: float, what: str, unit: float, unit_name: str,
              false_alarm: float = FALSE_ALARM, params: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """χ² test of residuals ``r`` (N, n) against the noise expected of them.

    ===========  ==============================================================
    r            (N, n) residuals of the measured numbers (NaN or masked where unused)
    sigma        their expected noise σ, broadcast to (N, n); inf: the number carries no information
                 (left out, one degree of freedom less); NaN: unknown (the problem is not tested)
    used         (N, n) bool: the numbers the fit used
    floor        added to σ in quadrature (the estimator's numerical floor)
    what         the residual's name in the reason (``"reprojection residual"``)
    unit         scale of the reason's numbers (1e-6 for µm), ``unit_name`` its name
    returns      (N,) bool poor fits, (N,) reasons (``""`` where the fit passes)
    ===========  ==============================================================
    """
    r = np.asarray(r, float)
    used = np.asarray(used, bool) & np.isfinite(r)
    s2 = np.broadcast_to(np.asarray(sigma, float), r.shape) ** 2 + floor ** 2
    used = used & ~np.isposinf(s2)        # σ = inf: a number that bounds nothing (a saturated ratio)
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.where(used, r * r / s2, 0.0)
    n = used.sum(axis=1)
    x2 = z2.sum(axis=1)
    lim = chi2_limit(n - params, false_alarm)
    known = ~np.any(used & np.isnan(s2), axis=1)        # a used number of unknown noise: no test
    bad = known & np.isfinite(lim) & ~(x2 <= lim)
    why = np.full(len(r), "", dtype=object)
    if bad.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            rms = np.sqrt(np.where(used, r * r, 0.0).sum(1) / np.maximum(n, 1))
            exp = np.sqrt(np.where(used, s2, 0.0).sum(1) / np.maximum(n, 1))
        u = f" {unit_name}" if unit_name else ""
        for i in np.flatnonzero(bad):
            why[i] = (f"{POOR_FIT}: {what} {rms[i] / unit:.3g}{u} is {rms[i] / exp[i]:.3g}× the expected "
                      f"noise {exp[i] / unit:.3g}{u} (χ² = {x2[i]:.3g} > {lim[i]:.3g} for {n[i] - params} "
                      f"degrees of freedom, false-alarm rate {false_alarm:g}): the model does not explain the data")
    return bad, why
