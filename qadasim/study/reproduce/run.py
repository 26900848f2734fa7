"""Reproduce the seed paper's simulations (Figs. 3–10 and the §5 numbers) under SNR definitions.

For each SNR reference (:mod:`qadasim.signal.noise`), the bundled studies ``paper-fig3-6``
(Figs. 3–6), ``paper-fig7-9`` (Figs. 7–9) and ``paper-fig10`` (Fig. 10) run at 10 dB through
:func:`qadasim.study.run_study` (chunked, resumable, on Dask with ``workers`` > 1) into
``OUT/<reference>/<figure>/``; their tables give the statistics each stated figure is compared
with (:mod:`.paper`: p90 for bounds, median for levels), the paper's qualitative statements, the
curves of the figures and the SNR each reference amounts to in qadasim's own definition.

=================  ===========================================================================
out                output folder
opts               :class:`ReproduceOptions`
log                progress messages (callable), optional
returns            :class:`ReproduceResult`
=================  ===========================================================================
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import xarray as xr
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ...config import load_scene
from ...config.jsonready import jsonable
from ...config.resources import check_workers
from ...config.signal import PAPER_SNR_REFERENCE, SNR_REFERENCES
from ...engines import render
from ...signal import measure
from ..spec import Study, load_study
from ..store import read_results
from ..sweep import run_study
from .paper import CLAIMS, MATCH, QUALITATIVE, Claim

__all__ = ["AlgorithmStats", "ClaimRow", "Corners", "ErrorStat", "FigureCurves", "IppeBest", "Points", "Qualitative",
           "ReproduceOptions", "ReproduceResult", "Similar", "SnrRange", "Verdict", "FIGURES", "run_reproduce",
           "figure_stats", "claim_rows", "resolve_reference"]

#: figure key → bundled study
FIGURES = {"fig3-6": "paper-fig3-6", "fig7-9": "paper-fig7-9", "fig10": "paper-fig10"}
QUANTITIES = [("x", "err_x_m", 100.0, "cm"), ("y", "err_y_m", 100.0, "cm"), ("z", "err_z_m", 100.0, "cm"),
              ("alpha", "err_alpha_deg", 1.0, "deg"), ("beta", "err_beta_deg", 1.0, "deg"),
              ("gamma", "err_gamma_deg", 1.0, "deg")]
_Q = np.linspace(0.0, 1.0, 201)              # CDF curves are kept as these quantiles
TABLE1 = [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (0.5, 0.5), (0.5, 1), (1, 0), (1, 0.5), (1, 1)]
CORNER_POINTS = (3, 6, 7, 8, 9)              # the paper's numbering of Table 1 (1-based)


def resolve_reference(ref: str) -> str:
    """``"paper"`` → the preset's SNR reference; the others as given."""
    return PAPER_SNR_REFERENCE if ref == "paper" else ref


class ReproduceOptions(BaseModel):
    """``references``: SNR references to run (``"paper"`` is the preset, ``"sum"`` qadasim's own
    definition, ``"all"`` every reference); ``snr_db``: the paper's 10 dB; ``realizations`` per pose
    (the paper's 50); ``workers``: Dask processes (1: in this process); ``resume``; ``quick``: a
    0.5 m grid for Figs. 3–6 and 10, γ every 60° for Figs. 7–9, at most 5 realizations (a smoke
    run, not the paper's statistics)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    references: tuple[str, ...] = ("paper", "sum")
    snr_db: float = Field(10.0, allow_inf_nan=False)
    realizations: int = Field(50, ge=1, le=1000)
    workers: int = Field(1, ge=1)
    resume: bool = False
    quick: bool = False

    @field_validator("references")
    @classmethod
    def _refs(cls, v):
        if "all" in v:
            v = ("paper", *SNR_REFERENCES)
        ok = ("paper", *SNR_REFERENCES)
        bad = [r for r in v if r not in ok]
        if bad:
            raise ValueError(f"unknown SNR reference {bad[0]!r}; choose from {', '.join(ok)} or all")
        out = []
        for r in v:                         # "paper" and its reference run once
            if r not in out and not (r != "paper" and r == resolve_reference("paper") and "paper" in v):
                out.append(r)
        if not out:
            raise ValueError("give at least one SNR reference")
        return tuple(out)


# The records below are plain frozen dataclasses written by :func:`_plain` (``dataclasses.asdict``):
# the study layer does not import the analyses' ``Record``.
@dataclass(frozen=True)
class ErrorStat:
    """An absolute error over the ok rows: count, mean, median, p90 and the mean's standard error
    [cm or deg] (None: no row, or one for the s.e.)."""

    n: int
    mean: float | None
    median: float | None
    p90: float | None
    mean_stderr: float | None


@dataclass(frozen=True)
class AlgorithmStats:
    """One algorithm in one figure's campaign: rows [-], ok and clipped rates [-], the largest gain
    [V/A] and ADC utilisation [-] (None: not recorded), and the :class:`ErrorStat` of x, y, z [cm],
    α, β, γ [deg] and the 3-D position [cm]."""

    rows: int
    ok_rate: float
    clipped_rate: float
    gain_v_per_a: float | None
    adc_utilisation_max: float | None
    x: ErrorStat
    y: ErrorStat
    z: ErrorStat
    alpha: ErrorStat
    beta: ErrorStat
    gamma: ErrorStat
    position_cm: ErrorStat


@dataclass(frozen=True)
class ClaimRow:
    """One stated figure under one SNR ``reference``: the paper's :class:`~.paper.Claim`, ours (its
    statistic, median and p90 [cm or deg]; None: no row), ours / paper, matched, and whether a
    bound holds (None for a level)."""

    reference: str
    claim: Claim
    ours: float | None
    ours_median: float | None
    ours_p90: float | None
    ratio: float | None
    match: bool
    bound_holds: bool | None

    def to_json(self) -> dict[str, Any]:
        d = {f: getattr(self, f) for f in ("ours", "ours_median", "ours_p90", "ratio", "match", "bound_holds")}
        return {"reference": self.reference, **self.claim.to_json(), **d}


@dataclass(frozen=True)
class Verdict:
    """The stated figures matched under one reference, of all and without EPnP, and the range of
    ours / paper without EPnP [-]."""

    matched: int
    of: int
    matched_without_epnp: int
    of_without_epnp: int
    all_match: bool
    all_match_without_epnp: bool
    ratio_range_without_epnp: tuple[float | None, float | None]


@dataclass(frozen=True)
class CornerRatio:
    """Mean absolute position error at the corners and at the centre [cm], and their ratio [-]."""

    corner_mean_cm: float | None
    centre_mean_cm: float | None
    ratio: float | None


@dataclass(frozen=True)
class PointRatio:
    """Median absolute position error over the corner and the centre Table 1 points [cm] and
    their ratio [-]."""

    corner_median_cm: float
    centre_median_cm: float
    ratio: float


@dataclass(frozen=True)
class Corners:
    """Figs. 3–5: larger errors at the corners than at the centre (γ = 120°), per algorithm."""

    statement: str
    by_algorithm: dict[str, CornerRatio]
    holds: bool


@dataclass(frozen=True)
class Points:
    """Figs. 7–9: larger errors at the corner points, per algorithm; the median position error per
    Table 1 point [cm]."""

    statement: str
    by_algorithm: dict[str, PointRatio]
    holds: bool
    median_position_cm: dict[str, list[float]]


@dataclass(frozen=True)
class Similar:
    """Figs. 7–9 similar to Fig. 6: the ratio of their median position errors per algorithm [-]."""

    statement: str
    median_ratio_fig79_over_fig6: dict[str, float]
    holds: bool


@dataclass(frozen=True)
class IppeBest:
    """IPPE the best: the best algorithm per Table 1 point (Figs. 7–9) and the median position error
    per algorithm in Fig. 10 [cm]."""

    statement: str
    best_per_point_fig79: dict[str, str]
    median_position_cm_fig10: dict[str, float]
    holds: bool


@dataclass(frozen=True)
class Qualitative:
    """The paper's qualitative statements, checked under one reference."""

    corners: Corners
    points: Points
    similar: Similar
    ippe_best: IppeBest


@dataclass(frozen=True)
class SnrRange:
    """The SNR one reference amounts to in qadasim's ``sum`` definition over the Table 1 points:
    mean, min, max [dB]."""

    mean: float
    min: float
    max: float


@dataclass(frozen=True)
class FigureCurves:
    """The curves of one figure (not in the JSON): the CDF levels ``quantiles`` [-], per algorithm
    and group the error quantiles per quantity [cm or deg] (None: no row), and for Figs. 3–5 per
    algorithm the γ = 120° maps of the mean absolute error (a Dataset over (y, x) [m], one variable
    per quantity)."""

    quantiles: np.ndarray
    cdf: dict[str, dict[str, dict[str, np.ndarray | None]]]
    maps: dict[str, xr.Dataset] = field(default_factory=dict)


def _plain(v: Any) -> Any:
    """Records (dataclasses, also inside dicts) as plain containers for :func:`jsonable`."""
    if hasattr(v, "to_json"):
        return v.to_json()
    if is_dataclass(v):
        return asdict(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


@dataclass(frozen=True)
class ReproduceResult:
    """``stats[ref][figure][algorithm]``: :class:`AlgorithmStats`; ``claims``: one :class:`ClaimRow`
    per stated figure and reference; ``verdict[ref]``; ``qualitative[ref]``: the paper's statements
    checked; ``curves[ref][figure]``: :class:`FigureCurves`; ``equivalent_snr_db[ref]``: the SNR each
    reference amounts to in the ``sum`` definition; ``timing_s`` [s]; ``paths``. ``to_json()`` is
    reproduce.json (less the curves)."""

    options: ReproduceOptions
    stats: dict[str, dict[str, dict[str, AlgorithmStats]]]
    claims: tuple[ClaimRow, ...]
    verdict: dict[str, Verdict]
    qualitative: dict[str, Qualitative]
    curves: dict[str, dict[str, FigureCurves]]
    equivalent_snr_db: dict[str, SnrRange]
    timing_s: dict[str, float]
    paths: dict[str, str]

    def to_json(self) -> dict[str, Any]:
        return jsonable({"options": self.options.model_dump(mode="json"), "preset": {"paper": PAPER_SNR_REFERENCE},
                         **{k: _plain(getattr(self, k)) for k in ("stats", "claims", "verdict", "qualitative",
                                                                  "equivalent_snr_db", "timing_s", "paths")}})


# ============================================================================ statistics
def _columns(path: Path) -> dict[str, np.ndarray]:
    t = read_results(path)
    out = {}
    for name in t.column_names:
        a = t.column(name).to_numpy(zero_copy_only=False)
        out[name] = a.astype(str) if a.dtype == object else a
    return out


def _abs(cols, sel, col, scale) -> np.ndarray:
    e = np.abs(cols[col][sel] * scale)
    return e[np.isfinite(e)]


def _stat(e: np.ndarray) -> ErrorStat:
    if e.size == 0:
        return ErrorStat(0, None, None, None, None)
    return ErrorStat(int(e.size), float(e.mean()), float(np.median(e)), float(np.percentile(e, 90)),
                     float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None)


def figure_stats(cols: dict[str, np.ndarray]) -> dict[str, AlgorithmStats]:
    """Per algorithm: ok rate, and mean / median / p90 of each absolute error (cm, deg) over the ok rows."""
    out = {}
    for alg in dict.fromkeys(cols["algorithm"]):
        sel = cols["algorithm"] == alg
        ok = sel & cols["ok"]
        out[alg] = AlgorithmStats(
            int(sel.sum()), float(cols["ok"][sel].mean()), float(cols["clipped"][sel].mean()),
            float(np.nanmax(cols["gain_v_per_a"][sel])) if "gain_v_per_a" in cols else None,
            float(np.nanmax(cols["adc_utilisation"][sel])) if "adc_utilisation" in cols else None,
            *(_stat(_abs(cols, ok, col, scale)) for _, col, scale, _ in QUANTITIES),
            _stat(_abs(cols, ok, "err_position_m", 100.0)))
    return out


def _curves(cols: dict[str, np.ndarray], fig: str) -> FigureCurves:
    """CDF quantiles per algorithm and group (γ, or Table 1 point), and γ = 120° maps (Figs. 3–5)."""
    cdf: dict[str, Any] = {}
    maps: dict[str, Any] = {}
    for alg in dict.fromkeys(cols["algorithm"]):
        ok = (cols["algorithm"] == alg) & cols["ok"]
        if fig == "fig7-9":
            groups = {f"P{i + 1} ({x:g}, {y:g})": ok & np.isclose(cols["x_true_m"], x) & np.isclose(cols["y_true_m"], y)
                      for i, (x, y) in enumerate(TABLE1)}
        else:
            groups = {f"γ = {g:g}°": ok & np.isclose(cols["gamma_true_deg"], g)
                      for g in np.unique(np.round(cols["gamma_true_deg"], 6))}
            groups["all γ"] = ok
        cdf[alg] = {name: {q: (np.quantile(_abs(cols, m, col, s), _Q) if m.any() else None)
                           for q, col, s, _ in QUANTITIES} for name, m in groups.items()}
        if fig == "fig3-6":
            sel = ok & np.isclose(cols["gamma_true_deg"], 120.0)
            xs = np.unique(np.round(cols["x_true_m"], 9))
            ys = np.unique(np.round(cols["y_true_m"], 9))
            xi = np.searchsorted(xs, np.round(cols["x_true_m"][sel], 9))
            yi = np.searchsorted(ys, np.round(cols["y_true_m"][sel], 9))
            mm = {}
            for q, col, s, unit in QUANTITIES:
                acc, n = np.zeros((len(ys), len(xs))), np.zeros((len(ys), len(xs)))
                np.add.at(acc, (yi, xi), np.abs(cols[col][sel]) * s)
                np.add.at(n, (yi, xi), 1)
                with np.errstate(invalid="ignore"):
                    mm[f"{q} [{unit}]"] = (("y", "x"), acc / n, {"units": unit})
            maps[alg] = xr.Dataset(mm, coords={"x": ("x", xs, {"units": "m"}), "y": ("y", ys, {"units": "m"})})
    return FigureCurves(_Q, cdf, maps)


def _mean(e: np.ndarray) -> float | None:
    e = e[np.isfinite(e)]
    return float(e.mean()) if e.size else None


def _median(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.median(e)) if e.size else np.nan


def _qualitative(cols36, cols79, cols10) -> Qualitative:
    # Figs. 3–5: corners against centre at γ = 120°, mean absolute position error per algorithm
    r = {}
    for alg in dict.fromkeys(cols36["algorithm"]):
        ok = (cols36["algorithm"] == alg) & cols36["ok"] & np.isclose(cols36["gamma_true_deg"], 120.0)
        ax, ay = np.abs(cols36["x_true_m"]), np.abs(cols36["y_true_m"])
        corner, centre = ok & (ax >= 0.8 - 1e-9) & (ay >= 0.8 - 1e-9), ok & (ax <= 0.2 + 1e-9) & (ay <= 0.2 + 1e-9)
        e = cols36["err_position_m"] * 100
        a, b = _mean(e[corner]), _mean(e[centre])
        r[alg] = CornerRatio(a, b, a / b if a is not None and b else None)
    corners = Corners(QUALITATIVE["corners"], r, all(v.ratio is not None and v.ratio > 1 for v in r.values()))
    # Figs. 7–9: corner points against centre points, IPPE best at every point, similar to Fig. 6
    r, best, sim = {}, {}, {}
    med = {}
    for alg in dict.fromkeys(cols79["algorithm"]):
        ok = (cols79["algorithm"] == alg) & cols79["ok"]
        e = cols79["err_position_m"] * 100
        pm = []
        for x, y in TABLE1:
            at = ok & np.isclose(cols79["x_true_m"], x) & np.isclose(cols79["y_true_m"], y)
            pm.append(_median(e[at]))
        med[alg] = pm
        c = [pm[i - 1] for i in CORNER_POINTS]
        m = [pm[i - 1] for i in range(1, 10) if i not in CORNER_POINTS]
        with np.errstate(invalid="ignore", divide="ignore"):
            cm, mm = np.nanmean(np.array(c, float)) if np.isfinite(c).any() else np.nan, \
                np.nanmean(np.array(m, float)) if np.isfinite(m).any() else np.nan
            ok6 = (cols36["algorithm"] == alg) & cols36["ok"]
            sm = _median(e[ok]) / _median(cols36["err_position_m"][ok6] * 100)
        r[alg] = PointRatio(cm, mm, cm / mm if mm else np.nan)
        sim[alg] = sm
    points = Points(QUALITATIVE["points"], r, all(v.ratio > 1 for v in r.values()), med)
    similar = Similar(QUALITATIVE["similar"], sim, all(1 / MATCH <= v <= MATCH for v in sim.values()))
    algs = list(med)
    if "ippe" in med:
        best = {f"P{i + 1}": min(algs, key=lambda a: (np.nan_to_num(med[a][i], nan=np.inf))) for i in range(9)}
    ok10 = {alg: _median(cols10["err_position_m"][(cols10["algorithm"] == alg) & cols10["ok"]] * 100)
            for alg in dict.fromkeys(cols10["algorithm"])}
    ippe = IppeBest(QUALITATIVE["ippe_best"], best, ok10,
                    bool(best) and all(v == "ippe" for v in best.values())
                    and min(ok10, key=lambda a: np.nan_to_num(ok10[a], nan=np.inf)) == "ippe")
    return Qualitative(corners, points, similar, ippe)


def claim_rows(stats: dict[str, dict[str, dict[str, AlgorithmStats]]]) -> list[ClaimRow]:
    """One row per stated figure and reference: the paper's number, ours, the ratio, matched."""
    rows = []
    for ref, figs in stats.items():
        for c in CLAIMS:
            s = getattr(figs[c.study][c.algorithm], c.quantity)
            ours = getattr(s, c.statistic)
            ratio = None if ours is None else ours / c.value
            rows.append(ClaimRow(ref, c, ours, s.median, s.p90, ratio, ratio is not None and 1 / MATCH <= ratio <= MATCH,
                                 (ours is not None and ours <= c.value) if c.relation == "<" else None))
    return rows


def _range(v: list) -> tuple:
    v = [x for x in v if x is not None]
    return (min(v), max(v)) if v else (None, None)


def _verdict(rows: list[ClaimRow]) -> dict[str, Verdict]:
    out = {}
    for ref in dict.fromkeys(r.reference for r in rows):
        mine = [r for r in rows if r.reference == ref]
        no_epnp = [r for r in mine if r.claim.algorithm != "epnp"]
        out[ref] = Verdict(sum(r.match for r in mine), len(mine), sum(r.match for r in no_epnp), len(no_epnp),
                           all(r.match for r in mine), all(r.match for r in no_epnp),
                           _range([r.ratio for r in no_epnp]))
    return out


def _equivalent_snr(ref: str, snr_db: float) -> SnrRange:
    """The SNR (``sum`` definition) that ``snr_db`` under reference ``ref`` amounts to, at the Table 1
    points (γ = 0), from the drawn noise: mean and range over the points [dB]."""
    sc = load_scene("aparicio2021")
    poses = np.array([[x, y, 0, 0, 0, 0] for x, y in TABLE1], float)
    m = measure(render(sc, poses), sc, realizations=64, seed=1, snr_db=snr_db, snr_reference=resolve_reference(ref))
    v = m.snr_db_measured.mean(1)
    return SnrRange(float(v.mean()), float(v.min()), float(v.max()))


# ============================================================================ driver
def run_reproduce(out, opts: ReproduceOptions | None = None, log: Callable[[str], None] | None = None) -> ReproduceResult:
    """Run the paper's studies under each reference and compare them with the paper (module docstring)."""
    opts = opts or ReproduceOptions()
    if opts.workers > 1:
        check_workers(opts.workers)     # before the first study, not after an hour of them
    say = log or (lambda *_: None)
    out = Path(out)
    stats: dict[str, dict[str, dict[str, AlgorithmStats]]] = {}
    curves: dict[str, dict[str, FigureCurves]] = {}
    qual: dict[str, Qualitative] = {}
    eq: dict[str, SnrRange] = {}
    timing: dict[str, float] = {}
    paths: dict[str, str] = {}
    for ref in opts.references:
        r = resolve_reference(ref)
        stats[ref], curves[ref], cols = {}, {}, {}
        for fig, name in FIGURES.items():
            st, _, text, path = load_study(name)
            d = st.model_dump(mode="json")
            d["noise"] |= {"snr_reference": r, "snr_db": [opts.snr_db]}
            d["realizations"] = opts.realizations
            if opts.quick:
                d["realizations"] = min(opts.realizations, 5)
                if d["poses"].get("grid"):
                    d["poses"]["grid"]["step_m"] = 0.5
                else:
                    d["poses"]["gamma_deg"] = {"start": 0.0, "stop": 360.0, "step": 60.0}
            d["name"] = f"{name}@{ref}"
            d["description"] = f"{st.description} (SNR {opts.snr_db:g} dB measured on: {r})"
            study = Study.model_validate(d)
            t0 = time.perf_counter()
            run_study(study, out / ref / fig, workers=opts.workers, resume=opts.resume, progress=False,
                      study_text=text, base_dir=path.resolve().parent)
            timing[f"{ref}/{fig}"] = time.perf_counter() - t0
            paths[f"{ref}/{fig}"] = str(out / ref / fig / "results.parquet")
            cols[fig] = _columns(out / ref / fig)
            stats[ref][fig] = figure_stats(cols[fig])
            curves[ref][fig] = _curves(cols[fig], fig)
            say(f"{ref} ({r}) {fig}: {timing[f'{ref}/{fig}']:.1f} s")
        qual[ref] = _qualitative(cols["fig3-6"], cols["fig7-9"], cols["fig10"])
        eq[ref] = _equivalent_snr(ref, opts.snr_db)
    rows = claim_rows(stats)
    return ReproduceResult(options=opts, stats=stats, claims=tuple(rows), verdict=_verdict(rows),
                           qualitative=qual, curves=curves, equivalent_snr_db=eq, timing_s=timing, paths=paths)
