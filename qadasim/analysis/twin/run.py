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
from dataclasses import dataclass, field
from typing import Callable, Generic, TypeVar

import numpy as np

from ...channel import ChannelResponse, Truncation
from ...config import DEG, MM, Scene, load_scene
from ...engines import engine_options
from ...engines import render
from ...errors import OptionsError
from ...estimate.calibrate import CalibrationFit, fit_eq3, fit_eq3_pose
from ...estimate.solvers import get_solver
from ...geometry import project
from ...pipeline import estimate
from ...signal.channel import responsivity
from ..common import EMPTY, FLAT, OMIT, Record
from .options import PLACEMENTS, TwinOptions

__all__ = ["ErrorStats", "FrontEnd", "MultipathScale", "PerQuantity", "PlacementTable", "Table2", "TotalStats",
           "TwinCase", "TwinResult", "run_twin", "with_tail", "table2_stats", "QUANTITIES"]

QUANTITIES = [("x", "x", 100.0, "cm"), ("y", "y", 100.0, "cm"), ("z", "z", 100.0, "cm"),
              ("alpha", "alpha", 1 / DEG, "deg"), ("beta", "beta", 1 / DEG, "deg"), ("gamma", "gamma", 1 / DEG, "deg")]

T = TypeVar("T")


@dataclass(frozen=True)
class PerQuantity(Record, Generic[T]):
    """One value per pose quantity of :data:`QUANTITIES`: x, y, z [cm], α, β, γ [deg]."""

    x: T
    y: T
    z: T
    alpha: T
    beta: T
    gamma: T


@dataclass(frozen=True)
class ErrorStats(Record):
    """|error| of one quantity over one group after the 3σ rule: mean, median, std (None: too few
    values) [cm or deg], the values kept ``n`` and ``dropped`` [-]."""

    mean: float | None
    median: float | None
    std: float | None
    n: int
    dropped: int


@dataclass(frozen=True)
class TotalStats(Record):
    """Table 2's 'Total' row for one quantity: the mean over the groups of their mean, median and
    std [cm or deg] (None: no group has one)."""

    mean: float | None
    median: float | None
    std: float | None


@dataclass(frozen=True)
class Table2(Record):
    """Table 2: per group (one point × γ) the :class:`ErrorStats` of each quantity, and the total row."""

    groups: tuple[PerQuantity[ErrorStats], ...]
    total: PerQuantity[TotalStats]


@dataclass(frozen=True)
class PlacementTable(Record):
    """Table 2 at one placement of the three points (``points_m`` [m]), with the rate of estimates
    found and of clipped samples [-] and the front end's gain [V/A]."""

    table: Table2 = field(metadata=FLAT)
    ok_rate: float
    clipped_rate: float
    gain_v_per_a: float
    points_m: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class MultipathScale(Record):
    """Reflected light at the evaluation poses: mean reflected / direct power [-], the p scale κ
    (median and range) [-], the tail's share of the reflected power [-] (None: no tail added), the
    traced ``bounces``, the mean order ratio of the added tail [-] and the engine's truncation."""

    reflected_over_direct_mean: float
    kappa_median: float
    kappa_range: tuple[float, float]
    tail_share_of_reflected: float | None
    bounces: int | str
    tail_ratio_mean: float | None
    truncation: Truncation | None


@dataclass(frozen=True)
class FrontEnd(Record):
    """The front end of the evaluation: transimpedance gain [V/A], difference gain [-], ambient
    irradiance [W/m²] and the noise mode."""

    gain_v_per_a: float
    difference_gain: float
    ambient_w_m2: float
    noise: str


@dataclass(frozen=True)
class TwinCase(Record):
    """One hypothesis, simulated and evaluated as the paper did.

    ================================  =============================================================
    case, engine, scene               its name, the engine and the scene simulated
    room_reflectance                  the walls' reflectance [-] (None: free space)
    calibration_closed_form           eq. (3) fitted in closed form
    calibration_paper_objective       λ and the centre by the paper's objective (δ held)
    skew_flatness                     the objective at δ ± the probe (``rms_m*`` [m], yaw shift [deg])
    table2                            Table 2 per placement, with the fitted calibration
    table2_with_paper_calibration     the same with the paper's published calibration
    multipath                         reflected light at the evaluation poses (None: free space)
    front_end                         the front end used
    time_s                            run time [s]
    led_errors_m                      the believed LED positions' errors (L, 3) [m] (LED case only)
    ================================  =============================================================
    """

    case: str
    engine: str
    scene: str
    room_reflectance: float | None
    calibration_closed_form: CalibrationFit
    calibration_paper_objective: CalibrationFit
    skew_flatness: dict[str, float]
    table2: dict[str, PlacementTable]
    table2_with_paper_calibration: dict[str, PlacementTable]
    multipath: MultipathScale | None = field(metadata=EMPTY)
    front_end: FrontEnd
    time_s: float
    led_errors_m: tuple[tuple[float, float, float], ...] | None = field(default=None, metadata=OMIT)


@dataclass(frozen=True)
class TwinResult(Record):
    """Every case of :func:`run_twin` (:class:`TwinCase`), the options, the placements of the three
    points [m] and the run time [s]; ``to_json()`` is twin.json."""

    options: TwinOptions
    placements: dict[str, tuple[tuple[float, float], ...]]
    cases: tuple[TwinCase, ...]
    time_s: float


# ============================================================================ pieces
def with_tail(resp: ChannelResponse, responsivity_a_per_w: float | np.ndarray
              ) -> tuple[ChannelResponse, np.ndarray | None, float | None]:
    """The response with the reflection orders beyond the last traced one added as a geometric series.

    Per (pose, LED), r = P_B / P_{B−1} (the last two orders' total power; in a closed room the order
    ratio settles once the light has spread over the walls); the tail P_B r / (1 − r) is shared over
    the quadrants like order B. Returns the response, the tail power (P, L, Q) [W] and the mean
    ratio r over the LEDs seen [-] (None without at least two traced orders). ``responsivity_a_per_w``:
    one number or each LED's (L,) [A/W]."""
    mp = resp.multipath_w
    if mp is None or mp.shape[-1] < 2:
        return resp, None, None
    a, b = mp[..., -2].sum(-1), mp[..., -1].sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.clip(np.where(a > 0, b / a, 0.0), 0.0, 0.98)
    tail = mp[..., -1] * (r / (1 - r))[..., None]
    out = dataclasses.replace(resp, power_w=resp.power_w + tail, current_a=resp.current_a + np.asarray(responsivity_a_per_w, float)[..., None] * tail)
    return out, tail, float(np.mean(r[resp.status == 0]))


def _outliers(e: np.ndarray, k: float) -> np.ndarray:
    """Mask of the values within k σ of their mean (one pass, the paper's rule)."""
    f = np.isfinite(e)
    if f.sum() < 3:
        return f
    m, s = e[f].mean(), e[f].std(ddof=1)
    return f & (np.abs(e - m) <= k * s if s > 0 else f)


def table2_stats(errors: dict[str, np.ndarray], ok: np.ndarray, groups: list[np.ndarray], k: float) -> Table2:
    """Table 2: per group (pose index arrays) and quantity, the mean, median and std of |error|
    after the 3σ rule on the signed error; the total row is the mean over the groups."""
    rows = []
    for idx in groups:
        row = {}
        for q, key, scale, _ in QUANTITIES:
            e = errors[key][idx].ravel() * scale
            e = np.where(ok[idx].ravel(), e, np.nan)
            keep = _outliers(e, k)
            a = np.abs(e[keep])
            row[q] = ErrorStats(float(a.mean()) if a.size else None, float(np.median(a)) if a.size else None,
                                float(a.std(ddof=1)) if a.size > 1 else None, int(a.size),
                                int(np.isfinite(e).sum() - keep.sum()))
        rows.append(PerQuantity(**row))
    total = {q: TotalStats(*(_mean_of([getattr(getattr(r, q), s) for r in rows]) for s in ("mean", "median", "std")))
             for q, *_ in QUANTITIES}
    return Table2(tuple(rows), PerQuantity(**total))


def _mean_of(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _grid(step: float, half: float = 0.9) -> np.ndarray:
    n = int(round(2 * half / step))
    v = np.linspace(-half, half, n + 1)
    X, Y = np.meshgrid(v, v, indexing="xy")
    return np.c_[X.ravel(), Y.ravel()]


def _case(name: str, scene: Scene, engine: str, opts: TwinOptions, cal_xy: np.ndarray,
          believed: np.ndarray | None, log) -> TwinCase:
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
            store[pl] = PlacementTable(table2_stats(e.errors, e.ok, groups, opts.outlier_sigmas), float(e.ok.mean()),
                                       float(e.measurement.clipped.mean()), e.measurement.gain_v_per_a,
                                       tuple(tuple(p) for p in PLACEMENTS[pl]))
    # --------------------------------------------------------------- multipath scale at the evaluation poses
    sub = resp.subset(np.arange(nc, len(allp)))
    mp = None
    if resp.multipath_w is not None:
        tot, dr = sub.power_w.sum(-1), sub.direct_w.sum(-1)
        p_all = np.stack(sub.ratios(), -1)
        d = dataclasses.replace(sub, power_w=sub.direct_w)
        p_dir = np.stack(d.ratios(), -1)
        kappa = np.linalg.norm(p_all, axis=-1) / np.linalg.norm(p_dir, axis=-1)
        ok = sub.status == 0
        mp = MultipathScale(float(np.mean((tot - dr)[ok] / dr[ok])), float(np.median(kappa[ok])),
                            (float(kappa[ok].min()), float(kappa[ok].max())),
                            float(tail.sum() / (resp.power_w - resp.direct_w).sum()) if tail is not None else None,
                            opts.bounces, tail_ratio, getattr(resp.diagnostics, "truncation", None))
    fe = meas.front_end_json()
    z = tables["A"].table.total.z.mean                     # None where no pose of A was ok
    log(f"{name}: λ = {paper_obj.focal_scale:.4f}, δ = {paper_obj.skew_rad:+.4f} rad, "
        f"z mean {'—' if z is None else f'{z:.2f} cm'} ({time.perf_counter() - t0:.1f} s)")
    return TwinCase(name, engine, scene.name, None if scene.room is None else scene.room.materials.walls.reflectance,
                    closed, paper_obj, flat, tables, paper_cal, mp,
                    FrontEnd(fe["gain_v_per_a"], fe["difference_gain"], scene.signal.noise.ambient_w_m2, fe["noise"]),
                    time.perf_counter() - t0,
                    None if believed is None else tuple(map(tuple, (believed - scene.led_positions).tolist())))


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
    # every case's PnP needs the solver's points: fewer LEDs would run every case and end in a
    # table without one pose
    need = get_solver(opts.algorithm).min_points
    if len(base.leds) < need:
        raise OptionsError(f"scene: the twin's {opts.algorithm} needs ≥ {need} LEDs, the scene has {len(base.leds)}")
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
    cases.append(_case(f"LED positions σ = {opts.led_sigma_m * 100:g} cm", free, "analytic", opts, cal_xy, believed, say))
    return TwinResult(opts, PLACEMENTS, tuple(cases), time.perf_counter() - t0)
