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

__all__ = ["COLUMNS", "OPTICS_COLUMNS", "POSITION_COLUMNS", "ROOM_COLUMNS", "write_design", "design_markdown", "design_page", "design_conclusions", "write_design_csv",
           "write_apertures"]


def write_design_csv(res: DesignResult, path: Path) -> Path:
    """The design table: the receiver ``variant`` (empty: the scene's own), the varied values,
    ``infeasible`` (reason or empty), ``duplicate_of`` (the row, from 0, of the same receiver),
    the ``inverse`` it is read with, and every metric."""
    keys = [a.label for a in res.vary]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", *keys, "infeasible", "duplicate_of", "inverse", *METRICS, "calibration_focal_scale"])
        for d in res.designs:
            fit = None if d.metrics is None else d.metrics.fitted
            w.writerow([d.variant or "", *(repr(float(d.values[k])) for k in keys), d.infeasible or "",
                        "" if d.duplicate_of is None else d.duplicate_of, d.inverse or "",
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


def _label(d: Design, keys: list[str]) -> str:
    return (f"{d.variant} hole, " if d.variant else "") + _vals(d, keys)


def design_conclusions(res: DesignResult) -> list[str]:
    """Sentences from the numbers of a design result."""
    keys = [a.label for a in res.vary]
    designs = res.designs
    out = []
    n_inf = sum(d.infeasible is not None for d in designs)
    n_dup = sum(d.duplicate_of is not None for d in designs)
    variants = list(dict.fromkeys(d.variant for d in designs if d.variant))
    out.append(f"{len(designs)} designs" + (f" of {len(variants)} receivers ({', '.join(variants)})" if variants else "")
               + f" ({n_inf} infeasible" + (f", {n_dup} the same receiver as another and counted once" if n_dup else "")
               + "), each with its own eq.-3 calibration; simulated RMSE over "
               + ("every covered grid pose and γ." if res.mc == "grid" else "the Table 1 points."))
    inv = sorted({d.inverse for d in designs if d.inverse})
    if res.options.inverse == "auto" and inv:
        out.append("Image points by " + " and ".join(
            {"eq3": "eq. 3 (squares and meshes)", "exact": "the exact inverse of the analytic model (round or turned "
             "holes: eq. 3 would leave a bias of the order of 0.5 m)"}[i] for i in inv) + " (inverse = auto).")
    if res.room_note:
        out.append(res.room_note[0].upper() + res.room_note[1:] + ".")
    b = res.best
    if b:
        d = designs[b.design]
        out.append(f"Best design ({b.criterion}): {_label(d, keys)} — simulated RMSE "
                   f"{num(d.metric('sim_rmse_mm'), 3)} ± {num(d.metric('sim_rmse_stderr_mm'), 2)} mm, median CRLB "
                   f"{num(d.metric('crlb_median_mm'), 3)} mm, coverage {num(d.metrics.coverage, 3)}, disc margin "
                   f"{num(d.metric('disc_margin_um'), 3)} µm.")
        for k, end in b.on_edge.items():
            out.append(f"Warning: the best design sits at the {end} end of the {k.rsplit('_', 1)[0]} sweep, so the "
                       f"optimum may lie {'below' if end == 'low' else 'above'} it: extend the range to be sure.")
        if b.excluded:
            out.append("Left out of the choice: " + "; ".join(f"{n} × {r}" for r, n in b.excluded.items()) + ".")
        if variants:
            per = []
            for v in variants:
                ok = [x for x in designs if x.variant == v and x.duplicate_of is None and x.metric("crlb_median_mm")
                      is not None and (x.metric("disc_margin_um") or 0) >= 0]
                if ok:
                    top = max(x.metrics.coverage for x in ok)
                    m = "sim_rmse_mm" if any(x.metric("sim_rmse_mm") is not None for x in ok) else "crlb_median_mm"
                    x = min((x for x in ok if x.metrics.coverage >= top - 1e-12 and x.metric(m) is not None),
                            key=lambda x: x.metric(m))
                    per.append(f"{v}: {_vals(x, keys)}, {m.removesuffix('_mm').replace('_', ' ')} "
                               f"{num(x.metric(m), 3)} mm at coverage {num(top, 3)}")
            if per:
                out.append("Best of each receiver — " + "; ".join(per) + ".")
        ratio = [x.metric("sim_rmse_over_crlb") for x in designs if x.metric("sim_rmse_over_crlb") and
                 x.duplicate_of is None and (x.metric("noise_free_error_mm") or 0) < 0.5 * (x.metric("sim_rmse_mm") or 0)]
        if ratio:
            out.append(f"Simulated RMSE / CRLB over the {len(ratio)} designs whose noise-free error is below half their "
                       f"RMSE: median {np.median(ratio):.3g} (range {min(ratio):.3g}–{max(ratio):.3g}); 1 means the "
                       "estimator meets the bound.")
        clipped = [x for x in designs if (x.metric("disc_margin_um") or 0) < 0 and x.duplicate_of is None]
        if clipped:
            out.append(f"{len(clipped)} designs have a negative disc margin: near their straddle limit the disc edge "
                       f"clips the spot, a bias no calibration removes where poses reach those angles (never chosen as "
                       f"best); on this grid their noise-free error is "
                       f"{num(min(x.metric('noise_free_error_mm') or np.inf for x in clipped), 3)}–"
                       f"{num(max(x.metric('noise_free_error_mm') or 0 for x in clipped), 3)} mm.")
    else:
        out.append(f"No best design: {res.no_best}.")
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
        if red is None:
            vs = "no grid pose covered by both it and the scene's receiver, so no like-for-like comparison"
        else:
            vs = (f"over the {bm.common_poses} grid poses both it and the scene's receiver cover, "
                  f"{num(bm.bias_common_mm, 4)} mm against {num(bm.reference_bias_common_mm, 4)} mm: "
                  f"{abs(100 * red):.1f} % {'less' if red >= 0 else 'more'} bias")
        out.append(f"Least bias in the room ({bm.criterion}): {_label(d, keys)} — {num(bm.mp_bias_mm, 4)} mm RMS over "
                   f"its own covered poses; {vs}; κ = {num(bm.mp_kappa, 3)}, reflected/direct "
                   f"{num(bm.mp_ratio_median, 3)}, room-aware {num(bm.mp_bias_roomaware_mm, 3)} mm.")
    for name, label in (("coverage_vs_rmse", "coverage against simulated RMSE"), ("fov_vs_crlb", "FoV against CRLB")):
        front = res.pareto.get(name, ())
        if front:
            out.append(f"Pareto-optimal for {label}: " + "; ".join(_label(designs[i], keys) for i in front) + ".")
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


#: the optics columns of the design tables (metric → heading)
OPTICS_COLUMNS = {"fov_straddle_deg": "FoV straddle [deg]", "fov_any_deg": "FoV any [deg]",
                  "linear_range_deg": "linear range [deg]", "sensitivity_per_rad": "dp/dθ [1/rad]",
                  "area_mm2": "area [mm²]", "disc_margin_um": "disc margin [µm]"}
#: the positioning columns (the simulated RMSE ± s.e. and the noise-free error follow them)
POSITION_COLUMNS = {"coverage": "coverage", "crlb_median_mm": "CRLB median [mm]", "crlb_p90_mm": "CRLB p90 [mm]"}
#: every single-metric column of the design tables
COLUMNS = OPTICS_COLUMNS | POSITION_COLUMNS


def _design_tables(res: DesignResult) -> list[Table]:
    """The designs in three tables that fit a page: optics, positioning, and (with a room) the room."""
    keys = [a.label for a in res.vary]
    cmp = any(d.variant for d in res.designs)
    head = [*(["receiver"] if cmp else []), *(f"{k.rsplit('_', 1)[0]} [{k.rsplit('_', 1)[1]}]" for k in keys)]

    def lead(d: Design) -> list:
        return [*([d.variant] if cmp else []), *(d.values[k] for k in keys)]

    def note(d: Design) -> str:
        if d.infeasible is not None:
            return f"infeasible: {d.infeasible}"
        if d.duplicate_of is not None:
            return f"same receiver as {_vals(res.designs[d.duplicate_of], keys)}"
        return "disc margin < 0" if (d.metric("disc_margin_um") or 0) < 0 else ""

    optics = Table([*head, *OPTICS_COLUMNS.values(), "note"],
                   [[*lead(d), *(d.metric(k) for k in OPTICS_COLUMNS), note(d)] for d in res.designs],
                   "Optics of every design", digits=4)
    rows = []
    for d in res.designs:
        rm = d.metric("sim_rmse_mm")
        rows.append([*lead(d), *(d.metric(k) for k in POSITION_COLUMNS),
                     None if rm is None else f"{num(rm, 3)} ± {num(d.metric('sim_rmse_stderr_mm'), 2)}",
                     d.metric("noise_free_error_mm"), d.inverse])
    tables = [optics, Table([*head, *POSITION_COLUMNS.values(), "sim. RMSE ± s.e. [mm]", "noise-free error [mm]",
                             "image points"], rows, "Positioning of every design (all columns in design.csv)", digits=4)]
    if res.room:
        tables.append(Table([*head, *ROOM_COLUMNS.values()],
                            [[*lead(d), *(d.metric(k) for k in ROOM_COLUMNS)] for d in res.designs],
                            f"Every design in the room {res.room.scene}", digits=4))
    return tables


def design_page(res: DesignResult, figures: list[str], conclusions: list[str] | None = None) -> Page:
    """The design result as a :class:`~qadasim.report.pages.Page` (``figures``: the PNG names written)."""
    o = res.options
    inv = sorted({d.inverse for d in res.designs if d.inverse})
    settings = [("scene", res.scene), ("varied", "; ".join(f"{a.key} ∈ [{', '.join(num(x) for x in a.values)}] {a.unit}"
                                                           for a in res.vary)),
                *([("receivers compared", ", ".join(o.compare))] if o.compare else []),
                ("noise model", res.noise_model), ("grid poses (coverage, CRLB)", res.poses),
                ("Monte Carlo poses", "every covered grid pose, all γ" if res.mc == "grid" else f"{len(res.mc_poses)} Table 1 points"),
                ("realizations per pose", o.realizations), ("γ [deg]", ", ".join(f"{g:g}" for g in o.gammas_deg)),
                ("PnP", o.algorithm),
                ("image points", o.inverse + (f" → {', '.join(inv)}" if o.inverse == "auto" and inv else "")),
                ("linearity tolerance", o.linearity),
                ("ideal ADC", o.ideal_adc), ("seed", o.seed), ("quick", o.quick),
                ("tolerances (±)", ", ".join(f"{k} {v:g}" for k, v in o.tolerances.model_dump().items())),
                ("run time [s]", res.time_s)]
    room = res.room
    if room:
        settings.insert(4, ("room (multipath)", f"{room.scene}: light probes {room.probes} (degree {room.degree}, "
                                               f"step {room.probe_step_m:g} m, heights "
                                               f"{', '.join(f'{z:g}' for z in room.heights_m)} m), built once"))
    elif res.room_note:
        settings.insert(4, ("room (multipath)", "not judged: " + res.room_note))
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
    sections.append(Section("Designs", tables=_design_tables(res)))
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
