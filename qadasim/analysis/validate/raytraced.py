"""The ray-traced parts of the validation: direct-light incidence sweeps, (d) and (e) on the grid,
multipath by bounce order, and the LED pattern's effect on it.

Monte Carlo errors: ray-traced ratios carry σ_p from the tracer's per-quadrant standard errors
(quadrants taken as independent: σ²(p_x) = Σ_j ((s_j − p_x)/ΣQ)² σ_j², s_j = ±1); pose-level
standard errors propagate σ_p through eq. 3 and PnP by finite differences (per pose), and the
standard error of a grid mean treats poses as independent.

The ray tracer is called through :func:`qadasim.render` with the validation's
:class:`~qadasim.config.RaytraceOptions`; if it raises (missing backend), the caller reports the
part as :class:`~qadasim.analysis.common.Unavailable` with the reason.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr

from ...channel import ChannelResponse, Truncation
from ...config import Scene
from ...engines import render
from ...errors import BackendError, OptionsError
from ...estimate.calibrate import calibrate_scene
from ...geometry import as_poses, camera_directions
from ...sensor.laws import closed_forms, point_source_law, straddle_limit
from ...sensor.qada import ratios
from ..common import (DATA, OMIT, Failed, Part, PoseStats, Record, Unavailable, finite, mean_se, odd_slope_fit,
                      pose_map, pose_shift, pose_stats, ratio_stderr, solve_ratios, sweep_poses)
from .options import ValidateOptions
from .variants import free_space, law_receiver, narrow_leds

__all__ = ["AllOrders", "CalibratedOrders", "DirectVsAnalytic", "GeometricTail", "MultipathOrders", "OrderStage",
           "ParallelVsAnalytic", "PatternEffect", "PointSourceEffect", "RaytracedGrid", "SweepSlope", "SweepVariant",
           "SweepsResult", "multipath_orders", "point_scale", "pose_sigma", "raytrace_grid", "raytrace_pattern",
           "raytrace_sweeps"]


@dataclass(frozen=True)
class SweepSlope(Record):
    """Slope |dp_x/d tanθ| of a law-receiver sweep: ``measured`` ± ``stderr`` (None with fewer than
    3 straddling ``points``) against the ``closed_form`` of the ``law`` named, and their z-score [-]."""

    measured: float | None
    stderr: float | None
    closed_form: float
    law: str
    z: float | None
    points: int


@dataclass(frozen=True)
class SweepVariant(Record):
    """One ray-traced sweep against the analytic model: the LED ``source`` (point | parallel), its
    ``time_s`` [s], the RMS z-score of the ratios (ray traced − analytic)/σ_p, max |Δp| and max σ_p
    [-]; law receivers also the RMS z-score against the point-source law (point source) and the
    slope. Not in the JSON: ``px_rt``, ``px_an``, ``sigma_p`` (n,) [-] along the sweep."""

    source: str
    time_s: float
    z_rms: float | None
    max_abs_diff: float | None
    max_sigma_p: float | None
    z_rms_vs_point_law: float | None = field(default=None, metadata=OMIT)
    slope: SweepSlope | None = field(default=None, metadata=OMIT)
    px_rt: np.ndarray | None = field(default=None, metadata=DATA)
    px_an: np.ndarray | None = field(default=None, metadata=DATA)
    sigma_p: np.ndarray | None = field(default=None, metadata=DATA)

    @property
    def z_reference(self) -> tuple[float | None, str]:
        """The z-score a verdict uses and what it compares with: the point-source law where known."""
        if self.z_rms_vs_point_law is not None:
            return self.z_rms_vs_point_law, "the point-source law"
        return self.z_rms, "the analytic model"


@dataclass(frozen=True)
class SweepsResult(Part):
    """Ray-traced incidence sweeps (one LED ``led_height_m`` [m] straight above, receiver tilted) per
    receiver variant; ``t`` (n,) the swept tangents [-] (not in the JSON)."""

    led_height_m: float
    variants: dict[str, SweepVariant]
    t: np.ndarray = field(metadata=DATA)


@dataclass(frozen=True)
class DirectVsAnalytic(Record):
    """(d): the traced direct light against the analytic model, per ratio: RMS z-score [-], max |Δp|
    [-] and the median σ_p [-], over the (pose, LED) pairs that furniture does not shadow (the
    analytic model has no furniture); ``shadowed_pairs`` counts the others."""

    z_rms: float | None
    max_abs_dp: float | None
    median_sigma_p: float | None
    shadowed_pairs: int = 0


@dataclass(frozen=True)
class ParallelVsAnalytic(Record):
    """The direct light traced with parallel rays (the analytic model's assumption) against the
    analytic model: RMS z-score [-] and max |Δp| [-]."""

    z_rms: float | None
    max_abs_dp: float | None


@dataclass(frozen=True)
class PointSourceEffect(Record):
    """Point source − parallel rays (the LEDs' finite distance): the p scale (pooled, and its first
    order (l − g)/(k·l − g)) [-], the mean Δz ± s.e. [mm] and the pose shift."""

    p_scale: float | None
    p_scale_first_order: float | None
    dz_mean_mm: float | None
    dz_mean_stderr_mm: float | None
    shift_vs_parallel: PoseStats


@dataclass(frozen=True)
class OrderStage(Record):
    """p and pose with the light up to one cumulative bounce ``order`` (0: direct; "all": every order).

    =========================  ===================================================================
    power_ratio_to_direct      mean total / direct power [-]
    p_scale, p_scale_stderr    pooled p scale κ = Σ p·p₀ / Σ p₀² vs direct only, ± s.e. [-]
    dp_mean_abs, dp_max_abs    mean and max |p − p₀| [-]
    median_sigma_p             median σ_p [-]
    p_scale_pose_median        median of the per-pose κ [-]
    dz_*_mm                    z shift vs direct only: mean ± s.e., median, at the centre pose,
                               median σ [mm]
    shift_vs_direct            the pose shift vs direct light only
    error_vs_truth             the pose error vs the truth
    =========================  ===================================================================
    """

    order: int | str
    power_ratio_to_direct: float | None
    p_scale: float
    p_scale_stderr: float
    dp_mean_abs: float | None
    dp_max_abs: float | None
    median_sigma_p: float | None
    p_scale_pose_median: float | None
    dz_mean_mm: float | None
    dz_mean_stderr_mm: float | None
    dz_median_mm: float | None
    dz_centre_mm: float | None
    dz_median_sigma_mm: float | None
    shift_vs_direct: PoseStats
    error_vs_truth: PoseStats


@dataclass(frozen=True)
class AllOrders(OrderStage):
    """Every order (the engine's converged tail): an :class:`OrderStage` with the tail's mean power
    over the direct [-] and what the engine's truncation leaves out."""

    tail_power_ratio: float
    truncation: Truncation | None


@dataclass(frozen=True)
class GeometricTail(Record):
    """The orders beyond the traced ones, extrapolated geometrically: the power ratio of one order
    to the previous [-] and the missing power over the direct [-] (not traced)."""

    ratio_per_order: float
    missing_power_ratio: float


@dataclass(frozen=True)
class CalibratedOrders(Record):
    """An eq.-3 calibration fitted to the traced ratios: its focal scale λ [-] and the pose error
    it leaves."""

    focal_scale: float
    error_vs_truth: PoseStats


@dataclass(frozen=True)
class MultipathOrders(Record):
    """p and pose against the cumulative order 0 … B (and all orders, where traced), the power per
    order over the direct [-], the geometric tail estimate (bounded orders only), and what an eq.-3
    calibration fitted to the traced ratios leaves (``direct``, ``all_orders``). Not in the JSON:
    ``dz`` (order, gamma, y, x) the z shift vs direct light only [m], all orders last."""

    orders: tuple[OrderStage, ...]
    per_order_power_ratio: tuple[float, ...]
    geometric_tail_estimate: GeometricTail | None
    all_orders: AllOrders | None
    calibrated: dict[str, CalibratedOrders | Failed]
    dz: xr.DataArray = field(metadata=DATA)

    @property
    def last(self) -> OrderStage:
        """All orders where traced, else the highest traced order."""
        return self.all_orders or self.orders[-1]


@dataclass(frozen=True)
class PatternEffect(Part):
    """The narrow-LED-pattern room variant (half-power half angle ``half_angle_deg`` [deg], ``bounces``
    orders): at its last order the power over the direct, κ ± s.e. [-], the mean Δz ± s.e. [mm]
    and the pose shift vs direct light only."""

    half_angle_deg: float
    bounces: int
    power_ratio_to_direct: float | None
    p_scale: float
    p_scale_stderr: float
    dz_mean_mm: float | None
    dz_mean_stderr_mm: float | None
    shift_vs_direct: PoseStats


@dataclass(frozen=True)
class RaytracedGrid(Part):
    """(d) and (e) on the grid: the traced ``bounces``, whether the scene has a ``room``, the run
    ``time_s`` [s] and ``rays`` traced, (d) against the analytic model, the parallel-ray run (or
    why it is missing) and the point-source effect it gives. Not in the JSON: the full
    ``response``, its ``direct`` part as a response and the multipath orders (room scenes; the
    driver writes them apart)."""

    bounces: int
    room: bool
    time_s: float
    rays: int
    direct_vs_analytic: DirectVsAnalytic
    parallel_vs_analytic: ParallelVsAnalytic | Unavailable
    point_source_effect: PointSourceEffect | None = field(default=None, metadata=OMIT)
    response: ChannelResponse | None = field(default=None, metadata=DATA)
    direct: ChannelResponse | None = field(default=None, metadata=DATA)
    multipath: MultipathOrders | None = field(default=None, metadata=DATA)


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
    variants: dict[str, SweepVariant] = {}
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
        rec = dict(source=source, time_s=time.perf_counter() - t0,
                   z_rms=finite(np.sqrt(np.mean(z[good] ** 2))) if good.any() else None,
                   max_abs_diff=finite(np.nanmax(np.abs(pr[:, 0] - pa[:, 0]))), max_sigma_p=finite(np.nanmax(sp)),
                   px_rt=pr[:, 0], px_an=pa[:, 0], sigma_p=sp)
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
            # fewer than 3 straddling points: no slope to measure
            m, se, zs = (None, None, None) if f is None else (-f[0], f[1], (-f[0] - cf) / f[1])
            rec["slope"] = SweepSlope(m, se, float(cf), law_name, zs, int(sel.sum()))
        variants[name] = SweepVariant(**rec)
    return SweepsResult(H, variants, t)


def raytrace_grid(scene: Scene, poses: np.ndarray, opts: ValidateOptions) -> RaytracedGrid:
    """(d) and (e) on the grid (first γ) and multipath by bounce order, with the scene's eq.-3
    calibration."""
    has_room = scene.room is not None
    B = opts.engine.resolved_bounces(has_room)
    truth = as_poses(poses)
    t0 = time.perf_counter()
    rt = _raytrace(scene, truth, B, opts, "point")
    time_s = time.perf_counter() - t0
    free = scene.replace(free_space()) if has_room else scene
    an = render(free, truth)
    # (d) direct vs analytic, per ratio, in units of the tracer's standard error
    dse = rt.direct_stderr_w if rt.direct_stderr_w is not None else rt.stderr_w
    d_resp = replace(rt, power_w=rt.direct_w, current_a=scene.led_responsivity[:, None] * rt.direct_w,
                     stderr_w=dse, multipath_w=None)
    pd = np.stack(d_resp.ratios(), -1)
    pa = np.stack(an.ratios(), -1)
    sd = np.stack(ratio_stderr(rt.direct_w, dse), -1)
    shade = scene.room.shadowed(truth[:, :3], np.array([led.position_m for led in scene.leds])) \
        if has_room else np.zeros(pd.shape[:2], bool)
    with np.errstate(divide="ignore", invalid="ignore"):    # σ = 0 where a ratio saturates or no light
        z = (pd - pa) / sd
    seen = ~shade[..., None]
    good = np.isfinite(z) & (sd > 0) & seen
    dp = np.where(seen, np.abs(pd - pa), np.nan)
    dva = DirectVsAnalytic(finite(np.sqrt(np.mean(z[good] ** 2))) if good.any() else None,
                           finite(np.nanmax(dp)) if np.isfinite(dp).any() else None,
                           finite(np.nanmedian(np.where(seen, sd, np.nan))), int(shade.sum()))
    point = None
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
        parallel = ParallelVsAnalytic(finite(np.sqrt(np.mean(zp[gp] ** 2))) if gp.any() else None,
                                      finite(np.nanmax(np.abs(pp - pa))))
        point = PointSourceEffect(finite(np.sum(pd[m] * pp[m]) / np.sum(pp[m] ** 2)),
                                  finite(np.mean(point_scale(scene, truth))), finite(zm * 1e3), finite(zse * 1e3),
                                  pose_stats(dd))
    except (BackendError, OptionsError) as e:     # the ray tracer is optional: report why a part is missing
        parallel = Unavailable.because(e)
    mpo = multipath_orders(scene, truth, rt, opts) if has_room else None
    return RaytracedGrid(B, has_room, time_s, int(rt.rays_traced), dva, parallel, point, rt, d_resp, mpo)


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
    lit = P_dir > 0                  # furniture can shadow an LED: no direct light to compare with there
    centre = int(np.argmin(np.linalg.norm(truth[:, :2], axis=1)))

    def over_direct(pw) -> float | None:
        """Mean power ratio to the direct light over the lit (pose, LED) pairs [-]."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return finite(np.nanmean(np.where(lit, pw.sum(-1) / P_dir, np.nan))) if lit.any() else None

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
        rec = dict(order=order, power_ratio_to_direct=over_direct(pw) if order != 0 else 1.0,
                   p_scale=kappa, p_scale_stderr=kse,
                   dp_mean_abs=finite(np.mean(np.abs(dp))) if dp.size else None,
                   dp_max_abs=finite(np.max(np.abs(dp))) if dp.size else None,
                   median_sigma_p=finite(np.nanmedian(sp)), p_scale_pose_median=finite(np.nanmedian(kap_pose)),
                   dz_mean_mm=finite(zm * 1e3), dz_mean_stderr_mm=finite(zse * 1e3),
                   dz_median_mm=finite(np.nanmedian(d[:, 2]) * 1e3), dz_centre_mm=finite(d[centre, 2] * 1e3),
                   dz_median_sigma_mm=finite(np.nanmedian(sig[:, 2]) * 1e3),
                   shift_vs_direct=pose_stats(d), error_vs_truth=pose_stats(sh))
        return rec, d[:, 2]

    orders, dz = [], []
    for b in range(B + 1):
        pw = rt.direct_w + mp[..., :b].sum(-1)
        se = rt.stderr_w if (b == B and tail is None) else np.sqrt(dse**2 + np.sum(mse[..., :b] ** 2, axis=-1))
        rec, d = stage(b, pw, se)
        orders.append(OrderStage(**rec))
        dz.append(d)
    # what an eq.-3 calibration fitted to the traced ratios (direct only, and all orders) leaves
    calibrated: dict[str, CalibratedOrders | Failed] = {}
    for name, pw in (("direct", rt.direct_w), ("all_orders", rt.power_w)):   # power_w: every order traced (and the tail)
        p = np.stack(ratios(pw), -1)
        try:
            sc_c, _ = calibrate_scene(scene, truth, p[..., 0], p[..., 1])
        except ValueError as e:
            calibrated[name] = Failed(str(e))
            continue
        est, _ = solve_ratios(sc_c, p[..., 0], p[..., 1], ok, opts.algorithm)
        calibrated[name] = CalibratedOrders(sc_c.calibration.focal_scale, pose_stats(pose_shift(est, truth)))

    per_order = [over_direct(mp[..., k]) for k in range(B)]
    all_orders, geo = None, None
    if tail is not None:                               # every order: the engine's converged tail
        rec, d = stage("all", rt.power_w, rt.stderr_w)
        all_orders = AllOrders(**rec, tail_power_ratio=over_direct(tail),
                               truncation=getattr(rt.diagnostics, "truncation", None))
        dz.append(d)
    elif B >= 2 and per_order[-2] and per_order[-1] is not None:
        q = per_order[-1] / per_order[-2]
        if 0 < q < 1:
            geo = GeometricTail(q, per_order[-1] * q / (1 - q))
    labels = [*range(B + 1), *(["all"] if all_orders else [])]
    maps = xr.concat([pose_map(v, truth, "dz", "m") for v in dz], xr.DataArray(labels, dims="order", name="order"))
    return MultipathOrders(tuple(orders), tuple(per_order), geo, all_orders, calibrated, maps)


def raytrace_pattern(scene: Scene, poses: np.ndarray, opts: ValidateOptions, B: int) -> PatternEffect:
    """The narrow-pattern room variant: its multipath-induced pose shift (all traced orders)."""
    sc = scene.replace({"leds": narrow_leds(scene, opts.pattern_half_deg), "name": f"{scene.name}-narrow"})
    rt = _raytrace(sc, poses, B, opts, "point")
    last = multipath_orders(sc, as_poses(poses), rt, opts).last
    return PatternEffect(opts.pattern_half_deg, B, last.power_ratio_to_direct, last.p_scale, last.p_scale_stderr,
                         last.dz_mean_mm, last.dz_mean_stderr_mm, last.shift_vs_direct)
