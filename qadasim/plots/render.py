"""Figures of a scene for a designer: the room picture and the spots on the diode (figures only).

The data come from :mod:`qadasim.engines.raytrace.preview` (a Mitsuba render of the room) and
:mod:`qadasim.engines.raytrace.irradiance_map` (ray-traced diode-plane irradiance):

* :func:`room_figure` — the room picture, tone-mapped, with the pose in the title;
* :func:`diode_figure` — irradiance on the diode plane per LED (sum, log scale) with the disc,
  the quadrant boundaries and dead gap, the quadrant labels and each LED's pad powers.
"""
from __future__ import annotations

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from ..geometry import as_poses

__all__ = ["room_figure", "diode_figure"]


def room_figure(img, scene_name: str) -> Figure:
    """The tone-mapped room picture of a :class:`~qadasim.engines.raytrace.preview.RoomImage`."""
    h, w = img.image.shape
    scale = np.percentile(img.image, 98.0) or 1.0
    rgb = np.clip(img.image / scale, 0, 1) ** (1 / 2.2)
    fig = Figure(figsize=(w / 100, h / 100 + 0.4), dpi=100)
    ax = fig.subplots()
    ax.imshow(rgb, cmap="gray", vmin=0, vmax=1)
    ax.set_axis_off()
    p = img.pose
    ax.set_title(f"{scene_name}: pose ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, "
                 f"receiver ×{img.receiver_scale:g}; LEDs glow" + ("; near walls cut away" if img.cut_away else ""),
                 fontsize=7)
    fig.tight_layout()
    return fig


def diode_figure(m, pose) -> Figure:
    """Diode-plane irradiance of an :class:`~qadasim.engines.raytrace.irradiance_map.IrradianceMap`."""
    tot = m.image_w_m2.sum(0)
    fig = Figure(figsize=(6.4, 5.6), dpi=100)
    ax = fig.subplots()
    vmax = float(tot.max()) if tot.max() > 0 else 1.0
    im = ax.imshow(np.where(tot > 0, tot, np.nan), origin="lower", extent=m.extent_mm, cmap="inferno",
                   norm=LogNorm(vmin=vmax * 1e-3, vmax=vmax))
    fig.colorbar(im, ax=ax, label="irradiance [W/m²]")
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
        pos = c + 0.75 * R * (sx * ex + sy * ey) / np.sqrt(2)
        ax.text(pos[0], pos[1], f"Q{j + 1}", color="cyan", ha="center", va="center", fontsize=10)
    lines = [f"{lid}: " + ", ".join(f"{1e6 * w:.3g}" for w in m.power_w[k]) + " µW"
             for k, lid in enumerate(m.led_ids) if m.power_w[k].sum() > 0]
    ax.set_facecolor("black")
    ax.text(0.01, 0.01, "Q1..Q4 power\n" + "\n".join(lines), transform=ax.transAxes, color="white",
            fontsize=7, va="bottom")
    p = as_poses(pose)[0]
    ax.set_title(f"diode plane, body frame — pose ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, "
                 f"({np.degrees(p[3]):.0f}°, {np.degrees(p[4]):.0f}°, {np.degrees(p[5]):.0f}°)", fontsize=9)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal")
    fig.tight_layout()
    return fig
