"""Figures of ``qadasim design``, drawn from a :class:`~qadasim.analysis.design.DesignResult` (its
``grids`` an :class:`xarray.Dataset` over the varied keys); no physics here.

:func:`design_charts` draws one panel per metric (the multipath panels when the designs were
judged in a room): filled contours over a 2-D design grid (the
scene's nominal design starred, the best design ringed), or curves for a 1-D grid. Grey cells are
infeasible designs or metrics that are undefined there (e.g. no covered pose).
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

_LOG = {"sim_rmse_mm", "noise_free_error_mm", "mp_bias_mm", "mp_bias_xy_mm", "mp_bias_roomaware_mm"}


def _boundaries(ax, xs, ys, grids, top_coverage):
    """The constraint boundaries on a 2-D panel: full coverage and disc clipping (margin 0)."""
    handles = []
    cov = np.asarray(grids["coverage"], float)
    if np.isfinite(cov).sum() >= 4 and np.nanmin(cov) < top_coverage - 1e-9 < np.nanmax(cov):
        ax.contour(xs, ys, cov.T, levels=[top_coverage - 1e-6], colors="r", linewidths=1.6, linestyles="--")
        handles.append(("r", "--", f"coverage = {top_coverage:.3g}"))
    dm = np.asarray(grids["disc_margin_um"], float)
    if np.isfinite(dm).sum() >= 4 and np.nanmin(dm) < 0 < np.nanmax(dm):
        ax.contour(xs, ys, dm.T, levels=[0.0], colors="m", linewidths=1.6, linestyles=":")
        handles.append(("m", ":", "disc clips (margin 0)"))
    return handles


def close(fig) -> None:
    plt.close(fig)


def design_charts(res):
    """One panel per metric of ``res.grids`` (:data:`PANELS`): curves over a 1-D design grid, filled
    contours over a 2-D one."""
    vary, grids = res.vary, res.grids
    names = [k for k in PANELS if k in grids and (res.room or k not in ROOM_PANELS)]
    cols = 4
    rows = -(-len(names) // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.3 * cols, 3.7 * rows), constrained_layout=True, squeeze=False)
    xs = np.asarray(vary[0].values, float)
    xlab = f"{vary[0].key} [{vary[0].unit}]"
    nom = res.nominal
    best = res.best.values if res.best else None
    bm = res.in_room.best_multipath if res.in_room else None
    best_mp = bm.values if bm else None
    for ax, k in zip(axs.ravel(), names):
        title, unit = PANELS[k]
        g = np.asarray(grids[k], float)
        if k in _LOG and len(vary) == 2 and np.isfinite(g).any() and np.nanmin(g) > 0:
            g, unit = np.log10(g), f"log10 {unit}"   # errors span decades (disc clipping, bias)
        if len(vary) == 1:
            ax.plot(xs, g, "o-")
            ax.set_xlabel(xlab)
            ax.set_ylabel(unit)
        else:
            ys = np.asarray(vary[1].values, float)
            ax.set_facecolor("0.85")
            fin = np.isfinite(g)
            if fin.sum() >= 4 and np.nanmax(g) > np.nanmin(g):
                cs = ax.contourf(xs, ys, g.T, levels=12, cmap="viridis")
                ax.contour(cs, colors="k", linewidths=0.4)
                fig.colorbar(cs, ax=ax, shrink=0.85, label=unit)
            elif fin.any():
                ax.text(0.5, 0.5, f"{np.nanmin(g):.4g} {unit} everywhere", transform=ax.transAxes, ha="center")
            ax.set_xlim(xs[0], xs[-1])
            ax.set_ylim(ys[0], ys[-1])
            ax.set_xlabel(xlab)
            ax.set_ylabel(f"{vary[1].key} [{vary[1].unit}]")
            kx, ky = vary[0].label, vary[1].label
            X, Y = np.meshgrid(xs, ys, indexing="ij")
            feas = np.isfinite(np.asarray(grids["fov_any_deg"], float))
            ax.plot(X[feas], Y[feas], ".", color="k", ms=3, label="computed design")
            if (~feas).any():
                ax.plot(X[~feas], Y[~feas], "x", color="k", ms=5, label="infeasible")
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
    if len(vary) == 2:
        h, lab = axs.ravel()[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=len(lab), fontsize=8, bbox_to_anchor=(0.5, -0.04))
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
