"""Study report: summary statistics, paper comparison, figures and a self-contained HTML page.

Data are computed here; figures come from :mod:`qadasim.plots.study` (no physics there).

Outputs in ``DIR/report/``: ``summary.json``, ``summary.md``, ``heatmap_<alg>.png|svg`` (mean
absolute error over the floor grid, Figs. 3–5), ``cdf_<alg>.png|svg`` (CDFs per γ or per point,
Figs. 6–10) and ``index.html``.
"""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from ..plots import study as plots
from ..study import store

__all__ = ["load_columns", "summarize", "paper_comparison", "write_report", "PAPER"]

QUANTITIES = [("x", "err_x_m", 100.0, "cm"), ("y", "err_y_m", 100.0, "cm"), ("z", "err_z_m", 100.0, "cm"),
              ("alpha", "err_alpha_deg", 1.0, "deg"), ("beta", "err_beta_deg", 1.0, "deg"),
              ("gamma", "err_gamma_deg", 1.0, "deg")]

#: The seed paper's simulated absolute errors (§5 text; docs/conventions.md §5): values read off its CDFs,
#: "below" bounds for x, y, α, β and typical levels for z and γ.
PAPER = {
    "ippe": {"x": ("<", 10.0), "y": ("<", 10.0), "z": ("≈", 3.0), "alpha": ("<", 1.5), "beta": ("<", 1.5), "gamma": ("≈", 0.2)},
    "rpnp": {"x": ("<", 20.0), "y": ("<", 20.0), "z": ("≈", 7.0), "alpha": ("<", 4.0), "beta": ("<", 4.0), "gamma": ("≈", 0.4)},
    "epnp": {"x": ("<", 10.0), "y": ("<", 10.0), "z": ("≈", 30.0), "alpha": ("<", 1.5), "beta": ("<", 1.5), "gamma": ("≈", 10.0)},
}


def load_columns(out: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    t = store.read_results(out)
    cols = {}
    for name in t.column_names:
        a = t.column(name).to_numpy(zero_copy_only=False)
        cols[name] = a.astype(str) if a.dtype == object else a
    return cols, store.read_metadata(out)


def _stats(e: np.ndarray) -> dict:
    e = np.abs(e[np.isfinite(e)])
    if e.size == 0:
        return {"n": 0}
    return {"n": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p90": float(np.percentile(e, 90)), "max": float(e.max()),
            "mean_stderr": float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None}


def summarize(cols: dict[str, np.ndarray]) -> dict:
    """Per algorithm (and per noise level): ok rate and absolute-error statistics in cm / deg."""
    out = {}
    for alg in dict.fromkeys(cols["algorithm"]):
        for snr in np.unique(cols["snr_db"]):
            sel = (cols["algorithm"] == alg) & ((cols["snr_db"] == snr) | (np.isnan(snr) & np.isnan(cols["snr_db"])))
            ok = cols["ok"][sel]
            key = alg if len(np.unique(cols["snr_db"])) == 1 else f"{alg}@{snr:g}dB"
            d = {"rows": int(sel.sum()), "ok_rate": float(ok.mean()),
                 "reasons": {str(r): int(c) for r, c in zip(*np.unique(cols["reason"][sel][~ok], return_counts=True))}}
            for q, col, scale, unit in QUANTITIES:
                d[f"{q}_{unit}"] = _stats(cols[col][sel][ok] * scale)
            d["position_cm"] = _stats(cols["err_position_m"][sel][ok] * 100)
            if "gain_v_per_a" in cols:      # the front end (signal.gain), its ADC use and clipping
                d["front_end"] = {"gain_v_per_a": float(np.nanmax(cols["gain_v_per_a"][sel])),
                                  "difference_gain": float(np.nanmax(cols["difference_gain"][sel])),
                                  "adc_utilisation_max": float(np.nanmax(cols["adc_utilisation"][sel])),
                                  "clipped_rate": float(np.mean(cols["clipped"][sel]))}
            out[key] = d
    return out


def paper_comparison(summary: dict) -> list[dict]:
    """The paper's §5 numbers next to ours (at 10 dB when several noise levels were run)."""
    rows = []
    for alg, ref in PAPER.items():
        key = alg if alg in summary else f"{alg}@10dB"
        if key not in summary:
            continue
        for q, (rel, val) in ref.items():
            unit = "deg" if q in ("alpha", "beta", "gamma") else "cm"
            s = summary[key][f"{q}_{unit}"]
            rows.append({"algorithm": key, "quantity": q, "unit": unit, "paper": f"{rel} {val:g}",
                         "ours_median": s.get("median"), "ours_p90": s.get("p90"), "ours_mean": s.get("mean")})
    return rows


def _grid_maps(cols, alg: str, gamma: float | None):
    sel = (cols["algorithm"] == alg) & cols["ok"]
    if gamma is not None:
        sel &= np.isclose(cols["gamma_true_deg"], gamma)
    xs = np.unique(np.round(cols["x_true_m"], 9))
    ys = np.unique(np.round(cols["y_true_m"], 9))
    maps = {}
    xi = np.searchsorted(xs, np.round(cols["x_true_m"][sel], 9))
    yi = np.searchsorted(ys, np.round(cols["y_true_m"][sel], 9))
    for q, col, scale, unit in QUANTITIES:
        s = np.zeros((len(ys), len(xs)))
        n = np.zeros((len(ys), len(xs)))
        np.add.at(s, (yi, xi), np.abs(cols[col][sel]) * scale)
        np.add.at(n, (yi, xi), 1)
        with np.errstate(invalid="ignore"):
            maps[f"{q} [{unit}]"] = s / n
    return xs, ys, maps


def _img(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()


def _md_table(rows: list[dict], keys: list[str]) -> str:
    fmt = lambda v: "—" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def write_report(out: Path, gamma_map: float | None = None) -> list[Path]:
    """Write the report for a finished study directory; returns the files written."""
    out = Path(out)
    cols, meta = load_columns(out)
    rep = out / "report"
    rep.mkdir(exist_ok=True)
    summ = summarize(cols)
    comp = paper_comparison(summ)
    files = []
    study = json.loads(meta.get("study", "{}"))
    gammas = np.unique(np.round(cols["gamma_true_deg"], 6))
    if gamma_map is None:
        gamma_map = 120.0 if np.any(np.isclose(gammas, 120.0)) else float(gammas[0])
    is_grid = bool(study.get("poses", {}).get("grid"))
    figs = []
    for alg in dict.fromkeys(cols["algorithm"]):
        if is_grid:
            xs, ys, maps = _grid_maps(cols, alg, gamma_map)
            fig = plots.error_heatmaps(xs, ys, maps, title=f"{alg.upper()}: mean absolute error, γ = {gamma_map:g}°")
            figs.append((f"heatmap_{alg}", fig, f"{alg}: mean absolute error over the floor (γ = {gamma_map:g}°)"))
        sel = (cols["algorithm"] == alg) & cols["ok"]
        if is_grid or len(gammas) <= 4:
            groups = {f"γ = {g:g}°": sel & np.isclose(cols["gamma_true_deg"], g) for g in gammas}
        else:  # explicit points swept in γ: one curve per point (Figs. 7–9)
            pts = np.unique(np.round(np.c_[cols["x_true_m"], cols["y_true_m"]], 6), axis=0)
            groups = {f"({p[0]:g}, {p[1]:g}) m": sel & np.isclose(cols["x_true_m"], p[0]) & np.isclose(cols["y_true_m"], p[1])
                      for p in pts}
        data = {name: {f"{q} [{unit}]": np.abs(cols[col][m]) * scale for q, col, scale, unit in QUANTITIES}
                for name, m in groups.items()}
        fig = plots.error_cdfs(data, title=f"{alg.upper()}: CDF of absolute errors")
        figs.append((f"cdf_{alg}", fig, f"{alg}: CDFs of the absolute errors"))
    html_figs = []
    for name, fig, caption in figs:
        for ext in ("png", "svg"):
            p = rep / f"{name}.{ext}"
            fig.savefig(p, dpi=110, bbox_inches="tight")
            files.append(p)
        html_figs.append((caption, rep / f"{name}.png"))
        plots.close(fig)
    doc = {"study": study.get("name"), "qadasim_version": meta.get("qadasim_version"), "seed": meta.get("seed"),
           "rows": int(len(cols["ok"])), "summary": summ, "paper_comparison": comp}
    (rep / "summary.json").write_text(json.dumps(doc, indent=2))
    srows = [{"algorithm": a, "ok %": 100 * d["ok_rate"],
              **{f"{k} median": d[k].get("median") for k in ("x_cm", "y_cm", "z_cm", "alpha_deg", "beta_deg", "gamma_deg")}}
             for a, d in summ.items()]
    skeys = list(srows[0].keys()) if srows else []
    fe = next((d["front_end"] for d in summ.values() if "front_end" in d), None)
    fe_line = ("" if fe is None else f"Front end: R_f = {fe['gain_v_per_a']:.4g} V/A, difference gain "
               f"{fe['difference_gain']:.3g}, ADC utilisation ≤ {fe['adc_utilisation_max']:.2f} of FS/2, "
               f"{100 * fe['clipped_rate']:.1f} % of realizations clipped.")
    md = [f"# Study {study.get('name')}", "", study.get("description", ""), "",
          f"{len(cols['ok'])} rows; qadasim {meta.get('qadasim_version')}; seed {meta.get('seed')}. {fe_line}", "",
          "## Median absolute errors (cm, deg)", "", _md_table(srows, skeys), "",
          "## Against the paper (§5; its numbers are read off CDFs: '<' is a bound, '≈' a level)", "",
          _md_table(comp, ["algorithm", "quantity", "unit", "paper", "ours_median", "ours_p90", "ours_mean"]), "",
          "Why the numbers differ from the paper's: qadasim defines the SNR precisely (signal power of the",
          "noise-free, band-passed V_sum over the noise power in the pass band, per sample; see",
          "`qadasim.signal.noise`); the paper does not define its SNR. At this definition the paper's error",
          "levels appear near 25-30 dB (run `qadasim study paper-fig3-6-snr`); none of five definitions of",
          "its SNR reproduces them (`signal.noise.snr_reference`, `qadasim reproduce aparicio2021 --references",
          "all`, docs/findings.md §7). Errors scale as 10^(-SNR/20)",
          "as long as the ratios stay in their linear range. Independently, eq. (3) with the nominal",
          "calibration ignores the 42 um dead gap (p = 2 spot/(l - g)), which biases z by about +5 cm at",
          "any SNR; `inverse = \"exact\"` removes it. The paper's EPnP was poor (z 30 cm, gamma 10 deg),",
          "as OpenCV's EPnP is on 4 coplanar points; the original EPnP with its planar branch is not.", ""]
    (rep / "summary.md").write_text("\n".join(md))
    files += [rep / "summary.json", rep / "summary.md"]
    body = "".join(f"<figure><img src='{_img(p)}' style='max-width:100%'><figcaption>{html.escape(c)}</figcaption></figure>"
                   for c, p in html_figs)
    tables = "".join(f"<pre>{html.escape(block)}</pre>" for block in ["\n".join(md[6:])])
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(str(study.get('name')))}</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}pre{background:#f4f4f4;padding:8px}</style>"
            f"</head><body><h1>{html.escape(str(study.get('name')))}</h1><p>{html.escape(study.get('description', ''))}</p>"
            f"{tables}{body}</body></html>")
    (rep / "index.html").write_text(page)
    files.append(rep / "index.html")
    return files
