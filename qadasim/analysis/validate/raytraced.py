"""The ray-traced parts of the validation: direct-light incidence sweeps, (d) and (e) on the grid,
multipath by bounce order, and the LED pattern's effect on it.

Monte Carlo errors: ray-traced ratios carry σ_p from the tracer's per-quadrant standard errors
(quadrants taken as independent: σ²(p_x) = Σ_j ((s_j − p_x)/ΣQ)² σ_j², s_j = ±1); pose-level
standard errors propagate σ_p through eq. 3 and PnP by finite differences (per pose), and the
standard error of a grid mean treats poses as independent.

The ray tracer is called through :func:`qadasim.render` with the validation's
:class:`~qadasim.config.RaytraceOptions`; if it raises (missing backend), the caller reports the
part as unavailable with the reason.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ...channel import ChannelResponse
from ...config import Scene
from ...engines import render
from ...errors import BackendError, OptionsError
from ...estimate.calibrate import calibrate_scene
from ...geometry import as_poses, camera_directions
from ...sensor.laws import closed_forms, point_source_law, straddle_limit
from ...sensor.qada import ratios
from ..common import (finite, mean_se, odd_slope_fit, pose_shift, pose_stats, ratio_stderr, solve_ratios, sweep_poses,
                      truncation_json, unavailable)
from .options import ValidateOptions
from .variants import free_space, law_receiver, narrow_leds

__all__ = ["SweepsResult", "RaytracedGrid", "MultipathOrders", "pose_sigma", "point_scale", "raytrace_sweeps",
           "raytrace_grid", "multipath_orders", "raytrace_pattern"]


@dataclass
class SweepsResult:
    """Ray-traced incidence sweeps: ``summary`` (JSON-ready), ``t`` (n,) tangents [-], ``curves``
    variant → ``px_rt``, ``px_an``, ``sigma_p`` (n,) [-]."""

    summary: dict[str, Any]
    t: np.ndarray
    curves: dict[str, dict[str, np.ndarray]]

    def to_json(self) -> dict[str, Any]:
        return self.summary


@dataclass
class MultipathOrders:
    """p and pose against the cumulative order 0 … B (and all orders): ``summary`` (JSON-ready) and
    ``dz`` (B + 1 or B + 2, P) the z shift vs direct light only [m], all orders last."""

    summary: dict[str, Any]
    dz: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return self.summary


@dataclass
class RaytracedGrid:
    """(d) and (e) on the grid: ``summary`` (JSON-ready), the full ``response``, its ``direct`` part
    as a response, and the multipath orders (room scenes)."""

    summary: dict[str, Any]
    response: ChannelResponse
    direct: ChannelResponse
    multipath: MultipathOrders | None

    def to_json(self) -> dict[str, Any]:
        return self.summary


def _raytrace(scene: Scene, poses: np.ndarray, bounces: int, opts: ValidateOptions, source: str) -> ChannelResponse:
    return render(scene, poses, engine="raytrace", options=opts.raytrace_options(bounces=bounces, source=source))


def pose_sigma(scene: Scene, px, py, ok, spx, spy, algorithm: str, eps: float = 1e-5):
    """(P, 6) standard deviation of the eq.-3 + PnP pose from ratio standard errors (P, L), by
    central differences of the pose with respect to each ratio (linear propagation)."""
    P, L = px.shape
    var = np.zeros((P, 6))
    base, _ = solve_ratios(scene, px, py, ok, algorithm)
    for which, sig in ((0, spx), (1, spy)):
        for k in range(L):
            a = [np.array(px, float), np.array(py, float)]
            b = [np.array(px, float), np.array(py, float)]
            a[which][:, k] += eps
            b[which][:, k] -= eps
            ea, _ = solve_ratios(scene, a[0], a[1], ok, algorithm)
            eb, _ = solve_ratios(scene, b[0], b[1], ok, algorithm)
            d = pose_shift(ea, as_poses(np.nan_to_num(eb))) / (2 * eps)
            var += (d * np.nan_to_num(sig[:, k])[:, None]) ** 2
    out = np.sqrt(var)
    out[~np.all(np.isfinite(base), axis=1)] = np.nan
    return out



def point_scale(scene: Scene, poses: np.ndarray) -> np.ndarray:
    """(P, L) p(point source) / p(parallel rays) = (l − g)/(k·l − g), k = 1 + h/D⊥ (straddling)."""
    v, d = camera_directions(scene.led_positions, poses)
    a, g = scene.receiver.aperture, scene.receiver.diode.gap
    k = 1 + a.height / (d * v[..., 2])
    return (a.side - g) / (k * a.side - g)


def raytrace_sweeps(scene: Scene, opts: ValidateOptions, tan_max: float, n: int) -> SweepsResult:
    """Ray-traced direct-light p-vs-incidence sweeps (one LED straight above, receiver tilted) for
    the law receiver, and the thickness and window variants, against the analytic model."""
    rcv = scene.receiver
    H = float(np.mean(scene.led_positions[:, 2]) - scene.grid.z_m)
    led = scene.leds[0].model_dump(mode="json") | {"position_m": [0.0, 0.0, H]}
    T = rcv.aperture.thickness_mm or opts.thickness_mm
    win = (rcv.window.model_dump(mode="json") if rcv.window is not None
           else {"thickness_mm": opts.window_mm, "refractive_index": opts.window_index, "fresnel": True})
    thick = law_receiver() | {"receiver.aperture.thickness_mm": T}
    window = law_receiver() | {"receiver.window": win}
    recvs = {"law": (law_receiver(), "point"), "law, parallel rays": (law_receiver(), "parallel"),
             "thickness": (thick, "point"), "thickness, parallel rays": (thick, "parallel"),
             "window": (window, "point"), "window, parallel rays": (window, "parallel")}
    t = np.linspace(0.0, tan_max, n)
    poses = sweep_poses(t)
    out: dict[str, Any] = {"available": True, "led_height_m": H, "variants": {}}
    curves: dict[str, dict[str, np.ndarray]] = {}
    for name, (upd, source) in recvs.items():
        sc = scene.replace(upd | free_space() | {"leds": [led], "name": f"{scene.name}-sweep"})
        t0 = time.perf_counter()
        rt = _raytrace(sc, poses, 0, opts, source)
        an = render(sc, poses)
        pr, _ = rt.ratios()
        pa, _ = an.ratios()
        sp, _ = ratio_stderr(rt.power_w, rt.stderr_w)
        sp = sp[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (pr[:, 0] - pa[:, 0]) / sp
        good = np.isfinite(z) & (sp > 0)
        curves[name] = {"px_rt": pr[:, 0], "px_an": pa[:, 0], "sigma_p": sp}
        rec = {"source": source, "time_s": time.perf_counter() - t0,
               "z_rms": finite(np.sqrt(np.mean(z[good] ** 2))) if good.any() else None,
               "max_abs_diff": finite(np.nanmax(np.abs(pr[:, 0] - pa[:, 0]))),
               "max_sigma_p": finite(np.nanmax(sp))}
        if name.startswith("law"):
            rl = sc.receiver
            tl = straddle_limit(rl)
            sel = (t < 0.9 * tl) & np.isfinite(pr[:, 0]) & (sp > 0)
            if source == "point":   # the finite-distance law, not the analytic (parallel) model
                pl = point_source_law(rl, t, H)
                with np.errstate(divide="ignore", invalid="ignore"):
                    zl = (pr[:, 0] - pl) / sp
                rec["z_rms_vs_point_law"] = finite(np.sqrt(np.mean(zl[sel] ** 2)))
                cf = 2 * rl.aperture.height / ((1 + rl.aperture.height / H) * rl.aperture.side - rl.diode.gap)
                law_name = "2h/((1 + h/H)·l − g)"
            else:
                cf = closed_forms(rl)["slope_abs"]
                law_name = "2h/(l − g)"
            f = odd_slope_fit(t[sel], pr[sel, 0], sp[sel])
            rec["slope"] = {"measured": None, "stderr": None, "closed_form": float(cf), "law": law_name,
                            "z": None, "points": int(sel.sum())}
            if f is not None:     # fewer than 3 straddling points: no slope to measure
                rec["slope"] |= {"measured": -f[0], "stderr": f[1], "z": (-f[0] - cf) / f[1]}
        out["variants"][name] = rec
    return SweepsResult(summary=out, t=t, curves=curves)


def raytrace_grid(scene: Scene, poses: np.ndarray, opts: ValidateOptions) -> RaytracedGrid:
    """(d) and (e) on the grid (first γ) and multipath by bounce order, with the scene's eq.-3
    calibration."""
    has_room = scene.room is not None
    B = opts.engine.resolved_bounces(has_room)
    truth = as_poses(poses)
    out: dict[str, Any] = {"available": True, "bounces": B, "room": has_room}
    t0 = time.perf_counter()
    rt = _raytrace(scene, truth, B, opts, "point")
    out["time_s"] = time.perf_counter() - t0
    out["rays"] = int(rt.rays_traced)
    free = scene.replace(free_space()) if has_room else scene
    an = render(free, truth)
    # (d) direct vs analytic, per ratio, in units of the tracer's standard error
    dse = rt.direct_stderr_w if rt.direct_stderr_w is not None else rt.stderr_w
    d_resp = replace(rt, power_w=rt.direct_w, current_a=scene.receiver.diode.responsivity_a_per_w * rt.direct_w,
                     stderr_w=dse, multipath_w=None)
    pd = np.stack(d_resp.ratios(), -1)
    pa = np.stack(an.ratios(), -1)
    sd = np.stack(ratio_stderr(rt.direct_w, dse), -1)
    z = (pd - pa) / sd
    good = np.isfinite(z) & (sd > 0)
    out["direct_vs_analytic"] = {"z_rms": finite(np.sqrt(np.mean(z[good] ** 2))) if good.any() else None,
                                 "max_abs_dp": finite(np.nanmax(np.abs(pd - pa))),
                                 "median_sigma_p": finite(np.nanmedian(sd))}
    # the same direct light with parallel rays (the analytic model's assumption): the tracer must
    # then agree with the analytic model to its stated error; point − parallel is the effect of the
    # LEDs' finite distance (spot magnified by 1 + h/D⊥: p shrinks, the receiver seems lower by ≈ h)
    try:
        rp = _raytrace(free, truth, 0, opts, "parallel")
        pp = np.stack(rp.ratios(), -1)
        sp = np.stack(ratio_stderr(rp.direct_w, rp.stderr_w), -1)
        with np.errstate(divide="ignore", invalid="ignore"):   # σ = 0 where a ratio saturates
            zp = (pp - pa) / sp
        gp = np.isfinite(zp) & (sp > 0)
        e_pt, _ = solve_ratios(scene, pd[..., 0], pd[..., 1], d_resp.ok, opts.algorithm)
        e_pl, _ = solve_ratios(scene, pp[..., 0], pp[..., 1], rp.ok, opts.algorithm)
        dd = pose_shift(e_pt, as_poses(np.nan_to_num(e_pl)))
        dd[~np.all(np.isfinite(e_pl), axis=1)] = np.nan
        sig = pose_sigma(scene, pd[..., 0], pd[..., 1], d_resp.ok, sd[..., 0], sd[..., 1], opts.algorithm)
        sig_p = pose_sigma(scene, pp[..., 0], pp[..., 1], rp.ok, sp[..., 0], sp[..., 1], opts.algorithm)
        zm, zse = mean_se(dd[:, 2], np.sqrt(sig[:, 2] ** 2 + sig_p[:, 2] ** 2))
        m = np.isfinite(pd) & np.isfinite(pp)
        out["parallel_vs_analytic"] = {"z_rms": finite(np.sqrt(np.mean(zp[gp] ** 2))) if gp.any() else None,
                                       "max_abs_dp": finite(np.nanmax(np.abs(pp - pa)))}
        out["point_source_effect"] = {
            "p_scale": finite(np.sum(pd[m] * pp[m]) / np.sum(pp[m] ** 2)),
            "p_scale_first_order": finite(np.mean(point_scale(scene, truth))),
            "dz_mean_mm": finite(zm * 1e3), "dz_mean_stderr_mm": finite(zse * 1e3),
            "shift_vs_parallel": pose_stats(dd)}
    except (BackendError, OptionsError) as e:     # the ray tracer is optional: report why a part is missing
        out["parallel_vs_analytic"] = unavailable(e)
    mpo = multipath_orders(scene, truth, rt, opts) if has_room else None
    return RaytracedGrid(summary=out, response=rt, direct=d_resp, multipath=mpo)


def multipath_orders(scene: Scene, truth: np.ndarray, rt: ChannelResponse, opts: ValidateOptions) -> MultipathOrders:
    """p and pose against the cumulative order 0 (direct) … B, with standard errors, and with all
    orders (``all_orders``, when the response holds the tail of ``bounces = "all"``)."""
    mp = rt.multipath_w if rt.multipath_w is not None else np.zeros(rt.direct_w.shape + (0,))
    B = mp.shape[-1]
    tail = rt.multipath_tail_w
    dse = rt.direct_stderr_w if rt.direct_stderr_w is not None else rt.stderr_w
    mse = rt.multipath_stderr_w if rt.multipath_stderr_w is not None else np.zeros_like(mp)
    ok = rt.ok
    p0 = np.stack(ratios(rt.direct_w), -1)
    est0, _ = solve_ratios(scene, p0[..., 0], p0[..., 1], ok, opts.algorithm)
    P_dir = rt.direct_w.sum(-1)
    centre = int(np.argmin(np.linalg.norm(truth[:, :2], axis=1)))

    def stage(order, pw, se):
        p = np.stack(ratios(pw), -1)
        sp = np.stack(ratio_stderr(pw, se), -1)
        est, _ = solve_ratios(scene, p[..., 0], p[..., 1], ok, opts.algorithm)
        sh = pose_shift(est, truth)
        d = pose_shift(est, as_poses(np.nan_to_num(est0)))
        d[~np.all(np.isfinite(est0), axis=1)] = np.nan
        sig = pose_sigma(scene, p[..., 0], p[..., 1], ok, sp[..., 0], sp[..., 1], opts.algorithm) \
            if order != 0 else np.zeros_like(sh)
        m = np.isfinite(p0) & np.isfinite(p) & ok[..., None]
        dp = (p - p0)[m]
        # radial scale of p vs the direct-only p: κ = Σ p p₀ / Σ p₀² (κ < 1: image shrinks)
        kappa = float(np.sum(p[m] * p0[m]) / np.sum(p0[m] ** 2)) if m.any() else float("nan")
        kse = float(np.sqrt(np.sum((p0[m] * sp[m]) ** 2)) / np.sum(p0[m] ** 2)) if m.any() else float("nan")
        zm, zse = mean_se(d[:, 2], sig[:, 2])
        # per-pose scale (the pooled κ is weighted towards the large-|p| poses at the grid's edge)
        num = np.nansum(np.where(m, p * p0, 0.0), axis=(1, 2))
        den = np.nansum(np.where(m, p0 * p0, 0.0), axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            kap_pose = num / den
        rec = {"order": order, "power_ratio_to_direct": finite(np.nanmean(pw.sum(-1) / P_dir)) if order != 0 else 1.0,
               "p_scale": kappa, "p_scale_stderr": kse,
               "dp_mean_abs": finite(np.mean(np.abs(dp))) if dp.size else None,
               "dp_max_abs": finite(np.max(np.abs(dp))) if dp.size else None,
               "median_sigma_p": finite(np.nanmedian(sp)),
               "p_scale_pose_median": finite(np.nanmedian(kap_pose)),
               "dz_mean_mm": finite(zm * 1e3), "dz_mean_stderr_mm": finite(zse * 1e3),
               "dz_median_mm": finite(np.nanmedian(d[:, 2]) * 1e3),
               "dz_centre_mm": finite(d[centre, 2] * 1e3),
               "dz_median_sigma_mm": finite(np.nanmedian(sig[:, 2]) * 1e3),
               "shift_vs_direct": pose_stats(d), "error_vs_truth": pose_stats(sh)}
        return rec, d[:, 2]

    orders, dz = [], []
    for b in range(B + 1):
        pw = rt.direct_w + mp[..., :b].sum(-1)
        se = rt.stderr_w if (b == B and tail is None) else np.sqrt(dse**2 + np.sum(mse[..., :b] ** 2, axis=-1))
        rec, d = stage(b, pw, se)
        orders.append(rec)
        dz.append(d)
    # what an eq.-3 calibration fitted to the traced ratios (direct only, and all orders) leaves
    calibrated = {}
    for name, pw in (("direct", rt.direct_w), ("all_orders", rt.power_w)):   # power_w: every order traced (and the tail)
        p = np.stack(ratios(pw), -1)
        try:
            sc_c, _ = calibrate_scene(scene, truth, p[..., 0], p[..., 1])
        except ValueError as e:
            calibrated[name] = {"error": str(e)}
            continue
        est, _ = solve_ratios(sc_c, p[..., 0], p[..., 1], ok, opts.algorithm)
        calibrated[name] = {"focal_scale": sc_c.calibration.focal_scale,
                            "error_vs_truth": pose_stats(pose_shift(est, truth))}

    per_order = [float(np.nanmean(mp[..., k].sum(-1) / P_dir)) for k in range(B)]
    summary = {"orders": orders, "per_order_power_ratio": per_order, "geometric_tail_estimate": None,
               "all_orders": None}
    if tail is not None:                               # every order: the engine's converged tail
        rec, d = stage("all", rt.power_w, rt.stderr_w)
        summary["all_orders"] = rec | {"tail_power_ratio": float(np.nanmean(tail.sum(-1) / P_dir)),
                                       "truncation": truncation_json(rt)}
        dz.append(d)
    elif B >= 2 and per_order[-2] > 0:
        q = per_order[-1] / per_order[-2]
        if 0 < q < 1:
            summary["geometric_tail_estimate"] = {"ratio_per_order": q, "missing_power_ratio": per_order[-1] * q / (1 - q)}
    summary["calibrated"] = calibrated
    return MultipathOrders(summary=summary, dz=np.array(dz))


def raytrace_pattern(scene: Scene, poses: np.ndarray, opts: ValidateOptions, B: int) -> dict[str, Any]:
    """The narrow-pattern room variant: its multipath-induced pose shift (all traced orders)."""
    sc = scene.replace({"leds": narrow_leds(scene, opts.pattern_half_deg), "name": f"{scene.name}-narrow"})
    rt = _raytrace(sc, poses, B, opts, "point")
    mpo = multipath_orders(sc, as_poses(poses), rt, opts)
    last = mpo.summary["all_orders"] or mpo.summary["orders"][-1]
    return {"available": True, "half_angle_deg": opts.pattern_half_deg, "bounces": B,
            "power_ratio_to_direct": last["power_ratio_to_direct"], "p_scale": last["p_scale"],
            "p_scale_stderr": last["p_scale_stderr"], "dz_mean_mm": last["dz_mean_mm"],
            "dz_mean_stderr_mm": last["dz_mean_stderr_mm"], "shift_vs_direct": last["shift_vs_direct"]}
