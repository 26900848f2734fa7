"""Validation of the QADA / pinhole approximation (eqs. 3–6) against first principles and physics.

``qadasim validate SCENE --out DIR`` computes, one module per concern:

==============  ====================================================================================
module          what it computes
==============  ====================================================================================
laws            the exact laws of the analytic sensor model (linear gap law, saturation, disc edge,
                last light, thick plate, window), measured numerically against the closed forms of
                :mod:`qadasim.sensor.laws`
variants        the scene variants: ideal receiver (eq. 3 exact), law receiver, one factor at a time
effects         the pose shift each physical effect causes on its own, before and after an eq.-3
                calibration of that very receiver
raytraced       ray-traced incidence sweeps, direct light vs the analytic model on the grid, the
                point-source effect, multipath by bounce order and the LED pattern's effect on it
grid            image points and poses of methods (a)–(e) over the grid, against the truth
run             the driver: :func:`run_validation` → :class:`ValidationResult`
==============  ====================================================================================

The result is a tree of frozen dataclasses (:class:`ValidationResult` down to
:class:`~qadasim.analysis.common.PoseStats`); a part that could not be computed is an
:class:`~qadasim.analysis.common.Unavailable` with its reason; the maps over the pose grid are
:class:`xarray.DataArray` over (gamma, y, x); ``to_json()`` writes summary.json.

Every part uses the public pipeline (:func:`qadasim.pipeline.solve`,
:func:`qadasim.estimate.calibrate.calibrate_scene`); figures and files are written by
:mod:`qadasim.report.validate`.
"""
from .effects import EffectsResult, VariantEffect, pose_effects, reference_calibration
from .grid import ImageErrorStats, MethodResult, grid_comparison
from .laws import IncidenceSweep, LawCheck, Laws, incidence_sweep, measure_laws, thick_plate_law
from .options import QUICK_RAYTRACE, ValidateOptions
from .raytraced import (AllOrders, CalibratedOrders, MultipathOrders, OrderStage, PatternEffect, RaytracedGrid, SweepsResult, SweepVariant,
                        multipath_orders, point_scale, pose_sigma, raytrace_grid, raytrace_pattern, raytrace_sweeps)
from .run import BudgetRow, Raytraced, ValidationResult, run_validation
from .variants import effect_variants, free_space, ideal_receiver, law_receiver, narrow_leds

__all__ = [
    "AllOrders", "BudgetRow", "CalibratedOrders", "EffectsResult", "ImageErrorStats", "IncidenceSweep", "LawCheck", "Laws", "MethodResult",
    "MultipathOrders", "OrderStage", "PatternEffect", "QUICK_RAYTRACE", "Raytraced", "RaytracedGrid", "SweepVariant",
    "SweepsResult", "ValidateOptions", "ValidationResult", "VariantEffect", "effect_variants", "free_space",
    "grid_comparison", "ideal_receiver", "incidence_sweep", "law_receiver", "measure_laws", "multipath_orders",
    "narrow_leds", "point_scale", "pose_effects", "pose_sigma", "raytrace_grid", "raytrace_pattern", "raytrace_sweeps",
    "reference_calibration", "run_validation", "thick_plate_law",
]
