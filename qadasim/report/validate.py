"""Validation report: ``index.html`` and ``summary.md`` (one page, :mod:`qadasim.report.pages`),
``summary.json``, and the figures of :mod:`qadasim.plots.validate` (the error budget first).

The conclusions are computed from the typed result (:class:`~qadasim.analysis.validate.ValidationResult`):
a ray-traced comparison whose RMS z-score exceeds :data:`Z_LIMIT` is reported as a disagreement,
never passed over.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis.common import Unavailable, rms_of
from ..analysis.validate import CalibratedOrders, Laws, OrderStage, ValidationResult
from ..plots import validate as pv
from .pages import Figure, Page, Section, Table, render_page, write_page

__all__ = ["write_validation", "summary_markdown", "validation_page", "conclusions", "Z_LIMIT"]

#: an RMS z-score above this says two estimates disagree beyond their stated standard errors
Z_LIMIT = 3.0

_FIGS = (("error_budget.png", "Error budget: RMS |Δposition| per effect alone, before and after an eq.-3 calibration "
          "of that receiver, in free space (analytic) and in the room (ray tracer)."),
         ("incidence.png", "The QADA response against incidence: analytic curves, ray-traced points (± s.e.), the "
          "straddle limit, disc edge and last light marked."),
         ("image_error_maps.png", "Largest image-point error over the LEDs [µm] per method (linear scale)."),
         ("pose_error_maps.png", "Position error |Δt| [mm] and Δz [mm] per method (Δz on a scale centred on 0)."),
         ("effects.png", "RMS pose shift of each one-factor variant."),
         ("multipath.png", "Multipath: p scale κ and mean Δz against the bounce order (± s.e.), the Δz map."),
         ("electronics.png", "Electronics error budget: median position error per effect of the receiver as built "
          "(± s.e.), the remedies hatched."))


def write_validation(result: ValidationResult, out_dir) -> list[Path]:
    """Write index.html, summary.md, summary.json and the figures into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = result
    paths = []
    figs = {"error_budget.png": pv.error_budget(r),
            "incidence.png": pv.incidence_figure(r),
            "image_error_maps.png": pv.image_error_maps(r),
            "pose_error_maps.png": pv.pose_error_maps(r),
            "effects.png": pv.effects_figure(r)}
    if not isinstance(r.raytrace.multipath, Unavailable):
        figs["multipath.png"] = pv.multipath_figure(r)
    figs["electronics.png"] = pv.electronics_figure(r)
    for name, fig in figs.items():
        if fig is None:
            continue
        p = out / name
        fig.savefig(p, dpi=110)
        pv.close(fig)
        paths.append(p)
    figures = [p.name for p in paths]
    concl = conclusions(r)
    s = r.to_json() | {"figures": figures, "conclusions": concl}
    (out / "summary.json").write_text(json.dumps(s, indent=2, allow_nan=False) + "\n")
    pages = write_page(validation_page(r, figures, concl), out / "index.html", out / "summary.md")
    return [out / "summary.json", *pages, *paths]


def _f(v, fmt=".4g", none="–"):
    return none if v is None else format(v, fmt)


def conclusions(r: ValidationResult) -> list[str]:
    """Sentences from the numbers of a validation result."""
    out = []
    lw = r.laws
    worst = max(Laws.CHECKS, key=lambda k: getattr(lw, k).rel_error)
    out.append(f"The analytic model obeys its exact laws: the largest relative deviation of a measured law from its "
               f"closed form is {getattr(lw, worst).rel_error:.1e} ({worst}); the gap law holds to "
               f"{lw.gap_law_max_residual:.1e} over 2000 random spot positions.")
    m = lw.disc_margin_in_linear_range_um
    out.append(f"Disc margin inside the linear range: {m:.1f} µm — "
               + ("the disc never clips a straddling spot." if m > 0 else "the disc clips straddling spots."))
    sw = r.raytrace.sweeps
    if not isinstance(sw, Unavailable):
        bad, good = [], []
        for k, v in sw.variants.items():
            z, ref = v.z_reference
            (bad if z is not None and z > Z_LIMIT else good).append(f"{k} (RMS z {z:.2f} vs {ref})")
        if bad:
            out.append(f"DISAGREEMENT beyond the stated errors (RMS z-score > {Z_LIMIT:g}): {'; '.join(bad)}. "
                       "Against the analytic model with parallel rays (its own assumption) the two models should agree "
                       "to the tracer's standard error, so either they model that part differently (e.g. the window's "
                       "refraction and Fresnel transmission) or the stated standard error is too small. Not a pass; "
                       "not investigated further here.")
        if good:
            out.append(f"Ray tracer and model agree within their errors (RMS z ≤ {Z_LIMIT:g}): {'; '.join(good)}.")
    meth = r.methods
    if "b" in meth and "c" in meth:
        b, c = meth["b"], meth["c"]
        out.append(f"Eq. 3 with the nominal calibration leaves a median image-point error of "
                   f"{_f(b.image_error_um.median, '.3g')} µm and an RMS Δz of {_f(rms_of(b.pose_error, 'z_mm'), '.3g')} mm; "
                   f"the exact inverse brings them to {_f(c.image_error_um.median, '.1e')} µm and "
                   f"{_f(rms_of(c.pose_error, 'z_mm'), '.1e')} mm.")
    ranked = sorted(((n, rms_of(v.shift, "position_mm") or 0.0, rms_of(v.shift_calibrated, "position_mm"))
                     for n, v in r.effects.variants.items() if n != "ideal"), key=lambda t: -t[1])
    if ranked:
        n0, b0, a0 = ranked[0]
        out.append(f"Largest single effect in free space: {n0} ({b0:.3g} mm RMS |Δposition|"
                   + (f", {a0:.3g} mm after its own eq.-3 calibration)." if a0 is not None else ")."))
        absorbed = [n for n, b, a in ranked if a is not None and b > 0.1 and a < 0.3 * b]
        kept = [n for n, b, a in ranked if a is not None and b > 0.1 and a >= 0.3 * b]
        if absorbed:
            out.append(f"Calibration absorbs most of: {', '.join(absorbed)}; it cannot absorb: "
                       f"{', '.join(kept) if kept else 'none'}.")
    gr = r.raytrace.grid
    if not isinstance(gr, Unavailable):
        dv = gr.direct_vs_analytic
        shade = (f" (over the LEDs in view: furniture shadows {dv.shadowed_pairs} (pose, LED) pairs, which the "
                 "analytic model does not know)") if dv.shadowed_pairs else ""
        out.append(f"Direct light on the grid: ray tracer vs analytic model RMS z-score {_f(dv.z_rms, '.2f')}{shade}"
                   + (" (agreement)." if (dv.z_rms or 0) <= Z_LIMIT else
                      " — a disagreement beyond the tracer's stated error (point source vs parallel rays)."))
        ps = gr.point_source_effect
        if ps:
            out.append(f"The LEDs' finite distance moves the receiver by a mean Δz of {_f(ps.dz_mean_mm, '.3g')} ± "
                       f"{_f(ps.dz_mean_stderr_mm, '.2g')} mm (p scale {_f(ps.p_scale, '.5f')}).")
    mp = r.raytrace.multipath
    if not isinstance(mp, Unavailable) and mp.orders:
        last = mp.last
        what = "all orders" if mp.all_orders else f"{last.order} bounces"
        cal = mp.calibrated.get("all_orders")
        gain = None if last.power_ratio_to_direct is None else last.power_ratio_to_direct - 1
        txt = (f"Multipath ({what}) adds {_f(gain, '.3g')}× the direct power (over the LEDs in direct view), "
               f"shrinks p by κ = {_f(last.p_scale, '.4f')} and moves the receiver by a mean Δz of "
               f"{_f(last.dz_mean_mm, '.4g')} ± {_f(last.dz_mean_stderr_mm, '.2g')} mm")
        after = rms_of(cal.error_vs_truth, "position_mm") if isinstance(cal, CalibratedOrders) else None
        if after is not None:
            txt += f"; after an eq.-3 calibration fitted to these ratios {after:.4g} mm RMS |Δposition| remains"
        out.append(txt + ".")
        tail = mp.geometric_tail_estimate
        if tail:
            out.append(f"Beyond the traced orders about {tail.missing_power_ratio:.3g}× the direct power is still "
                       "missing (geometric extrapolation, not traced).")
    return out


def _unavailable(part) -> list[str]:
    """The paragraph of a section whose part is unavailable."""
    return [f"Unavailable: {part.reason}"]


def validation_page(r: ValidationResult, figures: list[str], conclusions_: list[str] | None = None) -> Page:
    """The validation result as a :class:`~qadasim.report.pages.Page` (``figures``: the PNG names written)."""
    o, e = r.options, r.options.engine
    lw, g = r.laws, r.laws.geometry
    settings = [("scene", r.scene), ("quick", o.quick), ("γ of the pose grid [deg]", ", ".join(f"{v:g}" for v in o.gammas_deg)),
                ("PnP algorithm", o.algorithm), ("ray tracer", "on" if o.raytrace else "off"),
                ("ray tracer: samples / paths / bounces", f"{e.samples} / {e.paths} / "
                 f"{e.bounces if e.bounces is not None else 'auto'}"), ("seed", e.seed),
                ("law receiver", f"l = {g.side_mm:g} mm, h = {g.height_mm:g} mm, g = {g.gap_um:g} µm, "
                 f"r = {g.radius_mm:g} mm (thin plate, no window)"),
                ("run time [s]", r.time_s), ("z-score limit", Z_LIMIT)]
    names = {"slope_abs": "slope |dp_x/d tanθ| = 2h/(l−g)", "tan_saturation": "saturation tanθ = (l−g)/(2h)",
             "tan_disc_edge": "disc edge onset tanθ = (√(r²−l²/4) − l/2)/h",
             "tan_last_light": "last light (FoV) tanθ = (√(r²−g²/4) + l/2)/h",
             "image_scale_eq3": "eq. 3 image magnification l/(l−g)"}
    laws = Table(["law", "measured", "closed form", "rel. error"],
                 [[lab, getattr(lw, k).measured, getattr(lw, k).closed_form, getattr(lw, k).rel_error]
                  for k, lab in names.items()],
                 "Exact laws (analytic model, measured numerically vs closed form)", digits=12)
    tp = lw.thick_plate
    law_text = [f"Gap law p = 2·spot/(l − g): max residual {lw.gap_law_max_residual:.2e}. Thick plate: max |p − "
                f"(−2h t/(l − g − T|t|))| = {tp.max_residual:.2e}; straddling ends at tanθ = {tp.tan_saturation:.10g} "
                f"(closed form {tp.tan_saturation_closed_form:.10g})."]
    fig = lambda n, c: [Figure(n, c)] if n in figures else []          # noqa: E731
    sections = [Section("Budget", figures=fig("error_budget.png", _FIGS[0][1]),
                        tables=[Table(["effect", "setting", "source", "RMS |Δpos| before [mm]", "after own calibration [mm]",
                                       "s.e. of mean Δz [mm]"],
                                      [[b.effect, b.setting, b.source, b.before_mm, b.after_mm, b.stderr_mm]
                                       for b in r.error_budget()], "Error budget", digits=3)]),
                Section("Exact laws", paragraphs=law_text, tables=[laws])]
    rt = r.raytrace
    sw = rt.sweeps
    if not isinstance(sw, Unavailable):
        rows = []
        for k, v in sw.variants.items():
            sl = v.slope
            z, _ = v.z_reference
            rows.append([f"{k} ({v.source})", v.max_abs_diff, v.max_sigma_p, v.z_rms, v.z_rms_vs_point_law,
                         (f"{sl.measured:.6f} ± {sl.stderr:.6f} vs {sl.law} = {sl.closed_form:.6f} "
                          f"(z = {sl.z:+.2f})") if sl and sl.measured is not None else
                         (f"fewer than 3 straddling points ({sl.points})" if sl else ""),
                         "DISAGREES" if z is not None and z > Z_LIMIT else "agrees"])
        sweeps = [Table(["receiver (rays)", "max |Δp| vs analytic", "max σ_p", "RMS z vs analytic",
                         "RMS z vs point-source law", "slope (± s.e.) vs law", f"verdict (z ≤ {Z_LIMIT:g})"], rows,
                        f"LED {sw.led_height_m:g} m above the aperture; z = (ray traced − model)/σ_p", digits=3)]
        sections.append(Section("Ray-traced incidence sweeps (direct light)", tables=sweeps))
    else:
        sections.append(Section("Ray-traced incidence sweeps (direct light)", paragraphs=_unavailable(sw)))
    mrows = []
    for k, m in r.methods.items():
        pe = m.pose_error
        mrows.append([f"({k}) {m.label}", m.poses, m.image_error_um.median, m.image_error_um.max,
                      rms_of(pe, "x_mm"), rms_of(pe, "y_mm"), rms_of(pe, "z_mm"), rms_of(pe, "alpha_deg"), rms_of(pe, "beta_deg"),
                      rms_of(pe, "gamma_deg"), pe.n_failed])
    why = next((p.reason for p in (rt.grid, rt.multipath) if isinstance(p, Unavailable)), None)
    grid_par = [f"({k}) unavailable: {why}" for k in ("d", "e") if k not in r.methods]
    sections.append(Section("Image points and poses on the grid", paragraphs=grid_par, tables=[Table(
        ["method", "poses", "image error median [µm]", "max [µm]", "RMS Δx [mm]", "RMS Δy [mm]", "RMS Δz [mm]",
         "RMS Δα [deg]", "RMS Δβ [deg]", "RMS Δγ [deg]", "failed"], mrows, digits=3)],
        figures=[Figure(n, c) for n, c in _FIGS[2:4] if n in figures]))
    ef = r.effects
    erows = []
    for name, v in ef.variants.items():
        sh = v.shift
        erows.append([f"{name}: {v.description}", v.centre.z_mm, None if sh.z_mm is None else sh.z_mm.mean,
                      rms_of(sh, "x_mm"), rms_of(sh, "y_mm"), rms_of(sh, "z_mm"), rms_of(sh, "alpha_deg"), rms_of(sh, "beta_deg"),
                      v.saturated_leds_on_linear_poses, v.max_ratio_change, rms_of(v.shift_calibrated, "position_mm")])
    sections.append(Section("One factor at a time (analytic, vs the ideal receiver)", paragraphs=[
        f"{ef.linear_poses} of {ef.poses} grid poses have every LED straddling in the ideal receiver; statistics "
        f"over those. Reference calibration (fitted to the ideal): λ = {ef.reference_calibration.focal_scale:.9g}, "
        f"δ = {ef.reference_calibration.skew_rad:.3g}."], tables=[Table(
            ["effect", "Δz at centre [mm]", "mean Δz [mm]", "RMS Δx [mm]", "RMS Δy [mm]", "RMS Δz [mm]", "RMS Δα [deg]",
             "RMS Δβ [deg]", "saturated LEDs", "max |Δp|", "RMS |Δpos| after own calibration [mm]"], erows, digits=4)],
        figures=fig("effects.png", _FIGS[4][1])))
    mp = rt.multipath
    if not isinstance(mp, Unavailable) and mp.orders:
        def row(o: OrderStage, label):
            return [label, o.power_ratio_to_direct, o.p_scale, o.p_scale_stderr, o.p_scale_pose_median, o.dp_mean_abs,
                    o.dz_mean_mm, o.dz_mean_stderr_mm, o.dz_median_mm, o.dz_centre_mm,
                    rms_of(o.shift_vs_direct, "x_mm"), rms_of(o.shift_vs_direct, "y_mm")]
        rows = [row(o, o.order) for o in mp.orders]
        par = []
        allo = mp.all_orders
        if allo:
            tr = allo.truncation
            rows.append(row(allo, "all"))
            e = tr.error_fraction if tr else 0.0          # per LED (cache), one number (roulette), None: unbounded
            e = "unbounded" if e is None else f"{max(e) if isinstance(e, list) else e:.1e}"
            conv = "converged" if tr is None or tr.converged else "NOT converged"
            par.append(f"Row 'all': every order, with the engine's {conv} tail ({tr.method if tr else ''}; truncation "
                       f"bound {e} of the reflected power).")
        tail = mp.geometric_tail_estimate
        if tail:
            par.append(f"Higher orders (geometric extrapolation, not traced): each order ≈ {tail.ratio_per_order:.3f}× "
                       f"the previous; ≈ {tail.missing_power_ratio:.3f}× the direct power is still missing.")
        pt = rt.pattern
        if pt is not None and not isinstance(pt, Unavailable):
            par.append(f"LED pattern: with a {pt.half_angle_deg:g}° half angle the multipath power is "
                       f"{_f(pt.power_ratio_to_direct, '.4g')}× direct, κ = {_f(pt.p_scale, '.5f')}, mean Δz = "
                       f"{_f(pt.dz_mean_mm, '.5g')} ± {_f(pt.dz_mean_stderr_mm, '.2g')} mm.")
        sections.append(Section("Multipath by bounce order (ray tracer, room)", paragraphs=par, tables=[Table(
            ["order ≤", "power / direct", "κ pooled", "± s.e.", "κ per-pose median", "mean |Δp|", "mean Δz [mm]",
             "± s.e. [mm]", "median Δz [mm]", "Δz at centre [mm]", "RMS Δx [mm]", "RMS Δy [mm]"], rows, digits=5)],
            figures=fig("multipath.png", _FIGS[5][1])))
    elif isinstance(mp, Unavailable):
        sections.append(Section("Multipath by bounce order", paragraphs=_unavailable(mp)))
    sections.append(Section("Incidence", figures=fig("incidence.png", _FIGS[1][1])))
    el = r.electronics
    if isinstance(el, Unavailable):
        sections.append(Section("Electronics error budget", paragraphs=_unavailable(el)))
    else:
        noise = f"{el.snr_db:g} dB SNR" if el.snr_db is not None else f"physical noise, {el.ambient_w_m2:g} W/m² ambient"
        sections.append(Section("Electronics error budget", paragraphs=[
            f"Each effect of the receiver as built alone (signal.hardware), the prototype profile combined, and "
            f"the remedies (↳): the same {el.n_poses} random floor poses × {el.realizations} realizations, {noise}, "
            "IPPE, line of sight; the median's standard error from 200 bootstrap resamples."],
            figures=fig("electronics.png", _FIGS[6][1]),
            tables=[Table(["effect", "median [cm]", "± s.e. [cm]", "90th pct [cm]", "× ideal", "fits ok"],
                          [[("↳ " if w.remedy else "") + w.effect, None if w.median_m is None else 100 * w.median_m,
                            None if w.median_stderr_m is None else 100 * w.median_stderr_m,
                            None if w.p90_m is None else 100 * w.p90_m,
                            None if w.median_m is None or not el.rows[0].median_m else w.median_m / el.rows[0].median_m,
                            w.ok] for w in el.rows], "Electronics error budget", digits=3)]))
    links = [("summary.json", "summary.json"), ("summary.md", "summary.md")] + [(f, f) for f in figures]
    return Page(title=f"Validation of the QADA approximation — {r.scene}",
                subtitle="The pinhole/eq. 3 approximation against exact laws, the analytic model and the ray tracer.",
                settings=settings, conclusions=conclusions_ or conclusions(r), sections=sections, links=links)


def summary_markdown(r: ValidationResult, figures: list[str] | None = None) -> str:
    """The summary as Markdown (the page's Markdown twin)."""
    return render_page(validation_page(r, figures or []), "md")
