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
from .metrics import evaluate_design, mc_poses, design_scene
from .options import VARY_KEYS, DesignOptions, Vary

__all__ = ["DesignResult", "METRICS", "run_design"]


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


METRICS = ("fov_straddle_deg", "fov_any_deg", "linear_range_deg", "linear_range_axis_deg", "linear_range_diagonal_deg", "sensitivity_per_rad", "area_mm2", "coverage",
           "crlb_median_mm", "crlb_p90_mm", "sim_crlb_mm", "sim_bias_mm", "sim_rmse_mm", "sim_rmse_over_crlb",
           "crlb_centre_mm", "image_sigma_median_um")


def run_design(scene: Scene | str, opts: DesignOptions, log: Callable[[str], None] | None = None) -> DesignResult:
    """Evaluate every design of the grid (:mod:`qadasim.analysis.design`)."""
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
    mc = mc_poses(scene, opts.gammas_deg[0], opts.quick)
    sig_upd: dict[str, Any] = {}
    if opts.ambient_w_m2 is not None:
        sig_upd["noise"] = {"ambient_w_m2": opts.ambient_w_m2}
    if opts.ideal_adc:
        sig_upd["adc"] = {"enabled": False}
    shape = tuple(len(a) for a in axes)
    grids = {m: np.full(shape, np.nan) for m in METRICS}
    designs = []
    for n_done, idx in enumerate(itertools.product(*(range(n) for n in shape))):
        values = {v.key: float(axes[k][i]) for k, (v, i) in enumerate(zip(opts.vary, idx))}
        rec: dict[str, Any] = {"index": list(idx),
                               "values": {f"{v.key}_{v.unit}": float(v.to_scene_unit(values[v.key])) for v in opts.vary}}
        try:
            sd = design_scene(scene, values, sig_upd or None)
        except SceneError as e:
            rec["infeasible"] = str(e).splitlines()[-1].strip()
            designs.append(rec)
            continue
        m = evaluate_design(sd, poses, mc, opts)
        rec.update(m)
        for k in METRICS:
            if isinstance(m.get(k), (int, float)) and m.get(k) is not None:
                grids[k][idx] = m[k]
        designs.append(rec)
        say(f"design {n_done + 1}/{int(np.prod(shape))}: {rec['values']}")
    nominal = {v.key: _nominal(scene, v) for v in opts.vary}
    summary = {"scene": scene.name, "options": jsonable(opts.model_dump(mode="json")),
               "vary": [{"key": v.key, "unit": v.unit, "values": v.to_scene_unit(a).tolist()}
                        for v, a in zip(opts.vary, axes)],
               "nominal": {f"{k}_{VARY_KEYS[k][2]}": v for k, v in nominal.items()},
               "noise_model": _noise_text(scene, opts), "poses": len(poses), "mc_poses": mc.tolist(),
               "designs": designs, "best": _best(designs), "time_s": time.perf_counter() - t0}
    return DesignResult(summary=jsonable(summary), grids=grids, axes=axes)


def _nominal(scene: Scene, v: Vary) -> float | None:
    table, name, _ = VARY_KEYS[v.key]
    sub = getattr(scene.receiver, table)
    return None if sub is None else float(getattr(sub, name))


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
    return {"criterion": f"lowest {key} at coverage {top:.3g}", "values": b["values"], "coverage": b["coverage"],
            "crlb_median_mm": b["crlb_median_mm"], "sim_rmse_mm": b.get("sim_rmse_mm")}
