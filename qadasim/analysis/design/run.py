"""The design grid: every design of one or two varied keys, its metrics, and the best one."""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ...config import QADA, Scene, load_scene
from ...errors import OptionsError, SceneError
from ..common import grid_poses, jsonable
from ...engines import render
from ...estimate.calibrate import calibrate_scene
from .metrics import design_scene, evaluate_design, mc_poses
from .multipath import MULTIPATH_METRICS, room_context
from .options import VARY_KEYS, DesignOptions, Vary
from .tolerance import tolerance_study

__all__ = ["DesignResult", "METRICS", "PARETO", "run_design", "pareto_front"]


@dataclass
class DesignResult:
    """``summary`` (JSON-ready, written as design.json) and ``grids`` (metric → array over the
    design grid, shape ``(steps,)`` or ``(steps_1, steps_2)``) for the charts; ``axes`` the varied
    values [m]."""

    summary: dict[str, Any]
    grids: dict[str, np.ndarray]
    axes: list[np.ndarray]

    def to_json(self) -> dict[str, Any]:
        return self.summary


#: the metrics gathered into grids, charts and the CSV (add a name here when evaluate_design gains one)
METRICS = ("fov_straddle_deg", "fov_any_deg", "linear_range_deg", "linear_range_axis_deg", "linear_range_diagonal_deg",
           "sensitivity_per_rad", "area_mm2", "disc_margin_um", "coverage", "coverage_seen",
           "crlb_median_mm", "crlb_p90_mm", "sim_crlb_mm", "noise_free_error_mm", "sim_rmse_mm", "sim_rmse_stderr_mm",
           "sim_rmse_over_crlb", "sim_ok_rate", "crlb_centre_mm", "image_sigma_median_um", *MULTIPATH_METRICS)

#: trade-offs of the Pareto view: (name, (metric, +1 to maximise | −1 to minimise) × 2)
PARETO = {"coverage_vs_rmse": (("coverage", 1), ("sim_rmse_mm", -1)),
          "fov_vs_crlb": (("fov_straddle_deg", 1), ("crlb_median_mm", -1))}


def pareto_front(designs: list[dict], objectives) -> list[int]:
    """Indices of the designs not dominated in ``objectives`` ((metric, sense), …); designs missing
    a metric are left out."""
    pts = [(i, [d.get(m) for m, _ in objectives]) for i, d in enumerate(designs)]
    pts = [(i, [s * v for v, (_, s) in zip(vals, objectives)]) for i, vals in pts if all(v is not None for v in vals)]
    front = []
    for i, a in pts:
        dominated = any(all(bj >= aj for aj, bj in zip(a, b)) and any(bj > aj for aj, bj in zip(a, b)) for _, b in pts)
        if not dominated:
            front.append(i)
    return front


def run_design(scene: Scene | str, opts: DesignOptions, log: Callable[[str], None] | None = None,
               progress: Callable[[int, int, str], None] | None = None) -> DesignResult:
    """Evaluate every design of the grid (:mod:`qadasim.analysis.design`); ``log`` gets a line per
    step, ``progress(done, total, label)`` a call after each step (designs, then the tolerance study)."""
    scene = load_scene(scene)
    if not isinstance(scene.receiver, QADA):
        raise OptionsError("design: needs a QADA receiver (receiver.type = 'qada')")
    if not 1 <= len(opts.vary) <= 2:
        raise OptionsError("vary: give one or two varied keys")
    opts = opts.effective()
    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    axes = [v.values(opts.steps) for v in opts.vary]
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    mc = poses if opts.mc == "grid" else mc_poses(scene, opts.gammas_deg[0], opts.quick)
    sig_upd: dict[str, Any] = {}
    if opts.ambient_w_m2 is not None:
        sig_upd["noise"] = {"ambient_w_m2": opts.ambient_w_m2}
    if opts.ideal_adc:
        sig_upd["adc"] = {"enabled": False}
    # the room the designs are judged in: its probes depend on the room and LEDs only, so they are
    # built (or read from the cache) here, once, and every design reuses them
    room = room_context(scene, opts, poses, log=say)
    shape = tuple(len(a) for a in axes)
    grids = {m: np.full(shape, np.nan) for m in METRICS}
    designs = []
    n_steps = int(np.prod(shape)) + int(opts.tolerance_study)
    tick = progress or (lambda *_: None)
    for n_done, idx in enumerate(itertools.product(*(range(n) for n in shape))):
        values = {v.key: float(axes[k][i]) for k, (v, i) in enumerate(zip(opts.vary, idx))}
        rec: dict[str, Any] = {"index": list(idx),
                               "values": {f"{v.key}_{v.unit}": float(v.to_scene_unit(values[v.key])) for v in opts.vary}}
        try:
            sd = design_scene(scene, values, sig_upd or None)
        except SceneError as e:
            rec["infeasible"] = str(e).splitlines()[-1].strip()
            designs.append(rec)
            tick(n_done + 1, n_steps, "design")
            continue
        m = evaluate_design(sd, poses, mc, opts, room)
        rec.update(m)
        for k in METRICS:
            if isinstance(m.get(k), (int, float)) and m.get(k) is not None:
                grids[k][idx] = m[k]
        designs.append(rec)
        say(f"design {n_done + 1}/{int(np.prod(shape))}: " + ", ".join(f"{k} = {v:g}" for k, v in rec["values"].items()))
        tick(n_done + 1, n_steps, "design")
    nominal = {v.key: _nominal(scene, v) for v in opts.vary}
    summary = {"scene": scene.name, "options": jsonable(opts.model_dump(mode="json")),
               "vary": [{"key": v.key, "unit": v.unit, "values": v.to_scene_unit(a).tolist()}
                        for v, a in zip(opts.vary, axes)],
               "nominal": {f"{k}_{VARY_KEYS[k][2]}": v for k, v in nominal.items()},
               "noise_model": _noise_text(scene, opts), "poses": len(poses),
               "mc_poses": None if opts.mc == "grid" else mc.tolist(),          # grid: the grid itself
               "mc": opts.mc, "designs": designs, "best": _best(designs),
               "pareto": {k: pareto_front(designs, obj) for k, obj in PARETO.items()},
               "room": room.describe() if room is not None else None}
    if room is not None:
        say("the scene's own receiver in the room (reference)")
        ref = evaluate_design(design_scene(scene, {}, sig_upd or None), poses, mc,
                              opts.model_copy(update={"realizations": 0}), room)
        summary["reference"] = {k: ref.get(k) for k in ("coverage", *MULTIPATH_METRICS, "mp_kappa_from_ratio",
                                                        "noise_free_error_mm")}
        summary["best_multipath"] = _best_multipath(designs, summary["reference"])
    best = summary["best"]
    if opts.tolerance_study and best is not None:
        say("tolerance study of the best design")
        bd = designs[best["design"]]
        values = {v.key: float(axes[k][i]) for k, (v, i) in enumerate(zip(opts.vary, bd["index"]))}
        sd = design_scene(scene, values, sig_upd or None)
        px, py = render(sd, poses).ratios()
        sd, _ = calibrate_scene(sd, poses, px, py)
        summary["tolerance"] = tolerance_study(sd, poses, opts)
    tick(n_steps, n_steps, "done")
    summary["time_s"] = time.perf_counter() - t0
    return DesignResult(summary=jsonable(summary), grids=grids, axes=axes)


def _nominal(scene: Scene, v: Vary) -> float | None:
    table, name, _ = VARY_KEYS[v.key]
    sub = getattr(scene.receiver, table)
    v = None if sub is None else getattr(sub, name, None)
    return None if v is None else float(v)


def _noise_text(scene: Scene, o: DesignOptions) -> str:
    if o.noise == "snr":
        snr = o.snr_db if o.snr_db is not None else scene.signal.noise.snr_db
        return (f"snr: ratio noise from predict_ratio_std at a fixed SNR of {snr:g} dB per pose (the same for every "
                f"design); image noise (l/2)·λ·σ_p")
    amb = o.ambient_w_m2 if o.ambient_w_m2 is not None else scene.signal.noise.ambient_w_m2
    adc = ("ideal ADC" if o.ideal_adc else
           f"{scene.signal.adc.bits}-bit ADC (in the CRLB as white noise of step²/12 only where the noise at "
           "its input spans a step)")
    rf = (f"R_f chosen per design to fill {scene.signal.gain_fill:g} of the ADC (signal.gain = 'auto')"
          if scene.signal.gain == "auto" else f"R_f = {scene.signal.gain_v_per_a:g} Ω")
    return (f"physical: ratio noise from predict_ratio_std (shot noise of each quadrant's current incl. "
            f"{amb:g} W/m² ambient, {rf}: its thermal noise, amplifier noise), so it scales "
            f"with each design's collected power; image noise (l/2)·λ·σ_p; {adc}")


def _best_multipath(designs: list[dict], reference: dict) -> dict | None:
    """Among the designs with the highest coverage, the lowest position bias in the room without
    the room-aware estimator (``mp_bias_mm``), and its reduction against the scene's own receiver."""
    ok = [d for d in designs if d.get("mp_bias_mm") is not None]
    if not ok:
        return None
    top = max(d["coverage"] for d in ok)
    b = min((d for d in ok if d["coverage"] >= top - 1e-12), key=lambda d: d["mp_bias_mm"])
    ref = reference.get("mp_bias_mm")
    return {"criterion": f"lowest mp_bias_mm at coverage {top:.3g}", "design": designs.index(b), "values": b["values"],
            "coverage": b["coverage"], **{k: b.get(k) for k in ("mp_bias_mm", "mp_bias_xy_mm", "mp_bias_z_mm",
                                                                  "mp_bias_roomaware_mm", "mp_kappa", "mp_ratio_median",
                                                                  "mp_crlb_roomaware_mm", "mp_crlb_ratio")},
            "reference_bias_mm": ref, "bias_reduction": (1 - b["mp_bias_mm"] / ref) if ref else None}


def _best(designs: list[dict]) -> dict | None:
    """Among the designs with the highest coverage, the lowest simulated RMSE (the Monte Carlo
    includes the calibration residual, e.g. disc clipping, that the CRLB does not see); without a
    Monte Carlo, the lowest median CRLB."""
    ok = [d for d in designs if d.get("crlb_median_mm") is not None]
    if not ok:
        return None
    top = max(d["coverage"] for d in ok)
    cand = [d for d in ok if d["coverage"] >= top - 1e-12]
    by_sim = [d for d in cand if d.get("sim_rmse_mm") is not None]
    key = "sim_rmse_mm" if by_sim else "crlb_median_mm"
    b = min(by_sim or cand, key=lambda d: d[key])
    return {"criterion": f"lowest {key} at coverage {top:.3g}", "design": designs.index(b), "values": b["values"],
            "coverage": b["coverage"], "crlb_median_mm": b["crlb_median_mm"], "sim_rmse_mm": b.get("sim_rmse_mm"),
            "sim_rmse_stderr_mm": b.get("sim_rmse_stderr_mm")}
