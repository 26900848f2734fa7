"""Round-hole designs in a room: the spot's quadrant areas by Green's theorem
(:func:`qadasim.sensor.area.quadrant_areas_of`) and the hybrid engine's response of a symmetric
receiver on a quarter of the azimuths, against what came before (clipping the spot polygon first,
:func:`~qadasim.sensor.area.clip_halfplane` + :func:`~qadasim.sensor.area.polygon_disc_area`, kept
as the reference, on every azimuth), measured in the same run (target: a round-hole design in a
room ≥ 5× faster).

    python benchmarks/bench_design_round.py [--repeat 3] [--design]

``areas``: the quadrant areas of a round hole (d = 2.5 mm) over the hybrid engine's response
quadrature (the hemisphere's 147 456 directions: where a design in a room spends most), best of
``--repeat``; ``design`` (with ``--design``): ``run_design`` on aparicio2021-room over two
diameters (quick, no Monte Carlo, no tolerance study), now and as before, probes built
beforehand (their cost is the same for both). Prints JSON with the times, their ratio, the largest
difference of the areas relative to the largest area, and the load average.
"""
import argparse
import json
import os
import time

import numpy as np

from timing import best

import qadasim as q
from qadasim.engines import sh
from qadasim.engines.hybrid import RESPONSE_RINGS
from qadasim.sensor import qada
from qadasim.sensor.area import QUADRANTS, clip_halfplane, polygon_disc_area


def clipped(rcv, v):
    """The quadrant areas by clipping the spot polygon to each quadrant, then to the disc."""
    poly = qada.spot_polygons(rcv, v)
    r, g2 = rcv.diode.radius, 0.5 * rcv.diode.gap
    out = np.empty((v.shape[0], 4))
    for j, (sx, sy) in enumerate(QUADRANTS):
        c = clip_halfplane(clip_halfplane(poly, np.array([-sx, 0.0]), -g2), np.array([0.0, -sy]), -g2)
        out[:, j] = polygon_disc_area(c, r)
    return out


def _design(method):
    from qadasim.analysis.design import DesignOptions, parse_vary, run_design

    from qadasim.engines import hybrid

    fast, mirror = qada._quadrant_areas_poly, hybrid.mirror_symmetric
    if method == "before":
        qada._quadrant_areas_poly, hybrid.mirror_symmetric = clipped, (lambda rcv: False)
    try:
        opts = DesignOptions(vary=[parse_vary("aperture.diameter=2..3mm")], steps=2, quick=True, realizations=0,
                             tolerance_study=False, inverse="exact")
        hybrid._CACHE.clear()
        t = time.perf_counter()
        run_design("aparicio2021-room", opts)
        return time.perf_counter() - t
    finally:
        qada._quadrant_areas_poly, hybrid.mirror_symmetric = fast, mirror


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--design", action="store_true", help="also time a round-hole design in a room (minutes)")
    a = ap.parse_args()
    rcv = q.load_scene("aparicio2021").replace({"receiver.aperture": {"shape": "round", "diameter_mm": 2.5,
                                                                      "height_mm": 2.55}}).receiver
    v, _ = sh.quadrature(RESPONSE_RINGS, 2 * RESPONSE_RINGS)
    v = v[v[:, 2] > 0]
    ref, new = clipped(rcv, v), qada._quadrant_areas_poly(rcv, v)
    t = {"areas_clipped": best(lambda: clipped(rcv, v), a.repeat),
         "areas_greens": best(lambda: qada._quadrant_areas_poly(rcv, v), a.repeat)}
    res = {"load_avg": os.getloadavg()[0], "directions": len(v), "seconds": t,
           "areas_speedup": t["areas_clipped"] / t["areas_greens"],
           "areas_max_rel_diff": float(np.abs(new - ref).max() / ref.max())}
    if a.design:
        _design("now")                                 # builds (or reads) the room's probes once
        t["design_now"] = _design("now")
        t["design_before"] = _design("before")
        res["design_speedup"] = t["design_before"] / t["design_now"]
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
