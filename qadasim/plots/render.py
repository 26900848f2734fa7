"""Figures of a scene for a designer: the room picture and the spots on the diode (figures only).

The data come from :mod:`qadasim.engines.raytrace.preview` (a Mitsuba render of the room) and
:mod:`qadasim.engines.raytrace.irradiance_map` (ray-traced diode-plane irradiance, direct light):

* :func:`room_figure` — the denoised room picture, tone-mapped, with each LED's id, the world axes,
  the receiver, its normal and its pose written on it;
* :func:`diode_figure` — the direct-light irradiance on the diode plane (sum over LEDs, log scale)
  with the disc, the quadrant boundaries and dead gap, the quadrant labels and each LED's spot
  labelled; and, given a ray-traced response, the power per quadrant of each LED split into direct
  and reflected light (± standard error), side by side.
"""
from __future__ import annotations

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from ..geometry import as_poses

__all__ = ["room_figure", "diode_figure", "pose_text"]


def pose_text(pose) -> str:
    p = as_poses(pose)[0]
    return (f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, α = {np.degrees(p[3]):.0f}°, β = {np.degrees(p[4]):.0f}°, "
            f"γ = {np.degrees(p[5]):.0f}°")


def room_figure(img, scene_name: str) -> Figure:
    """The tone-mapped room picture of a :class:`~qadasim.engines.raytrace.preview.RoomImage`, labelled."""
    h, w = img.image.shape
    scale = np.percentile(img.image, 98.0) or 1.0
    rgb = np.clip(img.image / scale, 0, 1) ** (1 / 2.2)
    fig = Figure(figsize=(max(w, 480) / 100, max(h, 360) / 100 + 0.5), dpi=100)
    ax = fig.subplots()
    ax.imshow(rgb, cmap="gray", vmin=0, vmax=1)
    ax.set_axis_off()
    box = dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.75)
    for name, (u, v) in img.labels.items():
        if name.startswith("receiver") or not np.isfinite(u):
            continue
        ax.plot(u, v, "o", mfc="none", mec="orange", ms=9, mew=1.5)
        ax.annotate(name, (u, v), xytext=(6, 8), textcoords="offset points", color="darkorange", fontsize=9,
                    fontweight="bold", bbox=box)
    o = img.axes.get("origin")
    for k, col in (("x", "red"), ("y", "green"), ("z", "blue")):
        tip = img.axes.get(k)
        if o is not None and tip is not None and np.all(np.isfinite([*o, *tip])):
            ax.annotate("", xy=tip, xytext=o, arrowprops=dict(arrowstyle="->", color=col, lw=2))
            ax.text(tip[0], tip[1], f" {k}", color=col, fontsize=9, fontweight="bold")
    rc, rn = img.labels.get("receiver"), img.labels.get("receiver normal")
    if rc is not None and np.all(np.isfinite(rc)):
        ax.plot(*rc, "s", mfc="none", mec="magenta", ms=12, mew=1.5)
        if rn is not None and np.all(np.isfinite(rn)):
            ax.annotate("", xy=rn, xytext=rc, arrowprops=dict(arrowstyle="->", color="magenta", lw=1.8))
        ax.annotate(f"receiver (×{img.receiver_scale:g})\n{pose_text(img.pose)}", rc, xytext=(12, -28),
                    textcoords="offset points", color="magenta", fontsize=8, bbox=box)
    ax.set_title(f"{scene_name}: receiver at {pose_text(img.pose)}\nworld axes 0.5 m long at the origin"
                 + ("; near walls cut away" if img.cut_away else "") + ("; denoised" if img.denoised else ""),
                 fontsize=8)
    fig.tight_layout()
    return fig


def diode_figure(m, pose, response=None, bounces: int | None = None) -> Figure:
    """Diode-plane irradiance of an :class:`~qadasim.engines.raytrace.irradiance_map.IrradianceMap`
    (direct light), each LED's spot labelled; with ``response`` (a ray-traced ChannelResponse of
    this one pose) a second panel: power per quadrant of each LED, direct and reflected."""
    tot = m.image_w_m2.sum(0)
    two = response is not None
    fig = Figure(figsize=(12.8 if two else 6.6, 5.8), dpi=100)
    axs = fig.subplots(1, 2 if two else 1, squeeze=False)[0]
    ax = axs[0]
    vmax = float(tot.max()) if tot.max() > 0 else 1.0
    im = ax.imshow(np.where(tot > 0, tot, np.nan), origin="lower", extent=m.extent_mm, cmap="inferno",
                   norm=LogNorm(vmin=vmax * 1e-3, vmax=vmax))
    fig.colorbar(im, ax=ax, label="direct irradiance [W/m²]")
    c, R, g2, rot = m.diode_center, m.diode_radius, 0.5 * m.gap, m.rotation
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(c[0] + R * np.cos(th), c[1] + R * np.sin(th), color="cyan", lw=1)
    ex, ey = np.array([np.cos(rot), np.sin(rot)]), np.array([-np.sin(rot), np.cos(rot)])
    for axis, other in ((ex, ey), (ey, ex)):
        for s in (-g2, g2):                       # the two edges of each dead-gap strip
            a = c + s * other - R * axis
            b = c + s * other + R * axis
            ax.plot([a[0], b[0]], [a[1], b[1]], color="cyan", lw=0.6)
    for j, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        pos = c + 0.85 * R * (sx * ex + sy * ey) / np.sqrt(2)
        ax.text(pos[0], pos[1], f"Q{j + 1}", color="cyan", ha="center", va="center", fontsize=10)
    x0, x1, y0, y1 = m.extent_mm
    n = tot.shape[0]
    xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
    ys = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
    X, Y = np.meshgrid(xs, ys)
    for k, lid in enumerate(m.led_ids):       # label each spot at its irradiance-weighted centroid
        w = m.image_w_m2[k]
        if w.sum() <= 0:
            continue
        cx, cy = float((w * X).sum() / w.sum()), float((w * Y).sum() / w.sum())
        ax.annotate(f"{lid}: {1e6 * m.power_w[k].sum():.3g} µW", (cx, cy), color="white", fontsize=9,
                    fontweight="bold", ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.2", fc="black", ec="white", alpha=0.6))
    dark = [lid for k, lid in enumerate(m.led_ids) if m.power_w[k].sum() <= 0]
    if dark:
        ax.text(0.01, 0.01, "no direct light from " + ", ".join(dark), transform=ax.transAxes, color="white", fontsize=8)
    ax.set_facecolor("black")
    ax.set_title(f"direct light on the diode (ray-traced, point sources), body frame\n{pose_text(pose)}", fontsize=9)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal")
    if two:
        ax = axs[1]
        r = response
        L = len(r.led_ids)
        d = r.direct_w[0] * 1e6
        refl = (r.power_w[0] - r.direct_w[0]) * 1e6
        se = r.stderr_w[0] * 1e6
        x = np.arange(4)
        wd = 0.8 / L
        for k, lid in enumerate(r.led_ids):
            off = (k - (L - 1) / 2) * wd
            ax.bar(x + off, d[k], wd * 0.95, color=f"C{k}", label=f"{lid} direct")
            ax.bar(x + off, refl[k], wd * 0.95, bottom=d[k], color=f"C{k}", alpha=0.35, hatch="//",
                   label=f"{lid} reflected")
            ax.errorbar(x + off, d[k] + refl[k], yerr=se[k], fmt="none", ecolor="k", lw=0.8, capsize=2)
        ax.set_xticks(x, ["Q1", "Q2", "Q3", "Q4"])
        ax.set_ylabel("power on the quadrant [µW] (± s.e.)")
        b = bounces if bounces is not None else (r.multipath_w.shape[-1] if r.multipath_w is not None else 0)
        frac = refl.sum() / max(d.sum(), 1e-300)
        ax.set_title(f"direct (solid) and reflected (hatched, {b} bounces) light per quadrant\n"
                     f"reflected / direct = {frac:.3g}", fontsize=9)
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig
