"""Is the room-aware fit efficient? Its error against the Cramér–Rao bound of the ratios, in free
space and in the paper's room, at the same SNR.

The bound uses the forward model's Jacobian (finite differences of the assumed room's ratios in
the six pose parameters) and each ratio's standard deviation measured over the realizations of
the signal chain (independent ratios assumed): CRLB_pos = sqrt(trace((JᵀΣ⁻¹J)⁻¹)[:3]).

    python scripts/roomaware_crlb.py [--every 7] [--realizations 20] [--snr-db 30]
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import qadasim as q  # noqa: E402
from qadasim.estimate.roomaware import STEPS, forward, room_model  # noqa: E402
from qadasim.pipeline import estimate  # noqa: E402
from qadasim.signal import measure  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--every", type=int, default=7, help="every n-th point of the paper's 0.1 m grid")
    ap.add_argument("--realizations", type=int, default=20)
    ap.add_argument("--snr-db", type=float, default=30.0)
    a = ap.parse_args()
    g = np.round(np.arange(-1, 1.0001, 0.1), 10)
    X, Y = np.meshgrid(g, g)
    pts = np.c_[X.ravel(), Y.ravel()][::a.every]
    poses = np.array([[x, y, 0.0, 0, 0, c] for c in np.radians([0, 120, 240]) for x, y in pts])
    out = {}
    for name, engine in (("aparicio2021", "analytic"), ("aparicio2021-room", "raytrace")):
        sc = q.load_scene(name)
        resp = q.render(sc, poses, engine=engine, **({"bounces": "all"} if engine == "raytrace" else {}))
        m = measure(resp, sc, realizations=a.realizations, seed=3, snr_db=a.snr_db)
        model = room_model(sc, name, poses)
        sp = np.nanstd(np.stack([m.px, m.py], -1), axis=1, ddof=1)               # (P, L, 2)
        f0 = forward(model, poses)
        J = np.stack([(forward(model, poses + np.eye(6)[k] * STEPS[k]) - f0) / STEPS[k] for k in range(6)], -1)
        Jw = (J / sp[..., None]).reshape(len(poses), -1, 6)
        crlb = np.sqrt(np.trace(np.linalg.inv(np.einsum("pik,pil->pkl", Jw, Jw))[:, :3, :3], axis1=1, axis2=2))
        e = estimate(sc, poses, realizations=a.realizations, seed=3, response=resp, room_model=name, snr_db=a.snr_db)
        rmse = np.sqrt(np.nanmean(e.errors["position"] ** 2, axis=1))
        out[name] = (np.median(crlb), np.nanmedian(e.errors["position"]), np.nanmedian(rmse / crlb))
        print(f"{name}: median CRLB {out[name][0]:.4f} m; fit median error {out[name][1]:.4f} m; "
              f"median RMSE/CRLB {out[name][2]:.2f}; ratios' σ median {np.nanmedian(sp):.2e}")
    f, r = out["aparicio2021"], out["aparicio2021-room"]
    print(f"room / free space: CRLB {r[0] / f[0]:.2f}, median error {r[1] / f[1]:.2f}")


if __name__ == "__main__":
    main()
