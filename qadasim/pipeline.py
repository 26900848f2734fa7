"""The end-to-end path for a batch of poses: render → ratios → image points → PnP → errors.

``locate`` is the noise-free path (ratios read straight from the rendered powers); ``estimate``
puts the time-domain CDMA signal chain in between, with noise realizations that reuse one render.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .channel import STATUS, ChannelResponse
from .config import QADA, Scene, load_scene
from .engines import render
from .estimate.imagepoints import eq3, exact_inverse
from .estimate.pnp import solve_pnp
from .geometry import POSE_COLUMNS, as_poses, pose_errors
from .signal import measure
from .signal.chain import REASONS

__all__ = ["image_points", "solve", "locate", "estimate", "Estimate", "summarize", "INVERSES"]

INVERSES = ("eq3", "exact")


def image_points(scene: Scene, px: np.ndarray, py: np.ndarray, inverse: str = "eq3") -> tuple[np.ndarray, np.ndarray]:
    """Image points (..., 2) [m] from ratios, by eq. (3) or the exact inverse of the analytic model.

    Returns the points and a bool mask of the ones that are determined.
    """
    if inverse == "eq3":
        xr = eq3(px, py, scene.calibration)
        return xr, np.all(np.isfinite(xr), axis=-1)
    if inverse == "exact":
        if not isinstance(scene.receiver, QADA):
            raise ValueError("inverse: 'exact' needs a QADA receiver")
        return exact_inverse(px, py, scene.receiver, scene.calibration)
    raise ValueError(f"inverse: unknown {inverse!r}; choose one of {INVERSES}")


@dataclass
class Estimate:
    """Pose estimates for P poses × R realizations.

    ============  ===============================================================
    truth         (P, 6) true poses [m, rad]
    poses         (P, R, 6) estimates [m, rad], NaN where not ok
    ok            (P, R) bool
    reason        (P, R) str, ``"ok"`` or why no pose was produced
    errors        dict of (P, R) arrays from :func:`qadasim.geometry.pose_errors`
    detected      (P, R, L) LEDs detected (signal chain) or rendered ok (noise-free)
    image_points  (P, R, L, 2) [m]
    ============  ===============================================================
    """

    truth: np.ndarray
    poses: np.ndarray
    ok: np.ndarray
    reason: np.ndarray
    errors: dict[str, np.ndarray]
    detected: np.ndarray
    image_points: np.ndarray
    reprojection_rms: np.ndarray
    algorithm: str
    response: ChannelResponse | None = None
    meta: dict[str, Any] = field(default_factory=dict)


def _solve(scene: Scene, truth: np.ndarray, xr: np.ndarray, valid: np.ndarray, algorithm: str,
           reasons_in: np.ndarray | None = None, led_positions: np.ndarray | None = None) -> dict:
    P, R, L = xr.shape[:3]
    pts = scene.led_positions if led_positions is None else led_positions
    pts = np.broadcast_to(pts, (P, R, L, 3)).reshape(P * R, L, 3)
    res = solve_pnp(pts, xr.reshape(P * R, L, 2), scene.calibration.height, algorithm,
                    mask=valid.reshape(P * R, L))
    est = res.poses.reshape(P, R, 6)
    err = pose_errors(est.reshape(-1, 6), np.repeat(truth, R, axis=0))
    reason = res.reason.reshape(P, R).astype(object)
    if reasons_in is not None:  # say why LEDs were missing, not just that points were too few
        missing = ~res.ok.reshape(P, R) & (reasons_in != "")
        reason = np.where(missing, reasons_in + "; " + reason, reason)
    return dict(poses=est, ok=res.ok.reshape(P, R), reason=reason,
                errors={k: v.reshape(P, R) for k, v in err.items()},
                reprojection_rms=res.reprojection_rms.reshape(P, R))


def solve(scene: Scene, image_points: np.ndarray, valid: np.ndarray, algorithm: str = "ippe",
          truth: np.ndarray | None = None, led_positions: np.ndarray | None = None) -> Estimate:
    """PnP on image points with the scene's LEDs and calibration (h_ap).

    ==============  ==================================================================
    image_points    (P, L, 2) or (P, R, L, 2) image points, eq. (4) convention [m]
    valid           (P, L) or (P, R, L) bool: the points to use
    algorithm       a PnP algorithm (:data:`qadasim.estimate.pnp.ALGORITHMS`)
    truth           (P, 6) true poses for the errors [m, rad] (default: none, errors NaN)
    led_positions   (P, R, L, 3) LED positions the solver believes [m] (default: the scene's)
    returns         :class:`Estimate` with R = 1 for (P, L, 2) input
    ==============  ==================================================================
    """
    xr = np.asarray(image_points, float)
    valid = np.asarray(valid, bool)
    if xr.ndim == 3:
        xr, valid = xr[:, None], valid[:, None]
    P = xr.shape[0]
    truth = np.full((P, 6), np.nan) if truth is None else as_poses(truth)
    out = _solve(scene, truth, xr, valid, algorithm, None, led_positions)
    return Estimate(truth=truth, detected=valid, image_points=xr, algorithm=algorithm, **out)


def _led_reasons(scene: Scene, codes: np.ndarray, names: dict[int, str]) -> np.ndarray:
    """Per (…, L) code array → per-(…) string 'L1 behind, L3 undetected' ('' when all fine)."""
    ids = scene.led_ids
    flat = codes.reshape(-1, codes.shape[-1])
    out = np.array([", ".join(f"{ids[k]} {names[int(c)]}" for k, c in enumerate(row) if c != 0)
                    for row in flat], dtype=object)
    return out.reshape(codes.shape[:-1])


def locate(scene, poses, engine: str = "analytic", algorithm: str = "ippe", inverse: str = "eq3",
           response: ChannelResponse | None = None, **render_options) -> Estimate:
    """Noise-free end-to-end estimate for each pose (R = 1)."""
    scene = load_scene(scene)
    truth = as_poses(poses)
    resp = response if response is not None else render(scene, truth, engine=engine, **render_options)
    px, py = resp.ratios()
    xr, valid = image_points(scene, px, py, inverse)
    valid &= resp.ok
    why = _led_reasons(scene, resp.status, STATUS)[:, None]
    out = _solve(scene, truth, xr[:, None], valid[:, None], algorithm, why)
    return Estimate(truth=truth, detected=resp.ok[:, None], image_points=xr[:, None], algorithm=algorithm,
                    response=resp, meta={"engine": resp.engine, "inverse": inverse, "noise": "none"}, **out)


def estimate(scene, poses, engine: str = "analytic", algorithm: str | list[str] = "ippe", inverse: str = "eq3",
             realizations: int = 50, seed: int = 0, snr_db: float | None = None, noise: str | None = None,
             ratio_rule: str | None = None, pose_ids=None, response: ChannelResponse | None = None,
             led_positions: np.ndarray | None = None, snr_reference: str | None = None, **render_options):
    """Estimate with the CDMA signal chain: ``realizations`` noise draws per pose on one render.

    ============== ==================================================================
    scene          Scene or path
    poses          (P, 6) true poses [m, rad]
    algorithm      a PnP algorithm, or a list of them (one measurement feeds all)
    inverse        ``"eq3"`` or ``"exact"`` (ratios → image points)
    realizations   noise realizations per pose
    seed           noise seed; with ``pose_ids`` (global pose indices) results do not depend
                   on how poses are batched
    snr_db, noise  override the scene's noise settings (and ``snr_reference``, what the SNR is
                   measured on: :mod:`qadasim.signal.noise`)
    led_positions  (P, R, L, 3) [m]: the LED positions the solver believes (perturbation
                   studies); the render always uses the scene's true positions
    returns        :class:`Estimate`, or a dict algorithm → Estimate for a list
    ============== ==================================================================
    """
    scene = load_scene(scene)
    truth = as_poses(poses)
    resp = response if response is not None else render(scene, truth, engine=engine, **render_options)
    m = measure(resp, scene, realizations=realizations, seed=seed, pose_ids=pose_ids, snr_db=snr_db,
                noise=noise, ratio_rule=ratio_rule, snr_reference=snr_reference)
    xr, valid = image_points(scene, m.px, m.py, inverse)
    valid &= m.detected
    why = _led_reasons(scene, np.asarray(m.reason_code), REASONS)
    algs = [algorithm] if isinstance(algorithm, str) else list(algorithm)
    out = {}
    for alg in algs:
        sol = _solve(scene, truth, xr, valid, alg, why, led_positions)
        out[alg] = Estimate(truth=truth, detected=m.detected, image_points=xr, algorithm=alg, response=resp,
                            meta={"engine": resp.engine, "inverse": inverse, "measurement": m}, **sol)
    return out[algs[0]] if isinstance(algorithm, str) else out


def summarize(est: Estimate) -> dict[str, Any]:
    """Absolute-error statistics over all poses and realizations (JSON-ready).

    Positions in m, angles in degrees; ``rate`` is the fraction of realizations with a pose.
    """
    out: dict[str, Any] = {"n": int(est.ok.size), "ok_rate": float(est.ok.mean()),
                           "detection_rate": float(est.detected.mean())}
    for k in (*POSE_COLUMNS, "position"):
        e = np.abs(est.errors[k][est.ok])
        unit = "m"
        if k in ("alpha", "beta", "gamma"):
            e, unit = np.degrees(e), "deg"
        key = f"{k}_{unit}" if unit == "deg" else f"{k}_m"
        if e.size == 0:
            out[key] = None
            continue
        out[key] = {"mean": float(e.mean()), "median": float(np.median(e)), "std": float(e.std(ddof=1)) if e.size > 1 else 0.0,
                    "p90": float(np.percentile(e, 90)), "max": float(e.max()),
                    "mean_stderr": float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None}
    return out
