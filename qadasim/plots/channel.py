"""Figures of the optical channel: DC-gain maps over the floor (figures only)."""
from __future__ import annotations

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

__all__ = ["dc_gain_map"]


def _extent(xs, ys):
    dx = (xs[1] - xs[0]) / 2 if len(xs) > 1 else 0.05
    dy = (ys[1] - ys[0]) / 2 if len(ys) > 1 else 0.05
    return (xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy)


def dc_gain_map(xs: np.ndarray, ys: np.ndarray, maps: dict[str, np.ndarray], title: str) -> Figure:
    """One panel per map (e.g. LOS, reflected, total) on a shared logarithmic colour scale, and,
    when LOS and reflected are given, a last panel with their ratio."""
    ratio = None
    if "LOS" in maps and "reflected" in maps:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = maps["reflected"] / maps["LOS"]
    n = len(maps) + (ratio is not None)
    fig = Figure(figsize=(3.9 * n, 3.9), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(1, n))
    pos = np.concatenate([m[m > 0].ravel() for m in maps.values()])
    norm = LogNorm(vmin=float(pos.min()), vmax=float(pos.max())) if pos.size else None
    ext = _extent(xs, ys)
    im = None
    for ax, (name, m) in zip(axes, maps.items()):
        im = ax.imshow(np.where(m > 0, m, np.nan), origin="lower", extent=ext, cmap="viridis", norm=norm)
        ax.set_title(f"H(0), {name}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=list(axes[:len(maps)]), label="H(0) [-]", shrink=0.9)
    if ratio is not None:
        ax = axes[-1]
        r = ax.imshow(np.where(np.isfinite(ratio), ratio, np.nan), origin="lower", extent=ext, cmap="magma")
        ax.set_title("reflected / LOS")
        ax.set_xlabel("x [m]")
        fig.colorbar(r, ax=ax, label="[-]", shrink=0.9)
    fig.suptitle(title)
    return fig
