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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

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
from ..common import DATA, FLAT, Part, Record, Unavailable, grid_poses, odd_slope_fit, ratio_stderr, sweep_poses
from .metrics import CalibrationSummary, mc_poses
from .options import DesignOptions

__all__ = ["ApertureComparison", "ApertureMetrics", "ApertureSweep", "compare_apertures"]


@dataclass(frozen=True)
class ApertureSweep(Record):
    """The ray-traced sweep of one aperture (module docstring): sensitivity ± s.e. [1/rad], FoVs
    [deg] (None: not reached), linear range [deg], the outer sweep step [deg], lit area [mm²]; not
    in the JSON: the swept tangents ``t`` [-], ``px`` and its ``sigma_p`` [-] and the collected
    ``power_w`` [W] (n,)."""

    sensitivity_per_rad: float
    sensitivity_stderr: float
    fov_straddle_deg: float | None
    fov_any_deg: float | None
    linear_range_deg: float
    sweep_step_deg: float
    area_mm2: float
    t: np.ndarray = field(metadata=DATA)
    px: np.ndarray = field(metadata=DATA)
    sigma_p: np.ndarray = field(metadata=DATA)
    power_w: np.ndarray = field(metadata=DATA)


@dataclass(frozen=True)
class ApertureCrlb(Record):
    """Median and p90 CRLB of the 3-D position over the covered grid poses [mm]."""

    crlb_median_mm: float
    crlb_p90_mm: float


@dataclass(frozen=True)
class ApertureSim(Record):
    """Simulated RMS 3-D position error at the Monte Carlo poses [mm] (None: no estimate)."""

    sim_rmse_mm: float | None


@dataclass(frozen=True)
class ApertureMetrics(Record):
    """One aperture: its sweep, grid coverage [-], eq.-3 fit, CRLB (None: no covered pose) and
    simulated error (None: not simulated)."""

    sweep: ApertureSweep = field(metadata=FLAT)
    coverage: float
    calibration: CalibrationSummary
    crlb: ApertureCrlb | None = field(default=None, metadata=FLAT)
    sim: ApertureSim | None = field(default=None, metadata=FLAT)


@dataclass(frozen=True)
class ApertureComparison(Part):
    """The scene's square hole and each mesh aperture through the ray tracer (``samples`` per
    (pose, LED), ``seed``): per aperture its :class:`ApertureMetrics`; run time [s]."""

    samples: int
    seed: int
    apertures: dict[str, ApertureMetrics]
    time_s: float


def _rt(scene: Scene, poses: np.ndarray, opts: DesignOptions):
    return render(scene, poses, engine="raytrace",
                  options=engine_options("raytrace", opts.engine, bounces=0, progress=False))


def _first(cond: np.ndarray, t: np.ndarray) -> float | None:
    i = np.flatnonzero(cond)
    return None if i.size == 0 else math.degrees(math.atan(t[i[0]]))


def _sweep_metrics(sd: Scene, opts: DesignOptions, n: int) -> ApertureSweep:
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
    return ApertureSweep(float(abs(a)), f[1], _first(np.min(pw, axis=1) <= 0, t), _first(pw.sum(-1) <= 0, t),
                         math.degrees(math.atan(lin)), math.degrees(math.atan(t[-1]) - math.atan(t[-2])),
                         float(pw[0].sum() / E * 1e6), t, px, sp, pw.sum(-1))


def compare_apertures(scene: Scene, meshes: list[str], opts: DesignOptions, n_sweep: int = 41,
                      log: Callable[[str], None] | None = None) -> ApertureComparison | Unavailable:
    """Ray-traced metrics of the scene's square hole and of each mesh aperture (module docstring),
    with the ray tracer's options ``opts.engine``; a ray-tracer failure (or an aperture that cannot
    be calibrated) makes the comparison :class:`~qadasim.analysis.common.Unavailable`."""
    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    mc = mc_poses(scene, opts.gammas_deg[0], opts.quick)
    kw = {"noise": opts.noise} | ({"snr_db": opts.snr_db} if opts.noise == "snr" and opts.snr_db is not None else {})
    cases = {"square (scene)": scene}
    for m in meshes:
        cases[Path(m).stem] = scene.replace({"receiver.aperture.shape": "mesh", "receiver.aperture.mesh": str(m)})
    apertures: dict[str, ApertureMetrics] = {}
    try:
        for name, sd in cases.items():
            say(f"aperture {name}")
            sweep = _sweep_metrics(sd, opts, n_sweep)
            resp = _rt(sd, poses, opts)
            px, py = resp.ratios()
            cov = np.all(resp.ok & (np.abs(px) < 1 - 1e-9) & (np.abs(py) < 1 - 1e-9), axis=1)
            sdc, f = calibrate_scene(sd, poses, px, py)
            cal = sdc.calibration
            crlb = sim = None
            if cov.any():
                sx, sy = predict_ratio_std(resp.subset(cov), sdc, **kw)
                sig = image_sigma_from_ratio(np.sqrt(0.5 * (sx**2 + sy**2)), cal.side, cal.focal_scale)
                b = pose_std_bound(sdc.led_positions, poses[cov], cal.height, sig)["position"]
                crlb = ApertureCrlb(float(np.median(b)) * 1e3, float(np.percentile(b, 90)) * 1e3)
            rm = _rt(sdc, mc, opts)
            if opts.realizations > 0 and rm.ok.all():
                est = estimate(sdc, mc, algorithm=opts.algorithm, realizations=opts.realizations, seed=opts.seed,
                               response=rm, **kw)
                e = est.errors["position"][est.ok]
                sim = ApertureSim(float(np.sqrt(np.mean(e**2))) * 1e3 if e.size else None)
            apertures[name] = ApertureMetrics(sweep, float(cov.mean()), CalibrationSummary.of(f), crlb, sim)
    except (BackendError, ValueError) as e:   # no backend, or an aperture that cannot be calibrated
        return Unavailable.because(e)
    return ApertureComparison(opts.engine.samples, opts.engine.seed, apertures, time.perf_counter() - t0)
