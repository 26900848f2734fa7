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

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ...config import Calibration, Scene
from ...engines import render
from ...estimate.calibrate import calibrate_scene
from ...geometry import POSE_COLUMNS, as_poses
from ..common import (DATA, OMIT, CalibrationRecord, Failed, PoseStats, PoseVector, Record, finite, pose_shift,
                      pose_stats, solve_ratios, straddles, with_calibration)
from .options import ValidateOptions
from .variants import effect_variants

__all__ = ["EffectsResult", "VariantEffect", "pose_effects", "reference_calibration"]


@dataclass(frozen=True)
class VariantEffect(Record):
    """The pose shift one variant causes, against the truth, over the linear poses.

    ==============================  ==============================================================
    description                     what the variant changes
    shift                           with the reference (ideal receiver's) calibration
    centre                          the shift at the grid pose nearest (0, 0), first γ
    saturated_leds_on_linear_poses  (pose, LED) pairs that no longer straddle [-]
    max_ratio_change                max |Δp| against the ideal receiver [-] (None: no linear pose)
    calibration                     its own fitted eq.-3 calibration, or why it failed
    shift_calibrated                the shift after that calibration (None where it failed)
    ==============================  ==============================================================
    """

    description: str
    shift: PoseStats
    centre: PoseVector
    saturated_leds_on_linear_poses: int
    max_ratio_change: float | None
    calibration: CalibrationRecord | Failed
    shift_calibrated: PoseStats | None = field(default=None, metadata=OMIT)


@dataclass(frozen=True)
class EffectsResult(Record):
    """One factor at a time (:func:`pose_effects`): the ``reference_calibration`` fitted to the
    ideal receiver, ``linear_poses`` of ``poses`` (every LED of the ideal straddling), the PnP
    ``algorithm``, per variant its :class:`VariantEffect`, and the ``centre_pose`` [m, rad];
    not in the JSON: ``shifts`` (variant, pose, component) [m, rad], ``linear`` (P,) the linear
    poses, ``truth`` (P, 6) [m, rad]."""

    reference_calibration: CalibrationRecord
    linear_poses: int
    poses: int
    algorithm: str
    variants: dict[str, VariantEffect]
    centre_pose: tuple[float, ...]
    shifts: xr.DataArray = field(metadata=DATA)
    linear: np.ndarray = field(metadata=DATA)
    truth: np.ndarray = field(metadata=DATA)


def reference_calibration(ideal: Scene, poses: np.ndarray) -> Calibration:
    """eq.-3 calibration fitted to the ideal receiver's noise-free ratios (exact for it)."""
    px, py = render(ideal, poses).ratios()
    return calibrate_scene(ideal, poses, px, py)[0].calibration


def pose_effects(scene: Scene, poses: np.ndarray, opts: ValidateOptions,
                 variants: dict[str, tuple[Scene, str]] | None = None) -> EffectsResult:
    """Pose shift of each one-factor variant (analytic engine, eq. 3 with the ideal's calibration)."""
    variants = variants or effect_variants(scene, opts)
    ideal = variants["ideal"][0]
    truth = as_poses(poses)
    ref = reference_calibration(ideal, truth)
    r_ideal = render(ideal, truth)
    lin = np.all(straddles(r_ideal), axis=1)
    n_first = len(truth) // max(len(opts.gammas_deg), 1)
    ic = int(np.argmin(np.linalg.norm(truth[:n_first, :2], axis=1)))
    p_ideal = np.stack(r_ideal.ratios(), -1)
    effects, shifts = {}, {}
    for name, (sc, desc) in variants.items():
        resp = render(sc, truth)
        px, py = resp.ratios()
        est, _ = solve_ratios(with_calibration(sc, ref), px, py, resp.ok, opts.algorithm)
        sh = pose_shift(est, truth)
        shifts[name] = sh
        sat = ~straddles(resp) & resp.ok
        try:   # what an eq.-3 calibration of this very receiver leaves
            sc_v, _ = calibrate_scene(sc, truth[lin], px[lin], py[lin])
            est_c, _ = solve_ratios(sc_v, px, py, resp.ok, opts.algorithm)
            cal, after = CalibrationRecord.of(sc_v.calibration), pose_stats(pose_shift(est_c, truth), lin)
        except ValueError as e:
            cal, after = Failed(str(e)), None
        effects[name] = VariantEffect(
            desc, pose_stats(sh, lin), PoseVector.of(sh[ic]), int(sat[lin].sum()),
            finite(np.nanmax(np.abs(np.stack([px, py], -1) - p_ideal)[lin])) if lin.any() else None, cal, after)
    da = xr.DataArray(np.stack(list(shifts.values())), dims=("variant", "pose", "component"),
                      coords={"variant": list(shifts), "component": list(POSE_COLUMNS)}, name="shift",
                      attrs={"units": "m, rad"})
    return EffectsResult(CalibrationRecord.of(ref), int(lin.sum()), len(truth), opts.algorithm, effects,
                         tuple(truth[ic].tolist()), da, lin, truth)
