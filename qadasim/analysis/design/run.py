"""The design grid: every design of one or two varied keys, its metrics, and the best one."""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import xarray as xr

from ...config import QADA, Scene, load_scene
from ...errors import OptionsError, SceneError
from ..common import DATA, FLAT, OMIT, Record, grid_poses
from ...engines import render
from ...estimate.calibrate import calibrate_scene
from .metrics import DesignMetrics, design_scene, evaluate_design, mc_poses
from .multipath import MULTIPATH_METRICS, RoomInfo, room_context
from .options import VARY_KEYS, DesignOptions, Vary
from .tolerance import ToleranceStudy, tolerance_study

__all__ = ["Axis", "BestDesign", "BestInRoom", "Design", "DesignResult", "InRoom", "METRICS", "PARETO",
           "metric_units", "run_design", "pareto_front"]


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
    [scene units], and its metrics, or why the scene refuses it (``infeasible``)."""

    index: tuple[int, ...]
    values: dict[str, float]
    infeasible: str | None = field(default=None, metadata=OMIT)
    metrics: DesignMetrics | None = field(default=None, metadata=FLAT)

    def metric(self, name: str) -> float | None:
        """The metric ``name`` (:data:`METRICS`), None where not computed or infeasible."""
        return None if self.metrics is None else self.metrics.metric(name)


@dataclass(frozen=True)
class BestDesign(Record):
    """The best design by ``criterion``: its index in the designs, values, coverage [-], median
    CRLB and simulated RMSE ± s.e. [mm]."""

    criterion: str
    design: int
    values: dict[str, float]
    coverage: float
    crlb_median_mm: float
    sim_rmse_mm: float | None
    sim_rmse_stderr_mm: float | None


@dataclass(frozen=True)
class BestInRoom(Record):
    """The design with the least bias in the room by ``criterion``, its room metrics (as in
    :class:`~.multipath.RoomMetrics`) and its bias reduction against the scene's receiver [-]."""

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
    best            the best design (None: no design has a CRLB)
    pareto          the Pareto-optimal design indices per trade-off of :data:`PARETO`
    room            the room the designs were judged in (None: free space)
    in_room         with a room: the scene's receiver there and the least-biased design
    tolerance       the tolerance study of the best design (None: not run)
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
    time_s: float
    grids: xr.Dataset = field(metadata=DATA)


def pareto_front(designs: list[Design], objectives) -> list[int]:
    """Indices of the designs not dominated in ``objectives`` ((metric, sense), …); designs missing
    a metric are left out."""
    pts = [(i, [d.metric(m) for m, _ in objectives]) for i, d in enumerate(designs)]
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
    designs = []
    n_steps = int(np.prod(shape)) + int(opts.tolerance_study)
    tick = progress or (lambda *_: None)
    for n_done, idx in enumerate(itertools.product(*(range(n) for n in shape))):
        values = {v.key: float(axes[k][i]) for k, (v, i) in enumerate(zip(opts.vary, idx))}
        shown = {f"{v.key}_{v.unit}": float(v.to_scene_unit(values[v.key])) for v in opts.vary}
        try:
            sd = design_scene(scene, values, sig_upd or None)
        except SceneError as e:
            designs.append(Design(idx, shown, infeasible=str(e).splitlines()[-1].strip()))
            tick(n_done + 1, n_steps, "design")
            continue
        designs.append(Design(idx, shown, metrics=evaluate_design(sd, poses, mc, opts, room)))
        say(f"design {n_done + 1}/{int(np.prod(shape))}: " + ", ".join(f"{k} = {v:g}" for k, v in shown.items()))
        tick(n_done + 1, n_steps, "design")
    vary = tuple(Axis(v.key, v.unit, tuple(v.to_scene_unit(a).tolist())) for v, a in zip(opts.vary, axes))
    nominal = {v.key: _nominal(scene, v) for v in opts.vary}
    best = _best(designs)
    in_room = None
    if room is not None:
        say("the scene's own receiver in the room (reference)")
        ref = evaluate_design(design_scene(scene, {}, sig_upd or None), poses, mc,
                              opts.model_copy(update={"realizations": 0}), room)
        reference = {k: ref.metric(k) for k in REFERENCE_METRICS}
        in_room = InRoom(reference, _best_multipath(designs, reference))
    tolerance = None
    if opts.tolerance_study and best is not None:
        say("tolerance study of the best design")
        bd = designs[best.design]
        values = {v.key: float(axes[k][i]) for k, (v, i) in enumerate(zip(opts.vary, bd.index))}
        sd = design_scene(scene, values, sig_upd or None)
        px, py = render(sd, poses).ratios()
        sd, _ = calibrate_scene(sd, poses, px, py)
        tolerance = tolerance_study(sd, poses, opts)
    tick(n_steps, n_steps, "done")
    return DesignResult(scene.name, opts, vary, {f"{k}_{VARY_KEYS[k][2]}": v for k, v in nominal.items()},
                        _noise_text(scene, opts), len(poses), None if opts.mc == "grid" else tuple(mc.tolist()),
                        opts.mc, tuple(designs), best, {k: tuple(pareto_front(designs, obj)) for k, obj in PARETO.items()},
                        room.describe() if room is not None else None, in_room, tolerance,
                        time.perf_counter() - t0, _grids(vary, designs, shape))


def _grids(vary: tuple[Axis, ...], designs: list[Design], shape: tuple[int, ...]) -> xr.Dataset:
    """Every metric of :data:`METRICS` over the design grid (NaN where not computed)."""
    data = {}
    for k in METRICS:
        g = np.full(shape, np.nan)
        for d in designs:
            v = d.metric(k)
            if isinstance(v, (int, float)):
                g[d.index] = v
        data[k] = (tuple(a.key for a in vary), g, {"units": metric_units(k)})
    coords = {a.key: (a.key, np.asarray(a.values), {"units": a.unit}) for a in vary}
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


def _best_multipath(designs: list[Design], reference: dict[str, float | None]) -> BestInRoom | None:
    """Among the designs with the highest coverage, the lowest position bias in the room without
    the room-aware estimator (``mp_bias_mm``), and its reduction against the scene's own receiver."""
    ok = [d for d in designs if d.metric("mp_bias_mm") is not None]
    if not ok:
        return None
    top = max(d.metrics.coverage for d in ok)
    b = min((d for d in ok if d.metrics.coverage >= top - 1e-12), key=lambda d: d.metric("mp_bias_mm"))
    ref = reference.get("mp_bias_mm")
    return BestInRoom(f"lowest mp_bias_mm at coverage {top:.3g}", designs.index(b), b.values, b.metrics.coverage,
                      *(b.metric(k) for k in ("mp_bias_mm", "mp_bias_xy_mm", "mp_bias_z_mm", "mp_bias_roomaware_mm",
                                              "mp_kappa", "mp_ratio_median", "mp_crlb_roomaware_mm", "mp_crlb_ratio")),
                      ref, (1 - b.metric("mp_bias_mm") / ref) if ref else None)


def _best(designs: list[Design]) -> BestDesign | None:
    """Among the designs with the highest coverage, the lowest simulated RMSE (the Monte Carlo
    includes the calibration residual, e.g. disc clipping, that the CRLB does not see); without a
    Monte Carlo, the lowest median CRLB."""
    ok = [d for d in designs if d.metric("crlb_median_mm") is not None]
    if not ok:
        return None
    top = max(d.metrics.coverage for d in ok)
    cand = [d for d in ok if d.metrics.coverage >= top - 1e-12]
    by_sim = [d for d in cand if d.metric("sim_rmse_mm") is not None]
    key = "sim_rmse_mm" if by_sim else "crlb_median_mm"
    b = min(by_sim or cand, key=lambda d: d.metric(key))
    return BestDesign(f"lowest {key} at coverage {top:.3g}", designs.index(b), b.values, b.metrics.coverage,
                      b.metric("crlb_median_mm"), b.metric("sim_rmse_mm"), b.metric("sim_rmse_stderr_mm"))
