"""Design report: ``index.html`` and ``design.md`` (one page, :mod:`qadasim.report.pages`),
``design.json``, ``design.csv`` (one row per design, every metric of
:data:`~qadasim.analysis.design.METRICS`), and the figures of :mod:`qadasim.plots.design`
(``design_charts.png``, ``pareto.png``, ``tolerance.png``); the mesh-aperture comparison
(``apertures.json``, ``apertures.md``, ``apertures.png``)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..analysis.common import Failed, Unavailable
from ..analysis.design import METRICS, ApertureComparison, Design, DesignResult
from ..plots import design as pd
from .pages import Figure, Page, Section, Table, num, render_page, write_page

__all__ = ["COLUMNS", "ROOM_COLUMNS", "write_design", "design_markdown", "design_page", "design_conclusions", "write_design_csv",
           "write_apertures"]


def write_design_csv(res: DesignResult, path: Path) -> Path:
    """The design table: the varied values, ``infeasible`` (reason or empty) and every metric."""
    keys = [a.label for a in res.vary]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*keys, "infeasible", *METRICS, "calibration_focal_scale"])
        for d in res.designs:
            fit = None if d.metrics is None else d.metrics.fitted
            w.writerow([*(repr(float(d.values[k])) for k in keys), d.infeasible or "",
                        *("" if d.metric(m) is None else repr(float(d.metric(m))) for m in METRICS),
                        "" if fit is None or isinstance(fit, Failed) else repr(float(fit.calibration.focal_scale))])
    return Path(path)


def write_design(res: DesignResult, out_dir) -> list[Path]:
    """index.html, design.md, design.json, design.csv and the charts into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"design_charts.png": pd.design_charts(res), "pareto.png": pd.pareto_figure(res)}
    if res.tolerance:
        figs["tolerance.png"] = pd.tolerance_figure(res.tolerance, f"tolerance study of the best design — {res.scene}")
    paths = []
    for name, fig in figs.items():
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        pd.close(fig)
        paths.append(out / name)
    figures = [p.name for p in paths]
    concl = design_conclusions(res)
    s = res.to_json() | {"figures": figures, "conclusions": concl}
    (out / "design.json").write_text(json.dumps(s, indent=2, allow_nan=False) + "\n")
    csv_path = write_design_csv(res, out / "design.csv")
    pages = write_page(design_page(res, figures, concl), out / "index.html", out / "design.md")
    return [out / "design.json", csv_path, *pages, *paths]


def _vals(d: Design, keys: list[str]) -> str:
    return ", ".join(f"{k.rsplit('_', 1)[0]} = {d.values[k]:.4g} {k.rsplit('_', 1)[1]}" for k in keys)


def design_conclusions(res: DesignResult) -> list[str]:
    """Sentences from the numbers of a design result."""
    keys = [a.label for a in res.vary]
    designs = res.designs
    out = []
    n_inf = sum(d.infeasible is not None for d in designs)
    out.append(f"{len(designs)} designs evaluated ({n_inf} infeasible), each with its own eq.-3 calibration; "
               f"simulated RMSE over {'every covered grid pose and γ' if res.mc == 'grid' else 'the Table 1 points'}.")
    b = res.best
    if b:
        d = designs[b.design]
        out.append(f"Best design ({b.criterion}): {_vals(d, keys)} — simulated RMSE "
                   f"{num(d.metric('sim_rmse_mm'), 3)} ± {num(d.metric('sim_rmse_stderr_mm'), 2)} mm, median CRLB "
                   f"{num(d.metric('crlb_median_mm'), 3)} mm, coverage {num(d.metrics.coverage, 3)}, disc margin "
                   f"{num(d.metric('disc_margin_um'), 3)} µm.")
        ratio = [x.metric("sim_rmse_over_crlb") for x in designs if x.metric("sim_rmse_over_crlb") and
                 (x.metric("noise_free_error_mm") or 0) < 0.5 * (x.metric("sim_rmse_mm") or 0)]
        if ratio:
            out.append(f"Simulated RMSE / CRLB over the {len(ratio)} designs whose noise-free error is below half their "
                       f"RMSE: median {np.median(ratio):.3g} (range {min(ratio):.3g}–{max(ratio):.3g}); 1 means the "
                       "estimator meets the bound.")
        clipped = [x for x in designs if (x.metric("disc_margin_um") or 0) < 0]
        if clipped:
            out.append(f"{len(clipped)} designs have a negative disc margin: near their straddle limit the disc edge "
                       f"clips the spot, a bias no calibration removes where poses reach those angles; on this grid "
                       f"their noise-free error is {num(min(x.metric('noise_free_error_mm') or np.inf for x in clipped), 3)}–"
                       f"{num(max(x.metric('noise_free_error_mm') or 0 for x in clipped), 3)} mm.")
    room = res.room
    ref = res.in_room.reference if res.in_room else {}
    bm = res.in_room.best_multipath if res.in_room else None
    if room and ref.get("mp_bias_mm") is not None:
        out.append(f"In the room {room.scene} (light probes {room.probes}, built once for all designs) the scene's "
                   f"own receiver gets {num(ref.get('mp_ratio_median'), 3)}× its direct power as reflected light (median), "
                   f"which scales p by κ = {num(ref.get('mp_kappa'), 3)}; its estimator is then off by "
                   f"{num(ref['mp_bias_mm'], 4)} mm RMS (room-aware estimator: "
                   f"{num(ref.get('mp_bias_roomaware_mm'), 3)} mm), at coverage {num(ref.get('coverage'), 3)}.")
        if (ref.get("mp_bias_roomaware_mm") or 0) < 1e-3:
            out.append("The room-aware bias is zero because it is judged noise-free with the room's own model: an "
                       "exact model leaves no bias. What limits that estimator is noise and a wrong room model "
                       "(reflectances, furniture: docs/findings.md §10).")
        if ref.get("mp_crlb_ratio") is not None:
            r = ref["mp_crlb_ratio"]
            out.append(f"Its noise: the room-aware Cramér–Rao bound of the scene's receiver is "
                       f"{num(ref.get('mp_crlb_roomaware_mm'), 3)} mm (median), {num(r, 3)}× the bound with the "
                       f"direct light alone ({num(ref.get('mp_crlb_direct_mm'), 3)} mm, same method) — the room's light "
                       + ("adds more position information than noise" if r < 1 else "costs precision")
                       + " under this noise model.")
    if bm:
        d = designs[bm.design]
        red = bm.bias_reduction
        out.append(f"Least bias in the room ({bm.criterion}): {_vals(d, keys)} — {num(bm.mp_bias_mm, 4)} mm "
                   f"({'n/a' if red is None else f'{100 * red:.1f} %'} less than the scene's receiver), κ = "
                   f"{num(bm.mp_kappa, 3)}, reflected/direct {num(bm.mp_ratio_median, 3)}, "
                   f"room-aware {num(bm.mp_bias_roomaware_mm, 3)} mm.")
    for name, label in (("coverage_vs_rmse", "coverage against simulated RMSE"), ("fov_vs_crlb", "FoV against CRLB")):
        front = res.pareto.get(name, ())
        if front:
            out.append(f"Pareto-optimal for {label}: " + "; ".join(_vals(designs[i], keys) for i in front) + ".")
    tol = res.tolerance
    if tol and tol.rows:
        rows = [r for r in tol.rows if not isinstance(r.outcome, Failed)]
        if rows:
            worst = max(rows, key=lambda r: abs(r.outcome.delta_mm))
            cov = min(rows, key=lambda r: r.outcome.coverage)
            out.append(f"Tolerances (as built, nominal calibration): the noise-free error goes from "
                       f"{num(tol.nominal.noise_free_error_mm, 3)} mm to {num(worst.outcome.noise_free_error_mm, 3)} mm "
                       f"at {worst.label} {worst.change:+g} {worst.unit}, the largest of the studied errors; "
                       f"coverage falls at most to {num(cov.outcome.coverage, 3)} ({cov.label} {cov.change:+g} {cov.unit}).")
            lim = (b.sim_rmse_mm if b else None) or np.inf
            big = [r for r in rows if abs(r.outcome.delta_mm) > lim]
            if big:
                out.append(f"Tolerances whose error exceeds the best design's simulated RMSE ({num(lim, 3)} mm): "
                           + ", ".join(f"{r.label} {r.change:+g} {r.unit}" for r in big)
                           + "; a unit built with them needs its own calibration.")
    return out


#: the multipath columns of the design table (with a room)
ROOM_COLUMNS = {"mp_ratio_median": "reflected/direct (median)", "mp_kappa": "κ", "mp_bias_mm": "bias in room [mm]",
                "mp_bias_xy_mm": "horizontal bias [mm]", "mp_bias_z_mm": "mean z error [mm]",
                "mp_bias_roomaware_mm": "bias, room-aware [mm]", "mp_crlb_roomaware_mm": "CRLB, room-aware [mm]",
                "mp_crlb_ratio": "CRLB room / direct"}


#: the optics and positioning columns of the design table (metric → heading)
COLUMNS = {"fov_straddle_deg": "FoV straddle [deg]", "fov_any_deg": "FoV any [deg]", "linear_range_deg": "linear range [deg]",
           "sensitivity_per_rad": "dp/dθ [1/rad]", "area_mm2": "area [mm²]", "disc_margin_um": "disc margin [µm]",
           "coverage": "coverage", "crlb_median_mm": "CRLB median [mm]"}


def design_page(res: DesignResult, figures: list[str], conclusions: list[str] | None = None) -> Page:
    """The design result as a :class:`~qadasim.report.pages.Page` (``figures``: the PNG names written)."""
    keys = [a.label for a in res.vary]
    o = res.options
    settings = [("scene", res.scene), ("varied", "; ".join(f"{a.key} ∈ [{', '.join(num(x) for x in a.values)}] {a.unit}"
                                                           for a in res.vary)),
                ("noise model", res.noise_model), ("grid poses (coverage, CRLB)", res.poses),
                ("Monte Carlo poses", "every covered grid pose, all γ" if res.mc == "grid" else f"{len(res.mc_poses)} Table 1 points"),
                ("realizations per pose", o.realizations), ("γ [deg]", ", ".join(f"{g:g}" for g in o.gammas_deg)),
                ("PnP", o.algorithm), ("image points", o.inverse), ("linearity tolerance", o.linearity),
                ("ideal ADC", o.ideal_adc), ("seed", o.seed), ("quick", o.quick),
                ("tolerances (±)", ", ".join(f"{k} {v:g}" for k, v in o.tolerances.model_dump().items())),
                ("run time [s]", res.time_s)]
    room = res.room
    if room:
        settings.insert(4, ("room (multipath)", f"{room.scene}: light probes {room.probes} (degree {room.degree}, "
                                               f"step {room.probe_step_m:g} m, heights "
                                               f"{', '.join(f'{z:g}' for z in room.heights_m)} m), built once"))
    extra = list(ROOM_COLUMNS) if room else []
    rows = []
    for d in res.designs:
        vals = [d.values[k] for k in keys]
        if d.infeasible is not None:
            rows.append([*vals, f"infeasible: {d.infeasible}", *[None] * (10 + len(extra))])
            continue
        rm = d.metric("sim_rmse_mm")
        rows.append([*vals, "", *(d.metric(k) for k in COLUMNS),
                     None if rm is None else f"{num(rm, 3)} ± {num(d.metric('sim_rmse_stderr_mm'), 2)}",
                     d.metric("noise_free_error_mm"), *(d.metric(k) for k in extra)])
    table = Table([*(f"{k.rsplit('_', 1)[0]} [{k.rsplit('_', 1)[1]}]" for k in keys), "note", *COLUMNS.values(),
                   "sim. RMSE ± s.e. [mm]", "noise-free error [mm]", *(ROOM_COLUMNS[k] for k in extra)], rows,
                  "Every design (also in design.csv)", digits=4)
    fig = lambda n, c: [Figure(n, c)] if n in figures else []          # noqa: E731
    sections = [Section("Charts", figures=fig("design_charts.png", "One panel per metric over the design grid: dots at the "
                                               "computed designs, the scene's design starred, the best ringed (the least "
                                               "bias in the room squared), the constraint "
                                               "boundaries (full coverage, disc clipping) on every panel.")),
                Section("Trade-offs", figures=fig("pareto.png", "Coverage against the simulated RMSE (± standard error) and "
                                                   "FoV against the CRLB; the Pareto-optimal designs joined."))]
    tol = res.tolerance
    if tol:
        trows = [[r.label, r.change, r.unit,
                  *((None, None, None, r.outcome.error) if isinstance(r.outcome, Failed) else
                    (r.outcome.coverage, r.outcome.noise_free_error_mm, r.outcome.delta_mm, ""))] for r in tol.rows]
        sections.append(Section("Tolerance study of the best design", paragraphs=[
            f"Each error alone, on the receiver as built, read with the nominal design's calibration; nominal: coverage "
            f"{num(tol.nominal.coverage, 3)}, noise-free error {num(tol.nominal.noise_free_error_mm, 3)} mm."],
            tables=[Table(["parameter", "change", "unit", "coverage", "noise-free error [mm]", "Δ vs nominal [mm]", "note"],
                          trows, digits=3)], figures=fig("tolerance.png", "Noise-free error and coverage, each tolerance alone.")))
    sections.append(Section("Designs", tables=[table]))
    links = [("design.csv", "design.csv"), ("design.json", "design.json"), ("design.md", "design.md")] + \
            [(f, f) for f in figures]
    return Page(title=f"Aperture design — {res.scene}", subtitle="Optics and positioning accuracy over a grid of designs.",
                settings=settings, conclusions=conclusions or design_conclusions(res), sections=sections,
                links=links)


def design_markdown(res: DesignResult, figures: list[str] | None = None) -> str:
    """The design result as Markdown (the page's Markdown twin)."""
    return render_page(design_page(res, figures or []), "md")


def write_apertures(comparison: ApertureComparison | Unavailable, out_dir, scene_name: str) -> list[Path]:
    """apertures.json, apertures.md and (when available) apertures.png into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    available = not isinstance(comparison, Unavailable)
    if available:
        fig = pd.aperture_curves(comparison, scene_name)
        paths.append(out / "apertures.png")
        fig.savefig(paths[-1], dpi=120)
        pd.close(fig)
    (out / "apertures.json").write_text(json.dumps(comparison.to_json(), indent=2, allow_nan=False) + "\n")
    sections = []
    if not available:
        sections.append(Section("Mesh apertures", paragraphs=[f"Unavailable: {comparison.reason}"]))
    else:
        rows = [[k, f"{v.sweep.sensitivity_per_rad:.4f} ± {v.sweep.sensitivity_stderr:.4f}", v.sweep.fov_straddle_deg,
                 v.sweep.fov_any_deg, v.sweep.sweep_step_deg, v.sweep.linear_range_deg, v.sweep.area_mm2, v.coverage,
                 v.calibration.focal_scale, v.crlb.crlb_median_mm if v.crlb else None,
                 v.sim.sim_rmse_mm if v.sim else None]
                for k, v in comparison.apertures.items()]
        sections.append(Section("Mesh apertures vs the square hole (ray tracer)", paragraphs=[
            f"Direct light, point source, {comparison.samples} samples per (pose, LED), seed {comparison.seed}. Parametric round "
            "and chamfered holes (aperture.shape = round | chamfer) have an exact analytic model and can be swept with "
            "design --vary aperture.diameter=…"],
            tables=[Table(["aperture", "dp/dθ [1/rad]", "FoV straddle [deg]", "FoV any [deg]", "sweep step [deg]",
                           "linear [deg]", "area [mm²]", "coverage", "λ fitted", "CRLB median [mm]", "sim. RMSE [mm]"],
                          rows, digits=4)],
            figures=[Figure("apertures.png", "Ray-traced p_x (± s.e.) and power against incidence.")] if paths else []))
    page = Page(title=f"Mesh apertures — {scene_name}", sections=sections)
    (out / "apertures.md").write_text(render_page(page, "md"))
    return [out / "apertures.json", out / "apertures.md", *paths]
