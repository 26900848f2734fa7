"""Tolerance study of one design: each manufacturing or mounting error alone, ± a stated amount
(:class:`~.options.Tolerances`), on the receiver *as built* while the eq.-3 calibration (or the
exact inverse's model) stays the nominal design's — what an unrecalibrated unit would measure.

==================  =========================================================================
row                 perturbation
==================  =========================================================================
height              aperture height h_ap ± δh (the plate sits higher or lower)
side                hole side (round/chamfer: diameter) ± δl
offset              hole offset along x ± δo (decentred against the diode)
rotation            hole rotation ± δρ (square holes; round holes are invariant)
tilt                receiver tilt α ± δα on every grid pose (mounting)
==================  =========================================================================

Per row: coverage (every LED straddling) and the noise-free RMS 3-D position error over the grid
poses [mm], next to the nominal design's; ``delta_mm`` is the change of that error. Noise-free,
so a change is the tolerance's own effect, not a Monte Carlo fluctuation.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...config import DEG, MM, Scene
from ...engines import render
from ...errors import InputError
from ...pipeline import image_points, solve
from ..common import FLAT, Failed, Record
from .options import DesignOptions, Tolerances

__all__ = ["BuiltError", "Perturbed", "ToleranceRow", "ToleranceStudy", "tolerance_study"]


@dataclass(frozen=True)
class BuiltError(Record):
    """A receiver as built, read with the nominal model: coverage [-] and noise-free RMS 3-D
    position error [mm]."""

    coverage: float
    noise_free_error_mm: float


@dataclass(frozen=True)
class Perturbed(BuiltError):
    """A perturbed receiver: :class:`BuiltError` and the change of the error against the nominal [mm]."""

    delta_mm: float


@dataclass(frozen=True)
class ToleranceRow(Record):
    """One perturbation: the ``parameter`` (its ``label``), the signed ``change`` in ``unit``, and
    its outcome, or why the scene refuses it."""

    parameter: str
    label: str
    change: float
    unit: str
    outcome: Perturbed | Failed = field(metadata=FLAT)


@dataclass(frozen=True)
class ToleranceStudy(Record):
    """The tolerance study of one design: the ``nominal`` design as built, one row per perturbation,
    and the ``tolerances`` studied."""

    nominal: BuiltError
    rows: tuple[ToleranceRow, ...]
    tolerances: Tolerances


def _error(nominal: Scene, built: Scene, poses: np.ndarray, opts: DesignOptions) -> tuple[float, float]:
    """(coverage, noise-free RMS position error [m]) of ``built`` read with ``nominal``'s model."""
    resp = render(built, poses)
    px, py = resp.ratios()
    strad = resp.ok & (np.abs(px) < 1 - 1e-12) & (np.abs(py) < 1 - 1e-12)
    cov = float(np.all(strad, axis=1).mean())
    xr, valid = image_points(nominal, px, py, opts.inverse_for(nominal.receiver))
    est = solve(nominal, xr, valid & resp.ok, opts.algorithm, truth=poses)
    e = est.errors["position"][est.ok]
    return cov, float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def tolerance_study(nominal: Scene, poses: np.ndarray, opts: DesignOptions) -> ToleranceStudy:
    """Rows of the tolerance study for the calibrated design scene ``nominal`` (module docstring)."""
    t = opts.tolerances
    a = nominal.receiver.aperture
    cov0, err0 = _error(nominal, nominal, poses, opts)
    size_key = f"receiver.aperture.{a.size_key}"
    size = getattr(a, a.size_key, None)
    if size is None:                  # a size left to its default (a polygon's √area): tolerance the side
        size = a.side / MM
    cases = [("height", "h_ap", t.height_mm, "mm", lambda s: {"receiver.aperture.height_mm": a.height_mm + s * t.height_mm}),
             ("side", "l" if size_key.endswith("side_mm") else "d", t.side_mm, "mm", lambda s: {size_key: size + s * t.side_mm}),
             ("offset", "x offset", t.offset_mm, "mm",
              lambda s: {"receiver.aperture.offset_mm": [a.offset_mm[0] + s * t.offset_mm, a.offset_mm[1]]}),
             ("rotation", "hole rotation", t.rotation_deg, "deg",
              lambda s: {"receiver.aperture.rotation_deg": a.rotation_deg + s * t.rotation_deg})]
    rows = []
    for name, label, amount, unit, upd in cases:
        if amount == 0:
            continue
        for sgn in (-1, 1):
            try:
                built = nominal.replace(upd(sgn))
            except InputError as e:          # an impossible perturbation is reported, not fatal
                rows.append(ToleranceRow(name, label, sgn * amount, unit, Failed(str(e).splitlines()[-1])))
                continue
            cov, err = _error(nominal, built, poses, opts)
            rows.append(ToleranceRow(name, label, sgn * amount, unit, Perturbed(cov, err / MM, (err - err0) / MM)))
    if t.tilt_deg:
        for sgn in (-1, 1):
            p = np.array(poses, float)
            p[:, 3] += sgn * t.tilt_deg * DEG
            cov, err = _error(nominal, nominal, p, opts)
            rows.append(ToleranceRow("tilt", "receiver tilt α", sgn * t.tilt_deg, "deg",
                                     Perturbed(cov, err / MM, (err - err0) / MM)))
    return ToleranceStudy(BuiltError(cov0, err0 / MM), tuple(rows), t)
