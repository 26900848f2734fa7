"""Figures of ``qadasim design``, drawn from a :class:`~qadasim.analysis.design.DesignResult` (its
``grids`` an :class:`xarray.Dataset` over the varied keys); no physics here.

:func:`design_charts` draws one panel per metric (the multipath panels when the designs were
judged in a room): cells over a 2-D design grid (the scene's nominal design starred, the best
design ringed, disc-clipping designs hatched), or curves for a 1-D grid, one per compared receiver.
Grey cells are infeasible designs or metrics that are undefined there (e.g. no covered pose).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..analysis.common import Failed

__all__ = ["PANELS", "ROOM_PANELS", "aperture_curves", "close", "design_charts", "pareto_figure", "tolerance_figure"]

#: metric → (title, colour-bar label)
PANELS = {
    "fov_straddle_deg": ("FoV, all quadrants lit", "[deg]"),
    "fov_any_deg": ("FoV, any light", "[deg]"),
    "linear_range_deg": ("linear range (1 %, axis & diagonal)", "[deg]"),
    "sensitivity_per_rad": ("sensitivity |dp/dθ| at 0°", "[1/rad]"),
    "area_mm2": ("lit area at 0°", "[mm²]"),
    "coverage": ("grid coverage (all LEDs straddle)", "[-]"),
    "crlb_median_mm": ("CRLB, median 3-D position", "[mm]"),
    "sim_rmse_mm": ("simulated RMSE, 3-D position", "[mm]"),
    "noise_free_error_mm": ("noise-free error (eq. 3 / inverse)", "[mm]"),
    "disc_margin_um": ("disc margin at the straddle limit", "[µm]"),
    "mp_ratio_median": ("in the room: reflected / direct power (median)", "[-]"),
    "mp_kappa": ("in the room: p scale κ (slope of p on p_direct)", "[-]"),
    "mp_bias_mm": ("in the room: position bias, design's estimator", "[mm]"),
    "mp_bias_xy_mm": ("in the room: horizontal bias, design's estimator", "[mm]"),
    "mp_bias_roomaware_mm": ("in the room: position bias, room-aware", "[mm]"),
    "mp_crlb_ratio": ("in the room: room-aware CRLB / direct-light CRLB", "[-]"),
}

#: the panels of the multipath metrics (drawn when the summary names a room)
ROOM_PANELS = ("mp_ratio_median", "mp_kappa", "mp_bias_mm", "mp_bias_xy_mm", "mp_bias_roomaware_mm", "mp_crlb_ratio")



def _cell_edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around sample values (midpoints, the ends extended by half a step)."""
    v = np.asarray(v, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _flat(g: np.ndarray) -> bool:
    """No finite value, or the same everywhere to round-off: a panel that shows nothing."""
    fin = g[np.isfinite(g)]
    return fin.size == 0 or float(np.ptp(fin)) <= 1e-9 * max(1.0, float(np.max(np.abs(fin))))


def _boundaries(ax, xs, ys, grids, top_coverage):
    """The full-coverage boundary on a 2-D panel, where samples are dense enough to place it."""
    cov = np.asarray(grids["coverage"], float)
    if min(len(xs), len(ys)) >= 6 and np.isfinite(cov).all() and np.nanmin(cov) < top_coverage - 1e-9 < np.nanmax(cov):
        ax.contour(xs, ys, cov.T, levels=[top_coverage - 1e-6], colors="r", linewidths=1.6, linestyles="--")
        return [("r", "--", f"coverage = {top_coverage:.3g}")]
    return []


def close(fig) -> None:
    plt.close(fig)


def design_charts(res):
    """One panel per metric of ``res.grids`` (:data:`PANELS`) on linear scales: curves over a 1-D
    design grid (one per compared receiver), cells over a 2-D one (grey: not computed; hatched:
    disc margin < 0, never chosen as best). Panels with nothing to show (no value, or one value
    everywhere) are left out and named in a footnote."""
    vary, grids = res.vary, res.grids
    cand = [k for k in PANELS if k in grids and (res.room or k not in ROOM_PANELS)]
    names, skipped = [], []
    for k in cand:
        g = np.asarray(grids[k], float)
        if _flat(g):
            fin = g[np.isfinite(g)]
            skipped.append(f"{PANELS[k][0]}: " + (f"{fin[0]:.4g} {PANELS[k][1]} for every design" if fin.size else
                                                  "not computed"))
        else:
            names.append(k)
    cols = min(4, max(1, len(names)))
    rows = max(1, -(-len(names) // cols))
    fig, axs = plt.subplots(rows, cols, figsize=(4.3 * cols, 3.7 * rows), constrained_layout=True, squeeze=False)
    xs = np.asarray(vary[0].values, float)
    xlab = f"{vary[0].key} [{vary[0].unit}]"
    nom = res.nominal
    best = res.best.values if res.best else None
    bm = res.in_room.best_multipath if res.in_room else None
    best_mp = bm.values if bm else None
    designs = res.designs
    variants = list(grids["variant"].values) if "variant" in grids.dims else [None]
    for ax, k in zip(axs.ravel(), names):
        title, unit = PANELS[k]
        g = np.asarray(grids[k], float)
        if len(vary) == 1:
            kx = vary[0].label
            for j, v in enumerate(variants):
                gv = g[j] if v is not None else g
                line, = ax.plot(xs, gv, "o-", label=v or "design")
                bad = [d for d in designs if d.variant == v and (d.metric("disc_margin_um") or 0) < 0]
                for d in bad:
                    y = d.metric(k)
                    if y is not None:
                        ax.plot(d.values[kx], y, "o", mfc="w", mec="m", ms=8, mew=1.5)
                inf = [d for d in designs if d.variant == v and d.infeasible is not None]
                if inf:
                    ax.plot([d.values[kx] for d in inf], [np.nanmin(g)] * len(inf), "x", color=line.get_color(), ms=7)
            if best and res.best.values.get(kx) is not None:
                bd = designs[res.best.design]
                if bd.metric(k) is not None:
                    ax.plot(best[kx], bd.metric(k), "o", mfc="none", mec="r", ms=12, mew=2)
            ax.set_xlabel(xlab)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
            if len(variants) > 1:
                ax.legend(fontsize=7)
        else:
            ys = np.asarray(vary[1].values, float)
            ax.set_facecolor("0.85")
            cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
            m = ax.pcolormesh(_cell_edges(xs), _cell_edges(ys), np.ma.masked_invalid(g.T), cmap=cmap, shading="flat")
            fig.colorbar(m, ax=ax, shrink=0.85, label=unit)
            ax.set_xlabel(xlab)
            ax.set_ylabel(f"{vary[1].key} [{vary[1].unit}]")
            kx, ky = vary[0].label, vary[1].label
            ex, ey = _cell_edges(xs), _cell_edges(ys)
            for d in designs:
                i, j = d.index
                if d.infeasible is not None:
                    ax.plot(xs[i], ys[j], "x", color="k", ms=6)
                elif (d.metric("disc_margin_um") or 0) < 0:
                    ax.add_patch(plt.Rectangle((ex[i], ey[j]), ex[i + 1] - ex[i], ey[j + 1] - ey[j], fill=False,
                                               hatch="//", ec="m", lw=0))
            ax.plot([], [], "x", color="k", label="infeasible")
            ax.add_patch(plt.Rectangle((0, 0), 0, 0, fill=False, hatch="//", ec="m", lw=0, label="disc margin < 0"))
            cov = np.asarray(grids["coverage"], float)
            top = float(np.nanmax(cov)) if np.isfinite(cov).any() else 1.0
            for col, ls, lab in _boundaries(ax, xs, ys, grids, top):
                ax.plot([], [], color=col, ls=ls, label=lab)
            if nom.get(kx) is not None and nom.get(ky) is not None:
                ax.plot(nom[kx], nom[ky], "*", color="w", mec="k", ms=12, label="scene", clip_on=False)
            if best:
                ax.plot(best[kx], best[ky], "o", mfc="none", mec="r", ms=12, mew=2, label="best", clip_on=False)
            if best_mp:
                ax.plot(best_mp[kx], best_mp[ky], "s", mfc="none", mec="c", ms=12, mew=2,
                        label="least bias in the room", clip_on=False)
        ax.set_title(title, fontsize=10)
    for ax in axs.ravel()[len(names):]:
        ax.axis("off")
    if len(vary) == 2 and names:
        h, lab = axs.ravel()[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=len(lab), fontsize=8, bbox_to_anchor=(0.5, -0.04))
    elif names:
        fig.text(0.5, -0.02, "red ring: best design; hollow magenta: disc margin < 0 (never best); ×: infeasible",
                 ha="center", fontsize=8)
    if skipped:
        fig.text(0.01, -0.06 if len(vary) == 2 else -0.05, "Not drawn — " + "; ".join(skipped), fontsize=7,
                 wrap=True, va="top")
    room = res.room.scene if res.room else None
    fig.suptitle(f"aperture design — {res.scene} — noise: {res.noise_model.split(':')[0]}"
                 + (f" — multipath in {room} (light probes)" if room else ""))
    return fig


def aperture_curves(comparison, scene_name: str):
    """Ray-traced p_x (± s.e.) and collected power against incidence, one curve per aperture."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, a in comparison.apertures.items():
        c = a.sweep
        th = np.degrees(np.arctan(c.t))
        axes[0].errorbar(th, c.px, yerr=c.sigma_p, fmt="o-", ms=3, lw=1, label=name)
        axes[1].plot(th, c.power_w / c.power_w[0], "o-", ms=3, lw=1, label=name)
    axes[0].set_ylabel("p_x [-]")
    axes[1].set_ylabel("power / power at 0° [-]")
    for ax in axes:
        ax.set_xlabel("incidence angle θ along x [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"mesh apertures vs the square hole (ray tracer, direct light) — {scene_name}")
    return fig


def _label(d, keys: list[str]) -> str:
    return ", ".join(f"{d.values[k]:.3g}" for k in keys)


def pareto_figure(res):
    """Coverage against the simulated RMSE (± s.e.) and the straddle FoV against the median CRLB;
    the Pareto-optimal designs joined and labelled with their values."""
    designs = res.designs
    keys = [a.label for a in res.vary]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    best = res.best.design if res.best else None
    for ax, (name, (xm, ym)) in zip(axes, (("coverage_vs_rmse", ("coverage", "sim_rmse_mm")),
                                           ("fov_vs_crlb", ("fov_straddle_deg", "crlb_median_mm")))):
        pts = [(i, d) for i, d in enumerate(designs) if d.metric(xm) is not None and d.metric(ym) is not None]
        if not pts:
            ax.text(0.5, 0.5, f"no design has both {xm} and {ym}", transform=ax.transAxes, ha="center")
            continue
        x = np.array([d.metric(xm) for _, d in pts])
        y = np.array([d.metric(ym) for _, d in pts])
        err = np.array([d.metric("sim_rmse_stderr_mm") or 0.0 for _, d in pts]) if ym == "sim_rmse_mm" else None
        ax.errorbar(x, y, yerr=err, fmt="o", color="0.55", ms=4, lw=0.8, label="design (± s.e.)" if err is not None else "design")
        front = res.pareto.get(name, ())
        fi = [k for k, (i, _) in enumerate(pts) if i in front]
        if fi:
            order = sorted(fi, key=lambda k: x[k])
            ax.plot(x[order], y[order], "o-", color="C3", ms=6, label="Pareto front")
            for k in order:
                ax.annotate(_label(pts[k][1], keys), (x[k], y[k]), fontsize=7, xytext=(4, 4), textcoords="offset points")
        if best is not None:
            bk = [k for k, (i, _) in enumerate(pts) if i == best]
            if bk:
                ax.plot(x[bk], y[bk], "o", mfc="none", mec="b", ms=13, mew=2, label="best")
        if np.nanmin(y) > 0 and np.nanmax(y) / np.nanmin(y) > 30:
            ax.set_yscale("log")
        ax.set_xlabel({"coverage": "grid coverage (all LEDs straddle) [-]", "fov_straddle_deg": "FoV, all quadrants lit [deg]"}[xm])
        ax.set_ylabel({"sim_rmse_mm": "simulated RMSE, 3-D position [mm]", "crlb_median_mm": "CRLB, median 3-D position [mm]"}[ym])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"trade-offs (labels: {', '.join(keys)}) — {res.scene}")
    return fig


def tolerance_figure(tol, title: str):
    """Noise-free position error [mm] of the best design as built, each tolerance alone, ± its amount
    (``tol`` a :class:`~qadasim.analysis.design.ToleranceStudy`)."""
    rows = [r for r in tol.rows if not isinstance(r.outcome, Failed)]
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.45 * len(rows) + 1.8), constrained_layout=True)
    y = np.arange(len(rows))
    labels = [f"{r.label} {r.change:+g} {r.unit}" for r in rows]
    e0 = tol.nominal.noise_free_error_mm
    ax = axes[0]
    ax.barh(y, [r.outcome.noise_free_error_mm for r in rows], color=["C3" if r.change > 0 else "C0" for r in rows])
    ax.axvline(e0, color="k", ls="--", lw=1, label=f"nominal {e0:.3g} mm")
    for yi, r in zip(y, rows):
        ax.text(r.outcome.noise_free_error_mm, yi, f" {r.outcome.noise_free_error_mm:.3g}", va="center", fontsize=7)
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("noise-free RMS 3-D position error, as built, nominal calibration [mm]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="x")
    ax = axes[1]
    ax.barh(y, [r.outcome.coverage for r in rows], color="C2")
    ax.axvline(tol.nominal.coverage, color="k", ls="--", lw=1, label="nominal")
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.02)
    ax.set_xlabel("grid coverage [-]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle(title)
    return fig
