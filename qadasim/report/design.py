"""Design report: design.json, design.md and the charts of :mod:`qadasim.plots.design`; the mesh
aperture comparison (apertures.json, apertures.md, apertures.png)."""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis.design import ApertureComparison, DesignResult
from ..plots import design as pd

__all__ = ["write_design", "design_markdown", "write_apertures"]


def write_design(res: DesignResult, out_dir) -> list[Path]:
    """design.json, design.md and design_charts.png into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig = pd.design_charts(res.axes, res.grids, res.summary)
    p_png = out / "design_charts.png"
    fig.savefig(p_png, dpi=120)
    pd.close(fig)
    (out / "design.json").write_text(json.dumps(res.summary, indent=2, allow_nan=False) + "\n")
    (out / "design.md").write_text(design_markdown(res.summary))
    return [out / "design.json", out / "design.md", p_png]


def design_markdown(s: dict) -> str:
    keys = [f"{v['key']}_{v['unit']}" for v in s["vary"]]
    L = [f"# Aperture design — scene `{s['scene']}`", "", f"Noise model: {s['noise_model']}.", "",
         (f"{s['poses']} grid poses for coverage and CRLB; Monte Carlo at {len(s['mc_poses'])} poses × "
         f"{s['options']['realizations']} realizations, PnP `{s['options']['algorithm']}`, image points by "
         f"`{s['options']['inverse']}`."), "",
         "| " + " | ".join(keys) + " | FoV straddle / any [deg] | linear [deg] | dp/dθ [1/rad] | area [mm²] | "
         "coverage | CRLB median / p90 [mm] | sim. RMSE / bias / CRLB [mm] |",
         "|" + "---|" * (len(keys) + 7)]
    f = lambda v, fmt=".3g": "–" if v is None else format(v, fmt)
    for d in s["designs"]:
        vals = " | ".join(f"{d['values'][k]:.4g}" for k in keys)
        if "infeasible" in d:
            L.append(f"| {vals} | infeasible: {d['infeasible']} |")
            continue
        L.append(f"| {vals} | {f(d['fov_straddle_deg'], '.2f')} / {f(d['fov_any_deg'], '.2f')} | "
                 f"{f(d['linear_range_deg'], '.2f')} | {f(d['sensitivity_per_rad'], '.4f')} | {f(d['area_mm2'], '.3f')} | "
                 f"{f(d['coverage'], '.3f')} | {f(d.get('crlb_median_mm'))} / {f(d.get('crlb_p90_mm'))} | "
                 f"{f(d.get('sim_rmse_mm'))} / {f(d.get('sim_bias_mm'))} / {f(d.get('sim_crlb_mm'))} |")
    if s.get("best"):
        b = s["best"]
        L += ["", (f"Best design ({b['criterion']}): {b['values']}, CRLB median {b['crlb_median_mm']:.3g} mm, "
              f"simulated RMSE {b['sim_rmse_mm'] if b['sim_rmse_mm'] is None else format(b['sim_rmse_mm'], '.3g')} mm.")]
    L += ["", "Chart: `design_charts.png`", ""]
    return "\n".join(L)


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
    f = lambda v, fmt=".3g": "–" if v is None else format(v, fmt)
    L = [f"# Mesh apertures vs the square hole (ray tracer) — scene `{scene_name}`", ""]
    if not res.get("available"):
        L.append(f"Unavailable: {res.get('reason')}")
    else:
        L += [f"Direct light, point source, {res['samples']} samples per (pose, LED), seed {res['seed']}.", "",
              ("| aperture | dp/dθ [1/rad] | FoV straddle / any [deg] | linear [deg] | area [mm²] | coverage | "
              "λ fitted | CRLB median [mm] | sim. RMSE [mm] |"), "|---|---|---|---|---|---|---|---|---|"]
        for k, v in res["apertures"].items():
            L.append(f"| {k} | {v['sensitivity_per_rad']:.4f} ± {v['sensitivity_stderr']:.4f} | "
                     f"{f(v['fov_straddle_deg'], '.1f')} / {f(v['fov_any_deg'], '.1f')} (step "
                     f"{f(v['sweep_step_deg'], '.1f')}) | {f(v['linear_range_deg'], '.1f')} | {v['area_mm2']:.3f} | "
                     f"{v['coverage']:.3f} | {v['calibration']['focal_scale']:.4f} | {f(v.get('crlb_median_mm'))} | "
                     f"{f(v.get('sim_rmse_mm'))} |")
    (out / "apertures.md").write_text("\n".join(L) + "\n")
    return [out / "apertures.json", out / "apertures.md", *paths]
