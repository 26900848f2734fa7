"""Small SVG charts for reports that must be fast: heatmap grids with one shared colour scale and
empirical CDFs with reference lines and bands (figures only, no physics).

Matplotlib takes about a second per multi-panel figure; these are plain strings (milliseconds),
with a tooltip (``<title>``) on every heatmap cell and curve. Colours: viridis (sequential) and a
blue–white–red map centred on 0 (diverging).
"""
from __future__ import annotations

import html
import math
import zlib
from dataclasses import dataclass

import numpy as np

__all__ = ["Scale", "Overlay", "colour", "nice_ticks", "fmt", "heatmap_grid", "cdf_panels", "downsample_cdf"]

# viridis at 9 equally spaced stops (matplotlib's table)
_VIRIDIS = np.array([[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
                     [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], float)
_DIVERGING = np.array([[33, 102, 172], [103, 169, 207], [209, 229, 240], [247, 247, 247], [253, 219, 199],
                       [239, 138, 98], [178, 24, 43]], float)
_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
_FONT = "font-family='DejaVu Sans, Arial, sans-serif'"


def fmt(v: float, digits: int = 3) -> str:
    """A number as a person writes it: ``30`` not ``29.999999999999996``, ``0.3`` not ``np.float64(0.3)``."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    v = float(v)
    if v == 0:
        return "0"
    s = format(v, f".{digits}g")
    return s.replace("e-0", "e-").replace("e+0", "e").replace("e+", "e")


@dataclass(frozen=True)
class Scale:
    """A colour scale: ``lo``..``hi`` [the data's unit], ``diverging`` (centred on 0)."""

    lo: float
    hi: float
    diverging: bool = False

    @staticmethod
    def of(values, diverging: bool = False, clip_percentile: float | None = None) -> "Scale":
        """The scale covering the finite ``values`` (all panels compared share it); diverging
        scales are symmetric about 0; ``clip_percentile`` caps the top (outliers)."""
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return Scale(0.0, 1.0, diverging)
        if diverging:
            m = float(np.percentile(np.abs(v), clip_percentile)) if clip_percentile else float(np.max(np.abs(v)))
            m = m or 1.0
            return Scale(-m, m, True)
        lo = min(0.0, float(v.min()))
        hi = float(np.percentile(v, clip_percentile)) if clip_percentile else float(v.max())
        return Scale(lo, hi if hi > lo else lo + 1.0, False)


@dataclass(frozen=True)
class Overlay:
    """What a floor map draws on top of its cells, in the data's coordinates [m]: labelled
    ``points`` (x, y, label) such as LEDs, ``boxes`` (x0, y0, x1, y1, label) such as furniture, and
    the room's ``outline`` (x0, y0, x1, y1)."""

    points: tuple = ()
    boxes: tuple = ()
    outline: tuple | None = None


def _overlay(ov: Overlay, x0: float, y0: float, xs, ys, cell: float) -> list[str]:
    """SVG of ``ov`` over the panel whose cell (i, j) centres on (xs[i], ys[j])."""
    dx = (xs[-1] - xs[0]) / max(len(xs) - 1, 1) or 1.0
    dy = (ys[-1] - ys[0]) / max(len(ys) - 1, 1) or 1.0
    X = lambda x: x0 + ((x - xs[0]) / dx + 0.5) * cell
    Y = lambda y: y0 + (len(ys) - 0.5 - (y - ys[0]) / dy) * cell
    out = []
    if ov.outline is not None:
        a, b, c, d = ov.outline
        out.append(f"<rect x='{X(a):.1f}' y='{Y(d):.1f}' width='{X(c) - X(a):.1f}' height='{Y(b) - Y(d):.1f}' "
                   "fill='none' stroke='#222' stroke-width='1.6'><title>room walls</title></rect>")
    for a, b, c, d, lab in ov.boxes:
        out.append(f"<rect x='{X(a):.1f}' y='{Y(d):.1f}' width='{X(c) - X(a):.1f}' height='{Y(b) - Y(d):.1f}' "
                   f"fill='#8b5a2b' fill-opacity='0.35' stroke='#5a3a1a' stroke-width='1'><title>{_e(lab)}</title></rect>")
    for x, y, lab in ov.points:
        out.append(f"<circle cx='{X(x):.1f}' cy='{Y(y):.1f}' r='4' fill='white' stroke='black' stroke-width='1.2'>"
                   f"<title>{_e(lab)}</title></circle>")
        out.append(_text(X(x) + 6, Y(y) - 5, lab, 9, "start"))
    return out


def colour(t: np.ndarray | float, diverging: bool = False) -> list[str]:
    """``#rrggbb`` colours for t in [0, 1] (clipped; NaN — a cell without a value, which callers
    draw grey — gets the scale's first colour instead of an index out of range)."""
    lut = _DIVERGING if diverging else _VIRIDIS
    t = np.clip(np.nan_to_num(np.atleast_1d(np.asarray(t, float)), nan=0.0), 0, 1) * (len(lut) - 1)
    i = np.minimum(t.astype(int), len(lut) - 2)
    w = (t - i)[:, None]
    rgb = np.rint(lut[i] * (1 - w) + lut[i + 1] * w).astype(int)
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in rgb]


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values covering [lo, hi] (1, 2, 5 × 10^k steps)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    out = []
    k = 0
    while first + k * step <= hi + 1e-9 * step:
        out.append(round(first + k * step, 12))
        k += 1
    return out


def _e(s) -> str:
    return html.escape(str(s), quote=True)


def _text(x, y, s, size=11, anchor="middle", extra="") -> str:
    return f"<text x='{x:.1f}' y='{y:.1f}' font-size='{size}' text-anchor='{anchor}' {_FONT} {extra}>{_e(s)}</text>"


def _svg(w: float, h: float, body: list[str], title: str) -> str:
    return (f"<svg xmlns='http://www.w3.org/2000/svg' width='{w:.0f}' height='{h:.0f}' viewBox='0 0 {w:.0f} {h:.0f}'>"
            f"<title>{_e(title)}</title><rect width='100%' height='100%' fill='white'/>" + "".join(body) + "</svg>\n")


def heatmap_grid(panels: list[list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]], scale: Scale, label: str,
                 title: str, xlabel: str = "x [m]", ylabel: str = "y [m]", cell: float = 14.0,
                 overlay: Overlay | None = None, ticks: dict[float, str] | None = None) -> str:
    """Rows × columns of heatmaps on one colour ``scale``; ``panels[r][c] = (title, xs, ys, values)``
    with ``values`` (len(ys), len(xs)) (NaN: grey); a colour bar labelled ``label`` (``ticks``:
    value → text instead of numbers, e.g. a yes/no map); ``overlay`` drawn on every panel."""
    nr = len(panels)
    nc = max(len(r) for r in panels) if panels else 0
    if not nr or not nc:
        return _svg(200, 40, [_text(100, 25, "no data")], title)
    nx = max(len(p[1]) for r in panels for p in r)
    ny = max(len(p[2]) for r in panels for p in r)
    pw, ph = nx * cell, ny * cell
    ml, mt, gx, gy = 58.0, 44.0, 30.0, 46.0
    cbw = 70.0
    W = ml + nc * pw + (nc - 1) * gx + 30 + cbw
    H = mt + nr * ph + (nr - 1) * gy + 44
    W = max(W, 7.2 * len(title) + 20)
    body = [_text(W / 2, 18, title, 13, extra="font-weight='bold'")]
    span = scale.hi - scale.lo
    for r, row in enumerate(panels):
        for c, (ptitle, xs, ys, vals) in enumerate(row):
            x0 = ml + c * (pw + gx)
            y0 = mt + r * (ph + gy)
            v = np.asarray(vals, float)
            t = (v - scale.lo) / span
            cols = colour(t.ravel(), scale.diverging)
            for j in range(len(ys)):          # row j of the data is y = ys[j]: drawn bottom-up
                for i in range(len(xs)):
                    val = v[j, i]
                    col = cols[j * len(xs) + i] if math.isfinite(val) else "#cccccc"
                    cx, cy = x0 + i * cell, y0 + (len(ys) - 1 - j) * cell
                    tip = f"x = {fmt(xs[i])}, y = {fmt(ys[j])}: {fmt(val, 4)}"
                    body.append(f"<rect x='{cx:.1f}' y='{cy:.1f}' width='{cell + 0.2:.1f}' height='{cell + 0.2:.1f}' "
                                f"fill='{col}'><title>{_e(tip)}</title></rect>")
            body.append(f"<rect x='{x0:.1f}' y='{y0:.1f}' width='{len(xs) * cell:.1f}' height='{len(ys) * cell:.1f}' "
                        "fill='none' stroke='#333' stroke-width='0.6'/>")
            if overlay is not None:
                body += _overlay(overlay, x0, y0, xs, ys, cell)
            body.append(_text(x0 + len(xs) * cell / 2, y0 - 6, ptitle, 11))
            for i in sorted({0, len(xs) // 2, len(xs) - 1}):
                body.append(_text(x0 + (i + 0.5) * cell, y0 + len(ys) * cell + 12, fmt(xs[i]), 9))
            for j in sorted({0, len(ys) // 2, len(ys) - 1}):
                body.append(_text(x0 - 4, y0 + (len(ys) - 1 - j + 0.5) * cell + 3, fmt(ys[j]), 9, "end"))
            if r == nr - 1:
                body.append(_text(x0 + len(xs) * cell / 2, y0 + len(ys) * cell + 26, xlabel, 10))
            if c == 0:
                body.append(_text(14, y0 + len(ys) * cell / 2, ylabel, 10,
                                  extra=f"transform='rotate(-90 14 {y0 + len(ys) * cell / 2:.1f})'"))
    # colour bar
    bx, by, bh = W - cbw - 6, mt, max(nr * ph + (nr - 1) * gy, 80)
    n = 40
    for k, col in enumerate(colour(np.linspace(1, 0, n), scale.diverging)):
        body.append(f"<rect x='{bx:.1f}' y='{by + k * bh / n:.1f}' width='14' height='{bh / n + 0.3:.2f}' fill='{col}'/>")
    body.append(f"<rect x='{bx:.1f}' y='{by:.1f}' width='14' height='{bh:.1f}' fill='none' stroke='#333' stroke-width='0.6'/>")
    for tv, tl in (ticks or {tv: fmt(tv) for tv in nice_ticks(scale.lo, scale.hi, 5)}).items():
        ty = by + bh * (1 - (tv - scale.lo) / span)
        body.append(f"<line x1='{bx + 14:.1f}' x2='{bx + 18:.1f}' y1='{ty:.1f}' y2='{ty:.1f}' stroke='#333'/>")
        body.append(_text(bx + 20, ty + 3, tl, 9, "start"))
    body.append(_text(bx + 7, by + bh + 16, label, 10))
    return _svg(W, H, body, title)


def downsample_cdf(values: np.ndarray, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """(x, F) of the empirical CDF of the finite ``values`` at ≤ ``n`` points (exact at those
    ranks), so a curve of 10⁵ samples stays a small path."""
    v = np.sort(np.asarray(values, float)[np.isfinite(values)])
    if v.size == 0:
        return v, v
    k = np.unique(np.linspace(0, v.size - 1, min(n, v.size)).round().astype(int))
    return v[k], (k + 1) / v.size


def cdf_panels(panels: list[dict], title: str, width: float = 270.0, height: float = 190.0, ncols: int = 3) -> str:
    """Panels of CDF curves. Each panel: ``title``, ``xlabel``, ``xmax``, ``curves`` {name: values},
    ``lines`` [(x, label)] (vertical reference lines), ``bands`` [(lo, hi, label)] (shaded)."""
    nr = -(-len(panels) // ncols)
    ml, mt, gx, gy = 46.0, 40.0, 34.0, 56.0
    W = ml + ncols * width + (ncols - 1) * gx + 16
    H = mt + nr * height + (nr - 1) * gy + 60
    body = [_text(W / 2, 18, title, 13, extra="font-weight='bold'")]
    names: list[str] = []
    for p in panels:
        for k in p["curves"]:
            if k not in names:
                names.append(k)
    for n_p, p in enumerate(panels):
        r, c = divmod(n_p, ncols)
        x0, y0 = ml + c * (width + gx), mt + r * (height + gy)
        xmax = p.get("xmax") or 1.0
        X = lambda v: x0 + width * min(max(v / xmax, 0.0), 1.02)
        Y = lambda f: y0 + height * (1 - f)
        clip = f"c{zlib.crc32(title.encode()) % 10**6}_{n_p}"
        body.append(f"<clipPath id='{clip}'><rect x='{x0:.1f}' y='{y0 - 2:.1f}' width='{width:.1f}' "
                    f"height='{height + 4:.1f}'/></clipPath>")
        for lo, hi, lab in p.get("bands", []):
            body.append(f"<rect x='{X(lo):.1f}' y='{y0:.1f}' width='{max(X(hi) - X(lo), 0):.1f}' height='{height:.1f}' "
                        f"fill='#f2c14e' fill-opacity='0.25'><title>{_e(lab)}</title></rect>")
        for tv in nice_ticks(0, xmax, 4):
            body.append(f"<line x1='{X(tv):.1f}' x2='{X(tv):.1f}' y1='{y0:.1f}' y2='{y0 + height:.1f}' stroke='#e5e5e5'/>")
            body.append(_text(X(tv), y0 + height + 12, fmt(tv), 9))
        for f in (0, 0.25, 0.5, 0.75, 1.0):
            body.append(f"<line x1='{x0:.1f}' x2='{x0 + width:.1f}' y1='{Y(f):.1f}' y2='{Y(f):.1f}' stroke='#e5e5e5'/>")
            body.append(_text(x0 - 4, Y(f) + 3, fmt(f), 9, "end"))
        for k, (name, vals) in enumerate(p["curves"].items()):
            xs, F = downsample_cdf(vals)
            if xs.size == 0:
                continue
            col = _PALETTE[names.index(name) % len(_PALETTE)]
            pts = " ".join(f"{X(a):.1f},{Y(b):.1f}" for a, b in zip(np.r_[0.0, xs], np.r_[0.0, F]))
            med = float(np.median(np.asarray(vals, float)[np.isfinite(vals)]))
            body.append(f"<polyline points='{pts}' fill='none' stroke='{col}' stroke-width='1.5' clip-path='url(#{clip})'>"
                        f"<title>{_e(name)}: median {fmt(med)}</title></polyline>")
        for xv, lab in p.get("lines", []):
            if xv <= xmax:
                body.append(f"<line x1='{X(xv):.1f}' x2='{X(xv):.1f}' y1='{y0:.1f}' y2='{y0 + height:.1f}' "
                            f"stroke='#b8860b' stroke-width='1.6' stroke-dasharray='5,3'><title>{_e(lab)}</title></line>")
                body.append(_text(X(xv) + 3, y0 + 12, lab, 9, "start", "fill='#8a6d00'"))
        body.append(f"<rect x='{x0:.1f}' y='{y0:.1f}' width='{width:.1f}' height='{height:.1f}' fill='none' "
                    "stroke='#333' stroke-width='0.6'/>")
        body.append(_text(x0 + width / 2, y0 - 6, p["title"], 11))
        body.append(_text(x0 + width / 2, y0 + height + 26, p["xlabel"], 10))
        if c == 0:
            body.append(_text(12, y0 + height / 2, "CDF", 10, extra=f"transform='rotate(-90 12 {y0 + height / 2:.1f})'"))
    ly = H - 14
    lx = ml
    for k, name in enumerate(names):
        col = _PALETTE[k % len(_PALETTE)]
        body.append(f"<line x1='{lx:.1f}' x2='{lx + 18:.1f}' y1='{ly - 4:.1f}' y2='{ly - 4:.1f}' stroke='{col}' stroke-width='2'/>")
        body.append(_text(lx + 22, ly, name, 10, "start"))
        lx += 30 + 7 * len(name)
    if any(p.get("lines") or p.get("bands") for p in panels):
        body.append(f"<line x1='{lx:.1f}' x2='{lx + 18:.1f}' y1='{ly - 4:.1f}' y2='{ly - 4:.1f}' stroke='#b8860b' "
                    "stroke-width='1.6' stroke-dasharray='5,3'/>")
        body.append(_text(lx + 22, ly, "paper (§5): '<' bound, shaded: below it; '≈' level", 10, "start"))
    return _svg(W, H, body, title)
