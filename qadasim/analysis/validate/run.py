"""The validation driver: every part, in order, into one :class:`ValidationResult`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ...config import QADA, Scene, load_scene
from ...errors import BackendError, OptionsError
from ...sensor.laws import closed_forms
from ..common import DATA, OMIT, Record, Unavailable, grid_poses, rms_of
from .effects import EffectsResult, pose_effects
from .electronics import ElectronicsBudget, electronics_budget
from .grid import MethodResult, grid_comparison
from .laws import IncidenceSweep, Laws, incidence_sweep, measure_laws, thick_plate_law
from .options import ValidateOptions
from .raytraced import (CalibratedOrders, MultipathOrders, PatternEffect, RaytracedGrid, SweepsResult, raytrace_grid,
                        raytrace_pattern, raytrace_sweeps)
from .variants import effect_variants, free_space, law_receiver

__all__ = ["BudgetRow", "Raytraced", "ValidationResult", "run_validation"]

#: what a ray-traced part may fail with and still leave the rest of the validation meaningful
_RAYTRACE_ERRORS = (BackendError, OptionsError)


@dataclass(frozen=True)
class Raytraced(Record):
    """The ray-traced parts, each computed or :class:`~qadasim.analysis.common.Unavailable` with
    the reason: the incidence ``sweeps``, the ``grid`` ((d), (e)), the ``multipath`` orders (room
    scenes) and the LED-``pattern`` variant (only where the multipath orders were traced)."""

    sweeps: SweepsResult | Unavailable
    grid: RaytracedGrid | Unavailable
    multipath: MultipathOrders | Unavailable
    pattern: PatternEffect | Unavailable | None = field(default=None, metadata=OMIT)


@dataclass(frozen=True)
class BudgetRow:
    """One effect of the error budget: ``effect``, ``setting`` (free space | room), ``source``,
    RMS |Δposition| with the reference calibration (``before_mm``) and after an eq.-3 calibration of
    that very receiver (``after_mm``) [mm] (None: not computed), the s.e. of the mean Δz where
    known (``stderr_mm``) [mm]."""

    effect: str
    setting: str
    source: str
    before_mm: float | None
    after_mm: float | None
    stderr_mm: float | None


@dataclass(frozen=True)
class ValidationResult(Record):
    """Everything :func:`run_validation` computed; ``to_json()`` is summary.json (less the report's
    ``figures`` and ``conclusions``; keys documented in docs/validate.md).

    ===============  ==============================================================================
    scene            the scene's name
    options          the options, with the ray tracer's as resolved for the run
    laws             the exact laws (:class:`~.laws.Laws`)
    effects          one factor at a time (:class:`~.effects.EffectsResult`)
    raytrace         the ray-traced parts (:class:`Raytraced`)
    methods          (a)–(e) on the grid, by key (:class:`~.grid.MethodResult`)
    electronics      the electronics error budget (:class:`~.electronics.ElectronicsBudget`)
    time_s           run time [s]
    ===============  ==============================================================================

    Not in the JSON, for the figures: the analytic incidence ``sweeps``, the law receiver's
    ``closed_forms`` and the ``law_receiver`` itself, the grid ``poses`` (P, 6) [m, rad].
    """

    scene: str
    options: ValidateOptions
    laws: Laws
    effects: EffectsResult
    raytrace: Raytraced
    methods: dict[str, MethodResult]
    electronics: ElectronicsBudget | Unavailable
    time_s: float
    sweeps: tuple[IncidenceSweep, ...] = field(metadata=DATA)
    closed_forms: dict[str, float] = field(metadata=DATA)
    law_receiver: QADA = field(metadata=DATA)
    poses: np.ndarray = field(metadata=DATA)

    def error_budget(self) -> tuple[BudgetRow, ...]:
        """Each effect alone: the one-factor variants (free space, analytic), the LEDs' finite
        distance and multipath (ray tracer) where computed."""
        def _pos(stats):
            return rms_of(stats, "position_mm")

        rows = [BudgetRow(f"{name}: {v.description}", "free space", "analytic", _pos(v.shift),
                          _pos(v.shift_calibrated), None)
                for name, v in self.effects.variants.items() if name != "ideal"]
        gr, mp = self.raytrace.grid, self.raytrace.multipath
        ps = None if isinstance(gr, Unavailable) else gr.point_source_effect
        if ps:
            rows.append(BudgetRow("LED at finite distance (point − parallel rays)", "room" if gr.room else "free space",
                                  "ray tracer, direct", _pos(ps.shift_vs_parallel), None, ps.dz_mean_stderr_mm))
        if not isinstance(mp, Unavailable) and mp.orders:
            last = mp.last
            after = [_pos(c.error_vs_truth) if isinstance(c, CalibratedOrders) else None
                     for c in (mp.calibrated.get("all_orders"), mp.calibrated.get("direct"))]
            what = "all orders" if mp.all_orders else f"{last.order} bounces"
            rows.append(BudgetRow(f"multipath, {what} (vs direct light)", "room", "ray tracer",
                                  _pos(last.shift_vs_direct), None if None in after else after[0],
                                  last.dz_mean_stderr_mm))
        return tuple(rows)


#: the stages of a validation, in order (``progress`` counts them)
STAGES = ("exact laws", "one factor at a time", "ray-traced incidence sweeps", "ray-traced grid",
          "ray-traced LED-pattern variant", "grid comparison (a)–(e)", "electronics budget")


def run_validation(scene: Scene | str, opts: ValidateOptions | None = None,
                   log: Callable[[str], None] | None = None,
                   progress: Callable[[int, int, str], None] | None = None) -> ValidationResult:
    """Run every part of the validation (:mod:`qadasim.analysis.validate`) on ``scene``; ``log``
    gets a line per stage, ``progress(done, total, stage)`` a call as each stage starts and at the end."""
    scene = load_scene(scene)
    opts = opts or ValidateOptions()
    if not isinstance(scene.receiver, QADA):
        raise OptionsError("validate: needs a QADA receiver (receiver.type = 'qada')")
    _log = log or (lambda *_: None)
    _tick = progress or (lambda *_: None)

    def say(msg: str) -> None:
        _log(msg)
        k = next((i for i, st in enumerate(STAGES) if msg.startswith(st)), None)
        if k is not None:
            _tick(k, len(STAGES), STAGES[k])
    t_start = time.perf_counter()
    rt_opts = opts.raytrace_options()

    # ---- 1. exact laws (analytic, law receiver: thin plate, no window, gap and disc kept)
    say("exact laws")
    rl = scene.replace(law_receiver() | free_space()).receiver
    variants = effect_variants(scene, opts)
    laws = replace(measure_laws(rl), thick_plate=thick_plate_law(variants["thickness"][0].receiver),
                   ideal_tan_saturation=measure_laws(variants["ideal"][0].receiver).tan_saturation)
    cf = closed_forms(rl)
    tmax = 1.15 * cf["tan_last_light"]
    sweeps = tuple(incidence_sweep(variants[name][0].receiver, variants["ideal"][0].calibration, tmax,
                                   opts.sweep_points, az, name)
                   for az in (0.0, 45.0)
                   for name in ("ideal", "gap", "thickness", "window", "disc edge", "disc edge (small diode)")
                   if name in variants)

    # ---- 2./3. grid poses, one factor at a time
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    n_first = len(poses) // len(opts.gammas_deg)
    say(f"one factor at a time ({len(poses)} poses × {len(variants)} variants)")
    eff = pose_effects(scene, poses, opts, variants)

    # ---- ray tracer: sweeps, grid, multipath, pattern
    rtg = None
    pattern = None
    if opts.raytrace:
        say("ray-traced incidence sweeps")
        try:
            rt_sweeps = raytrace_sweeps(scene, opts, 1.1 * cf["tan_last_light"], 21 if opts.quick else 41)
        except _RAYTRACE_ERRORS as e:
            rt_sweeps = Unavailable.because(e)
        say(f"ray-traced grid ({n_first} poses)")
        try:
            rtg = raytrace_grid(scene, poses[:n_first], opts)
            grid, multipath = rtg, rtg.multipath
            if multipath is not None:
                say("ray-traced LED-pattern variant")
                try:
                    pattern = raytrace_pattern(scene, poses[:n_first], opts, rtg.bounces)
                except _RAYTRACE_ERRORS as e:
                    pattern = Unavailable.because(e)
            else:
                multipath = Unavailable("the scene has no room (try aparicio2021-room)")
        except _RAYTRACE_ERRORS as e:
            grid = multipath = Unavailable.because(e)
            rtg = None
    else:
        rt_sweeps = grid = multipath = Unavailable("ray tracing disabled (--no-raytrace)")

    say("grid comparison (a)–(e)")
    methods = grid_comparison(scene, poses, opts, rtg)
    if opts.quick or not opts.electronics:
        elec = Unavailable("not with --quick (it runs every effect through the signal chain: "
                           "python scripts/electronics_budget.py, or validate without --quick)" if opts.quick
                           else "disabled (--no-electronics)")
    else:
        say(f"electronics budget ({opts.electronics_poses} poses × {opts.electronics_realizations} realizations)")
        elec = electronics_budget(scene, opts.electronics_poses, opts.electronics_realizations, seed=opts.engine.seed)
    time_s = time.perf_counter() - t_start
    _tick(len(STAGES), len(STAGES), "done")
    return ValidationResult(scene.name, opts.model_copy(update={"engine": rt_opts}), laws, eff,
                            Raytraced(rt_sweeps, grid, multipath, pattern), methods, elec, time_s, sweeps, cf, rl, poses)
