"""Figures of ``qadasim validate``, drawn from a :class:`~qadasim.analysis.validate.ValidationResult`
(read by attribute; its maps are :class:`xarray.DataArray` over (gamma, y, x)); no physics here.

==========================  ==============================================================
figure                      content
==========================  ==============================================================
:func:`incidence_figure`    p against incidence angle (x axis and diagonal), eq.-3 image
                            error, collected area; ray-traced points with error bars;
                            linear-range, disc-edge and last-light angles marked
:func:`image_error_maps`    largest image-point error over the LEDs [µm] on the floor
:func:`pose_error_maps`     position and z error [mm] on the floor, per method
:func:`effects_figure`      RMS pose shift of each one-factor variant
:func:`multipath_figure`    p scale and z shift against the bounce order (± s.e.)
==========================  ==============================================================
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..analysis.common import Unavailable, rms_of

__all__ = [
    "close",
    "effects_figure",
    "error_budget",
    "image_error_maps",
    "incidence_figure",
    "multipath_figure",
    "pose_error_maps",
]

_COLORS = {"ideal": "k", "gap": "C0", "thickness": "C1", "window": "C2", "disc edge": "C4",
           "disc edge (small diode)": "C3", "law": "C0"}


def close(fig) -> None:
    plt.close(fig)


def _mark_angles(ax, cf: dict, labels: bool = True):
    for key, ls, lab in (("tan_saturation", "--", "straddle limit"), ("tan_disc_edge", ":", "disc edge"),
                         ("tan_last_light", "-.", "last light")):
        th = math.degrees(math.atan(cf[key]))
        for sgn in (1, -1):
            ax.axvline(sgn * th, color="0.5", ls=ls, lw=0.8, label=lab if (labels and sgn > 0) else None)


def incidence_figure(r):
    """2 × 2 panels: p_x(θ) on the x axis, p_x, p_y on the diagonal, eq.-3 image error, area."""
    cf = r.closed_forms
    along = [v for v in r.sweeps if v.azimuth_deg == 0.0]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), constrained_layout=True)
    ax = axes[0, 0]
    for v in along:
        ax.plot(v.theta_deg, v.px, color=_COLORS.get(v.name), lw=1.2, label=v.name)
    rt = r.raytrace.sweeps
    if not isinstance(rt, Unavailable):
        th = np.degrees(np.arctan(rt.t))
        for name, v in rt.variants.items():
            if v.source == "parallel":
                continue   # plotted: the physics (point source); the parallel runs are in the tables
            col = _COLORS.get(name if name != "law" else "gap")
            ax.errorbar(th, v.px_rt, yerr=v.sigma_p, fmt="o", ms=3, color=col, mfc="none",
                        label=f"ray traced: {name}")
    _mark_angles(ax, cf)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("p_x [-]")
    ax.set_title("p_x against incidence (φ = 0)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)

    ax = axes[0, 1]
    for v in r.sweeps:
        if v.azimuth_deg == 45.0:
            ax.plot(v.theta_deg, v.px, color=_COLORS.get(v.name), lw=1.2, label=f"{v.name}: p_x")
            ax.plot(v.theta_deg, v.py, color=_COLORS.get(v.name), lw=0.8, ls="--")
    ax.set_xlabel("incidence angle θ along the diagonal [deg]")
    ax.set_ylabel("p_x (solid), p_y (dashed) [-]")
    ax.set_title("p against incidence (φ = 45°)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)

    ax = axes[1, 0]
    th_lim = 1.25 * math.degrees(math.atan(cf["tan_saturation"]))
    for v in along:
        err = (v.xr_eq3[:, 0] - v.xr_pinhole[:, 0]) * 1e6
        sel = np.abs(v.theta_deg) <= th_lim
        ax.plot(v.theta_deg[sel], err[sel], color=_COLORS.get(v.name), lw=1.2, label=f"{v.name}: eq. 3")
        if v.name == "gap":
            ex = (v.xr_exact[:, 0] - v.xr_pinhole[:, 0]) * 1e6
            ax.plot(v.theta_deg[sel], ex[sel], color="C0", lw=2.5, alpha=0.35, label="gap: exact inverse")
    _mark_angles(ax, cf, labels=False)
    ax.set_xlim(-th_lim, th_lim)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("x_r (eq. 3) − x_r (pinhole) [µm]")
    ax.set_title("image-point error of eq. 3 (reference calibration)")
    ax.set_ylim(-250, 250)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)

    ax = axes[1, 1]
    l2 = r.law_receiver.aperture.side ** 2
    for v in along:
        ax.plot(v.theta_deg, v.area.sum(-1) / l2, color=_COLORS.get(v.name), lw=1.2, label=v.name)
    _mark_angles(ax, cf, labels=False)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("lit diode area / l² [-]")
    ax.set_title("collected area (gap strips, disc edge, vignetting)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"QADA response against incidence — {r.scene}")
    return fig


def _grid_map(ax, fig, m, title, label, diverging=False):
    """One floor map (a DataArray over (y, x) [m]) on a linear colour scale in the data's unit;
    signed data on a diverging map centred on 0; a uniform field is shown with its value and unit,
    not its round-off pattern."""
    xs, ys = m["x"].values, m["y"].values
    m = np.asarray(m.transpose("y", "x").values, float)
    dx = (xs[1] - xs[0]) / 2 if len(xs) > 1 else 0.05
    dy = (ys[1] - ys[0]) / 2 if len(ys) > 1 else 0.05
    ext = (xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy)
    fin = m[np.isfinite(m)]
    cmap = "RdBu_r" if diverging else "viridis"
    vmin = vmax = None
    if fin.size and np.ptp(fin) <= 1e-6 * max(np.max(np.abs(fin)), 1e-300):
        c = float(np.mean(fin))
        title = f"{title}: uniform {c:.4g} {label.strip('[]')}"
        vmin, vmax = (c - abs(c) - 1e-30, c + abs(c) + 1e-30) if not diverging else (-2 * abs(c) - 1e-30, 2 * abs(c) + 1e-30)
    elif fin.size and diverging:
        a = float(np.max(np.abs(fin)))
        vmin, vmax = -a, a
    elif fin.size:
        vmin, vmax = 0.0, float(np.max(fin))
    im = ax.imshow(m, origin="lower", extent=ext, cmap=cmap, aspect="equal", vmin=vmin, vmax=vmax)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=ax, shrink=0.85, label=label)


def _map_methods(r) -> list[str]:
    return [k for k in ("b", "c", "d", "e") if k in r.methods]


def _first_gamma(r, m):
    """The map ``m`` at the grid's first γ (the one the ray-traced parts use)."""
    return m.sel(gamma=r.options.gammas_deg[0], method="nearest")


def image_error_maps(r):
    """Largest image-point error over the LEDs [µm] per method (first γ), linear colour scale."""
    keys = _map_methods(r)
    if not keys:
        return None
    fig, axes = plt.subplots(1, len(keys), figsize=(4.4 * len(keys), 3.8), constrained_layout=True, squeeze=False)
    for ax, k in zip(axes[0], keys):
        m = r.methods[k]
        _grid_map(ax, fig, _first_gamma(r, m.image_error) * 1e6, f"({k}) {m.label}", "[µm]")
    fig.suptitle(f"image-point error vs the exact pinhole, γ = {r.options.gammas_deg[0]:g}° — {r.scene}")
    return fig


def pose_error_maps(r):
    """Position error |Δt| and Δz [mm] per method (first γ)."""
    keys = _map_methods(r)
    if not keys:
        return None
    fig, axes = plt.subplots(2, len(keys), figsize=(4.4 * len(keys), 7.2), constrained_layout=True, squeeze=False)
    for j, k in enumerate(keys):
        sh = _first_gamma(r, r.methods[k].shift)
        pos = sh.isel(component=slice(0, 3)).reduce(np.linalg.norm, dim="component") * 1e3
        _grid_map(axes[0, j], fig, pos, f"({k}) |Δposition|", "[mm]")
        _grid_map(axes[1, j], fig, sh.sel(component="z") * 1e3, f"({k}) Δz", "[mm]", diverging=True)
    fig.suptitle(f"pose error, γ = {r.options.gammas_deg[0]:g}° — {r.scene}")
    return fig


def effects_figure(r):
    """RMS shift per one-factor variant: x, y, z [mm] and α, β, γ [deg], log scale; 0 is written."""
    ev = r.effects.variants
    names = list(ev)
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.45 * len(names) + 2), constrained_layout=True)
    y = np.arange(len(names))
    for ax, cols, unit in ((axes[0], ("x_mm", "y_mm", "z_mm"), "mm"),
                           (axes[1], ("alpha_deg", "beta_deg", "gamma_deg"), "deg")):
        for i, c in enumerate(cols):
            vals = np.array([rms_of(ev[n].shift, c) or 0.0 for n in names], float)
            ax.barh(y + (i - 1) * 0.27, np.where(vals > 0, vals, np.nan), height=0.27, label=c.split("_")[0])
        ax.set_xscale("log")
        ax.set_yticks(y, names, fontsize=8)
        ax.set_xlabel(f"RMS shift vs truth [{unit}] (missing bar: exactly 0)")
        ax.grid(alpha=0.3, axis="x")
        ax.legend(fontsize=7)
        ax.invert_yaxis()
    ax = axes[2]
    before = [rms_of(ev[n].shift, "position_mm") or np.nan for n in names]
    after = [rms_of(ev[n].shift_calibrated, "position_mm") or np.nan for n in names]
    ax.barh(y - 0.2, np.where(np.array(before) > 0, before, np.nan), height=0.4, label="reference calibration")
    ax.barh(y + 0.2, np.where(np.array(after) > 0, after, np.nan), height=0.4, label="own eq.-3 calibration")
    ax.set_xscale("log")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("RMS |Δposition| [mm]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7)
    ax.invert_yaxis()
    fig.suptitle(f"pose shift of each effect alone (analytic, {r.effects.linear_poses} linear poses) — {r.scene}")
    return fig


def multipath_figure(r):
    """p scale κ and mean Δz against the cumulative bounce order, and the Δz map at the last order."""
    mp = r.raytrace.multipath
    orders = mp.orders
    b = [o.order for o in orders]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    ax = axes[0]
    ax.errorbar(b, [o.p_scale for o in orders], yerr=[o.p_scale_stderr for o in orders], fmt="o-")
    ax.set_xlabel("bounces included")
    ax.set_ylabel("p scale κ = Σ p·p₀ / Σ p₀² [-]")
    ax.set_title("multipath shrinks p")
    ax.grid(alpha=0.3)
    ax = axes[1]
    ax.errorbar(b, [o.dz_mean_mm for o in orders], yerr=[o.dz_mean_stderr_mm or 0 for o in orders], fmt="o-",
                color="C3")
    ax.set_xlabel("bounces included")
    ax.set_ylabel("mean Δz vs direct only [mm]")
    ax.set_title("z bias from multipath (± s.e.)")
    ax.grid(alpha=0.3)
    what = "all orders" if mp.all_orders else f"{b[-1]} bounces"
    _grid_map(axes[2], fig, _first_gamma(r, mp.dz.isel(order=-1)) * 1e3, f"Δz, {what}", "[mm]", diverging=True)
    fig.suptitle(f"multipath (ray tracer) — {r.scene}")
    return fig


def error_budget(r):
    """One figure: RMS |Δposition| [mm] per effect (:meth:`ValidationResult.error_budget`), before
    and after its own eq.-3 calibration, free space and room (log scale; the value is written on
    each bar)."""
    rows = r.error_budget()
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(11, 0.5 * len(rows) + 1.6), constrained_layout=True)
    y = np.arange(len(rows))
    for off, key, lab, col in ((-0.2, "before_mm", "reference (ideal receiver's) calibration", "C3"),
                               (0.2, "after_mm", "after an eq.-3 calibration of this receiver", "C0")):
        vals = np.array([getattr(b, key) if getattr(b, key) is not None else np.nan for b in rows], float)
        shown = np.where(vals > 0, vals, np.nan)
        ax.barh(y + off, shown, height=0.38, color=col, label=lab)
        for yi, v in zip(y + off, vals):
            if np.isfinite(v):
                ax.text(v if v > 0 else 1e-6, yi, f" {v:.3g} mm", va="center", fontsize=7)
    ax.set_xscale("log")
    ax.set_yticks(y, [f"{b.effect} [{b.setting}, {b.source}]" for b in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("RMS |Δposition| over the grid poses [mm] (no bar: not computed, or exactly 0)")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"error budget: each effect alone — {r.scene}")
    return fig


def electronics_figure(r):
    """The electronics error budget (:class:`~qadasim.analysis.validate.electronics.ElectronicsBudget`):
    median 3-D position error per effect (± its standard error, bootstrap) and the 90th percentile,
    the remedies hatched below the effect they answer; None when not computed."""
    b = r.electronics
    if isinstance(b, Unavailable) or not b.rows:
        return None
    rows = b.rows
    fig, ax = plt.subplots(figsize=(10, 0.42 * len(rows) + 1.6), constrained_layout=True)
    y = np.arange(len(rows))
    med = np.array([np.nan if w.median_m is None else 100 * w.median_m for w in rows])
    se = np.array([np.nan if w.median_stderr_m is None else 100 * w.median_stderr_m for w in rows])
    p90 = np.array([np.nan if w.p90_m is None else 100 * w.p90_m for w in rows])
    base = med[0]
    for yi, w, m, e, q in zip(y, rows, med, se, p90):
        ax.barh(yi, m, xerr=None if not np.isfinite(e) else e, height=0.6, color="C0" if not w.remedy else "C2",
                hatch="//" if w.remedy else None, alpha=0.85)
        ax.plot([q], [yi], "k|", ms=10)
        if np.isfinite(m):
            ax.text(m, yi, f"  {m:.3g} cm ({m / base:.2g}×)", va="center", fontsize=7)
    if np.isfinite(base):
        ax.axvline(base, color="0.4", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yticks(y, [("   ↳ " if w.remedy else "") + w.effect for w in rows], fontsize=8)
    ax.invert_yaxis()
    noise = f"{b.snr_db:g} dB SNR" if b.snr_db is not None else f"physical noise, {b.ambient_w_m2:g} W/m² ambient"
    ax.set_xlabel(f"median 3-D position error [cm] (± s.e.; | 90th percentile)\nIPPE, {b.n_poses} poses × "
                  f"{b.realizations} realizations, {noise}")
    if np.isfinite(med).any():
        ax.set_xlim(left=0.5 * np.nanmin(med))
    ax.grid(alpha=0.3, axis="x")
    ax.set_title(f"electronics error budget — {r.scene} (hatched: the remedy of the row above)")
    return fig
