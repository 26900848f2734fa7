"""Exact areas of polygons clipped by half-planes and a disc, vectorised.

Two independent exact methods (the tests check one against the other):

* :func:`rect_disc_area` — axis-aligned rectangle ∩ disc, from the closed-form primitive
  g(x, y) = area of disc ∩ [0, x] × [0, y] (odd in x and y).  Fast path for unrotated apertures.
* :func:`polygon_disc_area` — any convex polygon (after :func:`clip_halfplane`) ∩ disc, as a sum of
  signed triangle/sector pieces per edge.

:func:`quadrant_areas_of` — a convex polygon ∩ each of the four quadrants beyond a gap (∩ a
disc), by Green's theorem over the polygon's edges clipped to the quadrant (Liang–Barsky) and the
quadrant's sides inside the polygon: no clipped polygon is built, a few array passes per polygon
(the quadrant areas of a spot; the tests check it against clipping and :func:`polygon_disc_area`).

Polygons are ``(B, K, 2)`` arrays; shorter polygons are padded by repeating their last vertex
(zero-length edges add nothing); an empty polygon is all zeros.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rect_disc_area", "clip_halfplane", "polygon_disc_area", "polygon_area", "quadrant_areas_of",
           "QUADRANTS"]


def _g(x: np.ndarray, y: np.ndarray, r: float) -> np.ndarray:
    """Signed area of disc(0, r) ∩ [0, x] × [0, y] (sign(x)·sign(y) · area for |x|, |y|)."""
    s = np.sign(x) * np.sign(y)
    ax = np.minimum(np.abs(x), r)
    ay = np.minimum(np.abs(y), r)
    # columns X < a see the full height ay; beyond, the circle bounds them
    a = np.minimum(np.sqrt(np.maximum(r * r - ay * ay, 0.0)), ax)

    def H(X):  # ∫_0^X sqrt(r² − u²) du
        return 0.5 * (X * np.sqrt(np.maximum(r * r - X * X, 0.0)) + r * r * np.arcsin(np.clip(X / r, -1, 1)))

    return s * (ay * a + H(ax) - H(a))


def rect_disc_area(x0, x1, y0, y1, r: float) -> np.ndarray:
    """Area of the rectangle [x0, x1] × [y0, y1] ∩ disc(0, r) [m²]; empty rectangles give 0."""
    x0, x1, y0, y1 = np.broadcast_arrays(*(np.asarray(a, float) for a in (x0, x1, y0, y1)))
    x1 = np.maximum(x1, x0)
    y1 = np.maximum(y1, y0)
    area = np.array((x1 - x0) * (y1 - y0), float)
    # the usual case: the whole rectangle lies inside the disc; only the rest needs the primitive
    # (an empty rectangle stays exactly 0: the primitive's four terms would leave rounding dust)
    far = (np.maximum(x0 * x0, x1 * x1) + np.maximum(y0 * y0, y1 * y1) > r * r) & (x1 > x0) & (y1 > y0)
    if far.any():
        a, b, c, d = x0[far], x1[far], y0[far], y1[far]
        area[far] = _g(b, d, r) - _g(a, d, r) - _g(b, c, r) + _g(a, c, r)
    return area


def clip_halfplane(poly: np.ndarray, n: np.ndarray, c: float | np.ndarray) -> np.ndarray:
    """Clip convex polygons to the half-plane ``n · p ≤ c`` (Sutherland–Hodgman, batched).

    ============  =========================================
    poly          (B, K, 2) polygons (CCW or CW) [m]
    n             (2,) or (B, 2) half-plane normal [-]
    c             scalar or (B,) offset [m]
    returns       (B, K', 2) clipped polygons, padded
    ============  =========================================
    """
    n = np.broadcast_to(np.asarray(n, float), (poly.shape[0], 2))
    c = np.broadcast_to(np.asarray(c, float), (poly.shape[0],))
    S = poly
    E = np.roll(poly, -1, axis=1)
    dS = np.einsum("bkj,bj->bk", S, n) - c[:, None]
    dE = np.einsum("bkj,bj->bk", E, n) - c[:, None]
    inS, inE = dS <= 0, dE <= 0
    cross = inS != inE
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, dS / (dS - dE), 0.0)
    X = S + t[..., None] * (E - S)
    B, K = poly.shape[:2]
    cand = np.stack([S, X], axis=2).reshape(B, 2 * K, 2)
    valid = np.stack([inS, cross], axis=2).reshape(B, 2 * K)
    count = valid.sum(axis=1)
    order = np.argsort(~valid, axis=1, kind="stable")
    cand = np.take_along_axis(cand, order[..., None], axis=1)
    kmax = max(int(count.max()), 1)
    cand = cand[:, :kmax]
    idx = np.minimum(np.arange(kmax)[None], np.maximum(count - 1, 0)[:, None])
    out = np.take_along_axis(cand, idx[..., None], axis=1)
    out[count == 0] = 0.0
    return out


def polygon_area(poly: np.ndarray) -> np.ndarray:
    """Unsigned shoelace area of (B, K, 2) polygons [m²]."""
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y, axis=-1))


def polygon_disc_area(poly: np.ndarray, r: float) -> np.ndarray:
    """Exact area of (B, K, 2) polygons ∩ disc(0, r) [m²] (signed edge pieces: triangle inside, sector outside)."""
    return np.abs(_pieces(poly, np.roll(poly, -1, axis=1), r).sum(axis=-1))


def _pieces(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """(…) signed area of triangle(0, a, b) ∩ disc(0, r) for directed segments a → b (…, 2):
    summed over a closed boundary, its area ∩ the disc (any order of the segments)."""
    d = b - a
    A = np.einsum("...j,...j->...", d, d)
    Bq = 2.0 * np.einsum("...j,...j->...", a, d)
    C = np.einsum("...j,...j->...", a, a) - r * r
    disc = Bq * Bq - 4 * A * C
    ok = (disc > 0) & (A > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(ok, (-Bq - sq) / (2 * A), 0.0)
        t2 = np.where(ok, (-Bq + sq) / (2 * A), 0.0)
    t1 = np.clip(t1, 0.0, 1.0)[..., None]
    t2 = np.clip(t2, 0.0, 1.0)[..., None]
    # the end points themselves where the edge does not leave the disc: a + 1·(b − a) is not b in
    # floating point, and for a vertex at the disc's centre (a gap-free diode's quadrant corner)
    # that rounding turns the zero sector between p2 and b into a spurious one of any angle
    p1 = np.where(t1 > 0, a + t1 * d, a)
    p2 = np.where(t2 < 1, a + t2 * d, b)

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    def sector(u, v):
        return 0.5 * r * r * np.arctan2(cross(u, v), np.einsum("...j,...j->...", u, v))

    return sector(a, p1) + 0.5 * cross(p1, p2) + sector(p2, b)


def _chord(p: np.ndarray, q: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest second coordinate where the edges p → q (B, K, 2) cross the line
    (first coordinate) = c; (+inf, −inf) where none does (half-open rule: a vertex on the line
    counts once)."""
    hit = (p[..., 0] < c) != (q[..., 0] < c)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c - p[..., 0]) / (q[..., 0] - p[..., 0])
        y = p[..., 1] + t * (q[..., 1] - p[..., 1])
    return np.where(hit, y, np.inf).min(-1), np.where(hit, y, -np.inf).max(-1)


def _ccw(poly: np.ndarray) -> np.ndarray:
    """The polygons with their clockwise ones reversed (counter-clockwise)."""
    q = np.roll(poly, -1, axis=1)
    cw = np.sum(poly[..., 0] * q[..., 1] - q[..., 0] * poly[..., 1], axis=-1) < 0
    return np.where(cw[:, None, None], poly[:, ::-1], poly) if cw.any() else poly


#: the quadrants Q1 … Q4 as (sign of x, sign of y)
QUADRANTS = ((1, 1), (-1, 1), (-1, -1), (1, -1))


def quadrant_areas_of(poly: np.ndarray, g: float, r: float | None = None) -> np.ndarray:
    """Exact areas (B, 4) of convex (B, K, 2) polygons (either orientation, padded) ∩ each quadrant
    {s_x·x ≥ g, s_y·y ≥ g} of :data:`QUADRANTS` (∩ disc(0, r) when ``r`` is given) [m²].

    Green's theorem around each clipped region, A = ½∮(x dy − y dx), without building it: each
    edge p → q clipped to the quadrant (Liang–Barsky, t ∈ [t₀, t₁] ⊂ [0, 1]) adds ½ (t₁ − t₀) p × q,
    and the quadrant's two sides inside the polygon (its chords on x = ±g and y = ±g, shared by
    two quadrants each) add −½ g·(their lengths), whichever way they run. With ``r`` the same
    boundary, as directed segments in no order, is summed in the disc pieces of
    :func:`polygon_disc_area`."""
    p = _ccw(poly)
    q = np.roll(p, -1, axis=1)
    d = q - p
    cross = p[..., 0] * q[..., 1] - q[..., 0] * p[..., 1]
    # per line s·x = g (x or y, s = ±1): where each edge enters and leaves s·x ≥ g
    enter, leave = {}, {}
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in (0, 1):
            dk, pk = d[..., k], p[..., k]
            for sg in (1, -1):
                tc = (sg * g - pk) / dk
                enter[k, sg] = np.where(sg * dk > 0, tc, 0.0)
                lv = np.where(sg * dk < 0, tc, 1.0)
                lv[(dk == 0) & (sg * pk < g)] = 0.0             # parallel to the line and beyond it
                leave[k, sg] = lv
    chord = {(0, sg): _chord(p, q, sg * g) for sg in (1, -1)}                  # on x = ±g: (y_lo, y_hi)
    chord |= {(1, sg): _chord(p[..., ::-1], q[..., ::-1], sg * g) for sg in (1, -1)}   # on y = ±g: x
    out = np.empty(p.shape[:1] + (4,))
    for j, (sx, sy) in enumerate(QUADRANTS):
        t0 = np.maximum(np.maximum(enter[0, sx], enter[1, sy]), 0.0)
        t1 = np.minimum(np.minimum(leave[0, sx], leave[1, sy]), 1.0)
        # the sides: on x = s_x·g the chord's part with s_y·y ≥ g, on y = s_y·g the part with s_x·x ≥ g
        (ylo, yhi), (xlo, xhi) = chord[0, sx], chord[1, sy]
        ya, yb = (np.maximum(ylo, g), yhi) if sy > 0 else (ylo, np.minimum(yhi, -g))
        xa, xb = (np.maximum(xlo, g), xhi) if sx > 0 else (xlo, np.minimum(xhi, -g))
        if r is None:
            edges = 0.5 * np.sum(np.maximum(t1 - t0, 0.0) * cross, axis=-1)
            out[:, j] = edges - 0.5 * g * (np.maximum(yb - ya, 0.0) + np.maximum(xb - xa, 0.0))
            continue
        live = (t1 > t0)[..., None]
        s = np.where(live, p + t0[..., None] * d, 0.0)
        e = np.where(live, p + t1[..., None] * d, 0.0)
        on_x, on_y = yb > ya, xb > xa
        X, Y = sx * g, sy * g
        # counter-clockwise around the region: x = +g runs down, x = −g up; y = +g right, y = −g left
        y_from, y_to = (yb, ya) if sx > 0 else (ya, yb)
        x_from, x_to = (xa, xb) if sy > 0 else (xb, xa)
        sides_s = np.stack([np.stack([np.where(on_x, X, 0.0), np.where(on_x, y_from, 0.0)], -1),
                            np.stack([np.where(on_y, x_from, 0.0), np.where(on_y, Y, 0.0)], -1)], 1)
        sides_e = np.stack([np.stack([np.where(on_x, X, 0.0), np.where(on_x, y_to, 0.0)], -1),
                            np.stack([np.where(on_y, x_to, 0.0), np.where(on_y, Y, 0.0)], -1)], 1)
        out[:, j] = np.abs(_pieces(s, e, r).sum(axis=-1) + _pieces(sides_s, sides_e, r).sum(axis=-1))
    return out
