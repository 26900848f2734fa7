"""The design grid: every design of one or two varied keys, its metrics, and the best one."""
from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import xarray as xr

from ...config import MM, QADA, Scene, load_scene
from ...errors import OptionsError, ResourceError, SceneError
from ...pipeline import MAX_SIGNAL_SAMPLES, check_signal_work, signal_samples
from ..common import DATA, FLAT, OMIT, Record, grid_poses
from .checkpoint import Checkpoint
from .metrics import DesignMetrics, calibrated, design_scene, evaluate_design, mc_poses
from .multipath import (MULTIPATH_METRICS, RoomContext, RoomInfo, multipath_metrics, room_context, room_scene_of,
                        unprobed_reason)
from .options import HOODED_HEIGHT_MM, VARY_KEYS, DesignOptions, Vary
from .tolerance import ToleranceStudy, tolerance_study

__all__ = ["Axis", "BestDesign", "check_design", "BestInRoom", "CONSTRAINTS", "Design", "DesignResult", "InRoom", "METRICS", "PARETO",
           "metric_units", "run_design", "best_scene", "pareto_front", "variant_scene"]


@dataclass(frozen=True)
class Axis(Record):
    """One varied key and its ``values`` in the scene key's ``unit``."""

    key: str
    unit: str
    values: tuple[float, ...]

    @property
    def label(self) -> str:
        """The key of the varied value in a design's ``values`` (``aperture.side_mm``)."""
        return f"{self.key}_{self.unit}"


@dataclass(frozen=True)
class Design(Record):
    """One design of the grid: its ``index`` there, the varied ``values`` by :attr:`Axis.label`
    [scene units], the receiver ``variant`` compared (None: the scene's own), the ``inverse`` it is
    read with, and its metrics, or why the scene refuses it (``infeasible``); a design that is the
    same receiver as an earlier one (a hood of height 0 at any inner side) is its
    ``duplicate_of`` (its index in the designs) and shares its metrics."""

    index: tuple[int, ...]
    values: dict[str, float]
    variant: str | None = field(default=None, metadata=OMIT)
    inverse: str | None = field(default=None, metadata=OMIT)
    infeasible: str | None = field(default=None, metadata=OMIT)
    duplicate_of: int | None = field(default=None, metadata=OMIT)
    metrics: DesignMetrics | None = field(default=None, metadata=FLAT)

    def metric(self, name: str) -> float | None:
        """The metric ``name`` (:data:`METRICS`), None where not computed or infeasible."""
        return None if self.metrics is None else self.metrics.metric(name)


@dataclass(frozen=True)
class BestDesign(Record):
    """The best design by ``criterion``: its index in the designs, values, variant, coverage [-],
    median CRLB and simulated RMSE ± s.e. [mm]; ``on_edge`` the varied keys at whose sweep end it
    sits ("low" or "high": the optimum may lie beyond), ``excluded`` the designs left out by
    reason (a negative disc margin, a duplicate)."""

    criterion: str
    design: int
    values: dict[str, float]
    variant: str | None
    coverage: float
    crlb_median_mm: float
    sim_rmse_mm: float | None
    sim_rmse_stderr_mm: float | None
    on_edge: dict[str, str]
    excluded: dict[str, int]


@dataclass(frozen=True)
class BestInRoom(Record):
    """The design with the least bias in the room by ``criterion``, its room metrics (as in
    :class:`~.multipath.RoomMetrics`), the scene's own receiver's bias over its own covered poses
    (``reference_bias_mm``), and like for like, over the ``common_poses`` both cover, the two
    biases (``bias_common_mm``, ``reference_bias_common_mm``) and the reduction 1 − their ratio [-]
    (< 0: more bias than the scene's receiver; None: no pose in common)."""

    criterion: str
    design: int
    values: dict[str, float]
    coverage: float
    mp_bias_mm: float | None
    mp_bias_xy_mm: float | None
    mp_bias_z_mm: float | None
    mp_bias_roomaware_mm: float | None
    mp_kappa: float | None
    mp_ratio_median: float | None
    mp_crlb_roomaware_mm: float | None
    mp_crlb_ratio: float | None
    reference_bias_mm: float | None
    common_poses: int
    bias_common_mm: float | None
    reference_bias_common_mm: float | None
    bias_reduction: float | None


#: the metrics of the scene's own receiver in the room (the reference of :class:`InRoom`)
REFERENCE_METRICS = ("coverage", *MULTIPATH_METRICS, "mp_kappa_from_ratio", "noise_free_error_mm")


@dataclass(frozen=True)
class InRoom(Record):
    """With a room: the scene's own receiver there (``reference``: :data:`REFERENCE_METRICS` by
    name, None where not computed) and the design with the least bias (None: none has one)."""

    reference: dict[str, float | None]
    best_multipath: BestInRoom | None


#: the metrics gathered into grids, charts and the CSV (add a name here when evaluate_design gains one)
METRICS = ("fov_straddle_deg", "fov_any_deg", "linear_range_deg", "linear_range_axis_deg", "linear_range_diagonal_deg",
           "sensitivity_per_rad", "area_mm2", "disc_margin_um", "coverage", "coverage_seen",
           "crlb_median_mm", "crlb_p90_mm", "sim_crlb_mm", "noise_free_error_mm", "sim_rmse_mm", "sim_rmse_stderr_mm",
           "sim_rmse_over_crlb", "sim_ok_rate", "crlb_centre_mm", "image_sigma_median_um", *MULTIPATH_METRICS)

#: trade-offs of the Pareto view: (name, (metric, +1 to maximise | −1 to minimise) × 2)
PARETO = {"coverage_vs_rmse": (("coverage", 1), ("sim_rmse_mm", -1)),
          "fov_vs_crlb": (("fov_straddle_deg", 1), ("crlb_median_mm", -1))}


def metric_units(name: str) -> str:
    """The unit of a metric, from its name's suffix (``_mm``, ``_deg``, …; [-] without one)."""
    suffix = name.rsplit("_", 1)[-1]
    return {"mm": "mm", "um": "µm", "deg": "deg", "rad": "1/rad", "mm2": "mm²"}.get(suffix, "-")


@dataclass(frozen=True)
class DesignResult(Record):
    """Everything :func:`run_design` computed; ``to_json()`` is design.json (less the report's
    ``figures`` and ``conclusions``).

    ==============  ===============================================================================
    scene           the scene's name
    options         the options (effective)
    vary            the varied keys (:class:`Axis`)
    nominal         the scene's own value of each varied key by :attr:`Axis.label` (None: unset)
    noise_model     the CRLB's noise model, in words
    poses           grid poses (× γ) [-]
    mc_poses        the Monte Carlo poses (N, 6) [m, rad]; None: the grid itself (``mc = "grid"``)
    designs         every design (:class:`Design`)
    best            the best design (None: no design meets the constraints, ``no_best`` says why)
    pareto          the Pareto-optimal design indices per trade-off of :data:`PARETO`
    room            the room the designs were judged in (None: free space)
    in_room         with a room: the scene's receiver there and the least-biased design
    tolerance       the tolerance study of the best design (None: not run)
    no_best         why there is no best design (None: there is one)
    room_note       why the designs are judged in free space though the scene has a room (None: not so)
    time_s          run time [s]
    ==============  ===============================================================================

    Not in the JSON: ``grids``, every metric of :data:`METRICS` over the design grid, an
    :class:`xarray.Dataset` with one dimension per varied key (coordinates in its scene unit,
    units in the attrs), NaN where not computed.
    """

    scene: str
    options: DesignOptions
    vary: tuple[Axis, ...]
    nominal: dict[str, float | None]
    noise_model: str
    poses: int
    mc_poses: tuple | None
    mc: str
    designs: tuple[Design, ...]
    best: BestDesign | None
    pareto: dict[str, tuple[int, ...]]
    room: RoomInfo | None
    in_room: InRoom | None = field(metadata=FLAT)
    tolerance: ToleranceStudy | None = field(metadata=OMIT)
    no_best: str | None = field(metadata=OMIT)
    room_note: str | None = field(metadata=OMIT)
    time_s: float
    grids: xr.Dataset = field(metadata=DATA)


def pareto_front(designs: list[Design], objectives, among: list[Design] | None = None) -> list[int]:
    """Indices (in ``among``, default ``designs``) of the ``designs`` not dominated in ``objectives``
    ((metric, sense), …); designs missing a metric are left out."""
    among = designs if among is None else among
    pts = [(among.index(d), [d.metric(m) for m, _ in objectives]) for d in designs]
    pts = [(i, [s * v for v, (_, s) in zip(vals, objectives)]) for i, vals in pts if all(v is not None for v in vals)]
    front = []
    for i, a in pts:
        dominated = any(all(bj >= aj for aj, bj in zip(a, b)) and any(bj > aj for aj, bj in zip(a, b)) for _, b in pts)
        if not dominated:
            front.append(i)
    return front


#: most record samples the signal chain may compute over a whole design grid: ten times one
#: estimate call's bound (:data:`~qadasim.pipeline.MAX_SIGNAL_SAMPLES`), about half an hour on two cores
MAX_DESIGN_SAMPLES = 10 * MAX_SIGNAL_SAMPLES


def check_design(scene: Scene, opts: DesignOptions) -> None:
    """The options against the scene, before any work: a varied key must change the receiver (an
    OptionsError naming ``vary`` and the key otherwise). A hood's inner side changes nothing where
    there is no hood (height 0 or unset, not varied, no hooded receiver compared). The Monte Carlo
    work (every design × its poses × realizations, counted as if every pose were covered) must
    stay within :data:`MAX_DESIGN_SAMPLES`, and one design's within an estimate call's bound (a
    ResourceError naming ``realizations`` and what to lower)."""
    keys = [v.key for v in opts.vary]
    if "hood.inner_side" in keys and "hood.height" not in keys and "hooded" not in opts.compare:
        bases = [variant_scene(scene, n) for n in opts.compare] or [scene]
        if not any(b.receiver.hood.enabled for b in bases):
            raise OptionsError("vary: hood.inner_side: the receiver has no hood (receiver.hood.height_mm is "
                               f"{scene.receiver.hood.height_mm}), so its inner side changes nothing; give the "
                               "scene a hood height, or vary hood.height too")
    eff = opts.effective()
    if eff.realizations == 0:
        return
    poses, _, _ = grid_poses(scene, eff.gammas_deg, eff.quick)
    P = len(poses) if eff.mc == "grid" else len(mc_poses(scene, eff.gammas_deg[0], eff.quick))
    n = max(len(eff.compare), 1) * eff.steps ** len(eff.vary)
    work = n * signal_samples(scene, P, eff.realizations)
    fix = "lower --realizations or --steps, give fewer --gamma-deg, or use --mc table1"
    if work > MAX_DESIGN_SAMPLES:
        raise ResourceError(f"realizations: {n} designs × {P} Monte Carlo poses × {eff.realizations} realizations "
                            f"would compute about {work:.2g} record samples, beyond the bound of "
                            f"{MAX_DESIGN_SAMPLES:.0e} (about half an hour on two cores); {fix}")
    try:
        check_signal_work(scene, P, eff.realizations)
    except ResourceError as e:
        raise ResourceError(f"realizations: one design's Monte Carlo is beyond an estimate's bound ({e}); {fix}") from None


def run_design(scene: Scene | str, opts: DesignOptions, log: Callable[[str], None] | None = None,
               progress: Callable[[int, int, str], None] | None = None,
               checkpoint: Checkpoint | None = None) -> DesignResult:
    """Evaluate every design of the grid (:mod:`qadasim.analysis.design`); ``log`` gets a line per
    step, ``progress(done, total, label)`` a call after each step (designs, then the tolerance
    study); with ``checkpoint`` (:class:`~.checkpoint.Checkpoint`) every finished design is saved
    there and one saved before is not evaluated again."""
    scene = load_scene(scene)
    if not isinstance(scene.receiver, QADA):
        raise OptionsError("design: needs a QADA receiver (receiver.type = 'qada')")
    if not 1 <= len(opts.vary) <= 2:
        raise OptionsError("vary: give one or two varied keys")
    check_design(scene, opts)
    opts = opts.effective()
    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    axes = [v.values(opts.steps) for v in opts.vary]
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    mc = poses if opts.mc == "grid" else mc_poses(scene, opts.gammas_deg[0], opts.quick)
    sig_upd = _signal_updates(opts)
    bases = {name: variant_scene(scene, name) for name in opts.compare} or {None: scene}
    # the room the designs are judged in: its probes depend on the room and LEDs only, so they are
    # built (or read from the cache) here, once, and every design reuses them
    room_note = unprobed_reason(room_scene_of(scene, opts))
    if room_note:
        say(room_note)
    room = room_context(scene, opts, poses, log=say)
    shape = tuple(len(a) for a in axes)
    grid = list(itertools.product(*(range(n) for n in shape)))
    n_designs = len(bases) * len(grid)
    n_steps = n_designs + int(opts.tolerance_study)
    tick = progress or (lambda *_: None)
    designs: list[Design] = []
    seen: dict[str, int] = {}
    for variant, base in bases.items():
        for idx in grid:
            n = len(designs)
            d = checkpoint.get(n) if checkpoint else None
            if d is None:
                d = _design(base, variant, idx, axes, opts, sig_upd, poses, mc, room, designs, seen)
                if checkpoint:
                    checkpoint.put(n, d)
            elif d.metrics is not None and d.duplicate_of is None:
                seen[_physics_key(_scene_of(base, variant, idx, axes, opts, sig_upd))] = n
            designs.append(d)
            say(f"design {n + 1}/{n_designs}: " + ", ".join(
                [*([variant] if variant else []), *(f"{k} = {v:g}" for k, v in d.values.items())]))
            tick(n + 1, n_steps, "design")
    vary = tuple(Axis(v.key, v.unit, tuple(v.to_scene_unit(a).tolist())) for v, a in zip(opts.vary, axes))
    nominal = {v.key: _nominal(scene, v) for v in opts.vary}
    best, no_best = _best(designs, shape, opts.vary)
    in_room = None
    if room is not None:
        say("the scene's own receiver in the room (reference)")
        own = design_scene(scene, {}, sig_upd or None)
        ref = evaluate_design(own, poses, mc, opts.model_copy(update={"realizations": 0}), room)
        reference = {k: ref.metric(k) for k in REFERENCE_METRICS}
        in_room = InRoom(reference, _best_multipath(designs, ref, own, lambda d: _scene_of(
            bases[d.variant], d.variant, d.index, axes, opts, sig_upd), poses, room, opts))
    tolerance = None
    if opts.tolerance_study and best is not None:
        say("tolerance study of the best design")
        bd = designs[best.design]
        sd = calibrated(_scene_of(bases[bd.variant], bd.variant, bd.index, axes, opts, sig_upd), poses)
        tolerance = tolerance_study(sd, poses, opts)
    tick(n_steps, n_steps, "done")
    return DesignResult(scene.name, opts, vary, {f"{k}_{VARY_KEYS[k][2]}": v for k, v in nominal.items()},
                        _noise_text(scene, opts), len(poses), None if opts.mc == "grid" else tuple(mc.tolist()),
                        opts.mc, tuple(designs), best, {k: tuple(pareto_front(_eligible(designs)[0], obj, designs))
                                                        for k, obj in PARETO.items()},
                        room.describe() if room is not None else None, in_room, tolerance, no_best, room_note,
                        time.perf_counter() - t0, _grids(vary, designs, shape, tuple(bases)))


def best_scene(scene: Scene | str, res: DesignResult) -> Scene:
    """The best design of ``res`` (a run on ``scene``) as a ready scene: its receiver, and eq. 3
    fitted to its noise-free ratios over the grid poses (``calibration.fitted = true``). Raises
    OptionsError when there is no best design, ValueError when the fit fails."""
    scene = load_scene(scene)
    if res.best is None:
        raise OptionsError(f"design: no best design to write ({res.no_best})")
    opts = res.options
    d = res.designs[res.best.design]
    base = variant_scene(scene, d.variant) if d.variant else scene
    axes = [v.values(opts.steps) for v in opts.vary]
    poses, _, _ = grid_poses(scene, opts.gammas_deg, opts.quick)
    sd = calibrated(_scene_of(base, d.variant, d.index, axes, opts, {}), poses)
    return sd.replace({"name": f"{scene.name}-design", "calibration.fitted": True,
                       "description": f"{scene.name}, best design of qadasim design ({res.best.criterion}): "
                                      + ", ".join(f"{k} = {v:g}" for k, v in d.values.items())})


def variant_scene(scene: Scene, name: str) -> Scene:
    """The scene's receiver as a compared ``name`` of :data:`~.options.VARIANTS`: a square hole of
    its nominal side, a round hole as wide, or that square under a black hood (the scene's hood,
    else one :data:`~.options.HOODED_HEIGHT_MM` tall whose inner side cuts no direct light inside
    the straddle field of view: s = l·(1 + h/h_ap)). A varied key of the sweep replaces these."""
    rc = scene.receiver
    side = rc.aperture.side / MM
    upd: dict[str, Any] = ({"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": side}
                           if name == "round" else
                           {"receiver.aperture.shape": "square", "receiver.aperture.side_mm": side})
    if name == "hooded":
        # the tube starts to cut at h·t = (s − l)/2; the diode stops straddling at h_ap·t = l/2:
        # s = l·(1 + h/h_ap) cuts no direct light where all quadrants are lit, and all beyond
        h = rc.hood.height_mm if rc.hood.enabled else HOODED_HEIGHT_MM
        inner = rc.hood.inner_side_mm if rc.hood.enabled and rc.hood.inner_side_mm else None
        upd |= {"receiver.hood.height_mm": h, "receiver.hood.inner_side_mm": inner, "receiver.hood.reflectance": 0.0}
        if inner is None:
            sc = scene.replace(upd)
            return sc.replace("receiver.hood.inner_side_mm", _straddle_hood(sc.receiver))
    else:
        upd["receiver.hood.height_mm"] = 0.0
    return scene.replace(upd)


def _signal_updates(opts: DesignOptions) -> dict[str, Any]:
    upd: dict[str, Any] = {}
    if opts.ambient_w_m2 is not None:
        upd["noise"] = {"ambient_w_m2": opts.ambient_w_m2}
    if opts.ideal_adc:
        upd["adc"] = {"enabled": False}
    return upd


def _values(variant: str | None, idx, axes, opts: DesignOptions) -> dict[str, float]:
    """The varied keys' SI values of the design at ``idx`` (a round variant's side is its diameter)."""
    out = {}
    for k, (v, i) in enumerate(zip(opts.vary, idx)):
        key = "aperture.diameter" if (variant == "round" and v.key == "aperture.side") else v.key
        out[key] = float(axes[k][i])
    return out


def _scene_of(base: Scene, variant, idx, axes, opts, sig_upd) -> Scene:
    sd = design_scene(base, _values(variant, idx, axes, opts), sig_upd or None)
    if variant == "hooded" and base.receiver.hood.inner_side_mm == _straddle_hood(base.receiver):
        sd = sd.replace("receiver.hood.inner_side_mm", _straddle_hood(sd.receiver))   # follows the swept hole
    return sd


def _straddle_hood(rc) -> float:
    """The inner side [mm] of a hood that starts to cut at the straddle limit: s = l·(1 + h/h_ap)."""
    return rc.aperture.side / MM * (1 + rc.hood.height_mm / rc.aperture.height_mm)


def _physics_key(sd: Scene) -> str:
    """What makes two design scenes the same receiver: their resolved data, a disabled hood's
    other keys left out (they change nothing)."""
    d = sd.model_dump(mode="json")
    if not sd.receiver.hood.enabled:
        d["receiver"]["hood"] = None
    d.pop("name", None)
    return json.dumps(d, sort_keys=True)


def _design(base, variant, idx, axes, opts, sig_upd, poses, mc, room, designs, seen) -> Design:
    """One design of the grid: infeasible, a duplicate of an earlier one, or evaluated."""
    shown = {f"{v.key}_{v.unit}": float(v.to_scene_unit(axes[k][i])) for k, (v, i) in enumerate(zip(opts.vary, idx))}
    try:
        sd = _scene_of(base, variant, idx, axes, opts, sig_upd)
    except SceneError as e:
        return Design(idx, shown, variant, infeasible=str(e).splitlines()[-1].strip())
    inverse = opts.inverse_for(sd.receiver)
    key = _physics_key(sd)
    if key in seen:
        j = seen[key]
        return Design(idx, shown, variant, inverse, duplicate_of=j, metrics=designs[j].metrics)
    seen[key] = len(designs)
    return Design(idx, shown, variant, inverse, metrics=evaluate_design(sd, poses, mc, opts, room))


#: the constraints a best design must meet: (reason, test on a design that fails it)
CONSTRAINTS = (("disc margin < 0 (the disc edge clips straddling spots)",
                lambda d: (d.metric("disc_margin_um") or 0.0) < 0),)


def _eligible(designs: list[Design]) -> tuple[list[Design], dict[str, int]]:
    """The designs a best one is chosen from (evaluated, a CRLB, no duplicate, every constraint
    met) and the count left out per reason."""
    ok, excluded = [], {}
    for d in designs:
        if d.metric("crlb_median_mm") is None:
            continue
        why = "duplicate" if d.duplicate_of is not None else next((r for r, bad in CONSTRAINTS if bad(d)), None)
        if why:
            excluded[why] = excluded.get(why, 0) + 1
        else:
            ok.append(d)
    return ok, excluded


def _edges(d: Design, shape: tuple[int, ...], vary: list[Vary]) -> dict[str, str]:
    """The varied keys at whose sweep end ``d`` sits: "low" or "high" — not where the end is a
    physical bound (a sweep from 0: no thickness, gap or hood) or the key changes nothing there
    (a hood's inner side without a hood)."""
    keys = list(d.values)
    no_hood = d.values.get("hood.height_mm") == 0.0
    return {keys[k]: ("low" if i == 0 else "high") for k, (i, n) in enumerate(zip(d.index, shape))
            if n > 1 and i in (0, n - 1) and not (i == 0 and vary[k].lo == 0)
            and not (no_hood and vary[k].key == "hood.inner_side")}


def _best(designs: list[Design], shape: tuple[int, ...], vary: list[Vary]) -> tuple[BestDesign | None, str | None]:
    """Among the eligible designs (:func:`_eligible`) with the highest coverage, the lowest simulated
    RMSE (the Monte Carlo includes the calibration residual the CRLB does not see); without a Monte
    Carlo, the lowest median CRLB. None and why when no design qualifies."""
    ok, excluded = _eligible(designs)
    if not ok:
        if not excluded:
            return None, "no design covers a grid pose (every LED straddling), so none has a CRLB"
        return None, "every design with a CRLB is left out: " + ", ".join(f"{n} × {r}" for r, n in excluded.items())
    top = max(d.metrics.coverage for d in ok)
    cand = [d for d in ok if d.metrics.coverage >= top - 1e-12]
    by_sim = [d for d in cand if d.metric("sim_rmse_mm") is not None]
    key = "sim_rmse_mm" if by_sim else "crlb_median_mm"
    b = min(by_sim or cand, key=lambda d: d.metric(key))
    return BestDesign(f"lowest {key} at coverage {top:.3g}", designs.index(b), b.values, b.variant, b.metrics.coverage,
                      b.metric("crlb_median_mm"), b.metric("sim_rmse_mm"), b.metric("sim_rmse_stderr_mm"),
                      _edges(b, shape, vary), excluded), None


def _best_multipath(designs: list[Design], ref: DesignMetrics, own: Scene, scene_of, poses: np.ndarray,
                    room: RoomContext, opts: DesignOptions) -> BestInRoom | None:
    """Among the eligible designs with the highest coverage, the lowest position bias in the room
    without the room-aware estimator (``mp_bias_mm``); its reduction against the scene's own
    receiver like for like, on the grid poses both cover."""
    ok = [d for d in _eligible(designs)[0] if d.metric("mp_bias_mm") is not None]
    if not ok:
        return None
    top = max(d.metrics.coverage for d in ok)
    b = min((d for d in ok if d.metrics.coverage >= top - 1e-12), key=lambda d: d.metric("mp_bias_mm"))
    common = b.metrics.covered & ref.covered if ref.covered is not None else np.zeros(len(poses), bool)
    bias_c = ref_c = red = None
    if common.any():
        try:
            pair = [multipath_metrics(calibrated(sd, poses), room, poses[common], opts) for sd in (scene_of(b), own)]
            bias_c, ref_c = (m.mp_bias_mm if m is not None else None for m in pair)
        except ValueError:                      # a calibration that does not fit: no like-for-like
            pass
        red = (1 - bias_c / ref_c) if bias_c is not None and ref_c else None
    return BestInRoom(f"lowest mp_bias_mm at coverage {top:.3g}", designs.index(b), b.values, b.metrics.coverage,
                      *(b.metric(k) for k in ("mp_bias_mm", "mp_bias_xy_mm", "mp_bias_z_mm", "mp_bias_roomaware_mm",
                                              "mp_kappa", "mp_ratio_median", "mp_crlb_roomaware_mm", "mp_crlb_ratio")),
                      ref.metric("mp_bias_mm"), int(common.sum()), bias_c, ref_c, red)


def _grids(vary: tuple[Axis, ...], designs: list[Design], shape: tuple[int, ...],
           variants: tuple[str | None, ...] = (None,)) -> xr.Dataset:
    """Every metric of :data:`METRICS` over the design grid (NaN where not computed), with a
    leading ``variant`` dimension when receivers are compared."""
    cmp = variants != (None,)
    dims = (("variant",) if cmp else ()) + tuple(a.key for a in vary)
    data = {}
    for k in METRICS:
        g = np.full(((len(variants),) if cmp else ()) + shape, np.nan)
        for d in designs:
            v = d.metric(k)
            if isinstance(v, (int, float)):
                g[((variants.index(d.variant),) if cmp else ()) + tuple(d.index)] = v
        data[k] = (dims, g, {"units": metric_units(k)})
    coords = {a.key: (a.key, np.asarray(a.values), {"units": a.unit}) for a in vary}
    if cmp:
        coords["variant"] = ("variant", list(variants))
    return xr.Dataset(data, coords=coords)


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
