"""Validation report: summary.json, summary.md and the figures of :mod:`qadasim.plots.validate`."""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis.validate import ValidationResult
from ..plots import validate as pv

__all__ = ["write_validation", "summary_markdown"]


def write_validation(result: ValidationResult, out_dir) -> list[Path]:
    """Write summary.json, summary.md and the figures into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s, d = result.summary, result.data
    paths = []
    figs = {"incidence.png": pv.incidence_figure(d, s),
            "image_error_maps.png": pv.image_error_maps(d, s),
            "pose_error_maps.png": pv.pose_error_maps(d, s),
            "effects.png": pv.effects_figure(s)}
    if "multipath" in d:
        figs["multipath.png"] = pv.multipath_figure(d, s)
    for name, fig in figs.items():
        if fig is None:
            continue
        p = out / name
        fig.savefig(p, dpi=120)
        pv.close(fig)
        paths.append(p)
    s = dict(s)
    s["figures"] = [p.name for p in paths]
    (out / "summary.json").write_text(json.dumps(s, indent=2, allow_nan=False) + "\n")
    (out / "summary.md").write_text(summary_markdown(s))
    return [out / "summary.json", out / "summary.md", *paths]


def _f(v, fmt=".4g", none="–"):
    return none if v is None else format(v, fmt)


def summary_markdown(s: dict) -> str:
    """The summary as Markdown (tables of laws, methods, effects, multipath)."""
    L = [f"# Validation of the QADA approximation — scene `{s['scene']}`", ""]
    o = s["options"]
    e = o["engine"]
    L += [(f"Options: quick={o['quick']}, γ = {o['gammas_deg']} deg, PnP `{o['algorithm']}`, ray tracer "
          f"samples={e['samples']}, paths={e['paths']}, bounces={e['bounces'] if e['bounces'] is not None else 'auto'}, "
          f"seed={e['seed']}. Run time {s.get('time_s', 0):.1f} s."), ""]
    lw = s["laws"]
    g = lw["geometry"]
    L += ["## Exact laws (analytic model, measured numerically vs closed form)", "",
          (f"Receiver: l = {g['side_mm']:g} mm, h = {g['height_mm']:g} mm, g = {g['gap_um']:g} µm, "
          f"r = {g['radius_mm']:g} mm (thin plate, no window)."), "",
          "| law | measured | closed form | rel. error |", "|---|---|---|---|"]
    names = {"slope_abs": "slope |dp_x/d tanθ| = 2h/(l−g)", "tan_saturation": "saturation tanθ = (l−g)/(2h)",
             "tan_disc_edge": "disc edge onset tanθ = (√(r²−l²/4) − l/2)/h",
             "tan_last_light": "last light (FoV) tanθ = (√(r²−g²/4) + l/2)/h",
             "image_scale_eq3": "eq. 3 image magnification l/(l−g)"}
    for k, lab in names.items():
        e = lw[k]
        L.append(f"| {lab} | {e['measured']:.12g} | {e['closed_form']:.12g} | {e['rel_error']:.2e} |")
    tp = lw["thick_plate"]
    L += ["", (f"Gap law p = 2·spot/(l − g) over 2000 random 2-D spot positions: max residual "
          f"{lw['gap_law_max_residual']:.2e}. Fit intercept {lw['slope_intercept']:.2e}. "
          f"Saturation at |x_r| = {lw['saturation_image_mm']['measured']:.6f} mm "
          f"((l − g)/2 = {lw['saturation_image_mm']['closed_form']:.6f} mm; gap-free: l/2, tanθ = "
          f"{lw['ideal_tan_saturation']['measured']:.10g} vs {lw['ideal_tan_saturation']['closed_form']:.10g})."),
          (f"Thick plate: max |p − (−2h t/(l − g − T|t|))| = {tp['max_residual']:.2e}; straddling ends at tanθ = "
          f"{tp['tan_saturation']:.10g} (closed form (l − g)/(2h + T) = {tp['tan_saturation_closed_form']:.10g})."),
          (f"Disc margin inside the linear range: r − √2·(l − g/2) = {lw['disc_margin_in_linear_range_um']:.1f} µm "
          f"({'the disc never clips a straddling spot' if lw['disc_margin_in_linear_range_um'] > 0 else 'the disc clips straddling spots'})."),
          ""]
    rt = s["raytrace"]
    sw = rt.get("sweeps", {})
    L += ["## Ray-traced incidence sweeps (direct light, one LED above, receiver tilted)", ""]
    if sw.get("available"):
        L += [(f"LED {sw['led_height_m']:g} m above the aperture; z-scores are (ray traced − model)/σ_p with the "
              "tracer's stated σ_p (≈ 1 when they agree)."), "",
              ("| receiver (rays) | max |Δp| vs analytic | max σ_p | RMS z vs analytic | RMS z vs point-source law | "
              "slope (± s.e.) vs law |"), "|---|---|---|---|---|---|"]
        for k, v in sw["variants"].items():
            sl = v.get("slope")
            sls = (f"{sl['measured']:.6f} ± {sl['stderr']:.6f} vs {sl['law']} = {sl['closed_form']:.6f} "
                   f"(z = {sl['z']:+.2f})" if sl else "")
            L.append(f"| {k} ({v['source']}) | {_f(v['max_abs_diff'], '.2e')} | {_f(v['max_sigma_p'], '.2e')} | "
                     f"{_f(v['z_rms'], '.2f')} | {_f(v.get('z_rms_vs_point_law'), '.2f')} | {sls} |")
    else:
        L.append(f"Unavailable: {sw.get('reason')}")
    L += ["", "## Image points and poses on the grid", "",
          ("| method | poses | image error median / max [µm] | |Δx| / |Δy| / |Δz| RMS [mm] | "
          "|Δα| / |Δβ| / |Δγ| RMS [deg] | failed |"), "|---|---|---|---|---|---|"]
    for k, m in s["methods"].items():
        pe = m["pose_error"]
        rms = lambda c, pe=pe: _f(pe[c]["rms"] if pe.get(c) else None, ".3g")
        L.append(f"| ({k}) {m['label']} | {m['poses']} | {_f(m['image_error_um']['median'], '.3g')} / "
                 f"{_f(m['image_error_um']['max'], '.3g')} | {rms('x_mm')} / {rms('y_mm')} / {rms('z_mm')} | "
                 f"{rms('alpha_deg')} / {rms('beta_deg')} / {rms('gamma_deg')} | {pe['n_failed']} |")
    for k in ("d", "e"):
        if k not in s["methods"]:
            L.append(f"\n({k}) unavailable: {rt.get('grid', {}).get('reason') or rt.get('multipath', {}).get('reason')}")
    e = s["effects"]
    L += ["", "## One factor at a time (analytic, vs the ideal receiver)", "",
          (f"{e['linear_poses']} of {e['poses']} grid poses have every LED straddling in the ideal receiver; "
          f"statistics over those. Reference calibration (fitted to the ideal): λ = "
          f"{e['reference_calibration']['focal_scale']:.9g}, δ = {e['reference_calibration']['skew_rad']:.3g}."), "",
          ("| effect | Δz at centre [mm] | mean Δz [mm] | RMS Δx, Δy, Δz [mm] | RMS Δα, Δβ, Δγ [deg] | "
          "sat. LEDs | max |Δp| | RMS |Δpos| after own calibration [mm] |"), "|---|---|---|---|---|---|---|---|"]
    for name, v in e["variants"].items():
        sh = v["shift"]
        r = lambda c, sh=sh: _f(sh[c]["rms"] if sh.get(c) else None, ".3g")
        cal_pos = v.get("shift_calibrated", {}).get("position_mm")
        L.append(f"| {name}: {v['description']} | {_f(v['centre']['z_mm'], '.4g')} | "
                 f"{_f(sh['z_mm']['mean'] if sh.get('z_mm') else None, '.4g')} | {r('x_mm')}, {r('y_mm')}, {r('z_mm')} | "
                 f"{r('alpha_deg')}, {r('beta_deg')}, {r('gamma_deg')} | {v['saturated_leds_on_linear_poses']} | "
                 f"{_f(v['max_ratio_change'], '.2e')} | {_f(cal_pos['rms'] if cal_pos else None, '.3g')} |")
    L += ["", "## Multipath by bounce order (ray tracer, room)", ""]
    mp = rt.get("multipath", {})
    if mp.get("orders"):
        L += [("| order ≤ | power / direct | p scale κ pooled (± s.e.) / per-pose median | mean |Δp| | "
              "mean Δz vs direct [mm] (± s.e.) | median / centre Δz [mm] | RMS Δx, Δy [mm] |"),
              "|---|---|---|---|---|---|---|"]
        for r in mp["orders"]:
            sh = r["shift_vs_direct"]
            L.append(f"| {r['order']} | {_f(r['power_ratio_to_direct'], '.4g')} | {_f(r['p_scale'], '.5f')} ± "
                     f"{_f(r['p_scale_stderr'], '.1e')} / {_f(r['p_scale_pose_median'], '.4f')} | "
                     f"{_f(r['dp_mean_abs'], '.4g')} | "
                     f"{_f(r['dz_mean_mm'], '.5g')} ± {_f(r['dz_mean_stderr_mm'], '.2g')} | "
                     f"{_f(r['dz_median_mm'], '.5g')} / {_f(r['dz_centre_mm'], '.5g')} | "
                     f"{_f(sh['x_mm']['rms'] if sh.get('x_mm') else None, '.3g')}, "
                     f"{_f(sh['y_mm']['rms'] if sh.get('y_mm') else None, '.3g')} |")
        allo = mp.get("all_orders")
        if allo:
            tr = allo.get("truncation") or {}
            L.append(f"\nAll orders (the engine's converged tail, {tr.get('method', '')}; truncation bound "
                     f"{max(tr.get('error_fraction') or [0]):.1e} of the reflected power): power / direct "
                     f"{_f(allo['power_ratio_to_direct'], '.4g')}, p scale κ = {_f(allo['p_scale'], '.5f')} ± "
                     f"{_f(allo['p_scale_stderr'], '.1e')}, mean Δz = {_f(allo['dz_mean_mm'], '.5g')} ± "
                     f"{_f(allo['dz_mean_stderr_mm'], '.2g')} mm, centre Δz = {_f(allo['dz_centre_mm'], '.5g')} mm.")
        tail = mp.get("geometric_tail_estimate")
        if tail:
            L.append(f"\nHigher orders (geometric extrapolation, not traced): each order ≈ {tail['ratio_per_order']:.3f}× "
                     f"the previous; ≈ {tail['missing_power_ratio']:.3f}× the direct power is still missing.")
        pt = rt.get("pattern", {})
        if pt.get("available"):
            last = mp["orders"][-1]
            L.append(f"\nLED pattern: with a {pt['half_angle_deg']:g}° half angle the multipath power is "
                     f"{pt['power_ratio_to_direct']:.4g}× direct (Lambertian scene: {last['power_ratio_to_direct']:.4g}×), "
                     f"p scale κ = {pt['p_scale']:.5f} (vs {last['p_scale']:.5f}), mean Δz = {pt['dz_mean_mm']:.5g} ± "
                     f"{pt['dz_mean_stderr_mm']:.2g} mm (vs {last['dz_mean_mm']:.5g} mm).")
        elif pt:
            L.append(f"\nLED pattern (room): unavailable: {pt.get('reason')}")
    else:
        L.append(f"Unavailable: {mp.get('reason')}")
    gr = rt.get("grid", {})
    if gr.get("available"):
        dv = gr["direct_vs_analytic"]
        L += ["", "## Ray tracer vs analytic model on the grid (direct light)", "",
              (f"Point source (physics): RMS z-score {_f(dv['z_rms'], '.3f')}, max |Δp| {_f(dv['max_abs_dp'], '.2e')}, "
              f"median σ_p {_f(dv['median_sigma_p'], '.2e')}; {gr['rays']} rays in {gr['time_s']:.1f} s.")]
        pv = gr.get("parallel_vs_analytic", {})
        if pv.get("available") is False:
            L.append(f"Parallel rays: unavailable: {pv.get('reason')}")
        elif pv:
            ps = gr["point_source_effect"]
            L += [(f"Parallel rays (the analytic model's assumption): RMS z-score {_f(pv['z_rms'], '.3f')}, max |Δp| "
                  f"{_f(pv['max_abs_dp'], '.2e')}."),
                  (f"LED at finite distance (point − parallel): p scale {_f(ps['p_scale'], '.6f')} (first order "
                  f"(l − g)/((1 + h/D⊥)l − g): {_f(ps['p_scale_first_order'], '.6f')}), mean Δz "
                  f"{_f(ps['dz_mean_mm'], '.4g')} ± {_f(ps['dz_mean_stderr_mm'], '.2g')} mm.")]
    L += ["", "Figures: " + ", ".join(f"`{f}`" for f in s.get("figures", [])), ""]
    return "\n".join(L)
