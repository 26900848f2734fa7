"""Aperture design charts: optics and positioning accuracy over a grid of receiver parameters.

``qadasim design SCENE --vary aperture.side=2..4mm --vary aperture.height=1.5..3.5mm --steps 5
--out DIR`` evaluates every design of the (one- or two-dimensional) grid and draws contour maps;
``--mesh FILE`` (repeatable) adds a ray-traced comparison of mesh apertures (round holes, chamfers)
with the scene's square hole (:mod:`.apertures`).

Per design (the scene with the varied receiver keys replaced; eq. 3 uses the design's own l and
h_ap, and λ, δ, (x_c, y_c) fitted by :func:`qadasim.estimate.calibrate.fit_eq3` to the design's
noise-free ratios over the grid, as a calibration would find them):

=====================  ===========================================================================
metric                 definition (analytic model; the tangent t = tan θ runs along the x axis,
                       the worst azimuth of an axis-aligned square hole)
=====================  ===========================================================================
fov_straddle_deg       largest θ with light on all four quadrants (|p| < 1) [deg];
                       thin plate: atan((l − g)/(2h)), thick: atan((l − g)/(2h + T))
fov_any_deg            largest θ with any light on the diode [deg];
                       thin plate: atan((√(r² − g²/4) + l/2)/h)
linear_range_deg       largest θ up to which p stays within ``linearity`` (relative) of its
                       normal-incidence tangent p'(0)·t, and straddles [deg]
sensitivity_per_rad    |dp_x/dθ| at normal incidence [1/rad]; thin plate 2h/(l − g)
                       (window: 2(h − t_w(1 − 1/n))/(l − g))
area_mm2               lit diode area at normal incidence [mm²] (power = E·area; (l − g)² for a
                       thin plate fully inside the disc)
coverage               fraction of grid poses (× γ) with every LED straddling [-]
coverage_seen          fraction of grid poses (× γ) with direct light from every LED [-]
crlb_*_mm              Cramér–Rao bound of the 3-D position, sqrt(tr Σ_xyz), over the covered
                       poses: median, mean, p90, max [mm]
disc_margin_um         r − the farthest spot vertex at the diagonal straddle limit [µm]; < 0: the
                       disc edge clips straddling spots (a constraint boundary on the charts)
sim_rmse_mm            simulated RMS 3-D position error, :func:`qadasim.pipeline.estimate` (signal
                       chain, ``realizations`` per pose) over every covered grid pose and γ
                       (``mc = "grid"``) [mm], ± ``sim_rmse_stderr_mm``; with the noise-free
                       error ``noise_free_error_mm`` and the CRLB at the same poses ``sim_crlb_mm``
=====================  ===========================================================================

Multipath (:mod:`.multipath`): with a room (``--room SCENE``; by default the design scene's own
room, if it has one) every design is also judged in it, from the room's light probes (built once
for all designs): the reflected/direct power ratio ``mp_ratio_median``, the p scale ``mp_kappa``,
the position bias of the design's estimator on the room's light ``mp_bias_mm`` and with the
room-aware estimator ``mp_bias_roomaware_mm``. The hood (``--vary hood.height=…``,
``hood.inner_side``) makes multipath a design variable: ``best_multipath`` is the design with the
lowest ``mp_bias_mm`` at the highest coverage, with its bias reduction against the scene's own
receiver (``reference``).

Noise model of the CRLB (stated in the output): the ratio noise σ(p_x), σ(p_y) of each LED comes
from the signal chain's linear prediction :func:`qadasim.signal.predict_ratio_std` for the scene's
signal settings in the chosen noise mode — ``physical`` (default: shot noise of each quadrant's
own current, feedback-resistor and amplifier noise, so each design's collected power matters) or
``snr`` (the paper's fixed SNR per pose, the same for every design). The image-point noise is
then σ_x = (l/2)·λ·σ_p with σ_p = √((σ_px² + σ_py²)/2) (:func:`~qadasim.estimate.crlb.image_sigma_from_ratio`,
the design's fitted λ), isotropic and independent between LEDs.

Derivable trends (tested): sensitivity ∝ h and ∝ 1/(l − g); FoVs shrink with h and grow with l;
the lit area (l − g)² grows with l and does not depend on h. With σ_p fixed, the normalized image
noise σ_x/h_ap = (l − g)σ_p/(2h) makes the bound ∝ 1/h; in physical mode σ_p does not depend on h
at normal incidence (same power), so at the centre pose the bound falls with h as well.

The result is a tree of frozen dataclasses (:class:`DesignResult` → :class:`Design` →
:class:`DesignMetrics` and its groups); its grids over the varied keys are an
:class:`xarray.Dataset` (``DesignResult.grids``); ``to_json()`` writes design.json.

The best design is chosen among the designs that meet :data:`CONSTRAINTS` (a non-negative disc
margin), counting a repeated receiver once (a hood of height 0 is one design whatever its inner
side); it is flagged when it sits at an end of the sweep (the optimum may lie beyond). With a
room, the least-biased design's reduction is stated like for like, on the grid poses both it and
the scene's receiver cover. ``compare`` (``--compare square,round,hooded``) sweeps one key for
several receivers in one run (:func:`variant_scene`).

Modules: :mod:`.options` (:class:`DesignOptions`, :class:`Vary`), :mod:`.metrics` (one design),
:mod:`.run` (the grid, :func:`run_design`, the Pareto fronts), :mod:`.checkpoint` (finished designs
on disk: a killed run resumes), :mod:`.tolerance` (the best design ± stated tolerances, as built),
:mod:`.apertures` (mesh apertures through the ray tracer). Round and chamfered holes are parametric
(``--vary aperture.diameter=…``, ``aperture.chamfer``) and use their own exact analytic model; the
default ``inverse = "auto"`` reads them with its exact inverse (eq. 3 leaves a round hole ≈ 0.5 m of
bias) and a square hole with eq. 3. Files and charts are written by :mod:`qadasim.report.design`.
"""
from .apertures import ApertureComparison, ApertureMetrics, ApertureSweep, compare_apertures
from .metrics import (TABLE1_POINTS, CalibrationSummary, Crlb, DesignMetrics, Fitted, MonteCarlo, Optics, Simulated,
                      design_scene, evaluate_design, mc_poses, optics_metrics)
from .multipath import (MULTIPATH_METRICS, RoomAwareBound, RoomContext, RoomInfo, RoomMetrics, multipath_metrics,
                        position_bound, room_context)
from .options import COMPARE_KEYS, UNITS, VARIANTS, VARY_KEYS, DesignOptions, Tolerances, Vary, parse_vary
from .checkpoint import Checkpoint
from .run import (CONSTRAINTS, METRICS, PARETO, Axis, BestDesign, BestInRoom, Design, DesignResult, InRoom,
                  best_scene, check_design, metric_units, pareto_front, run_design, variant_scene)
from .tolerance import BuiltError, Perturbed, ToleranceRow, ToleranceStudy, tolerance_study

__all__ = ["COMPARE_KEYS", "VARIANTS", "CONSTRAINTS", "Checkpoint", "best_scene", "check_design", "variant_scene", "METRICS", "MULTIPATH_METRICS", "PARETO", "TABLE1_POINTS", "UNITS", "VARY_KEYS", "ApertureComparison",
           "ApertureMetrics", "ApertureSweep", "Axis", "BestDesign", "BestInRoom", "BuiltError", "CalibrationSummary",
           "Crlb", "Design", "DesignMetrics", "DesignOptions", "DesignResult", "Fitted", "InRoom", "MonteCarlo",
           "Optics", "Perturbed", "RoomAwareBound", "RoomContext", "RoomInfo", "RoomMetrics", "Simulated",
           "ToleranceRow", "ToleranceStudy", "Tolerances", "Vary", "compare_apertures", "design_scene",
           "evaluate_design", "mc_poses", "metric_units", "multipath_metrics", "optics_metrics", "parse_vary",
           "pareto_front", "position_bound", "room_context", "run_design", "tolerance_study"]
