"""The validation driver: every part, in order, into one :class:`ValidationResult`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ...config import QADA, Scene, load_scene
from ...errors import BackendError, OptionsError
from ...sensor.laws import closed_forms
from ..common import grid_poses, jsonable, unavailable
from .effects import pose_effects
from .grid import grid_comparison
from .laws import incidence_sweep, measure_laws, thick_plate_law
from .options import ValidateOptions
from .raytraced import raytrace_grid, raytrace_pattern, raytrace_sweeps
from .variants import effect_variants, free_space, law_receiver

__all__ = ["ValidationResult", "run_validation"]

#: what a ray-traced part may fail with and still leave the rest of the validation meaningful
_RAYTRACE_ERRORS = (BackendError, OptionsError)


@dataclass
class ValidationResult:
    """``summary``: JSON-ready (written as summary.json, keys documented in docs/validate.md);
    ``data``: arrays for the figures (sweeps, grid, effects, methods, multipath)."""

    summary: dict[str, Any]
    data: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return self.summary


#: the stages of a validation, in order (``progress`` counts them)
STAGES = ("exact laws", "one factor at a time", "ray-traced incidence sweeps", "ray-traced grid",
          "ray-traced LED-pattern variant", "grid comparison (a)–(e)")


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
    summary: dict[str, Any] = {"scene": scene.name,
                               "options": jsonable(opts.model_dump(mode="json") | {"engine": rt_opts.model_dump(mode="json")})}
    data: dict[str, Any] = {}

    # ---- 1. exact laws (analytic, law receiver: thin plate, no window, gap and disc kept)
    say("exact laws")
    rl = scene.replace(law_receiver() | free_space()).receiver
    laws = measure_laws(rl)
    variants = effect_variants(scene, opts)
    laws["thick_plate"] = thick_plate_law(variants["thickness"][0].receiver)
    ideal_laws = measure_laws(variants["ideal"][0].receiver)
    laws["ideal_tan_saturation"] = ideal_laws["tan_saturation"]
    summary["laws"] = laws
    cf = closed_forms(rl)
    tmax = 1.15 * cf["tan_last_light"]
    sweeps = {}
    for az in (0.0, 45.0):
        for name in ("ideal", "gap", "thickness", "window", "disc edge", "disc edge (small diode)"):
            if name in variants:
                sc = variants[name][0]
                sweeps[(name, az)] = incidence_sweep(sc.receiver, variants["ideal"][0].calibration, tmax,
                                                     opts.sweep_points, az)
    data["sweeps"] = sweeps
    data["closed_forms"] = cf
    data["law_receiver"] = rl

    # ---- 2./3. grid poses, one factor at a time
    poses, xs, ys = grid_poses(scene, opts.gammas_deg, opts.quick)
    n_first = len(poses) // len(opts.gammas_deg)
    data["grid"] = {"xs": xs, "ys": ys, "n_first": n_first, "poses": poses}
    say(f"one factor at a time ({len(poses)} poses × {len(variants)} variants)")
    eff = pose_effects(scene, poses, opts, variants)
    data["effects"] = {"shifts": eff.shifts, "linear": eff.linear}
    summary["effects"] = eff.to_json()

    # ---- ray tracer: sweeps, grid, multipath, pattern
    rt_summary: dict[str, Any] = {}
    rtg = None
    if opts.raytrace:
        say("ray-traced incidence sweeps")
        try:
            rts = raytrace_sweeps(scene, opts, 1.1 * cf["tan_last_light"], 21 if opts.quick else 41)
            data["rt_sweeps"] = {"t": rts.t, "variants": {k: v | rts.curves[k] for k, v in rts.summary["variants"].items()}}
            rt_summary["sweeps"] = rts.to_json()
        except _RAYTRACE_ERRORS as e:
            rt_summary["sweeps"] = unavailable(e)
        say(f"ray-traced grid ({n_first} poses)")
        try:
            rtg = raytrace_grid(scene, poses[:n_first], opts)
            rt_summary["grid"] = rtg.to_json()
            if rtg.multipath is not None:
                mp = rtg.multipath
                data["multipath"] = {"orders": mp.summary["orders"], "dz": mp.dz,
                                     "all_orders": mp.summary["all_orders"] is not None}
                rt_summary["multipath"] = mp.to_json()
                say("ray-traced LED-pattern variant")
                try:
                    rt_summary["pattern"] = raytrace_pattern(scene, poses[:n_first], opts, rtg.summary["bounces"])
                except _RAYTRACE_ERRORS as e:
                    rt_summary["pattern"] = unavailable(e)
            else:
                rt_summary["multipath"] = {"available": False,
                                           "reason": "the scene has no room (try aparicio2021-room)"}
        except _RAYTRACE_ERRORS as e:
            rt_summary["grid"] = unavailable(e)
            rt_summary["multipath"] = unavailable(e)
            rtg = None
    else:
        for k in ("sweeps", "grid", "multipath"):
            rt_summary[k] = {"available": False, "reason": "ray tracing disabled (--no-raytrace)"}
    summary["raytrace"] = rt_summary

    say("grid comparison (a)–(e)")
    gc = grid_comparison(scene, poses, opts, rtg)
    data["methods"] = gc.data
    summary["methods"] = gc.to_json()
    summary["time_s"] = time.perf_counter() - t_start
    _tick(len(STAGES), len(STAGES), "done")
    return ValidationResult(summary=jsonable(summary), data=data)
