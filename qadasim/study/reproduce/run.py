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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ...config import load_scene
from ...config.jsonready import jsonable
from ...config.signal import PAPER_SNR_REFERENCE, SNR_REFERENCES
from ...engines import render
from ...signal import measure
from ..spec import Study, load_study
from ..store import read_results
from ..sweep import run_study
from .paper import CLAIMS, MATCH, QUALITATIVE

__all__ = ["ReproduceOptions", "ReproduceResult", "FIGURES", "run_reproduce", "figure_stats", "claim_rows",
           "resolve_reference"]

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


@dataclass
class ReproduceResult:
    """``stats[ref][figure][algorithm]``: ok rate and mean / median / p90 per quantity (cm, deg);
    ``claims``: one row per stated figure and reference; ``qualitative``: the paper's statements
    checked; ``curves``: CDF quantiles and γ = 120° maps for the figures; ``equivalent_snr_db``:
    the SNR each reference amounts to in the ``sum`` definition; ``timing_s``; ``paths``."""

    options: dict[str, Any]
    stats: dict[str, Any]
    claims: list[dict[str, Any]]
    verdict: dict[str, Any]
    qualitative: dict[str, Any]
    curves: dict[str, Any]
    equivalent_snr_db: dict[str, Any]
    timing_s: dict[str, float]
    paths: dict[str, str]

    def to_json(self) -> dict[str, Any]:
        return jsonable({"options": self.options, "preset": {"paper": PAPER_SNR_REFERENCE},
                         "stats": self.stats, "claims": self.claims, "verdict": self.verdict,
                         "qualitative": self.qualitative, "equivalent_snr_db": self.equivalent_snr_db,
                         "timing_s": self.timing_s, "paths": self.paths})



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


def _stat(e: np.ndarray) -> dict[str, Any]:
    if e.size == 0:
        return {"n": 0, "mean": None, "median": None, "p90": None, "mean_stderr": None}
    return {"n": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p90": float(np.percentile(e, 90)),
            "mean_stderr": float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None}


def figure_stats(cols: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per algorithm: ok rate, and mean / median / p90 of each absolute error (cm, deg) over the ok rows."""
    out = {}
    for alg in dict.fromkeys(cols["algorithm"]):
        sel = cols["algorithm"] == alg
        ok = sel & cols["ok"]
        d = {"rows": int(sel.sum()), "ok_rate": float(cols["ok"][sel].mean()),
             "clipped_rate": float(cols["clipped"][sel].mean()),
             "gain_v_per_a": float(np.nanmax(cols["gain_v_per_a"][sel])) if "gain_v_per_a" in cols else None,
             "adc_utilisation_max": float(np.nanmax(cols["adc_utilisation"][sel])) if "adc_utilisation" in cols else None}
        for q, col, scale, _ in QUANTITIES:
            d[q] = _stat(_abs(cols, ok, col, scale))
        d["position_cm"] = _stat(_abs(cols, ok, "err_position_m", 100.0))
        out[alg] = d
    return out


def _curves(cols: dict[str, np.ndarray], fig: str) -> dict[str, Any]:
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
                    mm[f"{q} [{unit}]"] = acc / n
            maps[alg] = {"xs": xs, "ys": ys, "maps": mm}
    return {"quantiles": _Q, "cdf": cdf, "maps": maps}


def _mean(e: np.ndarray) -> float | None:
    e = e[np.isfinite(e)]
    return float(e.mean()) if e.size else None


def _median(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.median(e)) if e.size else np.nan


def _qualitative(cols36, cols79, cols10) -> dict[str, Any]:
    out: dict[str, Any] = {}
    # Figs. 3–5: corners against centre at γ = 120°, mean absolute position error per algorithm
    r = {}
    for alg in dict.fromkeys(cols36["algorithm"]):
        ok = (cols36["algorithm"] == alg) & cols36["ok"] & np.isclose(cols36["gamma_true_deg"], 120.0)
        ax, ay = np.abs(cols36["x_true_m"]), np.abs(cols36["y_true_m"])
        corner, centre = ok & (ax >= 0.8 - 1e-9) & (ay >= 0.8 - 1e-9), ok & (ax <= 0.2 + 1e-9) & (ay <= 0.2 + 1e-9)
        e = cols36["err_position_m"] * 100
        a, b = _mean(e[corner]), _mean(e[centre])
        r[alg] = {"corner_mean_cm": a, "centre_mean_cm": b, "ratio": a / b if a is not None and b else None}
    out["corners"] = {"statement": QUALITATIVE["corners"], "by_algorithm": r,
                      "holds": all(v["ratio"] is not None and v["ratio"] > 1 for v in r.values())}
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
        r[alg] = {"corner_median_cm": cm, "centre_median_cm": mm, "ratio": cm / mm if mm else np.nan}
        sim[alg] = sm
    out["points"] = {"statement": QUALITATIVE["points"], "by_algorithm": r,
                     "holds": all(v["ratio"] > 1 for v in r.values()), "median_position_cm": med}
    out["similar"] = {"statement": QUALITATIVE["similar"], "median_ratio_fig79_over_fig6": sim,
                      "holds": all(1 / MATCH <= v <= MATCH for v in sim.values())}
    algs = list(med)
    if "ippe" in med:
        best = {f"P{i + 1}": min(algs, key=lambda a: (np.nan_to_num(med[a][i], nan=np.inf))) for i in range(9)}
    ok10 = {alg: _median(cols10["err_position_m"][(cols10["algorithm"] == alg) & cols10["ok"]] * 100)
            for alg in dict.fromkeys(cols10["algorithm"])}
    out["ippe_best"] = {"statement": QUALITATIVE["ippe_best"], "best_per_point_fig79": best,
                        "median_position_cm_fig10": ok10,
                        "holds": bool(best) and all(v == "ippe" for v in best.values())
                        and min(ok10, key=lambda a: np.nan_to_num(ok10[a], nan=np.inf)) == "ippe"}
    return out


def claim_rows(stats: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per stated figure and reference: the paper's number, ours, the ratio, matched."""
    rows = []
    for ref, figs in stats.items():
        for c in CLAIMS:
            s = figs[c.study][c.algorithm][c.quantity]
            ours = s.get(c.statistic)
            ratio = None if ours is None else ours / c.value
            rows.append({"reference": ref, **c.to_json(), "ours": ours, "ours_median": s.get("median"),
                         "ours_p90": s.get("p90"), "ratio": ratio,
                         "match": ratio is not None and 1 / MATCH <= ratio <= MATCH,
                         "bound_holds": (ours is not None and ours <= c.value) if c.relation == "<" else None})
    return rows


def _range(v: list) -> list:
    v = [x for x in v if x is not None]
    return [min(v), max(v)] if v else [None, None]


def _verdict(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = {}
    for ref in dict.fromkeys(r["reference"] for r in rows):
        mine = [r for r in rows if r["reference"] == ref]
        no_epnp = [r for r in mine if r["algorithm"] != "epnp"]
        out[ref] = {"matched": sum(r["match"] for r in mine), "of": len(mine),
                    "matched_without_epnp": sum(r["match"] for r in no_epnp), "of_without_epnp": len(no_epnp),
                    "all_match": all(r["match"] for r in mine),
                    "all_match_without_epnp": all(r["match"] for r in no_epnp),
                    "ratio_range_without_epnp": _range([r["ratio"] for r in no_epnp])}
    return out


def _equivalent_snr(ref: str, snr_db: float) -> dict[str, float]:
    """The SNR (``sum`` definition) that ``snr_db`` under reference ``ref`` amounts to, at the Table 1
    points (γ = 0), from the drawn noise: mean and range over the points [dB]."""
    sc = load_scene("aparicio2021")
    poses = np.array([[x, y, 0, 0, 0, 0] for x, y in TABLE1], float)
    m = measure(render(sc, poses), sc, realizations=64, seed=1, snr_db=snr_db, snr_reference=resolve_reference(ref))
    v = m.snr_db_measured.mean(1)
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}


# ============================================================================ driver
def run_reproduce(out, opts: ReproduceOptions | None = None, log: Callable[[str], None] | None = None) -> ReproduceResult:
    """Run the paper's studies under each reference and compare them with the paper (module docstring)."""
    opts = opts or ReproduceOptions()
    say = log or (lambda *_: None)
    out = Path(out)
    stats: dict[str, Any] = {}
    curves: dict[str, Any] = {}
    qual: dict[str, Any] = {}
    eq: dict[str, Any] = {}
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
    return ReproduceResult(options=opts.model_dump(mode="json"), stats=stats, claims=rows, verdict=_verdict(rows),
                           qualitative=qual, curves=curves, equivalent_snr_db=eq, timing_s=timing, paths=paths)
