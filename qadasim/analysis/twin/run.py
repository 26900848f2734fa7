"""A twin of the paper's experiment (§6, Table 2) and the hypotheses for its errors.

The paper calibrated eq. (3) on its prototype (λ = 1.25, δ = 0.1 rad, (c_x, c_y) = (0.055, −0.035)
mm, "by minimizing the positioning error"), then measured three points × γ ∈ {0°, 120°, 210°,
300°} × 50 realizations with IPPE and dropped errors beyond 3σ. Each *case* below is one
hypothesis for what made λ = 1.25 and the errors of Table 2, simulated the same way:

=====================  ========================================================================
case                   the receiver and the world
=====================  ========================================================================
free space             the nominal receiver, no room, physical noise (the noise floor)
multipath ρ            the nominal receiver in the paper's 2 × 2 × 3.4 m room, every surface of
                       reflectance ρ (swept), reflected light converged over every order
                       (``bounces = "all"``), or ``bounces`` orders plus a geometric tail
aperture geometry      the prototype whose hole is turned, offset and lowered so that the paper's
                       calibration describes it exactly (``aparicio2021-experiment``), free space;
                       and the same in the room at the scene's reflectance
LED positions          the nominal receiver in free space; the solver believes LED positions off
                       by one fixed draw of N(0, σ²) per axis (the LEDs are installed once)
=====================  ========================================================================

Per case: the scene is rendered at known calibration poses (a floor grid × yaws) and at the
evaluation poses; the ratios come from the signal chain (physical noise, the stated ambient
light); eq. (3) is fitted in closed form (:func:`~qadasim.estimate.calibrate.fit_eq3`), then λ and the
centre by the paper's objective (:func:`~qadasim.estimate.calibrate.fit_eq3_pose`, δ held at the
closed form's value: the position objective cannot see δ; its flatness is reported); that
calibration is the one evaluated; the evaluation follows the paper (IPPE, 3σ rule) at the three points of each
placement (:data:`~qadasim.analysis.twin.options.PLACEMENTS`, the paper gives no coordinates).
Table 2's "Total" row is the mean over the 12 point × γ groups of each group's mean, median and
standard deviation of the absolute error (the paper's row equals that, to its rounding).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ...channel import ChannelResponse
from ...config import DEG, MM, Scene, load_scene
from ...engines import engine_options
from ...engines import render
from ...errors import OptionsError
from ...estimate.calibrate import fit_eq3, fit_eq3_pose
from ...geometry import project
from ...pipeline import estimate
from ...signal.channel import responsivity
from ..common import jsonable, truncation_json
from .options import PLACEMENTS, TwinOptions

__all__ = ["TwinResult", "run_twin", "with_tail", "table2_stats", "QUANTITIES"]

QUANTITIES = [("x", "x", 100.0, "cm"), ("y", "y", 100.0, "cm"), ("z", "z", 100.0, "cm"),
              ("alpha", "alpha", 1 / DEG, "deg"), ("beta", "beta", 1 / DEG, "deg"), ("gamma", "gamma", 1 / DEG, "deg")]


@dataclass
class TwinResult:
    """``cases``: per case its calibration fits, Table 2 per placement (groups and total), the
    multipath scale and run facts; ``options``; ``time_s``."""

    options: dict[str, Any]
    cases: list[dict[str, Any]]
    time_s: float

    def to_json(self) -> dict[str, Any]:
        return jsonable({"options": self.options, "placements": PLACEMENTS, "cases": self.cases,
                         "time_s": self.time_s})


# ============================================================================ pieces
def with_tail(resp: ChannelResponse, responsivity_a_per_w: float
              ) -> tuple[ChannelResponse, np.ndarray | None, float | None]:
    """The response with the reflection orders beyond the last traced one added as a geometric series.

    Per (pose, LED), r = P_B / P_{B−1} (the last two orders' total power; in a closed room the order
    ratio settles once the light has spread over the walls); the tail P_B r / (1 − r) is shared over
    the quadrants like order B. Returns the response, the tail power (P, L, Q) [W] and the mean
    ratio r over the LEDs seen [-] (None without at least two traced orders)."""
    mp = resp.multipath_w
    if mp is None or mp.shape[-1] < 2:
        return resp, None, None
    a, b = mp[..., -2].sum(-1), mp[..., -1].sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.clip(np.where(a > 0, b / a, 0.0), 0.0, 0.98)
    tail = mp[..., -1] * (r / (1 - r))[..., None]
    out = dataclasses.replace(resp, power_w=resp.power_w + tail, current_a=resp.current_a + responsivity_a_per_w * tail)
    return out, tail, float(np.mean(r[resp.status == 0]))


def _outliers(e: np.ndarray, k: float) -> np.ndarray:
    """Mask of the values within k σ of their mean (one pass, the paper's rule)."""
    f = np.isfinite(e)
    if f.sum() < 3:
        return f
    m, s = e[f].mean(), e[f].std(ddof=1)
    return f & (np.abs(e - m) <= k * s if s > 0 else f)


def table2_stats(errors: dict[str, np.ndarray], ok: np.ndarray, groups: list[np.ndarray], k: float) -> dict[str, Any]:
    """Table 2: per group (pose index arrays) and quantity, the mean, median and std of |error|
    after the 3σ rule on the signed error; the total row is the mean over the groups."""
    rows = []
    for idx in groups:
        row: dict[str, Any] = {}
        for q, key, scale, _ in QUANTITIES:
            e = errors[key][idx].ravel() * scale
            e = np.where(ok[idx].ravel(), e, np.nan)
            keep = _outliers(e, k)
            a = np.abs(e[keep])
            row[q] = {"mean": float(a.mean()) if a.size else None, "median": float(np.median(a)) if a.size else None,
                      "std": float(a.std(ddof=1)) if a.size > 1 else None, "n": int(a.size),
                      "dropped": int(np.isfinite(e).sum() - keep.sum())}
        rows.append(row)
    total = {q: {s: _mean_of([r[q][s] for r in rows]) for s in ("mean", "median", "std")} for q, *_ in QUANTITIES}
    return {"groups": rows, "total": total}


def _mean_of(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _grid(step: float, half: float = 0.9) -> np.ndarray:
    n = int(round(2 * half / step))
    v = np.linspace(-half, half, n + 1)
    X, Y = np.meshgrid(v, v, indexing="xy")
    return np.c_[X.ravel(), Y.ravel()]


def _case(name: str, scene: Scene, engine: str, opts: TwinOptions, cal_xy: np.ndarray,
          believed: np.ndarray | None, log) -> dict[str, Any]:
    t0 = time.perf_counter()
    cal_poses = np.array([[x, y, 0, 0, 0, g * DEG] for x, y in cal_xy for g in opts.calibration_gammas], float)
    ev = {pl: np.array([[x, y, 0, 0, 0, g * DEG] for (x, y) in pts for g in opts.gammas_deg], float)
          for pl, pts in PLACEMENTS.items()}
    allp = np.concatenate([cal_poses, *ev.values()])
    ro = {}
    if engine == "raytrace":
        ro = {"options": engine_options("raytrace", opts.engine, bounces=opts.bounces, seed=opts.seed, progress=False)}
    resp = render(scene, allp, engine=engine, **ro)
    tail, tail_ratio = resp.multipath_tail_w, None
    if engine == "raytrace" and opts.tail and opts.bounces != "all":
        before = resp.power_w.sum((1, 2))
        resp, tail, tail_ratio = with_tail(resp, responsivity(scene))
        # the automatic gain sees the traced orders only: lower its fill by the tail's largest share
        grow = float(np.max(resp.power_w.sum((1, 2)) / np.where(before > 0, before, np.inf)))
        scene = scene.replace("signal.gain_fill", scene.signal.gain_fill / max(grow, 1.0))
    leds = scene.led_positions if believed is None else believed
    nc = len(cal_poses)
    # --------------------------------------------------------------- calibration on known poses (one realization)
    cal_resp = resp.subset(np.arange(nc))
    m = estimate(scene, cal_poses, algorithm=opts.algorithm, realizations=1, seed=opts.seed, response=cal_resp,
                 led_positions=None if believed is None else np.broadcast_to(believed, (nc, 1) + believed.shape))
    meas = m.measurement
    px, py = meas.px[:, 0], meas.py[:, 0]
    xr = project(leds, cal_poses, scene.calibration.height)
    closed = fit_eq3(xr.reshape(-1, 2), px.ravel(), py.ravel(), scene.calibration.side)
    paper_obj, flat = fit_eq3_pose(leds, cal_poses, px, py, scene.calibration, algorithm=opts.algorithm, start=closed)
    fitted = scene.replace({"calibration.focal_scale": paper_obj.focal_scale,
                            "calibration.skew_rad": paper_obj.skew_rad,
                            "calibration.center_mm": [c / MM for c in paper_obj.center_m]})
    # --------------------------------------------------------------- the paper's evaluation per placement
    tables, paper_cal = {}, {}
    off = nc
    R = opts.realizations
    for pl, poses in ev.items():
        idx = np.arange(off, off + len(poses))
        off += len(poses)
        bel = None if believed is None else np.broadcast_to(believed, (len(poses), R) + believed.shape)
        groups = [np.array([i]) for i in range(len(poses))]
        for sc, store in ((fitted, tables), (scene, paper_cal)):
            e = estimate(sc, poses, algorithm=opts.algorithm, realizations=R, seed=opts.seed + 1,
                         response=resp.subset(idx), led_positions=bel)
            st = table2_stats(e.errors, e.ok, groups, opts.outlier_sigmas)
            st["ok_rate"] = float(e.ok.mean())
            st["clipped_rate"] = float(e.measurement.clipped.mean())
            st["gain_v_per_a"] = e.measurement.gain_v_per_a
            st["points_m"] = [list(p) for p in PLACEMENTS[pl]]
            store[pl] = st
    # --------------------------------------------------------------- multipath scale at the evaluation poses
    sub = resp.subset(np.arange(nc, len(allp)))
    mp: dict[str, Any] = {}
    if resp.multipath_w is not None:
        tot, dr = sub.power_w.sum(-1), sub.direct_w.sum(-1)
        p_all = np.stack(sub.ratios(), -1)
        d = dataclasses.replace(sub, power_w=sub.direct_w)
        p_dir = np.stack(d.ratios(), -1)
        kappa = np.linalg.norm(p_all, axis=-1) / np.linalg.norm(p_dir, axis=-1)
        ok = sub.status == 0
        mp = {"reflected_over_direct_mean": float(np.mean((tot - dr)[ok] / dr[ok])),
              "kappa_median": float(np.median(kappa[ok])), "kappa_range": [float(kappa[ok].min()), float(kappa[ok].max())],
              "tail_share_of_reflected": (float(tail.sum() / (resp.power_w - resp.direct_w).sum())
                                          if tail is not None else None),
              "bounces": opts.bounces, "tail_ratio_mean": tail_ratio,
              "truncation": truncation_json(resp)}
    fe = meas.front_end_json()
    log(f"{name}: λ = {paper_obj.focal_scale:.4f}, δ = {paper_obj.skew_rad:+.4f} rad, "
        f"z mean {tables['A']['total']['z']['mean']:.2f} cm ({time.perf_counter() - t0:.1f} s)")
    return {"case": name, "engine": engine, "scene": scene.name,
            "room_reflectance": None if scene.room is None else scene.room.materials.walls.reflectance,
            "calibration_closed_form": closed.as_dict(), "calibration_paper_objective": paper_obj.as_dict(),
            "skew_flatness": flat,
            "table2": tables, "table2_with_paper_calibration": paper_cal, "multipath": mp,
            "front_end": {"gain_v_per_a": fe["gain_v_per_a"], "difference_gain": fe["difference_gain"],
                          "ambient_w_m2": scene.signal.noise.ambient_w_m2, "noise": fe["noise"]},
            "time_s": time.perf_counter() - t0}


# ============================================================================ driver
def run_twin(scene: Scene | str = "aparicio2021-experiment-room", opts: TwinOptions | None = None,
             log: Callable[[str], None] | None = None) -> TwinResult:
    """Simulate every case of the module docstring and its Table 2."""
    opts = (opts or TwinOptions()).effective()
    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    base = load_scene(scene).replace({"signal.noise.mode": "physical", "signal.noise.ambient_w_m2": opts.ambient_w_m2})
    if base.room is None:
        raise OptionsError("scene: the twin needs a room (e.g. aparicio2021-experiment-room)")
    cal_xy = _grid(opts.calibration_step_m)
    free = base.replace("room", None)
    cases = [_case("free space", free, "analytic", opts, cal_xy, None, say)]
    for rho in opts.reflectances:
        mat = {"bsdf": "diffuse", "reflectance": float(rho)}
        sc = base.replace({"room.materials": {"walls": mat, "ceiling": mat, "floor": mat}})
        cases.append(_case(f"multipath ρ = {rho:g}", sc, "raytrace", opts, cal_xy, None, say))
    proto = load_scene("aparicio2021-experiment").receiver.model_dump(mode="json")
    cases.append(_case("aperture geometry", free.replace("receiver", proto), "analytic", opts, cal_xy, None, say))
    if opts.geometry_in_room:
        rho0 = base.room.materials.walls.reflectance
        cases.append(_case(f"aperture geometry + multipath ρ = {rho0:g}", base.replace("receiver", proto), "raytrace",
                           opts, cal_xy, None, say))
    rng = np.random.default_rng(np.random.SeedSequence([opts.seed, 0x1ED]))
    believed = free.led_positions + rng.normal(0.0, opts.led_sigma_m, free.led_positions.shape)
    c = _case(f"LED positions σ = {opts.led_sigma_m * 100:g} cm", free, "analytic", opts, cal_xy, believed, say)
    c["led_errors_m"] = (believed - free.led_positions).tolist()
    cases.append(c)
    return TwinResult(options=opts.model_dump(mode="json"), cases=cases, time_s=time.perf_counter() - t0)
