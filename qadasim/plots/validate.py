"""Figures of ``qadasim validate`` (data from :mod:`qadasim.analysis.validate`); no physics here.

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

__all__ = [
    "close",
    "effects_figure",
    "error_budget",
    "error_budget_rows",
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


def incidence_figure(d: dict, s: dict):
    """2 × 2 panels: p_x(θ) on the x axis, p_x, p_y on the diagonal, eq.-3 image error, area."""
    sw = d["sweeps"]
    cf = d["closed_forms"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), constrained_layout=True)
    ax = axes[0, 0]
    for (name, az), v in sw.items():
        if az == 0.0:
            ax.plot(v["theta_deg"], v["px"], color=_COLORS.get(name), lw=1.2, label=name)
    rt = d.get("rt_sweeps")
    if rt:
        th = np.degrees(np.arctan(rt["t"]))
        for name, v in rt["variants"].items():
            if v.get("source") == "parallel":
                continue   # plotted: the physics (point source); the parallel runs are in the tables
            col = _COLORS.get(name if name != "law" else "gap")
            ax.errorbar(th, v["px_rt"], yerr=v["sigma_p"], fmt="o", ms=3, color=col, mfc="none",
                        label=f"ray traced: {name}")
    _mark_angles(ax, cf)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("p_x [-]")
    ax.set_title("p_x against incidence (φ = 0)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)

    ax = axes[0, 1]
    for (name, az), v in sw.items():
        if az == 45.0:
            ax.plot(v["theta_deg"], v["px"], color=_COLORS.get(name), lw=1.2, label=f"{name}: p_x")
            ax.plot(v["theta_deg"], v["py"], color=_COLORS.get(name), lw=0.8, ls="--")
    ax.set_xlabel("incidence angle θ along the diagonal [deg]")
    ax.set_ylabel("p_x (solid), p_y (dashed) [-]")
    ax.set_title("p against incidence (φ = 45°)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)

    ax = axes[1, 0]
    th_lim = 1.25 * math.degrees(math.atan(cf["tan_saturation"]))
    for (name, az), v in sw.items():
        if az == 0.0:
            err = (v["xr_eq3"][:, 0] - v["xr_pinhole"][:, 0]) * 1e6
            sel = np.abs(v["theta_deg"]) <= th_lim
            ax.plot(v["theta_deg"][sel], err[sel], color=_COLORS.get(name), lw=1.2, label=f"{name}: eq. 3")
            if name == "gap":
                ex = (v["xr_exact"][:, 0] - v["xr_pinhole"][:, 0]) * 1e6
                ax.plot(v["theta_deg"][sel], ex[sel], color="C0", lw=2.5, alpha=0.35, label="gap: exact inverse")
    _mark_angles(ax, cf, labels=False)
    ax.set_xlim(-th_lim, th_lim)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("x_r (eq. 3) − x_r (pinhole) [µm]")
    ax.set_title("image-point error of eq. 3 (reference calibration)")
    ax.set_ylim(-250, 250)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)

    ax = axes[1, 1]
    for (name, az), v in sw.items():
        if az == 0.0:
            l2 = d["law_receiver"].aperture.side ** 2
            ax.plot(v["theta_deg"], v["area"].sum(-1) / l2, color=_COLORS.get(name), lw=1.2, label=name)
    _mark_angles(ax, cf, labels=False)
    ax.set_xlabel("incidence angle θ along x [deg]")
    ax.set_ylabel("lit diode area / l² [-]")
    ax.set_title("collected area (gap strips, disc edge, vignetting)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"QADA response against incidence — {s['scene']}")
    return fig


def _grid_map(ax, fig, xs, ys, values, title, label, diverging=False):
    """One floor map on a linear colour scale in the data's unit; signed data on a diverging map
    centred on 0; a uniform field is shown with its value and unit, not its round-off pattern."""
    m = np.asarray(values, float).reshape(len(ys), len(xs))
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


def image_error_maps(d: dict, s: dict):
    """Largest image-point error over the LEDs [µm] per method (first γ), linear colour scale."""
    g = d["grid"]
    keys = [k for k in ("b", "c", "d", "e") if k in d["methods"]]
    if not keys:
        return None
    fig, axes = plt.subplots(1, len(keys), figsize=(4.4 * len(keys), 3.8), constrained_layout=True, squeeze=False)
    for ax, k in zip(axes[0], keys):
        v = d["methods"][k]["image_error"][: g["n_first"]] * 1e6
        _grid_map(ax, fig, g["xs"], g["ys"], v, f"({k}) {s['methods'][k]['label']}", "[µm]")
    fig.suptitle(f"image-point error vs the exact pinhole, γ = {s['options']['gammas_deg'][0]:g}° — {s['scene']}")
    return fig


def pose_error_maps(d: dict, s: dict):
    """Position error |Δt| and Δz [mm] per method (first γ)."""
    g = d["grid"]
    keys = [k for k in ("b", "c", "d", "e") if k in d["methods"]]
    if not keys:
        return None
    fig, axes = plt.subplots(2, len(keys), figsize=(4.4 * len(keys), 7.2), constrained_layout=True, squeeze=False)
    for j, k in enumerate(keys):
        sh = d["methods"][k]["shift"][: g["n_first"]]
        pos = np.linalg.norm(sh[:, :3], axis=1) * 1e3
        _grid_map(axes[0, j], fig, g["xs"], g["ys"], pos, f"({k}) |Δposition|", "[mm]")
        _grid_map(axes[1, j], fig, g["xs"], g["ys"], sh[:, 2] * 1e3, f"({k}) Δz", "[mm]", diverging=True)
    fig.suptitle(f"pose error, γ = {s['options']['gammas_deg'][0]:g}° — {s['scene']}")
    return fig


def effects_figure(s: dict):
    """RMS shift per one-factor variant: x, y, z [mm] and α, β, γ [deg], log scale; 0 is written."""
    ev = s["effects"]["variants"]
    names = list(ev)
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.45 * len(names) + 2), constrained_layout=True)
    y = np.arange(len(names))
    for ax, cols, unit in ((axes[0], ("x_mm", "y_mm", "z_mm"), "mm"),
                           (axes[1], ("alpha_deg", "beta_deg", "gamma_deg"), "deg")):
        for i, c in enumerate(cols):
            vals = [(ev[n]["shift"].get(c) or {}).get("rms") or 0.0 for n in names]
            vals = np.array(vals, float)
            ax.barh(y + (i - 1) * 0.27, np.where(vals > 0, vals, np.nan), height=0.27, label=c.split("_")[0])
        ax.set_xscale("log")
        ax.set_yticks(y, names, fontsize=8)
        ax.set_xlabel(f"RMS shift vs truth [{unit}] (missing bar: exactly 0)")
        ax.grid(alpha=0.3, axis="x")
        ax.legend(fontsize=7)
        ax.invert_yaxis()
    ax = axes[2]
    before = [((ev[n]["shift"].get("position_mm") or {}).get("rms") or np.nan) for n in names]
    after = [(((ev[n].get("shift_calibrated") or {}).get("position_mm") or {}).get("rms") or np.nan) for n in names]
    ax.barh(y - 0.2, np.where(np.array(before) > 0, before, np.nan), height=0.4, label="reference calibration")
    ax.barh(y + 0.2, np.where(np.array(after) > 0, after, np.nan), height=0.4, label="own eq.-3 calibration")
    ax.set_xscale("log")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("RMS |Δposition| [mm]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7)
    ax.invert_yaxis()
    fig.suptitle(f"pose shift of each effect alone (analytic, {s['effects']['linear_poses']} linear poses) — "
                 f"{s['scene']}")
    return fig


def multipath_figure(d: dict, s: dict):
    """p scale κ and mean Δz against the cumulative bounce order, and the Δz map at the last order."""
    mp = d["multipath"]
    orders = mp["orders"]
    b = [o["order"] for o in orders]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    ax = axes[0]
    ax.errorbar(b, [o["p_scale"] for o in orders], yerr=[o["p_scale_stderr"] for o in orders], fmt="o-")
    ax.set_xlabel("bounces included")
    ax.set_ylabel("p scale κ = Σ p·p₀ / Σ p₀² [-]")
    ax.set_title("multipath shrinks p")
    ax.grid(alpha=0.3)
    ax = axes[1]
    ax.errorbar(b, [o["dz_mean_mm"] for o in orders], yerr=[o["dz_mean_stderr_mm"] or 0 for o in orders], fmt="o-",
                color="C3")
    ax.set_xlabel("bounces included")
    ax.set_ylabel("mean Δz vs direct only [mm]")
    ax.set_title("z bias from multipath (± s.e.)")
    ax.grid(alpha=0.3)
    g = d["grid"]
    dz = mp["dz"][-1] * 1e3
    if dz.size == len(g["xs"]) * len(g["ys"]):
        what = "all orders" if mp.get("all_orders") else f"{b[-1]} bounces"
        _grid_map(axes[2], fig, g["xs"], g["ys"], dz, f"Δz, {what}", "[mm]", diverging=True)
    else:
        axes[2].axis("off")
    fig.suptitle(f"multipath (ray tracer) — {s['scene']}")
    return fig


def error_budget_rows(s: dict) -> list[dict]:
    """The error budget as rows: ``effect``, ``setting`` (free space | room), ``source``,
    ``before_mm`` / ``after_mm`` (RMS |Δposition| with the reference calibration / after an eq.-3
    calibration of that very receiver [mm], None when not computed), ``stderr_mm`` where known."""
    rows = []
    for name, v in s["effects"]["variants"].items():
        if name == "ideal":
            continue
        b = (v["shift"].get("position_mm") or {}).get("rms")
        a = ((v.get("shift_calibrated") or {}).get("position_mm") or {}).get("rms")
        rows.append({"effect": f"{name}: {v['description']}", "setting": "free space", "source": "analytic",
                     "before_mm": b, "after_mm": a, "stderr_mm": None})
    rt = s.get("raytrace", {})
    gr = rt.get("grid", {})
    ps = gr.get("point_source_effect")
    if ps:
        b = ((ps.get("shift_vs_parallel") or {}).get("position_mm") or {}).get("rms")
        rows.append({"effect": "LED at finite distance (point − parallel rays)",
                     "setting": "room" if gr.get("room") else "free space", "source": "ray tracer, direct",
                     "before_mm": b, "after_mm": None, "stderr_mm": ps.get("dz_mean_stderr_mm")})
    mp = rt.get("multipath", {})
    if mp.get("orders"):
        last = mp.get("all_orders") or mp["orders"][-1]
        cal = (mp.get("calibrated") or {}).get("all_orders", {})
        cal_d = (mp.get("calibrated") or {}).get("direct", {})
        after = ((cal.get("error_vs_truth") or {}).get("position_mm") or {}).get("rms")
        after_d = ((cal_d.get("error_vs_truth") or {}).get("position_mm") or {}).get("rms")
        what = "all orders" if mp.get("all_orders") else f"{last['order']} bounces"
        rows.append({"effect": f"multipath, {what} (vs direct light)", "setting": "room",
                     "source": "ray tracer", "before_mm": ((last["shift_vs_direct"] or {}).get("position_mm") or {}).get("rms"),
                     "after_mm": None if after is None or after_d is None else after,
                     "stderr_mm": last.get("dz_mean_stderr_mm")})
    return rows


def error_budget(s: dict):
    """One figure: RMS |Δposition| [mm] per effect, before and after its own eq.-3 calibration,
    free space and room (log scale; the value is written on each bar)."""
    rows = error_budget_rows(s)
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(11, 0.5 * len(rows) + 1.6), constrained_layout=True)
    y = np.arange(len(rows))
    for off, key, lab, col in ((-0.2, "before_mm", "reference (ideal receiver's) calibration", "C3"),
                               (0.2, "after_mm", "after an eq.-3 calibration of this receiver", "C0")):
        vals = np.array([r[key] if r[key] is not None else np.nan for r in rows], float)
        shown = np.where(vals > 0, vals, np.nan)
        ax.barh(y + off, shown, height=0.38, color=col, label=lab)
        for yi, v in zip(y + off, vals):
            if np.isfinite(v):
                ax.text(v if v > 0 else 1e-6, yi, f" {v:.3g} mm", va="center", fontsize=7)
    ax.set_xscale("log")
    ax.set_yticks(y, [f"{r['effect']} [{r['setting']}, {r['source']}]" for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("RMS |Δposition| over the grid poses [mm] (no bar: not computed, or exactly 0)")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"error budget: each effect alone — {s['scene']}")
    return fig
