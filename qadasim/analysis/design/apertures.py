"""Mesh apertures (round holes, chamfers, …) against the scene's square hole, through the ray tracer.

The analytic model knows square holes only, so every aperture here, the square reference
included, goes through :func:`qadasim.render` with ``engine="raytrace"`` (direct light,
point source): ``qadasim design SCENE --mesh assets/apertures/round_d2p75_thin.ply --out DIR``.

Per aperture (eq. 3 keeps the scene's nominal l and h_ap; λ, δ, (x_c, y_c) are fitted to the
aperture's ray-traced ratios over the grid, so a round hole's different slope is calibrated out):

=====================  ===========================================================================
metric                 definition (ray-traced sweep: one LED straight above, receiver tilted about
                       y, n tangents t = tan θ along x)
=====================  ===========================================================================
sensitivity_per_rad    |a| of a weighted fit p_x = a·t + b·t³ over |p_x| < 0.5 [1/rad] (± s.e.)
fov_straddle_deg       first swept θ with a dark quadrant [deg], to the sweep step there
fov_any_deg            first swept θ with no light on the diode [deg], to the (coarser) outer step
linear_range_deg       last swept θ before |p_x − a·t| > linearity·|a·t| + 3σ_p [deg]
area_mm2               collected power at normal incidence / irradiance of the aperture plane [mm²]
coverage, crlb_*,      as in :mod:`qadasim.analysis.design`, from the ray-traced grid response
sim_*                  (``predict_ratio_std`` noise, :func:`qadasim.pipeline.estimate` at the
                       Monte Carlo poses on the ray-traced response)
=====================  ===========================================================================

A round hole's p is not linear in the spot shift even on an ideal diode (the chord length
varies), so its "linear range" is short; this is the price of its smaller corner radius (the disc
clips it later). Standard errors of the ray-traced ratios come from the tracer
(:func:`qadasim.analysis.common.ratio_stderr`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ...config import Scene
from ...engines import engine_options
from ...engines import render
from ...engines.analytic import los_geometry
from ...errors import BackendError
from ...estimate.calibrate import calibrate_scene
from ...estimate.crlb import image_sigma_from_ratio, pose_std_bound
from ...pipeline import estimate
from ...signal import predict_ratio_std
from ..common import grid_poses, jsonable, odd_slope_fit, ratio_stderr, sweep_poses, unavailable
from .metrics import mc_poses
from .options import DesignOptions

__all__ = ["ApertureComparison", "compare_apertures"]


@dataclass
class ApertureComparison:
    """``summary`` (JSON-ready: per aperture its metrics) and ``curves`` aperture → sweep arrays
    (``sweep_t``, ``sweep_px``, ``sweep_sigma_p`` [-], ``sweep_power_w`` [W])."""

    summary: dict[str, Any]
    curves: dict[str, dict[str, np.ndarray]]

    def to_json(self) -> dict[str, Any]:
        return self.summary


def _rt(scene: Scene, poses: np.ndarray, opts: DesignOptions):
    return render(scene, poses, engine="raytrace",
                  options=engine_options("raytrace", opts.engine, bounces=0, progress=False))


def _first(cond: np.ndarray, t: np.ndarray) -> float | None:
    i = np.flatnonzero(cond)
    return None if i.size == 0 else math.degrees(math.atan(t[i[0]]))


def _sweep_metrics(sd: Scene, opts: DesignOptions, n: int) -> dict[str, Any]:
    rc = sd.receiver
    H = float(np.mean(sd.led_positions[:, 2]) - sd.grid.z_m)
    led = sd.leds[0].model_dump(mode="json") | {"position_m": [0.0, 0.0, H]}
    ss = sd.replace({"room": None, "leds": [led]})
    # n tangents over the straddle region (where the metrics live), n/2 more out to the last light
    t_str = 1.3 * rc.aperture.side / (2 * rc.aperture.height)
    t_max = 1.1 * (rc.diode.radius + rc.aperture.side) / rc.aperture.height
    t = np.unique(np.r_[np.linspace(0.0, t_str, n), np.linspace(t_str, t_max, max(n // 2, 2))])
    r = _rt(ss, sweep_poses(t), opts)
    pw = r.direct_w[:, 0]                                     # (n, 4) [W]
    px, _ = r.ratios()
    px = px[:, 0]
    sp, _ = ratio_stderr(r.direct_w, r.stderr_w)
    sp = sp[:, 0]
    sel = np.isfinite(px) & (np.abs(px) < 0.5) & (t > 0) & (sp > 0)
    f = odd_slope_fit(t[sel], px[sel], sp[sel])
    if f is None:
        raise ValueError(f"aperture sweep: only {int(sel.sum())} points with |p| < 0.5; raise the sweep size")
    a = f[0]
    # a deviation counts once it exceeds the tolerance by more than 3 Monte Carlo standard errors
    ok = np.abs(px - a * t) <= opts.linearity * np.abs(a * t) + 3 * sp
    bad = np.flatnonzero((t > 0) & ~ok)
    lin = t[bad[0] - 1] if bad.size and bad[0] > 0 else (t[-1] if not bad.size else 0.0)
    E = float(los_geometry(ss, sweep_poses(t[:1]))[1][0, 0])     # aperture-plane irradiance at θ = 0 [W/m²]
    return {"sweep_t": t, "sweep_px": px, "sweep_sigma_p": sp, "sweep_power_w": pw.sum(-1),
            "sensitivity_per_rad": float(abs(a)), "sensitivity_stderr": f[1],
            "fov_straddle_deg": _first(np.min(pw, axis=1) <= 0, t),
            "fov_any_deg": _first(pw.sum(-1) <= 0, t), "linear_range_deg": math.degrees(math.atan(lin)),
            "sweep_step_deg": math.degrees(math.atan(t[-1]) - math.atan(t[-2])),
            "area_mm2": float(pw[0].sum() / E * 1e6)}


def compare_apertures(scene: Scene, meshes: list[str], opts: DesignOptions, n_sweep: int = 41,
                      log: Callable[[str], None] | None = None) -> ApertureComparison:
    """Ray-traced metrics of the scene's square hole and of each mesh aperture (module docstring),
    with the ray tracer's options ``opts.engine``; a ray-tracer failure is reported as
    ``{"available": False, "reason": …}`` in the summary."""
    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    mc = mc_poses(scene, opts.gammas_deg[0], opts.quick)
    kw = {"noise": opts.noise} | ({"snr_db": opts.snr_db} if opts.noise == "snr" and opts.snr_db is not None else {})
    cases = {"square (scene)": scene}
    for m in meshes:
        cases[Path(m).stem] = scene.replace({"receiver.aperture.shape": "mesh", "receiver.aperture.mesh": str(m)})
    out: dict[str, Any] = {"available": True, "samples": opts.engine.samples, "seed": opts.engine.seed,
                           "apertures": {}}
    curves: dict[str, dict[str, np.ndarray]] = {}
    try:
        for name, sd in cases.items():
            say(f"aperture {name}")
            rec = _sweep_metrics(sd, opts, n_sweep)
            curves[name] = {k: rec.pop(k) for k in ("sweep_t", "sweep_px", "sweep_sigma_p", "sweep_power_w")}
            resp = _rt(sd, poses, opts)
            px, py = resp.ratios()
            cov = np.all(resp.ok & (np.abs(px) < 1 - 1e-9) & (np.abs(py) < 1 - 1e-9), axis=1)
            rec["coverage"] = float(cov.mean())
            sdc, f = calibrate_scene(sd, poses, px, py)
            fit = f.as_dict()
            rec["calibration"] = {k: fit[k] for k in ("focal_scale", "skew_rad", "center_mm", "residual_rms_um")}
            cal = sdc.calibration
            if cov.any():
                sx, sy = predict_ratio_std(resp.subset(cov), sdc, **kw)
                sig = image_sigma_from_ratio(np.sqrt(0.5 * (sx**2 + sy**2)), cal.side, cal.focal_scale)
                b = pose_std_bound(sdc.led_positions, poses[cov], cal.height, sig)["position"]
                rec.update({"crlb_median_mm": float(np.median(b)) * 1e3, "crlb_p90_mm": float(np.percentile(b, 90)) * 1e3})
            rm = _rt(sdc, mc, opts)
            if opts.realizations > 0 and rm.ok.all():
                est = estimate(sdc, mc, algorithm=opts.algorithm, realizations=opts.realizations, seed=opts.seed,
                               response=rm, **kw)
                e = est.errors["position"][est.ok]
                rec["sim_rmse_mm"] = float(np.sqrt(np.mean(e**2))) * 1e3 if e.size else None
            out["apertures"][name] = rec
    except (BackendError, ValueError) as e:   # no backend, or an aperture that cannot be calibrated
        return ApertureComparison(summary=unavailable(e), curves={})
    out["time_s"] = time.perf_counter() - t0
    return ApertureComparison(summary=jsonable(out), curves=curves)
