"""One factor at a time: the pose shift (x, y, z, α, β, γ) that each physical effect causes on its
own, against the *ideal* receiver (thin plate, no gap, no window, a disc too large to clip the
spot; analytic engine, eq. 3 with the calibration fitted to the ideal receiver, which is exact for
it and for the bundled scenes equals their nominal one).

Statistics are over the poses where every LED of the ideal receiver straddles the gap ("linear
poses"); the shift after a per-variant eq.-3 calibration says what calibration can absorb.

Sign of the gap's z shift (derived): eq. 3 with the nominal l reads x_r = (l/2)|p| =
x_r,true · l/(l − g), an image magnified by k = l/(l − g) > 1. A magnified image of the LED
square is what a camera closer to it sees: at the centre pose the distance becomes D/k and
Δz = +D·g/l (≈ +5.2 cm for D = 3.4 m, g = 42 µm, l = 2.75 mm): the receiver seems *higher*.
Likewise a thick plate magnifies and a window shrinks the image (Δz < 0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...config import DEG, Calibration, Scene
from ...engines import render
from ...estimate.calibrate import calibrate_scene
from ...geometry import as_poses
from ..common import cal_dict, finite, pose_shift, pose_stats, solve_ratios, straddles, with_calibration
from .options import ValidateOptions
from .variants import effect_variants

__all__ = ["EffectsResult", "pose_effects", "reference_calibration"]


@dataclass
class EffectsResult:
    """``summary`` (JSON-ready, see :func:`pose_effects`), ``shifts`` name → (P, 6) pose shifts
    [m, rad], ``linear`` (P,) the linear poses, ``poses`` (P, 6) the truth [m, rad]."""

    summary: dict[str, Any]
    shifts: dict[str, np.ndarray]
    linear: np.ndarray
    poses: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return self.summary


def reference_calibration(ideal: Scene, poses: np.ndarray) -> Calibration:
    """eq.-3 calibration fitted to the ideal receiver's noise-free ratios (exact for it)."""
    px, py = render(ideal, poses).ratios()
    return calibrate_scene(ideal, poses, px, py)[0].calibration


def pose_effects(scene: Scene, poses: np.ndarray, opts: ValidateOptions,
                 variants: dict[str, tuple[Scene, str]] | None = None) -> EffectsResult:
    """Pose shift of each one-factor variant (analytic engine, eq. 3 with the ideal's calibration).

    The summary holds ``reference_calibration``, ``linear_poses`` and ``variants``: per variant
    ``description``, ``shift`` (stats), ``shift_calibrated``, ``centre`` (the shift at the grid
    pose nearest (0, 0) with γ = first), ``saturated_leds_on_linear_poses``, ``calibration`` (its
    own fitted λ, δ, centre) and ``max_ratio_change`` vs the ideal [-]."""
    variants = variants or effect_variants(scene, opts)
    ideal = variants["ideal"][0]
    truth = as_poses(poses)
    ref = reference_calibration(ideal, truth)
    r_ideal = render(ideal, truth)
    lin = np.all(straddles(r_ideal), axis=1)
    n_first = len(truth) // max(len(opts.gammas_deg), 1)
    ic = int(np.argmin(np.linalg.norm(truth[:n_first, :2], axis=1)))
    p_ideal = np.stack(r_ideal.ratios(), -1)
    out: dict[str, Any] = {"reference_calibration": cal_dict(ref), "linear_poses": int(lin.sum()),
                           "poses": len(truth), "algorithm": opts.algorithm, "variants": {},
                           "centre_pose": truth[ic].tolist()}
    shifts = {}
    for name, (sc, desc) in variants.items():
        resp = render(sc, truth)
        px, py = resp.ratios()
        est, _ = solve_ratios(with_calibration(sc, ref), px, py, resp.ok, opts.algorithm)
        sh = pose_shift(est, truth)
        shifts[name] = sh
        sat = ~straddles(resp) & resp.ok
        rec = {"description": desc, "shift": pose_stats(sh, lin),
               "centre": {k: finite(sh[ic, i] * (1e3 if i < 3 else 1 / DEG)) for i, k in
                          enumerate(("x_mm", "y_mm", "z_mm", "alpha_deg", "beta_deg", "gamma_deg"))},
               "saturated_leds_on_linear_poses": int(sat[lin].sum()),
               "max_ratio_change": finite(np.nanmax(np.abs(np.stack([px, py], -1) - p_ideal)[lin])) if lin.any()
               else None}
        try:   # what an eq.-3 calibration of this very receiver leaves
            sc_v, _ = calibrate_scene(sc, truth[lin], px[lin], py[lin])
            est_c, _ = solve_ratios(sc_v, px, py, resp.ok, opts.algorithm)
            rec["calibration"] = cal_dict(sc_v.calibration)
            rec["shift_calibrated"] = pose_stats(pose_shift(est_c, truth), lin)
        except ValueError as e:
            rec["calibration"] = {"error": str(e)}
        out["variants"][name] = rec
    return EffectsResult(summary=out, shifts=shifts, linear=lin, poses=truth)
