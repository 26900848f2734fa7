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

from ..analysis.design import METRICS, ApertureComparison, DesignResult
from ..plots import design as pd
from .pages import Figure, Page, Section, Table, num, render_page, write_page

__all__ = ["ROOM_COLUMNS", "write_design", "design_markdown", "design_page", "design_conclusions", "write_design_csv",
           "write_apertures"]


def write_design_csv(s: dict, path: Path) -> Path:
    """The design table: the varied values, ``infeasible`` (reason or empty) and every metric."""
    keys = [f"{v['key']}_{v['unit']}" for v in s["vary"]]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*keys, "infeasible", *METRICS, "calibration_focal_scale"])
        for d in s["designs"]:
            w.writerow([*(repr(float(d["values"][k])) for k in keys), d.get("infeasible", ""),
                        *("" if d.get(m) is None else repr(float(d[m])) for m in METRICS),
                        "" if "calibration" not in d else repr(float(d["calibration"]["focal_scale"]))])
    return Path(path)


def write_design(res: DesignResult, out_dir) -> list[Path]:
    """index.html, design.md, design.json, design.csv and the charts into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = dict(res.summary)
    figs = {"design_charts.png": pd.design_charts(res.axes, res.grids, s), "pareto.png": pd.pareto_figure(s)}
    if s.get("tolerance"):
        figs["tolerance.png"] = pd.tolerance_figure(s["tolerance"], f"tolerance study of the best design — {s['scene']}")
    paths = []
    for name, fig in figs.items():
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        pd.close(fig)
        paths.append(out / name)
    s["figures"] = [p.name for p in paths]
    s["conclusions"] = design_conclusions(s)
    (out / "design.json").write_text(json.dumps(s, indent=2, allow_nan=False) + "\n")
    csv_path = write_design_csv(s, out / "design.csv")
    pages = write_page(design_page(s), out / "index.html", out / "design.md")
    return [out / "design.json", csv_path, *pages, *paths]


def _vals(d: dict, keys: list[str]) -> str:
    return ", ".join(f"{k.rsplit('_', 1)[0]} = {d['values'][k]:.4g} {k.rsplit('_', 1)[1]}" for k in keys)


def design_conclusions(s: dict) -> list[str]:
    """Sentences from the numbers of a design summary."""
    keys = [f"{v['key']}_{v['unit']}" for v in s["vary"]]
    designs = s["designs"]
    out = []
    n_inf = sum("infeasible" in d for d in designs)
    out.append(f"{len(designs)} designs evaluated ({n_inf} infeasible), each with its own eq.-3 calibration; "
               f"simulated RMSE over {'every covered grid pose and γ' if s.get('mc') == 'grid' else 'the Table 1 points'}.")
    b = s.get("best")
    if b:
        d = designs[b["design"]]
        rm = d.get("sim_rmse_mm")
        out.append(f"Best design ({b['criterion']}): {_vals(d, keys)} — simulated RMSE "
                   f"{num(rm, 3)} ± {num(d.get('sim_rmse_stderr_mm'), 2)} mm, median CRLB {num(d.get('crlb_median_mm'), 3)} mm, "
                   f"coverage {num(d['coverage'], 3)}, disc margin {num(d.get('disc_margin_um'), 3)} µm.")
        ratio = [x.get("sim_rmse_over_crlb") for x in designs if x.get("sim_rmse_over_crlb") and
                 (x.get("noise_free_error_mm") or 0) < 0.5 * (x.get("sim_rmse_mm") or 0)]
        if ratio:
            out.append(f"Simulated RMSE / CRLB over the {len(ratio)} designs whose noise-free error is below half their "
                       f"RMSE: median {np.median(ratio):.3g} (range {min(ratio):.3g}–{max(ratio):.3g}); 1 means the "
                       "estimator meets the bound.")
        clipped = [x for x in designs if (x.get("disc_margin_um") or 0) < 0]
        if clipped:
            out.append(f"{len(clipped)} designs have a negative disc margin: near their straddle limit the disc edge "
                       f"clips the spot, a bias no calibration removes where poses reach those angles; on this grid "
                       f"their noise-free error is {num(min(x.get('noise_free_error_mm') or np.inf for x in clipped), 3)}–"
                       f"{num(max(x.get('noise_free_error_mm') or 0 for x in clipped), 3)} mm.")
    room, ref, bm = s.get("room"), s.get("reference") or {}, s.get("best_multipath")
    if room and ref.get("mp_bias_mm") is not None:
        out.append(f"In the room {room['scene']} (light probes {room['probes']}, built once for all designs) the scene's "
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
        d = designs[bm["design"]]
        red = bm.get("bias_reduction")
        out.append(f"Least bias in the room ({bm['criterion']}): {_vals(d, keys)} — {num(bm['mp_bias_mm'], 4)} mm "
                   f"({'n/a' if red is None else f'{100 * red:.1f} %'} less than the scene's receiver), κ = "
                   f"{num(bm.get('mp_kappa'), 3)}, reflected/direct {num(bm.get('mp_ratio_median'), 3)}, "
                   f"room-aware {num(bm.get('mp_bias_roomaware_mm'), 3)} mm.")
    for name, label in (("coverage_vs_rmse", "coverage against simulated RMSE"), ("fov_vs_crlb", "FoV against CRLB")):
        front = s.get("pareto", {}).get(name, [])
        if front:
            out.append(f"Pareto-optimal for {label}: " + "; ".join(_vals(designs[i], keys) for i in front) + ".")
    tol = s.get("tolerance")
    if tol and tol["rows"]:
        rows = [r for r in tol["rows"] if "delta_mm" in r]
        if rows:
            worst = max(rows, key=lambda r: abs(r["delta_mm"]))
            cov = min(rows, key=lambda r: r["coverage"])
            out.append(f"Tolerances (as built, nominal calibration): the noise-free error goes from "
                       f"{num(tol['nominal']['noise_free_error_mm'], 3)} mm to {num(worst['noise_free_error_mm'], 3)} mm "
                       f"at {worst['label']} {worst['change']:+g} {worst['unit']}, the largest of the studied errors; "
                       f"coverage falls at most to {num(cov['coverage'], 3)} ({cov['label']} {cov['change']:+g} {cov['unit']}).")
            lim = (b or {}).get("sim_rmse_mm") or np.inf
            big = [r for r in rows if abs(r["delta_mm"]) > lim]
            if big:
                out.append(f"Tolerances whose error exceeds the best design's simulated RMSE ({num(lim, 3)} mm): "
                           + ", ".join(f"{r['label']} {r['change']:+g} {r['unit']}" for r in big)
                           + "; a unit built with them needs its own calibration.")
    return out


#: the multipath columns of the design table (with a room)
ROOM_COLUMNS = {"mp_ratio_median": "reflected/direct (median)", "mp_kappa": "κ", "mp_bias_mm": "bias in room [mm]",
                "mp_bias_xy_mm": "horizontal bias [mm]", "mp_bias_z_mm": "mean z error [mm]",
                "mp_bias_roomaware_mm": "bias, room-aware [mm]", "mp_crlb_roomaware_mm": "CRLB, room-aware [mm]",
                "mp_crlb_ratio": "CRLB room / direct"}


def design_page(s: dict) -> Page:
    keys = [f"{v['key']}_{v['unit']}" for v in s["vary"]]
    o = s["options"]
    settings = [("scene", s["scene"]), ("varied", "; ".join(f"{v['key']} ∈ [{', '.join(num(x) for x in v['values'])}] {v['unit']}"
                                                             for v in s["vary"])),
                ("noise model", s["noise_model"]), ("grid poses (coverage, CRLB)", s["poses"]),
                ("Monte Carlo poses", "every covered grid pose, all γ" if s.get("mc") == "grid" else f"{len(s['mc_poses'])} Table 1 points"),
                ("realizations per pose", o["realizations"]), ("γ [deg]", ", ".join(f"{g:g}" for g in o["gammas_deg"])),
                ("PnP", o["algorithm"]), ("image points", o["inverse"]), ("linearity tolerance", o["linearity"]),
                ("ideal ADC", o["ideal_adc"]), ("seed", o["seed"]), ("quick", o["quick"]),
                ("tolerances (±)", ", ".join(f"{k} {v:g}" for k, v in (o.get("tolerances") or {}).items())),
                ("run time [s]", s.get("time_s"))]
    room = s.get("room")
    if room:
        settings.insert(4, ("room (multipath)", f"{room['scene']}: light probes {room['probes']} (degree {room['degree']}, "
                                               f"step {room['probe_step_m']:g} m, heights "
                                               f"{', '.join(f'{z:g}' for z in room['heights_m'])} m), built once"))
    rows = []
    for d in s["designs"]:
        vals = [d["values"][k] for k in keys]
        if "infeasible" in d:
            rows.append([*vals, f"infeasible: {d['infeasible']}", *[None] * (10 + (len(ROOM_COLUMNS) if room else 0))])
            continue
        rows.append([*vals, "", d.get("fov_straddle_deg"), d.get("fov_any_deg"), d.get("linear_range_deg"),
                     d.get("sensitivity_per_rad"), d.get("area_mm2"), d.get("disc_margin_um"), d.get("coverage"),
                     d.get("crlb_median_mm"),
                     None if d.get("sim_rmse_mm") is None else f"{num(d['sim_rmse_mm'], 3)} ± {num(d.get('sim_rmse_stderr_mm'), 2)}",
                     d.get("noise_free_error_mm"), *([d.get(k) for k in ROOM_COLUMNS] if room else [])])
    table = Table([*(f"{k.rsplit('_', 1)[0]} [{k.rsplit('_', 1)[1]}]" for k in keys), "note", "FoV straddle [deg]",
                   "FoV any [deg]", "linear range [deg]", "dp/dθ [1/rad]", "area [mm²]", "disc margin [µm]", "coverage",
                   "CRLB median [mm]", "sim. RMSE ± s.e. [mm]", "noise-free error [mm]",
                   *(ROOM_COLUMNS.values() if room else [])], rows,
                  "Every design (also in design.csv)", digits=4)
    fig = lambda n, c: [Figure(n, c)] if n in s.get("figures", []) else []
    sections = [Section("Charts", figures=fig("design_charts.png", "One panel per metric over the design grid: dots at the "
                                               "computed designs, the scene's design starred, the best ringed (the least "
                                               "bias in the room squared), the constraint "
                                               "boundaries (full coverage, disc clipping) on every panel.")),
                Section("Trade-offs", figures=fig("pareto.png", "Coverage against the simulated RMSE (± standard error) and "
                                                   "FoV against the CRLB; the Pareto-optimal designs joined."))]
    tol = s.get("tolerance")
    if tol:
        trows = [[r["label"], r["change"], r["unit"], r.get("coverage"), r.get("noise_free_error_mm"), r.get("delta_mm"),
                  r.get("error", "")] for r in tol["rows"]]
        sections.append(Section("Tolerance study of the best design", paragraphs=[
            f"Each error alone, on the receiver as built, read with the nominal design's calibration; nominal: coverage "
            f"{num(tol['nominal']['coverage'], 3)}, noise-free error {num(tol['nominal']['noise_free_error_mm'], 3)} mm."],
            tables=[Table(["parameter", "change", "unit", "coverage", "noise-free error [mm]", "Δ vs nominal [mm]", "note"],
                          trows, digits=3)], figures=fig("tolerance.png", "Noise-free error and coverage, each tolerance alone.")))
    sections.append(Section("Designs", tables=[table]))
    links = [("design.csv", "design.csv"), ("design.json", "design.json"), ("design.md", "design.md")] + \
            [(f, f) for f in s.get("figures", [])]
    return Page(title=f"Aperture design — {s['scene']}", subtitle="Optics and positioning accuracy over a grid of designs.",
                settings=settings, conclusions=s.get("conclusions") or design_conclusions(s), sections=sections,
                links=links)


def design_markdown(s: dict) -> str:
    """The design summary as Markdown (the page's Markdown twin)."""
    return render_page(design_page(s), "md")


def write_apertures(comparison: ApertureComparison, out_dir, scene_name: str) -> list[Path]:
    """apertures.json, apertures.md and (when available) apertures.png into ``out_dir``."""
    res = comparison.summary
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if res.get("available"):
        fig = pd.aperture_curves(comparison.curves, scene_name)
        paths.append(out / "apertures.png")
        fig.savefig(paths[-1], dpi=120)
        pd.close(fig)
    (out / "apertures.json").write_text(json.dumps(res, indent=2, allow_nan=False) + "\n")
    sections = []
    if not res.get("available"):
        sections.append(Section("Mesh apertures", paragraphs=[f"Unavailable: {res.get('reason')}"]))
    else:
        rows = [[k, f"{v['sensitivity_per_rad']:.4f} ± {v['sensitivity_stderr']:.4f}", v["fov_straddle_deg"],
                 v["fov_any_deg"], v["sweep_step_deg"], v["linear_range_deg"], v["area_mm2"], v["coverage"],
                 v["calibration"]["focal_scale"], v.get("crlb_median_mm"), v.get("sim_rmse_mm")]
                for k, v in res["apertures"].items()]
        sections.append(Section("Mesh apertures vs the square hole (ray tracer)", paragraphs=[
            f"Direct light, point source, {res['samples']} samples per (pose, LED), seed {res['seed']}. Parametric round "
            "and chamfered holes (aperture.shape = round | chamfer) have an exact analytic model and can be swept with "
            "design --vary aperture.diameter=…"],
            tables=[Table(["aperture", "dp/dθ [1/rad]", "FoV straddle [deg]", "FoV any [deg]", "sweep step [deg]",
                           "linear [deg]", "area [mm²]", "coverage", "λ fitted", "CRLB median [mm]", "sim. RMSE [mm]"],
                          rows, digits=4)],
            figures=[Figure("apertures.png", "Ray-traced p_x (± s.e.) and power against incidence.")] if paths else []))
    page = Page(title=f"Mesh apertures — {scene_name}", sections=sections)
    (out / "apertures.md").write_text(render_page(page, "md"))
    return [out / "apertures.json", out / "apertures.md", *paths]
