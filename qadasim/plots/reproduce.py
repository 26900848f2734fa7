"""Figures of the paper reproduction: CDFs with the paper's stated numbers, γ = 120° error maps,
and the ratio of each stated figure to ours under each SNR reference. No physics."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["cdf_panels", "map_panels", "ratio_chart", "close"]

_UNITS = {"x": "cm", "y": "cm", "z": "cm", "alpha": "deg", "beta": "deg", "gamma": "deg"}


def cdf_panels(quantiles: np.ndarray, groups: dict[str, dict[str, np.ndarray | None]],
               marks: dict[str, list[tuple[float, float, str]]] | None = None, title: str = ""):
    """One panel per quantity; a CDF curve per group (its error quantiles); ``marks[q]`` lists
    (value, CDF level, label) of the paper's statements, drawn as points with a dashed guide."""
    qty = list(_UNITS)
    fig, axes = plt.subplots(2, 3, figsize=(12.6, 6.4), constrained_layout=True)
    for ax, q in zip(axes.ravel(), qty):
        lo = []
        for name, d in groups.items():
            v = d.get(q)
            if v is not None:
                ax.plot(v, quantiles, lw=1.3, label=name)
                lo.append(np.interp(0.01, quantiles, v))
        for val, level, lab in (marks or {}).get(q, []):
            ax.axvline(val, color="k", ls="--", lw=0.8)
            ax.plot([val], [level], "k^", ms=7)
            ax.annotate(lab, (val, level), textcoords="offset points", xytext=(4, -12), fontsize=7)
        ax.set_xscale("log")
        if lo and min(lo) > 0:
            ax.set_xlim(left=min(lo))
        ax.set_xlabel(f"absolute error {q} [{_UNITS[q]}]")
        ax.set_ylabel("CDF")
        ax.set_ylim(0, 1.01)
        ax.grid(alpha=0.3, which="both")
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def map_panels(maps, title: str = ""):
    """Mean absolute error over the floor grid, one panel per variable of ``maps`` (an
    :class:`xarray.Dataset` over (y, x) [m]; the paper's Figs. 3–5)."""
    fig, axes = plt.subplots(2, 3, figsize=(12.6, 7.0), constrained_layout=True)
    xs, ys = maps["x"].values, maps["y"].values
    dx = (xs[1] - xs[0]) / 2 if len(xs) > 1 else 0.05
    dy = (ys[1] - ys[0]) / 2 if len(ys) > 1 else 0.05
    ext = (xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy)
    for ax, (name, m) in zip(axes.ravel(), maps.data_vars.items()):
        im = ax.imshow(m.transpose("y", "x").values, origin="lower", extent=ext, cmap="viridis", aspect="equal")
        ax.set_title(name)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        fig.colorbar(im, ax=ax, shrink=0.85)
    fig.suptitle(title)
    return fig


def ratio_chart(labels: list[str], ratios: dict[str, list[float | None]], band: float, title: str = ""):
    """ours / paper for each stated figure (x) and reference (one marker series each), log scale,
    with the matching band [1/band, band] shaded."""
    fig, ax = plt.subplots(figsize=(max(8.0, 0.38 * len(labels)), 4.4), constrained_layout=True)
    x = np.arange(len(labels))
    ax.axhspan(1 / band, band, color="tab:green", alpha=0.15, label=f"within {band:g}×")
    ax.axhline(1.0, color="k", lw=0.7)
    for k, (ref, r) in enumerate(ratios.items()):
        v = np.array([np.nan if a is None else a for a in r], float)
        ax.plot(x + (k - len(ratios) / 2) * 0.08, v, "o", ms=4, label=ref)
    ax.set_yscale("log")
    ax.set_xticks(x, labels, rotation=70, fontsize=7)
    ax.set_ylabel("ours / paper")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(title)
    return fig


def close(fig) -> None:
    plt.close(fig)
